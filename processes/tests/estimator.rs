//! The PSD acquisition and the state estimator against the planner's ground truth.
//!
//! Long (about a thousand lines) because every test runs on the one synthesized truth
//! built here (`build`), and splitting would split that fixture from its users.
//!
//! The truth is the offline planner's L assembly (`Scenario::default_l_assembly`,
//! `plan::run`), sampled every 10 ms. The PSD frames are synthesized through the plant's
//! optics with their electrode noise (seeded), the encoder counts from the joint angles,
//! the valve commands from the planner's nozzle thrusts (each period's mean thrust as an
//! on-time), and the supervisor's events from the plan's impulsive events (dock, pickup,
//! release, join) at the tick they happen in. The frames go through an [`Acquisition`]
//! with a calibration fitted by `calibrate::synthesize`, then into the [`Estimator`].

// Per system and quantity tables: indices are the clearest here.
#![allow(clippy::needless_range_loop)]

use std::path::Path;
use std::sync::OnceLock;

use float_processes::stages::estimator::{
    encoder_counts, Estimator, EstimatorCounters, EstimatorOptions, AS, MS, RS,
};
use float_processes::stages::psd::{Acquisition, AcquisitionConfig};
use float_processes::tools::calibrate::{self, measure, psd_center, Gauss};
use float_shared::geom::wrap_angle;
use float_shared::model::TableId;
use float_shared::plan::{self, Motion, Plan, Segment};
use float_shared::psd::Calibration;
use float_shared::rig::RigConfig;
use float_shared::scenario::Scenario;
use float_shared::wire::{
    Bulbs, EncoderFrame, Estimate, EventKind, PsdFrame, Stamp, SupervisorStatus, ValveCommand,
    MAX_BULBS, NOZZLES,
};
use float_shared::world::{Holder, World};
use glam::DVec2;

const DT: f64 = 0.01;
const DT_NS: u64 = 10_000_000;
const NAMES: [&str; 3] = ["RS", "MS", "AS"];
const QUANTITIES: [&str; 6] = ["x", "y", "theta", "vx", "vy", "omega"];

/// One tick of the truth.
struct Tick {
    t: f64,
    /// `[x, y, theta, vx, vy, omega]` of RS, MS, AS.
    sys: [[f64; 6]; 3],
    /// True bulb positions in F.
    bulbs: [DVec2; MAX_BULBS],
    /// Encoder counts.
    counts: [i32; 6],
    /// Joint rates.
    qd: [f64; 6],
    /// The valve command for the period that starts at this tick.
    valves: ValveCommand,
    /// Segment primitive.
    primitive: &'static str,
}

struct Truth {
    scenario: Scenario,
    rig: RigConfig,
    calibration: Calibration,
    ticks: Vec<Tick>,
    /// Events at the tick they are fed before (the first tick at or after them).
    events: Vec<(usize, SupervisorStatus)>,
    /// Times of the dockings.
    docks: Vec<f64>,
}

fn segment_index(plan: &Plan, t: f64, from: usize) -> usize {
    let mut i = from;
    while i + 1 < plan.segments.len() && t >= plan.segments[i].t1 {
        i += 1;
    }
    i
}

fn world_at(plan: &Plan, seg: &Segment, t: f64) -> World {
    seg.state_at(&plan.model, t.min(seg.t1))
}

fn status(
    seq: u32,
    kind: u8,
    part: usize,
    arm: usize,
    table: usize,
    slot: usize,
    tick: usize,
) -> SupervisorStatus {
    SupervisorStatus {
        event_seq: seq,
        event_kind: kind,
        event_part: part as u8,
        event_arm: arm as u8,
        event_table: table as u8,
        event_slot: slot as u8,
        event_tick: tick as u64,
        ..SupervisorStatus::default()
    }
}

