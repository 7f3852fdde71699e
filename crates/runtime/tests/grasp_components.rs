//! The grasp components (`grasp-motion`, `grasp-referee`) and the grasp scenario's
//! plumbing: bad input gets an error naming the culprit, and a run is deterministic (the
//! same seed gives the same log, bit for bit). The closed loop itself is tested end to end
//! through the CLI (`crates/walkvision/tests/grasp_scenario.rs`).

use std::path::{Path, PathBuf};

use runtime::components::build_component;
use runtime::msg::{BallDetection, Message, RobotState};
use runtime::scenario::{Scenario, run_in_process};
use runtime::{Component, Io};

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

fn scenario() -> Scenario {
    Scenario::from_file(&PathBuf::from(ROOT).join("scenarios/grasp_ball.toml")).unwrap()
}

fn motion_config(sc: &Scenario) -> toml::Value {
    let i = sc
        .components
        .iter()
        .position(|c| c.kind == "grasp-motion")
        .unwrap();
    sc.component_config(i)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wv-grasp-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The error of a configuration that must be refused.
fn err(r: runtime::Result<Box<dyn runtime::Task>>) -> String {
    match r {
        Ok(_) => panic!("the bad configuration was accepted"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn a_bad_grasp_table_is_an_error_naming_the_key() {
    let sc = scenario();
    let mut cfg = motion_config(&sc);
    cfg["grasp"]["approach"]["standoff"] = toml::Value::Float(-0.1);
    let e = err(build_component("grasp-motion", cfg));
    assert!(
        e.contains("[grasp]") && e.contains("standoff"),
        "error does not name the key: {e}"
    );
    let mut cfg = motion_config(&sc);
    cfg["grasp"]["close"]
        .as_table_mut()
        .unwrap()
        .insert("squeeze_hard".into(), toml::Value::Boolean(true));
    let e = err(build_component("grasp-motion", cfg));
    assert!(
        e.contains("[grasp]") && e.contains("squeeze_hard"),
        "error does not name the unknown key: {e}"
    );
    let mut cfg = motion_config(&sc);
    cfg.as_table_mut().unwrap().remove("straight");
    let e = err(build_component("grasp-motion", cfg));
    assert!(e.contains("plan") && e.contains("straight"), "{e}");
}

#[test]
fn a_nan_in_the_ball_message_is_an_error_naming_the_field() {
    let nan_ball = BallDetection {
        found: true,
        position: [f64::NAN, 0.0, 1.0],
        covariance: [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4],
        ..BallDetection::default()
    };
    // The transport rejects it ...
    let e = nan_ball.check_body("ball").unwrap_err().to_string();
    assert!(e.contains("ball") && e.contains("position"), "{e}");
    // ... and so does the component handed it directly.
    let sc = scenario();
    let cfg: runtime::components::grasp_motion::GraspMotionConfig =
        motion_config(&sc).try_into().unwrap();
    let scene = sim::Scene::from_file(Path::new(&cfg.scene)).unwrap();
    let q0 = sim::Simulator::new(&scene, 0)
        .unwrap()
        .robot
        .unwrap()
        .q
        .as_slice()
        .to_vec();
    let mut m = runtime::components::grasp_motion::GraspMotion::new(cfg).unwrap();
    let mut io = Io::default();
    m.start(&mut io).unwrap();
    let state = RobotState {
        q: q0,
        ..RobotState::default()
    };
    io.inbox.state.deliver(&state, 0);
    // A good tick first (no ball yet), then the bad message.
    m.tick(&mut io).unwrap();
    assert!(io.outbox.joint_command.is_fresh());
    io.now_ns = 5_000_000;
    io.inbox.state.deliver(&state, 5_000_000);
    io.inbox.ball.deliver(&nan_ball, 5_000_000);
    let e = m.tick(&mut io).unwrap_err().to_string();
    assert!(e.contains("ball") && e.contains("position"), "{e}");
}

#[test]
fn a_bad_referee_or_pendulum_is_an_error_naming_it() {
    let sc = scenario();
    let i = sc
        .components
        .iter()
        .position(|c| c.kind == "grasp-referee")
        .unwrap();
    let mut cfg = sc.component_config(i);
    cfg["object"] = toml::Value::String("cube".into());
    let e = err(build_component("grasp-referee", cfg));
    assert!(e.contains("cube"), "{e}");
    let mut bad = sc.clone();
    bad.pendulum.as_mut().unwrap().object = "cube".into();
    let e = bad
        .with_generated_room(&tmp("pendulum"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("[pendulum]") && e.contains("cube"), "{e}");
}

/// The same seed gives the same run bit for bit (the MCAP log of every topic, the
/// components' summaries), on a short stretch: the tracking and the gaze's insertion.
#[test]
fn a_grasp_run_is_deterministic() {
    let mut sc = scenario();
    sc.duration_s = 0.3;
    sc.seed = 3;
    let run = |name: &str| {
        let dir = tmp(name);
        let s = run_in_process(&sc, Some(&dir), |_| {}).unwrap();
        let log = std::fs::read(s.mcap.as_ref().unwrap()).unwrap();
        let comps: Vec<(String, serde_json::Value)> = s
            .components
            .into_iter()
            .map(|(n, mut v)| {
                // Wall-clock timings differ between runs.
                if let Some(o) = v.as_object_mut() {
                    o.remove("render_ms");
                    o.remove("process_ms");
                }
                (n, v)
            })
            .collect();
        let scene = std::fs::read(dir.join("pendulum.toml")).unwrap();
        (log, comps, scene)
    };
    let a = run("det-a");
    let b = run("det-b");
    assert!(a.0.len() > 1000, "log of {} bytes", a.0.len());
    assert!(a.0 == b.0, "the MCAP logs differ");
    assert_eq!(a.1, b.1);
    assert_eq!(a.2, b.2);
    let statuses =
        a.1.iter()
            .find(|(n, _)| n == "grasp_referee")
            .map(|(_, v)| v["statuses"].as_u64().unwrap())
            .unwrap();
    assert!(statuses >= 59, "{statuses} grasp statuses in 0.3 s");
}
