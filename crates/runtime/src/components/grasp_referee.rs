//! `GraspReferee` (kind `grasp-referee`): the referee and the experimenter of the grasp
//! scenario (issue 12). Like the nav monitor it reads what the robot never sees: the
//! ball's true pose (the `objects` of the simulator's `state`) and the robot's true
//! configuration; it judges the grasp from them and from the `grasp-motion` component's
//! status (`grasp_status`).
//!
//! - **The experimenter**: when the status first reports `holding` it cuts the ball's
//!   string (a `scene_command` to the simulated robot, applied at its next tick): from
//!   then on only the gripper's contacts and friction hold the ball.
//! - **Held at the end**: the string cut, the last phase `holding`, the ball's centre
//!   within `held_distance` of the true grasp point and above `held_min_z`.
//! - **Fall**: the waist below `fall_height`.
//! - **Switches**: at each insertion or removal of a grasp task (from the status' active
//!   flags), the largest joint-velocity change between two ticks within `switch_window`
//!   control ticks from it (the tick of the switch included).
//! - **The upper tasks while reaching** (phases `approaching`, `closing`): the largest CoM
//!   and feet errors of the command against the walk's reference.
//! - **The ball's estimate** against the truth (the true ball at the tick; overall and
//!   while the latest detection is at most 0.1 s old, i.e. the ball in view), the
//!   capture-to-command latencies, the closest true hand-ball distance.
//!
//! Failure causes: `fell`, `never_reached_for_the_ball` (the gripper tasks never went
//! in), `never_closed` (approached, the closing never started), each failed attempt's
//! cause (`missed`, `no_torque`, `no_contact`, `dropped`), `closing_unfinished` (closing
//! at the end), `not_held_at_end` (judged held, then lost).
//!
//! It publishes only the scene command; its summary is the scenario's verdict. Every
//! buffer is sized in `new`; `tick` allocates nothing.

use nalgebra::{DVector, Vector3};
use serde::Deserialize;
use sim::{Scene, Simulator};

use super::{Stats, cfg_err};
use crate::component::{Component, ComponentSpec, Io};
use crate::error::Result;
use crate::msg::{GRASP_TASKS, N_GRASP_TASKS};
use crate::topic::Topic;

/// Configuration of [`GraspReferee`].
#[derive(Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields, default)]
pub struct GraspRefereeConfig {
    /// Component name.
    pub name: String,
    /// Tick rate (Hz): at least the grasp status' rate, so that every status is seen.
    pub rate_hz: f64,
    /// The true scene (the simulator's): the robot model and the ball's index.
    pub scene: String,
    /// Name of the ball's `[[object]]`.
    pub object: String,
    /// The robot's grasp point frame.
    pub gripper_frame: String,
    /// Cut the ball's string when the grasp is first judged held.
    pub cut_string: bool,
    /// Waist height below which the robot has fallen (m).
    pub fall_height: f64,
    /// Largest ball-grasp point distance of a ball held at the end (m). Default 0.06: inside
    /// HRP-2's jaws (9 x 11 cm; the farthest point between them is 6.7 cm from the grasp
    /// point); a ball the hand does not hold is on the floor by the end.
    pub held_distance: f64,
    /// Lowest height of a ball held at the end (m).
    pub held_min_z: f64,
    /// Control ticks after a switch over which the velocity change is attributed to it.
    pub switch_window: usize,
    /// The control period of the statuses (s).
    pub control_dt: f64,
}

impl Default for GraspRefereeConfig {
    fn default() -> Self {
        Self {
            name: "grasp_referee".into(),
            rate_hz: 1000.0,
            scene: "scenes/grasp_room.toml".into(),
            object: "ball".into(),
            gripper_frame: "r_gripper".into(),
            cut_string: true,
            fall_height: 0.4,
            held_distance: 0.06,
            held_min_z: 0.5,
            switch_window: 20,
            control_dt: 0.005,
        }
    }
}

/// Largest number of switches, latencies and failures kept.
const MAX_SWITCHES: usize = 512;
const MAX_LATENCIES: usize = 4096;
const MAX_FAILURES: usize = 64;

