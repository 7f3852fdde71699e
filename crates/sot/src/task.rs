//! Tasks: a feature, the selected rows of its error, and the reference velocity of the
//! error `e'* = -lambda(e) e + e'_ff`.

use model::{Data, Model};
use nalgebra::{DMatrix, DVector};

use crate::error::{SotError, check_finite};
use crate::feature::Feature;

/// The gain `lambda` of a task.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Gain {
    /// A constant gain (1/s).
    Constant(f64),
    /// The adaptive gain of sot-core: high near the goal, low far from it,
    /// `lambda(e) = (l0 - linf) exp(-(l0' / (l0 - linf)) |e|) + linf`, so that
    /// `lambda(0) = l0`, `lambda(inf) = linf` and the slope at zero is `-l0'`.
    Adaptive {
        /// `l0`: gain at `|e| = 0` (1/s).
        at_zero: f64,
        /// `linf`: gain for large errors (1/s), `< l0`.
        at_infinity: f64,
        /// `l0'`: magnitude of the slope at zero (1/(s unit of e)).
        slope_at_zero: f64,
    },
}

impl Gain {
    /// The gain for an error of norm `norm_e`.
    #[inline]
    pub fn value(&self, norm_e: f64) -> f64 {
        match *self {
            Gain::Constant(l) => l,
            Gain::Adaptive {
                at_zero,
                at_infinity,
                slope_at_zero,
            } => {
                let a = at_zero - at_infinity;
                a * (-(slope_at_zero / a) * norm_e).exp() + at_infinity
            }
        }
    }

    fn validate(&self) -> Result<(), SotError> {
        let bad = |name, value, expected| {
            Err(SotError::BadParameter {
                name,
                value,
                expected,
            })
        };
        match *self {
            Gain::Constant(l) if !(l.is_finite() && l >= 0.0) => bad("gain", l, "finite and >= 0"),
            Gain::Adaptive {
                at_zero,
                at_infinity,
                slope_at_zero,
            } => {
                if !(at_infinity.is_finite() && at_infinity >= 0.0) {
                    bad("gain at infinity", at_infinity, "finite and >= 0")
                } else if !(at_zero.is_finite() && at_zero > at_infinity) {
                    bad("gain at zero", at_zero, "finite and > the gain at infinity")
                } else if !(slope_at_zero.is_finite() && slope_at_zero > 0.0) {
                    bad("gain slope at zero", slope_at_zero, "finite and > 0")
                } else {
                    Ok(())
                }
            }
            Gain::Constant(_) => Ok(()),
        }
    }
}

/// How a switch blends (set by [`crate::Stack::insert`] and [`crate::Stack::remove`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Switch {
    Insert,
    Remove,
}

/// A task: a feature, its selected rows, gain and feed-forward, and the buffers of its
/// error, Jacobian and reference (all sized at construction).
#[derive(Clone, Debug)]
pub struct Task {
    name: String,
    feature: Feature,
    gain: Gain,
    rows: Vec<usize>,
    e_full: DVector<f64>,
    j_full: DMatrix<f64>,
    pub(crate) e: DVector<f64>,
    pub(crate) j: DMatrix<f64>,
    pub(crate) reference: DVector<f64>,
    feed_forward: DVector<f64>,
    damping: Option<f64>,
    max_rate: Option<f64>,
    /// Velocity components the task may use (empty: all).
    mask: Vec<bool>,
    /// The Jacobian of the selected rows on every component (when masked).
    j_all: DMatrix<f64>,
    /// The level's target with the other components' motion taken out (when masked).
    level_target: DVector<f64>,
    // Switching state (see `Stack`).
    pub(crate) active: bool,
    pub(crate) ref_blend: DVector<f64>,
    pub(crate) ref_weight: f64,
    pub(crate) ref_age: f64,
    pub(crate) ref_pending: bool,
    pub(crate) q_blend: DVector<f64>,
    pub(crate) q_weight: f64,
    pub(crate) q_age: f64,
    pub(crate) q_pending: bool,
    pub(crate) switch: Switch,
}

impl Task {
    /// A task on every row of `feature`.
    ///
    /// # Errors
    /// An invalid gain.
    pub fn new(name: &str, feature: Feature, gain: Gain) -> Result<Self, SotError> {
        let rows: Vec<usize> = (0..feature.dim()).collect();
        Self::with_rows(name, feature, gain, &rows)
    }

