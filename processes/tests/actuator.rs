//! The actuator's logic (`float_processes::stages::actuator`): impulse tracking of both
//! modulations, the watchdog, input validation, output bounds (property test), and the
//! cost of a cycle (time, no allocation).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use float_processes::stages::actuator::{
    Actuator, Reason, Reject, State, Verdict, PWPF_THRESHOLD, RESUME_COMMANDS,
};
use float_shared::rig::{ActuatorConfig, Modulation};
use float_shared::wire::{ServoCommand, Stamp, SupervisorCommand, ValveCommand};
use proptest::prelude::*;

// ---------------------------------------------------------------- allocation counter

struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(p, l, n) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCS.with(|c| c.get())
}

// ---------------------------------------------------------------- set-up

const PERIOD: u64 = 10_000_000; // 100 Hz
const MIN_ON: f64 = 2e6; // ns
const W: u64 = 2;
const MAX: [f64; 8] = [1.0, 1.0, 0.5, 0.5, 2.0, 2.0, 1.25, 0.8];
const LIMITS: [[f64; 2]; 6] = [
    [-2.5, 2.5],
    [-2.0, 2.0],
    [-1.5, 1.5],
    [-2.5, 2.5],
    [-2.0, 0.5],
    [-0.5, 1.5],
];

fn config(modulation: Modulation) -> ActuatorConfig {
    ActuatorConfig {
        modulation,
        min_on_ms: MIN_ON * 1e-6,
        watchdog_periods: W as u32,
        // Ideal valves: these tests measure the modulation itself.
        valve_open_ms: 0.0,
        valve_close_ms: 0.0,
    }
}

fn actuator(modulation: Modulation) -> Actuator {
    Actuator::new(&config(modulation), PERIOD, MAX, LIMITS)
}

fn stamp(tick: u64) -> Stamp {
    Stamp {
        tick,
        tick_ns: tick * PERIOD,
        sent_ns: tick * PERIOD + 1000,
    }
}

fn command(tick: u64, nozzle_n: [f64; 8]) -> SupervisorCommand {
    SupervisorCommand {
        stamp: stamp(tick),
        nozzle_n,
        q_set: [0.1, -0.2, 0.3, -0.4, 0.2, 0.6],
        qd_ff: [0.01, 0.02, -0.03, 0.0, 0.05, -0.06],
        active: 1,
        prismatic: [1, 0],
        gripper: [0, 1],
        end: 0,
        _pad: [0; 2],
    }
}

/// Sends the command for `tick` and runs that tick's cycle.
fn step(a: &mut Actuator, tick: u64, n: [f64; 8]) -> (ValveCommand, ServoCommand) {
    assert_eq!(a.on_command(&command(tick, n), tick), Verdict::Applied);
    a.cycle(stamp(tick))
}

/// Brings a fresh actuator to running with zero demand: ticks 0 and 1.
fn running(modulation: Modulation) -> Actuator {
    let mut a = actuator(modulation);
    step(&mut a, 0, [0.0; 8]);
    assert_eq!(a.state(), State::Idle);
    step(&mut a, 1, [0.0; 8]);
    assert_eq!(a.state(), State::Running);
    a
}

fn assert_safe(v: &ValveCommand, s: &ServoCommand) {
    assert_eq!(v.on_ns, [0; 8], "valves not closed");
    assert_eq!(v.safe, 1);
    assert_eq!(s.hold, 1, "joints not held");
    assert_eq!(s.qd_ff, [0.0; 6]);
}

fn assert_pulse_bounds(v: &ValveCommand) {
    assert_eq!(v.period_ns as u64, PERIOD);
    for &on in &v.on_ns {
        assert!(
            on == 0 || (on as f64 >= MIN_ON && on as u64 <= PERIOD),
            "on-time {on} ns outside {{0}} u [{MIN_ON}, {PERIOD}]"
        );
    }
}

// ---------------------------------------------------------------- impulse tracking

