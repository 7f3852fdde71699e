//! Insertion rate on the benchmark frame, and the frame as a point cloud for OctoMap.
//!
//! `cargo run --release -p walkvision-world --example insert_rate -- OUTDIR [REPEATS]` writes
//! `OUTDIR/cloud.bin` (origin then points, world frame, little-endian f64 x y z, only the
//! rays within 4 m), `OUTDIR/ours.bt` (the map of one frame) and `OUTDIR/ours.ply`, and prints
//! one JSON line with the median time of one frame and points per second.
//! `tools/check_octomap.py rate` runs it and times OctoMap on the same cloud in the same run.

use std::io::Write;
use std::time::Instant;

use nalgebra::Point3;
use world::{DepthImage, InsertOptions, Inserter, MapParams, OccupancyMap};

#[path = "../benches/room_scene.rs"]
mod room_scene;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = std::path::PathBuf::from(args.next().ok_or("usage: insert_rate OUTDIR [REPEATS]")?);
    let repeats: usize = args.next().map_or(Ok(20), |s| s.parse())?;
    std::fs::create_dir_all(&out)?;
    let depth = room_scene::render();
    let k = room_scene::intrinsics();
    let pose = room_scene::pose();
    let opts = InsertOptions {
        max_range: Some(4.0),
    };
    // Points in the camera frame, for the point-cloud path (same rays as the depth image).
    let mut points_cam = Vec::with_capacity(depth.len());
    for (i, &d) in depth.iter().enumerate() {
        let (u, v, d) = (
            (i % room_scene::W) as f64,
            (i / room_scene::W) as f64,
            f64::from(d),
        );
        points_cam.push(Point3::new((u - k.cx) / k.fx * d, (v - k.cy) / k.fy * d, d));
    }
    let within: Vec<Point3<f64>> = points_cam
        .iter()
        .copied()
        .filter(|p| p.coords.norm() <= 4.0)
        .collect();
    let img = DepthImage::new(room_scene::W, room_scene::H, &depth)?;
    let mut ins = Inserter::new();
    let mut times = Vec::new();
    for _ in 0..repeats {
        let mut map = OccupancyMap::new(MapParams::default())?;
        let t = Instant::now();
        ins.insert_depth(&mut map, &img, &k, &pose, &opts)?;
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    // The projective mode on the same frame, and its agreement with the ray mode.
    let mut proj_times = Vec::new();
    let mut proj_map = OccupancyMap::new(MapParams::default())?;
    for _ in 0..repeats {
        proj_map = OccupancyMap::new(MapParams::default())?;
        let t = Instant::now();
        ins.insert_depth_projected(&mut proj_map, &img, &k, &pose, &opts)?;
        proj_times.push(t.elapsed().as_secs_f64());
    }
    proj_times.sort_by(f64::total_cmp);
    let proj_median = proj_times[proj_times.len() / 2];
    let mut ray_map = OccupancyMap::new(MapParams::default())?;
    ins.insert_depth(&mut ray_map, &img, &k, &pose, &opts)?;
    let agreement = room_scene::agreement(&ray_map, &proj_map);
    // The same rays as a cloud (only those within range, as given to OctoMap).
    let mut cloud_times = Vec::new();
    let mut cloud_map = OccupancyMap::new(MapParams::default())?;
    for _ in 0..repeats {
        cloud_map = OccupancyMap::new(MapParams::default())?;
        let t = Instant::now();
        ins.insert_points(&mut cloud_map, &within, &pose, &opts)?;
        cloud_times.push(t.elapsed().as_secs_f64());
    }
    cloud_times.sort_by(f64::total_cmp);
    let cloud_median = cloud_times[cloud_times.len() / 2];

    let mut f = std::io::BufWriter::new(std::fs::File::create(out.join("cloud.bin"))?);
    let o = pose.translation.vector;
    for c in [o.x, o.y, o.z] {
        f.write_all(&c.to_le_bytes())?;
    }
    for p in &within {
        let w = pose * p;
        for c in [w.x, w.y, w.z] {
            f.write_all(&c.to_le_bytes())?;
        }
    }
    f.flush()?;
    world::write_bt(
        &cloud_map,
        std::io::BufWriter::new(std::fs::File::create(out.join("ours.bt"))?),
    )?;
    world::write_ply(
        &cloud_map,
        world::PlyFormat::Ascii,
        false,
        std::io::BufWriter::new(std::fs::File::create(out.join("ours.ply"))?),
    )?;
    let c = cloud_map.counts();
    println!(
        "{{\"threads\": {}, \"rays\": {}, \"rays_within_4m\": {}, \"depth_frame_s\": {median:.6}, \"depth_points_per_s\": {:.0}, \"cloud_s\": {cloud_median:.6}, \"cloud_points_per_s\": {:.0}, \"occupied\": {}, \"free\": {}, \"projective_s\": {proj_median:.6}, \"projective_vs_ray\": \"{agreement}\"}}",
        rayon::current_num_threads(),
        depth.len(),
        within.len(),
        depth.len() as f64 / median,
        within.len() as f64 / cloud_median,
        c.occupied,
        c.free
    );
    Ok(())
}
