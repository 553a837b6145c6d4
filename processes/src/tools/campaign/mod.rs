//! `float campaign`: a Monte-Carlo campaign over a rig. N lockstep runs of `float up`,
//! as many at once as `--jobs` (default: the CPUs this process may use), each in its own
//! iceoryx2 domain with its own seed and the values its `[campaign]` section draws
//! ([`float_shared::rig::campaign`]).
//!
//! The campaign folder (default `runs/campaign-<rig file name>`):
//! - `campaign.toml`: the rig file the campaign is of (its text, with its path), which a
//!   later campaign into the same folder must match;
//! - `rigs/NNNN.toml`: run N's rig file (every path absolute), `runs/NNNN/`: its run
//!   folder (as `float up` writes it), `runs/NNNN.log`: what `float up` printed;
//! - `results.csv`: a row per finished run (its seed, the drawn values, the outcome,
//!   whether it met the strategy and on what it failed, the rate errors when let go, the
//!   capture offsets, the placement error, valve time, holds, wall time);
//! - `summary.toml`: the success rate with its 95 % confidence interval, the failures
//!   per criterion, percentiles, the drawn values by their rank correlation with the
//!   margin, and what limits the success rate;
//! - `histograms.svg/png`, `success.svg/png` ([`plot`]).
//!
//! Interrupted (Ctrl-C, SIGTERM), it stops the runs under way (each `float up` stops its
//! set in order) and writes the results of the finished ones; run again into the same
//! folder, it runs only what is not finished. What a run counts as success is in
//! [`results`].

pub mod plot;
pub mod results;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use float_shared::records::folder::{self, FolderError, Kind};
use float_shared::rig::campaign::{self, CampaignConfig};
use float_shared::rig::sys::{self, Signal};
use float_shared::rig::{Boundary, Clock, RigConfig};

use crate::say;
use results::RunResult;

/// What `float campaign` is asked.
#[derive(Debug, Clone)]
pub struct CampaignOptions {
    /// The rig file.
    pub rig: PathBuf,
    /// Runs (default: the section's `runs`).
    pub runs: Option<usize>,
    /// Runs at once (default: the CPUs this process may use).
    pub jobs: Option<usize>,
    /// The campaign folder (default `runs/campaign-<rig file name>`).
    pub out: Option<PathBuf>,
    /// No line per run.
    pub quiet: bool,
}

/// Why a campaign cannot start: bad input (exit 2).
#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    /// The rig, or what it names, is invalid.
    #[error(transparent)]
    Check(#[from] crate::tools::up::CheckError),
    /// The folder is refused.
    #[error(transparent)]
    Folder(#[from] FolderError),
    /// Anything else about the input.
    #[error("{0}")]
    Input(String),
}

/// A campaign checked and laid out, ready to run.
#[derive(Debug)]
pub struct Prepared {
    rig_path: PathBuf,
    rig: RigConfig,
    cfg: CampaignConfig,
    runs: usize,
    jobs: usize,
    dir: PathBuf,
    quiet: bool,
    /// Each run's drawn values, in the order of `cfg.columns()`.
    draws: Vec<Vec<f64>>,
}

/// How a campaign ended.
#[derive(Debug, Clone, PartialEq)]
pub struct Finished {
    /// The campaign folder.
    pub dir: PathBuf,
    /// Runs finished (now or before), of `runs`.
    pub finished: usize,
    /// Runs asked for.
    pub runs: usize,
    /// Interrupted before every run finished.
    pub interrupted: bool,
    /// The summary, as printed.
    pub text: String,
}

fn input(msg: impl ToString) -> CampaignError {
    CampaignError::Input(msg.to_string())
}

/// The default campaign folder of a rig file: `runs/campaign-<its name>`.
pub fn default_dir(rig: &Path) -> PathBuf {
    let stem = rig
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "rig".into());
    PathBuf::from("runs").join(format!("campaign-{stem}"))
}

