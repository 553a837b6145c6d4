//! The live source: the running rig's services, read off the control path.
//!
//! Every subscription is a reader (no listener: no publisher wakes the view or makes a
//! system call for it) with the rig's own buffers, drained every [`POLL`]; the rig's
//! services overwrite a full buffer's oldest sample, so a slow view loses samples,
//! never delays the rig. The Rerun stream batches and sends on its own thread.

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use float_shared::rig::sys::termination_requested;
use float_shared::rig::transport::{RigNode, Sub};
use float_shared::rig::{RigConfig, PIPELINE};
use float_shared::scenario::Scenario;
use float_shared::wire::{
    topics, Bulbs, Estimate, PlantTick, RunState, StepLog, SupervisorStatus, TickRecord, Truth,
};

use crate::draw::Drawer;
use crate::scene::Scene;

/// How often the view drains the services.
pub const POLL: Duration = Duration::from_millis(10);

/// The view's subscriptions.
pub struct Live {
    truth: Sub<Truth>,
    plant_tick: Sub<PlantTick>,
    state: Sub<Estimate>,
    bulbs: Sub<Bulbs>,
    status: Sub<SupervisorStatus>,
    log: Sub<StepLog>,
    timing: Vec<Sub<TickRecord>>,
    node: RigNode,
    domain: float_shared::rig::domain::Domain,
}

/// The rig file's scene, and the view's subscriptions in its domain (a split rig's
/// host's, `FLOAT_HOST`, as `float up --host` sets it for its processes).
pub fn open(rig: &std::path::Path) -> Result<(Scene, Live)> {
    let mut cfg = RigConfig::from_file(rig).with_context(|| format!("{}", rig.display()))?;
    if let Some(host) = std::env::var("FLOAT_HOST").ok().filter(|h| !h.is_empty()) {
        cfg.on_host(&host)
            .map_err(|m| anyhow::anyhow!("{}: FLOAT_HOST: {m}", rig.display()))?;
    }
    let sc = Scenario::from_file(&cfg.resolve(&cfg.scenario))?;
    let name = format!("view-{}", std::process::id());
    let node = RigNode::new(&cfg.ipc, &name)?;
    let live = Live {
        truth: node.reader(&topics::TRUTH)?,
        plant_tick: node.reader(&topics::PLANT_TICK)?,
        state: node.reader(&topics::STATE)?,
        bulbs: node.reader(&topics::BULBS)?,
        status: node.reader(&topics::SUPERVISOR)?,
        log: node.reader(&topics::STEP_LOG)?,
        timing: PIPELINE
            .iter()
            .map(|p| node.reader(&topics::timing(p)))
            .collect::<Result<_, _>>()?,
        node,
        domain: cfg.ipc.clone(),
    };
    Ok((Scene::new(&sc), live))
}

/// Why the live view stopped.
#[derive(Debug, PartialEq)]
pub enum End {
    /// SIGTERM or SIGINT.
    Signalled,
    /// The supervisor reported the run's end.
    RunEnded,
    /// No sample for `idle` after the first.
    Idle,
    /// No sample at all within [`FIRST_SAMPLE`]: no rig runs in the domain.
    NoRig,
}

/// How long the view waits for a rig's first sample.
pub const FIRST_SAMPLE: Duration = Duration::from_secs(30);

impl Live {
    /// Leaves the domain: its ports and node closed, and, when it was the domain's last
    /// node (the rig stopped first), iceoryx2's management segment of the domain removed,
    /// as `float up` does when it ends.
    pub fn close(self) {
        let Live {
            truth,
            plant_tick,
            state,
            bulbs,
            status,
            log,
            timing,
            node,
            domain,
        } = self;
        drop((truth, plant_tick, state, bulbs, status, log, timing));
        drop(node);
        float_shared::rig::transport::remove_domain_management(&domain);
    }

    /// Draws what the rig publishes until a signal, the run's end (and a second after
    /// it, for the last samples), `idle` without a sample once samples came, or
    /// [`FIRST_SAMPLE`] without any.
    /// Returns the ticks drawn and why it stopped.
    pub fn run(&mut self, d: &mut Drawer, idle: Duration) -> Result<(u64, End)> {
        let mut frames = 0u64;
        let mut last_sample = Instant::now();
        let mut seen = false;
        let mut ended: Option<Instant> = None;
        loop {
            if termination_requested() {
                return Ok((frames, End::Signalled));
            }
            let mut got = false;
            while let Some(m) = self.truth.try_recv()? {
                d.truth_msg(&m)?;
                frames += 1;
                got = true;
            }
            while let Some(m) = self.plant_tick.try_recv()? {
                d.plant_tick(&m)?;
                got = true;
            }
            while let Some(m) = self.state.try_recv()? {
                d.estimate(&m)?;
                got = true;
            }
            while let Some(m) = self.bulbs.try_recv()? {
                d.bulbs(&m)?;
                got = true;
            }
            while let Some(m) = self.status.try_recv()? {
                d.status(&m)?;
                got = true;
                if ended.is_none() && m.run_state().is_ok_and(RunState::ended) {
                    ended = Some(Instant::now());
                }
            }
            while let Some(m) = self.log.try_recv()? {
                d.step_log(&m)?;
                got = true;
            }
            for (p, sub) in PIPELINE.iter().zip(&self.timing) {
                while let Some(m) = sub.try_recv()? {
                    d.timing(p, &m)?;
                    got = true;
                }
            }
            if got {
                seen = true;
                last_sample = Instant::now();
            } else if seen && last_sample.elapsed() > idle {
                return Ok((frames, End::Idle));
            } else if !seen && last_sample.elapsed() > FIRST_SAMPLE {
                return Ok((frames, End::NoRig));
            }
            if ended.is_some_and(|t| t.elapsed() > Duration::from_secs(1)) {
                return Ok((frames, End::RunEnded));
            }
            std::thread::sleep(POLL);
        }
    }
}
