//! # kinefuse-viewer
//!
//! `kinefuse view --pipeline <pipeline.toml> [--port N]`: a live page of a running pipeline, served on a
//! loopback address only. It shows the last ~10 s of joint angles (degrees; m for prismatic joints) and
//! torques (N m; N) as rolling plots, a 3-D stick figure of the model in the estimated pose (forward
//! kinematics of q, mouse-drag to rotate), the status flags of the newest estimate, the estimate rate,
//! latencies and what the viewer dropped.
//!
//! Two threads and the HTTP connections:
//! * the consumer ([`consumer`]) subscribes to `estimate` (and with `--imu` to `imu`) with a small buffer
//!   of its own, in live mode only, so it can never hold back the pipeline; it keeps the newest estimates in
//!   a bounded ring behind a mutex and counts what it missed by sequence gaps;
//! * the server ([`http`]) answers `GET /` (the page, embedded), `/model`, `/state` and `/history`
//!   ([`api`]) from copies taken under that mutex; slow clients get read and write timeouts.
//!
//! Security: the server binds 127.0.0.1 (or another loopback address) and refuses anything else; it has no
//! authentication, so every local user of the machine can read the page while it runs. It serves only
//! what the pipeline already publishes, read-only, and refuses requests whose `Host` is not a loopback name
//! (DNS rebinding).

pub mod api;
pub mod consumer;
pub mod http;
pub mod scene;

use std::net::{IpAddr, Ipv4Addr, SocketAddr, TcpListener};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use anyhow::Context as _;
use kinefuse_pipeline::config::{Mode, PipelineConfig};

pub use consumer::{ConsumerEnd, Snapshot};

/// The default port of `kinefuse view`.
pub const DEFAULT_PORT: u16 = 8750;

/// The arguments of `kinefuse view`, `kinefuse-viewer` and `kinefuse service viewer` ([`Args`]).
#[derive(Clone, Debug, clap::Args)]
pub struct ViewArgs {
    /// The running pipeline's config (TOML): its prefix, mode and buffer, and the model of its
    /// `[estimator] config`.
    #[arg(long, value_name = "TOML")]
    pub pipeline: PathBuf,
    /// TCP port (0: any free port; the URL is printed).
    #[arg(long, default_value_t = DEFAULT_PORT)]
    pub port: u16,
    /// Loopback address to listen on (127.0.0.1, another 127.x.y.z, or ::1); any other is refused.
    #[arg(long, default_value_t = IpAddr::V4(Ipv4Addr::LOCALHOST))]
    pub bind: IpAddr,
    /// Also subscribe to the imu topic (its rate and drops on the page). The viewer then counts as an imu
    /// subscriber for the replays' `wait-for-subscribers`: start it after the pipeline.
    #[arg(long)]
    pub imu: bool,
}

/// What [`Viewer::start`] needs.
#[derive(Clone, Debug)]
pub struct ViewOptions {
    /// Pipeline config file.
    pub pipeline: PathBuf,
    /// Address to listen on (loopback only).
    pub bind: IpAddr,
    /// Port (0: any free one).
    pub port: u16,
    /// Also subscribe to `imu`.
    pub imu: bool,
    /// Test hook: the consumer sleeps this long after each estimate (to show that a slow viewer loses
    /// estimates instead of slowing the pipeline). Zero in normal use.
    pub delay_per_estimate: Duration,
}

impl From<&ViewArgs> for ViewOptions {
    fn from(a: &ViewArgs) -> Self {
        Self {
            pipeline: a.pipeline.clone(),
            bind: a.bind,
            port: a.port,
            imu: a.imu,
            delay_per_estimate: Duration::ZERO,
        }
    }
}

/// A running viewer: the consumer thread and the HTTP server.
#[derive(Debug)]
pub struct Viewer {
    addr: SocketAddr,
    prefix: String,
    token: String,
    stop: Arc<AtomicBool>,
    shared: Arc<Mutex<Snapshot>>,
    consumer: JoinHandle<anyhow::Result<ConsumerEnd>>,
    server: JoinHandle<()>,
}

/// The pipeline config, checked for what the viewer needs: live mode and an `[estimator]`.
fn pipeline_config(opts: &ViewOptions) -> anyhow::Result<PipelineConfig> {
    let cfg = PipelineConfig::load(&opts.pipeline)?;
    if cfg.mode != Mode::Live {
        anyhow::bail!(
            "{}: kinefuse view needs a live pipeline (mode = \"live\"): in lossless mode every subscriber, the \
             viewer too, holds back the publishers",
            opts.pipeline.display()
        );
    }
    if cfg.estimator.is_none() {
        anyhow::bail!("{}: the pipeline has no [estimator]: there are no estimates to view", opts.pipeline.display());
    }
    Ok(cfg)
}

