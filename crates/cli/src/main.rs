//! `kinefuse` — joint angles, speeds and torques from IMU signals (and markers, encoders, torque sensors).

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

mod check;
mod convert;
mod decode;
mod launcher;
mod probe;
mod report;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use kinefuse_batch::inputs::Overrides;
use kinefuse_batch::run::EstimateOptions;
use kinefuse_epochs::Window;
use kinefuse_pipeline::config::ServiceKind;
use kinefuse_pipeline::log::LogArgs;

#[derive(Parser)]
#[command(
    name = "kinefuse",
    version,
    about = "Tightly coupled IMU / multibody-dynamics estimation of joint angles, speeds and torques"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    #[command(flatten)]
    log: LogArgs,
}

#[derive(Subcommand)]
enum Command {
    /// Run the IEKF offline on recorded files and write states.csv, states.mot, tau.sto, summary.json.
    Estimate(EstimateArgs),
    /// Estimate each IMU's rotation relative to its segment from the recorded motion (no reference data)
    /// and write a registration file that estimator configs load with `[registration] file`.
    Calibrate(CalibrateArgs),
    /// Check a config (estimator or pipeline) against its model and data before a session: names, sample
    /// rates, units and sign conventions; prints each problem with its symptom in the estimates and exits
    /// non-zero when there are errors.
    Check(check::CheckArgs),
    /// Print a model summary (URDF or .osim) and a short dynamics check (forward then inverse dynamics).
    Model(ModelArgs),
    /// Run a pipeline: start its services (acquisition, mocap ingestion, estimator, recorder) as processes.
    Run(RunArgs),
    /// Run one pipeline service in this process (what `kinefuse run` starts when the separate service
    /// binaries are not installed beside `kinefuse`).
    Service(ServiceArgs),
    /// Print the samples of a pipeline topic as they arrive (an extra subscriber; changes nothing for the
    /// others).
    Echo(EchoArgs),
    /// List the live iceoryx2 services of a pipeline (or of every pipeline with --all).
    Topics(TopicsArgs),
    /// One-way latency and loss of a pipeline's transport on `<prefix>/probe` (scripts/two_hosts.sh).
    #[command(hide = true)]
    LinkProbe(LinkProbeArgs),
    /// Serve a live page of a running (live-mode) pipeline on 127.0.0.1: rolling joint-angle and torque
    /// plots, a 3-D stick figure of the estimated pose, status flags, rate and latency (loopback only, no
    /// authentication).
    View(kinefuse_viewer::ViewArgs),
    /// Write the HTML report of a run folder (plots of q, q̇, τ with ±2σ and the reference, innovations,
    /// NIS, status flags, RMSD); or tabulate the RMSDs of several runs (their summary.json files) as a
    /// Markdown table.
    Report(report::ReportArgs),
    /// Decode a raw sensor capture (Xbus, VectorNav, text lines, candump log) to CSV on stdout.
    Decode(decode::DecodeArgs),
    /// Convert a recording: C3D → TRC, TRC → TRC (`--units`), TRC → C3D, Xsens MT Manager .txt or OpenSense
    /// gyro .sto → wide IMU CSV (chosen by the two file extensions).
    Convert(convert::ConvertArgs),
}

#[derive(Args)]
struct CalibrateArgs {
    /// Estimator config (TOML); its `[registration]` section sets the prior (sigma0-deg) and subset.
    #[arg(long)]
    config: PathBuf,
    /// IMU recording (as for `estimate`).
    #[arg(long)]
    imu: Option<PathBuf>,
    /// Marker trajectories (TRC), if the config uses markers.
    #[arg(long)]
    markers: Option<PathBuf>,
    /// Encoder / torque-sensor table, if the config uses encoders.
    #[arg(long)]
    encoders: Option<PathBuf>,
    /// Do not estimate the marker / encoder clock offsets (keep the config's and its file's).
    #[arg(long)]
    no_time_offset: bool,
    /// Largest clock offset searched, s.
    #[arg(long, default_value_t = 0.1)]
    max_time_offset: f64,
    /// Optional reference, only to print how well each pass tracks it (never used to estimate).
    #[arg(long)]
    truth: Vec<PathBuf>,
    /// First measurement time, s.
    #[arg(long)]
    start: Option<f64>,
    /// Last measurement time, s.
    #[arg(long)]
    end: Option<f64>,
    /// Filter passes, each starting from the previous pass's registration.
    #[arg(long, default_value_t = 2)]
    passes: usize,
    /// Output registration file.
    #[arg(long, default_value = "registration.toml")]
    out: PathBuf,
}

