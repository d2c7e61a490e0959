//! `kinefuse decode`: decode a raw sensor capture into CSV (`time_s,sensor,gx,gy,gz,ax,ay,az`, SI units).

use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufReader, Write};
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use kinefuse_protocols::can::CanRecord;
use kinefuse_protocols::can::dbc::DbcDecoder;
use kinefuse_protocols::can::source::{CanSource, CanSourceError, CandumpReplay};
use kinefuse_protocols::can::xsens::{CanImuMapping, CanSample, XSENS_MTI_DBC, XsensCanAssembler};
use kinefuse_protocols::clock::DeviceClock;
use kinefuse_protocols::text::{TextConfig, TextDecoder};
use kinefuse_protocols::vectornav::VnDecoder;
use kinefuse_protocols::xbus::XbusDecoder;
use kinefuse_protocols::{DecodeStats, ImuFrame};

/// Wire protocol of the capture.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Protocol {
    /// Xsens Xbus (MTData2) bytes as received from the serial port.
    Xbus,
    /// VectorNav binary output bytes.
    Vectornav,
    /// Text lines (default: i2cdevlib MPU6050 raw `a/g:` lines; see --config).
    Text,
    /// A candump log (`candump -l`), decoded with a DBC (default: the shipped Xsens MTi mapping).
    Candump,
}

#[derive(Args)]
pub struct DecodeArgs {
    /// Protocol of the capture.
    #[arg(long, value_enum)]
    protocol: Protocol,
    /// DBC file for --protocol candump (default: config/can/xsens-mti.dbc, built in).
    #[arg(long)]
    dbc: Option<PathBuf>,
    /// TOML options: columns/scales for text (see docs/sensors.md), signal names for candump.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The capture file (raw bytes, or a candump log).
    capture: PathBuf,
}

fn read_text(p: &PathBuf, what: &str) -> Result<String> {
    std::fs::read_to_string(p).with_context(|| format!("reading {what} {}", p.display()))
}

fn cell(out: &mut String, v: Option<f64>) {
    out.push(',');
    if let Some(v) = v {
        out.push_str(&v.to_string());
    }
}

/// Writes CSV rows; a device clock per sensor unwraps its wrapping timestamps.
struct Csv<W: Write> {
    out: W,
    clocks: BTreeMap<u32, DeviceClock>,
    line: String,
}

impl<W: Write> Csv<W> {
    fn new(mut out: W) -> Result<Self> {
        writeln!(out, "time_s,sensor,gx,gy,gz,ax,ay,az").context("writing to stdout")?;
        Ok(Self { out, clocks: BTreeMap::new(), line: String::new() })
    }

    fn row(&mut self, f: &ImuFrame, fallback_time_s: Option<f64>) -> Result<()> {
        let clock = self.clocks.entry(f.sensor).or_default();
        let t = f.device_time.map(|t| clock.device_ns(t) as f64 * 1e-9).or(fallback_time_s);
        self.line.clear();
        if let Some(t) = t {
            self.line.push_str(&t.to_string());
        }
        self.line.push(',');
        self.line.push_str(&f.sensor.to_string());
        for i in 0..3 {
            cell(&mut self.line, f.gyro_radps.map(|g| g[i]));
        }
        for i in 0..3 {
            cell(&mut self.line, f.specific_force_mps2.map(|a| a[i]));
        }
        writeln!(self.out, "{}", self.line).context("writing to stdout")
    }
}

/// Runs the subcommand.
pub fn run(a: &DecodeArgs) -> Result<()> {
    let stdout = std::io::stdout().lock();
    let mut csv = Csv::new(std::io::BufWriter::new(stdout))?;
    let (stats, note) = match a.protocol {
        Protocol::Candump => candump(a, &mut csv)?,
        p => {
            if a.dbc.is_some() {
                bail!("--dbc only applies to --protocol candump");
            }
            let bytes =
                std::fs::read(&a.capture).with_context(|| format!("reading capture {}", a.capture.display()))?;
            bytes_protocol(p, a, &bytes, &mut csv)?
        }
    };
    csv.out.flush().context("writing to stdout")?;
    tracing::info!("{stats}");
    if let Some(n) = note {
        tracing::warn!("last problem: {n}");
    }
    Ok(())
}

