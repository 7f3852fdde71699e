//! Posture and armature data files (TOML sidecars of a URDF).
//!
//! # Posture (`half_sitting.toml`)
//!
//! ```toml
//! [posture]
//! name = "half_sitting"
//! model = "hrp2.urdf"              # optional: the URDF it belongs to (relative path)
//!
//! [posture.base]                   # optional: pose of the root link in the world frame
//! position = [0.0, 0.0, 0.6487019] # m
//! orientation = [1.0, 0.0, 0.0, 0.0]  # unit quaternion (w, x, y, z)
//!
//! [posture.joints]                 # joint name = position (rad or m)
//! RLEG_JOINT2 = -0.453786
//! ```
//!
//! Unknown keys are errors; joints are looked up by name and unknown names are errors naming
//! the joint. [`Posture::apply`] writes only the listed coordinates, so applying a posture to
//! [`Model::neutral`] leaves unlisted joints at 0.
//!
//! # Armature (`armature.toml`)
//!
//! ```toml
//! enabled = true                   # false leaves the armature out
//! [joints.RLEG_JOINT3]
//! gear_ratio = 200.0               # N (dimensionless)
//! rotor_inertia = 1.34e-4          # I_rotor (kg m^2)
//! armature = 5.36                  # optional: N^2 I_rotor (kg m^2), checked to 1e-6 relative
//! ```
//!
//! [`Armature::apply`] sets `model.armature[idx_v] = N^2 I_rotor`, the reflected rotor
//! inertia added to the joint's diagonal entry of the joint-space mass matrix.
//!
//! # Robot directories
//!
//! [`load_robot`] loads a URDF with a free-flyer root and picks up `half_sitting.toml` and
//! `armature.toml` from the URDF's directory when they exist.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{DVector, Quaternion, UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::error::ModelError;
use crate::model::{JointKind, Model};
use crate::urdf::RootJoint;

/// Relative tolerance between a stated armature and `gear_ratio^2 * rotor_inertia`.
pub const ARMATURE_REL_TOL: f64 = 1e-6;

/// Tolerance on the norm of a posture's base quaternion.
const QUAT_NORM_TOL: f64 = 1e-6;

