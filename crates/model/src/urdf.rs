//! URDF loading: [`Model::from_urdf_file`] and [`Model::from_urdf_str`].
//!
//! The XML is read with `urdf-rs`; this module then validates the robot and builds the
//! kinematic tree with the semantics of Pinocchio's URDF parser:
//!
//! - **Root.** The root link is the one link that is never a joint's child. With
//!   [`RootJoint::FreeFlyer`] it is moved by a free-flyer joint named `"root_joint"` (joint 1);
//!   with [`RootJoint::Fixed`] it is welded to the universe: no joint is added and its
//!   inertia (plus that of every link fixed to it) is stored in `model.inertias[0]`, where it
//!   counts in [`Model::total_mass`] but cannot move.
//! - **Order.** Joints are added depth first from the root, the children of a link taken in
//!   the order their joints appear in the file.
//! - **Joint kinds.** `revolute` becomes [`JointKind::Revolute`], `continuous` a revolute
//!   joint with infinite position limits (one coordinate, not Pinocchio's `(cos, sin)`
//!   pair), `prismatic` [`JointKind::Prismatic`], `fixed` is merged (below). A revolute or
//!   prismatic joint without `<limit>` is unbounded (with a warning; urdfdom reads it as
//!   `[0, 0]`, zero velocity and effort). `floating`, `planar` and `spherical` joints inside
//!   the tree are rejected (only the root may float, through [`RootJoint::FreeFlyer`]).
//!   The axis is expressed in the joint frame (which is also the child link frame) and
//!   normalised. Velocity and effort limits come from `<limit>` (`+inf` when there is none).
//! - **Mimic joints** are loaded as independent joints (as Pinocchio does by default), with
//!   a warning naming the joint and the one it mimics.
//! - **Fixed joints are merged.** The child link of a `fixed` joint rides on the body of its
//!   parent: its inertia is transformed into that body's joint frame and added, its
//!   geometries are attached to that body with composed placements, and both the fixed joint
//!   ([`FrameKind::FixedJoint`]) and the link ([`FrameKind::Body`]) get a frame with the
//!   composed placement, so they stay addressable by name.
//! - **Frames.** Every URDF link gets a [`FrameKind::Body`] frame at its origin; every movable
//!   joint a [`FrameKind::Joint`] frame (added by [`Model::add_joint`]), followed by its child
//!   link's body frame at the identity.
//! - **Inertia.** The `<inertial>` origin (`xyz` and `rpy`) places the centre of mass and
//!   rotates the inertia tensor into the link frame: `I_link = R I R^T`. A link without
//!   `<inertial>` is massless.
//! - **Geometry.** `<visual>` and `<collision>` shapes (box, cylinder, sphere, capsule, mesh)
//!   are kept with their placement in the body's joint frame. Meshes are kept by file name
//!   (`package://` is fine) and never opened. A visual's colour is its `<material>`'s
//!   `<color>`, or that of the robot-level material with the same name.
//! - **Unknown elements** (`<gazebo>`, `<transmission>`, `<ros2_control>`, `xacro:`
//!   leftovers that are elements, ...) are ignored. A `<texture>` without `filename`
//!   (which urdfdom ignores) is removed before parsing, with a warning.
//! - **Name.** A robot without a name is named after its root link (with a warning).
//!
//! # Validation
//!
//! Malformed XML, or XML that does not follow the URDF schema, gives
//! [`ModelError::Parse`]. A well-formed URDF that does not describe a valid tree gives
//! [`ModelError::Invalid`], whose `element` names the culprit (`link 'X'`, `joint 'Y'`,
//! `robot 'Z'`): an empty robot, duplicate link or joint names, a joint whose parent or child
//! link does not exist, a link that is the child of two joints, two root links (both named),
//! a cycle (the links and joints on it named), a negative mass, a zero joint axis,
//! `lower > upper`, a negative velocity or effort limit, an unsupported joint type, and NaN
//! or infinite numbers anywhere (position, velocity and effort limits may be infinite,
//! meaning "unbounded", but never NaN).
//!
//! # Warnings
//!
//! Real files contain things that are questionable but loadable; the loader accepts them and
//! returns a [`LoadWarning`] naming the element
//! ([`Model::from_urdf_str_with_options`]); with [`LoadOptions::strict`] each becomes a
//! [`ModelError::Invalid`] instead:
//!
//! - an inertia tensor with a negative principal moment (beyond a relative rounding
//!   tolerance of 1e-9 of the largest: `-2.2e-22` next to `3e-6` is a zero), or whose
//!   principal moments violate the triangle inequality `I1 + I2 >= I3`; the tensor is used
//!   as written, as Pinocchio does. A zero tensor (a point mass, e.g. a camera optical frame
//!   with a mass) and singular ones (a thin rod) are physically valid and load silently;
//! - a revolute or prismatic joint without `<limit>`;
//! - a mimic joint;
//! - a `<texture>` without `filename`;
//! - a robot without a name.
//!
//! A link without `<inertial>` is massless (silently). A model may thus have a singular
//! joint-space inertia (a massless leaf link on a movable joint): kinematics, RNEA and CRBA
//! are fine, forward dynamics is not; the simulator checks this and refuses such a model
//! naming the link.
//!
//! `urdf-rs` does not say whether a `<limit>` element was present; a limit whose four values
//! are all zero (what it reports for a missing element) is taken as missing, so a revolute or
//! prismatic joint written with `lower="0" upper="0" velocity="0" effort="0"` is unbounded
//! with the same warning.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::error::ModelError;
use crate::model::{
    Frame, FrameKind, GeometryObject, GeometryRole, JointIndex, JointKind, Model, Shape,
};
use crate::spatial::{Inertia, Se3};

