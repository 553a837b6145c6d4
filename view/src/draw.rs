//! Everything the view logs to Rerun, whatever the source (a plan's folder, a run's
//! MCAP, the live rig): one method per kind of sample, each at its tick and simulated
//! time.
//!
//! Entities (in the granite's frame F, metres; the 2-D view shows `world/**`):
//! - `world/granite`: the granite's outline (static);
//! - `world/units/<body>`: each body's outline at its true pose (`base`, `A1`..`B3`,
//!   `MS`, `AS`, `W1`..), `world/slots`: the tables' slots, `world/grippers`: the
//!   gripper points P and Q with their jaws' direction;
//! - `world/truth/<RS|MS|AS>`: each system's centre of mass, `world/estimate/<system>`
//!   the estimator's (magenta) with its 3-sigma ellipse (`.../sigma`) and heading;
//! - `world/nozzles/n1`..`n8`: an arrow along the push while the nozzle thrusts
//!   (cleared when it does not), 0.15 m long at full thrust;
//! - `world/bulbs/true` where the bulbs are, `world/bulbs/seen` where the PSD saw them,
//!   `world/bulbs/lost` (red) the ones it did not see;
//! - `world/paths/<system>`: the centre-of-mass paths (decimated);
//! - `poses/<body>`: `[x, y, theta]` of the ground truth as 64-bit scalars (exact);
//! - `plots/rates/<system>/<vx|vy|omega>` the true rates (mm/s, deg/s),
//!   `plots/estimate/<system>/...` the estimator's, `plots/strategy/<system>/...` the
//!   strategy's rates at the end of each PDK/PDR step (points);
//! - `plots/valves/duty` (share of the eight valves' time open, 0..1; a plan: each
//!   nozzle's thrust over its maximum, averaged),
//!   `plots/valves/dead_man`, `plots/hold` (1 while the supervisor holds);
//! - `plots/latency/end_to_end_us` (the plant's wait for the tick's valve command),
//!   `plots/latency/<process>_us` (each process's work per cycle);
//! - `supervisor`: the step log and the supervisor's state changes as text.

use std::collections::VecDeque;

use anyhow::Result;
use float_shared::wire::{
    Bulbs, Estimate, PlantTick, RunState, StepLog, SupervisorStatus, TickRecord, Truth,
};
use glam::DVec2;
use rerun::{
    Arrows2D, Clear, Color, Ellipses2D, LineStrips2D, Points2D, RecordingStream, Scalars,
    SeriesLines, SeriesPoints, TextLog,
};

use crate::scene::{Pose, Scene, SYSTEMS};

/// Timeline of the hardware tick (a plan: the output sample's index).
pub const TICK: &str = "tick";
/// Timeline of the simulated time (s).
pub const SIM_TIME: &str = "sim_time";

/// A centre-of-mass path kept at most this long (points): older halves are thinned.
const TRAIL_MAX: usize = 1024;
/// A path point every this many ticks; the path is logged as often.
const TRAIL_EVERY: u64 = 10;
/// Ticks of true poses kept for the samples that come after a later truth.
const HISTORY: usize = 256;
/// Arrow length of a nozzle at its full thrust (m).
const ARROW_FULL_M: f64 = 0.15;

fn c(v: DVec2) -> [f32; 2] {
    [v.x as f32, v.y as f32]
}

fn closed(vs: impl IntoIterator<Item = DVec2>) -> Vec<[f32; 2]> {
    let mut v: Vec<[f32; 2]> = vs.into_iter().map(c).collect();
    if let Some(&first) = v.first() {
        v.push(first);
    }
    v
}

/// A rate as plotted: `vx`, `vy` (k = 0, 1) in mm/s, `omega` (k = 2) in deg/s.
fn plot_rate(k: usize, v: f64) -> f64 {
    if k == 2 {
        v.to_degrees()
    } else {
        v * 1e3
    }
}

/// The colour of a body by kind.
fn body_colour(name: &str) -> Color {
    match name {
        "base" => Color::from_rgb(90, 160, 230),
        n if n.starts_with('A') && n.len() == 2 => Color::from_rgb(120, 190, 240),
        n if n.starts_with('B') && n.len() == 2 => Color::from_rgb(120, 190, 240),
        "MS" | "AS" => Color::from_rgb(190, 150, 100),
        _ => Color::from_rgb(250, 170, 60),
    }
}

