//! Swing-foot trajectories.
//!
//! Over a single support of duration `T_ss`, with `τ = t / T_ss ∈ [0, 1]`:
//! - height `z(τ) = h · 64 τ³ (1 - τ)³` (degree 6): zero velocity and acceleration at
//!   lift-off and touch-down, apex `h` at `τ = 1/2`, never negative;
//! - horizontal position and yaw follow the quintic `s(σ) = 10σ³ - 15σ⁴ + 6σ⁵` (zero
//!   velocity and acceleration at both ends) of `σ = clamp((τ - a) / (b - a), 0, 1)`,
//!   where `a` = [`crate::WalkParams::swing_horizontal_start`] and
//!   `b` = [`crate::WalkParams::swing_horizontal_end`]: the foot lifts and lands vertically.

use crate::footsteps::{Pose2, wrap_angle};

/// The quintic minimum-jerk profile `s(σ) = 10σ³ - 15σ⁴ + 6σ⁵`, clamped to `[0, 1]`.
#[inline]
pub fn quintic(sigma: f64) -> f64 {
    let s = sigma.clamp(0.0, 1.0);
    s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
}

/// The height profile `64 τ³ (1 - τ)³` (apex 1 at `τ = 1/2`), zero outside `[0, 1]`.
#[inline]
pub fn height_profile(tau: f64) -> f64 {
    if !(0.0..=1.0).contains(&tau) {
        return 0.0;
    }
    let u = tau * (1.0 - tau);
    64.0 * u * u * u
}

/// Pose of the swing sole at phase `tau ∈ [0, 1]` of single support, moving from `from` to
/// `to` with apex `height` above `ground_z`; horizontal motion on `[start, end]`.
/// Returns `(x, y, z, yaw)`.
#[inline]
pub fn swing_pose(
    from: &Pose2,
    to: &Pose2,
    height: f64,
    ground_z: f64,
    start: f64,
    end: f64,
    tau: f64,
) -> (f64, f64, f64, f64) {
    let s = quintic((tau - start) / (end - start));
    let x = from.x + s * (to.x - from.x);
    let y = from.y + s * (to.y - from.y);
    let yaw = from.theta + s * wrap_angle(to.theta - from.theta);
    let z = ground_z + height * height_profile(tau);
    (x, y, z, yaw)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn d1(f: &dyn Fn(f64) -> f64, t: f64, h: f64) -> f64 {
        (f(t + h) - f(t - h)) / (2.0 * h)
    }
    fn d2(f: &dyn Fn(f64) -> f64, t: f64, h: f64) -> f64 {
        (f(t + h) - 2.0 * f(t) + f(t - h)) / (h * h)
    }

    proptest! {
        #[test]
        fn swing_properties(
            fx in -0.5f64..0.5, fy in -0.5f64..0.5, ft in -3.0f64..3.0,
            tx in -0.5f64..0.5, ty in -0.5f64..0.5, tt in -3.0f64..3.0,
            h in 0.01f64..0.15, a in 0.0f64..0.3, b in 0.6f64..1.0,
        ) {
            let from = Pose2::new(fx, fy, ft);
            let to = Pose2::new(tx, ty, tt);
            let p = |tau: f64| swing_pose(&from, &to, h, 0.0, a, b, tau);
            // end points
            let (x0, y0, z0, yaw0) = p(0.0);
            prop_assert!((x0 - fx).abs() < 1e-12 && (y0 - fy).abs() < 1e-12 && z0.abs() < 1e-15);
            prop_assert!(wrap_angle(yaw0 - ft).abs() < 1e-12);
            let (x1, y1, z1, yaw1) = p(1.0);
            prop_assert!((x1 - tx).abs() < 1e-12 && (y1 - ty).abs() < 1e-12 && z1.abs() < 1e-15);
            prop_assert!(wrap_angle(yaw1 - tt).abs() < 1e-9);
            // apex and non-negative height, horizontal finished at b, still in the air
            let mut zmax: f64 = 0.0;
            for k in 0..=1000 {
                let tau = k as f64 / 1000.0;
                let (x, y, z, _) = p(tau);
                prop_assert!(z >= 0.0);
                zmax = zmax.max(z);
                if tau >= b {
                    prop_assert!((x - tx).abs() < 1e-12 && (y - ty).abs() < 1e-12);
                }
                if tau > 0.0 && tau < 1.0 {
                    prop_assert!(z > 0.0);
                }
            }
            prop_assert!((zmax - h).abs() < 1e-12);
            // zero velocity and acceleration at lift-off and touch-down (all coordinates)
            let e = 1e-4;
            for k in 0..4 {
                let f = |tau: f64| {
                    let v = p(tau.clamp(0.0, 1.0));
                    [v.0, v.1, v.2, v.3][k]
                };
                for tau in [e, 1.0 - e] {
                    prop_assert!(d1(&f, tau, e * 0.5).abs() < 1e-5, "vel k={} tau={}", k, tau);
                    prop_assert!(d2(&f, tau, e * 0.5).abs() < 1e-1, "acc k={} tau={}", k, tau);
                }
            }
        }
    }

    #[test]
    fn quintic_is_monotone() {
        let mut last = 0.0;
        for k in 1..=100 {
            let v = quintic(k as f64 / 100.0);
            assert!(v > last);
            last = v;
        }
        assert!((last - 1.0).abs() < 1e-15);
    }
}