fn build() -> Truth {
    let scenario = Scenario::default_l_assembly().unwrap();
    let rig =
        RigConfig::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rig.toml"))
            .unwrap();
    let plan = plan::run(&scenario, &mut |_| {}).unwrap();
    let model = &plan.model;
    let n = (plan.t_end / DT).floor() as usize;
    let mut ticks = Vec::with_capacity(n + 1);
    let mut si = 0;
    let mut sj = 0;
    for k in 0..=n {
        let t = k as f64 * DT;
        si = segment_index(&plan, t, si);
        let seg = &plan.segments[si];
        let w = world_at(&plan, seg, t);
        let s = w.systems(model);
        let row = |x: &float_shared::world::SystemState| {
            [x.com.x, x.com.y, x.theta, x.v.x, x.v.y, x.omega]
        };
        let mut bulbs = [DVec2::ZERO; MAX_BULBS];
        for i in 0..2 {
            bulbs[i] = w.robot.base.transform(model.robot.bulbs[i]);
            for tid in TableId::BOTH {
                bulbs[2 + 2 * tid.index() + i] = w.tables[tid.index()]
                    .pose
                    .transform(model.table(tid).bulbs[i]);
            }
        }
        // The period's mean nozzle thrust, as on-times.
        let mut mean = [0.0; NOZZLES];
        let sub = 10;
        for i in 0..sub {
            let ts = t + (i as f64 + 0.5) * DT / sub as f64;
            sj = segment_index(&plan, ts, sj.max(si));
            let sg = &plan.segments[sj];
            if matches!(sg.motion, Motion::Propel(_)) && ts < sg.t1 {
                let th = sg.thrust_at(model, ts);
                for a in 0..2 {
                    for b in 0..4 {
                        mean[4 * a + b] += th.nozzles[a][b] / sub as f64;
                    }
                }
            }
        }
        let th = model.robot.thrusters();
        let mut on_ns = [0u32; NOZZLES];
        for (k2, o) in on_ns.iter_mut().enumerate() {
            let frac = (mean[k2] / th[k2 / 4].max_thrust).clamp(0.0, 1.0);
            *o = (frac * DT_NS as f64).round() as u32;
        }
        let stamp = Stamp {
            tick: k as u64,
            tick_ns: k as u64 * DT_NS,
            sent_ns: 0,
        };
        ticks.push(Tick {
            t,
            sys: [row(&s.rs), row(&s.ms), row(&s.as_)],
            bulbs,
            counts: encoder_counts(&w.robot.q, rig.hardware.encoder_counts),
            qd: w.robot.qd,
            valves: ValveCommand {
                stamp,
                on_ns,
                period_ns: DT_NS as u32,
                safe: 0,
                _pad: [0; 3],
            },
            primitive: seg.primitive,
        });
    }
    // The supervisor's announcements, from the plan's impulsive events.
    let mut events = Vec::new();
    let mut docks = Vec::new();
    for (seq, imp) in plan.impulses.iter().enumerate() {
        let t = imp.t;
        let before_seg = plan
            .segments
            .iter()
            .rev()
            .find(|s| s.t1 <= t + 1e-9 && s.t0 < t)
            .unwrap();
        let before = world_at(&plan, before_seg, t);
        let after = &plan
            .segments
            .iter()
            .find(|s| (s.t0 - t).abs() < 1e-9)
            .expect("a segment after each event")
            .start;
        let tick = (t / DT - 1e-9).ceil().max(0.0) as usize;
        let seq = seq as u32 + 1;
        let st = match imp.kind {
            "dock" => {
                let d = after.dock.unwrap();
                docks.push(t);
                status(
                    seq,
                    EventKind::Dock.into(),
                    d.part,
                    d.arm.index(),
                    d.table.index(),
                    d.slot.unwrap_or(0),
                    tick,
                )
            }
            "pickup" => {
                let d = before.dock.unwrap();
                status(
                    seq,
                    EventKind::Pickup.into(),
                    d.part,
                    d.arm.index(),
                    d.table.index(),
                    0,
                    tick,
                )
            }
            "release" => {
                let d = before.dock.unwrap();
                status(
                    seq,
                    EventKind::Release.into(),
                    d.part,
                    d.arm.index(),
                    d.table.index(),
                    d.slot.unwrap(),
                    tick,
                )
            }
            "join" => {
                let x = (0..after.holders.len())
                    .find(|&i| {
                        matches!(after.holders[i], Holder::Joined { .. })
                            && !matches!(before.holders[i], Holder::Joined { .. })
                    })
                    .unwrap();
                let Holder::Joined { to, .. } = after.holders[x] else {
                    unreachable!()
                };
                let Holder::Gripper { arm, .. } = before.holders[x] else {
                    panic!("the joined part was held")
                };
                status(seq, EventKind::Join.into(), x, arm.index(), 0, to, tick)
            }
            k => panic!("unknown impulse {k}"),
        };
        events.push((tick, st));
    }
    let cal = Calibration::fit(
        &calibrate::synthesize(&rig, &model.granite),
        rig.plant.psd.min_sum,
    )
    .unwrap();
    println!(
        "truth: {} ticks over {:.2} s, {} events, calibration rms {:.4} mm on {} points",
        ticks.len(),
        plan.t_end,
        events.len(),
        cal.rms * 1e3,
        cal.points
    );
    Truth {
        scenario,
        rig,
        calibration: cal,
        ticks,
        events,
        docks,
    }
}

fn truth() -> &'static Truth {
    static T: OnceLock<Truth> = OnceLock::new();
    T.get_or_init(build)
}

/// What a run produced.
struct Run {
    est: Vec<Estimate>,
    estimator: Estimator,
    counters: EstimatorCounters,
    acq_rejected: u64,
    acq_lost: u64,
}