/// Runs `periods` periods of `demand(k)` from running, checks the pulse bounds and, at
/// every period boundary, the delivered impulse against the demanded one per nozzle.
/// Returns the worst error in minimum pulses and the number of valve openings.
fn track(modulation: Modulation, periods: u64, demand: impl Fn(u64) -> [f64; 8]) -> (f64, u64) {
    let mut a = running(modulation);
    let dt = PERIOD as f64 * 1e-9;
    let mut demanded = [0.0f64; 8]; // N s
    let mut delivered = [0.0f64; 8];
    let mut worst = 0.0f64;
    let mut openings = 0;
    for k in 0..periods {
        let tick = k + 2;
        let n = demand(k);
        let (v, s) = step(&mut a, tick, n);
        assert_eq!(a.state(), State::Running);
        assert_eq!((v.safe, s.hold), (0, 0));
        assert_eq!(v.stamp.tick, tick);
        assert_pulse_bounds(&v);
        for i in 0..8 {
            demanded[i] += n[i] * dt;
            delivered[i] += v.on_ns[i] as f64 * 1e-9 * MAX[i];
            openings += (v.on_ns[i] > 0) as u64;
            let pulse = MIN_ON * 1e-9 * MAX[i];
            let err = (delivered[i] - demanded[i]).abs() / pulse;
            assert!(
                err <= 1.0,
                "{modulation:?}, nozzle {i}, period {k}: delivered {} N s, demanded {} N s: \
                 {err} minimum pulses apart",
                delivered[i],
                demanded[i]
            );
            worst = worst.max(err);
        }
    }
    (worst, openings)
}

/// Demands from nothing through tiny (below half a minimum pulse), below min_on, around
/// it, mid-range, near full, to full thrust.
const LEVELS: [f64; 8] = [0.0, 0.013, 0.09, 0.17, 0.333, 0.5, 0.97, 1.0];

#[test]
fn constant_demands_are_tracked_within_one_minimum_pulse() {
    for m in [Modulation::Pwm, Modulation::Pwpf] {
        let n: [f64; 8] = std::array::from_fn(|i| LEVELS[i] * MAX[i]);
        let (worst, openings) = track(m, 20_000, |_| n);
        println!("{m:?} constant: worst error {worst:.3} minimum pulses, {openings} openings");
        // Each scheme keeps inside its own, tighter band.
        let band = match m {
            Modulation::Pwm => 0.5,
            Modulation::Pwpf => PWPF_THRESHOLD,
        };
        assert!(worst <= band + 1e-6, "{m:?}: {worst}");
    }
    // Every level again on every nozzle (each nozzle has its own maximum).
    for m in [Modulation::Pwm, Modulation::Pwpf] {
        for level in LEVELS {
            let n: [f64; 8] = std::array::from_fn(|i| level * MAX[i]);
            track(m, 2_000, |_| n);
        }
    }
}

#[test]
fn slowly_varying_demands_are_tracked_within_one_minimum_pulse() {
    for m in [Modulation::Pwm, Modulation::Pwpf] {
        // Sines of 5 to 40 s between 0 and the maximum, with phases.
        let (w1, o1) = track(m, 30_000, |k| {
            let t = k as f64 * 0.01;
            std::array::from_fn(|i| {
                let w = std::f64::consts::TAU / (5.0 + 5.0 * i as f64);
                MAX[i] * 0.5 * (1.0 + (w * t + i as f64).sin())
            })
        });
        // Ramps up and down across the whole range over 100 s.
        let (w2, _) = track(m, 20_000, |k| {
            let x = (k % 10_000) as f64 / 10_000.0;
            let r = if k < 10_000 { x } else { 1.0 - x };
            std::array::from_fn(|i| MAX[i] * r)
        });
        // Small demands wandering around the minimum pulse (0 to 0.3 of the maximum).
        let (w3, _) = track(m, 30_000, |k| {
            let t = k as f64 * 0.01;
            std::array::from_fn(|i| MAX[i] * 0.15 * (1.0 + (0.7 * t + 0.9 * i as f64).sin()))
        });
        println!(
            "{m:?} varying: worst errors {w1:.3} (sines), {w2:.3} (ramps), {w3:.3} (small) \
             minimum pulses; {o1} openings on the sines"
        );
    }
}

#[test]
fn pwpf_opens_less_often_than_pwm_for_small_demands() {
    // 0.1 of the maximum: 1 ms per 10 ms period, half the minimum on-time.
    let n: [f64; 8] = std::array::from_fn(|i| 0.1 * MAX[i]);
    let (_, pwm) = track(Modulation::Pwm, 3_000, |_| n);
    let (_, pwpf) = track(Modulation::Pwpf, 3_000, |_| n);
    println!("openings over 3000 periods x 8 nozzles at 0.1 max: PWM {pwm}, PWPF {pwpf}");
    assert!(pwpf * 4 < pwm * 3, "PWPF {pwpf} vs PWM {pwm}");
}