/// Largest age of the latest detection (s) for the "fresh" estimate error (the ball in
/// view; a lost ball's prediction drifts off).
const FRESH: f64 = 0.1;

/// The failure causes a status names (`GraspStatus::last_failure`).
const FAILURES: [&str; 4] = ["missed", "no_torque", "no_contact", "dropped"];

/// One task insertion or removal.
#[derive(Clone, Copy, Debug)]
struct Switch {
    time: f64,
    task: usize,
    inserted: bool,
    /// Largest change beyond the plain walk's own ([`GraspStatus::switch_change`]).
    jump: f64,
    /// Largest change of any joint-velocity component, the walk's own included.
    jump_all: f64,
}

/// See the module documentation.
pub struct GraspReferee {
    cfg: GraspRefereeConfig,
    period_ns: u64,
    model: model::Model,
    data: model::Data,
    q: DVector<f64>,
    ball_index: usize,
    gripper: model::FrameIndex,
    have_state: bool,
    ball: Vector3<f64>,
    base_z: f64,
    fell: bool,
    fell_at: Option<f64>,
    cut_at: Option<f64>,
    active: Option<[bool; N_GRASP_TASKS]>,
    switches: Vec<Switch>,
    latencies: Vec<f64>,
    failures: Vec<(f64, &'static str)>,
    failed_attempts: u32,
    phase: String,
    approached: bool,
    closed: bool,
    grasped_at: Option<f64>,
    est_err: Stats,
    est_err_fresh: Stats,
    est_err_max_at: f64,
    com_err_reaching: f64,
    feet_err_reaching: f64,
    com_err: f64,
    feet_err: f64,
    hand_ball_min: f64,
    hand_ball: f64,
    statuses: u64,
}

impl std::fmt::Debug for GraspReferee {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GraspReferee")
            .field("name", &self.cfg.name)
            .finish()
    }
}

impl GraspReferee {
    /// Whether the ball is held at the end (as judged now).
    pub fn held(&self) -> bool {
        self.cut_at.is_some()
            && self.phase == "holding"
            && self.hand_ball < self.cfg.held_distance
            && self.ball.z > self.cfg.held_min_z
    }

    /// Updates the true hand-ball distance from the latest state.
    fn measure_hand(&mut self) {
        model::forward_kinematics(&self.model, &mut self.data, &self.q);
        let g = model::frame_placement(&self.model, &self.data, self.gripper).trans;
        self.hand_ball = (g - self.ball).norm();
        self.hand_ball_min = self.hand_ball_min.min(self.hand_ball);
    }
}

impl Component for GraspReferee {
    type Config = GraspRefereeConfig;

