//! Typed iceoryx2 ports, generic over any zero-copy payload: a process never touches raw
//! service names.
//!
//! Every run has a [`RunId`]; [`Ports::open`] creates one iceoryx2 node (one per process) whose
//! configuration puts every file of the run under the prefix [`RunId::prefix`], so concurrent
//! runs (and parallel tests) never see each other. A payload type `T` (any [`Payload`]: a
//! `#[repr(C)]`, `Copy`, `ZeroCopySend` type, defined once in a crate every process links) is
//! carried by the publish-subscribe service named after its stable type name,
//! [`service_name_of::<T>()`](service_name_of) (e.g. `hil::StateSample.v2`), paired with the
//! event service `<that name>/event`: [`Publisher::send`] writes the sample and then notifies,
//! and [`Subscriber::wait`] waits by a [`Wait`] strategy. There is no list of topics here: an
//! application declares its payloads, and a version bump of a type name is a new service that
//! old processes do not see.
//!
//! ```no_run
//! use runtime::ports::{Ports, RunId, ZeroCopySend};
//! #[derive(Debug, Clone, Copy, ZeroCopySend)]
//! #[repr(C)]
//! #[type_name("example::Ping.v1")]
//! struct Ping { seq: u64 }
//! let run = RunId::generate();
//! let ports = Ports::open(&run, "pinger").unwrap();
//! let mut publisher = ports.publisher::<Ping>().unwrap();
//! publisher.send(&Ping { seq: 0 }).unwrap();
//! ```
//!
//! Quality of service, the same for every service (cyclic streams, one sample per tick):
//! no history, a subscriber buffer of [`SUBSCRIBER_BUFFER`] samples (lockstep never loses one),
//! safe overflow (the newest sample wins and a dead subscriber never blocks a publisher), one
//! publisher and at most [`MAX_SUBSCRIBERS`] subscribers per service. Sequence numbers in the
//! samples detect any loss.
//!
//! Dead-node cleanup on node creation, node destruction and service open is disabled: with
//! several processes shutting down together iceoryx2 0.10 may take a peer that is going away
//! for dead and clean it with its *default* configuration, ignoring the run prefix. Cleanup is
//! explicit instead: the launcher calls [`Ports::cleanup_run`] once all processes of a run have
//! exited (and before reusing a run id).
//!
//! Ports are not `Send` (iceoryx2's `ipc::Service` is single-threaded): open one [`Ports`] per
//! thread that needs it.

use core::fmt;
use core::marker::PhantomData;
use core::str::FromStr;
use core::time::Duration;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use iceoryx2::config::Config;
use iceoryx2::node::NodeState;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::{
    ipc, FileName, Node, NodeBuilder, NodeName, PortFactory, SemanticString, ServiceName,
};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use crate::clock::monotonic_ns;
use crate::wait::Wait;

/// Subscriber buffer, in samples, of every service.
pub const SUBSCRIBER_BUFFER: usize = 64;
/// The most subscribers a service accepts (two consumers per stream and room for a
/// recorder).
pub const MAX_SUBSCRIBERS: usize = 4;
/// The most publishers a service accepts.
pub const MAX_PUBLISHERS: usize = 1;
/// The most nodes (processes) that may open one service.
pub const MAX_NODES: usize = 8;
/// The longest [`RunId`].
pub const MAX_RUN_ID_LEN: usize = 40;
/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";

type Svc = ipc::Service;

/// iceoryx2's zero-copy marker and its derive (`#[derive(ZeroCopySend)]`, with
/// `#[type_name("...")]`), re-exported so payload crates need not name iceoryx2.
pub use iceoryx2::prelude::ZeroCopySend;

/// What a port carries: any `Copy` zero-copy payload (`#[repr(C)]`, no pointers, no `Drop`).
/// Its [`service_name_of`] is its stable type name.
pub trait Payload: ZeroCopySend + Copy + fmt::Debug + 'static {}

impl<T: ZeroCopySend + Copy + fmt::Debug + 'static> Payload for T {}

/// The publish-subscribe service that carries `T`: `T`'s stable type name (its
/// `#[type_name("...")]`, else the Rust type path). Its event service is `<name>/event`.
pub fn service_name_of<T: Payload>() -> &'static str {
    // SAFETY: `type_name` is an unsafe trait fn only because implementors must keep it stable;
    // calling it has no precondition.
    unsafe { <T as ZeroCopySend>::type_name() }
}

#[cfg(test)]
fn event_name_of<T: Payload>() -> String {
    format!("{}/event", service_name_of::<T>())
}

/// The service of `T` for one key: `<type name>/<key>` (its event service
/// `<type name>/<key>/event`). A key is `[A-Za-z0-9_-]{1,40}` and not `event`.
pub fn keyed_service_name<T: Payload>(key: &str) -> Result<String, PortError> {
    let ok = !key.is_empty()
        && key.len() <= MAX_RUN_ID_LEN
        && key != "event"
        && key
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if !ok {
        return Err(PortError::InvalidKey(key.to_string()));
    }
    Ok(format!("{}/{key}", service_name_of::<T>()))
}

