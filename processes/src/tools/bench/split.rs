//! `float bench --split`: the rig run as deployed over two or more hosts, each host's side
//! a `float up --host NAME` started through its `--via` command (`ip netns exec NS`, `ssh
//! robot-pc`; none: here), and the link measured twice in the same run: the rig's bridge
//! crossings and a bare zenoh round trip over the same endpoints.
//!
//! No clock is shared between hosts, so the figures that cross are taken clock-free:
//!
//! - **The tick's bridge crossings**: the end to end is on the plant's clock (its tick sent
//!   -> its valve command taken); from it go the parts each on one host's clock: every
//!   stage's own time (input taken -> output sent) and every hop that stays on one host
//!   (sent -> taken). What is left is the time the tick spent crossing between hosts:
//!   each crossing's bridge out (iceoryx2 -> zenoh), the link, the bridge in (zenoh ->
//!   iceoryx2, `.ready`) and the stage's wake-up.
//! - **The bare zenoh round trip** (`bridge-probe ping` on the plant's host, `pong` on the
//!   PSD acquisition's): a PSD frame's bytes out and a valve command's back, zenoh to
//!   zenoh, on the ping's clock, paced at the rig's rate, while the bridges are down.
//!
//! The hops the report marks "across hosts" subtract two hosts' stamps: they are right
//! only where the hosts share a clock (namespaces or containers on one machine).
//!
//! The recorder's host's run folder must be visible here (the same machine, or a shared
//! file system): the bench reads the tick records the recorder wrote there. The ping's round trips come back on its
//! standard output, so they need no shared files.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use float_shared::rig::processes::Role;
use float_shared::rig::sys::{child_dies_with_parent, send_signal, termination_requested, Signal};
use float_shared::rig::RigConfig;

use super::stats::{d, Series, Tick};
use crate::say;
use crate::tools::up::Outcome;

/// The roles of the stages of `PIPELINE`, in its order.
const STAGE_ROLES: [Role; 5] = [
    Role::Boundary,
    Role::Psd,
    Role::Estimator,
    Role::Supervisor,
    Role::Actuator,
];

/// How a split rig is benched: its hosts, how each is reached, where each stage runs.
#[derive(Debug, Clone)]
pub struct SplitPlan {
    /// The hosts of `[bridge.hosts]` that run processes.
    pub hosts: Vec<String>,
    /// Per host, the command its side is started through (empty: here).
    pub via: BTreeMap<String, Vec<String>>,
    /// The host of each stage of `PIPELINE`.
    pub stage_host: [String; 5],
    /// Per hop of the ring (stage i -> i + 1, the last back to the plant): whether it
    /// crosses between hosts.
    pub crosses: [bool; 5],
    /// The recorder's host (where every stage's tick records are written).
    pub recorder_host: String,
}

impl SplitPlan {
    /// The number of hops of a tick that cross between hosts.
    pub fn crossings(&self) -> usize {
        self.crosses.iter().filter(|c| **c).count()
    }

    /// The two ends of the first hop that crosses (the ping's host, the pong's): on the
    /// shipped split, the plant's and the PSD acquisition's.
    fn probe_hosts(&self) -> (&str, &str) {
        let i = self.crosses.iter().position(|c| *c).unwrap_or(0);
        (&self.stage_host[i], &self.stage_host[(i + 1) % 5])
    }
}

/// Parses `--via HOST=COMMAND` (the command split at white space).
pub fn parse_via(v: &str) -> Result<(String, Vec<String>), String> {
    let (h, c) = v
        .split_once('=')
        .ok_or_else(|| format!("--via must be HOST=COMMAND (got {v:?})"))?;
    let words: Vec<String> = c.split_whitespace().map(str::to_string).collect();
    if h.is_empty() || words.is_empty() {
        return Err(format!("--via must be HOST=COMMAND (got {v:?})"));
    }
    Ok((h.to_string(), words))
}

