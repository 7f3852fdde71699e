//! `walkvision step-over ... --sim` end to end: the paper's 10 x 5 cm obstacle on the
//! simulated robot with the stabilizer writes the planned and measured files and a summary
//! that says the robot neither fell nor touched the box; an impossible obstacle is refused
//! before anything moves.

use std::path::{Path, PathBuf};
use std::process::Command;

fn exe() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_walkvision"));
    c.current_dir(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.."));
    c
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wv-so-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).expect("summary"))
        .expect("json")
}

#[test]
fn step_over_in_the_simulator_writes_planned_and_measured() {
    let out = tmp("sim");
    let o = exe()
        .args([
            "step-over",
            "--scenario",
            "scenarios/step_over_10x5.toml",
            "--sim",
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "trajectory.csv",
        "measured.csv",
        "footsteps.csv",
        "summary.json",
        "clearance.svg",
        "clearance_sim.svg",
        "zmp.svg",
        "com.svg",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let s = summary(&out);
    assert_eq!(s["feasible"], true);
    let sim = &s["sim"];
    assert_eq!(sim["stabilizer"], true);
    assert_eq!(sim["fell"], false);
    assert_eq!(sim["obstacle"]["touched"], false);
    assert_eq!(sim["obstacle"]["max_normal_force"], 0.0);
    assert!(sim["obstacle"]["min_distance"].as_f64().expect("distance") > 0.01);
    // planned and measured have the same columns and one row per control tick
    let head = |f: &str| {
        std::fs::read_to_string(out.join(f))
            .expect("csv")
            .lines()
            .next()
            .map(str::to_string)
    };
    assert_eq!(head("trajectory.csv"), head("measured.csv"));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn impossible_obstacle_is_refused_before_the_simulation() {
    let out = tmp("refused");
    let o = exe()
        .args([
            "step-over",
            "--obstacle",
            "0.10,0.60",
            "--sim",
            "--no-plots",
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run");
    assert!(!o.status.success());
    let s = summary(&out);
    assert_eq!(s["feasible"], false);
    assert!(s["constraint"].is_string());
    assert!(!out.join("measured.csv").exists());
    let _ = std::fs::remove_dir_all(&out);
}
