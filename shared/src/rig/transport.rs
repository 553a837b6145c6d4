//! The rig's thin layer over iceoryx2: nodes in a domain, publishers that wake their
//! subscribers, subscribers that can wait for arrival, and the clean-up of dead nodes.
//!
//! Every data service `S` has a companion event service `S.ready`: a [`Pub`] notifies it
//! after each send, and a [`Sub`] can block on it, so processes wake on arrival instead of
//! spinning. Service settings (buffer, history) are fixed per service here, in one place,
//! so publishers and subscribers always agree. Ports are opened on a typed
//! [`Topic`], so both ends agree on the payload type too (iceoryx2
//! also refuses a mismatch by the payload's versioned type name).
//!
//! How a [`Sub`] waits is the node's [`WaitMode`] (the rig's `[timing] wait`): `event`
//! blocks on the notification, `spin` busy-polls, `hybrid` predicts: with a known period
//! (a realtime rig) it learns when its input arrives within the period, blocks until
//! `lead` before that (an earlier sample wakes it), polls with `sched_yield` (so a
//! producer on the same CPU and of the same scheduling class runs) until `spin` after it,
//! then blocks; until it has learned, or without a period, it polls so for `spin`, then
//! blocks. Publishers notify in every mode (a blocking subscriber may
//! listen).

use std::cell::Cell;
use std::time::{Duration, Instant};

use iceoryx2::node::NodeState;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::rig::config::WaitMode;
pub use crate::rig::domain::{rig_defaults, Domain};
use crate::rig::sys::termination_requested;
use crate::wire::Topic;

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

/// A payload the transport can carry.
pub trait Payload: std::fmt::Debug + ZeroCopySend + Copy + 'static {}
impl<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> Payload for T {}

/// The versioned type name of a payload (`float::Truth::v2`): what iceoryx2 compares when
/// a port connects, and the schema name of its channel in `run.mcap`.
pub fn type_name<T: Payload>() -> &'static str {
    // SAFETY: `type_name` only returns the name given by `#[type_name(...)]`; it is
    // unsafe to implement (a wrong name breaks the type check), not to call.
    unsafe { <T as ZeroCopySend>::type_name() }
}

/// A node of the rig.
pub struct RigNode {
    node: Node<ipc::Service>,
    wait: WaitMode,
    spin: Duration,
    /// The period of the inputs and the lead of a predictive `hybrid` wait.
    predict: Option<(Duration, Duration)>,
}

/// How many samples a subscriber of `service` buffers, and the history a late subscriber
/// gets: 64 samples everywhere (the recorder drains every service at least every 20 ms,
/// and in lockstep the plant runs at most `RECORDER_LAG` ticks ahead of it); the status
/// services (health, the supervisor's status, the recorder's progress) keep their last
/// sample for a late subscriber; the physics-rate truth buffers 200 steps for each tick
/// a lockstep plant may run ahead of the recorder. Part of the driver contract (the
/// boundary's: 64, 0).
pub fn qos(service: &str) -> (usize, usize) {
    use crate::wire::services::{RECORDER, SUPERVISOR, TRUTH_PHYSICS};
    if service == TRUTH_PHYSICS {
        // Up to MAX_PHYSICS_TRUTH_STEPS a tick, for RECORDER_LAG ticks and a few more.
        (
            crate::rig::config::MAX_PHYSICS_TRUTH_STEPS * (crate::wire::RECORDER_LAG as usize + 4),
            0,
        )
    } else if service.ends_with("/health") || service == SUPERVISOR || service == RECORDER {
        (64, 1)
    } else {
        (64, 0)
    }
}

impl RigNode {
    /// Creates the node `name` in `domain`. Signals are left to the process. iceoryx2's
    /// log level is `IOX2_LOG_LEVEL` if set, else warnings.
    pub fn new(domain: &Domain, name: &str) -> Result<Self, IpcError> {
        set_log_level_from_env_or(LogLevel::Warn);
        let node_name = NodeName::new(name).map_err(|e| err(format!("node name {name:?}"), e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(domain.config())
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| err(format!("create node {name} in domain {}", domain.name()), e))?;
        Ok(Self {
            node,
            wait: WaitMode::Event,
            spin: Duration::ZERO,
            predict: None,
        })
    }

    /// Ports created from now on wait with `mode` (`spin`: spin time of `hybrid`).
    pub fn with_wait(mut self, mode: WaitMode, spin: Duration) -> Self {
        self.wait = mode;
        self.spin = spin;
        self
    }

    /// Ports created from now on, with `hybrid`, predict their inputs' arrival: samples
    /// come once per `period` (None: no fixed period, as in lockstep), and the wait
    /// wakes `lead` before the expected arrival.
    pub fn with_prediction(mut self, period: Option<Duration>, lead: Duration) -> Self {
        self.predict = period.filter(|p| !p.is_zero()).map(|p| (p, lead));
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
            .open_or_create()
            .map_err(|e| err(format!("open event service {name}"), e))
    }

    fn data<T: Payload>(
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
            // Not left to the config file: a full subscriber must lose its oldest sample,
            // never block the publisher (the plant's tick).
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| err(format!("open service {service}"), e))
    }

