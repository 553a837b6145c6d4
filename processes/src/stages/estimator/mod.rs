//! The state estimator: bulb positions, encoder counts, the known thrust and the
//! supervisor's announced events to `X` and rates of RS, MS and AS ([`Estimate`]).
//!
//! # Inputs, each tick
//!
//! - [`Estimator::set_valves`]: the valve command of the previous period (the thrust the
//!   robot actually got: each valve open `on_ns` from the period start gives `max_thrust`
//!   along its nozzle, [`QuadThruster::nozzle_directions`]; opening and closing delays
//!   shift the pulse, [`EstimatorOptions::valve_open_ms`]).
//! - [`Estimator::set_supervisor`]: the supervisor's status; each new `event_seq` is
//!   applied once (dock, pickup, release, join).
//! - [`Estimator::set_encoders`]: joint encoder counts (to joint angles with
//!   `encoder_counts` per revolution, zero count at zero angle).
//! - [`Estimator::update`] with the tick's [`Bulbs`] (robot 0, 1; MS 2, 3; AS 4, 5):
//!   propagates to the frame's time and fuses the bulbs; returns the [`Estimate`].
//!
//! [`Estimator::step`] applies all of one cycle's inputs ([`EstimatorInputs`]) by the
//! estimator process's rules: which membership counts, when statuses are ignored, which
//! valve commands belong to the interval propagated.
//!
//! # The filter
//!
//! An extended Kalman filter per rigid unit that uses the dynamics:
//!
//! - A free unit (the robot, or a table not docked) has the state
//!   `[cx, cy, theta, vx, vy, L]`: its system's centre of mass, its angle (base `theta0`
//!   for RS, the table's for MS and AS), the centre-of-mass velocity and the angular
//!   momentum about the centre of mass. Between impulses `v` and `L` are constant except
//!   for the known thrust; `theta_dot = L / I`. For RS during self motion the centre of
//!   mass still moves at constant velocity, and the base turns by Eq. (6):
//!   `theta0_dot = (L - coupling(q, q_dot)) / H(q)` with the joint motion between ticks
//!   from the encoders (midpoint rule on the measured increments, so quantization does not
//!   accumulate). A bulb of the unit is `c + R(theta) (b - rho)` with `rho` the system's
//!   centre of mass in the unit's frame (for RS from the joint angles and the parts held).
//! - While RS is docked with a table the two are one rigid body: the state is
//!   `[cx, cy, theta0, vx, vy, L, rx, ry, rtheta]`, the combined centre of mass, the base
//!   angle, the combined twist (velocity and angular momentum about the combined centre
//!   of mass), and the pose of the table frame in the link-3 frame of the docked arm
//!   (constant but estimated). All four bulbs are fused into it. At the DOCK announcement the two free
//!   filters merge: the latch centres the table on the contact, so the relative pose
//!   starts at the one the joint angles give (gripper frame on the grasp frame, or the
//!   held part on the slot, within [`EstimatorOptions::dock_pose_sigma`]; the estimates'
//!   own if they are far from it), and the rates follow from conservation of linear
//!   momentum and of angular momentum about a fixed point (exact for the plastic impact
//!   that locks the two); the rate covariances are inflated
//!   ([`EstimatorOptions::dock_rate_sigma`]) for what the latch did that the model does
//!   not know. At PICKUP and RELEASE the membership changes and the body splits again:
//!   positions are continuous, each system's centre of mass is recomputed from its new
//!   members and its velocity is the rigid field's there (no body changes velocity).
//!   JOIN changes the membership inside RS only. The joints are not assumed locked
//!   while docked: the table is a heavier link 3 of the docked arm (as the plant models
//!   it), and the base turns by Eq. (6) with the table in that link, so the servos'
//!   give at the impact is followed from the encoders.
//! - A capture seen in the encoder frame (`latched` rising for an arm) docks at once,
//!   with the table and the part inferred from the estimated poses (the nearest grasp
//!   frame to an empty gripper, or the nearest free slot to a held part); the
//!   supervisor's DOCK announcement that follows confirms it.
//! - An event is taken to happen at the time of its `event_tick`
//!   ([`Estimator::set_supervisor`]).
//! - Process noise: `accel_noise` and `angular_noise` as white accelerations, plus a
//!   fraction of each thrust impulse ([`EstimatorOptions::thrust_sigma`]); a coasting
//!   unit (a table; RS with no valve open and the joints still) gets a fraction of them
//!   ([`EstimatorOptions::coast_noise_scale`]).
//! - Each bulb is gated against the prediction: farther than `outlier_sigma` (Mahalanobis,
//!   prediction and measurement covariance) it is an outlier, rejected and counted. With
//!   bulbs lost the filter goes on with what is left (one bulb: position, the angle
//!   drifts; none: prediction only) and the covariance grows. A unit whose every bulb is
//!   rejected for [`EstimatorOptions::reset_after`] ticks while they agree with each
//!   other as a rigid pair is re-fixed from them (counted as a reset).
//! - Joint rates come from a small constant-velocity Kalman filter per joint on the
//!   encoder angles.
//!
//! Nothing non-finite is accepted or emitted: inputs with NaN or infinities are rejected
//! and counted, and the output is checked before it leaves ([`Estimate::valid`] clears a
//! system whose data is stale, older than `max_age_ms`, or that is not initialized).
//!
//! # Where it is
//!
//! This file holds the [`Estimator`] with its options, counters, constructors and
//! accessors; the rest is split by concern: `filter` (the Kalman algebra), `joints` (the
//! encoders and joint filters), `thrust` (the valve commands and their impulses),
//! `membership` (the supervisor's events, dockings and restarts), `propagate` (the
//! prediction between frames), `measure` (the bulbs and [`Estimator::update`]), `step`
//! (one cycle's inputs by the process's rules),
//! `geometry` (the units' and the docked pair's mass geometry) and `output` (the
//! [`Estimate`] and [`World`] it gives).
//!
//! [`QuadThruster::nozzle_directions`]: float_shared::model::QuadThruster::nozzle_directions
//! [`Bulbs`]: float_shared::wire::Bulbs