/// Checks the rig and its campaign, the folder, and writes every run's rig file. Nothing
/// is started.
pub fn prepare(opts: &CampaignOptions) -> Result<Prepared, CampaignError> {
    let (rig, _) = crate::tools::up::check(&opts.rig)?;
    let file = opts.rig.display();
    if rig.clock != Clock::Lockstep {
        return Err(input(format!(
            "{file}: clock: a campaign runs in lockstep, deterministic whatever the load of \
             the machine (got {:?})",
            rig.clock
        )));
    }
    if !matches!(rig.boundary, Boundary::Plant) {
        return Err(input(format!(
            "{file}: boundary.source: a campaign runs on the emulated plant (\"plant\")"
        )));
    }
    let cfg = rig.campaign.clone().unwrap_or_default();
    let runs = opts.runs.unwrap_or(cfg.runs);
    if runs == 0 || runs > 9999 {
        return Err(input(format!("--runs: 1 to 9999 (got {runs})")));
    }
    let jobs = opts
        .jobs
        .unwrap_or_else(|| sys::allowed_cpus().len())
        .max(1);
    let text = std::fs::read_to_string(&opts.rig).map_err(|e| input(format!("{file}: {e}")))?;
    let source: toml::Table = toml::from_str(&text).map_err(|e| input(format!("{file}: {e}")))?;
    let out = opts.out.clone().unwrap_or_else(|| default_dir(&opts.rig));
    let abs_rig = std::path::absolute(&opts.rig).unwrap_or_else(|_| opts.rig.clone());
    let identity = format!("# float campaign of {}\n{text}", abs_rig.display());
    let dir = folder::check(&out, Kind::Campaign)?;
    let before = dir.join("campaign.toml");
    if let Ok(old) = std::fs::read_to_string(&before) {
        if old != identity {
            return Err(input(format!(
                "{}: holds a campaign of another rig file, or of an earlier version of it \
                 ({} differs): give another --out, or remove the folder",
                out.display(),
                before.display()
            )));
        }
    }
    // Every run's rig file is made and checked before anything is written or started.
    let (mut rigs, mut draws) = (Vec::with_capacity(runs), Vec::with_capacity(runs));
    for i in 0..runs {
        let domain = format!("fc{}r{i}_", std::process::id());
        let r = campaign::run_rig(&source, &rig, &cfg, i, &domain)
            .map_err(|e| input(format!("{file}: {e}")))?;
        let name = format!("{file} (run {i})");
        RigConfig::from_text(&r.text, &name, &rig.base_dir).map_err(|e| {
            input(format!(
                "run {i} of the campaign draws a rig the rig refuses (narrow the distribution \
                 or clip it with min / max):\n{e}"
            ))
        })?;
        rigs.push(r.text);
        draws.push(r.draws.into_iter().flat_map(|(_, v)| v).collect());
    }
    let dir = folder::open_to_continue(&out, Kind::Campaign)?;
    std::fs::write(&before, &identity).map_err(|e| input(format!("{}: {e}", before.display())))?;
    for sub in ["rigs", "runs"] {
        std::fs::create_dir_all(dir.join(sub))
            .map_err(|e| input(format!("{}: {e}", dir.join(sub).display())))?;
    }
    for (i, text) in rigs.iter().enumerate() {
        let p = rig_file(&dir, i);
        std::fs::write(&p, text).map_err(|e| input(format!("{}: {e}", p.display())))?;
    }
    Ok(Prepared {
        rig_path: opts.rig.clone(),
        rig,
        cfg,
        runs,
        jobs,
        dir,
        quiet: opts.quiet,
        draws,
    })
}

fn rig_file(dir: &Path, i: usize) -> PathBuf {
    dir.join("rigs").join(format!("{i:04}.toml"))
}

fn run_dir(dir: &Path, i: usize) -> PathBuf {
    dir.join("runs").join(format!("{i:04}"))
}

/// A run under way.
struct Running {
    run: usize,
    child: Child,
    started: Instant,
}

