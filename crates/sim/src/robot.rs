//! The simulated robot: floating-base forward dynamics (ABA) with PD joint servos treated
//! implicitly, external contact forces and true sensor values.
//!
//! # Servos and integrator
//! Each actuated joint `i` has a PD servo `τ_i = kp_i (q*_i - q_i) + kd_i (v*_i - v_i)`,
//! clamped to the URDF effort limit. With the step `h`, the servo torque is evaluated at
//! the *predicted* state `q_i + h v_i+`, `v_i+ = v_i + h a_i` (as MuJoCo's implicit
//! damping):
//! `τ_i = kp (q* - q - h v) + kd (v* - v) - (kd h + kp h²) a_i`.
//! The last term is moved to the left-hand side: `kd h + kp h²` is added to the joint's
//! diagonal, in the same slot as the armature, and ABA (`model::aba_with_diagonal`) solves
//! `(M + diag(armature + kd h + kp h²)) a = τ_explicit - C v - g + Σ J^T f_ext`.
//! This is unconditionally stable for the servo, whatever the gains. A saturated servo
//! (|τ| at the effort limit) is explicit for that step (no diagonal term, clamped torque).
//! The state is then advanced by semi-implicit (symplectic) Euler:
//! `v+ = v + h a`, `q+ = q ⊕ h v+` (the free-flyer on SE(3), `Model::integrate`).
//!
//! # Contact geometry
//! The collision geometry of the links named in `contact_links` is turned into contact
//! features: the 8 corners of each box (the sole boxes' bottom corners carry the weight),
//! sphere centres with their radius, `cylinder_rim_points` points on each rim of a
//! cylinder (the shins), the two end spheres of a capsule.

use std::path::Path;

use model::posture::{Armature, Posture};
use model::urdf::RootJoint;
use model::{Data, Force, JointKind, Model, Motion, Se3, Shape as ModelShape};
use nalgebra::{DVector, Vector3};

use crate::body::box_corners;
use crate::contact::Feature;
use crate::error::SimError;
use crate::scene::{RobotSpec, ServoGroup};

/// A contact feature on a robot body.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotFeature {
    /// The joint whose body carries it.
    pub joint: usize,
    /// The feature (centre in the joint frame).
    pub feature: Feature,
}

/// The simulated robot.
#[derive(Clone, Debug)]
pub struct Robot {
    /// The model (its armature included).
    pub model: Model,
    /// Workspace of the model algorithms.
    pub data: Data,
    /// Configuration (nq).
    pub q: DVector<f64>,
    /// Velocity (nv).
    pub v: DVector<f64>,
    /// Acceleration of the last step (nv).
    pub a: DVector<f64>,
    /// Servo position targets (nq; only actuated joints are read).
    pub q_ref: DVector<f64>,
    /// Servo velocity targets (nv; only actuated joints are read).
    pub v_ref: DVector<f64>,
    /// Proportional gains (nv; 0 on the free-flyer).
    pub kp: DVector<f64>,
    /// Derivative gains (nv).
    pub kd: DVector<f64>,
    /// Explicit part of the servo torque of the last step (nv).
    tau: DVector<f64>,
    /// Joint torque actually applied by the servos in the last step (nv), i.e. the servo
    /// law evaluated at the predicted state.
    pub tau_applied: DVector<f64>,
    /// Implicit diagonal `kd h + kp h²` (nv).
    extra_diag: DVector<f64>,
    /// External forces per joint, in the joint frame (contact + pushes), of the last step.
    pub fext: Vec<Force>,
    /// Contact features.
    pub features: Vec<RobotFeature>,
    /// Index of the first surface sample in [`Robot::features`] (see
    /// [`Robot::add_surface_samples`]): the features from it on are not tested against the
    /// ground. `features.len()` when there are none.
    pub first_surface_sample: usize,
    /// Indices of the actuated (one-DOF) joints.
    pub actuated: Vec<usize>,
    /// Surface friction.
    pub friction: f64,
    /// Surface restitution.
    pub restitution: f64,
    q_tmp: DVector<f64>,
}

