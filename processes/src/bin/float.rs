//! `float`: the user's entry point to the FLOAT rig.
//!
//! Exit codes: 0 success, 1 runtime failure, 2 bad input (scenario, config or an
//! impossible sequence).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand};
use float_processes::say;
use float_shared::plan::{self, NodeReport, StepReport};
use float_shared::records::folder::{self, FolderError, Kind, Staged};
use float_shared::scenario::Scenario;

#[derive(Parser)]
#[command(
    name = "float",
    version,
    about = "FLOAT rig: plan, run and study free-floating assemblies"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a scenario offline with the paper's analytical primitives and write its record.
    Plan {
        /// Scenario file (TOML). Default: the built-in L assembly (config/l_assembly.toml).
        scenario: Option<PathBuf>,
        /// Output folder. An earlier plan record there is replaced; any other existing
        /// folder (user files, `.`, a folder above the working directory, home, `/`) is
        /// refused.
        #[arg(long, default_value = "out/l_assembly")]
        out: PathBuf,
        /// Output time step (s). Default: the scenario's settings.output_step.
        #[arg(long)]
        dt: Option<f64>,
        /// Also draw the plots (as `float plot` does).
        #[arg(long)]
        plot: bool,
    },
    /// Draw the plots of an output folder (SVG and PNG); of a run.mcap, after exporting
    /// it (as `float export` does) into RUN-csv beside it.
    Plot {
        /// Folder written by `float plan` or `float up`, or a run's MCAP file (`.mcap`).
        dir: PathBuf,
    },
    /// Write a run's CSV files from its run.mcap (the MCAP is the source of truth); a
    /// torn file gives every complete record and says where the damage starts.
    Export {
        /// The run's MCAP file.
        mcap: PathBuf,
        /// Output folder. Default: RUN-csv beside the file. The same rules as for
        /// `float plan --out`.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Start the process set (plant or drivers, PSD acquisition, estimator, supervisor,
    /// actuator), run the scenario closed loop, stop cleanly, write a run folder.
    Up {
        /// Rig configuration. Default: config/rig.toml (the L assembly on the emulated plant).
        #[arg(default_value = "config/rig.toml")]
        rig: PathBuf,
        /// Validate the configuration and everything it names; start nothing.
        #[arg(long)]
        check: bool,
        /// Run folder. Default: runs/<scenario>-<time>.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Stop after this many seconds of wall time.
        #[arg(long)]
        max_wall: Option<f64>,
        /// No progress lines.
        #[arg(long)]
        quiet: bool,
        /// Watch the run in the Rerun viewer: `--view` spawns one, `--view=ADDR` sends to
        /// a running one (`--view=rerun+http://127.0.0.1:9876/proxy`). The view only reads
        /// the rig's services; the run goes on if it (or the viewer) dies.
        #[arg(
            long,
            num_args = 0..=1,
            require_equals = true,
            default_missing_value = "spawn",
            value_name = "ADDR"
        )]
        view: Option<String>,
        /// A split rig's host (`[bridge.hosts]`): start only the processes placed on it
        /// (`host = "NAME"`), in its iceoryx2 domain, with its bridge to the others.
        #[arg(long, value_name = "NAME")]
        host: Option<String>,
    },
    /// The rig, a recorded run or a plan in the Rerun viewer (runs `float-view`):
    /// `float view RUN_DIR|RUN.mcap|PLAN_DIR [--save FILE.rrd | --connect ADDR]`, or
    /// `float view --rig RIG.toml [--connect ADDR]` to join a running rig.
    /// `float view --help` lists its options.
    #[command(disable_help_flag = true)]
    View {
        /// The arguments of `float-view`.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// Latency benchmark: the process set in realtime with per-tick timing records, bare
    /// iceoryx2 and Unix-socket hops as baselines, a host-stall detector, and the lockstep
    /// real-time factor; prints a table, writes CSV files and a latency CDF plot.
    Bench {
        /// Rig configuration. Default: config/rig.toml.
        #[arg(default_value = "config/rig.toml")]
        rig: PathBuf,
        /// Control rate (Hz). Default: the rig's control_rate_hz.
        #[arg(long)]
        rate: Option<f64>,
        /// Seconds of the realtime run.
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// Seconds of each baseline. Default: --duration.
        #[arg(long)]
        baseline_duration: Option<f64>,
        /// Wait strategy: event, spin or hybrid. Default: the rig's [timing] wait.
        #[arg(long)]
        wait: Option<String>,
        /// CPU placement: none, one-core, spread, or a CPU list such as 0,1 (round-robin
        /// over plant, psd, estimator, supervisor, actuator). Default: the rig's.
        #[arg(long)]
        placement: Option<String>,
        /// An oversleep of the stall detector above this is a host stall (us).
        #[arg(long, default_value_t = 500.0)]
        stall_us: f64,
        /// Output folder (an earlier bench folder there is replaced). Default: runs/bench-<time>.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Do not run the lockstep L assembly.
        #[arg(long)]
        skip_lockstep: bool,
        /// SCHED_FIFO from this priority (1-94, with mlockall), rising along the chain
        /// (`[timing] fifo_priority`), for the rig, the chain and the baseline peers;
        /// 0 = the normal scheduler. Needs root or CAP_SYS_NICE. Default: the rig's.
        #[arg(long, value_parser = clap::value_parser!(u8).range(0..=94))]
        fifo: Option<u8>,
        /// A split rig as deployed: each host's side by `float up --host`, and the tick's
        /// bridge crossings beside a bare zenoh round trip over the same link. The hosts'
        /// run folders must be readable here (one machine or a shared file system).
        #[arg(long)]
        split: bool,
        /// With --split: how a host's side is started, `HOST=COMMAND` (`robot=ssh
        /// robot-pc`, `robot=ip netns exec robot`); repeatable; a host without one runs
        /// here.
        #[arg(long, value_name = "HOST=COMMAND", value_parser = float_processes::tools::bench::split::parse_via)]
        via: Vec<(String, Vec<String>)>,
    },
    /// Monte-Carlo campaign: N lockstep runs of the rig, as many at once as --jobs, each
    /// with its own seed and the values its [campaign] section draws (mass and inertia
    /// errors, thrust spread, valve delays, PSD noise and calibration, drag, tilt); writes
    /// a row per run, the success rate with its confidence interval, and plots.
    /// Interrupted, it keeps the finished runs; run again, it continues.
    Campaign {
        /// Rig configuration with a [campaign] section. Default: config/rig.toml.
        #[arg(default_value = "config/rig.toml")]
        rig: PathBuf,
        /// Runs. Default: the section's runs (100).
        #[arg(long)]
        runs: Option<usize>,
        /// Runs at once. Default: the CPUs this process may use.
        #[arg(long)]
        jobs: Option<usize>,
        /// Campaign folder: an earlier campaign of the same rig file there is continued.
        /// Default: runs/campaign-<rig file name>.
        #[arg(long)]
        out: Option<PathBuf>,
        /// No line per run.
        #[arg(long)]
        quiet: bool,
    },
    /// Fit the PSD calibration: from measured points (CSV `x,y,v1,v2,v3,v4`) or, with
    /// --synthesize, from the emulated sensor of a rig (a bulb on a grid of known points).
    Calibrate {
        /// Rig configuration (its psd.calibration is the output unless --out is given).
        #[arg(long, default_value = "config/rig.toml")]
        rig: PathBuf,
        /// Measured points (CSV with header x,y,v1,v2,v3,v4).
        #[arg(long, conflicts_with = "synthesize")]
        points: Option<PathBuf>,
        /// Measure the rig's emulated PSD on a grid instead.
        #[arg(long)]
        synthesize: bool,
        /// Output calibration file.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// A failure with its exit code.
struct Failure {
    code: u8,
    msg: String,
}

fn bad_input(msg: impl ToString) -> Failure {
    Failure {
        code: 2,
        msg: msg.to_string(),
    }
}

/// An output folder refused (exit 2) or failing to be written (exit 1).
fn folder_failure(e: FolderError) -> Failure {
    if e.is_refusal() {
        bad_input(e)
    } else {
        runtime(e)
    }
}

/// `float export`: the CSV folder of a run.mcap, with what it holds and any damage.
/// Returns the folder written.
fn cmd_export(mcap: &std::path::Path, out: Option<&std::path::Path>) -> Result<PathBuf, Failure> {
    use float_processes::tools::export;
    let out = out.map_or_else(|| export::default_out(mcap), std::path::Path::to_path_buf);
    let e = export::export(mcap, &out).map_err(|e| {
        if e.is_bad_input() {
            bad_input(e)
        } else {
            runtime(e)
        }
    })?;
    let total: u64 = e.messages.values().sum();
    say!(
        "float export: {} messages on {} channels -> {}",
        total,
        e.messages.len(),
        e.dir.display()
    );
    if let Some((why, at)) = &e.damage {
        eprintln!(
            "float export: {} is damaged from about byte {at} ({why}); every complete record \
             before it was exported",
            mcap.display()
        );
    }
    Ok(e.dir)
}

/// `float plot`: the plots of an output folder, or of a run.mcap exported first into
/// `RUN-csv` beside it (the folder rules of `float export`: an earlier run record there
/// is replaced, anything else refused with exit 2). A path that is neither a folder nor
/// a `.mcap` file is bad input (exit 2).
fn cmd_plot(path: &Path) -> Result<(), Failure> {
    let is_mcap = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    let dir = if path.is_file() && is_mcap {
        cmd_export(path, None)?
    } else if path.is_dir() {
        path.to_path_buf()
    } else if path.exists() {
        return Err(bad_input(format!(
            "{}: not a folder nor a run's .mcap file",
            path.display()
        )));
    } else {
        return Err(bad_input(format!(
            "{}: no such folder or file",
            path.display()
        )));
    };
    let files = float_processes::tools::plot::plot(&dir).map_err(|e| runtime(format!("{e:#}")))?;
    for f in files {
        say!("wrote {}", f.display());
    }
    Ok(())
}

fn runtime(msg: impl ToString) -> Failure {
    Failure {
        code: 1,
        msg: msg.to_string(),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let r = match cli.cmd {
        Cmd::Plan {
            scenario,
            out,
            dt,
            plot,
        } => cmd_plan(scenario.as_deref(), &out, dt, plot),
        Cmd::Up {
            rig,
            check,
            out,
            max_wall,
            quiet,
            view,
            host,
        } => cmd_up(&rig, check, out, max_wall, quiet, view, host),
        Cmd::View { args } => return cmd_view(&args),
        Cmd::Bench {
            rig,
            rate,
            duration,
            baseline_duration,
            wait,
            placement,
            stall_us,
            out,
            skip_lockstep,
            fifo,
            split,
            via,
        } => cmd_bench(
            float_processes::tools::bench::BenchOptions {
                split,
                via,
                ..bench_options(
                    rig,
                    rate,
                    duration,
                    baseline_duration,
                    placement,
                    stall_us,
                    out,
                )
            },
            wait.as_deref(),
            skip_lockstep,
            fifo,
        ),
        Cmd::Calibrate {
            rig,
            points,
            synthesize,
            out,
        } => cmd_calibrate(&rig, points.as_deref(), synthesize, out.as_deref()),
        Cmd::Campaign {
            rig,
            runs,
            jobs,
            out,
            quiet,
        } => cmd_campaign(float_processes::tools::campaign::CampaignOptions {
            rig,
            runs,
            jobs,
            out,
            quiet,
        }),
        Cmd::Export { mcap, out } => cmd_export(&mcap, out.as_deref()).map(|_| ()),
        Cmd::Plot { dir } => cmd_plot(&dir),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("error: {}", f.msg);
            ExitCode::from(f.code)
        }
    }
}

fn print_step(r: &StepReport) {
    say!(
        "[{:>2}/{}] {:<4} t {:>8.2} -> {:>8.2} s  {}",
        r.step + 1,
        r.of,
        r.primitive,
        r.t.0,
        r.t.1,
        r.summary
    );
}

fn print_nodes(n: &NodeReport) {
    let sys = n.table.system_name();
    say!(
        "\nstep {} {}: node rates (vx m/s, vy m/s, omega deg/s); propulsion {:.2} s (requested {:.2} s)",
        n.step + 1,
        n.primitive,
        n.duration.1,
        n.duration.0
    );
    say!("  node  {:>9}  {:>31}  {:>31}", "t [s]", "RS", sys);
    for (i, (t, rs, ts)) in n.nodes.iter().enumerate() {
        say!(
            "  {:>4}  {:>9.3}  {:>9.5} {:>9.5} {:>9.4}  {:>9.5} {:>9.5} {:>9.4}",
            i + 1,
            t,
            rs[0],
            rs[1],
            rs[2].to_degrees(),
            ts[0],
            ts[1],
            ts[2].to_degrees()
        );
    }
    say!(
        "  want  {:>9}  {:>31}  {:>9.5} {:>9.5} {:>9.4}",
        "",
        "",
        n.desired[0],
        n.desired[1],
        n.desired[2].to_degrees()
    );
}

fn load(scenario: Option<&Path>) -> Result<Scenario, Failure> {
    match scenario {
        Some(p) => Scenario::from_file(p).map_err(bad_input),
        None => Scenario::default_l_assembly().map_err(bad_input),
    }
}

/// The scenario file kept in a plan's record folder.
const PLAN_SCENARIO: &str = "scenario.toml";

fn cmd_plan(
    scenario: Option<&Path>,
    out: &Path,
    dt: Option<f64>,
    plot: bool,
) -> Result<(), Failure> {
    let sc = load(scenario)?;
    let dt = dt.unwrap_or(sc.settings.output_step);
    if !dt.is_finite() || dt <= 0.0 {
        return Err(bad_input(format!("--dt must be finite and > 0 (got {dt})")));
    }
    say!(
        "float plan: scenario \"{}\" ({} steps), integration step {} s, output step {} s",
        sc.name,
        sc.steps.len(),
        sc.settings.integration_step,
        dt
    );
    // The folder is checked before any work: a refused one costs nothing.
    let staged = Staged::new(out, Kind::Plan).map_err(folder_failure)?;
    let t0 = Instant::now();
    let plan = plan::run(&sc, &mut print_step).map_err(|e| {
        bad_input(format!(
            "{}: {e}",
            scenario
                .map(|p| p.display().to_string())
                .unwrap_or_else(|| "config/l_assembly.toml".into())
        ))
    })?;
    let t_plan = t0.elapsed();
    // The record's size at this output step (`--dt` may be finer than the scenario's).
    sc.check_record(plan.t_end, dt)
        .map_err(|e| bad_input(format!("--dt: {e}")))?;
    for n in &plan.nodes {
        print_nodes(n);
    }
    // Written into a temporary folder beside the target, then renamed: a folder named
    // `out` is complete or absent, and nothing but an earlier plan record is replaced.
    let t1 = Instant::now();
    float_shared::records::plan::write_plan(&plan, staged.dir(), dt)
        .map_err(|e| runtime(format!("writing {}: {e}", out.display())))?;
    // The scenario beside its record: what `float view` draws the units and nozzles from.
    let text = match scenario {
        Some(p) => std::fs::read_to_string(p)
            .map_err(|e| runtime(format!("reading {}: {e}", p.display())))?,
        None => float_shared::scenario::DEFAULT_SCENARIO.to_string(),
    };
    std::fs::write(staged.dir().join(PLAN_SCENARIO), text).map_err(|e| {
        runtime(format!(
            "writing {}: {e}",
            out.join(PLAN_SCENARIO).display()
        ))
    })?;
    staged.commit().map_err(folder_failure)?;
    let t_write = t1.elapsed();
    say!(
        "\nassembly of {:.2} s simulated; planned in {:.1} ms, record written in {:.1} ms to {}",
        plan.t_end,
        t_plan.as_secs_f64() * 1e3,
        t_write.as_secs_f64() * 1e3,
        out.display()
    );
    if plot {
        let files =
            float_processes::tools::plot::plot(out).map_err(|e| runtime(format!("{e:#}")))?;
        for f in files {
            say!("wrote {}", f.display());
        }
    }
    Ok(())
}

/// `float view ARGS`: runs `float-view ARGS`, with its exit code.
fn cmd_view(args: &[std::ffi::OsString]) -> ExitCode {
    let bin = match float_processes::tools::view::binary() {
        Ok(b) => b,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(2);
        }
    };
    match std::process::Command::new(&bin).args(args).status() {
        Ok(st) => match st.code() {
            Some(0) => ExitCode::SUCCESS,
            Some(c) => ExitCode::from(u8::try_from(c).unwrap_or(1)),
            None => ExitCode::from(1),
        },
        Err(e) => {
            eprintln!("error: starting {}: {e}", bin.display());
            ExitCode::from(1)
        }
    }
}

fn cmd_up(
    rig: &Path,
    check: bool,
    out: Option<PathBuf>,
    max_wall: Option<f64>,
    quiet: bool,
    view: Option<String>,
    host: Option<String>,
) -> Result<(), Failure> {
    use float_processes::tools::view::{self as view_tool, ViewTarget};
    let view = match view.as_deref() {
        None => None,
        Some("spawn") => Some(ViewTarget::Spawn),
        Some(addr) if addr.starts_with("rerun+http://") || addr.starts_with("rerun+https://") => {
            Some(ViewTarget::Connect(addr.to_string()))
        }
        Some(addr) => {
            return Err(bad_input(format!(
                "--view {addr}: a viewer's address is rerun+http://HOST:PORT/proxy"
            )))
        }
    };
    if view.is_some() {
        view_tool::binary().map_err(|e| bad_input(format!("--view: {e:#}")))?;
    }
    if check {
        let (cfg, sc) =
            float_processes::tools::up::check_on(rig, host.as_deref()).map_err(bad_input)?;
        if let Some(o) = &out {
            folder::check(o, Kind::Run).map_err(folder_failure)?;
        }
        say!(
            "{}: ok (scenario \"{}\", {} steps, clock {:?}, {} Hz, domain {}{})",
            rig.display(),
            sc.name,
            sc.steps.len(),
            cfg.clock,
            cfg.control_rate_hz,
            cfg.domain,
            cfg.host
                .as_ref()
                .map(|h| format!(", host {h}: {} processes", cfg.processes_here().len()))
                .unwrap_or_default()
        );
        return Ok(());
    }
    float_processes::tools::up::check_on(rig, host.as_deref()).map_err(bad_input)?;
    if let Some(o) = &out {
        folder::check(o, Kind::Run).map_err(folder_failure)?;
    }
    float_shared::rig::sys::install_termination_handler();
    let opts = float_processes::tools::up::UpOptions {
        out,
        max_wall: max_wall.map(std::time::Duration::from_secs_f64),
        quiet,
        view,
        host,
        ..Default::default()
    };
    let (dir, outcome) =
        float_processes::tools::up::up(rig, &opts).map_err(|e| runtime(format!("{e:#}")))?;
    use float_processes::tools::up::Outcome;
    match outcome {
        Outcome::Done => Ok(()),
        Outcome::Interrupted => Err(Failure {
            code: 130,
            msg: format!("interrupted; run folder {}", dir.display()),
        }),
        Outcome::Failed(why) => Err(runtime(format!(
            "the supervisor failed: {why}; run folder {}",
            dir.display()
        ))),
        Outcome::Died(name, how) => Err(runtime(format!(
            "{name} died ({how}); the run stopped safely; run folder {}",
            dir.display()
        ))),
        Outcome::TimedOut => Err(runtime(format!(
            "the wall-time limit passed; run folder {}",
            dir.display()
        ))),
    }
}

fn cmd_calibrate(
    rig: &Path,
    points: Option<&Path>,
    synthesize: bool,
    out: Option<&Path>,
) -> Result<(), Failure> {
    use float_processes::tools::calibrate;
    let cfg = float_shared::rig::RigConfig::from_file(rig).map_err(bad_input)?;
    let sc = Scenario::from_file(&cfg.resolve(&cfg.scenario)).map_err(bad_input)?;
    let pts = match (points, synthesize) {
        (Some(p), _) => calibrate::read_points_csv(p).map_err(bad_input)?,
        (None, true) => calibrate::synthesize(&cfg, &sc.model.granite),
        (None, false) => return Err(bad_input("give --points FILE.csv or --synthesize")),
    };
    let cal =
        calibrate::fit(&pts, cfg.plant.psd.min_sum, points.unwrap_or(rig)).map_err(bad_input)?;
    let (rms, max, n) = calibrate::residuals(&cal, &pts);
    let path = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| cfg.resolve(&cfg.psd.calibration));
    calibrate::write(&cal, &path).map_err(|e| runtime(e.to_string()))?;
    say!(
        "calibration from {n} points: residual rms {:.3} mm, max {:.3} mm; written to {}",
        rms * 1e3,
        max * 1e3,
        path.display()
    );
    Ok(())
}

