//! `walkvision slam`: MonoSLAM (the `slam` crate) over a TUM RGB-D-style dataset folder,
//! with the pattern generator's predicted camera motion as the control input.
//!
//! The folder (see [`crate::tum`]) holds `rgb.txt`, the images it lists (colour or grey PNG,
//! converted to grey), `camera.yaml` (ROS `camera_info`: size, K, `plumb_bob` D; its size
//! must be the images'), and optionally `odometry.txt` (the generator's predicted poses of
//! the camera's optical frame, TUM format) and `groundtruth.txt` (TUM format). Pose files
//! are associated with the frames by nearest timestamp within `--max-difference` seconds.
//!
//! The filter starts with no landmark, at the first odometry pose when there is one (at the
//! origin looking along +x otherwise). Per frame, the odometry increment between the poses
//! of the previous and the current frame, in the previous camera frame, is the control
//! input (`--sigma-odometry-*` its noise per frame); a frame without both poses, and every
//! frame with `--no-odometry`, uses the constant-velocity model. With `--no-odometry` the
//! first odometry increment (when there is one) still gives the initial velocity, i.e. the
//! metric scale; without any odometry, nothing says that the camera moves, so features are
//! initialised from the first frame and the scale is the prior inverse depth's (compare the
//! Sim(3)-aligned ATE then).
//!
//! A frame is *lost* when fewer than `--min-matched` features were matched; after
//! `--reset-after` lost frames in a row (once the filter has tracked), the filter is reset
//! at its last pose with an empty map (a new map, whose landmarks are kept in the output).
//!
//! Writes, in `--out` (only after every frame ran: a bad frame leaves nothing half
//! written):
//! - `trajectory.txt`: the estimated camera poses, TUM format (read by `evo` and the TUM
//!   tools);
//! - `landmarks.ply`: the map (ASCII PLY: `x y z`, `inverse_depth` 0/1, `id`);
//! - `frames.csv`: per frame the time of `Slam::step` (ms) and the feature counts;
//! - `summary.json`: frames, tracked fraction, resets, the ATE after SE(3) and Sim(3)
//!   alignment (Horn/Umeyama, `slam::eval`) against the ground truth when there is one,
//!   and the ATE of the odometry alone;
//! - `measurements.csv` and the summary's `measurement_audit`, when the dataset also has
//!   `depth.txt` (see [`crate::slam_audit`]): every match against the projection of the
//!   feature's true point with the true pose;
//! - `top_view.svg` (estimate and odometry aligned onto the truth, landmarks),
//!   `features.svg` (features per frame), `frame_time.svg`, unless `--no-plots`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use camera::{CameraInfo, GrayImage, PinholeCamera};
use nalgebra::{Quaternion, UnitQuaternion, Vector3, Vector4};
use serde_json::json;
use slam::{FrameReport, MotionIncrement, PlanAnchor, Slam, SlamParams, eval};

use crate::plot::{Panel, Series, line_plot, stacked_plots, xy_plot_equal_aspect};
use crate::slam_audit::Audit;
use crate::tum::{self, FrameEntry, TimedPose};

/// Subcommands of `walkvision slam`.
#[derive(clap::Subcommand, Debug)]
pub enum SlamCommand {
    /// Record a dataset in this layout from the simulated robot's wide-angle camera.
    Record(crate::cmd_slam_record::Args),
}

