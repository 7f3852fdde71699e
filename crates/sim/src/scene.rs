//! Scenes as data: a TOML file describing the ground, static obstacles, walls with doors,
//! free rigid objects, the robot and its sensors.
//!
//! Every table is parsed with `#[serde(deny_unknown_fields)]`, so a misspelt key is an
//! error naming it; [`Scene::validate`] then rejects impossible values (negative sizes,
//! NaN, `mass <= 0`, friction < 0, restitution outside `[0, 1]`) with the dotted key of the
//! culprit, e.g. `object[1].mass`. Relative paths (URDF, posture, armature) are resolved
//! against the scene file's directory by [`Scene::from_file`].
//!
//! ```toml
//! [ground]
//! friction = 0.8
//! restitution = 0.2
//!
//! [[wall]]
//! name = "front"
//! position = [3.0, 0.0, 0.0]   # centre of the wall's base
//! yaw = 1.5707963
//! width = 6.0
//! height = 2.0
//! thickness = 0.1
//! door_width = 0.9
//! door_height = 2.0
//! door_offset = 0.5            # door centre, along the wall from its centre
//!
//! [[object]]
//! name = "ball"
//! shape = { type = "sphere", radius = 0.1 }
//! density = 200.0
//! position = [1.0, 0.0, 0.5]
//! ```

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{SimError, invalid};

fn default_gravity() -> [f64; 3] {
    [0.0, 0.0, -9.81]
}
fn default_friction() -> f64 {
    0.8
}
fn default_restitution() -> f64 {
    0.3
}
fn default_grey() -> [f64; 4] {
    [0.7, 0.7, 0.7, 1.0]
}
fn default_texture() -> String {
    "plain".into()
}
fn default_identity_quat() -> [f64; 4] {
    [1.0, 0.0, 0.0, 0.0]
}

/// A scene: the whole simulated world.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Scene name (free text).
    #[serde(default)]
    pub name: String,
    /// Gravity in the world frame (m/s^2); default (0, 0, -9.81).
    #[serde(default = "default_gravity")]
    pub gravity: [f64; 3],
    /// Simulation settings (time step, substeps).
    #[serde(default)]
    pub simulation: SimulationSettings,
    /// The ground plane `z = height`.
    #[serde(default)]
    pub ground: Ground,
    /// Parameters of the compliant contact model.
    #[serde(default)]
    pub contact: ContactSettings,
    /// Static boxes.
    #[serde(default, rename = "box")]
    pub boxes: Vec<StaticBox>,
    /// Static spheres.
    #[serde(default, rename = "sphere")]
    pub spheres: Vec<StaticSphere>,
    /// Static cylinders (axis along the local z).
    #[serde(default, rename = "cylinder")]
    pub cylinders: Vec<StaticCylinder>,
    /// Walls (with optional rectangular door openings), expanded into static boxes.
    #[serde(default, rename = "wall")]
    pub walls: Vec<Wall>,
    /// Free rigid objects.
    #[serde(default, rename = "object")]
    pub objects: Vec<ObjectSpec>,
    /// The robot; `None` for a scene of objects only.
    #[serde(default)]
    pub robot: Option<RobotSpec>,
    /// Sensor noise models.
    #[serde(default)]
    pub sensors: SensorSettings,
    /// Cameras (poses, intrinsics, distortion, noise), rendered by [`crate::render`].
    #[serde(default, rename = "camera")]
    pub cameras: Vec<CameraSpec>,
}

/// Integration settings.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SimulationSettings {
    /// Time step (s), default 1 ms.
    #[serde(default = "SimulationSettings::default_dt")]
    pub dt: f64,
    /// Number of substeps per step (>= 1): the dynamics are integrated with `dt / substeps`.
    #[serde(default = "SimulationSettings::default_substeps")]
    pub substeps: usize,
}
impl SimulationSettings {
    fn default_dt() -> f64 {
        1e-3
    }
    fn default_substeps() -> usize {
        1
    }
}
impl Default for SimulationSettings {
    fn default() -> Self {
        Self {
            dt: Self::default_dt(),
            substeps: Self::default_substeps(),
        }
    }
}

/// Surface appearance, used by the renderer ([`crate::render`]; unused by the dynamics).
///
/// The surface colour is `color` times the texture. Textures are tiled: one tile spans
/// `texture_scale` metres along each of the surface's two texture axes (a box face's
/// in-plane axes, the ground's world x and y, a cylinder's circumference and length).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Appearance {
    /// RGBA colour in [0, 1] (alpha is kept but not rendered); default grey
    /// `[0.7, 0.7, 0.7, 1]`. It multiplies the texture: use white to show an image
    /// texture unchanged.
    #[serde(default = "default_grey")]
    pub color: [f64; 4],
    /// Procedural texture, one of [`TEXTURE_NAMES`] (`plain`, `checker`, `noise`,
    /// `speckle`, `wood`, `plaster`, `bricks`); default `plain`. Ignored when
    /// `texture_image` is given.
    #[serde(default = "default_texture")]
    pub texture: String,
    /// Seed of a procedural texture (default 0).
    #[serde(default)]
    pub texture_seed: u64,
    /// Metres per texture tile (default 1 m; > 0).
    #[serde(default = "default_texture_scale")]
    pub texture_scale: f64,
    /// An image file (PNG) used as the texture instead of the procedural one, one image per
    /// tile; a relative path is resolved against the scene file's directory by
    /// [`Scene::from_file`]. Default none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub texture_image: Option<PathBuf>,
}
impl Default for Appearance {
    fn default() -> Self {
        Self {
            color: default_grey(),
            texture: default_texture(),
            texture_seed: 0,
            texture_scale: default_texture_scale(),
            texture_image: None,
        }
    }
}

