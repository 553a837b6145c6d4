//! Output folders that never destroy what is not ours.
//!
//! Every folder the rig writes (a plan's record, a run, a bench) carries a marker file,
//! [`MARKER`], naming its kind. A folder is only ever replaced when it is empty or is an
//! earlier record of the same kind (its marker says so, or, for a plan written before
//! markers existed, it holds nothing but the plan's own files). Whatever it holds, `/`,
//! the home folder, the working directory and every folder above it are refused. A
//! refusal is a [`FolderError`] that names the folder and the reason (the command line
//! exits 2 on it).
//!
//! A plan's record is written into a hidden sibling (`.NAME.tmp-PID-N`) and renamed into
//! place when complete, so a folder named `NAME` is complete or absent; the earlier
//! record is moved aside (`.NAME.old-PID-N`) first and removed only once the new one is
//! in place. A temporary folder left by a killed writer (its marker names a process that
//! is gone) is removed by the next writer of the same folder.

use std::path::{Component, Path, PathBuf};

/// Name of the marker file in every folder the rig writes.
pub const MARKER: &str = ".float-record";

/// The kinds of folders the rig writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// `float plan`'s record.
    Plan,
    /// `float up`'s run folder.
    Run,
    /// `float bench`'s folder.
    Bench,
    /// `float campaign`'s folder: continued, never emptied, by a later campaign of the
    /// same rig ([`open_to_continue`]).
    Campaign,
}

impl Kind {
    /// The name in the marker file.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Plan => "plan",
            Kind::Run => "run",
            Kind::Bench => "bench",
            Kind::Campaign => "campaign",
        }
    }

    /// Files an earlier version of the rig wrote into a folder of this kind, before the
    /// marker existed: a folder holding nothing else is an earlier record.
    fn legacy_files(self) -> &'static [&'static str] {
        match self {
            Kind::Plan => &[
                "bodies.csv",
                "systems.csv",
                "thrust.csv",
                "nozzles.csv",
                "events.csv",
                "shapes.csv",
                "table.svg",
                "table.png",
                "rates.svg",
                "rates.png",
            ],
            Kind::Run | Kind::Bench | Kind::Campaign => &[],
        }
    }
}

/// Why a folder cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum FolderError {
    /// The folder is one that must never be written over.
    #[error("{path}: refusing to write over {why}")]
    Protected {
        /// The folder as given.
        path: String,
        /// What it is (`/`, the home folder, the working directory or a folder above it).
        why: &'static str,
    },
    /// The folder exists and is not an earlier record of this kind.
    #[error("{path}: exists and is not an earlier float {kind} record ({why}); not replacing it (choose another folder, or remove it yourself)")]
    NotOurs {
        /// The folder as given.
        path: String,
        /// The kind of record being written.
        kind: &'static str,
        /// What was found.
        why: String,
    },
    /// A file system operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The path it failed on.
        path: String,
        /// The error.
        source: std::io::Error,
    },
}

impl FolderError {
    /// Whether this is bad input (the user chose a folder that is refused) rather than a
    /// runtime failure.
    pub fn is_refusal(&self) -> bool {
        !matches!(self, FolderError::Io { .. })
    }
}

