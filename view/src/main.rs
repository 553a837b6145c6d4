//! `float-view` (what `float view` runs): the running rig, a recorded run or a plan in
//! the Rerun viewer, or saved as a Rerun recording (`.rrd`).
//!
//! - `float-view RUN_DIR|RUN.mcap|PLAN_DIR --save FILE.rrd`: converts a record;
//! - `float-view RUN_DIR|... [--connect ADDR]`: sends it to a viewer (spawned when no
//!   address is given);
//! - `float-view --rig RIG.toml [--connect ADDR]`: joins the running rig of that rig
//!   file (its iceoryx2 domain) until the run ends, and sends what it publishes to the
//!   viewer. Never on the control path: it only reads the rig's services.
//!
//! Exit codes: 0 done, 1 a failure (the viewer unreachable, a write), 2 bad input.

mod draw;
mod live;
mod offline;
mod scene;

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::Parser;
use rerun::{RecordingStream, RecordingStreamBuilder};

use draw::Drawer;
use offline::Source;

/// The viewer's version this SDK speaks to (PyPI `rerun-sdk`, the `rerun` command).
const VIEWER_VERSION: &str = "0.36.3";

#[derive(Parser)]
#[command(
    name = "float view",
    version,
    about = "The rig, a recorded run or a plan in the Rerun viewer (rerun-sdk 0.36.3)"
)]
struct Args {
    /// A run folder, its run.mcap, or a plan's folder. Absent: the live rig of --rig.
    source: Option<PathBuf>,
    /// Write a Rerun recording (.rrd) instead of sending to a viewer.
    #[arg(long, conflicts_with = "connect")]
    save: Option<PathBuf>,
    /// A running viewer's address (`rerun+http://127.0.0.1:9876/proxy`). Default: spawn
    /// a viewer (`rerun` on PATH).
    #[arg(long)]
    connect: Option<String>,
    /// The rig file whose running rig to join (live).
    #[arg(long, default_value = "config/rig.toml")]
    rig: PathBuf,
    /// A plan folder's scenario, for a plan record without its scenario.toml.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// A record: draw it up to this simulated time only (s).
    #[arg(long)]
    until: Option<f64>,
    /// Live: stop after this long without a sample from the rig (s).
    #[arg(long, default_value_t = 5.0)]
    idle: f64,
}

/// A failure with its exit code.
struct Failure(u8, String);

fn bad(e: impl std::fmt::Display) -> Failure {
    Failure(2, format!("{e:#}"))
}

fn failed(e: impl std::fmt::Display) -> Failure {
    Failure(1, format!("{e:#}"))
}

/// An error reading a record: bad input (exit 2), unless reading itself failed (an I/O
/// error: exit 1).
fn reading(e: anyhow::Error) -> Failure {
    let io = e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>().is_some()
            || c.downcast_ref::<float_processes::tools::mcap_in::ReadError>()
                .is_some_and(|r| !r.is_bad_input())
    });
    if io {
        failed(e)
    } else {
        bad(e)
    }
}

/// Whether a viewer listens at `addr` (`rerun+http://HOST:PORT/proxy`): the SDK's client
/// would otherwise retry for ever and, its queue full, hold the view up.
fn reachable(addr: &str) -> Result<(), Failure> {
    use std::net::{TcpStream, ToSocketAddrs};
    let host_port = addr
        .strip_prefix("rerun+http://")
        .or_else(|| addr.strip_prefix("rerun+https://"))
        .and_then(|r| r.split('/').next())
        .filter(|h| !h.is_empty())
        .ok_or_else(|| {
            bad(format!(
                "--connect {addr}: not rerun+http://HOST:PORT/proxy"
            ))
        })?;
    let addrs: Vec<_> = host_port
        .to_socket_addrs()
        .map_err(|e| bad(format!("--connect {addr}: {e}")))?
        .collect();
    if addrs
        .iter()
        .any(|a| TcpStream::connect_timeout(a, Duration::from_secs(2)).is_ok())
    {
        Ok(())
    } else {
        Err(failed(format!(
            "no viewer listens at {addr} (start one: `rerun`, or `rerun --serve-grpc` \
             without a window)"
        )))
    }
}

/// The recording stream of `args`' sink.
fn stream(args: &Args, name: &str) -> Result<RecordingStream, Failure> {
    let b = RecordingStreamBuilder::new("float").recording_name(name);
    let r = if let Some(f) = &args.save {
        b.save(f)
    } else if let Some(addr) = &args.connect {
        reachable(addr)?;
        b.connect_grpc_opts(addr.clone())
    } else {
        b.spawn()
    };
    r.map_err(|e| {
        let to = match (&args.save, &args.connect) {
            (Some(f), _) => format!("writing {}", f.display()),
            (_, Some(a)) => format!("connecting to the viewer at {a}"),
            _ => format!(
                "spawning the viewer (`rerun` on PATH: pip install rerun-sdk=={VIEWER_VERSION})"
            ),
        };
        failed(format!("{to}: {e}"))
    })
}

