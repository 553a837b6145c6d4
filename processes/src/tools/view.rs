//! `float view` and `float up --view`: the Rerun view is its own program, `float-view`
//! (the `view/` crate, its own workspace: the Rerun SDK is a large dependency tree that
//! no process of the rig links). This finds it and adds it to a run as an observer.

use std::path::PathBuf;

use float_shared::rig::processes::{ProcessEntry, Role};
use float_shared::rig::Policy;

/// The view's program name.
pub const BINARY: &str = "float-view";

/// How to build the view, for the message when it is missing.
pub const BUILD: &str = "cargo build --locked --manifest-path view/Cargo.toml \
                         --target-dir target/view";

/// Where `float-view` is: `FLOAT_VIEW` if set, beside `float`, in the view's own target
/// folder beside `float`'s (`target/view/<profile>`, as [`BUILD`] and the tests build
/// it; `float`'s own profile first), or on `PATH`.
pub fn binary() -> anyhow::Result<PathBuf> {
    if let Some(p) = std::env::var_os("FLOAT_VIEW") {
        let p = PathBuf::from(p);
        if !p.is_file() {
            anyhow::bail!("FLOAT_VIEW={}: no such file", p.display());
        }
        return Ok(p);
    }
    let exe = std::env::current_exe()?;
    let dir = exe.parent().map(PathBuf::from).unwrap_or_default();
    let mut candidates = vec![dir.join(BINARY)];
    if let Some(target) = dir.parent() {
        let own = dir
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("release");
        let other = if own == "debug" { "release" } else { "debug" };
        for profile in [own, other] {
            candidates.push(target.join("view").join(profile).join(BINARY));
        }
    }
    candidates.extend(
        std::env::var_os("PATH")
            .iter()
            .flat_map(std::env::split_paths)
            .map(|d| d.join(BINARY)),
    );
    candidates.into_iter().find(|p| p.is_file()).ok_or_else(|| {
        anyhow::anyhow!(
            "{BINARY} is not built (it is not beside {}, in target/view, nor on PATH): \
             build it once with `{BUILD}` (the Rerun SDK: several minutes)",
            dir.display()
        )
    })
}

/// Where `float up --view` sends the view.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ViewTarget {
    /// Spawn a viewer (`rerun` on PATH).
    Spawn,
    /// A running viewer's address (`rerun+http://HOST:PORT/proxy`).
    Connect(String),
}

/// The observer `float up --view` adds to the process set: `float-view` joined to the
/// rig, stopped first, and its death reported without stopping the run.
pub fn observer(target: &ViewTarget) -> anyhow::Result<ProcessEntry> {
    let mut args = vec!["--rig".to_string(), "{rig}".to_string()];
    if let ViewTarget::Connect(addr) = target {
        args.extend(["--connect".to_string(), addr.clone()]);
    }
    Ok(ProcessEntry {
        name: "view".into(),
        command: binary()?.to_string_lossy().into_owned(),
        args,
        role: Role::Observer,
        policy: Policy::Ignore,
        ready: String::new(),
        after: Vec::new(),
        stop: None,
        host: String::new(),
    })
}
