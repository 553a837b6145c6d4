//! One side of a bare one-way hop, for the baselines of `float bench`: a sender that
//! publishes one sample per period (as the plant ticks) and a receiver that waits for them
//! with a wait strategy of the rig and records when each arrived.
//!
//! ```text
//! bench_peer --role send|recv|chain --transport iox|uds --out FILE [--domain D]
//!            [--socket PATH] [--rate HZ] [--count N] [--wait event|spin|hybrid]
//!            [--spin-us US] [--cpu N] [--fifo PRIO] [--stage 0..4]
//! ```
//!
//! `chain` is one stage of the bare five-stage chain (iceoryx2 only): stage 0 stands for
//! the plant (publishes a tick per period and takes it back from stage 4, writing
//! `FILE`, CSV `seq,sent_ns,recv_ns`), stages 1-4 for the psd, the estimator, the
//! supervisor and the actuator (each takes its input and publishes its output at once,
//! no work). Each hop carries the rig's payload of that hop (`PsdFrame`, `Bulbs`,
//! `Estimate`, `SupervisorCommand`, `ValveCommand`); each stage writes `FILE.ready<N>`
//! once its ports are open.
//!
//! `iox` goes through the rig's own [`float_shared::rig::transport`] `Pub`/`Sub` (service
//! `float/bench/hop`, payload [`Estimate`], 440 bytes: the largest on the control path), so
//! the hop costs what one hop of the rig costs without the process's work. `uds` sends the
//! same 440 bytes as a Unix datagram. The receiver writes `FILE.ready` once it can receive,
//! then `FILE` (CSV `seq,sent_ns,recv_ns`) when the sender's end marker came or it gave up.

use std::io::Write;
use std::os::fd::AsRawFd;
use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use float_shared::rig::domain::{rig_defaults, Domain};
use float_shared::rig::read_iceoryx2_file;
use float_shared::rig::sys;
use float_shared::rig::transport::Payload;
use float_shared::rig::transport::RigNode;
use float_shared::rig::WaitMode;
use float_shared::wire::{
    Bulbs, Estimate, PsdFrame, Stamp, Stamped, SupervisorCommand, Topic, ValveCommand,
};

/// The service of the iceoryx2 hop.
const SERVICE: Topic<Estimate> = Topic::new("float/bench/hop");
/// The bytes of one sample (as the iceoryx2 payload).
const SIZE: usize = std::mem::size_of::<Estimate>();
/// The end marker's sequence number.
const END: u64 = u64::MAX;

/// The peer's command line.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "bench_peer",
    about = "One side of a bare hop for float bench's baselines"
)]
pub struct Args {
    /// `send`, `recv` or `chain`.
    #[arg(long, value_parser = ["send", "recv", "chain"])]
    role: String,
    /// With `chain`: the stage (0: the plant's place .. 4: the actuator's).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u8).range(0..5))]
    stage: u8,
    /// `iox` (the rig's iceoryx2 ports) or `uds` (a Unix datagram socket).
    #[arg(long, value_parser = ["iox", "uds"])]
    transport: String,
    /// The receiver's record (`seq,sent_ns,recv_ns`).
    #[arg(long)]
    out: PathBuf,
    /// The iceoryx2 domain.
    #[arg(long, default_value = "float_")]
    domain: String,
    /// The rig's iceoryx2 config file (none: the rig's own defaults).
    #[arg(long)]
    iceoryx2: Option<PathBuf>,
    /// The Unix socket's path.
    #[arg(long, default_value_os_t = std::env::temp_dir().join("float-bench.sock"))]
    socket: PathBuf,
    /// Samples per second.
    #[arg(long, default_value_t = 100.0, value_parser = positive)]
    rate: f64,
    /// Samples to send.
    #[arg(long, default_value_t = 1000)]
    count: u64,
    /// How the receiver waits: event, spin or hybrid.
    #[arg(long, default_value = "event", value_parser = wait_mode)]
    wait: WaitMode,
    /// With `hybrid`: how long to spin before blocking (us).
    #[arg(long = "spin-us", default_value_t = 50.0)]
    spin_us: f64,
    /// With `hybrid`: how long before the learned arrival to start polling (us).
    #[arg(long = "lead-us", default_value_t = 150.0)]
    lead_us: f64,
    /// The CPU to pin to (`none`: not pinned).
    #[arg(long, default_value = "none", value_parser = cpu)]
    cpu: Cpu,
    /// SCHED_FIFO priority and mlockall, as the rig's `[timing]` (0: off).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u8).range(0..=99))]
    fifo: u8,
}