    /// A task on the selected `rows` of `feature` (e.g. `[0, 1]` of a CoM feature: CoM
    /// x/y).
    ///
    /// # Errors
    /// An invalid gain, no rows, a row out of range.
    pub fn with_rows(
        name: &str,
        feature: Feature,
        gain: Gain,
        rows: &[usize],
    ) -> Result<Self, SotError> {
        gain.validate()?;
        if rows.is_empty() {
            return Err(SotError::EmptyTask(name.to_string()));
        }
        let dim = feature.dim();
        if let Some(&row) = rows.iter().find(|&&r| r >= dim) {
            return Err(SotError::BadRow {
                task: name.to_string(),
                row,
                dim,
            });
        }
        let nv = feature_nv(&feature);
        let m = rows.len();
        Ok(Self {
            name: name.to_string(),
            feature,
            gain,
            rows: rows.to_vec(),
            e_full: DVector::zeros(dim),
            j_full: DMatrix::zeros(dim, nv),
            e: DVector::zeros(m),
            j: DMatrix::zeros(m, nv),
            reference: DVector::zeros(m),
            feed_forward: DVector::zeros(m),
            damping: None,
            max_rate: None,
            mask: Vec::new(),
            j_all: DMatrix::zeros(0, 0),
            level_target: DVector::zeros(m),
            active: false,
            ref_blend: DVector::zeros(m),
            ref_weight: 0.0,
            ref_age: 0.0,
            ref_pending: false,
            q_blend: DVector::zeros(nv),
            q_weight: 0.0,
            q_age: 0.0,
            q_pending: false,
            switch: Switch::Insert,
        })
    }

    /// The task's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of rows (selected).
    pub fn rows(&self) -> usize {
        self.rows.len()
    }

    /// The feature.
    pub fn feature(&self) -> &Feature {
        &self.feature
    }

    /// The feature, to move its target.
    pub fn feature_mut(&mut self) -> &mut Feature {
        &mut self.feature
    }

    /// The gain.
    pub fn gain(&self) -> Gain {
        self.gain
    }

    /// Change the gain.
    ///
    /// # Errors
    /// An invalid gain.
    pub fn set_gain(&mut self, gain: Gain) -> Result<(), SotError> {
        gain.validate()?;
        self.gain = gain;
        Ok(())
    }

    /// Set the feed-forward `e'_ff` of the selected rows (e.g. the velocity of the
    /// target).
    ///
    /// # Errors
    /// Wrong size or non-finite entries.
    pub fn set_feed_forward(&mut self, ff: &[f64]) -> Result<(), SotError> {
        if ff.len() != self.rows.len() {
            return Err(SotError::SizeMismatch {
                name: "feed-forward",
                got: ff.len(),
                expected: self.rows.len(),
            });
        }
        check_finite("feed-forward", ff)?;
        self.feed_forward.as_mut_slice().copy_from_slice(ff);
        Ok(())
    }

    /// Damp this task's least squares with `eta` instead of the solver's
    /// [`crate::SolverParams::damping`] (`None`: the solver's).
    ///
    /// # Errors
    /// A negative or non-finite damping.
    pub fn set_damping(&mut self, damping: Option<f64>) -> Result<(), SotError> {
        if let Some(d) = damping
            && !(d.is_finite() && d >= 0.0)
        {
            return Err(SotError::BadParameter {
                name: "task damping",
                value: d,
                expected: "finite and >= 0",
            });
        }
        self.damping = damping;
        Ok(())
    }

    /// Let the task move only the velocity components where `mask` is true (`None`: all),
    /// e.g. the gaze only the head and chest, the gripper only the chest and arm, so that
    /// a target out of the arm's reach is not chased through the rest of the body (the
    /// other arm swung to shift the CoM, the walk's legs then moving the waist). The
    /// motion the other components get from the tasks above is still accounted for: the
    /// level solves `J_mask u = e'* - J_other v_above`, and reaches its reference when
    /// the masked components suffice.
    ///
    /// # Errors
    /// A mask of the wrong length.
    pub fn set_joint_mask(&mut self, mask: Option<&[bool]>) -> Result<(), SotError> {
        match mask {
            None => {
                self.mask.clear();
                self.j_all = DMatrix::zeros(0, 0);
            }
            Some(m) => {
                let nv = self.j.ncols();
                if m.len() != nv {
                    return Err(SotError::SizeMismatch {
                        name: "joint mask",
                        got: m.len(),
                        expected: nv,
                    });
                }
                self.mask = m.to_vec();
                self.j_all = DMatrix::zeros(self.rows.len(), nv);
            }
        }
        Ok(())
    }

