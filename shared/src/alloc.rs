//! Allocation of a wrench to the eight push-only nozzles of the two quad-thrusters.
//!
//! Each quad-thruster has four nozzles at one point `T_i` of the base, in two opposed
//! pairs along its axes `u_i` and `perp(u_i)`. A thruster's force in its own axes is
//! `(a_i, b_i)`; the `+u` nozzle gives `max(a_i, 0)`, the `-u` nozzle `max(-a_i, 0)`, and so
//! on, so its fuel (total thrust, proportional to the impulse spent) is `|a_i| + |b_i|` and
//! it is feasible when `|a_i|, |b_i| <= f_max`.
//!
//! Eq. (7) asks for a force `F` and a moment `M` about the centre of mass of RS: four
//! unknowns (two 2-D thrust vectors), three equations. The solutions form a line,
//! `F1 = F1_0 + s d`, `F2 = F - F1` with `d` along `T1 - T2`; fuel is convex and piecewise
//! linear in `s` and the bounds cut an interval of `s`, so the least-fuel allocation is at
//! one of at most ten candidate points. This is exact, not an approximation.

use glam::DVec2;

use crate::geom::{cross, perp};
use crate::model::QuadThruster;

/// The result of an allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocation {
    /// Total force of each thruster, in the frame the wrench was given in (N).
    pub force: [DVec2; 2],
    /// Thrust of each nozzle (N), per thruster in the order `+u, -u, +perp(u), -perp(u)`.
    pub nozzles: [[f64; 4]; 2],
    /// Total thrust of all nozzles (N): the fuel rate up to a constant.
    pub total: f64,
}

/// Why a wrench cannot be allocated.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum AllocError {
    /// The nozzles cannot give this force and moment within their maximum thrust.
    #[error("force ({fx:.4}, {fy:.4}) N with moment {m:.4} N m exceeds what the nozzles give")]
    Infeasible {
        /// Force, x (N).
        fx: f64,
        /// Force, y (N).
        fy: f64,
        /// Moment (N m).
        m: f64,
    },
    /// Both thrusters act at the same point: no moment can be made.
    #[error("the two thrusters act at the same point: the allocation is singular")]
    Singular,
}

