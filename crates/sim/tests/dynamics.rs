//! Conservation laws of the integrator: a frictionless pendulum and a free-floating
//! HRP-2 (no gravity, no contact, servos off) over 10 s at the default 1 ms step.

use std::path::PathBuf;

use model::urdf::RootJoint;
use nalgebra::DVector;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use sim::scene::ServoGroup;
use sim::{Robot, Scene, Simulator};

const PENDULUM: &str = r#"<?xml version="1.0"?>
<robot name="pendulum">
  <link name="base"/>
  <joint name="hinge" type="revolute">
    <parent link="base"/>
    <child link="bob"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-10" upper="10" effort="1000" velocity="100"/>
  </joint>
  <link name="bob">
    <inertial>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
</robot>
"#;

fn no_servo() -> Vec<ServoGroup> {
    vec![ServoGroup {
        joints: String::new(),
        kp: 0.0,
        kd: 0.0,
    }]
}

#[test]
fn frictionless_pendulum_conserves_energy() {
    let dir = std::env::temp_dir().join(format!("sim-pendulum-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("pendulum.urdf");
    std::fs::write(&path, PENDULUM).unwrap();
    let mut robot = Robot::from_urdf(&path, RootJoint::Fixed, &no_servo()).expect("urdf");
    robot.q[0] = 1.0; // 57 degrees from the bottom
    let scene = Scene::from_toml_str("").unwrap();
    let mut s = Simulator::with_robot(&scene, Some(robot), 0).unwrap();
    let e0 = {
        let r = s.robot.as_mut().unwrap();
        r.kinetic_energy() + r.potential_energy()
    };
    let mut worst: f64 = 0.0;
    for _ in 0..10_000 {
        s.step();
        let r = s.robot.as_mut().unwrap();
        let e = r.kinetic_energy() + r.potential_energy();
        worst = worst.max((e - e0).abs());
    }
    // Symplectic Euler: the energy error stays bounded, O(h): 2 kg, 0.5 m, 1 ms.
    let scale = 2.0 * 9.81 * 0.5;
    assert!(
        worst / scale < 5e-3,
        "energy error {worst} J (of {scale} J)"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Largest relative energy error, linear and angular momentum drifts over 10 s at step dt.
fn free_floating(dt: f64) -> (f64, f64, f64) {
    let urdf = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../robots/hrp2/hrp2.urdf");
    let mut robot = Robot::from_urdf(&urdf, RootJoint::FreeFlyer, &no_servo()).expect("urdf");
    robot.q[2] = 10.0;
    let mut rng = SmallRng::seed_from_u64(7);
    let mut v = DVector::zeros(robot.model.nv);
    for k in 0..robot.model.nv {
        v[k] = rng.random_range(-0.5..0.5);
    }
    robot.v.copy_from(&v);
    let scene = Scene::from_toml_str(&format!(
        "gravity = [0.0, 0.0, 0.0]\n[simulation]\ndt = {dt}\n"
    ))
    .unwrap();
    let mut s = Simulator::with_robot(&scene, Some(robot), 0).unwrap();
    let measure = |s: &mut Simulator| {
        let r = s.robot.as_mut().unwrap();
        let e = r.kinetic_energy();
        let h = model::centroidal_momentum(&r.model, &mut r.data, &r.q, &r.v);
        (e, h.lin, h.ang)
    };
    let (e0, p0, l0) = measure(&mut s);
    let (mut de, mut dp, mut dl): (f64, f64, f64) = (0.0, 0.0, 0.0);
    let n = (10.0 / s.dt).round() as usize;
    for _ in 0..n {
        s.step();
        let (e, p, l) = measure(&mut s);
        de = de.max((e - e0).abs() / e0);
        dp = dp.max((p - p0).norm() / p0.norm());
        dl = dl.max((l - l0).norm() / l0.norm());
    }
    eprintln!(
        "free-floating, dt {dt}: relative errors: energy {de:.2e}, linear momentum {dp:.2e}, angular momentum {dl:.2e}"
    );
    (de, dp, dl)
}

/// Energy and momentum are conserved to the first-order accuracy of semi-implicit Euler:
/// within 1 % (energy), 0.5 % (linear momentum), 1 % (angular momentum about the CoM)
/// over 10 s at 1 ms with joint rates up to 0.5 rad/s, and the drifts halve with the step.
#[test]
fn free_floating_hrp2_conserves_energy_and_momentum() {
    let (e1, p1, l1) = free_floating(1e-3);
    assert!(e1 < 1e-2, "relative energy error {e1}");
    assert!(p1 < 5e-3, "linear momentum drift {p1}");
    assert!(l1 < 1e-2, "angular momentum drift {l1}");
    let (e2, p2, l2) = free_floating(5e-4);
    for (name, a, b) in [
        ("energy", e1, e2),
        ("linear momentum", p1, p2),
        ("angular momentum", l1, l2),
    ] {
        let ratio = a / b;
        assert!(
            (1.6..2.5).contains(&ratio),
            "{name}: halving the step divides the drift by {ratio}, not ~2"
        );
    }
}