/// The estimator's colour.
const ESTIMATE: Color = Color(rerun::datatypes::Rgba32(0xE63CDCFF));

/// A decimated centre-of-mass path.
#[derive(Default)]
struct Trail(Vec<[f32; 2]>);

impl Trail {
    fn push(&mut self, p: [f32; 2]) {
        if self.0.len() >= TRAIL_MAX {
            // Keep every other point of the older half: the path stays bounded, its
            // recent part dense.
            let half = self.0.len() / 2;
            let old: Vec<[f32; 2]> = self.0[..half].iter().step_by(2).copied().collect();
            self.0.splice(..half, old);
        }
        self.0.push(p);
    }
}

/// The logger of one recording.
pub struct Drawer {
    rec: RecordingStream,
    scene: Scene,
    trails: [Trail; 3],
    /// The true pose of each body (indexed as `scene.bodies`) at each of the last
    /// [`HISTORY`] ticks, the latest last: the samples of a tick that come after later
    /// truths (a live batch, a run's file order) are drawn at their own.
    history: VecDeque<(u64, Vec<Option<Pose>>)>,
    /// The control period (s), once known: the simulated time of a timing record.
    period_s: Option<f64>,
    /// The supervisor's last state and step (its changes are logged as text).
    last_state: Option<(u8, u32)>,
}

impl Drawer {
    /// A drawer of `scene` into `rec`; logs the static parts (granite, series styles,
    /// the layout).
    pub fn new(rec: RecordingStream, scene: Scene) -> Result<Self> {
        let d = Self {
            rec,
            scene,
            trails: Default::default(),
            history: VecDeque::with_capacity(HISTORY),
            period_s: None,
            last_state: None,
        };
        d.statics()?;
        Ok(d)
    }

    /// The body names, in the order of the plant's truth.
    pub fn body_names(&self) -> &[String] {
        &self.scene.bodies
    }

    /// The recording.
    pub fn stream(&self) -> &RecordingStream {
        &self.rec
    }

    fn statics(&self) -> Result<()> {
        let r = &self.rec;
        r.log_static(
            "world/granite",
            &LineStrips2D::new([closed(self.scene.granite.iter().copied())])
                .with_colors([Color::from_rgb(150, 150, 150)])
                .with_radii([0.004]),
        )?;
        for (s, sys) in SYSTEMS.iter().enumerate() {
            for (k, comp) in ["vx", "vy", "omega"].iter().enumerate() {
                let unit = if k == 2 { "deg/s" } else { "mm/s" };
                r.log_static(
                    format!("plots/rates/{sys}/{comp}"),
                    &SeriesLines::new()
                        .with_names([format!("{sys} {comp} [{unit}] (true)")])
                        .with_widths([2.0]),
                )?;
                r.log_static(
                    format!("plots/estimate/{sys}/{comp}"),
                    &SeriesLines::new()
                        .with_names([format!("{sys} {comp} [{unit}] (estimate)")])
                        .with_widths([0.75]),
                )?;
                if s > 0 {
                    r.log_static(
                        format!("plots/strategy/{sys}/{comp}"),
                        &SeriesPoints::new()
                            .with_names([format!("{sys} {comp} [{unit}] (strategy)")])
                            .with_marker_sizes([6.0]),
                    )?;
                }
            }
        }
        for body in &self.scene.bodies {
            r.log_static(
                format!("poses/{body}"),
                &SeriesLines::new().with_names([
                    format!("{body} x [m]"),
                    format!("{body} y [m]"),
                    format!("{body} theta [rad]"),
                ]),
            )?;
        }
        r.log_static(
            "plots/valves/duty",
            &SeriesLines::new().with_names(["valve duty (share of 8 valves open)"]),
        )?;
        r.log_static(
            "plots/valves/dead_man",
            &SeriesLines::new().with_names(["dead-man (valves closed, joints held)"]),
        )?;
        r.log_static(
            "plots/hold",
            &SeriesLines::new().with_names(["supervisor holding"]),
        )?;
        self.layout()?;
        Ok(())
    }

