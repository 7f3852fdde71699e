//! The HRP-2 model stands in half-sitting under its servos on the default scene.

use std::path::PathBuf;

use sim::{Scene, Simulator};

fn scene_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenes/empty_room.toml")
}

fn sole_positions(s: &Simulator) -> [nalgebra::Vector3<f64>; 2] {
    let r = s.robot.as_ref().unwrap();
    let fr = r.model.frame_id("r_sole").unwrap();
    let fl = r.model.frame_id("l_sole").unwrap();
    [r.frame_placement(fr).trans, r.frame_placement(fl).trans]
}

#[test]
fn hrp2_stands_in_half_sitting() {
    let scene = Scene::from_file(scene_path()).expect("scene");
    let mut s = Simulator::new(&scene, 0).expect("sim");
    let seconds: f64 = std::env::var("STAND_SECONDS")
        .ok()
        .and_then(|x| x.parse().ok())
        .unwrap_or(30.0);
    // Settle 0.5 s, then measure drift over the rest.
    for _ in 0..500 {
        s.step();
    }
    let com0 = s.robot.as_mut().unwrap().com();
    s.robot.as_mut().unwrap().begin_step();
    let soles0 = sole_positions(&s);
    let t0 = std::time::Instant::now();
    let n = (seconds / s.dt) as usize;
    for _ in 0..n {
        s.step();
    }
    let el = t0.elapsed();
    let r = s.robot.as_mut().unwrap();
    let com1 = r.com();
    r.begin_step();
    let soles1 = sole_positions(&s);
    let drift = (com1 - com0).norm();
    let slip = [
        (soles1[0] - soles0[0]).xy().norm(),
        (soles1[1] - soles0[1]).xy().norm(),
    ];
    eprintln!(
        "stand {seconds} s in {el:?}: com {com1:?} drift {drift:.2e} m, sole slip {slip:?}, contacts {}",
        s.active_robot_contacts()
    );
    assert!(com1.z > 0.7, "fell: com z {}", com1.z);
    assert!(drift <= 5e-3, "CoM drift {drift} m");
    assert!(slip[0] <= 1e-3 && slip[1] <= 1e-3, "feet slip {slip:?} m");
}
