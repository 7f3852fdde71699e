//! Semi-global matching on synthetic pairs with exact ground truth.

use camera::Image;
use vision::sgm::{Paths, Sgm, SgmParams};
use vision::synthetic::{Rig, textured_scene};

/// Bad-2px on the non-occluded pixels with ground truth (invalid counts as bad).
fn bad2(disp: &Image<f32>, gt: &Image<f32>, mask: &camera::GrayImage) -> (f64, f64) {
    let (mut n, mut bad, mut invalid) = (0usize, 0usize, 0usize);
    for ((&d, &g), &m) in disp.data().iter().zip(gt.data()).zip(mask.data()) {
        if m != 255 || !g.is_finite() {
            continue;
        }
        n += 1;
        if !d.is_finite() {
            invalid += 1;
            bad += 1;
        } else if (d - g).abs() > 2.0 {
            bad += 1;
        }
    }
    (bad as f64 / n as f64, invalid as f64 / n as f64)
}

fn small_rig() -> Rig {
    Rig {
        width: 320,
        height: 240,
        f: 250.0,
        cx: 159.5,
        cy: 119.5,
        baseline: 0.12,
    }
}

#[test]
fn sgm_recovers_the_disparity_of_a_textured_scene() {
    let rig = small_rig();
    let pair = textured_scene(0).render_pair(&rig);
    let (l, r) = (pair.left.rgb.to_gray(), pair.right.rgb.to_gray());
    for paths in [Paths::Four, Paths::Eight] {
        let params = SgmParams {
            num_disparities: 64,
            paths,
            ..SgmParams::default()
        };
        let mut sgm = Sgm::new(params, rig.width, rig.height).unwrap();
        let mut out = Image::new(rig.width, rig.height, 0.0f32);
        sgm.compute(&l, &r, &mut out).unwrap();
        let (bad, invalid) = bad2(&out, &pair.disparity, &pair.nonoccluded);
        eprintln!(
            "{paths:?}: bad-2px {:.2} %, invalid {:.2} %",
            100.0 * bad,
            100.0 * invalid
        );
        assert!(bad < 0.08, "{paths:?}: bad-2px {bad}");
        // Sub-pixel: the median error of the good pixels is well below a pixel.
        let mut errs: Vec<f32> = out
            .data()
            .iter()
            .zip(pair.disparity.data())
            .zip(pair.nonoccluded.data())
            .filter(|((d, _), m)| **m == 255 && d.is_finite())
            .map(|((d, g), _)| (d - g).abs())
            .collect();
        errs.sort_by(f32::total_cmp);
        let med = errs[errs.len() / 2];
        assert!(med < 0.3, "median error {med}");
    }
}

#[test]
fn bands_are_deterministic_and_close_to_one_band() {
    let rig = small_rig();
    let pair = textured_scene(1).render_pair(&rig);
    let (l, r) = (pair.left.rgb.to_gray(), pair.right.rgb.to_gray());
    let run = |bands| {
        let p = SgmParams {
            num_disparities: 64,
            bands,
            ..SgmParams::default()
        };
        let mut sgm = Sgm::new(p, rig.width, rig.height).unwrap();
        let mut out = Image::new(rig.width, rig.height, 0.0f32);
        sgm.compute(&l, &r, &mut out).unwrap();
        out
    };
    let a = run(2);
    let b = run(2);
    assert!(
        a.data()
            .iter()
            .zip(b.data())
            .all(|(x, y)| x.to_bits() == y.to_bits())
    );
    let one = run(1);
    let (ba, _) = bad2(&a, &pair.disparity, &pair.nonoccluded);
    let (bo, _) = bad2(&one, &pair.disparity, &pair.nonoccluded);
    assert!((ba - bo).abs() < 0.01, "{ba} vs {bo}");
}

#[test]
fn mismatched_sizes_and_bad_parameters_are_errors() {
    let mut sgm = Sgm::new(SgmParams::default(), 64, 48).unwrap();
    let a = camera::GrayImage::new(64, 48, 0);
    let b = camera::GrayImage::new(63, 48, 0);
    let mut out = Image::new(64, 48, 0.0f32);
    let e = sgm.compute(&a, &b, &mut out).unwrap_err();
    assert!(e.to_string().contains("63x48"), "{e}");
    let bad = SgmParams {
        p2: 3,
        ..SgmParams::default()
    };
    assert!(
        Sgm::new(bad, 64, 48)
            .unwrap_err()
            .to_string()
            .contains("p2")
    );
    assert!(Sgm::new(SgmParams::default(), 4, 4).is_err());
}
