//! Support for the integration tests: finding the real binaries, scratch folders, and
//! reading the record files.
//!
//! The binaries are built by `cargo test --workspace` (each package with binaries has an
//! integration test, so cargo builds them before any test runs) into the same target
//! folder as the test executables.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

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

/// One row of `bodies.csv` or `systems.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyRow {
    /// Time (s).
    pub t: f64,
    /// Mass (kg).
    pub mass: f64,
    /// Centroidal inertia.
    pub inertia: f64,
    /// Centre of mass.
    pub x: f64,
    /// Centre of mass.
    pub y: f64,
    /// Orientation.
    pub theta: f64,
    /// Velocity.
    pub vx: f64,
    /// Velocity.
    pub vy: f64,
    /// Angular rate.
    pub omega: f64,
}

/// The rows of a bodies-format file, as (header, time-ordered groups of (name, row)).
pub fn read_bodies(path: &Path) -> (String, Vec<Vec<(String, BodyRow)>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let header = text.lines().next().unwrap_or("").to_string();
    let mut rd = csv::Reader::from_reader(text.as_bytes());
    let mut groups: Vec<Vec<(String, BodyRow)>> = Vec::new();
    let mut last_t = f64::NAN;
    for rec in rd.records() {
        let r = rec.unwrap();
        let v = |i: usize| -> f64 { r[i].parse().unwrap() };
        let row = BodyRow {
            t: v(0),
            mass: v(2),
            inertia: v(3),
            x: v(4),
            y: v(5),
            theta: v(6),
            vx: v(7),
            vy: v(8),
            omega: v(9),
        };
        if row.t != last_t {
            groups.push(Vec::new());
            last_t = row.t;
        }
        groups.last_mut().unwrap().push((r[1].to_string(), row));
    }
    (header, groups)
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