fn bytes_protocol<W: Write>(
    p: Protocol,
    a: &DecodeArgs,
    bytes: &[u8],
    csv: &mut Csv<W>,
) -> Result<(DecodeStats, Option<String>)> {
    match p {
        Protocol::Xbus | Protocol::Vectornav if a.config.is_some() => {
            bail!("--config only applies to --protocol text or candump")
        }
        Protocol::Xbus => {
            let mut d = XbusDecoder::new(0);
            feed(&mut d, bytes, XbusDecoder::push, XbusDecoder::finish, csv)?;
            Ok((d.stats(), None))
        }
        Protocol::Vectornav => {
            let mut d = VnDecoder::new(0);
            feed(&mut d, bytes, VnDecoder::push, VnDecoder::finish, csv)?;
            Ok((d.stats(), None))
        }
        Protocol::Text => {
            let cfg = match &a.config {
                Some(p) => TextConfig::from_toml(&read_text(p, "text config")?)
                    .with_context(|| format!("parsing {}", p.display()))?,
                None => TextConfig::default(),
            };
            let mut d = TextDecoder::new(cfg);
            feed(&mut d, bytes, TextDecoder::push, TextDecoder::finish, csv)?;
            Ok((d.stats(), d.last_error().map(ToString::to_string)))
        }
        Protocol::Candump => unreachable!("handled by candump()"),
    }
}

/// Feeds `bytes` to a byte-stream decoder in 4 KiB pieces, as a stream would arrive, writing each frame as
/// soon as it is decoded, then finishes the decoder and writes the frames that completes.
fn feed<D: Iterator<Item = ImuFrame>, W: Write>(
    d: &mut D,
    bytes: &[u8],
    push: fn(&mut D, &[u8]),
    finish: fn(&mut D),
    csv: &mut Csv<W>,
) -> Result<()> {
    const CHUNK: usize = 4096;
    for c in bytes.chunks(CHUNK) {
        push(d, c);
        for f in d.by_ref() {
            csv.row(&f, None)?;
        }
    }
    finish(d);
    for f in d.by_ref() {
        csv.row(&f, None)?;
    }
    Ok(())
}

fn candump<W: Write>(a: &DecodeArgs, csv: &mut Csv<W>) -> Result<(DecodeStats, Option<String>)> {
    let dbc_text = match &a.dbc {
        Some(p) => read_text(p, "DBC")?,
        None => XSENS_MTI_DBC.to_string(),
    };
    let dbc = DbcDecoder::parse(&dbc_text).with_context(|| match &a.dbc {
        Some(p) => format!("parsing DBC {}", p.display()),
        None => "parsing the built-in Xsens DBC".to_string(),
    })?;
    let mapping = match &a.config {
        Some(p) => CanImuMapping::from_toml(&read_text(p, "CAN mapping config")?)
            .with_context(|| format!("parsing {}", p.display()))?,
        None => CanImuMapping::default(),
    };
    let bases = node_bases(&candump_ids(a)?, &dbc, &mapping);
    let mut nodes = Nodes::new(&bases, &dbc, &mapping);
    let mut src = CandumpReplay::new(BufReader::new(open_capture(a)?));
    let mut bad_lines = 0u64;
    let mut note = None;
    let emit = |csv: &mut Csv<W>, s: CanSample| csv.row(&s.frame, Some(s.host_time_us as f64 * 1e-6));
    while let Some(r) = src.next_record() {
        let rec: CanRecord = match r {
            Ok(rec) => rec,
            Err(CanSourceError::Parse(e)) => {
                bad_lines += 1;
                note = Some(e.to_string());
                continue;
            }
            Err(e) => return Err(e).with_context(|| format!("reading capture {}", a.capture.display())),
        };
        if let Some(s) = nodes.push(rec) {
            emit(csv, s)?;
        }
    }
    for s in nodes.finish() {
        emit(csv, s)?;
    }
    let mut stats = nodes.stats();
    stats.malformed += bad_lines;
    Ok((stats, note.or_else(|| nodes.last_error())))
}

