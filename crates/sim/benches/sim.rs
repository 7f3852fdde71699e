//! One simulation step of the HRP-2 model standing in half-sitting on the default scene:
//! 8 active contact points (the sole corners), ABA with implicit servos, sensors.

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

criterion_group!(benches, bench_step);
criterion_main!(benches);
