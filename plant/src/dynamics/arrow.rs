//! The mass matrix in its arrow structure and its block solve, on the stack:
//! the two arms' 3x3 blocks couple only through the base rows (`M[arm A, arm B] = 0`).
//! Plain arrays with constant bounds, so the hot path of every RK4 stage has no
//! bounds checks and no 9x9 work.

use float_shared::geom::perp;
use float_shared::kinematics::RobotInertia;

use super::{Kin, MassMatrix, NDOF};

/// The blocks of the 9x9 mass matrix: base-base, arm-base (rows of the arm's joints,
/// columns of the base coordinates) and arm-arm, each a full 3x3.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Arrow {
    pub(super) bb: [[f64; 3]; 3],
    pub(super) ab: [[[f64; 3]; 3]; 2],
    pub(super) aa: [[[f64; 3]; 3]; 2],
}

impl Kin {
    /// The mass matrix `sum_b m_b J_b^T J_b + I_b w_b w_b^T` in blocks, from the columns
    /// of `J_b` (`e_x`, `e_y`, `perp(c_b - p0)`, `perp(c_b - p_j)` for the joints `j` that
    /// move `b`).
    pub(super) fn arrow(&self, inertia: &RobotInertia) -> Arrow {
        let mut a = Arrow::default();
        for b in 0..self.c.len() {
            let mp = &inertia.bodies[b];
            let (mb, cb) = (mp.mass, self.c[b]);
            let pc = perp(cb);
            a.bb[0][0] += mb;
            a.bb[1][1] += mb;
            a.bb[0][2] += mb * pc.x;
            a.bb[1][2] += mb * pc.y;
            a.bb[2][2] += mb * cb.length_squared() + mp.inertia;
        }
        for arm in 0..2 {
            let (ab, aa) = (&mut a.ab[arm], &mut a.aa[arm]);
            for i in 0..3 {
                let b = 1 + 3 * arm + i;
                let mp = &inertia.bodies[b];
                let (mb, ib, cb) = (mp.mass, mp.inertia, self.c[b]);
                let pc = perp(cb);
                let d: [_; 3] = std::array::from_fn(|k| perp(cb - self.joint[3 * arm + k]));
                for k in 0..=i {
                    ab[k][0] += mb * d[k].x;
                    ab[k][1] += mb * d[k].y;
                    ab[k][2] += mb * pc.dot(d[k]) + ib;
                    for l in 0..=k {
                        aa[l][k] += mb * d[l].dot(d[k]) + ib;
                    }
                }
            }
            for k in 0..3 {
                for l in 0..k {
                    aa[k][l] = aa[l][k];
                }
            }
        }
        a.bb[2][0] = a.bb[0][2];
        a.bb[2][1] = a.bb[1][2];
        a
    }
}

impl Arrow {
    /// The full 9x9 matrix.
    pub(super) fn to_matrix(self) -> MassMatrix {
        let mut m = MassMatrix::zeros();
        for i in 0..3 {
            for j in 0..3 {
                m[(i, j)] = self.bb[i][j];
                for arm in 0..2 {
                    let o = 3 + 3 * arm;
                    m[(o + i, j)] = self.ab[arm][i][j];
                    m[(j, o + i)] = self.ab[arm][i][j];
                    m[(o + i, o + j)] = self.aa[arm][i][j];
                }
            }
        }
        m
    }

    /// The blocks of a 9x9 matrix (its arm-arm coupling is taken as zero).
    #[cfg(test)]
    pub(super) fn from_matrix(m: &MassMatrix) -> Self {
        let block = |r0: usize, c0: usize| -> [[f64; 3]; 3] {
            std::array::from_fn(|i| std::array::from_fn(|j| m[(r0 + i, c0 + j)]))
        };
        Arrow {
            bb: block(0, 0),
            ab: [block(3, 0), block(6, 0)],
            aa: [block(3, 3), block(6, 6)],
        }
    }

