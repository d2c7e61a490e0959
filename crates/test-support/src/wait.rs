//! Waiting for a condition in tests.

use std::time::{Duration, Instant};

/// Polls `f` every 5 ms until it holds or `timeout` has passed; whether it held (it is asked once more
/// at the end).
pub fn wait_until(timeout: Duration, mut f: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    f()
}

/// Waits for `child` to exit and returns its output; kills it and panics after `timeout`.
pub fn wait_for_exit(mut child: std::process::Child, timeout: Duration) -> std::process::Output {
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > timeout {
            let _ = child.kill();
            panic!("the binary did not exit within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.wait_with_output().unwrap()
}

/// A binary's run that failed as bad input should make it fail: exit code 1, `needle` in its stderr, no
/// panic. Returns the stderr.
#[track_caller]
pub fn assert_failed(out: &std::process::Output, needle: &str) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains(needle), "expected `{needle}` in: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    stderr
}