/// Arguments of `walkvision slam`.
#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    /// `record`: make a dataset from the simulator instead.
    #[command(subcommand)]
    command: Option<SlamCommand>,
    /// Dataset folder (`rgb.txt`, `camera.yaml`, optional `odometry.txt`,
    /// `groundtruth.txt`).
    #[arg(long, value_name = "DIR")]
    dataset: Option<PathBuf>,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "out/slam")]
    out: PathBuf,
    /// Ignore `odometry.txt` for the motion (constant-velocity model); its first increment
    /// still gives the initial velocity.
    #[arg(long)]
    no_odometry: bool,
    /// Process only the first N frames.
    #[arg(long, value_name = "N")]
    max_frames: Option<usize>,
    /// Largest time difference (s) when associating poses with frames.
    #[arg(long, value_name = "S", default_value_t = 0.02)]
    max_difference: f64,
    /// Standard deviation of the odometry's translation per frame and axis (m).
    #[arg(long, value_name = "M", default_value_t = 0.002)]
    sigma_odometry_position: f64,
    /// Standard deviation of the odometry's rotation per frame and axis (rad). The
    /// defaults are measured, not tuned: on the recorded circle and out-and-back walks the
    /// generator's per-frame increments differ from the true ones by at most 0.96 mm and
    /// 0.76 mrad (std per axis), correlated over a few frames, so that their sum over 100
    /// frames has a std of at most 20 mm and 13 mrad, i.e. 2 mm and 1.3 mrad per frame as
    /// a random walk.
    #[arg(long, value_name = "RAD", default_value_t = 0.0015)]
    sigma_odometry_rotation: f64,
    /// The plan's deviation model (see `slam::PlanAnchor`): stationary standard deviation of
    /// the true-minus-planned camera position along the world's horizontal axes (m). Measured,
    /// not tuned: on the recorded circle and out-and-back walks the deviation has a standard
    /// deviation of at most 5.3 mm in x/y and an RMS of at most 1.4 mm in z, and it decays
    /// to 1/e in about 9 frames (0.3 s): the stabilizer brings the robot back onto the plan,
    /// so the error of the planned motion does not add up.
    #[arg(long, value_name = "M", default_value_t = 0.005)]
    plan_deviation_horizontal: f64,
    /// The same along the world's vertical (z) axis (m).
    #[arg(long, value_name = "M", default_value_t = 0.0015)]
    plan_deviation_vertical: f64,
    /// Correlation time of the deviation from the plan (s); 0 turns the model off (the
    /// increments alone, whose errors add up as a random walk of `--sigma-odometry-*`).
    #[arg(long, value_name = "S", default_value_t = 0.3)]
    plan_correlation_time: f64,
    /// Standard deviation of a feature measurement (pixels).
    #[arg(long, value_name = "PX", default_value_t = 1.0)]
    sigma_pixel: f64,
    /// A frame with fewer matched features is lost.
    #[arg(long, value_name = "N", default_value_t = 3)]
    min_matched: usize,
    /// Reset the filter after this many lost frames in a row.
    #[arg(long, value_name = "N", default_value_t = 60)]
    reset_after: usize,
    /// Capacity of the map (the filter's covariance is sized for it).
    #[arg(long, value_name = "N", default_value_t = 100)]
    max_features: usize,
    /// Do not reject outlier matches with 1-point RANSAC (on by default: on the recorded
    /// circle it takes the ATE from 24.2 to 17.3 mm, on the synthesised walk of the CLI
    /// test from 8.6 to 8.0 mm, and leaves the out-and-back's at 35.7 mm).
    #[arg(long)]
    no_ransac: bool,
    /// Smallest ratio of a new patch's structure-tensor eigenvalues (edges are refused).
    #[arg(long, value_name = "R", default_value_t = 0.2)]
    min_patch_isotropy: f32,
    /// Innovation-sequence test: retire a feature whose last N whitened innovations are
    /// biased (0: off).
    #[arg(long, value_name = "N", default_value_t = 10)]
    innovation_window: usize,
    /// Chi-square (2 dof) threshold of that test (13.8: 99.9 %).
    #[arg(long, value_name = "X", default_value_t = 13.8)]
    innovation_bias_chi2: f64,
    /// Initialise features whatever the estimated speed (Davison's MonoSLAM without a
    /// motion input: with `--no-odometry` on a walk that starts standing, the velocity
    /// estimate stays 0 and no feature is ever initialised otherwise; the scale is then the
    /// prior inverse depth's, compare the Sim(3) ATE).
    #[arg(long)]
    init_static: bool,
    /// Match the stored patches as they are (no warp to the predicted view).
    #[arg(long)]
    no_warp: bool,
    /// Do not write plots.
    #[arg(long)]
    no_plots: bool,
}

