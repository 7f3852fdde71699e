//! # walkvision-stabilizer: balance feedback for walking
//!
//! The pattern generator plans a motion that is balanced for the *model*; on the (simulated)
//! robot the contacts are compliant, the servos sag and the model is not exact, so the
//! robot leans, the measured ZMP leaves its reference and an open-loop walk can fall. This
//! crate closes the loop, once per control period, from the two ankle force/torque sensors
//! and the chest IMU, in the spirit of Kajita et al. (IROS 2010, "Biped walking stabilization
//! based on linear inverted pendulum tracking") and Caron et al. (ICRA 2019, LIPM
//! stabilizer):
//!
//! 1. **Measured ZMP** from the ankle F/T wrenches `(f_i, τ_i)` (sensor frames), placed at
//!    the planned feet. Each sensor does not weigh the foot below it (1.2 kg): the foot's
//!    `m (a - g)` at its centre of mass ([`SensorLoad`], from the model; `a` the planned
//!    sole acceleration) is added back first, as HRP-2's own software compensates the
//!    sensor's load. With the sensor origin `s_i` (world) and the sole plane `z = h`,
//!    `p_x = Σ (s_x f_z - τ_y - (s_z - h) f_x) / Σ f_z`,
//!    `p_y = Σ (s_y f_z + τ_x - (s_z - h) f_y) / Σ f_z` (world-aligned wrenches), and the
//!    same per foot for its centre of pressure.
//! 2. **Attitude estimate**: a complementary filter on the IMU: the gyro integrated on
//!    SO(3) and pulled towards the accelerometer's gravity direction with time constant
//!    `attitude_filter_time`. Its roll/pitch minus the plan's is the body tilt `θ`. The
//!    planned CoM acceleration is removed from the accelerometer's specific force before
//!    it is taken for gravity, and samples whose magnitude is more than 20 % away from `g`
//!    (impacts) are skipped. The readings must be the means over the control period (as
//!    [`closed_loop`] passes them): one instantaneous gyro sample per 5 ms aliases the
//!    contact vibrations and its integral drifted by 1.5 deg over a 10-step walk.
//! 3. **DCM feedback**: with `ω = sqrt(g / z_c)` (`z_c` the plan's CoM height above the
//!    supporting soles of this tick, [`StabilizerInput::com_height`]: the step-over lowers
//!    the waist), the CoM error is estimated as
//!    `e_c = Δc + z_c (θ_pitch, -θ_roll)` (the whole robot rotating about its feet), and
//!    `e_ξ = e_c + ė_c / ω` (gyro for the tilt rate). The desired ZMP is
//!    `p_d = p_ref + k_ξ e_ξ`, clamped into the support region: the divergent component
//!    then obeys `ė_ξ = ω (1 - k_ξ) e_ξ`, which converges for `k_ξ > 1`.
//! 4. **CoM admittance** (shifts the waist horizontally): `Δc̈ = k_z (p_meas - p_d) -
//!    k_v Δċ - k_p Δc`, bounded by `max_com_offset`. Moving the CoM back when the measured
//!    ZMP lags behind the desired one pushes the ZMP forward (cart-table:
//!    `p = c - c̈ / ω²`).
//! 5. **Ankle admittance**: each loaded foot's desired centre of pressure is its sole
//!    centre shifted by `p_d - p_ref` (in single support: `p_d`), clamped to the sole; the
//!    foot's roll/pitch offsets follow `θ̇_y = k_a w (p_des,x - p_cop,x) - θ_y / T_a`,
//!    `θ̇_x = -k_a w (p_des,y - p_cop,y) - θ_x / T_a`, with `w = f_z / (m g)` so that an
//!    unloaded (swing) foot returns to the plan. Pitching the toe down moves the centre of
//!    pressure forward; rolling the outer edge down moves it outward.
//! 6. **Foot force difference control** (Kajita et al. 2010, § IV-C): the measured total
//!    vertical force is split by the desired ZMP's position on the segment between the
//!    soles, `α = clamp((p_d - r)·(l - r) / |l - r|², 0, 1)` (α = 1 / 0 in left / right
//!    single support), `f_l,d = α f`, `f_r,d = (1 - α) f`, and the soles move vertically in
//!    opposite directions by `±Δz / 2` with
//!    `Δż = k_f ((f_l - f_r) - (f_l,d - f_r,d)) - Δz / T_f`, bounded. In the simulator the
//!    support foot sinks ~2 mm into the compliant floor and rolls, so the swing foot,
//!    whose planned height approaches the floor as `(1 - τ)³`, touched down ~0.07 s early;
//!    position-controlled, it then levered the robot back onto the old support foot, the
//!    weight transfer came late and the CoM overshot outward (the ZMP rocked to the outer
//!    sole edges). With this loop the early contact force lifts the landing foot instead.
//! 7. **Body attitude feedback**: the waist is rotated against the tilt,
//!    `Δφ̇ = -k_att θ - Δφ / T_att`, bounded.
//!
//! The corrections are realised by the analytical leg IK ([`model::ik::LegIk`]): the waist
//! moved by `Δc` and rotated by `Δφ`, the soles rotated by the ankle offsets and raised by
//! `±Δz / 2`, and the six leg joints solved for each leg. If the IK rejects a corrected pose the planned leg
//! joints are kept for that tick (counted in [`StabilizerOutput::ik_failures`]).
//!
//! [`Stabilizer::tick`] does not allocate.
//!
//! [`closed_loop`] runs a footstep plan through the pattern generator (`walk`), this
//! stabilizer and the simulator (`sim`), and records planned and measured motion, contact
//! forces and a summary (fall, waist error, foot slip, ZMP margin, pushes): the engine of
//! `walkvision sim` (source `crates/walkvision/src/cmd_sim.rs`).

