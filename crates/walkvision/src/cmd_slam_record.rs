//! `walkvision slam record`: a TUM RGB-D-style dataset (the layout `walkvision slam` reads,
//! see [`crate::tum`]) recorded from the simulated robot walking a footstep plan.
//!
//! The pattern generator (`walk`) plans the walk of `--steps` from the robot's posture in
//! the scene; the simulator runs it with the stabilizer (as `walkvision sim` does), and at
//! `--rate` Hz the camera `--camera` (default the wide-angle `wide`, 320x240) is rendered
//! from the simulated state. Writes, in `--out`:
//!
//! - `rgb/TIME.png` and `rgb.txt`: the frames (timestamps = simulated time, s);
//! - `depth/TIME.png` and `depth.txt`: the rendered depth along the optical axis, 16-bit
//!   PNG with 5000 units per metre and 0 for no reading (the TUM RGB-D convention); not
//!   read by the filter, only by the measurement audit of `walkvision slam`;
//! - `camera.yaml`: the camera's ROS `camera_info`;
//! - `groundtruth.txt`: the true pose of the camera's optical frame (simulated state);
//! - `odometry.txt`: the pose the pattern generator planned for it at the same instants
//!   (forward kinematics of the planned configuration, interpolated between the
//!   generator's samples), i.e. what the generator predicts without any sensing;
//! - `record.json`: scene, plan, seed, frames, duration and whether the robot fell.
//!
//! A robot that falls is an error (no dataset is written).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use camera::formats::{depth_to_u16, encode_png_gray16, encode_png_rgb};
use model::{Data, Se3};
use nalgebra::{Rotation3, UnitQuaternion};
use serde_json::json;
use sim::render::{Frame, Renderer};
use sim::{Scene, Simulator};
use stabilizer::StabilizerParams;
use stabilizer::closed_loop::{PlannedTrajectory, TrajectoryConfig, run_trajectory};
use walk::{PlanSpec, WalkParams};

use crate::paths::{read, read_toml};
use crate::tum::{self, TimedPose};

/// Arguments of `walkvision slam record`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene file (needs a robot carrying the camera).
    #[arg(
        long,
        value_name = "FILE.toml",
        default_value = "scenes/furnished_room.toml"
    )]
    scene: PathBuf,
    /// Footstep plan (walk crate format); default: 10 straight steps of 0.2 m.
    #[arg(long, value_name = "FILE.toml")]
    steps: Option<PathBuf>,
    /// Walk parameters (a TOML table of `WalkParams` fields).
    #[arg(long, value_name = "FILE.toml")]
    params: Option<PathBuf>,
    /// The camera to record.
    #[arg(long, value_name = "NAME", default_value = "wide")]
    camera: String,
    /// Frame rate (Hz).
    #[arg(long, value_name = "HZ", default_value_t = 30.0)]
    rate: f64,
    /// Seed of the sensor and pixel noise (default: the scene's).
    #[arg(long)]
    seed: Option<u64>,
    /// Simulated duration (s); default: the whole walk.
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Output directory (the dataset folder).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

fn to_pose(time: f64, m: &Se3) -> TimedPose {
    TimedPose {
        time,
        position: m.trans,
        rotation: UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m.rot)),
    }
}

/// One recorded frame.
struct Shot {
    time: f64,
    png: Vec<u8>,
    depth_png: Vec<u8>,
    truth: TimedPose,
    planned: TimedPose,
}

