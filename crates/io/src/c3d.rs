//! C3D marker files: reading with the maintained `c3dio` crate, writing a minimal float C3D of our own.
//!
//! Only the 3D points are used (analog channels, force plates and events are ignored). Positions are
//! converted to metres from `POINT:UNITS` (`mm`, `cm`, `m`); a point with a negative residual is invalid
//! (occluded) and becomes `NaN`. Frame `i` of the file gets the frame number `first_frame + i` (header word
//! 4) and the time `(first_frame - 1 + i) / rate` s, the convention of OpenSim's TRC export (frame 1 at
//! t = 0).

use std::path::Path;

use c3dio::C3d;

use crate::IoError;
use crate::trc::MarkerTrial;

/// Size of a C3D block, bytes.
const BLOCK_BYTES: usize = 512;

/// Reads the 3D points of a C3D file (any of the Intel, DEC and SGI encodings `c3dio` supports).
///
/// Errors name the file and, for problems found in the header, the byte offset; errors of `c3dio` are
/// passed on by name (e.g. `ParameterNotFound("POINT", "UNITS")`). A malformed file never panics: the
/// header is checked before `c3dio` sees it and a panic inside `c3dio` is caught and reported.
pub fn read_c3d(path: &Path) -> Result<MarkerTrial, IoError> {
    let bytes = std::fs::read(path).map_err(|e| IoError::io(path, "cannot read file", e))?;
    parse_c3d(&bytes, path)
}

/// [`read_c3d`] of bytes already in memory (`path` names them in errors).
pub fn parse_c3d(bytes: &[u8], path: &Path) -> Result<MarkerTrial, IoError> {
    check_blocks(bytes, path)?;
    // c3dio's error type is large; it is rendered inside the closure.
    let parsed = std::panic::catch_unwind(|| C3d::from_bytes(bytes).map_err(|e| format!("{e:?}")));
    let c3d = match parsed {
        Ok(Ok(c3d)) => c3d,
        Ok(Err(e)) => return Err(IoError::format(path, None, format!("c3dio cannot read the file: {e}"))),
        Err(_) => {
            return Err(IoError::format(path, None, "c3dio cannot read the file: it panicked on malformed data"));
        }
    };
    trial_from_c3d(&c3d, path)
}

/// Header checks that `c3dio` does not make (it would index out of bounds or underflow).
fn check_blocks(bytes: &[u8], path: &Path) -> Result<(), IoError> {
    if bytes.len() < 2 * BLOCK_BYTES {
        return Err(IoError::format(
            path,
            None,
            format!(
                "expected a C3D file of at least 2 blocks (1024 bytes: header + parameters), found {} bytes",
                bytes.len()
            ),
        ));
    }
    let parameter_block = usize::from(bytes[0]);
    if bytes[1] != 0x50 || parameter_block < 2 {
        return Err(IoError::format(
            path,
            None,
            format!(
                "byte 0..2: expected a C3D header (parameter block ≥ 2, key 0x50), found {:#04x} {:#04x}",
                bytes[0], bytes[1]
            ),
        ));
    }
    let p = (parameter_block - 1) * BLOCK_BYTES;
    let Some(&processor) = bytes.get(p + 3) else {
        return Err(IoError::format(
            path,
            None,
            format!("byte 0: the parameters start in block {parameter_block}, after the end of the file"),
        ));
    };
    let data_block = match processor {
        0x54 | 0x55 => u16::from_le_bytes([bytes[16], bytes[17]]),
        0x56 => u16::from_be_bytes([bytes[16], bytes[17]]),
        other => {
            return Err(IoError::format(
                path,
                None,
                format!(
                    "byte {}: expected a processor type 0x54 (Intel), 0x55 (DEC) or 0x56 (SGI), found {other:#04x}",
                    p + 3
                ),
            ));
        }
    };
    let data_block = usize::from(data_block);
    if data_block <= parameter_block || (data_block - 1) * BLOCK_BYTES > bytes.len() {
        return Err(IoError::format(
            path,
            None,
            format!(
                "byte 16: data start block {data_block} is not after the parameter block {parameter_block} and \
                 inside the file ({} blocks)",
                bytes.len().div_ceil(BLOCK_BYTES)
            ),
        ));
    }
    Ok(())
}