/// A dataset folder, read and checked.
struct Dataset {
    dir: PathBuf,
    frames: Vec<FrameEntry>,
    camera: PinholeCamera,
    odometry: Option<Vec<TimedPose>>,
    groundtruth: Option<Vec<TimedPose>>,
    /// `depth.txt` (TUM RGB-D), for the measurement audit only.
    depth: Option<Vec<FrameEntry>>,
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))
}

fn read_poses(dir: &Path, name: &str) -> Result<Option<Vec<TimedPose>>> {
    let p = dir.join(name);
    if !p.exists() {
        return Ok(None);
    }
    let poses = tum::parse_poses(&read_text(&p)?, &p.display().to_string())?;
    if poses.is_empty() {
        bail!("{} holds no pose", p.display());
    }
    Ok(Some(poses))
}

fn load_image(dir: &Path, f: &FrameEntry) -> Result<GrayImage> {
    let p = tum::image_path(dir, f);
    let bytes = std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
    let img = camera::formats::decode_png(&bytes)
        .with_context(|| format!("decoding {} (rgb.txt line {})", p.display(), f.line))?;
    Ok(img.to_gray())
}

impl Dataset {
    fn load(dir: &Path, max_frames: Option<usize>) -> Result<Self> {
        if !dir.is_dir() {
            bail!("dataset folder {} does not exist", dir.display());
        }
        let rgb = dir.join("rgb.txt");
        let mut frames = tum::parse_frames(&read_text(&rgb)?, &rgb.display().to_string())?;
        if let Some(n) = max_frames {
            if n == 0 {
                bail!("--max-frames must be at least 1");
            }
            frames.truncate(n);
        }
        let missing: Vec<&FrameEntry> = frames
            .iter()
            .filter(|f| !tum::image_path(dir, f).is_file())
            .collect();
        if let Some(first) = missing.first() {
            bail!(
                "{} of the {} images listed in {} are missing, the first: {} (line {})",
                missing.len(),
                frames.len(),
                rgb.display(),
                tum::image_path(dir, first).display(),
                first.line
            );
        }
        let cam_path = dir.join("camera.yaml");
        let info = CameraInfo::from_yaml(&read_text(&cam_path)?)
            .with_context(|| format!("parsing {}", cam_path.display()))?;
        let camera = info
            .camera()
            .with_context(|| format!("the camera of {}", cam_path.display()))?;
        let first = load_image(dir, &frames[0])?;
        if first.dims() != (camera.width, camera.height) {
            bail!(
                "{} is for {}x{} images but {} is {}x{}",
                cam_path.display(),
                camera.width,
                camera.height,
                tum::image_path(dir, &frames[0]).display(),
                first.width(),
                first.height()
            );
        }
        let depth_list = dir.join("depth.txt");
        let depth = if depth_list.is_file() {
            Some(tum::parse_frames(
                &read_text(&depth_list)?,
                &depth_list.display().to_string(),
            )?)
        } else {
            None
        };
        Ok(Self {
            dir: dir.to_path_buf(),
            frames,
            camera,
            odometry: read_poses(dir, "odometry.txt")?,
            groundtruth: read_poses(dir, "groundtruth.txt")?,
            depth,
        })
    }

    /// Per frame, the index of the associated pose of `poses`.
    fn associate(&self, poses: Option<&[TimedPose]>, tol: f64) -> Vec<Option<usize>> {
        self.frames
            .iter()
            .map(|f| poses.and_then(|p| tum::nearest(p, f.time, tol)))
            .collect()
    }
}

/// The relative motion from pose `a` to pose `b` in `a`'s frame, as a control input.
fn increment(a: &TimedPose, b: &TimedPose, sp: f64, sr: f64) -> MotionIncrement {
    let dp = a.rotation.inverse() * (b.position - a.position);
    let dr = (a.rotation.inverse() * b.rotation).scaled_axis();
    MotionIncrement::isotropic(dp, dr, sp, sr)
}