#[test]
fn pwm_mid_range_demand_is_the_exact_width_every_period() {
    let mut a = running(Modulation::Pwm);
    let n: [f64; 8] = std::array::from_fn(|i| 0.4321 * MAX[i]);
    for t in 2..50 {
        let (v, _) = step(&mut a, t, n);
        assert_eq!(v.on_ns, [4_321_000; 8]);
    }
}

// ---------------------------------------------------------------- watchdog

#[test]
fn commands_stop_valves_close_and_joints_hold_within_the_watchdog() {
    for m in [Modulation::Pwm, Modulation::Pwpf] {
        let mut a = running(m);
        let n = [0.5, 0.5, 0.25, 0.25, 1.0, 1.0, 0.6, 0.4];
        for t in 2..=10 {
            let (v, s) = step(&mut a, t, n);
            assert!(v.on_ns.iter().all(|&x| x > 0));
            assert_eq!((v.safe, s.hold), (0, 0));
            assert_eq!(s.prismatic, [1, 0]);
        }
        // Commands stop after tick 10: the held demand drives at most W more cycles.
        let mut driven = 0;
        let mut safe_at = None;
        for t in 11..=20 {
            let (v, s) = a.cycle(stamp(t));
            if v.safe == 0 {
                assert!(safe_at.is_none(), "left the safe state without commands");
                driven += 1;
                assert_eq!(s.hold, 0);
            } else {
                assert_safe(&v, &s);
                // Grippers and prismatic joints keep their last commanded state.
                assert_eq!((s.prismatic, s.gripper), ([1, 0], [0, 1]));
                safe_at.get_or_insert(t);
            }
        }
        assert_eq!(driven, W, "{m:?}");
        assert_eq!(safe_at, Some(10 + W + 1));
        assert_eq!(a.state(), State::Safe);
        assert_eq!(
            a.last_trip(),
            Some(Reason::Timeout {
                last_tick: 10,
                cycles: W + 1
            })
        );
        assert_eq!(a.safe_entries(), 1);
        assert_eq!(a.counters().watchdog_trips, 1);

        // One fresh command does not resume; the second back-to-back one does.
        let (v, s) = step(&mut a, 21, n);
        assert_safe(&v, &s);
        assert_eq!(a.reason(), Reason::Resuming { have: 1 });
        assert_eq!(a.counters().gaps, 10); // ticks 11..=20 never came
        let (v, s) = step(&mut a, 22, n);
        assert_eq!((v.safe, s.hold), (0, 0));
        assert!(v.on_ns.iter().all(|&x| x > 0));
        assert_eq!(a.state(), State::Running);
        assert_eq!(a.safe_entries(), 1);
    }
}

#[test]
fn resuming_needs_an_unbroken_fresh_stream() {
    let mut a = running(Modulation::Pwm);
    let n = [0.5; 8];
    step(&mut a, 2, n);
    for t in 3..10 {
        a.cycle(stamp(t));
    }
    assert_eq!(a.state(), State::Safe);
    // Every other tick: never two back to back.
    for t in (10..40).step_by(2) {
        let (v, s) = step(&mut a, t, n);
        assert_safe(&v, &s);
        let (v, s) = a.cycle(stamp(t + 1));
        assert_safe(&v, &s);
    }
    // Back-to-back ticks broken by a duplicate, a rejected and a stale command.
    for t in [40u64, 50, 60] {
        step(&mut a, t, n);
        match t {
            40 => assert_eq!(a.on_command(&command(t, n), t), Verdict::Duplicate),
            50 => assert!(matches!(
                a.on_command(&command(t + 1, [f64::NAN; 8]), t),
                Verdict::Rejected(_)
            )),
            _ => assert!(matches!(
                a.on_command(&command(t - 5, n), t),
                Verdict::OutOfOrder
            )),
        }
        a.on_command(&command(t + 1, n), t + 1);
        let (v, s) = a.cycle(stamp(t + 1));
        assert_safe(&v, &s);
        for k in t + 2..t + 10 {
            a.cycle(stamp(k));
        }
    }
    assert_eq!(a.state(), State::Safe);
    // An unbroken stream resumes after exactly RESUME_COMMANDS commands.
    for (i, t) in (100..110).enumerate() {
        let (v, _) = step(&mut a, t, n);
        assert_eq!(
            v.safe == 0,
            i + 1 >= RESUME_COMMANDS as usize,
            "command {i}"
        );
    }
}

