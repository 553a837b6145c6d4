//! The `float` binary's own smoke tests. (Its presence also makes `cargo test
//! --workspace` build the binaries that the workspace's integration tests start.)

use std::process::Command;

#[test]
fn help_lists_the_subcommands() {
    let out = Command::new(env!("CARGO_BIN_EXE_float"))
        .arg("--help")
        .output()
        .unwrap();
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("plan") && s.contains("plot"), "{s}");
}

#[test]
fn a_missing_scenario_is_bad_input() {
    let out = Command::new(env!("CARGO_BIN_EXE_float"))
        .args(["plan", "no/such/file.toml", "--out", "/nonexistent/never"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no/such/file.toml"));
}