/// A service name with a `'static` lifetime (ports and their errors carry `&'static str`):
/// each distinct keyed name is leaked once, so the memory is bounded by the names a process
/// uses, not by how often it opens ports.
fn intern(name: String) -> &'static str {
    static NAMES: std::sync::Mutex<Vec<&'static str>> = std::sync::Mutex::new(Vec::new());
    let mut names = NAMES.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(n) = names.iter().find(|n| **n == name) {
        return n;
    }
    let leaked: &'static str = Box::leak(name.into_boxed_str());
    names.push(leaked);
    leaked
}

/// Whether a port may create its service or only open an existing one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Open {
    OrCreate,
    Existing,
}

/// Why a port operation failed. `cause` strings carry iceoryx2's own error.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PortError {
    /// Not `[A-Za-z0-9_-]{1,40}`.
    InvalidRunId(String),
    /// Not a valid iceoryx2 node name.
    InvalidProcessName(String),
    /// Not a valid key of a keyed service (`[A-Za-z0-9_-]{1,40}`, not `event`).
    InvalidKey(String),
    /// The run configuration could not be built.
    Config(String),
    /// The node could not be created.
    Node {
        /// The process name.
        process: String,
        /// iceoryx2's error.
        cause: String,
    },
    /// A service could not be opened or created.
    Service {
        /// The payload's service (`<type name>`) or its event service (`<type name>/event`).
        service: String,
        /// iceoryx2's error (`IncompatibleTypes`, `ExceedsMaxNumberOfNodes`, ...).
        cause: String,
    },
    /// A port could not be created.
    CreatePort {
        /// The payload's service.
        service: &'static str,
        /// `publisher`, `subscriber`, `notifier` or `listener`.
        port: &'static str,
        /// iceoryx2's error (`ExceedsMaxSupportedPublishers`, ...).
        cause: String,
    },
    /// Loaning or sending a sample failed.
    Send {
        /// The payload's service.
        service: &'static str,
        /// iceoryx2's error.
        cause: String,
    },
    /// Notifying the service's listeners failed (the sample itself was delivered).
    Notify {
        /// The payload's service.
        service: &'static str,
        /// iceoryx2's error.
        cause: String,
    },
    /// Receiving a sample failed.
    Receive {
        /// The payload's service.
        service: &'static str,
        /// iceoryx2's error.
        cause: String,
    },
    /// Waiting on the service's listener failed (for instance interrupted by a signal).
    Wait {
        /// The payload's service.
        service: &'static str,
        /// iceoryx2's error.
        cause: String,
    },
    /// [`Ports::cleanup_run`] found live nodes in the run and removed nothing.
    RunInUse {
        /// The run.
        run: String,
        /// Live nodes found.
        alive_nodes: usize,
    },
    /// [`Ports::cleanup_run`] failed.
    Cleanup {
        /// The run.
        run: String,
        /// What failed.
        cause: String,
    },
}

impl fmt::Display for PortError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PortError::InvalidRunId(s) => write!(
                f,
                "invalid run id `{s}`: expected 1 to {MAX_RUN_ID_LEN} characters of [A-Za-z0-9_-]"
            ),
            PortError::InvalidProcessName(s) => write!(f, "invalid process name `{s}`"),
            PortError::InvalidKey(s) => write!(
                f,
                "invalid service key `{s}`: expected 1 to {MAX_RUN_ID_LEN} characters of [A-Za-z0-9_-], not `event`"
            ),
            PortError::Config(c) => write!(f, "cannot build the iceoryx2 configuration: {c}"),
            PortError::Node { process, cause } => {
                write!(f, "cannot create the iceoryx2 node of `{process}`: {cause}")
            }
            PortError::Service { service, cause } => {
                write!(f, "cannot open service `{service}`: {cause}")
            }
            PortError::CreatePort {
                service,
                port,
                cause,
            } => {
                write!(
                    f,
                    "cannot create the {port} of service `{service}`: {cause}"
                )
            }
            PortError::Send { service, cause } => {
                write!(f, "cannot send on service `{service}`: {cause}")
            }
            PortError::Notify { service, cause } => {
                write!(
                    f,
                    "cannot notify the listeners of service `{service}`: {cause}"
                )
            }
            PortError::Receive { service, cause } => {
                write!(f, "cannot receive on service `{service}`: {cause}")
            }
            PortError::Wait { service, cause } => {
                write!(f, "cannot wait on service `{service}`: {cause}")
            }
            PortError::RunInUse { run, alive_nodes } => write!(
                f,
                "run `{run}` still has {alive_nodes} live node(s); nothing was removed"
            ),
            PortError::Cleanup { run, cause } => write!(f, "cannot clean up run `{run}`: {cause}"),
        }
    }
}

impl std::error::Error for PortError {}

/// The identity of one run: `[A-Za-z0-9_-]{1,40}`. Every process of the run opens its
/// [`Ports`] with the same id (pass it to child processes, e.g. on the command line).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct RunId(String);

