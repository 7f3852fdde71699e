//! `SlamComponent`: MonoSLAM (the `slam` crate, paper sec. 6) live in the runtime, on the
//! robot's wide-angle camera, publishing the estimated camera pose on `slam_pose`
//! ([`Topic::SlamPose`]).
//!
//! ## Frames (simulation)
//! As the `llvs` does, the component renders its camera itself with [`sim::render`] from
//! the scene of its configuration and the robot configuration `q` of the latest `state`
//! message, at `rate_hz` of the node clock (30 Hz by default), ticking at `tick_hz`
//! (1 kHz). The frame is converted to grey and given to [`slam::Slam::step`].
//!
//! ## Motion input
//! With `motion = "kinematic"` (the default) the control input of the filter is the
//! camera's motion between the previous and the current frame computed from the `state`
//! messages of the two captures: the forward kinematics of the optical frame through `q`,
//! expressed in the previous camera frame (the same [`slam::MotionIncrement`] that
//! `walkvision slam` builds from `odometry.txt`), with the noise `sigma_odometry_position`
//! / `sigma_odometry_rotation` per frame. In simulation `state` is the simulator's true
//! state, so `odometry_drift_position` / `odometry_drift_rotation` (seeded by `seed`) add
//! a random walk of that standard deviation per frame to the increments, standing in for
//! the error of the generator's prediction (measured 2 mm / 1.5 mrad per frame, issue 13).
//! With `motion = "planned"` the increments come the same way from the motion generator's
//! planned configurations (`planned_state`: the pattern generator's floating base and
//! joints before the stabilizer), the latest one at each capture: the paper's input, whose
//! error against the true motion is the real prediction error (no simulated drift is
//! needed); until the generator plans (standing before the first step) the planned camera
//! stays at its initial pose. The planned motion also anchors the filter's position to the
//! plan ([`slam::PlanAnchor`], `plan_deviation_*`, `plan_correlation_time`): the
//! stabilizer keeps the robot on the plan, so the true camera's deviation from the planned
//! one is modelled as a bounded, mean-reverting process rather than the increments' random
//! walk. `motion = "constant-velocity"` runs the filter without control input.
//!
//! ## Start and bad input
//! The filter starts with no landmark at the camera pose of the scene's initial robot
//! posture (what the robot knows at start), and the first capture only sets the reference
//! of the motion increments. A capture without a robot state, with a state of the wrong
//! size, or whose motion increment is not finite (a NaN in `q`) is not given to the filter:
//! it is published with `tracked = false` and the reason, and counted as a lost frame in
//! the summary. A frame with fewer than `min_matched` features matched is tracked = false
//! (lost) too.
//!
//! ## Evaluation
//! With `evaluate_frames > 0`, the estimated and the true (rendered) camera positions of up
//! to that many frames are kept in preallocated buffers, and the summary gives the ATE
//! after SE(3) alignment ([`slam::eval::ate`]), and that of the motion input integrated
//! alone. Evaluation only: the filter never reads the truth.
//!
//! All buffers (filter, frame, grey image, message with its landmark list, evaluation
//! buffers) are sized in `new`/`start`; `tick` allocates nothing beyond the filter's own
//! preallocated state.

use std::time::Instant;

use camera::GrayImage;
use model::Se3;
use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use serde::Deserialize;
use sim::render::{Frame, Renderer};
use sim::{Scene, Simulator};
use slam::{MotionIncrement, PlanAnchor, Slam, SlamParams};

use super::cfg_err;
use crate::component::{Component, ComponentSpec, Io};
use crate::error::{Result, RuntimeError};
use crate::msg::MAX_SLAM_LANDMARKS;
use crate::topic::Topic;

use super::{Schedule, Stats};

/// Where the filter's motion input comes from.
#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum MotionSource {
    /// The camera's motion through the configurations of the `state` messages.
    Kinematic,
    /// No control input: the constant-velocity model.
    ConstantVelocity,
    /// The camera's motion through the motion generator's planned configurations
    /// (`planned_state`): the pattern generator's prediction, as in the paper.
    Planned,
}