#[test]
fn active_zero_is_safe_at_once() {
    let mut a = running(Modulation::Pwpf);
    for t in 2..20 {
        step(&mut a, t, [0.5; 8]);
    }
    // Its payload is not looked at, nor passed on: not even the gripper flags.
    let mut c = command(20, [f64::NAN; 8]);
    c.active = 0;
    c.q_set = [9.0; 6];
    c.gripper = [1, 0];
    c.prismatic = [0, 9];
    assert_eq!(a.on_command(&c, 20), Verdict::Applied);
    let (v, s) = a.cycle(stamp(20));
    assert_safe(&v, &s);
    assert_eq!((s.prismatic, s.gripper), ([1, 0], [0, 1]));
    assert_eq!(s.q_set, command(0, [0.0; 8]).q_set);
    assert_eq!(a.reason(), Reason::Inactive { tick: 20 });
    assert_eq!(a.safe_entries(), 1);
    assert_eq!(a.counters().watchdog_trips, 0);
    // Inactive commands keep it safe indefinitely; the stream then resumes normally.
    for t in 21..30 {
        let mut c = command(t, [0.5; 8]);
        c.active = 0;
        a.on_command(&c, t);
        let (v, s) = a.cycle(stamp(t));
        assert_safe(&v, &s);
    }
    step(&mut a, 30, [0.5; 8]);
    assert_eq!(a.state(), State::Safe);
    let (v, _) = step(&mut a, 31, [0.5; 8]);
    assert_eq!(v.safe, 0);
    assert_eq!(a.counters().gaps, 0);
}

#[test]
fn gaps_out_of_order_duplicates_and_stale_inputs_are_counted() {
    let mut a = running(Modulation::Pwm);
    let n = [0.5; 8];
    step(&mut a, 2, n);
    // A gap of 1 (tick 3 lost): still fresh, applied, counted.
    step(&mut a, 4, n);
    assert_eq!(a.counters().gaps, 1);
    // Out of order and duplicate: ignored, not applied (their demand never shows).
    let odd = [0.0; 8];
    assert_eq!(a.on_command(&command(3, odd), 4), Verdict::OutOfOrder);
    assert_eq!(a.on_command(&command(4, odd), 4), Verdict::Duplicate);
    let (v, _) = a.cycle(stamp(5));
    assert_eq!(v.on_ns[0], 5_000_000);
    assert_eq!(a.last_command_tick(), Some(4));
    // Stale on arrival: the answer to tick 5 arrives at tick 5 + W + 1.
    let late = 5 + W + 1;
    assert_eq!(
        a.on_command(&command(5, odd), late),
        Verdict::Stale { age: W + 1 }
    );
    let c = *a.counters();
    assert_eq!(
        (c.gaps, c.out_of_order, c.duplicates, c.stale),
        (1, 1, 1, 1)
    );
    let h = a.health();
    assert_eq!((h.gaps, h.stale, h.rejected), (1, 3, 0));
    // A supervisor that lags by W + 1 ticks: every command stale, the actuator goes safe.
    for t in 6..20 {
        a.on_command(&command(t - W - 1, n), t);
        a.cycle(stamp(t));
    }
    assert_eq!(a.state(), State::Safe);
    assert!(matches!(a.last_trip(), Some(Reason::Stale { age, .. }) if age == W + 1));
    assert!(a.counters().stale >= 10);
    assert_eq!(a.health().state, 3);
}

#[test]
fn an_old_command_does_not_drive_a_later_tick() {
    // Applied fresh at tick 10, but the next cycle the caller runs is tick 13.
    let mut a = running(Modulation::Pwm);
    for t in 2..=10 {
        step(&mut a, t, [0.5; 8]);
    }
    let (v, s) = a.cycle(stamp(13));
    assert_safe(&v, &s);
    assert_eq!(a.reason(), Reason::Stale { tick: 10, age: 3 });
    assert_eq!(a.counters().missed_cycles, 2);
}