impl RunId {
    /// Validates `s`.
    pub fn new(s: &str) -> Result<Self, PortError> {
        let ok = !s.is_empty()
            && s.len() <= MAX_RUN_ID_LEN
            && s.bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if ok {
            Ok(RunId(s.to_string()))
        } else {
            Err(PortError::InvalidRunId(s.to_string()))
        }
    }

    /// A fresh id `hil-<pid>-<ns base36>` (wall-clock ns, strictly increasing within a process,
    /// so ids generated in one process never repeat).
    pub fn generate() -> Self {
        static LAST: AtomicU64 = AtomicU64::new(0);
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        let mut prev = LAST.load(Ordering::Relaxed);
        let stamp = loop {
            let next = now.max(prev + 1);
            match LAST.compare_exchange_weak(prev, next, Ordering::Relaxed, Ordering::Relaxed) {
                Ok(_) => break next,
                Err(p) => prev = p,
            }
        };
        RunId(format!("hil-{}-{}", std::process::id(), base36(stamp)))
    }

    /// The id.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The iceoryx2 `global.prefix` of the run: `<run id>_`. Every shared-memory segment and
    /// file of the run starts with it.
    pub fn prefix(&self) -> String {
        format!("{}_", self.0)
    }
}

fn base36(mut v: u64) -> String {
    const DIGITS: &[u8; 36] = b"0123456789abcdefghijklmnopqrstuvwxyz";
    let mut out = Vec::with_capacity(13);
    loop {
        out.push(DIGITS[(v % 36) as usize]);
        v /= 36;
        if v == 0 {
            break;
        }
    }
    out.reverse();
    String::from_utf8(out).expect("ascii digits")
}

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl FromStr for RunId {
    type Err = PortError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        RunId::new(s)
    }
}

/// What [`Ports::cleanup_run`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes whose stale resources iceoryx2 removed.
    pub dead_nodes: usize,
    /// Dead nodes iceoryx2 could not clean (their files are removed anyway).
    pub failed_nodes: usize,
    /// Leftover files and directories removed by prefix (`/dev/shm` and the iceoryx2 root).
    pub removed: Vec<PathBuf>,
}

/// The iceoryx2 configuration of a run (isolated by its prefix, automatic cleanup off).
pub fn run_config(run: &RunId) -> Result<Config, PortError> {
    let mut config = Config::default();
    config.global.prefix =
        FileName::new(run.prefix().as_bytes()).map_err(|e| PortError::Config(format!("{e:?}")))?;
    config.global.node.cleanup_dead_nodes_on_creation = false;
    config.global.node.cleanup_dead_nodes_on_destruction = false;
    config.global.service.cleanup_dead_nodes_on_open = false;
    Ok(config)
}

/// One process's access to the services of a run: one iceoryx2 node.
pub struct Ports {
    node: Node<Svc>,
    run: RunId,
    process: String,
}

impl fmt::Debug for Ports {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Ports")
            .field("run", &self.run)
            .field("process", &self.process)
            .finish_non_exhaustive()
    }
}

impl Ports {
    /// Creates this process's node in `run`, named `process_name` (e.g. `plant`).
    pub fn open(run: &RunId, process_name: &str) -> Result<Ports, PortError> {
        let config = run_config(run)?;
        let name = NodeName::new(process_name)
            .map_err(|_| PortError::InvalidProcessName(process_name.to_string()))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .create::<Svc>()
            .map_err(|e| PortError::Node {
                process: process_name.to_string(),
                cause: format!("{e:?}"),
            })?;
        Ok(Ports {
            node,
            run: run.clone(),
            process: process_name.to_string(),
        })
    }

    /// The run.
    pub fn run(&self) -> &RunId {
        &self.run
    }

    /// The process name given to [`open`](Self::open).
    pub fn process_name(&self) -> &str {
        &self.process
    }

    /// The publisher of `T`'s service (at most one per service and run).
    pub fn publisher<T: Payload>(&self) -> Result<Publisher<T>, PortError> {
        self.publisher_on(service_name_of::<T>(), Open::OrCreate)
    }

    /// A subscriber of `T`'s service (at most [`MAX_SUBSCRIBERS`] per service and run).
    /// Receives samples published after it was created.
    pub fn subscriber<T: Payload>(&self) -> Result<Subscriber<T>, PortError> {
        self.subscriber_on(service_name_of::<T>(), Open::OrCreate)
    }

    /// The publisher of `T`'s service for one `key` ([`keyed_service_name::<T>(key)`](
    /// keyed_service_name)): one publisher per key, so several processes each publish their
    /// own stream of one payload type (for instance one status stream per process).
    pub fn keyed_publisher<T: Payload>(&self, key: &str) -> Result<Publisher<T>, PortError> {
        self.publisher_on(intern(keyed_service_name::<T>(key)?), Open::OrCreate)
    }

    /// A subscriber of `T`'s service for `key` (see [`keyed_publisher`](Self::keyed_publisher)).
    pub fn keyed_subscriber<T: Payload>(&self, key: &str) -> Result<Subscriber<T>, PortError> {
        self.subscriber_on(intern(keyed_service_name::<T>(key)?), Open::OrCreate)
    }

