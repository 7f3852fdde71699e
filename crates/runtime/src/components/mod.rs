//! The components that exist today: the robot and the motion generator (with their
//! pluggable backends), and the small counter/echo components the transports are tested
//! with. [`build_component`] is the one table from a component kind to its constructor,
//! shared by the CLI (`walkvision serve KIND`), scenarios, tests and benchmarks.

pub mod grasp_motion;
pub mod grasp_referee;
pub mod llvs;
pub mod motion;
pub mod nav_monitor;
pub mod planner;
pub mod robot;
pub mod script;
pub mod servo;
pub mod sim_robot;
pub mod slam;
pub mod test_gait;
pub mod testing;
pub mod walk_engine;
pub mod world_model;

use crate::component::{Task, build};
use crate::error::{Result, RuntimeError};

/// Component kinds known to [`build_component`].
pub const KINDS: &[&str] = &[
    "robot",
    "sim-robot",
    "motion-generator",
    "test-motion-generator",
    "footstep-script",
    "llvs",
    "world-model",
    "planner",
    "nav-monitor",
    "grasp-motion",
    "grasp-referee",
    "slam",
    "counter",
    "echo",
];

/// Builds a component of `kind` from its TOML configuration table.
///
/// - `robot`: [`robot::Robot`] over the [`servo::ServoRobot`] backend (fixed base);
/// - `sim-robot`: [`robot::Robot`] over the [`sim_robot::SimRobot`] backend (the `sim`
///   crate's floating-base HRP-2 in a scene);
/// - `motion-generator`: [`motion::MotionGenerator`] over the [`walk_engine::WalkEngine`]
///   engine (the `walk` pattern generator followed by the `stabilizer`);
/// - `test-motion-generator`: [`motion::MotionGenerator`] over the
///   [`test_gait::TestGait`] test engine (one knee flexion per step, no balance: for
///   protocol tests on the fixed-base `robot` only);
/// - `footstep-script`: [`script::FootstepScript`], timed footstep requests;
/// - `llvs`: [`llvs::Llvs`], the low-level vision server (renders the stereo pair in
///   simulation, ball detection, disparity, images for the logs);
/// - `world-model`: [`world_model::WorldModel`], range maps + poses into the occupancy
///   map, 2-D map updates;
/// - `planner`: [`planner::PathPlanner`], goals to footstep plans, replanning;
/// - `nav-monitor`: [`nav_monitor::NavMonitor`], the referee of a navigation scenario
///   (distances to the true room);
/// - `grasp-motion`: [`grasp_motion::GraspMotion`], the motion generator with the stack
///   of tasks grasping a ball while walking (walk, gaze, chest, gripper, ball tracker);
/// - `grasp-referee`: [`grasp_referee::GraspReferee`], the referee of the grasp scenario
///   (the ball's true state, cutting its string once held, the verdict);
/// - `slam`: [`slam::SlamComponent`], MonoSLAM on the wide-angle camera, the estimated
///   camera pose on `slam_pose`;
/// - `counter`, `echo`: [`testing::Counter`], [`testing::Echo`].
pub fn build_component(kind: &str, config: toml::Value) -> Result<Box<dyn Task>> {
    match kind {
        "robot" => build::<robot::Robot<servo::ServoRobot>>(config),
        "sim-robot" | "sim_robot" => build::<robot::Robot<sim_robot::SimRobot>>(config),
        "motion-generator" | "motion_generator" => {
            build::<motion::MotionGenerator<walk_engine::WalkEngine>>(config)
        }
        "test-motion-generator" | "test_motion_generator" => {
            build::<motion::MotionGenerator<test_gait::TestGait>>(config)
        }
        "footstep-script" | "footstep_script" => build::<script::FootstepScript>(config),
        "llvs" => build::<llvs::Llvs>(config),
        "world-model" | "world_model" => build::<world_model::WorldModel>(config),
        "planner" => build::<planner::PathPlanner>(config),
        "nav-monitor" | "nav_monitor" => build::<nav_monitor::NavMonitor>(config),
        "grasp-motion" | "grasp_motion" => build::<grasp_motion::GraspMotion>(config),
        "grasp-referee" | "grasp_referee" => build::<grasp_referee::GraspReferee>(config),
        "slam" => build::<slam::SlamComponent>(config),
        "counter" => build::<testing::Counter>(config),
        "echo" => build::<testing::Echo>(config),
        other => Err(RuntimeError::Config {
            what: format!("component kind {other:?}"),
            reason: format!("unknown; known kinds: {}", KINDS.join(", ")),
        }),
    }
}

/// Schedule of a periodic activity on the node clock: due at `k * period` (rounded).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Schedule {
    rate: f64,
    next_ns: u64,
    k: u64,
}

impl Schedule {
    pub(crate) fn new(rate: f64) -> Self {
        Self {
            rate,
            next_ns: 0,
            k: 0,
        }
    }
    /// Whether the activity is due at `now`; advances past `now` when it is.
    pub(crate) fn due(&mut self, now: u64) -> bool {
        if now < self.next_ns {
            return false;
        }
        while self.next_ns <= now {
            self.k += 1;
            self.next_ns = (self.k as f64 * 1e9 / self.rate).round() as u64;
        }
        true
    }
}

/// Running statistics of a series (no storage).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Stats {
    n: u64,
    sum: f64,
    sum_sq: f64,
    max: f64,
}

impl Stats {
    pub(crate) fn add(&mut self, x: f64) {
        self.n += 1;
        self.sum += x;
        self.sum_sq += x * x;
        self.max = self.max.max(x);
    }
    /// The largest sample (0 before the first).
    pub(crate) fn max(&self) -> f64 {
        self.max
    }
    pub(crate) fn json(&self) -> serde_json::Value {
        if self.n == 0 {
            return serde_json::json!({ "n": 0 });
        }
        let n = self.n as f64;
        serde_json::json!({
            "n": self.n,
            "mean": self.sum / n,
            "rms": (self.sum_sq / n).sqrt(),
            "max": self.max,
        })
    }
}

/// A configuration error of `what` (a component or file) with the reason.
pub(crate) fn cfg_err(what: impl Into<String>, reason: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::Config {
        what: what.into(),
        reason: reason.to_string(),
    }
}

/// The non-zero counts of `counts` by the names in `reasons` (same order), as the JSON
/// object of a component summary.
pub(crate) fn reason_counts(
    reasons: &[&str],
    counts: &[u64],
) -> serde_json::Map<String, serde_json::Value> {
    reasons
        .iter()
        .zip(counts)
        .filter(|(_, n)| **n > 0)
        .map(|(r, n)| ((*r).to_string(), (*n).into()))
        .collect()
}

pub(crate) fn period_ns(what: &str, rate_hz: f64) -> Result<u64> {
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 100_000.0) {
        return Err(RuntimeError::Config {
            what: what.to_owned(),
            reason: format!("rate_hz {rate_hz} must be in (0, 100000]"),
        });
    }
    Ok((1e9 / rate_hz).round() as u64)
}