    /// The viewer's layout: the granite, the rates, valves and holds, latency, and the
    /// step log.
    fn layout(&self) -> Result<()> {
        use rerun::blueprint::components::{PanelState, PlayState};
        use rerun::blueprint::{
            Blueprint, BlueprintActivation, BlueprintPanel, Horizontal, SelectionPanel,
            Spatial2DView, TextLogView, TimePanel, TimeSeriesView, Vertical,
        };
        let bp = Blueprint::new(Horizontal::new([
            Vertical::new([
                Spatial2DView::new("granite").with_origin("/world").into(),
                TextLogView::new("supervisor")
                    .with_origin("/supervisor")
                    .into(),
            ])
            .with_row_shares([4.0, 1.0])
            .into(),
            Vertical::new([
                TimeSeriesView::new("RS rates (true, estimate)")
                    .with_contents(["/plots/rates/RS/**", "/plots/estimate/RS/**"])
                    .into(),
                TimeSeriesView::new("MS, AS rates (true, estimate, strategy)")
                    .with_contents([
                        "/plots/rates/MS/**",
                        "/plots/rates/AS/**",
                        "/plots/estimate/MS/**",
                        "/plots/estimate/AS/**",
                        "/plots/strategy/**",
                    ])
                    .into(),
                TimeSeriesView::new("valves and holds")
                    .with_contents(["/plots/valves/**", "/plots/hold"])
                    .into(),
                TimeSeriesView::new("latency per tick")
                    .with_origin("/plots/latency")
                    .into(),
            ])
            .into(),
        ]))
        .with_auto_views(false)
        // Opened on the latest frame, on the simulated time; the side panels folded.
        .with_time_panel(
            TimePanel::new()
                .with_timeline(SIM_TIME)
                .with_play_state(PlayState::Following),
        )
        .with_blueprint_panel(BlueprintPanel::from_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::from_state(PanelState::Collapsed));
        bp.send(
            &self.rec,
            BlueprintActivation {
                make_active: true,
                make_default: true,
            },
        )?;
        Ok(())
    }

    fn at(&mut self, tick: u64, t: f64) {
        self.rec.set_time_sequence(TICK, tick as i64);
        self.rec.set_duration_secs(SIM_TIME, t);
    }

    /// At `tick`, its simulated time from the control period (a sample's own stamp is
    /// the host's clock in realtime); off the `sim_time` timeline while the period is
    /// not yet known.
    fn at_tick(&mut self, tick: u64) {
        self.rec.set_time_sequence(TICK, tick as i64);
        match self.period_s {
            Some(p) => self.rec.set_duration_secs(SIM_TIME, tick as f64 * p),
            None => self.rec.disable_timeline(SIM_TIME),
        }
    }