#[derive(Args)]
struct RunArgs {
    /// Pipeline config (TOML), e.g. config/pipeline/pendulum-replay.toml.
    pipeline: PathBuf,
    /// Output folder of the recorder (log and states.csv); overrides [recorder] out.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Start only this host's services of a pipeline split across hosts (`[hosts.<name>]`) plus the tunnel
    /// to the other hosts; without it the whole pipeline runs here.
    #[arg(long)]
    host: Option<String>,
}

/// `kinefuse service <name> <its arguments>`: each service's own front-end (`Args` and `main_with` of its
/// library, exactly what its `kinefuse-<name>` binary runs), so both print the same lines.
#[derive(Args)]
struct ServiceArgs {
    #[command(subcommand)]
    name: ServiceName,
}

#[derive(Subcommand)]
enum ServiceName {
    /// kinefuse-imu-acquisition (`kinefuse service imu-acquisition --help`: its arguments).
    #[command(disable_help_flag = true, disable_version_flag = true)]
    ImuAcquisition(Forwarded),
    /// kinefuse-mocap-ingest (`kinefuse service mocap-ingest --help`: its arguments).
    #[command(disable_help_flag = true, disable_version_flag = true)]
    MocapIngest(Forwarded),
    /// kinefuse-estimator (`kinefuse service estimator --help`: its arguments).
    #[command(disable_help_flag = true, disable_version_flag = true)]
    Estimator(Forwarded),
    /// kinefuse-recorder (`kinefuse service recorder --help`: its arguments).
    #[command(disable_help_flag = true, disable_version_flag = true)]
    Recorder(Forwarded),
    /// kinefuse-viewer, the same as `kinefuse view` (`kinefuse service viewer --help`: its arguments).
    #[command(disable_help_flag = true, disable_version_flag = true)]
    Viewer(Forwarded),
    /// kinefuse-tunnel (`kinefuse service tunnel --help`: its arguments).
    #[command(disable_help_flag = true, disable_version_flag = true)]
    Tunnel(Forwarded),
}

/// The service's arguments, parsed by the service's own `Args` (its `--help`, `--version` and errors too).
#[derive(Args)]
struct Forwarded {
    /// The arguments of the service binary.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, value_name = "ARGS")]
    args: Vec<String>,
}

#[derive(Args)]
struct EchoArgs {
    /// Topic: imu, mocap, joints, estimate or events.
    topic: String,
    /// Pipeline config (for its prefix and mode).
    #[arg(long)]
    pipeline: PathBuf,
    /// Stop after this many samples.
    #[arg(long, short = 'n')]
    count: Option<usize>,
}

#[derive(Args)]
struct TopicsArgs {
    /// Pipeline config (for its prefix); without it, every service whose name starts with `kinefuse`.
    #[arg(long)]
    pipeline: Option<PathBuf>,
}

#[derive(Args)]
struct EstimateArgs {
    /// Estimator config (TOML); data paths inside it resolve relative to it.
    #[arg(long)]
    config: PathBuf,
    /// IMU recording: wide CSV (`time_s, <imu>_gx … _az`) or an OpenSense `*gyro*.sto` (its `*accel*.sto` beside it).
    #[arg(long)]
    imu: Option<PathBuf>,
    /// Marker trajectories (TRC).
    #[arg(long)]
    markers: Option<PathBuf>,
    /// Encoders / joint-torque CSV.
    #[arg(long)]
    encoders: Option<PathBuf>,
    /// Reference file(s) for RMSD (`.csv`, `.mot`, `.sto`); repeat for several (e.g. ik.mot and id.sto).
    #[arg(long)]
    truth: Vec<PathBuf>,
    /// Take q0 from the first reference sample.
    #[arg(long)]
    init_from_truth: bool,
    /// Smooth the estimates offline (Rauch–Tung–Striebel pass over the filter's stored linearisations;
    /// memory 2·N² doubles per step). states.csv then holds the smoothed estimates; summary.json keeps the
    /// filter's RMSD beside them.
    #[arg(long)]
    smooth: bool,
    /// Apply the tightened zero-torque prior from this time (s) on.
    #[arg(long, value_name = "S")]
    zero_torque_from: Option<f64>,
    /// First measurement time used (s), overriding the config.
    #[arg(long, value_name = "S")]
    start: Option<f64>,
    /// Last measurement time used (s), overriding the config.
    #[arg(long, value_name = "S")]
    end: Option<f64>,
    /// Jacobians, overriding the config's `[filter]`: `exact` (analytic derivatives) or `numeric`
    /// (central differences, the reference path).
    #[arg(long, value_enum)]
    jacobian: Option<JacobianArg>,
    /// Output folder (created).
    #[arg(long)]
    out: PathBuf,
    /// Also write innovations.csv: per step and sensor the prior innovation, its σ and the block NIS.
    #[arg(long)]
    innovations: bool,
    /// Also write report.html beside states.csv (implies --innovations; see `kinefuse report`).
    #[arg(long)]
    report: bool,
}