    /// A listener on `service`'s wake-up (`<service>.ready`), for a process that waits on
    /// several services at once (an iceoryx2 `WaitSet` over their listeners, the bridge),
    /// reading each with a [`RigNode::reader`].
    pub fn ready_listener(&self, service: &str) -> Result<Listener<ipc::Service>, IpcError> {
        self.events(service)?
            .listener_builder()
            .create()
            .map_err(|e| err(format!("listener on {service}"), e))
    }

    /// A publisher on `topic` that wakes its subscribers.
    pub fn publisher<T: Payload>(&self, topic: &Topic<T>) -> Result<Pub<T>, IpcError> {
        let service = topic.name();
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

    /// A subscriber on `topic` that can wait for arrival.
    pub fn subscriber<T: Payload>(&self, topic: &Topic<T>) -> Result<Sub<T>, IpcError> {
        let mut s = self.reader(topic)?;
        s.listener = Some(
            self.events(topic.name())?
                .listener_builder()
                .create()
                .map_err(|e| err(format!("listener on {}", topic.name()), e))?,
        );
        Ok(s)
    }

    /// A subscriber on `topic` that is only drained, never waited on: it has no
    /// listener, so publishers wake nobody for it (every notification is a system call on
    /// the publisher's path). [`Sub::wait`] on it polls.
    pub fn reader<T: Payload>(&self, topic: &Topic<T>) -> Result<Sub<T>, IpcError> {
        let service = topic.name();
        let subscriber = self
            .data::<T>(service)?
            .subscriber_builder()
            .create()
            .map_err(|e| err(format!("subscriber on {service}"), e))?;
        Ok(Sub {
            subscriber,
            listener: None,
            wait: self.wait,
            spin: self.spin,
            predict: self.predict.map(|(period, lead)| Predictor {
                period_ns: period.as_nanos() as u64,
                lead,
                phase_ns: Cell::new(0),
                learned: Cell::new(0),
                taken_ns: Cell::new(0),
            }),
            service: service.to_string(),
        })
    }
}

/// A publisher with its wake-up notifier.
pub struct Pub<T: Payload> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    service: String,
}

impl<T: Payload> Pub<T> {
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

    /// The service name.
    pub fn service(&self) -> &str {
        &self.service
    }
}

/// A subscriber with its wake-up listener (none for a [`RigNode::reader`]).
pub struct Sub<T: Payload> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    listener: Option<Listener<ipc::Service>>,
    wait: WaitMode,
    spin: Duration,
    predict: Option<Predictor>,
    service: String,
}

/// Arrivals seen before a `hybrid` wait trusts its prediction.
const LEARN_ARRIVALS: u32 = 8;

/// When a periodic input arrives within its period: the earliest recent arrival phase
/// (an earlier arrival moves it there at once, a later one an eighth of the way), on the
/// monotonic clock.
struct Predictor {
    period_ns: u64,
    lead: Duration,
    phase_ns: Cell<u64>,
    learned: Cell<u32>,
    /// When the last sample was returned to the caller (monotonic ns; 0: never).
    taken_ns: Cell<u64>,
}

impl Predictor {
    /// Takes an arrival seen at `t_ns`.
    fn observe(&self, t_ns: u64) {
        let p = self.period_ns;
        let ph = t_ns % p;
        if self.learned.get() == 0 {
            self.phase_ns.set(ph);
        } else {
            // The phase difference wrapped into [-p/2, p/2).
            let d = ((ph + p + p / 2 - self.phase_ns.get()) % p) as i64 - (p / 2) as i64;
            let step = if d < 0 { d } else { d / 8 };
            self.phase_ns
                .set((self.phase_ns.get() as i64 + step).rem_euclid(p as i64) as u64);
        }
        self.learned
            .set(self.learned.get().saturating_add(1).min(LEARN_ARRIVALS));
    }

    /// Takes a sample returned at `t_ns`.
    fn taken(&self, t_ns: u64) {
        self.taken_ns.set(t_ns);
    }