/// What the estimator is fed besides the bulbs.
#[derive(Clone, Copy)]
struct Feed {
    /// The valve commands (the known thrust).
    valves: bool,
    /// The supervisor's events.
    events: bool,
    /// Ticks by which the events are announced late.
    delay: usize,
    /// Set the latch bits of the encoder frames (from each docking to its pickup or
    /// release), as the motion board reports the latch.
    latch: bool,
}

const FULL: Feed = Feed {
    valves: true,
    events: true,
    delay: 0,
    latch: false,
};

/// Runs the pipeline up to `t_max`, with the PSD frame and the bulbs of each tick open to
/// change (dropouts, outliers, broken values).
fn run(
    tr: &Truth,
    seed: u64,
    t_max: f64,
    mut frame_hook: impl FnMut(usize, f64, &mut PsdFrame),
    mut bulbs_hook: impl FnMut(usize, f64, &mut Bulbs),
    feed: Feed,
) -> Run {
    let event_delay = feed.delay;
    let optics = &tr.rig.plant.psd;
    let center = psd_center(optics, &tr.scenario.model.granite);
    let mut noise = Gauss::new(seed);
    let mut acq = Acquisition::new(
        tr.calibration.clone(),
        AcquisitionConfig::from_rig(&tr.rig, &tr.scenario.model.granite),
    );
    let opts = EstimatorOptions {
        encoder_counts: tr.rig.hardware.encoder_counts,
        ..EstimatorOptions::default()
    };
    let mut est = Estimator::with_options(&tr.scenario, &tr.rig.estimator, opts);
    let mut out = Vec::new();
    let mut ev = 0;
    let mut latched = 0u8;
    for (k, tk) in tr.ticks.iter().enumerate() {
        if tk.t > t_max {
            break;
        }
        let stamp = tk.valves.stamp;
        if k > 0 && feed.valves {
            est.set_valves(&tr.ticks[k - 1].valves);
        }
        while feed.events && ev < tr.events.len() && tr.events[ev].0 + event_delay <= k {
            est.set_supervisor(&tr.events[ev].1);
            ev += 1;
        }
        if feed.latch {
            for (tick, st) in &tr.events {
                if *tick == k {
                    match st.event() {
                        Ok(EventKind::Dock) => latched |= 1 << st.event_arm,
                        Ok(EventKind::Pickup | EventKind::Release) => latched = 0,
                        _ => {}
                    }
                }
            }
        }
        est.set_encoders(&EncoderFrame {
            stamp,
            counts: tk.counts,
            latched,
            ..EncoderFrame::default()
        });
        let mut f = PsdFrame {
            stamp,
            ..PsdFrame::default()
        };
        for i in 0..MAX_BULBS {
            if let Some(v) = measure(optics, center, tk.bulbs[i], &mut noise) {
                f.volts[i] = v;
                f.seen |= 1 << i;
            }
        }
        frame_hook(k, tk.t, &mut f);
        let mut b = acq.convert(&f);
        bulbs_hook(k, tk.t, &mut b);
        out.push(est.update(&b));
    }
    Run {
        est: out,
        counters: *est.counters(),
        acq_rejected: acq.counters().rejected,
        acq_lost: acq.counters().lost,
        estimator: est,
    }
}

fn err(e: &Estimate, truth: &[[f64; 6]; 3], s: usize, q: usize) -> f64 {
    let est = if q < 3 { e.x[s][q] } else { e.xd[s][q - 3] };
    let d = est - truth[s][q];
    if q == 2 {
        wrap_angle(d)
    } else {
        d
    }
}

/// RMS and max of each error over the ticks `keep` accepts.
fn stats(
    tr: &Truth,
    r: &Run,
    keep: impl Fn(usize, f64) -> bool,
) -> ([[f64; 6]; 3], [[f64; 6]; 3], usize) {
    let mut s2 = [[0.0; 6]; 3];
    let mut mx = [[0.0f64; 6]; 3];
    let mut n = 0;
    for (k, e) in r.est.iter().enumerate() {
        let tk = &tr.ticks[k];
        if !keep(k, tk.t) {
            continue;
        }
        n += 1;
        for s in 0..3 {
            for q in 0..6 {
                let d = err(e, &tk.sys, s, q);
                s2[s][q] += d * d;
                mx[s][q] = mx[s][q].max(d.abs());
            }
        }
    }
    let rms = s2.map(|r| r.map(|v| (v / n.max(1) as f64).sqrt()));
    (rms, mx, n)
}

/// Units for printing: mm, deg, mm/s, deg/s.
fn shown(q: usize, v: f64) -> f64 {
    match q {
        0 | 1 | 3 | 4 => v * 1e3,
        _ => v.to_degrees(),
    }
}