/// Runs what is not finished, then writes the results, the summary and the plots.
pub fn run(p: &Prepared) -> anyhow::Result<Finished> {
    let columns = p.cfg.columns();
    let values = |i: usize| p.draws[i].clone();
    let latch = p.rig.plant.latch_tolerance;
    let mut done: Vec<Option<RunResult>> = (0..p.runs)
        .map(|i| results::read_run(i, &run_dir(&p.dir, i), values(i), latch))
        .collect::<anyhow::Result<_>>()?;
    let todo: Vec<usize> = (0..p.runs).filter(|&i| done[i].is_none()).collect();
    let before = p.runs - todo.len();
    if !p.quiet {
        say!(
            "float campaign: {} runs of {} ({} finished before, {} to run, {} at once) in {}",
            p.runs,
            p.rig_path.display(),
            before,
            todo.len(),
            p.jobs,
            p.dir.display()
        );
    }
    let exe = std::env::current_exe().context("cannot find the float binary")?;
    let mut queue = todo.iter().copied();
    let mut running: Vec<Running> = Vec::new();
    let mut interrupted = false;
    loop {
        if sys::termination_requested() && !interrupted {
            interrupted = true;
            for r in &running {
                sys::send_signal(r.child.id(), Signal::Term);
            }
        }
        while !interrupted && running.len() < p.jobs {
            let Some(i) = queue.next() else { break };
            running.push(Running {
                run: i,
                child: start(&exe, p, i)?,
                started: Instant::now(),
            });
        }
        if running.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
        let mut k = 0;
        while k < running.len() {
            if running[k].child.try_wait()?.is_none() {
                k += 1;
                continue;
            }
            let r = running.swap_remove(k);
            let res = results::read_run(r.run, &run_dir(&p.dir, r.run), values(r.run), latch)?;
            if !p.quiet {
                let n = done.iter().filter(|d| d.is_some()).count() + 1;
                say!(
                    "{}",
                    progress_line(n, p.runs, r.run, r.started, res.as_ref())
                );
            }
            done[r.run] = res;
        }
    }
    let rows: Vec<RunResult> = done.into_iter().flatten().collect();
    let seeds: Vec<u64> = (0..p.runs).map(|i| p.cfg.run_seed(i)).collect();
    results::write_csv(&p.dir.join("results.csv"), &columns, &seeds, &rows, |i| {
        format!("runs/{i:04}")
    })?;
    let rig_name = p.rig_path.display().to_string();
    let summary = results::summarize(&rig_name, p.runs, &columns, &rows);
    let text = toml::to_string(&summary).context("summary.toml")?;
    std::fs::write(p.dir.join("summary.toml"), &text)?;
    if !rows.is_empty() {
        plot::plot(
            &p.dir,
            &format!("float campaign of {rig_name}"),
            &columns,
            &rows,
        )?;
    }
    Ok(Finished {
        dir: p.dir.clone(),
        finished: rows.len(),
        runs: p.runs,
        interrupted,
        text: summary_text(&summary),
    })
}

/// Starts run `i`: `float up` on its rig file into its run folder, quiet, with the
/// campaign's wall-time limit; its output goes to `runs/NNNN.log`.
fn start(exe: &Path, p: &Prepared, i: usize) -> anyhow::Result<Child> {
    let log_path = p.dir.join("runs").join(format!("{i:04}.log"));
    let log = std::fs::File::create(&log_path)
        .with_context(|| format!("cannot write {}", log_path.display()))?;
    let mut cmd = Command::new(exe);
    cmd.arg("up")
        .arg(rig_file(&p.dir, i))
        .arg("--out")
        .arg(run_dir(&p.dir, i))
        .arg("--quiet")
        .arg("--max-wall")
        .arg(p.cfg.max_wall_s.to_string());
    // Its own process group: a Ctrl-C reaches the campaign, which stops each run in turn.
    std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
    // SAFETY: the hook makes only async-signal-safe calls (prctl, getppid).
    unsafe {
        std::os::unix::process::CommandExt::pre_exec(&mut cmd, sys::child_dies_with_parent);
    }
    cmd.stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .with_context(|| format!("starting {} up", exe.display()))
}

/// One line per finished run.
fn progress_line(
    n: usize,
    of: usize,
    run: usize,
    started: Instant,
    r: Option<&RunResult>,
) -> String {
    let wall = started.elapsed().as_secs_f64();
    let Some(r) = r else {
        return format!("[{n:>4}/{of}] run {run:04}: stopped before its end ({wall:.1} s)");
    };
    let verdict = if r.success {
        "met the strategy".to_string()
    } else {
        format!("missed: {}", r.failed_on)
    };
    format!(
        "[{n:>4}/{of}] run {run:04}: {} in {wall:.1} s, {verdict} (margin {:.2}; MS {:.3} mm/s \
         {:.4} deg/s, AS {:.3} mm/s {:.4} deg/s off; capture {:.2} mm)",
        r.outcome,
        r.margin,
        r.rate_err_mmps[0],
        r.turn_err_degps[0],
        r.rate_err_mmps[1],
        r.turn_err_degps[1],
        r.capture_mm
    )
}

/// The summary as printed at the end.
fn summary_text(s: &results::CampaignSummary) -> String {
    let mut t = format!(
        "{} of {} runs finished, {} done; {} met the strategy: {:.1} % (95 % interval {:.1} to {:.1} %)\n",
        s.finished,
        s.runs,
        s.done,
        s.success,
        100.0 * s.success_rate,
        100.0 * s.success_ci95[0],
        100.0 * s.success_ci95[1]
    );
    t += &format!(
        "  {:<20} {:>9} {:>9} {:>9} {:>9}\n",
        "", "p5", "median", "p95", "max"
    );
    for (name, sp) in &s.spread {
        t += &format!(
            "  {name:<20} {:>9.4} {:>9.4} {:>9.4} {:>9.4}\n",
            sp.p5, sp.p50, sp.p95, sp.max
        );
    }
    t += &format!("  limit: {}", s.limit);
    t
}
