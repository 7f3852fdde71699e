//! [`CrossingSwing`]: the swing-foot path of a step over an obstacle.
//!
//! With `τ ∈ [0, 1]` the phase of single support (as in [`crate::swing`]):
//! - horizontal position and yaw follow the quintic `s(σ)`, `σ = (τ - a)/(b - a)` clamped,
//!   `a`, `b` = [`super::StepOverParams::swing_horizontal_start`] / `_end`;
//! - `τ_in` is the phase at which the toe reaches the near face of the **enlarged** box and
//!   `τ_out` the phase at which the heel leaves its far face (found by bisection on the
//!   monotone horizontal motion);
//! - the sole height rises as `z = top · s(τ / τ_in)` (vertically at first, since the
//!   horizontal motion starts at `a`), stays at `top = enlarged height + apex clearance`
//!   on `[τ_in, τ_out]`, and falls as `top · s((1 - τ) / (1 - τ_out))`.
//!
//! - the sole may pitch toe down about the **toe** by `lift_pitch`: it rises to it over
//!   `[0, τ_in]` (the heel comes off first), holds it to the middle of the plateau
//!   `m0 = (τ_in + τ_out) / 2` and levels out from there, until the touch-down (or until
//!   the middle of the descent if the sole also pitches toe up). This spares the trailing
//!   leg's ankle the extreme dorsiflexion of a flat foot lifted behind the body; since the
//!   toe carries the path and is the sole's lowest point, the clearance argument below
//!   still holds;
//! - the sole may pitch toe up about the **heel** by `land_pitch`, from `m0` (or the middle
//!   of the descent) to the touch-down (heel first), which spares the leading leg's ankle
//!   and reach; the pitch there follows `b(u) = s(2u)` for `u < 1/2`, `s(2 - 2u)` after,
//!   zero with zero rate and acceleration at both ends, so the pivot changes only where the
//!   sole is flat and still. The heel carries the path and is then the lowest point.
//!
//! The pitch changes over the longest spans this allows: with the ankle's large reflected
//! rotor inertia (22.6 kg m² on HRP-2) a pitch of 0.2 rad changed within 0.2 s asks the
//! ankle for twice its torque limit (regression: the simulated robot fell at the leading
//! foot's heel strike, its ankle saturated and lagging 0.2 rad behind the plan).
//!
//! So the sole, toe and heel are above the enlarged box whenever they are over it; position,
//! velocity and acceleration are continuous, and velocity and acceleration vanish at
//! lift-off and touch-down. The shin and knee are verified by the collision check.

use nalgebra::{Rotation3, Vector3};

use model::Se3;

use super::{Obstacle, StepOverError};
use crate::footsteps::{Pose2, wrap_angle};
use crate::swing::quintic;

/// The swing path of one crossing step (see the module doc). World frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CrossingSwing {
    /// Sole pose at lift-off (world).
    pub from: Pose2,
    /// Sole pose at touch-down (world).
    pub to: Pose2,
    /// Ground height (m).
    pub ground_z: f64,
    /// Plateau height of the sole above the ground (m).
    pub top: f64,
    /// Phase at which the plateau is reached (toe at the enlarged box's near face).
    pub tau_in: f64,
    /// Phase at which the descent starts (heel at the enlarged box's far face).
    pub tau_out: f64,
    /// Start of the horizontal motion (phase).
    pub h_start: f64,
    /// End of the horizontal motion (phase).
    pub h_end: f64,
    /// Largest toe-down pitch during the rise (rad, >= 0), about the toe.
    pub lift_pitch: f64,
    /// Largest toe-up pitch during the descent (rad, >= 0), about the heel.
    pub land_pitch: f64,
    /// Sole length (m).
    pub sole_length: f64,
}

