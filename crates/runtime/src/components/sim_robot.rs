//! `SimRobot`: the robot component's simulator backend — the `sim` crate's floating-base
//! HRP-2 (ABA dynamics, PD servos, compliant contact, seeded sensor noise) in a scene.
//!
//! Mapping: joint commands become the servo targets of the actuated joints (feed-forward
//! torques are not modelled by the simulator's servos and are ignored); the published
//! readings are the simulator's encoders, ankle F/T sensors and IMU (gyro, accelerometer),
//! with the waist orientation taken from the true state (what an attitude estimator gives
//! on the real robot); the state is the true `q`, `v` and CoM. The robot is reported
//! fallen once the waist drops below `fallen_waist_height`.
//!
//! The IMU and ankle F/T fields are means over the last `sensor_mean_samples` simulator
//! steps (a boxcar anti-aliasing filter, 5 ms by default, one 200 Hz control period): a
//! consumer that takes one instantaneous 1 kHz sample per 5 ms aliases the contact
//! vibrations (integrating such gyro samples drifted the stabilizer's attitude estimate by
//! 1.5 deg over a walk; see `stabilizer`'s documentation). Encoders are not filtered.
//! The readings also carry the drives' applied torques (`joint_torque`) and the gripper's
//! contact (`gripper_contact`: any contact between the robot and a free object).
//!
//! Scene commands (`scene_command`, simulation only: the experimenter's hand) cut a free
//! object's string.

use nalgebra::DVector;
use serde::Deserialize;
use sim::{Scene, Simulator};

use super::cfg_err;
use super::robot::{JointTarget, RobotBackend};
use crate::error::{Result, RuntimeError};
use crate::msg::{RobotState, SceneCommand, SensorReading};

/// Configuration of [`SimRobot`].
#[derive(Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields, default)]
pub struct SimRobotConfig {
    /// Scene file (TOML, `sim` crate format): found as [`sim::Scene::from_file`] finds it
    /// (relative to the working directory, else `WALKVISION_DATA`, else built in); in a
    /// scenario file, relative to the scenario file. Default `scenes/empty_room.toml`
    /// (the built-in scene unless the working directory has one).
    pub scene: String,
    /// Waist height (m) below which the robot counts as fallen.
    pub fallen_waist_height: f64,
    /// Number of 1 ms simulator samples averaged in the published IMU and F/T readings
    /// (1 = instantaneous; at most [`MAX_MEAN_SAMPLES`]).
    pub sensor_mean_samples: usize,
}

/// Largest [`SimRobotConfig::sensor_mean_samples`].
pub const MAX_MEAN_SAMPLES: usize = 64;

/// One filtered sample: gyro (3), accelerometer (3), right F/T (6), left F/T (6).
type FilterSample = [f64; 18];

impl Default for SimRobotConfig {
    fn default() -> Self {
        Self {
            scene: "scenes/empty_room.toml".into(),
            fallen_waist_height: 0.4,
            sensor_mean_samples: 5,
        }
    }
}

/// See the module documentation.
pub struct SimRobot {
    cfg: SimRobotConfig,
    sim: Simulator,
    q_ref: DVector<f64>,
    v_ref: DVector<f64>,
    idx_q: Vec<usize>,
    idx_v: Vec<usize>,
    fallen: bool,
    stepped: bool,
    /// Ring of the last samples (preallocated, [`MAX_MEAN_SAMPLES`] long).
    ring: Vec<FilterSample>,
    ring_next: usize,
    ring_len: usize,
}

impl std::fmt::Debug for SimRobot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimRobot")
            .field("scene", &self.cfg.scene)
            .field("time", &self.sim.time)
            .field("fallen", &self.fallen)
            .finish()
    }
}

impl SimRobot {
    /// The simulator.
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }

    fn record_sample(&mut self) {
        let r = &self.sim.readings;
        let mut x = [0.0; 18];
        x[0..3].copy_from_slice(r.imu.gyro.as_slice());
        x[3..6].copy_from_slice(r.imu.accel.as_slice());
        for k in 0..2 {
            x[6 + 6 * k..9 + 6 * k].copy_from_slice(r.ft[k].force.as_slice());
            x[9 + 6 * k..12 + 6 * k].copy_from_slice(r.ft[k].torque.as_slice());
        }
        let n = self.cfg.sensor_mean_samples;
        self.ring[self.ring_next] = x;
        self.ring_next = (self.ring_next + 1) % n;
        self.ring_len = (self.ring_len + 1).min(n);
    }

    fn filtered(&self) -> FilterSample {
        let mut m = [0.0; 18];
        let n = self.ring_len.max(1);
        for x in &self.ring[..self.ring_len] {
            for (a, b) in m.iter_mut().zip(x) {
                *a += b;
            }
        }
        m.iter_mut().for_each(|a| *a /= n as f64);
        m
    }
}

impl RobotBackend for SimRobot {
    type Config = SimRobotConfig;