impl Robot {
    /// Load the robot of a scene (paths already resolved).
    ///
    /// # Errors
    /// URDF, posture, armature errors; unknown contact links.
    pub fn from_spec(spec: &RobotSpec, ground_height: f64) -> Result<Robot, SimError> {
        let mut model = Model::from_urdf_file(&spec.urdf, RootJoint::FreeFlyer)?;
        if let Some(a) = &spec.armature {
            Armature::from_file(a)?.apply(&mut model)?;
        }
        let posture = Posture::from_file(&spec.posture)?;
        let mut q = posture.configuration(&model)?;
        if let Some(p) = spec.base_position {
            q[0] = p[0];
            q[1] = p[1];
            q[2] = p[2];
        }
        if let Some(o) = spec.base_orientation {
            let n = o.iter().map(|x| x * x).sum::<f64>().sqrt();
            for k in 0..4 {
                q[3 + k] = o[k] / n;
            }
        }
        let mut robot = Robot::new(
            model,
            &spec.servo,
            &spec.contact_links,
            spec.cylinder_rim_points,
        )?;
        robot.friction = spec.friction;
        robot.restitution = spec.restitution;
        if spec.surface_sample_spacing > 0.0 {
            robot.add_surface_samples(
                &spec.contact_links,
                spec.surface_sample_spacing,
                spec.cylinder_rim_points,
            )?;
        }
        robot.set_configuration(&q);
        if spec.place_on_ground {
            let low = robot.lowest_feature_height();
            if low.is_finite() && robot.model.has_free_flyer() {
                robot.q[2] += ground_height - low;
            }
        }
        robot.q_ref.copy_from(&robot.q);
        Ok(robot)
    }

    /// Build around a model, with servo groups and the contact links.
    ///
    /// # Errors
    /// [`SimError::UnknownName`] for a contact link that is not in the model.
    pub fn new(
        model: Model,
        servo: &[ServoGroup],
        contact_links: &[String],
        rim_points: usize,
    ) -> Result<Robot, SimError> {
        let data = Data::new(&model);
        let (nv, nj) = (model.nv, model.njoints);
        let mut kp = DVector::zeros(nv);
        let mut kd = DVector::zeros(nv);
        let mut actuated = Vec::new();
        for j in 1..nj {
            if matches!(
                model.kinds[j],
                JointKind::Revolute { .. } | JointKind::Prismatic { .. }
            ) {
                actuated.push(j);
                let name = &model.names[j];
                let g = servo
                    .iter()
                    .find(|g| name.starts_with(&g.joints))
                    .or(servo.last());
                if let Some(g) = g {
                    kp[model.idx_v[j]] = g.kp;
                    kd[model.idx_v[j]] = g.kd;
                }
            }
        }
        let mut features = Vec::new();
        for link in contact_links {
            let j = model
                .body_names
                .iter()
                .position(|b| b == link)
                .or_else(|| {
                    // A link merged into its parent by a fixed joint: use its frame's joint.
                    model.frame_id(link).map(|f| model.frames[f].parent_joint)
                })
                .ok_or_else(|| SimError::UnknownName {
                    what: "contact link",
                    name: link.clone(),
                })?;
            for g in model
                .geometries
                .iter()
                .filter(|g| g.role == model::GeometryRole::Collision && &g.link == link)
            {
                let pl = &g.placement;
                match &g.shape {
                    ModelShape::Box { size } => {
                        for f in box_corners(&(size * 0.5), &pl.trans, &pl.rot) {
                            features.push(RobotFeature {
                                joint: j,
                                feature: f,
                            });
                        }
                    }
                    ModelShape::Sphere { radius } => features.push(RobotFeature {
                        joint: j,
                        feature: Feature {
                            center: pl.trans,
                            radius: *radius,
                        },
                    }),
                    ModelShape::Capsule { radius, length } => {
                        for s in [-0.5, 0.5] {
                            features.push(RobotFeature {
                                joint: j,
                                feature: Feature {
                                    center: pl.act_point(&Vector3::new(0.0, 0.0, s * length)),
                                    radius: *radius,
                                },
                            });
                        }
                    }
                    ModelShape::Cylinder { radius, length } => {
                        let n = rim_points.max(3);
                        for s in [-0.5, 0.5] {
                            for k in 0..n {
                                let th = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
                                let p =
                                    Vector3::new(radius * th.cos(), radius * th.sin(), s * length);
                                features.push(RobotFeature {
                                    joint: j,
                                    feature: Feature {
                                        center: pl.act_point(&p),
                                        radius: 0.0,
                                    },
                                });
                            }
                        }
                    }
                    ModelShape::Mesh { .. } => {}
                }
            }
        }
        let q = model.neutral();
        let first_surface_sample = features.len();
        Ok(Robot {
            data,
            q: q.clone(),
            v: DVector::zeros(nv),
            a: DVector::zeros(nv),
            q_ref: q.clone(),
            v_ref: DVector::zeros(nv),
            kp,
            kd,
            tau: DVector::zeros(nv),
            tau_applied: DVector::zeros(nv),
            extra_diag: DVector::zeros(nv),
            fext: vec![Force::zero(); nj],
            features,
            first_surface_sample,
            actuated,
            friction: 1.0,
            restitution: 0.2,
            q_tmp: q,
            model,
        })
    }

