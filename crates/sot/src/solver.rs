//! The hierarchical solver in the null-space-basis form.
//!
//! Levels `k = 1..K` in decreasing priority, each `J_k v = r_k` (`m_k x nv`). With `Z_0`
//! an orthonormal basis of the free directions (identity, or the unlocked joints) and
//! `v_0` the locked joints' velocities:
//!
//! ```text
//! B_k   = J_k Z_{k-1}                                  (m_k x r_{k-1})
//! u_k   = argmin |u| over argmin |B_k u - (r_k - J_k v_{k-1})|   (truncated at rank p_k)
//! v_k   = v_{k-1} + Z_{k-1} u_k
//! Z_k   = Z_{k-1} N_k,   N_k an orthonormal basis of null(B_k)   (r_k = r_{k-1} - p_k)
//! ```
//!
//! so a level acts only in the null space of all the levels above it: a lower level never
//! changes what a higher one achieves (`tests/null_space.rs`).
//!
//! ## Decomposition
//! No SVD: each level takes a **Householder QR with column pivoting of `B_k^T`**
//! (`r x m`, `m` small), `B_k^T P = Q [R1; 0]`, stopped at the rank `p` where the largest
//! remaining column norm falls to the rank threshold (a rank-revealing decomposition, the
//! first half of a complete orthogonal decomposition). Then
//!
//! - the first `p` columns of `Q` span the row space of `B_k` and the last `r - p` its null
//!   space: `Z_k` is `Z_{k-1} Q` without its first `p` columns, computed by applying the
//!   `p` reflectors to the columns of `Z` in place (no copy; `Z`'s active columns start at
//!   an offset that moves right by `p`);
//! - `B_k u = P R1^T w` for `u = Q [w; 0]`: if `p = m` (full row rank) and no damping,
//!   `R1^T w = P^T b` by forward substitution; otherwise the (damped) normal equations of
//!   the small `p x p` system, `(R1 R1^T + eta^2 I) w = R1 P^T b`, by Cholesky (the
//!   rank-deficient rows are resolved in the least-squares sense).
//!
//! Cost per level `O(m r nv)`; every buffer is allocated by [`HierarchicalSolver::new`].

use nalgebra::{DMatrix, DVector};

use crate::error::SotError;

/// Numerical parameters of the solver.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolverParams {
    /// A level's direction is kept while its pivot (the norm of the remaining part of a
    /// projected Jacobian row) exceeds this (in the rows' units per unit of `v`). Default
    /// `1e-6`.
    pub rank_threshold: f64,
    /// Damping `eta` of the least squares (0 = none). Default 0.
    pub damping: f64,
}

impl Default for SolverParams {
    fn default() -> Self {
        Self {
            rank_threshold: 1e-6,
            damping: 0.0,
        }
    }
}

impl SolverParams {
    pub(crate) fn validate(&self) -> Result<(), SotError> {
        if !(self.rank_threshold.is_finite() && self.rank_threshold > 0.0) {
            return Err(SotError::BadParameter {
                name: "rank_threshold",
                value: self.rank_threshold,
                expected: "finite and > 0",
            });
        }
        if !(self.damping.is_finite() && self.damping >= 0.0) {
            return Err(SotError::BadParameter {
                name: "damping",
                value: self.damping,
                expected: "finite and >= 0",
            });
        }
        Ok(())
    }
}

/// What one level did.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct LevelReport {
    /// Rows of the level.
    pub rows: usize,
    /// Rank found for the level within the free directions (`<= rows`).
    pub rank: usize,
    /// Free directions left before the level.
    pub free_before: usize,
}

/// The solver and its workspace (see the module doc).
#[derive(Clone, Debug)]
pub struct HierarchicalSolver {
    nv: usize,
    max_rows: usize,
    params: SolverParams,
    /// Column-major `nv x nv`; active columns `c0..nv`.
    z: Vec<f64>,
    c0: usize,
    identity: bool,
    qdot: DVector<f64>,
    /// `J^T` of the level, column-major `nv x max_rows`.
    jt: Vec<f64>,
    /// Non-zero columns of each row of `J` (`nv x max_rows`) and their counts.
    nz: Vec<usize>,
    nnz: Vec<usize>,
    /// `B^T = Z^T J^T` and then its QR factors, leading dimension `nv`.
    bt: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    w: Vec<f64>,
    tau: Vec<f64>,
    perm: Vec<usize>,
    gram: Vec<f64>,
    zv: Vec<f64>,
}