    /// The ground truth of one tick: `bodies` as in `bodies.csv` (`[mass, inertia, x, y,
    /// theta, vx, vy, omega]`, in the order of the scene's names), `systems` RS, MS, AS.
    pub fn truth(
        &mut self,
        tick: u64,
        t: f64,
        bodies: &[[f64; 8]],
        systems: &[[f64; 8]; 3],
    ) -> Result<()> {
        if tick > 0 && t > 0.0 {
            self.period_s = Some(t / tick as f64);
        }
        self.at(tick, t);
        // A body a tick does not give keeps its last pose.
        let mut poses = match self.history.back() {
            Some((_, p)) => p.clone(),
            None => vec![None; self.scene.bodies.len()],
        };
        for (i, b) in bodies.iter().enumerate().take(self.scene.bodies.len()) {
            let name = &self.scene.bodies[i];
            let pose = Pose {
                c: DVec2::new(b[2], b[3]),
                theta: b[4],
            };
            poses[i] = Some(pose);
            if let Some(outline) = self.scene.outlines.get(name) {
                self.rec.log(
                    format!("world/units/{name}"),
                    &LineStrips2D::new([closed(outline.iter().map(|v| pose.place(*v)))])
                        .with_colors([body_colour(name)])
                        .with_radii([0.002]),
                )?;
            }
            self.rec
                .log(format!("poses/{name}"), &Scalars::new([b[2], b[3], b[4]]))?;
        }
        if self.history.len() == HISTORY {
            self.history.pop_front();
        }
        self.history.push_back((tick, poses));
        // Slots move with their tables.
        let slots: Vec<([f32; 2], String)> = self
            .scene
            .slots
            .iter()
            .filter_map(|s| {
                let p = self.pose(&s.table, tick)?;
                Some((c(p.place(s.at)), format!("{}:{}", s.table, s.name)))
            })
            .collect();
        if !slots.is_empty() {
            self.rec.log(
                "world/slots",
                &Points2D::new(slots.iter().map(|s| s.0))
                    .with_labels(slots.iter().map(|s| s.1.clone()))
                    .with_show_labels(false)
                    .with_radii([0.004])
                    .with_colors([Color::from_rgb(200, 200, 120)]),
            )?;
        }
        // The grippers: their points and jaws.
        let mut points = Vec::new();
        let mut jaws = Vec::new();
        for g in &self.scene.grippers {
            if let Some(p) = self.pose(&g.link, tick) {
                let at = p.place(g.at);
                points.push(c(at));
                jaws.push(vec![c(at), c(at + p.turn(g.dir) * 0.03)]);
            }
        }
        if !points.is_empty() {
            self.rec.log(
                "world/grippers",
                &Points2D::new(points)
                    .with_labels(self.scene.grippers.iter().map(|g| g.name))
                    .with_radii([0.005])
                    .with_colors([Color::from_rgb(120, 190, 240)]),
            )?;
            self.rec.log(
                "world/grippers/jaws",
                &LineStrips2D::new(jaws)
                    .with_radii([0.003])
                    .with_colors([Color::from_rgb(120, 190, 240)]),
            )?;
        }
        // Where the bulbs truly are.
        let bulbs: Vec<[f32; 2]> = self.true_bulbs(tick).into_iter().flatten().map(c).collect();
        if !bulbs.is_empty() {
            self.rec.log(
                "world/bulbs/true",
                &Points2D::new(bulbs)
                    .with_radii([0.006])
                    .with_colors([Color::from_rgb(255, 255, 255)]),
            )?;
        }
        for (s, sys) in SYSTEMS.iter().enumerate() {
            let v = &systems[s];
            let p = [v[2] as f32, v[3] as f32];
            self.rec.log(
                format!("world/truth/{sys}"),
                &Points2D::new([p])
                    .with_labels([*sys])
                    .with_radii([0.01])
                    .with_colors([Color::from_rgb(240, 240, 240)]),
            )?;
            for (k, comp) in ["vx", "vy", "omega"].iter().enumerate() {
                let x = plot_rate(k, v[5 + k]);
                self.rec
                    .log(format!("plots/rates/{sys}/{comp}"), &Scalars::new([x]))?;
            }
            if tick.is_multiple_of(TRAIL_EVERY) {
                self.trails[s].push(p);
                self.rec.log(
                    format!("world/paths/{sys}"),
                    &LineStrips2D::new([self.trails[s].0.clone()])
                        .with_radii([0.0015])
                        .with_colors([Color::from_rgb(160, 220, 160)]),
                )?;
            }
        }
        Ok(())
    }

    /// A truth sample of the plant.
    pub fn truth_msg(&mut self, m: &Truth) -> Result<()> {
        let n = (m.n as usize).min(m.bodies.len());
        self.truth(m.stamp.tick, m.t_s, &m.bodies[..n], &m.systems)
    }

    /// The true pose of `body` at `tick` (the latest one if that tick's truth is not
    /// kept).
    fn pose(&self, body: &str, tick: u64) -> Option<Pose> {
        let i = self.scene.bodies.iter().position(|b| b == body)?;
        let (_, poses) = self
            .history
            .iter()
            .rev()
            .find(|(t, _)| *t == tick)
            .or(self.history.back())?;
        poses[i]
    }

    /// The bulbs' true positions at `tick`, in the PSD frame's order.
    fn true_bulbs(&self, tick: u64) -> Vec<Option<DVec2>> {
        self.scene
            .bulbs
            .iter()
            .map(|b| self.pose(&b.body, tick).map(|p| p.place(b.at)))
            .collect()
    }