mod filter;
mod geometry;
mod joints;
mod measure;
mod membership;
mod output;
mod propagate;
mod step;
mod thrust;

pub use joints::{encoder_counts, joint_angles};
pub use step::{EstimatorInputs, EstimatorOutputs, MembershipOutcome};

use float_shared::kinematics::NJ;
use float_shared::model::{ArmId, Model, TableId};
use float_shared::rig::{EstimatorConfig, RigConfig};
use float_shared::scenario::Scenario;
use float_shared::wire::{Estimate, Stamp, SupervisorStatus, ValveCommand};
use float_shared::world::{Dock, Holder, World};
use nalgebra::{SMatrix, SVector};

use joints::JointKf;

/// Index of RS in the estimate's arrays.
pub const RS: usize = 0;
/// Index of MS.
pub const MS: usize = 1;
/// Index of AS.
pub const AS: usize = 2;
/// Bit of RS in [`Estimate::valid`].
pub const VALID_RS: u32 = 1;
/// Bit of MS.
pub const VALID_MS: u32 = 2;
/// Bit of AS.
pub const VALID_AS: u32 = 4;

/// An event announced for more than this many ticks ahead is applied at once.
pub const MAX_EVENT_LEAD: u64 = 100;

/// Variance reported for a quantity that is not estimated (no data yet).
pub const UNKNOWN_VAR: f64 = 1e6;

type V6 = SVector<f64, 6>;
type M6 = SMatrix<f64, 6, 6>;
type V9 = SVector<f64, 9>;
type M9 = SMatrix<f64, 9, 9>;

/// Parameters of the estimator beyond [`EstimatorConfig`].
#[derive(Debug, Clone, PartialEq)]
pub struct EstimatorOptions {
    /// Encoder counts per joint revolution. Default 40000.
    pub encoder_counts: f64,
    /// Valve opening delay (ms): thrust starts this long after the period start.
    /// Default 0 (ignored; the process noise covers it).
    pub valve_open_ms: f64,
    /// Valve closing delay (ms). Default 0.
    pub valve_close_ms: f64,
    /// Relative uncertainty of each thrust impulse. Default 0.05.
    pub thrust_sigma: f64,
    /// Standard deviations added to the combined body's rates at a docking:
    /// `(m/s, rad/s)`. Default (0.002, 0.2 deg/s).
    pub dock_rate_sigma: (f64, f64),
    /// Standard deviations of the relative pose of table and robot at a docking, around
    /// the pose the latch centres them on (its play): `(m, rad)`. Default
    /// (0.0005, 0.1 deg).
    pub dock_pose_sigma: (f64, f64),
    /// Standard deviations of the rates when a unit is first fixed (the scenario's
    /// initial rates are the mean): `(m/s, rad/s)`. Default (0.02, 2 deg/s).
    pub initial_rate_sigma: (f64, f64),
    /// Process noise of the joint filters: white angular acceleration
    /// (rad/s^2 / sqrt(Hz)). Default 0.1.
    pub joint_accel_noise: f64,
    /// Largest plausible joint motion between two encoder frames (rad per s): faster
    /// jumps are rejected. Default 20.
    pub max_joint_rate: f64,
    /// Consecutive ticks with every bulb of a unit rejected (but self-consistent) after
    /// which the unit is re-fixed from its bulbs. Default 50.
    pub reset_after: u32,
    /// Factor on `accel_noise` and `angular_noise` for a unit that coasts: a table, or
    /// RS (alone or docked) while no valve is open and the joints hold still. Such a
    /// body has no thrust or joint motion whose errors the noise must cover; its rates
    /// change only at impacts, which are announced. Default 0.2.
    pub coast_noise_scale: f64,
}