fn print_table(title: &str, rms: &[[f64; 6]; 3], mx: &[[f64; 6]; 3], n: usize) {
    println!(
        "{title} ({n} ticks): RMS / max; x, y in mm, theta in deg, vx, vy in mm/s, omega in deg/s"
    );
    println!(
        "  {:3} {:>17} {:>17} {:>17} {:>17} {:>17} {:>17}",
        "",
        QUANTITIES[0],
        QUANTITIES[1],
        QUANTITIES[2],
        QUANTITIES[3],
        QUANTITIES[4],
        QUANTITIES[5]
    );
    for s in 0..3 {
        let cells: Vec<String> = (0..6)
            .map(|q| format!("{:7.3} / {:7.3}", shown(q, rms[s][q]), shown(q, mx[s][q])))
            .collect();
        println!("  {:3} {}", NAMES[s], cells.join(" "));
    }
}

/// Excluded after each docking (s): the velocities jump and the rates settle.
const SETTLE: f64 = 0.5;
/// Excluded at the start (s): the first fix.
const START: f64 = 1.0;

fn settled(tr: &Truth, t: f64) -> bool {
    t >= START && !tr.docks.iter().any(|&d| t >= d && t < d + SETTLE)
}

/// Bounds on the error (RMS, max) for the sensor: 0.7 mm per bulb reading, bulbs
/// 0.42-0.58 m apart, 100 Hz. RS has the thrust and the joints; a floating table's rates
/// only change at impacts, and it is held to tighter rate bounds.
const POS_RMS: f64 = 0.3e-3;
const POS_MAX: f64 = 1e-3;
const ANG_RMS_DEG: f64 = 0.08;
const ANG_MAX_DEG: f64 = 0.25;
const VEL_RMS: [f64; 3] = [1e-3, 0.4e-3, 0.4e-3];
const VEL_MAX: [f64; 3] = [3e-3, 1.5e-3, 1.5e-3];
const RATE_RMS_DEG: [f64; 3] = [0.25, 0.08, 0.08];
const RATE_MAX_DEG: [f64; 3] = [0.8, 0.25, 0.25];

fn bounds(s: usize, q: usize) -> (f64, f64) {
    match q {
        0 | 1 => (POS_RMS, POS_MAX),
        2 => (ANG_RMS_DEG.to_radians(), ANG_MAX_DEG.to_radians()),
        3 | 4 => (VEL_RMS[s], VEL_MAX[s]),
        _ => (RATE_RMS_DEG[s].to_radians(), RATE_MAX_DEG[s].to_radians()),
    }
}