/// How the URDF's root link is attached to the world.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum RootJoint {
    /// A free-flyer joint named `"root_joint"` (nq = 7, nv = 6): for humanoids and other
    /// floating-base robots. Joint 1 of the model.
    #[default]
    FreeFlyer,
    /// The root link is welded to the universe (no joint); its inertia goes to
    /// `model.inertias[0]`. For fixed-base arms and test benches.
    Fixed,
}

/// Options of the URDF loader ([`Model::from_urdf_str_with_options`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[non_exhaustive]
pub struct LoadOptions {
    /// How the root link is attached to the world.
    pub root: RootJoint,
    /// Refuse the file instead of warning: every [`LoadWarning`] becomes a
    /// [`ModelError::Invalid`] naming the same element.
    pub strict: bool,
}

impl LoadOptions {
    /// Lenient loading with the given root.
    pub fn new(root: RootJoint) -> Self {
        LoadOptions {
            root,
            strict: false,
        }
    }

    /// The same options with `strict` set.
    pub fn strict(self, strict: bool) -> Self {
        LoadOptions { strict, ..self }
    }
}

/// Something the loader accepted but the user should know about (see the
/// [module documentation](crate::urdf#warnings)).
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub struct LoadWarning {
    /// The element concerned, e.g. `link 'RShoulderYawLink'` or `joint 'joint1'`.
    pub element: String,
    /// What was accepted and how it was read.
    pub message: String,
}

impl std::fmt::Display for LoadWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.element, self.message)
    }
}

/// Collects the warnings of one load, or turns them into errors under `strict`.
struct Warnings {
    strict: bool,
    list: Vec<LoadWarning>,
}

impl Warnings {
    fn warn(&mut self, element: String, message: String) -> Result<(), ModelError> {
        if self.strict {
            return Err(ModelError::Invalid {
                element,
                message: format!("{message} (refused under strict loading)"),
            });
        }
        self.list.push(LoadWarning { element, message });
        Ok(())
    }
}

/// Relative tolerance of the positive-semi-definiteness and triangle-inequality checks
/// (relative to the largest principal moment).
const INERTIA_TOL: f64 = 1e-9;

impl Model {
    /// Load a URDF file; see the [module documentation](crate::urdf) for the semantics.
    ///
    /// Lenient: what [`Model::from_urdf_file_with_options`] would warn about is accepted
    /// silently.
    ///
    /// # Errors
    /// [`ModelError::Io`] when the file cannot be read, and every error of
    /// [`Model::from_urdf_str`].
    pub fn from_urdf_file(path: impl AsRef<Path>, root: RootJoint) -> Result<Model, ModelError> {
        Self::from_urdf_file_with_options(path, &LoadOptions::new(root)).map(|(m, _)| m)
    }