#![warn(missing_docs)]

pub mod closed_loop;
pub mod step_over;

use model::ik::LegIk;
use model::{Data, Model, Se3};
use nalgebra::{DVector, Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Errors of the stabilizer.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum StabilizerError {
    /// A model error (missing frame or leg chain).
    #[error("model: {0}")]
    Model(#[from] model::ModelError),
    /// A frame or joint the stabilizer needs is missing.
    #[error("the model has no {what} '{name}'")]
    Missing {
        /// What kind of thing.
        what: &'static str,
        /// Its name.
        name: String,
    },
    /// An input vector has the wrong size.
    #[error("{what}: expected length {expected}, got {got}")]
    Dimension {
        /// Which vector.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// A parameter is out of range.
    #[error("stabilizer parameter `{name}` = {value}: {message}")]
    Parameter {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is wrong.
        message: &'static str,
    },
}

/// Gains and limits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StabilizerParams {
    /// Control period (s).
    pub dt: f64,
    /// CoM height above the soles used for `ω` (m).
    pub com_height: f64,
    /// Gravity (m/s^2).
    pub gravity: f64,
    /// DCM gain `k_ξ` (> 1).
    pub dcm_gain: f64,
    /// CoM admittance gain `k_z` (1/s^2).
    pub zmp_gain: f64,
    /// CoM admittance damping `k_v` (1/s).
    pub com_damping: f64,
    /// CoM admittance return stiffness `k_p` (1/s^2).
    pub com_stiffness: f64,
    /// Bound of `|Δc|` per axis (m).
    pub max_com_offset: f64,
    /// Ankle admittance gain `k_a` (rad/s per m of CoP error at full load).
    pub ankle_gain: f64,
    /// Ankle return time constant `T_a` (s).
    pub ankle_time_constant: f64,
    /// Bound of the ankle offsets (rad).
    pub max_ankle_angle: f64,
    /// Body attitude gain `k_att` (1/s).
    pub attitude_gain: f64,
    /// Attitude correction return time constant (s).
    pub attitude_time_constant: f64,
    /// Bound of the waist attitude correction (rad).
    pub max_attitude_correction: f64,
    /// Complementary filter time constant (s).
    pub attitude_filter_time: f64,
    /// Vertical force below which a foot counts as unloaded (N).
    pub min_foot_force: f64,
    /// Sole length (m), for clamping desired centres of pressure.
    pub sole_length: f64,
    /// Sole width (m).
    pub sole_width: f64,
    /// Safety margin inside the sole (m).
    pub sole_margin: f64,
    /// Robot weight `m g` (N), for the load ratio `w`; 0 = take it from the model.
    pub weight: f64,
    /// Foot force difference control gain `k_f` (m/(N s)): rate of the foot height
    /// difference per newton of vertical force distribution error.
    pub force_diff_gain: f64,
    /// Return time constant `T_f` of the foot height difference (s).
    pub force_diff_time_constant: f64,
    /// Bound of the foot height difference `|Δz|` (m).
    pub max_foot_height_difference: f64,
    /// Whether [`closed_loop`] passes the plan's CoM height above the supporting soles to
    /// every tick ([`StabilizerInput::com_height`]) instead of the constant `com_height`.
    pub follow_planned_com_height: bool,
}

impl Default for StabilizerParams {
    fn default() -> Self {
        Self {
            dt: 0.005,
            com_height: 0.807,
            gravity: 9.81,
            dcm_gain: 2.0,
            zmp_gain: 5.0,
            com_damping: 10.0,
            com_stiffness: 5.0,
            max_com_offset: 0.04,
            ankle_gain: 0.5,
            ankle_time_constant: 0.5,
            max_ankle_angle: 0.1,
            attitude_gain: 1.0,
            attitude_time_constant: 1.0,
            max_attitude_correction: 0.1,
            attitude_filter_time: 4.0,
            min_foot_force: 30.0,
            sole_length: 0.2172,
            sole_width: 0.138,
            sole_margin: 0.02,
            weight: 0.0,
            force_diff_gain: 3.0e-4,
            force_diff_time_constant: 0.5,
            max_foot_height_difference: 0.02,
            follow_planned_com_height: true,
        }
    }
}

impl StabilizerParams {
    /// Check the parameters.
    ///
    /// # Errors
    /// [`StabilizerError::Parameter`] naming the first bad one.
    pub fn validate(&self) -> Result<(), StabilizerError> {
        let pos = [
            ("dt", self.dt),
            ("com_height", self.com_height),
            ("gravity", self.gravity),
            ("ankle_time_constant", self.ankle_time_constant),
            ("attitude_time_constant", self.attitude_time_constant),
            ("attitude_filter_time", self.attitude_filter_time),
            ("sole_length", self.sole_length),
            ("sole_width", self.sole_width),
            ("force_diff_time_constant", self.force_diff_time_constant),
        ];
        for (name, value) in pos {
            if !(value.is_finite() && value > 0.0) {
                return Err(StabilizerError::Parameter {
                    name,
                    value,
                    message: "must be a finite number > 0",
                });
            }
        }
        let nonneg = [
            ("zmp_gain", self.zmp_gain),
            ("com_damping", self.com_damping),
            ("com_stiffness", self.com_stiffness),
            ("max_com_offset", self.max_com_offset),
            ("ankle_gain", self.ankle_gain),
            ("max_ankle_angle", self.max_ankle_angle),
            ("attitude_gain", self.attitude_gain),
            ("max_attitude_correction", self.max_attitude_correction),
            ("min_foot_force", self.min_foot_force),
            ("sole_margin", self.sole_margin),
            ("weight", self.weight),
            ("force_diff_gain", self.force_diff_gain),
            (
                "max_foot_height_difference",
                self.max_foot_height_difference,
            ),
        ];
        for (name, value) in nonneg {
            if !(value.is_finite() && value >= 0.0) {
                return Err(StabilizerError::Parameter {
                    name,
                    value,
                    message: "must be a finite number >= 0",
                });
            }
        }
        if !(self.dcm_gain.is_finite() && self.dcm_gain >= 1.0) {
            return Err(StabilizerError::Parameter {
                name: "dcm_gain",
                value: self.dcm_gain,
                message: "must be >= 1 for the DCM to converge",
            });
        }
        Ok(())
    }
}

/// Support phase of the plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Support {
    /// Both feet.
    Double,
    /// Left foot only.
    Left,
    /// Right foot only.
    Right,
}

/// A planned sole pose (flat foot): position of the sole frame and yaw.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct SolePlan {
    /// Position (world, m).
    pub position: Vector3<f64>,
    /// Yaw (rad).
    pub yaw: f64,
}

