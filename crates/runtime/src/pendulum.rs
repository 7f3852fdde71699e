//! Seeded pendulums for the grasp scenario (issue 12): a ball hung on a string
//! (`[object.tether]`) beside the walking path, about 1 m high, 1.35-1.5 m ahead, swinging
//! on a seeded ellipse at up to 0.1 m/s. A scenario's `[pendulum]` names a base scene with
//! the hung ball; at the start of a run the ball's start position, velocity and string
//! anchor are drawn from the scenario seed ([`Pendulum::seeded`]) and the scene is written
//! out for every component that reads the base scene (as [`crate::room`] does for rooms).
//! The same seed gives the same pendulum, bit for bit (the numbers of the grasp test
//! harness, `crates/runtime/tests/grasp_walk.rs`).

use std::path::Path;

use nalgebra::Vector3;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use sim::Scene;

use crate::error::{Result, RuntimeError};

/// The string length the seeded swings are drawn for (m): a 2.0 s pendulum.
pub const STRING: f64 = 1.0;

/// Gravity used for the swing's small-angle frequency (m/s^2).
const G: f64 = 9.81;

/// A ball hung on a string: at rest it hangs at `centre`; it starts `start` (m) from there
/// with velocity `velocity` (m/s), both horizontal, so it swings on an ellipse.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pendulum {
    /// Rest point of the ball's centre, world (m).
    pub centre: Vector3<f64>,
    /// Horizontal offset of the start from the rest point (m).
    pub start: Vector3<f64>,
    /// Horizontal start velocity (m/s).
    pub velocity: Vector3<f64>,
}

impl Pendulum {
    /// The seeded pendulum of a [`STRING`] long string: its rest point about 1 m high beside
    /// the walking path (x 1.35-1.5 m, y -0.26 to -0.2 m, z 0.95-1.05 m), swinging on an
    /// ellipse of random orientation whose peak speed is at most 0.1 m/s.
    pub fn seeded(seed: u64) -> Self {
        let mut rng = SmallRng::seed_from_u64(seed);
        let centre = Vector3::new(
            rng.random_range(1.35..1.5),
            rng.random_range(-0.26..-0.2),
            rng.random_range(0.95..1.05),
        );
        let az = rng.random_range(0.0..std::f64::consts::TAU);
        let (u, w) = (
            Vector3::new(az.cos(), az.sin(), 0.0),
            Vector3::new(-az.sin(), az.cos(), 0.0),
        );
        // Semi-axes of the swing: peak speed `omega max(a, b)` <= 0.1 m/s.
        let omega = (G / STRING).sqrt();
        let a = rng.random_range(0.01..0.1 / omega);
        let b = rng.random_range(0.0..a);
        Self {
            centre,
            start: u * a,
            velocity: w * (b * omega),
        }
    }

    /// Peak speed of the swing (m/s, small-angle) on a string of `length` (m).
    pub fn peak_speed(&self, length: f64) -> f64 {
        let omega = (G / length).sqrt();
        (self.start.norm() * omega).max(self.velocity.norm())
    }

    /// The string's anchor (m): `length` above the rest point.
    pub fn anchor(&self, length: f64) -> Vector3<f64> {
        self.centre + Vector3::new(0.0, 0.0, length)
    }

    /// The ball's start (m): `start` to the side of the rest point, on the string's sphere.
    pub fn start_position(&self, length: f64) -> Vector3<f64> {
        let anchor = self.anchor(length);
        let mut p0 = self.centre + self.start;
        p0.z = anchor.z
            - (length * length - self.start.norm_squared())
                .max(0.0)
                .sqrt();
        p0
    }
}

fn default_object() -> String {
    "ball".into()
}

/// A scenario's `[pendulum]`: the base scene holding the hung ball, and its name.
#[derive(Deserialize, Serialize, Clone, Debug)]
#[serde(deny_unknown_fields)]
pub struct PendulumSpec {
    /// Base scene file (relative to the scenario file) with the ball as a free
    /// `[[object]]` with a `tether` whose `length` is [`STRING`]. Every component `scene`
    /// naming this file gets the seeded scene instead.
    pub scene: String,
    /// Name of the ball's `[[object]]`. Default `"ball"`.
    #[serde(default = "default_object")]
    pub object: String,
}

fn bad(reason: impl Into<String>) -> RuntimeError {
    RuntimeError::Config {
        what: "[pendulum]".into(),
        reason: reason.into(),
    }
}