    /// Add contact points sampled on the collision boxes (a grid of spacing at most
    /// `spacing` on each face, corners excluded) and cylinders (`rim_points` points on
    /// rings at most `spacing` apart between the two rims) of `links`. They are tested
    /// against every target but the ground, so that an obstacle's edge is felt against a
    /// face or a shin without changing how the soles stand on the floor.
    ///
    /// # Errors
    /// [`SimError::UnknownName`] for a link that is not in the model,
    /// [`SimError::InvalidValue`] for a spacing that is not positive.
    pub fn add_surface_samples(
        &mut self,
        links: &[String],
        spacing: f64,
        rim_points: usize,
    ) -> Result<(), SimError> {
        if !(spacing.is_finite() && spacing > 0.0) {
            return Err(SimError::InvalidValue {
                key: "robot.surface_sample_spacing".into(),
                message: format!("must be finite and > 0, got {spacing}"),
            });
        }
        let model = &self.model;
        let mut added = Vec::new();
        for link in links {
            let j = model
                .body_names
                .iter()
                .position(|b| b == link)
                .or_else(|| model.frame_id(link).map(|f| model.frames[f].parent_joint))
                .ok_or_else(|| SimError::UnknownName {
                    what: "contact link",
                    name: link.clone(),
                })?;
            for g in model
                .geometries
                .iter()
                .filter(|g| g.role == model::GeometryRole::Collision && &g.link == link)
            {
                let pl = &g.placement;
                let mut pts: Vec<Vector3<f64>> = Vec::new();
                match &g.shape {
                    ModelShape::Box { size } => {
                        let h = size * 0.5;
                        let n = |l: f64| ((l / spacing).ceil() as usize).max(1);
                        let (nx, ny, nz) = (n(size.x), n(size.y), n(size.z));
                        let lin = |k: usize, m: usize, half: f64| {
                            -half + 2.0 * half * k as f64 / m as f64
                        };
                        for ix in 0..=nx {
                            for iy in 0..=ny {
                                for iz in 0..=nz {
                                    let on_x = ix == 0 || ix == nx;
                                    let on_y = iy == 0 || iy == ny;
                                    let on_z = iz == 0 || iz == nz;
                                    // on the surface, not a corner
                                    if !(on_x || on_y || on_z) || (on_x && on_y && on_z) {
                                        continue;
                                    }
                                    pts.push(Vector3::new(
                                        lin(ix, nx, h.x),
                                        lin(iy, ny, h.y),
                                        lin(iz, nz, h.z),
                                    ));
                                }
                            }
                        }
                    }
                    ModelShape::Cylinder { radius, length } => {
                        let m = ((length / spacing).ceil() as usize).max(1);
                        let n = rim_points.max(3);
                        for r in 1..m {
                            let z = -0.5 * length + length * r as f64 / m as f64;
                            for k in 0..n {
                                let th = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
                                pts.push(Vector3::new(radius * th.cos(), radius * th.sin(), z));
                            }
                        }
                    }
                    // spheres and capsules are exact already; meshes have no features
                    _ => {}
                }
                for p in pts {
                    added.push(RobotFeature {
                        joint: j,
                        feature: Feature {
                            center: pl.act_point(&p),
                            radius: 0.0,
                        },
                    });
                }
            }
        }
        // the surface samples stay at the end of the feature list
        if self.first_surface_sample > self.features.len() {
            self.first_surface_sample = self.features.len();
        }
        self.features.extend(added);
        Ok(())
    }