/// The names of the procedural textures (see [`crate::render::texture`]).
pub const TEXTURE_NAMES: [&str; 7] = [
    "plain", "checker", "noise", "speckle", "wood", "plaster", "bricks",
];

fn default_texture_scale() -> f64 {
    1.0
}

/// The ground plane.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Ground {
    /// Height of the plane (m).
    #[serde(default)]
    pub height: f64,
    /// Coulomb friction coefficient.
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// Coefficient of restitution in [0, 1].
    #[serde(default = "default_restitution")]
    pub restitution: f64,
    /// Appearance.
    #[serde(default)]
    pub appearance: Appearance,
}
impl Default for Ground {
    fn default() -> Self {
        Self {
            height: 0.0,
            friction: default_friction(),
            restitution: default_restitution(),
            appearance: Appearance::default(),
        }
    }
}

/// Parameters of the compliant contact model (see [`crate::contact`]).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ContactSettings {
    /// Hunt–Crossley stiffness `k` in `f_n = k δ^1.5 (1 + d δ̇)` (N / m^1.5).
    #[serde(default = "ContactSettings::default_stiffness")]
    pub stiffness: f64,
    /// Lower bound of the impact speed used to derive the dissipation `d` from the
    /// restitution (m/s).
    #[serde(default = "ContactSettings::default_min_impact_speed")]
    pub min_impact_speed: f64,
    /// Upper bound of the dissipation `d` (s/m).
    #[serde(default = "ContactSettings::default_max_dissipation")]
    pub max_dissipation: f64,
    /// Stick length `l` of the tangential spring: `k_t = f_n / l` (m).
    #[serde(default = "ContactSettings::default_stick_length")]
    pub stick_length: f64,
    /// Tangential damping per unit normal force: `c_t = f_n d_t` (s/m).
    #[serde(default = "ContactSettings::default_tangential_damping")]
    pub tangential_damping: f64,
}
impl ContactSettings {
    fn default_stiffness() -> f64 {
        2.0e6
    }
    fn default_min_impact_speed() -> f64 {
        0.2
    }
    fn default_max_dissipation() -> f64 {
        30.0
    }
    fn default_stick_length() -> f64 {
        2.0e-4
    }
    fn default_tangential_damping() -> f64 {
        5.0
    }
}
impl Default for ContactSettings {
    fn default() -> Self {
        Self {
            stiffness: Self::default_stiffness(),
            min_impact_speed: Self::default_min_impact_speed(),
            max_dissipation: Self::default_max_dissipation(),
            stick_length: Self::default_stick_length(),
            tangential_damping: Self::default_tangential_damping(),
        }
    }
}

/// A static box.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StaticBox {
    /// Name.
    #[serde(default)]
    pub name: String,
    /// Full side lengths (m).
    pub size: [f64; 3],
    /// Centre (m).
    pub position: [f64; 3],
    /// Orientation as URDF roll, pitch, yaw (rad).
    #[serde(default)]
    pub rpy: [f64; 3],
    /// Friction coefficient.
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// Restitution.
    #[serde(default = "default_restitution")]
    pub restitution: f64,
    /// Appearance.
    #[serde(default)]
    pub appearance: Appearance,
}

/// A static sphere.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StaticSphere {
    /// Name.
    #[serde(default)]
    pub name: String,
    /// Radius (m).
    pub radius: f64,
    /// Centre (m).
    pub position: [f64; 3],
    /// Friction coefficient.
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// Restitution.
    #[serde(default = "default_restitution")]
    pub restitution: f64,
    /// Appearance.
    #[serde(default)]
    pub appearance: Appearance,
}

/// A static cylinder, axis along its local z.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StaticCylinder {
    /// Name.
    #[serde(default)]
    pub name: String,
    /// Radius (m).
    pub radius: f64,
    /// Full length (m).
    pub length: f64,
    /// Centre (m).
    pub position: [f64; 3],
    /// Orientation (roll, pitch, yaw) (rad).
    #[serde(default)]
    pub rpy: [f64; 3],
    /// Friction coefficient.
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// Restitution.
    #[serde(default = "default_restitution")]
    pub restitution: f64,
    /// Appearance.
    #[serde(default)]
    pub appearance: Appearance,
}

