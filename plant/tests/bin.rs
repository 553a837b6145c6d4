//! Smoke test of the plant binary (its presence makes cargo build it for the workspace tests).
#[test]
fn the_plant_binary_refuses_a_missing_rig() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_plant"))
        .args(["--rig", "no/such/rig.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no/such/rig.toml"));
}
