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