/// A named robot posture: joint positions by name and an optional base pose.
#[derive(Clone, Debug, PartialEq)]
pub struct Posture {
    /// Posture name (e.g. `"half_sitting"`).
    pub name: String,
    /// The URDF this posture belongs to, as written in the file (relative path), if given.
    pub model: Option<String>,
    /// Root-link position in the world frame (m), if given.
    pub base_position: Option<Vector3<f64>>,
    /// Root-link orientation in the world frame, if given.
    pub base_orientation: Option<UnitQuaternion<f64>>,
    /// Joint positions by joint name (rad or m), sorted by name.
    pub joints: BTreeMap<String, f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PostureFile {
    posture: PostureTable,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PostureTable {
    name: String,
    #[serde(default)]
    model: Option<String>,
    #[serde(default)]
    base: Option<BaseTable>,
    #[serde(default)]
    joints: BTreeMap<String, f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BaseTable {
    #[serde(default)]
    position: Option<[f64; 3]>,
    /// (w, x, y, z).
    #[serde(default)]
    orientation: Option<[f64; 4]>,
}

fn data_err(file: &str, message: impl Into<String>) -> ModelError {
    ModelError::DataFile {
        file: file.to_string(),
        message: message.into(),
    }
}

fn read(path: &Path) -> Result<String, ModelError> {
    std::fs::read_to_string(path).map_err(|e| ModelError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

impl Posture {
    /// Parse a posture from TOML text; `file` names the source in error messages.
    ///
    /// # Errors
    /// [`ModelError::DataFile`] for malformed TOML, unknown keys, non-finite numbers or a
    /// base quaternion that is not of unit norm.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Posture, ModelError> {
        let f: PostureFile = toml::from_str(text).map_err(|e| data_err(file, e.to_string()))?;
        let t = f.posture;
        for (name, v) in &t.joints {
            if !v.is_finite() {
                return Err(data_err(
                    file,
                    format!("joint '{name}' has a non-finite value {v}"),
                ));
            }
        }
        let (mut base_position, mut base_orientation) = (None, None);
        if let Some(b) = t.base {
            if let Some(p) = b.position {
                if !p.iter().all(|x| x.is_finite()) {
                    return Err(data_err(file, format!("base position {p:?} is not finite")));
                }
                base_position = Some(Vector3::from(p));
            }
            if let Some([w, x, y, z]) = b.orientation {
                let q = Quaternion::new(w, x, y, z);
                let n = q.norm();
                if !n.is_finite() || (n - 1.0).abs() > QUAT_NORM_TOL {
                    return Err(data_err(
                        file,
                        format!(
                            "base orientation [{w}, {x}, {y}, {z}] (w, x, y, z) is not a unit quaternion (norm {n})"
                        ),
                    ));
                }
                base_orientation = Some(UnitQuaternion::from_quaternion(q));
            }
        }
        Ok(Posture {
            name: t.name,
            model: t.model,
            base_position,
            base_orientation,
            joints: t.joints,
        })
    }

    /// Load a posture file.
    ///
    /// # Errors
    /// [`ModelError::Io`] if the file cannot be read, else as [`Posture::from_toml_str`].
    pub fn from_file(path: impl AsRef<Path>) -> Result<Posture, ModelError> {
        let path = path.as_ref();
        Self::from_toml_str(&read(path)?, &path.display().to_string())
    }

    /// Check that every joint of the posture exists in `model`, is a one-DOF joint and lies
    /// within its limits, and that a base pose is only given for a free-flyer model.
    ///
    /// # Errors
    /// [`ModelError::UnknownName`] naming an unknown joint, [`ModelError::JointLimit`] for a
    /// value outside the joint's limits, [`ModelError::DataFile`] for a base pose on a
    /// fixed-base model or a posture entry for the root joint.
    pub fn validate(&self, model: &Model) -> Result<(), ModelError> {
        for (name, &value) in &self.joints {
            let j = model
                .joint_id(name)
                .ok_or_else(|| ModelError::UnknownName {
                    what: "joint",
                    name: name.clone(),
                })?;
            if !matches!(
                model.kinds[j],
                JointKind::Revolute { .. } | JointKind::Prismatic { .. }
            ) {
                return Err(data_err(
                    &self.name,
                    format!(
                        "joint '{name}' is not a one-DOF joint; set the root pose in [posture.base]"
                    ),
                ));
            }
            let iq = model.idx_q[j];
            let (lo, hi) = (
                model.lower_position_limit[iq],
                model.upper_position_limit[iq],
            );
            if value < lo || value > hi {
                return Err(ModelError::JointLimit {
                    joint: name.clone(),
                    value,
                    lower: lo,
                    upper: hi,
                });
            }
        }
        if (self.base_position.is_some() || self.base_orientation.is_some())
            && !model.has_free_flyer()
        {
            return Err(data_err(
                &self.name,
                "a base pose is given but the model has no free-flyer root",
            ));
        }
        Ok(())
    }

    /// Write the posture into the configuration `q` (length `model.nq`): the listed joints
    /// and, for a free-flyer model, the base pose when given. Other coordinates are left
    /// unchanged.
    ///
    /// # Errors
    /// [`ModelError::Dimension`] if `q` has the wrong length, and the errors of
    /// [`Posture::validate`] (then `q` is left unchanged).
    pub fn apply(&self, model: &Model, q: &mut DVector<f64>) -> Result<(), ModelError> {
        if q.len() != model.nq {
            return Err(ModelError::Dimension {
                what: "configuration q",
                expected: model.nq,
                got: q.len(),
            });
        }
        self.validate(model)?;
        for (name, &value) in &self.joints {
            if let Some(j) = model.joint_id(name) {
                q[model.idx_q[j]] = value;
            }
        }
        if model.has_free_flyer() {
            let iq = model.idx_q[1];
            if let Some(p) = self.base_position {
                q.fixed_rows_mut::<3>(iq).copy_from(&p);
            }
            if let Some(r) = self.base_orientation {
                let c = r.quaternion();
                q[iq + 3] = c.w;
                q[iq + 4] = c.i;
                q[iq + 5] = c.j;
                q[iq + 6] = c.k;
            }
        }
        Ok(())
    }

    /// The configuration of this posture: [`Model::neutral`] with the posture applied.
    ///
    /// # Errors
    /// As [`Posture::apply`].
    pub fn configuration(&self, model: &Model) -> Result<DVector<f64>, ModelError> {
        let mut q = model.neutral();
        self.apply(model, &mut q)?;
        Ok(q)
    }
}

/// The drive parameters of one joint.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointDrive {
    /// Gear ratio `N` (dimensionless).
    pub gear_ratio: f64,
    /// Rotor inertia `I_rotor` on the motor side (kg m^2).
    pub rotor_inertia: f64,
    /// The stated armature `N^2 I_rotor` (kg m^2), if given.
    #[serde(default)]
    pub armature: Option<f64>,
}

impl JointDrive {
    /// The reflected rotor inertia `N^2 I_rotor` (kg m^2).
    pub fn reflected_inertia(&self) -> f64 {
        self.gear_ratio * self.gear_ratio * self.rotor_inertia
    }
}

/// Reflected rotor inertias per joint, from an `armature.toml` file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Armature {
    /// Whether [`Armature::apply`] sets anything.
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// Drive parameters by joint name.
    #[serde(default)]
    pub joints: BTreeMap<String, JointDrive>,
}

fn default_true() -> bool {
    true
}

impl Armature {
    /// Parse from TOML text; `file` names the source in error messages.
    ///
    /// # Errors
    /// [`ModelError::DataFile`] for malformed TOML, unknown keys, negative or non-finite
    /// values, or a stated `armature` that differs from `gear_ratio^2 * rotor_inertia` by
    /// more than [`ARMATURE_REL_TOL`] (relative).
    pub fn from_toml_str(text: &str, file: &str) -> Result<Armature, ModelError> {
        let a: Armature = toml::from_str(text).map_err(|e| data_err(file, e.to_string()))?;
        for (name, d) in &a.joints {
            let vals = [d.gear_ratio, d.rotor_inertia, d.armature.unwrap_or(0.0)];
            if !vals.iter().all(|v| v.is_finite() && *v >= 0.0) {
                return Err(data_err(
                    file,
                    format!("joint '{name}': values must be finite and non-negative, got {vals:?}"),
                ));
            }
            if let Some(stated) = d.armature {
                let computed = d.reflected_inertia();
                if (stated - computed).abs() > ARMATURE_REL_TOL * computed.abs().max(stated.abs()) {
                    return Err(data_err(
                        file,
                        format!(
                            "joint '{name}': armature {stated} differs from gear_ratio^2 * rotor_inertia = {computed}"
                        ),
                    ));
                }
            }
        }
        Ok(a)
    }

    /// Load an armature file.
    ///
    /// # Errors
    /// [`ModelError::Io`] if the file cannot be read, else as [`Armature::from_toml_str`].
    pub fn from_file(path: impl AsRef<Path>) -> Result<Armature, ModelError> {
        let path = path.as_ref();
        Self::from_toml_str(&read(path)?, &path.display().to_string())
    }

    /// Set `model.armature[idx_v] = N^2 I_rotor` for every listed joint (nothing when
    /// `enabled` is false; unlisted joints keep their armature).
    ///
    /// # Errors
    /// [`ModelError::UnknownName`] naming a joint that is not in the model, or
    /// [`ModelError::DataFile`] for a joint that is not one-DOF; the model is then unchanged.
    pub fn apply(&self, model: &mut Model) -> Result<(), ModelError> {
        if !self.enabled {
            return Ok(());
        }
        let mut updates = Vec::with_capacity(self.joints.len());
        for (name, d) in &self.joints {
            let j = model
                .joint_id(name)
                .ok_or_else(|| ModelError::UnknownName {
                    what: "joint",
                    name: name.clone(),
                })?;
            if !matches!(
                model.kinds[j],
                JointKind::Revolute { .. } | JointKind::Prismatic { .. }
            ) {
                return Err(data_err(
                    "armature",
                    format!("joint '{name}' is not a one-DOF joint"),
                ));
            }
            updates.push((model.idx_v[j], d.reflected_inertia()));
        }
        for (iv, a) in updates {
            model.armature[iv] = a;
        }
        Ok(())
    }
}

/// Load a robot: the URDF at `urdf` with a free-flyer root, the armature of
/// `armature.toml` beside it (applied when present and enabled) and the posture of
/// `half_sitting.toml` beside it (validated against the model, returned when present).
///
/// # Errors
/// Any error of [`Model::from_urdf_file`], [`Armature::from_file`]/[`Armature::apply`] and
/// [`Posture::from_file`]/[`Posture::validate`].
pub fn load_robot(urdf: &Path) -> Result<(Model, Option<Posture>), ModelError> {
    load_robot_with_root(urdf, RootJoint::FreeFlyer)
}

/// [`load_robot`] with a chosen root joint.
///
/// # Errors
/// As [`load_robot`].
pub fn load_robot_with_root(
    urdf: &Path,
    root: RootJoint,
) -> Result<(Model, Option<Posture>), ModelError> {
    let mut model = Model::from_urdf_file(urdf, root)?;
    let dir = urdf.parent().unwrap_or_else(|| Path::new("."));
    let arm = dir.join("armature.toml");
    if arm.is_file() {
        Armature::from_file(&arm)?.apply(&mut model)?;
    }
    let pos = dir.join("half_sitting.toml");
    let posture = if pos.is_file() {
        let p = Posture::from_file(&pos)?;
        p.validate(&model)?;
        Some(p)
    } else {
        None
    };
    Ok((model, posture))
}

#[cfg(test)]
mod tests {
    use super::*;

    const URDF: &str = r#"<robot name="r">
      <link name="base"><inertial><mass value="2"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
      <link name="l1"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
      <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 1 0"/>
        <limit lower="-1" upper="1" effort="10" velocity="2"/></joint>
    </robot>"#;

    #[test]
    fn posture_applies_joints_and_base() {
        let m = Model::from_urdf_str(URDF, RootJoint::FreeFlyer).unwrap();
        let p = Posture::from_toml_str(
            "[posture]\nname = \"p\"\n[posture.base]\nposition = [1.0, 2.0, 3.0]\norientation = [0.0, 0.0, 0.0, 1.0]\n[posture.joints]\nj1 = 0.5\n",
            "p.toml",
        )
        .unwrap();
        let q = p.configuration(&m).unwrap();
        assert_eq!(q.as_slice(), &[1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0, 0.5]);
    }

    #[test]
    fn posture_rejects_unknown_joint_and_key_and_limits() {
        let m = Model::from_urdf_str(URDF, RootJoint::FreeFlyer).unwrap();
        let p =
            Posture::from_toml_str("[posture]\nname = \"p\"\n[posture.joints]\nJX = 0.5\n", "p")
                .unwrap();
        let e = p.configuration(&m).unwrap_err();
        assert!(
            matches!(e, ModelError::UnknownName { ref name, .. } if name == "JX"),
            "{e}"
        );
        let e = Posture::from_toml_str("[posture]\nname = \"p\"\nheight = 1.0\n", "p.toml")
            .unwrap_err();
        assert!(
            matches!(e, ModelError::DataFile { .. }) && e.to_string().contains("height"),
            "{e}"
        );
        let p =
            Posture::from_toml_str("[posture]\nname = \"p\"\n[posture.joints]\nj1 = 1.5\n", "p")
                .unwrap();
        let e = p.configuration(&m).unwrap_err();
        assert!(
            matches!(e, ModelError::JointLimit { ref joint, .. } if joint == "j1"),
            "{e}"
        );
        let e = Posture::from_toml_str(
            "[posture]\nname = \"p\"\n[posture.base]\norientation = [1.0, 1.0, 0.0, 0.0]\n",
            "p",
        )
        .unwrap_err();
        assert!(e.to_string().contains("unit quaternion"), "{e}");
    }

    #[test]
    fn armature_computed_checked_and_applied() {
        let mut m = Model::from_urdf_str(URDF, RootJoint::FreeFlyer).unwrap();
        let a = Armature::from_toml_str(
            "enabled = true\n[joints.j1]\ngear_ratio = 200.0\nrotor_inertia = 1.34e-4\n",
            "a",
        )
        .unwrap();
        a.apply(&mut m).unwrap();
        assert!((m.armature[6] - 5.36).abs() < 1e-12);
        assert!(m.armature.rows(0, 6).iter().all(|x| *x == 0.0));
        let e = Armature::from_toml_str(
            "[joints.j1]\ngear_ratio = 200.0\nrotor_inertia = 1.34e-4\narmature = 5.4\n",
            "arm.toml",
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("j1") && e.to_string().contains("arm.toml"),
            "{e}"
        );
        let a = Armature::from_toml_str(
            "[joints.nope]\ngear_ratio = 2.0\nrotor_inertia = 1.0\n",
            "a",
        )
        .unwrap();
        let e = a.apply(&mut m).unwrap_err();
        assert!(
            matches!(e, ModelError::UnknownName { ref name, .. } if name == "nope"),
            "{e}"
        );
        let mut m2 = Model::from_urdf_str(URDF, RootJoint::FreeFlyer).unwrap();
        let off = Armature::from_toml_str(
            "enabled = false\n[joints.j1]\ngear_ratio = 2.0\nrotor_inertia = 1.0\n",
            "a",
        )
        .unwrap();
        off.apply(&mut m2).unwrap();
        assert_eq!(m2.armature[6], 0.0);
    }
}
