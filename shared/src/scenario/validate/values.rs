//! The generic checks of one field: a number within its bounds, a positive number, a
//! mass, coordinates, a point, an angle, a pose, rates, a name, a list's length; and the
//! numbers and names as the messages show them.

use glam::DVec2;

use crate::geom::Pose;
use crate::scenario::limits::*;
use crate::scenario::text::{num, quote, Problems};

/// Three significant digits, for derived bounds.
pub(in crate::scenario) fn sig(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return num(v);
    }
    let e = v.abs().log10().floor() as i32;
    if !(-4..7).contains(&e) {
        return format!("{v:.2e}");
    }
    let d = (2 - e).max(0) as usize;
    format!("{v:.d$}")
}

/// An angle in radians shown in degrees, as written.
pub(super) fn deg(v: f64) -> String {
    // Twelve significant digits undo the round trip through radians.
    let d = v.to_degrees();
    num(format!("{d:.11e}").parse().unwrap_or(d))
}

/// `v` within `[lo, hi]` (or `(lo, hi]` when `open_lo`), `unit` and `why` in the message.
#[allow(clippy::too_many_arguments)]
pub(super) fn within(
    v: f64,
    lo: f64,
    hi: f64,
    open_lo: bool,
    unit: &str,
    why: &str,
    path: &str,
    out: &mut Problems,
) -> bool {
    let ok = v.is_finite() && (if open_lo { v > lo } else { v >= lo }) && v <= hi;
    if !ok {
        let range = format!(
            "{}{}, {}]",
            if open_lo { "(" } else { "[" },
            num(lo),
            num(hi)
        );
        let fin = if v.is_finite() { "" } else { "finite and " };
        out.push(format!(
            "{path}: must be {fin}within {range}{unit}{why} (got {})",
            num(v)
        ));
    }
    ok
}

/// A positive number (`must be finite and > 0`).
pub(super) fn positive(v: f64, path: &str, out: &mut Problems) -> bool {
    if !v.is_finite() || v <= 0.0 {
        out.push(format!("{path}: must be finite and > 0 (got {})", num(v)));
        return false;
    }
    true
}

/// A mass: positive, then within the range of what it is.
pub(super) fn mass(v: f64, range: [f64; 2], what: &str, path: &str, out: &mut Problems) -> bool {
    positive(v, path, out)
        && within(
            v,
            range[0],
            range[1],
            false,
            " kg",
            &format!(", the range of {what}"),
            path,
            out,
        )
}

/// Coordinates: finite and within [`MAX_COORD`].
pub(super) fn coords(vs: &[f64], path: &str, out: &mut Problems) -> bool {
    if let Some(v) = vs.iter().find(|v| !v.is_finite()) {
        out.push(format!("{path}: must be finite (got {})", num(*v)));
        return false;
    }
    if let Some(v) = vs.iter().find(|v| v.abs() > MAX_COORD) {
        out.push(format!(
            "{path}: coordinates must be within +-{} m (got {})",
            num(MAX_COORD),
            num(*v)
        ));
        return false;
    }
    true
}

pub(super) fn point(v: DVec2, path: &str, out: &mut Problems) -> bool {
    coords(&[v.x, v.y], path, out)
}

/// An angle (radians) finite and within [`MAX_ANGLE_DEG`].
pub(super) fn angle(a: f64, path: &str, out: &mut Problems) -> bool {
    if !a.is_finite() {
        out.push(format!("{path}: must be finite (got {})", num(a)));
        return false;
    }
    if a.to_degrees().abs() > MAX_ANGLE_DEG + 1e-9 {
        out.push(format!(
            "{path}: the angle must be within +-{} deg (got {})",
            num(MAX_ANGLE_DEG),
            deg(a)
        ));
        return false;
    }
    true
}

pub(super) fn pose(p: &Pose, path: &str, out: &mut Problems) -> bool {
    coords(&[p.p.x, p.p.y], path, out) && angle(p.theta, path, out)
}

/// Rates `[vx, vy, omega]` (m/s, rad/s) a unit can have on the granite.
pub(super) fn rates(r: &[f64; 3], path: &str, out: &mut Problems) -> bool {
    if let Some(v) = r.iter().find(|v| !v.is_finite()) {
        out.push(format!("{path}: must be finite (got {})", num(*v)));
        return false;
    }
    let speed = r[0].hypot(r[1]);
    if speed > MAX_SPEED {
        out.push(format!(
            "{path}: a speed of {} m/s is more than the {} m/s a unit may have on the granite",
            sig(speed),
            num(MAX_SPEED)
        ));
        return false;
    }
    if r[2].to_degrees().abs() > MAX_TURN_RATE_DEG + 1e-9 {
        out.push(format!(
            "{path}: a turn rate of {} deg/s is more than the {} deg/s a unit may have",
            deg(r[2]),
            num(MAX_TURN_RATE_DEG)
        ));
        return false;
    }
    true
}

/// A name: an identifier of at most [`MAX_NAME_LEN`] characters.
pub(super) fn name(s: &str, path: &str, out: &mut Problems) -> bool {
    if s.is_empty() {
        out.push(format!("{path}: a name cannot be empty"));
        return false;
    }
    if let Some(c) = s
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-'))
    {
        out.push(format!(
            "{path}: {} is not a name ({c:?} in it): use letters, digits, _ and - only",
            quote(s)
        ));
        return false;
    }
    if s.len() > MAX_NAME_LEN {
        out.push(format!(
            "{path}: {} is longer than the {MAX_NAME_LEN} characters a name may have",
            quote(s)
        ));
        return false;
    }
    true
}

/// A list's length within `[min, max]`; `what` names its items.
pub(super) fn count(
    n: usize,
    min: usize,
    max: usize,
    what: &str,
    path: &str,
    out: &mut Problems,
) -> bool {
    if n == 0 && min == 1 {
        out.push(format!("{path}: none given; at least one is needed"));
        false
    } else if n < min {
        out.push(format!("{path}: at least {min} {what} needed (got {n})"));
        false
    } else if n > max {
        out.push(format!("{path}: at most {max} {what} (got {n})"));
        false
    } else {
        true
    }
}

/// A name as a path element or in a message: itself if it is a valid name, else quoted
/// (and cut).
pub(in crate::scenario) fn key(k: &str) -> String {
    if !k.is_empty()
        && k.len() <= MAX_NAME_LEN
        && k.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        k.to_string()
    } else {
        quote(k)
    }
}

#[cfg(test)]
mod tests {
    use super::super::RESERVED_NAMES;
    use super::*;

    #[test]
    fn short_numbers() {
        assert_eq!(sig(0.0636), "0.0636");
        assert_eq!(sig(1.908), "1.91");
        assert_eq!(sig(0.000191), "0.000191");
        assert_eq!(sig(7200.0), "7200");
        assert_eq!(sig(2.5e9), "2.50e9");
        assert_eq!(deg(90f64.to_radians()), "90");
        assert_eq!(
            crate::kinematics::BODY_NAMES.len() + 4,
            RESERVED_NAMES.len()
        );
    }
}
