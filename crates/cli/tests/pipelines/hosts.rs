//! `kinefuse run --host` and `kinefuse service tunnel` on a pipeline split across hosts: mistakes end
//! before anything starts, with a message naming the section (the split itself runs in
//! scripts/two_hosts.sh, which needs network namespaces).

use crate::common;
use common::{kinefuse, temp_dir};

const SPLIT: &str = r#"
prefix = "kinefuse/test-hosts"
mode = "live"
[estimator]
config = "e.toml"
[hosts.rig]
listen = ["tcp/127.0.0.1:17447"]
[hosts.desk]
services = ["estimator"]
connect = ["tcp/127.0.0.1:17447"]
"#;

fn stderr_of(dir: &std::path::Path, text: &str, args: &[&str]) -> String {
    let cfg = dir.join("p.toml");
    std::fs::write(&cfg, text).unwrap();
    let mut c = kinefuse(dir);
    for a in args {
        if *a == "CFG" {
            c.arg(&cfg);
        } else {
            c.arg(a);
        }
    }
    let out = c.output().unwrap();
    assert!(!out.status.success(), "{args:?} succeeded");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn split_pipeline_mistakes_are_named() {
    let dir = temp_dir("hosts");
    let e = stderr_of(&dir, SPLIT, &["run", "CFG", "--host", "lab"]);
    assert!(e.contains("--host lab: no [hosts.lab] section (hosts: desk, rig)"), "{e}");
    let lossless = SPLIT.replace("mode = \"live\"", "mode = \"lossless\"");
    let e = stderr_of(&dir, &lossless, &["run", "CFG", "--host", "desk"]);
    assert!(e.contains("cannot span hosts"), "{e}");
    let e = stderr_of(&dir, SPLIT, &["service", "tunnel", "--pipeline", "CFG"]);
    assert!(e.contains("kinefuse service tunnel needs --host"), "{e}");
    let e = stderr_of(&dir, &SPLIT.replace("[\"estimator\"]", "[]"), &["run", "CFG", "--host", "desk"]);
    assert!(e.contains("the configured service estimator runs on no host"), "{e}");
}