fn run(args: &Args) -> Result<(), Failure> {
    if let Some(f) = &args.save {
        if f.extension().is_none_or(|e| e != "rrd") {
            return Err(bad(format!(
                "--save {}: the file must end in .rrd",
                f.display()
            )));
        }
        if f.is_dir() {
            return Err(bad(format!("--save {}: is a folder", f.display())));
        }
    }
    if args.until.is_some_and(|u| !u.is_finite() || u < 0.0) {
        return Err(bad("--until must be a time >= 0 (s)"));
    }
    if !args.idle.is_finite() || args.idle <= 0.0 {
        return Err(bad(format!("--idle must be > 0 (got {})", args.idle)));
    }
    let t0 = Instant::now();
    // Progress on a terminal only (a log keeps the last line).
    let tty = std::io::stderr().is_terminal();
    let mut progress = |d: &offline::Drawn| {
        if tty {
            eprint!("\rfloat view: {} frames, {} messages", d.frames, d.messages);
        }
    };
    match &args.source {
        Some(path) => {
            let source = offline::classify(path).map_err(bad)?;
            let (drawn, what) = match source {
                Source::Run(mcap) => {
                    let (scene, mut reader) = offline::run_scene(&mcap).map_err(reading)?;
                    let name = scene.name.clone();
                    let mut d = Drawer::new(stream(args, &name)?, scene).map_err(failed)?;
                    let drawn = offline::draw_run(&mut reader, &mut d, args.until, &mut progress)
                        .map_err(reading)?;
                    finish(&d, args.save.is_some())?;
                    (drawn, format!("run {}", mcap.display()))
                }
                Source::Plan(dir) => {
                    let scene = offline::plan_scene(&dir, args.scenario.as_deref()).map_err(bad)?;
                    let name = scene.name.clone();
                    let mut d = Drawer::new(stream(args, &name)?, scene).map_err(failed)?;
                    let drawn = offline::draw_plan(&dir, &mut d, args.until, &mut progress)
                        .map_err(reading)?;
                    finish(&d, args.save.is_some())?;
                    (drawn, format!("plan {}", dir.display()))
                }
            };
            eprintln!(
                "{}float view: {what}: {} frames, {} messages in {:.1} s{}",
                if tty { "\r" } else { "" },
                drawn.frames,
                drawn.messages,
                t0.elapsed().as_secs_f64(),
                args.save
                    .as_ref()
                    .map(|f| format!(" -> {}", f.display()))
                    .unwrap_or_default()
            );
            if let Some(d) = drawn.damage {
                eprintln!("float view: the file is damaged: {d}; everything before it is drawn");
            }
        }
        None => {
            float_shared::rig::sys::install_termination_handler();
            let (scene, mut live) = live::open(&args.rig).map_err(bad)?;
            let name = scene.name.clone();
            let mut d = Drawer::new(stream(args, &name)?, scene).map_err(failed)?;
            eprintln!(
                "float view: joined the rig of {} (scenario \"{name}\")",
                args.rig.display()
            );
            let ran = live.run(&mut d, Duration::from_secs_f64(args.idle));
            live.close();
            let (frames, end) = ran.map_err(failed)?;
            finish(&d, args.save.is_some())?;
            eprintln!(
                "float view: {frames} ticks drawn in {:.1} s; stopped: {end:?}",
                t0.elapsed().as_secs_f64()
            );
            if end == live::End::NoRig {
                return Err(failed(format!(
                    "no rig published in the domain of {} within {} s",
                    args.rig.display(),
                    live::FIRST_SAMPLE.as_secs()
                )));
            }
        }
    }
    Ok(())
}

/// Flushes the recording: a file complete on disk; a viewer sent what it can take
/// within [`FLUSH_TIMEOUT`] (one that is gone does not hold the view up).
fn finish(d: &Drawer, file: bool) -> Result<(), Failure> {
    let r = if file {
        d.stream().flush_blocking()
    } else {
        d.stream().flush_with_timeout(FLUSH_TIMEOUT)
    };
    r.map_err(|e| failed(format!("flushing the recording: {e}")))
}

/// The longest the view waits at its end for the viewer to take what is left.
const FLUSH_TIMEOUT: Duration = Duration::from_secs(2);

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure(code, msg)) => {
            eprintln!("float view: {msg}");
            ExitCode::from(code)
        }
    }
}