/// Configuration of [`SlamComponent`].
#[derive(Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields, default)]
pub struct SlamConfig {
    /// Component name.
    pub name: String,
    /// Scene file (relative to the scenario file in a scenario): the camera and what it sees.
    pub scene: String,
    /// Seed of the rendered images' noise and of the odometry drift (default: the scene's
    /// sensor seed).
    pub seed: Option<u64>,
    /// Camera (a scene `[[camera]]` name), the wide-angle one by default.
    pub camera: String,
    /// Frame rate (Hz of the node clock).
    pub rate_hz: f64,
    /// Tick rate (Hz).
    pub tick_hz: f64,
    /// Motion input (`kinematic`, `constant-velocity`, `planned`).
    pub motion: MotionSource,
    /// Noise of the motion input given to the filter: translation per frame and axis (m).
    pub sigma_odometry_position: f64,
    /// Noise of the motion input given to the filter: rotation per frame and axis (rad).
    pub sigma_odometry_rotation: f64,
    /// `motion = "planned"`: the plan's deviation model ([`slam::PlanAnchor`]), the
    /// stationary standard deviation of the true-minus-planned camera position along the
    /// world's x and y (m); the stabilizer keeps the robot on the plan, so the planned
    /// motion's error does not add up. Measured on the recorded circle and out-and-back
    /// walks (issue 13): at most 5.3 mm in x/y, 1.4 mm RMS in z, correlation time 0.3 s.
    pub plan_deviation_horizontal: f64,
    /// The same along the world's z (m).
    pub plan_deviation_vertical: f64,
    /// Correlation time of the deviation (s); 0: the increments alone.
    pub plan_correlation_time: f64,
    /// Simulated error of the motion input: random-walk translation per frame and axis (m).
    pub odometry_drift_position: f64,
    /// Simulated error of the motion input: random-walk rotation per frame and axis (rad).
    pub odometry_drift_rotation: f64,
    /// Largest number of map features.
    pub max_features: usize,
    /// 1-point RANSAC against outliers.
    pub ransac: bool,
    /// A frame with fewer matched features than this is lost.
    pub min_matched: usize,
    /// Publish the landmarks with every pose.
    pub publish_landmarks: bool,
    /// Frames kept for the ATE of the summary (0 = no evaluation).
    pub evaluate_frames: usize,
}

impl Default for SlamConfig {
    fn default() -> Self {
        Self {
            name: "slam".into(),
            scene: "scenes/furnished_room.toml".into(),
            seed: None,
            camera: "wide".into(),
            rate_hz: 30.0,
            tick_hz: 1000.0,
            motion: MotionSource::Kinematic,
            sigma_odometry_position: 0.002,
            sigma_odometry_rotation: 0.0015,
            plan_deviation_horizontal: 0.005,
            plan_deviation_vertical: 0.0015,
            plan_correlation_time: 0.3,
            odometry_drift_position: 0.0,
            odometry_drift_rotation: 0.0,
            max_features: 100,
            ransac: true,
            min_matched: 3,
            publish_landmarks: false,
            evaluate_frames: 0,
        }
    }
}

fn quat(m: &Se3) -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m.rot))
}

fn wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    let q = q.quaternion();
    [q.w, q.i, q.j, q.k]
}

/// A standard normal sample (Box-Muller; no extra dependency).
fn normal(rng: &mut SmallRng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Lost-frame reasons, in the summary's order.
const REASONS: [&str; 5] = [
    "no_robot_state",
    "bad_robot_state",
    "bad_planned_state",
    "bad_odometry",
    "few_matches",
];

/// See the module documentation.
pub struct SlamComponent {
    cfg: SlamConfig,
    capture: Schedule,
    tick_period_ns: u64,
    sim: Simulator,
    renderer: Renderer,
    cam: usize,
    frame: Frame,
    gray: GrayImage,
    slam: Slam,
    /// World position of the filter's origin (the initial camera position).
    origin: Vector3<f64>,
    nq: usize,
    rng: SmallRng,
    /// Camera pose through `q` at the previous capture (the motion input's reference).
    prev: Option<(u64, Se3)>,
    /// The camera pose of the initial posture (the planned pose before any plan).
    start_pose: Se3,
    /// Planned configurations received (`motion = "planned"`).
    planned_states: u64,
    /// The motion input integrated alone (evaluation).
    dead_reckoning: Se3,
    est: Vec<Vector3<f64>>,
    truth: Vec<Vector3<f64>>,
    odo: Vec<Vector3<f64>>,
    frames: u64,
    tracked: u64,
    lost: [u64; 5],
    step_ms: Stats,
}

impl std::fmt::Debug for SlamComponent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SlamComponent")
            .field("name", &self.cfg.name)
            .field("frames", &self.frames)
            .finish()
    }
}