fn wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    let q = q.quaternion();
    [q.w, q.i, q.j, q.k]
}

fn from_wxyz(q: &Vector4<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
}

/// One row of `frames.csv`.
struct Row {
    report: FrameReport,
    ms: f64,
    odometry: bool,
    blank: bool,
    lost: bool,
}

/// A landmark in the output (world) frame.
struct MapPoint {
    id: u64,
    map: usize,
    position: Vector3<f64>,
    inverse_depth: bool,
}

/// What the run produced.
struct Tracking {
    poses: Vec<TimedPose>,
    rows: Vec<Row>,
    landmarks: Vec<MapPoint>,
    resets: usize,
    frames_without_odometry: usize,
    audit: Option<Audit>,
}

/// One filter of the run (a reset starts a new one) with the world position of its origin.
struct Segment {
    slam: Slam,
    origin: Vector3<f64>,
    index: usize,
}

impl Segment {
    fn pose(&self, time: f64) -> TimedPose {
        TimedPose {
            time,
            position: self.origin + self.slam.position(),
            rotation: from_wxyz(&self.slam.orientation()),
        }
    }

    fn landmarks(&self, out: &mut Vec<MapPoint>) {
        out.extend(self.slam.landmarks().map(|l| MapPoint {
            id: l.id,
            map: self.index,
            position: self.origin + l.position,
            inverse_depth: l.inverse_depth,
        }));
    }
}

fn new_filter(
    ds: &Dataset,
    a: &Args,
    rotation: &UnitQuaternion<f64>,
    metric: bool,
) -> Result<Slam> {
    let mut params = SlamParams::new(ds.camera);
    params.initial_orientation = wxyz(rotation);
    params.max_features = a.max_features;
    params.sigma_pixel = a.sigma_pixel;
    params.ransac = !a.no_ransac;
    params.min_patch_isotropy = a.min_patch_isotropy;
    params.warp_patches = !a.no_warp;
    params.innovation_window = a.innovation_window;
    params.innovation_bias_chi2 = a.innovation_bias_chi2;
    if !metric || a.init_static {
        params.min_speed_for_init = 0.0;
    }
    Slam::new(params).context("building the filter")
}