#[test]
fn a_clock_going_back_forgets_every_command() {
    let mut a = running(Modulation::Pwm);
    for t in 2..100 {
        step(&mut a, t, [0.5; 8]);
    }
    // The plant restarts at tick 0: the old stream's commands are out of order at first.
    let (v, s) = a.cycle(stamp(0));
    assert_safe(&v, &s);
    assert_eq!(a.reason(), Reason::ClockBack { from: 99, to: 0 });
    assert_eq!(a.last_command_tick(), None);
    step(&mut a, 1, [0.5; 8]);
    let (v, _) = step(&mut a, 2, [0.5; 8]);
    assert_eq!(v.safe, 0);
    assert_eq!(a.counters().clock_resets, 1);
}

#[test]
fn a_repeated_cycle_answers_the_same_and_does_not_deliver_twice() {
    let mut a = running(Modulation::Pwm);
    let n = [0.13; 8]; // 1.3 ms: sigma-delta pulses
    let mut pulses = 0;
    for t in 2..40 {
        let out = step(&mut a, t, n);
        let owed = a.owed_ns();
        assert_eq!(a.cycle(stamp(t)), out);
        assert_eq!(a.owed_ns(), owed);
        pulses += (out.0.on_ns[0] > 0) as u32;
    }
    assert!(pulses > 10, "{pulses}");
    assert_eq!(a.counters().repeated_cycles, 38);
}

// ---------------------------------------------------------------- bad inputs

#[test]
fn bad_inputs_are_rejected_counted_and_never_passed_on() {
    let good = [0.3, 0.3, 0.2, 0.2, 1.1, 0.9, 0.7, 0.5];
    type Corrupt = fn(&mut SupervisorCommand);
    let cases: [(&str, Corrupt); 15] = [
        ("NaN thrust", |c| c.nozzle_n[3] = f64::NAN),
        ("+inf thrust", |c| c.nozzle_n[0] = f64::INFINITY),
        ("negative thrust", |c| c.nozzle_n[5] = -0.01),
        ("-inf thrust", |c| c.nozzle_n[7] = f64::NEG_INFINITY),
        ("thrust above max", |c| c.nozzle_n[4] = 2.5),
        ("NaN joint", |c| c.q_set[2] = f64::NAN),
        ("joint above limit", |c| c.q_set[4] = 0.6),
        ("joint below limit", |c| c.q_set[5] = -0.51),
        ("infinite joint", |c| c.q_set[0] = f64::NEG_INFINITY),
        ("NaN feedforward", |c| c.qd_ff[1] = f64::NAN),
        ("active = 2", |c| c.active = 2),
        ("active = 255", |c| c.active = 255),
        ("prismatic = 2", |c| c.prismatic[1] = 2),
        ("gripper = 7", |c| c.gripper[0] = 7),
        ("tick from the future", |c| c.stamp.tick += W + 1),
    ];
    for m in [Modulation::Pwm, Modulation::Pwpf] {
        for (k, (name, corrupt)) in cases.iter().enumerate() {
            // Two actuators with the same history; one also gets the bad command.
            let mut a = running(m);
            let mut twin = running(m);
            for t in 2..20 {
                step(&mut a, t, good);
                step(&mut twin, t, good);
            }
            let mut bad = command(20, [0.0; 8]);
            bad.q_set = [0.0; 6];
            bad.gripper = [1, 1];
            corrupt(&mut bad);
            let v = a.on_command(&bad, 20);
            assert!(matches!(v, Verdict::Rejected(_)), "{name}: {v:?}");
            assert_eq!(a.counters().rejected, 1, "{name}");
            assert_eq!(a.health().rejected, 1, "{name}");
            assert_eq!(a.last_command_tick(), Some(19), "{name}");
            if k == 0 {
                let Verdict::Rejected(r) = v else {
                    unreachable!()
                };
                assert_eq!(r.to_string(), "nozzle_n[3] = NaN: not finite");
            }
            // Nothing of it reaches the outputs: same as the twin that never saw it.
            // The command of tick 19 drives up to tick 19 + W, then both are safe.
            for t in 20..=20 + W {
                let out = a.cycle(stamp(t));
                assert_eq!(out, twin.cycle(stamp(t)), "{name}, tick {t}");
                assert_eq!(out.0.safe == 1, t > 19 + W, "{name}, tick {t}");
                assert!(out.1.q_set.iter().all(|q| q.is_finite()));
                assert_eq!(out.1.gripper, [0, 1]);
            }
        }
    }
}