fn positive(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("must be a number > 0 (got {s})")),
    }
}

fn wait_mode(s: &str) -> Result<WaitMode, String> {
    WaitMode::parse(s).ok_or_else(|| format!("expected event, spin or hybrid (got {s})"))
}

/// `--cpu`: a CPU number or `none` (a newtype, since clap reads an `Option` field as an
/// optional flag of the inner type).
#[derive(Clone, Copy, Debug)]
struct Cpu(Option<usize>);

fn cpu(s: &str) -> Result<Cpu, String> {
    match s {
        "none" => Ok(Cpu(None)),
        c => c
            .parse()
            .map(|c| Cpu(Some(c)))
            .map_err(|_| format!("not a CPU: {c}")),
    }
}

impl Args {
    fn spin(&self) -> Duration {
        Duration::from_secs_f64(self.spin_us.max(0.0) * 1e-6)
    }

    fn lead(&self) -> Duration {
        Duration::from_secs_f64(self.lead_us.max(0.0) * 1e-6)
    }

    /// The samples' period: they are paced at the rate, as the realtime rig's ticks.
    fn period(&self) -> Option<Duration> {
        Some(Duration::from_secs_f64(1.0 / self.rate))
    }

    /// The rig's domain: its iceoryx2 config file (or the rig's own defaults) with the
    /// bench's prefix.
    fn ipc_domain(&self) -> anyhow::Result<Domain> {
        let base = match &self.iceoryx2 {
            Some(p) => read_iceoryx2_file(p)?,
            None => rig_defaults(),
        };
        Ok(Domain::new(base, &self.domain)?)
    }
}

/// The peer's `main`: parses its command line (exit 2 on a bad one), places itself as
/// asked, runs its side of the hop; exit 1 on a failure.
pub fn main() -> ExitCode {
    sys::die_with_parent();
    sys::install_termination_handler();
    let a = <Args as clap::Parser>::parse();
    if let Cpu(Some(c)) = a.cpu {
        if let Err(e) = sys::pin_to_cpu(c) {
            eprintln!("bench_peer: {e}");
            return ExitCode::FAILURE;
        }
    }
    if a.fifo > 0 {
        if let Err(e) = sys::lock_memory().and_then(|_| sys::set_fifo(a.fifo)) {
            eprintln!("bench_peer: {e}");
            return ExitCode::FAILURE;
        }
    }
    let r = match (a.role.as_str(), a.transport.as_str()) {
        ("chain", _) => chain(&a),
        ("send", "iox") => send_iox(&a),
        ("recv", "iox") => recv_iox(&a),
        ("send", _) => send_uds(&a),
        _ => recv_uds(&a),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("bench_peer {} {}: {e:#}", a.role, a.transport);
            ExitCode::FAILURE
        }
    }
}

/// Sleeps until tick `k` of a clock started at `start` is due; returns when it was due.
fn sleep_until_due(start: Instant, period: Duration, k: u64) -> Instant {
    let due = start + period * k as u32;
    let now = Instant::now();
    if due > now {
        std::thread::sleep(due - now);
    }
    due
}

