//! The rig's thin layer over iceoryx2: nodes in a domain, publishers that wake their
//! subscribers, subscribers that can wait for arrival, and the clean-up of dead nodes.
//!
//! Every data service `S` has a companion event service `S.ready`: a [`Pub`] notifies it
//! after each send, and a [`Sub`] can block on it, so processes wake on arrival instead of
//! spinning. Service settings (buffer, history) are fixed per service here, in one place,
//! so publishers and subscribers always agree.
//!
//! How a [`Sub`] waits is the node's [`WaitMode`] (the rig's `[timing] wait`): `event`
//! blocks on the notification, `spin` busy-polls, `hybrid` spins a short while and then
//! blocks. Publishers notify in every mode (a blocking subscriber may listen).
//! [`RigNode::for_process`] also pins the process to its CPU of `[timing] placement`, and
//! [`TickLog`] writes the per-tick timing records `float bench` reads.

use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};

use iceoryx2::config::Config;
use iceoryx2::node::NodeState;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::rig::RigConfig;
pub use crate::rig::WaitMode;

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
    wait: WaitMode,
    spin: Duration,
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
        Ok(Self {
            node,
            wait: WaitMode::Event,
            spin: Duration::ZERO,
        })
    }

    /// The node of rig process `process`: pins the calling thread (call it first thing,
    /// before any thread is started, so every later thread inherits the CPU) to its CPU
    /// of `[timing] placement`, and makes its ports wait as `[timing] wait` says.
    pub fn for_process(rig: &RigConfig, process: &str) -> Result<Self, IpcError> {
        let cpu = rig
            .timing
            .cpu_of(process)
            .map_err(|e| err(format!("placement of {process}"), e))?;
        if let Some(c) = cpu {
            pin_to_cpu(c).map_err(|e| err(format!("pin {process} to CPU {c}"), e))?;
        }
        if rig.timing.lock_memory {
            lock_memory().map_err(|e| err(format!("mlockall for {process}"), e))?;
        }
        if rig.timing.fifo_priority > 0 {
            let p = rig.timing.fifo_priority;
            set_fifo(p).map_err(|e| err(format!("SCHED_FIFO {p} for {process}"), e))?;
        }
        Ok(Self::new(&rig.domain, process)?.with_wait(rig.timing.wait, rig.timing.hybrid_spin()))
    }

    /// Ports created from now on wait with `mode` (`spin`: spin time of `hybrid`).
    pub fn with_wait(mut self, mode: WaitMode, spin: Duration) -> Self {
        self.wait = mode;
        self.spin = spin;
        self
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
        let mut s = self.reader::<T>(service)?;
        s.listener = Some(
            self.events(service)?
                .listener_builder()
                .create()
                .map_err(|e| err(format!("listener on {service}"), e))?,
        );
        Ok(s)
    }

    /// A subscriber on `service` that is only drained, never waited on: it has no
    /// listener, so publishers wake nobody for it (every notification is a system call on
    /// the publisher's path). [`Sub::wait`] on it polls.
    pub fn reader<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
        &self,
        service: &str,
    ) -> Result<Sub<T>, IpcError> {
        let subscriber = self
            .data::<T>(service)?
            .subscriber_builder()
            .create()
            .map_err(|e| err(format!("subscriber on {service}"), e))?;
        let listener = None;
        Ok(Sub {
            subscriber,
            listener,
            wait: self.wait,
            spin: self.spin,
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
    /// Sends a copy of `value` and wakes the subscribers. The notification follows the
    /// sample, so a spinning subscriber sees the sample before it; it is sent whatever the
    /// node's wait mode, for subscribers that block (the replay source, tools).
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

/// A subscriber with its wake-up listener (none for a [`RigNode::reader`]).
pub struct Sub<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    listener: Option<Listener<ipc::Service>>,
    wait: WaitMode,
    spin: Duration,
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

    fn has_samples(&self) -> Result<bool, IpcError> {
        self.subscriber
            .has_samples()
            .map_err(|e| err(format!("poll {}", self.service), e))
    }

    /// Waits until a sample is buffered or `timeout` passes; returns whether one is. How
    /// it waits is the node's [`WaitMode`]: `event` blocks on the notification, `spin`
    /// polls until the timeout (or SIGTERM), `hybrid` polls for its spin time, then blocks.
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        let deadline = Instant::now() + timeout;
        match self.wait {
            WaitMode::Event => self.block(deadline),
            WaitMode::Spin => self.spin_until(deadline),
            WaitMode::Hybrid => {
                if self.spin_until(deadline.min(Instant::now() + self.spin))? {
                    // Take the notification of this sample too, so the next blocking wait
                    // does not wake on it.
                    if let Some(l) = &self.listener {
                        let _ = l.try_wait(|_| {});
                    }
                    return Ok(true);
                }
                self.block(deadline)
            }
        }
    }

    /// Polls until a sample is buffered, `deadline` passes or SIGTERM comes.
    fn spin_until(&self, deadline: Instant) -> Result<bool, IpcError> {
        loop {
            if self.has_samples()? {
                return Ok(true);
            }
            if termination_requested() || Instant::now() >= deadline {
                return Ok(false);
            }
            std::hint::spin_loop();
        }
    }

    /// Blocks until a sample is buffered or `deadline` passes.
    ///
    /// A notification can be left over from a sample already taken with `try_recv`, so a
    /// wake-up is only believed when a sample is there; otherwise it waits again for the
    /// rest of the timeout.
    fn block(&self, deadline: Instant) -> Result<bool, IpcError> {
        let Some(listener) = &self.listener else {
            // A reader: poll, sleeping a little in between.
            loop {
                if self.has_samples()? {
                    return Ok(true);
                }
                if termination_requested() || Instant::now() >= deadline {
                    return Ok(false);
                }
                std::thread::sleep(Duration::from_micros(200));
            }
        };
        loop {
            if self.has_samples()? {
                let _ = listener.try_wait(|_| {});
                return Ok(true);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(false);
            }
            match listener.timed_wait(|_| {}, left) {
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

/// A CPU set as `sched_{get,set}affinity` take it (1024 CPUs).
#[repr(C)]
struct CpuSet([u64; 16]);

extern "C" {
    fn sched_getaffinity(pid: i32, size: usize, mask: *mut CpuSet) -> i32;
    fn sched_setaffinity(pid: i32, size: usize, mask: *const CpuSet) -> i32;
}

/// The CPUs this thread may run on, ascending (all of 0..N if the kernel does not say).
pub fn allowed_cpus() -> Vec<usize> {
    let mut set = CpuSet([0; 16]);
    // SAFETY: the kernel writes at most `size` bytes into the valid set it is given.
    let r = unsafe { sched_getaffinity(0, std::mem::size_of::<CpuSet>(), &mut set) };
    if r != 0 {
        let n = std::thread::available_parallelism().map_or(1, |n| n.get());
        return (0..n).collect();
    }
    (0..1024)
        .filter(|c| set.0[c / 64] & (1u64 << (c % 64)) != 0)
        .collect()
}

/// Puts the calling thread under `SCHED_FIFO` at `priority` (1-99); threads it starts
/// later inherit it.
pub fn set_fifo(priority: u8) -> Result<(), String> {
    #[repr(C)]
    struct SchedParam {
        priority: i32,
    }
    extern "C" {
        fn sched_setscheduler(pid: i32, policy: i32, param: *const SchedParam) -> i32;
    }
    const SCHED_FIFO: i32 = 1;
    let param = SchedParam {
        priority: i32::from(priority),
    };
    // SAFETY: sched_setscheduler reads the valid parameter it is given.
    let r = unsafe { sched_setscheduler(0, SCHED_FIFO, &param) };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error().to_string())
    }
}

/// Locks the process's current and future memory in RAM (`mlockall`).
pub fn lock_memory() -> Result<(), String> {
    extern "C" {
        fn mlockall(flags: i32) -> i32;
    }
    const MCL_CURRENT: i32 = 1;
    const MCL_FUTURE: i32 = 2;
    // SAFETY: mlockall takes flags only.
    let r = unsafe { mlockall(MCL_CURRENT | MCL_FUTURE) };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error().to_string())
    }
}

/// Pins the calling thread to `cpu` (threads it starts later inherit it).
pub fn pin_to_cpu(cpu: usize) -> Result<(), String> {
    if cpu >= 1024 {
        return Err(format!("CPU {cpu} is out of range"));
    }
    let mut set = CpuSet([0; 16]);
    set.0[cpu / 64] |= 1u64 << (cpu % 64);
    // SAFETY: sched_setaffinity reads the valid set it is given.
    let r = unsafe { sched_setaffinity(0, std::mem::size_of::<CpuSet>(), &set) };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error().to_string())
    }
}