    /// Load a URDF file with `options`, returning the model and the loader's warnings.
    ///
    /// # Errors
    /// [`ModelError::Io`] when the file cannot be read, and every error of
    /// [`Model::from_urdf_str_with_options`].
    pub fn from_urdf_file_with_options(
        path: impl AsRef<Path>,
        options: &LoadOptions,
    ) -> Result<(Model, Vec<LoadWarning>), ModelError> {
        let path = path.as_ref();
        let xml = std::fs::read_to_string(path).map_err(|e| ModelError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_urdf_str_with_options(&xml, options)
    }

    /// Build a model from URDF text; see the [module documentation](crate::urdf).
    ///
    /// Lenient: what [`Model::from_urdf_str_with_options`] would warn about is accepted
    /// silently.
    ///
    /// # Errors
    /// [`ModelError::Parse`] for malformed XML, [`ModelError::Invalid`] (naming the element)
    /// for a URDF that does not describe a valid kinematic tree.
    pub fn from_urdf_str(xml: &str, root: RootJoint) -> Result<Model, ModelError> {
        Self::from_urdf_str_with_options(xml, &LoadOptions::new(root)).map(|(m, _)| m)
    }

    /// Build a model from URDF text with `options`, returning the model and the loader's
    /// warnings (in file order of the elements concerned).
    ///
    /// # Errors
    /// [`ModelError::Parse`] for malformed XML, [`ModelError::Invalid`] (naming the element)
    /// for a URDF that does not describe a valid kinematic tree, or for the first warning
    /// under [`LoadOptions::strict`].
    pub fn from_urdf_str_with_options(
        xml: &str,
        options: &LoadOptions,
    ) -> Result<(Model, Vec<LoadWarning>), ModelError> {
        let mut w = Warnings {
            strict: options.strict,
            list: Vec::new(),
        };
        let (clean, dropped) = strip_textures_without_filename(xml);
        // One warning per material, in order of first appearance.
        let mut per_material: Vec<(String, Vec<usize>)> = Vec::new();
        for (material, line) in dropped {
            match per_material.iter_mut().find(|(m, _)| *m == material) {
                Some((_, lines)) => lines.push(line),
                None => per_material.push((material, vec![line])),
            }
        }
        for (material, lines) in per_material {
            let message = if lines.len() == 1 {
                format!("<texture> without a filename (line {}) ignored", lines[0])
            } else {
                format!(
                    "{} <texture> elements without a filename (the first at line {}) ignored",
                    lines.len(),
                    lines[0]
                )
            };
            w.warn(material, message)?;
        }
        let robot =
            urdf_rs::read_from_string(&clean).map_err(|e| ModelError::Parse(e.to_string()))?;
        let model = build(&robot, options.root, &mut w)?;
        Ok((model, w.list))
    }
}

/// Remove every `<texture>` element that has no `filename` attribute (urdfdom ignores them,
/// `urdf-rs` refuses them), returning the text and, for each one removed, the enclosing
/// material (`material 'NAME'`) and its line number.
fn strip_textures_without_filename(xml: &str) -> (std::borrow::Cow<'_, str>, Vec<(String, usize)>) {
    let mut out = String::new();
    let mut dropped = Vec::new();
    let mut copied = 0;
    let mut from = 0;
    while let Some(k) = xml[from..].find("<texture") {
        let start = from + k;
        let after = start + "<texture".len();
        from = after;
        if !xml[after..].starts_with(|c: char| c.is_whitespace() || c == '/' || c == '>') {
            continue;
        }
        let Some(tag_len) = start_tag_len(&xml[start..]) else {
            break;
        };
        let tag = &xml[start..start + tag_len];
        if has_attribute(tag, "filename") {
            continue;
        }
        let end = if tag.ends_with("/>") {
            start + tag_len
        } else {
            match xml[start + tag_len..].find("</texture>") {
                Some(e) => start + tag_len + e + "</texture>".len(),
                None => break,
            }
        };
        let line = xml[..start].matches('\n').count() + 1;
        let material = xml[..start]
            .rfind("<material")
            .and_then(|m| start_tag_len(&xml[m..]).map(|l| &xml[m..m + l]))
            .and_then(|t| attribute(t, "name"))
            .map_or_else(|| "material".to_string(), |n| format!("material '{n}'"));
        dropped.push((material, line));
        out.push_str(&xml[copied..start]);
        copied = end;
        from = end;
    }
    if dropped.is_empty() {
        return (std::borrow::Cow::Borrowed(xml), dropped);
    }
    out.push_str(&xml[copied..]);
    (std::borrow::Cow::Owned(out), dropped)
}

/// Length of the start tag at the beginning of `s` (through its `>`), quotes respected.
fn start_tag_len(s: &str) -> Option<usize> {
    let mut quote = None;
    for (i, c) in s.char_indices() {
        match (quote, c) {
            (None, '"' | '\'') => quote = Some(c),
            (Some(q), _) if c == q => quote = None,
            (None, '>') => return Some(i + 1),
            _ => {}
        }
    }
    None
}

/// The value of attribute `name` in a start tag.
fn attribute<'a>(tag: &'a str, name: &str) -> Option<&'a str> {
    let mut from = 0;
    while let Some(k) = tag[from..].find(name) {
        let i = from + k;
        from = i + name.len();
        let before_ok = tag[..i].ends_with(|c: char| c.is_whitespace());
        let rest = tag[from..].trim_start();
        if before_ok && let Some(rest) = rest.strip_prefix('=') {
            let rest = rest.trim_start();
            let q = rest.chars().next()?;
            if q == '"' || q == '\'' {
                let body = &rest[1..];
                return body.find(q).map(|e| &body[..e]);
            }
        }
    }
    None
}

