//! The process runner: what every process of the rig does around its stage's step.
//!
//! A process's `main` is [`run`] with a body that opens its ports and loops over its
//! trigger with [`Process::run_on`]. The runner owns, once for all processes:
//! - the parent-death signal and the SIGINT/SIGTERM flag ([`crate::rig::sys`]);
//! - the command line ([`ProcessArgs`], with clap: unknown flags are refused, exit 2);
//! - the configuration: the rig file and its scenario, errors exit 2 naming the file;
//! - CPU placement, `SCHED_FIFO` and locked memory from `[timing]`, and the node whose
//!   ports wait as `[timing] wait` says;
//! - health: published on `float/<process>/health` (state, cycles, stamp, compute,
//!   gaps and stale inputs of the trigger sequence), every [`HEALTH_EVERY`] cycles and on
//!   every change of state;
//! - the per-tick timing record (`[timing] record`);
//! - failure: an error of the body is reported on health as failed and on stderr, exit 1.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::{Args, Parser};

use crate::rig::config::{Clock, RigConfig, WaitMode};
use crate::rig::hardware::ActuationLatch;
use crate::rig::sys;
use crate::rig::transport::{IpcError, Payload, Pub, RigNode, Sub};
use crate::scenario::Scenario;
use crate::wire::{
    topics, Health, HealthState, ServoCommand, Stamp, Stamped, TickRecord, ValveCommand,
};

/// Health is published every this many cycles (and at once on a change of state).
pub const HEALTH_EVERY: u64 = 10;

/// How long a trigger wait lasts before the termination flag is looked at again.
const POLL: Duration = Duration::from_millis(100);

/// No extra arguments.
#[derive(Debug, Clone, Default, Args)]
pub struct NoExtra {}

/// The command line of every rig process: `--rig RIG.toml [--run-dir DIR] [--restarted]`
/// and the process's own flags `X`.
#[derive(Debug, Clone, Parser)]
#[command(disable_version_flag = true)]
pub struct ProcessArgs<X: Args> {
    /// The rig configuration.
    #[arg(long)]
    pub rig: PathBuf,
    /// Where the process writes its records (the run folder of `float up`).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Started again by `float up` after it died: pick the run up where it is.
    #[arg(long)]
    pub restarted: bool,
    /// The host of a split rig (`[bridge.hosts]`) it runs on, whose iceoryx2 domain it
    /// joins; `float up --host NAME` sets `FLOAT_HOST` for its processes.
    #[arg(long, env = "FLOAT_HOST")]
    pub host: Option<String>,
    /// The process's own flags.
    #[command(flatten)]
    pub extra: X,
}