#[test]
fn rejected_reasons_name_the_field() {
    let mut a = running(Modulation::Pwm);
    let mut c = command(2, [0.1; 8]);
    c.q_set[4] = 0.75;
    assert_eq!(
        a.on_command(&c, 2),
        Verdict::Rejected(Reject::JointOutOfLimits {
            index: 4,
            value: 0.75,
            limits: [-2.0, 0.5]
        })
    );
    let mut c = command(2, [0.1; 8]);
    c.nozzle_n[2] = 0.6;
    assert_eq!(
        a.on_command(&c, 2),
        Verdict::Rejected(Reject::ThrustAboveMax {
            index: 2,
            value: 0.6,
            max: 0.5
        })
    );
    assert!(a.last_reject().unwrap().to_string().contains("nozzle_n[2]"));
}

#[test]
fn values_on_the_bounds_pass_clamped() {
    let mut a = running(Modulation::Pwm);
    let mut c = command(2, MAX.map(|m| m * (1.0 + 1e-9)));
    c.q_set = LIMITS.map(|[lo, _]| lo - 1e-10);
    c.q_set[1] = LIMITS[1][1] + 1e-10;
    assert_eq!(a.on_command(&c, 2), Verdict::Applied);
    let (v, s) = a.cycle(stamp(2));
    assert_eq!(v.on_ns, [PERIOD as u32; 8]);
    for (j, (q, [lo, hi])) in s.q_set.iter().zip(LIMITS).enumerate() {
        let want = if j == 1 { hi } else { lo };
        assert_eq!(*q, want, "joint {j}");
    }
    assert_eq!(s.qd_ff, c.qd_ff);
    assert_eq!((s.prismatic, s.gripper), (c.prismatic, c.gripper));
}

// ---------------------------------------------------------------- property test

#[derive(Debug, Clone)]
enum Input {
    /// A valid command with these demands (fractions of the maximum).
    Good([f64; 8], [f64; 6]),
    /// A corrupted one: which corruption, and a value.
    Bad(u8, f64),
    /// None this tick.
    Missing,
    /// The last command again.
    Duplicate,
    /// An old command.
    Old(u64),
    /// A late one (answers an earlier tick).
    Late(u64),
    /// `active = 0`.
    Inactive,
}

