//! `scenarios/navigate.toml` end to end on one seeded room, in-process: the robot looks
//! around, maps the room from its own stereo disparity, plans, walks in segments, keeps
//! mapping and replanning, and stops at the goal; the referee (the nav monitor, which alone
//! reads the true room) finds it within 10 cm of the goal, never in contact, >= 5 cm from
//! every box and wall. Heavy (a ~2-minute simulated walk with rendering and SGM): run it
//! with `cargo test --release --workspace --test navigate_scenario`.

use std::path::Path;

use runtime::scenario::{Scenario, run_in_process};

fn component<'a>(s: &'a runtime::scenario::RunSummary, name: &str) -> &'a serde_json::Value {
    &s.components.iter().find(|(n, _)| n == name).unwrap().1
}

#[test]
fn the_robot_walks_through_a_room_it_does_not_know_to_the_goal() {
    let file =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/navigate.toml");
    let mut sc = Scenario::from_file(&file).unwrap();
    sc.seed = 1;
    let out = std::env::temp_dir().join(format!("wv-navigate-{}", std::process::id()));
    std::fs::create_dir_all(&out).unwrap();
    let s = run_in_process(&sc, Some(&out), |_| {}).unwrap();
    let mon = component(&s, "nav_monitor");
    let planner = component(&s, "planner");
    let wm = component(&s, "world_model");
    eprintln!("monitor: {mon:#}\nplanner: {planner}\nworld model: {wm}");
    assert!(out.join("room.toml").exists());
    assert!(wm["frames"].as_u64().unwrap() > 10, "{wm}");
    assert_eq!(planner["state"], "reached", "{planner}");
    let d = mon["distance_to_goal"].as_f64().unwrap();
    assert!(d <= 0.10, "{d} m from the goal");
    assert_eq!(mon["checks_in_contact"], 0);
    let c = mon["min_distance_to_obstacles"].as_f64().unwrap();
    assert!(c >= 0.05, "closest {c} m to {}", mon["closest_obstacle"]);
    assert!(!s.fallen);
    std::fs::remove_dir_all(&out).ok();
}
