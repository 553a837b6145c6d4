//! The rig's thin layer over iceoryx2: nodes in a domain, publishers that wake their
//! subscribers, subscribers that can wait for arrival, and the clean-up of dead nodes.
//!
//! Every data service `S` has a companion event service `S.ready`: a [`Pub`] notifies it
//! after each send, and a [`Sub`] can block on it, so processes wake on arrival instead of
//! spinning. Service settings (buffer, history) are fixed per service here, in one place,
//! so publishers and subscribers always agree.

use std::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::node::NodeState;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

/// An error of the IPC layer, with what was being done.
#[derive(Debug, thiserror::Error)]
#[error("{what}: {msg}")]
pub struct IpcError {
    /// What was being done.
    pub what: String,
    /// The underlying error.
    pub msg: String,
}

fn err(what: impl Into<String>, e: impl std::fmt::Debug) -> IpcError {
    IpcError {
        what: what.into(),
        msg: format!("{e:?}"),
    }
}

/// The iceoryx2 config of a domain: the prefix separates rigs and tests.
pub fn domain_config(domain: &str) -> Result<Config, IpcError> {
    let mut cfg = Config::default();
    cfg.global.prefix =
        FileName::new(domain.as_bytes()).map_err(|e| err(format!("domain {domain:?}"), e))?;
    Ok(cfg)
}

/// A node of the rig.
pub struct RigNode {
    node: Node<ipc::Service>,
}

/// How many samples a subscriber buffers, and the history a late subscriber gets.
fn qos(service: &str) -> (usize, usize) {
    if service.ends_with("/health") || service == crate::wire::services::SUPERVISOR {
        (4, 1)
    } else {
        (64, 0)
    }
}

impl RigNode {
    /// Creates the node `name` in `domain`. Signals are left to the process.
    pub fn new(domain: &str, name: &str) -> Result<Self, IpcError> {
        set_log_level(LogLevel::Warn);
        let cfg = domain_config(domain)?;
        let node_name = NodeName::new(name).map_err(|e| err(format!("node name {name:?}"), e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| err(format!("create node {name} in domain {domain}"), e))?;
        Ok(Self { node })
    }

    fn events(
        &self,
        service: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
        let name = crate::wire::services::ready(service);
        let sn = ServiceName::new(&name).map_err(|e| err(format!("service {name}"), e))?;
        self.node
            .service_builder(&sn)
            .event()
            .max_listeners(16)
            .max_notifiers(16)
            .open_or_create()
            .map_err(|e| err(format!("open event service {name}"), e))
    }

    fn data<T: std::fmt::Debug + ZeroCopySend + 'static>(
        &self,
        service: &str,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        IpcError,
    > {
        let sn = ServiceName::new(service).map_err(|e| err(format!("service {service}"), e))?;
        let (buffer, history) = qos(service);
        self.node
            .service_builder(&sn)
            .publish_subscribe::<T>()
            .history_size(history)
            .subscriber_max_buffer_size(buffer)
            .enable_safe_overflow(true)
            .max_publishers(4)
            .max_subscribers(16)
            .open_or_create()
            .map_err(|e| err(format!("open service {service}"), e))
    }

    /// A publisher on `service` that wakes its subscribers.
    pub fn publisher<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
        &self,
        service: &str,
    ) -> Result<Pub<T>, IpcError> {
        let publisher = self
            .data::<T>(service)?
            .publisher_builder()
            .create()
            .map_err(|e| err(format!("publisher on {service}"), e))?;
        let notifier = self
            .events(service)?
            .notifier_builder()
            .create()
            .map_err(|e| err(format!("notifier on {service}"), e))?;
        Ok(Pub {
            publisher,
            notifier,
            service: service.to_string(),
        })
    }

    /// A subscriber on `service` that can wait for arrival.
    pub fn subscriber<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
        &self,
        service: &str,
    ) -> Result<Sub<T>, IpcError> {
        let subscriber = self
            .data::<T>(service)?
            .subscriber_builder()
            .create()
            .map_err(|e| err(format!("subscriber on {service}"), e))?;
        let listener = self
            .events(service)?
            .listener_builder()
            .create()
            .map_err(|e| err(format!("listener on {service}"), e))?;
        Ok(Sub {
            subscriber,
            listener,
            service: service.to_string(),
        })
    }
}

/// A publisher with its wake-up notifier.
pub struct Pub<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    service: String,
}