    fn new(cfg: GraspRefereeConfig) -> Result<Self> {
        let name = cfg.name.clone();
        let period_ns = super::period_ns(&name, cfg.rate_hz)?;
        for (key, v) in [
            ("fall_height", cfg.fall_height),
            ("held_distance", cfg.held_distance),
            ("control_dt", cfg.control_dt),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(cfg_err(&name, format!("{key} = {v} must be > 0")));
            }
        }
        if !cfg.held_min_z.is_finite() || cfg.switch_window == 0 {
            return Err(cfg_err(
                &name,
                "held_min_z must be finite and switch_window >= 1",
            ));
        }
        let mut scene = Scene::from_file(&cfg.scene)
            .map_err(|e| cfg_err(format!("{name} scene {}", cfg.scene), e))?;
        let ball_index = scene
            .objects
            .iter()
            .position(|o| o.name == cfg.object)
            .ok_or_else(|| {
                cfg_err(
                    &name,
                    format!(
                        "object = {:?}: scene {} has no [[object]] of that name",
                        cfg.object, cfg.scene
                    ),
                )
            })?;
        let ball = Vector3::from(scene.objects[ball_index].position);
        scene.cameras.clear();
        let sim = Simulator::new(&scene, 0).map_err(|e| cfg_err(&cfg.scene, e))?;
        let robot = sim
            .robot
            .as_ref()
            .ok_or_else(|| cfg_err(&cfg.scene, "the scene has no robot"))?;
        let model = robot.model.clone();
        let gripper = model.frame_id(&cfg.gripper_frame).ok_or_else(|| {
            cfg_err(
                &name,
                format!("gripper_frame = {:?}: no such frame", cfg.gripper_frame),
            )
        })?;
        let q = robot.q.clone();
        Ok(Self {
            period_ns,
            data: model::Data::new(&model),
            model,
            q,
            ball_index,
            gripper,
            have_state: false,
            ball,
            base_z: f64::NAN,
            fell: false,
            fell_at: None,
            cut_at: None,
            active: None,
            switches: Vec::with_capacity(MAX_SWITCHES),
            latencies: Vec::with_capacity(MAX_LATENCIES),
            failures: Vec::with_capacity(MAX_FAILURES),
            failed_attempts: 0,
            phase: String::with_capacity(16),
            approached: false,
            closed: false,
            grasped_at: None,
            est_err: Stats::default(),
            est_err_fresh: Stats::default(),
            est_err_max_at: 0.0,
            com_err_reaching: 0.0,
            feet_err_reaching: 0.0,
            com_err: 0.0,
            feet_err: 0.0,
            hand_ball_min: f64::INFINITY,
            hand_ball: f64::INFINITY,
            statuses: 0,
            cfg,
        })
    }

    fn spec(&self) -> ComponentSpec {
        ComponentSpec {
            name: self.cfg.name.clone(),
            period_ns: self.period_ns,
            subscribes: vec![Topic::State, Topic::GraspStatus],
            publishes: vec![Topic::SceneCommand],
        }
    }

    fn start(&mut self, io: &mut Io) -> Result<()> {
        let c = io.outbox.scene_command.msg_mut();
        c.object.clone_from(&self.cfg.object);
        c.cut_tether = true;
        Ok(())
    }

    fn tick(&mut self, io: &mut Io) -> Result<()> {
        let t = io.now_ns as f64 * 1e-9;
        let Io { inbox, outbox, .. } = io;
        if let Some(s) = inbox.state.take()
            && s.q.len() == self.q.len()
        {
            self.q.as_mut_slice().copy_from_slice(&s.q);
            if let Some(o) = s.objects.get(self.ball_index) {
                self.ball = Vector3::new(o[0], o[1], o[2]);
            }
            self.have_state = true;
            self.base_z = s.q[2];
            if s.q[2] < self.cfg.fall_height && !self.fell {
                self.fell = true;
                self.fell_at = Some(t);
            }
        }
        let Some(st) = inbox.grasp_status.take() else {
            return Ok(());
        };
        self.statuses += 1;
        let time = st.time;
        self.phase.clear();
        self.phase.push_str(&st.phase);
        if st.phase == "holding" {
            if self.grasped_at.is_none() {
                self.grasped_at = Some(time);
            }
            if self.cfg.cut_string && self.cut_at.is_none() {
                self.cut_at = Some(t);
                outbox.scene_command.send();
            }
        }
        let reaching = st.phase == "approaching" || st.phase == "closing";
        self.approached |= reaching;
        self.closed |= st.phase == "closing";
        if st.failed_attempts > self.failed_attempts {
            self.failed_attempts = st.failed_attempts;
            if self.failures.len() < MAX_FAILURES {
                let cause = FAILURES
                    .iter()
                    .find(|n| **n == st.last_failure)
                    .copied()
                    .unwrap_or("unknown");
                self.failures.push((time, cause));
            }
        }
        // Switches: new ones first (the switch tick's own change counts), then the window.
        if let Some(prev) = self.active {
            for (i, (&now, &before)) in st.active.iter().zip(&prev).enumerate() {
                if now != before && self.switches.len() < MAX_SWITCHES {
                    self.switches.push(Switch {
                        time,
                        task: i,
                        inserted: now,
                        jump: 0.0,
                        jump_all: 0.0,
                    });
                }
            }
        }
        self.active = Some(st.active);
        let window = self.cfg.switch_window as f64 * self.cfg.control_dt + 1e-9;
        for sw in self.switches.iter_mut().rev() {
            if time - sw.time > window {
                break;
            }
            sw.jump = sw.jump.max(st.switch_change);
            sw.jump_all = sw.jump_all.max(st.velocity_change);
        }
        if let Some(l) = st.latency_s
            && self.latencies.len() < MAX_LATENCIES
        {
            self.latencies.push(l);
        }
        self.com_err = self.com_err.max(st.com_error);
        self.feet_err = self.feet_err.max(st.feet_error);
        if reaching {
            self.com_err_reaching = self.com_err_reaching.max(st.com_error);
            self.feet_err_reaching = self.feet_err_reaching.max(st.feet_error);
        }
        if self.have_state {
            if st.ball_tracked {
                let e = (Vector3::from(st.ball_estimate) - self.ball).norm();
                if e > self.est_err.max() {
                    self.est_err_max_at = time;
                }
                self.est_err.add(e);
                if st.detection_age_s.is_some_and(|a| a <= FRESH) {
                    self.est_err_fresh.add(e);
                }
            }
            self.measure_hand();
        }
        Ok(())
    }

    fn stop(&mut self, _io: &mut Io) -> Result<()> {
        if self.have_state {
            self.measure_hand();
        }
        Ok(())
    }

    fn summary(&self) -> serde_json::Value {
        let mut lat = self.latencies.clone();
        lat.sort_by(f64::total_cmp);
        let pct = |p: f64| -> Option<f64> {
            if lat.is_empty() {
                return None;
            }
            let i = ((p * (lat.len() - 1) as f64).round() as usize).min(lat.len() - 1);
            Some(lat[i])
        };
        let largest = self.switches.iter().map(|s| s.jump).fold(0.0, f64::max);
        let largest_all = self.switches.iter().map(|s| s.jump_all).fold(0.0, f64::max);
        let held = self.held();
        let mut causes: Vec<String> = Vec::new();
        if self.fell {
            causes.push("fell".into());
        }
        if !self.approached {
            causes.push("never_reached_for_the_ball".into());
        }
        for (_, c) in &self.failures {
            causes.push((*c).to_string());
        }
        if self.grasped_at.is_some() && !held {
            causes.push("not_held_at_end".into());
        } else if self.grasped_at.is_none() && self.approached && !self.closed {
            causes.push("never_closed".into());
        } else if self.grasped_at.is_none() && self.phase == "closing" {
            causes.push("closing_unfinished".into());
        }
        let f = |x: f64| if x.is_finite() { Some(x) } else { None };
        serde_json::json!({
            "grasped": self.grasped_at.is_some(),
            "grasped_at_s": self.grasped_at,
            "held_at_end": held,
            "ball_gripper_end_m": f(self.hand_ball),
            "ball_end": [self.ball.x, self.ball.y, self.ball.z],
            "string_cut_at_s": self.cut_at,
            "fell": self.fell,
            "fell_at_s": self.fell_at,
            "final_phase": self.phase,
            "failed_attempts": self.failed_attempts,
            "failures": self.failures.iter().map(|(t, k)| serde_json::json!({"t": t, "cause": k})).collect::<Vec<_>>(),
            "failure_causes": causes,
            "switches": self.switches.iter().map(|s| serde_json::json!({
                "t": s.time,
                "task": GRASP_TASKS[s.task],
                "inserted": s.inserted,
                "largest_change": s.jump,
                "largest_change_with_walk": s.jump_all,
            })).collect::<Vec<_>>(),
            "largest_switch_change": largest,
            "largest_switch_change_with_walk": largest_all,
            "latency_s": {
                "n": lat.len(),
                "min": lat.first(),
                "p50": pct(0.5),
                "p95": pct(0.95),
                "max": lat.last(),
                "mean": if lat.is_empty() { None } else { Some(lat.iter().sum::<f64>() / lat.len() as f64) },
            },
            "ball_estimate_error_m": self.est_err.json(),
            "ball_estimate_error_max_at_s": self.est_err_max_at,
            "ball_estimate_error_fresh_m": self.est_err_fresh.json(),
            "com_error_reaching_m": self.com_err_reaching,
            "feet_error_reaching_m": self.feet_err_reaching,
            "com_error_m": self.com_err,
            "feet_error_m": self.feet_err,
            "hand_ball_min_m": f(self.hand_ball_min),
            "statuses": self.statuses,
            "ball_index": self.ball_index,
            "base_z_end_m": f(self.base_z),
        })
    }
}
