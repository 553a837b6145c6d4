//! iceoryx2's own tools see the rig: `iox2` (the `iceoryx2-cli` crate at the version of
//! the rig's iceoryx2, from `Cargo.lock`) run in a folder whose `config/iceoryx2.toml` is
//! the rig's iceoryx2 config lists every service and node of a running rig and measures
//! the rate of the PSD frames, as the README shows from the repository root.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use float_shared::rig::PIPELINE;
use float_shared::wire::services;
use float_tests::{repo, TestRig};

/// `float up` running; stopped with SIGTERM if the test fails before it ends.
struct Up(std::process::Child);

impl Drop for Up {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = Command::new("kill")
                .args(["-TERM", &self.0.id().to_string()])
                .status();
            let _ = self.0.wait();
        }
    }
}

/// The version of iceoryx2 the rig is built with.
fn iceoryx2_version() -> String {
    let lock = std::fs::read_to_string(repo().join("Cargo.lock")).unwrap();
    let at = lock
        .find("name = \"iceoryx2\"\n")
        .expect("iceoryx2 in Cargo.lock");
    let rest = &lock[at..];
    let v = rest.lines().nth(1).unwrap();
    v.trim_start_matches("version = ")
        .trim_matches('"')
        .to_string()
}

/// The folder of iceoryx2's CLI (`iox2` and the `iox2-*` commands it dispatches to):
/// `target/tools/bin`, which `.ci/run` fills once; installed here with cargo if missing.
fn iox2_bin() -> PathBuf {
    let root = repo().join("target/tools");
    let bin = root.join("bin");
    let have = ["iox2", "iox2-service", "iox2-node"]
        .iter()
        .all(|c| bin.join(c).exists());
    if !have {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let ok = Command::new(cargo)
            .args([
                "install",
                "--quiet",
                "--locked",
                "iceoryx2-cli",
                "--version",
            ])
            .arg(iceoryx2_version())
            .arg("--root")
            .arg(&root)
            .env("CARGO_TARGET_DIR", repo().join("target/tools-build"))
            .status()
            .is_ok_and(|s| s.success());
        assert!(
            ok,
            "could not install iceoryx2-cli into {} (network needed once)",
            root.display()
        );
    }
    bin
}

