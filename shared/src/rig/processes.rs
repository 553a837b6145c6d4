//! The process list (`[[process]]` in the rig file): what `float up` starts, in which
//! order, how it knows each one is ready, what it does when one dies, and the order it
//! stops them in. A rig file without a list gets today's set
//! ([`default_list`]: the recorder, the control path, and the boundary its
//! `[boundary] source` names); a list replaces that set whole, so real drivers (in any
//! language) stand behind the boundary supervised like the rest.

use std::collections::BTreeMap;

use serde::Deserialize;

use crate::rig::config::{Boundary, Policy, Processes};

/// What a process is to the rig.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// Records every service into the run folder.
    Recorder,
    /// PSD acquisition.
    Psd,
    /// State estimation.
    Estimator,
    /// The assembly supervisor.
    Supervisor,
    /// Thruster and servo actuation.
    Actuator,
    /// Behind the hardware boundary: the plant, a replay, or a real driver.
    Boundary,
    /// Off the control path: reads services, commands nothing (a viewer, a logger).
    Observer,
    /// Carries the services of `[bridge]` between this host's iceoryx2 domain and the
    /// other hosts (zenoh): one per host of a split rig.
    Bridge,
}

impl Role {
    /// The name in the rig file.
    pub fn name(self) -> &'static str {
        match self {
            Role::Recorder => "recorder",
            Role::Psd => "psd",
            Role::Estimator => "estimator",
            Role::Supervisor => "supervisor",
            Role::Actuator => "actuator",
            Role::Boundary => "boundary",
            Role::Observer => "observer",
            Role::Bridge => "bridge",
        }
    }

    /// The stop rank of the role, lower first: observers, then the supervisor (its last
    /// command ends the stream: the actuator holds safe), sensing, the actuator (its last
    /// output: valves closed, joints held), the hardware (which stays on while the
    /// software stops), the bridge (it carries the actuator's last output and the
    /// hardware's last frames to the other host), and the recorder last (it records
    /// everything before).
    pub fn default_stop(self) -> u32 {
        match self {
            Role::Observer => 0,
            Role::Supervisor => 1,
            Role::Estimator => 2,
            Role::Psd => 3,
            Role::Actuator => 4,
            Role::Boundary => 5,
            Role::Bridge => 6,
            Role::Recorder => 7,
        }
    }

    /// The roles every list has exactly once.
    pub const REQUIRED: [Role; 5] = [
        Role::Recorder,
        Role::Psd,
        Role::Estimator,
        Role::Supervisor,
        Role::Actuator,
    ];
}

/// The arguments every process of the rig's own gets.
pub const DEFAULT_ARGS: [&str; 4] = ["--rig", "{rig}", "--run-dir", "{run_dir}"];

fn default_args() -> Vec<String> {
    DEFAULT_ARGS.iter().map(|s| s.to_string()).collect()
}

fn stop_policy() -> Policy {
    Policy::Stop
}

/// One process of the set (`[[process]]`).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ProcessEntry {
    /// Unique name; its output goes to `<name>.log` in the run folder.
    #[serde(default)]
    pub name: String,
    /// The program: a binary beside `float` (the rig's own: `recorder`, `psd`,
    /// `estimator`, `supervisor`, `actuator`, `plant`, `replay`), a path (relative to the
    /// rig file), or a command on `PATH`.
    #[serde(default)]
    pub command: String,
    /// Its arguments, `{rig}` and `{run_dir}` replaced by the rig file and the run folder
    /// (absolute). Default `["--rig", "{rig}", "--run-dir", "{run_dir}"]`. A restart
    /// appends `--restarted`.
    #[serde(default = "default_args")]
    pub args: Vec<String>,
    /// What it is to the rig.
    pub role: Role,
    /// What to do when it dies: `restart`, `stop` (the run, safely), or, for an observer
    /// only, `ignore` (reported; the run goes on). Default `stop`.
    #[serde(default = "stop_policy")]
    pub policy: Policy,
    /// The health service (`float/<process>/health`, which the rig's own binaries
    /// publish) whose ready state lets the next process start; empty (default): the next
    /// starts at once.
    #[serde(default)]
    pub ready: String,
    /// Processes started (and ready) before this one, whatever the list's order.
    #[serde(default)]
    pub after: Vec<String>,
    /// Stop rank, lower first (ties in list order). Default by role
    /// ([`Role::default_stop`]).
    #[serde(default)]
    pub stop: Option<u32>,
    /// The host it runs on, a host of `[bridge.hosts]` (`float up --host NAME` starts
    /// the processes of host NAME); empty (default) in a rig without `[bridge]`.
    #[serde(default)]
    pub host: String,
}

