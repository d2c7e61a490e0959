//! One iceoryx2 node per service, topics `<prefix>/<topic>` with one set of QoS settings, and a shared
//! wake-up event `<prefix>/notify` that every publisher signals after sending, so a consumer of several
//! topics waits on one listener (never busy-spins) and drains all its subscribers when woken.
//!
//! QoS: whoever creates a service first fixes its settings and openers must ask for the same, so every
//! process calls [`Bus::publisher`] / [`Bus::subscriber`] with the pipeline's mode and buffer size:
//! * [`Mode::Lossless`]: no safe overflow, publishers block (`RetryUntilDelivered`) while a subscriber's
//!   buffer is full — nothing is lost, slow consumers slow the producer;
//! * [`Mode::Live`]: safe overflow — a full buffer drops its oldest sample; gaps show in sequence numbers.
//!
//! History: the input topics keep a buffer of samples for late subscribers ([`history_size`]).

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use kinefuse_msgs::topic;

use crate::PipelineError;
use crate::config::Mode;

/// The transport used by every kinefuse process.
pub type Ipc = ipc::Service;

/// A service's connection to the pipeline.
pub struct Bus {
    node: Node<Ipc>,
    prefix: String,
    mode: Mode,
    buffer: usize,
    notifier: Notifier<Ipc>,
    listener: Listener<Ipc>,
    last_signal_check: std::cell::Cell<std::time::Instant>,
    last_cleanup: std::cell::Cell<std::time::Instant>,
}

impl std::fmt::Debug for Bus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bus").field("prefix", &self.prefix).field("mode", &self.mode).finish_non_exhaustive()
    }
}