fn input() -> impl Strategy<Value = Input> {
    let frac = prop_oneof![
        3 => 0.0..=1.0f64,
        1 => Just(0.0),
        1 => Just(1.0),
        1 => 0.0..0.2f64,
    ];
    prop_oneof![
        12 => (proptest::array::uniform8(frac), proptest::array::uniform6(0.0..=1.0f64))
            .prop_map(|(n, q)| Input::Good(n, q)),
        2 => (0u8..8, prop_oneof![Just(f64::NAN), Just(f64::INFINITY), -1e3..1e3f64])
            .prop_map(|(k, v)| Input::Bad(k, v)),
        3 => Just(Input::Missing),
        1 => Just(Input::Duplicate),
        1 => (1u64..5).prop_map(Input::Old),
        1 => (1u64..6).prop_map(Input::Late),
        1 => Just(Input::Inactive),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1024, failure_persistence: None, .. ProptestConfig::default() })]

    /// Whatever the input sequence: every output is within bounds, safe means closed and
    /// held, running means a fresh active command, and while running the delivered
    /// impulse stays within one minimum pulse of what the applied commands demanded.
    #[test]
    fn outputs_are_always_within_bounds(
        pwpf in any::<bool>(),
        inputs in proptest::collection::vec((input(), prop_oneof![8 => Just(1u64), 1 => Just(0u64), 1 => 2u64..5]), 1..600),
    ) {
        let m = if pwpf { Modulation::Pwpf } else { Modulation::Pwm };
        let mut a = actuator(m);
        let mut tick = 0u64;
        let mut last_sent: Option<SupervisorCommand> = None;
        // The test's own model of the latest applied command: tick, active, demand (N).
        let mut applied: Option<(u64, bool, [f64; 8])> = None;
        let mut since_applied = 0u64;
        let mut owed = [0.0f64; 8]; // N s demanded minus delivered, while running
        let mut first = true;
        for (inp, advance) in inputs {
            let repeat = advance == 0 && !first;
            tick += if first { 0 } else { advance };
            first = false;
            let mut sent = None;
            match inp {
                Input::Good(n, q) => {
                    let mut c = command(tick, std::array::from_fn(|i| n[i] * MAX[i]));
                    c.q_set = std::array::from_fn(|j| LIMITS[j][0] + q[j] * (LIMITS[j][1] - LIMITS[j][0]));
                    sent = Some(c);
                }
                Input::Bad(k, v) => {
                    let mut c = command(tick, [0.5; 8]);
                    match k {
                        0 => c.nozzle_n[(v.abs() as usize) % 8] = if v.is_finite() { -v.abs() - 1e-3 } else { v },
                        1 => c.nozzle_n[1] = if v.is_finite() { MAX[1] * 1.01 + v.abs() } else { v },
                        2 => c.q_set[3] = if v.is_finite() { LIMITS[3][1] + 1e-6 + v.abs() } else { v },
                        3 => c.q_set[4] = if v.is_finite() { LIMITS[4][0] - 1e-6 - v.abs() } else { -v },
                        4 => c.qd_ff[5] = f64::NAN,
                        5 => c.active = 2 + (v.abs() as u8 % 200),
                        6 => c.gripper[1] = 2,
                        _ => c.stamp.tick = (tick + W + 1).saturating_add(v.abs() as u64),
                    }
                    prop_assert!(matches!(a.on_command(&c, tick), Verdict::Rejected(_)));
                }
                Input::Missing => {}
                Input::Duplicate => sent = last_sent,
                Input::Old(d) => sent = last_sent.map(|mut c| { c.stamp.tick = c.stamp.tick.saturating_sub(d); c }),
                Input::Late(d) => {
                    let c = command(tick.saturating_sub(d), MAX.map(|m| 0.7 * m));
                    sent = Some(c);
                }
                Input::Inactive => {
                    let mut c = command(tick, [f64::NAN; 8]);
                    c.active = 0;
                    sent = Some(c);
                }
            }
            if let Some(c) = sent {
                let v = a.on_command(&c, tick);
                if v == Verdict::Applied {
                    let n = c.nozzle_n.map(|x| x.max(0.0));
                    applied = Some((c.stamp.tick, c.active == 1, n));
                    since_applied = 0;
                } else {
                    prop_assert!(!matches!(v, Verdict::Rejected(_)), "{:?}", v);
                }
                last_sent = Some(c);
            }
            let (v, s) = a.cycle(stamp(tick));
            // Bounds.
            prop_assert_eq!(v.stamp.tick, tick);
            prop_assert_eq!(v.period_ns as u64, PERIOD);
            for &on in &v.on_ns {
                prop_assert!(on == 0 || (on as f64 >= MIN_ON && on as u64 <= PERIOD), "on {}", on);
            }
            for (q, [lo, hi]) in s.q_set.iter().zip(LIMITS) {
                prop_assert!(*q >= lo && *q <= hi, "q_set {} outside [{}, {}]", q, lo, hi);
            }
            prop_assert!(s.qd_ff.iter().all(|x| x.is_finite()));
            prop_assert!(s.prismatic.iter().chain(&s.gripper).all(|&f| f <= 1));
            prop_assert!(v.safe <= 1 && s.hold <= 1);
            prop_assert_eq!(v.safe, s.hold);
            prop_assert_eq!(v.safe == 0, a.state() == State::Running);
            if v.safe == 1 {
                prop_assert_eq!(v.on_ns, [0; 8]);
                prop_assert_eq!(s.qd_ff, [0.0; 6]);
                if !repeat {
                    owed = [0.0; 8];
                }
            } else if !repeat {
                // Running only on a fresh, active, applied command.
                let (t, active, n) = applied.expect("running without a command");
                prop_assert!(active);
                prop_assert!(tick - t.min(tick) <= W, "command of tick {} drives tick {}", t, tick);
                prop_assert!(since_applied <= W);
                for i in 0..8 {
                    owed[i] += n[i].min(MAX[i]) * PERIOD as f64 * 1e-9
                        - v.on_ns[i] as f64 * 1e-9 * MAX[i];
                    prop_assert!(owed[i].abs() <= MIN_ON * 1e-9 * MAX[i] * (1.0 + 1e-9),
                        "nozzle {}: {} N s owed", i, owed[i]);
                }
            }
            if !repeat {
                since_applied += 1;
            }
        }
        let c = a.counters();
        prop_assert!(c.safe_entries >= c.watchdog_trips);
    }
}

