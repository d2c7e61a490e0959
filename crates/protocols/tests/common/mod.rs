//! Shared helpers for the integration tests (included with `mod common;`).
#![allow(dead_code)]

/// Hex (no separators) to bytes.
pub fn hex(s: &str) -> Vec<u8> {
    (0..s.len() / 2).map(|i| u8::from_str_radix(&s[2 * i..2 * i + 2], 16).expect("test hex")).collect()
}

/// PROTOCOLS.md §1 Xsens vector (real MTi-300 payload).
pub const XBUS_VECTOR: &str = "FAFF3626102002468210600401C4FC3E2010103F71CE6CBEA56BCF3C613BD8BD691D25E020040040000312";
/// PROTOCOLS.md §1 VectorNav vector.
pub const VN_VECTOR: &str = "FA01210100CA9A3B000000000AD7233C0AD7A3BC8FC2F53CCDCCCC3DCDCC4CBEC3F51CC14955";

/// Path of a fixture.
pub fn fixture(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// Asserts |a - b| <= tol for each element.
pub fn close<const N: usize>(a: Option<[f64; N]>, b: [f64; N], tol: f64) {
    let a = a.expect("value present");
    for i in 0..N {
        assert!((a[i] - b[i]).abs() <= tol, "element {i}: {} vs {} (tol {tol})", a[i], b[i]);
    }
}