fn has_attribute(tag: &str, name: &str) -> bool {
    attribute(tag, name).is_some()
}

fn invalid(element: String, message: impl Into<String>) -> ModelError {
    ModelError::Invalid {
        element,
        message: message.into(),
    }
}

fn link_el(name: &str) -> String {
    format!("link '{name}'")
}

fn joint_el(name: &str) -> String {
    format!("joint '{name}'")
}

/// Check that every number of `vals` is finite.
fn check_finite(element: &str, what: &str, vals: &[f64]) -> Result<(), ModelError> {
    if vals.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(invalid(
            element.to_string(),
            format!("{what} has a non-finite value {vals:?}"),
        ))
    }
}

fn check_pose(element: &str, what: &str, pose: &urdf_rs::Pose) -> Result<(), ModelError> {
    check_finite(element, &format!("{what} xyz"), &pose.xyz.0)?;
    check_finite(element, &format!("{what} rpy"), &pose.rpy.0)
}

fn pose_to_se3(pose: &urdf_rs::Pose) -> Se3 {
    Se3::from_rpy_xyz(pose.rpy.0, pose.xyz.0)
}

/// The link's spatial inertia in its own frame, after validation.
fn link_inertia(link: &urdf_rs::Link, w: &mut Warnings) -> Result<Inertia, ModelError> {
    let el = link_el(&link.name);
    let inertial = &link.inertial;
    check_pose(&el, "inertial origin", &inertial.origin)?;
    let m = inertial.mass.value;
    let i = &inertial.inertia;
    check_finite(&el, "mass", &[m])?;
    check_finite(&el, "inertia", &[i.ixx, i.ixy, i.ixz, i.iyy, i.iyz, i.izz])?;
    if m < 0.0 {
        return Err(invalid(el, format!("negative mass {m} kg")));
    }
    let tensor = Matrix3::new(
        i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
    );
    if let Some(message) = inertia_tensor_defect(&tensor) {
        w.warn(el, message)?;
    }
    let frame = pose_to_se3(&inertial.origin);
    Ok(Inertia::new(
        m,
        frame.trans,
        frame.rot * tensor * frame.rot.transpose(),
    ))
}