    /// The duty of ideal valves giving `thrust` (each nozzle's thrust over its maximum,
    /// averaged over the eight): a plan's, which has no valves.
    pub fn ideal_duty(&self, thrust: &[f64; 8]) -> f64 {
        self.scene
            .nozzles
            .iter()
            .zip(thrust)
            .filter(|(n, _)| n.max_n > 0.0)
            .map(|(n, f)| (f / n.max_n).clamp(0.0, 1.0) / 8.0)
            .sum()
    }

    /// Each nozzle's thrust over the tick (N, `n1..n8`): an arrow on each that thrusts,
    /// from its place on the base at the tick's true pose; and the valves' `duty` (the
    /// share of the eight valves' time open).
    pub fn nozzles(&mut self, tick: u64, t: f64, thrust: &[f64; 8], duty: f64) -> Result<()> {
        self.at(tick, t);
        let base = self.pose("base", tick);
        for (i, (n, f)) in self.scene.nozzles.iter().zip(thrust).enumerate() {
            let path = format!("world/nozzles/n{}", i + 1);
            match base {
                Some(p) if *f > 0.0 => self.rec.log(
                    path,
                    &Arrows2D::from_vectors([c(p.turn(n.dir)
                        * (f / n.max_n.max(1e-9))
                        * ARROW_FULL_M)])
                    .with_origins([c(p.place(n.at))])
                    .with_labels([format!("n{}", i + 1)])
                    .with_radii([0.003])
                    .with_colors([Color::from_rgb(255, 90, 40)]),
                )?,
                _ => self.rec.log(path, &Clear::flat())?,
            }
        }
        self.rec.log("plots/valves/duty", &Scalars::new([duty]))?;
        Ok(())
    }

    /// What the plant applied over a tick: the nozzles, the valves' time open, the
    /// dead-man.
    pub fn plant_tick(&mut self, m: &PlantTick) -> Result<()> {
        let duty = match self.period_s {
            Some(p) if p > 0.0 => m.valves_open_s / (8.0 * p),
            _ => 0.0,
        };
        self.nozzles(m.stamp.tick, m.t_s, &m.nozzle_n, duty)?;
        let dead_man = f64::from(u8::from(m.fresh == 0));
        self.rec
            .log("plots/valves/dead_man", &Scalars::new([dead_man]))?;
        Ok(())
    }

    /// The estimator's output: each valid system's centre of mass, heading and 3-sigma
    /// ellipse, and its rates.
    pub fn estimate(&mut self, m: &Estimate) -> Result<()> {
        self.at_tick(m.stamp.tick);
        for (s, sys) in SYSTEMS.iter().enumerate() {
            let path = format!("world/estimate/{sys}");
            if m.valid & (1 << s) == 0 {
                self.rec.log(path, &Clear::recursive())?;
                continue;
            }
            let [x, y, th] = m.x[s];
            let p = DVec2::new(x, y);
            self.rec.log(
                path.as_str(),
                &Points2D::new([c(p)])
                    .with_radii([0.008])
                    .with_colors([ESTIMATE]),
            )?;
            let sx = m.var[s][0].max(0.0).sqrt();
            let sy = m.var[s][1].max(0.0).sqrt();
            self.rec.log(
                format!("{path}/sigma"),
                &Ellipses2D::from_centers_and_half_sizes(
                    [c(p)],
                    [[3.0 * sx as f32, 3.0 * sy as f32]],
                )
                .with_colors([ESTIMATE]),
            )?;
            self.rec.log(
                format!("{path}/heading"),
                &LineStrips2D::new([[c(p), c(p + DVec2::from_angle(th) * 0.08)]])
                    .with_colors([ESTIMATE])
                    .with_radii([0.002]),
            )?;
            for (k, comp) in ["vx", "vy", "omega"].iter().enumerate() {
                let v = plot_rate(k, m.xd[s][k]);
                self.rec
                    .log(format!("plots/estimate/{sys}/{comp}"), &Scalars::new([v]))?;
            }
        }
        Ok(())
    }