/// Allocates force `f` and moment `m` about the point `c` (all in one frame, usually F0)
/// to the two quad-thrusters with least total thrust.
///
/// Long (about 100 lines) because it is one derivation read top to bottom: the split of
/// the force between the thrusters that makes the moment, the one free parameter along
/// their line and its interval within every axis's thrust limit, and the least total
/// thrust over that interval; cut, its steps would pass the same dozen locals around.
pub fn allocate(
    thrusters: [&QuadThruster; 2],
    c: DVec2,
    f: DVec2,
    m: f64,
) -> Result<Allocation, AllocError> {
    let r1 = thrusters[0].position - c;
    let r2 = thrusters[1].position - c;
    let d = r1 - r2;
    let dl = d.length();
    if dl < 1e-9 {
        return Err(AllocError::Singular);
    }
    let dh = d / dl;
    let n = perp(dh);
    // (r1 - r2) x F1 = m - r2 x f  =>  n . F1 = rhs / |d|
    let rhs = m - cross(r2, f);
    let f1_0 = n * (rhs / dl);
    // Components as affine functions of s: comp = alpha + beta s.
    let axes = |t: &QuadThruster| {
        let u = DVec2::new(t.axis.cos(), t.axis.sin());
        [u, perp(u)]
    };
    let ax1 = axes(thrusters[0]);
    let ax2 = axes(thrusters[1]);
    let f2_0 = f - f1_0;
    let alpha = [
        f1_0.dot(ax1[0]),
        f1_0.dot(ax1[1]),
        f2_0.dot(ax2[0]),
        f2_0.dot(ax2[1]),
    ];
    let beta = [
        dh.dot(ax1[0]),
        dh.dot(ax1[1]),
        -dh.dot(ax2[0]),
        -dh.dot(ax2[1]),
    ];
    let fmax = [
        thrusters[0].max_thrust,
        thrusters[0].max_thrust,
        thrusters[1].max_thrust,
        thrusters[1].max_thrust,
    ];
    let tol = 1e-12;
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for k in 0..4 {
        if beta[k].abs() < 1e-14 {
            if alpha[k].abs() > fmax[k] * (1.0 + tol) {
                return Err(AllocError::Infeasible {
                    fx: f.x,
                    fy: f.y,
                    m,
                });
            }
            continue;
        }
        let a = (-fmax[k] - alpha[k]) / beta[k];
        let b = (fmax[k] - alpha[k]) / beta[k];
        lo = lo.max(a.min(b));
        hi = hi.min(a.max(b));
    }
    let slack = tol * (1.0 + lo.abs().max(hi.abs()).min(1e6));
    if lo > hi + slack {
        return Err(AllocError::Infeasible {
            fx: f.x,
            fy: f.y,
            m,
        });
    }
    if lo > hi {
        let mid = 0.5 * (lo + hi);
        lo = mid;
        hi = mid;
    }
    let cost = |s: f64| -> f64 { (0..4).map(|k| (alpha[k] + beta[k] * s).abs()).sum() };
    let mut best_s = lo;
    let mut best = cost(lo);
    let mut consider = |s: f64| {
        let s = s.clamp(lo, hi);
        let c = cost(s);
        if c < best - 1e-15 {
            best = c;
            best_s = s;
        }
    };
    consider(hi);
    for k in 0..4 {
        if beta[k].abs() >= 1e-14 {
            consider(-alpha[k] / beta[k]);
        }
    }
    let s = best_s;
    let comp: [f64; 4] = std::array::from_fn(|k| (alpha[k] + beta[k] * s).clamp(-fmax[k], fmax[k]));
    let force1 = ax1[0] * comp[0] + ax1[1] * comp[1];
    let force2 = ax2[0] * comp[2] + ax2[1] * comp[3];
    let split = |a: f64, b: f64| [a.max(0.0), (-a).max(0.0), b.max(0.0), (-b).max(0.0)];
    Ok(Allocation {
        force: [force1, force2],
        nozzles: [split(comp[0], comp[1]), split(comp[2], comp[3])],
        total: comp.iter().map(|x| x.abs()).sum(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn thrusters(a1: f64, a2: f64) -> [QuadThruster; 2] {
        [
            QuadThruster {
                position: DVec2::new(-0.44, 0.2),
                axis: a1,
                max_thrust: 1.0,
            },
            QuadThruster {
                position: DVec2::new(-0.44, -0.2),
                axis: a2,
                max_thrust: 1.0,
            },
        ]
    }

    /// Brute force over a fine grid of the 1-D solution family's parameter, independent of
    /// the candidate-point argument: the allocation's fuel must not be beaten.
    fn brute_force_min(th: &[QuadThruster; 2], c: DVec2, f: DVec2, m: f64) -> Option<f64> {
        let mut best: Option<f64> = None;
        let n = 4001;
        for i in 0..n {
            {
                // Parametrise F1 directly on a grid of its two components.
                let a = -1.0 + 2.0 * i as f64 / (n - 1) as f64;
                // Solve for b from the moment equation given a (force 1 = a u1 + b w1).
                let u1 = DVec2::new(th[0].axis.cos(), th[0].axis.sin());
                let w1 = perp(u1);
                let r1 = th[0].position - c;
                let r2 = th[1].position - c;
                // m = r1 x F1 + r2 x (f - F1) = (r1 - r2) x F1 + r2 x f
                let dd = r1 - r2;
                let k = cross(dd, w1);
                if k.abs() < 1e-12 {
                    continue;
                }
                let b = (m - cross(r2, f) - cross(dd, u1 * a)) / k;
                let f1 = u1 * a + w1 * b;
                let f2 = f - f1;
                let u2 = DVec2::new(th[1].axis.cos(), th[1].axis.sin());
                let w2 = perp(u2);
                let comps = [a, b, f2.dot(u2), f2.dot(w2)];
                if comps.iter().all(|x| x.abs() <= 1.0 + 1e-12) {
                    let cst: f64 = comps.iter().map(|x| x.abs()).sum();
                    best = Some(best.map_or(cst, |bb: f64| bb.min(cst)));
                }
            }
        }
        best
    }

    proptest! {
        #[test]
        fn allocation_meets_the_wrench_within_bounds_with_least_fuel(
            fx in -1.8f64..1.8, fy in -1.8f64..1.8, m in -0.5f64..0.5,
            a1 in -0.5f64..0.5, a2 in -0.5f64..0.5, cx in -0.3f64..0.0, cy in -0.05f64..0.05,
        ) {
            let th = thrusters(a1, a2);
            let c = DVec2::new(cx, cy);
            let f = DVec2::new(fx, fy);
            let brute = brute_force_min(&th, c, f, m);
            match allocate([&th[0], &th[1]], c, f, m) {
                Ok(al) => {
                    let tot = al.force[0] + al.force[1];
                    prop_assert!((tot - f).length() < 1e-9);
                    let mm = cross(th[0].position - c, al.force[0]) + cross(th[1].position - c, al.force[1]);
                    prop_assert!((mm - m).abs() < 1e-9);
                    for n in al.nozzles.iter().flatten() {
                        prop_assert!(*n >= 0.0 && *n <= 1.0 + 1e-12);
                    }
                    if let Some(b) = brute {
                        // The grid is coarse: allow its resolution.
                        prop_assert!(al.total <= b + 2e-3, "alloc {} vs brute {}", al.total, b);
                    }
                }
                Err(AllocError::Infeasible { .. }) => {
                    // Every grid point the brute force keeps is exactly feasible.
                    prop_assert!(brute.is_none(), "declared infeasible but brute force found {:?}", brute);
                }
                Err(AllocError::Singular) => prop_assert!(false, "not singular"),
            }
        }
    }

    #[test]
    fn pure_forward_force_uses_the_two_forward_nozzles() {
        let th = thrusters(0.0, 0.0);
        let al = allocate(
            [&th[0], &th[1]],
            DVec2::new(-0.44, 0.0),
            DVec2::new(1.0, 0.0),
            0.0,
        )
        .unwrap();
        assert_relative_eq!(al.nozzles[0][0], 0.5, epsilon = 1e-12);
        assert_relative_eq!(al.nozzles[1][0], 0.5, epsilon = 1e-12);
        assert_relative_eq!(al.total, 1.0, epsilon = 1e-12);
    }

    #[test]
    fn too_much_force_is_infeasible() {
        let th = thrusters(0.0, 0.0);
        let r = allocate([&th[0], &th[1]], DVec2::ZERO, DVec2::new(2.5, 0.0), 0.0);
        assert!(matches!(r, Err(AllocError::Infeasible { .. })));
    }
}