fn track(ds: &Dataset, a: &Args) -> Result<Tracking> {
    let odo = ds.odometry.as_deref();
    let odo_idx = ds.associate(odo, a.max_difference);
    let use_odometry = odo.is_some() && !a.no_odometry;
    let start = match (odo, odo_idx[0]) {
        (Some(p), Some(i)) => p[i],
        _ => TimedPose {
            time: ds.frames[0].time,
            position: Vector3::zeros(),
            rotation: from_wxyz(&Vector4::from(slam::level_camera_orientation())),
        },
    };
    // The first increment of the odometry: the initial velocity (the metric scale).
    let first_increment = match (odo, odo_idx.first(), odo_idx.get(1)) {
        (Some(p), Some(Some(i)), Some(Some(j))) => Some((p[*i], p[*j])),
        _ => None,
    };
    let metric = first_increment.is_some();
    let mut seg = Segment {
        slam: new_filter(ds, a, &start.rotation, metric)?,
        origin: start.position,
        index: 0,
    };
    if let (Some((p0, p1)), false) = (first_increment, use_odometry) {
        let dt = p1.time - p0.time;
        if dt > 0.0 {
            let inc = increment(&p0, &p1, 0.0, 0.0);
            seg.slam.set_velocity(
                p0.rotation * inc.delta_position / dt,
                inc.delta_rotation / dt,
            );
        }
    }
    let mut out = Tracking {
        poses: vec![TimedPose {
            time: ds.frames[0].time,
            ..start
        }],
        rows: vec![Row {
            report: FrameReport::default(),
            ms: 0.0,
            odometry: false,
            blank: false,
            lost: false,
        }],
        landmarks: Vec::new(),
        resets: 0,
        frames_without_odometry: 0,
        audit: ds.groundtruth.as_ref().map(|_| {
            Audit::new(
                ds.camera,
                seg.slam.params().patch_half,
                ds.depth.clone().unwrap_or_default(),
            )
        }),
    };
    let gt_idx = ds.associate(ds.groundtruth.as_deref(), a.max_difference);
    let (mut lost_run, mut has_tracked) = (0usize, false);
    let progress = indicatif::ProgressBar::new(ds.frames.len() as u64);
    progress.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} frames {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    for k in 1..ds.frames.len() {
        let f = &ds.frames[k];
        let img = load_image(&ds.dir, f)?;
        if img.dims() != (ds.camera.width, ds.camera.height) {
            bail!(
                "{} is {}x{} but camera.yaml and the first frame are {}x{}",
                tum::image_path(&ds.dir, f).display(),
                img.width(),
                img.height(),
                ds.camera.width,
                ds.camera.height
            );
        }
        let d = img.data();
        let blank = d.iter().all(|&v| v == d[0]);
        let dt = f.time - ds.frames[k - 1].time;
        let control = match (use_odometry, odo, odo_idx[k - 1], odo_idx[k]) {
            (true, Some(p), Some(i), Some(j)) => {
                let inc = increment(
                    &p[i],
                    &p[j],
                    a.sigma_odometry_position,
                    a.sigma_odometry_rotation,
                );
                Some(match a.plan_correlation_time > 0.0 {
                    true => inc.with_anchor(PlanAnchor {
                        position: p[j].position - seg.origin,
                        deviation_std: Vector3::new(
                            a.plan_deviation_horizontal,
                            a.plan_deviation_horizontal,
                            a.plan_deviation_vertical,
                        ),
                        correlation_time: a.plan_correlation_time,
                    }),
                    false => inc,
                })
            }
            _ => None,
        };
        if use_odometry && control.is_none() {
            out.frames_without_odometry += 1;
        }
        let t0 = Instant::now();
        let report = seg
            .slam
            .step(&img, dt, control.as_ref(), None)
            .with_context(|| format!("frame {k} ({})", tum::image_path(&ds.dir, f).display()))?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        if let (Some(audit), Some(gt)) = (out.audit.as_mut(), ds.groundtruth.as_deref()) {
            audit.frame(
                &ds.dir,
                k,
                f.time,
                a.max_difference,
                seg.index,
                gt_idx[k].map(|i| &gt[i]),
                seg.slam.observations(),
            )?;
            audit.retired(seg.index, seg.slam.retired());
        }
        let lost = report.matched < a.min_matched;
        out.poses.push(seg.pose(f.time));
        out.rows.push(Row {
            report,
            ms,
            odometry: control.is_some(),
            blank,
            lost,
        });
        if lost {
            lost_run += 1;
        } else {
            lost_run = 0;
            has_tracked = true;
        }
        if has_tracked && lost_run >= a.reset_after {
            seg.landmarks(&mut out.landmarks);
            let here = seg.pose(f.time);
            let v = seg.slam.velocity();
            let s = seg.slam.state();
            let w = Vector3::new(s[10], s[11], s[12]);
            seg = Segment {
                slam: new_filter(ds, a, &here.rotation, metric)?,
                origin: here.position,
                index: seg.index + 1,
            };
            seg.slam.set_velocity(v, w);
            out.resets += 1;
            lost_run = 0;
            has_tracked = false;
        }
        progress.inc(1);
    }
    progress.finish_and_clear();
    seg.landmarks(&mut out.landmarks);
    Ok(out)
}

/// Positions of the frames that have an associated ground-truth pose: (estimate, truth).
fn pairs(
    est: impl Iterator<Item = Option<Vector3<f64>>>,
    gt: &[TimedPose],
    gt_idx: &[Option<usize>],
) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
    let mut e = Vec::new();
    let mut t = Vec::new();
    for (p, g) in est.zip(gt_idx) {
        if let (Some(p), Some(g)) = (p, g) {
            e.push(p);
            t.push(gt[*g].position);
        }
    }
    (e, t)
}

