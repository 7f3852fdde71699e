//! The filter on rendered sequences of a textured room.

mod common;

use common::*;
use nalgebra::Vector3;
use slam::{SlamError, quat};

fn truth(poses: &[Pose]) -> Vec<Vector3<f64>> {
    poses.iter().map(|p| p.pos - poses[0].pos).collect()
}

fn assert_spd(slam: &slam::Slam, frame: usize) {
    let p = slam.covariance().into_owned();
    // Exactly symmetric after every step (the filter symmetrises the diagonal blocks and
    // writes every other block symmetrically).
    let asym = (&p - p.transpose()).amax();
    assert!(asym == 0.0, "frame {frame}: asymmetry {asym}");
    // Exact null directions are legitimate: the quaternion normalisation projects out the
    // quaternion's norm, and a feature's anchor equals the camera position on the frame it
    // is initialised. So the check is positive semi-definiteness up to rounding.
    let eig = p.clone().symmetric_eigen().eigenvalues;
    let max = eig.max();
    let min = eig.min();
    assert!(
        min > -1e-10 * max,
        "frame {frame}: eigenvalue {min} (max {max}, dim {})",
        p.nrows()
    );
}

/// With the generator's (noisy, biased) motion as control input the trajectory is accurate,
/// and better than constant velocity alone; the covariance stays symmetric positive
/// definite all along, and the map is built without any initial landmark.
#[test]
fn circle_walk_with_control_beats_constant_velocity() {
    let poses = walk(90, 0.75, 0.25);
    let images = render_all(&poses);
    let inc = increments(&poses, 0.001, 0.002, 0.0005, 7);
    let gt = truth(&poses);

    let mut slam = filter(&poses[0]);
    assert_eq!(slam.feature_count(), 0);
    let mut frame = 0;
    let mut max_features = 0;
    let est = run(&mut slam, &images, Some(&inc), &mut |s| {
        frame += 1;
        max_features = max_features.max(s.feature_count());
        if frame % 3 == 0 {
            assert_spd(s, frame);
        }
    });
    let ate_control = ate(&est, &gt);

    // Dead reckoning of the same increments.
    let mut r = nalgebra::Matrix3::<f64>::identity();
    let mut p = Vector3::zeros();
    let mut dr = vec![p];
    for i in &inc {
        p += r * i.delta_position;
        r *= quat::rot(&quat::from_rotvec(&i.delta_rotation));
        dr.push(p);
    }
    let ate_dead = ate(&dr, &gt);

    let mut cv = filter(&poses[0]);
    let v0 = (poses[1].pos - poses[0].pos) * 30.0;
    cv.set_velocity(v0, Vector3::zeros());
    let est_cv = run(&mut cv, &images, None, &mut |_| {});
    let ate_cv = ate(&est_cv, &gt);
    eprintln!(
        "ATE (SE(3)-aligned, 91 frames, 0.75 m circle): control {:.4} m, constant velocity {:.4} m, \
         dead reckoning {:.4} m; features {} (max {}), converted to XYZ {}",
        ate_control,
        ate_cv,
        ate_dead,
        slam.feature_count(),
        max_features,
        slam.landmarks().filter(|l| !l.inverse_depth).count()
    );
    assert!(max_features >= 8, "features {max_features}");
    assert!(ate_control < 0.02, "ATE with control {ate_control}");
    assert!(
        ate_control < ate_cv,
        "control {ate_control} vs constant velocity {ate_cv}"
    );
}

/// A static camera initialises no landmark, with or without a (zero) control input.
#[test]
fn static_camera_initialises_no_landmark() {
    let poses = walk(30, 0.75, 0.0);
    let images = render_all(&poses[..16]);
    let inc = increments(&poses, 0.0, 0.0, 0.0, 1);
    for control in [None, Some(&inc[..])] {
        let mut slam = filter(&poses[0]);
        run(&mut slam, &images, control, &mut |s| {
            assert_eq!(
                s.feature_count(),
                0,
                "a landmark was initialised while static"
            )
        });
        assert!(slam.position().norm() < 1e-6);
    }
}

/// Bad frames are errors naming the culprit, and leave the filter as it was; the same
/// input twice gives bit-identical states.
#[test]
fn bad_input_and_determinism() {
    let poses = walk(12, 0.75, 0.25);
    let images = render_all(&poses);
    let inc = increments(&poses, 0.001, 0.002, 0.0, 3);
    let mut a = filter(&poses[0]);
    let small = camera::GrayImage::new(100, 80, 0);
    assert!(matches!(
        a.step(&small, 1.0 / 30.0, None, None),
        Err(SlamError::ImageSize { got_width: 100, .. })
    ));
    assert!(matches!(
        a.step(&images[1], f64::NAN, None, None),
        Err(SlamError::Parameter { name: "dt", .. })
    ));
    let mut bad = inc[0];
    bad.delta_position.x = f64::NAN;
    assert!(matches!(
        a.step(&images[1], 1.0 / 30.0, Some(&bad), None),
        Err(SlamError::NonFinite { name: "control" })
    ));
    assert!(matches!(
        a.step(
            &images[1],
            1.0 / 30.0,
            None,
            Some(Vector3::new(0.0, f64::INFINITY, 0.0))
        ),
        Err(SlamError::NonFinite { name: "gyro" })
    ));
    assert_eq!(a.state_dim(), 13);
    let black = camera::GrayImage::new(320, 240, 0);
    a.step(&black, 1.0 / 30.0, Some(&inc[0]), None)
        .expect("a black frame is a frame");
    assert_eq!(a.feature_count(), 0, "no corner in a black frame");

    let mut b = filter(&poses[0]);
    let mut c = filter(&poses[0]);
    run(&mut b, &images, Some(&inc), &mut |_| {});
    run(&mut c, &images, Some(&inc), &mut |_| {});
    assert!(b.feature_count() > 0);
    assert_eq!(b.state().as_slice(), c.state().as_slice());
    assert_eq!(
        b.covariance()
            .iter()
            .map(|x| x.to_bits())
            .collect::<Vec<_>>(),
        c.covariance()
            .iter()
            .map(|x| x.to_bits())
            .collect::<Vec<_>>()
    );

    let mut params = slam::SlamParams::new(camera());
    params.sigma_rho = 0.1;
    assert!(matches!(
        slam::Slam::new(params),
        Err(SlamError::Parameter {
            name: "sigma_rho",
            ..
        })
    ));
}

