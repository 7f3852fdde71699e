//! The hierarchy on random Jacobians: a lower level never changes what a higher level
//! achieves; a two-level solve equals the textbook pseudo-inverse formula; rank-deficient
//! levels (repeated rows, zero rows, levels dependent on higher ones) are handled.

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use sot::{HierarchicalSolver, SolverParams};

fn matrix(rows: usize, cols: usize, vals: &[f64]) -> DMatrix<f64> {
    DMatrix::from_fn(rows, cols, |i, j| {
        vals[(i * cols + j) % vals.len()] * (1.0 + (i * 7 + j * 3) as f64 * 0.01)
    })
}

/// Levels `(J, target)` from proptest's numbers.
fn levels(nv: usize, sizes: &[usize], vals: &[f64]) -> Vec<(DMatrix<f64>, DVector<f64>)> {
    let mut off = 0;
    sizes
        .iter()
        .map(|&m| {
            let j = DMatrix::from_fn(m, nv, |i, c| vals[(off + i * nv + c) % vals.len()]);
            off += m * nv + 1;
            let t = DVector::from_fn(m, |i, _| vals[(off + 3 * i) % vals.len()]);
            off += m;
            (j, t)
        })
        .collect()
}

/// Pseudo-inverse through the symmetric eigen-decomposition of `A^T A` (a reference
/// independent of the solver; nalgebra's SVD of matrices with zero columns is not reliable
/// enough for one: it broke the hierarchy by 3e-3 on a proptest case).
fn pinv(a: &DMatrix<f64>) -> DMatrix<f64> {
    let ata = a.transpose() * a;
    let eig = ata.symmetric_eigen();
    let n = a.ncols();
    let mut inv = DMatrix::zeros(n, n);
    for k in 0..n {
        let l = eig.eigenvalues[k];
        if l > 1e-10 {
            let v = eig.eigenvectors.column(k);
            inv += v * v.transpose() / l;
        }
    }
    inv * a.transpose()
}

fn solve(nv: usize, lv: &[(DMatrix<f64>, DVector<f64>)], params: SolverParams) -> DVector<f64> {
    let max = lv.iter().map(|(j, _)| j.nrows()).max().unwrap_or(1);
    let mut s = HierarchicalSolver::new(nv, max, params).unwrap();
    for (j, t) in lv {
        s.add_level(j, t).unwrap();
    }
    s.qdot().clone()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    /// Adding lower levels leaves `J_i v` unchanged for every higher level `i`.
    #[test]
    fn lower_levels_never_change_higher_ones(
        nv in 6usize..40,
        sizes in proptest::collection::vec(1usize..8, 2..6),
        vals in proptest::collection::vec(-1.0f64..1.0, 64..256),
        damping in prop_oneof![Just(0.0), 0.0f64..0.1],
    ) {
        let lv = levels(nv, &sizes, &vals);
        let params = SolverParams { damping, ..SolverParams::default() };
        for k in 1..lv.len() {
            let upper = solve(nv, &lv[..k], params);
            let all = solve(nv, &lv, params);
            for (j, _) in &lv[..k] {
                let a = j * &upper;
                let b = j * &all;
                let scale = 1.0 + a.amax();
                prop_assert!((a - b).amax() < 1e-9 * scale, "level achieved velocity changed");
            }
        }
    }

    /// Two levels: `v = J1^+ t1 + (J2 N1)^+ (t2 - J2 J1^+ t1)` (SVD pseudo-inverses).
    #[test]
    fn two_levels_match_the_pseudo_inverse_formula(
        nv in 4usize..20,
        m1 in 1usize..6,
        m2 in 1usize..6,
        vals in proptest::collection::vec(-1.0f64..1.0, 64..256),
    ) {
        let lv = levels(nv, &[m1, m2], &vals);
        let (j1, t1) = &lv[0];
        let (j2, t2) = &lv[1];
        let p1 = pinv(j1);
        let v1 = &p1 * t1;
        let n1 = DMatrix::identity(nv, nv) - &p1 * j1;
        let j2n = j2 * &n1;
        // Only where the rank is unambiguous (no singular value near the thresholds).
        let clear = |m: &DMatrix<f64>| (m.transpose() * m).symmetric_eigen().eigenvalues.iter().all(|&x| !(1e-14..1e-4).contains(&x));
        prop_assume!(clear(j1) && clear(&j2n));
        let p2 = pinv(&j2n);
        let v = &v1 + &p2 * (t2 - j2 * &v1);
        let got = solve(nv, &lv, SolverParams::default());
        prop_assert!((&got - &v).amax() < 1e-8 * (1.0 + v.amax()), "{got} vs {v}");
    }
}

