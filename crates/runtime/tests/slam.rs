//! The SLAM component (`slam`, issue 13 item 4): the simulated HRP-2 walks a few steps in
//! the furnished room, the component runs MonoSLAM on the wide-angle camera fed by the
//! camera motion through the robot's configurations (with a simulated random-walk error
//! standing in for the generator's prediction error), or by the generator's planned motion
//! itself (`motion = "planned"`), and its estimate is compared with
//! the rendered camera's true pose. Bad input (no robot state, NaN in the configuration)
//! gives counted lost frames, never a panic. Run in release: it renders ~150 frames.

use runtime::InProcess;
use runtime::component::{Component, Io};
use runtime::components::build_component;
use runtime::components::slam::{SlamComponent, SlamConfig};
use runtime::msg::RobotState;

fn table(s: &str) -> toml::Value {
    toml::Value::Table(toml::from_str(s).unwrap())
}

const FURNISHED: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../scenes/furnished_room.toml"
);

/// The simulated HRP-2 in the furnished room with its motion generator and a script
/// sending `steps` steps of 0.15 m from 0.5 s on.
fn walking_robot(steps: u32) -> InProcess {
    let mut s = InProcess::new("hrp2");
    let robot = format!("[backend]\nscene = {FURNISHED:?}\n");
    s.add(build_component("sim-robot", table(&robot)).unwrap())
        .unwrap();
    let mg = format!("[engine]\nscene = {FURNISHED:?}\n");
    s.add(build_component("motion-generator", table(&mg)).unwrap())
        .unwrap();
    let script = format!("start_s = 0.5\nsteps = {steps}\nstep_length = 0.15\n");
    s.add(build_component("footstep-script", table(&script)).unwrap())
        .unwrap();
    s
}

#[test]
fn slam_tracks_the_camera_of_a_short_simulated_walk() {
    let mut s = walking_robot(4);
    // Drift of the motion input: the measured plan-vs-truth error (2 mm, 1.5 mrad a frame).
    let slam = format!(
        "scene = {FURNISHED:?}\nodometry_drift_position = 0.002\n\
         odometry_drift_rotation = 0.0015\nevaluate_frames = 1000\npublish_landmarks = true\n"
    );
    s.add(build_component("slam", table(&slam)).unwrap())
        .unwrap();
    s.run_until(5_000_000_000, u64::MAX, |_| {}).unwrap();
    let summary = s.summary("slam").unwrap();
    let (fallen, base) = {
        let st = s.io("robot").unwrap().outbox.state.msg();
        (st.fallen, [st.q[0], st.q[1]])
    };
    let (camera, n_landmarks, features, position) = {
        let m = s.io("slam").unwrap().outbox.slam_pose.msg();
        (m.camera.clone(), m.landmarks.len(), m.features, m.position)
    };
    s.stop().unwrap();
    eprintln!("{summary}");
    assert!(!fallen, "the robot fell");
    // The robot walked: by 5 s the first steps of 0.15 m have moved the base (0.11 m).
    let sim = sim::Simulator::new(&sim::Scene::from_file(FURNISHED).unwrap(), 1).unwrap();
    let q0 = &sim.robot.as_ref().unwrap().q;
    let walked = (base[0] - q0[0]).hypot(base[1] - q0[1]);
    assert!(walked > 0.08, "walked {walked} m: {summary}");
    // 30 Hz over 5 s.
    let frames = summary["frames"].as_u64().unwrap();
    assert!((149..=151).contains(&frames), "{summary}");
    let tracked = summary["tracked_fraction"].as_f64().unwrap();
    assert!(tracked > 0.8, "tracked fraction {tracked}: {summary}");
    assert!(summary["features"].as_u64().unwrap() >= 10, "{summary}");
    let ate = summary["ate_m"].as_f64().unwrap();
    let odo = summary["motion_input_ate_m"].as_f64().unwrap();
    assert!(
        ate < 0.03,
        "ATE {ate} m (motion input alone {odo} m): {summary}"
    );
    assert_eq!(camera, "wide");
    assert_eq!(n_landmarks, features as usize);
    assert!(position.iter().all(|x| x.is_finite()));
}