/// Metres per unit of `POINT:UNITS`.
fn metres_per_unit(units: &str) -> Option<f64> {
    match units.trim().to_ascii_lowercase().as_str() {
        "mm" => Some(1e-3),
        "cm" => Some(1e-2),
        "m" => Some(1.0),
        _ => None,
    }
}

fn trial_from_c3d(c3d: &C3d, path: &Path) -> Result<MarkerTrial, IoError> {
    let points = &c3d.points;
    let units: String = points.units.iter().collect();
    let n_markers = points.points.cols();
    let n_frames = points.points.rows();
    let scale = if n_markers == 0 {
        1.0
    } else {
        metres_per_unit(&units)
            .ok_or_else(|| IoError::value(path, None, "POINT:UNITS", "`mm`, `cm` or `m`", units.trim()))?
    };
    let rate_hz = f64::from(points.frame_rate);
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(IoError::value(
            path,
            None,
            "header frame rate (bytes 20..24)",
            "a positive rate (Hz)",
            &rate_hz.to_string(),
        ));
    }
    let marker_names: Vec<String> = (0..n_markers)
        .map(|k| match points.labels.get(k).map(|s| s.trim()) {
            Some(l) if !l.is_empty() => l.to_string(),
            _ => format!("M{:03}", k + 1),
        })
        .collect();
    let first = u64::from(points.first_frame.max(1));
    let mut trial = MarkerTrial {
        marker_names,
        frame: Vec::with_capacity(n_frames),
        time_s: Vec::with_capacity(n_frames),
        positions_m: Vec::with_capacity(n_frames),
        data_rate_hz: rate_hz,
        source: path.to_path_buf(),
    };
    for i in 0..n_frames {
        let frame = first + i as u64;
        trial.frame.push(frame);
        trial.time_s.push((frame - 1) as f64 / rate_hz);
        let row = (0..n_markers)
            .map(|k| match points.points.get(i, k) {
                Some(p) if p.residual >= 0.0 => p.point.map(|c| f64::from(c) * scale),
                _ => [f64::NAN; 3],
            })
            .collect();
        trial.positions_m.push(row);
    }
    Ok(trial)
}

/// Writes the markers of `trial` as a C3D file: Intel byte order, float points in mm, no analog channels;
/// occluded markers (any `NaN` coordinate) are written as invalid points (residual −1, coordinates 0).
///
/// Parameters written: `POINT:USED, SCALE (−1), RATE, DATA_START, FRAMES, UNITS ("mm"), LABELS,
/// DESCRIPTIONS` and `ANALOG:USED (0), RATE`. Frame numbers start at `trial.frame[0]` (1 when empty).
/// Limits of the format checked (nothing is written): at most 255 markers, 65535 frames, labels of at most
/// 255 ASCII bytes, a positive data rate.
pub fn write_c3d(path: &Path, trial: &MarkerTrial) -> Result<(), IoError> {
    let bytes = c3d_bytes(trial, path)?;
    std::fs::write(path, bytes).map_err(|e| IoError::io(path, "cannot write file", e))
}

