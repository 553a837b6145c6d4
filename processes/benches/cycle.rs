//! Criterion benchmarks of the per-cycle compute of every process of the rig, on the real
//! data of a closed-loop run, and of one whole cycle.
//!
//! The set-up runs the L assembly closed loop in process through every stage's step
//! (`tests/common/closed_loop.rs`: plant simulation, PSD acquisition, estimator,
//! supervisor, actuator, in the lockstep order, `config/rig.toml`), and records every tick's inputs and outputs up to the end
//! of the first PDK propulsion. The benchmarked window is that propulsion, from its first
//! tracking tick to the tick before the docking arm is lowered: the supervisor tracks the
//! planned cubic with feedforward and PD feedback, allocates the nozzles, and re-plans the
//! rest of the propulsion from the estimate once per simulated second while more than 4 s
//! remain; the actuator modulates the valves; the plant fires them.
//!
//! Each process's state evolves tick by tick, so every benchmark replays the window's
//! recorded inputs in order, from the process's state at the window start (a clone, or
//! for the supervisor, which is not `Clone`, a fresh supervisor fed the recorded inputs
//! of every tick before the window); rebuilding the state is not timed. An iteration is
//! one real tick. The supervisor's ticks are split: `typical` (tracking only) and
//! `replan` (the ticks that re-plan, timed one by one); the whole-cycle benchmarks time
//! the typical ticks (the re-planning ticks run untimed between them). The set-up checks
//! that the replays reproduce the recorded run exactly.
//!
//! `cargo bench -p float-processes --bench cycle -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Bencher, Criterion};
use float_plant::PlantSim;
use float_processes::stages::actuator::ActuatorStage;
use float_processes::stages::estimator::{Estimator, EstimatorInputs};
use float_processes::stages::psd::Acquisition;
use float_processes::stages::supervisor::{Supervisor, SupervisorInputs};
use float_shared::rig::RigConfig;
use float_shared::scenario::Scenario;
use float_shared::wire::{
    EncoderFrame, Primitive, PsdFrame, ServoCommand, SupervisorStatus, ValveCommand,
};

#[path = "../tests/common/closed_loop.rs"]
mod closed_loop;
use closed_loop::{frames, Chain, Loop, TickOut};

/// Longest closed-loop run of the set-up (ticks): far more than the first PDK needs.
const MAX_TICKS: usize = 20_000;

/// One tick of the recorded run.
#[derive(Clone, Copy)]
struct Tick {
    psd: PsdFrame,
    enc: EncoderFrame,
    /// The supervisor status and the valve command of the tick before (estimator inputs).
    status_in: Option<SupervisorStatus>,
    valves_in: Option<ValveCommand>,
    out: TickOut,
    /// RK4 steps per physics step the plant used in this tick.
    n_int: usize,
    /// The supervisor re-planned after this tick's command.
    replanned: bool,
}

impl Tick {
    fn outputs(&self) -> (ValveCommand, ServoCommand) {
        (self.out.valves, self.out.servos)
    }
}

/// The recorded run and the states at the window start.
struct Setup {
    sc: Scenario,
    rig: RigConfig,
    ticks: Vec<Tick>,
    /// The window `[a, b)` of tick indices.
    a: usize,
    b: usize,
    /// Per window tick: the supervisor re-plans in it.
    replan: Vec<bool>,
    sim: PlantSim,
    acq: Acquisition,
    est: Estimator,
    act: ActuatorStage,
}