    /// `M_bq qd`: the base rows times the joint rates.
    #[inline]
    pub(super) fn base_rows_times(&self, qd: &[f64; 6]) -> [f64; 3] {
        std::array::from_fn(|c| {
            (0..2)
                .map(|arm| {
                    (0..3)
                        .map(|i| self.ab[arm][i][c] * qd[3 * arm + i])
                        .sum::<f64>()
                })
                .sum()
        })
    }

    /// Solves `M x = r` by block elimination of the arms (each arm's joints couple only
    /// with the base): `Z_a = M_aa^-1 M_ab`, the base's Schur complement
    /// `S = M_bb - sum_a M_ab^T Z_a`, `x_b = S^-1 (r_b - sum_a M_ab^T M_aa^-1 r_a)`,
    /// `x_a = M_aa^-1 r_a - Z_a x_b`. The three 3x3 inverses are explicit (adjugate over
    /// determinant, [`inv3_spd`]): no square root and three divisions, where a
    /// Cholesky factorization's dependent chains of them cost several times as much. All
    /// three blocks are symmetric positive definite (a principal block and a Schur
    /// complement of a positive definite matrix) and well conditioned (link inertias),
    /// so the result agrees with a dense Cholesky solve to about 1e-15 relative. `None`
    /// when `M` is not positive definite.
    pub(super) fn solve(&self, r: &[f64; NDOF]) -> Option<[f64; NDOF]> {
        let mut s = self.bb;
        let mut sb = [r[0], r[1], r[2]];
        let mut zz = [[[0.0; 3]; 3]; 2];
        let mut z = [[0.0; 3]; 2];
        for arm in 0..2 {
            let o = 3 + 3 * arm;
            let ai = inv3_spd(&self.aa[arm])?;
            let ab = &self.ab[arm];
            zz[arm] = mul3(&ai, ab);
            z[arm] = mulv3(&ai, [r[o], r[o + 1], r[o + 2]]);
            for i in 0..3 {
                for j in i..3 {
                    s[i][j] -= (0..3).map(|k| ab[k][i] * zz[arm][k][j]).sum::<f64>();
                }
                sb[i] -= (0..3).map(|k| ab[k][i] * z[arm][k]).sum::<f64>();
            }
        }
        s[1][0] = s[0][1];
        s[2][0] = s[0][2];
        s[2][1] = s[1][2];
        let xb = mulv3(&inv3_spd(&s)?, sb);
        let mut x = [0.0; NDOF];
        x[..3].copy_from_slice(&xb);
        for arm in 0..2 {
            let o = 3 + 3 * arm;
            for i in 0..3 {
                x[o + i] = z[arm][i] - (0..3).map(|k| zz[arm][i][k] * xb[k]).sum::<f64>();
            }
        }
        Some(x)
    }
}

/// Inverse of a symmetric 3x3 matrix by its adjugate, or `None` unless it is positive
/// definite (all leading principal minors positive; `NaN` fails).
#[inline]
pub(super) fn inv3_spd(a: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let c00 = a[1][1] * a[2][2] - a[1][2] * a[1][2];
    let c01 = a[0][2] * a[1][2] - a[0][1] * a[2][2];
    let c02 = a[0][1] * a[1][2] - a[0][2] * a[1][1];
    let c11 = a[0][0] * a[2][2] - a[0][2] * a[0][2];
    let c12 = a[0][1] * a[0][2] - a[0][0] * a[1][2];
    let c22 = a[0][0] * a[1][1] - a[0][1] * a[0][1];
    let det = a[0][0] * c00 + a[0][1] * c01 + a[0][2] * c02;
    if !(a[0][0] > 0.0 && c22 > 0.0 && det > 0.0 && det.is_finite()) {
        return None;
    }
    let k = 1.0 / det;
    Some([
        [c00 * k, c01 * k, c02 * k],
        [c01 * k, c11 * k, c12 * k],
        [c02 * k, c12 * k, c22 * k],
    ])
}

/// `A B` for 3x3 matrices.
#[inline]
fn mul3(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

/// `A v` for a 3x3 matrix.
#[inline]
pub(super) fn mulv3(a: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| (0..3).map(|k| a[i][k] * v[k]).sum())
}