/// The generator's planned motion as the filter's input (`motion = "planned"`, the paper's
/// setting): the motion generator publishes its planned configurations, the component
/// takes the camera increments through them; their error against the true motion is the
/// real prediction error (stabilizer, compliance), no simulated drift.
#[test]
fn slam_takes_the_generators_planned_motion() {
    let mut s = walking_robot(8);
    let slam = format!("scene = {FURNISHED:?}\nmotion = \"planned\"\nevaluate_frames = 1000\n");
    s.add(build_component("slam", table(&slam)).unwrap())
        .unwrap();
    s.run_until(9_000_000_000, u64::MAX, |_| {}).unwrap();
    let summary = s.summary("slam").unwrap();
    let planned = s
        .io("motion_generator")
        .unwrap()
        .outbox
        .planned_state
        .msg()
        .q
        .clone();
    let fallen = s.io("robot").unwrap().outbox.state.msg().fallen;
    s.stop().unwrap();
    eprintln!("{summary}");
    assert!(!fallen, "the robot fell");
    // The generator plans from its start on: a configuration of the model's size.
    assert_eq!(planned.len(), 7 + 30, "{planned:?}");
    let frames = summary["frames"].as_u64().unwrap();
    assert!((269..=271).contains(&frames), "{summary}");
    // Every capture after the first request (0.5 s) used a planned configuration.
    assert!(
        summary["planned_states"].as_u64().unwrap() >= frames - 25,
        "{summary}"
    );
    assert!(
        summary["lost"].get("bad_planned_state").is_none(),
        "{summary}"
    );
    // No landmark is known at start and none is initialised while the robot stands; the
    // first steps give little parallax, so the first ~3.5 s have fewer than 3 matches
    // (lost frames), every frame after is tracked (measured: 165 of 270).
    let tracked = summary["tracked_fraction"].as_f64().unwrap();
    assert!(tracked > 0.5, "tracked fraction {tracked}: {summary}");
    let ate = summary["ate_m"].as_f64().unwrap();
    let odo = summary["motion_input_ate_m"].as_f64().unwrap();
    // The planned motion is close to the truth here (no slip in the simulator), but not
    // equal: the stabilizer and the joints' compliance move the head off the plan.
    assert!(
        odo > 0.0 && odo < 0.02,
        "planned motion alone {odo} m: {summary}"
    );
    assert!(
        ate < 0.03,
        "ATE {ate} m (planned motion alone {odo} m): {summary}"
    );
}

fn small_config() -> SlamConfig {
    SlamConfig {
        scene: FURNISHED.into(),
        ..SlamConfig::default()
    }
}

#[test]
fn no_robot_state_and_nan_odometry_are_counted_lost_frames() {
    let mut c = SlamComponent::new(small_config()).unwrap();
    let mut io = Io::default();
    c.start(&mut io).unwrap();
    // No robot state at all: every capture is a lost frame with the reason.
    for t in 0..100u64 {
        io.now_ns = t * 1_000_000;
        c.tick(&mut io).unwrap();
    }
    let m = io.outbox.slam_pose.msg();
    assert!(!m.tracked);
    assert_eq!(m.reason, "no_robot_state");
    let sum = c.summary();
    assert_eq!(sum["lost"]["no_robot_state"], 3, "{sum}");

    // A valid state, then one with a NaN in q: the filter never sees it.
    let sim = sim::Simulator::new(&sim::Scene::from_file(FURNISHED).unwrap(), 1).unwrap();
    let q: Vec<f64> = sim.robot.as_ref().unwrap().q.iter().copied().collect();
    let mut st = RobotState {
        q: q.clone(),
        ..RobotState::default()
    };
    st.header.stamp_ns = 100_000_000;
    io.inbox.state.deliver(&st, 100_000_000);
    io.now_ns = 100_000_000;
    c.tick(&mut io).unwrap();
    assert!(io.outbox.slam_pose.msg().reason.is_empty());
    st.q[0] = f64::NAN;
    st.header.stamp_ns = 134_000_000;
    io.inbox.state.deliver(&st, 134_000_000);
    io.now_ns = 134_000_000;
    c.tick(&mut io).unwrap();
    let m = io.outbox.slam_pose.msg();
    assert!(!m.tracked);
    assert_eq!(m.reason, "bad_odometry");
    assert!(m.position.iter().all(|x| x.is_finite()));
    // A state of the wrong size.
    st.q.truncate(3);
    st.header.stamp_ns = 167_000_000;
    io.inbox.state.deliver(&st, 167_000_000);
    io.now_ns = 167_000_000;
    c.tick(&mut io).unwrap();
    assert_eq!(io.outbox.slam_pose.msg().reason, "bad_robot_state");
    let sum = c.summary();
    assert_eq!(sum["lost"]["bad_odometry"], 1, "{sum}");
    assert_eq!(sum["lost"]["bad_robot_state"], 1, "{sum}");
    assert_eq!(sum["evaluated_frames"], 0, "{sum}");
    assert_eq!(c.filter().feature_count(), 0);
}