    /// A read-only observer of an *existing* service of `T` (`key`: a keyed one): a subscriber
    /// that never creates a service, so observing a run that is not there (or not yet) fails
    /// with [`PortError::Service`] instead of leaving files under the run's prefix. Like every
    /// subscriber it cannot slow the publisher: the service's safe overflow lets the publisher
    /// overwrite the oldest sample of a subscriber that does not read.
    pub fn observer<T: Payload>(&self, key: Option<&str>) -> Result<Subscriber<T>, PortError> {
        let name = match key {
            Some(k) => intern(keyed_service_name::<T>(k)?),
            None => service_name_of::<T>(),
        };
        self.subscriber_on(name, Open::Existing)
    }

    fn publisher_on<T: Payload>(
        &self,
        name: &'static str,
        open: Open,
    ) -> Result<Publisher<T>, PortError> {
        let service = self.pubsub::<T>(name, open)?;
        let publisher =
            service
                .publisher_builder()
                .create()
                .map_err(|e| PortError::CreatePort {
                    service: name,
                    port: "publisher",
                    cause: format!("{e:?}"),
                })?;
        let notifier = self
            .event(name, open)?
            .notifier_builder()
            .create()
            .map_err(|e| PortError::CreatePort {
                service: name,
                port: "notifier",
                cause: format!("{e:?}"),
            })?;
        Ok(Publisher {
            publisher,
            notifier,
            service,
            name,
            sent: 0,
        })
    }

    fn subscriber_on<T: Payload>(
        &self,
        name: &'static str,
        open: Open,
    ) -> Result<Subscriber<T>, PortError> {
        let service = self.pubsub::<T>(name, open)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(SUBSCRIBER_BUFFER)
            .create()
            .map_err(|e| PortError::CreatePort {
                service: name,
                port: "subscriber",
                cause: format!("{e:?}"),
            })?;
        let listener = self
            .event(name, open)?
            .listener_builder()
            .create()
            .map_err(|e| PortError::CreatePort {
                service: name,
                port: "listener",
                cause: format!("{e:?}"),
            })?;
        Ok(Subscriber {
            subscriber,
            listener,
            service,
            name,
            received: 0,
            skipped: 0,
            _t: PhantomData,
        })
    }