/// Checks that `rig` is split with its chain crossing between hosts and that every
/// `--via` names one of its hosts; the plan, or an error naming the file.
pub(super) fn plan(
    rig: &RigConfig,
    via: &[(String, Vec<String>)],
    file: &str,
) -> Result<SplitPlan, String> {
    let Some(b) = &rig.bridge else {
        return Err(format!(
            "--split: {file} has no [bridge] section (it runs on one host)"
        ));
    };
    let list = rig.process_list();
    let mut stage_host: [String; 5] = Default::default();
    for (i, role) in STAGE_ROLES.iter().enumerate() {
        let e = list
            .iter()
            .find(|e| e.role == *role)
            .ok_or_else(|| format!("--split: {file} has no process of role {}", role.name()))?;
        stage_host[i] = e.host.clone();
    }
    let crosses: [bool; 5] = std::array::from_fn(|i| stage_host[i] != stage_host[(i + 1) % 5]);
    let recorder_host = list
        .iter()
        .find(|e| e.role == Role::Recorder)
        .map(|e| e.host.clone())
        .ok_or_else(|| {
            format!("--split: {file} has no recorder: the bench reads the tick records it writes")
        })?;
    if !crosses.iter().any(|c| *c) {
        return Err(format!(
            "--split: in {file} the whole chain is on host {:?}: no tick crosses a bridge",
            stage_host[0]
        ));
    }
    let mut hosts: Vec<String> = b
        .hosts
        .keys()
        .filter(|h| list.iter().any(|e| &e.host == *h))
        .cloned()
        .collect();
    // The plant's host first: its side is started first.
    hosts.sort_by_key(|h| *h != stage_host[0]);
    let mut map = BTreeMap::new();
    for (h, c) in via {
        if !b.hosts.contains_key(h) {
            return Err(format!(
                "--via {h}=...: {h:?} is not a host of {file}'s [bridge.hosts] ({:?})",
                b.hosts.keys().collect::<Vec<_>>()
            ));
        }
        if map.insert(h.clone(), c.clone()).is_some() {
            return Err(format!("--via {h}=... given twice"));
        }
    }
    Ok(SplitPlan {
        hosts,
        via: map,
        stage_host,
        crosses,
        recorder_host,
    })
}

/// `program args` through `host`'s `--via` command, from this directory; it gets SIGTERM
/// if the bench dies.
fn side_command(plan: &SplitPlan, host: &str, program: &Path, args: &[OsString]) -> Command {
    let mut c = match plan.via.get(host) {
        Some(v) => {
            let mut c = Command::new(&v[0]);
            c.args(&v[1..]).arg(program);
            c
        }
        None => Command::new(program),
    };
    c.args(args).stdin(Stdio::null());
    // SAFETY: the hook makes only async-signal-safe calls (prctl, getppid).
    unsafe {
        use std::os::unix::process::CommandExt as _;
        c.pre_exec(child_dies_with_parent);
    }
    c
}

/// A binary of the rig beside `float`.
fn sibling(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the float binary")?;
    Ok(exe.with_file_name(name))
}

/// Starts a side, its output into `log`.
fn spawn_logged(mut c: Command, log: &Path, what: &str) -> Result<Child> {
    let f = std::fs::File::create(log).with_context(|| log.display().to_string())?;
    c.stdout(f.try_clone()?).stderr(f);
    c.spawn().with_context(|| format!("starting {what}"))
}