/// The bytes [`write_c3d`] writes.
pub fn c3d_bytes(trial: &MarkerTrial, path: &Path) -> Result<Vec<u8>, IoError> {
    let n_markers = trial.marker_names.len();
    let n_frames = trial.positions_m.len();
    let bad = |m: String| IoError::invalid_input(path, m);
    if n_markers == 0 {
        return Err(bad("the trial has no marker".into()));
    }
    if n_markers > 255 {
        return Err(bad(format!("{n_markers} markers: this writer stores at most 255 (one LABELS parameter)")));
    }
    let first_frame = trial.frame.first().copied().unwrap_or(1).max(1);
    let last_frame = first_frame + n_frames.max(1) as u64 - 1;
    let (Ok(first16), Ok(last16), Ok(frames16)) =
        (u16::try_from(first_frame), u16::try_from(last_frame), u16::try_from(n_frames))
    else {
        return Err(bad(format!("frames {first_frame}..{last_frame}: a C3D header holds frame numbers up to 65535")));
    };
    if !(trial.data_rate_hz.is_finite() && trial.data_rate_hz > 0.0) {
        return Err(bad(format!("data rate {} Hz: expected a positive rate", trial.data_rate_hz)));
    }
    let label_len = trial.marker_names.iter().map(String::len).max().unwrap_or(1).max(1);
    if let Some(l) = trial.marker_names.iter().find(|l| !l.is_ascii() || l.len() > 255) {
        return Err(bad(format!("marker label `{l}`: C3D labels are ASCII, at most 255 bytes")));
    }
    if let Some((i, row)) = trial.positions_m.iter().enumerate().find(|(_, r)| r.len() > n_markers) {
        return Err(bad(format!("frame index {i} has {} positions for {n_markers} markers", row.len())));
    }
    let rate = trial.data_rate_hz as f32;

    // Parameter section (starts with block 2).
    let mut par = vec![0x01, 0x50, 0, 0x54];
    group(&mut par, 1, "POINT", "3-D point parameters");
    group(&mut par, 2, "ANALOG", "Analog data parameters");
    param(&mut par, 1, "USED", Data::I16(&[n_markers as i16]), "Number of 3-D points");
    param(&mut par, 1, "SCALE", Data::F32(&[-1.0]), "Negative: floating-point data");
    param(&mut par, 1, "RATE", Data::F32(&[rate]), "3-D frame rate, Hz");
    let data_start_at = par.len() + 1 + 1 + "DATA_START".len() + 2 + 2;
    param(&mut par, 1, "DATA_START", Data::I16(&[0]), "First block of 3-D data");
    param(&mut par, 1, "FRAMES", Data::I16(&[frames16 as i16]), "Number of frames");
    param(&mut par, 1, "UNITS", Data::Chars(&["mm".to_string()], 2), "Units of the coordinates");
    param(&mut par, 1, "LABELS", Data::Chars(&trial.marker_names, label_len), "Marker labels");
    let descriptions = vec![String::new(); n_markers];
    param(&mut par, 1, "DESCRIPTIONS", Data::Chars(&descriptions, 1), "Marker descriptions");
    param(&mut par, 2, "USED", Data::I16(&[0]), "Number of analog channels");
    param(&mut par, 2, "RATE", Data::F32(&[rate]), "Analog sample rate, Hz");
    // A zero record ends the list; the last offset points at it.
    par.extend([0, 0]);
    let blocks = (par.len().div_ceil(BLOCK_BYTES)).max(1);
    par.resize(blocks * BLOCK_BYTES, 0);
    par[2] = u8::try_from(blocks).map_err(|_| bad("the parameter section is longer than 255 blocks".into()))?;
    let data_block = u16::try_from(2 + blocks).map_err(|_| bad("parameter section too long".into()))?;
    par[data_start_at..data_start_at + 2].copy_from_slice(&(data_block as i16).to_le_bytes());

    // Header (block 1).
    let mut head = vec![0u8; BLOCK_BYTES];
    head[0] = 2;
    head[1] = 0x50;
    head[2..4].copy_from_slice(&(n_markers as u16).to_le_bytes());
    head[6..8].copy_from_slice(&first16.to_le_bytes());
    head[8..10].copy_from_slice(&last16.to_le_bytes());
    head[12..16].copy_from_slice(&(-1.0f32).to_le_bytes());
    head[16..18].copy_from_slice(&data_block.to_le_bytes());
    head[20..24].copy_from_slice(&rate.to_le_bytes());

    // Data: per frame, per marker x, y, z (mm) and the residual/camera word.
    let mut out = head;
    out.extend(par);
    for row in &trial.positions_m {
        for k in 0..n_markers {
            let p = row.get(k).copied().unwrap_or([f64::NAN; 3]);
            let (xyz, word) =
                if p.iter().all(|c| c.is_finite()) { (p.map(|c| c * 1e3), 0.0f32) } else { ([0.0; 3], -1.0) };
            for c in xyz {
                out.extend((c as f32).to_le_bytes());
            }
            out.extend(word.to_le_bytes());
        }
    }
    out.resize(out.len().div_ceil(BLOCK_BYTES) * BLOCK_BYTES, 0);
    Ok(out)
}