/// Runs `f` until it succeeds, retrying for up to 2 s while the error is one of the transient states of
/// concurrent service creation (several processes of a pipeline open the same services at start-up).
fn retry_transient<R, E: Debug>(what: &str, mut f: impl FnMut() -> Result<R, E>) -> Result<R, PipelineError> {
    const TRANSIENT: [&str; 5] = ["BeingCreated", "Corrupted", "HangsInCreation", "DoesNotExist", "InternalFailure"];
    let mut attempt = 0;
    loop {
        match f() {
            Ok(r) => return Ok(r),
            Err(e) => {
                let text = format!("{e:?}");
                if attempt >= 200 || !TRANSIENT.iter().any(|t| text.contains(t)) {
                    // An existing service of that name with other limits or types: say what to do.
                    const MISMATCH: [&str; 2] = ["DoesNotSupport", "Incompatible"];
                    if MISMATCH.iter().any(|t| text.contains(t)) {
                        return Err(PipelineError::Ipc(format!(
                            "{what}: {text}: a service of this name already exists with other settings, left by \
                             another kinefuse version or pipeline with the same prefix (`kinefuse topics` lists \
                             them). Stop the processes that use it, or give this pipeline another `prefix`"
                        )));
                    }
                    return Err(PipelineError::ipc(what, e));
                }
                attempt += 1;
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
}

/// Opens (or creates) the publish–subscribe service `<prefix>/<topic>` from `$builder` (a closure from the
/// service name to a typed builder) with the pipeline's one QoS: every process must ask for the same.
macro_rules! open_pubsub {
    ($bus:expr, $topic:expr, $builder:expr) => {{
        let name = service_name(&topic::service_name(&$bus.prefix, $topic))?;
        retry_transient(&format!("topic {}", $topic), || {
            ($builder)(&name)
                .enable_safe_overflow($bus.mode == Mode::Live)
                .subscriber_max_buffer_size($bus.buffer)
                .history_size(history_size($topic, $bus.buffer))
                .max_subscribers(16)
                .max_publishers(8)
                .open_or_create()
        })?
    }};
}

/// The samples a publisher keeps for subscribers that attach later: the input topics (IMU, mocap, joints)
/// keep a subscriber buffer's worth, so that a restarted estimator receives what its predecessor did not
/// consume while it was down (it skips what its checkpoint already covers, see kinefuse-estimator's
/// restart notes); a restarted recorder receives them too (its new log part then begins with samples the
/// old part may already hold). Estimates and events keep none: a consumer attaching late starts at the
/// present.
#[must_use]
pub fn history_size(topic_name: &str, buffer: usize) -> usize {
    match topic_name {
        topic::IMU | topic::MOCAP | topic::JOINTS => buffer,
        _ => 0,
    }
}

/// Why a node or listing may have failed when the iceoryx2 folder belongs to another user (iceoryx2 reports
/// only `InternalError` / `InsufficientPermissions`); empty otherwise.
fn access_hint(cfg: &iceoryx2::config::Config) -> String {
    use std::os::unix::fs::MetadataExt as _;
    let root = std::path::PathBuf::from(cfg.global.root_path().to_string());
    let (Ok(dir), Ok(me)) = (std::fs::metadata(&root), std::fs::metadata("/proc/self")) else { return String::new() };
    if dir.uid() == me.uid() || me.uid() == 0 {
        return String::new();
    }
    format!(
        " (the iceoryx2 folder {} belongs to uid {}, this process runs as uid {}: only the user who started a \
         pipeline can open its services; run every kinefuse process of a pipeline as that user, see \
         docs/reliability.md, Access permissions)",
        root.display(),
        dir.uid(),
        me.uid()
    )
}

fn service_name(s: &str) -> Result<ServiceName, PipelineError> {
    ServiceName::new(s).map_err(|e| PipelineError::ipc(&format!("service name '{s}'"), e))
}

impl Bus {
    /// Creates the node `node_name` and joins the pipeline `prefix`.
    pub fn open(node_name: &str, prefix: &str, mode: Mode, buffer: usize) -> Result<Self, PipelineError> {
        // A default config: no lookup of ./config/iceoryx2.toml relative to the working directory.
        let cfg = iceoryx2::config::Config::default();
        let name = NodeName::new(node_name).map_err(|e| PipelineError::ipc("node name", e))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&cfg)
            .create::<Ipc>()
            .map_err(|e| PipelineError::ipc(&format!("create node{}", access_hint(&cfg)), e))?;
        // Install iceoryx2's SIGINT/SIGTERM handling now: a stop request before the first wait is then
        // reported through `node.wait` instead of killing the process with its node left behind.
        let _ = node.wait(Duration::ZERO);
        let notify = service_name(&topic::service_name(prefix, "notify"))?;
        let ev = retry_transient("open the notify event", || {
            node.service_builder(&notify).event().max_notifiers(64).max_listeners(64).open_or_create()
        })?;
        let notifier = ev.notifier_builder().create().map_err(|e| PipelineError::ipc("create notifier", e))?;
        let listener = ev.listener_builder().create().map_err(|e| PipelineError::ipc("create listener", e))?;
        Ok(Self {
            node,
            prefix: prefix.to_string(),
            mode,
            buffer,
            notifier,
            listener,
            last_signal_check: std::cell::Cell::new(std::time::Instant::now()),
            last_cleanup: std::cell::Cell::new(std::time::Instant::now()),
        })
    }

    /// The pipeline prefix.
    #[must_use]
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The node.
    #[must_use]
    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }

    /// A publisher of `T` on `<prefix>/<topic>`.
    pub fn publisher<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic_name: &str,
    ) -> Result<Publisher<Ipc, T, ()>, PipelineError> {
        let svc = open_pubsub!(self, topic_name, |n| self.node.service_builder(n).publish_subscribe::<T>());
        let strategy = match self.mode {
            Mode::Lossless => BackpressureStrategy::RetryUntilDelivered,
            Mode::Live => BackpressureStrategy::DiscardData,
        };
        svc.publisher_builder()
            .backpressure_strategy(strategy)
            .create()
            .map_err(|e| PipelineError::ipc(&format!("publisher on {topic_name}"), e))
    }

    /// A slice publisher of `[T]` with header `H` on `<prefix>/<topic>` (marker frames).
    pub fn slice_publisher<T: Debug + ZeroCopySend + Copy + 'static, H: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic_name: &str,
        max_len: usize,
    ) -> Result<Publisher<Ipc, [T], H>, PipelineError> {
        let svc = open_pubsub!(self, topic_name, |n| self
            .node
            .service_builder(n)
            .publish_subscribe::<[T]>()
            .user_header::<H>());
        let strategy = match self.mode {
            Mode::Lossless => BackpressureStrategy::RetryUntilDelivered,
            Mode::Live => BackpressureStrategy::DiscardData,
        };
        svc.publisher_builder()
            .backpressure_strategy(strategy)
            .initial_max_slice_len(max_len.max(1))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|e| PipelineError::ipc(&format!("publisher on {topic_name}"), e))
    }

    /// A subscriber of `T` on `<prefix>/<topic>`.
    pub fn subscriber<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic_name: &str,
    ) -> Result<Subscriber<Ipc, T, ()>, PipelineError> {
        let svc = open_pubsub!(self, topic_name, |n| self.node.service_builder(n).publish_subscribe::<T>());
        svc.subscriber_builder()
            .buffer_size(self.buffer)
            .create()
            .map_err(|e| PipelineError::ipc(&format!("subscriber on {topic_name}"), e))
    }

    /// A subscriber of `T` on `<prefix>/<topic>` for an observer that keeps only the latest samples (a live
    /// viewer): its own buffer of `buffer` samples (at most the pipeline's) and no history. The service is
    /// opened with the pipeline's QoS as by [`Bus::subscriber`]. In [`Mode::Live`] a full buffer loses its
    /// oldest sample, so the observer never holds back the publisher; in [`Mode::Lossless`] it would, as
    /// every subscriber does.
    pub fn observer_subscriber<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic_name: &str,
        buffer: usize,
    ) -> Result<Subscriber<Ipc, T, ()>, PipelineError> {
        let svc = open_pubsub!(self, topic_name, |n| self.node.service_builder(n).publish_subscribe::<T>());
        svc.subscriber_builder()
            .buffer_size(buffer.clamp(1, self.buffer.max(1)))
            .history_request(0)
            .create()
            .map_err(|e| PipelineError::ipc(&format!("subscriber on {topic_name}"), e))
    }

    /// A subscriber of `[T]` with header `H` on `<prefix>/<topic>`.
    pub fn slice_subscriber<T: Debug + ZeroCopySend + Copy + 'static, H: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic_name: &str,
    ) -> Result<Subscriber<Ipc, [T], H>, PipelineError> {
        let svc = open_pubsub!(self, topic_name, |n| self
            .node
            .service_builder(n)
            .publish_subscribe::<[T]>()
            .user_header::<H>());
        svc.subscriber_builder()
            .buffer_size(self.buffer)
            .create()
            .map_err(|e| PipelineError::ipc(&format!("subscriber on {topic_name}"), e))
    }

    /// Number of subscribers connected to `<prefix>/<topic>` (0 if the service does not exist yet).
    #[must_use]
    pub fn subscriber_count<T: Debug + ZeroCopySend + 'static>(&self, topic_name: &str) -> usize {
        let Ok(name) = service_name(&topic::service_name(&self.prefix, topic_name)) else { return 0 };
        match self.node.service_builder(&name).publish_subscribe::<T>().open() {
            Ok(svc) => svc.dynamic_config().number_of_subscribers(),
            Err(_) => 0,
        }
    }

    /// Number of subscribers connected to the slice topic `<prefix>/<topic>` of `[T]` with header `H`.
    #[must_use]
    pub fn slice_subscriber_count<T: Debug + ZeroCopySend + 'static, H: Debug + ZeroCopySend + 'static>(
        &self,
        topic_name: &str,
    ) -> usize {
        let Ok(name) = service_name(&topic::service_name(&self.prefix, topic_name)) else { return 0 };
        match self.node.service_builder(&name).publish_subscribe::<[T]>().user_header::<H>().open() {
            Ok(svc) => svc.dynamic_config().number_of_subscribers(),
            Err(_) => 0,
        }
    }

    /// Signals `<prefix>/notify` (call after sending).
    pub fn notify(&self) {
        let _ = self.notifier.notify();
    }

    /// Waits up to `timeout` for a notification (drains all pending ones). `Ok(false)` when the process was
    /// asked to terminate (SIGINT/SIGTERM). Termination is checked when the wait times out and at least
    /// every 100 ms otherwise (the check costs a system call, so it stays out of the wake-up path).
    pub fn wait(&self, timeout: Duration) -> Result<bool, PipelineError> {
        // A zero timeout would mean "no timeout" to the socket layer: poll instead.
        let waited = if timeout < Duration::from_micros(1) {
            self.listener.try_wait(|_| {})
        } else {
            self.listener.timed_wait(|_| {}, timeout)
        };
        let woken = match waited {
            Ok(n) => n,
            // SIGINT/SIGTERM arrive as an interrupted wait: a request to terminate, not a failure.
            Err(_) if self.node.wait(Duration::ZERO).is_err() => return Ok(false),
            Err(e) => return Err(PipelineError::ipc("wait", e)),
        };
        let _ = self.listener.try_wait(|_| {});
        let now = std::time::Instant::now();
        if woken == 0 || now.duration_since(self.last_signal_check.get()) > Duration::from_millis(100) {
            self.last_signal_check.set(now);
            return Ok(self.node.wait(Duration::ZERO).is_ok());
        }
        Ok(true)
    }

    /// Cleans up the resources of dead nodes (after a kill −9): their ports leave every service, so a
    /// publisher no longer waits for a dead subscriber's buffer. Returns the number of nodes removed.
    pub fn cleanup_dead_nodes(&self) -> u64 {
        self.last_cleanup.set(std::time::Instant::now());
        self.node.try_cleanup_dead_nodes().cleanups
    }

    /// [`Bus::cleanup_dead_nodes`] at most once per `every` (cheap to call in a loop).
    pub fn cleanup_dead_nodes_every(&self, every: Duration) -> u64 {
        if self.last_cleanup.get().elapsed() < every {
            return 0;
        }
        self.cleanup_dead_nodes()
    }
}

