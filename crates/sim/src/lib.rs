//! # walkvision-sim: the simulator
//!
//! There is no robot here: the simulator *is* the robot. It integrates honest rigid-body
//! physics (no playback of commands): the HRP-2 model's floating-base forward dynamics
//! (articulated-body algorithm, armature included) under PD joint servos, gravity and
//! compliant contact with the scene, plus free rigid objects, and it reports what the
//! robot's sensors would measure (with seeded noise) together with the true values.
//!
//! ## Modules
//! - [`scene`]: scenes as TOML data (`deny_unknown_fields`), validation naming the key;
//!   walls with doors expanded into boxes.
//! - [`contact`]: Hunt–Crossley normal force + stick-anchored tangential spring with a
//!   Coulomb cone; feature (sphere/point) versus shape queries; which pairs are tested
//!   (robot/ground, robot/objects both ways, objects/objects, optional self-collision).
//! - [`body`]: free rigid objects, Newton–Euler with semi-implicit Euler.
//! - [`robot`]: the robot: ABA forward dynamics, implicit PD servos, contact features,
//!   true F/T and IMU values.
//! - [`sensors`]: encoders, F/T, IMU with seeded noise.
//! - [`camera`]: camera specification and pose.
//! - [`render`]: the cameras' images: a z-buffer rasteriser (RGB, metric depth, object
//!   ids), procedural and image textures, distortion, noise (why a rasteriser, and the
//!   conventions, are in its docs).
//! - [`world`]: the [`Simulator`] stepping it all.
//!
//! ## Time stepping
//! One step is `dt` (default 1 ms) split in `substeps`. In each substep: kinematics of the
//! current state; contact forces from the current positions and velocities; servo torques
//! (implicit in the joint's own position and velocity, see [`robot`]); ABA for the
//! accelerations; then semi-implicit Euler (`v+ = v + h a`, `q+ = q ⊕ h v+`). Free objects
//! use the same contact law and the same integrator. After construction [`Simulator::step`]
//! does not allocate (tested with a counting allocator).
//!
//! ## Units and conventions
//! SI units, z up, quaternions (w, x, y, z) at the edges, spatial vectors `[linear;
//! angular]`, as in `ARCHITECTURE.md`.

#![warn(missing_docs)]

pub mod body;
pub mod camera;
pub mod contact;
pub mod error;
pub mod render;
pub mod robot;
pub mod scene;
pub mod sensors;
pub mod world;

pub use body::{RigidBody, Tether};
pub use camera::{Camera, CameraSpec, RobotCamera};
pub use contact::{ContactLaw, ContactState, Feature, PairLimit, Penetration, Pose, Shape};
pub use error::SimError;
pub use render::{Frame, Renderer, StereoExtrinsics, View};
pub use robot::{LinkShape, Robot, RobotFeature, SelfPair, check_integrable};
pub use scene::Scene;
pub use sensors::{FtReading, FtSensor, ImuReading, NoiseModel, SensorReadings};
pub use world::{Push, Simulator, Target, TargetKind};