/// What is physically wrong with a rotational inertia about the centre of mass, if
/// anything: a negative principal moment (beyond rounding) or a violation of the triangle
/// inequality `I1 + I2 >= I3`. Zero moments are fine (a point mass, a thin rod).
fn inertia_tensor_defect(tensor: &Matrix3<f64>) -> Option<String> {
    if tensor.iter().all(|v| *v == 0.0) {
        return None;
    }
    let eig = SymmetricEigen::new(*tensor).eigenvalues;
    let mut p = [eig[0], eig[1], eig[2]];
    p.sort_by(|a, b| a.total_cmp(b));
    let scale = p[0].abs().max(p[2].abs());
    if p[0] < -INERTIA_TOL * scale {
        return Some(format!(
            "inertia tensor is not positive semi-definite (principal moments {:.6e}, {:.6e}, {:.6e} kg m^2); used as written",
            p[0], p[1], p[2]
        ));
    }
    if p[0] + p[1] < p[2] - INERTIA_TOL * scale {
        return Some(format!(
            "inertia tensor violates the triangle inequality: principal moments {:.6e} + {:.6e} < {:.6e} kg m^2; used as written",
            p[0], p[1], p[2]
        ));
    }
    None
}

/// A validated joint, ready to be added.
struct JointSpec {
    /// `None` for a fixed joint.
    kind: Option<JointKind>,
    placement: Se3,
    limits: (f64, f64),
    velocity: f64,
    effort: f64,
}

fn limit_missing(l: &urdf_rs::JointLimit) -> bool {
    l.lower == 0.0 && l.upper == 0.0 && l.velocity == 0.0 && l.effort == 0.0
}

fn joint_spec(joint: &urdf_rs::Joint, w: &mut Warnings) -> Result<JointSpec, ModelError> {
    let el = joint_el(&joint.name);
    check_pose(&el, "origin", &joint.origin)?;
    let l = &joint.limit;
    for (what, v) in [
        ("lower limit", l.lower),
        ("upper limit", l.upper),
        ("velocity limit", l.velocity),
        ("effort limit", l.effort),
    ] {
        if v.is_nan() {
            return Err(invalid(el, format!("{what} is NaN")));
        }
    }
    if l.lower > l.upper {
        return Err(invalid(
            el,
            format!(
                "lower limit {} is greater than upper limit {}",
                l.lower, l.upper
            ),
        ));
    }
    if l.velocity < 0.0 || l.effort < 0.0 {
        return Err(invalid(
            el,
            format!(
                "negative velocity or effort limit (velocity {}, effort {})",
                l.velocity, l.effort
            ),
        ));
    }
    let placement = pose_to_se3(&joint.origin);
    let axis = || -> Result<Vector3<f64>, ModelError> {
        let a = Vector3::from(joint.axis.xyz.0);
        check_finite(&el, "axis", &joint.axis.xyz.0)?;
        let n = a.norm();
        if n < 1e-12 {
            return Err(invalid(el.clone(), "joint axis is zero"));
        }
        Ok(a / n)
    };
    let missing = limit_missing(l);
    let (vel, eff) = if missing {
        (f64::INFINITY, f64::INFINITY)
    } else {
        (l.velocity, l.effort)
    };
    use urdf_rs::JointType as T;
    let spec = match joint.joint_type {
        T::Fixed => JointSpec {
            kind: None,
            placement,
            limits: (0.0, 0.0),
            velocity: 0.0,
            effort: 0.0,
        },
        T::Continuous => JointSpec {
            kind: Some(JointKind::Revolute { axis: axis()? }),
            placement,
            limits: (f64::NEG_INFINITY, f64::INFINITY),
            velocity: vel,
            effort: eff,
        },
        T::Revolute | T::Prismatic => {
            let (lower, upper) = if missing {
                w.warn(
                    el.clone(),
                    format!(
                        "{} joint has no <limit> (or an all-zero one): position, velocity and effort unbounded",
                        if joint.joint_type == T::Revolute {
                            "revolute"
                        } else {
                            "prismatic"
                        }
                    ),
                )?;
                (f64::NEG_INFINITY, f64::INFINITY)
            } else {
                (l.lower, l.upper)
            };
            let a = axis()?;
            JointSpec {
                kind: Some(if joint.joint_type == T::Revolute {
                    JointKind::Revolute { axis: a }
                } else {
                    JointKind::Prismatic { axis: a }
                }),
                placement,
                limits: (lower, upper),
                velocity: vel,
                effort: eff,
            }
        }
        T::Floating | T::Planar | T::Spherical => {
            return Err(invalid(
                el,
                format!("unsupported joint type {:?}", joint.joint_type).to_lowercase(),
            ));
        }
    };
    if let Some(mimic) = &joint.mimic
        && spec.kind.is_some()
    {
        w.warn(
            el,
            format!(
                "mimics joint '{}' (multiplier {}, offset {}); loaded as an independent joint",
                mimic.joint,
                mimic.multiplier.unwrap_or(1.0),
                mimic.offset.unwrap_or(0.0)
            ),
        )?;
    }
    Ok(spec)
}