impl<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> Pub<T> {
    /// Sends a copy of `value` and wakes the subscribers.
    pub fn send(&self, value: T) -> Result<(), IpcError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| err(format!("loan on {}", self.service), e))?;
        sample
            .write_payload(value)
            .send()
            .map_err(|e| err(format!("send on {}", self.service), e))?;
        self.notifier
            .notify()
            .map_err(|e| err(format!("notify on {}", self.service), e))?;
        Ok(())
    }
}

/// A subscriber with its wake-up listener.
pub struct Sub<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
    service: String,
}

impl<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> Sub<T> {
    /// The next buffered sample, if any.
    pub fn try_recv(&self) -> Result<Option<T>, IpcError> {
        match self.subscriber.receive() {
            Ok(Some(s)) => Ok(Some(*s)),
            Ok(None) => Ok(None),
            Err(e) => Err(err(format!("receive on {}", self.service), e)),
        }
    }

    /// Every buffered sample, oldest first.
    pub fn drain(&self) -> Result<Vec<T>, IpcError> {
        let mut v = Vec::new();
        while let Some(s) = self.try_recv()? {
            v.push(s);
        }
        Ok(v)
    }

    /// Blocks until a sample is buffered or `timeout` passes; returns whether one is.
    ///
    /// A notification can be left over from a sample already taken with `try_recv`, so a
    /// wake-up is only believed when a sample is there; otherwise it waits again for the
    /// rest of the timeout.
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            if self
                .subscriber
                .has_samples()
                .map_err(|e| err(format!("poll {}", self.service), e))?
            {
                let _ = self.listener.try_wait(|_| {});
                return Ok(true);
            }
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return Ok(false);
            }
            match self.listener.timed_wait(|_| {}, left) {
                Ok(_) => {}
                // A signal (SIGTERM from `float up`) interrupts the wait: not an error, the
                // caller checks the termination flag.
                Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => {
                    return Ok(false)
                }
                Err(e) => return Err(err(format!("wait on {}", self.service), e)),
            }
        }
    }
}