// ---------------------------------------------------------------- cost

#[test]
fn a_cycle_is_fast_and_does_not_allocate() {
    for m in [Modulation::Pwm, Modulation::Pwpf] {
        let mut a = running(m);
        let cmds: Vec<SupervisorCommand> = (0..1000u64)
            .map(|k| {
                let x = (k as f64 * 0.01).sin() * 0.5 + 0.5;
                command(
                    0,
                    std::array::from_fn(|i| x * MAX[i] * (i as f64 + 1.0) / 8.0),
                )
            })
            .collect();
        let n = 200_000u64;
        let before = allocations();
        let t0 = std::time::Instant::now();
        let mut sum = 0u64;
        for k in 0..n {
            let tick = k + 2;
            let mut c = cmds[(k % 1000) as usize];
            c.stamp = stamp(tick);
            a.on_command(&c, tick);
            let (v, _) = a.cycle(stamp(tick));
            sum += v.on_ns[3] as u64;
        }
        let per = t0.elapsed().as_nanos() as f64 / n as f64;
        let allocs = allocations() - before;
        println!("{m:?}: on_command + cycle {per:.0} ns ({sum})");
        assert_eq!(allocs, 0, "{m:?}: {allocs} allocations");
        assert_eq!(a.state(), State::Running);
        // Loose: this also runs unoptimised on a shared 2-core machine.
        assert!(per < 5_000.0, "{m:?}: {per} ns per cycle");
    }
}

/// With real valves (thrust from `open` after the open command to `close` after the close;
/// a valve open across a period boundary is not closed in between), the compensated
/// on-times deliver the demanded impulse: merge the commanded open runs, then each run
/// delivers `length + close - open`.
#[test]
fn valve_delays_are_compensated() {
    for modulation in [Modulation::Pwm, Modulation::Pwpf] {
        let mut cfg = config(modulation);
        cfg.valve_open_ms = 3.0;
        cfg.valve_close_ms = 2.0;
        let mut a = Actuator::new(&cfg, PERIOD, MAX, LIMITS);
        let (open, close) = (3.0e6, 2.0e6);
        for level in [0.05, 0.15, 0.4, 0.8, 0.97] {
            let n = 3000u64;
            let mut delivered = [0.0f64; 8];
            let mut run: [Option<(f64, f64)>; 8] = [None; 8];
            let mut running = 0u64;
            for tick in 0..n {
                let mut c = SupervisorCommand {
                    active: 1,
                    ..SupervisorCommand::default()
                };
                c.stamp.tick = tick;
                for (n, m) in c.nozzle_n.iter_mut().zip(MAX) {
                    *n = level * m;
                }
                a.on_command(&c, tick);
                let (v, _) = a.cycle(Stamp {
                    tick,
                    ..Stamp::default()
                });
                running += u64::from(v.safe == 0);
                let t0 = tick as f64 * PERIOD as f64;
                for k in 0..8 {
                    let on = v.on_ns[k] as f64;
                    // Close the previous run unless this period continues it from its start.
                    if let Some((s, e)) = run[k] {
                        if !(on > 0.0 && (e - t0).abs() < 1.0) {
                            delivered[k] += ((e - s) + close - open).max(0.0);
                            run[k] = None;
                        }
                    }
                    if on > 0.0 {
                        run[k] = Some(match run[k] {
                            Some((s, _)) => (s, t0 + on),
                            None => (t0, t0 + on),
                        });
                    }
                }
            }
            for k in 0..8 {
                if let Some((s, e)) = run[k] {
                    delivered[k] += ((e - s) + close - open).max(0.0);
                }
                // The first commands only start the stream (see RESUME_COMMANDS).
                let want = level * (running * PERIOD) as f64;
                let err = (delivered[k] - want).abs();
                assert!(
                    err <= 2.0 * MIN_ON + open,
                    "{modulation:?} level {level} nozzle {k}: delivered {delivered:?} vs {want} (error {err} ns)"
                );
            }
        }
    }
}