impl HierarchicalSolver {
    /// A solver for `nv` unknowns and levels of at most `max_rows` rows.
    ///
    /// # Errors
    /// Invalid parameters.
    pub fn new(nv: usize, max_rows: usize, params: SolverParams) -> Result<Self, SotError> {
        params.validate()?;
        let mut s = Self {
            nv,
            max_rows,
            params,
            z: vec![0.0; nv * nv],
            c0: 0,
            identity: true,
            qdot: DVector::zeros(nv),
            jt: vec![0.0; nv * max_rows],
            nz: vec![0; nv * max_rows],
            nnz: vec![0; max_rows],
            bt: vec![0.0; nv * max_rows],
            b: vec![0.0; max_rows],
            c: vec![0.0; max_rows],
            w: vec![0.0; max_rows],
            tau: vec![0.0; max_rows],
            perm: vec![0; max_rows],
            gram: vec![0.0; max_rows * max_rows],
            zv: vec![0.0; nv],
        };
        s.reset();
        Ok(s)
    }

    /// Number of unknowns.
    pub fn nv(&self) -> usize {
        self.nv
    }

    /// Largest level accepted.
    pub fn max_rows(&self) -> usize {
        self.max_rows
    }

    /// The parameters.
    pub fn params(&self) -> &SolverParams {
        &self.params
    }

    /// Start a new solve with every direction free and `v = 0`.
    pub fn reset(&mut self) {
        self.z.fill(0.0);
        for i in 0..self.nv {
            self.z[i * self.nv + i] = 1.0;
        }
        self.c0 = 0;
        self.identity = true;
        self.qdot.fill(0.0);
    }

    /// Start a new solve with the DOFs where `locked[i]` fixed at `values[i]` (the top
    /// priority: no level moves them) and the others free.
    pub fn reset_locked(&mut self, locked: &[bool], values: &DVector<f64>) {
        debug_assert_eq!(locked.len(), self.nv);
        let nlocked = locked.iter().filter(|l| **l).count();
        if nlocked == 0 {
            self.reset();
            return;
        }
        let nv = self.nv;
        self.z.fill(0.0);
        self.qdot.fill(0.0);
        let mut col = nlocked;
        for i in 0..nv {
            if locked[i] {
                self.qdot[i] = values[i];
            } else {
                self.z[col * nv + i] = 1.0;
                col += 1;
            }
        }
        self.c0 = nlocked;
        self.identity = false;
    }

    /// Free directions left.
    pub fn free(&self) -> usize {
        self.nv - self.c0
    }

    /// The offset of the first active column of the basis (the number of directions used
    /// so far, locks included).
    pub fn used(&self) -> usize {
        self.c0
    }

    /// The solution so far.
    pub fn qdot(&self) -> &DVector<f64> {
        &self.qdot
    }

    /// Add the next level `j v = target` (`j` is `m x nv`, `m <= max_rows`). Never
    /// allocates.
    ///
    /// # Errors
    /// Sizes that do not match.
    pub fn add_level(
        &mut self,
        j: &DMatrix<f64>,
        target: &DVector<f64>,
    ) -> Result<LevelReport, SotError> {
        self.add_level_damped(j, target, self.params.damping)
    }