/// A wall standing on the ground, with an optional rectangular door opening; expanded into
/// up to three static boxes by [`Wall::boxes`] (left of the door, right of it, lintel).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Wall {
    /// Name (the boxes are named `<name>.left`, `<name>.right`, `<name>.lintel`).
    #[serde(default)]
    pub name: String,
    /// Centre of the wall's base (m); the wall rises from `position.z`.
    pub position: [f64; 3],
    /// Heading of the wall's length axis about z (rad): 0 = the wall runs along x.
    #[serde(default)]
    pub yaw: f64,
    /// Length (m).
    pub width: f64,
    /// Height (m).
    pub height: f64,
    /// Thickness (m).
    pub thickness: f64,
    /// Door width (m); 0 = no door.
    #[serde(default)]
    pub door_width: f64,
    /// Door height (m).
    #[serde(default)]
    pub door_height: f64,
    /// Door centre along the wall, from the wall's centre (m).
    #[serde(default)]
    pub door_offset: f64,
    /// Friction.
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// Restitution.
    #[serde(default = "default_restitution")]
    pub restitution: f64,
    /// Appearance.
    #[serde(default)]
    pub appearance: Appearance,
}

impl Wall {
    /// The static boxes that make up this wall (1 without a door, 2 or 3 with one).
    pub fn boxes(&self) -> Vec<StaticBox> {
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        let base = Vector3::from(self.position);
        let mk = |name: &str, along: f64, len: f64, z0: f64, h: f64| StaticBox {
            name: format!("{}.{}", self.name, name),
            size: [len, self.thickness, h],
            position: [
                base.x + c * along,
                base.y + s * along,
                base.z + z0 + 0.5 * h,
            ],
            rpy: [0.0, 0.0, self.yaw],
            friction: self.friction,
            restitution: self.restitution,
            appearance: self.appearance.clone(),
        };
        if self.door_width <= 0.0 || self.door_height <= 0.0 {
            return vec![mk("wall", 0.0, self.width, 0.0, self.height)];
        }
        let half = 0.5 * self.width;
        let d0 = self.door_offset - 0.5 * self.door_width;
        let d1 = self.door_offset + 0.5 * self.door_width;
        let mut out = Vec::new();
        if d0 > -half + 1e-9 {
            let len = d0 + half;
            out.push(mk("left", -half + 0.5 * len, len, 0.0, self.height));
        }
        if d1 < half - 1e-9 {
            let len = half - d1;
            out.push(mk("right", d1 + 0.5 * len, len, 0.0, self.height));
        }
        if self.door_height < self.height - 1e-9 {
            out.push(mk(
                "lintel",
                self.door_offset,
                self.door_width,
                self.door_height,
                self.height - self.door_height,
            ));
        }
        out
    }
}

/// Shape of a free object.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ObjectShape {
    /// A sphere (a ball).
    Sphere {
        /// Radius (m).
        radius: f64,
    },
    /// A box.
    Box {
        /// Full side lengths (m).
        size: [f64; 3],
    },
    /// A capsule along the local z (a bar): cylinder of `length` plus two hemispherical caps.
    Capsule {
        /// Radius (m).
        radius: f64,
        /// Length of the cylindrical part (m).
        length: f64,
    },
}

impl ObjectShape {
    /// Volume (m^3).
    pub fn volume(&self) -> f64 {
        use std::f64::consts::PI;
        match self {
            ObjectShape::Sphere { radius } => 4.0 / 3.0 * PI * radius.powi(3),
            ObjectShape::Box { size } => size[0] * size[1] * size[2],
            ObjectShape::Capsule { radius, length } => {
                PI * radius * radius * length + 4.0 / 3.0 * PI * radius.powi(3)
            }
        }
    }

    /// Rotational inertia about the centre of mass for a uniform solid of mass `m`.
    pub fn inertia(&self, m: f64) -> Matrix3<f64> {
        use std::f64::consts::PI;
        match self {
            ObjectShape::Sphere { radius } => Matrix3::identity() * (0.4 * m * radius * radius),
            ObjectShape::Box { size } => {
                let [a, b, c] = *size;
                Matrix3::from_diagonal(&Vector3::new(
                    m / 12.0 * (b * b + c * c),
                    m / 12.0 * (a * a + c * c),
                    m / 12.0 * (a * a + b * b),
                ))
            }
            ObjectShape::Capsule { radius, length } => {
                // Cylinder + two hemispheres (parallel-axis theorem for the caps).
                let (r, h) = (*radius, *length);
                let vc = PI * r * r * h;
                let vs = 4.0 / 3.0 * PI * r.powi(3);
                let rho = m / (vc + vs);
                let mc = rho * vc;
                let ms = rho * vs;
                let izz = mc * r * r / 2.0 + ms * 2.0 * r * r / 5.0;
                let ixx = mc * (h * h / 12.0 + r * r / 4.0)
                    + ms * (2.0 * r * r / 5.0 + h * h / 4.0 + 3.0 * h * r / 8.0);
                Matrix3::from_diagonal(&Vector3::new(ixx, ixx, izz))
            }
        }
    }
}

/// A free rigid object.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// Name.
    #[serde(default)]
    pub name: String,
    /// Shape.
    pub shape: ObjectShape,
    /// Mass (kg); give this or `density`.
    #[serde(default)]
    pub mass: Option<f64>,
    /// Density (kg/m^3); give this or `mass`.
    #[serde(default)]
    pub density: Option<f64>,
    /// Initial position of the centre (m).
    pub position: [f64; 3],
    /// Initial orientation, quaternion (w, x, y, z).
    #[serde(default = "default_identity_quat")]
    pub orientation: [f64; 4],
    /// Initial linear velocity, world (m/s).
    #[serde(default)]
    pub velocity: [f64; 3],
    /// Initial angular velocity, world (rad/s).
    #[serde(default)]
    pub angular_velocity: [f64; 3],
    /// Friction coefficient.
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// Restitution.
    #[serde(default = "default_restitution")]
    pub restitution: f64,
    /// Appearance.
    #[serde(default)]
    pub appearance: Appearance,
    /// A string from a fixed point to the object's centre (a hung ball: a pendulum).
    #[serde(default)]
    pub tether: Option<TetherSpec>,
}