fn check_geometry(el: &str, g: &urdf_rs::Geometry) -> Result<Shape, ModelError> {
    use urdf_rs::Geometry as G;
    Ok(match g {
        G::Box { size } => {
            check_finite(el, "box size", &size.0)?;
            Shape::Box {
                size: Vector3::from(size.0),
            }
        }
        G::Cylinder { radius, length } => {
            check_finite(el, "cylinder", &[*radius, *length])?;
            Shape::Cylinder {
                radius: *radius,
                length: *length,
            }
        }
        G::Capsule { radius, length } => {
            check_finite(el, "capsule", &[*radius, *length])?;
            Shape::Capsule {
                radius: *radius,
                length: *length,
            }
        }
        G::Sphere { radius } => {
            check_finite(el, "sphere radius", &[*radius])?;
            Shape::Sphere { radius: *radius }
        }
        G::Mesh { filename, scale } => {
            let s = scale.map(|s| s.0).unwrap_or([1.0; 3]);
            check_finite(el, "mesh scale", &s)?;
            Shape::Mesh {
                filename: filename.clone(),
                scale: Vector3::from(s),
            }
        }
    })
}

/// Append the link's geometries to `model`, attached to `body` with the link frame at
/// `link_in_body`.
fn add_geometries(
    model: &mut Model,
    link: &urdf_rs::Link,
    body: JointIndex,
    link_in_body: &Se3,
    materials: &HashMap<&str, [f64; 4]>,
) -> Result<(), ModelError> {
    let el = link_el(&link.name);
    for (k, v) in link.visual.iter().enumerate() {
        check_pose(&el, "visual origin", &v.origin)?;
        let shape = check_geometry(&el, &v.geometry)?;
        let rgba = v.material.as_ref().and_then(|m| {
            m.color
                .as_ref()
                .map(|c| c.rgba.0)
                .or_else(|| materials.get(m.name.as_str()).copied())
        });
        if let Some(c) = rgba {
            check_finite(&el, "material colour", &c)?;
        }
        model.geometries.push(GeometryObject {
            name: v
                .name
                .clone()
                .unwrap_or_else(|| format!("{}_visual_{k}", link.name)),
            link: link.name.clone(),
            parent_joint: body,
            placement: link_in_body.mul(&pose_to_se3(&v.origin)),
            shape,
            role: GeometryRole::Visual,
            rgba,
        });
    }
    for (k, c) in link.collision.iter().enumerate() {
        check_pose(&el, "collision origin", &c.origin)?;
        let shape = check_geometry(&el, &c.geometry)?;
        model.geometries.push(GeometryObject {
            name: c
                .name
                .clone()
                .unwrap_or_else(|| format!("{}_collision_{k}", link.name)),
            link: link.name.clone(),
            parent_joint: body,
            placement: link_in_body.mul(&pose_to_se3(&c.origin)),
            shape,
            role: GeometryRole::Collision,
            rgba: None,
        });
    }
    Ok(())
}

