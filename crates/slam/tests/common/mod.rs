//! Shared by the tests and the bench: a tiny analytic ray caster of a textured room, a
//! walking-like camera path, noisy motion increments, and the ATE after SE(3) alignment.
#![allow(dead_code)]

use camera::{GrayImage, PinholeCamera};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use slam::{MotionIncrement, Slam, SlamParams, quat};

/// 320x240, fx ~195 (the wide-angle camera of the issue).
pub fn camera() -> PinholeCamera {
    PinholeCamera::new(320, 240, 195.0, 195.0, 159.5, 119.5).expect("valid camera")
}

fn hash(ix: i64, iy: i64, seed: u64) -> f64 {
    let mut h = (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ seed.wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 31;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 29;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

fn value_noise(x: f64, y: f64, seed: u64) -> f64 {
    let (fx, fy) = (x.floor(), y.floor());
    let (tx, ty) = (x - fx, y - fy);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let (ix, iy) = (fx as i64, fy as i64);
    let a = hash(ix, iy, seed);
    let b = hash(ix + 1, iy, seed);
    let c = hash(ix, iy + 1, seed);
    let d = hash(ix + 1, iy + 1, seed);
    a + (b - a) * sx + (c - a) * sy + (a - b - c + d) * sx * sy
}

/// The room: the box `[-3, 3] x [-3, 3] x [0, 3]` m, every face with value-noise texture.
pub struct Room;

impl Room {
    fn texture(&self, u: f64, v: f64, face: u64) -> f64 {
        let n = 0.6 * value_noise(u / 0.16, v / 0.16, face)
            + 0.4 * value_noise(u / 0.06, v / 0.06, face + 17);
        (n * 1.6 - 0.3).clamp(0.0, 1.0) * 235.0 + 10.0
    }

    /// Grey level seen along a ray from `o` (inside the room) with direction `d`.
    pub fn shade(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
        let lo = [-3.0, -3.0, 0.0];
        let hi = [3.0, 3.0, 3.0];
        let mut best = (f64::INFINITY, 0usize);
        for k in 0..3 {
            if d[k].abs() > 1e-12 {
                let t = if d[k] > 0.0 {
                    (hi[k] - o[k]) / d[k]
                } else {
                    (lo[k] - o[k]) / d[k]
                };
                if t > 0.0 && t < best.0 {
                    best = (t, 2 * k + usize::from(d[k] > 0.0));
                }
            }
        }
        let p = o + d * best.0;
        let face = best.1 as u64;
        match best.1 / 2 {
            0 => self.texture(p.y, p.z, face),
            1 => self.texture(p.x, p.z, face),
            _ => self.texture(p.x, p.y, face),
        }
    }

    /// Render the camera at `(r_world_camera, position)`, with a little deterministic pixel
    /// noise.
    pub fn render(
        &self,
        cam: &PinholeCamera,
        rot: &Matrix3<f64>,
        pos: &Vector3<f64>,
        img: &mut GrayImage,
        seed: u64,
    ) {
        let w = cam.width;
        for v in 0..cam.height {
            for u in 0..w {
                let n = cam.pixel_to_normalised(nalgebra::Vector2::new(u as f64, v as f64));
                let d = rot * Vector3::new(n.x, n.y, 1.0);
                let noise = (hash(u as i64, v as i64, seed) - 0.5) * 3.0;
                img.data_mut()[v * w + u] =
                    (self.shade(pos, &d) + noise).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// A camera pose: rotation optical-to-world and position (room frame).
#[derive(Clone, Copy, Debug)]
pub struct Pose {
    /// Optical frame to world.
    pub rot: Matrix3<f64>,
    /// Position, metres.
    pub pos: Vector3<f64>,
}

fn level(yaw: f64, pitch: f64, roll: f64) -> Matrix3<f64> {
    // Body: x forward, y left, z up; the optical frame looks along body x.
    let body = Rotation3::from_euler_angles(roll, pitch, yaw).into_inner();
    let optical = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    body * optical
}

/// A walking-like path at 30 Hz: an arc of a circle of `radius` at `speed` m/s with the
/// heading along the tangent, the CoM's lateral sway (3 cm at 1 Hz), a vertical bob and a
/// small head pitch oscillation. `frames + 1` poses; with `speed = 0` the camera is static.
pub fn walk(frames: usize, radius: f64, speed: f64) -> Vec<Pose> {
    (0..=frames)
        .map(|k| {
            let t = k as f64 / 30.0;
            let s = speed * t / radius;
            let moving = if speed > 0.0 { 1.0 } else { 0.0 };
            let sway = moving * 0.03 * (std::f64::consts::TAU * 1.0 * t).sin();
            let bob = moving * 0.01 * (std::f64::consts::TAU * 2.0 * t).sin();
            let centre = Vector3::new(radius * s.sin(), radius * (1.0 - s.cos()), 1.2 + bob);
            let left = Vector3::new(-s.sin(), s.cos(), 0.0);
            let pitch = moving * 0.03 * (std::f64::consts::TAU * 2.0 * t).cos();
            Pose {
                rot: level(s, pitch, 0.0),
                pos: centre + left * sway - Vector3::new(1.0, 0.3, 0.0),
            }
        })
        .collect()
}

/// Standard normal sample (Box-Muller).
pub fn gauss(rng: &mut SmallRng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The true increments between consecutive poses plus white noise (`sp` m, `sr` rad per
/// frame and axis) and a constant yaw-rate bias `bias` rad per frame, with the covariance
/// stated as `cov_scale` times the white noise (plus the bias squared).
pub fn increments(poses: &[Pose], sp: f64, sr: f64, bias: f64, seed: u64) -> Vec<MotionIncrement> {
    let mut rng = SmallRng::seed_from_u64(seed);
    poses
        .windows(2)
        .map(|w| {
            let dp = w[0].rot.transpose() * (w[1].pos - w[0].pos);
            let dr = w[0].rot.transpose() * w[1].rot;
            let dth = quat::to_rotvec(&quat::from_matrix(&dr));
            let np = Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * sp;
            let nr = Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * sr;
            // Yaw about world z is about optical -y.
            let b = Vector3::new(0.0, -bias, 0.0);
            MotionIncrement::isotropic(
                dp + np,
                dth + nr + b,
                sp * 1.5,
                (sr * sr + bias * bias).sqrt() * 1.5,
            )
        })
        .collect()
}

/// Absolute trajectory error (RMSE, metres) after the best rigid (SE(3)) alignment.
pub fn ate(est: &[Vector3<f64>], truth: &[Vector3<f64>]) -> f64 {
    slam::eval::ate(est, truth, false).expect("aligned trajectories")
}

/// The rendered frames of a path.
pub fn render_all(poses: &[Pose]) -> Vec<GrayImage> {
    let cam = camera();
    poses
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let mut img = GrayImage::new(cam.width, cam.height, 0);
            Room.render(&cam, &p.rot, &p.pos, &mut img, k as u64);
            img
        })
        .collect()
}

/// A filter starting at the first pose's orientation.
pub fn filter(first: &Pose) -> Slam {
    let mut params = SlamParams::new(camera());
    let q = quat::from_matrix(&first.rot);
    params.initial_orientation = [q[0], q[1], q[2], q[3]];
    Slam::new(params).expect("valid parameters")
}

/// Run the filter over frames 1.. (frame 0 is the start pose); positions of frames 0..
/// relative to the start and the per-frame reports.
pub fn run(
    slam: &mut Slam,
    images: &[GrayImage],
    control: Option<&[MotionIncrement]>,
    check: &mut dyn FnMut(&Slam),
) -> Vec<Vector3<f64>> {
    let mut out = vec![slam.position()];
    for k in 1..images.len() {
        let c = control.map(|c| &c[k - 1]);
        slam.step(&images[k], 1.0 / 30.0, c, None)
            .expect("valid frame");
        check(slam);
        out.push(slam.position());
    }
    out
}

/// An out-and-back walk at 30 Hz: `length` m along world +x (from `x = -length / 2`,
/// smooth start and stop) in `frames` frames and back in as many, the camera looking along
/// world +y at the wall 3 m away, with a 2 cm lateral sway, a vertical bob and a small
/// head pitch. `2 frames + 1` poses.
pub fn out_and_back(frames: usize, length: f64) -> Vec<Pose> {
    (0..=2 * frames)
        .map(|k| {
            let t = k as f64 / 30.0;
            let u = k.min(2 * frames - k) as f64 / frames as f64;
            let s = 0.5 * (1.0 - (std::f64::consts::PI * u).cos());
            let tau = std::f64::consts::TAU;
            let sway = 0.02 * (tau * t).sin();
            let bob = 0.01 * (2.0 * tau * t).sin();
            let pitch = 0.03 * (2.0 * tau * t).cos();
            Pose {
                rot: level(std::f64::consts::FRAC_PI_2, pitch, 0.0),
                pos: Vector3::new(-0.5 * length + length * s, sway, 1.2 + bob),
            }
        })
        .collect()
}

/// Shift the content of the rectangle `u 170..310, v 10..130` `shift` pixels to the right
/// (a part of the image that moves against the scene).
pub fn shift_region(img: &mut GrayImage, shift: usize) {
    let w = img.width();
    let (u0, u1, v0, v1): (usize, usize, usize, usize) = (170, 310, 10, 130);
    let src = img.clone();
    for v in v0..v1 {
        for u in u0..u1 {
            let su = u.saturating_sub(shift).max(u0 - 60);
            img.data_mut()[v * w + u] = src.data()[v * w + su];
        }
    }
}
