//! Tests of the whole of `plot` on a synthetic output folder: the four files written,
//! and the errors naming the file and the line.

use super::*;
use std::fmt::Write as _;

/// A fresh, empty folder under the system temp dir, removed on drop.
pub(super) struct TempDir(pub(super) PathBuf);

impl TempDir {
    pub(super) fn new(tag: &str) -> TempDir {
        static COUNT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = COUNT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("float-plot-{tag}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Writes a small synthetic output folder: a robot with one link drifting to a
/// material table, picking a workpiece and carrying it to an assembly table.
fn write_fixture(dir: &Path) {
    let mut bodies = String::from("t,body,mass,inertia,x,y,theta,vx,vy,omega\n");
    let mut systems = String::from("t,system,mass,inertia,x,y,theta,vx,vy,omega\n");
    let mut nozzles = String::from("t,n1,n2,n3,n4,n5,n6,n7,n8\n");
    let n = 400;
    let duration = 40.0;
    for k in 0..=n {
        let t = duration * k as f64 / n as f64;
        let s = t / duration;
        let (bx, by, bth) = (0.5 + 2.0 * s, 0.5 + 0.8 * s, 0.3 * s);
        let (mx, my, mth) = (1.2 - 0.1 * s, 1.5 + 0.05 * s, 0.2 * s);
        let (ax, ay, ath) = (2.8, 1.2 + 0.1 * s, -0.1 * s);
        let (lx, ly) = (bx + 0.2 * bth.cos(), by + 0.2 * bth.sin());
        let (wx, wy, wth) = if t < 20.0 {
            (mx, my, mth)
        } else {
            (ax - 0.1, ay, ath)
        };
        for (name, x, y, th) in [
            ("base", bx, by, bth),
            ("A1", lx, ly, bth + 0.5),
            ("MS", mx, my, mth),
            ("AS", ax, ay, ath),
            ("W1", wx, wy, wth),
        ] {
            writeln!(bodies, "{t},{name},1,0.1,{x},{y},{th},0.05,0.02,0.01").unwrap();
        }
        for (name, x, y, v) in [
            ("RS", bx + 0.05, by, 0.05),
            ("MS", mx, my, -0.0025),
            ("AS", ax, ay, 0.0025),
        ] {
            writeln!(systems, "{t},{name},20,0.6,{x},{y},0,{v},{},{}", v / 2.0, v).unwrap();
        }
        let on = if (t as usize / 3) & 1 == 0 { 1.0 } else { 0.0 };
        writeln!(nozzles, "{t},{on},0,{},0,0,{on},0,0.5", 1.0 - on).unwrap();
    }
    let shapes = "body,vertex,x,y\n\
        granite,0,0,0\ngranite,1,3.6,0\ngranite,2,3.6,2.4\ngranite,3,0,2.4\n\
        base,0,-0.24,-0.22\nbase,1,0.24,-0.22\nbase,2,0.24,0.22\nbase,3,-0.24,0.22\n\
        A1,0,-0.12,-0.02\nA1,1,0.12,-0.02\nA1,2,0.12,0.02\nA1,3,-0.12,0.02\n\
        MS,0,-0.3,-0.2\nMS,1,0.3,-0.2\nMS,2,0.3,0.2\nMS,3,-0.3,0.2\n\
        AS,0,-0.25,-0.25\nAS,1,0.25,-0.25\nAS,2,0.25,0.25\nAS,3,-0.25,0.25\n\
        W1,0,-0.06,-0.015\nW1,1,0.06,-0.015\nW1,2,0.06,0.015\nW1,3,-0.06,0.015\n";
    let z = "0,0,0,0,0,0,0,0,0";
    let events = format!(
        "t,step,primitive,event,node,rs_vx,rs_vy,rs_omega,ms_vx,ms_vy,ms_omega,as_vx,as_vy,as_omega\n\
         0,0,S,start,,{z}\n4,0,S,end,,{z}\n\
         4,1,PDK,start,,{z}\n18,1,PDK,dock-,1,{z}\n18,1,PDK,dock+,1,{z}\n\
         20,1,PDK,pickup+,1,{z}\n22,1,PDK,end,,{z}\n\
         22,2,PDR,start,,{z}\n36,2,PDR,release+,2,{z}\n38,2,PDR,end,,{z}\n\
         38,3,wait,start,,{z}\n40,3,wait,end,,{z}\n"
    );
    std::fs::write(dir.join("bodies.csv"), bodies).unwrap();
    std::fs::write(dir.join("systems.csv"), systems).unwrap();
    std::fs::write(dir.join("nozzles.csv"), nozzles).unwrap();
    std::fs::write(dir.join("shapes.csv"), shapes).unwrap();
    std::fs::write(dir.join("events.csv"), events).unwrap();
}

#[test]
fn plot_writes_the_four_files() {
    let dir = TempDir::new("ok");
    write_fixture(&dir.0);
    let written = plot(&dir.0).unwrap();
    assert_eq!(written.len(), 4);
    for name in ["table.svg", "table.png", "rates.svg", "rates.png"] {
        let path = dir.0.join(name);
        assert!(written.contains(&path), "{name} not reported");
        let bytes = std::fs::read(&path).unwrap();
        assert!(bytes.len() > 1000, "{name} is nearly empty");
        if name.ends_with(".svg") {
            assert!(String::from_utf8_lossy(&bytes).contains("<svg"), "{name}");
        } else {
            assert_eq!(&bytes[1..4], b"PNG", "{name}");
        }
    }
}

/// Development aid: `FLOAT_PLOT_DIR=folder cargo test -p float-processes plot_folder
/// -- --ignored` plots that folder, writing the synthetic fixture first when it has
/// no `bodies.csv`.
#[test]
#[ignore]
fn plot_folder() {
    let dir = PathBuf::from(std::env::var("FLOAT_PLOT_DIR").expect("set FLOAT_PLOT_DIR"));
    std::fs::create_dir_all(&dir).unwrap();
    if !dir.join("bodies.csv").exists() {
        write_fixture(&dir);
    }
    let start = std::time::Instant::now();
    let written = plot(&dir).unwrap();
    eprintln!("plotted {written:?} in {:?}", start.elapsed());
}

#[test]
fn missing_events_is_an_error_naming_the_file() {
    let dir = TempDir::new("missing");
    write_fixture(&dir.0);
    std::fs::remove_file(dir.0.join("events.csv")).unwrap();
    let err = format!("{:#}", plot(&dir.0).unwrap_err());
    assert!(err.contains("events.csv"), "{err}");
}

#[test]
fn malformed_row_is_an_error_naming_the_file_and_line() {
    let dir = TempDir::new("bad");
    write_fixture(&dir.0);
    let path = dir.0.join("bodies.csv");
    let mut text = std::fs::read_to_string(&path).unwrap();
    text.push_str("40.1,base,1,0.1,oops,0,0,0,0,0\n");
    let line = text.lines().count();
    std::fs::write(&path, text).unwrap();
    let err = format!("{:#}", plot(&dir.0).unwrap_err());
    assert!(err.contains("bodies.csv"), "{err}");
    assert!(err.contains(&format!("line {line}")), "{err}");
    assert!(err.contains("`x`"), "{err}");

    write_fixture(&dir.0);
    std::fs::write(
        dir.0.join("nozzles.csv"),
        "t,n1,n2,n3,n4,n5,n6,n7,n8\n0,1,2\n",
    )
    .unwrap();
    let err = format!("{:#}", plot(&dir.0).unwrap_err());
    assert!(err.contains("nozzles.csv: line 2"), "{err}");
}