    /// Load a URDF with a fixed or free root and no contact links (tests, benches).
    ///
    /// # Errors
    /// URDF errors.
    pub fn from_urdf(
        path: &Path,
        root: RootJoint,
        servo: &[ServoGroup],
    ) -> Result<Robot, SimError> {
        let model = Model::from_urdf_file(path, root)?;
        Robot::new(model, servo, &[], 0)
    }

    /// Set the configuration (velocity to zero) and run the kinematics.
    pub fn set_configuration(&mut self, q: &DVector<f64>) {
        self.q.copy_from(q);
        self.v.fill(0.0);
        model::forward_kinematics_v(&self.model, &mut self.data, &self.q, &self.v);
    }

    /// Height of the lowest point of the contact features (after a kinematics pass).
    pub fn lowest_feature_height(&mut self) -> f64 {
        model::forward_kinematics(&self.model, &mut self.data, &self.q);
        self.features
            .iter()
            .map(|f| self.data.omi[f.joint].act_point(&f.feature.center).z - f.feature.radius)
            .fold(f64::INFINITY, f64::min)
    }

    /// Kinematics with velocities at the current state and clears the external forces:
    /// the first half of a step.
    pub fn begin_step(&mut self) {
        model::forward_kinematics_v(&self.model, &mut self.data, &self.q, &self.v);
        for f in self.fext.iter_mut() {
            *f = Force::zero();
        }
    }

    /// World position of feature `k` (after [`Robot::begin_step`]).
    #[inline]
    pub fn feature_center(&self, k: usize) -> Vector3<f64> {
        let f = &self.features[k];
        self.data.omi[f.joint].act_point(&f.feature.center)
    }

    /// World velocity of the material point at world position `p` of body `joint`.
    #[inline]
    pub fn point_velocity(&self, joint: usize, p: &Vector3<f64>) -> Vector3<f64> {
        let m = &self.data.omi[joint];
        let pl = m.act_inv_point(p);
        let v = &self.data.v[joint];
        m.rot * (v.lin + v.ang.cross(&pl))
    }

    /// Apply a world force `f` at world point `p` on body `joint` for this step.
    #[inline]
    pub fn apply_force(&mut self, joint: usize, f: &Vector3<f64>, p: &Vector3<f64>) {
        let m = &self.data.omi[joint];
        let fl = m.rot.tr_mul(f);
        let pl = m.act_inv_point(p);
        self.fext[joint] += Force::at_point(fl, &pl);
    }