/// The options of `float bench` that need no checking here.
fn bench_options(
    rig: PathBuf,
    rate: Option<f64>,
    duration: f64,
    baseline_duration: Option<f64>,
    placement: Option<String>,
    stall_us: f64,
    out: Option<PathBuf>,
) -> float_processes::tools::bench::BenchOptions {
    float_processes::tools::bench::BenchOptions {
        rig,
        rate,
        duration,
        baseline_duration,
        wait: None,
        placement,
        stall_us,
        out,
        skip_lockstep: false,
        fifo: None,
        split: false,
        via: Vec::new(),
    }
}

fn cmd_bench(
    mut opts: float_processes::tools::bench::BenchOptions,
    wait: Option<&str>,
    skip_lockstep: bool,
    fifo: Option<u8>,
) -> Result<(), Failure> {
    use float_processes::tools::bench;
    opts.wait = match wait {
        None => None,
        Some(w) => Some(float_shared::rig::WaitMode::parse(w).ok_or_else(|| {
            bad_input(format!("--wait must be event, spin or hybrid (got {w:?})"))
        })?),
    };
    opts.skip_lockstep = skip_lockstep;
    opts.fifo = fifo;
    let prepared = bench::prepare(&opts).map_err(bad_input)?;
    float_shared::rig::sys::install_termination_handler();
    bench::run(&prepared).map_err(|e| runtime(format!("{e:#}")))?;
    Ok(())
}

fn cmd_campaign(opts: float_processes::tools::campaign::CampaignOptions) -> Result<(), Failure> {
    use float_processes::tools::campaign::{self, CampaignError};
    let prepared = campaign::prepare(&opts).map_err(|e| match e {
        CampaignError::Folder(f) => folder_failure(f),
        e => bad_input(e),
    })?;
    float_shared::rig::sys::install_termination_handler();
    let f = campaign::run(&prepared).map_err(|e| runtime(format!("{e:#}")))?;
    say!("{}", f.text);
    say!(
        "results.csv, summary.toml, histograms.svg/png and success.svg/png in {}",
        f.dir.display()
    );
    if f.interrupted {
        return Err(Failure {
            code: 130,
            msg: format!(
                "interrupted: {} of {} runs finished; run the same command again to continue",
                f.finished, f.runs
            ),
        });
    }
    Ok(())
}