#[test]
fn the_l_assembly_is_estimated_within_the_sensor_s_accuracy() {
    let tr = truth();
    let r = run(tr, 1, f64::INFINITY, |_, _, _| {}, |_, _, _| {}, FULL);
    assert_eq!(r.est.len(), tr.ticks.len());
    let (rms, mx, n) = stats(tr, &r, |_, t| settled(tr, t));
    print_table("L assembly, settled", &rms, &mx, n);
    let (rms_all, mx_all, n_all) = stats(tr, &r, |_, t| t >= START);
    print_table(
        "L assembly, every tick after the start (docking transients included)",
        &rms_all,
        &mx_all,
        n_all,
    );
    // Per phase, for the record.
    for phase in ["S", "PDK", "PDR", "wait"] {
        let (rp, mp, np) = stats(tr, &r, |k, t| {
            settled(tr, t) && tr.ticks[k].primitive == phase
        });
        print_table(&format!("  phase {phase}"), &rp, &mp, np);
    }
    println!("counters: {:?}", r.counters);
    // The bounds hold.
    for s in 0..3 {
        for q in 0..6 {
            let (b_rms, b_max) = bounds(s, q);
            assert!(
                rms[s][q] < b_rms && mx[s][q] < b_max,
                "{} {}: rms {:.3e}, max {:.3e} (bounds {b_rms:.3e}, {b_max:.3e})",
                NAMES[s],
                QUANTITIES[q],
                rms[s][q],
                mx[s][q]
            );
        }
    }
    // Not vacuous. The run covers every phase, the motion is far larger than the bounds,
    // the noise is real (no estimate is exact), and the bounds catch a filter that lacks
    // the physics: without the known thrust, or without the events, they fail.
    for phase in ["S", "PDK", "PDR", "wait"] {
        assert!(
            tr.ticks.iter().filter(|t| t.primitive == phase).count() > 500,
            "{phase}"
        );
    }
    let mut travel = [0.0f64; 3];
    let mut peak_v = [0.0f64; 3];
    let mut peak_w = [0.0f64; 3];
    for w in tr.ticks.windows(2) {
        for s in 0..3 {
            travel[s] += DVec2::new(
                w[1].sys[s][0] - w[0].sys[s][0],
                w[1].sys[s][1] - w[0].sys[s][1],
            )
            .length();
            peak_v[s] = peak_v[s].max(DVec2::new(w[1].sys[s][3], w[1].sys[s][4]).length());
            peak_w[s] = peak_w[s].max(w[1].sys[s][5].abs());
        }
    }
    for s in 0..3 {
        println!(
            "{}: travel {:.3} m, peak speed {:.2} mm/s, peak rate {:.2} deg/s",
            NAMES[s],
            travel[s],
            peak_v[s] * 1e3,
            peak_w[s].to_degrees()
        );
        assert!(travel[s] > 20.0 * POS_MAX, "{} barely moves", NAMES[s]);
        assert!(peak_v[s] > VEL_MAX[s], "{} barely moves", NAMES[s]);
        assert!(
            peak_w[s] > 2.0 * RATE_RMS_DEG[s].to_radians(),
            "{} barely turns",
            NAMES[s]
        );
        assert!(
            rms[s][0] > 1e-5 && rms[s][3] > 1e-5,
            "suspiciously exact: is the noise applied?"
        );
    }
    let exceeds = |r: &Run| -> Vec<String> {
        let (rms, mx, _) = stats(tr, r, |_, t| settled(tr, t));
        let mut out = Vec::new();
        for s in 0..3 {
            for q in 0..6 {
                let (b_rms, b_max) = bounds(s, q);
                if rms[s][q] >= b_rms || mx[s][q] >= b_max {
                    out.push(format!(
                        "{} {} {:.3}/{:.3}",
                        NAMES[s],
                        QUANTITIES[q],
                        shown(q, rms[s][q]),
                        shown(q, mx[s][q])
                    ));
                }
            }
        }
        out
    };
    let no_thrust = run(
        tr,
        1,
        f64::INFINITY,
        |_, _, _| {},
        |_, _, _| {},
        Feed {
            valves: false,
            ..FULL
        },
    );
    let no_events = run(
        tr,
        1,
        f64::INFINITY,
        |_, _, _| {},
        |_, _, _| {},
        Feed {
            events: false,
            ..FULL
        },
    );
    let (a, b) = (exceeds(&no_thrust), exceeds(&no_events));
    println!(
        "without the thrust input the bounds fail for: {}",
        a.join(", ")
    );
    println!("without the events the bounds fail for: {}", b.join(", "));
    assert!(!a.is_empty() && !b.is_empty());
    // Every system valid after the first fix, every event applied.
    for (k, e) in r.est.iter().enumerate() {
        if tr.ticks[k].t >= 0.1 {
            assert_eq!(e.valid, 7, "tick {k}: valid {:b}", e.valid);
        }
    }
    assert_eq!(r.counters.events_applied as usize, tr.events.len());
    assert_eq!(r.counters.events_ignored, 0);
    assert_eq!(r.counters.resets, 0);
    // The filter is consistent: the errors match the variances it reports (normalized
    // error squared near 1 on average, per system and quantity).
    for s in 0..3 {
        let mut line = String::new();
        for q in 0..6 {
            let mut nees = 0.0;
            let mut m = 0;
            for (k, e) in r.est.iter().enumerate() {
                let tk = &tr.ticks[k];
                if !settled(tr, tk.t) {
                    continue;
                }
                let d = err(e, &tk.sys, s, q);
                nees += d * d / e.var[s][q];
                m += 1;
            }
            let nees = nees / m as f64;
            line += &format!(" {}={nees:.2}", QUANTITIES[q]);
            assert!(
                nees > 0.05 && nees < 10.0,
                "{} {}: mean normalized error {nees}",
                NAMES[s],
                QUANTITIES[q]
            );
        }
        println!("{}: mean normalized squared error{line}", NAMES[s]);
    }
}

/// The supervisor announces events after it has seen them: two ticks late still works.
#[test]
fn late_announcements_still_give_a_good_estimate() {
    let tr = truth();
    let delay = 2;
    let r = run(
        tr,
        2,
        f64::INFINITY,
        |_, _, _| {},
        |_, _, _| {},
        Feed { delay, ..FULL },
    );
    // Until a pickup or a release is announced the estimator's systems are the old ones
    // (a part of 0.15 kg counted on the wrong side moves a centre of mass by mm): those
    // ticks compare different definitions and are left out.
    let unannounced = |k: usize| {
        tr.events
            .iter()
            .any(|(tick, st)| st.event() != Ok(EventKind::Dock) && k >= *tick && k < tick + delay)
    };
    let (rms, mx, n) = stats(tr, &r, |k, t| settled(tr, t) && !unannounced(k));
    print_table("events announced 2 ticks late, settled", &rms, &mx, n);
    for s in 0..3 {
        for q in 0..6 {
            let (b_rms, b_max) = bounds(s, q);
            assert!(
                rms[s][q] < 1.5 * b_rms && mx[s][q] < 2.0 * b_max,
                "{} {}: rms {:.3e}, max {:.3e}",
                NAMES[s],
                QUANTITIES[q],
                rms[s][q],
                mx[s][q]
            );
        }
    }
}

