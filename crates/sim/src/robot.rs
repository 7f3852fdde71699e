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
//!
//! Every collision geometry of every link (box, sphere, cylinder, capsule) is also kept as
//! a [`LinkShape`], a contact *target* moving with its body: free objects' features are
//! tested against them (a ball on a hand or a forearm), and so are the self-collision
//! points ([`Robot::enable_self_collision`]) of the other links.

use std::path::Path;

use model::posture::{Armature, Posture};
use model::urdf::RootJoint;
use model::{Data, Force, JointKind, Model, Motion, Se3, Shape as ModelShape};
use nalgebra::{DVector, Vector3};

use crate::body::box_corners;
use crate::contact::{Feature, Pose, Shape};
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

/// A collision shape of a robot body, as a contact target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkShape {
    /// The joint whose body carries it.
    pub joint: usize,
    /// The shape, in its own frame.
    pub shape: Shape,
    /// Placement of the shape frame in the joint frame.
    pub placement: Pose,
    /// Radius of a sphere around the shape frame's origin that contains the shape (m).
    pub bound: f64,
}

/// A self-collision pair: the sample points of one link shape against another link shape
/// on a different kinematic branch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SelfPair {
    /// Index in [`Robot::link_shapes`] of the shape whose points are tested.
    pub source: usize,
    /// Index in [`Robot::link_shapes`] of the shape they are tested against.
    pub target: usize,
    /// Range `[start, end)` of the source's points in [`Robot::self_features`].
    pub start: usize,
    /// End of the range.
    pub end: usize,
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
    /// Collision shapes of all links (contact targets moving with their bodies).
    pub link_shapes: Vec<LinkShape>,
    /// World poses of [`Robot::link_shapes`], updated by [`Robot::update_link_shape_poses`].
    pub link_shape_poses: Vec<Pose>,
    /// Self-collision sample points (empty when self-collision is off).
    pub self_features: Vec<RobotFeature>,
    /// Self-collision pairs (empty when self-collision is off).
    pub self_pairs: Vec<SelfPair>,
    /// Indices of the actuated (one-DOF) joints.
    pub actuated: Vec<usize>,
    /// Surface friction.
    pub friction: f64,
    /// Surface restitution.
    pub restitution: f64,
    q_tmp: DVector<f64>,
}