impl CrossingSwing {
    /// Plan the path of a sole of `sole_length` x `sole_width` from `from` to `to` over
    /// `obstacle` (its enlarged box is used), `apex` above the enlarged top.
    #[allow(clippy::too_many_arguments)]
    pub fn plan(
        from: Pose2,
        to: Pose2,
        ground_z: f64,
        obstacle: &Obstacle,
        apex: f64,
        sole_length: f64,
        sole_width: f64,
        h_start: f64,
        h_end: f64,
    ) -> Result<Self, StepOverError> {
        let e = obstacle.enlarged();
        let frame = e.frame();
        let mut s = Self {
            from,
            to,
            ground_z,
            top: e.height + apex,
            tau_in: 0.5,
            tau_out: 0.5,
            h_start,
            h_end,
            lift_pitch: 0.0,
            land_pitch: 0.0,
            sole_length,
        };
        // half extent of the sole along the obstacle's x axis at phase tau
        let extent = |tau: f64| -> (f64, f64) {
            let (x, y, _, yaw) = s.horizontal(tau);
            let p = frame.relative(&Pose2::new(x, y, yaw));
            let (sn, cs) = p.theta.sin_cos();
            let hx = 0.5 * sole_length * cs.abs() + 0.5 * sole_width * sn.abs();
            (p.x - hx, p.x + hx)
        };
        let (heel0, toe0) = extent(0.0);
        let (heel1, toe1) = extent(1.0);
        if toe0 > e.near() || heel1 < e.far() {
            return Err(StepOverError::Param {
                name: "crossing step",
                value: toe0,
                message: format!(
                    "the sole must start before the enlarged box (toe x = {toe0:.4} m <= {:.4} m) and end after it (heel x = {heel1:.4} m >= {:.4} m), obstacle frame",
                    e.near(),
                    e.far()
                ),
            });
        }
        let _ = (heel0, toe1);
        let bisect = |f: &dyn Fn(f64) -> bool| {
            // smallest tau in [0, 1] with f(tau) true (f monotone false -> true)
            let (mut lo, mut hi) = (0.0, 1.0);
            for _ in 0..60 {
                let m = 0.5 * (lo + hi);
                if f(m) { hi = m } else { lo = m }
            }
            hi
        };
        let tau_in = bisect(&|t| extent(t).1 >= e.near());
        let tau_out = bisect(&|t| extent(t).0 > e.far());
        s.tau_in = tau_in;
        s.tau_out = tau_out.max(tau_in);
        if s.tau_in <= 0.0 || s.tau_out >= 1.0 {
            return Err(StepOverError::Param {
                name: "swing_horizontal_start",
                value: h_start,
                message: "the sole would be over the obstacle at lift-off or touch-down".into(),
            });
        }
        Ok(s)
    }

    fn horizontal(&self, tau: f64) -> (f64, f64, f64, f64) {
        let sg = quintic((tau - self.h_start) / (self.h_end - self.h_start));
        let x = self.from.x + sg * (self.to.x - self.from.x);
        let y = self.from.y + sg * (self.to.y - self.from.y);
        let yaw = self.from.theta + sg * wrap_angle(self.to.theta - self.from.theta);
        (x, y, 0.0, yaw)
    }

    /// Sole height above the ground at phase `tau`.
    pub fn height(&self, tau: f64) -> f64 {
        let tau = tau.clamp(0.0, 1.0);
        if tau < self.tau_in {
            self.top * quintic(tau / self.tau_in)
        } else if tau <= self.tau_out {
            self.top
        } else {
            self.top * quintic((1.0 - tau) / (1.0 - self.tau_out))
        }
    }

    /// With toe-down pitch `lift` during the rise and toe-up pitch `land` during the
    /// descent (rad, >= 0).
    pub fn with_pitch(mut self, lift: f64, land: f64) -> Self {
        self.lift_pitch = lift.max(0.0);
        self.land_pitch = land.max(0.0);
        self
    }

    /// Pitch (rad, positive = toe down) at phase `tau` and whether the pivot is the toe.
    pub fn pitch(&self, tau: f64) -> (f64, bool) {
        let bump = |u: f64| {
            if u < 0.5 {
                quintic(2.0 * u)
            } else {
                quintic(2.0 - 2.0 * u)
            }
        };
        let tau = tau.clamp(0.0, 1.0);
        // the pitch changes over the longest spans the clearance argument allows (the
        // pivot is the sole's lowest point and stays on the path): the toe-down pitch is
        // levelled out from the middle of the plateau, and the toe-up bump ends at the
        // touch-down; spans of a few tenths of a second would ask the ankle, with its
        // large reflected rotor inertia, for more than its torque
        let m0 = 0.5 * (self.tau_in + self.tau_out);
        let mid = match (self.lift_pitch > 0.0, self.land_pitch > 0.0) {
            (true, true) => m0 + 0.5 * (1.0 - m0),
            (true, false) => 1.0,
            (false, _) => m0,
        };
        if tau < self.tau_in {
            (self.lift_pitch * quintic(tau / self.tau_in), true)
        } else if tau <= m0 {
            (self.lift_pitch, true)
        } else if tau < mid {
            (self.lift_pitch * quintic((mid - tau) / (mid - m0)), true)
        } else if self.land_pitch > 0.0 {
            (-self.land_pitch * bump((tau - mid) / (1.0 - mid)), false)
        } else {
            (0.0, false)
        }
    }