impl ProcessEntry {
    /// The rig's own binary `command` as a process `name` of `role` with the default
    /// arguments, waiting for its own health when `ready`.
    fn own(name: &str, command: &str, role: Role, policy: Policy, ready: bool) -> Self {
        Self {
            name: name.into(),
            command: command.into(),
            args: default_args(),
            role,
            policy,
            ready: if ready {
                crate::wire::services::health(name)
            } else {
                String::new()
            },
            after: Vec::new(),
            stop: None,
            host: String::new(),
        }
    }

    /// Its stop rank.
    pub fn stop_rank(&self) -> u32 {
        self.stop.unwrap_or(self.role.default_stop())
    }

    /// The name of the health service it publishes (`float/<that>/health`) when it is one
    /// of the rig's own binaries (a bare name, found beside `float`; a bridge publishes
    /// under its process name); `None` for any other program, a path such as
    /// `./drivers/plant` included.
    pub fn health_name(&self) -> Option<&str> {
        Some(match self.command.as_str() {
            "bridge" => &self.name,
            "recorder" => "recorder",
            "psd" => "psd",
            "estimator" => "estimator",
            "supervisor" => "supervisor",
            "actuator" => "actuator",
            "plant" | "replay" => "plant",
            _ => return None,
        })
    }

    /// The process name of its readiness service (`float/<that>/health`), if it has one.
    pub fn ready_name(&self) -> Option<&str> {
        self.ready
            .strip_prefix("float/")
            .and_then(|r| r.strip_suffix("/health"))
    }

    /// Its arguments with `{rig}` and `{run_dir}` replaced.
    pub fn expand_args(&self, rig: &str, run_dir: &str) -> Vec<String> {
        self.args
            .iter()
            .map(|a| a.replace("{rig}", rig).replace("{run_dir}", run_dir))
            .collect()
    }
}

/// Today's set for a rig file without a list: the recorder first (it records from the
/// first sample), the actuation before what commands it, each until it reports ready,
/// then the boundary its `[boundary] source` names (none for `external`: drivers run by
/// hand), with the policies of `[processes]`.
pub fn default_list(boundary: &Boundary, policies: &Processes) -> Vec<ProcessEntry> {
    let mut v = vec![
        ProcessEntry::own(
            "recorder",
            "recorder",
            Role::Recorder,
            policies.recorder.policy,
            true,
        ),
        ProcessEntry::own(
            "actuator",
            "actuator",
            Role::Actuator,
            policies.actuator.policy,
            true,
        ),
        ProcessEntry::own(
            "supervisor",
            "supervisor",
            Role::Supervisor,
            policies.supervisor.policy,
            true,
        ),
        ProcessEntry::own(
            "estimator",
            "estimator",
            Role::Estimator,
            policies.estimator.policy,
            true,
        ),
        ProcessEntry::own("psd", "psd", Role::Psd, policies.psd.policy, true),
    ];
    let plant = |bin| ProcessEntry::own("plant", bin, Role::Boundary, policies.plant.policy, false);
    match boundary {
        Boundary::Plant => v.push(plant("plant")),
        Boundary::Replay { .. } => v.push(plant("replay")),
        Boundary::External => {}
    }
    v
}

