//! 1-point RANSAC: matches on a part of the image that moves against the scene (injected
//! outliers: the region's content slides sideways from frame to frame) are rejected, and
//! the estimate stays where the clean run's is; without RANSAC the same matches pull it.

mod common;

use common::*;
use slam::{Slam, SlamParams, quat};

fn run_with(
    ransac: bool,
    images: &[camera::GrayImage],
    first: &Pose,
    inc: &[slam::MotionIncrement],
) -> (Vec<nalgebra::Vector3<f64>>, usize, usize) {
    let mut params = SlamParams::new(camera());
    let q = quat::from_matrix(&first.rot);
    params.initial_orientation = [q[0], q[1], q[2], q[3]];
    params.ransac = ransac;
    let mut s = Slam::new(params).expect("params");
    let mut est = vec![s.position()];
    let (mut rejected, mut matched) = (0, 0);
    for k in 1..images.len() {
        let r = s
            .step(&images[k], 1.0 / 30.0, Some(&inc[k - 1]), None)
            .expect("frame");
        rejected += r.rejected;
        matched += r.matched;
        est.push(s.position());
    }
    (est, rejected, matched)
}

#[test]
fn outlier_matches_are_rejected() {
    let poses = walk(90, 0.75, 0.25);
    let mut images = render_all(&poses);
    for (k, img) in images.iter_mut().enumerate().skip(20) {
        shift_region(img, if k % 2 == 1 { 6 } else { 0 });
    }
    let inc = increments(&poses, 0.001, 0.002, 0.0005, 7);
    let gt: Vec<_> = poses.iter().map(|p| p.pos - poses[0].pos).collect();
    let (est_r, rejected, matched_r) = run_with(true, &images, &poses[0], &inc);
    let (est_p, rejected_p, matched_p) = run_with(false, &images, &poses[0], &inc);
    let (ate_r, ate_p) = (ate(&est_r, &gt), ate(&est_p, &gt));
    eprintln!(
        "sliding distractor: ATE with 1-point RANSAC {ate_r:.4} m ({rejected} of {} matches rejected), \
         without {ate_p:.4} m ({matched_p} matches)",
        matched_r + rejected
    );
    assert_eq!(rejected_p, 0);
    assert!(rejected >= 10, "only {rejected} outliers rejected");
    assert!(ate_r < 0.02, "ATE with RANSAC {ate_r}");
    assert!(ate_r < ate_p, "RANSAC {ate_r} vs none {ate_p}");
    // Deterministic: the hypotheses come from the filter's own seeded generator.
    let (again, rej2, _) = run_with(true, &images, &poses[0], &inc);
    assert_eq!(rej2, rejected);
    assert_eq!(again, est_r);
}