/// Repeated rows, a zero row, and a level entirely dependent on a higher one.
#[test]
fn rank_deficient_levels() {
    let nv = 7;
    let vals: Vec<f64> = (0..97)
        .map(|i| ((i * 37 % 101) as f64 / 50.0) - 1.0)
        .collect();
    let base = matrix(3, nv, &vals);
    // Level 1: the 3 rows, then row 0 repeated and a zero row (5 rows, rank 3); the
    // targets of the repeated row are consistent.
    let mut j1 = DMatrix::zeros(5, nv);
    j1.rows_mut(0, 3).copy_from(&base);
    j1.row_mut(3).copy_from(&base.row(0));
    let t_base = DVector::from_vec(vec![0.3, -0.2, 0.5]);
    let t1 = DVector::from_vec(vec![0.3, -0.2, 0.5, 0.3, 0.0]);
    // Level 2: a combination of level-1 rows (no freedom left for it) plus a new row.
    let mut j2 = DMatrix::zeros(2, nv);
    j2.row_mut(0).copy_from(&(base.row(0) * 2.0 - base.row(2)));
    j2.row_mut(1).copy_from(&matrix(1, nv, &vals[40..]).row(0));
    let t2 = DVector::from_vec(vec![100.0, 0.7]);
    let mut s = HierarchicalSolver::new(nv, 5, SolverParams::default()).unwrap();
    let r1 = s.add_level(&j1, &t1).unwrap();
    assert_eq!(r1.rank, 3, "repeated and zero rows do not count");
    let after1 = s.qdot().clone();
    assert!((&base * &after1 - &t_base).amax() < 1e-12);
    // The minimum-norm solution, as the SVD pseudo-inverse gives it.
    let reference = pinv(&j1) * &t1;
    assert!((&after1 - &reference).amax() < 1e-12);
    let r2 = s.add_level(&j2, &t2).unwrap();
    assert_eq!(r2.rank, 1, "the dependent row has no freedom left");
    let v = s.qdot().clone();
    assert!((&base * &v - &t_base).amax() < 1e-10, "level 1 undisturbed");
    assert!(
        ((j2.row(1) * &v)[0] - 0.7).abs() < 1e-10,
        "the free row is met"
    );
    assert!(v.iter().all(|x| x.is_finite()));

    // Inconsistent repeated rows: the least-squares compromise (their mean).
    let mut j3 = DMatrix::zeros(2, nv);
    j3.row_mut(0).copy_from(&base.row(1));
    j3.row_mut(1).copy_from(&base.row(1));
    let mut s = HierarchicalSolver::new(nv, 2, SolverParams::default()).unwrap();
    let r = s
        .add_level(&j3, &DVector::from_vec(vec![1.0, 2.0]))
        .unwrap();
    assert_eq!(r.rank, 1);
    assert!(((base.row(1) * s.qdot())[0] - 1.5).abs() < 1e-12);

    // An all-zero level: rank 0, nothing moves, the next level keeps every direction.
    let mut s = HierarchicalSolver::new(nv, 3, SolverParams::default()).unwrap();
    let r = s
        .add_level(
            &DMatrix::zeros(3, nv),
            &DVector::from_vec(vec![1.0, 1.0, 1.0]),
        )
        .unwrap();
    assert_eq!(r.rank, 0);
    assert_eq!(s.free(), nv);
    assert_eq!(s.qdot().amax(), 0.0);
}