/// The motion board reports the latch in the encoder frame: the estimator docks at that
/// tick, and the supervisor's announcement three ticks later only confirms it.
#[test]
fn a_latch_seen_in_the_encoder_frame_docks_before_the_announcement() {
    let tr = truth();
    let delay = 3;
    let r = run(
        tr,
        2,
        f64::INFINITY,
        |_, _, _| {},
        |_, _, _| {},
        Feed {
            delay,
            latch: true,
            ..FULL
        },
    );
    let on_time = run(tr, 2, f64::INFINITY, |_, _, _| {}, |_, _, _| {}, FULL);
    let unannounced = |k: usize| {
        tr.events
            .iter()
            .any(|(tick, st)| st.event() != Ok(EventKind::Dock) && k >= *tick && k < tick + delay)
    };
    let keep = |k: usize, t: f64| settled(tr, t) && !unannounced(k);
    let (rms, mx, n) = stats(tr, &r, keep);
    print_table(
        "latch from the encoders, events announced 3 ticks late",
        &rms,
        &mx,
        n,
    );
    let (rms0, mx0, _) = stats(tr, &on_time, keep);
    println!("counters: {:?}", r.counters);
    assert_eq!(r.counters.latch_docks, 3);
    assert_eq!(r.counters.events_applied as usize, tr.events.len());
    assert_eq!(r.counters.events_ignored, 0);
    // As good as events on time.
    for s in 0..3 {
        for q in 0..6 {
            assert!(
                rms[s][q] < 1.05 * rms0[s][q] + 1e-9 && mx[s][q] < 1.1 * mx0[s][q] + 1e-9,
                "{} {}: {:.3e}/{:.3e} vs on time {:.3e}/{:.3e}",
                NAMES[s],
                QUANTITIES[q],
                rms[s][q],
                mx[s][q],
                rms0[s][q],
                mx0[s][q]
            );
        }
    }
    // The docking transients too: the velocity jump is modelled at the right tick.
    let dock_ticks = |k: usize| {
        tr.docks
            .iter()
            .any(|&d| tr.ticks[k].t >= d && tr.ticks[k].t < d + SETTLE)
    };
    let (_, mx_d, _) = stats(tr, &r, |k, _| dock_ticks(k));
    let (_, mx_d0, _) = stats(tr, &on_time, |k, _| dock_ticks(k));
    let late = run(
        tr,
        2,
        f64::INFINITY,
        |_, _, _| {},
        |_, _, _| {},
        Feed { delay, ..FULL },
    );
    let (_, mx_dl, _) = stats(tr, &late, |k, _| dock_ticks(k));
    println!(
        "worst RS speed error in the {SETTLE} s after the dockings: {:.3} mm/s with the latch, \
         {:.3} on time, {:.3} announced {delay} ticks late without it",
        mx_d[RS][3].max(mx_d[RS][4]) * 1e3,
        mx_d0[RS][3].max(mx_d0[RS][4]) * 1e3,
        mx_dl[RS][3].max(mx_dl[RS][4]) * 1e3
    );
    assert!(mx_d[RS][3].max(mx_d[RS][4]) < 1.1 * mx_d0[RS][3].max(mx_d0[RS][4]) + 1e-9);
}

fn pos_err(e: &Estimate, tk: &Tick, s: usize) -> f64 {
    DVec2::new(e.x[s][0] - tk.sys[s][0], e.x[s][1] - tk.sys[s][1]).length()
}