/// `iox2 ARGS` run in `cwd` (where it finds `config/iceoryx2.toml`), its JSON output.
fn iox2(bin: &Path, cwd: &Path, args: &[&str]) -> Vec<serde_json::Value> {
    let path = format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let out = Command::new(bin.join("iox2"))
        .args(args)
        .args(["--format", "JSON"])
        .current_dir(cwd)
        .env("PATH", path)
        .output()
        .expect("run iox2");
    assert!(
        out.status.success(),
        "iox2 {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    serde_json::Deserializer::from_str(&text)
        .into_iter::<serde_json::Value>()
        .collect::<Result<_, _>>()
        .unwrap_or_else(|e| panic!("iox2 {args:?} printed no JSON ({e}): {text}"))
}

/// `(kind, name)` of each service in `iox2 service list`'s JSON.
fn service_list(v: &serde_json::Value) -> Vec<(String, String)> {
    v.as_array()
        .into_iter()
        .flatten()
        .filter_map(|s| {
            let (k, n) = s.as_object()?.iter().next()?;
            Some((k.clone(), n.as_str()?.to_string()))
        })
        .collect()
}

#[test]
fn iceoryx2s_own_tools_see_every_service_and_node_of_a_running_rig() {
    let bin = iox2_bin();
    let base = std::fs::read_to_string(repo().join("config/l_assembly.toml")).unwrap();
    let cut = base.find("[[step]]").unwrap();
    let scenario = base[..cut].to_string()
        + "[[step]]\ndo = \"S\"\nduration = 2.0\na = { pose = [0.42, 0.10, 0.0] }\n\n\
           [[step]]\ndo = \"wait\"\nduration = 10.0\n";
    let tmp = env!("CARGO_TARGET_TMPDIR");
    let ipc_file = Path::new(tmp).join("rig-iox2/config/iceoryx2.toml");
    let rig = TestRig::new(
        tmp,
        "iox2",
        &format!(
            "clock = \"realtime\"\niceoryx2 = {:?}\n",
            ipc_file.display().to_string()
        ),
        Some(&scenario),
    );
    // The shipped config in the test's own domain: what `iox2` reads from the folder.
    let shipped = std::fs::read_to_string(repo().join("config/iceoryx2.toml")).unwrap();
    let ours = shipped.replace("prefix = \"float_\"", &format!("prefix = {:?}", rig.domain));
    assert_ne!(ours, shipped, "the shipped file names its prefix");
    std::fs::create_dir_all(ipc_file.parent().unwrap()).unwrap();
    std::fs::write(&ipc_file, ours).unwrap();

    let mut want: Vec<String> = [
        services::HW_PSD,
        services::HW_ENCODERS,
        services::HW_VALVES,
        services::HW_SERVOS,
        services::BULBS,
        services::STATE,
        services::COMMAND,
        services::SUPERVISOR,
        services::MEMBERSHIP,
        services::TRUTH,
        services::PLANT_TICK,
        services::PLANT_EVENTS,
        services::STEP_LOG,
        services::RECORDER,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for p in PIPELINE {
        want.push(services::health(p));
        want.push(services::timing(p));
    }

    let (run, child) = rig.spawn_up("a", &[]);
    let mut up = Up(child);
    let t0 = Instant::now();
    let listed = loop {
        let listed = service_list(&iox2(&bin, &rig.dir, &["service", "list"])[0]);
        let seen = |n: &str| {
            listed
                .iter()
                .any(|(k, s)| k == "PublishSubscribe" && s == n)
        };
        // The driver contract's wake-ups: every boundary service has its `.ready` event
        // (created just after its publisher: waited for too).
        let ready = [
            services::HW_PSD,
            services::HW_ENCODERS,
            services::HW_VALVES,
            services::HW_SERVOS,
        ]
        .iter()
        .all(|s| {
            listed
                .iter()
                .any(|(k, n)| k == "Event" && *n == services::ready(s))
        });
        if want.iter().all(|w| seen(w)) && ready {
            break listed;
        }
        if let Some(st) = up.0.try_wait().unwrap() {
            panic!("float up ended ({st}) before iox2 saw every service: {listed:?}");
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "iox2 sees {listed:?}, not all of {want:?}"
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    println!("iox2 service list: {} services", listed.len());
    // Every boundary service's `.ready` event, listed.
    for s in [
        services::HW_PSD,
        services::HW_ENCODERS,
        services::HW_VALVES,
        services::HW_SERVOS,
    ] {
        let ready = services::ready(s);
        assert!(
            listed.iter().any(|(k, n)| k == "Event" && *n == ready),
            "{ready} not listed"
        );
    }

    // Each process is a node, alive, with the pid the process has.
    let nodes = iox2(&bin, &rig.dir, &["node", "list"]);
    let details = nodes[0]["details"].as_array().cloned().unwrap_or_default();
    for p in PIPELINE.iter().copied().chain(["recorder", "float-up"]) {
        let n = details
            .iter()
            .find(|n| n["name"].as_str() == Some(p))
            .unwrap_or_else(|| panic!("node {p} not in {details:?}"));
        assert_eq!(n["state"].as_str(), Some("Alive"), "{n}");
        if p != "float-up" {
            assert_eq!(
                n["pid"].as_u64(),
                rig.pid_of(p).map(u64::from),
                "pid of node {p}"
            );
        }
    }

    // The PSD frames at the rig's 100 Hz, as iox2 measures them over three seconds.
    let hz = iox2(
        &bin,
        &rig.dir,
        &["service", "hz", services::HW_PSD, "--timeout", "3"],
    );
    let last = hz.last().expect("iox2 service hz printed a measurement");
    let rate = last["rate_hz"].as_f64().unwrap();
    println!("iox2 service hz {}: {last}", services::HW_PSD);
    assert!(
        (70.0..130.0).contains(&rate),
        "{} at {rate} Hz (100 Hz expected)",
        services::HW_PSD
    );

    let status = up.0.wait().unwrap();
    assert!(
        status.success(),
        "{}",
        std::fs::read_to_string(rig.dir.join("a.out")).unwrap_or_default()
    );
    assert!(run.join("summary.toml").exists());
    rig.assert_clean();
}
