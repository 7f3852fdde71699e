//! `ServoRobot`: a fixed-base bank of PD-servoed joints, the bring-up backend of the robot
//! component (think of the robot hanging from its gantry, or a hardware driver talking to
//! position-controlled amplifiers).
//!
//! Each joint i is a unit-inertia second-order system under the servo law
//! `ddq_i = kp (q_ref_i - q_i) + kd (dq_ref_i - dq_i) + tau_ff_i`
//! (with `kd_hold` in place of `kd` while the robot holds), integrated with semi-implicit
//! Euler at the control period. Encoders add uniform noise of half-width `encoder_noise`
//! drawn from a seeded generator. The waist stays at `(0, 0, waist_height)` upright; the
//! IMU reads gravity only; each foot carries half the weight. The whole-body backend is the
//! `sim` crate's floating-base simulation, plugged in through the same trait.

use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use serde::Deserialize;

use super::robot::{JointTarget, RobotBackend};
use crate::error::{Result, RuntimeError};
use crate::msg::{RobotState, SensorReading};

/// Configuration of [`ServoRobot`].
#[derive(Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields, default)]
pub struct ServoConfig {
    /// Number of actuated joints (HRP-2: 30).
    pub n_joints: usize,
    /// Initial joint positions (empty = zeros; else exactly `n_joints` values).
    pub initial: Vec<f64>,
    /// Servo stiffness (1/s^2).
    pub kp: f64,
    /// Servo damping (1/s).
    pub kd: f64,
    /// Damping while holding (watchdog), 1/s.
    pub kd_hold: f64,
    /// Half-width of the uniform encoder noise (rad).
    pub encoder_noise: f64,
    /// Waist height (m).
    pub waist_height: f64,
    /// Total mass (kg), for the foot force sensors.
    pub mass: f64,
}

impl Default for ServoConfig {
    fn default() -> Self {
        Self {
            n_joints: 30,
            initial: Vec::new(),
            kp: 900.0,
            kd: 60.0,
            kd_hold: 90.0,
            encoder_noise: 0.0,
            waist_height: 0.6487,
            mass: 58.0,
        }
    }
}

/// See the module documentation.
#[derive(Debug)]
pub struct ServoRobot {
    cfg: ServoConfig,
    q: Vec<f64>,
    dq: Vec<f64>,
    rng: SmallRng,
}

impl ServoRobot {
    /// True joint positions (no noise).
    pub fn positions(&self) -> &[f64] {
        &self.q
    }
    /// True joint rates.
    pub fn velocities(&self) -> &[f64] {
        &self.dq
    }
}

impl RobotBackend for ServoRobot {
    type Config = ServoConfig;

    fn new(cfg: ServoConfig, seed: u64) -> Result<Self> {
        let n = cfg.n_joints;
        if n == 0 || n > crate::msg::MAX_JOINTS {
            return Err(RuntimeError::Config {
                what: "servo backend".into(),
                reason: format!("n_joints {n} must be in 1..={}", crate::msg::MAX_JOINTS),
            });
        }
        if !cfg.initial.is_empty() && cfg.initial.len() != n {
            return Err(RuntimeError::Config {
                what: "servo backend".into(),
                reason: format!("initial has {} values, n_joints is {n}", cfg.initial.len()),
            });
        }
        for (k, v) in [("kp", cfg.kp), ("kd", cfg.kd), ("kd_hold", cfg.kd_hold)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(RuntimeError::Config {
                    what: "servo backend".into(),
                    reason: format!("{k} = {v} must be finite and >= 0"),
                });
            }
        }
        let q = if cfg.initial.is_empty() {
            vec![0.0; n]
        } else {
            cfg.initial.clone()
        };
        Ok(Self {
            cfg,
            q,
            dq: vec![0.0; n],
            rng: SmallRng::seed_from_u64(seed),
        })
    }

    fn n_joints(&self) -> usize {
        self.cfg.n_joints
    }

    fn step(&mut self, t: &JointTarget, dt: f64) -> Result<()> {
        let kd = if t.hold {
            self.cfg.kd_hold
        } else {
            self.cfg.kd
        };
        for i in 0..self.q.len() {
            let acc = self.cfg.kp * (t.position[i] - self.q[i])
                + kd * (t.velocity[i] - self.dq[i])
                + t.torque[i];
            self.dq[i] += acc * dt;
            self.q[i] += self.dq[i] * dt;
        }
        Ok(())
    }

    fn sensors(&mut self, out: &mut SensorReading) {
        let n = self.q.len();
        out.joint_position.resize(n, 0.0);
        out.joint_velocity.resize(n, 0.0);
        let w = self.cfg.encoder_noise;
        for i in 0..n {
            let noise = if w > 0.0 {
                self.rng.random_range(-w..=w)
            } else {
                0.0
            };
            out.joint_position[i] = self.q[i] + noise;
            out.joint_velocity[i] = self.dq[i];
        }
        out.imu_orientation = [1.0, 0.0, 0.0, 0.0];
        out.imu_angular_velocity = [0.0; 3];
        out.imu_linear_acceleration = [0.0, 0.0, 9.81];
        let fz = 0.5 * self.cfg.mass * 9.81;
        out.right_foot_wrench = [0.0, 0.0, fz, 0.0, 0.0, 0.0];
        out.left_foot_wrench = [0.0, 0.0, fz, 0.0, 0.0, 0.0];
    }

    fn state(&mut self, out: &mut RobotState) {
        let n = self.q.len();
        out.q.resize(7 + n, 0.0);
        out.v.resize(6 + n, 0.0);
        out.q[..7].copy_from_slice(&[0.0, 0.0, self.cfg.waist_height, 1.0, 0.0, 0.0, 0.0]);
        out.q[7..].copy_from_slice(&self.q);
        out.v[..6].fill(0.0);
        out.v[6..].copy_from_slice(&self.dq);
        out.com = [0.0, 0.0, self.cfg.waist_height + 0.1];
        out.fallen = false;
    }
}