    fn new(cfg: SimRobotConfig, seed: u64) -> Result<Self> {
        let scene = Scene::from_file(&cfg.scene).map_err(|e| cfg_err("sim-robot scene", e))?;
        let sim = Simulator::new(&scene, seed).map_err(|e| cfg_err(&cfg.scene, e))?;
        let r = sim
            .robot
            .as_ref()
            .ok_or_else(|| cfg_err(&cfg.scene, "the scene has no robot"))?;
        let idx_q: Vec<usize> = r.actuated.iter().map(|&j| r.model.idx_q[j]).collect();
        let idx_v: Vec<usize> = r.actuated.iter().map(|&j| r.model.idx_v[j]).collect();
        if idx_q.is_empty() || idx_q.len() > crate::msg::MAX_JOINTS {
            return Err(cfg_err(
                &cfg.scene,
                format!("robot has {} actuated joints", idx_q.len()),
            ));
        }
        if !(1..=MAX_MEAN_SAMPLES).contains(&cfg.sensor_mean_samples) {
            return Err(cfg_err(
                "sensor_mean_samples",
                format!(
                    "{} must be in 1..={MAX_MEAN_SAMPLES}",
                    cfg.sensor_mean_samples
                ),
            ));
        }
        let q_ref = r.q.clone();
        let v_ref = DVector::zeros(r.model.nv);
        let ring = vec![[0.0; 18]; cfg.sensor_mean_samples];
        Ok(Self {
            ring,
            ring_next: 0,
            ring_len: 0,
            cfg,
            sim,
            q_ref,
            v_ref,
            idx_q,
            idx_v,
            fallen: false,
            stepped: false,
        })
    }

    fn n_joints(&self) -> usize {
        self.idx_q.len()
    }

    fn step(&mut self, t: &JointTarget, dt: f64) -> Result<()> {
        for (i, (&iq, &iv)) in self.idx_q.iter().zip(&self.idx_v).enumerate() {
            self.q_ref[iq] = t.position[i];
            self.v_ref[iv] = t.velocity[i];
        }
        self.sim
            .set_joint_targets(&self.q_ref, Some(&self.v_ref))
            .map_err(|e| RuntimeError::Component {
                component: "sim robot".into(),
                reason: e.to_string(),
            })?;
        let n = (dt / self.sim.dt).round().max(1.0) as usize;
        for _ in 0..n {
            self.sim.step();
            self.record_sample();
        }
        self.stepped = true;
        Ok(())
    }

    fn sensors(&mut self, out: &mut SensorReading) {
        let r = &self.sim.readings;
        let n = self.idx_q.len();
        out.joint_position.resize(n, 0.0);
        out.joint_velocity.resize(n, 0.0);
        out.joint_torque.resize(n, 0.0);
        out.gripper_contact =
            (0..self.sim.objects.len()).any(|i| self.sim.robot_object_contact(i).0 > 0);
        if let Some(robot) = self.sim.robot.as_ref() {
            for (t, &iv) in out.joint_torque.iter_mut().zip(&self.idx_v) {
                *t = robot.tau_applied[iv];
            }
        }
        if self.stepped {
            out.joint_position.copy_from_slice(r.encoders.as_slice());
            out.joint_velocity
                .copy_from_slice(r.joint_velocities_true.as_slice());
        } else if let Some(robot) = self.sim.robot.as_ref() {
            // Before the first step the simulator has no readings yet: report the initial
            // configuration (this is the posture the robot holds until commanded).
            for (k, &iq) in self.idx_q.iter().enumerate() {
                out.joint_position[k] = robot.q[iq];
            }
            out.joint_velocity.fill(0.0);
        }
        if let Some(robot) = self.sim.robot.as_ref() {
            out.imu_orientation = [robot.q[3], robot.q[4], robot.q[5], robot.q[6]];
        }
        if self.ring_len == 0 {
            let imu = &r.imu;
            out.imu_angular_velocity = [imu.gyro.x, imu.gyro.y, imu.gyro.z];
            out.imu_linear_acceleration = [imu.accel.x, imu.accel.y, imu.accel.z];
            let w = |k: usize| {
                let f = &r.ft[k];
                [
                    f.force.x, f.force.y, f.force.z, f.torque.x, f.torque.y, f.torque.z,
                ]
            };
            out.right_foot_wrench = w(0);
            out.left_foot_wrench = w(1);
        } else {
            let m = self.filtered();
            out.imu_angular_velocity.copy_from_slice(&m[0..3]);
            out.imu_linear_acceleration.copy_from_slice(&m[3..6]);
            out.right_foot_wrench.copy_from_slice(&m[6..12]);
            out.left_foot_wrench.copy_from_slice(&m[12..18]);
        }
    }

    fn scene_command(&mut self, cmd: &SceneCommand) -> bool {
        match self.sim.objects.iter_mut().find(|o| o.name == cmd.object) {
            Some(o) if cmd.cut_tether && o.tether.is_some() => {
                o.tether = None;
                true
            }
            _ => false,
        }
    }

    fn state(&mut self, out: &mut RobotState) {
        let Some(robot) = self.sim.robot.as_mut() else {
            return;
        };
        out.q.resize(robot.q.len(), 0.0);
        out.v.resize(robot.v.len(), 0.0);
        out.q.copy_from_slice(robot.q.as_slice());
        out.v.copy_from_slice(robot.v.as_slice());
        let c = robot.com();
        out.com = [c.x, c.y, c.z];
        if robot.q[2] < self.cfg.fallen_waist_height {
            self.fallen = true;
        }
        out.fallen = self.fallen;
        out.objects.resize(self.sim.objects.len(), [0.0; 7]);
        for (o, b) in out.objects.iter_mut().zip(&self.sim.objects) {
            let (p, r) = (b.position, b.orientation);
            *o = [p.x, p.y, p.z, r.w, r.i, r.j, r.k];
        }
    }
}