/// `--jacobian`.
#[derive(Clone, Copy, clap::ValueEnum)]
enum JacobianArg {
    Exact,
    Numeric,
}

#[derive(Args)]
struct ModelArgs {
    /// URDF file, or OpenSim model (`.osim`, by extension).
    model: PathBuf,
    /// Gravity in the world frame, m/s² [default: 0,0,-9.81 for a URDF, which cannot store it; the model's
    /// own for an .osim].
    #[arg(long, value_name = "GX,GY,GZ", allow_hyphen_values = true, value_parser = parse_vec3)]
    gravity: Option<[f64; 3]>,
}

fn parse_vec3(s: &str) -> std::result::Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|e| format!("'{x}': {e}")))
        .collect::<std::result::Result<_, _>>()?;
    <[f64; 3]>::try_from(v).map_err(|v| format!("expected three comma-separated numbers, got {}", v.len()))
}

/// `quiet` (`-q`): no progress bar, summary or table.
fn estimate(a: &EstimateArgs, quiet: bool) -> Result<()> {
    let opts = EstimateOptions {
        overrides: Overrides {
            imu: a.imu.clone(),
            markers: a.markers.clone(),
            encoders: a.encoders.clone(),
            truth: a.truth.clone(),
        },
        init_from_truth: a.init_from_truth,
        zero_torque_from_s: a.zero_torque_from,
        window: Window { start_s: a.start, end_s: a.end },
        smooth: a.smooth,
        innovations: a.innovations || a.report,
    };
    let show = !quiet && std::io::stderr().is_terminal();
    let bar = indicatif::ProgressBar::hidden();
    if show {
        bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} estimating [{bar:40}] {pos}/{len} steps ({per_sec}, eta {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
    }
    let mut progress = |done: usize, total: usize| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    };
    let mut config =
        kinefuse_config::load(&a.config).with_context(|| format!("estimate with {}", a.config.display()))?;
    if let Some(j) = a.jacobian {
        use kinefuse_config::{JacobianName, MeasurementJacobianName, ProcessJacobianName};
        config.filter.jacobian = Some(match j {
            JacobianArg::Exact => JacobianName::Exact,
            JacobianArg::Numeric => JacobianName::Numeric,
        });
        config.filter.process_jacobian = ProcessJacobianName::default();
        config.filter.measurement_jacobian = MeasurementJacobianName::default();
    }
    let outcome = kinefuse_batch::run::estimate_config(config, &opts, &mut progress)
        .with_context(|| format!("estimate with {}", a.config.display()))?;
    bar.finish_and_clear();
    let s = kinefuse_batch::output::write(&a.out, &outcome).with_context(|| format!("writing {}", a.out.display()))?;
    let page = if a.report {
        Some(report::write_beside(&a.out, &outcome.reference, &outcome.built.joint_names)?)
    } else {
        None
    };
    for w in &s.warnings {
        tracing::warn!("{w}");
    }
    if !quiet {
        println!(
            "{} steps over {:.2} s in {:.2} s wall ({:.1}x real time, {:.0} µs/step) -> {}",
            s.steps,
            s.duration_s,
            s.wall_time_s,
            s.real_time_factor,
            s.mean_step_us,
            a.out.join("states.csv").display()
        );
        if !s.rmsd.is_empty() {
            println!("{:<16} {:>14} {:>14}", "joint", "RMSD q", "RMSD tau");
            let f = |v: Option<f64>, unit: &str| v.map_or("-".to_string(), |v| format!("{v:.3} {unit}"));
            for j in &s.rmsd {
                println!("{:<16} {:>14} {:>14}", j.joint, f(j.q_deg, j.q_unit), f(j.tau_nm, j.tau_unit));
            }
        }
        if let Some(t) = s.zero_torque_tightened_from_s {
            println!("zero-torque prior tightened from t = {t:.4} s");
        }
        if let Some(p) = page {
            println!("report: {}", p.display());
        }
    }
    Ok(())
}