impl SlamComponent {
    /// The filter.
    pub fn filter(&self) -> &Slam {
        &self.slam
    }

    fn publish(
        &mut self,
        io: &mut Io,
        capture_ns: u64,
        tracked: bool,
        reason: &'static str,
        matched: usize,
    ) {
        self.frames += 1;
        if tracked {
            self.tracked += 1;
        } else if let Some(i) = REASONS.iter().position(|r| *r == reason) {
            self.lost[i] += 1;
        }
        let p = self.origin + self.slam.position();
        let o = self.slam.orientation();
        let cov = self.slam.covariance();
        let m = io.outbox.slam_pose.msg_mut();
        m.capture_ns = capture_ns;
        m.tracked = tracked;
        m.reason.clear();
        if reason != "few_matches" {
            m.reason.push_str(reason);
        }
        m.position = [p.x, p.y, p.z];
        m.orientation = [o[0], o[1], o[2], o[3]];
        m.position_std = [
            cov[(0, 0)].max(0.0).sqrt(),
            cov[(1, 1)].max(0.0).sqrt(),
            cov[(2, 2)].max(0.0).sqrt(),
        ];
        m.matched = matched as u32;
        m.features = self.slam.feature_count() as u32;
        m.landmarks.clear();
        if self.cfg.publish_landmarks {
            let origin = self.origin;
            m.landmarks
                .extend(self.slam.landmarks().take(MAX_SLAM_LANDMARKS).map(|l| {
                    let w = origin + l.position;
                    [w.x, w.y, w.z]
                }));
        }
        io.outbox.slam_pose.send();
    }

    fn process(&mut self, io: &mut Io) -> Result<()> {
        let (capture_ns, nq) = match io.inbox.state.latest() {
            Some(s) => (s.header.stamp_ns, s.q.len()),
            None => {
                self.publish(io, io.now_ns, false, "no_robot_state", 0);
                return Ok(());
            }
        };
        if nq != self.nq {
            self.publish(io, capture_ns, false, "bad_robot_state", 0);
            return Ok(());
        }
        let set_q = |sim: &mut Simulator, q: &[f64]| {
            if let Some(robot) = sim.robot.as_mut() {
                robot.q.as_mut_slice().copy_from_slice(q);
            }
        };
        self.sim.time = capture_ns as f64 * 1e-9;
        // The motion input's camera pose: through the planned configuration, or (below)
        // the true one.
        let motion_pose = if self.cfg.motion == MotionSource::Planned {
            match io.inbox.planned_state.latest().map(|m| m.q.len()) {
                Some(n) if n != self.nq => {
                    self.publish(io, capture_ns, false, "bad_planned_state", 0);
                    return Ok(());
                }
                Some(_) => {
                    self.planned_states += 1;
                    set_q(&mut self.sim, &io.inbox.planned_state.msg().q);
                    self.renderer.pose(&self.sim);
                    Some(self.renderer.cameras[self.cam].pose)
                }
                None => Some(self.start_pose),
            }
        } else {
            None
        };
        // The true configuration: the render and the evaluation.
        set_q(&mut self.sim, &io.inbox.state.msg().q);
        self.renderer.pose(&self.sim);
        let true_pose = self.renderer.cameras[self.cam].pose;
        let pose = motion_pose.unwrap_or(true_pose);
        let Some((prev_ns, prev)) = self.prev else {
            // The first frame: the reference of the motion increments.
            if pose
                .trans
                .iter()
                .chain(pose.rot.iter())
                .all(|x| x.is_finite())
            {
                self.prev = Some((capture_ns, pose));
            }
            self.publish(io, capture_ns, true, "", 0);
            return Ok(());
        };
        if capture_ns <= prev_ns {
            return Ok(());
        }
        let dt = (capture_ns - prev_ns) as f64 * 1e-9;
        // The increment in the previous camera frame (what odometry.txt gives offline).
        let r_prev = quat(&prev);
        let mut dp = r_prev.inverse() * (pose.trans - prev.trans);
        let mut dr = (r_prev.inverse() * quat(&pose)).scaled_axis();
        let (sp, sr) = (
            self.cfg.odometry_drift_position,
            self.cfg.odometry_drift_rotation,
        );
        if sp > 0.0 || sr > 0.0 {
            for i in 0..3 {
                dp[i] += sp * normal(&mut self.rng);
                dr[i] += sr * normal(&mut self.rng);
            }
        }
        let mut inc = MotionIncrement::isotropic(
            dp,
            dr,
            self.cfg.sigma_odometry_position,
            self.cfg.sigma_odometry_rotation,
        );
        if self.cfg.motion == MotionSource::Planned && self.cfg.plan_correlation_time > 0.0 {
            inc = inc.with_anchor(PlanAnchor {
                position: pose.trans - self.origin,
                deviation_std: Vector3::new(
                    self.cfg.plan_deviation_horizontal,
                    self.cfg.plan_deviation_horizontal,
                    self.cfg.plan_deviation_vertical,
                ),
                correlation_time: self.cfg.plan_correlation_time,
            });
        }
        if !inc.is_finite() {
            // A NaN in q: keep the previous reference, the filter does not see the frame.
            self.publish(io, capture_ns, false, "bad_odometry", 0);
            return Ok(());
        }
        self.prev = Some((capture_ns, pose));
        let r_dr = self.dead_reckoning.rot;
        self.dead_reckoning.trans += r_dr * dp;
        self.dead_reckoning.rot = r_dr
            * UnitQuaternion::from_scaled_axis(dr)
                .to_rotation_matrix()
                .into_inner();
        self.renderer
            .render_camera(self.cam, self.sim.time, &mut self.frame);
        for (d, &p) in self.gray.data_mut().iter_mut().zip(self.frame.rgb.data()) {
            *d = camera::image::rgb_to_luma(p);
        }
        let control = match self.cfg.motion {
            MotionSource::Kinematic | MotionSource::Planned => Some(&inc),
            MotionSource::ConstantVelocity => None,
        };
        let t0 = Instant::now();
        let report =
            self.slam
                .step(&self.gray, dt, control, None)
                .map_err(|e| RuntimeError::Component {
                    component: self.cfg.name.clone(),
                    reason: format!("frame at {capture_ns} ns: {e}"),
                })?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        self.step_ms.add(ms);
        if self.est.len() < self.cfg.evaluate_frames {
            self.est.push(self.origin + self.slam.position());
            self.truth.push(true_pose.trans);
            self.odo.push(self.dead_reckoning.trans);
        }
        let tracked = report.matched >= self.cfg.min_matched;
        self.publish(io, capture_ns, tracked, "few_matches", report.matched);
        Ok(())
    }
}

