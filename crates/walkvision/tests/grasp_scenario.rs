//! `walkvision run scenarios/grasp_ball.toml --seed 1` end to end through the binary: the
//! robot walks its 12 steps with the grasp motion generator (walk through the stack of
//! tasks, grasp controllers, ball tracker on the LLVS's detections) and does not fall; the
//! gripper tasks are inserted; every task switch changes the joint velocities less than the
//! plain walk's largest change between two ticks; capture to command stays within 40 ms;
//! the MCAP, summary.json (with its `grasp` section) and the four plots are written. (The
//! grasp itself, >= 18 of 20 seeds held, is not reached yet: see README.) About a minute
//! and a half with the test profile: `cargo test --workspace --test grasp_scenario`.

use std::path::Path;
use std::process::Command;

#[test]
fn the_grasp_scenario_runs_end_to_end_through_the_cli() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let out = std::env::temp_dir().join(format!("wv-grasp-scenario-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let run = Command::new(env!("CARGO_BIN_EXE_walkvision"))
        .current_dir(&root)
        .args([
            "run",
            "scenarios/grasp_ball.toml",
            "--seed",
            "1",
            "--quiet",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    eprintln!("{stdout}\n{}", String::from_utf8_lossy(&run.stderr));
    assert!(run.status.success(), "walkvision run failed");
    assert!(
        stdout.contains("grasp: grasped"),
        "no grasp lines in:\n{stdout}"
    );
    for f in [
        "grasp_ball.mcap",
        "summary.json",
        "pendulum.toml",
        "grasp_task_errors.svg",
        "grasp_switches.svg",
        "grasp_ball.svg",
        "grasp_image_track.svg",
    ] {
        let p = out.join(f);
        let n = std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0);
        assert!(n > 500, "{} missing or empty ({n} bytes)", p.display());
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let g = &v["grasp"];
    eprintln!("{}", serde_json::to_string_pretty(g).unwrap());
    assert_eq!(g["fell"], false, "the robot fell");
    assert_eq!(
        g["gripper_tasks_inserted"], true,
        "the gripper tasks never went in"
    );
    let plain = g["plain_walk_jump"].as_f64().unwrap();
    let switches = g["switches"].as_array().unwrap();
    assert!(switches.len() >= 3, "{} switches", switches.len());
    for s in switches {
        let c = s["largest_change"].as_f64().unwrap();
        assert!(c < plain, "switch {s}: {c} rad/s, plain walk {plain}");
    }
    assert_eq!(g["every_switch_below_plain_walk"], true);
    let lat = g["latency_s"]["max"].as_f64().unwrap();
    assert!(lat <= 0.040 + 1e-9, "capture to command {lat} s");
    assert!(
        g["latency_s"]["n"].as_u64().unwrap() > 300,
        "{}",
        g["latency_s"]
    );
    assert!(g["failure_causes"].is_array());
    let _ = std::fs::remove_dir_all(&out);
}