/// Names of the nodes on this machine whose process died without cleaning up (kill −9).
pub fn dead_nodes() -> Result<Vec<String>, PipelineError> {
    let cfg = iceoryx2::config::Config::default();
    let mut out = Vec::new();
    Node::<Ipc>::list(&cfg, |state| {
        if let NodeState::Dead(view) = &state {
            let name = iceoryx2::node::NodeView::details(view)
                .as_ref()
                .map(|d| d.name().as_str().to_string())
                .unwrap_or_default();
            out.push(name);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| PipelineError::ipc("list nodes", e))?;
    Ok(out)
}

/// Removes the stale resources of every dead node on this machine (a short-lived node of the default
/// config does it, as every node creation does): returns `(cleaned, failed)`.
pub fn cleanup_dead_nodes() -> Result<(u64, u64), PipelineError> {
    let cfg = iceoryx2::config::Config::default();
    let name = NodeName::new("kinefuse-cleanup").map_err(|e| PipelineError::ipc("node name", e))?;
    let node = NodeBuilder::new()
        .name(&name)
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| PipelineError::ipc("create node", e))?;
    let st = node.try_cleanup_dead_nodes();
    Ok((st.cleanups, st.failed_cleanups))
}

/// A live iceoryx2 service (as listed by [`list_services`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServiceInfo {
    /// Service name (`<prefix>/<topic>`).
    pub name: String,
    /// Messaging pattern (publish-subscribe, event, …).
    pub pattern: String,
}

