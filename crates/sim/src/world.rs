//! The simulator: a scene's robot, free objects and static geometry, stepped together.

use model::Force;
use nalgebra::{DVector, Matrix3, Rotation3, Vector3};

use crate::body::RigidBody;
use crate::camera::RobotCamera;
use crate::contact::{
    ContactLaw, ContactState, PairLimit, Pose, Shape, combine_friction, combine_restitution,
    penetration,
};
use crate::error::SimError;
use crate::robot::Robot;
use crate::scene::Scene;
use crate::sensors::{FT_FRAMES, FtReading, IMU_FRAME, ImuReading, NoiseModel, SensorReadings};

/// What a contact target is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TargetKind {
    /// The ground plane.
    Ground,
    /// A static shape (box, wall piece, sphere, cylinder).
    Static,
    /// Free object `i`.
    Object(usize),
}

/// A shape that features collide with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    /// Shape in its own frame.
    pub shape: Shape,
    /// Pose in the world (updated every step for objects).
    pub pose: Pose,
    /// Friction coefficient.
    pub friction: f64,
    /// Restitution.
    pub restitution: f64,
    /// What it is.
    pub kind: TargetKind,
    bound: f64,
}

/// A lateral (or any) push: a constant world force applied at a robot body's centre of mass
/// during `[start, start + duration)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Push {
    /// Joint index of the pushed body (1 = the waist).
    pub joint: usize,
    /// Force, world (N).
    pub force: Vector3<f64>,
    /// Start time (s).
    pub start: f64,
    /// Duration (s).
    pub duration: f64,
}

/// The simulator.
#[derive(Clone, Debug)]
pub struct Simulator {
    /// The robot, if the scene has one.
    pub robot: Option<Robot>,
    /// Free objects.
    pub objects: Vec<RigidBody>,
    /// Contact targets: ground first, then static shapes, then one per object.
    pub targets: Vec<Target>,
    /// Contact law.
    pub law: ContactLaw,
    /// Gravity (world).
    pub gravity: Vector3<f64>,
    /// Step (s).
    pub dt: f64,
    /// Substeps per step.
    pub substeps: usize,
    /// Simulation time (s).
    pub time: f64,
    /// Active pushes (applied while their window is open).
    pub pushes: Vec<Push>,
    robot_states: Vec<ContactState>,
    object_states: Vec<ContactState>,
    object_feature_offset: Vec<usize>,
    /// States of (object feature, robot link shape) pairs: `slot * nls + shape`.
    object_link_states: Vec<ContactState>,
    /// States of the self-collision points, pair by pair (`self_state_offset`).
    self_states: Vec<ContactState>,
    self_state_offset: Vec<usize>,
    /// Whether any point of a self-collision pair was in contact at the last evaluation.
    self_pair_active: Vec<bool>,
    /// Contact wrench on each robot body over the last step (world frame, about the world
    /// origin), per joint: ground, static shapes, free objects and self-contact.
    pub robot_contact_wrench: Vec<Force>,
    /// Sensor readings of the last step.
    pub readings: SensorReadings,
    noise: NoiseModel,
    ft_frames: [Option<usize>; 4],
    imu_frame: Option<usize>,
    /// Cameras of the scene.
    pub cameras: Vec<RobotCamera>,
    first_object_target: usize,
}

impl Simulator {
    /// Build a simulator from a validated scene (robot paths resolved), with the sensor
    /// noise seed `seed`.
    ///
    /// # Errors
    /// Robot loading errors, unknown sensor/camera frames.
    pub fn new(scene: &Scene, seed: u64) -> Result<Simulator, SimError> {
        let robot = match &scene.robot {
            Some(r) => Some(Robot::from_spec(r, scene.ground.height)?),
            None => None,
        };
        Self::with_robot(scene, robot, seed)
    }