/// Every problem of an explicit list, as `process[i].field: message`.
///
/// Long: one rule after the other (names, commands, roles, readiness, start order,
/// policies), each with its own message, so a rule and its message are found together.
pub fn validate(list: &[ProcessEntry]) -> Vec<String> {
    let mut out = Vec::new();
    let mut first: BTreeMap<&str, usize> = BTreeMap::new();
    for (i, p) in list.iter().enumerate() {
        let ok = !p.name.is_empty()
            && p.name.len() <= 32
            && p.name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !ok {
            out.push(format!(
                "process[{i}].name: 1-32 characters of [A-Za-z0-9_-] (got {:?})",
                p.name
            ));
        }
        if let Some(j) = first.get(p.name.as_str()) {
            out.push(format!(
                "process[{i}].name: {:?} is also the name of process[{j}]",
                p.name
            ));
        } else {
            first.insert(&p.name, i);
        }
        if p.command.trim().is_empty() {
            out.push(format!(
                "process[{i}].command: missing (the program to start)"
            ));
        }
    }
    for role in Role::REQUIRED {
        let at: Vec<usize> = (0..list.len()).filter(|&i| list[i].role == role).collect();
        match at.len() {
            1 => {}
            0 => out.push(format!(
                "process: no process has the role {:?} (the rig needs one)",
                role.name()
            )),
            _ => out.push(format!(
                "process[{}].role: a second {:?} (also process[{}])",
                at[1],
                role.name(),
                at[0]
            )),
        }
    }
    let published: Vec<String> = list
        .iter()
        .filter_map(ProcessEntry::health_name)
        .map(crate::wire::services::health)
        .collect();
    for (i, p) in list.iter().enumerate() {
        if !p.ready.is_empty() && !published.contains(&p.ready) {
            out.push(format!(
                "process[{i}].ready: no process of the list publishes {:?} (the rig's own \
                 binaries publish float/<binary>/health; give \"\" for none)",
                p.ready
            ));
        }
        for a in &p.after {
            if !first.contains_key(a.as_str()) {
                out.push(format!("process[{i}].after: no process is named {a:?}"));
            }
        }
        // Only these pick up mid-run after a restart (the estimator from the supervisor's
        // membership, the PSD acquisition has no state); the rig's own plant, supervisor
        // and actuator would start over. A driver of the user's may restart.
        let cannot_resume = matches!(p.role, Role::Supervisor | Role::Actuator)
            || (p.role == Role::Boundary && p.health_name().is_some());
        if p.policy == Policy::Ignore && p.role != Role::Observer {
            out.push(format!(
                "process[{i}].policy: \"ignore\" is only for observers; the run cannot go \
                 on without {:?} ({}) (use \"stop\" or \"restart\")",
                p.name,
                p.role.name()
            ));
        }
        if p.policy == Policy::Restart && cannot_resume {
            out.push(format!(
                "process[{i}].policy: \"restart\" is not supported for {:?} (it cannot \
                 resume a run); use \"stop\"",
                p.name
            ));
        }
    }
    match start_order(list) {
        Err(cycle) => out.push(cycle),
        Ok(order) => ready_before(list, &order, &mut out),
    }
    safe_stop_order(list, &mut out);
    out
}

/// A readiness service must be published by the entry itself or by one started before it
/// (else the start would wait for a process not started yet).
fn ready_before(list: &[ProcessEntry], order: &[usize], out: &mut Vec<String>) {
    let pos = |i: usize| order.iter().position(|&k| k == i).unwrap_or(usize::MAX);
    for (i, p) in list.iter().enumerate() {
        let Some(r) = p.ready_name() else {
            continue;
        };
        let by = (0..list.len()).find(|&j| list[j].health_name() == Some(r));
        if let Some(j) = by {
            if pos(j) > pos(i) {
                out.push(format!(
                    "process[{i}].ready: {:?} is published by {:?}, which starts after {:?}",
                    p.ready, list[j].name, p.name
                ));
            }
        }
    }
}

/// The stop order keeps the hardware safe: the supervisor stops before the actuator (its
/// last command makes the actuator hold safe), the actuator before the boundary (the
/// hardware gets its closed valves and held joints), the boundary before the recorder
/// (which records everything); a `stop` rank that inverts this is refused.
fn safe_stop_order(list: &[ProcessEntry], out: &mut Vec<String>) {
    // A bridge carries the actuator's last output and the hardware's last frames across.
    let pairs = [
        (Role::Supervisor, Role::Actuator),
        (Role::Actuator, Role::Boundary),
        (Role::Boundary, Role::Recorder),
        (Role::Actuator, Role::Bridge),
        (Role::Boundary, Role::Bridge),
        (Role::Bridge, Role::Recorder),
    ];
    for (early, late) in pairs {
        for (i, a) in list.iter().enumerate().filter(|(_, p)| p.role == early) {
            for (j, b) in list.iter().enumerate().filter(|(_, p)| p.role == late) {
                if a.stop_rank() >= b.stop_rank() {
                    out.push(format!(
                        "process[{}].stop: {:?} ({}) must stop before {:?} ({}) to keep the \
                         hardware safe (stop ranks {} and {})",
                        if a.stop.is_some() { i } else { j },
                        a.name,
                        early.name(),
                        b.name,
                        late.name(),
                        a.stop_rank(),
                        b.stop_rank()
                    ));
                }
            }
        }
    }
}