    /// Servo torques, forward dynamics and integration over `h`: the second half of a step.
    /// After it, `data` holds the kinematics and accelerations (`a_gf`) of the state at the
    /// *start* of the step (what the sensors read), and `q`, `v` the new state.
    pub fn finish_step(&mut self, h: f64) {
        let m = &self.model;
        self.tau.fill(0.0);
        self.extra_diag.fill(0.0);
        for &j in &self.actuated {
            let (iq, iv) = (m.idx_q[j], m.idx_v[j]);
            let (kp, kd) = (self.kp[iv], self.kd[iv]);
            let t = kp * (self.q_ref[iq] - self.q[iq] - h * self.v[iv])
                + kd * (self.v_ref[iv] - self.v[iv]);
            let lim = m.effort_limit[iv];
            if t.abs() > lim {
                self.tau[iv] = t.clamp(-lim, lim);
            } else {
                self.tau[iv] = t;
                self.extra_diag[iv] = kd * h + kp * h * h;
            }
        }
        model::aba_with_diagonal(
            m,
            &mut self.data,
            &self.q,
            &self.v,
            &self.tau,
            Some(&self.fext),
            Some(&self.extra_diag),
        );
        self.a.copy_from(&self.data.ddq);
        for k in 0..self.tau.len() {
            self.tau_applied[k] = self.tau[k] - self.extra_diag[k] * self.a[k];
        }
        self.v.axpy(h, &self.a, 1.0);
        m.integrate(&self.q, &self.v, h, &mut self.q_tmp);
        std::mem::swap(&mut self.q, &mut self.q_tmp);
    }

    /// The wrench transmitted through a sensor frame from the part distal to it (the
    /// subtree of the frame's body): the external (contact) wrenches on that part minus its
    /// inertial and gravity wrench, `Σ_b (f_ext,b - I_b a_b + I_b g - v_b ×* I_b v_b)`,
    /// expressed in the sensor frame at its origin. Valid after [`Robot::finish_step`]
    /// (state at the start of that step).
    pub fn transmitted_wrench(&self, frame: usize) -> Force {
        let f = &self.model.frames[frame];
        let j0 = f.parent_joint;
        let mut w_world = Force::zero();
        for b in j0..=self.model.subtree_last[j0] {
            let inertia = &self.model.inertias[b];
            let v = &self.data.v[b];
            let h = inertia.mul_motion(v);
            let inert = inertia.mul_motion(&self.data.a_gf[b]) + v.cross_force(&h);
            let wb = self.fext[b] - inert;
            w_world += self.data.omi[b].act_force(&wb);
        }
        let omf = self.data.omi[j0].mul(&f.placement);
        omf.act_inv_force(&w_world)
    }

    /// Angular velocity (gyro) and specific force (accelerometer) of a frame, in the
    /// frame, after [`Robot::finish_step`]: `ω` and `a - g`.
    pub fn imu_true(&self, frame: usize) -> (Vector3<f64>, Vector3<f64>) {
        let f = &self.model.frames[frame];
        let v: Motion = f.placement.act_inv_motion(&self.data.v[f.parent_joint]);
        let a: Motion = f.placement.act_inv_motion(&self.data.a_gf[f.parent_joint]);
        (v.ang, a.lin + v.ang.cross(&v.lin))
    }

    /// World placement of a frame from the current `data.omi`.
    pub fn frame_placement(&self, frame: usize) -> Se3 {
        model::frame_placement(&self.model, &self.data, frame)
    }

    /// Kinetic energy of the current state (J). Runs a kinematics pass.
    pub fn kinetic_energy(&mut self) -> f64 {
        model::forward_kinematics_v(&self.model, &mut self.data, &self.q, &self.v);
        model::kinetic_energy(&self.model, &self.data)
    }

    /// Potential energy of the current state (J). Runs a kinematics pass.
    pub fn potential_energy(&mut self) -> f64 {
        model::forward_kinematics(&self.model, &mut self.data, &self.q);
        model::potential_energy(&self.model, &self.data)
    }

    /// Centre of mass of the current state (world).
    pub fn com(&mut self) -> Vector3<f64> {
        model::center_of_mass(&self.model, &mut self.data, &self.q)
    }
}