fn model(a: &ModelArgs) -> Result<()> {
    use kinefuse_model::*;
    let is_osim = a.model.extension().is_some_and(|e| e.eq_ignore_ascii_case("osim"));
    let m = if is_osim { load_osim(&a.model) } else { load_urdf(&a.model) }
        .with_context(|| format!("loading {}", a.model.display()))?;
    let m = match a.gravity {
        Some(g) => m.with_gravity(Vec3::new(g[0], g[1], g[2])),
        None => m,
    };
    print!("{}", m.summary());
    for w in &m.warnings {
        println!("  warning: {w}");
    }
    let mut d = Data::new(&m);
    let q: Vec<f64> = (0..m.nq).map(|i| 0.1 * (i as f64 + 1.0)).collect();
    let qd: Vec<f64> = (0..m.nv).map(|i| 0.2 - 0.05 * i as f64).collect();
    let tau = generalized_gravity(&m, &mut d, &q)?.clone();
    let qdd = aba(&m, &mut d, &q, &qd, tau.as_slice())?.clone();
    let back = rnea(&m, &mut d, &q, &qd, qdd.as_slice())?.clone();
    println!("dynamics check at q = {q:?} rad, qd = {qd:?} rad/s, tau = g(q):");
    println!("  qdd = aba(q, qd, g(q)) = {:?} rad/s^2", qdd.as_slice());
    println!("  |rnea(q, qd, qdd) - tau| = {:.2e} N m", (back - tau).amax());
    Ok(())
}

fn run_pipeline(a: &RunArgs) -> Result<()> {
    let out = launcher::run(&a.pipeline, a.out.as_deref(), a.host.as_deref())?;
    if let Some(dir) = out {
        println!("pipeline finished; recorded estimates in {}", dir.join("states.csv").display());
        let rows = launcher::rmsd_of_recording(&a.pipeline, &dir)?;
        if rows.iter().any(|(_, q, t)| q.is_some() || t.is_some()) {
            println!("{:<16} {:>12} {:>12}", "joint", "RMSD q [deg]", "RMSD tau [N m]");
            let f = |v: &Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
            for (j, q, t) in &rows {
                println!("{j:<16} {:>12} {:>12}", f(q), f(t));
            }
        }
    }
    Ok(())
}

/// `kinefuse service <name> …`: the arguments after the name parsed by the service's `Args` as if they were
/// its binary's (`-v`/`-q` given to `kinefuse` itself are passed on), then its `main_with`.
fn service(a: &ServiceArgs, log: LogArgs) -> ExitCode {
    fn parse<A: Parser>(binary: &str, f: &Forwarded, log: LogArgs) -> A {
        A::parse_from(std::iter::once(binary.to_string()).chain(f.args.iter().cloned()).chain(log.to_args()))
    }
    match &a.name {
        ServiceName::ImuAcquisition(f) => {
            kinefuse_imu_acquisition::main_with(parse(ServiceKind::ImuAcquisition.binary(), f, log))
        }
        ServiceName::MocapIngest(f) => {
            kinefuse_mocap_ingest::main_with(parse(ServiceKind::MocapIngest.binary(), f, log))
        }
        ServiceName::Estimator(f) => {
            kinefuse_estimator_service::main_with(parse(ServiceKind::Estimator.binary(), f, log))
        }
        ServiceName::Recorder(f) => kinefuse_recorder::main_with(parse(ServiceKind::Recorder.binary(), f, log)),
        ServiceName::Viewer(f) => kinefuse_viewer::main_with(parse("kinefuse-viewer", f, log)),
        ServiceName::Tunnel(f) => kinefuse_tunnel::main_with(parse(ServiceKind::Tunnel.binary(), f, log)),
    }
}

