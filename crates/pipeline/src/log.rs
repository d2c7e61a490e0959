//! Diagnostics of every kinefuse binary through `tracing`: one line per event on stderr,
//! `<name>[<pid>]: <level>: <message> <fields>` (`<name>: …` for one-shot commands; no level word for
//! info lines), ANSI colour only on a terminal (and without `NO_COLOR`).
//!
//! Levels: errors; warnings (bad or missing data, fallbacks); info (lifecycle: waiting, publishing,
//! restarted, run summaries); debug (per-step detail); trace. The default shows info and above, `-q`
//! errors only, `-v` debug, `-vv` trace. `RUST_LOG` (an `EnvFilter` string, e.g.
//! `kinefuse_estimator_service=debug`) adds per-target levels; its bare level (`RUST_LOG=warn`) replaces
//! the default but not an explicit `-v`/`-q`. iceoryx2's own messages go through the same lines (target
//! `iceoryx2`).

use std::fmt;
use std::io::IsTerminal as _;
use std::sync::OnceLock;

use tracing::level_filters::LevelFilter;
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::EnvFilter;
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::registry::LookupSpan;

/// `-v`/`-q`, shared by the `kinefuse` command and every service binary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::Args)]
pub struct LogArgs {
    /// More diagnostics on stderr: -v adds debug lines (per-step detail), -vv trace.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// Errors only on stderr (no warnings, progress or summary lines); `estimate` and `check` also leave
    /// out their summary tables.
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    pub quiet: bool,
}

impl LogArgs {
    /// The level the flags ask for; `None` without a flag.
    fn level(self) -> Option<LevelFilter> {
        match (self.quiet, self.verbose) {
            (true, _) => Some(LevelFilter::ERROR),
            (false, 0) => None,
            (false, 1) => Some(LevelFilter::DEBUG),
            (false, _) => Some(LevelFilter::TRACE),
        }
    }

    /// The flags that give a child process (a service started by `kinefuse run`) the same verbosity.
    #[must_use]
    pub fn to_args(self) -> Vec<String> {
        match (self.quiet, self.verbose) {
            (true, _) => vec!["-q".into()],
            (false, 0) => Vec::new(),
            (false, n) => vec![format!("-{}", "v".repeat(usize::from(n.min(2))))],
        }
    }
}

/// The flags this process was initialised with (default before [`init`]).
#[must_use]
pub fn current() -> LogArgs {
    CURRENT.get().copied().unwrap_or_default()
}

static CURRENT: OnceLock<LogArgs> = OnceLock::new();

/// The filter directives of `args` and a `RUST_LOG` value: one global level (the flag's, else `RUST_LOG`'s
/// last bare level, else info), iceoryx2 at most at warn (its debug output is a flood; `RUST_LOG=iceoryx2=…`
/// lifts it), then `RUST_LOG`'s per-target entries.
fn directives(args: LogArgs, rust_log: Option<&str>) -> String {
    let entries: Vec<&str> = rust_log.unwrap_or("").split(',').map(str::trim).filter(|e| !e.is_empty()).collect();
    let bare = |e: &str| e.parse::<LevelFilter>().ok();
    let global = args.level().or_else(|| entries.iter().rev().find_map(|e| bare(e))).unwrap_or(LevelFilter::INFO);
    let mut out = vec![global.to_string()];
    if global > LevelFilter::WARN {
        out.push("iceoryx2=warn".into());
    }
    out.extend(entries.iter().filter(|e| bare(e).is_none()).map(ToString::to_string));
    out.join(",")
}

/// Installs the stderr subscriber for a one-shot command (`<name>: …`). Later calls do nothing.
pub fn init(name: &str, args: LogArgs) {
    install(name.to_string(), args);
}

/// Installs the stderr subscriber for a live service: its lines carry the name and pid
/// (`<name>[<pid>]: …`), so the interleaved output of `kinefuse run` stays readable.
pub fn init_service(name: &str, args: LogArgs) {
    install(format!("{name}[{}]", std::process::id()), args);
}

/// The `main` of a service (`kinefuse-<name>` and `kinefuse service <name>`): [`init_service`], then `run`;
/// an error is one `error:` line in its alternate form (`{e:#}`: an `anyhow::Error` with its chain of
/// causes) and a failure exit.
pub fn service_main<E: fmt::Display>(
    name: &str,
    args: LogArgs,
    run: impl FnOnce() -> Result<(), E>,
) -> std::process::ExitCode {
    init_service(name, args);
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn install(prefix: String, args: LogArgs) {
    if CURRENT.set(args).is_err() {
        return;
    }
    let rust_log = std::env::var("RUST_LOG").ok();
    let filter = EnvFilter::builder().parse_lossy(directives(args, rust_log.as_deref()));
    let max = filter.max_level_hint().unwrap_or(LevelFilter::TRACE);
    let ansi = std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty());
    let installed = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(filter)
        .with_ansi(ansi)
        .event_format(Line { prefix })
        .try_init();
    if installed.is_ok() {
        forward_iceoryx2(max);
    }
}

