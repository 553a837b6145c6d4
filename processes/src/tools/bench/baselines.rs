//! The baselines of `float bench`: a bare one-way hop between two `bench_peer` processes
//! over the rig's iceoryx2 `Pub`/`Sub` or a Unix datagram socket, paced at the rig's rate
//! with its wait strategy, on the CPUs of each kind of hop in the placement.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use float_shared::rig::{sys, transport, PIPELINE};

use super::stalls::{segment, Segment};
use super::stats::Series;
use super::Prepared;
use crate::say;

/// Baseline samples left out at the start, likewise.
const WARMUP_SAMPLES: u64 = 10;

/// A kind of hop in the placement, with the CPUs of its first hop.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum HopKind {
    /// No placement.
    Unpinned,
    /// Both stages on this CPU.
    SameCpu(usize),
    /// From the first CPU to the second.
    CrossCpu(usize, usize),
}

impl HopKind {
    /// Short name (file names, the plot's legend).
    pub(super) fn tag(self) -> &'static str {
        match self {
            HopKind::Unpinned => "unpinned",
            HopKind::SameCpu(_) => "same-cpu",
            HopKind::CrossCpu(..) => "cross-cpu",
        }
    }

    /// Description for the report.
    pub(super) fn describe(self) -> String {
        match self {
            HopKind::Unpinned => "unpinned".into(),
            HopKind::SameCpu(c) => format!("same CPU ({c} -> {c})"),
            HopKind::CrossCpu(a, b) => format!("across CPUs ({a} -> {b})"),
        }
    }

    /// The sender's and the receiver's CPU.
    fn cpus(self) -> (Option<usize>, Option<usize>) {
        match self {
            HopKind::Unpinned => (None, None),
            HopKind::SameCpu(c) => (Some(c), Some(c)),
            HopKind::CrossCpu(a, b) => (Some(a), Some(b)),
        }
    }
}

/// The kind of each hop of the ring, and the distinct kinds (first occurrence's CPUs).
pub(super) fn hop_kinds(cpus: Option<[usize; 5]>) -> ([HopKind; 5], Vec<HopKind>) {
    let kinds: [HopKind; 5] = std::array::from_fn(|i| match cpus {
        None => HopKind::Unpinned,
        Some(c) => {
            let (a, b) = (c[i], c[(i + 1) % 5]);
            if a == b {
                HopKind::SameCpu(a)
            } else {
                HopKind::CrossCpu(a, b)
            }
        }
    });
    let mut distinct: Vec<HopKind> = Vec::new();
    for k in kinds {
        if !distinct.iter().any(|x| x.tag() == k.tag()) {
            distinct.push(k);
        }
    }
    let of = kinds.map(|k| *distinct.iter().find(|x| x.tag() == k.tag()).unwrap());
    (of, distinct)
}

/// The folder of the running `float` binary (where `bench_peer` is).
fn bin_dir() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the float binary")?;
    Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
}

/// A baseline peer process, killed if still running when dropped.
struct Peer(Child);