    /// [`HierarchicalSolver::add_level`] with the level's own damping `eta` (>= 0, finite;
    /// instead of [`SolverParams::damping`]): a level that may pass near a singularity
    /// (a reaching arm) is damped without damping the levels above it. Never allocates.
    ///
    /// # Errors
    /// Sizes that do not match, an invalid damping.
    pub fn add_level_damped(
        &mut self,
        j: &DMatrix<f64>,
        target: &DVector<f64>,
        damping: f64,
    ) -> Result<LevelReport, SotError> {
        if !(damping.is_finite() && damping >= 0.0) {
            return Err(SotError::BadParameter {
                name: "damping",
                value: damping,
                expected: "finite and >= 0",
            });
        }
        let nv = self.nv;
        let m = j.nrows();
        if j.ncols() != nv {
            return Err(SotError::SizeMismatch {
                name: "level Jacobian columns",
                got: j.ncols(),
                expected: nv,
            });
        }
        if m > self.max_rows {
            return Err(SotError::SizeMismatch {
                name: "level rows",
                got: m,
                expected: self.max_rows,
            });
        }
        if target.len() != m {
            return Err(SotError::SizeMismatch {
                name: "level target",
                got: target.len(),
                expected: m,
            });
        }
        let r = nv - self.c0;
        let mut report = LevelReport {
            rows: m,
            rank: 0,
            free_before: r,
        };
        if r == 0 || m == 0 {
            return Ok(report);
        }
        // J^T and the residual target b = target - J v.
        let js = j.as_slice();
        for k in 0..m {
            let col = &mut self.jt[k * nv..(k + 1) * nv];
            let nz = &mut self.nz[k * nv..(k + 1) * nv];
            let mut n = 0;
            for (l, x) in col.iter_mut().enumerate() {
                *x = js[l * m + k];
                if *x != 0.0 {
                    nz[n] = l;
                    n += 1;
                }
            }
            self.nnz[k] = n;
            self.b[k] = target[k] - dot(col, self.qdot.as_slice());
        }
        // B^T = Z_active^T J^T (r x m, leading dimension nv).
        let c0 = self.c0;
        if self.identity {
            self.bt[..m * nv].copy_from_slice(&self.jt[..m * nv]);
        } else {
            // Rows of J are sparse (a foot moves 12 of HRP-2's 36 DOFs, a posture row 1):
            // dense dots only for dense rows.
            for k in 0..m {
                let jk = &self.jt[k * nv..(k + 1) * nv];
                let nz = &self.nz[k * nv..k * nv + self.nnz[k]];
                if 2 * nz.len() > nv {
                    for i in 0..r {
                        let zc = &self.z[(c0 + i) * nv..(c0 + i + 1) * nv];
                        self.bt[k * nv + i] = dot(zc, jk);
                    }
                } else {
                    for i in 0..r {
                        let zc = &self.z[(c0 + i) * nv..(c0 + i + 1) * nv];
                        let mut acc = 0.0;
                        for &l in nz {
                            acc += zc[l] * jk[l];
                        }
                        self.bt[k * nv + i] = acc;
                    }
                }
            }
        }
        // Householder QR with column pivoting of B^T, stopped at the rank.
        for k in 0..m {
            self.perm[k] = k;
        }
        let thr2 = self.params.rank_threshold * self.params.rank_threshold;
        let mut p = 0;
        let steps = r.min(m);
        for s in 0..steps {
            // Pivot: the remaining column of largest norm.
            let mut best = s;
            let mut best_n2 = -1.0;
            for k in s..m {
                let col = &self.bt[k * nv + s..k * nv + r];
                let n2 = dot(col, col);
                if n2 > best_n2 {
                    best_n2 = n2;
                    best = k;
                }
            }
            if best_n2 <= thr2 {
                break;
            }
            if best != s {
                for i in 0..r {
                    self.bt.swap(s * nv + i, best * nv + i);
                }
                self.perm.swap(s, best);
            }
            // Reflector H = I - tau v v^T with v = [1, x_1.. / (x0 - beta)].
            let norm = best_n2.sqrt();
            let x0 = self.bt[s * nv + s];
            let beta = if x0 >= 0.0 { -norm } else { norm };
            let tau = (beta - x0) / beta;
            let scale = 1.0 / (x0 - beta);
            for i in s + 1..r {
                self.bt[s * nv + i] *= scale;
            }
            self.bt[s * nv + s] = beta;
            self.tau[s] = tau;
            // Apply to the remaining columns.
            for k in s + 1..m {
                let (head, tail) = self.bt.split_at_mut(k * nv);
                let v = &head[s * nv + s + 1..s * nv + r];
                let col = &mut tail[s..r];
                let f = tau * (col[0] + dot(v, &col[1..]));
                col[0] -= f;
                axpy(-f, v, &mut col[1..]);
            }
            p += 1;
        }
        report.rank = p;
        if p == 0 {
            return Ok(report);
        }
        // Solve for w (p): R1^T w = P^T b in the least-squares sense (R1 is p x m).
        for k in 0..m {
            self.c[k] = self.b[self.perm[k]];
        }
        let r1 = |i: usize, k: usize, bt: &[f64]| bt[k * nv + i];
        let eta2 = damping * damping;
        if p == m && eta2 == 0.0 {
            for i in 0..p {
                let mut acc = self.c[i];
                for jj in 0..i {
                    acc -= r1(jj, i, &self.bt) * self.w[jj];
                }
                self.w[i] = acc / r1(i, i, &self.bt);
            }
        } else {
            // G = R1 R1^T + eta^2 I (p x p, row-major in `gram`), rhs = R1 c.
            for i in 0..p {
                for l in 0..=i {
                    let mut acc = 0.0;
                    for k in i..m {
                        acc += r1(i, k, &self.bt) * r1(l, k, &self.bt);
                    }
                    self.gram[i * p + l] = acc;
                }
                self.gram[i * p + i] += eta2;
                let mut acc = 0.0;
                for k in i..m {
                    acc += r1(i, k, &self.bt) * self.c[k];
                }
                self.w[i] = acc;
            }
            cholesky_solve(&mut self.gram[..p * p], p, &mut self.w[..p]);
        }
        // Z_active <- Z_active H_0 ... H_{p-1} (reflectors on the columns, in place).
        for s in 0..p {
            let tau = self.tau[s];
            let v = &self.bt[s * nv + s + 1..s * nv + r];
            let (zs, zrest) = self.z.split_at_mut((c0 + s + 1) * nv);
            let zs = &mut zs[(c0 + s) * nv..];
            self.zv.copy_from_slice(zs);
            for (i, vi) in v.iter().enumerate() {
                if *vi != 0.0 {
                    axpy(*vi, &zrest[i * nv..(i + 1) * nv], &mut self.zv);
                }
            }
            axpy(-tau, &self.zv, zs);
            for (i, vi) in v.iter().enumerate() {
                let f = -tau * vi;
                if f != 0.0 {
                    axpy(f, &self.zv, &mut zrest[i * nv..(i + 1) * nv]);
                }
            }
        }
        // v += (Z Q)[:, :p] w.
        for s in 0..p {
            let col = &self.z[(c0 + s) * nv..(c0 + s + 1) * nv];
            axpy(self.w[s], col, self.qdot.as_mut_slice());
        }
        self.c0 += p;
        self.identity = false;
        Ok(report)
    }

