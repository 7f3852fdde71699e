//! ZMP tracking of the cart-table under the preview controller, on 0.2 m steps.

use nalgebra::Vector2;
use walk::WalkParams;
use walk::footsteps::{PlanSpec, Pose2};
use walk::preview::{CartTable, PreviewController, PreviewGains};
use walk::timeline::Timeline;

/// Max |p - p_ref| (x, y) over a 10-step straight walk, for the given timing and preview.
fn max_error(ss: f64, ds: f64, preview: f64) -> (f64, f64) {
    let params = WalkParams {
        single_support: ss,
        double_support: ds,
        preview_time: preview,
        ..WalkParams::default()
    };
    let left0 = Pose2::new(0.0153, 0.105, 0.0);
    let right0 = Pose2::new(0.0153, -0.105, 0.0);
    let com0 = Vector2::new(0.0153, 0.0);
    let plan = PlanSpec::straight(10, 0.2, 0.21);
    let mut tl = Timeline::new(&params, left0, right0, 0.0, com0, plan.first_swing);
    tl.append(&plan.steps, plan.frame, None, |_, _| Ok(()))
        .unwrap();
    let model = CartTable::new(params.dt, 0.814, 9.81);
    let gains = PreviewGains::compute(model, 1.0, 1e-6, params.preview_len()).unwrap();
    let mut pc = PreviewController::at_rest(&gains, com0);
    let (mut ex, mut ey) = (0.0f64, 0.0f64);
    for k in 0..tl.total() {
        let e = pc.zmp(&gains) - tl.zmp(k);
        ex = ex.max(e.x.abs());
        ey = ey.max(e.y.abs());
        pc.step(&gains, tl.zmp(k), |j| tl.zmp(k + j));
    }
    (ex, ey)
}

#[test]
fn tracking_within_10mm_for_078_002() {
    let (ex, ey) = max_error(0.78, 0.02, 1.6);
    eprintln!("SS 0.78 / DS 0.02, 1.6 s preview: max err x {ex:.5} y {ey:.5} m");
    assert!(ex <= 0.010 && ey <= 0.010);
}

#[test]
fn tracking_within_3mm_for_07_01() {
    let (ex, ey) = max_error(0.7, 0.1, 1.6);
    eprintln!("SS 0.7 / DS 0.1, 1.6 s preview: max err x {ex:.5} y {ey:.5} m");
    assert!(ex <= 0.003 && ey <= 0.003);
}

#[test]
fn shorter_preview_is_measurably_worse() {
    let (ex, ey) = max_error(0.78, 0.02, 1.6);
    let (sx, sy) = max_error(0.78, 0.02, 0.8);
    eprintln!("0.8 s preview: max err x {sx:.5} y {sy:.5} m (1.6 s: {ex:.5} {ey:.5})");
    assert!(sx.max(sy) > 1.5 * ex.max(ey));
}