/// Calls `send(seq, sent_ns)` once per period, `count` times, then the end marker.
fn pace(a: &Args, mut send: impl FnMut(u64, u64) -> anyhow::Result<()>) -> anyhow::Result<()> {
    let period = Duration::from_secs_f64(1.0 / a.rate);
    let start = Instant::now();
    for k in 0..a.count {
        if sys::termination_requested() {
            break;
        }
        sleep_until_due(start, period, k);
        send(k, sys::now_ns())?;
    }
    // The receiver may have stopped at its count already: the markers may go nowhere.
    for _ in 0..3 {
        std::thread::sleep(Duration::from_millis(20));
        let _ = send(END, sys::now_ns());
    }
    Ok(())
}

fn send_iox(a: &Args) -> anyhow::Result<()> {
    let node = RigNode::new(&a.ipc_domain()?, "bench-send")?.with_wait(a.wait, a.spin());
    let p = node.publisher(&SERVICE)?;
    pace(a, |k, now| {
        let mut m = Estimate::default();
        m.stamp.tick = k;
        m.stamp.sent_ns = now;
        p.send(m)?;
        Ok(())
    })
}

/// The receiver's record, written at the end.
struct Record {
    rows: Vec<(u64, u64, u64)>,
    count: u64,
}

impl Record {
    fn new(a: &Args) -> Self {
        Self {
            rows: Vec::with_capacity(a.count as usize + 8),
            count: a.count,
        }
    }

    /// Records one arrival; returns whether the end marker came.
    fn got(&mut self, seq: u64, sent: u64, recv: u64) -> bool {
        if seq == END {
            return true;
        }
        self.rows.push((seq, sent, recv));
        self.rows.len() as u64 >= self.count
    }

    fn write(&self, a: &Args) -> anyhow::Result<()> {
        let mut f = std::io::BufWriter::new(std::fs::File::create(&a.out)?);
        writeln!(f, "seq,sent_ns,recv_ns")?;
        for (s, t, r) in &self.rows {
            writeln!(f, "{s},{t},{r}")?;
        }
        f.flush()?;
        Ok(())
    }
}

fn ready(a: &Args) -> anyhow::Result<()> {
    ready_as(a, "")
}

/// Writes `FILE.ready<suffix>`.
fn ready_as(a: &Args, suffix: &str) -> anyhow::Result<()> {
    let mut p = a.out.clone().into_os_string();
    p.push(format!(".ready{suffix}"));
    std::fs::write(p, b"ready\n")?;
    Ok(())
}

/// A payload of a hop of the chain: the rig's own type, stamped by the chain.
trait Link: Payload + Default + Stamped {
    fn set_stamp(&mut self, s: Stamp);
}

macro_rules! link {
    ($($t:ty),*) => {$(
        impl Link for $t {
            fn set_stamp(&mut self, s: Stamp) {
                self.stamp = s;
            }
        }
    )*};
}

link!(PsdFrame, Bulbs, Estimate, SupervisorCommand, ValveCommand);

/// The service of hop `i` of the chain (from stage `i` to stage `i + 1`, the last back
/// to stage 0).
fn hop(i: u8) -> String {
    format!("float/bench/chain/{i}")
}

/// One stage of the bare chain, with the rig's payload on each side.
fn chain(a: &Args) -> anyhow::Result<()> {
    let node = RigNode::new(&a.ipc_domain()?, &format!("bench-chain-{}", a.stage))?
        .with_wait(a.wait, a.spin())
        .with_prediction(a.period(), a.lead());
    match a.stage {
        0 => chain_head::<PsdFrame, ValveCommand>(a, &node),
        1 => chain_link::<PsdFrame, Bulbs>(a, &node),
        2 => chain_link::<Bulbs, Estimate>(a, &node),
        3 => chain_link::<Estimate, SupervisorCommand>(a, &node),
        _ => chain_link::<SupervisorCommand, ValveCommand>(a, &node),
    }
}