/// A 6-axis F/T reading in the sensor frame.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Wrench {
    /// Force (N).
    pub force: Vector3<f64>,
    /// Torque about the sensor origin (N m).
    pub torque: Vector3<f64>,
}

/// One tick of input: the plan and the measurements.
#[derive(Clone, Copy, Debug)]
pub struct StabilizerInput<'a> {
    /// Planned configuration (nq).
    pub q_plan: &'a DVector<f64>,
    /// Planned CoM (world).
    pub com: Vector3<f64>,
    /// Planned CoM velocity (world).
    pub com_vel: Vector3<f64>,
    /// ZMP reference (world).
    pub zmp_ref: Vector2<f64>,
    /// Planned right sole.
    pub right: SolePlan,
    /// Planned left sole.
    pub left: SolePlan,
    /// Planned support phase.
    pub support: Support,
    /// Planned CoM height above the supporting soles (m), for `ω = sqrt(g / z_c)` and the
    /// tilt-to-CoM lever; `None` = [`StabilizerParams::com_height`]. A motion that lowers
    /// the waist (the step-over) passes its own height here every tick.
    pub com_height: Option<f64>,
    /// Right ankle F/T (sensor frame).
    pub ft_right: Wrench,
    /// Left ankle F/T (sensor frame).
    pub ft_left: Wrench,
    /// Gyro (IMU frame, rad/s).
    pub gyro: Vector3<f64>,
    /// Accelerometer (IMU frame, m/s^2).
    pub accel: Vector3<f64>,
}