fn io(path: &Path, source: std::io::Error) -> FolderError {
    FolderError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// `path` made absolute against the working directory with `.` and `..` resolved
/// lexically, then with symbolic links resolved as far as the path exists.
fn absolute(path: &Path) -> Result<PathBuf, FolderError> {
    let cwd = std::env::current_dir().map_err(|e| io(Path::new("."), e))?;
    let mut out = PathBuf::new();
    for c in cwd.join(path).components() {
        match c {
            Component::ParentDir => {
                out.pop();
            }
            Component::CurDir => {}
            c => out.push(c),
        }
    }
    // Resolve links through the longest existing prefix.
    let mut existing = out.clone();
    let mut rest = Vec::new();
    while !existing.exists() {
        match (
            existing.file_name().map(|s| s.to_os_string()),
            existing.parent(),
        ) {
            (Some(n), Some(p)) => {
                rest.push(n);
                existing = p.to_path_buf();
            }
            _ => break,
        }
    }
    let mut r = std::fs::canonicalize(&existing).unwrap_or(existing);
    for n in rest.into_iter().rev() {
        r.push(n);
    }
    Ok(r)
}

/// Refuses `/`, the home folder, the working directory and its ancestors.
fn refuse_protected(given: &Path, abs: &Path) -> Result<(), FolderError> {
    let protected = |why| FolderError::Protected {
        path: given.display().to_string(),
        why,
    };
    if abs.parent().is_none() {
        return Err(protected("the root folder"));
    }
    if let Some(home) = std::env::var_os("HOME").filter(|h| !h.is_empty()) {
        let home = std::fs::canonicalize(&home).unwrap_or_else(|_| PathBuf::from(home));
        if abs == home {
            return Err(protected("the home folder"));
        }
    }
    let cwd = std::env::current_dir().map_err(|e| io(Path::new("."), e))?;
    let cwd = std::fs::canonicalize(&cwd).unwrap_or(cwd);
    if abs == cwd {
        return Err(protected("the working directory"));
    }
    if cwd.starts_with(abs) {
        return Err(protected("a folder that contains the working directory"));
    }
    Ok(())
}

/// The marker's kind and writer's process id, if `dir` has a marker.
fn read_marker(dir: &Path) -> Option<(String, Option<u32>)> {
    let text = std::fs::read_to_string(dir.join(MARKER)).ok()?;
    let mut kind = None;
    let mut pid = None;
    for line in text.lines() {
        if let Some(v) = line.strip_prefix("kind = ") {
            kind = Some(v.trim().trim_matches('"').to_string());
        } else if let Some(v) = line.strip_prefix("pid = ") {
            pid = v.trim().parse().ok();
        }
    }
    kind.map(|k| (k, pid))
}

fn write_marker(dir: &Path, kind: Kind) -> Result<(), FolderError> {
    let p = dir.join(MARKER);
    let text = format!(
        "# Written by float: this folder is a {} record; float may replace it.\nkind = \"{}\"\npid = {}\n",
        kind.name(),
        kind.name(),
        std::process::id()
    );
    std::fs::write(&p, text).map_err(|e| io(&p, e))
}

/// Whether `dir` (an existing folder) may be replaced by a record of `kind`; the reason
/// if not.
fn replaceable(dir: &Path, kind: Kind) -> Result<(), String> {
    if let Some((k, _)) = read_marker(dir) {
        return if k == kind.name() {
            Ok(())
        } else {
            Err(format!("it is a float {k} record"))
        };
    }
    let entries = std::fs::read_dir(dir).map_err(|e| format!("cannot list it: {e}"))?;
    let legacy = kind.legacy_files();
    for e in entries {
        let e = e.map_err(|e| format!("cannot list it: {e}"))?;
        let name = e.file_name().to_string_lossy().into_owned();
        let is_file = e.file_type().is_ok_and(|t| t.is_file());
        if !(is_file && legacy.contains(&name.as_str())) {
            return Err(format!("it holds {name:?}, which float did not write"));
        }
    }
    Ok(())
}

/// Checks that `path` may be written as a record of `kind`: not a protected folder, and
/// absent, empty, or an earlier record of that kind. Returns its absolute form.
pub fn check(path: &Path, kind: Kind) -> Result<PathBuf, FolderError> {
    let abs = absolute(path)?;
    refuse_protected(path, &abs)?;
    match std::fs::symlink_metadata(&abs) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(abs),
        Err(e) => Err(io(path, e)),
        Ok(m) if !m.is_dir() => Err(FolderError::NotOurs {
            path: path.display().to_string(),
            kind: kind.name(),
            why: "it is not a folder".into(),
        }),
        Ok(_) => replaceable(&abs, kind)
            .map(|()| abs)
            .map_err(|why| FolderError::NotOurs {
                path: path.display().to_string(),
                kind: kind.name(),
                why,
            }),
    }
}

