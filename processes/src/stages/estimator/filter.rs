//! The filter algebra, for states of any size: the central-difference Jacobian, the
//! Mahalanobis gate, the Kalman update (Joseph form), the process noise of a rigid unit
//! and the finiteness checks every state passes before it is kept.

use glam::DVec2;
use nalgebra::{Matrix2, SMatrix, SVector, Vector2};

use super::M6;

/// Fuses bulb readings into the state `x`, `p`: every reading `zs[k]` (position, standard
/// deviation) is gated first against the prediction `observe(x, k)` (the bulb's predicted
/// position and its Jacobian), then those within `gate` (a squared Mahalanobis distance)
/// are fused one after the other, each predicted from the state the previous left.
/// Returns the readings fused and those rejected as outliers.
pub(super) fn fuse_bulbs<const N: usize, const B: usize>(
    x: &mut SVector<f64, N>,
    p: &mut SMatrix<f64, N, N>,
    zs: &[Option<(DVec2, f64)>; B],
    gate: f64,
    observe: impl Fn(&SVector<f64, N>, usize) -> (DVec2, SMatrix<f64, 2, N>),
) -> (u64, u64) {
    let innovation = |x: &SVector<f64, N>, k: usize, zp: DVec2| {
        let (pr, hj) = observe(x, k);
        (hj, Vector2::new(zp.x - pr.x, zp.y - pr.y))
    };
    let mut accepted = [false; B];
    let mut outliers = 0;
    for k in 0..B {
        if let Some((zp, s)) = zs[k] {
            let (hj, nu) = innovation(x, k, zp);
            if mahalanobis(p, &hj, nu, s * s) <= gate {
                accepted[k] = true;
            } else {
                outliers += 1;
            }
        }
    }
    let mut used = 0;
    for k in 0..B {
        if let (true, Some((zp, s))) = (accepted[k], zs[k]) {
            let (hj, nu) = innovation(x, k, zp);
            if kalman(x, p, &hj, nu, s * s) {
                used += 1;
            }
        }
    }
    (used, outliers)
}

/// Central-difference Jacobian of a map from `N` states to `M` outputs.
pub(super) fn jacobian<const N: usize, const M: usize>(
    x: &SVector<f64, N>,
    f: impl Fn(&SVector<f64, N>) -> SVector<f64, M>,
) -> SMatrix<f64, M, N> {
    let mut j = SMatrix::<f64, M, N>::zeros();
    for c in 0..N {
        let h = 1e-6 * x[c].abs().max(1.0);
        let mut a = *x;
        let mut b = *x;
        a[c] += h;
        b[c] -= h;
        let d = (f(&a) - f(&b)) / (2.0 * h);
        j.set_column(c, &d);
    }
    j
}

pub(super) fn symmetrize<const N: usize>(p: &mut SMatrix<f64, N, N>) {
    let t = p.transpose();
    *p = (*p + t) * 0.5;
}

/// Squared Mahalanobis distance of a bulb from its prediction.
pub(super) fn mahalanobis<const N: usize>(
    p: &SMatrix<f64, N, N>,
    hj: &SMatrix<f64, 2, N>,
    nu: Vector2<f64>,
    r: f64,
) -> f64 {
    let s = hj * p * hj.transpose() + Matrix2::identity() * r;
    match s.try_inverse() {
        Some(si) => nu.dot(&(si * nu)),
        None => f64::INFINITY,
    }
}

/// One Kalman update with a 2-D position (Joseph form).
pub(super) fn kalman<const N: usize>(
    x: &mut SVector<f64, N>,
    p: &mut SMatrix<f64, N, N>,
    hj: &SMatrix<f64, 2, N>,
    nu: Vector2<f64>,
    r: f64,
) -> bool {
    let s = hj * *p * hj.transpose() + Matrix2::identity() * r;
    let Some(si) = s.try_inverse() else {
        return false;
    };
    let k = *p * hj.transpose() * si;
    let dx = k * nu;
    if !dx.iter().all(|v| v.is_finite()) {
        return false;
    }
    *x += dx;
    let ikh = SMatrix::<f64, N, N>::identity() - k * hj;
    *p = ikh * *p * ikh.transpose() + k * k.transpose() * r;
    symmetrize(p);
    true
}

/// Process noise of a rigid unit over `dt`: white accelerations; angular in terms of
/// the angular momentum (`inertia`).
pub(super) fn rigid_q(dt: f64, qa: f64, qw: f64, inertia: f64) -> M6 {
    let mut q = M6::zeros();
    let (d2, d3) = (dt * dt / 2.0, dt * dt * dt / 3.0);
    for i in 0..2 {
        q[(i, i)] = qa * qa * d3;
        q[(i, i + 3)] = qa * qa * d2;
        q[(i + 3, i)] = qa * qa * d2;
        q[(i + 3, i + 3)] = qa * qa * dt;
    }
    q[(2, 2)] = qw * qw * d3;
    q[(2, 5)] = qw * qw * inertia * d2;
    q[(5, 2)] = q[(2, 5)];
    q[(5, 5)] = qw * qw * inertia * inertia * dt;
    q
}

pub(super) fn all_finite<const N: usize>(x: &SVector<f64, N>) -> bool {
    x.iter().all(|v| v.is_finite())
}

pub(super) fn all_finite_m<const N: usize>(p: &SMatrix<f64, N, N>) -> bool {
    p.iter().all(|v| v.is_finite())
}
