//! Stepping over an obstacle on the simulated robot: the planner's two-stage motion
//! (`walk::step_over::plan_step_over`) replayed by [`run_trajectory`] with the obstacle as a
//! static box in the scene, and what the simulation says about the obstacle.
//!
//! The plan is made from the simulated robot's own initial posture (after the scene has
//! set it on the ground), for an obstacle `distance` ahead of its toes; the box is added
//! to the scene at the planner's pose, on the scene's floor. Every contact link of the
//! legs (hip to sole, both legs) is made a contact link of the simulated robot, so that
//! the simulator's contact features of thighs, knees, shins, ankles and feet are tested
//! against the box, with points sampled every 2 cm on their faces and along the shins
//! ([`SURFACE_SAMPLE_SPACING`]; tested against the box only, not the floor) besides the
//! corners and rims.
//!
//! Two independent measurements of "never touches", after every simulation step (1 ms):
//! - **contact**: the number of the robot's contact features in contact with the box, and
//!   their normal force, from the simulator's contact model
//!   ([`sim::Simulator::robot_contact_with_target`]); the simulator's features are points
//!   (corners, rims and the 2 cm surface samples), so an edge could still slip between
//!   two of them by up to about a centimetre;
//! - **distance**: the exact distance (parry3d, [`LegCollision`]) between the legs'
//!   collision geometry at the *simulated* configuration and the real box. A positive
//!   minimum over the run proves that no leg geometry ever intersected the box, whatever
//!   the contact model's sampling.

use serde::Serialize;
use sim::{Scene, Simulator, TargetKind};
use walk::WalkParams;
use walk::step_over::{
    LegCollision, Obstacle, ObstacleSize, StepOver, StepOverParams, obstacle_ahead, plan_step_over,
};

use crate::StabilizerParams;
use crate::closed_loop::{
    ClosedLoopError, ClosedLoopRun, PlannedTrajectory, TrajectoryConfig, run_trajectory,
};

/// The leg links whose collision geometry is tested against the obstacle (HRP-2 names).
pub const LEG_LINKS: [&str; 12] = [
    "RLEG_LINK0",
    "RLEG_LINK1",
    "RLEG_LINK2",
    "RLEG_LINK3",
    "RLEG_LINK4",
    "RLEG_LINK5",
    "LLEG_LINK0",
    "LLEG_LINK1",
    "LLEG_LINK2",
    "LLEG_LINK3",
    "LLEG_LINK4",
    "LLEG_LINK5",
];

/// Spacing of the contact points sampled on the legs' boxes and shins in a step-over scene
/// (m), when the scene sets none (see `sim::scene::RobotSpec::surface_sample_spacing`).
pub const SURFACE_SAMPLE_SPACING: f64 = 0.02;

/// What to run.
#[derive(Clone, Debug)]
pub struct StepOverSimConfig {
    /// Obstacle size (m).
    pub obstacle: ObstacleSize,
    /// Distance from the robot's front toe to the obstacle's near face (m).
    pub distance: f64,
    /// Planner parameters.
    pub step_over: StepOverParams,
    /// Pattern-generator parameters.
    pub walk: WalkParams,
    /// Stabilizer parameters; `None` = open loop.
    pub stabilizer: Option<StabilizerParams>,
    /// Simulated time after the end of the motion, standing (s).
    pub settle: f64,
    /// Record the rows (planned, measured, contacts).
    pub record: bool,
}

/// What the simulation says about the obstacle.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ObstacleReport {
    /// Whether any robot contact feature was ever in contact with the box.
    pub touched: bool,
    /// Time of the first contact (s).
    pub first_touch: Option<f64>,
    /// Largest number of robot features in contact with the box at once.
    pub max_features_in_contact: usize,
    /// Largest total normal force of the box on the robot (N).
    pub max_normal_force: f64,
    /// Smallest exact distance between the legs' collision geometry at the simulated
    /// configuration and the real box (m; 0 when intersecting).
    pub min_distance: f64,
    /// The link of that smallest distance.
    pub min_distance_link: String,
    /// Its time (s).
    pub min_distance_time: f64,
    /// Simulation steps checked.
    pub steps_checked: usize,
}

/// A step-over run on the simulator.
#[derive(Clone, Debug)]
pub struct StepOverSimRun {
    /// The plan and its planned motion.
    pub plan: StepOver,
    /// The closed-loop run (planned and measured rows, summary).
    pub run: ClosedLoopRun,
    /// The obstacle measurements.
    pub obstacle: ObstacleReport,
    /// The simulator's final state (for further inspection).
    pub sim: Simulator,
}

/// `scene` with the leg links made contact links and `obstacle` added as a static box on
/// its floor; also returns the box's index in [`Simulator::targets`] (ground first, then
/// the static boxes in order, so the box, put first, is target 1).
pub fn scene_with_obstacle(scene: &Scene, obstacle: &Obstacle) -> Scene {
    let mut s = scene.clone();
    let c = obstacle.centre(scene.ground.height);
    s.boxes.insert(
        0,
        sim::scene::StaticBox {
            name: "step-over obstacle".into(),
            size: [obstacle.width, obstacle.length, obstacle.height],
            position: [c.trans.x, c.trans.y, c.trans.z],
            rpy: [0.0, 0.0, obstacle.yaw],
            friction: scene.ground.friction,
            restitution: scene.ground.restitution,
            appearance: Default::default(),
        },
    );
    if let Some(r) = s.robot.as_mut() {
        if r.surface_sample_spacing <= 0.0 {
            r.surface_sample_spacing = SURFACE_SAMPLE_SPACING;
        }
        for l in LEG_LINKS {
            if !r.contact_links.iter().any(|c| c == l) {
                r.contact_links.push(l.to_string());
            }
        }
    }
    s
}

