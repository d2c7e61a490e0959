//! iceoryx2 pipeline prefixes for tests.

/// A pipeline prefix unique to this process and `tag` (a test's name), `kinefuse-test/<tag>-<pid>`, so
/// that tests running at the same time (other test binaries, other crates) never share a service.
pub fn prefix(tag: &str) -> String {
    format!("kinefuse-test/{tag}-{}", std::process::id())
}
