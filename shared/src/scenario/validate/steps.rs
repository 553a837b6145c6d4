//! The checks of the steps: each primitive's durations, targets, rates and waypoints,
//! its references to parts, features and slots, and the joint limits.

use super::budgets::budgets;
use super::values::{count, deg, pose, rates, sig, within};
use super::Index;
use crate::model::TableId;
use crate::scenario::limits::*;
use crate::scenario::text::{num, quote, Problems};
use crate::scenario::{ScenarioFile, Step};

/// `"workpiece.feature"` naming a known workpiece and feature.
fn part_ref(s: &str, raw: &ScenarioFile, index: &Index, path: &str, out: &mut Problems) {
    let Some((w, f)) = s.split_once('.') else {
        out.push(format!("{path}: {} is not \"workpiece.feature\"", quote(s)));
        return;
    };
    let Some(&i) = index.workpieces.get(w) else {
        out.push(format!("{path}: unknown workpiece {}", quote(w)));
        return;
    };
    if !raw.workpieces[i].features.iter().any(|x| x.name == f) {
        out.push(format!(
            "{path}: workpiece {} has no feature {}",
            quote(w),
            quote(f)
        ));
    }
}

/// The joint limits of both arms, `[q1A, q2A, q3A, q1B, q2B, q3B]`, if they are valid.
fn limits(raw: &ScenarioFile) -> Option<[[f64; 2]; 6]> {
    let mut l = [[0.0; 2]; 6];
    for (a, arm) in [&raw.robot.arm_a, &raw.robot.arm_b].into_iter().enumerate() {
        for (i, [lo, hi]) in arm.joint_limits.iter().enumerate() {
            if !lo.is_finite() || !hi.is_finite() || lo >= hi {
                return None;
            }
            l[3 * a + i] = [*lo, *hi];
        }
    }
    Some(l)
}

/// Joint angles `q` (radians) within the joint limits.
pub(in crate::scenario) fn joints_within_limits(
    q: &[f64; 6],
    raw: &ScenarioFile,
    path: &str,
    out: &mut Problems,
) {
    let Some(l) = limits(raw) else {
        return;
    };
    for (j, v) in q.iter().enumerate() {
        let [lo, hi] = l[j];
        if v.is_finite() && (*v < lo - 1e-9 || *v > hi + 1e-9) {
            out.push(format!(
                "{path}[{j}]: {} deg is outside the limits [{}, {}] deg of joint {} of arm {}",
                deg(*v),
                deg(lo),
                deg(hi),
                j % 3 + 1,
                if j < 3 { "A" } else { "B" }
            ));
        }
    }
}

