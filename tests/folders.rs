//! Output folders: `float plan --out` (and `float up --out`) never delete or replace what
//! is not an earlier record of theirs, whatever folder they are given.
//!
//! Regression: `float plan --out .` once deleted every file of the working directory,
//! then failed; run from the repository root it deleted the repository.

use std::path::Path;
use std::process::{Command, Stdio};

use float_tests::{bin, repo, Scratch};

/// Runs `float` with `args` from `cwd`.
fn float_in(cwd: &Path, args: &[&str]) -> std::process::Output {
    Command::new(bin("float"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("run float")
}

/// Every file name under `dir` (recursively, sorted), to show nothing changed.
fn listing(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if e.file_type().unwrap().is_dir() {
                if p.file_name()
                    .is_some_and(|n| ["target", ".git", "runs", "out"].iter().any(|x| n == *x))
                {
                    continue;
                }
                stack.push(p.clone());
            }
            out.push(p.strip_prefix(dir).unwrap().display().to_string());
        }
    }
    out.sort();
    out
}

fn assert_refused(out: &std::process::Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "exit 2 expected: {err}");
    assert!(err.contains(needle), "{needle:?} not in {err:?}");
}

#[test]
fn plan_out_of_the_working_directory_deletes_nothing() {
    let tmp = Scratch::new("out-dot");
    std::fs::write(tmp.join("notes.txt"), "my notes").unwrap();
    std::fs::create_dir_all(tmp.join("data")).unwrap();
    std::fs::write(tmp.join("data/run.csv"), "1,2").unwrap();
    let before = listing(&tmp.0);
    for out in [".", "./", &tmp.0.display().to_string()] {
        let o = float_in(&tmp.0, &["plan", "--out", out]);
        assert_refused(&o, "working directory");
        assert_eq!(listing(&tmp.0), before, "--out {out}");
    }
    // A folder above the working directory.
    let o = float_in(&tmp.join("data"), &["plan", "--out", ".."]);
    assert_refused(&o, "contains the working directory");
    assert_eq!(listing(&tmp.0), before);
    assert_eq!(
        std::fs::read_to_string(tmp.join("notes.txt")).unwrap(),
        "my notes"
    );
}

#[test]
fn plan_out_of_the_repository_root_deletes_nothing() {
    let root = repo();
    let before = listing(&root);
    for out in [".", &root.display().to_string()] {
        let o = float_in(&root, &["plan", "--out", out]);
        assert_refused(&o, "working directory");
    }
    // From elsewhere, the repository is a folder of files float did not write.
    let o = float_in(
        &std::env::temp_dir(),
        &["plan", "--out", root.to_str().unwrap()],
    );
    assert_refused(&o, "not an earlier float plan record");
    assert_eq!(listing(&root), before);
    assert!(root.join("Cargo.toml").exists());
}

#[test]
fn plan_out_of_the_root_or_home_is_refused() {
    let o = float_in(&std::env::temp_dir(), &["plan", "--out", "/"]);
    assert_refused(&o, "root folder");
    if let Some(home) = std::env::var_os("HOME").filter(|h| !h.is_empty()) {
        let o = float_in(
            &std::env::temp_dir(),
            &["plan", "--out", home.to_str().unwrap()],
        );
        assert_refused(&o, "home folder");
    }
}

#[test]
fn a_folder_of_user_files_is_kept_and_an_earlier_record_is_replaced() {
    let tmp = Scratch::new("out-user");
    let mine = tmp.join("mine");
    std::fs::create_dir_all(&mine).unwrap();
    std::fs::write(mine.join("thesis.tex"), "chapter 1").unwrap();
    let o = float_in(&tmp.0, &["plan", "--out", "mine"]);
    assert_refused(&o, "thesis.tex");
    assert_eq!(
        std::fs::read_to_string(mine.join("thesis.tex")).unwrap(),
        "chapter 1"
    );
    // A file is not replaced by a folder either.
    std::fs::write(tmp.join("a-file"), "x").unwrap();
    assert_refused(
        &float_in(&tmp.0, &["plan", "--out", "a-file"]),
        "not a folder",
    );
    // `float up --check` refuses the same folders before anything starts.
    let rig = repo().join("config/rig.toml");
    let o = float_in(
        &tmp.0,
        &["up", rig.to_str().unwrap(), "--check", "--out", "mine"],
    );
    assert_refused(&o, "thesis.tex");
    // A record is replaced by the next plan, and nothing is left beside it.
    for _ in 0..2 {
        let o = float_in(&tmp.0, &["plan", "--out", "rec", "--dt", "0.5"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert!(tmp.join("rec/bodies.csv").exists());
    let mut names: Vec<String> = std::fs::read_dir(&tmp.0)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["a-file", "mine", "rec"]);
}

#[test]
fn a_closed_standard_output_does_not_stop_the_plan() {
    // `float plan | head -1`: the reader goes away; the plan still completes its record.
    let tmp = Scratch::new("out-pipe");
    let mut child = Command::new(bin("float"))
        .args(["plan", "--out", "rec", "--dt", "0.5"])
        .current_dir(&tmp.0)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(tmp.join("rec/bodies.csv").exists());
}