/// Stages 1-4: every input sample out again at once (its stamp kept, `sent_ns` new),
/// until the end marker passed or the run's time is over.
fn chain_link<I: Link, O: Link>(a: &Args, node: &RigNode) -> anyhow::Result<()> {
    let s = node.subscriber(&Topic::<I>::named(hop(a.stage - 1)))?;
    let p = node.publisher(&Topic::<O>::named(hop(a.stage)))?;
    ready_as(a, &a.stage.to_string())?;
    let end = give_up(a);
    while !sys::termination_requested() && Instant::now() < end {
        if !s.wait(Duration::from_millis(100))? {
            continue;
        }
        while let Some(m) = s.try_recv()? {
            let mut out = O::default();
            out.set_stamp(Stamp {
                sent_ns: sys::now_ns(),
                ..m.stamp()
            });
            p.send(out)?;
            if m.stamp().tick == END {
                return Ok(());
            }
        }
    }
    Ok(())
}

/// Stage 0: a tick per period as the realtime plant sends it, then the wait for that
/// tick's sample from stage 4 until the next tick is due; records when each came back.
fn chain_head<O: Link, I: Link>(a: &Args, node: &RigNode) -> anyhow::Result<()> {
    let p = node.publisher(&Topic::<O>::named(hop(0)))?;
    let s = node.subscriber(&Topic::<I>::named(hop(4)))?;
    ready_as(a, "0")?;
    let mut rec = Record::new(a);
    let period = Duration::from_secs_f64(1.0 / a.rate);
    let start = Instant::now();
    let take = |rec: &mut Record| -> anyhow::Result<()> {
        while let Some(m) = s.try_recv()? {
            let now = sys::now_ns();
            let st = m.stamp();
            rec.got(st.tick, st.tick_ns, now);
        }
        Ok(())
    };
    for k in 0..a.count {
        if sys::termination_requested() {
            break;
        }
        let due = sleep_until_due(start, period, k);
        let mut m = O::default();
        let t = sys::now_ns();
        m.set_stamp(Stamp {
            tick: k,
            // The tick's publication time rides along, so stage 0 knows it on return.
            tick_ns: t,
            sent_ns: t,
        });
        p.send(m)?;
        // Wait for this tick's return until the next tick is due.
        let next = due + period;
        loop {
            let left = next.saturating_duration_since(Instant::now());
            if left.is_zero() || !s.wait(left)? {
                break;
            }
            take(&mut rec)?;
            if rec.rows.last().is_some_and(|r| r.0 == k) {
                break;
            }
        }
    }
    let mut m = O::default();
    m.set_stamp(Stamp {
        tick: END,
        tick_ns: 0,
        sent_ns: sys::now_ns(),
    });
    p.send(m)?;
    let t = Instant::now();
    while t.elapsed() < Duration::from_millis(200) {
        if s.wait(Duration::from_millis(20))? {
            take(&mut rec)?;
        }
    }
    rec.write(a)
}

/// How long the receiver waits for the sender at most: its whole run and some.
fn give_up(a: &Args) -> Instant {
    Instant::now() + Duration::from_secs_f64(a.count as f64 / a.rate + 20.0)
}

fn recv_iox(a: &Args) -> anyhow::Result<()> {
    let node = RigNode::new(&a.ipc_domain()?, "bench-recv")?
        .with_wait(a.wait, a.spin())
        .with_prediction(a.period(), a.lead());
    let s = node.subscriber(&SERVICE)?;
    let mut rec = Record::new(a);
    ready(a)?;
    let end = give_up(a);
    'outer: while !sys::termination_requested() && Instant::now() < end {
        if !s.wait(Duration::from_millis(100))? {
            continue;
        }
        while let Some(m) = s.try_recv()? {
            let now = sys::now_ns();
            if rec.got(m.stamp.tick, m.stamp.sent_ns, now) {
                break 'outer;
            }
        }
    }
    rec.write(a)
}