/// The line format: prefix, level word, (target at debug and trace,) message and fields.
struct Line {
    prefix: String,
}

impl<S, N> FormatEvent<S, N> for Line
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(&self, ctx: &FmtContext<'_, S, N>, mut w: Writer<'_>, event: &Event<'_>) -> fmt::Result {
        let meta = event.metadata();
        write!(w, "{}: ", self.prefix)?;
        if let Some((word, colour)) = level_word(*meta.level()) {
            match w.has_ansi_escapes() {
                true => write!(w, "\x1b[{colour}m{word}\x1b[0m: ")?,
                false => write!(w, "{word}: ")?,
            }
        }
        if *meta.level() >= Level::DEBUG {
            write!(w, "{}: ", meta.target())?;
        }
        ctx.field_format().format_fields(w.by_ref(), event)?;
        writeln!(w)
    }
}

/// The word before the message and its ANSI colour; none for info.
fn level_word(l: Level) -> Option<(&'static str, &'static str)> {
    match l {
        Level::ERROR => Some(("error", "1;31")),
        Level::WARN => Some(("warning", "1;33")),
        Level::INFO => None,
        Level::DEBUG => Some(("debug", "34")),
        Level::TRACE => Some(("trace", "35")),
    }
}

/// iceoryx2's messages into the same subscriber (target `iceoryx2`), at most as verbose as `max`.
fn forward_iceoryx2(max: LevelFilter) {
    use iceoryx2_log_types::LogLevel;
    let level = match max {
        LevelFilter::TRACE => LogLevel::Trace,
        LevelFilter::DEBUG => LogLevel::Debug,
        LevelFilter::INFO => LogLevel::Info,
        LevelFilter::WARN => LogLevel::Warn,
        _ => LogLevel::Error,
    };
    static FORWARD: Iceoryx2Forward = Iceoryx2Forward;
    if iceoryx2::prelude::set_logger(&FORWARD) {
        iceoryx2::prelude::set_log_level(level);
    }
}

struct Iceoryx2Forward;

impl iceoryx2_log_types::Log for Iceoryx2Forward {
    fn log(&self, level: iceoryx2_log_types::LogLevel, origin: fmt::Arguments<'_>, message: fmt::Arguments<'_>) {
        use iceoryx2_log_types::LogLevel as L;
        match level {
            L::Trace => tracing::trace!(target: "iceoryx2", "{origin}: {message}"),
            L::Debug => tracing::debug!(target: "iceoryx2", "{origin}: {message}"),
            L::Info => tracing::info!(target: "iceoryx2", "{origin}: {message}"),
            L::Warn => tracing::warn!(target: "iceoryx2", "{origin}: {message}"),
            L::Error | L::Fatal => tracing::error!(target: "iceoryx2", "{origin}: {message}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const QUIET: LogArgs = LogArgs { verbose: 0, quiet: true };
    const V: LogArgs = LogArgs { verbose: 1, quiet: false };

    #[test]
    fn flags_and_rust_log_combine() {
        let d = |a, r| directives(a, r);
        assert_eq!(d(LogArgs::default(), None), "info,iceoryx2=warn");
        assert_eq!(d(LogArgs::default(), Some("warn")), "warn");
        assert_eq!(d(LogArgs::default(), Some("debug, iceoryx2=info,error")), "error,iceoryx2=info");
        assert_eq!(d(QUIET, None), "error");
        assert_eq!(d(QUIET, Some("debug")), "error");
        assert_eq!(d(V, Some("iceoryx2=trace")), "debug,iceoryx2=warn,iceoryx2=trace");
        assert_eq!(d(LogArgs { verbose: 5, quiet: false }, Some(" ")), "trace,iceoryx2=warn");
    }

    #[test]
    fn filters_reach_the_expected_level() {
        let f = |a, r| EnvFilter::builder().parse_lossy(directives(a, r)).max_level_hint();
        assert_eq!(f(LogArgs::default(), Some("warn")), Some(LevelFilter::WARN));
        assert_eq!(f(QUIET, Some("debug")), Some(LevelFilter::ERROR));
        assert_eq!(f(QUIET, Some("kinefuse_recorder=debug")), Some(LevelFilter::DEBUG));
        assert_eq!(f(LogArgs::default(), Some("no such=level")), Some(LevelFilter::INFO));
        let v = EnvFilter::builder().parse_lossy(directives(V, Some("iceoryx2=trace")));
        assert_eq!(v.to_string(), "iceoryx2=trace,debug", "the later iceoryx2 entry replaces the cap");
    }

    #[test]
    fn child_args_reproduce_the_flags() {
        assert!(LogArgs::default().to_args().is_empty());
        assert_eq!(QUIET.to_args(), ["-q"]);
        assert_eq!(V.to_args(), ["-v"]);
        assert_eq!(LogArgs { verbose: 7, quiet: false }.to_args(), ["-vv"]);
    }
}