/// Every iceoryx2 service on this machine whose name starts with `prefix` (all when empty), sorted.
pub fn list_services(prefix: &str) -> Result<Vec<ServiceInfo>, PipelineError> {
    use iceoryx2::service::Service as _;
    let cfg = iceoryx2::config::Config::default();
    let mut out = Vec::new();
    Ipc::list(&cfg, |s| {
        let name = s.static_details.name().as_str().to_string();
        if name.starts_with(prefix) {
            out.push(ServiceInfo { name, pattern: format!("{:?}", s.static_details.messaging_pattern()) });
        }
        CallbackProgression::Continue
    })
    .map_err(|e| PipelineError::ipc(&format!("list services{}", access_hint(&cfg)), e))?;
    out.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(out)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A pipeline that meets a service of its name with other settings (here: another buffer size, as an
    /// older version or a second pipeline with the same prefix would leave) gets an error that says so and
    /// what to do, not just iceoryx2's variant name.
    #[test]
    fn a_service_with_other_settings_is_a_clear_error() {
        let prefix = format!("kinefuse/test-mismatch-{}", std::process::id());
        let a = Bus::open("kinefuse-test-a", &prefix, Mode::Live, 16).unwrap();
        let _p = a.publisher::<u64>("imu").unwrap();
        let b = Bus::open("kinefuse-test-b", &prefix, Mode::Live, 1024).unwrap();
        let e = b.publisher::<u64>("imu").unwrap_err().to_string();
        assert!(e.contains("topic imu") && e.contains("already exists with other settings"), "{e}");
        assert!(e.contains("prefix"), "{e}");
    }
}