    fn pubsub<T: Payload>(
        &self,
        name: &'static str,
        open: Open,
    ) -> Result<PubSubFactory<Svc, T, ()>, PortError> {
        let builder = self
            .node
            .service_builder(&service_name(name)?)
            .publish_subscribe::<T>()
            .history_size(0)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .subscriber_max_borrowed_samples(1)
            .enable_safe_overflow(true)
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES);
        let r = match open {
            Open::OrCreate => builder.open_or_create().map_err(|e| format!("{e:?}")),
            Open::Existing => builder.open().map_err(|e| format!("{e:?}")),
        };
        r.map_err(|cause| PortError::Service {
            service: name.to_string(),
            cause,
        })
    }

    fn event(
        &self,
        name: &str,
        open: Open,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<Svc>, PortError> {
        let event_name = format!("{name}/event");
        let builder = self
            .node
            .service_builder(&service_name(&event_name)?)
            .event()
            .max_notifiers(MAX_PUBLISHERS)
            .max_listeners(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES);
        let r = match open {
            Open::OrCreate => builder.open_or_create().map_err(|e| format!("{e:?}")),
            Open::Existing => builder.open().map_err(|e| format!("{e:?}")),
        };
        r.map_err(|cause| PortError::Service {
            service: event_name.clone(),
            cause,
        })
    }

    /// Removes what `run` left behind: the stale resources of its dead nodes (through iceoryx2),
    /// then every file whose name starts with the run's prefix in `/dev/shm` and under the
    /// iceoryx2 root directory. Call it once every process of the run has exited (or before
    /// reusing a run id). Refuses, removing nothing, while any node of the run is alive,
    /// including one of this process: drop all [`Ports`] of the run first.
    pub fn cleanup_run(run: &RunId) -> Result<CleanupReport, PortError> {
        let config = run_config(run)?;
        let mut report = CleanupReport::default();
        let mut alive = 0usize;
        let mut dead = Vec::new();
        Node::<Svc>::list(&config, |state| {
            match state {
                NodeState::Alive(_) => alive += 1,
                NodeState::Dead(d) => dead.push(d),
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => (),
            }
            iceoryx2::prelude::CallbackProgression::Continue
        })
        .map_err(|e| PortError::Cleanup {
            run: run.to_string(),
            cause: format!("listing nodes: {e:?}"),
        })?;
        if alive > 0 {
            return Err(PortError::RunInUse {
                run: run.to_string(),
                alive_nodes: alive,
            });
        }
        for d in dead {
            match d.blocking_remove_stale_resources(Duration::from_millis(500)) {
                Ok(()) => report.dead_nodes += 1,
                Err(_) => report.failed_nodes += 1,
            }
        }
        let prefix = run.prefix();
        let root = PathBuf::from(config.global.root_path().to_string());
        for dir in [PathBuf::from(SHM_DIR), root] {
            remove_prefixed(&dir, &prefix, &mut report.removed).map_err(|e| {
                PortError::Cleanup {
                    run: run.to_string(),
                    cause: format!("{}: {e}", dir.display()),
                }
            })?;
        }
        Ok(report)
    }

    /// Removes the stale resources of the run's *dead* nodes only, leaving live nodes and their
    /// files alone. A process restarted into a running loop (a supervisor or bank after a
    /// crash) calls it before opening its ports: its dead predecessor still holds the service's
    /// only publisher slot (and subscriber and node slots) until someone cleans it. Returns how
    /// many dead nodes were cleaned (`removed` stays empty: files are iceoryx2's business here).
    pub fn cleanup_dead_nodes(run: &RunId) -> Result<CleanupReport, PortError> {
        let config = run_config(run)?;
        let mut report = CleanupReport::default();
        let mut dead = Vec::new();
        Node::<Svc>::list(&config, |state| {
            // Without its details iceoryx2 would clean with its *default* configuration
            // (outside this run's prefix): leave such a node to `cleanup_run`.
            if let NodeState::Dead(d) = state {
                if iceoryx2::node::NodeView::details(&d).is_some() {
                    dead.push(d);
                } else {
                    report.failed_nodes += 1;
                }
            }
            iceoryx2::prelude::CallbackProgression::Continue
        })
        .map_err(|e| PortError::Cleanup {
            run: run.to_string(),
            cause: format!("listing nodes: {e:?}"),
        })?;
        for d in dead {
            match d.blocking_remove_stale_resources(Duration::from_millis(500)) {
                Ok(()) => report.dead_nodes += 1,
                Err(_) => report.failed_nodes += 1,
            }
        }
        Ok(report)
    }

    /// The names of the live nodes of `run` (one per process or thread that opened
    /// [`Ports`]), sorted; empty when nothing of the run is alive.
    pub fn alive_nodes(run: &RunId) -> Result<Vec<String>, PortError> {
        let config = run_config(run)?;
        let mut names = Vec::new();
        Node::<Svc>::list(&config, |state| {
            if let NodeState::Alive(view) = state {
                let name = iceoryx2::node::NodeView::details(&view)
                    .as_ref()
                    .map_or_else(|| "?".to_string(), |d| d.name().to_string());
                names.push(name);
            }
            iceoryx2::prelude::CallbackProgression::Continue
        })
        .map_err(|e| PortError::Cleanup {
            run: run.to_string(),
            cause: format!("listing nodes: {e:?}"),
        })?;
        names.sort();
        Ok(names)
    }

    /// The runs of this user with at least one live node, each with its live nodes' names:
    /// found by the node files iceoryx2 writes under its root (`nodes/<id>/<prefix>node.details`),
    /// so only runs whose prefix [`RunId::prefix`] made are seen. Sorted by run id.
    pub fn list_runs() -> Vec<(RunId, Vec<String>)> {
        let Ok(config) = run_config(&RunId("x".to_string())) else {
            return Vec::new();
        };
        let nodes = PathBuf::from(config.global.root_path().to_string()).join("nodes");
        let mut runs: Vec<RunId> = Vec::new();
        for dir in std::fs::read_dir(&nodes).into_iter().flatten().flatten() {
            for f in std::fs::read_dir(dir.path())
                .into_iter()
                .flatten()
                .flatten()
            {
                let name = f.file_name().to_string_lossy().into_owned();
                let Some(id) = name.strip_suffix("_node.details") else {
                    continue;
                };
                if let Ok(run) = RunId::new(id) {
                    if !runs.contains(&run) {
                        runs.push(run);
                    }
                }
            }
        }
        runs.sort();
        runs.into_iter()
            .filter_map(|run| match Ports::alive_nodes(&run) {
                Ok(names) if !names.is_empty() => Some((run, names)),
                _ => None,
            })
            .collect()
    }

    /// Entries of `/dev/shm` and the iceoryx2 root (recursively) whose names start with the
    /// run's prefix: what [`cleanup_run`](Self::cleanup_run) would remove.
    pub fn run_files(run: &RunId) -> Vec<PathBuf> {
        let prefix = run.prefix();
        let mut out = Vec::new();
        let root = run_config(run)
            .map(|c| PathBuf::from(c.global.root_path().to_string()))
            .ok();
        for dir in std::iter::once(PathBuf::from(SHM_DIR)).chain(root) {
            list_prefixed(&dir, &prefix, &mut out);
        }
        out
    }
}

fn service_name(s: &str) -> Result<ServiceName, PortError> {
    ServiceName::new(s).map_err(|e| PortError::Service {
        service: s.to_string(),
        cause: format!("{e:?}"),
    })
}

