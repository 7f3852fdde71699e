//! One simulation step of the HRP-2 model standing in half-sitting on the default scene:
//! 8 active contact points (the sole corners), ABA with implicit servos, sensors; and the
//! same with robot self-collision on.

use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use sim::{Scene, Simulator};

fn bench_step(c: &mut Criterion) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenes/empty_room.toml");
    let scene = Scene::from_file(path).expect("scene");
    let mut s = Simulator::new(&scene, 0).expect("sim");
    for _ in 0..500 {
        s.step();
    }
    assert_eq!(
        s.active_robot_contacts(),
        8,
        "expected 8 active contact points"
    );
    c.bench_function("sim_step_hrp2_8_contacts", |b| b.iter(|| s.step()));
}

/// The same with robot self-collision on (thighs, shins, feet; no self-contact while
/// standing, so this is the cost of the pair tests).
fn bench_step_self_collision(c: &mut Criterion) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenes/empty_room.toml");
    let mut scene = Scene::from_file(path).expect("scene");
    scene.robot.as_mut().expect("robot").self_collision = true;
    let mut s = Simulator::new(&scene, 0).expect("sim");
    for _ in 0..500 {
        s.step();
    }
    assert_eq!(s.self_contact().0, 0, "no self-contact while standing");
    c.bench_function("sim_step_hrp2_8_contacts_self_collision", |b| {
        b.iter(|| s.step())
    });
}

criterion_group!(benches, bench_step, bench_step_self_collision);
criterion_main!(benches);