fn build(robot: &urdf_rs::Robot, root: RootJoint, w: &mut Warnings) -> Result<Model, ModelError> {
    let robot_el = if robot.name.is_empty() {
        "robot (unnamed)".to_string()
    } else {
        format!("robot '{}'", robot.name)
    };
    if robot.links.is_empty() {
        return Err(invalid(robot_el, "has no links"));
    }

    // Names.
    let mut link_idx: HashMap<&str, usize> = HashMap::new();
    for (k, l) in robot.links.iter().enumerate() {
        if link_idx.insert(l.name.as_str(), k).is_some() {
            return Err(invalid(
                link_el(&l.name),
                "is defined twice (duplicate link name)",
            ));
        }
    }
    let mut joint_names: HashMap<&str, usize> = HashMap::new();
    for (k, j) in robot.joints.iter().enumerate() {
        if joint_names.insert(j.name.as_str(), k).is_some() {
            return Err(invalid(
                joint_el(&j.name),
                "is defined twice (duplicate joint name)",
            ));
        }
    }

    // Materials defined at robot level.
    let mut materials: HashMap<&str, [f64; 4]> = HashMap::new();
    for m in &robot.materials {
        if let Some(c) = &m.color {
            materials.insert(m.name.as_str(), c.rgba.0);
        }
    }

    // Parent/child topology.
    let mut parent_joint_of: Vec<Option<usize>> = vec![None; robot.links.len()];
    let mut children_of: Vec<Vec<usize>> = vec![Vec::new(); robot.links.len()];
    let mut joint_child: Vec<usize> = Vec::with_capacity(robot.joints.len());
    for (k, j) in robot.joints.iter().enumerate() {
        let Some(&p) = link_idx.get(j.parent.link.as_str()) else {
            return Err(invalid(
                joint_el(&j.name),
                format!("parent link '{}' does not exist", j.parent.link),
            ));
        };
        let Some(&c) = link_idx.get(j.child.link.as_str()) else {
            return Err(invalid(
                joint_el(&j.name),
                format!("child link '{}' does not exist", j.child.link),
            ));
        };
        if let Some(other) = parent_joint_of[c] {
            return Err(invalid(
                link_el(&j.child.link),
                format!(
                    "is the child of two joints, '{}' and '{}'",
                    robot.joints[other].name, j.name
                ),
            ));
        }
        parent_joint_of[c] = Some(k);
        children_of[p].push(k);
        joint_child.push(c);
    }

    // Root.
    let roots: Vec<usize> = (0..robot.links.len())
        .filter(|&l| parent_joint_of[l].is_none())
        .collect();
    if roots.len() > 1 {
        let names: Vec<String> = roots
            .iter()
            .map(|&l| format!("'{}'", robot.links[l].name))
            .collect();
        return Err(invalid(
            format!("links {}", names.join(", ")),
            format!(
                "{} root links (links that are no joint's child); a URDF tree has exactly one",
                roots.len()
            ),
        ));
    }
    if roots.is_empty() {
        // Every link has a parent: the joints form a cycle.
        return Err(cycle_error(robot, &parent_joint_of, 0));
    }
    let root_link = roots[0];
    let name = if robot.name.is_empty() {
        let root_name = &robot.links[root_link].name;
        w.warn(
            robot_el,
            format!("has no name; the model is named after its root link '{root_name}'"),
        )?;
        root_name.clone()
    } else {
        robot.name.clone()
    };

    // Validate everything before building.
    let inertias: Vec<Inertia> = robot
        .links
        .iter()
        .map(|l| link_inertia(l, w))
        .collect::<Result<_, _>>()?;
    let specs: Vec<JointSpec> = robot
        .joints
        .iter()
        .map(|j| joint_spec(j, w))
        .collect::<Result<_, _>>()?;

    // Depth-first construction.
    let mut model = Model::new(&name);
    let root_name = robot.links[root_link].name.as_str();
    let root_body = match root {
        RootJoint::FreeFlyer => model.add_joint(
            0,
            JointKind::FreeFlyer,
            "root_joint",
            root_name,
            Se3::identity(),
            inertias[root_link],
            (f64::NEG_INFINITY, f64::INFINITY),
            f64::INFINITY,
            f64::INFINITY,
        ),
        RootJoint::Fixed => {
            model.inertias[0] = model.inertias[0].add(&inertias[root_link]);
            0
        }
    };
    model.add_frame(Frame {
        name: root_name.to_string(),
        parent_joint: root_body,
        placement: Se3::identity(),
        kind: FrameKind::Body,
    });
    add_geometries(
        &mut model,
        &robot.links[root_link],
        root_body,
        &Se3::identity(),
        &materials,
    )?;

    let mut builder = Builder {
        robot,
        children_of: &children_of,
        joint_child: &joint_child,
        specs: &specs,
        inertias: &inertias,
        materials: &materials,
        visited: vec![false; robot.links.len()],
        model,
    };
    builder.visited[root_link] = true;
    builder.visit(root_link, root_body, Se3::identity())?;
    if let Some(l) = builder.visited.iter().position(|v| !v) {
        return Err(cycle_error(robot, &parent_joint_of, l));
    }
    Ok(builder.model)
}