#[derive(Args)]
struct LinkProbeArgs {
    /// `send` or `receive`.
    #[arg(value_parser = ["send", "receive"])]
    role: String,
    /// Pipeline config (for its prefix and mode).
    #[arg(long)]
    pipeline: PathBuf,
    /// Samples per second (send).
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Measured samples (after a second of warm-up).
    #[arg(long, default_value_t = 3000)]
    count: u64,
    /// The receiver gives up after this long without a sample, s.
    #[arg(long, default_value_t = 5.0)]
    timeout_s: f64,
}

fn link_probe(a: &LinkProbeArgs) -> Result<()> {
    let cfg = kinefuse_pipeline::config::PipelineConfig::load(&a.pipeline)?;
    if a.role == "send" {
        probe::send(&cfg, a.rate, a.count)
    } else {
        probe::receive(&cfg, a.count, std::time::Duration::from_secs_f64(a.timeout_s.clamp(0.1, 3600.0)))
    }
}

fn echo(a: &EchoArgs) -> Result<()> {
    let cfg = kinefuse_pipeline::config::PipelineConfig::load(&a.pipeline)?;
    let mut out = std::io::stdout().lock();
    kinefuse_recorder::echo_with_buffer(&cfg.prefix, cfg.mode, cfg.buffer, &a.topic, a.count, &mut out, &|| false)?;
    Ok(())
}

fn topics(a: &TopicsArgs) -> Result<()> {
    let prefix = match &a.pipeline {
        Some(p) => kinefuse_pipeline::config::PipelineConfig::load(p)?.prefix,
        None => "kinefuse".to_string(),
    };
    let list = kinefuse_pipeline::bus::list_services(&prefix)?;
    if list.is_empty() {
        println!("no live services under '{prefix}'");
    }
    for s in list {
        println!("{:<48} {}", s.name, s.pattern);
    }
    Ok(())
}

fn calibrate(a: &CalibrateArgs) -> Result<()> {
    use kinefuse_batch::calibrate::{CalibrateOptions, write_registration};
    let config = kinefuse_config::load(&a.config)?;
    let opts = CalibrateOptions {
        estimate: EstimateOptions {
            overrides: Overrides {
                imu: a.imu.clone(),
                markers: a.markers.clone(),
                encoders: a.encoders.clone(),
                truth: a.truth.clone(),
            },
            window: Window { start_s: a.start, end_s: a.end },
            ..EstimateOptions::default()
        },
        passes: a.passes,
        time_offset: (!a.no_time_offset).then(|| kinefuse_batch::timing::LagSearch {
            max_s: a.max_time_offset,
            ..kinefuse_batch::timing::LagSearch::default()
        }),
    };
    let scratch = std::env::temp_dir().join(format!("kinefuse-calibrate-{}", std::process::id()));
    let cal = kinefuse_batch::calibrate::calibrate(&config, &opts, &scratch, &mut |_, _, _| {})
        .with_context(|| format!("calibrate with {}", a.config.display()));
    let _ = std::fs::remove_dir_all(&scratch);
    let cal = cal?;
    for w in &cal.warnings {
        tracing::warn!("{w}");
    }
    for s in &cal.time_offsets_from_config {
        println!("time offset of the {s} stream: set in the config, not estimated");
    }
    for (stream, o) in &cal.time_offsets {
        match (o.offset_s, o.sigma_s) {
            (Some(v), Some(sd)) => {
                println!("time offset of the {stream} stream: {:+.2} ms ± {:.2} ms", v * 1e3, sd * 1e3);
            }
            (Some(v), None) => println!("time offset of the {stream} stream: {:+.2} ms (one IMU)", v * 1e3),
            (None, _) => println!("time offset of the {stream} stream: not determined"),
        }
        for l in &o.per_imu {
            println!(
                "  {:<16} {:+7.2} ms  (correlation {:.4}, {} samples)",
                l.imu,
                l.lag_s * 1e3,
                l.correlation,
                l.samples
            );
        }
        for (imu, why) in &o.skipped {
            println!("  {imu:<16} not used: {why}");
        }
    }
    let passes = cal.passes;
    for (k, p) in passes.iter().enumerate() {
        let score = p
            .max_q_rmsd_deg
            .map(|v| format!(" (worst joint RMSD vs the given reference: {v:.2}°)"))
            .unwrap_or_default();
        println!("pass {}{score}", k + 1);
    }
    let Some(last) = passes.last() else { anyhow::bail!("no calibration pass ran") };
    println!("{:<16} {:>9}  {:>30}  {:>24}", "imu", "angle °", "rotation vector δ (°)", "1σ (°)");
    for e in &last.registration.imus {
        let d = e.rotation_vector_rad.map(f64::to_degrees);
        println!(
            "{:<16} {:>9.2}  {:>9.2} {:>9.2} {:>9.2}   {:>7.2} {:>7.2} {:>7.2}",
            e.name, e.angle_deg, d[0], d[1], d[2], e.sigma_deg[0], e.sigma_deg[1], e.sigma_deg[2]
        );
    }
    if last.registration.imus.iter().any(|e| e.lever_arm_m.is_some()) {
        println!("{:<16} {:>30}  {:>24}", "imu", "lever arm (mm, URDF IMU axes)", "1σ (mm)");
        for e in &last.registration.imus {
            let Some(l) = e.lever_arm_m else { continue };
            let sd = e
                .lever_arm_sigma_m
                .map_or_else(String::new, |s| format!("{:>7.1} {:>7.1} {:>7.1}", s[0] * 1e3, s[1] * 1e3, s[2] * 1e3));
            println!("{:<16} {:>9.1} {:>9.1} {:>9.1}    {sd}", e.name, l[0] * 1e3, l[1] * 1e3, l[2] * 1e3);
        }
    }
    if let Some(t) = &last.registration.base_tilt {
        let r = t.rotation_vector_rad.map(f64::to_degrees);
        println!(
            "{:<16} {:>9.2}  {:>9.2} {:>9.2} {:>9.2}   {:>7.2} {:>7.2}   (gravity direction, world frame)",
            "base tilt", t.angle_deg, r[0], r[1], r[2], t.sigma_deg[0], t.sigma_deg[1]
        );
    }
    if let Some(parent) = a.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    }
    write_registration(&a.out, &last.registration)?;
    println!("wrote {} (load it with [registration] file = \"…\")", a.out.display());
    Ok(())
}