impl Setup {
    fn new() -> Self {
        let sc = Scenario::default_l_assembly().expect("default scenario");
        let rig =
            RigConfig::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rig.toml"))
                .expect("config/rig.toml");
        let mut sim = PlantSim::new(&sc, &rig).expect("plant");
        let mut ch = Chain::new(&sc, &rig).expect("processes");
        let mut ticks = Vec::new();
        let mut snaps = Vec::new();
        let mut sup_ns = Vec::new();
        let mut b = None;
        while ticks.len() < MAX_TICKS && !ch.sup.finished() {
            // The window starts at the first tracking tick of the first PDK: the tick
            // after the one that planned the step (progress 0).
            let planned = ticks.last().is_some_and(|t: &Tick| {
                let s = t.out.status;
                s.step_primitive() == Ok(Primitive::Pdk) && s.step <= 1 && s.progress == 0.0
            });
            if planned && snaps.is_empty() {
                snaps.push((
                    ticks.len(),
                    sim.clone(),
                    ch.acq.clone(),
                    ch.est.clone(),
                    ch.act.clone(),
                ));
            }
            let (psd, enc) = frames(&mut sim);
            let (status_in, valves_in) = (ch.last_status, ch.last_valves);
            let replans = ch.sup.replans();
            let t0 = Instant::now();
            let out = ch.tick(&psd, &enc);
            // The whole chain's time; the supervisor dominates the re-planning ticks.
            sup_ns.push(t0.elapsed().as_nanos() as u64);
            let replanned = ch.sup.replans() != replans;
            let n_int = sim.integration_substeps();
            sim.step(&out.valves, &out.servos).expect("plant tick");
            ch.sup.take_log();
            ticks.push(Tick {
                psd,
                enc,
                status_in,
                valves_in,
                out,
                n_int,
                replanned,
            });
            // The window ends when the docking arm goes down.
            if !snaps.is_empty() && out.command.prismatic.iter().any(|&p| p != 0) {
                b = Some(ticks.len() - 1);
                break;
            }
        }
        assert!(
            ch.sup.failure().is_none(),
            "closed loop failed: {:?}",
            ch.sup.failure()
        );
        let (a, sim, acq, est, act) = snaps.pop().expect("the run reaches the first PDK");
        let b = b.expect("the first PDK propulsion ends");
        let replan: Vec<bool> = ticks[a..b].iter().map(|t| t.replanned).collect();
        let n_re = replan.iter().filter(|&&r| r).count();
        assert!(n_re > 0, "no re-planning tick in the window");
        let typical_ns: Vec<u64> = (a..b)
            .filter(|&i| !replan[i - a])
            .map(|i| sup_ns[i])
            .collect();
        let typical_us = typical_ns.iter().sum::<u64>() as f64 / typical_ns.len() as f64 * 1e-3;
        let period = rig.period_ns() as f64 * 1e-9;
        let open = ticks[a..b]
            .iter()
            .filter(|t| t.out.valves.on_ns.iter().any(|&o| o > 0))
            .count();
        eprintln!(
            "cycle bench: window = first PDK propulsion, ticks {a}..{b} (t = {:.2} .. {:.2} s, \
             {} ticks, {open} with a valve open), {n_re} re-planning ticks at t = {:.2?} s; \
             the processes in the recording run (one call each): typical {:.2} us (mean), \
             re-planning ticks {:.0?} us; plant RK4 steps per physics step (ticks with 1, 2, 3, 4+): \
             {:?}; {} physics steps per tick",
            a as f64 * period,
            b as f64 * period,
            b - a,
            (a..b)
                .filter(|&i| replan[i - a])
                .map(|i| i as f64 * period)
                .collect::<Vec<_>>(),
            typical_us,
            (a..b)
                .filter(|&i| replan[i - a])
                .map(|i| sup_ns[i] as f64 * 1e-3)
                .collect::<Vec<_>>(),
            (1..=4)
                .map(|m| {
                    ticks[a..b]
                        .iter()
                        .filter(|t| t.n_int == m || (m == 4 && t.n_int > 4))
                        .count()
                })
                .collect::<Vec<_>>(),
            rig.substeps(),
        );
        let s = Setup {
            sc,
            rig,
            ticks,
            a,
            b,
            replan,
            sim,
            acq,
            est,
            act,
        };
        s.check();
        s
    }

    /// A supervisor in the state it had at the window start: a new one fed the recorded
    /// estimates and encoder frames of every tick before it.
    fn supervisor(&self) -> Supervisor {
        let mut sup = Supervisor::new(
            &self.sc,
            &self.rig.supervisor,
            self.rig.hardware.prismatic_s,
        );
        for t in &self.ticks[..self.a] {
            sup.step(sup_inputs(t));
            sup.after_command();
            sup.take_log();
        }
        sup
    }

    fn chain(&self) -> Chain {
        let first = &self.ticks[self.a];
        Chain {
            acq: self.acq.clone(),
            est: self.est.clone(),
            sup: self.supervisor(),
            act: self.act.clone(),
            last_valves: first.valves_in,
            last_status: first.status_in,
        }
    }

    fn closed_loop(&self) -> Loop {
        Loop {
            sim: self.sim.clone(),
            chain: self.chain(),
        }
    }

    fn window(&self) -> &[Tick] {
        &self.ticks[self.a..self.b]
    }

    /// The replays are the recorded run: same estimates, commands and plant output.
    fn check(&self) {
        let mut sup = self.supervisor();
        let mut ch = self.chain();
        let mut lp = self.closed_loop();
        for t in self.window() {
            assert_eq!(
                sup.step(sup_inputs(t)).command,
                t.out.command,
                "supervisor replay"
            );
            sup.after_command();
            sup.take_log();
            assert_eq!(ch.tick(&t.psd, &t.enc), t.out, "processes replay");
            assert_eq!(lp.tick(), (t.psd, t.enc, t.out), "closed-loop replay");
        }
    }
}