#[test]
fn dropouts_grow_the_covariance_and_the_estimate_recovers() {
    let tr = truth();
    // During the first propulsion (t = 4 .. 24 s): bulb 0 (robot) lost for 1 s from
    // 8 s, every bulb lost for 1 s from 14 s.
    let (one, all) = ((8.0, 9.0), (14.0, 15.0));
    let inside = |t: f64, w: (f64, f64)| t >= w.0 - 1e-9 && t < w.1 - 1e-9;
    let r = run(
        tr,
        3,
        22.0,
        |_, t, f| {
            if inside(t, one) {
                f.seen &= !1;
            }
            if inside(t, all) {
                f.seen = 0;
            }
        },
        |_, _, _| {},
        FULL,
    );
    let at = |t: f64| ((t / DT).round() as usize).min(r.est.len() - 1);
    for (name, w, systems) in [
        ("bulb 0", one, vec![RS]),
        ("all bulbs", all, vec![RS, MS, AS]),
    ] {
        let (k0, k1) = (at(w.0 - DT), at(w.1 - DT));
        let k2 = at(w.1 + 1.0);
        for &s in &systems {
            let (e0, e1, e2) = (&r.est[k0], &r.est[k1], &r.est[k2]);
            let vp = |e: &Estimate| e.var[s][0] + e.var[s][1];
            let va = |e: &Estimate| e.var[s][2];
            let during = (k0..=k1)
                .map(|k| pos_err(&r.est[k], &tr.ticks[k], s))
                .fold(0.0, f64::max);
            let during_a = (k0..=k1)
                .map(|k| err(&r.est[k], &tr.ticks[k].sys, s, 2).abs())
                .fold(0.0, f64::max);
            println!(
                "{name} lost for 1 s, {}: sd position {:.3} -> {:.3} mm, angle {:.4} -> {:.4} deg; \
                 worst error during {:.3} mm {:.4} deg; 1 s after: error {:.3} mm, sd {:.3} mm",
                NAMES[s],
                vp(e0).sqrt() * 1e3,
                vp(e1).sqrt() * 1e3,
                va(e0).sqrt().to_degrees(),
                va(e1).sqrt().to_degrees(),
                during * 1e3,
                during_a.to_degrees(),
                pos_err(e2, &tr.ticks[k2], s) * 1e3,
                vp(e2).sqrt() * 1e3
            );
            if name == "bulb 0" {
                // One bulb left: the angle is what suffers.
                assert!(va(e1) > 2.0 * va(e0), "angle variance grows");
            } else {
                assert!(vp(e1) > 4.0 * vp(e0), "position variance grows");
                assert!(va(e1) > 2.0 * va(e0), "angle variance grows");
                // Stale: flagged after max_age_ms.
                assert_eq!(r.est[k1].valid & (1 << s), 0, "stale data flagged");
                assert!(r.est[k1].age_ns[s] >= 900_000_000);
            }
            // The estimate carries on close to the truth, and recovers.
            assert!(during < 3e-3, "error during the dropout {during}");
            assert!(during_a < 0.5f64.to_radians());
            assert!(pos_err(e2, &tr.ticks[k2], s) < POS_MAX);
            assert!(vp(e2) < 1.5 * vp(e0) + 1e-8, "covariance back down");
            assert_ne!(r.est[k2].valid & (1 << s), 0);
            for q in 0..6 {
                assert!(r.est[k1].x.iter().flatten().all(|v| v.is_finite()));
                assert!(r.est[k1].var[s][q].is_finite());
            }
        }
    }
    // Valid again within a tick of the bulbs' return.
    assert_eq!(r.est[at(all.1 + DT)].valid, 7);
    assert_eq!(r.counters.resets, 0);
    assert!(r.acq_lost >= 100 + 600);
}

#[test]
fn an_outlier_burst_is_rejected_and_counted() {
    let tr = truth();
    // 0.5 s from t = 10 s: the MS bulb 2 reads 3 cm off, and robot bulb 1 jumps by 2-5 cm
    // in random directions (reflections).
    let burst = (10.0, 10.5);
    let mut g = Gauss::new(99);
    let mut corrupted = 0u64;
    let r = run(
        tr,
        4,
        14.0,
        |_, _, _| {},
        |_, t, b| {
            if t >= burst.0 && t < burst.1 {
                b.pos[2][0] += 0.03;
                let a = g.uniform() * std::f64::consts::TAU;
                let d = 0.02 + 0.03 * g.uniform();
                b.pos[1][0] += d * a.cos();
                b.pos[1][1] += d * a.sin();
                corrupted += 2;
            }
        },
        FULL,
    );
    println!(
        "outlier burst: {corrupted} readings corrupted, {} rejected as outliers",
        r.counters.outliers
    );
    assert!(r.counters.outliers >= corrupted, "{:?}", r.counters);
    assert!(
        r.counters.outliers <= corrupted + 5,
        "few good readings rejected: {:?}",
        r.counters
    );
    let k0 = (burst.0 / DT).round() as usize;
    let k1 = (burst.1 / DT).round() as usize + 50;
    for k in k0..k1 {
        for s in [RS, MS] {
            let e = pos_err(&r.est[k], &tr.ticks[k], s);
            assert!(e < POS_MAX, "tick {k} {}: error {e}", NAMES[s]);
            assert!(err(&r.est[k], &tr.ticks[k].sys, s, 2).abs() < ANG_MAX_DEG.to_radians());
        }
        assert_eq!(r.est[k].valid, 7);
    }
}