/// Depth-first construction state.
struct Builder<'a> {
    robot: &'a urdf_rs::Robot,
    children_of: &'a [Vec<usize>],
    joint_child: &'a [usize],
    specs: &'a [JointSpec],
    inertias: &'a [Inertia],
    materials: &'a HashMap<&'a str, [f64; 4]>,
    visited: Vec<bool>,
    model: Model,
}

impl Builder<'_> {
    /// Add the subtree below `link`, whose frame is at `link_in_body` in the joint frame of
    /// `body`. Recursion depth is the depth of the URDF tree.
    fn visit(
        &mut self,
        link: usize,
        body: JointIndex,
        link_in_body: Se3,
    ) -> Result<(), ModelError> {
        let robot = self.robot;
        for &jk in &self.children_of[link] {
            let joint = &robot.joints[jk];
            let child = self.joint_child[jk];
            self.visited[child] = true;
            let spec = &self.specs[jk];
            let child_name = robot.links[child].name.as_str();
            let joint_in_body = link_in_body.mul(&spec.placement);
            match spec.kind {
                None => {
                    self.model.add_frame(Frame {
                        name: joint.name.clone(),
                        parent_joint: body,
                        placement: joint_in_body,
                        kind: FrameKind::FixedJoint,
                    });
                    self.model.add_frame(Frame {
                        name: child_name.to_string(),
                        parent_joint: body,
                        placement: joint_in_body,
                        kind: FrameKind::Body,
                    });
                    self.model.inertias[body] = self.model.inertias[body]
                        .add(&self.inertias[child].se3_action(&joint_in_body));
                    add_geometries(
                        &mut self.model,
                        &robot.links[child],
                        body,
                        &joint_in_body,
                        self.materials,
                    )?;
                    self.visit(child, body, joint_in_body)?;
                }
                Some(kind) => {
                    let id = self.model.add_joint(
                        body,
                        kind,
                        &joint.name,
                        child_name,
                        joint_in_body,
                        self.inertias[child],
                        spec.limits,
                        spec.velocity,
                        spec.effort,
                    );
                    self.model.add_frame(Frame {
                        name: child_name.to_string(),
                        parent_joint: id,
                        placement: Se3::identity(),
                        kind: FrameKind::Body,
                    });
                    add_geometries(
                        &mut self.model,
                        &robot.links[child],
                        id,
                        &Se3::identity(),
                        self.materials,
                    )?;
                    self.visit(child, id, Se3::identity())?;
                }
            }
        }
        Ok(())
    }
}

/// The error for a cycle reached from `start` by following parent joints (every link on a
/// cycle has exactly one parent joint, so the walk must loop).
fn cycle_error(
    robot: &urdf_rs::Robot,
    parent_joint_of: &[Option<usize>],
    start: usize,
) -> ModelError {
    let link_idx: HashMap<&str, usize> = robot
        .links
        .iter()
        .enumerate()
        .map(|(k, l)| (l.name.as_str(), k))
        .collect();
    let mut seen = vec![false; robot.links.len()];
    let mut l = start;
    // Walk up until a link repeats: that link is on the cycle.
    while !seen[l] {
        seen[l] = true;
        match parent_joint_of[l] {
            Some(j) => l = link_idx[robot.joints[j].parent.link.as_str()],
            None => break,
        }
    }
    let first = l;
    let mut links = Vec::new();
    let mut joints = Vec::new();
    loop {
        links.push(format!("'{}'", robot.links[l].name));
        let Some(j) = parent_joint_of[l] else { break };
        joints.push(format!("'{}'", robot.joints[j].name));
        l = link_idx[robot.joints[j].parent.link.as_str()];
        if l == first {
            break;
        }
    }
    ModelError::Invalid {
        element: format!("links {}", links.join(", ")),
        message: format!(
            "form a cycle through joints {} (a URDF must be a tree)",
            joints.join(", ")
        ),
    }
}