/// The supervisor's inputs of a recorded tick.
fn sup_inputs(t: &Tick) -> SupervisorInputs<'_> {
    SupervisorInputs {
        estimate: &t.out.estimate,
        encoders: std::slice::from_ref(&t.enc),
    }
}

/// The estimator's inputs of a recorded tick.
fn est_inputs(t: &Tick) -> EstimatorInputs<'_> {
    EstimatorInputs {
        bulbs: &t.out.bulbs,
        encoders: std::slice::from_ref(&t.enc),
        valves: t.valves_in.as_slice(),
        status: t.status_in.as_slice(),
        membership: &[],
    }
}

/// Times `step` over the window's ticks for which `timed` holds, in order, from a state
/// made by `make` (untimed); the other ticks are stepped untimed, and the state is made
/// again when the window runs out. Consecutive timed ticks are timed as one run.
fn replay<S, O>(
    b: &mut Bencher,
    n: usize,
    timed: &dyn Fn(usize) -> bool,
    make: &dyn Fn() -> S,
    mut step: impl FnMut(&mut S, usize) -> O,
) {
    assert!((0..n).any(timed), "nothing to time");
    b.iter_custom(|iters| {
        let mut total = Duration::ZERO;
        let mut left = iters;
        while left > 0 {
            let mut s = make();
            let mut k = 0;
            while k < n && left > 0 {
                if !timed(k) {
                    black_box(step(&mut s, k));
                    k += 1;
                    continue;
                }
                let t0 = Instant::now();
                while k < n && left > 0 && timed(k) {
                    black_box(step(&mut s, k));
                    k += 1;
                    left -= 1;
                }
                total += t0.elapsed();
            }
        }
        total
    })
}

fn benches(c: &mut Criterion) {
    let s = Setup::new();
    let w = s.window();
    let n = w.len();
    let all = |_: usize| true;
    let typical = |k: usize| !s.replan[k];
    let replan = |k: usize| s.replan[k];

    let mut g = c.benchmark_group("process");
    g.bench_function("psd_convert", |b| {
        replay(b, n, &all, &|| s.acq.clone(), |acq, k| {
            acq.convert(&w[k].psd)
        })
    });
    g.bench_function("estimator_update", |b| {
        replay(b, n, &all, &|| s.est.clone(), |est, k| {
            est.step(est_inputs(&w[k]))
        })
    });
    g.bench_function("supervisor_typical", |b| {
        replay(b, n, &typical, &|| s.supervisor(), |sup, k| {
            let c = sup.step(sup_inputs(&w[k]));
            sup.after_command();
            c
        })
    });
    g.bench_function("supervisor_replan", |b| {
        // The cycle that re-plans: its command, then the re-plan after it (off the
        // latency path in the process, but on the same CPU).
        replay(b, n, &replan, &|| s.supervisor(), |sup, k| {
            let c = sup.step(sup_inputs(&w[k]));
            sup.after_command();
            c
        })
    });
    g.bench_function("actuator_step", |b| {
        replay(b, n, &all, &|| s.act.clone(), |act, k| {
            let t = &w[k];
            act.offer(std::slice::from_ref(&t.out.command), t.enc.stamp.tick);
            act.step(t.enc.stamp)
        })
    });
    g.finish();

    let mut g = c.benchmark_group("whole_cycle");
    // PSD conversion, estimator, supervisor (typical tick) and actuator of one tick, on
    // the recorded frames.
    g.bench_function("processes", |b| {
        replay(b, n, &typical, &|| s.chain(), |ch, k| {
            ch.tick(&w[k].psd, &w[k].enc)
        })
    });
    // The plant's tick alone: its sensor frames and `PlantSim::step` with the recorded
    // commands.
    g.bench_function("plant", |b| {
        replay(b, n, &typical, &|| s.sim.clone(), |sim, k| {
            let (valves, servos) = w[k].outputs();
            black_box(sim.encoder_frame());
            black_box(sim.psd_frame());
            sim.step(&valves, &servos).expect("plant tick")
        })
    });
    // The processes and the plant's tick: the closed loop.
    g.bench_function("processes_and_plant", |b| {
        replay(b, n, &typical, &|| s.closed_loop(), |lp, _| lp.tick())
    });
    g.finish();
}

criterion_group!(cycle, benches);
criterion_main!(cycle);