/// One cycle of one process, as `float bench` reads it (all times [`now_ns`]; 0 = none).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TickRecord {
    /// The hardware tick the cycle is for.
    pub tick: u64,
    /// The plant: when the tick was due. Others: 0.
    pub due_ns: u64,
    /// The cycle began: the plant woke for the tick; the others took their input.
    pub start_ns: u64,
    /// The input that ends this process's hop was taken: the plant, the valve command of
    /// this tick; the actuator, the supervisor's command of this tick; the others, their
    /// input (= `start_ns`). 0: it did not come in time.
    pub recv_ns: u64,
    /// The `sent_ns` stamped on the output (just before it was published).
    pub sent_ns: u64,
    /// The cycle's work: from taking the input to stamping the output (publishing not
    /// included: a woken subscriber may preempt the publisher). The plant: its whole
    /// busy time in the tick (frames, publishing, records, physics), the wait for the
    /// actuation excluded.
    pub compute_ns: u64,
}

const TICK_MAGIC: &[u8; 8] = b"FLTTICK1";

/// The per-tick timing records of one process, `timing_<process>.bin` in the run folder,
/// written only when the rig's `[timing] record` is set (otherwise every call is a no-op).
/// Each record is written out as it is pushed (one `write` of 48 bytes, after the tick's
/// samples are sent), so a killed process loses none; a restarted process appends to its
/// file.
pub struct TickLog {
    out: Option<std::io::BufWriter<std::fs::File>>,
}