fn send_uds(a: &Args) -> anyhow::Result<()> {
    let sock = UnixDatagram::unbound()?;
    sock.connect(&a.socket)?;
    let mut buf = [0u8; SIZE];
    pace(a, |k, now| {
        buf[..8].copy_from_slice(&k.to_le_bytes());
        buf[8..16].copy_from_slice(&now.to_le_bytes());
        sock.send(&buf)?;
        Ok(())
    })
}

/// A receive that does not block: the length, or None when nothing is there.
fn try_recv(sock: &UnixDatagram, buf: &mut [u8]) -> std::io::Result<Option<usize>> {
    // SAFETY: recv writes at most `buf.len()` bytes into the valid buffer it is given.
    let n = unsafe {
        libc::recv(
            sock.as_raw_fd(),
            buf.as_mut_ptr().cast(),
            buf.len(),
            libc::MSG_DONTWAIT,
        )
    };
    if n >= 0 {
        return Ok(Some(n as usize));
    }
    let e = std::io::Error::last_os_error();
    match e.kind() {
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::Interrupted => Ok(None),
        _ => Err(e),
    }
}

fn recv_uds(a: &Args) -> anyhow::Result<()> {
    let _ = std::fs::remove_file(&a.socket);
    let sock = UnixDatagram::bind(&a.socket)?;
    sock.set_read_timeout(Some(Duration::from_millis(100)))?;
    let mut rec = Record::new(a);
    ready(a)?;
    let end = give_up(a);
    let mut buf = [0u8; SIZE];
    let r = (|| -> anyhow::Result<()> {
        while !sys::termination_requested() && Instant::now() < end {
            let spin_until = match a.wait {
                WaitMode::Event => None,
                WaitMode::Spin => Some(Instant::now() + Duration::from_millis(100)),
                WaitMode::Hybrid => Some(Instant::now() + a.spin()),
            };
            let mut got = None;
            if let Some(t) = spin_until {
                while got.is_none() && Instant::now() < t && !sys::termination_requested() {
                    got = try_recv(&sock, &mut buf)?;
                    std::hint::spin_loop();
                }
            }
            if got.is_none() && a.wait != WaitMode::Spin {
                got = match sock.recv(&mut buf) {
                    Ok(n) => Some(n),
                    Err(e)
                        if matches!(
                            e.kind(),
                            std::io::ErrorKind::WouldBlock
                                | std::io::ErrorKind::TimedOut
                                | std::io::ErrorKind::Interrupted
                        ) =>
                    {
                        None
                    }
                    Err(e) => return Err(e.into()),
                };
            }
            let Some(n) = got else { continue };
            let now = sys::now_ns();
            if n < 16 {
                continue;
            }
            let seq = u64::from_le_bytes(buf[..8].try_into().unwrap());
            let sent = u64::from_le_bytes(buf[8..16].try_into().unwrap());
            if rec.got(seq, sent, now) {
                break;
            }
        }
        Ok(())
    })();
    let _ = std::fs::remove_file(&a.socket);
    r?;
    rec.write(a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    const BASE: [&str; 7] = [
        "bench_peer",
        "--role",
        "recv",
        "--transport",
        "iox",
        "--out",
        "r.csv",
    ];

    fn parse(extra: &[&str]) -> Result<Args, clap::Error> {
        Args::try_parse_from(BASE.iter().chain(extra))
    }

    #[test]
    fn the_command_lines_the_bench_gives_parse() {
        assert!(matches!(parse(&[]).unwrap().cpu, Cpu(None)));
        assert!(matches!(parse(&["--cpu", "none"]).unwrap().cpu, Cpu(None)));
        let a = parse(&["--cpu", "1", "--wait", "hybrid", "--fifo", "10"]).unwrap();
        assert!(matches!(a.cpu, Cpu(Some(1))));
        assert!(parse(&["--cpu", "x"]).is_err());
        assert!(parse(&["--fifo", "100"]).is_err());
        assert!(parse(&["--bogus"]).is_err());
    }
}
