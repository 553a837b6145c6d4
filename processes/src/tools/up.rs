//! `float up`: starts the process set (the rig file's `[[process]]` list, or the default
//! set), shows progress, stops it cleanly, writes the run folder and its summary.
//!
//! Order of start (the default set's; a list gives its own): the recorder and the
//! consumers first (actuator, supervisor, estimator, PSD acquisition), each until it
//! reports ready on its health, then the hardware boundary (plant, replay or the user's
//! drivers), so no sample is published before its subscribers exist. Order of
//! stop: the supervisor first (its last command ends the stream: the actuator holds safe
//! at once, and `float up` waits until it reports safe while the hardware still ticks),
//! then the estimator and the PSD acquisition, then the actuator (its last output: valves
//! closed, joints held), the hardware boundary last, as the testbed's hardware stays on
//! while the software stops. A dead child is noticed within 20 ms and named with how it
//! died; its policy restarts it (with `--restarted`), stops the run in that order, or,
//! for an observer (`ignore`), is reported and the run goes on.
//! Every child gets SIGTERM when `float up` dies (PR_SET_PDEATHSIG), so none outlives it.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use crate::say;
use anyhow::{bail, Context};
use float_shared::records::folder;
use float_shared::rig::processes::{self, ProcessEntry, Role};
use float_shared::rig::sys::{self, Signal};
use float_shared::rig::transport::{self, RigNode, Sub};
use float_shared::rig::{Boundary, Policy, RigConfig};
use float_shared::scenario::{Scenario, Step};
use float_shared::wire::{
    self, topics, Health, HealthState, Primitive, RunState, SupervisorStatus,
};

/// Options of `float up`.
#[derive(Debug, Clone)]
pub struct UpOptions {
    /// The run folder; default `runs/<scenario>-<unix time>`.
    pub out: Option<PathBuf>,
    /// Print a progress line at most this often.
    pub progress_every: Duration,
    /// Stop after this much wall time even if the scenario has not ended.
    pub max_wall: Option<Duration>,
    /// Quiet: no progress lines.
    pub quiet: bool,
    /// `--view`: the Rerun view joins the run as an observer (started just before the
    /// boundary, stopped first; its death does not stop the run: policy `ignore`).
    pub view: Option<crate::tools::view::ViewTarget>,
    /// `--host NAME`: a split rig's host (`[bridge.hosts]`): start only the processes
    /// placed on it, in its iceoryx2 domain.
    pub host: Option<String>,
}

impl Default for UpOptions {
    fn default() -> Self {
        Self {
            out: None,
            progress_every: Duration::from_secs(1),
            max_wall: None,
            quiet: false,
            view: None,
            host: None,
        }
    }
}

pub use crate::tools::summary::Outcome;

struct Proc {
    entry: ProcessEntry,
    child: Child,
}

impl Proc {
    fn name(&self) -> &str {
        &self.entry.name
    }
}

fn bin_dir() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the float binary")?;
    Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
}

/// The program of `entry`: a path (relative to the rig file), the rig's own binary beside
/// `float`, or a command found on `PATH`.
fn program(entry: &ProcessEntry, rig: &RigConfig) -> anyhow::Result<PathBuf> {
    let c = entry.command.as_str();
    if c.contains('/') {
        let p = rig.resolve(Path::new(c));
        if !p.is_file() {
            bail!("process {:?}: {} not found", entry.name, p.display());
        }
        return Ok(p);
    }
    let own = bin_dir()?.join(c);
    if own.exists() {
        return Ok(own);
    }
    if entry.health_name().is_some() {
        bail!(
            "{} not found beside float (build the workspace: cargo build --release)",
            own.display()
        );
    }
    std::env::var_os("PATH")
        .iter()
        .flat_map(std::env::split_paths)
        .map(|d| d.join(c))
        .find(|p| p.is_file())
        .ok_or_else(|| {
            anyhow::anyhow!(
                "process {:?}: {c:?} is not beside float nor on PATH",
                entry.name
            )
        })
}

