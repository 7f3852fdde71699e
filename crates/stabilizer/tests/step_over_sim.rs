//! The paper's three obstacles (Stasse et al. 2008, sec. 4: 10 x 5, 15 x 5 and 10 x 10 cm,
//! width x height) stepped over on the simulated HRP-2 with the stabilizer: the robot does
//! not fall, no contact feature of the robot ever touches the box (zero contact force from
//! it), the exact distance between the legs' collision geometry at the simulated
//! configuration and the real box stays positive (>= 1 cm) at every 1 ms step, the feet do
//! not slip, the true centre of pressure stays in the support polygon and the F/T-measured
//! ZMP within 2.5 mm of it (its measured error bound) and the waist ends where it was
//! planned.

use std::path::PathBuf;

use sim::{Scene, Simulator};
use stabilizer::StabilizerParams;
use stabilizer::step_over::{
    StepOverSimConfig, StepOverSimRun, run_step_over, scene_with_obstacle,
};
use walk::WalkParams;
use walk::step_over::{Obstacle, ObstacleSize, StepOverParams};

fn scene() -> Scene {
    Scene::from_file(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenes/empty_room.toml"))
        .expect("scene")
}

fn cfg(width: f64, height: f64, stabilized: bool) -> StepOverSimConfig {
    StepOverSimConfig {
        obstacle: ObstacleSize {
            width,
            height,
            length: 0.6,
            margin: 0.03,
        },
        distance: 0.5,
        step_over: StepOverParams::default(),
        walk: WalkParams::default(),
        stabilizer: stabilized.then(StabilizerParams::default),
        settle: 1.0,
        record: true,
    }
}

fn run(width: f64, height: f64) -> StepOverSimRun {
    run_with(cfg(width, height, true))
}

fn run_with(c: StepOverSimConfig) -> StepOverSimRun {
    let (width, height) = (c.obstacle.width, c.obstacle.height);
    let r = run_step_over(&scene(), 0, &c).expect("step-over run");
    eprintln!(
        "{width} x {height}: {}\nobstacle: {}",
        serde_json::to_string(&r.run.summary).unwrap_or_default(),
        serde_json::to_string(&r.obstacle).unwrap_or_default()
    );
    r
}

/// Largest distance (m) between the F/T ZMP and the true centre of pressure over the ticks
/// where each foot is either unloaded or carries more than 30 N.
fn ft_error(r: &StepOverSimRun) -> f64 {
    r.run
        .contacts
        .iter()
        .filter(|c| c.zmp_ft.x.is_finite() && c.cop.x.is_finite())
        .filter(|c| {
            let (fr, fl) = (c.right_force.z, c.left_force.z);
            (fr == 0.0 || fr > 30.0) && (fl == 0.0 || fl > 30.0)
        })
        .map(|c| (c.zmp_ft - c.cop).norm())
        .fold(0.0, f64::max)
}

fn check(r: &StepOverSimRun) {
    let s = &r.run.summary;
    let o = &r.obstacle;
    assert!(!s.fell, "fell at {:?}", s.fall_time);
    assert!(
        !o.touched && o.max_normal_force == 0.0,
        "touched the obstacle at {:?}: {} features, {} N",
        o.first_touch,
        o.max_features_in_contact,
        o.max_normal_force
    );
    assert!(
        o.min_distance >= 0.01,
        "legs {} m from the obstacle ({} at {} s)",
        o.min_distance,
        o.min_distance_link,
        o.min_distance_time
    );
    // every simulation step of the motion and the settling was checked
    let expected = (s.duration / 0.001).round() as usize;
    assert!(
        o.steps_checked + 1 >= expected,
        "{} steps checked",
        o.steps_checked
    );
    assert!(s.max_foot_slip <= 0.01, "foot slip {} m", s.max_foot_slip);
    // The true centre of pressure (contact forces) is inside by construction: the contact
    // points lie in the sole rectangles the polygon is made of.
    assert!(
        s.max_cop_margin_violation <= 5e-4,
        "true CoP outside by {} m",
        s.max_cop_margin_violation
    );
    // The F/T ZMP may leave it by its measurement error, which is bounded here: at most
    // 2.5 mm from the true CoP whenever each foot is either unloaded or carries > 30 N
    // (measured 1.83-1.89 mm stabilized, 2.24 mm open loop, at the weight transfers; the
    // F/T noise alone is 0.2 mm std at full load, 1.7 mm std on a foot carrying 30 N).
    // Regression: the raw readings, the swing foot's weight and inertia summed in on a
    // lever of a step, left the polygon by 8.9 / 9.3 / 11.4 mm (10x5 / 15x5 / 10x10, at
    // the leading foot's heel strike) and were up to 22 mm from the true CoP at the
    // trailing foot's lift-off (1.2 kg lifted at ~35 m/s^2).
    let e = ft_error(r);
    eprintln!(
        "F/T ZMP - true CoP: max {:.2} mm; outside the polygon: F/T {:.2} mm, true CoP {:.2} mm",
        e * 1e3,
        s.max_zmp_margin_violation * 1e3,
        s.max_cop_margin_violation * 1e3
    );
    assert!(e <= 0.0025, "F/T ZMP {e} m from the true CoP");
    assert!(
        s.max_zmp_margin_violation <= 0.0025,
        "ZMP outside by {} m",
        s.max_zmp_margin_violation
    );
    assert!(
        s.final_waist_error < 0.05,
        "final waist error {} m",
        s.final_waist_error
    );
}

#[test]
fn steps_over_10x5_in_the_simulator() {
    check(&run(0.10, 0.05));
}

#[test]
fn steps_over_15x5_in_the_simulator() {
    check(&run(0.15, 0.05));
}

#[test]
fn steps_over_10x10_in_the_simulator() {
    check(&run(0.10, 0.10));
}

/// Beyond the paper: the widest obstacle the planner crosses at 5 cm height with the swing
/// torques within the effort limits (20 cm needed 1.5 times them).
#[test]
fn steps_over_16x5_in_the_simulator() {
    check(&run(0.16, 0.05));
}

/// Beyond the paper: the highest obstacle crossed at 10 cm width (trailing toe 3 cm before
/// the enlarged box, scenarios/step_over_10x11.toml).
#[test]
fn steps_over_10x11_in_the_simulator() {
    let mut c = cfg(0.10, 0.11, true);
    c.step_over.approach_gap = 0.03;
    check(&run_with(c));
}

/// Open loop (no stabilizer) the paper's highest obstacle is crossed too on the simulator
/// (its floor is flat and its robot is the planner's model).
#[test]
fn steps_over_10x10_open_loop() {
    let r = run_with(cfg(0.10, 0.10, false));
    assert!(!r.run.summary.stabilizer);
    check(&r);
}

/// The measurement can fail: a box whose top is 5 mm above the right sole (its bottom
/// below the floor) is touched by the sole's corners, and the contact query reports them
/// with their force; the exact distance of the legs to it is zero.
#[test]
fn a_box_under_the_foot_is_touched_and_measured() {
    let sc = scene();
    let probe = Simulator::new(&sc, 0).expect("sim");
    let robot = probe.robot.as_ref().expect("robot");
    let model = robot.model.clone();
    let f = model.frame_id("r_sole").expect("r_sole");
    let m = robot.frame_placement(f);
    let o = Obstacle {
        x: m.trans.x,
        y: m.trans.y,
        yaw: 0.0,
        width: 0.3,
        height: 0.1,
        length: 0.2,
        margin: 0.0,
    };
    let mut with_box = scene_with_obstacle(&sc, &o);
    with_box.boxes[0].position[2] = m.trans.z + 0.005 - 0.5 * o.height;
    let mut s = Simulator::new(&with_box, 0).expect("sim");
    s.step();
    let (n, force) = s.robot_contact_with_target(1);
    assert!(n >= 4 && force > 100.0, "{n} features, {force} N");
    // an unknown target reports no contact
    assert_eq!(s.robot_contact_with_target(99), (0, 0.0));
    let col =
        walk::step_over::LegCollision::new(&model, &["RLEG_JOINT0", "LLEG_JOINT0"]).expect("legs");
    let mut data = model::Data::new(&model);
    model::forward_kinematics(&model, &mut data, &s.robot.as_ref().expect("robot").q);
    let c = col.min_distance(&data, &o, m.trans.z + 0.005 - o.height);
    assert_eq!(c.distance, 0.0, "legs {} m from the box", c.distance);
}

/// The surface samples feel an obstacle's edge against the middle of a shin, which the
/// corners and rims alone miss: a static box whose lower near edge is 4 mm inside the front
/// of the right shin, halfway between its rims.
#[test]
fn a_box_edge_against_the_shin_is_felt_with_surface_samples() {
    let sc = scene();
    let probe = Simulator::new(&sc, 0).expect("sim");
    let robot = probe.robot.as_ref().expect("robot");
    let model = robot.model.clone();
    let g = model
        .geometries
        .iter()
        .find(|g| g.role == model::GeometryRole::Collision && g.link == "RLEG_LINK3")
        .expect("shin geometry");
    let m = robot.data.omi[g.parent_joint].mul(&g.placement);
    let axis = m.rot * nalgebra::Vector3::z();
    let forward = axis.cross(&nalgebra::Vector3::y()).normalize();
    let forward = if forward.x < 0.0 { -forward } else { forward };
    let front = m.trans + forward * 0.05;
    let o = Obstacle {
        x: front.x - 0.004 + 0.05,
        y: front.y,
        yaw: 0.0,
        width: 0.1,
        height: 0.1,
        length: 0.02,
        margin: 0.0,
    };
    let place = |s: &mut Scene| s.boxes[0].position[2] = front.z + 0.05;
    let mut with = scene_with_obstacle(&sc, &o);
    place(&mut with);
    let mut without = with.clone();
    if let Some(r) = without.robot.as_mut() {
        r.surface_sample_spacing = 0.0;
    }
    let mut a = Simulator::new(&with, 0).expect("sim");
    let mut b = Simulator::new(&without, 0).expect("sim");
    a.step();
    b.step();
    let (na, fa) = a.robot_contact_with_target(1);
    let (nb, _) = b.robot_contact_with_target(1);
    assert!(na >= 1 && fa > 0.0, "with samples: {na} features, {fa} N");
    assert_eq!(nb, 0, "corners and rims alone");
}