/// A string from a fixed anchor to an object's centre: it pulls when stretched beyond its
/// length (a stiff spring with damping along it) and is slack otherwise.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TetherSpec {
    /// The fixed end, world (m).
    pub anchor: [f64; 3],
    /// Length (m); omitted: the initial distance from the anchor to the centre.
    #[serde(default)]
    pub length: Option<f64>,
    /// Stiffness when stretched (N/m). Default 2000 (0.15 mm of stretch under a 30 g
    /// ball's weight).
    #[serde(default = "default_tether_stiffness")]
    pub stiffness: f64,
    /// Damping of the stretching speed (N s/m). Default 2.
    #[serde(default = "default_tether_damping")]
    pub damping: f64,
}

fn default_tether_stiffness() -> f64 {
    2000.0
}

fn default_tether_damping() -> f64 {
    2.0
}

impl ObjectSpec {
    /// The object's mass: `mass`, or `density * volume`.
    pub fn resolved_mass(&self) -> f64 {
        match (self.mass, self.density) {
            (Some(m), _) => m,
            (None, Some(rho)) => rho * self.shape.volume(),
            (None, None) => f64::NAN,
        }
    }
    /// Initial orientation as a unit quaternion.
    pub fn quaternion(&self) -> UnitQuaternion<f64> {
        let [w, x, y, z] = self.orientation;
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z))
    }
}

/// PD gains of a group of joints: every joint whose name starts with `joints`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ServoGroup {
    /// Joint-name prefix (`"RLEG"`, `"CHEST_JOINT1"`, `""` for all).
    pub joints: String,
    /// Proportional gain (N m / rad).
    pub kp: f64,
    /// Derivative gain (N m s / rad).
    pub kd: f64,
}