/// The index of the static box of `obstacle` in the simulator's targets.
fn obstacle_target(sim: &Simulator, obstacle: &Obstacle, ground: f64) -> Option<usize> {
    let c = obstacle.centre(ground);
    sim.targets.iter().position(|t| {
        t.kind == TargetKind::Static
            && (t.pose.trans - c.trans).norm() < 1e-9
            && matches!(t.shape, sim::Shape::Box { half }
                if (half.x - 0.5 * obstacle.width).abs() < 1e-9
                    && (half.z - 0.5 * obstacle.height).abs() < 1e-9)
    })
}

/// Plan the step-over from the simulated robot's posture in `scene` (with the obstacle
/// added, see [`scene_with_obstacle`]) and run it on the simulator, measuring the
/// obstacle's contact and distance after every simulation step.
///
/// # Errors
/// A refused obstacle ([`ClosedLoopError::StepOver`], before anything moves), simulator or
/// stabilizer errors.
pub fn run_step_over(
    scene: &Scene,
    seed: u64,
    cfg: &StepOverSimConfig,
) -> Result<StepOverSimRun, ClosedLoopError> {
    // The robot's posture on the floor, without the obstacle (it does not depend on it).
    let probe = Simulator::new(scene, seed)?;
    let robot = probe.robot.as_ref().ok_or(ClosedLoopError::NoRobot)?;
    let model = robot.model.clone();
    let q0 = robot.q.clone();
    let sole = |n: &str| -> Result<walk::Pose2, ClosedLoopError> {
        let f = model.frame_id(n).ok_or(sim::SimError::UnknownName {
            what: "frame",
            name: n.into(),
        })?;
        let m = robot.frame_placement(f);
        Ok(walk::Pose2::new(
            m.trans.x,
            m.trans.y,
            m.rot[(1, 0)].atan2(m.rot[(0, 0)]),
        ))
    };
    let (left, right) = (sole("l_sole")?, sole("r_sole")?);
    let obstacle = obstacle_ahead(
        &cfg.obstacle,
        cfg.distance,
        left,
        right,
        cfg.walk.sole_length,
    );
    let plan = plan_step_over(&model, &cfg.walk, &cfg.step_over, &q0, &obstacle)?;
    let samples = plan.motion.walk_samples(&model);
    let ground = scene.ground.height;
    let mut sim = Simulator::new(&scene_with_obstacle(scene, &obstacle), seed)?;
    let target = obstacle_target(&sim, &obstacle, ground).ok_or(sim::SimError::UnknownName {
        what: "static box of the obstacle",
        name: "step-over obstacle".into(),
    })?;
    // The same robot, so the same initial posture: the obstacle does not move it.
    if let Some(r) = sim.robot.as_ref() {
        let d = (&r.q - &q0).amax();
        if d > 1e-9 {
            return Err(ClosedLoopError::Sim(sim::SimError::InvalidValue {
                key: "robot.contact_links".into(),
                message: format!(
                    "the leg contact links moved the robot's initial posture by {d:.3e}"
                ),
            }));
        }
    }
    let col = LegCollision::new(&model, &["RLEG_JOINT0", "LLEG_JOINT0"])?;
    let mut data = model::Data::new(&model);
    let mut rep = ObstacleReport {
        touched: false,
        first_touch: None,
        max_features_in_contact: 0,
        max_normal_force: 0.0,
        min_distance: f64::INFINITY,
        min_distance_link: String::new(),
        min_distance_time: 0.0,
        steps_checked: 0,
    };
    let period = cfg.walk.dt;
    let tcfg = TrajectoryConfig {
        walk: cfg.walk.clone(),
        stabilizer: cfg.stabilizer.clone(),
        duration: Some(samples.len() as f64 * period + cfg.settle.max(0.0)),
        pushes: Vec::new(),
        record: cfg.record,
    };
    let mut observe = |s: &Simulator| {
        let Some(r) = s.robot.as_ref() else {
            return;
        };
        rep.steps_checked += 1;
        let (n, f) = s.robot_contact_with_target(target);
        if n > 0 && !rep.touched {
            rep.touched = true;
            rep.first_touch = Some(s.time);
        }
        rep.max_features_in_contact = rep.max_features_in_contact.max(n);
        rep.max_normal_force = rep.max_normal_force.max(f);
        model::forward_kinematics(&model, &mut data, &r.q);
        let c = col.min_distance(&data, &obstacle, ground);
        if c.distance < rep.min_distance {
            rep.min_distance = c.distance;
            rep.min_distance_link = col.link_name(c.geometry).to_string();
            rep.min_distance_time = s.time;
        }
    };
    let run = run_trajectory(
        &mut sim,
        &PlannedTrajectory {
            samples: &samples,
            com_height: plan.motion.com_height,
        },
        &tcfg,
        &mut observe,
    )?;
    Ok(StepOverSimRun {
        plan,
        run,
        obstacle: rep,
        sim,
    })
}
