//! Sensors: joint encoders, 6-axis force/torque sensors, chest IMU, each with a seeded
//! noise model and its true value kept for evaluation.
//!
//! - **Encoders**: `q_meas = quantise(q + n)`, `n ~ N(bias, std²)`, quantised to the
//!   encoder resolution (rad per count).
//! - **F/T**: the wrench transmitted from the part distal to the sensor (contact wrenches
//!   on it minus its own inertial and gravity wrench), expressed in the sensor frame at its
//!   origin (`[force; torque]`), plus noise on each of the 6 axes. In static stance the
//!   ankle sensor reads `+z` ≈ the weight the foot carries less the foot's own weight.
//! - **IMU**: gyro `ω` in the IMU frame, accelerometer the specific force `a - g` in the
//!   IMU frame (reads +9.81 m/s² upward at rest), each with a constant bias and white noise.
//!
//! The noise generator is a seeded [`rand::rngs::SmallRng`]: the same seed gives the same
//! readings, bit for bit.

use model::Force;
use nalgebra::{DVector, Vector3};
use rand::SeedableRng;
use rand::rngs::SmallRng;
use rand_distr::{Distribution, StandardNormal};

use crate::scene::{Noise, SensorSettings};

/// One 6-axis F/T reading.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct FtReading {
    /// Force in the sensor frame (N).
    pub force: Vector3<f64>,
    /// Torque about the sensor origin, in the sensor frame (N m).
    pub torque: Vector3<f64>,
}

impl FtReading {
    /// From a wrench.
    pub fn from_force(f: &Force) -> Self {
        Self {
            force: f.lin,
            torque: f.ang,
        }
    }
}

/// One IMU reading.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ImuReading {
    /// Angular velocity in the IMU frame (rad/s).
    pub gyro: Vector3<f64>,
    /// Specific force `a - g` in the IMU frame (m/s^2).
    pub accel: Vector3<f64>,
}

/// Which F/T sensor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FtSensor {
    /// Right ankle (`r_ankle_ft`).
    RightAnkle = 0,
    /// Left ankle (`l_ankle_ft`).
    LeftAnkle = 1,
    /// Right wrist (`r_wrist_ft`).
    RightWrist = 2,
    /// Left wrist (`l_wrist_ft`).
    LeftWrist = 3,
}

/// The frame names of the F/T sensors, in [`FtSensor`] order.
pub const FT_FRAMES: [&str; 4] = ["r_ankle_ft", "l_ankle_ft", "r_wrist_ft", "l_wrist_ft"];
/// The frame name of the IMU.
pub const IMU_FRAME: &str = "imu";

/// All sensor readings at one instant (measured and true).
#[derive(Clone, Debug, PartialEq)]
pub struct SensorReadings {
    /// Simulation time of the state read (s).
    pub time: f64,
    /// Measured joint positions, actuated joints in model order (rad).
    pub encoders: DVector<f64>,
    /// True joint positions.
    pub encoders_true: DVector<f64>,
    /// True joint velocities (rad/s); a controller differentiates the encoders itself.
    pub joint_velocities_true: DVector<f64>,
    /// Measured F/T wrenches, [`FtSensor`] order (zero for absent sensors, see `ft_present`).
    pub ft: [FtReading; 4],
    /// True F/T wrenches.
    pub ft_true: [FtReading; 4],
    /// Which F/T sensors exist on this robot.
    pub ft_present: [bool; 4],
    /// Measured IMU.
    pub imu: ImuReading,
    /// True IMU.
    pub imu_true: ImuReading,
    /// Whether the robot has an IMU frame.
    pub imu_present: bool,
}

impl SensorReadings {
    /// Zeroed readings for `n` actuated joints.
    pub fn new(n: usize) -> Self {
        Self {
            time: 0.0,
            encoders: DVector::zeros(n),
            encoders_true: DVector::zeros(n),
            joint_velocities_true: DVector::zeros(n),
            ft: [FtReading::default(); 4],
            ft_true: [FtReading::default(); 4],
            ft_present: [false; 4],
            imu: ImuReading::default(),
            imu_true: ImuReading::default(),
            imu_present: false,
        }
    }
}

/// The seeded noise source of the sensors.
#[derive(Clone, Debug)]
pub struct NoiseModel {
    settings: SensorSettings,
    rng: SmallRng,
}

impl NoiseModel {
    /// A noise model with the settings' noise and the given seed.
    pub fn new(settings: &SensorSettings, seed: u64) -> Self {
        Self {
            settings: settings.clone(),
            rng: SmallRng::seed_from_u64(seed),
        }
    }

    #[inline]
    fn sample(&mut self, n: &Noise) -> f64 {
        if n.std > 0.0 {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            n.bias + n.std * z
        } else {
            n.bias
        }
    }

    #[inline]
    fn sample3(&mut self, n: &Noise) -> Vector3<f64> {
        Vector3::new(self.sample(n), self.sample(n), self.sample(n))
    }

    /// Measured encoder value from the true one.
    #[inline]
    pub fn encoder(&mut self, q: f64) -> f64 {
        let n = self.settings.encoder;
        let x = q + self.sample(&n);
        let r = self.settings.encoder_resolution;
        if r > 0.0 { (x / r).round() * r } else { x }
    }

    /// Measured F/T from the true one.
    #[inline]
    pub fn ft(&mut self, t: &FtReading) -> FtReading {
        let (nf, nt) = (self.settings.force, self.settings.torque);
        FtReading {
            force: t.force + self.sample3(&nf),
            torque: t.torque + self.sample3(&nt),
        }
    }

    /// Measured IMU from the true one.
    #[inline]
    pub fn imu(&mut self, t: &ImuReading) -> ImuReading {
        let (ng, na) = (self.settings.gyro, self.settings.accelerometer);
        ImuReading {
            gyro: t.gyro + self.sample3(&ng),
            accel: t.accel + self.sample3(&na),
        }
    }
}