/// Whether `name` is an iceoryx2 file of the run with `prefix`. The prefix alone is ambiguous
/// (run `a` has prefix `a_`, run `a_b` has `a_b_`), so the rest must look like what iceoryx2
/// 0.10 writes after the prefix: a 40-digit hex hash and `_`, a decimal id and `.`, or `node.`.
/// Another run's id always follows with `_`, and a run id is at most 40 characters, so no other
/// run's file matches.
fn is_run_file(name: &str, prefix: &str) -> bool {
    let Some(rest) = name.strip_prefix(prefix) else {
        return false;
    };
    let b = rest.as_bytes();
    let hash = b.len() > 40
        && b[..40]
            .iter()
            .all(|c| c.is_ascii_digit() || (b'a'..=b'f').contains(c))
        && b[40] == b'_';
    let digits = b.iter().take_while(|c| c.is_ascii_digit()).count();
    let id = digits > 0 && b.get(digits) == Some(&b'.');
    hash || id || rest.starts_with("node.")
}

/// The run ids that have iceoryx2 files directly in `dir` (e.g. [`SHM_DIR`]), sorted: what a
/// process that waits in vain for its peers can show, so a mistyped `--run-id` is seen. A
/// file name is `<run id>_<iceoryx2's part>`; a run id may itself contain `_`, so every split
/// is tried and the first one [`is_run_file`] accepts wins.
pub fn runs_in(dir: &Path) -> Vec<RunId> {
    let mut runs: Vec<RunId> = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return runs;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let run = name
            .match_indices('_')
            .map(|(i, _)| &name[..i])
            .filter(|id| id.len() <= MAX_RUN_ID_LEN)
            .find(|id| is_run_file(&name, &format!("{id}_")))
            .and_then(|id| RunId::new(id).ok());
        if let Some(run) = run {
            if !runs.contains(&run) {
                runs.push(run);
            }
        }
    }
    runs.sort();
    runs
}

fn list_prefixed(dir: &Path, prefix: &str, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let path = e.path();
        let is_dir = e.file_type().map(|t| t.is_dir()).unwrap_or(false);
        if is_run_file(&e.file_name().to_string_lossy(), prefix) {
            out.push(path);
        } else if is_dir {
            list_prefixed(&path, prefix, out);
        }
    }
}

fn remove_prefixed(dir: &Path, prefix: &str, removed: &mut Vec<PathBuf>) -> std::io::Result<()> {
    let mut found = Vec::new();
    list_prefixed(dir, prefix, &mut found);
    let mut parents = Vec::new();
    for path in found {
        let r = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        match r {
            Ok(()) => {
                if let Some(p) = path.parent() {
                    if p != dir && !parents.iter().any(|q: &PathBuf| q == p) {
                        parents.push(p.to_path_buf());
                    }
                }
                removed.push(path);
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => (),
            Err(e) => return Err(e),
        }
    }
    // A dead node's directory (`nodes/<node id>/`) is named by the node id only; once its
    // files of this run are gone, remove it if empty (node ids are unique, so it was ours).
    for p in parents {
        let numeric = p
            .file_name()
            .is_some_and(|n| n.to_string_lossy().bytes().all(|c| c.is_ascii_digit()));
        if numeric && std::fs::remove_dir(&p).is_ok() {
            removed.push(p);
        }
    }
    Ok(())
}

/// Sends the samples of one payload type. See [`Ports::publisher`].
pub struct Publisher<T: Payload> {
    publisher: iceoryx2::port::publisher::Publisher<Svc, T, ()>,
    notifier: Notifier<Svc>,
    service: PubSubFactory<Svc, T, ()>,
    name: &'static str,
    sent: u64,
}

impl<T: Payload> fmt::Debug for Publisher<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Publisher")
            .field("service", &self.name)
            .field("sent", &self.sent)
            .finish_non_exhaustive()
    }
}

impl<T: Payload> Publisher<T> {
    /// Copies `value` into a loaned shared-memory sample, sends it, then notifies its
    /// listeners. A subscriber whose buffer is full loses its oldest sample.
    ///
    /// Heap: iceoryx2 0.10 allocates one small `Rc` per loaned sample (its `ChunkMutSharedState`),
    /// so each send makes exactly one heap allocation (and frees it); nothing else allocates
    /// (`tests/no_alloc.rs`). Receiving and waiting allocate nothing.
    pub fn send(&mut self, value: &T) -> Result<(), PortError> {
        let name = self.name;
        let sample = self.publisher.loan_uninit().map_err(|e| PortError::Send {
            service: name,
            cause: format!("{e:?}"),
        })?;
        sample
            .write_payload(*value)
            .send()
            .map_err(|e| PortError::Send {
                service: name,
                cause: format!("{e:?}"),
            })?;
        self.sent += 1;
        self.notifier.notify().map_err(|e| PortError::Notify {
            service: name,
            cause: format!("{e:?}"),
        })?;
        Ok(())
    }

    /// The service: [`service_name_of::<T>()`](service_name_of).
    pub fn service_name(&self) -> &'static str {
        self.name
    }

    /// Samples sent so far.
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// Subscribers currently registered on the service (a launcher can wait for all peers before
    /// starting the clock).
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }
}

