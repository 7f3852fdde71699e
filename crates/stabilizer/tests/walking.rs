//! Walks of the pattern generator on the simulated HRP-2, with the stabilizer.

use std::path::PathBuf;

use sim::{Scene, Simulator};
use stabilizer::StabilizerParams;
use stabilizer::closed_loop::{ClosedLoopConfig, Summary, run};
use walk::{PlanSpec, StepSpec, WalkParams};

fn scene() -> Scene {
    Scene::from_file(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenes/empty_room.toml"))
        .expect("scene")
}

fn walk(plan: PlanSpec, stabilized: bool) -> Summary {
    let mut s = Simulator::new(&scene(), 0).expect("sim");
    let cfg = ClosedLoopConfig {
        plan,
        walk: WalkParams::default(),
        stabilizer: stabilized.then(StabilizerParams::default),
        duration: None,
        pushes: vec![],
        record: false,
    };
    let r = run(&mut s, &cfg).expect("run");
    eprintln!("{}", serde_json::to_string(&r.summary).unwrap_or_default());
    r.summary
}

fn check(s: &Summary) {
    assert!(!s.fell, "fell at {:?}", s.fall_time);
    assert!(s.final_waist_error < 0.05, "final waist error {} m", s.final_waist_error);
    assert!(s.max_foot_slip <= 0.01, "foot slip {} m", s.max_foot_slip);
    assert!(s.max_zmp_margin_violation <= 0.0, "ZMP outside by {} m", s.max_zmp_margin_violation);
}

#[test]
fn straight_ten_steps() {
    check(&walk(PlanSpec::straight(10, 0.2, 0.19), true));
}