/// The steps: durations, references, and the scenario's budgets of simulated time,
/// integration steps and record size.
///
/// Long: one match arm per kind of step with its fields' rules, and the budgets summed
/// over all of them.
pub(in crate::scenario) fn steps(raw: &ScenarioFile, index: &Index, out: &mut Problems) {
    let mut total = 0.0;
    let mut integrated = 0.0;
    let as_slots = &index.slots[TableId::Assembly.index()];
    for (k, st) in raw.steps.iter().enumerate().take(MAX_STEPS) {
        let p = format!("step[{k}] ({})", st.name());
        let wp = |name: &str, out: &mut Problems| {
            if !index.workpieces.contains_key(name) {
                out.push(format!("{p}.part: unknown workpiece {}", quote(name)));
            }
        };
        let slot = |s: &str, out: &mut Problems| {
            let name = s.strip_prefix("AS:").unwrap_or(s);
            if !as_slots.contains_key(name) {
                out.push(format!(
                    "{p}.slot: the assembly table has no slot {}",
                    quote(name)
                ));
            }
        };
        let duration = |d: f64, lo: f64, out: &mut Problems| {
            within(
                d,
                lo,
                MAX_STEP_DURATION,
                false,
                " s",
                "",
                &format!("{p}.duration"),
                out,
            )
        };
        let dwell_ok = |d: f64, out: &mut Problems| {
            within(
                d,
                0.0,
                MAX_DWELL,
                false,
                " s",
                ": the dwell stands for the lift joint's stroke",
                &format!("{p}.dwell"),
                out,
            )
        };
        match st {
            Step::S {
                duration: d,
                a,
                b,
                via,
                join,
            } => {
                let legs = via.len().max(1) as f64;
                if within(
                    *d,
                    1e-3,
                    MAX_STEP_DURATION,
                    false,
                    " s",
                    "",
                    &format!("{p}.duration"),
                    out,
                ) {
                    if d * legs > MAX_STEP_DURATION {
                        out.push(format!(
                            "{p}.duration: {} legs of {} s last {} s, more than the {} s a step may take",
                            via.len(),
                            num(*d),
                            sig(d * legs),
                            num(MAX_STEP_DURATION)
                        ));
                    }
                    total += d * legs;
                    integrated += d * legs;
                }
                for (n, t) in [("a", a), ("b", b)] {
                    if let Some(t) = t {
                        pose(&t.pose, &format!("{p}.{n}.pose"), out);
                    }
                }
                if count(
                    via.len(),
                    0,
                    MAX_VIA,
                    "waypoints",
                    &format!("{p}.via_deg"),
                    out,
                ) {
                    for (i, v) in via.iter().enumerate() {
                        let vp = format!("{p}.via_deg[{i}]");
                        if v.iter().all(|x| x.is_finite()) {
                            joints_within_limits(&v.map(f64::to_radians), raw, &vp, out);
                        } else {
                            out.push(format!("{vp}: must be finite"));
                        }
                    }
                }
                if let Some([x, y]) = join {
                    part_ref(x, raw, index, &format!("{p}.join[0]"), out);
                    part_ref(y, raw, index, &format!("{p}.join[1]"), out);
                }
                let n = a.is_some() as u8 + b.is_some() as u8;
                if (n > 0) as u8 + (!via.is_empty()) as u8 + join.is_some() as u8 != 1 {
                    out.push(format!(
                        "{p}: give exactly one of: gripper targets (a, b), via_deg, join"
                    ));
                }
            }
            Step::P {
                to,
                rates: r,
                duration: d,
            } => {
                if pose(to, &format!("{p}.to"), out)
                    && index.granite_ok
                    && !raw.granite.contains(to.p)
                {
                    out.push(format!(
                        "{p}.to: [{}, {}] is off the granite",
                        num(to.p.x),
                        num(to.p.y)
                    ));
                }
                rates(r, &format!("{p}.rates"), out);
                if duration(*d, 1e-2, out) {
                    total += d;
                    integrated += d;
                }
            }
            Step::D { part, arm, slot: s } => {
                wp(part, out);
                match (arm, s) {
                    (Some(_), None) => {}
                    (None, Some(s)) => slot(s, out),
                    _ => out.push(format!(
                        "{p}: give `arm` (a pickup docking) or `slot` (a release docking)"
                    )),
                }
            }
            Step::K {} | Step::R {} => {}
            Step::PDK {
                part,
                duration: d,
                dwell,
                ms_rates: r,
                ..
            }
            | Step::PDR {
                part,
                duration: d,
                dwell,
                as_rates: r,
                ..
            } => {
                wp(part, out);
                if let Step::PDR { slot: s, .. } = st {
                    slot(s, out);
                }
                if duration(*d, 1e-2, out) {
                    total += d;
                    integrated += d;
                }
                if dwell_ok(*dwell, out) {
                    total += dwell;
                }
                let key = if matches!(st, Step::PDK { .. }) {
                    "ms_rates"
                } else {
                    "as_rates"
                };
                rates(r, &format!("{p}.{key}"), out);
            }
            Step::Wait { duration: d } => {
                if duration(*d, 1e-3, out) {
                    total += d;
                }
            }
        }
    }
    budgets(raw, total, integrated, out);
}