/// What the stabilizer computed in the last tick (for logs and plots).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct StabilizerOutput {
    /// Measured ZMP (world), `None`-like: NaN when no foot is loaded.
    pub zmp_measured: Vector2<f64>,
    /// Desired ZMP after DCM feedback and clamping.
    pub zmp_desired: Vector2<f64>,
    /// DCM error estimate (m).
    pub dcm_error: Vector2<f64>,
    /// CoM offset applied to the waist (m).
    pub com_offset: Vector2<f64>,
    /// Estimated body tilt relative to the plan (roll, pitch) (rad).
    pub tilt: Vector2<f64>,
    /// Ankle offsets (roll, pitch) of the right foot (rad).
    pub ankle_right: Vector2<f64>,
    /// Ankle offsets (roll, pitch) of the left foot (rad).
    pub ankle_left: Vector2<f64>,
    /// Waist attitude correction (roll, pitch) (rad).
    pub attitude_correction: Vector2<f64>,
    /// Total vertical force measured (N).
    pub total_force: f64,
    /// Desired vertical forces (right, left) of the force distribution (N).
    pub desired_forces: Vector2<f64>,
    /// Foot height difference `Δz = z_left - z_right` of the force difference control (m).
    pub foot_height_difference: f64,
    /// Number of ticks whose corrected pose the IK rejected so far.
    pub ik_failures: usize,
}

/// The stabilizer: parameters, state and workspace.
#[derive(Clone, Debug)]
pub struct Stabilizer {
    params: StabilizerParams,
    model: Model,
    legs: [LegIk; 2],
    /// Placement of the ankle F/T frame in the sole frame, per leg (right, left).
    sensor_in_sole: [Se3; 2],
    /// The feet below the ankle sensors (right, left), whose weight the sensors do not see.
    loads: [SensorLoad; 2],
    imu_frame: usize,
    data: Data,
    // State.
    attitude: UnitQuaternion<f64>,
    attitude_init: bool,
    dc: Vector2<f64>,
    dc_vel: Vector2<f64>,
    ankle: [Vector2<f64>; 2],
    att: Vector2<f64>,
    dz: f64,
    com_vel_prev: Option<Vector3<f64>>,
    /// The planned sole positions of the last two ticks (right, left), for the feet's
    /// planned accelerations.
    sole_prev: Option<[[Vector3<f64>; 2]; 2]>,
    out: StabilizerOutput,
    q_out: DVector<f64>,
    q_leg: [f64; 6],
    weight: f64,
}

fn roll_pitch(r: &Matrix3<f64>) -> Vector2<f64> {
    // Tilt of the z axis: roll about x, pitch about y (small-angle-consistent).
    let z = r.column(2);
    Vector2::new((-z.y).atan2(z.z), z.x.atan2(z.z))
}