/// Why a process could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The rig file is invalid (the message names the file and field).
    #[error(transparent)]
    Config(#[from] crate::rig::config::ConfigError),
    /// The scenario is invalid (the message names the file and field).
    #[error(transparent)]
    Scenario(#[from] crate::scenario::ScenarioError),
    /// The placement of `[timing]` cannot be given on this host.
    #[error("timing.placement: {0}")]
    Placement(#[from] crate::rig::config::PlacementError),
    /// Placement, priority or memory locking failed.
    #[error(transparent)]
    Sys(#[from] sys::SysError),
    /// The node or a port could not be created.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The tick log could not be opened.
    #[error("tick log: {0}")]
    Io(#[from] std::io::Error),
}

/// A process of the rig, set up by the runner.
pub struct Process<X: Args = NoExtra> {
    /// Its name: node, health service, tick log.
    pub name: &'static str,
    /// Its command line.
    pub args: ProcessArgs<X>,
    /// The rig configuration.
    pub rig: RigConfig,
    /// The scenario the rig runs.
    pub scenario: Scenario,
    /// Its iceoryx2 node.
    pub node: RigNode,
    health_pub: Pub<Health>,
    /// The health it publishes; a body may set its counters (`rejected`, ...).
    pub health: Health,
    cycles_since_publish: u64,
    /// Per-cycle timing records (with `[timing] record`), for the recorder, with the
    /// thread's scheduler statistics at the previous record.
    timing: Option<(Pub<TickRecord>, Option<sys::SchedStat>, CpuTimes)>,
    last_tick: Option<u64>,
}

/// What a cycle reports to the runner, besides its start.
#[derive(Debug, Clone, Copy, Default)]
pub struct Cycle {
    /// The `sent_ns` stamped on the output (just before publishing).
    pub sent_ns: u64,
    /// When the input that ends this process's hop came, if not the trigger's arrival.
    pub recv_ns: Option<u64>,
    /// The work's duration, if not from the start to `sent_ns`.
    pub compute_ns: Option<u64>,
    /// The tick the cycle was for, if not the trigger's.
    pub tick: Option<u64>,
    /// When the tick was due (the boundary in realtime), else 0.
    pub due_ns: u64,
    /// The plant's parts of the tick ([`TickRecord::parts_ns`]); others 0.
    pub parts_ns: [u64; 3],
}

impl Cycle {
    /// A cycle whose output was stamped at `sent_ns`.
    pub fn sent(sent_ns: u64) -> Self {
        Self {
            sent_ns,
            ..Self::default()
        }
    }
}

/// The thread's CPU time (its CPU clock) and run-queue time (the scheduler's statistics)
/// at a cycle's end: the differences are the cycle's.
#[derive(Debug, Clone, Copy, Default)]
struct CpuTimes {
    cpu_ns: u64,
    runq_ns: u64,
}

impl CpuTimes {
    /// Now; the run-queue time of `before` when the statistics cannot be read (the
    /// cycle's then reads 0, not the thread's whole life).
    fn now(stat: Option<&sys::SchedStat>, before: CpuTimes) -> Self {
        CpuTimes {
            cpu_ns: sys::thread_cpu_ns(),
            runq_ns: stat
                .and_then(|s| s.read())
                .map_or(before.runq_ns, |t| t.runq_ns),
        }
    }
}

/// Which samples of its trigger a process handles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Take {
    /// Every sample, in order (a stage of the pipeline: no tick skipped); samples not
    /// newer than the last are dropped (counted stale), missing ticks counted as gaps.
    Each,
    /// The newest sample only, whatever its tick: the body judges the sequence (a tick
    /// it is late for is over, a tick that goes back restarts its clock).
    Newest,
}

impl<X: Args> Process<X> {
    /// Sets a process up: the command line (exit 2 on a bad one, with the usage), the
    /// rig and scenario, placement and priority of `[timing]` (as the process `placed_as`
    /// of the pipeline), the node `name`, its health (starting) and its tick log.
    pub fn start(name: &'static str, placed_as: &str) -> Result<Self, StartError> {
        let args = ProcessArgs::<X>::parse();
        let mut rig = RigConfig::from_file(&args.rig)?;
        if let Some(h) = &args.host {
            rig.on_host(h)
                .map_err(|m| crate::rig::config::ConfigError::Invalid {
                    file: args.rig.display().to_string(),
                    problems: vec![format!("--host: {m}")],
                })?;
        }
        let scenario = Scenario::from_file(&rig.resolve(&rig.scenario))?;
        let timing = &rig.timing;
        if let Some(c) = timing.cpu_of(placed_as)? {
            sys::pin_to_cpu(c)?;
        }
        if timing.lock_memory {
            sys::lock_memory()?;
        }
        let priority = timing.priority_of(placed_as);
        if priority > 0 {
            sys::set_fifo(priority)?;
        }
        // In realtime every input comes once per period: a hybrid wait can predict it.
        let period = (rig.clock == Clock::Realtime).then(|| Duration::from_nanos(rig.period_ns()));
        let node = RigNode::new(&rig.ipc, name)?
            .with_wait(timing.wait, timing.hybrid_spin())
            .with_prediction(period, timing.hybrid_lead());
        let health_pub = node.publisher(&topics::health(name))?;
        let timing = match timing.record {
            true => {
                // Without schedstat (a kernel without it) the CPU times are 0.
                let stat = sys::SchedStat::open().ok();
                let at = CpuTimes::now(stat.as_ref(), CpuTimes::default());
                Some((node.publisher(&topics::timing(name))?, stat, at))
            }
            false => None,
        };
        Ok(Self {
            name,
            args,
            rig,
            scenario,
            node,
            health_pub,
            health: Health::default(),
            cycles_since_publish: 0,
            timing,
            last_tick: None,
        })
    }

    /// Sets the health state and message and publishes at once.
    pub fn set_health(&mut self, state: HealthState, msg: &str) -> Result<(), IpcError> {
        self.health.state = state.into();
        crate::wire::set_msg(&mut self.health.msg, msg);
        self.publish_health()
    }

    /// Publishes the health now.
    pub fn publish_health(&mut self) -> Result<(), IpcError> {
        self.cycles_since_publish = 0;
        self.health.stamp.sent_ns = sys::now_ns();
        self.health_pub.send(self.health)
    }

    /// Whether the process should go on (no SIGTERM or SIGINT yet).
    pub fn running(&self) -> bool {
        !sys::termination_requested()
    }

    /// Admits the next trigger sample of `tick`: false (counted stale) if it is not newer
    /// than the last admitted one; missing ticks in between are counted as gaps.
    pub fn admit(&mut self, tick: u64) -> bool {
        if let Some(l) = self.last_tick {
            if tick <= l {
                self.health.stale += 1;
                return false;
            }
            self.health.gaps += tick - l - 1;
        }
        self.last_tick = Some(tick);
        true
    }

    /// Records a finished cycle that began at `start_ns` on an input of `stamp`: the
    /// health (stamp, cycles, compute; running unless the body set another state) and the
    /// tick record; publishes the health every [`HEALTH_EVERY`] cycles.
    pub fn finish_cycle(&mut self, stamp: Stamp, start_ns: u64, c: Cycle) -> anyhow::Result<()> {
        let now = sys::now_ns();
        let h = &mut self.health;
        h.stamp = stamp;
        h.cycles += 1;
        h.compute_ns = c.compute_ns.unwrap_or(now - start_ns);
        if h.state < u8::from(HealthState::Running) {
            h.state = HealthState::Running.into();
        }
        if let Some((t, stat, at)) = &mut self.timing {
            let now = CpuTimes::now(stat.as_ref(), *at);
            t.send(TickRecord {
                tick: c.tick.unwrap_or(stamp.tick),
                due_ns: c.due_ns,
                start_ns,
                recv_ns: c.recv_ns.unwrap_or(start_ns),
                sent_ns: c.sent_ns,
                compute_ns: c.compute_ns.unwrap_or(c.sent_ns.saturating_sub(start_ns)),
                cpu_ns: now.cpu_ns.saturating_sub(at.cpu_ns),
                runq_ns: now.runq_ns.saturating_sub(at.runq_ns),
                parts_ns: c.parts_ns,
            })?;
            *at = now;
        }
        self.cycles_since_publish += 1;
        if self.cycles_since_publish >= HEALTH_EVERY {
            self.publish_health()?;
        }
        Ok(())
    }

    /// Runs `cycle` on the samples of `trigger` until SIGTERM: waits as `[timing] wait`
    /// says, takes every new sample in order ([`Take::Each`], with the sequence check of
    /// [`Process::admit`]) or the newest ([`Take::Newest`]), and records every cycle
    /// ([`Process::finish_cycle`]).
    pub fn run_on<T: Payload + Stamped>(
        &mut self,
        trigger: &Sub<T>,
        take: Take,
        mut cycle: impl FnMut(&mut Self, &T) -> anyhow::Result<Cycle>,
    ) -> anyhow::Result<()> {
        while self.running() {
            if !trigger.wait(POLL)? {
                continue;
            }
            loop {
                let sample = match take {
                    Take::Each => trigger.try_recv()?,
                    Take::Newest => trigger.latest()?,
                };
                let Some(s) = sample else { break };
                let start = sys::now_ns();
                if take == Take::Each && !self.admit(s.stamp().tick) {
                    continue;
                }
                let c = cycle(self, &s)?;
                self.finish_cycle(s.stamp(), start, c)?;
            }
        }
        Ok(())
    }

    /// Waits (at most until `deadline`, or SIGTERM) for what a cycle needs of `input`:
    /// offers every batch of samples that comes (`batch`, cleared each time, so it does
    /// not allocate once grown) to `enough` until it says it has what it waits for; returns
    /// whether it did.
    pub fn await_input<T: Payload>(
        &self,
        input: &Sub<T>,
        batch: &mut Vec<T>,
        deadline: Instant,
        mut enough: impl FnMut(&[T]) -> bool,
    ) -> Result<bool, IpcError> {
        loop {
            input.drain_into(batch)?;
            if enough(batch) {
                return Ok(true);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if !self.running() || left.is_zero() || !input.wait(left)? {
                return Ok(false);
            }
        }
    }

    /// Waits (at most until `deadline`, or SIGTERM) for the actuation of the tick `latch`
    /// was begun for, offering every valve and servo command that comes; returns when the
    /// valve command of that tick came (monotonic ns), if it did.
    pub fn await_actuation(
        &self,
        valves: &Sub<ValveCommand>,
        servos: &Sub<ServoCommand>,
        latch: &mut ActuationLatch,
        deadline: Instant,
    ) -> Result<Option<u64>, IpcError> {
        let mut valves_ns = None;
        loop {
            for s in servos.drain()? {
                latch.offer_servos(&s);
            }
            for v in valves.drain()? {
                if latch.offer_valves(&v) {
                    valves_ns = Some(sys::now_ns());
                }
            }
            if latch.complete() || !self.running() {
                return Ok(valves_ns);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(valves_ns);
            }
            valves.wait(left.min(Duration::from_millis(50)))?;
        }
    }

    /// The wait mode of the process's ports.
    pub fn wait_mode(&self) -> WaitMode {
        self.rig.timing.wait
    }

    fn finish(&mut self, result: &anyhow::Result<()>) {
        let (state, msg) = match result {
            Ok(()) => (HealthState::Stopped, "stopped".to_string()),
            Err(e) => (HealthState::Failed, format!("failed: {e:#}")),
        };
        // A body that ended with a message of its own (stopped: valves closed, ...) keeps it.
        if result.is_ok() && self.health.state == u8::from(HealthState::Stopped) {
            let _ = self.publish_health();
        } else {
            let _ = self.set_health(state, &msg);
        }
    }
}

/// The `main` of a rig process `name` placed as `placed_as` in the pipeline (the replay
/// source stands where the plant stands): sets the process up ([`Process::start`]), runs
/// `body`, reports how it ended (health and stderr) and gives the exit code: 0, 1 on a
/// failure of the body, 2 on bad configuration.
pub fn run<X: Args>(
    label: &str,
    name: &'static str,
    placed_as: &str,
    body: impl FnOnce(&mut Process<X>) -> anyhow::Result<()>,
) -> ExitCode {
    sys::die_with_parent();
    sys::install_termination_handler();
    let mut p = match Process::<X>::start(name, placed_as) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("{label}: {e}");
            return ExitCode::from(if matches!(e, StartError::Config(_)) {
                2
            } else {
                1
            });
        }
    };
    let result = body(&mut p);
    p.finish(&result);
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{label}: {e:#}");
            ExitCode::FAILURE
        }
    }
}
