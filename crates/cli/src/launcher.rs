//! `kinefuse run <pipeline.toml>`: starts the configured services as child processes, shows their status,
//! stops the rest when one fails, and summarises the recorded estimates.

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use kinefuse_pipeline::config::PipelineConfig;

struct Service {
    name: &'static str,
    child: Child,
    started: Instant,
    exit: Option<std::process::ExitStatus>,
}

/// Directory of the service binaries: beside the running `kinefuse` (cargo puts them together), or
/// `KINEFUSE_BIN_DIR`.
fn bin_dir() -> Result<PathBuf> {
    if let Some(d) = std::env::var_os("KINEFUSE_BIN_DIR") {
        return Ok(PathBuf::from(d));
    }
    let exe = std::env::current_exe().context("locating the kinefuse binary")?;
    Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
}

/// Runs the pipeline; returns the recorder's output folder.
pub fn run(pipeline: &Path, out: Option<&Path>, quiet: bool) -> Result<Option<PathBuf>> {
    let cfg = PipelineConfig::load(pipeline)?;
    let dir = bin_dir()?;
    let mut plan: Vec<(&'static str, Vec<String>)> = Vec::new();
    let p = pipeline.display().to_string();
    let out_dir = cfg.recorder.as_ref().map(|r| out.map_or_else(|| cfg.resolve(&r.out), Path::to_path_buf));
    // Consumers first; producers wait for their subscribers.
    if cfg.recorder.is_some() {
        let mut a = vec!["--pipeline".to_string(), p.clone()];
        if let Some(o) = &out_dir {
            a.push("--out".into());
            a.push(o.display().to_string());
        }
        plan.push(("kinefuse-recorder", a));
    }
    if cfg.estimator.is_some() {
        plan.push(("kinefuse-estimator", vec!["--pipeline".into(), p.clone()]));
    }
    if cfg.mocap.is_some() {
        plan.push(("kinefuse-mocap-ingest", vec!["--pipeline".into(), p.clone()]));
    }
    if cfg.imu.is_some() {
        plan.push(("kinefuse-imu-acquisition", vec!["--pipeline".into(), p.clone()]));
    }
    if plan.is_empty() {
        bail!("{}: no services configured ([imu], [mocap], [estimator], [recorder])", pipeline.display());
    }
    let mut services = Vec::new();
    let me = std::env::current_exe().context("locating the kinefuse binary")?;
    for (name, args) in plan {
        // The service binary beside `kinefuse` if installed, else `kinefuse service <name>`.
        let bin = dir.join(name);
        let mut cmd = if bin.exists() {
            Command::new(&bin)
        } else {
            let mut c = Command::new(&me);
            c.args(["service", name.trim_start_matches("kinefuse-")]);
            c
        };
        let child = cmd.args(&args).spawn().with_context(|| format!("starting {name}"))?;
        if !quiet {
            eprintln!("kinefuse run: started {name} (pid {})", child.id());
        }
        services.push(Service { name, child, started: Instant::now(), exit: None });
    }
    let mut failed: Option<String> = None;
    loop {
        let mut running = 0;
        for s in &mut services {
            if s.exit.is_some() {
                continue;
            }
            match s.child.try_wait() {
                Ok(Some(st)) => {
                    s.exit = Some(st);
                    if !quiet {
                        eprintln!(
                            "kinefuse run: {} exited ({st}) after {:.2} s",
                            s.name,
                            s.started.elapsed().as_secs_f64()
                        );
                    }
                    if !st.success() && failed.is_none() {
                        failed = Some(format!("{} failed ({st})", s.name));
                    }
                }
                Ok(None) => running += 1,
                Err(e) => {
                    failed.get_or_insert_with(|| format!("{}: {e}", s.name));
                }
            }
        }
        if failed.is_some() {
            stop_all(&mut services);
            break;
        }
        if running == 0 {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    if let Some(f) = failed {
        bail!("pipeline {}: {f}; the other services were stopped", pipeline.display());
    }
    Ok(out_dir)
}

fn stop_all(services: &mut [Service]) {
    for s in services.iter_mut().filter(|s| s.exit.is_none()) {
        let _ = s.child.kill();
        s.exit = s.child.wait().ok();
    }
}

/// Per joint: name, angle RMSD (deg), torque RMSD (N m).
pub type JointRmsd = (String, Option<f64>, Option<f64>);

/// RMSD of a recorded `states.csv` against the references of the pipeline's estimator config.
pub fn rmsd_of_recording(pipeline: &Path, out_dir: &Path) -> Result<Vec<JointRmsd>> {
    let pcfg = PipelineConfig::load(pipeline)?;
    let Some(est) = &pcfg.estimator else { return Ok(Vec::new()) };
    let cfg = kinefuse_config::load(pcfg.resolve(&est.config))?;
    let built = kinefuse_config::build(&cfg, None)?;
    let truth: Vec<_> =
        cfg.data.truth.iter().map(|p| kinefuse_batch::inputs::read_truth(&cfg.resolve(p))).collect::<Result<_, _>>()?;
    let reference = kinefuse_batch::reference::build(&cfg, &built, &truth)?;
    let states = kinefuse_io::read_csv_table(&out_dir.join("states.csv"))?;
    let t = states.time()?.to_vec();
    let n = built.joint_names.len();
    let mut x: Vec<Vec<f64>> = vec![vec![0.0; 3 * n]; t.len()];
    for (j, name) in built.joint_names.iter().enumerate() {
        for (off, prefix) in [(0, "q"), (n, "qd"), (2 * n, "tau")] {
            let c = states.require(&format!("{prefix}_{name}"))?;
            for (k, v) in c.iter().enumerate() {
                x[k][off + j] = *v;
            }
        }
    }
    let r = kinefuse_batch::reference::rmsd(&reference, &t, &x);
    Ok(built.joint_names.iter().enumerate().map(|(j, nm)| (nm.clone(), r.q_deg[j], r.tau_nm[j])).collect())
}