    /// The PSD acquisition's bulbs: where it saw each, and the lost ones marked at their
    /// true place.
    pub fn bulbs(&mut self, m: &Bulbs) -> Result<()> {
        self.at_tick(m.stamp.tick);
        let truth = self.true_bulbs(m.stamp.tick);
        let mut seen = Vec::new();
        let mut lost = Vec::new();
        for (i, at) in truth.iter().enumerate() {
            if m.valid & (1 << i) != 0 {
                seen.push([m.pos[i][0] as f32, m.pos[i][1] as f32]);
            } else if let Some(p) = at {
                lost.push(c(*p));
            }
        }
        self.rec.log(
            "world/bulbs/seen",
            &Points2D::new(seen)
                .with_radii([0.005])
                .with_colors([Color::from_rgb(80, 230, 80)]),
        )?;
        if lost.is_empty() {
            self.rec.log("world/bulbs/lost", &Clear::flat())?;
        } else {
            let n = lost.len();
            self.rec.log(
                "world/bulbs/lost",
                &Points2D::new(lost)
                    .with_radii([0.012])
                    .with_labels(vec!["lost"; n])
                    .with_colors([Color::from_rgb(255, 40, 40)]),
            )?;
        }
        Ok(())
    }

    /// One event of the step log (a step's start or end, a docking, ...); `t` its time.
    /// At a PDK/PDR step's end, the strategy's rates for that step.
    pub fn step_event(
        &mut self,
        tick: u64,
        t: f64,
        step: usize,
        primitive: &str,
        event: &str,
    ) -> Result<()> {
        self.at(tick, t);
        self.rec.log(
            "supervisor",
            &TextLog::new(format!("step {} {primitive}: {event}", step + 1))
                .with_level(rerun::TextLogLevel::INFO),
        )?;
        if event == "end" {
            for w in self.scene.wanted.iter().filter(|w| w.step == step) {
                let sys = SYSTEMS[w.system];
                for (k, comp) in ["vx", "vy", "omega"].iter().enumerate() {
                    let v = plot_rate(k, w.rates[k]);
                    self.rec
                        .log(format!("plots/strategy/{sys}/{comp}"), &Scalars::new([v]))?;
                }
            }
        }
        Ok(())
    }

    /// A sample of the supervisor's step log.
    pub fn step_log(&mut self, m: &StepLog) -> Result<()> {
        let prim = m.primitive_name().unwrap_or("?");
        let ev = float_shared::wire::msg(&m.event);
        self.step_event(m.stamp.tick, m.t_s, m.step as usize, prim, &ev)
    }

    /// The supervisor's status: its hold as a series, its changes of state as text.
    pub fn status(&mut self, m: &SupervisorStatus) -> Result<()> {
        self.at_tick(m.stamp.tick);
        let hold = f64::from(u8::from(m.state == RunState::Holding as u8));
        self.rec.log("plots/hold", &Scalars::new([hold]))?;
        if self.last_state != Some((m.state, m.step)) {
            self.last_state = Some((m.state, m.step));
            let state = m
                .run_state()
                .map(|s| format!("{s:?}").to_lowercase())
                .unwrap_or_else(|_| "unknown".into());
            let level = match m.run_state() {
                Ok(RunState::Running) | Ok(RunState::Done) => rerun::TextLogLevel::INFO,
                Ok(RunState::Holding) => rerun::TextLogLevel::WARN,
                _ => rerun::TextLogLevel::ERROR,
            };
            let msg = float_shared::wire::msg(&m.msg);
            self.rec.log(
                "supervisor/state",
                &TextLog::new(format!("step {}/{}: {state} {msg}", m.step + 1, m.n_steps))
                    .with_level(level),
            )?;
        }
        Ok(())
    }

    /// One process's timing record: its work per cycle and, for the plant, the tick's
    /// end to end (the wait from the tick's start to its valve command).
    pub fn timing(&mut self, process: &str, m: &TickRecord) -> Result<()> {
        self.at_tick(m.tick);
        self.rec.log(
            format!("plots/latency/{process}_us"),
            &Scalars::new([m.compute_ns as f64 * 1e-3]),
        )?;
        if process == "plant" && m.recv_ns > m.start_ns {
            self.rec.log(
                "plots/latency/end_to_end_us",
                &Scalars::new([(m.recv_ns - m.start_ns) as f64 * 1e-3]),
            )?;
        }
        Ok(())
    }
}