#[test]
fn bad_configurations_are_clear_errors() {
    let e = build_component(
        "slam",
        table(&format!("scene = {FURNISHED:?}\ncamera = \"nope\"\n")),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("nope") && e.contains("wide"), "{e}");
    let e = build_component(
        "slam",
        table(&format!(
            "scene = {FURNISHED:?}\nodometry_drift_position = -1.0\n"
        )),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("odometry_drift_position"), "{e}");
    let e = build_component("slam", table("motion = \"teleport\"\n"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("teleport"), "{e}");
}

/// The occupied cells of a world model's 2-D walking map (its summary's `grid`), as world
/// cell indices.
fn occupied_cells(summary: &serde_json::Value) -> Vec<(i64, i64)> {
    let g = &summary["grid"];
    let (x0, y0, res) = (
        g["x0"].as_f64().unwrap(),
        g["y0"].as_f64().unwrap(),
        g["resolution"].as_f64().unwrap(),
    );
    let rows: Vec<&str> = g["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_str().unwrap())
        .collect();
    let h = rows.len();
    let mut out = Vec::new();
    for (jr, row) in rows.iter().enumerate() {
        let j = h - 1 - jr;
        for (i, c) in row.chars().enumerate() {
            if c == '#' {
                out.push((
                    ((x0 + (i as f64 + 0.5) * res) / res).floor() as i64,
                    ((y0 + (j as f64 + 0.5) * res) / res).floor() as i64,
                ));
            }
        }
    }
    out
}

/// The fraction of `a`'s cells with a cell of `b` at most one cell away.
fn agreement(a: &[(i64, i64)], b: &[(i64, i64)]) -> f64 {
    let set: std::collections::HashSet<_> = b.iter().copied().collect();
    let near = a
        .iter()
        .filter(|(i, j)| (-1..=1).any(|di| (-1..=1).any(|dj| set.contains(&(i + di, j + dj)))))
        .count();
    near as f64 / a.len().max(1) as f64
}

/// The world model on the SLAM pose (`pose_source = "slam"`, issue 13 item 4): the SLAM's
/// wide-camera pose through the fixed head transform to the left camera poses the stereo
/// range maps. On a short walk in the furnished room, its map agrees with the one posed by
/// the robot state (the simulator's truth): the occupied cells of the walking maps lie
/// within one cell of each other.
#[test]
fn a_world_model_on_the_slam_pose_maps_as_on_the_robot_state() {
    let mut s = walking_robot(6);
    let llvs = format!(
        "scene = {FURNISHED:?}\nimage_scale = 0.25\ndisparity_rate_hz = 5.0\n\
         max_disparity = 32\ncloud_stride = 2\ncloud_max_depth = 5.0\n"
    );
    s.add(build_component("llvs", table(&llvs)).unwrap())
        .unwrap();
    let slam = format!("scene = {FURNISHED:?}\nmotion = \"planned\"\nevaluate_frames = 1000\n");
    s.add(build_component("slam", table(&slam)).unwrap())
        .unwrap();
    for (name, source) in [("wm_state", "state"), ("wm_slam", "slam")] {
        let wm = format!(
            "name = {name:?}\nscene = {FURNISHED:?}\npose_source = {source:?}\nreserve_blocks = 512\n"
        );
        s.add(build_component("world-model", table(&wm)).unwrap())
            .unwrap();
    }
    s.run_until(7_000_000_000, u64::MAX, |_| {}).unwrap();
    let slam = s.summary("slam").unwrap();
    let a = s.summary("wm_state").unwrap();
    let b = s.summary("wm_slam").unwrap();
    let fallen = s.io("robot").unwrap().outbox.state.msg().fallen;
    s.stop().unwrap();
    eprintln!("slam {slam}");
    eprintln!("state: frames {} voxels {}", a["frames"], a["voxels"]);
    eprintln!(
        "slam: frames {} voxels {} skipped {}",
        b["frames"], b["voxels"], b["skipped_no_slam_pose"]
    );
    assert!(!fallen, "the robot fell");
    assert_eq!(b["pose_source"], "slam");
    // 5 Hz over 7 s: every range map found the SLAM pose of its capture.
    let (fa, fb) = (a["frames"].as_u64().unwrap(), b["frames"].as_u64().unwrap());
    assert!(fa >= 30, "{a}");
    assert!(fb + 1 >= fa, "state {fa} frames, slam {fb}: {b}");
    assert_eq!(b["skipped_no_slam_pose"], 0, "{b}");
    let occ = |v: &serde_json::Value| v["voxels"]["occupied"].as_f64().unwrap();
    assert!(occ(&a) > 100.0, "{a}");
    assert!(
        (occ(&a) - occ(&b)).abs() < 0.1 * occ(&a),
        "{} vs {}",
        occ(&a),
        occ(&b)
    );
    let (ca, cb) = (occupied_cells(&a), occupied_cells(&b));
    let (ab, ba) = (agreement(&ca, &cb), agreement(&cb, &ca));
    eprintln!(
        "walking map: {} / {} occupied cells, {ab:.3} / {ba:.3} within one cell",
        ca.len(),
        cb.len()
    );
    assert!(ca.len() > 20, "{a}");
    assert!(ab > 0.95 && ba > 0.95, "{ab} {ba}");
}