/// Receives the samples of one payload type. See [`Ports::subscriber`].
pub struct Subscriber<T: Payload> {
    subscriber: iceoryx2::port::subscriber::Subscriber<Svc, T, ()>,
    listener: Listener<Svc>,
    service: PubSubFactory<Svc, T, ()>,
    name: &'static str,
    received: u64,
    skipped: u64,
    _t: PhantomData<T>,
}

impl<T: Payload> fmt::Debug for Subscriber<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Subscriber")
            .field("service", &self.name)
            .field("received", &self.received)
            .field("skipped", &self.skipped)
            .finish_non_exhaustive()
    }
}

impl<T: Payload> Subscriber<T> {
    /// The oldest unread sample, copied out, or `None`. Does not touch the listener.
    pub fn try_recv(&mut self) -> Result<Option<T>, PortError> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => {
                self.received += 1;
                Ok(Some(*sample.payload()))
            }
            Ok(None) => Ok(None),
            Err(e) => Err(PortError::Receive {
                service: self.name,
                cause: format!("{e:?}"),
            }),
        }
    }

    /// Drains the buffer and returns the newest sample; the older ones are counted in
    /// [`skipped`](Self::skipped). Also drains pending notifications.
    pub fn latest(&mut self) -> Result<Option<T>, PortError> {
        let mut newest = None;
        while let Some(s) = self.try_recv()? {
            if newest.is_some() {
                self.skipped += 1;
            }
            newest = Some(s);
        }
        if newest.is_some() {
            self.drain_events()?;
        }
        Ok(newest)
    }

    /// The next sample, waiting by `strategy` until the absolute CLOCK_MONOTONIC `deadline_ns`
    /// (`None`: forever). `Ok(None)` means the deadline passed with nothing received (a sample
    /// that is already there is returned even after the deadline). With [`Wait::Event`] and
    /// [`Wait::Hybrid`] pending notifications are drained, so notifications never pile up and a
    /// stale one costs at most one extra poll. [`Wait::Window`] polls like [`Wait::Yield`]: the
    /// sleep before the window is the caller's ([`Wait::open_window`] with the expected
    /// arrival), since only the caller knows the grid instant.
    pub fn wait(
        &mut self,
        strategy: &Wait,
        deadline_ns: Option<u64>,
    ) -> Result<Option<T>, PortError> {
        let uses_events = strategy.uses_events();
        // The loop's first look (a sample already there waited for it from here at most;
        // a late window is the sleep's, `LateWakeLog`).
        crate::offcpu::poll_unknown();
        if strategy.polls() {
            crate::offcpu::polled(monotonic_ns());
        }
        if let Some(s) = self.try_recv()? {
            if uses_events {
                self.drain_events()?;
            }
            return Ok(Some(s));
        }
        let expired = |now: u64| deadline_ns.is_some_and(|d| now >= d);
        match *strategy {
            Wait::Spin | Wait::Yield | Wait::Window { .. } => loop {
                // Each look at the clock marks the loop running (`offcpu::unseen_ns`, and
                // the gaps between looks, `offcpu::poll_gaps_ns`).
                let now = monotonic_ns();
                crate::offcpu::polled(now);
                if expired(now) {
                    return Ok(None);
                }
                if *strategy == Wait::Spin {
                    core::hint::spin_loop();
                } else {
                    // A yield runs a sibling of the same priority until it sleeps: its time,
                    // not this thread's want of the CPU (out of the off-CPU measure, where a
                    // sibling may share the CPU).
                    crate::offcpu::poll_yield();
                }
                if let Some(s) = self.try_recv()? {
                    return Ok(Some(s));
                }
            },
            Wait::Event => self.wait_event(deadline_ns),
            Wait::Hybrid { spin_ns } => {
                let spin_until = monotonic_ns().saturating_add(spin_ns);
                let spin_until = deadline_ns.map_or(spin_until, |d| d.min(spin_until));
                loop {
                    if let Some(s) = self.try_recv()? {
                        self.drain_events()?;
                        return Ok(Some(s));
                    }
                    let now = monotonic_ns();
                    crate::offcpu::polled(now);
                    if now >= spin_until {
                        break;
                    }
                    core::hint::spin_loop();
                }
                self.wait_event(deadline_ns)
            }
        }
    }

    /// [`wait`](Self::wait), with a polling window that ends at `window_end_ns`: a
    /// [`Wait::Window`] polls only until then (a peer that is late by more than the window
    /// must not keep this thread spinning at SCHED_FIFO, which the kernel would throttle)
    /// and then blocks on the service's event until `deadline_ns`. Without a window (`None`:
    /// the handshake, lockstep, a probe) it blocks at once. Other strategies ignore
    /// `window_end_ns`.
    pub fn wait_windowed(
        &mut self,
        strategy: &Wait,
        window_end_ns: Option<u64>,
        deadline_ns: u64,
    ) -> Result<Option<T>, PortError> {
        match (strategy, window_end_ns) {
            (Wait::Window { .. }, Some(end)) => {
                if let Some(s) = self.wait(strategy, Some(end.min(deadline_ns)))? {
                    return Ok(Some(s));
                }
                self.wait_event(Some(deadline_ns))
            }
            (Wait::Window { .. }, None) => self.wait_event(Some(deadline_ns)),
            _ => self.wait(strategy, Some(deadline_ns)),
        }
    }

    fn wait_event(&mut self, deadline_ns: Option<u64>) -> Result<Option<T>, PortError> {
        // Blocked, not polling: a wake-up's latency is not time the loop failed to run.
        crate::offcpu::poll_unknown();
        loop {
            // A sample is always delivered before its notification: check, then block.
            if let Some(s) = self.try_recv()? {
                return Ok(Some(s));
            }
            // Blocked, not wanting the CPU: out of the loop's off-CPU measure.
            let r = match deadline_ns {
                None => crate::offcpu::blocking(|| self.listener.blocking_wait(|_| {})),
                Some(d) => {
                    let now = monotonic_ns();
                    if now >= d {
                        return Ok(None);
                    }
                    crate::offcpu::blocking(|| {
                        self.listener
                            .timed_wait(|_| {}, Duration::from_nanos(d - now))
                    })
                }
            };
            r.map_err(|e| PortError::Wait {
                service: self.name,
                cause: format!("{e:?}"),
            })?;
        }
    }

    fn drain_events(&mut self) -> Result<(), PortError> {
        self.listener
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(|e| PortError::Wait {
                service: self.name,
                cause: format!("{e:?}"),
            })
    }

    /// The service: [`service_name_of::<T>()`](service_name_of).
    pub fn service_name(&self) -> &'static str {
        self.name
    }

    /// Samples received so far (including skipped ones).
    pub fn received(&self) -> u64 {
        self.received
    }

    /// Samples [`latest`](Self::latest) discarded in favour of a newer one.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Publishers currently registered on the service.
    pub fn publisher_count(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids() {
        for ok in ["a", "hil-1-x", "A_b-9", &"x".repeat(40)] {
            assert_eq!(ok.parse::<RunId>().unwrap().as_str(), ok);
        }
        for bad in ["", "a.b", "a/b", "a b", "ü", &"x".repeat(41)] {
            assert!(matches!(
                bad.parse::<RunId>(),
                Err(PortError::InvalidRunId(_))
            ));
        }
        let a = RunId::generate();
        let b = RunId::generate();
        assert_ne!(a, b);
        assert!(a
            .as_str()
            .starts_with(&format!("hil-{}-", std::process::id())));
        assert_eq!(a.to_string().parse::<RunId>().unwrap(), a);
        assert_eq!(base36(0), "0");
        assert_eq!(base36(36 * 36 + 35), "10z");
    }

    #[test]
    fn run_file_names_are_unambiguous() {
        let h = "0354a209029e7d094a819e2d4030ea331e6caaf0";
        let a = "a_";
        assert!(is_run_file(&format!("a_{h}_396140984849.data"), a));
        assert!(is_run_file("a_316912822334980596339262359191.event", a));
        assert!(is_run_file("a_node.details", a));
        assert!(is_run_file(&format!("a_{h}_node.0_10_0.global_mgmt"), a));
        // Files of runs `a_b`, `a_1`, `a_node` and `ab`.
        assert!(!is_run_file(&format!("a_b_{h}_1.data"), a));
        assert!(!is_run_file("a_1_316912822334980596339262359191.event", a));
        assert!(!is_run_file("a_node_node.details", a));
        assert!(!is_run_file("ab_node.details", a));
        assert!(!is_run_file("iox2_node.details", a));
    }

    #[test]
    fn runs_in_names_every_run_once() {
        let dir = std::env::temp_dir().join(format!("runs-in-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let h = "0354a209029e7d094a819e2d4030ea331e6caaf0";
        for f in [
            format!("a_{h}_396140984849.data"),
            "a_node.details".to_string(),
            format!("a_b_{h}_1.data"),
            "a_1_316912822334980596339262359191.event".to_string(),
            "a_node_node.details".to_string(),
            "sem.something".to_string(),
            "iox2_unrelated".to_string(),
        ] {
            std::fs::write(dir.join(f), b"").unwrap();
        }
        let runs: Vec<String> = runs_in(&dir).iter().map(|r| r.to_string()).collect();
        assert_eq!(runs, ["a", "a_1", "a_b", "a_node"]);
        assert!(runs_in(&dir.join("absent")).is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn service_names_come_from_the_type() {
        #[derive(Debug, Clone, Copy, ZeroCopySend)]
        #[repr(C)]
        #[type_name("test::Named.v3")]
        struct Named {
            v: u64,
        }
        #[derive(Debug, Clone, Copy, ZeroCopySend)]
        #[repr(C)]
        struct Unnamed {
            v: u64,
        }
        let _ = (Named { v: 0 }.v, Unnamed { v: 0 }.v);
        assert_eq!(service_name_of::<Named>(), "test::Named.v3");
        assert_eq!(event_name_of::<Named>(), "test::Named.v3/event");
        assert!(service_name_of::<Unnamed>().ends_with("Unnamed"));
        assert!(service_name(service_name_of::<Named>()).is_ok());
    }
}
