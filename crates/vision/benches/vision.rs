//! Benchmarks of the vision pipeline on 640x480 synthetic pairs.
//!
//! `cargo bench -p walkvision-vision` (group `sgm`: 128 disparities, one thread, two
//! threads with two bands, eight paths; `ball`: detection + 3-D of a pair; `canny`,
//! `rectify`).

use camera::{CameraInfo, Distortion, Image, PinholeCamera};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use vision::ball::{BallDetector, BallParams};
use vision::filter::{Canny, CannyParams};
use vision::rectify::RectifyMap;
use vision::sgm::{Paths, Sgm, SgmParams};
use vision::synthetic::{Rig, ball_case, textured_scene};

fn sgm(c: &mut Criterion) {
    let rig = Rig::vga();
    let pair = textured_scene(0).render_pair(&rig);
    let (l, r) = (pair.left.rgb.to_gray(), pair.right.rgb.to_gray());
    let mut g = c.benchmark_group("sgm");
    g.sample_size(20);
    for (name, threads, bands, paths) in [
        ("640x480_d128_4paths_1thread", 1, 1, Paths::Four),
        ("640x480_d128_4paths_2threads", 2, 2, Paths::Four),
        ("640x480_d128_8paths_1thread", 1, 1, Paths::Eight),
        ("640x480_d128_8paths_2threads", 2, 2, Paths::Eight),
    ] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let params = SgmParams {
            num_disparities: 128,
            bands,
            paths,
            ..SgmParams::default()
        };
        let mut m = Sgm::new(params, rig.width, rig.height).unwrap();
        let mut out = Image::new(rig.width, rig.height, 0.0f32);
        g.bench_function(name, |b| {
            b.iter(|| pool.install(|| m.compute(black_box(&l), black_box(&r), &mut out).unwrap()))
        });
    }
    g.finish();
}

fn ball(c: &mut Criterion) {
    let rig = Rig::vga();
    let case = ball_case(7, 0, &rig);
    let pair = case.scene.render_pair(&rig);
    let geom = rig.geometry();
    let mut det = BallDetector::new(BallParams::default(), rig.width, rig.height);
    c.bench_function("ball/detect_3d_640x480_pair", |b| {
        b.iter(|| {
            det.detect(black_box(&pair.left.rgb), black_box(&pair.right.rgb), &geom)
                .unwrap()
        })
    });
}

fn filters(c: &mut Criterion) {
    let rig = Rig::vga();
    let view = textured_scene(0).render(&rig, [0.0; 3]);
    let gray = view.rgb.to_gray();
    let mut canny = Canny::new(CannyParams::default(), rig.width, rig.height).unwrap();
    let mut edges = camera::GrayImage::new(rig.width, rig.height, 0);
    c.bench_function("canny/640x480", |b| {
        b.iter(|| canny.detect(black_box(&gray), &mut edges).unwrap())
    });
    let cam = PinholeCamera::new(640, 480, 500.0, 500.0, 319.5, 239.5)
        .unwrap()
        .with_distortion(Distortion::from_coefficients(&[-0.25, 0.08, 0.0, 0.0, 0.0]));
    let map = RectifyMap::new(&CameraInfo::from_camera("left", &cam)).unwrap();
    let mut out = camera::GrayImage::new(640, 480, 0);
    c.bench_function("rectify/640x480_gray", |b| {
        b.iter(|| map.apply_gray(black_box(&gray), 0, &mut out).unwrap())
    });
}

criterion_group!(benches, sgm, ball, filters);
criterion_main!(benches);
