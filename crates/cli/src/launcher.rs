//! `kinefuse run <pipeline.toml>`: starts the configured services as child processes, supervises them and
//! summarises the recorded estimates.
//!
//! * **Signals.** The launcher traps SIGINT/SIGTERM itself. On one it forwards SIGTERM to every child (each
//!   service treats it as a clean stop: producers send END_OF_STREAM, the recorder closes its files), waits
//!   up to the largest `stop-timeout-s`, then SIGKILLs what is left, cleans up dead iceoryx2 nodes and
//!   exits non-zero.
//! * **Restarts.** `[services.<name>] restart = "on-failure"`: a child that exits non-zero or dies by a
//!   signal is restarted after `backoff-s · 2^(n−1)` (at most `backoff-max-s`), at most `max-restarts`
//!   times. Before a restart the stale iceoryx2 resources of dead nodes are removed. A restarted child gets
//!   `KINEFUSE_RESTART_COUNT` = n, the estimator resumes its filter from `KINEFUSE_CHECKPOINT_FILE` (in the
//!   run folder), and paced replays resume their clock from `KINEFUSE_RESUME_FILE`
//!   instead of starting over. Every exit and restart is reported on stderr.
//! * **Failures.** A failure that is not restarted (policy `never`, or restarts exhausted) stops the other
//!   services cleanly (as for a signal) and `kinefuse run` exits non-zero naming the service.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use iceoryx2_bb_posix::process::{Process, ProcessId};
use iceoryx2_bb_posix::signal::{Signal, SignalHandler};
use kinefuse_pipeline::config::{PipelineConfig, Restart, ServiceKind, ServicePolicy};

/// How often the launcher looks at its children and at pending signals.
const POLL: Duration = Duration::from_millis(50);

struct Service {
    kind: ServiceKind,
    args: Vec<String>,
    policy: ServicePolicy,
    child: Option<Child>,
    started: Instant,
    restarts: u32,
    restart_at: Option<Instant>,
    finished: bool,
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

struct Launcher {
    dir: PathBuf,
    me: PathBuf,
    run_dir: PathBuf,
    clock: kinefuse_pipeline::config::Clock,
}

impl Launcher {
    fn spawn(&self, s: &mut Service) -> Result<()> {
        let name = s.kind.binary();
        // The service binary beside `kinefuse` if installed, else `kinefuse service <name>`.
        let bin = self.dir.join(name);
        let mut cmd = if bin.exists() {
            Command::new(&bin)
        } else {
            let mut c = Command::new(&self.me);
            c.args(["service", s.kind.key()]);
            c
        };
        cmd.args(&s.args)
            .env(kinefuse_pipeline::driver::RESTART_COUNT_ENV, s.restarts.to_string())
            .env(kinefuse_msgs::CLOCK_ENV, self.clock.env_value());
        if matches!(s.kind, ServiceKind::ImuAcquisition | ServiceKind::MocapIngest) {
            cmd.env(kinefuse_pipeline::driver::RESUME_FILE_ENV, self.run_dir.join(format!("{}.origin", s.kind.key())));
        }
        if matches!(s.kind, ServiceKind::Estimator) {
            cmd.env(kinefuse_pipeline::config::CHECKPOINT_FILE_ENV, self.run_dir.join("estimator.checkpoint"));
        }
        // The children log as verbosely as `kinefuse run` was asked to (and inherit RUST_LOG).
        cmd.args(kinefuse_pipeline::log::current().to_args());
        let child = cmd.spawn().with_context(|| format!("starting {name}"))?;
        if s.restarts == 0 {
            tracing::info!("started {name} (pid {})", child.id());
        } else {
            tracing::info!(
                "restarted {name} (pid {}, restart {} of {})",
                child.id(),
                s.restarts,
                s.policy.max_restarts
            );
        }
        s.child = Some(child);
        s.started = Instant::now();
        Ok(())
    }

    fn cleanup(&self) {
        match kinefuse_pipeline::bus::cleanup_dead_nodes() {
            Ok((0, 0)) => {}
            Ok((n, 0)) => tracing::info!("removed the stale iceoryx2 resources of {n} dead node(s)"),
            Ok((n, f)) => tracing::info!("cleaned {n} dead iceoryx2 node(s), {f} could not be cleaned"),
            Err(e) => tracing::warn!("dead-node cleanup failed: {e}"),
        }
    }