    /// `out += weight Z_s Z_s^T delta`, with `Z_s` the basis columns from `start` on (an
    /// orthonormal basis of the null space of the levels that had used `start` directions:
    /// see [`HierarchicalSolver::used`]). Never allocates.
    pub fn add_projected(
        &mut self,
        start: usize,
        delta: &DVector<f64>,
        weight: f64,
        out: &mut DVector<f64>,
    ) {
        let nv = self.nv;
        for col in start.min(nv)..nv {
            let zc = &self.z[col * nv..(col + 1) * nv];
            let a = dot(zc, delta.as_slice()) * weight;
            if a != 0.0 {
                axpy(a, zc, out.as_mut_slice());
            }
        }
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0; 4];
    let chunks = n / 4;
    for c in 0..chunks {
        let i = 4 * c;
        acc[0] += a[i] * b[i];
        acc[1] += a[i + 1] * b[i + 1];
        acc[2] += a[i + 2] * b[i + 2];
        acc[3] += a[i + 3] * b[i + 3];
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for i in 4 * chunks..n {
        s += a[i] * b[i];
    }
    s
}

#[inline]
fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

/// Solve `G w = rhs` in place for a symmetric positive definite `G` (lower triangle,
/// row-major, `n x n`).
fn cholesky_solve(g: &mut [f64], n: usize, w: &mut [f64]) {
    for i in 0..n {
        for l in 0..=i {
            let mut acc = g[i * n + l];
            for k in 0..l {
                acc -= g[i * n + k] * g[l * n + k];
            }
            if i == l {
                g[i * n + i] = acc.max(f64::MIN_POSITIVE).sqrt();
            } else {
                g[i * n + l] = acc / g[l * n + l];
            }
        }
    }
    for i in 0..n {
        let mut acc = w[i];
        for k in 0..i {
            acc -= g[i * n + k] * w[k];
        }
        w[i] = acc / g[i * n + i];
    }
    for i in (0..n).rev() {
        let mut acc = w[i];
        for k in i + 1..n {
            acc -= g[k * n + i] * w[k];
        }
        w[i] = acc / g[i * n + i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One full-rank level: the minimum-norm exact solution.
    #[test]
    fn single_level_is_the_minimum_norm_solution() {
        let j = DMatrix::from_row_slice(2, 4, &[1.0, 2.0, 0.0, -1.0, 0.5, 0.0, 3.0, 1.0]);
        let t = DVector::from_vec(vec![1.0, -2.0]);
        let mut s = HierarchicalSolver::new(4, 3, SolverParams::default()).unwrap();
        let rep = s.add_level(&j, &t).unwrap();
        assert_eq!(rep.rank, 2);
        let x = s.qdot().clone();
        let pinv = j.clone().pseudo_inverse(1e-12).unwrap();
        let xr = pinv * &t;
        assert!((x - xr).norm() < 1e-12);
        assert_eq!(s.free(), 2);
    }

    /// Damped: `(J^T J + eta^2 I)^{-1} J^T b` for a full-row-rank level.
    #[test]
    fn damping_gives_damped_least_squares() {
        let j = DMatrix::from_row_slice(2, 3, &[1.0, 2.0, 0.0, 0.0, 1.0, 3.0]);
        let t = DVector::from_vec(vec![1.0, -2.0]);
        let eta = 0.3;
        let mut s = HierarchicalSolver::new(
            3,
            2,
            SolverParams {
                damping: eta,
                ..Default::default()
            },
        )
        .unwrap();
        s.add_level(&j, &t).unwrap();
        let reference = (j.transpose() * &j + DMatrix::identity(3, 3) * eta * eta)
            .try_inverse()
            .unwrap()
            * j.transpose()
            * &t;
        assert!((s.qdot() - reference).norm() < 1e-12);
    }
}
