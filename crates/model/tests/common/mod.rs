//! Shared helpers of the model crate's integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

use model::{Model, RootJoint};
use nalgebra::DVector;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

/// Workspace root.
pub fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The HRP-2-class model with its armature (when `armature` is true).
pub fn hrp2(armature: bool) -> Model {
    let dir = workspace().join("robots/hrp2");
    let mut m = Model::from_urdf_file(dir.join("hrp2.urdf"), RootJoint::FreeFlyer).unwrap();
    if armature {
        let a = model::posture::Armature::from_file(dir.join("armature.toml")).unwrap();
        a.apply(&mut m).unwrap();
    }
    m
}

/// A test fixture URDF.
pub fn fixture(name: &str) -> Model {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name);
    Model::from_urdf_file(p, RootJoint::FreeFlyer).unwrap()
}

/// All models the property tests run on.
pub fn all_models() -> Vec<(&'static str, Model)> {
    vec![
        ("hrp2", hrp2(true)),
        ("humanoid_b", fixture("humanoid_b.urdf")),
        ("humanoid_c", fixture("humanoid_c.urdf")),
    ]
}

/// A random configuration (joints uniform within their limits, or [-pi, pi] when
/// unbounded; base at a random pose) and random velocity/acceleration.
pub fn random_state(model: &Model, seed: u64) -> (DVector<f64>, DVector<f64>, DVector<f64>) {
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut q = model.neutral();
    for j in 1..model.njoints {
        let iq = model.idx_q[j];
        match model.kinds[j] {
            model::JointKind::FreeFlyer => {
                for k in 0..3 {
                    q[iq + k] = rng.random_range(-1.0..1.0);
                }
                let quat = nalgebra::UnitQuaternion::from_euler_angles(
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-1.5..1.5),
                    rng.random_range(-3.0..3.0),
                );
                q[iq + 3] = quat.w;
                q[iq + 4] = quat.i;
                q[iq + 5] = quat.j;
                q[iq + 6] = quat.k;
            }
            _ => {
                let lo = model.lower_position_limit[iq].max(-std::f64::consts::PI);
                let hi = model.upper_position_limit[iq].min(std::f64::consts::PI);
                q[iq] = if hi > lo {
                    rng.random_range(lo..hi)
                } else {
                    lo
                };
            }
        }
    }
    let v = DVector::from_fn(model.nv, |_, _| rng.random_range(-1.0..1.0));
    let a = DVector::from_fn(model.nv, |_, _| rng.random_range(-1.0..1.0));
    (q, v, a)
}
