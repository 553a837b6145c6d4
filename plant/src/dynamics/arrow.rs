//! The mass matrix in its arrow structure and its block solve, on the stack:
//! the two arms' 3x3 blocks couple only through the base rows (`M[arm A, arm B] = 0`).
//! Plain arrays with constant bounds, so the hot path of every RK4 stage has no
//! bounds checks and no 9x9 work.

use float_shared::geom::perp;
use float_shared::kinematics::RobotInertia;
use glam::DVec2;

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
    /// The mass matrix `sum_b m_b J_b^T J_b + I_b w_b w_b^T` in blocks, by composite
    /// bodies (the planar composite-rigid-body algorithm). With the columns of `J_b`
    /// (`e_x`, `e_y`, `perp(c_b - p0)` and `perp(c_b - p_j)` for the joints `j` that move
    /// `b`), and for the links beyond joint `k` their mass `M_k`, first moment
    /// `F_k = sum m (c - p_k)` and second moment `G_k = sum m |c - p_k|^2 + I` about
    /// joint `k`: `M[k][k] = G_k`, `M[l][k] = G_k + (p_k - p_l) . F_k` (`l` before `k`),
    /// `M[k][x, y] = perp(F_k)`, `M[k][theta0] = G_k + p_k . F_k`; the base block from the
    /// whole robot's moments about the base origin. Each composite is moved from joint
    /// `k + 1` to joint `k` by the parallel-axis rule, so no large terms cancel.
    // The indices are the matrix's: `l` and `k` address rows and columns alike.
    #[allow(clippy::needless_range_loop)]
    pub(super) fn arrow(&self, inertia: &RobotInertia) -> Arrow {
        let mut a = Arrow::default();
        let base = &inertia.bodies[0];
        let mut mass = base.mass;
        let mut first = self.c[0] * base.mass;
        let mut second = base.mass * self.c[0].length_squared() + base.inertia;
        for arm in 0..2 {
            let (ab, aa) = (&mut a.ab[arm], &mut a.aa[arm]);
            let j0 = 3 * arm;
            let (mut mk, mut fk, mut gk) = (0.0, DVec2::ZERO, 0.0);
            for k in (0..3).rev() {
                let pk = self.joint[j0 + k];
                if k < 2 {
                    let d = self.joint[j0 + k + 1] - pk;
                    gk += 2.0 * d.dot(fk) + mk * d.length_squared();
                    fk += d * mk;
                }
                let mp = &inertia.bodies[j0 + k + 1];
                let r = self.rc[j0 + k + 1];
                mk += mp.mass;
                fk += r * mp.mass;
                gk += mp.mass * r.length_squared() + mp.inertia;
                let pf = perp(fk);
                ab[k] = [pf.x, pf.y, gk + pk.dot(fk)];
                aa[k][k] = gk;
                for l in 0..k {
                    let v = gk + (pk - self.joint[j0 + l]).dot(fk);
                    aa[l][k] = v;
                    aa[k][l] = v;
                }
            }
            let p0 = self.joint[j0];
            second += gk + 2.0 * p0.dot(fk) + mk * p0.length_squared();
            first += fk + p0 * mk;
            mass += mk;
        }
        let pf = perp(first);
        a.bb = [[mass, 0.0, pf.x], [0.0, mass, pf.y], [pf.x, pf.y, second]];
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
