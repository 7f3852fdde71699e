//! Same scene, same seed: bit-identical states and sensor readings.

use std::path::PathBuf;

use sim::{Scene, Simulator};

fn run(seed: u64) -> (Vec<u64>, Vec<u64>) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenes/empty_room.toml");
    let mut scene = Scene::from_file(path).unwrap();
    scene.objects.push(
        Scene::from_toml_str(
            "[[object]]\nshape = { type = \"box\", size = [0.2, 0.2, 0.2] }\nmass = 1.0\nposition = [1.0, 0.0, 0.5]\nangular_velocity = [1.0, 2.0, 0.5]\n",
        )
        .unwrap()
        .objects[0]
            .clone(),
    );
    let mut s = Simulator::new(&scene, seed).unwrap();
    let mut state = Vec::new();
    let mut sensors = Vec::new();
    for _ in 0..1500 {
        s.step();
        let r = s.robot.as_ref().unwrap();
        state.extend(r.q.iter().map(|x| x.to_bits()));
        state.extend(s.objects[0].position.iter().map(|x| x.to_bits()));
        sensors.extend(s.readings.encoders.iter().map(|x| x.to_bits()));
        sensors.extend(s.readings.ft[0].force.iter().map(|x| x.to_bits()));
        sensors.extend(s.readings.imu.accel.iter().map(|x| x.to_bits()));
    }
    (state, sensors)
}

#[test]
fn same_scene_and_seed_give_bit_identical_output() {
    let a = run(3);
    let b = run(3);
    assert!(a.0 == b.0, "states differ");
    assert!(a.1 == b.1, "sensor readings differ");
    let c = run(4);
    assert!(a.0 == c.0, "the noise seed must not change the physics");
    assert!(a.1 != c.1, "another seed must give other noise");
}
