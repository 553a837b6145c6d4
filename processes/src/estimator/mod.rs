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
//!   (constant but//!   estimated). All four bulbs are fused into it. At the DOCK announcement the two free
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

use float_shared::geom::{cross, perp, rotate, Pose, Twist};
use float_shared::kinematics::{self, RobotInertia, NB, NJ};
use float_shared::model::{ArmId, MassProps, Model, RobotModel, TableId};
use float_shared::rig::{EstimatorConfig, RigConfig};
use float_shared::scenario::Scenario;
use float_shared::wire::{
    event_kind, Bulbs, EncoderFrame, Estimate, Stamp, SupervisorStatus, ValveCommand, JOINTS,
    MAX_BULBS, NOZZLES,
};
use float_shared::world::{Dock, Holder, Owner, RobotState, TableState, World};
use glam::DVec2;
use nalgebra::{Matrix2, SMatrix, SVector, Vector2};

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

/// Joint angles from encoder counts: `counts * 2 pi / counts_per_rev`.
pub fn joint_angles(counts: &[i32; JOINTS], counts_per_rev: f64) -> [f64; JOINTS] {
    counts.map(|c| f64::from(c) * std::f64::consts::TAU / counts_per_rev)
}

/// Encoder counts of joint angles (the inverse of [`joint_angles`], rounded): for the
/// plant and for tests.
pub fn encoder_counts(q: &[f64; JOINTS], counts_per_rev: f64) -> [i32; JOINTS] {
    q.map(|a| (a * counts_per_rev / std::f64::consts::TAU).round() as i32)
}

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
    /// The rig's figures: encoder resolution and valve delays of its plant section.
    pub fn from_rig(rig: &RigConfig) -> Self {
        Self {
            encoder_counts: rig.plant.encoder_counts,
            valve_open_ms: rig.plant.valve_open_ms,
            valve_close_ms: rig.plant.valve_close_ms,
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

/// Mass properties of the docked pair's parts, in the base frame (robot) and the table
/// frame (table).
#[derive(Debug, Clone, Copy)]
struct PairGeo {
    m_r: f64,
    rho_r: DVec2,
    h_r: f64,
    m_t: f64,
    com_t: DVec2,
    i_t: f64,
    /// The link-3 frame of the docked arm in the base frame.
    link3: Pose,
}

impl PairGeo {
    fn mass(&self) -> f64 {
        self.m_r + self.m_t
    }
    /// The combined centre of mass in the base frame for the relative pose `r`.
    fn rho(&self, r: &Pose) -> DVec2 {
        (self.rho_r * self.m_r + r.transform(self.com_t) * self.m_t) / self.mass()
    }
    /// The table frame in the base frame for the pair's state.
    fn rel(&self, x: &V9) -> Pose {
        self.link3.compose(&rel_pose(x))
    }
    fn inertia(&self, r: &Pose) -> f64 {
        let c = self.rho(r);
        self.h_r
            + self.m_r * (self.rho_r - c).length_squared()
            + self.i_t
            + self.m_t * (r.transform(self.com_t) - c).length_squared()
    }
}

/// The table frame in the link-3 frame of the docked arm, from the pair's state.
fn rel_pose(x: &V9) -> Pose {
    Pose::new(x[6], x[7], x[8])
}

/// A constant-velocity Kalman filter of one joint.
#[derive(Debug, Clone, Copy)]
struct JointKf {
    q: f64,
    qd: f64,
    p: [[f64; 2]; 2],
}

impl JointKf {
    fn new(q: f64) -> Self {
        Self {
            q,
            qd: 0.0,
            p: [[1e-6, 0.0], [0.0, 1.0]],
        }
    }
    fn step(&mut self, z: f64, dt: f64, qn: f64, r: f64) {
        if dt > 0.0 {
            self.q += self.qd * dt;
            let [[a, b], [_, d]] = self.p;
            let a1 = a + 2.0 * dt * b + dt * dt * d + qn * dt * dt * dt / 3.0;
            let b1 = b + dt * d + qn * dt * dt / 2.0;
            let d1 = d + qn * dt;
            self.p = [[a1, b1], [b1, d1]];
        }
        let [[a, b], [_, d]] = self.p;
        let s = a + r;
        let (k0, k1) = (a / s, b / s);
        let nu = z - self.q;
        self.q += k0 * nu;
        self.qd += k1 * nu;
        self.p = [
            [(1.0 - k0) * a, (1.0 - k0) * b],
            [(1.0 - k0) * b, d - k1 * b],
        ];
    }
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

/// Bulb indices of each unit.
fn unit_bulbs(u: usize) -> [usize; 2] {
    [2 * u, 2 * u + 1]
}

fn unit_of_table(t: TableId) -> usize {
    1 + t.index()
}

fn table_of_unit(u: usize) -> TableId {
    if u == MS {
        TableId::Material
    } else {
        TableId::Assembly
    }
}

/// Central-difference Jacobian of a map from `N` states to `M` outputs.
fn jacobian<const N: usize, const M: usize>(
    x: &SVector<f64, N>,
    f: impl Fn(&SVector<f64, N>) -> SVector<f64, M>,
) -> SMatrix<f64, M, N> {
    let mut j = SMatrix::<f64, M, N>::zeros();
    for c in 0..N {
        let h = 1e-6 * x[c].abs().max(1.0);
        let mut a = *x;
        let mut b = *x;
        a[c] += h;
        b[c] -= h;
        let d = (f(&a) - f(&b)) / (2.0 * h);
        j.set_column(c, &d);
    }
    j
}

fn symmetrize<const N: usize>(p: &mut SMatrix<f64, N, N>) {
    let t = p.transpose();
    *p = (*p + t) * 0.5;
}

/// Squared Mahalanobis distance of a bulb from its prediction.
fn mahalanobis<const N: usize>(
    p: &SMatrix<f64, N, N>,
    hj: &SMatrix<f64, 2, N>,
    nu: Vector2<f64>,
    r: f64,
) -> f64 {
    let s = hj * p * hj.transpose() + Matrix2::identity() * r;
    match s.try_inverse() {
        Some(si) => nu.dot(&(si * nu)),
        None => f64::INFINITY,
    }
}

/// One Kalman update with a 2-D position (Joseph form).
fn kalman<const N: usize>(
    x: &mut SVector<f64, N>,
    p: &mut SMatrix<f64, N, N>,
    hj: &SMatrix<f64, 2, N>,
    nu: Vector2<f64>,
    r: f64,
) -> bool {
    let s = hj * *p * hj.transpose() + Matrix2::identity() * r;
    let Some(si) = s.try_inverse() else {
        return false;
    };
    let k = *p * hj.transpose() * si;
    let dx = k * nu;
    if !dx.iter().all(|v| v.is_finite()) {
        return false;
    }
    *x += dx;
    let ikh = SMatrix::<f64, N, N>::identity() - k * hj;
    *p = ikh * *p * ikh.transpose() + k * k.transpose() * r;
    symmetrize(p);
    true
}

/// Process noise of a rigid unit over `dt`: white accelerations; angular in terms of
/// the angular momentum (`inertia`).
fn rigid_q(dt: f64, qa: f64, qw: f64, inertia: f64) -> M6 {
    let mut q = M6::zeros();
    let (d2, d3) = (dt * dt / 2.0, dt * dt * dt / 3.0);
    for i in 0..2 {
        q[(i, i)] = qa * qa * d3;
        q[(i, i + 3)] = qa * qa * d2;
        q[(i + 3, i)] = qa * qa * d2;
        q[(i + 3, i + 3)] = qa * qa * dt;
    }
    q[(2, 2)] = qw * qw * d3;
    q[(2, 5)] = qw * qw * inertia * d2;
    q[(5, 2)] = q[(2, 5)];
    q[(5, 5)] = qw * qw * inertia * inertia * dt;
    q
}

/// The effect of thrust over a propagation step on a rigid unit.
#[derive(Debug, Clone, Copy, Default)]
struct Push {
    /// Change of the centre-of-mass velocity (F, m/s).
    dv: DVec2,
    /// Change of the centre-of-mass position at the step's end (m).
    dc: DVec2,
    /// Change of the angular momentum (N m s).
    dl: f64,
    /// Change of the angle at the step's end (rad).
    dth: f64,
    /// Variance of the velocity change (per axis) and of the momentum change.
    var_v: f64,
    var_l: f64,
}

fn all_finite<const N: usize>(x: &SVector<f64, N>) -> bool {
    x.iter().all(|v| v.is_finite())
}

fn all_finite_m<const N: usize>(p: &SMatrix<f64, N, N>) -> bool {
    p.iter().all(|v| v.is_finite())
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

    /// Sets the membership (e.g. after a restart, from a record of the events applied).
    /// The filters are not touched.
    pub fn set_membership(&mut self, holders: Vec<Holder>, dock: Option<Dock>) {
        if holders.len() == self.members.holders.len() {
            self.members.holders = holders;
            self.members.dock = dock;
        }
    }

    /// A restart mid-run: the scenario's initial state says nothing any more. Until the
    /// supervisor's membership arrives ([`Estimator::take_membership`]) every estimate
    /// is invalid (the supervisor holds); then each unit is fixed from its bulbs with its
    /// rates unknown (at rest, `initial_rate_sigma`), so the supervisor holds until they
    /// have converged.
    pub fn cold_start(&mut self) {
        self.await_members = true;
        self.fixed_once = [true; 3];
        self.initial_rates = [[0.0; 3]; 3];
    }

    /// Whether the estimator waits for the supervisor's membership (after
    /// [`Estimator::cold_start`]).
    pub fn awaits_membership(&self) -> bool {
        self.await_members
    }

    /// Takes the supervisor's membership if the estimator waits for it; the events
    /// announced up to its `event_seq` count as applied. Returns whether it was taken; an
    /// inconsistent membership is an error (and is not taken).
    pub fn take_membership(&mut self, m: &float_shared::wire::Membership) -> Result<bool, String> {
        if !self.await_members {
            return Ok(false);
        }
        let (holders, dock) = m.to_world(&self.model)?;
        self.members.holders = holders;
        self.members.dock = dock;
        self.last_seq = m.event_seq;
        self.pair = None;
        self.free = [None, None, None];
        self.await_members = false;
        Ok(true)
    }

    /// The estimate as a [`World`] (base and table poses and twists, joint angles and
    /// rates, membership), e.g. for planning from it. `None` until RS, MS and AS are all
    /// initialized.
    pub fn world(&self) -> Option<World> {
        let sys = self.systems_now()?;
        let mut w = self.members.clone();
        let q = self.q_meas;
        let qd = self.joints.map(|j| j.qd);
        let geo = self.robot_geo(&q);
        let rs = sys[RS];
        let theta0 = rs[2];
        let base = Pose {
            p: DVec2::new(rs[0], rs[1]) - rotate(theta0, geo.0),
            theta: theta0,
        };
        // The base twist from the centre of mass velocity, the base rate and the joint
        // rates (Eqs. 2-3): v_rel = -omega0 perp(rho) - u_bar.
        let fr = kinematics::free_base_rates(
            &self.model.robot,
            &self.members.robot_inertia(&self.model),
            &q,
            &qd,
            0.0,
        );
        let v_rel = fr.v_rel + (fr.omega0 - rs[5]) * perp(fr.posture.rs_com);
        w.robot = RobotState {
            base,
            twist: Twist {
                v: DVec2::new(rs[3], rs[4]) + rotate(theta0, v_rel),
                omega: rs[5],
            },
            q,
            qd,
        };
        for t in TableId::BOTH {
            let s = sys[unit_of_table(t)];
            let mp = self.members.table_mass_props(&self.model, t);
            let pose = Pose {
                p: DVec2::new(s[0], s[1]) - rotate(s[2], mp.com),
                theta: s[2],
            };
            w.tables[t.index()] = TableState {
                pose,
                twist: Twist::new(s[3], s[4], s[5]).shifted(pose.p - DVec2::new(s[0], s[1])),
            };
        }
        Some(w)
    }

    // ------------------------------------------------------------------ geometry

    /// RS centre of mass in F0, mass, centroidal inertia, at joint angles `q`.
    fn robot_geo(&self, q: &[f64; NJ]) -> (DVec2, f64, f64) {
        let ri = self.members.robot_inertia(&self.model);
        let p = kinematics::posture(&self.model.robot, &ri, q);
        (p.rs_com, p.mass, p.inertia)
    }

    fn table_geo(&self, t: TableId) -> MassProps {
        self.members.table_mass_props(&self.model, t)
    }

    /// Centre of mass in the unit's frame, mass and inertia of a unit's system.
    fn unit_geo(&self, u: usize, q: &[f64; NJ]) -> (DVec2, f64, f64) {
        if u == RS {
            self.robot_geo(q)
        } else {
            let mp = self.table_geo(table_of_unit(u));
            (mp.com, mp.mass, mp.inertia)
        }
    }

    fn pair_geo(&self, t: TableId, arm: ArmId, q: &[f64; NJ]) -> PairGeo {
        let (rho_r, m_r, h_r) = self.robot_geo(q);
        let mp = self.table_geo(t);
        PairGeo {
            m_r,
            rho_r,
            h_r,
            m_t: mp.mass,
            com_t: mp.com,
            i_t: mp.inertia,
            link3: kinematics::link_frames(&self.model.robot, q)[3 * arm.index() + 2],
        }
    }

    /// The docked pair's model with the current membership.
    fn pair_model(&self, t: TableId, arm: ArmId) -> PairModel<'_> {
        PairModel {
            robot: &self.model.robot,
            arm,
            ri: self.members.robot_inertia(&self.model),
            mp_t: self.table_geo(t),
        }
    }

    /// Model bulb positions of a unit in its frame.
    fn model_bulbs(&self, u: usize) -> [DVec2; 2] {
        let b = if u == RS {
            &self.model.robot.bulbs
        } else {
            &self.model.table(table_of_unit(u)).bulbs
        };
        [
            b.first().copied().unwrap_or_default(),
            b.get(1).copied().unwrap_or_default(),
        ]
    }

    // ------------------------------------------------------------------ inputs

    /// The valve command of the previous period (its stamp is the period's start).
    pub fn set_valves(&mut self, cmd: &ValveCommand) {
        let mut c = *cmd;
        if c.safe != 0 {
            c.on_ns = [0; NOZZLES];
        }
        if c.period_ns > 0 && c.on_ns.iter().any(|&o| o > c.period_ns) {
            self.counters.valves_clamped += 1;
            for o in c.on_ns.iter_mut() {
                *o = (*o).min(c.period_ns);
            }
        }
        if let Some(slot) = self
            .valves
            .iter_mut()
            .find(|v| v.is_some_and(|v| v.stamp.tick == c.stamp.tick))
        {
            *slot = Some(c);
            return;
        }
        // Replace the oldest.
        let k = (0..self.valves.len())
            .min_by_key(|&i| self.valves[i].map_or(0, |v| v.stamp.tick_ns.saturating_add(1)))
            .unwrap_or(0);
        self.valves[k] = Some(c);
    }

    /// Encoder counts of this tick.
    pub fn set_encoders(&mut self, enc: &EncoderFrame) {
        let rose = enc.latched & !self.latched & 3;
        self.latched = enc.latched;
        if rose != 0 {
            let arm = if rose & 1 != 0 { ArmId::A } else { ArmId::B };
            self.latch_rise = Some((arm, enc.stamp.tick));
        }
        let q = joint_angles(&enc.counts, self.opts.encoder_counts);
        if !q.iter().all(|v| v.is_finite()) {
            self.counters.encoder_rejected += 1;
            return;
        }
        let t = enc.stamp.tick_ns;
        let dt = match self.enc_ns {
            Some(t0) if t <= t0 => {
                self.counters.out_of_order += 1;
                return;
            }
            Some(t0) => (t - t0) as f64 * 1e-9,
            None => 0.0,
        };
        if self.enc_ns.is_some() {
            let jump = q
                .iter()
                .zip(self.q_meas.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            if jump > self.opts.max_joint_rate * dt.max(1e-3) {
                self.counters.encoder_rejected += 1;
                return;
            }
        }
        let res = std::f64::consts::TAU / self.opts.encoder_counts;
        let r = res * res / 12.0;
        let qn = self.opts.joint_accel_noise.powi(2);
        let first = self.enc_ns.is_none();
        for (kf, &qj) in self.joints.iter_mut().zip(q.iter()) {
            if first {
                *kf = JointKf::new(qj);
            } else {
                kf.step(qj, dt, qn, r);
            }
        }
        self.q_meas = q;
        self.enc_ns = Some(t);
    }

    /// The supervisor's status: takes its last event if it is new (each `event_seq`
    /// once). An event is taken to happen at the time of its `event_tick`: one for a tick
    /// already processed is applied now (at the estimate's time), one for the tick to come
    /// is applied in that tick's [`Estimator::update`], after the propagation to its time
    /// and before its bulbs. Returns whether a new event was taken.
    pub fn set_supervisor(&mut self, st: &SupervisorStatus) -> bool {
        if st.event_seq == 0 || st.event_seq == self.last_seq {
            return false;
        }
        if st.event_seq > self.last_seq.wrapping_add(1) {
            self.counters.events_missed += u64::from(st.event_seq - self.last_seq - 1);
        }
        self.last_seq = st.event_seq;
        let now = self.t_ns.is_none()
            || st.event_tick <= self.stamp.tick
            || st.event_tick > self.stamp.tick + MAX_EVENT_LEAD;
        if !now {
            if let Some(slot) = self.pending.iter_mut().find(|p| p.is_none()) {
                *slot = Some(*st);
                return true;
            }
            // No room: what is queued happens first.
            self.apply_due(u64::MAX);
        }
        self.apply_event(st);
        true
    }

    /// Applies the queued events due at or before `tick`, in the order announced.
    fn apply_due(&mut self, tick: u64) {
        loop {
            let next = (0..self.pending.len())
                .filter(|&i| self.pending[i].is_some_and(|p| p.event_tick <= tick))
                .min_by_key(|&i| self.pending[i].map_or(u32::MAX, |p| p.event_seq));
            let Some(i) = next else {
                return;
            };
            if let Some(st) = self.pending[i].take() {
                self.apply_event(&st);
            }
        }
    }

    fn apply_event(&mut self, st: &SupervisorStatus) {
        let ok = match st.event_kind {
            event_kind::DOCK => self.on_dock(st),
            event_kind::PICKUP => self.on_pickup(st),
            event_kind::RELEASE => self.on_release(st),
            event_kind::JOIN => self.on_join(st),
            _ => false,
        };
        if ok {
            self.counters.events_applied += 1;
        } else {
            self.counters.events_ignored += 1;
        }
    }

    fn arm_of(code: u8) -> Option<ArmId> {
        match code {
            0 => Some(ArmId::A),
            1 => Some(ArmId::B),
            _ => None,
        }
    }

    fn table_of(code: u8) -> Option<TableId> {
        match code {
            0 => Some(TableId::Material),
            1 => Some(TableId::Assembly),
            _ => None,
        }
    }

    fn on_dock(&mut self, st: &SupervisorStatus) -> bool {
        let (Some(table), Some(arm)) = (Self::table_of(st.event_table), Self::arm_of(st.event_arm))
        else {
            return false;
        };
        let part = st.event_part as usize;
        if let Some(d) = self.members.dock {
            // Already docked from the latch: the announcement confirms it.
            return d.table == table && d.arm == arm && d.part == part;
        }
        if part >= self.members.holders.len() {
            return false;
        }
        let release = self.members.owner(part) == Owner::Robot(arm);
        if !release && self.members.owner(part) != Owner::Table(table) {
            return false;
        }
        let slot = release.then_some(st.event_slot as usize);
        // The latch centres the table on the contact: its frame in the base frame follows
        // from the joint angles (gripper frame on the grasp frame for a pickup, the held
        // part's frame on the slot frame for a release).
        let q = self.q_meas;
        let links = kinematics::link_frames(&self.model.robot, &q);
        let link3 = links[3 * arm.index() + 2];
        let pio = self.members.pose_in_owner(part);
        let r_kin = match slot {
            None => link3
                .compose(&self.model.robot.arm(arm).gripper)
                .compose(&self.model.workpieces[part].grasp.inverse())
                .compose(&pio.inverse()),
            Some(k) => {
                let Some(sl) = self.model.table(table).slots.get(k) else {
                    return false;
                };
                link3.compose(&pio).compose(&sl.pose.inverse())
            }
        };
        self.members.dock = Some(Dock {
            table,
            arm,
            part,
            slot,
        });
        let u = unit_of_table(table);
        match (self.free[RS].take(), self.free[u].take()) {
            (Some(r), Some(t)) => {
                let geo = self.pair_geo(table, arm, &q);
                let mut x12 = SVector::<f64, 12>::zeros();
                x12.fixed_rows_mut::<6>(0).copy_from(&r.x);
                x12.fixed_rows_mut::<6>(6).copy_from(&t.x);
                // Where the estimates put the table; far from the contact (a wrong
                // announcement or a lost track), trust them rather than the geometry.
                let r_est = merge(&geo, &x12, None);
                let r_est = rel_pose(&r_est);
                let near = (r_est.p - r_kin.p).length() < 0.02
                    && float_shared::geom::wrap_angle(r_est.theta - r_kin.theta).abs() < 0.1;
                let rel = near.then_some(r_kin);
                // The state holds the table frame in the link-3 frame.
                let f = |x: &SVector<f64, 12>| {
                    let mut y = merge(&geo, x, rel);
                    let a = geo.link3.inverse().compose(&rel_pose(&y));
                    y[6] = a.p.x;
                    y[7] = a.p.y;
                    y[8] = a.theta;
                    y
                };
                let x9 = f(&x12);
                let j = jacobian(&x12, f);
                let mut p12 = SMatrix::<f64, 12, 12>::zeros();
                p12.fixed_view_mut::<6, 6>(0, 0).copy_from(&r.p);
                p12.fixed_view_mut::<6, 6>(6, 6).copy_from(&t.p);
                let mut p9 = j * p12 * j.transpose();
                let (sv, sw) = self.opts.dock_rate_sigma;
                let (sp, sa) = self.opts.dock_pose_sigma;
                let inertia = geo.inertia(&geo.rel(&x9));
                p9[(3, 3)] += sv * sv;
                p9[(4, 4)] += sv * sv;
                p9[(5, 5)] += (sw * inertia).powi(2);
                p9[(6, 6)] += sp * sp;
                p9[(7, 7)] += sp * sp;
                p9[(8, 8)] += sa * sa;
                symmetrize(&mut p9);
                if all_finite(&x9) && all_finite_m(&p9) {
                    self.pair = Some(Pair {
                        table,
                        arm,
                        x: x9,
                        p: p9,
                    });
                }
            }
            _ => {
                // Not both known: the pair is fixed from its bulbs when they come.
                self.pair = None;
            }
        }
        let seen = self.last_seen[RS].max(self.last_seen[u]);
        self.last_seen[RS] = seen;
        self.last_seen[u] = seen;
        true
    }

    /// The docking a capture by `arm` made, from the estimated poses: the workpiece on a
    /// table whose grasp frame is nearest the empty gripper (pickup docking), or the free
    /// slot nearest a part the arm holds (release docking). As an announcement.
    fn infer_dock(&self, arm: ArmId) -> Option<SupervisorStatus> {
        let m = &self.model;
        let q = self.q_meas;
        let rs = self.free[RS].as_ref()?;
        let (rho, _, _) = self.robot_geo(&q);
        let base = Pose {
            p: DVec2::new(rs.x[0], rs.x[1]) - rotate(rs.x[2], rho),
            theta: rs.x[2],
        };
        let link3 = base.compose(&kinematics::link_frames(&m.robot, &q)[3 * arm.index() + 2]);
        let table_pose = |t: TableId| -> Option<Pose> {
            let f = self.free[unit_of_table(t)].as_ref()?;
            let com = self.table_geo(t).com;
            Some(Pose {
                p: DVec2::new(f.x[0], f.x[1]) - rotate(f.x[2], com),
                theta: f.x[2],
            })
        };
        let dist = |a: &Pose, b: &Pose| -> Option<f64> {
            let (dp, da) = (
                (a.p - b.p).length(),
                float_shared::geom::wrap_angle(a.theta - b.theta).abs(),
            );
            (dp < 0.02 && da < 0.2).then_some(dp + 0.1 * da)
        };
        let n = self.members.holders.len();
        let held: Vec<usize> = (0..n)
            .filter(|&w| self.members.owner(w) == Owner::Robot(arm))
            .collect();
        let mut best: Option<(f64, TableId, usize, usize)> = None;
        for t in TableId::BOTH {
            let Some(tp) = table_pose(t) else {
                continue;
            };
            if held.is_empty() {
                let gripper = link3.compose(&m.robot.arm(arm).gripper);
                for w in 0..n {
                    if self.members.owner(w) != Owner::Table(t) || self.members.root(w) != w {
                        continue;
                    }
                    let grasp = tp
                        .compose(&self.members.pose_in_owner(w))
                        .compose(&m.workpieces[w].grasp);
                    if let Some(d) = dist(&gripper, &grasp) {
                        if best.is_none_or(|b| d < b.0) {
                            best = Some((d, t, w, 0));
                        }
                    }
                }
            } else {
                for (k, sl) in m.table(t).slots.iter().enumerate() {
                    let taken = self.members.holders.iter().any(
                        |h| matches!(h, Holder::Slot { table, slot, .. } if *table == t && *slot == k),
                    );
                    if taken {
                        continue;
                    }
                    let slot = tp.compose(&sl.pose);
                    for &w in &held {
                        let part = link3.compose(&self.members.pose_in_owner(w));
                        if let Some(d) = dist(&part, &slot) {
                            if best.is_none_or(|b| d < b.0) {
                                best = Some((d, t, w, k));
                            }
                        }
                    }
                }
            }
        }
        let (_, t, w, k) = best?;
        Some(SupervisorStatus {
            event_kind: event_kind::DOCK,
            event_part: w as u8,
            event_arm: arm.index() as u8,
            event_table: t.index() as u8,
            event_slot: k as u8,
            ..SupervisorStatus::default()
        })
    }

    /// Ends the docking (if any) after a membership change made by `change`: the pair
    /// splits into two free units with the rigid field's velocities at their new centres
    /// of mass. Without a docking, each unit keeps its frame's motion.
    fn change_membership(&mut self, change: impl FnOnce(&mut World)) {
        let q = self.q_meas;
        match self.pair.take() {
            Some(pair) => {
                let qd = self.joints.map(|j| j.qd);
                let before = self.pair_model(pair.table, pair.arm);
                let (ri_before, mp_before) = (before.ri, before.mp_t);
                change(&mut self.members);
                self.members.dock = None;
                let ri_after = self.members.robot_inertia(&self.model);
                let mp_after = self.table_geo(pair.table);
                let pm = PairModel {
                    robot: &self.model.robot,
                    arm: pair.arm,
                    ri: ri_before,
                    mp_t: mp_before,
                };
                // The bodies' motion from the pair (old members); the systems' from the
                // new members: momentum about each new centre of mass.
                let f = |x: &V9| {
                    let (frames, table, ttw) = pair_frames(&pm, x, &q, &qd);
                    let y = systems_of(&frames, &table, &ttw, &ri_after, &mp_after);
                    SVector::<f64, 12>::from_column_slice(&[
                        y[0], y[1], y[2], y[3], y[4], y[5], y[7], y[8], y[9], y[10], y[11], y[12],
                    ])
                };
                let x12 = f(&pair.x);
                let j = jacobian(&pair.x, f);
                let p12 = j * pair.p * j.transpose();
                let mut xr = V6::zeros();
                let mut xt = V6::zeros();
                xr.copy_from(&x12.fixed_rows::<6>(0));
                xt.copy_from(&x12.fixed_rows::<6>(6));
                let mut pr: M6 = p12.fixed_view::<6, 6>(0, 0).into_owned();
                let mut pt: M6 = p12.fixed_view::<6, 6>(6, 6).into_owned();
                symmetrize(&mut pr);
                symmetrize(&mut pt);
                let u = unit_of_table(pair.table);
                self.free[RS] = Some(Free { x: xr, p: pr });
                self.free[u] = Some(Free { x: xt, p: pt });
            }
            None => {
                let before: [(DVec2, f64, f64); 3] = [0, 1, 2].map(|u| self.unit_geo(u, &q));
                change(&mut self.members);
                self.members.dock = None;
                for (u, b) in before.into_iter().enumerate() {
                    let after = self.unit_geo(u, &q);
                    if let Some(f) = self.free[u].as_mut() {
                        refit_free(f, b, after);
                    }
                }
            }
        }
    }

    fn on_pickup(&mut self, st: &SupervisorStatus) -> bool {
        let (Some(table), Some(arm)) = (Self::table_of(st.event_table), Self::arm_of(st.event_arm))
        else {
            return false;
        };
        let w = st.event_part as usize;
        if w >= self.members.holders.len() || self.members.owner(w) != Owner::Table(table) {
            return false;
        }
        if self
            .members
            .holders
            .iter()
            .any(|h| matches!(h, Holder::Gripper { arm: a, .. } if *a == arm))
        {
            return false;
        }
        let rel = self
            .model
            .robot
            .arm(arm)
            .gripper
            .compose(&self.model.workpieces[w].grasp.inverse());
        self.change_membership(|m| m.holders[w] = Holder::Gripper { arm, rel });
        true
    }

    fn on_release(&mut self, st: &SupervisorStatus) -> bool {
        let Some(table) = Self::table_of(st.event_table) else {
            return false;
        };
        let w = st.event_part as usize;
        let k = st.event_slot as usize;
        if w >= self.members.holders.len() || k >= self.model.table(table).slots.len() {
            return false;
        }
        if !matches!(self.members.owner(w), Owner::Robot(_)) {
            return false;
        }
        let root = self.members.root(w);
        let n = self.members.holders.len();
        let members: Vec<usize> = (0..n).filter(|&i| self.members.root(i) == root).collect();
        let pw = self.members.pose_in_owner(w);
        let rels: Vec<(usize, Pose)> = members
            .iter()
            .map(|&i| (i, pw.inverse().compose(&self.members.pose_in_owner(i))))
            .collect();
        let slot_pose = self.model.table(table).slots[k].pose;
        self.change_membership(|m| {
            for (i, rel) in rels {
                m.holders[i] = if i == w {
                    Holder::Slot {
                        table,
                        slot: k,
                        rel: slot_pose,
                    }
                } else {
                    Holder::Joined { to: w, rel }
                };
            }
        });
        true
    }

    fn on_join(&mut self, st: &SupervisorStatus) -> bool {
        let x = st.event_part as usize;
        let y = st.event_slot as usize;
        let n = self.members.holders.len();
        if x >= n || y >= n || x == y {
            return false;
        }
        let Holder::Gripper { arm: ax, rel: rx } = self.members.holders[x] else {
            return false;
        };
        let Owner::Robot(ay) = self.members.owner(y) else {
            return false;
        };
        if ax == ay || self.members.root(y) == x {
            return false;
        }
        let links = kinematics::link_frames(&self.model.robot, &self.q_meas);
        let px = links[3 * ax.index() + 2].compose(&rx);
        let py = links[3 * ay.index() + 2].compose(&self.members.pose_in_owner(y));
        let kin = py.inverse().compose(&px);
        // The features that coincide: the pair whose join pose is nearest the kinematic one.
        let mut rel = kin;
        let mut best = f64::INFINITY;
        for fx in &self.model.workpieces[x].features {
            for fy in &self.model.workpieces[y].features {
                let cand = fy.pose.compose(&fx.pose.inverse());
                let d = (cand.p - kin.p).length()
                    + 0.05 * float_shared::geom::wrap_angle(cand.theta - kin.theta).abs();
                if d < best && d < 0.02 {
                    best = d;
                    rel = cand;
                }
            }
        }
        self.change_membership(|m| m.holders[x] = Holder::Joined { to: y, rel });
        true
    }

    // ------------------------------------------------------------------ propagation

    /// The thrust pulses over `[ta, tb]` (ns): per nozzle, the overlap's duration and
    /// its mid time, as seconds before `tb`.
    fn pulses(&self, ta: u64, tb: u64, mut out: impl FnMut(usize, f64, f64)) {
        let open = (self.opts.valve_open_ms * 1e6).max(0.0) as u64;
        let close = (self.opts.valve_close_ms * 1e6).max(0.0) as u64;
        for c in self.valves.iter().flatten() {
            for (n, &on) in c.on_ns.iter().enumerate() {
                if on == 0 {
                    continue;
                }
                let s = c.stamp.tick_ns.saturating_add(open);
                // A valve open to the end of its period and from the start of the next is
                // not closed in between: the pulse runs on into the next one.
                let runs_on = c.period_ns > 0
                    && on >= c.period_ns
                    && self
                        .valves
                        .iter()
                        .flatten()
                        .any(|d| d.stamp.tick == c.stamp.tick + 1 && d.on_ns[n] > 0);
                let e = if runs_on {
                    c.stamp
                        .tick_ns
                        .saturating_add(u64::from(c.period_ns))
                        .saturating_add(open)
                } else {
                    c.stamp
                        .tick_ns
                        .saturating_add(u64::from(on))
                        .saturating_add(close)
                };
                let (a, b) = (s.max(ta), e.min(tb));
                if b > a {
                    let d = (b - a) as f64 * 1e-9;
                    let before_end = (tb as f64 - 0.5 * (a as f64 + b as f64)) * 1e-9;
                    out(n, d, before_end);
                }
            }
        }
    }

    /// The thrust's effect on a rigid body of mass `m`, inertia `inertia`, centre of mass
    /// at `rho` in the base frame, base angle `theta`.
    fn push(&self, ta: u64, tb: u64, theta: f64, rho: DVec2, m: f64, inertia: f64) -> Push {
        let mut p = Push::default();
        let th = self.model.robot.thrusters();
        self.pulses(ta, tb, |n, d, before_end| {
            let t = th[n / 4];
            let f0 = t.nozzle_directions()[n % 4] * t.max_thrust;
            let f = rotate(theta, f0);
            let moment = cross(t.position - rho, f0);
            p.dv += f * d / m;
            p.dc += f * d * before_end / m;
            p.dl += moment * d;
            p.dth += moment * d * before_end / inertia;
            let s = self.opts.thrust_sigma;
            p.var_v += (s * t.max_thrust * d / m).powi(2);
            p.var_l += (s * moment * d).powi(2);
        });
        p
    }

    fn propagate(&mut self, ta: u64, tb: u64, q_prev: [f64; NJ], q_now: [f64; NJ]) {
        let dt = (tb - ta) as f64 * 1e-9;
        let qa = self.cfg.accel_noise;
        let qw = self.cfg.angular_noise;
        // RS is actuated (full process noise) while a valve is open or a joint moves.
        let res = std::f64::consts::TAU / self.opts.encoder_counts;
        let mut thrust = false;
        self.pulses(ta, tb, |_, _, _| thrust = true);
        let active = thrust
            || q_prev
                .iter()
                .zip(q_now.iter())
                .any(|(a, b)| (a - b).abs() > 2.5 * res);
        let mut q_mid = q_prev;
        let mut qd_avg = [0.0; NJ];
        for j in 0..NJ {
            q_mid[j] = 0.5 * (q_prev[j] + q_now[j]);
            qd_avg[j] = (q_now[j] - q_prev[j]) / dt;
        }
        // Free units.
        for u in 0..3 {
            let Some(f) = self.free[u].as_ref() else {
                continue;
            };
            let (mut x, mut p) = (f.x, f.p);
            let (rho, m, inertia, w_int) = if u == RS {
                let ri = self.members.robot_inertia(&self.model);
                let fr = kinematics::free_base_rates(&self.model.robot, &ri, &q_mid, &qd_avg, 0.0);
                (
                    fr.posture.rs_com,
                    fr.posture.mass,
                    fr.posture.inertia,
                    fr.omega0,
                )
            } else {
                let (c, m, i) = self.unit_geo(u, &q_now);
                (c, m, i, 0.0)
            };
            let push = if u == RS {
                let theta_mid = x[2] + 0.5 * dt * (x[5] / inertia + w_int);
                self.push(ta, tb, theta_mid, rho, m, inertia)
            } else {
                Push::default()
            };
            let mut fm = M6::identity();
            fm[(0, 3)] = dt;
            fm[(1, 4)] = dt;
            fm[(2, 5)] = dt / inertia;
            x = fm * x;
            x[2] += w_int * dt;
            x[0] += push.dc.x;
            x[1] += push.dc.y;
            x[2] += push.dth;
            x[3] += push.dv.x;
            x[4] += push.dv.y;
            x[5] += push.dl;
            let scale = if u == RS && active {
                1.0
            } else {
                self.opts.coast_noise_scale
            };
            let mut qm = rigid_q(dt, qa * scale, qw * scale, inertia);
            qm[(3, 3)] += push.var_v;
            qm[(4, 4)] += push.var_v;
            qm[(5, 5)] += push.var_l;
            p = fm * p * fm.transpose() + qm;
            symmetrize(&mut p);
            self.free[u] = Some(Free { x, p });
        }
        // The docked pair.
        if let Some(pair) = self.pair.as_ref() {
            // The table is a heavier link 3: the base turns by Eq. (6) with the joints'
            // motion (the servos give way at the impact).
            let pm = self.pair_model(pair.table, pair.arm);
            let ri = pm.inertia(&rel_pose(&pair.x));
            let fr = kinematics::free_base_rates(&self.model.robot, &ri, &q_mid, &qd_avg, 0.0);
            let (rho, mass, inertia, w_int) = (
                fr.posture.rs_com,
                fr.posture.mass,
                fr.posture.inertia,
                fr.omega0,
            );
            let (mut x, mut p) = (pair.x, pair.p);
            let theta_mid = x[2] + 0.5 * dt * (x[5] / inertia + w_int);
            let push = self.push(ta, tb, theta_mid, rho, mass, inertia);
            let mut fm = M9::identity();
            fm[(0, 3)] = dt;
            fm[(1, 4)] = dt;
            fm[(2, 5)] = dt / inertia;
            x = fm * x;
            x[2] += w_int * dt;
            x[0] += push.dc.x;
            x[1] += push.dc.y;
            x[2] += push.dth;
            x[3] += push.dv.x;
            x[4] += push.dv.y;
            x[5] += push.dl;
            let scale = if active {
                1.0
            } else {
                self.opts.coast_noise_scale
            };
            let q6 = rigid_q(dt, qa * scale, qw * scale, inertia);
            let mut qm = M9::zeros();
            qm.fixed_view_mut::<6, 6>(0, 0).copy_from(&q6);
            qm[(3, 3)] += push.var_v;
            qm[(4, 4)] += push.var_v;
            qm[(5, 5)] += push.var_l;
            // The latch holds: the relative pose only creeps.
            qm[(6, 6)] = 1e-10 * dt;
            qm[(7, 7)] = 1e-10 * dt;
            qm[(8, 8)] = 1e-9 * dt;
            p = fm * p * fm.transpose() + qm;
            symmetrize(&mut p);
            let (table, arm) = (pair.table, pair.arm);
            self.pair = Some(Pair { table, arm, x, p });
        }
    }

    // ------------------------------------------------------------------ measurement

    /// The bulbs of the frame that are usable: finite, plausible.
    fn usable(&mut self, b: &Bulbs) -> [Option<(DVec2, f64)>; MAX_BULBS] {
        let mut out = [None; MAX_BULBS];
        for (i, o) in out.iter_mut().enumerate() {
            if b.valid & (1 << i) == 0 {
                self.counters.bulbs_lost += 1;
                continue;
            }
            let [x, y] = b.pos[i];
            let s = b.sigma[i];
            let ok = x.is_finite()
                && y.is_finite()
                && x.abs() < 1e3
                && y.abs() < 1e3
                && s.is_finite()
                && s > 0.0
                && s < 1.0;
            if ok {
                *o = Some((DVec2::new(x, y), s));
            } else {
                self.counters.rejected += 1;
            }
        }
        out
    }

    /// A 2-bulb fix of a unit's frame: its pose in F, or `None` when the two readings do
    /// not look like the unit (distance between them off by more than `tol`).
    fn fix(&self, u: usize, z: [(DVec2, f64); 2], tol: f64) -> Option<Pose> {
        let [b0, b1] = self.model_bulbs(u);
        let (dm, dz) = (b1 - b0, z[1].0 - z[0].0);
        if dm.length() < 1e-6 || (dz.length() - dm.length()).abs() > tol {
            return None;
        }
        let theta = dz.y.atan2(dz.x) - dm.y.atan2(dm.x);
        let o = 0.5 * ((z[0].0 - rotate(theta, b0)) + (z[1].0 - rotate(theta, b1)));
        Some(Pose { p: o, theta })
    }

    /// A new free filter of unit `u` from a fix; the rates are the scenario's initial
    /// ones the first time, else `keep` (whose rate covariance is inflated).
    fn init_free(&mut self, u: usize, pose: Pose, sigma: f64, keep: Option<&Free>) {
        let q = self.q_meas;
        let (rho, _, inertia) = self.unit_geo(u, &q);
        let [b0, b1] = self.model_bulbs(u);
        let d = (b1 - b0).length().max(0.05);
        // Continue the unwrapped angle of the filter, or the scenario's initial one.
        let reference = match keep {
            Some(k) => k.x[2],
            None => self.initial_angles[u],
        };
        let theta = reference + float_shared::geom::wrap_angle(pose.theta - reference);
        let c = pose.p + rotate(theta, rho);
        let (sv, sw) = self.opts.initial_rate_sigma;
        let mut x = V6::zeros();
        x[0] = c.x;
        x[1] = c.y;
        x[2] = theta;
        let mut p = M6::zeros();
        p[(0, 0)] = 4.0 * sigma * sigma;
        p[(1, 1)] = 4.0 * sigma * sigma;
        p[(2, 2)] = 8.0 * sigma * sigma / (d * d);
        match keep {
            Some(k) => {
                x[3] = k.x[3];
                x[4] = k.x[4];
                x[5] = k.x[5];
                p[(3, 3)] = k.p[(3, 3)] + sv * sv;
                p[(4, 4)] = k.p[(4, 4)] + sv * sv;
                p[(5, 5)] = k.p[(5, 5)] + (sw * inertia).powi(2);
            }
            None => {
                // The scenario's initial rates the first time; at rest after a loss.
                let [vx, vy, w] = if self.fixed_once[u] {
                    [0.0; 3]
                } else {
                    self.initial_rates[u]
                };
                x[3] = vx;
                x[4] = vy;
                x[5] = w * inertia;
                p[(3, 3)] = sv * sv;
                p[(4, 4)] = sv * sv;
                p[(5, 5)] = (sw * inertia).powi(2);
            }
        }
        if all_finite(&x) && all_finite_m(&p) {
            self.free[u] = Some(Free { x, p });
            self.fixed_once[u] = true;
        }
    }

    fn measure_free(&mut self, u: usize, z: &[Option<(DVec2, f64)>; MAX_BULBS], t: u64) {
        let idx = unit_bulbs(u);
        let zs = [z[idx[0]], z[idx[1]]];
        let n_valid = zs.iter().flatten().count();
        let Some(f) = self.free[u].clone() else {
            if let [Some(a), Some(b)] = zs {
                let tol = 10.0 * a.1.max(b.1) + 0.005;
                if let Some(pose) = self.fix(u, [a, b], tol) {
                    self.init_free(u, pose, a.1.max(b.1), None);
                    self.last_seen[u] = Some(t);
                    self.counters.bulbs_used += 2;
                }
            }
            return;
        };
        let q = self.q_meas;
        let (rho, _, _) = self.unit_geo(u, &q);
        let bulbs = self.model_bulbs(u);
        let h = |x: &V6, b: DVec2| -> DVec2 { DVec2::new(x[0], x[1]) + rotate(x[2], b - rho) };
        let (mut x, mut p) = (f.x, f.p);
        // Gate every bulb against the prediction first.
        let gate = self.cfg.outlier_sigma * self.cfg.outlier_sigma;
        let mut accepted = [false; 2];
        for k in 0..2 {
            if let Some((zp, s)) = zs[k] {
                let hj = jac_free(&x, bulbs[k] - rho);
                let pr = h(&x, bulbs[k]);
                let nu = Vector2::new(zp.x - pr.x, zp.y - pr.y);
                if mahalanobis(&p, &hj, nu, s * s) <= gate {
                    accepted[k] = true;
                } else {
                    self.counters.outliers += 1;
                }
            }
        }
        let mut used = 0;
        for k in 0..2 {
            if !accepted[k] {
                continue;
            }
            let (zp, s) = zs[k].unwrap_or_default();
            let hj = jac_free(&x, bulbs[k] - rho);
            let pr = h(&x, bulbs[k]);
            let nu = Vector2::new(zp.x - pr.x, zp.y - pr.y);
            if kalman(&mut x, &mut p, &hj, nu, s * s) {
                used += 1;
            }
        }
        self.counters.bulbs_used += used;
        if used > 0 {
            self.last_seen[u] = Some(t);
            self.reject_run[u] = 0;
        } else if n_valid > 0 {
            self.reject_run[u] += 1;
        }
        if all_finite(&x) && all_finite_m(&p) {
            self.free[u] = Some(Free { x, p });
        } else {
            self.free[u] = None;
            self.counters.resets += 1;
        }
        // Persistent rejection of readings that look like the unit: the model lost it.
        if self.reject_run[u] >= self.opts.reset_after {
            if let [Some(a), Some(b)] = zs {
                let tol = 6.0 * a.1.max(b.1) + 0.002;
                if let Some(pose) = self.fix(u, [a, b], tol) {
                    let keep = self.free[u].clone();
                    self.init_free(u, pose, a.1.max(b.1), keep.as_ref());
                    self.counters.resets += 1;
                    self.reject_run[u] = 0;
                    self.last_seen[u] = Some(t);
                }
            }
        }
    }

    fn measure_pair(&mut self, z: &[Option<(DVec2, f64)>; MAX_BULBS], t: u64) {
        let Some((table, arm)) = self.members.dock.map(|d| (d.table, d.arm)) else {
            return;
        };
        let u = unit_of_table(table);
        let q = self.q_meas;
        let geo = self.pair_geo(table, arm, &q);
        let rb = self.model_bulbs(RS);
        let tb = self.model_bulbs(u);
        let ids = [
            unit_bulbs(RS)[0],
            unit_bulbs(RS)[1],
            unit_bulbs(u)[0],
            unit_bulbs(u)[1],
        ];
        let zs = ids.map(|i| z[i]);
        let Some(pair) = self.pair.clone() else {
            // Fix the pair from all four bulbs.
            if let [Some(a), Some(b), Some(c), Some(d)] = zs {
                let tol = 10.0 * a.1.max(b.1).max(c.1).max(d.1) + 0.005;
                if let (Some(base), Some(tp)) =
                    (self.fix(RS, [a, b], tol), self.fix(u, [c, d], tol))
                {
                    let r = base.inverse().compose(&tp);
                    let rho = geo.rho(&r);
                    let cm = base.transform(rho);
                    let in_link3 = geo.link3.inverse().compose(&r);
                    let mut x = V9::zeros();
                    x[0] = cm.x;
                    x[1] = cm.y;
                    x[2] = base.theta;
                    x[6] = in_link3.p.x;
                    x[7] = in_link3.p.y;
                    x[8] = in_link3.theta;
                    let s = a.1.max(b.1).max(c.1).max(d.1);
                    let (sv, sw) = self.opts.initial_rate_sigma;
                    let mut p = M9::zeros();
                    for i in [0, 1, 6, 7] {
                        p[(i, i)] = 4.0 * s * s;
                    }
                    p[(2, 2)] = 8.0 * s * s / 0.04;
                    p[(8, 8)] = 16.0 * s * s / 0.04;
                    p[(3, 3)] = sv * sv;
                    p[(4, 4)] = sv * sv;
                    p[(5, 5)] = (sw * geo.inertia(&r)).powi(2);
                    if all_finite(&x) {
                        self.pair = Some(Pair { table, arm, x, p });
                        self.last_seen[RS] = Some(t);
                        self.last_seen[u] = Some(t);
                        self.counters.bulbs_used += 4;
                    }
                }
            }
            return;
        };
        let h = |x: &V9, k: usize| -> DVec2 {
            let r = geo.rel(x);
            let rho = geo.rho(&r);
            let local = if k < 2 { rb[k] } else { r.transform(tb[k - 2]) };
            DVec2::new(x[0], x[1]) + rotate(x[2], local - rho)
        };
        let (mut x, mut p) = (pair.x, pair.p);
        let gate = self.cfg.outlier_sigma * self.cfg.outlier_sigma;
        let mut accepted = [false; 4];
        let n_valid = zs.iter().flatten().count();
        for k in 0..4 {
            if let Some((zp, s)) = zs[k] {
                let hj = jac2(&x, |x| h(x, k));
                let pr = h(&x, k);
                let nu = Vector2::new(zp.x - pr.x, zp.y - pr.y);
                if mahalanobis(&p, &hj, nu, s * s) <= gate {
                    accepted[k] = true;
                } else {
                    self.counters.outliers += 1;
                }
            }
        }
        let mut used = 0;
        for k in 0..4 {
            if !accepted[k] {
                continue;
            }
            let (zp, s) = zs[k].unwrap_or_default();
            let hj = jac2(&x, |x| h(x, k));
            let pr = h(&x, k);
            let nu = Vector2::new(zp.x - pr.x, zp.y - pr.y);
            if kalman(&mut x, &mut p, &hj, nu, s * s) {
                used += 1;
            }
        }
        self.counters.bulbs_used += used;
        if used > 0 {
            self.last_seen[RS] = Some(t);
            self.last_seen[u] = Some(t);
            self.reject_run[RS] = 0;
        } else if n_valid > 0 {
            self.reject_run[RS] += 1;
        }
        if all_finite(&x) && all_finite_m(&p) {
            self.pair = Some(Pair { table, arm, x, p });
        } else {
            self.pair = None;
            self.counters.resets += 1;
        }
        if self.reject_run[RS] >= self.opts.reset_after {
            if let [Some(_), Some(_), Some(_), Some(_)] = zs {
                // Re-fix from the bulbs, keeping the rates with their uncertainty grown.
                let old = self.pair.take();
                self.measure_pair(z, t);
                if let (Some(new), Some(old)) = (self.pair.as_mut(), old) {
                    let (sv, sw) = self.opts.initial_rate_sigma;
                    new.x[3] = old.x[3];
                    new.x[4] = old.x[4];
                    new.x[5] = old.x[5];
                    new.p[(3, 3)] = old.p[(3, 3)] + sv * sv;
                    new.p[(4, 4)] = old.p[(4, 4)] + sv * sv;
                    new.p[(5, 5)] = old.p[(5, 5)] + (sw * geo.inertia(&geo.rel(&old.x))).powi(2);
                }
                self.counters.resets += 1;
                self.reject_run[RS] = 0;
            }
        }
    }

    /// Advances the estimate to the frame's time and fuses its bulbs.
    pub fn update(&mut self, bulbs: &Bulbs) -> Estimate {
        let t = bulbs.stamp.tick_ns;
        if self.await_members {
            // Nothing is estimated without the membership: invalid, the supervisor holds.
            self.counters.updates += 1;
            self.stamp = bulbs.stamp;
            let mut e = self.estimate_now(t);
            e.valid = 0;
            self.last = e;
            return e;
        }
        if let Some(t0) = self.t_ns {
            if t <= t0 {
                self.counters.out_of_order += 1;
                return self.last;
            }
        }
        self.counters.updates += 1;
        let q_now = self.q_meas;
        if let Some(t0) = self.t_ns {
            let q_prev = self.q_used;
            self.propagate(t0, t, q_prev, q_now);
        }
        self.q_used = q_now;
        self.t_ns = Some(t);
        self.stamp = bulbs.stamp;
        self.apply_due(bulbs.stamp.tick);
        if let Some((arm, tick)) = self.latch_rise {
            if tick <= bulbs.stamp.tick {
                self.latch_rise = None;
                if self.members.dock.is_none() {
                    if let Some(st) = self.infer_dock(arm) {
                        if self.on_dock(&st) {
                            self.counters.latch_docks += 1;
                        }
                    }
                }
            }
        }
        let z = self.usable(bulbs);
        if self.members.dock.is_some() {
            self.measure_pair(&z, t);
            let other = match self.members.dock.map(|d| d.table) {
                Some(TableId::Material) => AS,
                _ => MS,
            };
            self.measure_free(other, &z, t);
        } else {
            for u in 0..3 {
                self.measure_free(u, &z, t);
            }
        }
        self.last = self.estimate_now(t);
        self.last
    }

    // ------------------------------------------------------------------ output

    /// `[x, y, theta, vx, vy, omega]` per system, or `None` if one is not initialized.
    fn systems_now(&self) -> Option<[[f64; 6]; 3]> {
        let (s, _) = self.systems_and_var();
        let mut out = [[0.0; 6]; 3];
        for u in 0..3 {
            out[u] = s[u]?;
        }
        Some(out)
    }

    #[allow(clippy::type_complexity)]
    fn systems_and_var(&self) -> ([Option<[f64; 6]>; 3], [[f64; 6]; 3]) {
        let mut s = [None; 3];
        let mut var = [[UNKNOWN_VAR; 6]; 3];
        let q = self.q_meas;
        let qd = self.joints.map(|j| j.qd);
        for u in 0..3 {
            let Some(f) = self.free[u].as_ref() else {
                continue;
            };
            let (_, _, inertia) = self.unit_geo(u, &q);
            let w_int = if u == RS {
                let ri = self.members.robot_inertia(&self.model);
                kinematics::free_base_rates(&self.model.robot, &ri, &q, &qd, 0.0).omega0
            } else {
                0.0
            };
            let x = f.x;
            s[u] = Some([x[0], x[1], x[2], x[3], x[4], x[5] / inertia + w_int]);
            for (k, v) in var[u].iter_mut().enumerate().take(5) {
                *v = f.p[(k, k)];
            }
            var[u][5] = f.p[(5, 5)] / (inertia * inertia);
        }
        if let Some(pair) = self.pair.as_ref() {
            let pm = self.pair_model(pair.table, pair.arm);
            let u = unit_of_table(pair.table);
            let f = |x: &V9| {
                let (frames, table, ttw) = pair_frames(&pm, x, &q, &qd);
                let y = systems_of(&frames, &table, &ttw, &pm.ri, &pm.mp_t);
                SVector::<f64, 12>::from_column_slice(&[
                    y[0], y[1], y[2], y[3], y[4], y[6], y[7], y[8], y[9], y[10], y[11], y[13],
                ])
            };
            let y = f(&pair.x);
            let j = jacobian(&pair.x, f);
            let py = j * pair.p * j.transpose();
            let mut a = [0.0; 6];
            let mut b = [0.0; 6];
            for k in 0..6 {
                a[k] = y[k];
                b[k] = y[6 + k];
                var[RS][k] = py[(k, k)];
                var[u][k] = py[(6 + k, 6 + k)];
            }
            s[RS] = Some(a);
            s[u] = Some(b);
        }
        (s, var)
    }

    fn estimate_now(&self, t: u64) -> Estimate {
        let (s, var) = self.systems_and_var();
        let mut e = Estimate {
            stamp: self.stamp,
            events_applied: self.counters.events_applied as u32,
            ..Estimate::default()
        };
        let max_age = (self.cfg.max_age_ms * 1e6) as u64;
        for u in 0..3 {
            e.age_ns[u] = match self.last_seen[u] {
                Some(ts) => t.saturating_sub(ts),
                None => u64::MAX,
            };
            let mut ok = e.age_ns[u] <= max_age;
            match s[u] {
                Some(v) if v.iter().all(|a| a.is_finite()) => {
                    e.x[u] = [v[0], v[1], v[2]];
                    e.xd[u] = [v[3], v[4], v[5]];
                }
                _ => ok = false,
            }
            for (k, &vk) in var[u].iter().enumerate() {
                e.var[u][k] = if vk.is_finite() && vk >= 0.0 {
                    vk
                } else {
                    ok = false;
                    UNKNOWN_VAR
                };
            }
            if ok {
                e.valid |= 1 << u;
            }
        }
        for j in 0..NJ {
            let (q, qd) = (self.q_meas[j], self.joints[j].qd);
            e.q[j] = if q.is_finite() { q } else { 0.0 };
            e.qd[j] = if qd.is_finite() { qd } else { 0.0 };
        }
        e
    }
}

/// Jacobian of a free unit's bulb `c + R(theta) l` over the state (`l` = bulb - rho).
fn jac_free(x: &V6, l: DVec2) -> SMatrix<f64, 2, 6> {
    let d = perp(rotate(x[2], l));
    let mut j = SMatrix::<f64, 2, 6>::zeros();
    j[(0, 0)] = 1.0;
    j[(1, 1)] = 1.0;
    j[(0, 2)] = d.x;
    j[(1, 2)] = d.y;
    j
}

/// Numerical Jacobian of a 2-D measurement.
fn jac2<const N: usize>(
    x: &SVector<f64, N>,
    h: impl Fn(&SVector<f64, N>) -> DVec2,
) -> SMatrix<f64, 2, N> {
    jacobian(x, |x| {
        let p = h(x);
        Vector2::new(p.x, p.y)
    })
}

/// The docked pair from the two free units `[robot 6, table 6]`: `[c, theta0, v, L, r]`.
/// `rel` is the table frame in the base frame the latch sets (the table is moved onto it,
/// the robot stays); `None`: where the estimates put it. Linear momentum and angular
/// momentum about a fixed point are conserved (the plastic impact and the centering).
fn merge(geo: &PairGeo, x: &SVector<f64, 12>, rel: Option<Pose>) -> V9 {
    let (cr, vr) = (DVec2::new(x[0], x[1]), DVec2::new(x[3], x[4]));
    let (ct, vt) = (DVec2::new(x[6], x[7]), DVec2::new(x[9], x[10]));
    let (th0, tht) = (x[2], x[8]);
    let base = Pose {
        p: cr - rotate(th0, geo.rho_r),
        theta: th0,
    };
    let table = Pose {
        p: ct - rotate(tht, geo.com_t),
        theta: tht,
    };
    let r = rel.unwrap_or_else(|| base.inverse().compose(&table));
    let ct_after = base.compose(&r).transform(geo.com_t);
    let m = geo.mass();
    let c = (cr * geo.m_r + ct_after * geo.m_t) / m;
    let v = (vr * geo.m_r + vt * geo.m_t) / m;
    let l_origin = x[5] + geo.m_r * cross(cr, vr) + x[11] + geo.m_t * cross(ct, vt);
    let l = l_origin - m * cross(c, v);
    V9::from_column_slice(&[c.x, c.y, th0, v.x, v.y, l, r.p.x, r.p.y, r.theta])
}

/// The docked pair's model: the robot with the table as part of link 3 of `arm`.
struct PairModel<'a> {
    robot: &'a RobotModel,
    arm: ArmId,
    /// The robot's bodies (held parts in link 3), without the table.
    ri: RobotInertia,
    /// The table system in its frame.
    mp_t: MassProps,
}

impl PairModel<'_> {
    /// The bodies with the table (frame at `a` in link 3) lumped into link 3.
    fn inertia(&self, a: &Pose) -> RobotInertia {
        let mut ri = self.ri;
        let b = 3 + 3 * self.arm.index();
        ri.bodies[b] = ri.bodies[b].combine(&self.mp_t.transformed(a));
        ri
    }
}

/// The robot's body frames and twists, and the table frame and its twist (at its
/// origin), from the pair's state and the joint angles and rates: the base rate from the
/// angular momentum by Eq. (6), the base velocity from the centre of mass's (Eqs. 2-3).
fn pair_frames(
    pm: &PairModel,
    x: &V9,
    q: &[f64; NJ],
    qd: &[f64; NJ],
) -> ([(Pose, Twist); NB], Pose, Twist) {
    let a = rel_pose(x);
    let ri = pm.inertia(&a);
    let fr = kinematics::free_base_rates(pm.robot, &ri, q, qd, x[5]);
    let theta0 = x[2];
    let base = Pose {
        p: DVec2::new(x[0], x[1]) - rotate(theta0, fr.posture.rs_com),
        theta: theta0,
    };
    let twist = Twist {
        v: DVec2::new(x[3], x[4]) + rotate(theta0, fr.v_rel),
        omega: fr.omega0,
    };
    let frames = kinematics::body_frames(pm.robot, &base, &twist, q, qd);
    let (l3, tw3) = frames[3 + 3 * pm.arm.index()];
    let table = l3.compose(&a);
    let ttw = tw3.shifted(table.p - l3.p);
    (frames, table, ttw)
}

/// RS and a table system from the bodies' motion: `[c_rs, theta0, v_rs, L_rs, omega0,
/// c_t, theta_t, v_t, L_t, omega_t]`, the angular momenta about each centre of mass.
fn systems_of(
    frames: &[(Pose, Twist); NB],
    table: &Pose,
    ttw: &Twist,
    ri: &RobotInertia,
    mp_t: &MassProps,
) -> SVector<f64, 14> {
    let rm = float_shared::kinematics::robot_motion(frames, ri);
    let (c, v, l) = (rm.com, rm.v, rm.l_c);
    let ct = table.transform(mp_t.com);
    let vt = ttw.velocity_at(ct - table.p);
    SVector::<f64, 14>::from_column_slice(&[
        c.x,
        c.y,
        frames[0].0.theta,
        v.x,
        v.y,
        l,
        frames[0].1.omega,
        ct.x,
        ct.y,
        table.theta,
        vt.x,
        vt.y,
        mp_t.inertia * ttw.omega,
        ttw.omega,
    ])
}

/// A free unit after a membership change without a docking: its frame keeps its pose
/// and motion; the centre of mass and the momentum follow the new members.
fn refit_free(f: &mut Free, before: (DVec2, f64, f64), after: (DVec2, f64, f64)) {
    let g = |x: &V6| -> V6 {
        let th = x[2];
        let c = DVec2::new(x[0], x[1]);
        let omega = x[5] / before.2;
        let o = c - rotate(th, before.0);
        let c1 = o + rotate(th, after.0);
        let v1 = Twist {
            v: DVec2::new(x[3], x[4]),
            omega,
        }
        .velocity_at(c1 - c);
        V6::from_column_slice(&[c1.x, c1.y, th, v1.x, v1.y, after.2 * omega])
    };
    let j = jacobian(&f.x, g);
    let x = g(&f.x);
    let mut p = j * f.p * j.transpose();
    symmetrize(&mut p);
    if all_finite(&x) && all_finite_m(&p) {
        f.x = x;
        f.p = p;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibrate::Gauss;

    fn scenario() -> Scenario {
        Scenario::default_l_assembly().unwrap()
    }

    #[test]
    fn a_cold_start_is_invalid_until_the_supervisor_s_membership_is_taken() {
        use float_shared::wire::Membership;
        let sc = scenario();
        let mut e = Estimator::new(&sc, &EstimatorConfig::default());
        assert!(!e.awaits_membership());
        e.cold_start();
        let mut b = Bulbs::default();
        b.stamp.tick = 5;
        b.stamp.tick_ns = 50_000_000;
        assert_eq!(e.update(&b).valid, 0);
        // A membership from another scenario (wrong count) is refused: still waiting.
        let w = World::initial(&sc);
        let mut m = Membership::from_world(&w.holders, None).unwrap();
        m.n -= 1;
        assert!(e.take_membership(&m).is_err());
        assert!(e.awaits_membership());
        // The supervisor's: taken once, with its event count.
        let mut holders = w.holders.clone();
        holders[0] = Holder::Gripper {
            arm: ArmId::B,
            rel: Pose::new(0.0, 0.1, 0.2),
        };
        let mut m = Membership::from_world(&holders, None).unwrap();
        m.event_seq = 4;
        assert_eq!(e.take_membership(&m), Ok(true));
        assert!(!e.awaits_membership());
        assert_eq!(e.holders().0, &holders[..]);
        assert_eq!(e.take_membership(&m), Ok(false), "taken once only");
        // Event 4 counts as applied: announcing it again changes nothing.
        let st = SupervisorStatus {
            event_seq: 4,
            event_kind: event_kind::PICKUP,
            ..SupervisorStatus::default()
        };
        assert!(!e.set_supervisor(&st));
    }

    #[test]
    fn encoder_counts_round_trip() {
        let q = [0.1, -1.2, 3.0, -3.1, 0.0, 2.2];
        let c = encoder_counts(&q, 40000.0);
        let back = joint_angles(&c, 40000.0);
        for j in 0..JOINTS {
            assert!((back[j] - q[j]).abs() <= std::f64::consts::PI / 40000.0 + 1e-12);
        }
    }

    #[test]
    fn merge_then_split_conserves_momentum_and_the_poses() {
        let sc = scenario();
        let e = Estimator::new(&sc, &EstimatorConfig::default());
        let q = sc.initial.robot.q;
        let geo = e.pair_geo(TableId::Material, ArmId::A, &q);
        let pm = e.pair_model(TableId::Material, ArmId::A);
        let x12 = SVector::<f64, 12>::from_column_slice(&[
            1.0, 0.8, 0.3, 0.01, -0.02, 0.05, 1.6, 1.2, -0.2, -0.003, 0.004, -0.01,
        ]);
        let mut x9 = merge(&geo, &x12, None);
        let a = geo.link3.inverse().compose(&rel_pose(&x9));
        x9[6] = a.p.x;
        x9[7] = a.p.y;
        x9[8] = a.theta;
        // Linear momentum and angular momentum about the origin of F.
        let totals = |c1: DVec2, v1: DVec2, l1: f64, c2: DVec2, v2: DVec2, l2: f64| {
            let p = v1 * geo.m_r + v2 * geo.m_t;
            (
                p,
                l1 + geo.m_r * cross(c1, v1) + l2 + geo.m_t * cross(c2, v2),
            )
        };
        let (p0, l0) = totals(
            DVec2::new(x12[0], x12[1]),
            DVec2::new(x12[3], x12[4]),
            x12[5],
            DVec2::new(x12[6], x12[7]),
            DVec2::new(x12[9], x12[10]),
            x12[11],
        );
        // With the joints still and moving: the bodies' motion carries the same momenta,
        // and with the joints still the frames are where they were.
        for qd in [[0.0; NJ], [0.2, -0.1, 0.3, 0.05, 0.0, -0.2]] {
            let (frames, table, ttw) = pair_frames(&pm, &x9, &q, &qd);
            let y = systems_of(&frames, &table, &ttw, &pm.ri, &pm.mp_t);
            let (p1, l1) = totals(
                DVec2::new(y[0], y[1]),
                DVec2::new(y[3], y[4]),
                y[5],
                DVec2::new(y[7], y[8]),
                DVec2::new(y[10], y[11]),
                y[12],
            );
            assert!((p1 - p0).length() < 1e-12, "{p1} {p0}");
            assert!((l1 - l0).abs() < 1e-12, "{l1} {l0}");
            if qd[0] == 0.0 {
                for (k, j) in [(0, 0), (1, 1), (2, 2), (7, 6), (8, 7), (9, 8)] {
                    assert!((y[k] - x12[j]).abs() < 1e-12, "{k}: {} vs {}", y[k], x12[j]);
                }
            }
        }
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
                stamp: Stamp {
                    tick: k,
                    tick_ns: k * 10_000_000,
                    sent_ns: 0,
                },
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