impl Drop for Peer {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

/// Starts `bench_peer` with `args`, its output to `log`.
fn peer(args: &[String], log: &Path) -> Result<Peer> {
    let path = bin_dir()?.join("bench_peer");
    if !path.exists() {
        bail!(
            "{} not found beside float (build the workspace: cargo build --release)",
            path.display()
        );
    }
    let out = std::fs::File::create(log)?;
    let err = out.try_clone()?;
    let child = Command::new(&path)
        .args(args)
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn()
        .with_context(|| format!("starting {}", path.display()))?;
    Ok(Peer(child))
}

/// Waits up to `limit` for the peer to exit successfully.
fn wait_exit(p: &mut Peer, limit: Duration, what: &str, log: &Path) -> Result<()> {
    let t = Instant::now();
    loop {
        if let Some(st) = p.0.try_wait()? {
            if st.success() {
                return Ok(());
            }
            bail!("{what} failed ({st}; see {})", log.display());
        }
        if t.elapsed() > limit || sys::termination_requested() {
            let _ = p.0.kill();
            bail!("{what} did not finish (see {})", log.display());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The command line of a peer: `role` over `transport`, recording to `out`, `count`
/// samples at the rig's rate and wait, on `cpu` at SCHED_FIFO `fifo` (0: off).
struct PeerArgs<'a> {
    role: &'a str,
    transport: &'a str,
    out: &'a Path,
    socket: &'a Path,
    count: u64,
    cpu: Option<usize>,
    fifo: u8,
    stage: u8,
}

impl PeerArgs<'_> {
    fn to_args(&self, pr: &Prepared) -> Vec<String> {
        let cpu = self.cpu.map_or("none".to_string(), |c| c.to_string());
        [
            "--role",
            self.role,
            "--transport",
            self.transport,
            "--out",
            &self.out.display().to_string(),
            "--domain",
            &pr.rig.domain,
            "--socket",
            &self.socket.display().to_string(),
            "--rate",
            &pr.rate.to_string(),
            "--count",
            &self.count.to_string(),
            "--wait",
            pr.wait.name(),
            "--spin-us",
            &pr.spin_us.to_string(),
            "--lead-us",
            &pr.rig.timing.hybrid_lead_us.to_string(),
            "--cpu",
            &cpu,
            "--fifo",
            &self.fifo.to_string(),
            "--stage",
            &self.stage.to_string(),
        ]
        .iter()
        .map(|s| s.to_string())
        .chain(
            pr.rig
                .iceoryx2
                .iter()
                .flat_map(|f| ["--iceoryx2".to_string(), f.display().to_string()]),
        )
        .collect()
    }
}

/// Waits until `ready` exists (the peer's ports are open), or fails if the peer exited
/// or 20 s passed.
fn wait_ready(p: &mut Peer, ready: &Path, what: &str, log: &Path) -> Result<()> {
    let t = Instant::now();
    while !ready.exists() {
        if let Some(st) = p.0.try_wait()? {
            bail!("{what} exited early ({st}; see {})", log.display());
        }
        if t.elapsed() > Duration::from_secs(20) || sys::termination_requested() {
            bail!("{what} not ready (see {})", log.display());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let _ = std::fs::remove_file(ready);
    Ok(())
}

/// The `seq,sent_ns,recv_ns` record of a peer as a series of `recv - sent`, the warm-up
/// left out.
fn read_record(name: String, out: &Path) -> Result<Series> {
    let text = std::fs::read_to_string(out).with_context(|| out.display().to_string())?;
    let mut v = Vec::new();
    for l in text.lines().skip(1) {
        let f: Vec<u64> = l.split(',').filter_map(|x| x.parse().ok()).collect();
        if f.len() == 3 && f[0] >= WARMUP_SAMPLES {
            if let Some(x) = f[2].checked_sub(f[1]) {
                v.push(x);
            }
        }
    }
    Ok(Series::new(name, v))
}

/// One baseline: a bare one-way hop of `transport` on the CPUs of `kind`.
fn baseline(
    pr: &Prepared,
    dir: &Path,
    transport: &str,
    kind: HopKind,
    seconds: f64,
) -> Result<Series> {
    let name = format!("base_{transport}_{}", kind.tag());
    let out = dir.join(format!("{name}.csv"));
    let ready = dir.join(format!("{name}.csv.ready"));
    let _ = std::fs::remove_file(&ready);
    let socket = std::env::temp_dir().join(format!("float-bench-{}.sock", std::process::id()));
    let count = ((seconds * pr.rate).round() as u64).max(WARMUP_SAMPLES + 10);
    let (cs, cr) = kind.cpus();
    // The peers stand for the plant (sending its tick) and the psd (taking it).
    let t = &pr.rig.timing;
    let args = |role: &'static str, cpu: Option<usize>| {
        PeerArgs {
            role,
            transport,
            out: &out,
            socket: &socket,
            count,
            cpu,
            fifo: t.priority_of(if role == "send" { "plant" } else { "psd" }),
            stage: 0,
        }
        .to_args(pr)
    };
    let rlog = dir.join(format!("{name}_recv.log"));
    let slog = dir.join(format!("{name}_send.log"));
    let mut recv = peer(&args("recv", cr), &rlog)?;
    wait_ready(&mut recv, &ready, "baseline receiver", &rlog)?;
    let mut send = peer(&args("send", cs), &slog)?;
    let limit = Duration::from_secs_f64(count as f64 / pr.rate + 30.0);
    let r = wait_exit(&mut send, limit, "baseline sender", &slog).and_then(|_| {
        wait_exit(
            &mut recv,
            Duration::from_secs(25),
            "baseline receiver",
            &rlog,
        )
    });
    drop(send);
    drop(recv);
    if transport == "iox" {
        let _ = transport::clean_dead_nodes(&pr.rig.ipc);
    }
    let _ = std::fs::remove_file(&socket);
    r?;
    read_record(name, &out)
}

/// The bare five-stage chain: `bench_peer --role chain` for each stage of the pipeline,
/// on its CPU and at its priority, the rig's payloads, its wait, no work; the end to end
/// of each tick as stage 0 (the plant's place) saw it come back.
pub(super) fn run_chain(
    pr: &Prepared,
    dir: &Path,
    seconds: f64,
    segs: &mut Vec<Segment>,
) -> Result<Series> {
    say!("  bare five-stage chain ...");
    segment("chain", segs, || {
        let out = dir.join("chain.csv");
        let socket = dir.join("unused.sock");
        let count = ((seconds * pr.rate).round() as u64).max(WARMUP_SAMPLES + 10);
        let t = &pr.rig.timing;
        let mut peers = Vec::new();
        let r = start_and_finish(pr, dir, &out, &socket, count, t, &mut peers);
        drop(peers);
        // Whatever happened: a killed peer's iceoryx2 resources are cleaned.
        let _ = transport::clean_dead_nodes(&pr.rig.ipc);
        r?;
        read_record("chain".into(), &out)
    })
}

/// Starts the chain's stages into `peers` (the last first: each stage's subscriber is
/// there before its feeder) and waits for them to end (stage 0 ends the run; the others
/// pass its end marker on and exit).
fn start_and_finish(
    pr: &Prepared,
    dir: &Path,
    out: &Path,
    socket: &Path,
    count: u64,
    t: &float_shared::rig::TimingConfig,
    peers: &mut Vec<(Peer, PathBuf)>,
) -> Result<()> {
    for stage in (0..5u8).rev() {
        let i = stage as usize;
        let log = dir.join(format!("chain_{}.log", PIPELINE[i]));
        let args = PeerArgs {
            role: "chain",
            transport: "iox",
            out,
            socket,
            count,
            cpu: pr.cpus.map(|c| c[i]),
            fifo: t.priority_of(PIPELINE[i]),
            stage,
        }
        .to_args(pr);
        let ready = dir.join(format!("chain.csv.ready{stage}"));
        let _ = std::fs::remove_file(&ready);
        let p = peer(&args, &log)?;
        peers.push((p, log));
        let (p, log) = peers.last_mut().expect("just pushed");
        wait_ready(p, &ready, &format!("chain stage {stage}"), log)?;
    }
    let limit = Duration::from_secs_f64(count as f64 / pr.rate + 30.0);
    for (k, (p, log)) in peers.iter_mut().rev().enumerate() {
        let lim = if k == 0 {
            limit
        } else {
            Duration::from_secs(25)
        };
        wait_exit(p, lim, &format!("chain stage {k}"), log)?;
    }
    Ok(())
}

/// Phase 2: both baselines (iceoryx2, then the Unix socket) for each kind of hop, each a
/// segment of its own.
pub(super) fn run_baselines(
    pr: &Prepared,
    dir: &Path,
    kinds: &[HopKind],
    base_s: f64,
    segs: &mut Vec<Segment>,
) -> Result<Vec<(HopKind, Series, Series)>> {
    let mut bases: Vec<(HopKind, Series, Series)> = Vec::new();
    for k in kinds {
        say!("  baselines {} ...", k.describe());
        let iox = segment(&format!("iox {}", k.tag()), segs, || {
            baseline(pr, dir, "iox", *k, base_s)
        })?;
        let uds = segment(&format!("uds {}", k.tag()), segs, || {
            baseline(pr, dir, "uds", *k, base_s)
        })?;
        bases.push((*k, iox, uds));
    }
    Ok(bases)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hop_kinds_follow_the_placement() {
        let (of, kinds) = hop_kinds(Some([0, 1, 0, 1, 0]));
        assert_eq!(kinds, vec![HopKind::CrossCpu(0, 1), HopKind::SameCpu(0)]);
        assert_eq!(of[4], HopKind::SameCpu(0));
        assert_eq!(of[1], HopKind::CrossCpu(0, 1));
        let (_, kinds) = hop_kinds(None);
        assert_eq!(kinds, vec![HopKind::Unpinned]);
    }
}