impl TickLog {
    /// The log of `process`, or a no-op log without `[timing] record` or a run folder.
    pub fn create(rig: &RigConfig, run_dir: Option<&Path>, process: &str) -> std::io::Result<Self> {
        let Some(dir) = run_dir.filter(|_| rig.timing.record) else {
            return Ok(Self { out: None });
        };
        let path = dir.join(format!("timing_{process}.bin"));
        let f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)?;
        let empty = f.metadata()?.len() == 0;
        let mut out = std::io::BufWriter::with_capacity(256, f);
        if empty {
            out.write_all(TICK_MAGIC)?;
        }
        Ok(Self { out: Some(out) })
    }

    /// Whether records are written.
    pub fn enabled(&self) -> bool {
        self.out.is_some()
    }

    /// Appends one record.
    #[inline]
    pub fn push(&mut self, r: &TickRecord) -> std::io::Result<()> {
        let Some(out) = self.out.as_mut() else {
            return Ok(());
        };
        let mut b = [0u8; 48];
        for (i, v) in [
            r.tick,
            r.due_ns,
            r.start_ns,
            r.recv_ns,
            r.sent_ns,
            r.compute_ns,
        ]
        .iter()
        .enumerate()
        {
            b[8 * i..8 * i + 8].copy_from_slice(&v.to_le_bytes());
        }
        out.write_all(&b)?;
        out.flush()
    }

    /// Writes the buffered records out.
    pub fn flush(&mut self) -> std::io::Result<()> {
        match self.out.as_mut() {
            Some(o) => o.flush(),
            None => Ok(()),
        }
    }
}

/// Reads a file written by [`TickLog`] (a torn last record is dropped).
pub fn read_tick_log(path: &Path) -> std::io::Result<Vec<TickRecord>> {
    let b = std::fs::read(path)?;
    if b.len() < 8 || &b[..8] != TICK_MAGIC {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("{}: not a tick log", path.display()),
        ));
    }
    let u = |c: &[u8], i: usize| u64::from_le_bytes(c[8 * i..8 * i + 8].try_into().unwrap());
    Ok(b[8..]
        .chunks_exact(48)
        .map(|c| TickRecord {
            tick: u(c, 0),
            due_ns: u(c, 1),
            start_ns: u(c, 2),
            recv_ns: u(c, 3),
            sent_ns: u(c, 4),
            compute_ns: u(c, 5),
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_logs_round_trip_and_are_off_by_default() {
        let dir = std::env::temp_dir().join(format!("float-ticklog-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut rig: RigConfig = toml::from_str("").unwrap();
        let mut off = TickLog::create(&rig, Some(&dir), "psd").unwrap();
        assert!(!off.enabled());
        off.push(&TickRecord::default()).unwrap();
        assert!(!dir.join("timing_psd.bin").exists());
        rig.timing.record = true;
        let r = |k: u64| TickRecord {
            tick: k,
            due_ns: 1,
            start_ns: 2,
            recv_ns: 3,
            sent_ns: 4 + k,
            compute_ns: 5,
        };
        for k in 0..2 {
            // A restart appends.
            let mut log = TickLog::create(&rig, Some(&dir), "psd").unwrap();
            log.push(&r(k)).unwrap();
            log.flush().unwrap();
        }
        let back = read_tick_log(&dir.join("timing_psd.bin")).unwrap();
        assert_eq!(back, vec![r(0), r(1)]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn this_thread_can_be_pinned_to_a_cpu_it_may_use() {
        let cpus = allowed_cpus();
        assert!(!cpus.is_empty());
        // In a thread of its own, so the test harness's other threads keep their CPUs.
        let c = cpus[cpus.len() - 1];
        let got = std::thread::spawn(move || {
            pin_to_cpu(c).unwrap();
            allowed_cpus()
        })
        .join()
        .unwrap();
        assert_eq!(got, vec![c]);
        assert!(pin_to_cpu(5000).is_err());
    }
}
