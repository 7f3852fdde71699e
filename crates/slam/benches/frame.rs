//! Frame time of `Slam::step` at 320x240 with a map of up to 100 landmarks.
//!
//! First an own loop over a 240-frame rendered walk (p50 / p99 / max of every frame, the
//! map growing to its 100-feature capacity), then criterion on single frames of the full
//! map.

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::Instant;

use common::*;
use criterion::{BatchSize, Criterion};
use slam::{Slam, SlamParams, quat};

fn big_filter(first: &Pose) -> Slam {
    let mut params = SlamParams::new(camera());
    let q = quat::from_matrix(&first.rot);
    params.initial_orientation = [q[0], q[1], q[2], q[3]];
    params.target_visible = 40;
    params.max_new_per_frame = 4;
    params.grid = (6, 4);
    params.max_features = 100;
    Slam::new(params).expect("valid parameters")
}

fn main() {
    let frames = 240;
    let poses = walk(frames, 0.75, 0.25);
    let images = render_all(&poses);
    let inc = increments(&poses, 0.001, 0.002, 0.0005, 7);
    let mut slam = big_filter(&poses[0]);
    let mut times = Vec::with_capacity(frames);
    let mut max_features = 0;
    let mut reports = Vec::with_capacity(frames);
    for k in 1..images.len() {
        let t = Instant::now();
        let r = slam
            .step(&images[k], 1.0 / 30.0, Some(&inc[k - 1]), None)
            .expect("frame");
        times.push(t.elapsed().as_secs_f64() * 1e3);
        max_features = max_features.max(r.features);
        reports.push(r);
    }
    let mut sorted = times.clone();
    sorted.sort_by(f64::total_cmp);
    let pct = |p: f64| sorted[((sorted.len() - 1) as f64 * p).round() as usize];
    println!(
        "own loop, {} frames, up to {} features (state dim {} at the end): p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms",
        times.len(),
        max_features,
        slam.state_dim(),
        pct(0.5),
        pct(0.99),
        sorted[sorted.len() - 1]
    );
    // What the slowest frames did (the p99 is the third slowest of 240).
    let mut slow: Vec<usize> = (0..times.len()).collect();
    slow.sort_by(|&a, &b| times[b].total_cmp(&times[a]));
    for &k in slow.iter().take(5) {
        let r = &reports[k];
        println!(
            "  frame {:3}: {:.3} ms, features {}, matched {}, initialised {}, converted {}, deleted {}, wide searches {}",
            k + 1,
            times[k],
            r.features,
            r.matched,
            r.initialised,
            r.converted,
            r.deleted,
            r.wide_searches
        );
    }

    // Criterion: one frame with the full map (the filter state after the loop is reused).
    let mut c = Criterion::default().configure_from_args();
    let last = images.len() - 1;
    c.bench_function("slam_step_320x240_full_map", |b| {
        b.iter_batched(
            || slam.clone(),
            |mut s| {
                s.step(&images[last], 1.0 / 30.0, Some(&inc[last - 1]), None)
                    .expect("frame")
            },
            BatchSize::LargeInput,
        )
    });
    c.final_summary();
}