/// Creates (or empties and reuses) the folder `path` for a record of `kind` written in
/// place (a run, a bench), after [`check`]: an earlier record of that kind there is
/// removed first. Returns the folder's absolute path, with its marker written.
pub fn create_in_place(path: &Path, kind: Kind) -> Result<PathBuf, FolderError> {
    let abs = check(path, kind)?;
    if abs.exists() {
        std::fs::remove_dir_all(&abs).map_err(|e| io(&abs, e))?;
    }
    std::fs::create_dir_all(&abs).map_err(|e| io(&abs, e))?;
    write_marker(&abs, kind)?;
    Ok(abs)
}

/// Opens the folder `path` for a record of `kind` that goes on where an earlier one
/// stopped (a campaign), after [`check`]: an earlier record of that kind is kept as it
/// is; a missing folder is created with its marker. Returns the folder's absolute path.
pub fn open_to_continue(path: &Path, kind: Kind) -> Result<PathBuf, FolderError> {
    let abs = check(path, kind)?;
    std::fs::create_dir_all(&abs).map_err(|e| io(&abs, e))?;
    if !abs.join(MARKER).exists() {
        write_marker(&abs, kind)?;
    }
    Ok(abs)
}

/// Whether the process `pid` is alive on this host.
fn alive(pid: u32) -> bool {
    Path::new("/proc").join(pid.to_string()).exists()
}

/// A record being written into a hidden temporary sibling of its folder; [`Staged::commit`]
/// puts it in place. Dropped uncommitted, the temporary folder is removed.
#[derive(Debug)]
pub struct Staged {
    target: PathBuf,
    tmp: PathBuf,
    kind: Kind,
    done: bool,
}

