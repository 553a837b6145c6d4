//! The recorder's subscriptions: every service of the run, drained into the [`Recorder`]
//! in the order that keeps a tick's samples together.
//!
//! This is the one file of the recorder that touches iceoryx2 (the writer, [`Recorder`],
//! takes samples and is tested without services). The recorder subscribes to the plant's
//! tick records (`float/plant/tick`) as a waiting subscriber and to everything else as a
//! reader (it never takes part in a sequence check).

use std::time::{Duration, Instant};

use float_shared::rig::sys::now_ns;
use float_shared::rig::transport::{IpcError, RigNode, Sub};
use float_shared::rig::PIPELINE;
use float_shared::wire::{
    topics, Bulbs, EncoderFrame, Estimate, Health, Membership, PlantEventMsg, PlantTick, PsdFrame,
    ServoCommand, StepLog, SupervisorCommand, SupervisorStatus, TickRecord, Truth, ValveCommand,
};

use super::{RecordError, Recorder};

/// An error while draining: a service failed, or the sample could not be written.
#[derive(Debug, thiserror::Error)]
pub enum DrainError {
    /// Receiving from a service.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// Recording what came.
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// Every service of the run the recorder takes samples of.
pub struct RecorderInputs {
    plant_tick: Sub<PlantTick>,
    encoders: Sub<EncoderFrame>,
    psd: Sub<PsdFrame>,
    truth: Sub<Truth>,
    /// `[plant] truth = "physics"` only.
    truth_physics: Option<Sub<Truth>>,
    bulbs: Sub<Bulbs>,
    state: Sub<Estimate>,
    status: Sub<SupervisorStatus>,
    command: Sub<SupervisorCommand>,
    membership: Sub<Membership>,
    log: Sub<StepLog>,
    valves: Sub<ValveCommand>,
    servos: Sub<ServoCommand>,
    events: Sub<PlantEventMsg>,
    /// Per process of [`PIPELINE`], in its order: its health and its timing records.
    health: Vec<(Sub<Health>, Sub<TickRecord>)>,
    ticks: Vec<PlantTick>,
}

impl RecorderInputs {
    /// Subscribes to every service of the run on `node` (`physics`: the physics-rate
    /// truth too).
    pub fn open(node: &RigNode, physics: bool) -> Result<Self, IpcError> {
        let health = PIPELINE
            .iter()
            .map(|name| {
                Ok((
                    node.reader(&topics::health(name))?,
                    node.reader(&topics::timing(name))?,
                ))
            })
            .collect::<Result<_, IpcError>>()?;
        Ok(Self {
            plant_tick: node.subscriber(&topics::PLANT_TICK)?,
            encoders: node.reader(&topics::HW_ENCODERS)?,
            psd: node.reader(&topics::HW_PSD)?,
            truth: node.reader(&topics::TRUTH)?,
            truth_physics: if physics {
                Some(node.reader(&topics::TRUTH_PHYSICS)?)
            } else {
                None
            },
            bulbs: node.reader(&topics::BULBS)?,
            state: node.reader(&topics::STATE)?,
            status: node.reader(&topics::SUPERVISOR)?,
            command: node.reader(&topics::COMMAND)?,
            membership: node.reader(&topics::MEMBERSHIP)?,
            log: node.reader(&topics::STEP_LOG)?,
            valves: node.reader(&topics::HW_VALVES)?,
            servos: node.reader(&topics::HW_SERVOS)?,
            events: node.reader(&topics::PLANT_EVENTS)?,
            health,
            ticks: Vec::new(),
        })
    }

    /// Waits for the plant's next tick record, at most `timeout`; returns whether one came.
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        self.plant_tick.wait(timeout)
    }

    /// Takes every buffered sample of every service into `rec`: the plant's tick records
    /// are taken first but recorded last, since what every process published for a tick
    /// came before the plant's record of it, so it is in the buffers drained in between.
    pub fn drain_into(&mut self, rec: &mut Recorder) -> Result<(), DrainError> {
        self.plant_tick.drain_into(&mut self.ticks)?;
        macro_rules! take {
            ($sub:expr, $f:ident) => {
                while let Some(s) = $sub.try_recv()? {
                    rec.$f(&s, now_ns())?;
                }
            };
        }
        take!(self.encoders, encoders);
        take!(self.psd, psd);
        take!(self.truth, truth);
        if let Some(sub) = &self.truth_physics {
            take!(sub, truth_physics);
        }
        take!(self.bulbs, bulbs);
        take!(self.state, estimate);
        take!(self.status, status);
        take!(self.command, command);
        take!(self.membership, membership);
        take!(self.log, step_log);
        take!(self.valves, valves);
        take!(self.servos, servos);
        take!(self.events, plant_event);
        for (i, (h, t)) in self.health.iter().enumerate() {
            while let Some(s) = h.try_recv()? {
                rec.health(i, &s, now_ns())?;
            }
            while let Some(s) = t.try_recv()? {
                rec.timing(i, &s, now_ns())?;
            }
        }
        for t in &self.ticks {
            rec.plant_tick(t, now_ns())?;
        }
        Ok(())
    }
}

/// The plant's tick now, from its health (waiting at most `timeout` for one): where a
/// restarted recorder resumes, so that a lockstep plant does not wait for the ticks the
/// recorder that died had not recorded (they are the gap).
pub fn plant_tick_now(node: &RigNode, timeout: Duration) -> Result<Option<u64>, IpcError> {
    let plant = node.reader(&topics::health("plant"))?;
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if let Some(h) = plant.latest()? {
            return Ok(Some(h.stamp.tick));
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(None)
}
