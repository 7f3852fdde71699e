//! Wall-clock and process CPU time of one depth-frame insertion (the benchmark frame, 2.5 cm,
//! max range 4 m) in the ray mode (near field judged voxel by voxel, and every ray walked
//! whole: the same map) and the projective mode: on a loaded machine criterion's
//! wall-clock figures include the time other processes hold the cores, the CPU time of both
//! threads does not.
//!
//! `cargo run --release -p walkvision-world --example insert_timing [N [projective|rays|whole]]`

use world::{DepthImage, InsertOptions, Inserter, MapParams, OccupancyMap};

#[path = "../benches/room_scene.rs"]
mod room_scene;

#[path = "cpu_time/mod.rs"]
mod cpu_time;
use cpu_time::cpu_seconds;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|x| x.parse().ok())
        .unwrap_or(40);
    let depth = room_scene::render();
    let img = DepthImage::new(room_scene::W, room_scene::H, &depth)?;
    let (k, pose) = (room_scene::intrinsics(), room_scene::pose());
    let opts = InsertOptions {
        max_range: Some(4.0),
    };
    let mut ins = Inserter::new();
    // 0: projective, 1: rays (near field judged voxel by voxel), 2: rays all walked whole.
    let only = std::env::args().nth(2);
    let names = ["projective", "rays", "whole"];
    for mode in [0, 1, 2] {
        if only.as_deref().is_some_and(|o| o != names[mode]) {
            continue;
        }
        let projective = mode == 0;
        ins.set_near_field(mode == 1);
        // The whole walk is ~10x slower: fewer frames.
        let frames = if mode == 2 { n.div_ceil(8) } else { n };
        let mut maps = (0..frames)
            .map(|_| OccupancyMap::new(MapParams::default()))
            .collect::<Result<Vec<_>, _>>()?;
        let (t0, c0) = (std::time::Instant::now(), cpu_seconds());
        let mut stats = world::InsertStats::default();
        for m in &mut maps {
            stats = if projective {
                ins.insert_depth_projected(m, &img, &k, &pose, &opts)?
            } else {
                ins.insert_depth(m, &img, &k, &pose, &opts)?
            };
        }
        let wall = t0.elapsed().as_secs_f64() / frames as f64 * 1e3;
        let cpu = (cpu_seconds() - c0) / frames as f64 * 1e3;
        println!(
            "{}: wall {wall:.1} ms, CPU {cpu:.1} ms per frame ({} threads, {frames} frames)",
            ["projective", "rays", "rays, every ray walked whole"][mode],
            rayon::current_num_threads()
        );
        println!(
            "  {} rays, {} free and {} occupied voxels, {} judged",
            stats.rays, stats.free_voxels, stats.occupied_voxels, stats.judged_voxels
        );
    }
    Ok(())
}