impl Stabilizer {
    /// Build for `model` (free-flyer HRP-2-like: legs `RLEG_JOINT0..5` to `r_sole`,
    /// `LLEG_JOINT0..5` to `l_sole`, frames `r_ankle_ft`, `l_ankle_ft`, `imu`).
    ///
    /// # Errors
    /// Missing frames or legs, bad parameters.
    pub fn new(model: &Model, params: &StabilizerParams) -> Result<Stabilizer, StabilizerError> {
        params.validate()?;
        let legs = [
            LegIk::new(model, "RLEG_JOINT0", "r_sole")?,
            LegIk::new(model, "LLEG_JOINT0", "l_sole")?,
        ];
        let frame = |name: &str| {
            model
                .frame_id(name)
                .ok_or_else(|| StabilizerError::Missing {
                    what: "frame",
                    name: name.to_string(),
                })
        };
        let mut data = Data::new(model);
        let q0 = model.neutral();
        model::forward_kinematics(model, &mut data, &q0);
        let rel = |data: &Data, a: usize, b: usize| {
            model::frame_placement(model, data, a)
                .inverse()
                .mul(&model::frame_placement(model, data, b))
        };
        let sensor_in_sole = [
            rel(&data, frame("r_sole")?, frame("r_ankle_ft")?),
            rel(&data, frame("l_sole")?, frame("l_ankle_ft")?),
        ];
        let imu_frame = frame("imu")?;
        let loads = [
            SensorLoad::of_frame(model, "r_ankle_ft")?,
            SensorLoad::of_frame(model, "l_ankle_ft")?,
        ];
        let weight = if params.weight > 0.0 {
            params.weight
        } else {
            model.total_mass() * params.gravity
        };
        Ok(Stabilizer {
            params: params.clone(),
            model: model.clone(),
            legs,
            sensor_in_sole,
            loads,
            imu_frame,
            data,
            attitude: UnitQuaternion::identity(),
            attitude_init: false,
            dc: Vector2::zeros(),
            dc_vel: Vector2::zeros(),
            ankle: [Vector2::zeros(); 2],
            att: Vector2::zeros(),
            dz: 0.0,
            com_vel_prev: None,
            sole_prev: None,
            out: StabilizerOutput::default(),
            q_out: q0,
            q_leg: [0.0; 6],
            weight,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &StabilizerParams {
        &self.params
    }

    /// Diagnostics of the last tick.
    pub fn output(&self) -> &StabilizerOutput {
        &self.out
    }

    /// Reset the state (offsets to zero, attitude re-initialised from the accelerometer).
    pub fn reset(&mut self) {
        self.attitude_init = false;
        self.dc = Vector2::zeros();
        self.dc_vel = Vector2::zeros();
        self.ankle = [Vector2::zeros(); 2];
        self.att = Vector2::zeros();
        self.dz = 0.0;
        self.com_vel_prev = None;
        self.sole_prev = None;
    }

    fn sensor_world(&self, leg: usize, sole: &SolePlan) -> Se3 {
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), sole.yaw);
        Se3::new(*r.matrix(), sole.position).mul(&self.sensor_in_sole[leg])
    }

    /// One control tick: returns the corrected joint targets (nq; the base part is the
    /// corrected waist pose, for information).
    ///
    /// # Errors
    /// [`StabilizerError::Dimension`] if `q_plan` has the wrong size,
    /// [`StabilizerError::Parameter`] if `input.com_height` is not a finite number > 0.
    pub fn tick(&mut self, input: &StabilizerInput<'_>) -> Result<&DVector<f64>, StabilizerError> {
        let p = &self.params;
        let dt = p.dt;
        if input.q_plan.len() != self.model.nq {
            return Err(StabilizerError::Dimension {
                what: "q_plan",
                expected: self.model.nq,
                got: input.q_plan.len(),
            });
        }
        // Planned IMU orientation.
        model::forward_kinematics(&self.model, &mut self.data, input.q_plan);
        let imu_plan = model::frame_placement(&self.model, &self.data, self.imu_frame);
        // --- 2. Attitude estimate (complementary filter).
        if !self.attitude_init {
            self.attitude = imu_plan.quaternion();
            self.attitude_init = true;
        }
        self.attitude *= UnitQuaternion::from_scaled_axis(input.gyro * dt);
        // The accelerometer reads `R^T (a - g)`: `R accel - a` is `-g`, straight up. The
        // planned CoM acceleration stands in for `a` (without it the walking accelerations
        // bias the estimate by several degrees), and samples whose magnitude is far from
        // `g` (impacts) are ignored.
        let com_acc = match self.com_vel_prev {
            Some(v) => (input.com_vel - v) / dt,
            None => Vector3::zeros(),
        };
        self.com_vel_prev = Some(input.com_vel);
        let up = self.attitude * input.accel - com_acc;
        let an = up.norm();
        if (an - p.gravity).abs() < 0.2 * p.gravity {
            // Gravity direction measured, in world: should be +z.
            let corr = (up / an).cross(&Vector3::z());
            let alpha = (dt / p.attitude_filter_time).min(1.0);
            self.attitude = UnitQuaternion::from_scaled_axis(corr * alpha) * self.attitude;
        }
        let tilt_est = roll_pitch(self.attitude.to_rotation_matrix().matrix());
        let tilt_plan = roll_pitch(&imu_plan.rot);
        let tilt = tilt_est - tilt_plan;
        let rate_w = self.attitude * input.gyro;
        let z_c = match input.com_height {
            None => p.com_height,
            Some(z) if z.is_finite() && z > 0.0 => z,
            Some(z) => {
                return Err(StabilizerError::Parameter {
                    name: "com_height (input)",
                    value: z,
                    message: "must be a finite number > 0",
                });
            }
        };
        let omega = (p.gravity / z_c).sqrt();
        // --- 1. Measured ZMP and per-foot centres of pressure.
        let soles = [input.right, input.left];
        let fts = [input.ft_right, input.ft_left];
        // The feet's planned accelerations at the previous tick (the readings are the means
        // over the period since then), from the last three planned sole positions: a swing
        // foot lifted fast reads its inertia (1.2 kg times up to ~35 m/s^2 at the
        // step-over's trailing lift-off), more than the unloaded-foot threshold.
        let now = [soles[0].position, soles[1].position];
        let foot_acc = match self.sole_prev {
            Some([p1, p2]) => [
                (now[0] - p1[0] * 2.0 + p2[0]) / (dt * dt),
                (now[1] - p1[1] * 2.0 + p2[1]) / (dt * dt),
            ],
            None => [Vector3::zeros(); 2],
        };
        self.sole_prev = Some(match self.sole_prev {
            Some([p1, _]) => [now, p1],
            None => [now, now],
        });
        let mut num = Vector2::zeros();
        let mut fz_tot = 0.0;
        let mut cop = [Vector2::zeros(); 2];
        let mut fz = [0.0; 2];
        for k in 0..2 {
            let s = self.sensor_world(k, &soles[k]);
            // The ground's wrench on the foot: the reading plus the foot's own weight and
            // (planned) inertia.
            let sf = foot_acc[k] + Vector3::new(0.0, 0.0, p.gravity);
            let w = self.loads[k].contact_wrench(&s, &fts[k], &sf);
            let f = s.rot * w.force;
            let t = s.rot * w.torque;
            let h = soles[k].position.z;
            let dz = s.trans.z - h;
            let nx = s.trans.x * f.z - t.y - dz * f.x;
            let ny = s.trans.y * f.z + t.x - dz * f.y;
            fz[k] = f.z;
            if f.z > p.min_foot_force {
                cop[k] = Vector2::new(nx / f.z, ny / f.z);
                num += Vector2::new(nx, ny);
                fz_tot += f.z;
            }
        }
        let loaded = fz_tot > p.min_foot_force;
        let zmp_meas = if loaded {
            num / fz_tot
        } else {
            Vector2::new(f64::NAN, f64::NAN)
        };
        // --- 3. DCM feedback.
        let e_c = self.dc + Vector2::new(tilt.y, -tilt.x) * z_c;
        let e_cd = self.dc_vel + Vector2::new(rate_w.y, -rate_w.x) * z_c;
        let e_xi = e_c + e_cd / omega;
        let mut p_d = input.zmp_ref + e_xi * p.dcm_gain;
        // Clamp into the support region (axis-aligned bounds of the loaded planned soles,
        // shrunk by the margin).
        let (hl, hw) = (
            0.5 * p.sole_length - p.sole_margin,
            0.5 * p.sole_width - p.sole_margin,
        );
        let (mut lo, mut hi) = (
            Vector2::repeat(f64::INFINITY),
            Vector2::repeat(f64::NEG_INFINITY),
        );
        for (k, s) in soles.iter().enumerate() {
            let supports = match input.support {
                Support::Double => true,
                Support::Right => k == 0,
                Support::Left => k == 1,
            };
            if supports {
                let (c, sn) = (s.yaw.cos(), s.yaw.sin());
                let ex = (c * hl).abs() + (sn * hw).abs();
                let ey = (sn * hl).abs() + (c * hw).abs();
                lo = lo.inf(&Vector2::new(s.position.x - ex, s.position.y - ey));
                hi = hi.sup(&Vector2::new(s.position.x + ex, s.position.y + ey));
            }
        }
        p_d = Vector2::new(p_d.x.clamp(lo.x, hi.x), p_d.y.clamp(lo.y, hi.y));
        // --- 4. CoM admittance.
        let dca = if loaded {
            (zmp_meas - p_d) * p.zmp_gain - self.dc_vel * p.com_damping - self.dc * p.com_stiffness
        } else {
            -self.dc_vel * p.com_damping - self.dc * p.com_stiffness
        };
        self.dc_vel += dca * dt;
        self.dc += self.dc_vel * dt;
        for k in 0..2 {
            if self.dc[k].abs() > p.max_com_offset {
                self.dc[k] = self.dc[k].clamp(-p.max_com_offset, p.max_com_offset);
                self.dc_vel[k] = 0.0;
            }
        }
        // --- 5. Ankle admittance.
        let shift = p_d - input.zmp_ref;
        for k in 0..2 {
            let s = &soles[k];
            let w = (fz[k] / self.weight).clamp(0.0, 1.0);
            let mut theta_dot = -self.ankle[k] / p.ankle_time_constant;
            if fz[k] > p.min_foot_force {
                let single = matches!((input.support, k), (Support::Right, 0) | (Support::Left, 1));
                let want = if single { p_d } else { s.position.xy() + shift };
                // Clamp the wanted CoP into this sole (its own frame).
                let (c, sn) = (s.yaw.cos(), s.yaw.sin());
                let d = want - s.position.xy();
                let dl = Vector2::new(c * d.x + sn * d.y, -sn * d.x + c * d.y);
                let dl = Vector2::new(dl.x.clamp(-hl, hl), dl.y.clamp(-hw, hw));
                let err_l = dl - {
                    let dm = cop[k] - s.position.xy();
                    Vector2::new(c * dm.x + sn * dm.y, -sn * dm.x + c * dm.y)
                };
                // Roll (about the sole x): -k err_y; pitch (about y): +k err_x.
                theta_dot += Vector2::new(-err_l.y, err_l.x) * (p.ankle_gain * w);
            }
            self.ankle[k] += theta_dot * dt;
            self.ankle[k] = self.ankle[k].map(|a| a.clamp(-p.max_ankle_angle, p.max_ankle_angle));
        }
        // --- 6. Foot force difference control (Kajita et al. 2010): distribute the measured
        // total vertical force by the desired ZMP's position between the soles (all on the
        // support foot in single support) and move the soles vertically, in opposite
        // directions, so that the measured difference follows the desired one. An early
        // touch-down of the swing foot then lifts it instead of levering the robot up.
        let f_meas = Vector2::new(fz[0].max(0.0), fz[1].max(0.0));
        let f_total = f_meas.x + f_meas.y;
        let alpha = match input.support {
            Support::Right => 0.0,
            Support::Left => 1.0,
            Support::Double => {
                let (r, l) = (soles[0].position.xy(), soles[1].position.xy());
                let d = l - r;
                let n2 = d.norm_squared();
                if n2 > 1e-12 {
                    ((p_d - r).dot(&d) / n2).clamp(0.0, 1.0)
                } else {
                    0.5
                }
            }
        };
        let f_des = Vector2::new((1.0 - alpha) * f_total, alpha * f_total);
        let e_f = (f_meas.y - f_meas.x) - (f_des.y - f_des.x);
        self.dz += (p.force_diff_gain * e_f - self.dz / p.force_diff_time_constant) * dt;
        self.dz = self
            .dz
            .clamp(-p.max_foot_height_difference, p.max_foot_height_difference);
        // --- 7. Body attitude feedback.
        let att_dot = -tilt * p.attitude_gain - self.att / p.attitude_time_constant;
        self.att += att_dot * dt;
        self.att = self
            .att
            .map(|a| a.clamp(-p.max_attitude_correction, p.max_attitude_correction));
        // --- IK.
        self.q_out.copy_from(input.q_plan);
        let waist_plan = self.data.omi[self.legs[0].waist_joint()];
        let dr = Rotation3::from_euler_angles(self.att.x, self.att.y, 0.0);
        let waist_new = Se3::new(
            dr.matrix() * waist_plan.rot,
            waist_plan.trans + Vector3::new(self.dc.x, self.dc.y, 0.0),
        );
        let mut failed = false;
        for k in 0..2 {
            let leg = &self.legs[k];
            leg.read_from(input.q_plan, &mut self.q_leg);
            let foot_w = waist_plan.mul(&leg.foot_in_waist(&self.q_leg));
            // Ankle offsets about the sole's own axes.
            let ra = Rotation3::from_euler_angles(self.ankle[k].x, self.ankle[k].y, 0.0);
            let lift = if k == 0 {
                -0.5 * self.dz
            } else {
                0.5 * self.dz
            };
            let foot_new = Se3::new(
                foot_w.rot * ra.matrix(),
                foot_w.trans + Vector3::new(0.0, 0.0, lift),
            );
            let target = waist_new.inverse().mul(&foot_new);
            let mut sol = self.q_leg;
            if leg.solve_in_waist(&target, &mut sol).is_ok() {
                leg.write_into(&sol, &mut self.q_out);
            } else {
                failed = true;
            }
        }
        if failed {
            self.out.ik_failures += 1;
        } else {
            let q = waist_new.quaternion();
            self.q_out[0] = waist_new.trans.x;
            self.q_out[1] = waist_new.trans.y;
            self.q_out[2] = waist_new.trans.z;
            self.q_out[3] = q.w;
            self.q_out[4] = q.i;
            self.q_out[5] = q.j;
            self.q_out[6] = q.k;
        }
        self.out.zmp_measured = zmp_meas;
        self.out.zmp_desired = p_d;
        self.out.dcm_error = e_xi;
        self.out.com_offset = self.dc;
        self.out.tilt = tilt;
        self.out.ankle_right = self.ankle[0];
        self.out.ankle_left = self.ankle[1];
        self.out.attitude_correction = self.att;
        self.out.total_force = fz[0] + fz[1];
        self.out.desired_forces = f_des;
        self.out.foot_height_difference = self.dz;
        Ok(&self.q_out)
    }
}

/// The part of the robot below (distal to) an F/T sensor that the sensor carries but does
/// not weigh: for an ankle sensor, the foot. Its mass and centre of mass (sensor frame)
/// come from the model.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct SensorLoad {
    /// Mass distal to the sensor (kg).
    pub mass: f64,
    /// Its centre of mass in the sensor frame (m).
    pub com: Vector3<f64>,
}

