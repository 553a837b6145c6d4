//! The rig split over two hosts: two network namespaces joined by a veth pair, each with
//! its own iceoryx2 domain, `float up --host robot` (the plant and its bridge) in one and
//! `float up --host host` (everything else) in the other, the real bridges between them
//! over zenoh.
//!
//! Needs root (network namespaces; `.ci/run` runs as root and installs iproute2). Without
//! it these tests fail and say so, unless `FLOAT_NO_NETNS=1` is set, which skips them
//! with a message.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use float_tests::{bin, float, processes_of, repo, shm_left, summary, wait_end};

const TMP: &str = env!("CARGO_TARGET_TMPDIR");

/// The realtime and lockstep cases run one at a time (the realtime one measures on the
/// wall clock; both load the machine's two cores).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Whether the netns tests may run here; `false`: skipped (FLOAT_NO_NETNS=1).
fn netns_allowed() -> bool {
    if std::env::var_os("FLOAT_NO_NETNS").is_some() {
        eprintln!("FLOAT_NO_NETNS is set: the network-namespace test is skipped");
        return false;
    }
    true
}

fn ip(args: &[&str]) {
    let out = Command::new("ip")
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("ip {args:?}: {e} (install iproute2)"));
    assert!(
        out.status.success(),
        "ip {args:?}: {} (network namespaces need root; FLOAT_NO_NETNS=1 skips these tests)",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Two namespaces, "host" (10.77.N.1) and "robot" (10.77.N.2), joined by a veth pair;
/// deleted on drop.
struct Net {
    ns: [String; 2],
    veth: [String; 2],
    addr: [String; 2],
}

impl Net {
    fn new(n: u8) -> Self {
        let id = std::process::id() % 100_000;
        let ns = [format!("fh{id}n{n}"), format!("fr{id}n{n}")];
        let veth = [format!("vh{id}n{n}"), format!("vr{id}n{n}")];
        let addr = [format!("10.77.{n}.1"), format!("10.77.{n}.2")];
        for s in &ns {
            let _ = Command::new("ip").args(["netns", "del", s]).output();
            ip(&["netns", "add", s]);
        }
        let net = Net { ns, veth, addr };
        ip(&[
            "link",
            "add",
            &net.veth[0],
            "type",
            "veth",
            "peer",
            "name",
            &net.veth[1],
        ]);
        for k in 0..2 {
            ip(&["link", "set", &net.veth[k], "netns", &net.ns[k]]);
            let cidr = format!("{}/24", net.addr[k]);
            ip(&["-n", &net.ns[k], "addr", "add", &cidr, "dev", &net.veth[k]]);
            ip(&["-n", &net.ns[k], "link", "set", &net.veth[k], "up"]);
            ip(&["-n", &net.ns[k], "link", "set", "lo", "up"]);
        }
        net
    }

    /// `program args` inside namespace `k` (0 host, 1 robot).
    fn cmd(&self, k: usize, program: &Path) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.ns[k]]).arg(program);
        c
    }

    /// The robot's end of the link down or up.
    fn link(&self, up: bool) {
        ip(&[
            "-n",
            &self.ns[1],
            "link",
            "set",
            &self.veth[1],
            if up { "up" } else { "down" },
        ]);
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        for s in &self.ns {
            let _ = Command::new("ip").args(["netns", "del", s]).output();
        }
    }
}

/// config/split_rig.toml with absolute paths to the scenario and the PSD calibration (a
/// `[psd]` table at its end).
fn shipped_split_rig() -> String {
    let text = std::fs::read_to_string(repo().join("config/split_rig.toml")).unwrap();
    let abs = |p: &str| format!("{:?}", repo().join(p).display().to_string());
    text.replace(
        "scenario = \"l_assembly.toml\"",
        &format!("scenario = {}", abs("config/l_assembly.toml")),
    ) + &format!(
        "\n[psd]\ncalibration = {}\n",
        abs("config/psd_calibration.toml")
    )
}

/// A split rig: config/split_rig.toml with this test's domains (one for the one-host
/// run, one per host), the link on `net`'s addresses, absolute paths, the clock and
/// extra process entries.
struct Split {
    dir: PathBuf,
    rig: PathBuf,
    domains: [String; 3],
}