/// Removes the stale resources of dead nodes in `domain`; returns how many nodes were
/// cleaned.
pub fn clean_dead_nodes(domain: &str) -> Result<usize, IpcError> {
    let cfg = domain_config(domain)?;
    let mut n = 0;
    Node::<ipc::Service>::list(&cfg, |state| {
        if let NodeState::<ipc::Service>::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                n += 1;
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| err(format!("list nodes of domain {domain}"), e))?;
    Ok(n)
}

/// Names of the live nodes of `domain`.
pub fn alive_nodes(domain: &str) -> Result<Vec<String>, IpcError> {
    let cfg = domain_config(domain)?;
    let mut v = Vec::new();
    Node::<ipc::Service>::list(&cfg, |state| {
        if let NodeState::<ipc::Service>::Alive(view) = state {
            if let Some(d) = iceoryx2::node::NodeView::details(&view) {
                v.push(d.name().to_string());
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| err(format!("list nodes of domain {domain}"), e))?;
    Ok(v)
}

/// Monotonic time (ns) on this host (`CLOCK_MONOTONIC`): the clock of every `sent_ns`
/// and of the realtime plant's ticks, shared by all processes of one host.
pub fn now_ns() -> u64 {
    #[repr(C)]
    struct Timespec {
        tv_sec: i64,
        tv_nsec: i64,
    }
    extern "C" {
        fn clock_gettime(clk: i32, tp: *mut Timespec) -> i32;
    }
    const CLOCK_MONOTONIC: i32 = 1;
    let mut ts = Timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec into the valid memory it is given.
    unsafe {
        clock_gettime(CLOCK_MONOTONIC, &mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

static TERMINATE: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

extern "C" fn on_signal(_sig: i32) {
    TERMINATE.store(true, std::sync::atomic::Ordering::SeqCst);
}

/// Installs handlers for SIGINT and SIGTERM that set the termination flag.
pub fn install_termination_handler() {
    extern "C" {
        fn signal(sig: i32, handler: extern "C" fn(i32)) -> usize;
    }
    const SIGINT: i32 = 2;
    const SIGTERM: i32 = 15;
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        signal(SIGINT, on_signal);
        signal(SIGTERM, on_signal);
    }
}

/// Whether SIGINT or SIGTERM was received.
pub fn termination_requested() -> bool {
    TERMINATE.load(std::sync::atomic::Ordering::SeqCst)
}

/// Asks the kernel to send SIGTERM to this process when its parent dies, so no process of
/// the rig outlives `float up`. Call first thing in `main`.
pub fn die_with_parent() {
    extern "C" {
        fn prctl(option: i32, arg2: u64, arg3: u64, arg4: u64, arg5: u64) -> i32;
        fn getppid() -> i32;
    }
    const PR_SET_PDEATHSIG: i32 = 1;
    const SIGTERM: u64 = 15;
    // SAFETY: prctl(PR_SET_PDEATHSIG) only sets a flag of this process.
    unsafe {
        prctl(PR_SET_PDEATHSIG, SIGTERM, 0, 0, 0);
        if getppid() == 1 {
            // The parent died before the flag was set.
            TERMINATE.store(true, std::sync::atomic::Ordering::SeqCst);
        }
    }
}

/// Publishes a process's health, at most every `every` calls unless forced.
pub struct HealthPub {
    publisher: Pub<crate::wire::Health>,
    /// The health being kept up to date.
    pub health: crate::wire::Health,
    calls: u64,
    every: u64,
}

impl HealthPub {
    /// A health publisher for `process` on `node`.
    pub fn new(node: &RigNode, process: &str, every: u64) -> Result<Self, IpcError> {
        Ok(Self {
            publisher: node.publisher(&crate::wire::services::health(process))?,
            health: crate::wire::Health::default(),
            calls: 0,
            every: every.max(1),
        })
    }

    /// Sets the state and message and publishes at once.
    pub fn set(&mut self, state: u8, msg: &str) -> Result<(), IpcError> {
        self.health.state = state;
        crate::wire::set_msg(&mut self.health.msg, msg);
        self.publish()
    }

    /// Publishes now.
    pub fn publish(&mut self) -> Result<(), IpcError> {
        self.health.stamp.sent_ns = now_ns();
        self.publisher.send(self.health)
    }

    /// Publishes every `every` calls.
    pub fn tick(&mut self) -> Result<(), IpcError> {
        self.calls += 1;
        if self.calls.is_multiple_of(self.every) {
            self.publish()?;
        }
        Ok(())
    }
}

/// Health states.
pub mod health_state {
    /// Setting up.
    pub const STARTING: u8 = 0;
    /// Every port created; waiting for data.
    pub const READY: u8 = 1;
    /// Cycling.
    pub const RUNNING: u8 = 2;
    /// In its safe state.
    pub const SAFE: u8 = 3;
    /// Stopped cleanly.
    pub const STOPPED: u8 = 4;
    /// Failed.
    pub const FAILED: u8 = 5;
}

/// The command line every rig process takes: `--rig RIG.toml [--run-dir DIR]`.
#[derive(Debug, Clone)]
pub struct ProcArgs {
    /// The rig configuration.
    pub rig: std::path::PathBuf,
    /// Where the process writes its records (the run folder of `float up`).
    pub run_dir: Option<std::path::PathBuf>,
    /// Other `--key value` pairs.
    pub extra: Vec<(String, String)>,
}

impl ProcArgs {
    /// Parses the process's arguments; exits with code 2 and a usage line on bad ones.
    pub fn parse(process: &str) -> Self {
        let mut rig = None;
        let mut run_dir = None;
        let mut extra = Vec::new();
        let mut it = std::env::args().skip(1);
        while let Some(a) = it.next() {
            let Some(key) = a.strip_prefix("--") else {
                Self::usage(process, &format!("unexpected argument {a:?}"));
            };
            let Some(v) = it.next() else {
                Self::usage(process, &format!("--{key} needs a value"));
            };
            match key {
                "rig" => rig = Some(std::path::PathBuf::from(v)),
                "run-dir" => run_dir = Some(std::path::PathBuf::from(v)),
                _ => extra.push((key.to_string(), v)),
            }
        }
        let Some(rig) = rig else {
            Self::usage(process, "--rig is required");
        };
        Self {
            rig,
            run_dir,
            extra,
        }
    }

    fn usage(process: &str, msg: &str) -> ! {
        eprintln!("{process}: {msg}\nusage: {process} --rig RIG.toml [--run-dir DIR]");
        std::process::exit(2)
    }

    /// The value of an extra `--key`.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.extra
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}
