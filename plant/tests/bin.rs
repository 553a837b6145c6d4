//! Smoke tests of the plant binary's command line (their presence also makes cargo build
//! it for the workspace tests). Bad configuration and bad flags are bad input: exit 2.

#[test]
fn the_plant_binary_refuses_a_missing_rig() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_plant"))
        .args(["--rig", "no/such/rig.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no/such/rig.toml"));
}

#[test]
fn the_plant_binary_refuses_an_unknown_flag() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_plant"))
        .args(["--rig", "config/rig.toml", "--restartd"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--restartd"));
}