#[test]
fn non_finite_inputs_are_rejected_and_never_propagated() {
    let tr = truth();
    let r = run(
        tr,
        5,
        8.0,
        |k, _, f| {
            if k % 7 == 3 {
                f.volts[0][1] = f32::NAN;
            }
            if k % 11 == 5 {
                f.volts[3] = [f32::INFINITY, 1.0, 1.0, 1.0];
            }
        },
        |k, _, b| {
            if k % 13 == 6 {
                b.pos[4] = [f64::NAN, 1.0];
                b.valid |= 1 << 4;
            }
            if k % 17 == 8 {
                b.sigma[5] = f64::INFINITY;
                b.valid |= 1 << 5;
            }
            if k % 19 == 9 {
                b.pos[2] = [1e300, -1e300];
                b.valid |= 1 << 2;
            }
        },
        FULL,
    );
    let n = r.est.len() as u64;
    println!(
        "non-finite inputs: acquisition rejected {}, estimator rejected {}",
        r.acq_rejected, r.counters.rejected
    );
    assert!(r.acq_rejected >= n / 7 + n / 11 - 2);
    assert!(r.counters.rejected >= n / 13 + n / 17 + n / 19 - 3);
    for (k, e) in r.est.iter().enumerate() {
        assert!(e
            .x
            .iter()
            .flatten()
            .chain(e.xd.iter().flatten())
            .all(|v| v.is_finite()));
        assert!(e.var.iter().flatten().all(|v| v.is_finite()));
        if tr.ticks[k].t >= START {
            for s in 0..3 {
                assert!(
                    pos_err(e, &tr.ticks[k], s) < POS_MAX,
                    "tick {k} {}",
                    NAMES[s]
                );
            }
        }
    }
}

#[test]
fn joint_rates_follow_the_self_motion() {
    let tr = truth();
    let r = run(tr, 6, 4.5, |_, _, _| {}, |_, _, _| {}, FULL);
    let mut s2 = 0.0;
    let mut mx: f64 = 0.0;
    let mut n = 0;
    for (k, e) in r.est.iter().enumerate().skip(20) {
        for j in 0..6 {
            let d = e.qd[j] - tr.ticks[k].qd[j];
            s2 += d * d;
            mx = mx.max(d.abs());
            n += 1;
        }
    }
    let rms = (s2 / n as f64).sqrt();
    let peak = tr.ticks[..450]
        .iter()
        .flat_map(|t| t.qd.iter())
        .fold(0.0f64, |a, b| a.max(b.abs()));
    println!(
        "joint rates in the first self motion: rms error {:.4} rad/s, max {:.4} rad/s (peak rate {:.3} rad/s)",
        rms, mx, peak
    );
    assert!(rms < 0.01 && mx < 0.03 && peak > 0.05);
}

/// Other noise draws: the same bounds, with room to spare.
#[test]
fn other_noise_seeds_stay_within_the_bounds() {
    let tr = truth();
    for seed in 10..14 {
        let r = run(tr, seed, f64::INFINITY, |_, _, _| {}, |_, _, _| {}, FULL);
        let (rms, mx, _) = stats(tr, &r, |_, t| settled(tr, t));
        let mut worst = 0.0f64;
        let mut what = String::new();
        for s in 0..3 {
            for q in 0..6 {
                let (b_rms, b_max) = bounds(s, q);
                let f = (rms[s][q] / b_rms).max(mx[s][q] / b_max);
                if f > worst {
                    worst = f;
                    what = format!(
                        "{} {}: rms {:.3}, max {:.3}",
                        NAMES[s],
                        QUANTITIES[q],
                        shown(q, rms[s][q]),
                        shown(q, mx[s][q])
                    );
                }
            }
        }
        println!("seed {seed}: the worst error is {worst:.2} of its bound ({what})");
        assert!(worst < 1.0);
        assert_eq!(r.counters.resets, 0);
        assert_eq!(r.counters.outliers, 0, "no good reading rejected");
    }
}

/// The estimate as a `World` (for planning from it) has the estimated systems, during a
/// self motion too (the base twist from the joint rates).
#[test]
fn the_estimate_as_a_world_has_the_estimated_systems() {
    let tr = truth();
    for t_end in [2.0, 30.0, 60.0] {
        let r = run(tr, 7, t_end, |_, _, _| {}, |_, _, _| {}, FULL);
        let e = r.est.last().unwrap();
        let w = r.estimator.world().expect("every system initialized");
        let s = w.systems(&tr.scenario.model);
        let k = r.est.len() - 1;
        for (i, sys) in [s.rs, s.ms, s.as_].iter().enumerate() {
            let got = [sys.com.x, sys.com.y, sys.theta, sys.v.x, sys.v.y, sys.omega];
            for q in 0..6 {
                let want = if q < 3 { e.x[i][q] } else { e.xd[i][q - 3] };
                assert!(
                    (got[q] - want).abs() < 1e-9,
                    "t {t_end} {} {}: world {} estimate {}",
                    NAMES[i],
                    QUANTITIES[q],
                    got[q],
                    want
                );
            }
        }
        assert_eq!(w.holders, r.estimator.holders().0);
        println!(
            "t = {t_end} s ({}): RS from the world {:.4} {:.4}, truth {:.4} {:.4}",
            tr.ticks[k].primitive,
            s.rs.com.x,
            s.rs.com.y,
            tr.ticks[k].sys[RS][0],
            tr.ticks[k].sys[RS][1]
        );
    }
}