/// The base scene `base_text` (its file `base_file`, robot paths made absolute) with the
/// ball of `spec` started on the seeded swing of `seed`. Returns the scene TOML text.
///
/// # Errors
/// A base scene that does not parse, has no such object or whose string is not [`STRING`]
/// long.
pub fn generate(
    spec: &PendulumSpec,
    base_text: &str,
    base_file: &assets::DataFile,
    seed: u64,
) -> Result<String> {
    let (mut doc, base) = crate::room::parse_base("[pendulum]", &spec.scene, base_text)?;
    let obj = base
        .objects
        .iter()
        .position(|o| o.name == spec.object)
        .ok_or_else(|| {
            bad(format!(
                "object = {:?}: the base scene {} has no [[object]] of that name",
                spec.object, spec.scene
            ))
        })?;
    let length = base.objects[obj]
        .tether
        .as_ref()
        .and_then(|t| t.length)
        .ok_or_else(|| {
            bad(format!(
                "object {:?} has no tether with a length (the seeded swing needs one)",
                spec.object
            ))
        })?;
    if (length - STRING).abs() > 1e-12 {
        return Err(bad(format!(
            "object {:?}: tether length {length} m; the seeded swings are drawn for {STRING} m",
            spec.object
        )));
    }
    let p = Pendulum::seeded(seed);
    let (p0, anchor) = (p.start_position(length), p.anchor(length));
    let arr = |v: [f64; 3]| toml::Value::Array(v.iter().map(|&x| toml::Value::Float(x)).collect());
    let t = doc
        .as_table_mut()
        .ok_or_else(|| bad("base scene is not a table"))?;
    let o = t
        .get_mut("object")
        .and_then(|v| v.as_array_mut())
        .and_then(|a| a.get_mut(obj))
        .and_then(|v| v.as_table_mut())
        .ok_or_else(|| bad("base scene's [[object]] list"))?;
    o.insert("position".into(), arr([p0.x, p0.y, p0.z]));
    o.insert("velocity".into(), arr([p.velocity.x, p.velocity.y, 0.0]));
    if let Some(tt) = o.get_mut("tether").and_then(|v| v.as_table_mut()) {
        tt.insert("anchor".into(), arr([anchor.x, anchor.y, anchor.z]));
    }
    t.insert(
        "name".into(),
        toml::Value::String(format!("{}_seed{seed}", base.name)),
    );
    crate::room::absolute_robot_paths(t, base_file);
    let text = toml::to_string(&doc).map_err(|e| bad(e.to_string()))?;
    Scene::from_toml_str(&text).map_err(|e| bad(format!("seeded scene: {e}")))?;
    Ok(text)
}

/// Writes the scene of `spec` for `seed` to `dir/pendulum.toml`; returns its path.
///
/// # Errors
/// Those of [`generate`], reading the base scene and writing the file.
pub fn write(spec: &PendulumSpec, dir: &Path, seed: u64) -> Result<std::path::PathBuf> {
    let file = assets::read(Path::new(&spec.scene))?;
    let text = generate(spec, &file.text, &file, seed)?;
    let path = dir.join("pendulum.toml");
    std::fs::write(&path, text).map_err(|source| RuntimeError::Io {
        path: path.display().to_string(),
        source,
    })?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_swings_stay_within_the_stated_ranges() {
        for seed in 0..200 {
            let p = Pendulum::seeded(seed);
            assert!((1.35..1.5).contains(&p.centre.x), "{p:?}");
            assert!((-0.26..-0.2).contains(&p.centre.y), "{p:?}");
            assert!((0.95..1.05).contains(&p.centre.z), "{p:?}");
            assert!(p.peak_speed(STRING) <= 0.1 + 1e-12, "{p:?}");
            assert_eq!(p.start.z, 0.0);
            let d = (p.start_position(STRING) - p.anchor(STRING)).norm();
            assert!(
                (d - STRING).abs() < 1e-12,
                "start off the string's sphere by {d}"
            );
        }
        assert_eq!(Pendulum::seeded(3), Pendulum::seeded(3));
        assert_ne!(Pendulum::seeded(3), Pendulum::seeded(4));
    }

    #[test]
    fn the_seeded_scene_starts_the_ball_on_its_swing() {
        let file = assets::read(Path::new("builtin:scenes/grasp_room.toml")).unwrap();
        let spec = PendulumSpec {
            scene: "builtin:scenes/grasp_room.toml".into(),
            object: "ball".into(),
        };
        let text = generate(&spec, &file.text, &file, 5).unwrap();
        let s = Scene::from_toml_str(&text).unwrap();
        let p = Pendulum::seeded(5);
        let o = s.objects.iter().find(|o| o.name == "ball").unwrap();
        let p0 = p.start_position(STRING);
        assert_eq!(o.position, [p0.x, p0.y, p0.z]);
        assert_eq!(o.tether.as_ref().unwrap().anchor[2], p.centre.z + STRING);
        assert_eq!(text, generate(&spec, &file.text, &file, 5).unwrap());
        let none = PendulumSpec {
            object: "cube".into(),
            ..spec
        };
        let e = generate(&none, &file.text, &file, 5)
            .unwrap_err()
            .to_string();
        assert!(e.contains("cube"), "{e}");
    }
}
