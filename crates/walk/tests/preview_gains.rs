//! Preview gains against an independent Riccati solver, and their structural properties.

use walk::preview::{CartTable, PreviewGains};

/// Golden values from SciPy's `solve_discrete_are` (an independent Schur-based solver) for
/// T = 5 ms, z_c = 0.814 m, g = 9.81, Q = 1, R = 1e-6, N_L = 320. Produced by
/// `python3 crates/walk/tests/data/riccati_gains.py 0.814` (scipy 1.17.1; it builds the augmented
/// system of the crate doc, calls `scipy.linalg.solve_discrete_are(At, Bt, Qt, R)` and
/// evaluates Gi, Gx, Gp(j) by the same closed-form expressions).
const GI: f64 = 6.187016237876707e+02;
const GX: [f64; 3] = [
    7.271943894295486e+04,
    2.154959769824029e+04,
    1.770126567287881e+02,
];
const GP: [(usize, f64); 7] = [
    (1, -6.187016237876707e+02),
    (2, -7.775073305102235e+02),
    (10, -1.103335177655544e+03),
    (50, -5.455004996790077e+02),
    (100, -2.290197332144406e+02),
    (200, -4.036716766714513e+01),
    (320, -5.028222646078325e+00),
];
const P00: f64 = 1.1753555534243485e+02;
const P11: f64 = 4.0687751753775246e+05;

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn hrp2_gains(q: f64, r: f64) -> PreviewGains {
    PreviewGains::compute(CartTable::new(0.005, 0.814, 9.81), q, r, 320).unwrap()
}

#[test]
fn gains_match_independent_riccati_solution() {
    let g = hrp2_gains(1.0, 1e-6);
    assert!(rel(g.gi, GI) < 1e-6, "Gi {} vs {}", g.gi, GI);
    for (k, want) in GX.iter().enumerate() {
        assert!(rel(g.gx[k], *want) < 1e-6, "Gx[{k}] {} vs {want}", g.gx[k]);
    }
    for (j, v) in GP {
        assert!(
            rel(g.gp[j - 1], v) < 1e-6,
            "Gp({j}) {} vs {}",
            g.gp[j - 1],
            v
        );
    }
    assert!(rel(g.p[(0, 0)], P00) < 1e-6 && rel(g.p[(1, 1)], P11) < 1e-6);
}

#[test]
fn first_preview_gain_is_minus_integral_gain() {
    for zc in [0.6, 0.814, 1.0] {
        let g = PreviewGains::compute(CartTable::new(0.005, zc, 9.81), 1.0, 1e-6, 320).unwrap();
        assert!(
            rel(g.gp[0], -g.gi) < 1e-12,
            "zc {zc}: Gp(1) {} Gi {}",
            g.gp[0],
            g.gi
        );
    }
}

#[test]
fn gains_invariant_under_joint_scaling_of_q_and_r() {
    let g = hrp2_gains(1.0, 1e-6);
    for s in [1e-3, 7.0, 1e4] {
        let h = hrp2_gains(s, s * 1e-6);
        assert!(rel(h.gi, g.gi) < 1e-8, "scale {s}: Gi {} vs {}", h.gi, g.gi);
        for k in 0..3 {
            assert!(rel(h.gx[k], g.gx[k]) < 1e-8);
        }
        for j in 0..320 {
            assert!((h.gp[j] - g.gp[j]).abs() < 1e-8 * g.gi.abs());
        }
        // while P itself scales with Q
        assert!(rel(h.p[(0, 0)], s * g.p[(0, 0)]) < 1e-8);
    }
    // and a different ratio does change them
    let other = hrp2_gains(1.0, 1e-5);
    assert!(rel(other.gi, g.gi) > 0.1);
}

#[test]
fn preview_gains_decay() {
    let g = hrp2_gains(1.0, 1e-6);
    let peak = g.gp.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(g.gp[319].abs() < 0.01 * peak);
    assert!(g.gp[319].abs() < g.gp[200].abs());
}