/// Run `walkvision slam record`.
pub fn run(a: Args) -> Result<()> {
    if !(a.rate.is_finite() && a.rate > 0.0 && a.rate <= 1000.0) {
        bail!("--rate must be in (0, 1000] Hz, got {}", a.rate);
    }
    let scene = Scene::from_file(&a.scene)?;
    let plan = match &a.steps {
        Some(p) => {
            let f = read(p)?;
            PlanSpec::from_toml_str(&f.text, &f.name())?
        }
        None => PlanSpec::straight(10, 0.2, 0.21),
    };
    let params = match &a.params {
        Some(p) => read_toml::<WalkParams>(p)?,
        None => WalkParams::default(),
    };
    let seed = a.seed.unwrap_or(scene.sensors.seed);
    let mut sim = Simulator::new(&scene, seed)
        .with_context(|| format!("building the simulator for {}", a.scene.display()))?;
    let Some(robot) = sim.robot.as_ref() else {
        bail!(
            "scene {} has no robot to carry the camera",
            a.scene.display()
        );
    };
    let model = robot.model.clone();
    let q0 = robot.q.clone();
    let traj = walk::generate(&model, &params, &plan, &q0).context("planning the walk")?;
    let mut renderer = Renderer::with_seed(&scene, &sim, seed, &mut |p: &Path| {
        std::fs::read(p).map_err(|e| e.to_string())
    })
    .with_context(|| format!("preparing the renderer for {}", a.scene.display()))?;
    let cam = renderer.camera_index(&a.camera).with_context(|| {
        let names: Vec<&str> = scene.cameras.iter().map(|c| c.name.as_str()).collect();
        format!(
            "no camera '{}' in the scene (it has: {})",
            a.camera,
            names.join(", ")
        )
    })?;
    let spec = scene
        .cameras
        .iter()
        .find(|c| c.name == a.camera)
        .context("camera spec")?;
    let fid = model
        .frame_id(&spec.frame)
        .with_context(|| format!("no frame '{}' in the robot", spec.frame))?;
    let joint = model.frames[fid].parent_joint;
    // The camera's placement in its joint, from the renderer's pose of the initial state.
    let mut data = Data::new(&model);
    model::forward_kinematics(&model, &mut data, &q0);
    renderer.pose(&sim);
    let placement = data.omi[joint].inverse().mul(&renderer.cameras[cam].pose);
    let period = params.dt;
    let t_start = sim.time;
    let samples = &traj.samples;
    let planned_at = |t: f64, data: &mut Data| -> TimedPose {
        let x = ((t - t_start) / period).max(0.0);
        let i = (x.floor() as usize).min(samples.len() - 1);
        let j = (i + 1).min(samples.len() - 1);
        let w = (x - i as f64).clamp(0.0, 1.0);
        model::forward_kinematics(&model, data, &samples[i].q);
        let a = to_pose(t, &data.omi[joint].mul(&placement));
        model::forward_kinematics(&model, data, &samples[j].q);
        let b = to_pose(t, &data.omi[joint].mul(&placement));
        TimedPose {
            time: t,
            position: a.position.lerp(&b.position, w),
            rotation: a.rotation.slerp(&b.rotation, w),
        }
    };
    let mut shots: Vec<Shot> = Vec::new();
    let mut failure: Option<anyhow::Error> = None;
    let mut frame = Frame::new(1, 1);
    let frame_dt = 1.0 / a.rate;
    let mut next = t_start;
    let cfg = TrajectoryConfig {
        walk: params.clone(),
        stabilizer: Some(StabilizerParams::default()),
        duration: a.duration,
        pushes: Vec::new(),
        record: false,
    };
    let progress = indicatif::ProgressBar::new_spinner();
    let result = run_trajectory(
        &mut sim,
        &PlannedTrajectory {
            samples,
            com_height: traj.com_height,
        },
        &cfg,
        &mut |s: &Simulator| {
            if failure.is_some() || s.time + 0.5 * s.dt < next {
                return;
            }
            next += frame_dt;
            renderer.pose(s);
            let truth = to_pose(s.time, &renderer.cameras[cam].pose);
            renderer.render_camera(cam, s.time, &mut frame);
            let depth = encode_png_gray16(&depth_to_u16(&frame.depth, tum::DEPTH_SCALE));
            match encode_png_rgb(&frame.rgb).and_then(|png| Ok((png, depth?))) {
                Ok((png, depth_png)) => shots.push(Shot {
                    time: s.time,
                    png,
                    depth_png,
                    truth,
                    planned: planned_at(s.time, &mut data),
                }),
                Err(e) => failure = Some(e.into()),
            }
            progress.set_message(format!("{} frames, t = {:.2} s", shots.len(), s.time));
            progress.tick();
        },
    )
    .context("walking the plan")?;
    progress.finish_and_clear();
    if let Some(e) = failure {
        return Err(e.context("encoding a frame"));
    }
    if result.summary.fell {
        bail!(
            "the robot fell at t = {:.2} s; no dataset written",
            result.summary.fall_time.unwrap_or(f64::NAN)
        );
    }
    if shots.len() < 2 {
        bail!("the walk lasted less than two frames");
    }
    for sub in ["rgb", "depth"] {
        std::fs::create_dir_all(a.out.join(sub))
            .with_context(|| format!("creating {}", a.out.join(sub).display()))?;
    }
    let mut rgb = format!(
        "# color images: camera '{}' of {} walking {}\n# timestamp filename\n",
        a.camera,
        a.scene.display(),
        a.steps
            .as_ref()
            .map_or("10 straight steps".to_string(), |p| p.display().to_string())
    );
    let mut depth = format!(
        "# depth maps (along the optical axis, {} units per metre, 0 = none)\n# timestamp filename\n",
        tum::DEPTH_SCALE
    );
    for s in &shots {
        for (dir, bytes, list) in [
            ("rgb", &s.png, &mut rgb),
            ("depth", &s.depth_png, &mut depth),
        ] {
            let name = format!("{dir}/{:.6}.png", s.time);
            let p = a.out.join(&name);
            std::fs::write(&p, bytes).with_context(|| format!("writing {}", p.display()))?;
            let _ = writeln!(list, "{:.6} {name}", s.time);
        }
    }
    let write = |name: &str, text: String| -> Result<()> {
        let p = a.out.join(name);
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))
    };
    write("rgb.txt", rgb)?;
    write("depth.txt", depth)?;
    let info = renderer.cameras[cam].view.camera_info(&a.camera);
    write("camera.yaml", info.to_yaml())?;
    let truth: Vec<TimedPose> = shots.iter().map(|s| s.truth).collect();
    let planned: Vec<TimedPose> = shots.iter().map(|s| s.planned).collect();
    write(
        "groundtruth.txt",
        tum::poses_text(
            "ground truth: the simulated camera's optical frame in the world",
            &truth,
        ),
    )?;
    write(
        "odometry.txt",
        tum::poses_text(
            "the pattern generator's planned pose of the camera's optical frame",
            &planned,
        ),
    )?;
    let duration = shots[shots.len() - 1].time - shots[0].time;
    let drift = (truth[truth.len() - 1].position - planned[planned.len() - 1].position).norm();
    let record = json!({
        "scene": a.scene.display().to_string(),
        "steps": a.steps.as_ref().map(|p| p.display().to_string()),
        "camera": a.camera,
        "seed": seed,
        "rate_hz": a.rate,
        "frames": shots.len(),
        "duration_s": duration,
        "fell": result.summary.fell,
        "final_planned_vs_true_camera_m": drift,
    });
    write("record.json", serde_json::to_string_pretty(&record)?)?;
    println!(
        "{} frames over {duration:.2} s; the planned camera ends {drift:.4} m from the true one; wrote {}",
        shots.len(),
        a.out.display()
    );
    Ok(())
}
