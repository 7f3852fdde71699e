//! The innovation-sequence test (`SlamParams::innovation_window`): a part of the image
//! whose content drifts steadily against the scene (what a corner formed by an occlusion
//! boundary does as the view changes) gives matches whose innovations keep one direction;
//! their features are retired and the estimate stays near the clean run's. On the clean
//! room the test retires (almost) nothing.

mod common;

use common::*;
use slam::{Slam, SlamParams, quat};

fn run_with(
    window: usize,
    images: &[camera::GrayImage],
    first: &Pose,
    inc: &[slam::MotionIncrement],
) -> (Vec<nalgebra::Vector3<f64>>, usize) {
    let mut params = SlamParams::new(camera());
    let q = quat::from_matrix(&first.rot);
    params.initial_orientation = [q[0], q[1], q[2], q[3]];
    params.innovation_window = window;
    let mut s = Slam::new(params).expect("params");
    let mut est = vec![s.position()];
    let mut retired = 0;
    for k in 1..images.len() {
        let r = s
            .step(&images[k], 1.0 / 30.0, Some(&inc[k - 1]), None)
            .expect("frame");
        assert_eq!(r.retired, s.retired().len());
        retired += r.retired;
        est.push(s.position());
    }
    (est, retired)
}

#[test]
fn drifting_matches_are_retired() {
    let poses = walk(90, 0.75, 0.25);
    let clean = render_all(&poses);
    let mut images = clean.clone();
    for (k, img) in images.iter_mut().enumerate().skip(20) {
        // 0.5 px per frame: inside the search window, never a jump.
        shift_region(img, (k - 20) / 2);
    }
    let inc = increments(&poses, 0.001, 0.002, 0.0005, 7);
    let gt: Vec<_> = poses.iter().map(|p| p.pos - poses[0].pos).collect();
    let (est_on, retired_on) = run_with(10, &images, &poses[0], &inc);
    let (est_off, retired_off) = run_with(0, &images, &poses[0], &inc);
    let (est_clean, retired_clean) = run_with(10, &clean, &poses[0], &inc);
    let (ate_on, ate_off, ate_clean) =
        (ate(&est_on, &gt), ate(&est_off, &gt), ate(&est_clean, &gt));
    eprintln!(
        "drifting region: ATE with the innovation test {ate_on:.4} m ({retired_on} retired), \
         without {ate_off:.4} m; clean room {ate_clean:.4} m ({retired_clean} retired)"
    );
    assert_eq!(retired_off, 0);
    assert!(retired_on >= 1, "no feature retired");
    assert!(retired_clean <= 1, "{retired_clean} clean features retired");
    assert!(ate_on < ate_off, "test on {ate_on} vs off {ate_off}");
    // Deterministic.
    let (again, r2) = run_with(10, &images, &poses[0], &inc);
    assert_eq!(r2, retired_on);
    assert_eq!(again, est_on);
}