    /// SIGTERM to every running child, up to `timeout` for them to exit, then SIGKILL.
    fn stop_all(&self, services: &mut [Service]) {
        let timeout = services.iter().map(|s| s.policy.stop_timeout_s).fold(0.0, f64::max);
        for s in services.iter_mut() {
            s.restart_at = None;
            if let Some(c) = &s.child {
                let _ = Process::from_pid(ProcessId::new(c.id() as _)).send_signal(Signal::Terminate);
            }
        }
        let deadline = Instant::now() + Duration::from_secs_f64(timeout);
        loop {
            let mut running = 0;
            for s in services.iter_mut() {
                if let Some(c) = &mut s.child {
                    match c.try_wait() {
                        Ok(Some(st)) => {
                            tracing::info!("{} stopped ({st})", s.kind.binary());
                            s.child = None;
                            s.finished = true;
                        }
                        Ok(None) => running += 1,
                        Err(_) => {
                            s.child = None;
                            s.finished = true;
                        }
                    }
                }
            }
            if running == 0 {
                break;
            }
            if Instant::now() >= deadline {
                for s in services.iter_mut() {
                    if let Some(mut c) = s.child.take() {
                        tracing::warn!("{} did not stop within {timeout:.1} s: killed", s.kind.binary());
                        let _ = c.kill();
                        let _ = c.wait();
                        s.finished = true;
                    }
                }
                self.cleanup();
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// How long the tunnel keeps running after the other services of its host finished: what they sent last
/// (end-of-stream events) still crosses to the other hosts.
const TUNNEL_LINGER: Duration = Duration::from_secs(2);

/// Stops the tunnel (SIGTERM, SIGKILL after its stop timeout) once every other service of this host has
/// finished for [`TUNNEL_LINGER`]; a tunnel never ends by itself.
fn stop_idle_tunnel(services: &mut [Service], idle_since: &mut Option<Instant>) {
    let others_done = services.iter().all(|s| s.kind == ServiceKind::Tunnel || s.finished);
    let Some(t) = services.iter_mut().find(|s| s.kind == ServiceKind::Tunnel && !s.finished) else { return };
    if !others_done {
        return;
    }
    if idle_since.get_or_insert_with(Instant::now).elapsed() < TUNNEL_LINGER {
        return;
    }
    t.restart_at = None;
    t.finished = true;
    let Some(mut c) = t.child.take() else { return };
    tracing::info!("the other services of this host finished: stopping {}", t.kind.binary());
    let _ = Process::from_pid(ProcessId::new(c.id() as _)).send_signal(Signal::Terminate);
    let deadline = Instant::now() + Duration::from_secs_f64(t.policy.stop_timeout_s);
    while Instant::now() < deadline && matches!(c.try_wait(), Ok(None)) {
        std::thread::sleep(Duration::from_millis(20));
    }
    if matches!(c.try_wait(), Ok(None)) {
        let _ = c.kill();
    }
    let _ = c.wait();
}

fn failed(st: &ExitStatus) -> bool {
    !st.success()
}

/// Services to start, each with its arguments.
type Plan = Vec<(ServiceKind, Vec<String>)>;

/// The services to start and their arguments, tunnel first, then consumers before producers (producers
/// wait for their subscribers).
fn plan(cfg: &PipelineConfig, pipeline: &Path, out_dir: Option<&Path>, host: Option<&str>) -> Result<Plan> {
    let p = pipeline.display().to_string();
    let mut kinds = cfg.services_on(host)?;
    kinds.sort_by_key(|k| *k != ServiceKind::Tunnel);
    let plan: Vec<_> = kinds
        .into_iter()
        .map(|kind| {
            let mut a = vec!["--pipeline".to_string(), p.clone()];
            match (kind, out_dir, host) {
                (ServiceKind::Recorder, Some(o), _) => a.extend(["--out".into(), o.display().to_string()]),
                (ServiceKind::Tunnel, _, Some(h)) => a.extend(["--host".into(), h.to_string()]),
                _ => {}
            }
            (kind, a)
        })
        .collect();
    if plan.is_empty() {
        bail!("{}: no services configured ([imu], [mocap], [estimator], [recorder])", pipeline.display());
    }
    Ok(plan)
}

/// Runs the pipeline (with `host`: that host's part of it and the tunnel); returns the recorder's output
/// folder when the recorder ran here.
pub fn run(pipeline: &Path, out: Option<&Path>, host: Option<&str>) -> Result<Option<PathBuf>> {
    let cfg = PipelineConfig::load(pipeline)?;
    // Trap SIGINT/SIGTERM from here on (reported by `termination_requested`, polled below).
    let _ = SignalHandler::termination_requested();
    let records_here = cfg.services_on(host)?.contains(&ServiceKind::Recorder);
    let out_dir = cfg
        .recorder
        .as_ref()
        .filter(|_| records_here)
        .map(|r| out.map_or_else(|| cfg.resolve(&r.out), Path::to_path_buf));
    let plan = plan(&cfg, pipeline, out_dir.as_deref(), host)?;
    let run_dir = std::env::temp_dir().join(format!("kinefuse-run-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&run_dir);
    std::fs::create_dir_all(&run_dir).with_context(|| format!("cannot create {}", run_dir.display()))?;
    let l = Launcher {
        dir: bin_dir()?,
        me: std::env::current_exe().context("locating the kinefuse binary")?,
        run_dir: run_dir.clone(),
        clock: cfg.clock,
    };
    // Leftovers of an earlier run that was killed would otherwise hold the services' settings.
    l.cleanup();
    let mut services: Vec<Service> = plan
        .into_iter()
        .map(|(kind, args)| Service {
            kind,
            args,
            policy: cfg.services.get(&kind).cloned().unwrap_or_default(),
            child: None,
            started: Instant::now(),
            restarts: 0,
            restart_at: None,
            finished: false,
        })
        .collect();
    let mut failure: Option<String> = None;
    for s in &mut services {
        if let Err(e) = l.spawn(s) {
            failure = Some(format!("{e:#}"));
            break;
        }
    }
    let mut interrupted = false;
    let mut idle_since: Option<Instant> = None;
    while failure.is_none() {
        if SignalHandler::termination_requested() {
            interrupted = true;
            tracing::info!("SIGINT/SIGTERM received: stopping the services");
            break;
        }
        let now = Instant::now();
        for s in &mut services {
            poll_service(&l, s, now, &mut failure);
        }
        if failure.is_some() {
            break;
        }
        stop_idle_tunnel(&mut services, &mut idle_since);
        if services.iter().all(|s| s.finished) {
            break;
        }
        std::thread::sleep(POLL);
    }
    if failure.is_some() || interrupted {
        l.stop_all(&mut services);
    }
    let _ = std::fs::remove_dir_all(&run_dir);
    if let Some(f) = failure {
        bail!("pipeline {}: {f}; the other services were stopped", pipeline.display());
    }
    if interrupted {
        bail!("pipeline {}: interrupted (SIGINT/SIGTERM); the services were stopped", pipeline.display());
    }
    Ok(out_dir)
}

/// Polls one service: notes its exit (a failure, unless restarted by its policy, goes into `failure`, the
/// first one kept) and restarts it when its back-off has passed.
fn poll_service(l: &Launcher, s: &mut Service, now: Instant, failure: &mut Option<String>) {
    if let Some(c) = &mut s.child {
        let st = match c.try_wait() {
            Ok(Some(st)) => st,
            Ok(None) => return,
            Err(e) => {
                failure.get_or_insert_with(|| format!("{}: {e}", s.kind.binary()));
                return;
            }
        };
        s.child = None;
        let (name, secs) = (s.kind.binary(), s.started.elapsed().as_secs_f64());
        if failed(&st) {
            tracing::warn!("{name} exited ({st}) after {secs:.2} s");
        } else {
            tracing::info!("{name} exited ({st}) after {secs:.2} s");
        }
        if !failed(&st) {
            s.finished = true;
            return;
        }
        if st.code().is_none() {
            // Killed by a signal: its iceoryx2 node is dead and its ports are stale.
            l.cleanup();
        }
        if s.policy.restart == Restart::OnFailure && s.restarts < s.policy.max_restarts {
            let delay = s.policy.backoff(s.restarts + 1);
            tracing::warn!(
                "{} failed; restart {} of {} in {:.2} s",
                s.kind.binary(),
                s.restarts + 1,
                s.policy.max_restarts,
                delay.as_secs_f64()
            );
            s.restart_at = Some(now + delay);
        } else {
            let why = if s.policy.restart == Restart::OnFailure {
                format!(" after {} restart(s)", s.restarts)
            } else {
                String::new()
            };
            failure.get_or_insert_with(|| format!("{} failed ({st}){why}", s.kind.binary()));
        }
    } else if s.restart_at.is_some_and(|t| t <= now) {
        s.restart_at = None;
        s.restarts += 1;
        if let Err(e) = l.spawn(s) {
            failure.get_or_insert_with(|| format!("{e:#}"));
        }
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