impl Robot {
    /// Load the robot of a scene (paths already resolved; read with [`assets::read`], so
    /// `builtin:` names are the built-in files).
    ///
    /// # Errors
    /// URDF, posture, armature errors; unknown contact links.
    pub fn from_spec(spec: &RobotSpec, ground_height: f64) -> Result<Robot, SimError> {
        let file_err = |f: &assets::DataFile| {
            let file = f.name();
            move |source| SimError::RobotFile { file, source }
        };
        let urdf = assets::read(&spec.urdf)?;
        let mut model =
            Model::from_urdf_str(&urdf.text, RootJoint::FreeFlyer).map_err(file_err(&urdf))?;
        if let Some(a) = &spec.armature {
            let f = assets::read(a)?;
            Armature::from_toml_str(&f.text, &f.name())
                .and_then(|arm| arm.apply(&mut model))
                .map_err(file_err(&f))?;
        }
        let f = assets::read(&spec.posture)?;
        let posture = Posture::from_toml_str(&f.text, &f.name())?;
        let mut q = posture.configuration(&model).map_err(file_err(&f))?;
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
        if spec.self_collision {
            robot.enable_self_collision(
                &spec.self_collision_links,
                spec.self_collision_spacing,
                spec.cylinder_rim_points,
            )?;
        }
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
    /// [`SimError::SingularInertia`] naming the link when the joint-space inertia (armature
    /// included) is singular at the neutral configuration (see [`check_integrable`]),
    /// [`SimError::UnknownName`] for a contact link that is not in the model.
    pub fn new(
        model: Model,
        servo: &[ServoGroup],
        contact_links: &[String],
        rim_points: usize,
    ) -> Result<Robot, SimError> {
        let mut data = Data::new(&model);
        check_integrable(&model, &mut data)?;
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
        let mut link_shapes = Vec::new();
        for g in model
            .geometries
            .iter()
            .filter(|g| g.role == model::GeometryRole::Collision)
        {
            let (Some(j), Some(shape)) = (link_joint(&model, &g.link), target_shape(&g.shape))
            else {
                continue;
            };
            link_shapes.push(LinkShape {
                joint: j,
                shape,
                placement: Pose {
                    rot: g.placement.rot,
                    trans: g.placement.trans,
                },
                bound: shape.bounding_radius(),
            });
        }
        let link_shape_poses = vec![Pose::identity(); link_shapes.len()];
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
            link_shapes,
            link_shape_poses,
            self_features: Vec::new(),
            self_pairs: Vec::new(),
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
        check_spacing("robot.surface_sample_spacing", spacing)?;
        let model = &self.model;
        let mut added = Vec::new();
        for link in links {
            let j = link_joint(model, link).ok_or_else(|| SimError::UnknownName {
                what: "contact link",
                name: link.clone(),
            })?;
            for g in model
                .geometries
                .iter()
                .filter(|g| g.role == model::GeometryRole::Collision && &g.link == link)
            {
                added.extend(
                    shape_points(&g.shape, &g.placement, spacing, rim_points, true)
                        .into_iter()
                        .map(|feature| RobotFeature { joint: j, feature }),
                );
            }
        }
        // the surface samples stay at the end of the feature list
        if self.first_surface_sample > self.features.len() {
            self.first_surface_sample = self.features.len();
        }
        self.features.extend(added);
        Ok(())
    }

    /// Turn on self-collision between the collision shapes of `links`: each box gets its
    /// corners and a grid of points at most `spacing` apart on every face, each cylinder
    /// its rims and rings of `rim_points` points at most `spacing` apart, a sphere or a
    /// capsule its sphere(s); the points of each shape are tested against every shape of
    /// the other links that are on a different kinematic branch (neither an ancestor of the
    /// other: for the legs, left against right). Replaces a previous set.
    ///
    /// # Errors
    /// [`SimError::UnknownName`] for a link that is not in the model,
    /// [`SimError::InvalidValue`] for a spacing that is not positive.
    pub fn enable_self_collision(
        &mut self,
        links: &[String],
        spacing: f64,
        rim_points: usize,
    ) -> Result<(), SimError> {
        check_spacing("robot.self_collision_spacing", spacing)?;
        let model = &self.model;
        // The link shapes of the self-collision links, with their points.
        let mut members: Vec<(usize, Vec<Feature>)> = Vec::new();
        for link in links {
            let j = link_joint(model, link).ok_or_else(|| SimError::UnknownName {
                what: "self-collision link",
                name: link.clone(),
            })?;
            for g in model
                .geometries
                .iter()
                .filter(|g| g.role == model::GeometryRole::Collision && &g.link == link)
            {
                let Some(shape) = target_shape(&g.shape) else {
                    continue;
                };
                let pl = Pose {
                    rot: g.placement.rot,
                    trans: g.placement.trans,
                };
                let Some(k) = self
                    .link_shapes
                    .iter()
                    .position(|s| s.joint == j && s.shape == shape && s.placement == pl)
                else {
                    continue;
                };
                if members.iter().any(|(m, _)| *m == k) {
                    continue;
                }
                members.push((
                    k,
                    shape_points(&g.shape, &g.placement, spacing, rim_points, false),
                ));
            }
        }
        let related = |a: usize, b: usize| {
            (a <= b && b <= model.subtree_last[a]) || (b <= a && a <= model.subtree_last[b])
        };
        self.self_features.clear();
        self.self_pairs.clear();
        let mut ranges = Vec::with_capacity(members.len());
        for (k, pts) in &members {
            let start = self.self_features.len();
            let joint = self.link_shapes[*k].joint;
            self.self_features
                .extend(pts.iter().map(|&feature| RobotFeature { joint, feature }));
            ranges.push((start, self.self_features.len()));
        }
        for (a, (ka, _)) in members.iter().enumerate() {
            for (kb, _) in &members {
                let (ja, jb) = (self.link_shapes[*ka].joint, self.link_shapes[*kb].joint);
                if !related(ja, jb) {
                    self.self_pairs.push(SelfPair {
                        source: *ka,
                        target: *kb,
                        start: ranges[a].0,
                        end: ranges[a].1,
                    });
                }
            }
        }
        Ok(())
    }

    /// World poses of the link shapes from the current kinematics (after
    /// [`Robot::begin_step`]).
    pub fn update_link_shape_poses(&mut self) {
        for (s, p) in self
            .link_shapes
            .iter()
            .zip(self.link_shape_poses.iter_mut())
        {
            let m = &self.data.omi[s.joint];
            *p = Pose {
                rot: m.rot * s.placement.rot,
                trans: m.rot * s.placement.trans + m.trans,
            };
        }
    }

    /// World position of self-collision point `k` (after [`Robot::begin_step`]).
    #[inline]
    pub fn self_feature_center(&self, k: usize) -> Vector3<f64> {
        let f = &self.self_features[k];
        self.data.omi[f.joint].act_point(&f.feature.center)
    }

    /// Linear momentum of the robot (world, kg m/s): `Σ_b m_b v_b(c_b)`. Runs a kinematics
    /// pass.
    pub fn linear_momentum(&mut self) -> Vector3<f64> {
        model::forward_kinematics_v(&self.model, &mut self.data, &self.q, &self.v);
        let mut p = Vector3::zeros();
        for j in 1..self.model.njoints {
            let inertia = &self.model.inertias[j];
            let c = self.data.omi[j].act_point(&inertia.lever);
            p += self.point_velocity(j, &c) * inertia.mass;
        }
        p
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

    /// World angular velocity of body `joint`.
    #[inline]
    pub fn angular_velocity(&self, joint: usize) -> Vector3<f64> {
        self.data.omi[joint].rot * self.data.v[joint].ang
    }

    /// Apply a pure world torque `t` on body `joint` for this step.
    #[inline]
    pub fn apply_torque(&mut self, joint: usize, t: &Vector3<f64>) {
        let m = &self.data.omi[joint];
        self.fext[joint].ang += m.rot.tr_mul(t);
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

/// The joint carrying link `link` (a link merged into its parent by a fixed joint: its
/// frame's joint).
/// A sample spacing must be finite and positive; the error names the scene key.
fn check_spacing(key: &str, spacing: f64) -> Result<(), SimError> {
    if spacing.is_finite() && spacing > 0.0 {
        Ok(())
    } else {
        Err(SimError::InvalidValue {
            key: key.into(),
            message: format!("must be finite and > 0, got {spacing}"),
        })
    }
}

fn link_joint(model: &Model, link: &str) -> Option<usize> {
    model
        .body_names
        .iter()
        .position(|b| b == link)
        .or_else(|| model.frame_id(link).map(|f| model.frames[f].parent_joint))
}

/// A collision geometry as a contact target shape (`None` for meshes).
fn target_shape(shape: &ModelShape) -> Option<Shape> {
    match shape {
        ModelShape::Box { size } => Some(Shape::Box { half: size * 0.5 }),
        ModelShape::Sphere { radius } => Some(Shape::Sphere { radius: *radius }),
        ModelShape::Cylinder { radius, length } => Some(Shape::Cylinder {
            radius: *radius,
            half_length: 0.5 * length,
        }),
        ModelShape::Capsule { radius, length } => Some(Shape::Capsule {
            radius: *radius,
            half_length: 0.5 * length,
        }),
        ModelShape::Mesh { .. } => None,
    }
}

/// Contact points covering a collision geometry placed at `pl` (joint frame): a box's
/// corners and a face grid of spacing at most `spacing`; a cylinder's rims and the rings
/// between them (`rim_points` a ring) and a cross of points on each cap; a sphere; the two
/// end spheres of a capsule. With `faces_only`, only what the robot's own contact features
/// (box corners, cylinder rims, spheres) do not already cover: the box face grids without
/// the corners and the cylinder rings between the rims (the surface samples).
fn shape_points(
    shape: &ModelShape,
    pl: &Se3,
    spacing: f64,
    rim_points: usize,
    faces_only: bool,
) -> Vec<Feature> {
    let mut pts: Vec<Feature> = Vec::new();
    let mut point = |p: Vector3<f64>| {
        pts.push(Feature {
            center: pl.act_point(&p),
            radius: 0.0,
        })
    };
    match shape {
        ModelShape::Box { size } => {
            let h = size * 0.5;
            let n = |l: f64| ((l / spacing).ceil() as usize).max(1);
            let (nx, ny, nz) = (n(size.x), n(size.y), n(size.z));
            let lin = |k: usize, m: usize, half: f64| -half + 2.0 * half * k as f64 / m as f64;
            for ix in 0..=nx {
                for iy in 0..=ny {
                    for iz in 0..=nz {
                        let on = [
                            ix == 0 || ix == nx,
                            iy == 0 || iy == ny,
                            iz == 0 || iz == nz,
                        ];
                        let corner = on.iter().all(|&b| b);
                        if on.iter().any(|&b| b) && !(faces_only && corner) {
                            point(Vector3::new(
                                lin(ix, nx, h.x),
                                lin(iy, ny, h.y),
                                lin(iz, nz, h.z),
                            ));
                        }
                    }
                }
            }
        }
        ModelShape::Cylinder { radius, length } => {
            let m = ((length / spacing).ceil() as usize).max(1);
            let n = rim_points.max(3);
            let rings = if faces_only { 1..m } else { 0..m + 1 };
            for r in rings {
                let z = -0.5 * length + length * r as f64 / m as f64;
                for k in 0..n {
                    let th = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
                    point(Vector3::new(radius * th.cos(), radius * th.sin(), z));
                }
            }
            let nr = ((radius / spacing).ceil() as usize).max(1);
            let caps: &[f64] = if faces_only {
                &[]
            } else {
                &[-0.5 * length, 0.5 * length]
            };
            for &z in caps {
                point(Vector3::new(0.0, 0.0, z));
                for i in 1..nr {
                    let rho = radius * i as f64 / nr as f64;
                    for k in 0..n {
                        let th = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
                        point(Vector3::new(rho * th.cos(), rho * th.sin(), z));
                    }
                }
            }
        }
        // spheres and capsules are exact already: no face samples
        ModelShape::Sphere { .. } | ModelShape::Capsule { .. } if faces_only => {}
        ModelShape::Sphere { radius } => pts.push(Feature {
            center: pl.trans,
            radius: *radius,
        }),
        ModelShape::Capsule { radius, length } => {
            for s in [-0.5, 0.5] {
                pts.push(Feature {
                    center: pl.act_point(&Vector3::new(0.0, 0.0, s * length)),
                    radius: *radius,
                });
            }
        }
        ModelShape::Mesh { .. } => {}
    }
    pts
}

/// Check that the forward dynamics of `model` is defined: its joint-space inertia `M`
/// (CRBA at the neutral configuration, armature included) must be positive definite. A
/// Cholesky factorisation runs through the velocity coordinates in order; the first pivot
/// that is not positive (relative to the largest diagonal entry, tolerance 1e-12) names its
/// joint and the link that joint moves. Typical cause: a link without `<inertial>` (or with
/// a zero mass and inertia) at the end of a movable joint, which the articulated-body
/// algorithm would divide by zero for.
///
/// # Errors
/// [`SimError::SingularInertia`] naming the link and the joint.
pub fn check_integrable(model: &Model, data: &mut Data) -> Result<(), SimError> {
    let q = model.neutral();
    let m = model::crba(model, data, &q).clone();
    let n = model.nv;
    let scale = (0..n).map(|k| m[(k, k)].abs()).fold(0.0, f64::max);
    let tol = 1e-12 * scale.max(f64::MIN_POSITIVE);
    let mut l = nalgebra::DMatrix::<f64>::zeros(n, n);
    for k in 0..n {
        let mut d = m[(k, k)];
        for c in 0..k {
            d -= l[(k, c)] * l[(k, c)];
        }
        if d.is_nan() || d <= tol {
            let j = (1..model.njoints)
                .find(|&j| {
                    let iv = model.idx_v[j];
                    (iv..iv + model.kinds[j].nv()).contains(&k)
                })
                .unwrap_or(0);
            let subtree: f64 = (j..=model.subtree_last[j])
                .map(|i| model.inertias[i].mass)
                .sum();
            let message = if m[(k, k)] <= tol {
                format!(
                    "the joint-space inertia is singular: the bodies moved by this joint (mass {subtree} kg) have no inertia about its axis; give the link an <inertial> with a rotational inertia, add an armature, or make the joint fixed"
                )
            } else {
                "the joint-space inertia is singular: this joint's motion is a combination of its ancestors' (no inertia of its own)".to_string()
            };
            return Err(SimError::SingularInertia {
                link: model.body_names[j].clone(),
                joint: model.names[j].clone(),
                message,
            });
        }
        let d = d.sqrt();
        l[(k, k)] = d;
        for r in k + 1..n {
            let mut s = m[(r, k)];
            for c in 0..k {
                s -= l[(r, c)] * l[(k, c)];
            }
            l[(r, k)] = s / d;
        }
    }
    Ok(())
}