    /// The Jacobian of the selected rows on every velocity component (the unmasked one).
    pub fn full_jacobian(&self) -> &DMatrix<f64> {
        if self.mask.is_empty() {
            &self.j
        } else {
            &self.j_all
        }
    }

    /// `ref_blend = J v - e'*_nom` for the velocity `v` before an insertion (the whole
    /// Jacobian: the task's velocity in its own space).
    pub(crate) fn blend_reference_from(&mut self, v: &DVector<f64>) {
        let j = if self.mask.is_empty() {
            &self.j
        } else {
            &self.j_all
        };
        self.ref_blend.gemv(1.0, j, v, 0.0);
    }

    /// The level's Jacobian and target given the solution `v` of the levels above: the reference,
    /// less the masked-out components' contribution `J_other v` (the reference itself
    /// without a mask).
    pub(crate) fn level(&mut self, v: &DVector<f64>) -> (&DMatrix<f64>, &DVector<f64>) {
        if self.mask.is_empty() {
            return (&self.j, &self.reference);
        }
        self.level_target.copy_from(&self.reference);
        for (c, &on) in self.mask.iter().enumerate() {
            if !on && v[c] != 0.0 {
                self.level_target.axpy(-v[c], &self.j_all.column(c), 1.0);
            }
        }
        (&self.j, &self.level_target)
    }

    /// The task's own damping, if any.
    pub fn damping(&self) -> Option<f64> {
        self.damping
    }

    /// Bound the feedback part of the reference, `|lambda(e) e|_inf <= rate` (scaled
    /// along `e`, the feed-forward added after): a task far from its target (a posture
    /// taking the arm back after a reach) then moves at `rate` instead of `lambda |e|`.
    /// `None`: unbounded.
    ///
    /// # Errors
    /// A rate that is not finite and > 0.
    pub fn set_max_rate(&mut self, rate: Option<f64>) -> Result<(), SotError> {
        if let Some(r) = rate
            && !(r.is_finite() && r > 0.0)
        {
            return Err(SotError::BadParameter {
                name: "task max rate",
                value: r,
                expected: "finite and > 0",
            });
        }
        self.max_rate = rate;
        Ok(())
    }

    /// The bound of the feedback part of the reference, if any.
    pub fn max_rate(&self) -> Option<f64> {
        self.max_rate
    }

    /// The feed-forward term.
    pub fn feed_forward(&self) -> &DVector<f64> {
        &self.feed_forward
    }

    /// The error of the selected rows at the last tick.
    pub fn error(&self) -> &DVector<f64> {
        &self.e
    }

    /// The Jacobian of the selected rows at the last tick.
    pub fn jacobian(&self) -> &DMatrix<f64> {
        &self.j
    }

    /// The reference velocity of the error at the last tick (smoothing included).
    pub fn reference(&self) -> &DVector<f64> {
        &self.reference
    }

    /// Whether the task is in the stack (inserted and not removed).
    pub fn is_active(&self) -> bool {
        self.active
    }

    /// Compute the error, the Jacobian and the nominal reference `-lambda(e) e + ff`.
    pub(crate) fn update(
        &mut self,
        model: &Model,
        data: &Data,
        q: &DVector<f64>,
    ) -> Result<(), SotError> {
        self.feature.compute(
            model,
            data,
            q,
            &self.name,
            &mut self.e_full,
            &mut self.j_full,
        )?;
        for (r, &row) in self.rows.iter().enumerate() {
            self.e[r] = self.e_full[row];
        }
        if self.rows.len() == self.e_full.len() {
            self.j.copy_from(&self.j_full);
        } else {
            for c in 0..self.j.ncols() {
                for (r, &row) in self.rows.iter().enumerate() {
                    self.j[(r, c)] = self.j_full[(row, c)];
                }
            }
        }
        if !self.mask.is_empty() {
            self.j_all.copy_from(&self.j);
            for (c, &on) in self.mask.iter().enumerate() {
                if !on {
                    self.j.column_mut(c).fill(0.0);
                }
            }
        }
        let mut lambda = self.gain.value(self.e.norm());
        if let Some(rate) = self.max_rate {
            let fb = lambda * self.e.amax();
            if fb > rate {
                lambda *= rate / fb;
            }
        }
        for r in 0..self.rows.len() {
            self.reference[r] = -lambda * self.e[r] + self.feed_forward[r];
        }
        Ok(())
    }
}

fn feature_nv(f: &Feature) -> usize {
    f.jacobian_columns()
}
