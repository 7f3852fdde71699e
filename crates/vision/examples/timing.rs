//! Timing of SGM and of the ball detector on a loaded machine, where criterion's means
//! include the time other processes hold the cores: the fastest and the median of N calls
//! (the fastest approaches the time on a free core).
//!
//! `cargo run --release -p walkvision-vision --example timing [N]` prints, for the
//! 640x480 synthetic pair of the benches: SGM with 128 disparities and four paths on one
//! thread and on two threads (two bands), and ball detection + 3-D.

use camera::Image;
use std::time::Instant;
use vision::ball::{BallDetector, BallParams};
use vision::sgm::{Sgm, SgmParams};
use vision::synthetic::{Rig, ball_case, textured_scene};

/// Fastest and median milliseconds of `n` calls of `f`.
fn time(n: usize, mut f: impl FnMut()) -> (f64, f64) {
    let mut ts: Vec<f64> = (0..n)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ts.sort_by(f64::total_cmp);
    (ts[0], ts[n / 2])
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(20)
        .max(1);
    let rig = Rig::vga();
    let pair = textured_scene(0).render_pair(&rig);
    let (l, r) = (pair.left.rgb.to_gray(), pair.right.rgb.to_gray());
    let mut out = Image::new(rig.width, rig.height, 0.0f32);
    for (threads, bands) in [(1, 1), (2, 2)] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()?;
        let params = SgmParams {
            bands,
            ..SgmParams::default()
        };
        let mut sgm = Sgm::new(params, rig.width, rig.height)?;
        let (min, med) = time(n, || {
            pool.install(|| sgm.compute(&l, &r, &mut out))
                .expect("sizes match")
        });
        println!(
            "sgm 640x480 d128 4 paths, {threads} thread(s): min {min:.1} ms, median {med:.1} ms"
        );
    }
    let case = ball_case(7, 0, &rig);
    let pair = case.scene.render_pair(&rig);
    let geom = rig.geometry();
    let mut det = BallDetector::new(BallParams::default(), rig.width, rig.height);
    let (min, med) = time(n * 10, || {
        std::hint::black_box(
            det.detect(&pair.left.rgb, &pair.right.rgb, &geom)
                .expect("sizes match"),
        );
    });
    println!(
        "ball detect + 3-D, 640x480 pair: min {:.3} ms, median {:.3} ms",
        min, med
    );
    Ok(())
}