/// Parameter data of [`param`].
enum Data<'a> {
    I16(&'a [i16]),
    F32(&'a [f32]),
    /// Strings padded with spaces to the given length.
    Chars(&'a [String], usize),
}

fn group(out: &mut Vec<u8>, id: u8, name: &str, description: &str) {
    out.push(name.len() as u8);
    out.push((-(id as i8)) as u8);
    out.extend(name.as_bytes());
    out.extend(((2 + 1 + description.len()) as u16).to_le_bytes());
    out.push(description.len() as u8);
    out.extend(description.as_bytes());
}

fn param(out: &mut Vec<u8>, group_id: u8, name: &str, data: Data<'_>, description: &str) {
    let mut body: Vec<u8> = Vec::new();
    match data {
        Data::I16(v) => {
            body.push(2);
            push_dims(&mut body, &[v.len()]);
            v.iter().for_each(|x| body.extend(x.to_le_bytes()));
        }
        Data::F32(v) => {
            body.push(4);
            push_dims(&mut body, &[v.len()]);
            v.iter().for_each(|x| body.extend(x.to_le_bytes()));
        }
        Data::Chars(strings, len) => {
            body.push((-1i8) as u8);
            push_dims(&mut body, &[len, strings.len()]);
            for s in strings {
                let mut b = s.as_bytes().to_vec();
                b.resize(len, b' ');
                body.extend(b);
            }
        }
    }
    body.push(description.len() as u8);
    body.extend(description.as_bytes());
    out.push(name.len() as u8);
    out.push(group_id);
    out.extend(name.as_bytes());
    out.extend(((2 + body.len()) as u16).to_le_bytes());
    out.extend(body);
}

fn push_dims(body: &mut Vec<u8>, dims: &[usize]) {
    if dims == [1] {
        body.push(0); // a scalar
        return;
    }
    body.push(dims.len() as u8);
    body.extend(dims.iter().map(|&d| d as u8));
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn trial() -> MarkerTrial {
        MarkerTrial {
            marker_names: vec!["RASI".into(), "LONG_MARKER_NAME".into()],
            frame: vec![1, 2, 3],
            time_s: vec![0.0, 0.01, 0.02],
            positions_m: vec![
                vec![[0.1, 0.2, 0.3], [1.5, -0.25, 2.0]],
                vec![[0.11, 0.21, 0.31], [f64::NAN; 3]],
                vec![[0.12, 0.22, 0.32], [1.52, -0.27, 2.02]],
            ],
            data_rate_hz: 100.0,
            source: "t.trc".into(),
        }
    }

    #[test]
    fn written_file_reads_back() {
        let t = trial();
        let bytes = c3d_bytes(&t, Path::new("t.c3d")).unwrap();
        assert_eq!(bytes.len() % 512, 0);
        let back = parse_c3d(&bytes, Path::new("t.c3d")).unwrap();
        assert_eq!(back.marker_names, t.marker_names);
        assert_eq!(back.frame, t.frame);
        assert_eq!(back.data_rate_hz, 100.0);
        for (a, b) in back.time_s.iter().zip(&t.time_s) {
            assert!((a - b).abs() < 1e-12);
        }
        for (ra, rb) in back.positions_m.iter().zip(&t.positions_m) {
            for (pa, pb) in ra.iter().zip(rb) {
                for (a, b) in pa.iter().zip(pb) {
                    assert!(a.is_nan() && b.is_nan() || (a - b).abs() < 1e-6, "{a} vs {b}");
                }
            }
        }
    }

    #[test]
    fn malformed_files_are_errors() {
        let bytes = c3d_bytes(&trial(), Path::new("t.c3d")).unwrap();
        let p = Path::new("bad.c3d");
        let e = parse_c3d(&bytes[..100], p).unwrap_err().to_string();
        assert!(e.starts_with("bad.c3d: expected a C3D file"), "{e}");
        let mut b = bytes.clone();
        b[0] = 0;
        assert!(parse_c3d(&b, p).unwrap_err().to_string().contains("byte 0..2"));
        let mut b = bytes.clone();
        b[512 + 3] = 0x11;
        assert!(parse_c3d(&b, p).unwrap_err().to_string().contains("processor type"));
        let mut b = bytes.clone();
        b[16] = 200;
        assert!(parse_c3d(&b, p).unwrap_err().to_string().contains("byte 16"));
        // Every truncation and many corruptions: errors or a trial, never a panic.
        for cut in (0..bytes.len()).step_by(7) {
            let _ = parse_c3d(&bytes[..cut], p);
        }
        for pos in 0..1100 {
            for v in [0u8, 0x7f, 0xff] {
                let mut b = bytes.clone();
                b[pos] = v;
                let _ = parse_c3d(&b, p);
            }
        }
    }

    #[test]
    fn writer_limits() {
        let mut t = trial();
        t.data_rate_hz = 0.0;
        assert!(c3d_bytes(&t, Path::new("x.c3d")).is_err());
        let mut t = trial();
        t.marker_names[0] = "é".into();
        assert!(c3d_bytes(&t, Path::new("x.c3d")).is_err());
    }
}
