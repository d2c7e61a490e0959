//! `states.csv` is streamed: memory does not grow with the number of estimates, a file left without the
//! final close is readable up to the last flush, and the closed exports are byte for byte what
//! `kinefuse estimate` writes (`write_csv_table` / `write_mot`).
#![allow(clippy::unwrap_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::{Path, PathBuf};

use kinefuse_batch::output::{StateRow, states_table_from_rows};
use kinefuse_msgs::StateEstimate;
use kinefuse_recorder::states::StatesWriter;
use kinefuse_recorder::{STATES_CSV, STATES_MOT};

/// Counts the heap bytes live per thread, so tests running in parallel do not disturb each other.
struct Counting;

thread_local! {
    static LIVE: Cell<i64> = const { Cell::new(0) };
}

fn add(d: i64) {
    let _ = LIVE.try_with(|c| c.set(c.get() + d));
}

// The workspace denies unsafe code; a global allocator cannot be written without it (test only).
// SAFETY: every call is forwarded to the system allocator unchanged; only a thread-local counter is updated.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        add(l.size() as i64);
        // SAFETY: same layout, as the caller guarantees for `alloc`.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        add(-(l.size() as i64));
        // SAFETY: `p` came from `System` with layout `l`.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        add(new as i64 - l.size() as i64);
        // SAFETY: forwarded as received.
        unsafe { System.realloc(p, l, new) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

fn live() -> i64 {
    LIVE.with(Cell::get)
}

fn dir(test: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("states-streaming-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const N: usize = 3;

fn names() -> Vec<String> {
    ["q1", "slide", "q3"].iter().map(|s| s.to_string()).collect()
}

fn revolute() -> Vec<bool> {
    vec![true, false, true]
}

/// Estimate `k`, with the awkward values now and then (NaN, ±inf, -0, tiny, huge).
fn estimate(k: usize) -> StateEstimate {
    let special = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -0.0, 5e-324, 1e-300, 1.7976931348623157e308, 1e16];
    let v = |i: usize| {
        let m = k * 31 + i;
        if m % 53 == 7 {
            special[m % special.len()]
        } else {
            ((m as f64) * 0.731).sin() * 10f64.powi((m % 11) as i32 - 5)
        }
    };
    let mut e = StateEstimate::empty(N);
    e.sequence = k as u64;
    e.time_s = 0.25 + k as f64 * 1e-3;
    e.rows = (k % 60) as u32;
    e.nis = v(99);
    e.status = (k % 5) as u32;
    for j in 0..N {
        e.q_rad[j] = v(j);
        e.qd_radps[j] = v(10 + j);
        e.tau_nm[j] = v(20 + j);
        e.sd_q_rad[j] = v(30 + j).abs();
        e.sd_qd_radps[j] = v(40 + j).abs();
        e.sd_tau_nm[j] = v(50 + j).abs();
    }
    e
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn memory_does_not_grow_with_the_number_of_estimates() {
    let d = dir("memory");
    let mut w = StatesWriter::create(&d, names(), revolute()).unwrap();
    let feed = |w: &mut StatesWriter, from: usize, to: usize| {
        for k in from..to {
            assert!(w.push(&estimate(k)).unwrap());
            if k % 100 == 99 {
                w.flush().unwrap(); // the recorder's flush every 100 ms at 1 kHz
            }
        }
    };
    // Warm up (buffers reach their capacity), then 50 times as many estimates.
    feed(&mut w, 0, 2_000);
    let before = live();
    feed(&mut w, 2_000, 102_000);
    let after = live();
    assert_eq!(w.rows(), 102_000);
    // Keeping every estimate (≈ 170 B each) would be ≈ 17 MB here.
    assert!(after - before <= 0, "heap grew by {} B over 100 000 estimates", after - before);
    // The meter sees this thread's allocations.
    let probe = vec![1u8; 1 << 20];
    assert!(live() - after >= 1 << 20);
    drop(probe);
    let stats = w.finish().unwrap();
    assert_eq!((stats.rows, stats.skipped), (102_000, 0));
    assert_eq!(kinefuse_io::read_csv_table(&d.join(STATES_CSV)).unwrap().n_rows(), 102_000);
    assert_eq!(kinefuse_io::read_sto(&d.join(STATES_MOT)).unwrap().table.n_rows(), 102_000);
}

#[test]
fn unclosed_states_csv_is_readable_up_to_the_last_flush() {
    let d = dir("partial");
    let csv = d.join(STATES_CSV);
    let mut w = StatesWriter::create(&d, names(), revolute()).unwrap();
    w.flush().unwrap();
    // The header alone is a valid, empty table.
    let t = kinefuse_io::read_csv_table(&csv).unwrap();
    assert_eq!((t.n_columns(), t.n_rows()), (6 * N + 4, 0));
    let flushed = 1_234;
    for k in 0..flushed {
        w.push(&estimate(k)).unwrap();
    }
    w.flush().unwrap();
    // Rows after the last flush, less than a buffer's worth: not on disk yet.
    for k in flushed..flushed + 40 {
        w.push(&estimate(k)).unwrap();
    }
    // A crash: the writer goes away without finish (no final flush, no states.mot).
    drop(w);
    assert!(!d.join(STATES_MOT).exists());
    let t = kinefuse_io::read_csv_table(&csv).unwrap();
    assert_eq!(t.n_rows(), flushed);
    for k in [0, 1, 77, flushed - 1] {
        let e = estimate(k);
        let row: Vec<f64> = t.columns.iter().map(|c| c[k]).collect();
        let mut want = vec![e.time_s];
        for a in [&e.q_rad, &e.qd_radps, &e.tau_nm, &e.sd_q_rad, &e.sd_qd_radps, &e.sd_tau_nm] {
            want.extend_from_slice(&a[..N]);
        }
        want.extend([f64::from(e.rows), e.nis, f64::from(e.status)]);
        // NaN compares by being NaN (the CSV writes it as an empty field).
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
        assert!(row.iter().zip(&want).all(|(a, b)| same(*a, *b)), "row {k}: {row:?} != {want:?}");
    }
    // Without an explicit flush, a full buffer goes to disk as whole rows only.
    let mut w = StatesWriter::create(&d, names(), revolute()).unwrap();
    for k in 0..5_000 {
        w.push(&estimate(k)).unwrap();
    }
    let on_disk = kinefuse_io::read_csv_table(&csv).unwrap().n_rows();
    assert!(on_disk > 0 && on_disk < 5_000, "{on_disk}");
}

#[test]
fn closed_exports_are_the_offline_bytes() {
    let d = dir("bytes");
    let mut w = StatesWriter::create(&d, names(), revolute()).unwrap();
    let ests: Vec<StateEstimate> = (0..3_000).map(estimate).collect();
    for (k, e) in ests.iter().enumerate() {
        w.push(e).unwrap();
        if k == 10 {
            let mut bad = *e;
            bad.n_joints = 2;
            assert!(!w.push(&bad).unwrap());
        }
        if k % 250 == 0 {
            w.flush().unwrap();
        }
    }
    let stats = w.finish().unwrap();
    assert_eq!((stats.rows, stats.skipped), (3_000, 1));

    // What kinefuse_batch::output::write does with the same rows.
    let xs: Vec<Vec<f64>> = ests.iter().map(|e| [&e.q_rad[..N], &e.qd_radps[..N], &e.tau_nm[..N]].concat()).collect();
    let sds: Vec<Vec<f64>> =
        ests.iter().map(|e| [&e.sd_q_rad[..N], &e.sd_qd_radps[..N], &e.sd_tau_nm[..N]].concat()).collect();
    let rows: Vec<StateRow<'_>> = (0..ests.len())
        .map(|k| StateRow {
            t_s: ests[k].time_s,
            x: &xs[k],
            sd: &sds[k],
            rows: ests[k].rows as usize,
            nis: ests[k].nis,
            status: ests[k].status,
        })
        .collect();
    let off = dir("bytes-offline");
    let csv = off.join(STATES_CSV);
    kinefuse_io::write_csv_table(&csv, &states_table_from_rows(&names(), &rows, &csv)).unwrap();
    let mut cols = vec!["time".to_string()];
    let mut data = vec![ests.iter().map(|e| e.time_s).collect::<Vec<f64>>()];
    for (j, name) in names().iter().enumerate() {
        cols.push(name.clone());
        data.push(xs.iter().map(|x| if revolute()[j] { x[j].to_degrees() } else { x[j] }).collect());
    }
    let mot = off.join(STATES_MOT);
    let table = kinefuse_io::Table { names: cols, columns: data, source: mot.clone() };
    kinefuse_io::write_mot(&mot, "kinefuse estimate", &table, true).unwrap();

    assert!(std::fs::read(&csv).unwrap() == std::fs::read(d.join(STATES_CSV)).unwrap(), "states.csv differs");
    assert!(std::fs::read(&mot).unwrap() == std::fs::read(d.join(STATES_MOT)).unwrap(), "states.mot differs");
    // And the special values made it through.
    let t = kinefuse_io::read_csv_table(&csv).unwrap();
    assert!(t.columns.iter().any(|c| c.iter().any(|v| v.is_nan())));
    assert!(t.columns.iter().any(|c| c.iter().any(|v| v.is_infinite())));
    assert!(t.columns.iter().any(|c| bits(c).contains(&(-0.0f64).to_bits())));
}