/// The start order: the list's order, except that a process comes after those its
/// `after` names. A cycle is an error naming it (`process[i].after: a -> b -> a`).
pub fn start_order(list: &[ProcessEntry]) -> Result<Vec<usize>, String> {
    let index: BTreeMap<&str, usize> = list
        .iter()
        .enumerate()
        .rev()
        .map(|(i, p)| (p.name.as_str(), i))
        .collect();
    // 0 = not visited, 1 = on the path, 2 = placed.
    let mut mark = vec![0u8; list.len()];
    let mut order = Vec::with_capacity(list.len());
    fn visit(
        i: usize,
        list: &[ProcessEntry],
        index: &BTreeMap<&str, usize>,
        mark: &mut [u8],
        path: &mut Vec<usize>,
        order: &mut Vec<usize>,
    ) -> Result<(), String> {
        match mark[i] {
            2 => return Ok(()),
            1 => {
                let from = path.iter().position(|&k| k == i).unwrap_or(0);
                let names: Vec<&str> = path[from..]
                    .iter()
                    .chain([&i])
                    .map(|&k| list[k].name.as_str())
                    .collect();
                return Err(format!(
                    "process[{i}].after: the start order has a cycle: {}",
                    names.join(" -> ")
                ));
            }
            _ => {}
        }
        mark[i] = 1;
        path.push(i);
        for a in &list[i].after {
            if let Some(&j) = index.get(a.as_str()) {
                visit(j, list, index, mark, path, order)?;
            }
        }
        path.pop();
        mark[i] = 2;
        order.push(i);
        Ok(())
    }
    for i in 0..list.len() {
        visit(i, list, &index, &mut mark, &mut Vec::new(), &mut order)?;
    }
    Ok(order)
}