fn spawn(
    entry: &ProcessEntry,
    rig: &RigConfig,
    rig_abs: &Path,
    dir: &Path,
    restarted: bool,
) -> anyhow::Result<Proc> {
    let path = program(entry, rig)?;
    // A restarted process appends to its log; a first start begins it.
    let path_log = dir.join(format!("{}.log", entry.name));
    let log = std::fs::OpenOptions::new()
        .create(true)
        .write(true)
        .append(restarted)
        .truncate(!restarted)
        .open(&path_log)?;
    let err = log.try_clone()?;
    let mut cmd = Command::new(&path);
    cmd.args(entry.expand_args(&rig_abs.to_string_lossy(), &dir.to_string_lossy()));
    // Its own process group: a Ctrl-C at the terminal reaches float up only, which then
    // stops the processes in order (the actuation last).
    std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
    // Every child, the rig's own or a driver of the user's, gets SIGTERM if float up dies.
    // SAFETY: the hook makes only async-signal-safe calls (prctl, getppid).
    unsafe {
        std::os::unix::process::CommandExt::pre_exec(&mut cmd, sys::child_dies_with_parent);
    }
    if restarted {
        cmd.arg("--restarted");
    }
    // The host it runs on (a split rig's: the rig's own processes take its domain) and
    // its name in the list (a bridge publishes its health under it).
    match &rig.host {
        Some(h) => cmd.env("FLOAT_HOST", h),
        None => cmd.env_remove("FLOAT_HOST"),
    };
    cmd.env("FLOAT_PROCESS", &entry.name);
    let child = cmd
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(err)
        .spawn()
        .with_context(|| format!("starting {}", path.display()))?;
    Ok(Proc {
        entry: entry.clone(),
        child,
    })
}

/// The last `n` lines of a process's log, indented, for the message of its death.
fn log_tail(dir: &Path, name: &str, n: usize) -> String {
    let text = std::fs::read(dir.join(format!("{name}.log"))).unwrap_or_default();
    let text = String::from_utf8_lossy(&text);
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..]
        .iter()
        .map(|l| format!("  {name}| {}\n", l.chars().take(300).collect::<String>()))
        .collect()
}

fn describe(st: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (st.code(), st.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "unknown".into(),
    }
}