impl Split {
    fn new(tag: &str, net: &Net, clock: &str, robot_listen: bool, extra: &str) -> Self {
        let dir = Path::new(TMP).join(format!("split-{tag}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let id = std::process::id();
        let domains = [
            format!("fs{id}{tag}_"),
            format!("fs{id}{tag}h_"),
            format!("fs{id}{tag}r_"),
        ];
        let at = |a: &str| format!("tcp/{a}:7447");
        let mut text = shipped_split_rig()
            .replace("domain = \"float_\"", &format!("domain = {:?}", domains[0]))
            .replace("\"float_host_\"", &format!("{:?}", domains[1]))
            .replace("\"float_robot_\"", &format!("{:?}", domains[2]))
            .replace("clock = \"lockstep\"", &format!("clock = {clock:?}"))
            .replace("tcp/10.77.0.1:7447", &at(&net.addr[0]));
        if robot_listen {
            text = text.replace(
                "[bridge.hosts.robot]\n",
                &format!(
                    "[bridge.hosts.robot]\nlisten = [\"tcp/{}:7448\"]\n",
                    net.addr[1]
                ),
            );
        }
        text += extra;
        let rig = dir.join("rig.toml");
        std::fs::write(&rig, text).unwrap();
        Split { dir, rig, domains }
    }

    /// `float up` of `host` (None: the whole rig here) in `net`'s namespace for it, into
    /// the run folder `run`, started; its output goes to `run.out`.
    fn spawn(&self, net: Option<&Net>, host: Option<&str>, run: &str, max_wall: &str) -> Child {
        let float = bin("float");
        let mut c = match (net, host) {
            (Some(n), Some(h)) => n.cmd(usize::from(h == "robot"), &float),
            _ => Command::new(&float),
        };
        c.args([
            "up",
            self.rig.to_str().unwrap(),
            "--quiet",
            "--max-wall",
            max_wall,
        ])
        .arg("--out")
        .arg(self.dir.join(run));
        if let Some(h) = host {
            c.args(["--host", h]);
        }
        let log = std::fs::File::create(self.dir.join(format!("{run}.out"))).unwrap();
        c.current_dir(repo())
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .expect("start float up")
    }

    fn out(&self, run: &str) -> String {
        std::fs::read_to_string(self.dir.join(format!("{run}.out"))).unwrap_or_default()
    }

    fn log(&self, run: &str, process: &str) -> String {
        std::fs::read_to_string(self.dir.join(run).join(format!("{process}.log")))
            .unwrap_or_default()
    }

    /// No process of the rig alive, no shared memory of any of its domains left (but
    /// iceoryx2's small management file of a domain, kept by design).
    fn assert_clean(&self) {
        let alive = processes_of(&self.rig);
        assert!(alive.is_empty(), "processes left behind: {alive:?}");
        let left: Vec<String> = self.domains.iter().flat_map(|d| shm_left(d)).collect();
        assert!(left.is_empty(), "shared memory left behind: {left:?}");
    }
}

impl Drop for Split {
    fn drop(&mut self) {
        if !std::thread::panicking() && std::env::var_os("FLOAT_KEEP_TEST_RUNS").is_none() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// The files of a run that are the same in every lockstep run of one rig.
const DETERMINISTIC: [&str; 7] = [
    "boundary.bin",
    "bodies.csv",
    "systems.csv",
    "estimates.csv",
    "actuation.csv",
    "events.csv",
    "plant_events.csv",
];

#[test]
fn the_l_assembly_split_over_two_namespaces_records_what_one_host_records_and_a_stranger_cannot_open_the_valves(
) {
    if !netns_allowed() {
        return;
    }
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let net = Net::new(1);
    let split = Split::new("lock", &net, "lockstep", true, "");
    // The same rig file on one host: the reference.
    let mut one = split.spawn(None, None, "one", "600");
    assert_eq!(
        wait_end(&mut one, Duration::from_secs(620)),
        Some(0),
        "{}",
        split.out("one")
    );
    let t = Instant::now();
    let mut host = split.spawn(Some(&net), Some("host"), "host", "900");
    std::thread::sleep(Duration::from_millis(500));
    let mut robot = split.spawn(Some(&net), Some("robot"), "robot", "900");
    // A third peer, not in the allow-list, on the robot's endpoint: valve commands opening
    // every valve, stamped with every tick of the run in turn, for the run's first 10 s.
    let probe = net
        .cmd(0, &bin("bridge-probe"))
        .args(["put", "--connect", &format!("tcp/{}:7448", net.addr[1])])
        .args([
            "--key",
            "float/hw/valves",
            "--ticks",
            "13000",
            "--seconds",
            "10",
        ])
        .output()
        .expect("run bridge-probe");
    let rc_host = wait_end(&mut host, Duration::from_secs(920));
    let rc_robot = wait_end(&mut robot, Duration::from_secs(60));
    let wall = t.elapsed().as_secs_f64();
    assert_eq!(
        (rc_host, rc_robot),
        (Some(0), Some(0)),
        "host:\n{}\nrobot:\n{}\nrobot bridge:\n{}",
        split.out("host"),
        split.out("robot"),
        split.log("robot", "robot-bridge")
    );
    split.assert_clean();
    assert!(
        probe.status.success(),
        "{}",
        String::from_utf8_lossy(&probe.stderr)
    );
    for f in DETERMINISTIC {
        let a = std::fs::read(split.dir.join("one").join(f)).unwrap();
        let b = std::fs::read(split.dir.join("host").join(f)).unwrap();
        assert!(
            a == b,
            "{f} of the split run differs from the one-host run's"
        );
    }
    let s = summary(&split.dir.join("host"));
    assert_eq!(s["outcome"].as_str(), Some("done"));
    // The stranger: refused by the robot's bridge (zenoh's access control found no subject
    // for it; the bridge names it), and the run above is the one-host run to the byte, so
    // none of its commands was applied.
    let log = split.log("robot", "robot-bridge");
    assert!(
        log.contains("did not match any configured ACL subject"),
        "{log}"
    );
    assert!(log.contains("rejected peer"), "{log}");
    println!(
        "split L assembly (lockstep, 2 namespaces): {} files byte-identical to the one-host \
         run, {wall:.1} s wall; {}",
        DETERMINISTIC.len(),
        String::from_utf8_lossy(&probe.stdout).trim()
    );
}

/// One row of the plant's `actuation.csv`.
#[derive(Debug, Clone, Copy)]
struct Act {
    tick: u64,
    fresh: bool,
    safe: bool,
    open_s: f64,
    held: bool,
}

fn actuation(dir: &Path) -> Vec<Act> {
    let mut rd = csv::Reader::from_path(dir.join("actuation.csv")).unwrap();
    let h: Vec<String> = rd.headers().unwrap().iter().map(String::from).collect();
    let col = |n: &str| h.iter().position(|c| c == n).unwrap();
    let (t, fr, sf, op, hd) = (
        col("tick"),
        col("fresh"),
        col("safe"),
        col("valves_open_s"),
        col("joints_held"),
    );
    rd.records()
        .map(|r| {
            let r = r.unwrap();
            Act {
                tick: r[t].parse().unwrap(),
                fresh: &r[fr] == "1",
                safe: &r[sf] == "1",
                open_s: r[op].parse().unwrap(),
                held: &r[hd] == "1",
            }
        })
        .collect()
}

#[test]
fn a_cut_link_closes_the_valves_within_two_periods_the_supervisor_holds_and_the_run_resumes() {
    if !netns_allowed() {
        return;
    }
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let net = Net::new(2);
    // A recorder on the robot as an observer keeps the plant's own record through the cut
    // (what crosses while the link is down is lost, by design: stale).
    let split = Split::new(
        "cut",
        &net,
        "realtime",
        false,
        "\n[[process]]\nname = \"robot-recorder\"\ncommand = \"recorder\"\nrole = \"observer\"\n\
         ready = \"float/recorder/health\"\nhost = \"robot\"\nafter = [\"robot-bridge\"]\n",
    );
    // The robot's bridge a zenoh client here (it connects only), the host's a peer.
    let text = std::fs::read_to_string(&split.rig).unwrap();
    let text = text.replace(
        "[bridge.hosts.robot]\n",
        "[bridge.hosts.robot]\nmode = \"client\"\n",
    );
    std::fs::write(&split.rig, text).unwrap();
    let mut host = split.spawn(Some(&net), Some("host"), "host", "14");
    std::thread::sleep(Duration::from_millis(500));
    let mut robot = split.spawn(Some(&net), Some("robot"), "robot", "14");
    // Into the first propulsion (it runs from 4 s), then the link down for 1 s.
    let robot_run = split.dir.join("robot");
    let t = Instant::now();
    while actuation_rows(&robot_run) < 600 && t.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let cut_at = actuation_rows(&robot_run);
    assert!(
        cut_at >= 600,
        "the plant did not reach tick 600: {}",
        split.out("robot")
    );
    net.link(false);
    std::thread::sleep(Duration::from_secs(1));
    net.link(true);
    let rc_host = wait_end(&mut host, Duration::from_secs(60));
    let rc_robot = wait_end(&mut robot, Duration::from_secs(60));
    split.assert_clean();
    // Both end at their wall-time limit (the assembly takes 120 s; the run resumed).
    let (sh, sr) = (summary(&split.dir.join("host")), summary(&robot_run));
    assert_eq!(sh["outcome"].as_str(), Some("timed_out"), "{rc_host:?}");
    assert_eq!(sr["outcome"].as_str(), Some("timed_out"), "{rc_robot:?}");
    let act = actuation(&robot_run);
    // The cut: the last fresh command before the longest run of stale ticks after it.
    let stale: Vec<u64> = act
        .iter()
        .filter(|a| a.tick >= cut_at && !a.fresh)
        .map(|a| a.tick)
        .collect();
    let first_stale = *stale
        .first()
        .expect("no stale tick: the cut did not reach the plant");
    let last_fresh = first_stale - 1;
    let row = |tick: u64| act.iter().find(|a| a.tick == tick).copied().unwrap();
    // The driver's dead-man (2 periods): the safe command from the second tick on, every
    // valve closed (their 2 ms closing delay included) and the joints held by the third.
    assert!(row(last_fresh + 2).safe, "{:?}", row(last_fresh + 2));
    assert!(
        (last_fresh + 3..last_fresh + 80).all(|k| row(k).open_s == 0.0 && row(k).held),
        "not safe during the cut"
    );
    // It resumed: a fresh command that opens a valve or moves a joint after the cut.
    let resumed = act
        .iter()
        .find(|a| a.tick > last_fresh + 100 && a.fresh && !a.safe)
        .map(|a| a.tick)
        .expect("the actuation never resumed after the link came back");
    // Before and after the cut, each tick's command reached the plant within its period
    // (until the host's side stopped at its time limit: its last fresh command).
    let end = act
        .iter()
        .filter(|a| a.fresh)
        .map(|a| a.tick)
        .max()
        .unwrap();
    let late: Vec<u64> = act
        .iter()
        .filter(|a| a.tick > 50 && a.tick <= end && !a.fresh)
        .filter(|a| a.tick < first_stale || a.tick > resumed)
        .map(|a| a.tick)
        .collect();
    let outside = end - 50 - (resumed - first_stale);
    assert!(
        (late.len() as f64) < 0.01 * outside as f64,
        "{} of {outside} ticks without their command: {late:?}",
        late.len()
    );
    // The supervisor held through the cut (no estimates came) and went on: its resume
    // event, stamped after the link came back.
    let events = std::fs::read_to_string(split.dir.join("host").join("events.csv")).unwrap();
    let held = events.lines().find(|l| {
        let t: f64 = l
            .split(',')
            .next()
            .and_then(|t| t.parse().ok())
            .unwrap_or(0.0);
        l.contains("without estimates") && t > first_stale as f64 * 0.01
    });
    assert!(held.is_some_and(|l| l.contains("resume after")), "{events}");
    let bridge = split.log("robot", "robot-bridge");
    assert!(bridge.contains("link to \"host\" down"), "{bridge}");
    assert!(bridge.contains("link to \"host\" up"), "{bridge}");
    println!(
        "link cut at plant tick {first_stale} for 1 s (realtime, 2 namespaces, the robot a \
         zenoh client): safe command \
         at tick {}, valves closed and joints held from tick {}; resumed at tick {resumed} \
         ({} ticks after the cut); {} of {outside} ticks outside it without their command",
        last_fresh + 2,
        last_fresh + 3,
        resumed - first_stale,
        late.len()
    );
}

/// Rows of the robot's `actuation.csv` so far (the recorder writes it as it goes).
fn actuation_rows(dir: &Path) -> u64 {
    std::fs::read(dir.join("actuation.csv"))
        .map(|b| b.iter().filter(|c| **c == b'\n').count() as u64)
        .unwrap_or(0)
        .saturating_sub(1)
}

/// `float up --check` of a split rig changed by `edit`: its exit code and stderr.
fn check(tag: &str, edit: impl Fn(String) -> String) -> (Option<i32>, String) {
    let dir = Path::new(TMP).join(format!("split-check-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rig = dir.join("rig.toml");
    std::fs::write(&rig, edit(shipped_split_rig())).unwrap();
    let out: Output = float(&["up", rig.to_str().unwrap(), "--check"]);
    let _ = std::fs::remove_dir_all(&dir);
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_bad_split_rig_is_refused_by_check_naming_the_field() {
    let (code, err) = check("ok", |t| t);
    assert_eq!(code, Some(0), "{err}");
    type Edit = Box<dyn Fn(String) -> String>;
    let cases: [(&str, Edit, &str); 6] = [
        (
            "no-service",
            Box::new(|t| t.replace("\"float/hw/servos\",", "\"float/hw/servos\", \"float/hw/nozzles\",")),
            "bridge.services[8]: \"float/hw/nozzles\" is not a service any process of the rig publishes",
        ),
        (
            "conflict",
            Box::new(|t| {
                t.replace(
                    "\"float/hw/valves\",",
                    "{ name = \"float/hw/valves\", from = \"robot\" },",
                )
            }),
            "bridge.services[6].from: \"float/hw/valves\" from \"robot\" conflicts with its publisher \"actuator\" on \"host\"",
        ),
        (
            "endpoint",
            Box::new(|t| t.replace("listen = [\"tcp/10.77.0.1:7447\"]", "listen = [\"tcp/10.77.0.1\"]")),
            "bridge.hosts.host.listen[0]: \"tcp/10.77.0.1\": no :PORT",
        ),
        (
            "cert",
            Box::new(|t| {
                t.replace("tcp/", "tls/")
                    .replace("[bridge.hosts.host]", "[bridge.tls]\nca = \"/nonexistent/ca.pem\"\n\n[bridge.hosts.host]\ncert = \"host.pem\"\nkey = \"host.key\"")
            }),
            "bridge.hosts.host.cert: ",
        ),
        (
            "unbridged",
            Box::new(|t| t.replace("    \"float/hw/valves\",\n", "")),
            "bridge.services: \"float/hw/valves\" is read by process[7] \"plant\" on \"robot\" and published by \"actuator\" on \"host\": list it",
        ),
        (
            "host",
            Box::new(|t| t.replacen("host = \"robot\"", "host = \"rover\"", 1)),
            "process[6].host: \"rover\" is not a host of [bridge.hosts]",
        ),
    ];
    for (tag, edit, want) in cases {
        let (code, err) = check(tag, edit);
        assert_eq!(code, Some(2), "{tag}: {err}");
        assert!(err.contains(want), "{tag}: {want:?} not in {err}");
    }
    // A missing CA names its field too.
    let (_, err) = check("ca", |t| {
        t.replace("tcp/", "tls/").replace(
            "[bridge.hosts.host]",
            "[bridge.tls]\nca = \"/nonexistent/ca.pem\"\n\n[bridge.hosts.host]",
        )
    });
    assert!(
        err.contains("bridge.tls.ca: /nonexistent/ca.pem does not exist"),
        "{err}"
    );
}

/// A CA and a certificate per host (common name = the host's name), made with openssl
/// in `dir`.
fn certificates(dir: &Path) {
    let run = |args: &[&str]| {
        let out = Command::new("openssl")
            .args(args)
            .current_dir(dir)
            .output()
            .expect("openssl (install it)");
        assert!(
            out.status.success(),
            "openssl {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    run(&[
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "ca.key",
        "-out",
        "ca.pem",
        "-days",
        "2",
        "-subj",
        "/CN=float-test-ca",
    ]);
    for h in ["host", "robot"] {
        let ext = dir.join(format!("{h}.ext"));
        std::fs::write(
            &ext,
            format!(
                "subjectAltName=DNS:{h}\nbasicConstraints=CA:FALSE\n\
                 keyUsage=digitalSignature,keyEncipherment\n\
                 extendedKeyUsage=serverAuth,clientAuth\n"
            ),
        )
        .unwrap();
        let (key, csr, pem) = (format!("{h}.key"), format!("{h}.csr"), format!("{h}.pem"));
        run(&[
            "req",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-keyout",
            &key,
            "-out",
            &csr,
            "-subj",
            &format!("/CN={h}"),
        ]);
        run(&[
            "x509",
            "-req",
            "-in",
            &csr,
            "-CA",
            "ca.pem",
            "-CAkey",
            "ca.key",
            "-CAcreateserial",
            "-out",
            &pem,
            "-days",
            "2",
            "-extfile",
            ext.to_str().unwrap(),
        ]);
    }
}

#[test]
fn over_tls_the_bridges_link_and_a_peer_without_a_certificate_cannot_join() {
    if !netns_allowed() {
        return;
    }
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let net = Net::new(3);
    let split = Split::new("tls", &net, "lockstep", false, "");
    certificates(&split.dir);
    let text = std::fs::read_to_string(&split.rig).unwrap();
    let text = text.replace("tcp/", "tls/").replace(
        "[bridge.hosts.host]\n",
        "[bridge.tls]\nca = \"ca.pem\"\n\n[bridge.hosts.host]\ncert = \"host.pem\"\nkey = \"host.key\"\n",
    );
    let text = text.replace(
        "[bridge.hosts.robot]\n",
        "[bridge.hosts.robot]\ncert = \"robot.pem\"\nkey = \"robot.key\"\n",
    );
    std::fs::write(&split.rig, text).unwrap();
    // The host first: its bridge waits for the robot's. Meanwhile a peer with no
    // certificate tries the host's TLS endpoint.
    let mut host = split.spawn(Some(&net), Some("host"), "host", "24");
    std::thread::sleep(Duration::from_millis(1000));
    let probe = net
        .cmd(0, &bin("bridge-probe"))
        .args(["put", "--connect", &format!("tls/{}:7447", net.addr[0])])
        .args(["--key", "float/hw/valves", "--seconds", "2"])
        .output()
        .expect("run bridge-probe");
    let mut robot = split.spawn(Some(&net), Some("robot"), "robot", "14");
    wait_end(&mut host, Duration::from_secs(60));
    wait_end(&mut robot, Duration::from_secs(60));
    split.assert_clean();
    let (hb, rb) = (
        split.log("host", "host-bridge"),
        split.log("robot", "robot-bridge"),
    );
    assert!(hb.contains("joined {\"robot\"}"), "{hb}");
    assert!(rb.contains("joined {\"host\"}"), "{rb}");
    // The lockstep run went on over the TLS link until the time limit. (Not as fast as
    // over TCP: zenoh 1.10's TLS link drops and comes back about 0.1 s after it is made
    // and every 10 s or so after ("TX task failed: handshake not complete"), and in
    // lockstep a sample lost then holds a tick for the lockstep timeout.)
    let s = summary(&split.dir.join("host"));
    assert_eq!(
        s["outcome"].as_str(),
        Some("timed_out"),
        "{}",
        split.out("host")
    );
    let ticks = std::fs::read_to_string(split.dir.join("host").join("actuation.csv"))
        .unwrap()
        .lines()
        .count();
    assert!(ticks > 50, "only {ticks} ticks crossed the TLS link");
    // The peer without a certificate never got a session.
    let said = String::from_utf8_lossy(&probe.stderr);
    assert!(
        !probe.status.success() && said.contains("no peer"),
        "{said}"
    );
    assert!(
        hb.contains("UnknownCA"),
        "the refused handshake is not in the log: {hb}"
    );
    let drops = hb.matches("link to \"robot\" down").count();
    println!(
        "split rig over mutual TLS: {ticks} lockstep ticks crossed in 14 s (the link dropped \
         and came back {drops} times); a peer without a \
         certificate: {}",
        said.trim()
    );
}

/// One column of a CSV file, by name, as numbers (empty cells left out).
fn csv_column(path: &Path, name: &str) -> Vec<Option<u64>> {
    let mut rd = csv::Reader::from_path(path).unwrap();
    let h = rd.headers().unwrap().clone();
    let i = h
        .iter()
        .position(|c| c == name)
        .unwrap_or_else(|| panic!("{name} not in {}", path.display()));
    rd.records()
        .map(|r| r.unwrap()[i].parse::<u64>().ok())
        .collect()
}

#[test]
fn float_bench_on_a_split_rig_measures_the_bridge_crossings_beside_a_bare_zenoh_round_trip() {
    if !netns_allowed() {
        return;
    }
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let net = Net::new(4);
    let split = Split::new("bench", &net, "lockstep", false, "");
    let out = split.dir.join("bench");
    let via = |k: usize, h: &str| format!("{h}=ip netns exec {}", net.ns[k]);
    let (rate, duration, baseline) = (100.0, 2.0, 0.5);
    let run = Command::new(bin("float"))
        .args(["bench", split.rig.to_str().unwrap(), "--split"])
        .args(["--via", &via(0, "host"), "--via", &via(1, "robot")])
        .args(["--duration", &duration.to_string()])
        .args(["--baseline-duration", &baseline.to_string()])
        .args(["--skip-lockstep", "--out", out.to_str().unwrap()])
        .current_dir(repo())
        .output()
        .expect("run float bench");
    let text = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    split.assert_clean();
    let b: toml::Table = std::fs::read_to_string(out.join("bench.toml"))
        .unwrap()
        .parse()
        .unwrap();
    // Every tick of the duration measured, counted from the first that was actuated
    // (the plant ticks from when the bridges joined, the far side may still be starting).
    let cycles = b["cycles"].as_integer().unwrap();
    assert_eq!(cycles, (rate * duration) as i64, "{text}");
    // The bare zenoh hop: every ping answered within its period.
    let rtt = csv_column(&out.join("zenoh_rtt.csv"), "rtt_ns");
    assert_eq!(rtt.len(), (rate * baseline) as usize, "{text}");
    assert!(rtt.iter().all(|v| v.is_some_and(|v| v > 0)));
    for k in ["bridge", "zenoh_rtt", "e2e"] {
        assert!(b["p50_ns"][k].as_integer().unwrap() > 0, "{k}: {text}");
    }
    assert!(b["bridge_over_zenoh_p50"].as_float().unwrap() > 0.0);
    assert!(text.contains("the tick's 2 bridge crossings"), "{text}");
    assert!(text.contains("hop 1 plant->psd (sent -> sent) [across hosts]"));
    // The crossings were taken without a shared clock (the end to end on the robot's,
    // each host's own parts on its own). The namespaces do share one, so here they can
    // also be taken directly, per tick: the frame's way to the PSD acquisition plus the
    // valve command's way back to the plant, from the raw stamps.
    let col = |n: &str| csv_column(&out.join("ticks.csv"), n);
    let (plant_sent, psd_recv, act_recv, act_sent, plant_recv) = (
        col("plant_sent_ns"),
        col("psd_recv_ns"),
        col("actuator_recv_ns"),
        col("actuator_sent_ns"),
        col("plant_recv_ns"),
    );
    // A tick the actuator answered without its command (recv 0) has no crossings.
    let mut direct: Vec<u64> = (0..plant_sent.len())
        .filter_map(|i| {
            act_recv[i].filter(|r| *r > 0)?;
            let out = psd_recv[i]? - plant_sent[i]?;
            let back = plant_recv[i]?.checked_sub(act_sent[i]?)?;
            Some(out + back)
        })
        .collect();
    direct.sort_unstable();
    let mut taken: Vec<u64> = std::fs::read_to_string(out.join("samples.csv"))
        .unwrap()
        .lines()
        .filter_map(|l| l.strip_prefix("bridge,"))
        .map(|v| v.parse().unwrap())
        .collect();
    taken.sort_unstable();
    // Every cycle but a missed one (no valve command, or the actuator without its
    // command: a loaded host can miss one) has its crossings.
    let missed = b["missed"].as_integer().unwrap();
    assert_eq!(taken.len() as i64, cycles - missed, "{text}");
    assert_eq!(
        taken, direct,
        "the clock-free crossings differ from the direct ones"
    );
    println!(
        "float bench --split (2 namespaces): {cycles} cycles; the tick's bridge crossings p50 \
         {} us, the bare zenoh round trip p50 {} us",
        b["p50_ns"]["bridge"].as_integer().unwrap() / 1000,
        b["p50_ns"]["zenoh_rtt"].as_integer().unwrap() / 1000
    );
}

#[test]
fn float_bench_split_refuses_a_rig_on_one_host_and_an_unknown_via_host() {
    let out = float(&["bench", "config/rig.toml", "--split"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--split: config/rig.toml has no [bridge] section"),
        "{err}"
    );
    let out = float(&[
        "bench",
        "config/split_rig.toml",
        "--split",
        "--via",
        "rover=ssh rover",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--via rover=...: \"rover\" is not a host"),
        "{err}"
    );
    let out = float(&["bench", "config/split_rig.toml", "--via", "robot=ssh robot"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--via needs --split"), "{err}");
}