impl Viewer {
    /// Checks the address and the pipeline, loads the model, listens, subscribes, and starts serving.
    pub fn start(opts: &ViewOptions) -> anyhow::Result<Self> {
        http::check_loopback(opts.bind)?;
        let cfg = pipeline_config(opts)?;
        let est = cfg.estimator.as_ref().map(|e| cfg.resolve(&e.config)).context("[estimator]")?;
        let scene = scene::Scene::load(&est)?;
        let listener = http::bind(opts.bind, opts.port)?;
        let addr = listener.local_addr().context("the listening address")?;
        let shared = Arc::new(Mutex::new(Snapshot::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let src = consumer::Source {
            prefix: cfg.prefix.clone(),
            mode: cfg.mode,
            buffer: cfg.buffer,
            imu: opts.imu,
            delay_per_estimate: opts.delay_per_estimate,
        };
        let consumer = spawn_consumer(src, &shared, &stop, addr)?;
        let token = new_token()?;
        let app = Arc::new(api::App::new(Arc::clone(&shared), scene, cfg.prefix.clone(), token.clone(), addr.port()));
        let server = spawn_server(listener, app, &stop)?;
        Ok(Self { addr, prefix: cfg.prefix, token, stop, shared, consumer, server })
    }

    /// The address the server listens on.
    #[must_use]
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The page's URL, with its access token.
    #[must_use]
    pub fn url(&self) -> String {
        format!("http://{}/?token={}", self.addr, self.token)
    }

    /// The access token every request must carry (`?token=`, the page's cookie, or
    /// `Authorization: Bearer`).
    #[must_use]
    pub fn token(&self) -> &str {
        &self.token
    }

    /// The consumer's snapshot (for tests and embedding).
    #[must_use]
    pub fn snapshot(&self) -> &Mutex<Snapshot> {
        &self.shared
    }

    /// Asks both threads to stop (see [`Viewer::wait`]).
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
        http::wake(self.addr);
    }

    /// Runs until the consumer ends (SIGINT/SIGTERM, [`Viewer::stop`], or an error), then stops the server.
    pub fn wait(self) -> anyhow::Result<ConsumerEnd> {
        let end = self.consumer.join().map_err(|_| anyhow::anyhow!("the viewer's consumer thread panicked"));
        self.stop.store(true, Ordering::Relaxed);
        http::wake(self.addr);
        let served = self.server.join().map_err(|_| anyhow::anyhow!("the viewer's HTTP thread panicked"));
        let end = end??;
        served?;
        Ok(end)
    }

    /// [`Viewer::stop`] then [`Viewer::wait`].
    pub fn shutdown(self) -> anyhow::Result<ConsumerEnd> {
        self.stop();
        self.wait()
    }
}

fn spawn_consumer(
    src: consumer::Source,
    shared: &Arc<Mutex<Snapshot>>,
    stop: &Arc<AtomicBool>,
    addr: SocketAddr,
) -> anyhow::Result<JoinHandle<anyhow::Result<ConsumerEnd>>> {
    let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel(1);
    let (shared, stop) = (Arc::clone(shared), Arc::clone(stop));
    let handle = std::thread::Builder::new()
        .name("kinefuse-view-consumer".into())
        .spawn(move || {
            let r = consumer::run(&src, &shared, &stop, ready_tx);
            // However it ended, the server stops with it.
            stop.store(true, Ordering::Relaxed);
            http::wake(addr);
            r
        })
        .context("cannot start the viewer's consumer thread")?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(handle),
        Ok(Err(e)) => {
            let _ = handle.join();
            Err(e.context("subscribing to the pipeline"))
        }
        Err(_) => {
            let r = handle.join();
            Err(anyhow::anyhow!("the viewer's consumer ended before subscribing: {:?}", r.map(|r| r.err())))
        }
    }
}

/// 128 random bits from the kernel, as 32 hex digits.
fn new_token() -> anyhow::Result<String> {
    use std::io::Read as _;
    let mut bytes = [0u8; 16];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut bytes))
        .context("the viewer's access token: reading /dev/urandom")?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

fn spawn_server(listener: TcpListener, app: Arc<api::App>, stop: &Arc<AtomicBool>) -> anyhow::Result<JoinHandle<()>> {
    let stop = Arc::clone(stop);
    std::thread::Builder::new()
        .name("kinefuse-view-accept".into())
        .spawn(move || http::serve(&listener, &app, &stop))
        .context("cannot start the viewer's HTTP thread")
}

/// `kinefuse view` (and [`main_with`]): serves the page until SIGINT/SIGTERM.
pub fn serve(args: &ViewArgs) -> anyhow::Result<()> {
    let viewer = Viewer::start(&ViewOptions::from(args))?;
    println!(
        "kinefuse view: {} (pipeline '{}'; loopback only; the token in the URL is the page's key, other local users \
         cannot open it without it; Ctrl-C stops)",
        viewer.url(),
        viewer.prefix
    );
    use std::io::Write as _;
    let _ = std::io::stdout().flush();
    viewer.wait()?;
    Ok(())
}

/// A live page of a running kinefuse pipeline on a loopback address.
#[derive(Debug, clap::Parser)]
#[command(name = "kinefuse-viewer", version)]
pub struct Args {
    // The arguments of `kinefuse-viewer` and `kinefuse service viewer`: `kinefuse view`'s and the log flags.
    #[command(flatten)]
    pub args: ViewArgs,
    #[command(flatten)]
    pub log: kinefuse_pipeline::log::LogArgs,
}

/// `kinefuse-viewer` and `kinefuse service viewer`: logging (`kinefuse-viewer[<pid>]: …`), then [`serve`];
/// errors as one `error:` line and a failure exit.
pub fn main_with(args: Args) -> std::process::ExitCode {
    kinefuse_pipeline::log::service_main("kinefuse-viewer", args.log, || serve(&args.args))
}
