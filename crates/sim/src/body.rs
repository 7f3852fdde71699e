//! Free rigid objects: Newton–Euler equations integrated with semi-implicit Euler.
//!
//! State: position `x` of the centre of mass and linear velocity `v` (world), orientation
//! `R` (unit quaternion, world <- body) and angular velocity `ω` (world). With the total
//! force `F` and torque `τ` about the centre of mass (world) accumulated over the step:
//! `v+ = v + dt (F/m + g)`, `ω_b+ = ω_b + dt I_b^-1 (τ_b - ω_b × I_b ω_b)` in body axes,
//! then `x+ = x + dt v+` and `R+ = R exp(dt ω_b+)` (velocities first: symplectic Euler).

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use crate::contact::{Feature, Pose, Shape};
use crate::scene::{ObjectShape, ObjectSpec};

/// A string from a fixed anchor to a body's centre (see [`RigidBody::apply_tether`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tether {
    /// The fixed end, world (m).
    pub anchor: Vector3<f64>,
    /// Length (m).
    pub length: f64,
    /// Stiffness when stretched (N/m).
    pub stiffness: f64,
    /// Damping of the stretching speed (N s/m).
    pub damping: f64,
}

/// A free rigid object.
#[derive(Clone, Debug)]
pub struct RigidBody {
    /// Name (from the scene).
    pub name: String,
    /// Mass (kg).
    pub mass: f64,
    /// Rotational inertia about the centre of mass, body axes (kg m^2).
    pub inertia: Matrix3<f64>,
    /// Its inverse.
    pub inertia_inv: Matrix3<f64>,
    /// Centre of mass, world (m).
    pub position: Vector3<f64>,
    /// Orientation world <- body.
    pub orientation: UnitQuaternion<f64>,
    /// Linear velocity, world (m/s).
    pub velocity: Vector3<f64>,
    /// Angular velocity, world (rad/s).
    pub angular_velocity: Vector3<f64>,
    /// Shape as a contact target.
    pub shape: Shape,
    /// Contact features (box corners, sphere centre, capsule end spheres), body frame.
    pub features: Vec<Feature>,
    /// Friction coefficient.
    pub friction: f64,
    /// Restitution.
    pub restitution: f64,
    /// The string it hangs from, if any (`None` once cut).
    pub tether: Option<Tether>,
    /// Force accumulated for the current step, world (N).
    pub force: Vector3<f64>,
    /// Torque about the centre of mass accumulated for the current step, world (N m).
    pub torque: Vector3<f64>,
}

impl RigidBody {
    /// Build from a validated scene entry.
    pub fn from_spec(spec: &ObjectSpec) -> Self {
        let mass = spec.resolved_mass();
        let inertia = spec.shape.inertia(mass);
        let inertia_inv = inertia.try_inverse().unwrap_or_else(Matrix3::zeros);
        let (shape, features) = match spec.shape {
            ObjectShape::Sphere { radius } => (
                Shape::Sphere { radius },
                vec![Feature {
                    center: Vector3::zeros(),
                    radius,
                }],
            ),
            ObjectShape::Box { size } => {
                let half = Vector3::from(size) * 0.5;
                (
                    Shape::Box { half },
                    box_corners(&half, &Vector3::zeros(), &Matrix3::identity()),
                )
            }
            ObjectShape::Capsule { radius, length } => {
                let h = 0.5 * length;
                (
                    Shape::Capsule {
                        radius,
                        half_length: h,
                    },
                    vec![
                        Feature {
                            center: Vector3::new(0.0, 0.0, -h),
                            radius,
                        },
                        Feature {
                            center: Vector3::new(0.0, 0.0, h),
                            radius,
                        },
                    ],
                )
            }
        };
        Self {
            name: spec.name.clone(),
            mass,
            inertia,
            inertia_inv,
            position: Vector3::from(spec.position),
            orientation: spec.quaternion(),
            velocity: Vector3::from(spec.velocity),
            angular_velocity: Vector3::from(spec.angular_velocity),
            shape,
            features,
            friction: spec.friction,
            restitution: spec.restitution,
            tether: spec.tether.as_ref().map(|t| {
                let anchor = Vector3::from(t.anchor);
                Tether {
                    anchor,
                    length: t
                        .length
                        .unwrap_or_else(|| (Vector3::from(spec.position) - anchor).norm()),
                    stiffness: t.stiffness,
                    damping: t.damping,
                }
            }),
            force: Vector3::zeros(),
            torque: Vector3::zeros(),
        }
    }

    /// The body's pose (world <- body).
    #[inline]
    pub fn pose(&self) -> Pose {
        Pose {
            rot: *self.orientation.to_rotation_matrix().matrix(),
            trans: self.position,
        }
    }

    /// Velocity of the material point at world position `p` (m/s).
    #[inline]
    pub fn point_velocity(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.velocity + self.angular_velocity.cross(&(p - self.position))
    }

    /// The string's pull on the centre for the current step: `-(k s + c ds/dt)` along the
    /// string when stretched by `s > 0` (never a push), nothing when slack or absent.
    pub fn apply_tether(&mut self) {
        let Some(t) = self.tether else {
            return;
        };
        let d = self.position - t.anchor;
        let n = d.norm();
        if n <= t.length || n == 0.0 {
            return;
        }
        let u = d / n;
        let pull = (t.stiffness * (n - t.length) + t.damping * self.velocity.dot(&u)).max(0.0);
        self.force -= u * pull;
    }

    /// Apply a force `f` at world point `p` for the current step.
    #[inline]
    pub fn apply_force(&mut self, f: &Vector3<f64>, p: &Vector3<f64>) {
        self.force += f;
        self.torque += (p - self.position).cross(f);
    }

    /// Apply a pure torque `t` (world frame) for the current step.
    #[inline]
    pub fn apply_torque(&mut self, t: &Vector3<f64>) {
        self.torque += t;
    }

    /// Integrate one step of `dt` under gravity `g` with the accumulated wrench, then clear
    /// it.
    pub fn integrate(&mut self, dt: f64, g: &Vector3<f64>) {
        self.velocity += (self.force / self.mass + g) * dt;
        let r = self.orientation;
        let wb = r.inverse_transform_vector(&self.angular_velocity);
        let tb = r.inverse_transform_vector(&self.torque);
        let dwb = self.inertia_inv * (tb - wb.cross(&(self.inertia * wb)));
        let wb = wb + dwb * dt;
        self.angular_velocity = r.transform_vector(&wb);
        self.position += self.velocity * dt;
        self.orientation = r * UnitQuaternion::from_scaled_axis(wb * dt);
        self.force = Vector3::zeros();
        self.torque = Vector3::zeros();
    }

    /// Kinetic plus potential energy (J) for gravity `g`.
    pub fn energy(&self, g: &Vector3<f64>) -> f64 {
        let wb = self
            .orientation
            .inverse_transform_vector(&self.angular_velocity);
        0.5 * self.mass * self.velocity.norm_squared() + 0.5 * wb.dot(&(self.inertia * wb))
            - self.mass * g.dot(&self.position)
    }
}

/// The 8 corners of a box of half extents `half` placed at (`rot`, `center`) in a body
/// frame, as point features.
pub fn box_corners(half: &Vector3<f64>, center: &Vector3<f64>, rot: &Matrix3<f64>) -> Vec<Feature> {
    let mut out = Vec::with_capacity(8);
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            for sz in [-1.0, 1.0] {
                let c = Vector3::new(sx * half.x, sy * half.y, sz * half.z);
                out.push(Feature {
                    center: center + rot * c,
                    radius: 0.0,
                });
            }
        }
    }
    out
}
