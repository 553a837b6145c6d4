//! Support for the integration tests: finding the real binaries, scratch folders, and
//! reading the record files.
//!
//! The binaries are built by `cargo test --workspace` (each package with binaries has an
//! integration test, so cargo builds them before any test runs) into the same target
//! folder as the test executables.

#![warn(missing_docs)]

pub mod cheader;
pub mod record_check;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output};

/// Path of a workspace binary (`float`, `plant`, ...), next to the test executable's
/// folder.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    let dir = exe.parent().and_then(|d| d.parent()).expect("target dir");
    let p = dir.join(name);
    assert!(
        p.exists(),
        "{} not built: run the tests with `cargo test --workspace`",
        p.display()
    );
    p
}

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A scratch folder removed on drop.
pub struct Scratch(pub PathBuf);

impl Scratch {
    /// A new empty folder named after the test.
    pub fn new(name: &str) -> Self {
        let p = std::env::temp_dir().join(format!("float-test-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Scratch(p)
    }
    /// A path inside.
    pub fn join(&self, s: &str) -> PathBuf {
        self.0.join(s)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs `float` with arguments, from the repository root.
pub fn float(args: &[&str]) -> Output {
    Command::new(bin("float"))
        .args(args)
        .current_dir(repo())
        .output()
        .expect("run float")
}

pub use float_shared::records::BodyRow;

/// The rows of a bodies-format file (`bodies.csv` or `systems.csv`, read with the
/// records module's schema), as (header, time-ordered groups of (name, row)).
pub fn read_bodies(path: &Path) -> (String, Vec<Vec<(String, BodyRow)>>) {
    let dir = path.parent().expect("a file in a folder");
    let table = match path.file_name().and_then(|n| n.to_str()) {
        Some("systems.csv") => float_shared::records::SYSTEMS,
        _ => float_shared::records::BODIES,
    };
    let groups = float_shared::records::read_groups(&table, dir)
        .unwrap_or_else(|e| panic!("{e}"))
        .into_iter()
        .map(|g| g.into_iter().map(|r| (r.name.clone(), r)).collect())
        .collect();
    (table.header_line(), groups)
}

/// The rows of a numeric CSV file with a header: (header, rows).
pub fn read_numeric(path: &Path) -> (String, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let header = text.lines().next().unwrap_or("").to_string();
    let mut rd = csv::Reader::from_reader(text.as_bytes());
    let rows = rd
        .records()
        .map(|r| {
            r.unwrap()
                .iter()
                .map(|x| x.parse::<f64>().unwrap())
                .collect()
        })
        .collect();
    (header, rows)
}

/// The rows of `events.csv` as maps from column name to text.
pub fn read_events(path: &Path) -> Vec<BTreeMap<String, String>> {
    let mut rd = csv::Reader::from_path(path).unwrap();
    let h: Vec<String> = rd.headers().unwrap().iter().map(str::to_string).collect();
    rd.records()
        .map(|r| {
            let r = r.unwrap();
            h.iter()
                .cloned()
                .zip(r.iter().map(str::to_string))
                .collect()
        })
        .collect()
}

/// A rig file for a test: its own iceoryx2 domain, absolute paths, a scratch folder
/// under `base` (the test's `CARGO_TARGET_TMPDIR`).
pub struct TestRig {
    /// The scratch folder.
    pub dir: PathBuf,
    /// The rig file.
    pub rig: PathBuf,
    /// Its iceoryx2 domain.
    pub domain: String,
}

impl TestRig {
    /// A rig with `extra` TOML after the top-level keys (before `[psd]`), on the shipped
    /// L assembly or on the scenario text given.
    pub fn new(base: &str, tag: &str, extra: &str, scenario: Option<&str>) -> Self {
        let dir = Path::new(base).join(format!("rig-{tag}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let domain = format!("ft{}{tag}", std::process::id());
        let scenario_path = match scenario {
            Some(text) => {
                let p = dir.join("scenario.toml");
                std::fs::write(&p, text).unwrap();
                p
            }
            None => repo().join("config/l_assembly.toml"),
        };
        let text = format!(
            "scenario = {:?}\ndomain = {:?}\n{extra}\n[psd]\ncalibration = {:?}\n",
            scenario_path.display().to_string(),
            domain,
            repo()
                .join("config/psd_calibration.toml")
                .display()
                .to_string()
        );
        let rig = dir.join("rig.toml");
        std::fs::write(&rig, text).unwrap();
        Self { dir, rig, domain }
    }

    /// Runs `float up` on the rig into the run folder `run` (quiet, 600 s at most) and
    /// checks that nothing is left behind.
    pub fn up(&self, run: &str) -> (PathBuf, Output) {
        let out_dir = self.dir.join(run);
        let out = float(&[
            "up",
            self.rig.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
            "--quiet",
            "--max-wall",
            "600",
        ]);
        self.assert_clean();
        (out_dir, out)
    }

    /// [`TestRig::up`], asserting that `float up` succeeded (its standard error and the
    /// run's `summary.toml` in the message if not); returns the run folder.
    pub fn up_ok(&self, run: &str) -> PathBuf {
        let (dir, out) = self.up(run);
        assert!(
            out.status.success(),
            "float up failed: {}\n{}",
            String::from_utf8_lossy(&out.stderr),
            std::fs::read_to_string(dir.join("summary.toml")).unwrap_or_default()
        );
        dir
    }

    /// Starts `float up` on the rig into the run folder `run` without waiting; its
    /// standard output and error go to `run.out` beside the run folder.
    pub fn spawn_up(&self, run: &str, extra: &[&str]) -> (PathBuf, Child) {
        let out_dir = self.dir.join(run);
        let log = std::fs::File::create(self.dir.join(format!("{run}.out"))).unwrap();
        let child = Command::new(bin("float"))
            .args(["up", self.rig.to_str().unwrap(), "--out"])
            .arg(&out_dir)
            .arg("--quiet")
            .args(extra)
            .current_dir(repo())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .expect("start float up");
        (out_dir, child)
    }

    /// The pids and command lines of this rig's live processes (every child gets
    /// `--rig <file>`).
    pub fn processes(&self) -> Vec<(u32, String)> {
        processes_of(&self.rig)
    }

    /// The pid of this rig's process `name` (`plant`, `psd`, ...), if it runs.
    pub fn pid_of(&self, name: &str) -> Option<u32> {
        let tail = format!("/{name} --rig ");
        self.processes()
            .into_iter()
            .find(|(_, c)| c.contains(&tail))
            .map(|(p, _)| p)
    }

    /// No shared-memory file of the domain is left (iceoryx2 keeps one small global
    /// management file per domain by design; that one is allowed), and no process of
    /// the rig is alive.
    pub fn assert_clean(&self) {
        let left = shm_left(&self.domain);
        assert!(left.is_empty(), "shared memory left behind: {left:?}");
        let alive: Vec<String> = self
            .processes()
            .into_iter()
            .map(|(_, c)| c)
            .filter(|c| !c.contains(" up "))
            .collect();
        assert!(alive.is_empty(), "processes left behind: {alive:?}");
    }
}

/// A passing test's rig folder is removed (the suite's runs take gigabytes otherwise);
/// a failing test's stays for its diagnosis, as every folder does with
/// `FLOAT_KEEP_TEST_RUNS` set. A rig in a `static` (shared by a file's tests) is never
/// dropped and stays until the next run of the suite.
impl Drop for TestRig {
    fn drop(&mut self) {
        if !std::thread::panicking() && std::env::var_os("FLOAT_KEEP_TEST_RUNS").is_none() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// The pids and command lines of the live processes started on the rig file `rig` (every
/// child gets `--rig <file>`).
pub fn processes_of(rig: &Path) -> Vec<(u32, String)> {
    let rig = rig.to_string_lossy().into_owned();
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|e| {
            let pid: u32 = e.file_name().to_str()?.parse().ok()?;
            let c = std::fs::read(e.path().join("cmdline")).ok()?;
            let c = String::from_utf8_lossy(&c).replace('\0', " ");
            c.contains(&rig).then_some((pid, c))
        })
        .collect()
}

/// The shared-memory files of `domain` in /dev/shm but iceoryx2's small management file
/// of the domain, which it keeps by design.
pub fn shm_left(domain: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| ours(n, domain) && !n.ends_with(".global_mgmt"))
                .collect()
        })
        .unwrap_or_default()
}

/// Waits for `child` (a `float up`) to end; its exit code. Killed, and the test failed,
/// after `limit`.
pub fn wait_end(child: &mut Child, limit: std::time::Duration) -> Option<i32> {
    let t = std::time::Instant::now();
    while t.elapsed() < limit {
        if let Ok(Some(st)) = child.try_wait() {
            return st.code();
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
    panic!("float up did not end within {limit:?}");
}

/// Whether the shared-memory file `name` belongs to `domain`: the domain, then the 40 hex
/// digits of iceoryx2's hash (not another domain that merely starts with this one).
fn ours(name: &str, domain: &str) -> bool {
    name.strip_prefix(domain).is_some_and(|rest| {
        rest.len() > 40 && rest.as_bytes()[..40].iter().all(u8::is_ascii_hexdigit)
    })
}

/// Sends signal `sig` (`KILL`, `STOP`, ...) to `pid` with kill(1).
pub fn signal(pid: u32, sig: &str) {
    let st = Command::new("kill")
        .args([format!("-{sig}"), pid.to_string()])
        .status()
        .expect("kill");
    assert!(st.success(), "kill -{sig} {pid}");
}

/// The run folder's `summary.toml`.
pub fn summary(dir: &Path) -> toml::Table {
    let text = std::fs::read_to_string(dir.join("summary.toml"))
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    text.parse().unwrap()
}

/// A number of a TOML table by its path.
pub fn f(t: &toml::Table, path: &[&str]) -> f64 {
    let mut v = t.get(path[0]).unwrap_or_else(|| panic!("{path:?}"));
    for p in &path[1..] {
        v = v.get(p).unwrap_or_else(|| panic!("{path:?}"));
    }
    v.as_float()
        .or_else(|| v.as_integer().map(|i| i as f64))
        .unwrap()
}

/// The ticks of a tick log (`timing_<process>.bin`: 8 bytes of magic, then 88-byte
/// records whose first field is the tick), complete records only.
pub fn tick_log_ticks(path: &Path) -> Vec<u64> {
    tick_log_starts(path).into_iter().map(|(t, _)| t).collect()
}

/// The (tick, start time on the monotonic clock in ns) of each record of a tick log.
pub fn tick_log_starts(path: &Path) -> Vec<(u64, u64)> {
    tick_log(path).into_iter().map(|r| (r[0], r[2])).collect()
}

/// The records of a tick log: `[tick, due_ns, start_ns, recv_ns, sent_ns, compute_ns]`
/// (`recv_ns` 0: the input that ends the hop did not come in time), the first six of
/// each record's eleven `u64` (magic `FLTTICK2`, 88-byte records).
pub fn tick_log(path: &Path) -> Vec<[u64; 6]> {
    let b = std::fs::read(path).unwrap_or_default();
    if b.len() < 8 {
        return Vec::new();
    }
    assert_eq!(&b[..8], b"FLTTICK2", "{}: not a tick log", path.display());
    b[8..]
        .chunks_exact(float_shared::rig::timing::TICK_RECORD_BYTES)
        .map(|c| {
            std::array::from_fn(|i| u64::from_le_bytes(c[8 * i..8 * i + 8].try_into().unwrap()))
        })
        .collect()
}

/// The PyPI packages the tests' Python needs: `mcap` (the recorder's test reads
/// `run.mcap` with it) and the official `iceoryx2` binding at the rig's iceoryx2 version
/// (the driver tests).
pub const PY_PACKAGES: [&str; 2] = ["mcap==1.6.0", "iceoryx2==0.10.0"];

/// A Python with [`PY_PACKAGES`]: `target/py` (which `.ci/run` creates), made here if it
/// is missing or lacks one of them.
pub fn python() -> PathBuf {
    static PY: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    PY.get_or_init(|| venv("target/py", &PY_PACKAGES, "import mcap, iceoryx2"))
        .clone()
}

/// The Python of the venv `dir` (relative to the repository) in which `check` (Python
/// code) runs: made there, with `packages` from PyPI, when it is missing or `check`
/// fails. Panics naming what could not be made.
pub fn venv(dir: &str, packages: &[&str], check: &str) -> PathBuf {
    let venv = repo().join(dir);
    let py = venv.join("bin/python");
    let has_all = |py: &Path| {
        Command::new(py)
            .args(["-c", check])
            .status()
            .is_ok_and(|s| s.success())
    };
    if !has_all(&py) {
        let ok = (py.exists()
            || Command::new("python3")
                .args(["-m", "venv"])
                .arg(&venv)
                .status()
                .is_ok_and(|s| s.success()))
            && Command::new(venv.join("bin/pip"))
                .args(["install", "--quiet"])
                .args(packages)
                .status()
                .is_ok_and(|s| s.success());
        assert!(
            ok && has_all(&py),
            "could not make a Python venv with {packages:?} in {} (python3 and network \
             needed once)",
            venv.display()
        );
    }
    py
}

/// The rig's own five processes as a `[[process]]` list (recorder, actuator, supervisor,
/// estimator, psd, each waited for on its health), with `boundary` (a program of the
/// rig's own, or "" for none) as the plant: a list to which a test adds its drivers.
pub fn own_process_list(boundary: &str) -> String {
    let mut s = String::new();
    for r in ["recorder", "actuator", "supervisor", "estimator", "psd"] {
        s += &format!(
            "[[process]]\nname = \"{r}\"\ncommand = \"{r}\"\nrole = \"{r}\"\n\
             ready = \"float/{r}/health\"\n"
        );
    }
    if !boundary.is_empty() {
        s += &format!(
            "[[process]]\nname = \"plant\"\ncommand = \"{boundary}\"\nrole = \"boundary\"\n"
        );
    }
    s
}

/// The order `float up` stopped the processes in, from its `summary.toml`.
pub fn stop_order(s: &toml::Table) -> Vec<String> {
    s["processes"]["stop_order"]
        .as_array()
        .expect("summary.toml: processes.stop_order")
        .iter()
        .filter_map(|v| v.as_str().map(str::to_string))
        .collect()
}

/// `float plan SCENARIO --out OUT EXTRA...` under a 1 GiB address-space limit
/// (`ulimit -v` in the child's shell).
pub fn plan_within_a_gib(scenario: &Path, out: &Path, extra: &[&str]) -> Output {
    Command::new("sh")
        .arg("-c")
        .arg("ulimit -v 1048576 && exec \"$0\" \"$@\"")
        .arg(bin("float"))
        .arg("plan")
        .arg(scenario)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .expect("run float plan")
}

/// The names in `dir` other than `keep`: what a command left behind.
pub fn left_behind(dir: &Path, keep: &[&str]) -> Vec<String> {
    std::fs::read_dir(dir)
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| !keep.contains(&n.as_str()))
                .collect()
        })
        .unwrap_or_default()
}