/// Output piped into a reader that stops early (`kinefuse model … | head`): `println!` panics on the closed
/// pipe; end quietly instead, as Unix tools do.
fn quiet_on_broken_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let msg =
            payload.downcast_ref::<String>().map(String::as_str).or_else(|| payload.downcast_ref::<&str>().copied());
        if msg.is_some_and(|m| m.contains("failed printing to stdout") && m.contains("Broken pipe")) {
            std::process::exit(0);
        }
        default(info);
    }));
}

fn main() -> ExitCode {
    quiet_on_broken_pipe();
    let cli = Cli::parse();
    if let Command::Service(a) = &cli.command {
        return service(a, cli.log);
    }
    match log_name(&cli.command) {
        (name, true) => kinefuse_pipeline::log::init_service(&name, cli.log),
        (name, false) => kinefuse_pipeline::log::init(&name, cli.log),
    }
    let r = match &cli.command {
        Command::Estimate(a) => estimate(a, cli.log.quiet),
        Command::Calibrate(a) => calibrate(a),
        Command::Check(a) => check::run(a, cli.log.quiet),
        Command::Model(a) => model(a),
        Command::Report(a) => report::run(a),
        Command::Convert(a) => convert::run(a).map(|summary| println!("{summary}")),
        Command::Run(a) => run_pipeline(a),
        // Returned above (the service sets up its own logging).
        Command::Service(_) => Ok(()),
        Command::Echo(a) => echo(a),
        Command::Topics(a) => topics(a),
        Command::LinkProbe(a) => link_probe(a),
        Command::View(a) => kinefuse_viewer::serve(a),
        Command::Decode(a) => decode::run(a),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::FAILURE
        }
    }
}

/// The name on the diagnostic lines, and whether it is a live process whose lines carry its pid (echo,
/// the viewer as `kinefuse-viewer`; `kinefuse service <name>` logs as its service binary, see [`service`]);
/// the launcher's own lines are `kinefuse run: …`.
fn log_name(c: &Command) -> (String, bool) {
    match c {
        Command::Run(_) => ("kinefuse run".into(), false),
        Command::Echo(_) => ("kinefuse echo".into(), true),
        Command::View(_) => ("kinefuse-viewer".into(), true),
        _ => ("kinefuse".into(), false),
    }
}