impl Staged {
    /// Checks `path` (see [`check`]) and creates the temporary folder beside it.
    pub fn new(path: &Path, kind: Kind) -> Result<Self, FolderError> {
        let target = check(path, kind)?;
        let parent = target
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("/"));
        std::fs::create_dir_all(&parent).map_err(|e| io(&parent, e))?;
        let name = target
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "record".into());
        remove_abandoned(&parent, &name, kind);
        let pid = std::process::id();
        for n in 0.. {
            let tmp = parent.join(format!(".{name}.tmp-{pid}-{n}"));
            match std::fs::create_dir(&tmp) {
                Ok(()) => {
                    let s = Self {
                        target,
                        tmp,
                        kind,
                        done: false,
                    };
                    write_marker(&s.tmp, kind)?;
                    return Ok(s);
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(io(&tmp, e)),
            }
        }
        unreachable!("an unbounded counter always finds a free name")
    }

    /// The temporary folder to write into.
    pub fn dir(&self) -> &Path {
        &self.tmp
    }

    /// The folder the record will have once committed.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Puts the record in place: an earlier record there (checked again now) is moved
    /// aside, the new one renamed into place, then the earlier one removed.
    pub fn commit(mut self) -> Result<PathBuf, FolderError> {
        let target = check(&self.target, self.kind)?;
        let old = if target.exists() {
            let parent = target.parent().unwrap_or(Path::new("/"));
            let name = target
                .file_name()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let old = parent.join(format!(".{name}.old-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&old).or_else(|_| std::fs::remove_file(&old));
            std::fs::rename(&target, &old).map_err(|e| io(&target, e))?;
            Some(old)
        } else {
            None
        };
        if let Err(e) = std::fs::rename(&self.tmp, &target) {
            if let Some(o) = &old {
                let _ = std::fs::rename(o, &target);
            }
            return Err(io(&target, e));
        }
        self.done = true;
        if let Some(o) = old {
            std::fs::remove_dir_all(&o).map_err(|e| io(&o, e))?;
        }
        Ok(target)
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
    }
}

/// Removes the temporary and set-aside folders of `name` in `parent` whose writer is
/// gone: only folders that carry our marker of `kind` and a dead writer's pid.
fn remove_abandoned(parent: &Path, name: &str, kind: Kind) {
    let Ok(entries) = std::fs::read_dir(parent) else {
        return;
    };
    let tmp_prefix = format!(".{name}.tmp-");
    let old_prefix = format!(".{name}.old-");
    for e in entries.flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        let Some(rest) = n
            .strip_prefix(&tmp_prefix)
            .or_else(|| n.strip_prefix(&old_prefix))
        else {
            continue;
        };
        let Some(pid) = rest.split('-').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        if alive(pid) {
            continue;
        }
        if read_marker(&e.path()).is_some_and(|(k, _)| k == kind.name()) {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("float-folder-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn protected_folders_are_refused_whatever_they_hold() {
        for p in [".", "/", "..", "./", "../.."] {
            let e = check(Path::new(p), Kind::Plan).unwrap_err();
            assert!(matches!(e, FolderError::Protected { .. }), "{p}: {e}");
        }
        if let Some(home) = std::env::var_os("HOME").filter(|h| !h.is_empty()) {
            assert!(matches!(
                check(Path::new(&home), Kind::Plan),
                Err(FolderError::Protected { .. })
            ));
        }
    }

    #[test]
    fn a_folder_of_user_files_is_never_replaced() {
        let d = scratch("user");
        let out = d.join("out");
        std::fs::create_dir_all(&out).unwrap();
        std::fs::write(out.join("thesis.tex"), "mine").unwrap();
        let e = Staged::new(&out, Kind::Plan).unwrap_err();
        assert!(e.to_string().contains("thesis.tex"), "{e}");
        // A run folder is not a plan folder either.
        let run = d.join("run");
        create_in_place(&run, Kind::Run).unwrap();
        assert!(Staged::new(&run, Kind::Plan).is_err());
        // A file is not a folder.
        std::fs::write(d.join("f"), "x").unwrap();
        assert!(check(&d.join("f"), Kind::Plan).is_err());
        assert_eq!(
            std::fs::read_to_string(out.join("thesis.tex")).unwrap(),
            "mine"
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn an_earlier_record_is_replaced_and_nothing_is_left_beside_it() {
        let d = scratch("replace");
        let out = d.join("rec");
        for round in 0..2 {
            let s = Staged::new(&out, Kind::Plan).unwrap();
            std::fs::write(s.dir().join("bodies.csv"), format!("{round}")).unwrap();
            s.commit().unwrap();
        }
        assert_eq!(
            std::fs::read_to_string(out.join("bodies.csv")).unwrap(),
            "1"
        );
        // A record of the layout before markers is replaced too.
        std::fs::remove_file(out.join(MARKER)).unwrap();
        Staged::new(&out, Kind::Plan).unwrap().commit().unwrap();
        // Dropped uncommitted: the temporary folder goes, the record stays.
        drop(Staged::new(&out, Kind::Plan).unwrap());
        let names: Vec<String> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, vec!["rec".to_string()]);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_killed_writers_temporary_folder_is_removed_by_the_next_writer() {
        let d = scratch("abandoned");
        // pid 0 is never a live process in /proc.
        let stale = d.join(".rec.tmp-0-0");
        std::fs::create_dir_all(&stale).unwrap();
        write_marker(&stale, Kind::Plan).unwrap();
        // Not ours (no marker): kept.
        let foreign = d.join(".rec.tmp-0-1");
        std::fs::create_dir_all(&foreign).unwrap();
        Staged::new(&d.join("rec"), Kind::Plan)
            .unwrap()
            .commit()
            .unwrap();
        assert!(!stale.exists());
        assert!(foreign.exists());
        let _ = std::fs::remove_dir_all(&d);
    }
}