    /// Build with an already constructed robot (or none).
    ///
    /// # Errors
    /// Unknown camera frames.
    pub fn with_robot(
        scene: &Scene,
        robot: Option<Robot>,
        seed: u64,
    ) -> Result<Simulator, SimError> {
        let mut targets = Vec::new();
        let g = &scene.ground;
        targets.push(Target {
            shape: Shape::HalfSpace,
            pose: Pose {
                rot: Matrix3::identity(),
                trans: Vector3::new(0.0, 0.0, g.height),
            },
            friction: g.friction,
            restitution: g.restitution,
            kind: TargetKind::Ground,
            bound: f64::INFINITY,
        });
        let rot = |rpy: &[f64; 3]| *Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).matrix();
        let mut push_static = |shape: Shape, pose: Pose, mu: f64, e: f64| {
            targets.push(Target {
                shape,
                pose,
                friction: mu,
                restitution: e,
                kind: TargetKind::Static,
                bound: shape.bounding_radius(),
            })
        };
        for b in scene.all_static_boxes() {
            push_static(
                Shape::Box {
                    half: Vector3::from(b.size) * 0.5,
                },
                Pose {
                    rot: rot(&b.rpy),
                    trans: Vector3::from(b.position),
                },
                b.friction,
                b.restitution,
            );
        }
        for s in &scene.spheres {
            push_static(
                Shape::Sphere { radius: s.radius },
                Pose {
                    rot: Matrix3::identity(),
                    trans: Vector3::from(s.position),
                },
                s.friction,
                s.restitution,
            );
        }
        for c in &scene.cylinders {
            push_static(
                Shape::Cylinder {
                    radius: c.radius,
                    half_length: 0.5 * c.length,
                },
                Pose {
                    rot: rot(&c.rpy),
                    trans: Vector3::from(c.position),
                },
                c.friction,
                c.restitution,
            );
        }
        let first_object_target = targets.len();
        let objects: Vec<RigidBody> = scene.objects.iter().map(RigidBody::from_spec).collect();
        for (i, o) in objects.iter().enumerate() {
            targets.push(Target {
                shape: o.shape,
                pose: o.pose(),
                friction: o.friction,
                restitution: o.restitution,
                kind: TargetKind::Object(i),
                bound: o.shape.bounding_radius(),
            });
        }
        let nt = targets.len();
        let mut object_feature_offset = Vec::with_capacity(objects.len());
        let mut nof = 0;
        for o in &objects {
            object_feature_offset.push(nof);
            nof += o.features.len();
        }
        let (nrf, nact, njoints, nls) = match &robot {
            Some(r) => (
                r.features.len(),
                r.actuated.len(),
                r.model.njoints,
                r.link_shapes.len(),
            ),
            None => (0, 0, 0, 0),
        };
        let mut self_state_offset = Vec::new();
        let mut nself = 0;
        if let Some(r) = &robot {
            for p in &r.self_pairs {
                self_state_offset.push(nself);
                nself += p.end - p.start;
            }
        }
        let mut readings = SensorReadings::new(nact);
        let mut ft_frames = [None; 4];
        let mut imu_frame = None;
        let mut cameras = Vec::new();
        if let Some(r) = &robot {
            for (k, name) in FT_FRAMES.iter().enumerate() {
                ft_frames[k] = r.model.frame_id(name);
                readings.ft_present[k] = ft_frames[k].is_some();
            }
            imu_frame = r.model.frame_id(IMU_FRAME);
            readings.imu_present = imu_frame.is_some();
            for c in &scene.cameras {
                cameras.push(RobotCamera::new(c, r)?);
            }
        }
        let mut sim = Simulator {
            robot,
            objects,
            targets,
            law: ContactLaw::from(&scene.contact),
            gravity: Vector3::from(scene.gravity),
            dt: scene.simulation.dt,
            substeps: scene.simulation.substeps,
            time: 0.0,
            pushes: Vec::with_capacity(8),
            robot_states: vec![ContactState::default(); nrf * nt],
            object_states: vec![ContactState::default(); nof * nt],
            object_feature_offset,
            object_link_states: vec![ContactState::default(); nof * nls],
            self_pair_active: vec![false; self_state_offset.len()],
            self_states: vec![ContactState::default(); nself],
            self_state_offset,
            robot_contact_wrench: vec![Force::zero(); njoints],
            readings,
            noise: NoiseModel::new(&scene.sensors, seed),
            ft_frames,
            imu_frame,
            cameras,
            first_object_target,
        };
        if let Some(r) = sim.robot.as_mut() {
            r.model.gravity = sim.gravity;
        }
        Ok(sim)
    }

    /// Set the robot's servo targets (full nq configuration; only actuated joints are used)
    /// and optional velocity targets (nv).
    ///
    /// # Errors
    /// [`SimError::Dimension`] on a size mismatch, [`SimError::UnknownName`] without robot.
    pub fn set_joint_targets(
        &mut self,
        q_ref: &DVector<f64>,
        v_ref: Option<&DVector<f64>>,
    ) -> Result<(), SimError> {
        let r = self.robot.as_mut().ok_or_else(|| SimError::UnknownName {
            what: "robot",
            name: "<none in scene>".into(),
        })?;
        if q_ref.len() != r.model.nq {
            return Err(SimError::Dimension {
                what: "q_ref",
                expected: r.model.nq,
                got: q_ref.len(),
            });
        }
        r.q_ref.copy_from(q_ref);
        match v_ref {
            Some(v) => {
                if v.len() != r.model.nv {
                    return Err(SimError::Dimension {
                        what: "v_ref",
                        expected: r.model.nv,
                        got: v.len(),
                    });
                }
                r.v_ref.copy_from(v);
            }
            None => r.v_ref.fill(0.0),
        }
        Ok(())
    }

    /// Advance by one step `dt` (in `substeps` substeps); fills [`Simulator::readings`].
    /// Does not allocate.
    pub fn step(&mut self) {
        let h = self.dt / self.substeps as f64;
        for w in self.robot_contact_wrench.iter_mut() {
            *w = Force::zero();
        }
        for _ in 0..self.substeps {
            self.substep(h);
        }
        self.read_sensors();
    }

    fn substep(&mut self, h: f64) {
        let nt = self.targets.len();
        for (i, o) in self.objects.iter().enumerate() {
            self.targets[self.first_object_target + i].pose = o.pose();
        }
        let law = self.law;
        let inv_sub = 1.0 / self.substeps as f64;
        // Robot features.
        if let Some(robot) = self.robot.as_mut() {
            robot.begin_step();
            if !self.objects.is_empty() || !robot.self_pairs.is_empty() {
                robot.update_link_shape_poses();
            }
            // Self-collision: points of one link shape against a shape of another branch.
            for p in 0..robot.self_pairs.len() {
                let pair = robot.self_pairs[p];
                let (src, tgt) = (
                    robot.link_shapes[pair.source],
                    robot.link_shapes[pair.target],
                );
                let tpose = robot.link_shape_poses[pair.target];
                let spose = robot.link_shape_poses[pair.source];
                let off = self.self_state_offset[p];
                let states = &mut self.self_states[off..off + pair.end - pair.start];
                if (spose.trans - tpose.trans).norm() > src.bound + tgt.bound {
                    if self.self_pair_active[p] {
                        for st in states.iter_mut() {
                            st.active = false;
                            st.normal_force = 0.0;
                        }
                        self.self_pair_active[p] = false;
                    }
                    continue;
                }
                let mut any = false;
                for (k, st) in (pair.start..pair.end).zip(states.iter_mut()) {
                    let rf = robot.self_features[k];
                    let c = robot.data.omi[rf.joint].act_point(&rf.feature.center);
                    let pen = if (c - tpose.trans).norm() > tgt.bound + rf.feature.radius {
                        None
                    } else {
                        penetration(&tgt.shape, &tpose, &c, rf.feature.radius)
                    };
                    let Some(pen) = pen else {
                        st.active = false;
                        st.normal_force = 0.0;
                        continue;
                    };
                    any = true;
                    let v_rel = robot.point_velocity(src.joint, &pen.point)
                        - robot.point_velocity(tgt.joint, &pen.point);
                    let f = law.force(st, &pen, &v_rel, &tpose, robot.friction, robot.restitution);
                    robot.apply_force(src.joint, &f, &pen.point);
                    robot.apply_force(tgt.joint, &(-f), &pen.point);
                    self.robot_contact_wrench[src.joint] +=
                        Force::at_point(f * inv_sub, &pen.point);
                    self.robot_contact_wrench[tgt.joint] +=
                        Force::at_point(-f * inv_sub, &pen.point);
                }
                self.self_pair_active[p] = any;
            }
            for p in &self.pushes {
                if self.time >= p.start
                    && self.time < p.start + p.duration
                    && p.joint < robot.model.njoints
                {
                    let c = robot.data.omi[p.joint].act_point(&robot.model.inertias[p.joint].lever);
                    robot.apply_force(p.joint, &p.force, &c);
                }
            }
            for fi in 0..robot.features.len() {
                let rf = robot.features[fi];
                let c = robot.feature_center(fi);
                for ti in 0..nt {
                    let t = &self.targets[ti];
                    let st = &mut self.robot_states[fi * nt + ti];
                    let pen = if t.kind == TargetKind::Ground {
                        if fi >= robot.first_surface_sample
                            || c.z - rf.feature.radius >= t.pose.trans.z
                        {
                            None
                        } else {
                            penetration(&t.shape, &t.pose, &c, rf.feature.radius)
                        }
                    } else if (c - t.pose.trans).norm() > t.bound + rf.feature.radius
                        || (matches!(t.kind, TargetKind::Object(_))
                            && matches!(t.shape, Shape::Sphere { .. }))
                    {
                        // A free ball is tested exactly against the robot's link shapes
                        // (object pass below), not through the links' points.
                        None
                    } else {
                        penetration(&t.shape, &t.pose, &c, rf.feature.radius)
                    };
                    let Some(pen) = pen else {
                        st.active = false;
                        st.normal_force = 0.0;
                        continue;
                    };
                    let mut v_rel = robot.point_velocity(rf.joint, &pen.point);
                    if let TargetKind::Object(o) = t.kind {
                        v_rel -= self.objects[o].point_velocity(&pen.point);
                    }
                    let mu = combine_friction(robot.friction, t.friction);
                    let e = combine_restitution(robot.restitution, t.restitution);
                    // A free object's mass bounds the explicit terms (the robot's links
                    // are much heavier); the ground and static shapes keep the plain law.
                    let limit = match t.kind {
                        TargetKind::Object(o) => Some(PairLimit {
                            mass: PairLimit::point_mass(self.objects[o].mass),
                            step: h,
                        }),
                        _ => None,
                    };
                    let f = law.force_limited(st, &pen, &v_rel, &t.pose, mu, e, limit);
                    robot.apply_force(rf.joint, &f, &pen.point);
                    self.robot_contact_wrench[rf.joint] += Force::at_point(f * inv_sub, &pen.point);
                    if let TargetKind::Object(o) = t.kind {
                        self.objects[o].apply_force(&(-f), &pen.point);
                    }
                }
            }
        }
        // Object features.
        for oi in 0..self.objects.len() {
            let pose = self.objects[oi].pose();
            let own_shape = self.objects[oi].shape;
            for k in 0..self.objects[oi].features.len() {
                let feat = self.objects[oi].features[k];
                let c = pose.apply(&feat.center);
                let slot = self.object_feature_offset[oi] + k;
                for ti in 0..nt {
                    let t = self.targets[ti];
                    let st = &mut self.object_states[slot * nt + ti];
                    let skip = match t.kind {
                        TargetKind::Object(o2) => {
                            o2 == oi
                                || (own_shape.is_smooth() && t.shape.is_smooth() && o2 < oi)
                                || (matches!(own_shape, Shape::Box { .. }) && t.shape.is_smooth())
                        }
                        _ => false,
                    };
                    let pen = if skip {
                        None
                    } else if t.kind == TargetKind::Ground {
                        if c.z - feat.radius >= t.pose.trans.z {
                            None
                        } else {
                            penetration(&t.shape, &t.pose, &c, feat.radius)
                        }
                    } else if (c - t.pose.trans).norm() > t.bound + feat.radius {
                        None
                    } else {
                        penetration(&t.shape, &t.pose, &c, feat.radius)
                    };
                    let Some(pen) = pen else {
                        st.active = false;
                        st.normal_force = 0.0;
                        continue;
                    };
                    let mut v_rel = self.objects[oi].point_velocity(&pen.point);
                    if let TargetKind::Object(o2) = t.kind {
                        v_rel -= self.objects[o2].point_velocity(&pen.point);
                    }
                    let mu = combine_friction(self.objects[oi].friction, t.friction);
                    let e = combine_restitution(self.objects[oi].restitution, t.restitution);
                    let m = PairLimit::point_mass(self.objects[oi].mass);
                    let mass = match t.kind {
                        TargetKind::Object(o2) => {
                            let m2 = PairLimit::point_mass(self.objects[o2].mass);
                            m * m2 / (m + m2)
                        }
                        _ => m,
                    };
                    let limit = Some(PairLimit { mass, step: h });
                    let f = law.force_limited(st, &pen, &v_rel, &t.pose, mu, e, limit);
                    self.objects[oi].apply_force(&f, &pen.point);
                    if let TargetKind::Object(o2) = t.kind {
                        self.objects[o2].apply_force(&(-f), &pen.point);
                    }
                }
                // The same feature against the robot's link shapes: equal and opposite
                // forces on the object and on the link's body, at the contact point.
                let Some(robot) = self.robot.as_mut() else {
                    continue;
                };
                let nls = robot.link_shapes.len();
                for ls in 0..nls {
                    let lsh = robot.link_shapes[ls];
                    let lpose = robot.link_shape_poses[ls];
                    let st = &mut self.object_link_states[slot * nls + ls];
                    let pen = if (c - lpose.trans).norm() > lsh.bound + feat.radius {
                        None
                    } else {
                        penetration(&lsh.shape, &lpose, &c, feat.radius)
                    };
                    let Some(pen) = pen else {
                        st.active = false;
                        st.normal_force = 0.0;
                        st.twist = 0.0;
                        continue;
                    };
                    let o = &mut self.objects[oi];
                    let v_rel =
                        o.point_velocity(&pen.point) - robot.point_velocity(lsh.joint, &pen.point);
                    let mu = combine_friction(o.friction, robot.friction);
                    let e = combine_restitution(o.restitution, robot.restitution);
                    let limit = Some(PairLimit {
                        mass: PairLimit::point_mass(o.mass),
                        step: h,
                    });
                    let f = law.force_limited(st, &pen, &v_rel, &lpose, mu, e, limit);
                    // A gripper's soft contact also resists the relative spin about the
                    // normal (torsional friction).
                    let spin =
                        (o.angular_velocity - robot.angular_velocity(lsh.joint)).dot(&pen.normal);
                    let i_min = o.inertia.diagonal().min();
                    let t = law.spin_torque(
                        st,
                        spin,
                        st.normal_force,
                        mu,
                        feat.radius,
                        pen.depth,
                        i_min,
                        h,
                    );
                    let tv = pen.normal * t;
                    o.apply_force(&f, &pen.point);
                    o.apply_torque(&tv);
                    robot.apply_force(lsh.joint, &(-f), &pen.point);
                    robot.apply_torque(lsh.joint, &(-tv));
                    self.robot_contact_wrench[lsh.joint] +=
                        Force::at_point(-f * inv_sub, &pen.point);
                    self.robot_contact_wrench[lsh.joint].ang -= tv * inv_sub;
                }
            }
        }
        if let Some(robot) = self.robot.as_mut() {
            robot.finish_step(h);
        }
        let g = self.gravity;
        for o in self.objects.iter_mut() {
            o.apply_tether();
            o.integrate(h, &g);
        }
        self.time += h;
    }

    fn read_sensors(&mut self) {
        let Some(robot) = self.robot.as_ref() else {
            return;
        };
        let r = &mut self.readings;
        r.time = self.time - self.dt / self.substeps as f64;
        for (k, &j) in robot.actuated.iter().enumerate() {
            let q = robot.q[robot.model.idx_q[j]];
            r.encoders_true[k] = q;
            r.encoders[k] = self.noise.encoder(q);
            r.joint_velocities_true[k] = robot.v[robot.model.idx_v[j]];
        }
        for k in 0..4 {
            if let Some(f) = self.ft_frames[k] {
                let t = FtReading::from_force(&robot.transmitted_wrench(f));
                r.ft_true[k] = t;
                r.ft[k] = self.noise.ft(&t);
            }
        }
        if let Some(f) = self.imu_frame {
            let (gyro, accel) = robot.imu_true(f);
            let t = ImuReading { gyro, accel };
            r.imu_true = t;
            r.imu = self.noise.imu(&t);
        }
    }

    /// Total normal force currently carried by the robot features of body `joint` (N).
    pub fn robot_normal_force(&self, joint: usize) -> f64 {
        let Some(robot) = self.robot.as_ref() else {
            return 0.0;
        };
        let nt = self.targets.len();
        robot
            .features
            .iter()
            .enumerate()
            .filter(|(_, f)| f.joint == joint)
            .map(|(fi, _)| {
                (0..nt)
                    .map(|ti| self.robot_states[fi * nt + ti].normal_force)
                    .sum::<f64>()
            })
            .sum()
    }

    /// Number of robot features currently in contact.
    pub fn active_robot_contacts(&self) -> usize {
        self.robot_states.iter().filter(|s| s.active).count()
    }

    /// Contact of the robot with target `target` (an index into [`Simulator::targets`]) at
    /// the last contact evaluation: the number of robot features in contact with it and the
    /// sum of their normal forces (N). `(0, 0.0)` for an unknown target or without robot.
    pub fn robot_contact_with_target(&self, target: usize) -> (usize, f64) {
        let (Some(robot), nt) = (self.robot.as_ref(), self.targets.len()) else {
            return (0, 0.0);
        };
        if target >= nt {
            return (0, 0.0);
        }
        (0..robot.features.len())
            .map(|fi| &self.robot_states[fi * nt + target])
            .filter(|st| st.active)
            .fold((0, 0.0), |(n, f), st| (n + 1, f + st.normal_force))
    }

    /// Robot self-contact at the last contact evaluation: the number of self-collision
    /// points in contact and the sum of their normal forces (N).
    pub fn self_contact(&self) -> (usize, f64) {
        self.self_states
            .iter()
            .filter(|st| st.active)
            .fold((0, 0.0), |(n, f), st| (n + 1, f + st.normal_force))
    }

    /// Contact between the robot and free object `object` at the last contact evaluation
    /// (robot points on the object and object features on the robot's link shapes): the
    /// number of contact points and the sum of their normal forces (N). `(0, 0.0)` for an
    /// unknown object or without robot.
    pub fn robot_object_contact(&self, object: usize) -> (usize, f64) {
        let Some(robot) = self.robot.as_ref() else {
            return (0, 0.0);
        };
        if object >= self.objects.len() {
            return (0, 0.0);
        }
        let (n, f) = self.robot_contact_with_target(self.first_object_target + object);
        let nls = robot.link_shapes.len();
        let start = self.object_feature_offset[object] * nls;
        let end = start + self.objects[object].features.len() * nls;
        self.object_link_states[start..end]
            .iter()
            .filter(|st| st.active)
            .fold((n, f), |(n, f), st| (n + 1, f + st.normal_force))
    }

    /// Whether any robot feature on a body other than `allowed` is in contact.
    pub fn robot_touches_except(&self, allowed: &[usize]) -> bool {
        let Some(robot) = self.robot.as_ref() else {
            return false;
        };
        let nt = self.targets.len();
        robot.features.iter().enumerate().any(|(fi, f)| {
            !allowed.contains(&f.joint) && (0..nt).any(|ti| self.robot_states[fi * nt + ti].active)
        })
    }
}