/// The robot of a scene.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// URDF file (relative to the scene file).
    pub urdf: PathBuf,
    /// Initial posture file (model::posture format; relative to the scene file).
    pub posture: PathBuf,
    /// Armature file (model::posture::Armature format); omitted = no armature.
    #[serde(default)]
    pub armature: Option<PathBuf>,
    /// Base position override (m); default: the posture's, lifted so the lowest contact
    /// point touches the ground when `place_on_ground`.
    #[serde(default)]
    pub base_position: Option<[f64; 3]>,
    /// Base orientation override (w, x, y, z).
    #[serde(default)]
    pub base_orientation: Option<[f64; 4]>,
    /// Put the lowest contact point at the ground height at start (default true).
    #[serde(default = "RobotSpec::default_true")]
    pub place_on_ground: bool,
    /// Links whose collision geometry takes part in contact (box corners, sphere centres,
    /// cylinder rim points). Default: feet, shins, wrists and grippers of HRP-2.
    #[serde(default = "RobotSpec::default_contact_links")]
    pub contact_links: Vec<String>,
    /// Sample points per cylinder rim.
    #[serde(default = "RobotSpec::default_rim_points")]
    pub cylinder_rim_points: usize,
    /// Spacing (m) of extra contact points sampled on the contact links' boxes (a grid on
    /// every face) and cylinders (rings between the rims), tested against every target but
    /// the ground: they detect an obstacle's edge against a face or a shin, which corners
    /// and rims alone miss. Default 0 (off): corners and rims only.
    #[serde(default)]
    pub surface_sample_spacing: f64,
    /// Robot self-collision between the links of `self_collision_links` that are on
    /// different kinematic branches (neither an ancestor of the other), with the same
    /// contact law as every other pair. Default false (off): it costs time every step.
    #[serde(default)]
    pub self_collision: bool,
    /// Links taking part in self-collision. Default: thighs, shins and feet of HRP-2.
    #[serde(default = "RobotSpec::default_self_collision_links")]
    pub self_collision_links: Vec<String>,
    /// Spacing (m) of the contact points sampled on the self-collision links' boxes and
    /// cylinders (corners and rims always included). Default 0.03.
    #[serde(default = "RobotSpec::default_self_collision_spacing")]
    pub self_collision_spacing: f64,
    /// Friction of the robot's surfaces (soles).
    #[serde(default = "RobotSpec::default_robot_friction")]
    pub friction: f64,
    /// Restitution of the robot's surfaces.
    #[serde(default = "RobotSpec::default_robot_restitution")]
    pub restitution: f64,
    /// PD gains, first matching group wins; joints without a group get the last group's.
    #[serde(default = "RobotSpec::default_servo")]
    pub servo: Vec<ServoGroup>,
}
impl RobotSpec {
    fn default_true() -> bool {
        true
    }
    fn default_contact_links() -> Vec<String> {
        [
            "RLEG_LINK5",
            "LLEG_LINK5",
            "RLEG_LINK3",
            "LLEG_LINK3",
            "RARM_LINK5",
            "LARM_LINK5",
            "RARM_LINK6",
            "LARM_LINK6",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    }
    fn default_self_collision_links() -> Vec<String> {
        [
            "RLEG_LINK2",
            "RLEG_LINK3",
            "RLEG_LINK5",
            "LLEG_LINK2",
            "LLEG_LINK3",
            "LLEG_LINK5",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    }
    fn default_self_collision_spacing() -> f64 {
        0.03
    }
    fn default_rim_points() -> usize {
        6
    }
    fn default_robot_friction() -> f64 {
        1.0
    }
    fn default_robot_restitution() -> f64 {
        0.2
    }
    /// Default gains: stiff legs, softer upper body (with HRP-2's large armature the joint
    /// inertias are 4-100 kg m^2, so these are near critically damped).
    pub fn default_servo() -> Vec<ServoGroup> {
        let g = |j: &str, kp: f64, kd: f64| ServoGroup {
            joints: j.into(),
            kp,
            kd,
        };
        vec![
            g("RLEG", 2.0e4, 400.0),
            g("LLEG", 2.0e4, 400.0),
            g("CHEST", 1.0e4, 400.0),
            g("HEAD", 1.0e3, 30.0),
            g("RARM", 3.0e3, 150.0),
            g("LARM", 3.0e3, 150.0),
            g("", 1.0e3, 50.0),
        ]
    }
}

/// A noise model: additive bias + white Gaussian noise with standard deviation `std`.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct Noise {
    /// Standard deviation of the white noise.
    #[serde(default)]
    pub std: f64,
    /// Constant bias (same unit).
    #[serde(default)]
    pub bias: f64,
}

/// Noise models of the robot's sensors.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SensorSettings {
    /// Seed of the noise generator (overridden by the CLI's `--seed`).
    #[serde(default)]
    pub seed: u64,
    /// Encoder resolution (rad per count); 0 = no quantisation.
    #[serde(default = "SensorSettings::default_encoder_resolution")]
    pub encoder_resolution: f64,
    /// Encoder noise (rad).
    #[serde(default)]
    pub encoder: Noise,
    /// Force noise of the F/T sensors (N).
    #[serde(default = "SensorSettings::default_force")]
    pub force: Noise,
    /// Torque noise of the F/T sensors (N m).
    #[serde(default = "SensorSettings::default_torque")]
    pub torque: Noise,
    /// Gyro noise (rad/s); bias is applied to each axis.
    #[serde(default = "SensorSettings::default_gyro")]
    pub gyro: Noise,
    /// Accelerometer noise (m/s^2).
    #[serde(default = "SensorSettings::default_accel")]
    pub accelerometer: Noise,
}
impl SensorSettings {
    fn default_encoder_resolution() -> f64 {
        // 4000 counts per motor turn (quadrature), times a gear ratio of ~200.
        2.0 * std::f64::consts::PI / (4000.0 * 200.0)
    }
    fn default_force() -> Noise {
        Noise {
            std: 1.0,
            bias: 0.0,
        }
    }
    fn default_torque() -> Noise {
        Noise {
            std: 0.05,
            bias: 0.0,
        }
    }
    fn default_gyro() -> Noise {
        Noise {
            std: 0.002,
            bias: 0.0005,
        }
    }
    fn default_accel() -> Noise {
        Noise {
            std: 0.02,
            bias: 0.01,
        }
    }
}
impl Default for SensorSettings {
    fn default() -> Self {
        Self {
            seed: 0,
            encoder_resolution: Self::default_encoder_resolution(),
            encoder: Noise::default(),
            force: Self::default_force(),
            torque: Self::default_torque(),
            gyro: Self::default_gyro(),
            accelerometer: Self::default_accel(),
        }
    }
}

/// A camera: pose from a robot frame, pinhole intrinsics, frame rate. The camera frame
/// follows the URDF's body convention (x along the optical axis, y left, z up); see
/// [`crate::camera`] for the optical-frame conversion, [`crate::render`] for the images.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Name.
    pub name: String,
    /// Robot frame carrying the camera (e.g. `camera_left`).
    pub frame: String,
    /// Focal length in x (px).
    pub fx: f64,
    /// Focal length in y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Frame rate (Hz).
    pub rate: f64,
    /// Lens distortion, ROS `plumb_bob` order `[k1, k2, p1, p2, k3]`; default none. The
    /// renderer draws a distorted image (see [`crate::render`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion: Option<[f64; 5]>,
    /// Standard deviation of the additive Gaussian pixel noise, in 8-bit grey levels
    /// (default 0: none); seeded by the sensor seed and the camera's index.
    #[serde(default)]
    pub noise_std: f64,
    /// Near clipping distance along the optical axis (m), default 0.02.
    #[serde(default = "CameraSpec::default_near")]
    pub near: f64,
    /// Far distance (m): nothing farther is drawn (depth = infinity), default 100.
    #[serde(default = "CameraSpec::default_far")]
    pub far: f64,
}

impl CameraSpec {
    fn default_near() -> f64 {
        0.02
    }
    fn default_far() -> f64 {
        100.0
    }
}