/// The stop order: by stop rank, ties in list order.
pub fn stop_order(list: &[ProcessEntry]) -> Vec<usize> {
    let mut v: Vec<usize> = (0..list.len()).collect();
    v.sort_by_key(|&i| list[i].stop_rank());
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Vec<ProcessEntry> {
        #[derive(Deserialize)]
        struct F {
            process: Vec<ProcessEntry>,
        }
        toml::from_str::<F>(text).unwrap().process
    }

    fn full(extra: &str) -> String {
        let mut s = String::new();
        for r in ["recorder", "actuator", "supervisor", "estimator", "psd"] {
            s += &format!(
                "[[process]]\nname = \"{r}\"\ncommand = \"{r}\"\nrole = \"{r}\"\nready = \"float/{r}/health\"\n"
            );
        }
        s + extra
    }

    #[test]
    fn the_default_list_is_todays_set_in_todays_orders() {
        let list = default_list(&Boundary::Plant, &Processes::default());
        assert!(validate(&list).is_empty(), "{:?}", validate(&list));
        let names =
            |o: Vec<usize>| -> Vec<&str> { o.iter().map(|&i| list[i].name.as_str()).collect() };
        assert_eq!(
            names(start_order(&list).unwrap()),
            [
                "recorder",
                "actuator",
                "supervisor",
                "estimator",
                "psd",
                "plant"
            ]
        );
        assert_eq!(
            names(stop_order(&list)),
            [
                "supervisor",
                "estimator",
                "psd",
                "actuator",
                "plant",
                "recorder"
            ]
        );
        let ext = default_list(&Boundary::External, &Processes::default());
        assert!(ext.iter().all(|p| p.role != Role::Boundary));
        let replay = default_list(&Boundary::Replay { log: "x".into() }, &Processes::default());
        assert_eq!(replay[5].command, "replay");
        assert_eq!(replay[5].health_name(), Some("plant"));
    }

    #[test]
    fn a_drivers_list_with_after_starts_in_dependency_order() {
        let list = parse(&full(
            "[[process]]\nname = \"valves\"\ncommand = \"drivers/valves.py\"\nargs = [\"--rate\", \"100\"]\n\
             role = \"boundary\"\npolicy = \"restart\"\n\
             [[process]]\nname = \"camera\"\ncommand = \"psd_driver\"\nrole = \"boundary\"\nafter = [\"valves\"]\n\
             [[process]]\nname = \"viewer\"\ncommand = \"view\"\nrole = \"observer\"\n",
        ));
        assert!(validate(&list).is_empty(), "{:?}", validate(&list));
        let o = start_order(&list).unwrap();
        let pos = |n: &str| o.iter().position(|&i| list[i].name == n).unwrap();
        assert!(pos("valves") < pos("camera"));
        assert_eq!(list[stop_order(&list)[0]].name, "viewer");
        assert_eq!(list[5].expand_args("/r.toml", "/run"), ["--rate", "100"]);
        assert_eq!(
            list[0].expand_args("/r.toml", "/run"),
            ["--rig", "/r.toml", "--run-dir", "/run"]
        );
    }

    #[test]
    fn every_kind_of_bad_list_is_named() {
        let cases: [(&str, &str); 10] = [
            (
                "[[process]]\nname = \"d\"\ncommand = \"d\"\nrole = \"boundary\"\nstop = 0\n",
                "process[5].stop: \"actuator\" (actuator) must stop before \"d\" (boundary)",
            ),
            (
                "[[process]]\nname = \"v\"\ncommand = \"v\"\nrole = \"observer\"\n\
                 ready = \"float/plant/health\"\n\
                 [[process]]\nname = \"p\"\ncommand = \"plant\"\nrole = \"boundary\"\n",
                "process[5].ready: \"float/plant/health\" is published by \"p\", which starts after \"v\"",
            ),
            (
                "[[process]]\nname = \"psd\"\ncommand = \"x\"\nrole = \"observer\"\n",
                "process[5].name: \"psd\" is also the name of process[4]",
            ),
            (
                "[[process]]\nname = \"d\"\nrole = \"boundary\"\n",
                "process[5].command: missing",
            ),
            (
                "[[process]]\nname = \"d\"\ncommand = \"d\"\nrole = \"boundary\"\nready = \"float/d/health\"\n",
                "process[5].ready: no process of the list publishes \"float/d/health\"",
            ),
            (
                "[[process]]\nname = \"a\"\ncommand = \"a\"\nrole = \"observer\"\nafter = [\"b\"]\n\
                 [[process]]\nname = \"b\"\ncommand = \"b\"\nrole = \"observer\"\nafter = [\"a\"]\n",
                "the start order has a cycle: a -> b -> a",
            ),
            (
                "[[process]]\nname = \"a\"\ncommand = \"a\"\nrole = \"observer\"\nafter = [\"nobody\"]\n",
                "process[5].after: no process is named \"nobody\"",
            ),
            (
                "[[process]]\nname = \"s2\"\ncommand = \"supervisor\"\nrole = \"supervisor\"\n",
                "process[5].role: a second \"supervisor\" (also process[2])",
            ),
            (
                "[[process]]\nname = \"p\"\ncommand = \"plant\"\nrole = \"boundary\"\npolicy = \"restart\"\n",
                "process[5].policy: \"restart\" is not supported for \"p\"",
            ),
            (
                "[[process]]\nname = \"p\"\ncommand = \"plant\"\nrole = \"boundary\"\npolicy = \"ignore\"\n",
                "process[5].policy: \"ignore\" is only for observers; the run cannot go on without \"p\" (boundary)",
            ),
        ];
        for (extra, want) in cases {
            let p = validate(&parse(&full(extra)));
            assert!(p.iter().any(|m| m.contains(want)), "{want:?} not in {p:?}");
        }
        let missing = validate(&parse(
            "[[process]]\nname = \"r\"\ncommand = \"recorder\"\nrole = \"recorder\"\n",
        ));
        assert!(
            missing
                .iter()
                .any(|m| m.contains("no process has the role \"psd\"")),
            "{missing:?}"
        );
        let unknown = toml::from_str::<toml::Table>(
            "[[process]]\nname = \"x\"\ncommand = \"x\"\nrole = \"logger\"\n",
        )
        .unwrap();
        #[derive(Deserialize, Debug)]
        #[allow(dead_code)]
        struct F {
            process: Vec<ProcessEntry>,
        }
        let e = F::deserialize(unknown).unwrap_err().to_string();
        assert!(e.contains("logger"), "{e}");
    }
}