impl Default for EstimatorOptions {
    fn default() -> Self {
        Self {
            encoder_counts: 40000.0,
            valve_open_ms: 0.0,
            valve_close_ms: 0.0,
            thrust_sigma: 0.05,
            dock_rate_sigma: (0.002, 0.2f64.to_radians()),
            dock_pose_sigma: (0.0005, 0.1f64.to_radians()),
            initial_rate_sigma: (0.02, 2f64.to_radians()),
            joint_accel_noise: 0.1,
            max_joint_rate: 20.0,
            reset_after: 50,
            coast_noise_scale: 0.2,
        }
    }
}

impl EstimatorOptions {
    /// The rig's figures: encoder resolution and valve delays, from `[hardware]`.
    pub fn from_rig(rig: &RigConfig) -> Self {
        Self {
            encoder_counts: rig.hardware.encoder_counts,
            valve_open_ms: rig.hardware.valve_open_ms,
            valve_close_ms: rig.hardware.valve_close_ms,
            ..Self::default()
        }
    }
}

/// Counters for the process's health.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EstimatorCounters {
    /// Updates run.
    pub updates: u64,
    /// Bulb readings fused.
    pub bulbs_used: u64,
    /// Bulb readings not valid in the input (lost by the PSD).
    pub bulbs_lost: u64,
    /// Bulb readings marked valid but non-finite or out of range: rejected.
    pub rejected: u64,
    /// Bulb readings farther than `outlier_sigma` from the prediction: rejected.
    pub outliers: u64,
    /// Inputs not after the previous one in time (ignored).
    pub out_of_order: u64,
    /// Encoder frames rejected (implausible jump).
    pub encoder_rejected: u64,
    /// Valve commands rejected (on-time longer than the period, clamped).
    pub valves_clamped: u64,
    /// Units re-fixed from their bulbs after persistent rejection, or after a
    /// non-finite state.
    pub resets: u64,
    /// Supervisor events applied.
    pub events_applied: u64,
    /// Supervisor events that could not be applied (inconsistent with the membership).
    pub events_ignored: u64,
    /// Supervisor events never seen (a jump of `event_seq`).
    pub events_missed: u64,
    /// Dockings taken from a latch seen in the encoder frame, before their announcement.
    pub latch_docks: u64,
}

#[derive(Debug, Clone)]
struct Free {
    x: V6,
    p: M6,
}

#[derive(Debug, Clone)]
struct Pair {
    table: TableId,
    /// The arm whose link 3 holds the table.
    arm: ArmId,
    x: V9,
    p: M9,
}

/// The state estimator. See the module documentation.
#[derive(Debug, Clone)]
pub struct Estimator {
    model: Model,
    cfg: EstimatorConfig,
    opts: EstimatorOptions,
    /// Membership (holders, docking); its poses are not used.
    members: World,
    initial_rates: [[f64; 3]; 3],
    initial_angles: [f64; 3],
    free: [Option<Free>; 3],
    pair: Option<Pair>,
    t_ns: Option<u64>,
    stamp: Stamp,
    q_meas: [f64; NJ],
    q_used: [f64; NJ],
    enc_ns: Option<u64>,
    joints: [JointKf; NJ],
    valves: [Option<ValveCommand>; 4],
    last_seq: u32,
    /// Latch bits of the last encoder frame, and a capture seen there (arm, tick) not
    /// applied yet.
    latched: u8,
    latch_rise: Option<(ArmId, u64)>,
    pending: [Option<SupervisorStatus>; 4],
    last_seen: [Option<u64>; 3],
    reject_run: [u32; 3],
    fixed_once: [bool; 3],
    counters: EstimatorCounters,
    last: Estimate,
    /// Restarted: the membership is not known until the supervisor's arrives.
    await_members: bool,
}

impl Estimator {
    /// An estimator for a scenario (its model and initial membership of workpieces) with
    /// the default [`EstimatorOptions`].
    pub fn new(scenario: &Scenario, cfg: &EstimatorConfig) -> Self {
        Self::with_options(scenario, cfg, EstimatorOptions::default())
    }

    /// An estimator with the rig's estimator section and plant figures
    /// ([`EstimatorOptions::from_rig`]).
    pub fn from_rig(scenario: &Scenario, rig: &RigConfig) -> Self {
        Self::with_options(scenario, &rig.estimator, EstimatorOptions::from_rig(rig))
    }