impl Scene {
    /// Parse a scene from TOML text (paths stay as written) and validate it.
    ///
    /// # Errors
    /// [`SimError::SceneParse`] for TOML errors and unknown keys,
    /// [`SimError::InvalidValue`] for impossible values.
    pub fn from_toml_str(text: &str) -> Result<Scene, SimError> {
        Self::parse(text, "<string>")
    }

    fn parse(text: &str, file: &str) -> Result<Scene, SimError> {
        let scene: Scene = toml::from_str(text).map_err(|e| SimError::SceneParse {
            file: file.to_string(),
            message: e.to_string(),
        })?;
        scene.validate()?;
        Ok(scene)
    }

    /// Read, parse and validate a scene file; relative robot paths are resolved against
    /// the file's directory. The file is found by [`assets::read`]: a path on disk
    /// (relative to the working directory), else the data directory of
    /// `WALKVISION_DATA`, else the built-in scene of that name (`scenes/empty_room.toml`,
    /// or `builtin:scenes/empty_room.toml` explicitly), whose robot is the built-in HRP-2.
    ///
    /// # Errors
    /// [`SimError::Asset`], and those of [`Scene::from_toml_str`].
    pub fn from_file(path: impl AsRef<Path>) -> Result<Scene, SimError> {
        let file = assets::read(path.as_ref())?;
        let mut scene = Self::parse(&file.text, &file.name())?;
        if let Some(r) = scene.robot.as_mut() {
            let fix = |p: &mut PathBuf| *p = file.join(p);
            fix(&mut r.urdf);
            fix(&mut r.posture);
            if let Some(a) = r.armature.as_mut() {
                fix(a);
            }
        }
        for a in scene.appearances_mut() {
            if let Some(p) = a.texture_image.as_mut() {
                *p = file.join(p);
            }
        }
        Ok(scene)
    }

    /// Every appearance of the scene (ground, boxes, spheres, cylinders, walls, objects).
    fn appearances_mut(&mut self) -> impl Iterator<Item = &mut Appearance> {
        std::iter::once(&mut self.ground.appearance)
            .chain(self.boxes.iter_mut().map(|b| &mut b.appearance))
            .chain(self.spheres.iter_mut().map(|b| &mut b.appearance))
            .chain(self.cylinders.iter_mut().map(|b| &mut b.appearance))
            .chain(self.walls.iter_mut().map(|b| &mut b.appearance))
            .chain(self.objects.iter_mut().map(|b| &mut b.appearance))
    }

    /// All static boxes: the `[[box]]` tables followed by the walls' boxes.
    pub fn all_static_boxes(&self) -> Vec<StaticBox> {
        let mut out = self.boxes.clone();
        for w in &self.walls {
            out.extend(w.boxes());
        }
        out
    }