/// Waits for all `children` until `limit`, and at most `grace` after the first of them
/// ended (a side that died leaves the others nothing to do); on Ctrl-C or past either
/// they get SIGTERM, then, 10 s later, SIGKILL. Returns whether the bench was
/// interrupted.
fn wait_all(children: &mut [(String, Child)], limit: Duration, grace: Duration) -> bool {
    let t0 = Instant::now();
    let mut first_end: Option<Instant> = None;
    let mut termed: Option<Instant> = None;
    loop {
        let running = children
            .iter_mut()
            .map(|(_, c)| c.try_wait())
            .filter(|r| matches!(r, Ok(None)))
            .count();
        if running == 0 {
            return termination_requested();
        }
        if running < children.len() && first_end.is_none() {
            first_end = Some(Instant::now());
        }
        let over = t0.elapsed() > limit || first_end.is_some_and(|t| t.elapsed() > grace);
        if termed.is_none() && (termination_requested() || over) {
            for (_, c) in children.iter_mut() {
                if let Ok(None) = c.try_wait() {
                    // SIGTERM: `float up` stops its processes in order and cleans up.
                    let _ = send_signal(c.id(), Signal::Term);
                }
            }
            termed = Some(Instant::now());
        }
        if termed.is_some_and(|t| t.elapsed() > Duration::from_secs(10)) {
            for (_, c) in children.iter_mut() {
                let _ = c.kill();
                let _ = c.wait();
            }
            return termination_requested();
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Runs each host's side of `rig` (`float up RIG --host H --out DIR/H`) at once, each
/// stopping after `max_wall`; returns how the run ended and each host's run folder.
///
/// The outcome: interrupted if any side was, else the first side's that did not end at
/// the wall-time limit (the supervisor's host's for a finished scenario), else timed out.
pub(super) fn run_up(
    plan: &SplitPlan,
    rig: &Path,
    dir: &Path,
    max_wall: Duration,
    join_timeout: Duration,
) -> Result<(Outcome, BTreeMap<String, PathBuf>)> {
    std::fs::create_dir_all(dir).with_context(|| dir.display().to_string())?;
    let float = std::env::current_exe().context("locating the float binary")?;
    let mut children = Vec::new();
    let mut folders = BTreeMap::new();
    for h in &plan.hosts {
        let out = dir.join(h);
        let args: Vec<OsString> = vec![
            "up".into(),
            rig.into(),
            "--host".into(),
            h.into(),
            "--quiet".into(),
            "--max-wall".into(),
            format!("{}", max_wall.as_secs_f64()).into(),
            "--out".into(),
            out.clone().into(),
        ];
        let c = side_command(plan, h, &float, &args);
        let log = dir.join(format!("{h}.out"));
        match spawn_logged(c, &log, &format!("host {h:?}'s side")) {
            Ok(child) => children.push((h.clone(), child)),
            Err(e) => {
                wait_all(&mut children, Duration::ZERO, Duration::ZERO);
                return Err(e);
            }
        }
        folders.insert(h.clone(), out);
    }
    // Past the wall-time limit and the bridges' join, each side is given 30 s to stop;
    // once one has ended, the others the bridges' join and 30 s.
    let interrupted = wait_all(
        &mut children,
        max_wall + join_timeout + Duration::from_secs(30),
        join_timeout + Duration::from_secs(30),
    );
    if interrupted {
        return Ok((Outcome::Interrupted, folders));
    }
    let mut outcomes = Vec::new();
    for (h, mut c) in children {
        let status = c.wait()?;
        let summary = folders[&h].join("summary.toml");
        let oc = std::fs::read_to_string(&summary)
            .ok()
            .and_then(|t| t.parse::<toml::Table>().ok())
            .and_then(|t| crate::tools::summary::outcome_of(&t));
        match oc {
            Some(o) => outcomes.push(o),
            None => bail!(
                "host {h:?}'s side ended ({status}) without a summary.toml; see {}",
                dir.join(format!("{h}.out")).display()
            ),
        }
    }
    // A side the bench stopped says "interrupted": it overran, it was not Ctrl-C.
    for o in &mut outcomes {
        if *o == Outcome::Interrupted {
            *o = Outcome::TimedOut;
        }
    }
    let outcome = outcomes
        .iter()
        .find(|o| **o != Outcome::TimedOut && **o != Outcome::Done)
        .or_else(|| outcomes.iter().find(|o| **o == Outcome::Done))
        .cloned()
        .unwrap_or(Outcome::TimedOut);
    Ok((outcome, folders))
}

/// The bare zenoh round trip over the link: `bridge-probe pong` and `ping` on the two
/// ends of the first hop that crosses (the ping on the plant's host, the pong on the PSD
/// acquisition's, on the shipped split), `count` pings at `rate`; the round trips (ns).
pub(super) fn run_zenoh(
    plan: &SplitPlan,
    rig: &Path,
    dir: &Path,
    rate: f64,
    count: u64,
    join_timeout: Duration,
) -> Result<Series> {
    let probe = sibling("bridge-probe")?;
    let (ping_host, pong_host) = plan.probe_hosts();
    let common = |verb: &str, host: &str| -> Vec<OsString> {
        vec![
            verb.into(),
            "--rig".into(),
            rig.into(),
            "--host".into(),
            host.into(),
        ]
    };
    let run_s = join_timeout.as_secs_f64() + count as f64 / rate;
    let mut pong_args = common("pong", pong_host);
    pong_args.extend(["--seconds".into(), format!("{}", run_s + 30.0).into()]);
    let mut ping_args = common("ping", ping_host);
    ping_args.extend([
        "--rate".into(),
        format!("{rate}").into(),
        "--count".into(),
        count.to_string().into(),
        "--wait".into(),
        format!("{}", join_timeout.as_secs_f64()).into(),
    ]);
    let ping_log = std::fs::File::create(dir.join("zenoh_ping.out"))?;
    let pong = side_command(plan, pong_host, &probe, &pong_args);
    let mut probes = vec![(
        "pong".to_string(),
        spawn_logged(pong, &dir.join("zenoh_pong.out"), "bridge-probe pong")?,
    )];
    let mut ping = side_command(plan, ping_host, &probe, &ping_args);
    ping.stdout(Stdio::piped()).stderr(ping_log);
    let stdout = match ping.spawn().context("starting bridge-probe ping") {
        Ok(mut c) => {
            let out = c.stdout.take().expect("piped");
            probes.push(("ping".to_string(), c));
            out
        }
        Err(e) => {
            wait_all(&mut probes, Duration::ZERO, Duration::ZERO);
            return Err(e);
        }
    };
    // Its output read as it comes (a full pipe would stall it) while the two are waited
    // for: the pong stops when the ping says it is done; both are stopped past the time
    // the pings and the link's join take, or on Ctrl-C.
    let reader = std::thread::spawn(move || {
        let mut stdout = stdout;
        let mut text = String::new();
        let _ = std::io::Read::read_to_string(&mut stdout, &mut text);
        text
    });
    let interrupted = wait_all(
        &mut probes,
        Duration::from_secs_f64(run_s + 30.0),
        Duration::from_secs(5),
    );
    let text = reader.join().unwrap_or_default();
    if interrupted {
        bail!("interrupted");
    }
    if !probes[1].1.wait().is_ok_and(|s| s.success()) {
        bail!(
            "bridge-probe ping failed; see {}",
            dir.join("zenoh_ping.out").display()
        );
    }
    // Its round trips are the lines `rtt_ns=N` (zenoh's log shares the output).
    let ns = text
        .lines()
        .filter_map(|l| l.strip_prefix("rtt_ns="))
        .map(|v| {
            v.trim()
                .parse::<u64>()
                .map_err(|e| anyhow!("bridge-probe ping's round trip {v:?}: {e}"))
        })
        .collect::<Result<Vec<u64>>>()?;
    let mut csv = String::from("rtt_ns\n");
    for v in &ns {
        csv += &format!("{v}\n");
    }
    std::fs::write(dir.join("zenoh_rtt.csv"), csv)?;
    if ns.is_empty() {
        bail!(
            "none of the {count} pings was answered within its period; see {}",
            dir.join("zenoh_ping.out").display()
        );
    }
    say!(
        "  bare zenoh round trip: {} of {count} pings answered within their period",
        ns.len()
    );
    Ok(Series::new("zenoh_rtt", ns))
}

/// Per tick with every part on record: the time it spent crossing between hosts (the end
/// to end less every stage's own time and every hop that stays on one host).
pub(super) fn crossing_series(ticks: &[Tick], crosses: &[bool; 5]) -> Series {
    let mut ns = Vec::new();
    'tick: for t in ticks {
        let Some(p) = t.r[0] else { continue };
        let Some(e2e) = d(p.sent_ns, p.recv_ns) else {
            continue;
        };
        let mut local = 0u64;
        for i in 1..5 {
            let Some(r) = t.r[i] else { continue 'tick };
            let Some(own) = d(r.recv_ns, r.sent_ns) else {
                continue 'tick;
            };
            local += own;
        }
        for (i, c) in crosses.iter().enumerate() {
            if *c {
                continue;
            }
            let from = t.r[i].expect("every stage's record is there").sent_ns;
            let to = if i == 4 {
                p.recv_ns
            } else {
                t.r[i + 1].map_or(0, |r| r.recv_ns)
            };
            let Some(v) = d(from, to) else { continue 'tick };
            local += v;
        }
        if let Some(v) = e2e.checked_sub(local) {
            ns.push(v);
        }
    }
    Series::new("bridge", ns)
}

#[cfg(test)]
mod tests {
    use super::*;
    use float_shared::rig::timing::TickRecord;

    #[test]
    fn the_crossings_are_what_is_left_of_the_end_to_end_on_one_clock_each() {
        // The plant on one host (its clock at +1 s), the rest on another: the crossings
        // out (30 us) and back (50 us) whatever the offset between the clocks.
        let plant_at = 1_000_000_000u64;
        let host_at = 7_000_000_000u64;
        let rec = |recv, sent| TickRecord {
            recv_ns: recv,
            sent_ns: sent,
            ..TickRecord::default()
        };
        let t = Tick {
            r: [
                Some(rec(plant_at + 30_000 + 100_000 + 50_000, plant_at)),
                Some(rec(host_at, host_at + 20_000)),
                Some(rec(host_at + 25_000, host_at + 45_000)),
                Some(rec(host_at + 50_000, host_at + 70_000)),
                Some(rec(host_at + 80_000, host_at + 100_000)),
            ],
        };
        let crosses = [true, false, false, false, true];
        let s = crossing_series(&[t], &crosses);
        assert_eq!(s.ns, vec![80_000]);
        // A tick without the actuator's record is left out, not guessed.
        let mut u = t;
        u.r[4] = None;
        assert!(crossing_series(&[u], &crosses).ns.is_empty());
    }

    #[test]
    fn via_is_host_equals_command() {
        assert_eq!(
            parse_via("robot=ip netns exec r1").unwrap(),
            (
                "robot".into(),
                vec!["ip".into(), "netns".into(), "exec".into(), "r1".into()]
            )
        );
        assert!(parse_via("robot").is_err());
        assert!(parse_via("=ssh x").is_err());
        assert!(parse_via("robot=  ").is_err());
    }
}