fn ate_json(est: &[Vector3<f64>], truth: &[Vector3<f64>]) -> serde_json::Value {
    let se3 = eval::align(est, truth, false);
    let sim3 = eval::align(est, truth, true);
    let final_err = se3.map(|al| (al.apply(&est[est.len() - 1]) - truth[truth.len() - 1]).norm());
    json!({
        "frames": est.len(),
        "se3_rmse_m": se3.map(|al| al.rmse(est, truth)),
        "sim3_rmse_m": sim3.map(|al| al.rmse(est, truth)),
        "sim3_scale": sim3.map(|al| al.scale),
        "final_error_se3_m": final_err,
    })
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

fn frames_csv(ds: &Dataset, t: &Tracking) -> String {
    let mut s = String::from(
        "frame,timestamp,time_ms,visible,searched,matched,initialised,converted,deleted,\
         features,odometry,blank,update_failed,lost,retired\n",
    );
    for (k, (f, r)) in ds.frames.iter().zip(&t.rows).enumerate() {
        let p = &r.report;
        let _ = writeln!(
            s,
            "{k},{:.6},{:.4},{},{},{},{},{},{},{},{},{},{},{},{}",
            f.time,
            r.ms,
            p.visible,
            p.searched,
            p.matched,
            p.initialised,
            p.converted,
            p.deleted,
            p.features,
            u8::from(r.odometry),
            u8::from(r.blank),
            u8::from(p.update_failed),
            u8::from(r.lost),
            p.retired
        );
    }
    s
}

fn landmarks_ply(points: &[MapPoint]) -> String {
    let mut s = format!(
        "ply\nformat ascii 1.0\ncomment walkvision slam landmarks (world frame of trajectory.txt, \
         metres; inverse_depth 1 = not yet converted to XYZ)\nelement vertex {}\n\
         property double x\nproperty double y\nproperty double z\nproperty uchar inverse_depth\n\
         property uint id\nproperty uint map\nend_header\n",
        points.len()
    );
    for p in points {
        let _ = writeln!(
            s,
            "{} {} {} {} {} {}",
            p.position.x,
            p.position.y,
            p.position.z,
            u8::from(p.inverse_depth),
            p.id,
            p.map
        );
    }
    s
}

fn plots(
    out: &Path,
    ds: &Dataset,
    t: &Tracking,
    align: Option<eval::Alignment>,
    gt_idx: &[Option<usize>],
    odo_idx: &[Option<usize>],
) -> Result<()> {
    let map = |p: &Vector3<f64>| align.map_or(*p, |al| al.apply(p));
    let xy = |pts: &[Vector3<f64>]| -> (Vec<f64>, Vec<f64>) {
        (
            pts.iter().map(|p| p.x).collect(),
            pts.iter().map(|p| p.y).collect(),
        )
    };
    let mut series = Vec::new();
    if let Some(gt) = &ds.groundtruth {
        let pts: Vec<_> = gt_idx.iter().flatten().map(|&i| gt[i].position).collect();
        let (x, y) = xy(&pts);
        series.push(Series::line("ground truth", x, y, 0));
    }
    let est: Vec<_> = t.poses.iter().map(|p| map(&p.position)).collect();
    let (x, y) = xy(&est);
    series.push(Series::line("estimate", x, y, 1));
    if let Some(odo) = &ds.odometry {
        let pts: Vec<_> = odo_idx.iter().flatten().map(|&i| odo[i].position).collect();
        // The odometry is in the world of the ground truth already (up to its own drift);
        // align it the same way as the evaluation does.
        let pts = match &ds.groundtruth {
            Some(gt) => {
                let (e, tr) = pairs(
                    odo_idx.iter().map(|i| i.map(|i| odo[i].position)),
                    gt,
                    gt_idx,
                );
                match eval::align(&e, &tr, false) {
                    Some(al) => pts.iter().map(|p| al.apply(p)).collect(),
                    None => pts,
                }
            }
            None => pts,
        };
        let (x, y) = xy(&pts);
        series.push(Series::line("odometry", x, y, 2).dashed());
    }
    let centre = est.iter().sum::<Vector3<f64>>() / est.len() as f64;
    let extent = est.iter().map(|p| (p - centre).norm()).fold(0.0, f64::max);
    let near: Vec<_> = t
        .landmarks
        .iter()
        .map(|l| map(&l.position))
        .filter(|p| (p - centre).norm() <= extent + 6.0)
        .collect();
    let (x, y) = xy(&near);
    series.push(Series::points(
        format!("landmarks ({} of {})", near.len(), t.landmarks.len()),
        x,
        y,
        7,
    ));
    xy_plot_equal_aspect(
        &out.join("top_view.svg"),
        "Camera trajectory (top view)",
        &series,
        &[],
    )?;
    let time: Vec<f64> = ds
        .frames
        .iter()
        .map(|f| f.time - ds.frames[0].time)
        .collect();
    let col = |g: &dyn Fn(&Row) -> f64| -> Vec<f64> { t.rows.iter().map(g).collect() };
    stacked_plots(
        &out.join("features.svg"),
        "Features per frame",
        "time [s]",
        &[
            Panel {
                y_label: "features".into(),
                series: vec![
                    Series::line(
                        "in the map",
                        time.clone(),
                        col(&|r| r.report.features as f64),
                        0,
                    ),
                    Series::line(
                        "visible",
                        time.clone(),
                        col(&|r| r.report.visible as f64),
                        1,
                    ),
                    Series::line(
                        "matched",
                        time.clone(),
                        col(&|r| r.report.matched as f64),
                        2,
                    ),
                ],
            },
            Panel {
                y_label: "per frame".into(),
                series: vec![
                    Series::line(
                        "initialised",
                        time.clone(),
                        col(&|r| r.report.initialised as f64),
                        3,
                    ),
                    Series::line(
                        "deleted",
                        time.clone(),
                        col(&|r| r.report.deleted as f64),
                        4,
                    ),
                ],
            },
        ],
    )?;
    line_plot(
        &out.join("frame_time.svg"),
        "Time of one filter step",
        "time [s]",
        "step [ms]",
        &[Series::line(
            "Slam::step",
            time[1..].to_vec(),
            col(&|r| r.ms)[1..].to_vec(),
            0,
        )],
    )?;
    Ok(())
}

/// Run `walkvision slam`.
pub fn run(mut a: Args) -> Result<()> {
    if let Some(SlamCommand::Record(r)) = a.command.take() {
        return crate::cmd_slam_record::run(r);
    }
    let Some(dir) = a.dataset.clone() else {
        bail!("--dataset DIR is required (or the `record` subcommand)");
    };
    if !(a.max_difference.is_finite() && a.max_difference >= 0.0) {
        bail!("--max-difference must be >= 0 s, got {}", a.max_difference);
    }
    for (name, v) in [
        ("--sigma-odometry-position", a.sigma_odometry_position),
        ("--sigma-odometry-rotation", a.sigma_odometry_rotation),
        ("--plan-deviation-horizontal", a.plan_deviation_horizontal),
        ("--plan-deviation-vertical", a.plan_deviation_vertical),
    ] {
        if !(v.is_finite() && v > 0.0) {
            bail!("{name} must be > 0, got {v}");
        }
    }
    if !(a.plan_correlation_time.is_finite() && a.plan_correlation_time >= 0.0) {
        bail!(
            "--plan-correlation-time must be >= 0 s (0: off), got {}",
            a.plan_correlation_time
        );
    }
    let ds = Dataset::load(&dir, a.max_frames)?;
    let t = track(&ds, &a)?;

    let gt_idx = ds.associate(ds.groundtruth.as_deref(), a.max_difference);
    let odo_idx = ds.associate(ds.odometry.as_deref(), a.max_difference);
    let (ate, odo_ate, align) = match &ds.groundtruth {
        Some(gt) => {
            let (e, tr) = pairs(t.poses.iter().map(|p| Some(p.position)), gt, &gt_idx);
            let odo_ate = ds.odometry.as_ref().map(|odo| {
                let (oe, ot) = pairs(
                    odo_idx.iter().map(|i| i.map(|i| odo[i].position)),
                    gt,
                    &gt_idx,
                );
                ate_json(&oe, &ot)
            });
            (
                Some(ate_json(&e, &tr)),
                odo_ate,
                eval::align(&e, &tr, false),
            )
        }
        None => (None, None, None),
    };
    let n = ds.frames.len();
    let lost = t.rows.iter().filter(|r| r.lost).count();
    let mut ms: Vec<f64> = t.rows[1..].iter().map(|r| r.ms).collect();
    ms.sort_by(f64::total_cmp);
    let summary = json!({
        "dataset": dir.display().to_string(),
        "frames": n,
        "image_size": [ds.camera.width, ds.camera.height],
        "odometry": match (&ds.odometry, a.no_odometry) {
            (None, _) => "absent",
            (Some(_), true) => "ignored (constant velocity; first increment as initial velocity)",
            (Some(_), false) => "control input",
        },
        "frames_without_odometry": t.frames_without_odometry,
        "tracked_frames": n - 1 - lost,
        "lost_frames": lost,
        "tracked_fraction": if n > 1 { (n - 1 - lost) as f64 / (n - 1) as f64 } else { 0.0 },
        "blank_frames": t.rows.iter().filter(|r| r.blank).count(),
        "update_failures": t.rows.iter().filter(|r| r.report.update_failed).count(),
        "resets": t.resets,
        "landmarks": t.landmarks.len(),
        "landmarks_xyz": t.landmarks.iter().filter(|l| !l.inverse_depth).count(),
        "ate": ate,
        "odometry_ate": odo_ate,
        "frame_time_ms": {
            "p50": percentile(&ms, 0.5),
            "p99": percentile(&ms, 0.99),
            "max": ms.last().copied(),
        },
        "groundtruth_frames": gt_idx.iter().flatten().count(),
        "min_matched": a.min_matched,
        "max_features": a.max_features,
        "ransac": !a.no_ransac,
        "measurement_audit": t.audit.as_ref().map(Audit::summary),
    });
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    write(
        &a.out.join("trajectory.txt"),
        tum::poses_text(
            &format!("walkvision slam estimate of {}", dir.display()),
            &t.poses,
        )
        .as_bytes(),
    )?;
    write(&a.out.join("frames.csv"), frames_csv(&ds, &t).as_bytes())?;
    if let Some(audit) = &t.audit {
        write(&a.out.join("measurements.csv"), audit.csv().as_bytes())?;
    }
    write(
        &a.out.join("landmarks.ply"),
        landmarks_ply(&t.landmarks).as_bytes(),
    )?;
    write(
        &a.out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    if !a.no_plots {
        plots(&a.out, &ds, &t, align, &gt_idx, &odo_idx)?;
    }
    let f = |v: Option<&serde_json::Value>, k: &str| {
        v.and_then(|v| v[k].as_f64())
            .map_or("-".to_string(), |x| format!("{:.4} m", x))
    };
    println!(
        "{n} frames, tracked {:.1} %, resets {}, landmarks {}; ATE (SE(3)) {}, Sim(3) {}; \
         odometry alone {}; step p50 {:.2} ms, p99 {:.2} ms",
        100.0 * summary["tracked_fraction"].as_f64().unwrap_or(0.0),
        t.resets,
        t.landmarks.len(),
        f(ate.as_ref(), "se3_rmse_m"),
        f(ate.as_ref(), "sim3_rmse_m"),
        f(odo_ate.as_ref(), "se3_rmse_m"),
        percentile(&ms, 0.5),
        percentile(&ms, 0.99),
    );
    println!("wrote {}", a.out.display());
    Ok(())
}
