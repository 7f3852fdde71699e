//! [`ComHeightProfile`]: a time-varying CoM (waist) height made of quintic transitions.
//!
//! `z_c(t) = z_nominal + Δz(t)`, where `Δz` is piecewise constant with quintic
//! (minimum-jerk) transitions `Δz = a + (b - a) s(σ)`, `s(σ) = 10σ³ - 15σ⁴ + 6σ⁵`,
//! `σ = (t - t0) / (t1 - t0)`: position, velocity and acceleration are continuous and the
//! velocity and acceleration vanish at both ends of every transition.
//!
//! How it is used (Stasse et al. 2008, sec. 3.3-3.4): the preview controllers keep the
//! nominal `z_c` of the cart-table; the whole-body realisation moves the waist (rigidly
//! tied to the CoM, Kajita 2003) by `Δz(t)`; the second preview stage then compensates the
//! resulting error of the cart-table model, as measured on the multi-body ZMP.

use serde::{Deserialize, Serialize};

use super::StepOverError;
use crate::swing::quintic;

/// One transition of the height offset from the previous value to `to` over `[t0, t1]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeightTransition {
    /// Start (s).
    pub t0: f64,
    /// End (s), `> t0`.
    pub t1: f64,
    /// Offset reached at `t1` (m, negative = lower).
    pub to: f64,
}

/// A CoM/waist height profile `z_c(t) = nominal + Δz(t)` (see the module doc).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComHeightProfile {
    /// Nominal height `z_c` (m) (the cart-table's).
    pub nominal: f64,
    /// Transitions, in time order, not overlapping; `Δz = 0` before the first.
    pub transitions: Vec<HeightTransition>,
}

impl ComHeightProfile {
    /// Constant height.
    pub fn constant(nominal: f64) -> Self {
        Self {
            nominal,
            transitions: Vec::new(),
        }
    }

    /// Lower by `depth` (m, > 0 lowers) over `[t0, t1]`, stay, rise back over `[t2, t3]`.
    pub fn dip(
        nominal: f64,
        depth: f64,
        t0: f64,
        t1: f64,
        t2: f64,
        t3: f64,
    ) -> Result<Self, StepOverError> {
        let mut p = Self::constant(nominal);
        p.push(t0, t1, -depth)?;
        p.push(t2, t3, 0.0)?;
        Ok(p)
    }

    /// Append a transition to offset `to` over `[t0, t1]`; it must start after the last one.
    pub fn push(&mut self, t0: f64, t1: f64, to: f64) -> Result<(), StepOverError> {
        let last_end = self
            .transitions
            .last()
            .map(|t| t.t1)
            .unwrap_or(f64::NEG_INFINITY);
        if !(t0.is_finite() && t1.is_finite() && to.is_finite() && t1 > t0 && t0 >= last_end) {
            return Err(StepOverError::Param {
                name: "height transition",
                value: t0,
                message: format!(
                    "transition [{t0}, {t1}] -> {to} must be finite, of positive length and start after {last_end}"
                ),
            });
        }
        self.transitions.push(HeightTransition { t0, t1, to });
        Ok(())
    }

    fn locate(&self, t: f64) -> (f64, Option<&HeightTransition>) {
        let mut prev = 0.0;
        for tr in &self.transitions {
            if t < tr.t0 {
                return (prev, None);
            }
            if t < tr.t1 {
                return (prev, Some(tr));
            }
            prev = tr.to;
        }
        (prev, None)
    }

    /// Offset `Δz(t)` (m).
    pub fn offset(&self, t: f64) -> f64 {
        match self.locate(t) {
            (a, Some(tr)) => a + (tr.to - a) * quintic((t - tr.t0) / (tr.t1 - tr.t0)),
            (a, None) => a,
        }
    }

    /// `dΔz/dt` (m/s).
    pub fn velocity(&self, t: f64) -> f64 {
        match self.locate(t) {
            (a, Some(tr)) => {
                let d = tr.t1 - tr.t0;
                let s = (t - tr.t0) / d;
                (tr.to - a) * 30.0 * s * s * (1.0 - s) * (1.0 - s) / d
            }
            _ => 0.0,
        }
    }

    /// `d²Δz/dt²` (m/s²).
    pub fn acceleration(&self, t: f64) -> f64 {
        match self.locate(t) {
            (a, Some(tr)) => {
                let d = tr.t1 - tr.t0;
                let s = (t - tr.t0) / d;
                (tr.to - a) * 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / (d * d)
            }
            _ => 0.0,
        }
    }

    /// `z_c(t) = nominal + Δz(t)` (m).
    pub fn height(&self, t: f64) -> f64 {
        self.nominal + self.offset(t)
    }

    /// The lowest offset reached (m, <= 0 when the profile lowers).
    pub fn min_offset(&self) -> f64 {
        self.transitions.iter().map(|t| t.to).fold(0.0, f64::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn smooth_and_consistent(depth in 0.0f64..0.3, t0 in 0.0f64..2.0, d1 in 0.2f64..2.0, hold in 0.0f64..2.0, d2 in 0.2f64..2.0) {
            let p = ComHeightProfile::dip(0.8, depth, t0, t0 + d1, t0 + d1 + hold, t0 + d1 + hold + d2).unwrap();
            let end = t0 + d1 + hold + d2;
            prop_assert!(p.offset(t0 - 1e-9).abs() < 1e-15);
            prop_assert!((p.offset(t0 + d1) + depth).abs() < 1e-12);
            prop_assert!(p.offset(end + 1.0).abs() < 1e-15);
            // derivatives vanish at the ends of the transitions and match finite differences
            for t in [t0, t0 + d1, t0 + d1 + hold, end] {
                prop_assert!(p.velocity(t).abs() < 1e-9 && p.acceleration(t).abs() < 1e-9);
            }
            let h = 1e-5;
            for k in 1..20 {
                let t = t0 + (end - t0) * k as f64 / 20.0;
                let fd = (p.offset(t + h) - p.offset(t - h)) / (2.0 * h);
                prop_assert!((fd - p.velocity(t)).abs() < 1e-6);
                let fa = (p.velocity(t + h) - p.velocity(t - h)) / (2.0 * h);
                prop_assert!((fa - p.acceleration(t)).abs() < 1e-4);
                prop_assert!(p.offset(t) <= 1e-15 && p.offset(t) >= -depth - 1e-15);
            }
        }
    }

    #[test]
    fn rejects_overlapping_transitions() {
        let mut p = ComHeightProfile::constant(0.8);
        p.push(1.0, 2.0, -0.1).unwrap();
        assert!(p.push(1.5, 3.0, 0.0).is_err());
        assert!(p.push(3.0, 3.0, 0.0).is_err());
        assert_eq!(p.min_offset(), -0.1);
    }
}