    /// Pivot pose `(x, y, z, yaw)` (world) at phase `tau ∈ [0, 1]`: the sole centre when the
    /// sole is flat (the toe or heel carries the path when it pitches, see [`Self::sole`]).
    pub fn pose(&self, tau: f64) -> (f64, f64, f64, f64) {
        let (x, y, _, yaw) = self.horizontal(tau.clamp(0.0, 1.0));
        (x, y, self.ground_z + self.height(tau), yaw)
    }

    /// Placement of the sole frame (world) at phase `tau`, pitch included.
    pub fn sole(&self, tau: f64) -> Se3 {
        let (x, y, z, yaw) = self.pose(tau);
        let (theta, toe) = self.pitch(tau);
        let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
        let r = rz * Rotation3::from_axis_angle(&Vector3::y_axis(), theta);
        let half = 0.5 * self.sole_length;
        let lever = if toe { half } else { -half };
        // pivot at (lever, 0, 0) of the flat sole; the pitched sole keeps it in place
        let pivot = Vector3::new(x, y, z) + rz * Vector3::new(lever, 0.0, 0.0);
        let centre = pivot - r * Vector3::new(lever, 0.0, 0.0);
        Se3::new(*r.matrix(), centre)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sole_clears_enlarged_box_and_ends_are_still() {
        let o = Obstacle::new(0.0, 0.1, 0.05);
        let from = Pose2::new(-0.2, -0.095, 0.0);
        let to = Pose2::new(0.2, -0.095, 0.0);
        let s = CrossingSwing::plan(from, to, 0.0, &o, 0.02, 0.2172, 0.138, 0.2, 0.8).unwrap();
        let e = o.enlarged();
        for k in 0..=2000 {
            let tau = k as f64 / 2000.0;
            let (x, _, z, _) = s.pose(tau);
            let (heel, toe) = (x - 0.1086, x + 0.1086);
            if toe > e.near() && heel < e.far() {
                assert!(z >= e.height - 1e-9, "tau {tau}: z {z}");
            }
        }
        let h = 1e-5;
        for tau in [h, 1.0 - h] {
            let v = (s.height(tau + h) - s.height(tau - h)) / (2.0 * h);
            assert!(v.abs() < 1e-3, "{v}");
        }
        assert!((s.pose(0.0).0 - from.x).abs() < 1e-15 && (s.pose(1.0).0 - to.x).abs() < 1e-15);
        assert!(s.pose(0.0).2 == 0.0 && s.pose(1.0).2 == 0.0);
        // pitched: the sole's corners stay above the floor, flat at the ends and on top
        let p = s.with_pitch(0.5, 0.3);
        for k in 0..=400 {
            let tau = k as f64 / 400.0;
            let m = p.sole(tau);
            for cx in [-0.1086, 0.1086] {
                let c = m.act_point(&Vector3::new(cx, 0.0, 0.0));
                assert!(c.z >= -1e-12, "tau {tau}: corner {cx} at {}", c.z);
            }
        }
        for tau in [0.0, 1.0] {
            assert!(
                (p.sole(tau).rot - Rotation3::from_axis_angle(&Vector3::z_axis(), 0.0).matrix())
                    .norm()
                    < 1e-12
            );
        }
        assert!((p.pitch(0.5 * (p.tau_in + p.tau_out)).0 - 0.5).abs() < 1e-15);
        // toe-up bump at its peak, in the middle of its span
        let m0 = 0.5 * (p.tau_in + p.tau_out);
        let m1 = m0 + 0.5 * (1.0 - m0);
        assert!(p.pitch(0.5 * (m1 + 1.0)).0 < -0.29);
        let p = s.with_pitch(0.0, 0.3);
        assert!(p.pitch(0.5 * (m0 + 1.0)).0 < -0.29);
        // toe down only: levelled out over the second half of the plateau and the descent
        let p = s.with_pitch(0.5, 0.0);
        assert!(p.pitch(p.tau_out).0 > 0.0 && p.pitch(1.0).0 == 0.0);
        // a foot starting over the box is refused
        assert!(
            CrossingSwing::plan(
                Pose2::new(-0.05, 0.0, 0.0),
                to,
                0.0,
                &o,
                0.02,
                0.2172,
                0.138,
                0.2,
                0.8
            )
            .is_err()
        );
    }
}
