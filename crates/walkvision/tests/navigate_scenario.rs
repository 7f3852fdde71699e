//! `scenarios/navigate.toml` end to end on one seeded room, in-process: the robot looks
//! around, maps the room from its own stereo disparity, plans, walks in segments, keeps
//! mapping and replanning, and stops at the goal; the referee (the nav monitor, which alone
//! reads the true room) finds it within 10 cm of the goal, never in contact, >= 5 cm from
//! every box and wall. Heavy (a ~2-minute simulated walk with rendering and SGM): run it
//! with `cargo test --workspace --test navigate_scenario` (the test profile optimises);
//! `NAVIGATE_SEED=N` runs room N instead of room 1.

use std::path::Path;

use runtime::scenario::{Scenario, run_in_process};

fn component<'a>(s: &'a runtime::scenario::RunSummary, name: &str) -> &'a serde_json::Value {
    &s.components.iter().find(|(n, _)| n == name).unwrap().1
}

#[test]
fn the_robot_walks_through_a_room_it_does_not_know_to_the_goal() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/navigate.toml");
    let mut sc = Scenario::from_file(&file).unwrap();
    // One seed (1 by default; NAVIGATE_SEED=N picks another room).
    sc.seed = std::env::var("NAVIGATE_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    // NAVIGATE_DURATION=S ends the run after S simulated seconds (to look at the map the
    // planner started from).
    if let Some(d) = std::env::var("NAVIGATE_DURATION")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        sc.duration_s = d;
    }
    // NAVIGATE_DUMP=DIR keeps the room (DIR/room.toml) and the whole run summary
    // (DIR/summary.json: the maps, the paths) to look at; otherwise the room goes to a temp
    // dir. No output directory for the run: no MCAP log (it would be ~0.7 GB).
    let dump = std::env::var_os("NAVIGATE_DUMP").map(std::path::PathBuf::from);
    if let Some(dir) = &dump {
        std::fs::create_dir_all(dir).unwrap();
        sc = sc.with_generated_room(dir).unwrap();
    }
    let s = run_in_process(&sc, None, |_| {}).unwrap();
    if let Some(dir) = &dump {
        std::fs::write(dir.join("summary.json"), serde_json::to_string(&s).unwrap()).unwrap();
    }
    let mon = component(&s, "nav_monitor");
    let planner = component(&s, "planner");
    let wm = component(&s, "world_model");
    let brief = |v: &serde_json::Value| {
        let mut v = v.clone();
        if let Some(o) = v.as_object_mut() {
            o.remove("path");
            o.remove("grid");
        }
        v
    };
    eprintln!(
        "monitor: {}\nplanner: {}\nworld model: {}",
        brief(mon),
        brief(planner),
        brief(wm)
    );
    assert!(wm["frames"].as_u64().unwrap() > 10, "{}", brief(wm));
    assert_eq!(planner["state"], "reached", "{}", brief(planner));
    let d = mon["distance_to_goal"].as_f64().unwrap();
    assert!(d <= 0.10, "{d} m from the goal");
    assert_eq!(mon["checks_in_contact"], 0);
    let c = mon["min_distance_to_obstacles"].as_f64().unwrap();
    assert!(c >= 0.05, "closest {c} m to {}", mon["closest_obstacle"]);
    assert!(!s.fallen);
}