/// The gyro update pulls the angular velocity to the reading.
#[test]
fn gyro_measurement_updates_angular_velocity() {
    let poses = walk(2, 0.75, 0.0);
    let images = render_all(&poses);
    let mut s = filter(&poses[0]);
    let g = Vector3::new(0.0, -0.3, 0.0);
    for _ in 0..5 {
        s.step(&images[1], 1.0 / 30.0, None, Some(g))
            .expect("frame");
    }
    let w = Vector3::new(s.state()[10], s.state()[11], s.state()[12]);
    assert!((w - g).norm() < 0.02, "omega {w}");
    assert_spd(&s, 5);
}

/// Over a longer (straight) walk, features gain parallax and are converted to XYZ (the covariance
/// staying positive semi-definite through the conversions) and the estimate stays accurate.
#[test]
fn long_walk_converts_features_to_xyz() {
    // A nearly straight walk of 1.6 m: the side walls give the parallax.
    let poses = walk(120, 50.0, 0.4);
    let images = render_all(&poses);
    let inc = increments(&poses, 0.001, 0.002, 0.0005, 11);
    let mut slam = filter(&poses[0]);
    let (mut converted, mut deleted, mut frame) = (0, 0, 0);
    let mut est = vec![slam.position()];
    for k in 1..images.len() {
        let r = slam
            .step(&images[k], 1.0 / 30.0, Some(&inc[k - 1]), None)
            .expect("frame");
        converted += r.converted;
        deleted += r.deleted;
        frame += 1;
        if r.converted > 0 || r.deleted > 0 {
            assert_spd(&slam, frame);
        }
        est.push(slam.position());
    }
    let err = ate(&est, &truth(&poses));
    eprintln!(
        "121 frames, straight 1.6 m: ATE {err:.4} m, converted {converted}, deleted {deleted}, features {}",
        slam.feature_count()
    );
    assert!(converted > 0, "no feature converted");
    assert!(err < 0.02, "ATE {err}");
}

/// The plan anchor ([`slam::PlanAnchor`]): increments whose errors add up (a drift of 1 mm
/// a frame along the walk) carry the estimate away, while the same increments anchored to
/// the planned positions stay within a few deviation standard deviations of the plan, and
/// the position's covariance settles instead of growing. No feature here (blank frames):
/// the motion model alone.
#[test]
fn the_plan_anchor_bounds_the_error_of_the_planned_motion() {
    let poses = out_and_back(60, 1.0);
    let blank = vec![camera::GrayImage::new(camera().width, camera().height, 128); poses.len()];
    let start = poses[0].pos;
    // The planned motion's increments with a drift of 1 mm per frame along the camera's z.
    let drift = Vector3::new(0.0, 0.0, 0.001);
    let plain: Vec<slam::MotionIncrement> = increments(&poses, 0.0, 0.0, 0.0, 5)
        .into_iter()
        .map(|i| {
            // Stated noise: 2 mm and 1.5 mrad a frame (the dataset defaults).
            slam::MotionIncrement::isotropic(
                i.delta_position + drift,
                i.delta_rotation,
                0.002,
                0.0015,
            )
        })
        .collect();
    let anchored: Vec<slam::MotionIncrement> = plain
        .iter()
        .zip(&poses[1..])
        .map(|(i, p)| {
            i.with_anchor(slam::PlanAnchor {
                position: p.pos - start,
                deviation_std: Vector3::new(0.005, 0.005, 0.0015),
                correlation_time: 0.3,
            })
        })
        .collect();
    let gt = truth(&poses);
    let mut worst = [0.0f64; 2];
    let mut sd = [0.0f64; 2];
    for (k, inc) in [&plain, &anchored].into_iter().enumerate() {
        let mut slam = filter(&poses[0]);
        let est = run(&mut slam, &blank, Some(inc), &mut |_| {});
        assert_eq!(slam.feature_count(), 0);
        worst[k] = est
            .iter()
            .zip(&gt)
            .map(|(e, t)| (e - t).norm())
            .fold(0.0, f64::max);
        let c = slam.covariance();
        sd[k] = (c[(0, 0)] + c[(1, 1)] + c[(2, 2)]).sqrt();
    }
    eprintln!(
        "worst error plain {:.4} m, anchored {:.4} m; position sd {sd:?}",
        worst[0], worst[1]
    );
    // 120 frames of 1 mm: the plain increments end 0.12 m off.
    assert!(worst[0] > 0.1, "{worst:?}");
    // Anchored: the drift's pull of 1 mm a frame against a pull back of 1 - exp(-dt / tau)
    // (10.5 %) of the deviation a frame balances at ~1 cm.
    assert!(worst[1] < 0.012, "{worst:?}");
    // The stationary deviation: sqrt(5^2 + 5^2 + 1.5^2) mm = 7.2 mm, and the plain
    // increments' 2 mm a frame random walk much more (3.5 mm x sqrt(120) = 38 mm).
    assert!((sd[1] - 0.0072).abs() < 0.0005, "{sd:?}");
    assert!(sd[0] > 0.015, "{sd:?}");
}
