//! The pink-ball detector on seeded synthetic scenes with exact truth.

use vision::ball::{BallDetector, BallParams, Detection, NotFound, single_view};
use vision::depth::StereoGeometry;
use vision::synthetic::{Material, Object, PINK, Rig, Shape, ball_case, textured_scene};

fn geom(rig: &Rig) -> StereoGeometry {
    rig.geometry()
}

#[test]
fn balls_near_one_metre_are_located_within_a_centimetre() {
    let rig = Rig::vga();
    let mut det = BallDetector::new(BallParams::default(), rig.width, rig.height);
    let mut checked = 0;
    let mut index = 0;
    while checked < 6 {
        let case = ball_case(11, index, &rig);
        index += 1;
        if (case.centre[2] - 1.0).abs() > 0.3 {
            continue;
        }
        checked += 1;
        let pair = case.scene.render_pair(&rig);
        let Detection::Found(b) = det
            .detect(&pair.left.rgb, &pair.right.rgb, &geom(&rig))
            .unwrap()
        else {
            panic!("case {index}: not found");
        };
        let e: f64 = (0..3)
            .map(|i| (b.position[i] - case.centre[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        eprintln!(
            "z {:.2} occluded {} error {:.2} mm",
            case.centre[2],
            case.occluded,
            e * 1e3
        );
        assert!(e < 0.01, "case {index}: error {e} m");
        // The covariance is a proper one whose depth sigma is of the order of the error.
        let sz = b.covariance[(2, 2)].sqrt();
        assert!(sz > 0.0 && sz < 0.02, "sigma_z {sz}");
        assert!(
            b.covariance
                .symmetric_eigenvalues()
                .iter()
                .all(|&l| l >= -1e-15)
        );
    }
}

#[test]
fn a_ball_free_scene_gives_no_detection() {
    let rig = Rig::vga();
    let mut det = BallDetector::new(BallParams::default(), rig.width, rig.height);
    for variant in 0..2 {
        let pair = textured_scene(variant).render_pair(&rig);
        let r = det
            .detect(&pair.left.rgb, &pair.right.rgb, &geom(&rig))
            .unwrap();
        assert_eq!(
            r,
            Detection::NotFound(NotFound::NoBlob),
            "variant {variant}"
        );
    }
}

#[test]
fn a_ball_seen_by_one_camera_only_or_outside_is_reported_as_such() {
    let rig = Rig::vga();
    let mut det = BallDetector::new(BallParams::default(), rig.width, rig.height);
    let ball = |centre: [f64; 3]| {
        let mut s = textured_scene(3);
        s.objects.truncate(2);
        s.objects.push(Object {
            shape: Shape::Sphere {
                centre,
                radius: 0.06,
            },
            material: Material {
                colour: PINK,
                contrast: 0.1,
                frequency: 20.0,
                seed: 5,
            },
        });
        s.render_pair(&rig)
    };
    // At 1 m the disparity is 60 px: a ball at u ~ 30 px in the left image is left of the
    // right image.
    let z = 1.0;
    let u = 20.0;
    let pair = ball([(u - rig.cx) / rig.f * z, 0.0, z]);
    let r = det
        .detect(&pair.left.rgb, &pair.right.rgb, &geom(&rig))
        .unwrap();
    assert_eq!(r, Detection::NotFound(NotFound::OnlyLeft));
    // Far outside both images.
    let pair = ball([-3.0, 0.0, 1.0]);
    let r = det
        .detect(&pair.left.rgb, &pair.right.rgb, &geom(&rig))
        .unwrap();
    assert_eq!(r, Detection::NotFound(NotFound::NoBlob));
    // Mostly outside: only a sliver at the left border of the left image.
    let pair = ball([(-8.0 - rig.cx) / rig.f * z, 0.0, z]);
    let r = det
        .detect(&pair.left.rgb, &pair.right.rgb, &geom(&rig))
        .unwrap();
    assert!(
        matches!(
            r,
            Detection::NotFound(NotFound::OutsideImage | NotFound::NoBlob)
        ),
        "{r:?}"
    );
}

#[test]
fn detection_is_deterministic_and_checks_sizes() {
    let rig = Rig::vga();
    let case = ball_case(3, 1, &rig);
    let pair = case.scene.render_pair(&rig);
    let mut det = BallDetector::new(BallParams::default(), rig.width, rig.height);
    let a = det
        .detect(&pair.left.rgb, &pair.right.rgb, &geom(&rig))
        .unwrap();
    let b = det
        .detect(&pair.left.rgb, &pair.right.rgb, &geom(&rig))
        .unwrap();
    assert_eq!(a, b);
    let small = camera::RgbImage::new(10, 10, [0; 3]);
    assert!(det.detect(&small, &pair.right.rgb, &geom(&rig)).is_err());
}

/// A ball seen whole in one image only (the other camera's view blocked): its centre from
/// the circle's direction and apparent size (`single_view`) lies within the stated
/// covariance of the truth, from either camera, at 0.4-1.6 m and off axis.
#[test]
fn a_ball_in_one_image_is_located_from_its_size() {
    let rig = Rig::vga();
    let g = geom(&rig);
    let mut det = BallDetector::new(BallParams::default(), rig.width, rig.height);
    let radius = 0.06;
    let mut worst_rel: f64 = 0.0;
    let mut n = 0;
    for (k, centre) in [
        [0.0, 0.0, 0.6],
        [0.15, -0.08, 0.9],
        [-0.25, 0.1, 1.2],
        [0.3, 0.2, 1.6],
        [-0.05, 0.04, 0.45],
    ]
    .into_iter()
    .enumerate()
    {
        let mut s = textured_scene(3);
        s.objects.truncate(2);
        s.objects.push(Object {
            shape: Shape::Sphere { centre, radius },
            material: Material {
                colour: PINK,
                contrast: 0.1,
                frequency: 20.0,
                seed: 5,
            },
        });
        let pair = s.render_pair(&rig);
        let Detection::Found(stereo) = det.detect(&pair.left.rgb, &pair.right.rgb, &g).unwrap()
        else {
            panic!("case {k}: no stereo detection");
        };
        let (left, right) = det.candidates();
        let (l, r) = (left[0], right[0]);
        for (circle, is_right) in [(l, false), (r, true)] {
            let (p, cov) = single_view(&g, &circle, is_right, radius).expect("a fix");
            let e = nalgebra::Vector3::from(p) - nalgebra::Vector3::from(centre);
            // Within 3 sigma of its own covariance (Mahalanobis distance, 3 dof).
            let m2 = e.dot(&(cov.try_inverse().unwrap() * e));
            let rel = e.norm() / centre.iter().map(|c| c * c).sum::<f64>().sqrt();
            eprintln!(
                "case {k} right {is_right}: error {:.1} mm ({:.2} %), mahalanobis {:.2}, stereo \
                 error {:.1} mm",
                e.norm() * 1e3,
                rel * 100.0,
                m2.sqrt(),
                (nalgebra::Vector3::from(stereo.position) - nalgebra::Vector3::from(centre)).norm()
                    * 1e3
            );
            assert!(m2 < 3.0f64.powi(2) * 3.0, "case {k}: mahalanobis^2 {m2}");
            assert!(
                rel < if circle.partial { 0.05 } else { 0.01 },
                "case {k}: relative error {rel}"
            );
            worst_rel = worst_rel.max(rel);
            n += 1;
        }
    }
    assert_eq!(n, 10);
    // A degenerate circle or sphere gives no fix.
    let mut c = det.candidates().0[0];
    assert!(single_view(&g, &c, false, 0.0).is_none());
    c.radius = 0.0;
    assert!(single_view(&g, &c, false, radius).is_none());
    eprintln!("worst relative error {:.2} %", worst_rel * 100.0);
}