    /// The expected arrival (monotonic ns) for a wait starting at `now_ns`: the last
    /// expected instant if it is less than `spin` ago and its sample was not taken yet
    /// (it is late, not missed), else the next; None until enough arrivals were seen.
    fn expected(&self, now_ns: u64, spin: Duration) -> Option<u64> {
        if self.learned.get() < LEARN_ARRIVALS {
            return None;
        }
        let p = self.period_ns;
        let last = now_ns - (now_ns + p - self.phase_ns.get()) % p;
        let late = now_ns - last <= spin.as_nanos() as u64
            && self.taken_ns.get().saturating_add(p / 2) < last;
        Some(if late { last } else { last + p })
    }
}

impl<T: Payload> Sub<T> {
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

    /// Every buffered sample, oldest first, appended to `out` (which is cleared first):
    /// no allocation once `out` has grown to the usual batch.
    pub fn drain_into(&self, out: &mut Vec<T>) -> Result<(), IpcError> {
        out.clear();
        while let Some(s) = self.try_recv()? {
            out.push(s);
        }
        Ok(())
    }

    /// The newest buffered sample, the older ones dropped.
    pub fn latest(&self) -> Result<Option<T>, IpcError> {
        let mut last = None;
        while let Some(s) = self.try_recv()? {
            last = Some(s);
        }
        Ok(last)
    }