    /// An estimator with explicit options.
    pub fn with_options(
        scenario: &Scenario,
        cfg: &EstimatorConfig,
        opts: EstimatorOptions,
    ) -> Self {
        let members = World::initial(scenario);
        let q = scenario.initial.robot.q;
        let ini = &scenario.initial;
        let mut e = Self {
            model: scenario.model.clone(),
            cfg: cfg.clone(),
            opts,
            members,
            initial_rates: [
                ini.robot.rates,
                ini.material_table.rates,
                ini.assembly_table.rates,
            ],
            initial_angles: [
                ini.robot.pose.theta,
                ini.material_table.pose.theta,
                ini.assembly_table.pose.theta,
            ],
            free: [None, None, None],
            pair: None,
            t_ns: None,
            stamp: Stamp::default(),
            q_meas: q,
            q_used: q,
            enc_ns: None,
            joints: q.map(JointKf::new),
            valves: [None; 4],
            last_seq: 0,
            latched: 0,
            latch_rise: None,
            pending: [None; 4],
            last_seen: [None; 3],
            reject_run: [0; 3],
            fixed_once: [false; 3],
            counters: EstimatorCounters::default(),
            last: Estimate::default(),
            await_members: false,
        };
        e.last = e.estimate_now(0);
        e
    }

    /// The counters so far.
    pub fn counters(&self) -> &EstimatorCounters {
        &self.counters
    }

    /// The last estimate returned by [`Estimator::update`].
    pub fn estimate(&self) -> &Estimate {
        &self.last
    }

    /// The membership the estimator holds: where each workpiece is and the docking in
    /// force.
    pub fn holders(&self) -> (&[Holder], Option<Dock>) {
        (&self.members.holders, self.members.dock)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tools::calibrate::Gauss;
    use float_shared::wire::{Bulbs, EncoderFrame, MAX_BULBS};

    fn scenario() -> Scenario {
        Scenario::default_l_assembly().unwrap()
    }

    /// Garbage in: never a NaN out.
    #[test]
    fn garbage_never_gives_a_non_finite_estimate() {
        let sc = scenario();
        let mut e = Estimator::new(&sc, &EstimatorConfig::default());
        let mut g = Gauss::new(11);
        let bits = |g: &mut Gauss| -> f64 {
            let u = g.uniform();
            if u < 0.1 {
                f64::NAN
            } else if u < 0.15 {
                f64::INFINITY
            } else if u < 0.2 {
                f64::from_bits((g.uniform() * u64::MAX as f64) as u64)
            } else {
                g.uniform() * 4.0 - 0.5
            }
        };
        for k in 1..3000u64 {
            let mut b = Bulbs {
                stamp: Stamp::of_tick(k, 10_000_000),
                valid: (g.uniform() * 64.0) as u32,
                ..Bulbs::default()
            };
            for i in 0..MAX_BULBS {
                b.pos[i] = [bits(&mut g), bits(&mut g)];
                b.sigma[i] = bits(&mut g).abs() * 1e-3;
            }
            let mut enc = EncoderFrame {
                stamp: b.stamp,
                ..EncoderFrame::default()
            };
            for c in enc.counts.iter_mut() {
                *c = ((g.uniform() - 0.5) * 2e9) as i32;
            }
            e.set_encoders(&enc);
            let mut v = ValveCommand {
                stamp: b.stamp,
                period_ns: 10_000_000,
                ..ValveCommand::default()
            };
            for o in v.on_ns.iter_mut() {
                *o = (g.uniform() * 2e7) as u32;
            }
            e.set_valves(&v);
            if k % 97 == 0 {
                let st = SupervisorStatus {
                    event_seq: (k / 97) as u32,
                    event_kind: (g.uniform() * 6.0) as u8,
                    event_part: (g.uniform() * 10.0) as u8,
                    event_arm: (g.uniform() * 3.0) as u8,
                    event_table: (g.uniform() * 3.0) as u8,
                    event_slot: (g.uniform() * 10.0) as u8,
                    ..SupervisorStatus::default()
                };
                e.set_supervisor(&st);
            }
            let est = e.update(&b);
            let fin = est.x.iter().flatten().all(|v| v.is_finite())
                && est.xd.iter().flatten().all(|v| v.is_finite())
                && est.var.iter().flatten().all(|v| v.is_finite())
                && est.q.iter().all(|v| v.is_finite())
                && est.qd.iter().all(|v| v.is_finite());
            assert!(fin, "tick {k}: {est:?}");
        }
        let c = e.counters();
        assert!(c.rejected > 1000, "{c:?}");
    }
}
