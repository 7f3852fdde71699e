//! The robot component over the `sim` simulator: the HRP-2 stands under the motion
//! generator's commands, and keeps standing on the watchdog's hold when they stop.

use runtime::InProcess;
use runtime::components::build_component;

fn table(s: &str) -> toml::Value {
    toml::Value::Table(toml::from_str(s).unwrap())
}

const SCENE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenes/empty_room.toml");

#[test]
fn simulated_hrp2_keeps_standing_when_the_motion_generator_dies() {
    let robot_cfg = format!("[backend]\nscene = {SCENE:?}\n");
    let mut s = InProcess::new("hrp2");
    s.add(build_component("sim-robot", table(&robot_cfg)).unwrap())
        .unwrap();
    s.start().unwrap();
    let n = s
        .io("robot")
        .unwrap()
        .outbox
        .sensors
        .msg()
        .joint_position
        .len();
    assert!(n >= 30, "{n} actuated joints");
    // The real motion generator (walk + stabilizer), standing: no footsteps.
    let mg = format!("[engine]\nscene = {SCENE:?}\n");
    s.add(build_component("motion-generator", table(&mg)).unwrap())
        .unwrap();
    s.run_until(500_000_000, u64::MAX, |_| {}).unwrap();
    assert_eq!(s.summary("robot").unwrap()["mode"], "commanded");
    let z0 = s.io("robot").unwrap().outbox.state.msg().com[2];
    s.kill("motion_generator").unwrap();
    s.run_until(3_000_000_000, u64::MAX, |_| {}).unwrap();
    let r = s.summary("robot").unwrap();
    assert_eq!(r["mode"], "holding", "{r}");
    assert_eq!(r["watchdog_trips"], 1);
    let st = s.io("robot").unwrap().outbox.state.msg();
    assert!(!st.fallen);
    let z1 = st.com[2];
    assert!(z1 > 0.7, "CoM height {z1}");
    assert!((z1 - z0).abs() < 0.01, "CoM height moved {z0} -> {z1}");
    let f = s.io("robot").unwrap().outbox.sensors.msg();
    let fz = f.right_foot_wrench[2] + f.left_foot_wrench[2];
    assert!(fz.abs() > 300.0, "feet carry {fz} N");
}

#[test]
fn uncommanded_simulated_hrp2_holds_its_initial_posture() {
    let robot_cfg = format!("[backend]\nscene = {SCENE:?}\n");
    let mut s = InProcess::new("hrp2");
    s.add(build_component("sim-robot", table(&robot_cfg)).unwrap())
        .unwrap();
    s.start().unwrap();
    let q0 = s.io("robot").unwrap().outbox.state.msg().q.clone();
    s.run_until(1_500_000_000, u64::MAX, |_| {}).unwrap();
    assert_eq!(s.summary("robot").unwrap()["mode"], "waiting");
    let st = s.io("robot").unwrap().outbox.state.msg();
    assert!(!st.fallen);
    assert!(st.com[2] > 0.7, "CoM height {}", st.com[2]);
    let dj = q0[7..]
        .iter()
        .zip(&st.q[7..])
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(dj < 0.02, "joints moved {dj} rad without any command");
}
