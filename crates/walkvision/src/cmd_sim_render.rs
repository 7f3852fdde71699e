//! `walkvision sim render`: the scene's cameras at one instant of a simulation.
//!
//! Runs the simulator from the scene's initial state to `--at` seconds, the robot standing
//! under its servos (or, with `--walk`, walking the default plan of `walkvision sim` with
//! the stabilizer), poses the scene once and renders every camera (or `--camera NAME`)
//! from that one state. Writes, in `--out`, per camera `NAME`:
//!
//! - `NAME.png`: the RGB image;
//! - `NAME_depth.png`: depth as 16-bit PNG at the TUM RGB-D scale (5000 per metre, 0 =
//!   no depth), `NAME_depth.pfm`: depth in metres as float PFM (`inf` = nothing);
//! - `NAME_ids.png`: the object ids colour-mapped, `NAME_ids_raw.png`: the ids as 16-bit
//!   grey (names in `ids.csv`);
//! - `NAME.yaml`: the ROS `camera_info` (K, D, R, P, `plumb_bob`); for a parallel stereo
//!   pair `left`/`right` the right camera's P carries `-fx B`;
//!
//! and `stereo.yaml` (the right optical frame in the left one: baseline, rotation,
//! translation) when the scene has cameras `left` and `right`, and `ids.csv` (`id,name`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use camera::formats::{depth_to_u16, encode_pfm, encode_png_gray16, encode_png_rgb};
use camera::{Image, RgbImage};
use sim::render::{Frame, Renderer};
use sim::{Scene, Simulator};
use stabilizer::StabilizerParams;
use stabilizer::closed_loop::{ClosedLoopConfig, run as run_loop};
use walk::{PlanSpec, WalkParams};

/// Arguments of `walkvision sim render`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene file.
    #[arg(long, value_name = "FILE.toml")]
    scene: PathBuf,
    /// Render only this camera (default: all of the scene's cameras).
    #[arg(long, value_name = "NAME")]
    camera: Option<String>,
    /// Simulated time of the frame (s).
    #[arg(long, value_name = "SECONDS", default_value_t = 0.0)]
    at: f64,
    /// Walk the default plan (10 steps of 0.2 m, stabilized) instead of standing.
    #[arg(long)]
    walk: bool,
    /// Seed of the sensor and pixel noise (default: the scene's).
    #[arg(long)]
    seed: Option<u64>,
    /// Output directory.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

/// A colour per id (0 = black), well spread for neighbouring ids.
fn id_color(id: u32) -> [u8; 3] {
    if id == 0 {
        return [0; 3];
    }
    let mut h = (id as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    h ^= h >> 29;
    [
        64 + (h & 0xbf) as u8,
        64 + ((h >> 8) & 0xbf) as u8,
        64 + ((h >> 16) & 0xbf) as u8,
    ]
}

fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// Run `walkvision sim render`.
pub fn run(a: Args) -> Result<()> {
    if !(a.at.is_finite() && a.at >= 0.0) {
        bail!("--at must be a time >= 0 s, got {}", a.at);
    }
    let scene_path = a.scene.clone();
    let scene = Scene::from_file(&scene_path)?;
    if scene.cameras.is_empty() {
        bail!("scene {} declares no [[camera]]", scene_path.display());
    }
    let seed = a.seed.unwrap_or(scene.sensors.seed);
    let mut sim = Simulator::new(&scene, seed)
        .with_context(|| format!("building the simulator for {}", scene_path.display()))?;
    if a.walk {
        let cfg = ClosedLoopConfig {
            plan: PlanSpec::straight(10, 0.2, 0.21),
            walk: WalkParams::default(),
            stabilizer: Some(StabilizerParams::default()),
            duration: Some(a.at),
            pushes: Vec::new(),
            record: false,
        };
        run_loop(&mut sim, &cfg).context("walking to --at")?;
    } else {
        while sim.time + 0.5 * sim.dt < a.at {
            sim.step();
        }
    }
    let mut renderer = Renderer::with_seed(&scene, &sim, seed, &mut |p: &Path| {
        std::fs::read(p).map_err(|e| e.to_string())
    })
    .with_context(|| format!("preparing the renderer for {}", scene_path.display()))?;
    let wanted: Vec<usize> = match &a.camera {
        Some(name) => vec![renderer.camera_index(name).with_context(|| {
            let names: Vec<&str> = scene.cameras.iter().map(|c| c.name.as_str()).collect();
            format!(
                "no camera '{name}' in the scene (it has: {})",
                names.join(", ")
            )
        })?],
        None => (0..renderer.cameras.len()).collect(),
    };
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    // One state for every camera.
    renderer.pose(&sim);
    let stereo = match (
        renderer.camera_index("left"),
        renderer.camera_index("right"),
    ) {
        (Some(l), Some(r)) => Some((l, r)),
        _ => None,
    };
    let stereo_cal = stereo.and_then(|(l, r)| renderer.stereo_calibration(l, r));
    for &k in &wanted {
        let mut frame = Frame::new(1, 1);
        let t0 = std::time::Instant::now();
        renderer.render_camera(k, sim.time, &mut frame);
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        let name = renderer.cameras[k].name.clone();
        let out = |suffix: &str| a.out.join(format!("{name}{suffix}"));
        write(&out(".png"), &encode_png_rgb(&frame.rgb)?)?;
        write(
            &out("_depth.png"),
            &encode_png_gray16(&depth_to_u16(&frame.depth, 5000.0))?,
        )?;
        write(&out("_depth.pfm"), &encode_pfm(&frame.depth))?;
        let colours: RgbImage = frame.ids.map(|&id| id_color(id));
        write(&out("_ids.png"), &encode_png_rgb(&colours)?)?;
        let raw: Image<u16> = frame.ids.map(|&id| id.min(u16::MAX as u32) as u16);
        write(&out("_ids_raw.png"), &encode_png_gray16(&raw)?)?;
        let info = match (&stereo_cal, stereo) {
            (Some(cal), Some((l, _))) if k == l => cal.left.clone(),
            (Some(cal), Some((_, r))) if k == r => cal.right.clone(),
            _ => renderer.cameras[k].view.camera_info(&name),
        };
        write(&out(".yaml"), info.to_yaml().as_bytes())?;
        let hits = frame.depth.data().iter().filter(|d| d.is_finite()).count();
        println!(
            "{name}: {}x{} at t = {:.3} s, {:.1} ms, {} triangles, {:.0} % of pixels hit",
            frame.rgb.width(),
            frame.rgb.height(),
            sim.time,
            ms,
            renderer.last_triangle_count(),
            100.0 * hits as f64 / frame.depth.data().len() as f64
        );
    }
    if let Some((l, r)) = stereo {
        let e = renderer.stereo_extrinsics(l, r);
        write(&a.out.join("stereo.yaml"), e.to_yaml().as_bytes())?;
        println!(
            "stereo: baseline {:.4} m, {}",
            e.baseline(),
            if e.is_parallel(1e-9) {
                "parallel axes (camera_info P carries the baseline)"
            } else {
                "axes not parallel (see stereo.yaml for the relative pose)"
            }
        );
    }
    let mut csv = String::from("id,name\n");
    for (id, n) in renderer.id_names().iter().enumerate() {
        csv.push_str(&format!("{id},{n}\n"));
    }
    write(&a.out.join("ids.csv"), csv.as_bytes())?;
    println!("wrote {}", a.out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn id_colours_are_distinct_for_neighbouring_ids() {
        assert_eq!(id_color(0), [0, 0, 0]);
        for i in 1..200 {
            assert_ne!(id_color(i), id_color(i + 1));
        }
    }
}