impl SensorLoad {
    /// The load of the sensor frame `frame` of `model`: the mass and centre of mass of the
    /// subtree of the frame's parent body, taken at the neutral configuration (exact for an
    /// ankle sensor, below which the foot is one rigid body).
    ///
    /// # Errors
    /// [`StabilizerError::Missing`] if the frame does not exist.
    pub fn of_frame(model: &Model, frame: &str) -> Result<SensorLoad, StabilizerError> {
        let id = model
            .frame_id(frame)
            .ok_or_else(|| StabilizerError::Missing {
                what: "frame",
                name: frame.to_string(),
            })?;
        let mut data = Data::new(model);
        model::forward_kinematics(model, &mut data, &model.neutral());
        let j0 = model.frames[id].parent_joint;
        let (mut mass, mut first) = (0.0, Vector3::zeros());
        for b in j0..=model.subtree_last[j0] {
            let i = &model.inertias[b];
            mass += i.mass;
            first += data.omi[b].act_point(&i.lever) * i.mass;
        }
        let sensor = model::frame_placement(model, &data, id);
        let com = if mass > 0.0 {
            sensor.act_inv_point(&(first / mass))
        } else {
            Vector3::zeros()
        };
        Ok(SensorLoad { mass, com })
    }

    /// The wrench that the ground exerts on the part below the sensor (sensor frame, about
    /// the sensor origin), from the sensor's reading `w`, the sensor's world placement
    /// `sensor` and the specific force `a - g` of the load's centre of mass (world;
    /// `(0, 0, 9.81)` for a foot at rest): the sensor reads the contact wrench less the
    /// load's `m (a - g)` at its centre of mass, which is added back. The load's rotational
    /// inertia (`I ω̇`, a few mN m for a foot) is neglected.
    pub fn contact_wrench(
        &self,
        sensor: &Se3,
        w: &Wrench,
        specific_force: &Vector3<f64>,
    ) -> Wrench {
        let fi = sensor.rot.tr_mul(specific_force) * self.mass;
        Wrench {
            force: w.force + fi,
            torque: w.torque + self.com.cross(&fi),
        }
    }
}

/// The ZMP (world, on the plane `z = ground`) of wrenches measured by sensors at world
/// placements `sensors[i]` (force and torque in the sensor frames, as the ground exerts
/// them on the feet: see [`SensorLoad::contact_wrench`]). A wrench whose vertical force is
/// at most `min_force` is left out (an unloaded foot: what it reads is its own inertia, and
/// a lever of a whole step width would turn that into centimetres of ZMP); `None` when no
/// wrench is left.
pub fn zmp_from_wrenches(
    sensors: &[Se3],
    wrenches: &[Wrench],
    ground: f64,
    min_force: f64,
) -> Option<Vector2<f64>> {
    let mut num = Vector2::zeros();
    let mut fz = 0.0;
    let mut any = false;
    for (s, w) in sensors.iter().zip(wrenches) {
        let f = s.rot * w.force;
        if f.z <= min_force {
            continue;
        }
        let t = s.rot * w.torque;
        let dz = s.trans.z - ground;
        num += Vector2::new(
            s.trans.x * f.z - t.y - dz * f.x,
            s.trans.y * f.z + t.x - dz * f.y,
        );
        fz += f.z;
        any = true;
    }
    (any && fz > 0.0).then(|| num / fz)
}