    /// Check every value; the error names the key.
    ///
    /// # Errors
    /// [`SimError::InvalidValue`].
    pub fn validate(&self) -> Result<(), SimError> {
        finite3("gravity", &self.gravity)?;
        positive("simulation.dt", self.simulation.dt)?;
        if self.simulation.substeps == 0 {
            return Err(invalid("simulation.substeps", "must be >= 1"));
        }
        finite("ground.height", self.ground.height)?;
        surface("ground", self.ground.friction, self.ground.restitution)?;
        appearance("ground", &self.ground.appearance)?;
        let c = &self.contact;
        if let Some(r) = &self.robot
            && !(r.surface_sample_spacing.is_finite() && r.surface_sample_spacing >= 0.0)
        {
            return Err(invalid(
                "robot.surface_sample_spacing",
                format!("must be finite and >= 0, got {}", r.surface_sample_spacing),
            ));
        }
        if let Some(r) = &self.robot
            && !(r.self_collision_spacing.is_finite() && r.self_collision_spacing > 0.0)
        {
            return Err(invalid(
                "robot.self_collision_spacing",
                format!("must be finite and > 0, got {}", r.self_collision_spacing),
            ));
        }
        positive("contact.stiffness", c.stiffness)?;
        positive("contact.min_impact_speed", c.min_impact_speed)?;
        positive("contact.max_dissipation", c.max_dissipation)?;
        positive("contact.stick_length", c.stick_length)?;
        non_negative("contact.tangential_damping", c.tangential_damping)?;
        for (i, b) in self.boxes.iter().enumerate() {
            let k = format!("box[{i}]");
            sizes(&format!("{k}.size"), &b.size)?;
            finite3(&format!("{k}.position"), &b.position)?;
            finite3(&format!("{k}.rpy"), &b.rpy)?;
            surface(&k, b.friction, b.restitution)?;
            appearance(&k, &b.appearance)?;
        }
        for (i, s) in self.spheres.iter().enumerate() {
            let k = format!("sphere[{i}]");
            positive(&format!("{k}.radius"), s.radius)?;
            finite3(&format!("{k}.position"), &s.position)?;
            surface(&k, s.friction, s.restitution)?;
            appearance(&k, &s.appearance)?;
        }
        for (i, s) in self.cylinders.iter().enumerate() {
            let k = format!("cylinder[{i}]");
            positive(&format!("{k}.radius"), s.radius)?;
            positive(&format!("{k}.length"), s.length)?;
            finite3(&format!("{k}.position"), &s.position)?;
            finite3(&format!("{k}.rpy"), &s.rpy)?;
            surface(&k, s.friction, s.restitution)?;
            appearance(&k, &s.appearance)?;
        }
        for (i, w) in self.walls.iter().enumerate() {
            let k = format!("wall[{i}]");
            finite3(&format!("{k}.position"), &w.position)?;
            finite(&format!("{k}.yaw"), w.yaw)?;
            positive(&format!("{k}.width"), w.width)?;
            positive(&format!("{k}.height"), w.height)?;
            positive(&format!("{k}.thickness"), w.thickness)?;
            non_negative(&format!("{k}.door_width"), w.door_width)?;
            non_negative(&format!("{k}.door_height"), w.door_height)?;
            finite(&format!("{k}.door_offset"), w.door_offset)?;
            if w.door_width > 0.0 {
                if w.door_offset - 0.5 * w.door_width < -0.5 * w.width - 1e-9
                    || w.door_offset + 0.5 * w.door_width > 0.5 * w.width + 1e-9
                {
                    return Err(invalid(
                        format!("{k}.door_offset"),
                        "the door does not fit inside the wall's width",
                    ));
                }
                if w.door_height > w.height + 1e-9 {
                    return Err(invalid(
                        format!("{k}.door_height"),
                        "door higher than the wall",
                    ));
                }
            }
            surface(&k, w.friction, w.restitution)?;
            appearance(&k, &w.appearance)?;
        }
        for (i, o) in self.objects.iter().enumerate() {
            let k = format!("object[{i}]");
            match &o.shape {
                ObjectShape::Sphere { radius } => positive(&format!("{k}.shape.radius"), *radius)?,
                ObjectShape::Box { size } => sizes(&format!("{k}.shape.size"), size)?,
                ObjectShape::Capsule { radius, length } => {
                    positive(&format!("{k}.shape.radius"), *radius)?;
                    non_negative(&format!("{k}.shape.length"), *length)?;
                }
            }
            match (o.mass, o.density) {
                (Some(_), Some(_)) => {
                    return Err(invalid(
                        format!("{k}.mass"),
                        "give mass or density, not both",
                    ));
                }
                (None, None) => {
                    return Err(invalid(format!("{k}.mass"), "give mass or density"));
                }
                (Some(m), None) => positive(&format!("{k}.mass"), m)?,
                (None, Some(d)) => positive(&format!("{k}.density"), d)?,
            }
            finite3(&format!("{k}.position"), &o.position)?;
            finite3(&format!("{k}.velocity"), &o.velocity)?;
            finite3(&format!("{k}.angular_velocity"), &o.angular_velocity)?;
            quat(&format!("{k}.orientation"), &o.orientation)?;
            surface(&k, o.friction, o.restitution)?;
            appearance(&k, &o.appearance)?;
            if let Some(t) = &o.tether {
                finite3(&format!("{k}.tether.anchor"), &t.anchor)?;
                if let Some(l) = t.length {
                    positive(&format!("{k}.tether.length"), l)?;
                }
                positive(&format!("{k}.tether.stiffness"), t.stiffness)?;
                non_negative(&format!("{k}.tether.damping"), t.damping)?;
            }
        }
        if let Some(r) = &self.robot {
            if let Some(p) = &r.base_position {
                finite3("robot.base_position", p)?;
            }
            if let Some(q) = &r.base_orientation {
                quat("robot.base_orientation", q)?;
            }
            surface("robot", r.friction, r.restitution)?;
            if r.servo.is_empty() {
                return Err(invalid("robot.servo", "at least one group is needed"));
            }
            for (i, g) in r.servo.iter().enumerate() {
                non_negative(&format!("robot.servo[{i}].kp"), g.kp)?;
                non_negative(&format!("robot.servo[{i}].kd"), g.kd)?;
            }
        }
        let s = &self.sensors;
        non_negative("sensors.encoder_resolution", s.encoder_resolution)?;
        for (name, n) in [
            ("encoder", &s.encoder),
            ("force", &s.force),
            ("torque", &s.torque),
            ("gyro", &s.gyro),
            ("accelerometer", &s.accelerometer),
        ] {
            non_negative(&format!("sensors.{name}.std"), n.std)?;
            finite(&format!("sensors.{name}.bias"), n.bias)?;
        }
        for (i, c) in self.cameras.iter().enumerate() {
            let k = format!("camera[{i}]");
            positive(&format!("{k}.fx"), c.fx)?;
            positive(&format!("{k}.fy"), c.fy)?;
            finite(&format!("{k}.cx"), c.cx)?;
            finite(&format!("{k}.cy"), c.cy)?;
            if c.width == 0 || c.height == 0 {
                return Err(invalid(format!("{k}.width"), "image size must be > 0"));
            }
            positive(&format!("{k}.rate"), c.rate)?;
            if let Some(d) = &c.distortion {
                for v in d {
                    finite(&format!("{k}.distortion"), *v)?;
                }
            }
            non_negative(&format!("{k}.noise_std"), c.noise_std)?;
            positive(&format!("{k}.near"), c.near)?;
            positive(&format!("{k}.far"), c.far)?;
            if c.far <= c.near {
                return Err(invalid(
                    format!("{k}.far"),
                    format!("{} must be greater than near = {}", c.far, c.near),
                ));
            }
        }
        Ok(())
    }
}