impl Component for SlamComponent {
    type Config = SlamConfig;

    fn new(cfg: SlamConfig) -> Result<Self> {
        let name = cfg.name.clone();
        let tick_period_ns = super::period_ns(&name, cfg.tick_hz)?;
        if !(cfg.rate_hz.is_finite() && cfg.rate_hz > 0.0 && cfg.rate_hz <= cfg.tick_hz) {
            return Err(cfg_err(
                &name,
                format!(
                    "rate_hz = {} must be in (0, tick_hz = {}]",
                    cfg.rate_hz, cfg.tick_hz
                ),
            ));
        }
        for (key, v) in [
            ("sigma_odometry_position", cfg.sigma_odometry_position),
            ("sigma_odometry_rotation", cfg.sigma_odometry_rotation),
            ("plan_correlation_time", cfg.plan_correlation_time),
            ("odometry_drift_position", cfg.odometry_drift_position),
            ("odometry_drift_rotation", cfg.odometry_drift_rotation),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(cfg_err(&name, format!("{key} = {v} must be >= 0")));
            }
        }
        for (key, v) in [
            ("plan_deviation_horizontal", cfg.plan_deviation_horizontal),
            ("plan_deviation_vertical", cfg.plan_deviation_vertical),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(cfg_err(&name, format!("{key} = {v} must be > 0")));
            }
        }
        if cfg.max_features > MAX_SLAM_LANDMARKS {
            return Err(cfg_err(
                &name,
                format!(
                    "max_features = {} is above the message's {MAX_SLAM_LANDMARKS}",
                    cfg.max_features
                ),
            ));
        }
        let scene = Scene::from_file(&cfg.scene)
            .map_err(|e| cfg_err(format!("{name} scene {}", cfg.scene), e))?;
        let seed = cfg.seed.unwrap_or(scene.sensors.seed);
        let mut sim = Simulator::new(&scene, seed).map_err(|e| cfg_err(&cfg.scene, e))?;
        let nq = sim
            .robot
            .as_ref()
            .map(|r| r.q.len())
            .ok_or_else(|| cfg_err(&cfg.scene, "the scene has no robot to carry the camera"))?;
        let mut renderer = Renderer::with_seed(&scene, &sim, seed, &mut |p: &std::path::Path| {
            std::fs::read(p).map_err(|e| format!("{}: {e}", p.display()))
        })
        .map_err(|e| cfg_err(format!("{name} renderer"), e))?;
        let cam = renderer.camera_index(&cfg.camera).ok_or_else(|| {
            let names: Vec<&str> = scene.cameras.iter().map(|c| c.name.as_str()).collect();
            cfg_err(
                &name,
                format!(
                    "camera = {:?}: scene {} has no such [[camera]] (it has: {})",
                    cfg.camera,
                    cfg.scene,
                    names.join(", ")
                ),
            )
        })?;
        // The camera pose of the initial posture: where the filter starts.
        sim.time = 0.0;
        renderer.pose(&sim);
        let start = renderer.cameras[cam].pose;
        let c = &renderer.cameras[cam];
        let pinhole = c
            .view
            .camera_info(&c.name)
            .camera()
            .map_err(|e| cfg_err(format!("{name} camera {}", cfg.camera), e))?;
        let mut params = SlamParams::new(pinhole);
        params.initial_orientation = wxyz(&quat(&start));
        params.max_features = cfg.max_features;
        params.ransac = cfg.ransac;
        if cfg.motion == MotionSource::ConstantVelocity {
            // Nothing says that the camera moves: initialise from the first frame.
            params.min_speed_for_init = 0.0;
        }
        let slam = Slam::new(params).map_err(|e| cfg_err(format!("{name} filter"), e))?;
        let frame = renderer.new_frame(cam);
        let (w, h) = frame.rgb.dims();
        let n_eval = cfg.evaluate_frames;
        Ok(Self {
            capture: Schedule::new(cfg.rate_hz),
            tick_period_ns,
            sim,
            renderer,
            cam,
            frame,
            gray: GrayImage::new(w, h, 0),
            slam,
            origin: start.trans,
            nq,
            rng: SmallRng::seed_from_u64(seed ^ 0x5_1a3),
            prev: None,
            start_pose: start,
            planned_states: 0,
            dead_reckoning: start,
            est: Vec::with_capacity(n_eval),
            truth: Vec::with_capacity(n_eval),
            odo: Vec::with_capacity(n_eval),
            frames: 0,
            tracked: 0,
            lost: [0; 5],
            step_ms: Stats::default(),
            cfg,
        })
    }

    fn spec(&self) -> ComponentSpec {
        ComponentSpec {
            name: self.cfg.name.clone(),
            period_ns: self.tick_period_ns,
            subscribes: if self.cfg.motion == MotionSource::Planned {
                vec![Topic::State, Topic::PlannedState]
            } else {
                vec![Topic::State]
            },
            publishes: vec![Topic::SlamPose],
        }
    }

    fn start(&mut self, io: &mut Io) -> Result<()> {
        let m = io.outbox.slam_pose.msg_mut();
        m.camera.clone_from(&self.cfg.camera);
        m.reason.reserve(32);
        if self.cfg.publish_landmarks {
            m.landmarks.reserve_exact(self.cfg.max_features);
        }
        Ok(())
    }

    fn tick(&mut self, io: &mut Io) -> Result<()> {
        if !self.capture.due(io.now_ns) {
            return Ok(());
        }
        self.process(io)
    }

    fn stop(&mut self, _io: &mut Io) -> Result<()> {
        Ok(())
    }

    fn summary(&self) -> serde_json::Value {
        let lost = super::reason_counts(&REASONS, &self.lost);
        let p = self.origin + self.slam.position();
        serde_json::json!({
            "frames": self.frames,
            "tracked": self.tracked,
            "tracked_fraction": self.tracked as f64 / self.frames.max(1) as f64,
            "lost": lost,
            "features": self.slam.feature_count(),
            "position": [p.x, p.y, p.z],
            "step_ms": self.step_ms.json(),
            "planned_states": self.planned_states,
            "evaluated_frames": self.est.len(),
            "ate_m": slam::eval::ate(&self.est, &self.truth, false),
            "motion_input_ate_m": slam::eval::ate(&self.odo, &self.truth, false),
        })
    }
}