fn open_capture(a: &DecodeArgs) -> Result<std::fs::File> {
    std::fs::File::open(&a.capture).with_context(|| format!("reading capture {}", a.capture.display()))
}

/// The standard CAN ids of the log (a first pass; unreadable lines are counted in the second).
fn candump_ids(a: &DecodeArgs) -> Result<BTreeSet<u32>> {
    let mut src = CandumpReplay::new(BufReader::new(open_capture(a)?));
    let mut ids = BTreeSet::new();
    while let Some(r) = src.next_record() {
        match r {
            Ok(rec) if !rec.frame.extended => {
                ids.insert(rec.frame.id);
            }
            Ok(_) | Err(CanSourceError::Parse(_)) => {}
            Err(e) => return Err(e).with_context(|| format!("reading capture {}", a.capture.display())),
        }
    }
    Ok(ids)
}

/// The id bases of the devices in a log: `b` such that `b + sample-start-id` occurs and so does `b + m` for a
/// DBC message `m` carrying the gyroscope or accelerometer signals (the Xsens default: 0x000, 0x100, …). At
/// least base 0 (one device on the DBC's own ids).
fn node_bases(ids: &BTreeSet<u32>, dbc: &DbcDecoder, m: &CanImuMapping) -> Vec<u32> {
    let inertial = |id: u32| {
        dbc.message(id, false)
            .is_some_and(|msg| msg.signals.iter().any(|s| s.name == m.gyro[0] || s.name == m.accel[0]))
    };
    let is_node = |b: u32| ids.iter().any(|&j| j.checked_sub(b).is_some_and(inertial));
    let bases: Vec<u32> =
        ids.iter().filter_map(|&i| i.checked_sub(m.sample_start_id)).filter(|&b| is_node(b)).collect();
    if bases.is_empty() { vec![0] } else { bases }
}

/// One assembler per device; a frame belongs to the device with the largest base not above its id (as in
/// the imu-acquisition service) and is decoded at its id minus that base; `sensor` is the device's index.
struct Nodes {
    bases: Vec<u32>,
    asm: Vec<XsensCanAssembler>,
}

impl Nodes {
    fn new(bases: &[u32], dbc: &DbcDecoder, mapping: &CanImuMapping) -> Self {
        let asm = (0..bases.len())
            .map(|i| XsensCanAssembler::new(dbc.clone(), CanImuMapping { sensor: i as u32, ..mapping.clone() }))
            .collect();
        Self { bases: bases.to_vec(), asm }
    }

    fn push(&mut self, mut rec: CanRecord) -> Option<CanSample> {
        let k = self.bases.iter().rposition(|&b| b <= rec.frame.id || rec.frame.extended).unwrap_or(0);
        if !rec.frame.extended {
            rec.frame.id = rec.frame.id.saturating_sub(self.bases[k]);
        }
        self.asm[k].push(&rec)
    }

    fn finish(&mut self) -> Vec<CanSample> {
        self.asm.iter_mut().filter_map(XsensCanAssembler::finish).collect()
    }

    fn stats(&self) -> DecodeStats {
        let mut total = DecodeStats::default();
        for a in &self.asm {
            total.merge(&a.stats());
        }
        total
    }

    fn last_error(&self) -> Option<String> {
        self.asm.iter().rev().find_map(|a| a.last_error().map(str::to_string))
    }
}