fn stop(p: &mut Proc, grace: Duration) -> String {
    if let Ok(Some(st)) = p.child.try_wait() {
        return describe(st);
    }
    // The child's whole group: a driver behind a wrapper script stops too.
    sys::signal_group(p.child.id(), Signal::Term);
    let t = Instant::now();
    while t.elapsed() < grace {
        if let Ok(Some(st)) = p.child.try_wait() {
            return describe(st);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    sys::signal_group(p.child.id(), Signal::Kill);
    let _ = p.child.kill();
    p.child
        .wait()
        .map(describe)
        .unwrap_or_else(|e| e.to_string())
        + " (after SIGKILL)"
}

/// Why a rig cannot run: each names the file and the field or step.
#[derive(Debug, thiserror::Error)]
pub enum CheckError {
    /// The rig file.
    #[error(transparent)]
    Config(#[from] float_shared::rig::ConfigError),
    /// The scenario file.
    #[error(transparent)]
    Scenario(#[from] float_shared::scenario::ScenarioError),
    /// Another file the rig names, or what the closed loop cannot execute.
    #[error("{file}: {msg}")]
    Other {
        /// The file.
        file: String,
        /// The field or step, and what is wrong.
        msg: String,
    },
}

/// Checks a rig config and everything it names, without starting anything: the rig and
/// scenario files, the calibration or replay log, and the scenario's whole plan (as
/// `float plan` runs it), so what cannot run is refused before any process starts.
pub fn check(rig_path: &Path) -> Result<(RigConfig, Scenario), CheckError> {
    check_on(rig_path, None)
}

/// [`check`] for the processes of `host` of a split rig (`None`: the whole rig on this
/// host): the rig seen from there ([`RigConfig::on_host`]).
pub fn check_on(rig_path: &Path, host: Option<&str>) -> Result<(RigConfig, Scenario), CheckError> {
    let file = rig_path.display().to_string();
    let other = |msg: String| CheckError::Other {
        file: file.clone(),
        msg,
    };
    let mut rig = RigConfig::from_file(rig_path)?;
    if let Some(h) = host {
        rig.on_host(h).map_err(|m| other(format!("--host: {m}")))?;
    }
    let sc_path = rig.resolve(&rig.scenario);
    let sc = Scenario::from_file(&sc_path)?;
    let cal = rig.resolve(&rig.psd.calibration);
    if matches!(rig.boundary, Boundary::Plant) {
        crate::tools::calibrate::read(&cal).map_err(|e| other(format!("psd.calibration: {e}")))?;
    }
    if let Boundary::Replay { log } = &rig.boundary {
        let p = rig.resolve(log);
        float_shared::boundary::read(&p)
            .map_err(|e| other(format!("boundary.log: {}: {e}", p.display())))?;
    }
    let here = rig.processes_here();
    for (i, e) in rig.process_list().iter().enumerate() {
        if !here.contains(e) {
            continue;
        }
        program(e, &rig).map_err(|e| {
            other(if rig.process.is_empty() {
                e.to_string()
            } else {
                format!("process[{i}].command: {e}")
            })
        })?;
    }
    if sc.model.workpieces.len() > wire::MAX_PARTS {
        return Err(other(format!(
            "the wire format carries at most {} workpieces",
            wire::MAX_PARTS
        )));
    }
    let sc_file = sc_path.display().to_string();
    for (i, st) in sc.steps.iter().enumerate() {
        if matches!(st, Step::D { .. } | Step::K {} | Step::R {}) {
            return Err(CheckError::Other {
                file: sc_file,
                msg: format!(
                    "step {i} ({}): the supervisor runs S, P, PDK, PDR and wait steps closed \
                     loop; a plain D, K or R step is planner-only (use PDK or PDR)",
                    st.name()
                ),
            });
        }
    }
    // The whole plan, as `float plan` makes it: an impossible sequence is refused here,
    // not after the robot has moved.
    float_shared::plan::run(&sc, &mut |_| {}).map_err(|e| CheckError::Other {
        file: sc_file,
        msg: e.to_string(),
    })?;
    Ok((rig, sc))
}

struct Watch {
    health: Vec<(String, Sub<Health>, Health)>,
    status: Sub<SupervisorStatus>,
    last_status: SupervisorStatus,
}

impl Watch {
    /// Watches the supervisor's status and the health of the processes `names`.
    fn new<'a>(node: &RigNode, names: impl Iterator<Item = &'a str>) -> anyhow::Result<Self> {
        let mut health = Vec::new();
        for n in names {
            health.push((
                n.to_string(),
                node.reader(&topics::health(n))?,
                Health::default(),
            ));
        }
        Ok(Self {
            health,
            status: node.reader(&topics::SUPERVISOR)?,
            last_status: SupervisorStatus::default(),
        })
    }

    fn poll(&mut self) -> anyhow::Result<()> {
        for (_, sub, h) in self.health.iter_mut() {
            for x in sub.drain()? {
                *h = x;
            }
        }
        for s in self.status.drain()? {
            self.last_status = s;
        }
        Ok(())
    }
    fn health(&self, name: &str) -> Option<&Health> {
        self.health
            .iter()
            .find(|(n, _, _)| n == name)
            .map(|(_, _, h)| h)
    }
}

/// The process set while it runs: its children, what it watches of them, its restarts.
struct Set<'a> {
    rig: &'a RigConfig,
    list: Vec<ProcessEntry>,
    rig_abs: PathBuf,
    dir: PathBuf,
    watch: Watch,
    procs: Vec<Proc>,
    restarts: Vec<(String, String)>,
    /// Observers that died (policy `ignore`) and how: the run went on without them.
    gone: Vec<(String, String)>,
}

impl Set<'_> {
    /// Starts the list in its start order, each once the one before reported ready when
    /// it has a readiness service. A process that died while starting is the outcome.
    fn start_all(&mut self) -> anyhow::Result<Option<Outcome>> {
        let order = processes::start_order(&self.list).map_err(anyhow::Error::msg)?;
        for i in order {
            let entry = self.list[i].clone();
            self.procs
                .push(spawn(&entry, self.rig, &self.rig_abs, &self.dir, false)?);
            let Some(ready) = entry.ready_name() else {
                continue;
            };
            let t = Instant::now();
            loop {
                self.watch.poll()?;
                if self
                    .watch
                    .health(ready)
                    .is_some_and(|h| h.state >= HealthState::Ready.into())
                {
                    break;
                }
                if let Some(st) = self
                    .procs
                    .last_mut()
                    .and_then(|p| p.child.try_wait().ok().flatten())
                {
                    eprint!("{}", log_tail(&self.dir, &entry.name, 5));
                    if entry.policy == Policy::Ignore {
                        // Reported once by `check_children`; the start goes on.
                        break;
                    }
                    return Ok(Some(Outcome::Died(entry.name, describe(st))));
                }
                // A bridge waits for the other hosts' bridges to join.
                let limit = match (&self.rig.bridge, entry.role) {
                    (Some(b), Role::Bridge) => Duration::from_secs_f64(b.join_timeout_s + 5.0),
                    _ => Duration::from_secs(20),
                };
                if t.elapsed() > limit {
                    bail!(
                        "{} did not report ready on {} within {} s (see {}/{}.log)",
                        entry.name,
                        entry.ready,
                        limit.as_secs(),
                        self.dir.display(),
                        entry.name
                    );
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        Ok(None)
    }

    /// Applies each dead child's policy: the end of a replay is the end of the run; a
    /// process that reported its failure, or one whose policy is to stop, ends the run;
    /// one whose policy is restart is started again (ten restarts at most).
    fn check_children(&mut self, say: &dyn Fn(&str)) -> anyhow::Result<Option<Outcome>> {
        for p in self.procs.iter_mut() {
            if self.gone.iter().any(|(n, _)| *n == p.entry.name) {
                continue;
            }
            let Ok(Some(st)) = p.child.try_wait() else {
                continue;
            };
            let name = p.name().to_string();
            let how = describe(st);
            // The hardware's end: a replay at the end of its log, or a driver that
            // finished (exit code 0) ends the run as done, stopped in order.
            let replay = p.entry.command == "replay";
            let own_plant = p.entry.health_name() == Some("plant") && !replay;
            if p.entry.role == Role::Boundary && st.success() && !own_plant {
                say(&if replay {
                    "replay source reached the end of its log".to_string()
                } else {
                    format!("{name} (boundary) finished: the hardware's end")
                });
                return Ok(Some(Outcome::Done));
            }
            let policy = p.entry.policy;
            eprintln!("float up: {name} died ({how}); the end of its log:");
            eprint!("{}", log_tail(&self.dir, &name, 5));
            // An observer the run does not depend on, whatever it reported.
            if policy == Policy::Ignore {
                eprintln!("float up: the run goes on without {name} (policy \"ignore\")");
                self.gone.push((name, how));
                continue;
            }
            // A process that reported its failure (the recorder's full disk, ...) would
            // fail again: the run stops, with its reason.
            let failed = p
                .entry
                .health_name()
                .and_then(|h| self.watch.health(h))
                .filter(|h| h.health_state() == Ok(HealthState::Failed))
                .map(|h| wire::msg(&h.msg));
            if let Some(why) = failed {
                return Ok(Some(Outcome::Died(name, format!("{how}; {why}"))));
            }
            if policy == Policy::Restart && self.restarts.len() < 10 {
                self.restarts.push((name.clone(), how));
                eprintln!("float up: restarting {name}");
                *p = spawn(&p.entry, self.rig, &self.rig_abs, &self.dir, true)?;
            } else {
                return Ok(Some(Outcome::Died(name, how)));
            }
        }
        Ok(None)
    }

    /// The progress line: step, primitive, progress, simulated time, real-time factor,
    /// deadline misses, and whether the supervisor holds.
    fn progress_line(&self, started: Instant) -> String {
        let s = self.watch.last_status;
        let plant = self.watch.health("plant").copied().unwrap_or_default();
        let sim_t = plant.stamp.tick_ns as f64 * 1e-9;
        let wall = started.elapsed().as_secs_f64();
        let misses: u64 = self
            .watch
            .health
            .iter()
            .map(|(_, _, h)| h.missed_deadlines)
            .sum();
        format!(
            "  step {}/{} {:<4} {:>5.1}%  sim t {:>7.2} s  real-time factor {:>6.2}  deadline misses {}{}",
            s.step + 1,
            s.n_steps,
            s.step_primitive().map_or("?", Primitive::name),
            s.progress * 100.0,
            sim_t,
            sim_t / wall.max(1e-9),
            misses,
            if s.run_state() == Ok(RunState::Holding) {
                "  HOLDING"
            } else {
                ""
            }
        )
    }

    /// Stops the set in order: the supervisor (its stream ends: the actuator holds safe),
    /// sensing, the actuator, the hardware, and the recorder last (it records everything
    /// before, given time to drain and complete `run.mcap`). Returns how each ended.
    fn stop_all(&mut self) -> Vec<(String, String)> {
        let mut exits = Vec::new();
        for i in processes::stop_order(&self.list) {
            let entry = &self.list[i];
            if let Some(p) = self.procs.iter_mut().find(|p| p.entry.name == entry.name) {
                let long = entry.role == Role::Recorder;
                let grace = Duration::from_secs(if long { 20 } else { 3 });
                exits.push((entry.name.clone(), stop(p, grace)));
            }
            if entry.role == Role::Supervisor {
                wait_until_safe(&mut self.watch, &mut self.procs, Duration::from_secs(1));
            }
        }
        exits
    }
}

/// Runs the process set of `rig_path`; returns the run folder and the outcome.
pub fn up(rig_path: &Path, opts: &UpOptions) -> anyhow::Result<(PathBuf, Outcome)> {
    let (rig, sc) = check_on(rig_path, opts.host.as_deref())?;
    let rig_abs = std::fs::canonicalize(rig_path)?;
    let cleaned = transport::clean_dead_nodes(&rig.ipc)?;
    let alive = transport::alive_nodes(&rig.ipc)?;
    let ours: Vec<&String> = alive.iter().filter(|n| n.as_str() != "float-up").collect();
    if !ours.is_empty() {
        bail!("domain {:?} is in use by live nodes {ours:?}: another rig is running (use another domain)", rig.domain);
    }
    let dir = opts
        .out
        .clone()
        .unwrap_or_else(|| default_run_dir(&sc.name));
    let dir = folder::create_in_place(&dir, folder::Kind::Run)?;
    let say = |s: &str| {
        if !opts.quiet {
            say!("{s}");
        }
    };
    say(&format!(
        "float up: {} ({} steps), clock {:?}, domain {}, run folder {}{}",
        sc.name,
        sc.steps.len(),
        rig.clock,
        rig.domain,
        dir.display(),
        if cleaned > 0 {
            format!(", cleaned {cleaned} dead node(s)")
        } else {
            String::new()
        }
    ));
    let node = RigNode::new(&rig.ipc, "float-up")?;
    let mut list = rig.processes_here();
    if let Some(target) = &opts.view {
        let view = crate::tools::view::observer(target)?;
        if list.iter().any(|e| e.name == view.name) {
            bail!(
                "--view: the rig's process list already has a process named {:?}",
                view.name
            );
        }
        // Before the boundary, so that it joins early (it has no readiness to wait for:
        // in lockstep it may miss the first ticks while it opens its readers).
        let at = list
            .iter()
            .position(|e| e.role == Role::Boundary)
            .unwrap_or(list.len());
        list.insert(at, view);
    }
    let mut names: Vec<&str> = list.iter().filter_map(ProcessEntry::health_name).collect();
    names.sort_unstable();
    names.dedup();
    let watch = Watch::new(&node, names.into_iter())?;
    let started = Instant::now();
    let mut set = Set {
        rig: &rig,
        list,
        rig_abs,
        dir: dir.clone(),
        watch,
        procs: Vec::new(),
        restarts: Vec::new(),
        gone: Vec::new(),
    };
    let result = (|| -> anyhow::Result<Outcome> {
        if let Some(died) = set.start_all()? {
            return Ok(died);
        }
        say(&format!(
            "all processes started in {:.2} s",
            started.elapsed().as_secs_f64()
        ));
        let mut last_print = Instant::now() - opts.progress_every;
        let mut last_step = u32::MAX;
        loop {
            if sys::termination_requested() {
                return Ok(Outcome::Interrupted);
            }
            if opts.max_wall.is_some_and(|m| started.elapsed() > m) {
                return Ok(Outcome::TimedOut);
            }
            set.watch.poll()?;
            if let Some(end) = set.check_children(&say)? {
                return Ok(end);
            }
            let s = set.watch.last_status;
            match s.run_state() {
                Ok(RunState::Done) => return Ok(Outcome::Done),
                Ok(RunState::Failed) => return Ok(Outcome::Failed(wire::msg(&s.msg))),
                _ => {}
            }
            if !opts.quiet && (last_print.elapsed() >= opts.progress_every || s.step != last_step) {
                last_print = Instant::now();
                last_step = s.step;
                say!("{}", set.progress_line(started));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    })();
    let exits = set.stop_all();
    let Set {
        mut watch,
        restarts,
        ..
    } = set;
    let _ = watch.poll();
    let wall = started.elapsed().as_secs_f64();
    let healths: Vec<(String, Health)> = watch
        .health
        .iter()
        .map(|(n, _, h)| (n.clone(), *h))
        .collect();
    drop(watch);
    drop(node);
    let _ = transport::clean_dead_nodes(&rig.ipc);
    transport::remove_domain_management(&rig.ipc);
    let outcome = result?;
    let summary =
        crate::tools::summary::write(&dir, &sc, &rig, &outcome, wall, &exits, &restarts, &healths)?;
    say(&summary);
    Ok((dir, outcome))
}

/// After the supervisor stopped: waits (at most `limit`) until the actuator reports its
/// safe state, while the hardware still ticks (the plant runs, or drivers are external)
/// and the actuator lives; else returns.
fn wait_until_safe(watch: &mut Watch, procs: &mut [Proc], limit: Duration) {
    let t = Instant::now();
    while t.elapsed() < limit {
        let _ = watch.poll();
        let alive = |procs: &mut [Proc], health: &str| {
            procs
                .iter_mut()
                .find(|p| p.entry.health_name() == Some(health))
                .is_some_and(|p| matches!(p.child.try_wait(), Ok(None)))
        };
        // With drivers of the user's there is no plant process: the hardware is assumed on.
        let has_plant = procs.iter().any(|p| p.entry.health_name() == Some("plant"));
        let ticking = !has_plant
            || (alive(procs, "plant")
                && watch
                    .health("plant")
                    .is_some_and(|h| h.health_state() == Ok(HealthState::Running)));
        let safe = watch
            .health("actuator")
            .is_some_and(|h| h.health_state() == Ok(HealthState::Safe));
        if safe || !ticking || !alive(procs, "actuator") {
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The default run folder: `runs/<name>-<unix time>`.
pub fn default_run_dir(name: &str) -> PathBuf {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default()
        .as_secs();
    PathBuf::from("runs").join(format!("{name}-{t}"))
}