fn finite(key: &str, x: f64) -> Result<(), SimError> {
    if x.is_finite() {
        Ok(())
    } else {
        Err(invalid(key, format!("{x} is not a finite number")))
    }
}
fn finite3(key: &str, x: &[f64; 3]) -> Result<(), SimError> {
    for v in x {
        finite(key, *v)?;
    }
    Ok(())
}
fn positive(key: &str, x: f64) -> Result<(), SimError> {
    finite(key, x)?;
    if x > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("{x} must be > 0")))
    }
}
fn non_negative(key: &str, x: f64) -> Result<(), SimError> {
    finite(key, x)?;
    if x >= 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("{x} must be >= 0")))
    }
}
fn sizes(key: &str, s: &[f64; 3]) -> Result<(), SimError> {
    for v in s {
        positive(key, *v)?;
    }
    Ok(())
}
fn quat(key: &str, q: &[f64; 4]) -> Result<(), SimError> {
    for v in q {
        finite(key, *v)?;
    }
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    if (n - 1.0).abs() > 1e-3 {
        return Err(invalid(key, format!("quaternion norm {n} is not 1")));
    }
    Ok(())
}
fn surface(prefix: &str, mu: f64, e: f64) -> Result<(), SimError> {
    non_negative(&format!("{prefix}.friction"), mu)?;
    finite(&format!("{prefix}.restitution"), e)?;
    if !(0.0..=1.0).contains(&e) {
        return Err(invalid(
            format!("{prefix}.restitution"),
            format!("{e} must be in [0, 1]"),
        ));
    }
    Ok(())
}
fn appearance(prefix: &str, a: &Appearance) -> Result<(), SimError> {
    for c in a.color {
        if !(0.0..=1.0).contains(&c) {
            return Err(invalid(
                format!("{prefix}.appearance.color"),
                format!("{c} must be in [0, 1]"),
            ));
        }
    }
    if a.texture_image.is_none() && !TEXTURE_NAMES.contains(&a.texture.as_str()) {
        return Err(invalid(
            format!("{prefix}.appearance.texture"),
            format!(
                "unknown texture '{}'; known: {}",
                a.texture,
                TEXTURE_NAMES.join(", ")
            ),
        ));
    }
    positive(
        &format!("{prefix}.appearance.texture_scale"),
        a.texture_scale,
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_key_is_named() {
        let e = Scene::from_toml_str("[ground]\nfriction = 0.5\nfricton = 0.3\n").unwrap_err();
        assert!(e.to_string().contains("fricton"), "{e}");
    }

    #[test]
    fn impossible_values_name_the_key() {
        let t = "[[object]]\nshape = { type = \"sphere\", radius = 0.1 }\nmass = -1.0\nposition = [0,0,1]\n";
        let e = Scene::from_toml_str(t).unwrap_err();
        assert!(e.to_string().contains("object[0].mass"), "{e}");
        let t = "[[box]]\nsize = [1.0, -1.0, 1.0]\nposition = [0,0,1]\n";
        let e = Scene::from_toml_str(t).unwrap_err();
        assert!(e.to_string().contains("box[0].size"), "{e}");
        let t = "[ground]\nfriction = nan\n";
        let e = Scene::from_toml_str(t).unwrap_err();
        assert!(e.to_string().contains("ground.friction"), "{e}");
    }

    #[test]
    fn wall_with_door_is_three_boxes_leaving_the_opening_free() {
        let w = Wall {
            name: "w".into(),
            position: [0.0, 0.0, 0.0],
            yaw: 0.0,
            width: 4.0,
            height: 2.5,
            thickness: 0.1,
            door_width: 1.0,
            door_height: 2.0,
            door_offset: 0.5,
            friction: 0.5,
            restitution: 0.1,
            appearance: Appearance::default(),
        };
        let b = w.boxes();
        assert_eq!(b.len(), 3);
        // Left piece spans [-2, 0], right [1, 2], lintel over [0, 1] from z=2 to 2.5.
        assert!((b[0].size[0] - 2.0).abs() < 1e-12 && (b[0].position[0] + 1.0).abs() < 1e-12);
        assert!((b[1].size[0] - 1.0).abs() < 1e-12 && (b[1].position[0] - 1.5).abs() < 1e-12);
        assert!((b[2].size[2] - 0.5).abs() < 1e-12 && (b[2].position[2] - 2.25).abs() < 1e-12);
        let total: f64 = b.iter().map(|x| x.size[0] * x.size[2]).sum();
        assert!((total - (4.0 * 2.5 - 1.0 * 2.0)).abs() < 1e-12);
    }

    #[test]
    fn box_inertia_and_capsule_mass() {
        let s = ObjectShape::Box {
            size: [1.0, 2.0, 3.0],
        };
        let i = s.inertia(12.0);
        assert!((i[(0, 0)] - 13.0).abs() < 1e-12);
        let c = ObjectShape::Capsule {
            radius: 0.1,
            length: 0.0,
        };
        let sp = ObjectShape::Sphere { radius: 0.1 };
        assert!((c.volume() - sp.volume()).abs() < 1e-15);
        assert!((c.inertia(1.0) - sp.inertia(1.0)).norm() < 1e-12);
    }
}