    /// The service name.
    pub fn service(&self) -> &str {
        &self.service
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
            WaitMode::Spin => self.poll_until(deadline, false),
            WaitMode::Hybrid => self.hybrid(deadline),
        }
    }

    /// The `hybrid` wait: sleep until `lead` before the expected arrival (once learned),
    /// poll with yields until `spin` after it (or for `spin`), then block.
    fn hybrid(&self, deadline: Instant) -> Result<bool, IpcError> {
        if self.has_samples()? {
            // Already there: when it came is unknown, that it was taken is not.
            self.take_notification();
            if let Some(p) = &self.predict {
                p.taken(crate::rig::sys::now_ns());
            }
            return Ok(true);
        }
        let start = Instant::now();
        let now_ns = crate::rig::sys::now_ns();
        let expected = self
            .predict
            .as_ref()
            .and_then(|p| p.expected(now_ns, self.spin).map(|e| (p, e)));
        let spin_end = match expected {
            Some((p, e)) => {
                let until = Duration::from_nanos(e.saturating_sub(now_ns));
                let wake = until.saturating_sub(p.lead);
                // Blocked, not asleep, until `lead` before the expected arrival: a sample
                // that comes earlier ends the wait at once (and moves the prediction).
                if !wake.is_zero() && self.block(deadline.min(start + wake))? {
                    self.arrived();
                    return Ok(true);
                }
                start + until + self.spin
            }
            None => start + self.spin,
        };
        if self.poll_until(deadline.min(spin_end), true)? {
            self.take_notification();
            self.arrived();
            return Ok(true);
        }
        let got = self.block(deadline)?;
        if got {
            self.arrived();
        }
        Ok(got)
    }

    /// Tells the predictor that a sample was just seen to arrive, and taken.
    fn arrived(&self) {
        if let Some(p) = &self.predict {
            let now = crate::rig::sys::now_ns();
            p.observe(now);
            p.taken(now);
        }
    }

    /// Takes the notification of a sample found without blocking, so the next blocking
    /// wait does not wake on it.
    fn take_notification(&self) {
        if let Some(l) = &self.listener {
            let _ = l.try_wait(|_| {});
        }
    }

    /// Polls until a sample is buffered, `deadline` passes or SIGTERM comes; with
    /// `yielding`, gives the CPU to any other runnable thread of its priority between
    /// polls (`sched_yield`), so a producer on the same CPU is not starved.
    fn poll_until(&self, deadline: Instant, yielding: bool) -> Result<bool, IpcError> {
        loop {
            if self.has_samples()? {
                return Ok(true);
            }
            if termination_requested() || Instant::now() >= deadline {
                return Ok(false);
            }
            if yielding {
                std::thread::yield_now();
            } else {
                std::hint::spin_loop();
            }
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
        // Whether the last call took every pending notification: a wake-up does
        // (`timed_wait` collects all that came), so only a sample found before any wait
        // leaves its notification to take (else the next wait would wake on it). Skipping
        // that `try_wait` after a wake saves its system calls (a non-blocking `recvfrom`
        // that fails with EAGAIN, and the socket's mode set back and forth).
        //
        // Not `ppoll` on the listener's socket and then `try_wait` (four calls where
        // `timed_wait` makes seven): iceoryx2 0.10 sends no datagram while its
        // notification state is "notified", and a `try_wait` that empties the socket
        // just after a notifier set that state leaves it so with nothing to read, so a
        // `ppoll` would sleep through every later sample until its timeout;
        // `timed_wait` looks at that state first.
        let mut woke = false;
        loop {
            if self.has_samples()? {
                if !woke {
                    let _ = listener.try_wait(|_| {});
                }
                return Ok(true);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(false);
            }
            match listener.timed_wait(|_| {}, left) {
                Ok(_) => woke = true,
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
pub fn clean_dead_nodes(domain: &Domain) -> Result<usize, IpcError> {
    let mut n = 0;
    Node::<ipc::Service>::list(domain.config(), |state| {
        if let NodeState::<ipc::Service>::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                n += 1;
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| err(format!("list nodes of domain {}", domain.name()), e))?;
    Ok(n)
}

/// Names of the live nodes of `domain`.
pub fn alive_nodes(domain: &Domain) -> Result<Vec<String>, IpcError> {
    let mut v = Vec::new();
    Node::<ipc::Service>::list(domain.config(), |state| {
        if let NodeState::<ipc::Service>::Alive(view) = state {
            if let Some(d) = iceoryx2::node::NodeView::details(&view) {
                v.push(d.name().to_string());
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| err(format!("list nodes of domain {}", domain.name()), e))?;
    Ok(v)
}

/// Once no node of the domain is left, removes the small global management segment that
/// iceoryx2 keeps per domain, so runs in many domains (tests) do not pile them up.
pub fn remove_domain_management(domain: &Domain) {
    if !alive_nodes(domain).is_ok_and(|v| v.is_empty()) {
        return;
    }
    let domain = domain.name();
    if let Ok(dir) = std::fs::read_dir("/dev/shm") {
        for e in dir.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            // `<domain><40 hex digits of the config hash>_..global_mgmt`: not another domain
            // that merely starts with this one's name.
            let ours = name.strip_prefix(domain.as_str()).is_some_and(|rest| {
                rest.len() > 40
                    && rest.as_bytes()[..40].iter().all(u8::is_ascii_hexdigit)
                    && !rest.as_bytes()[40].is_ascii_hexdigit()
            });
            if ours && name.ends_with(".global_mgmt") {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn predictor(period_ns: u64) -> Predictor {
        Predictor {
            period_ns,
            lead: Duration::from_micros(150),
            phase_ns: Cell::new(0),
            learned: Cell::new(0),
            taken_ns: Cell::new(0),
        }
    }

    #[test]
    fn the_prediction_follows_the_earliest_arrivals_and_waits_for_a_late_one() {
        let p = predictor(10_000_000);
        let spin = Duration::from_micros(50);
        let t0 = 1_000_000_000_000u64; // a multiple of the period: phase 0 at t0
                                       // Arrivals 300 us into each period; nothing is trusted before eight.
        for k in 0..LEARN_ARRIVALS as u64 {
            assert_eq!(p.expected(t0 + k * 10_000_000 + 400_000, spin), None);
            p.observe(t0 + k * 10_000_000 + 300_000);
            p.taken(t0 + k * 10_000_000 + 300_000);
        }
        let k = LEARN_ARRIVALS as u64;
        // A wait starting just after the last sample expects the next period's, also
        // within `spin` of the taken one (a fast stage).
        for after in [100_000, 20_000] {
            assert_eq!(
                p.expected(t0 + (k - 1) * 10_000_000 + 300_000 + after, spin),
                Some(t0 + k * 10_000_000 + 300_000)
            );
        }
        // A wait starting 20 us after the expected instant, its sample not taken: it is
        // late, not missed.
        assert_eq!(
            p.expected(t0 + k * 10_000_000 + 320_000, spin),
            Some(t0 + k * 10_000_000 + 300_000)
        );
        // An earlier arrival moves the phase there at once; a later one an eighth.
        p.observe(t0 + k * 10_000_000 + 100_000);
        assert_eq!(p.phase_ns.get(), 100_000);
        p.observe(t0 + (k + 1) * 10_000_000 + 900_000);
        assert_eq!(p.phase_ns.get(), 200_000);
        // Across the period's wrap: 50 us before phase 0 is earlier, not 9.95 ms later.
        let q = predictor(10_000_000);
        q.observe(t0 + 10_000);
        q.observe(t0 + 10_000_000 - 50_000);
        assert_eq!(q.phase_ns.get(), 10_000_000 - 50_000);
        assert_eq!(q.expected(t0, spin), None, "two arrivals are not enough");
    }
}
