//! Footstep plans: relative and absolute, TOML files, resolution to world poses and the
//! geometric feasibility checks (reach, crossing, overlap, turn).
//!
//! A footstep is the world pose `(x, y, θ)` of a sole frame (its centre on the ground, as
//! the URDF's `l_sole` / `r_sole`). Steps alternate feet. In a **relative** plan each step
//! gives `(dx, dy, dθ)` of the new sole in the frame of the previous support sole (for the
//! first step: the initial support sole, i.e. the foot that does not move first).
//!
//! ## TOML format
//! ```toml
//! frame = "relative"      # or "absolute"; default "relative"
//! first_swing = "right"   # the foot that moves first; default "right"
//!
//! [[step]]                # relative: x, y, theta = dx, dy, dθ from the support sole
//! x = 0.2
//! y = -0.19
//! theta = 0.0             # optional, default 0
//! single_support = 0.78   # optional override (s)
//! double_support = 0.02   # optional override of the double support *before* this step (s)
//! step_height = 0.06      # optional override (m)
//! waist_height = -0.15    # optional: waist/CoM height change (m) reached over this step
//! foot = "right"          # optional; if given it must be the alternating foot
//! ```

use serde::{Deserialize, Serialize};

use crate::error::{StepConstraint, WalkError};
use crate::params::WalkParams;
use crate::polygon::SoleRect;
use crate::swing::quintic;

/// Wrap an angle to `(-π, π]`.
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut x = a % two_pi;
    if x > std::f64::consts::PI {
        x -= two_pi;
    } else if x <= -std::f64::consts::PI {
        x += two_pi;
    }
    x
}

/// A foot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Foot {
    /// The left foot (`l_sole`).
    Left,
    /// The right foot (`r_sole`).
    Right,
}

impl Foot {
    /// The other foot.
    pub fn other(self) -> Foot {
        match self {
            Foot::Left => Foot::Right,
            Foot::Right => Foot::Left,
        }
    }
    /// `+1` for the left foot, `-1` for the right (the side of the body it is on).
    pub fn side(self) -> f64 {
        match self {
            Foot::Left => 1.0,
            Foot::Right => -1.0,
        }
    }
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Foot::Left => "left",
            Foot::Right => "right",
        }
    }
}

/// A planar pose: position (m) and yaw (rad).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2 {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Yaw (rad).
    pub theta: f64,
}

impl Pose2 {
    /// From components.
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }
    /// `self * (dx, dy, dθ)`: a displacement expressed in this pose's frame.
    pub fn compose(&self, d: &Pose2) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        Pose2 {
            x: self.x + c * d.x - s * d.y,
            y: self.y + s * d.x + c * d.y,
            theta: wrap_angle(self.theta + d.theta),
        }
    }
    /// `self⁻¹ * other`: `other` expressed in this pose's frame.
    pub fn relative(&self, other: &Pose2) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        let (dx, dy) = (other.x - self.x, other.y - self.y);
        Pose2 {
            x: c * dx + s * dy,
            y: -s * dx + c * dy,
            theta: wrap_angle(other.theta - self.theta),
        }
    }
    /// A point given in this pose's frame, in world coordinates.
    pub fn point(&self, lx: f64, ly: f64) -> (f64, f64) {
        let (s, c) = self.theta.sin_cos();
        (self.x + c * lx - s * ly, self.y + s * lx + c * ly)
    }
}

/// Whether a plan's steps are displacements or world poses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlanFrame {
    /// `(x, y, theta)` of each step is relative to the previous support sole.
    #[default]
    Relative,
    /// `(x, y, theta)` of each step is the world pose of the sole.
    Absolute,
}

/// One step as written in a plan (before resolution).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepSpec {
    /// x (m): `dx` (relative) or world x (absolute).
    pub x: f64,
    /// y (m): `dy` (relative) or world y (absolute).
    pub y: f64,
    /// Yaw (rad): `dθ` (relative) or world yaw (absolute). Default 0.
    #[serde(default)]
    pub theta: f64,
    /// The foot that moves; optional (feet alternate), checked when given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub foot: Option<Foot>,
    /// Single-support time override (s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub single_support: Option<f64>,
    /// Override of the double-support time before this step (s). For the first step it
    /// replaces [`WalkParams::first_shift`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub double_support: Option<f64>,
    /// Step-height override (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step_height: Option<f64>,
    /// Waist (and CoM) height relative to the nominal (m; negative lowers), reached by a
    /// quintic transition (zero velocity and acceleration at both ends) over this step's
    /// single support and held until a later step sets another value (the paper's
    /// sec. 3.4: the cart-table model keeps its nominal height, the second preview stage
    /// compensates the error). Allowed range [`WAIST_HEIGHT_RANGE`]; only in the plan the
    /// generator is built with, not in appended steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub waist_height: Option<f64>,
}

/// Allowed range of [`StepSpec::waist_height`] (m): lowered by up to 0.30 m, raised by up
/// to 0.03 m (the half-sitting knee leaves little stretch).
pub const WAIST_HEIGHT_RANGE: (f64, f64) = (-0.30, 0.03);

impl StepSpec {
    /// A step with default timing.
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Self {
            x,
            y,
            theta,
            foot: None,
            single_support: None,
            double_support: None,
            step_height: None,
            waist_height: None,
        }
    }
}

/// A footstep plan as written in a TOML file (see the module doc).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanSpec {
    /// Relative or absolute. Default relative.
    #[serde(default)]
    pub frame: PlanFrame,
    /// The foot that moves first. Default right.
    #[serde(default = "default_first_swing")]
    pub first_swing: Foot,
    /// The steps.
    #[serde(default, rename = "step")]
    pub steps: Vec<StepSpec>,
}

fn default_first_swing() -> Foot {
    Foot::Right
}

impl PlanSpec {
    /// Parse a TOML string.
    pub fn from_toml_str(s: &str, origin: &str) -> Result<Self, WalkError> {
        toml::from_str(s).map_err(|e| WalkError::PlanFile {
            path: origin.to_string(),
            message: e.to_string(),
        })
    }

    /// Read and parse a TOML file.
    pub fn from_toml_file(path: &std::path::Path) -> Result<Self, WalkError> {
        let s = std::fs::read_to_string(path).map_err(|e| WalkError::PlanFile {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_toml_str(&s, &path.display().to_string())
    }

    /// `n` straight steps of length `length` (m, between consecutive footsteps) with feet
    /// `width` apart (m), right foot first; the last step brings the feet side by side.
    pub fn straight(n: usize, length: f64, width: f64) -> Self {
        let mut steps = Vec::with_capacity(n);
        let mut foot = Foot::Right;
        for i in 0..n {
            let dx = if i + 1 == n { 0.0 } else { length };
            steps.push(StepSpec::new(dx, foot.side() * width, 0.0));
            foot = foot.other();
        }
        Self {
            frame: PlanFrame::Relative,
            first_swing: Foot::Right,
            steps,
        }
    }

    /// Resolve to world footsteps given the initial soles, with the timing defaults of
    /// `params`. Checks alternation and override ranges; geometry is checked by
    /// [`check_geometry`].
    pub fn resolve(
        &self,
        params: &WalkParams,
        left0: Pose2,
        right0: Pose2,
    ) -> Result<Vec<Footstep>, WalkError> {
        let mut out = Vec::with_capacity(self.steps.len());
        let mut feet = [left0, right0];
        let mut foot = self.first_swing;
        for (i, s) in self.steps.iter().enumerate() {
            out.push(resolve_step(s, self.frame, i, foot, &mut feet, params)?);
            foot = foot.other();
        }
        Ok(out)
    }
}

/// Resolve step `i` (moving `foot`) given the current soles `feet = [left, right]`
/// (updated on success). Checks alternation and the override ranges.
pub fn resolve_step(
    s: &StepSpec,
    frame: PlanFrame,
    i: usize,
    foot: Foot,
    feet: &mut [Pose2; 2],
    params: &WalkParams,
) -> Result<Footstep, WalkError> {
    let idx = |f: Foot| if f == Foot::Left { 0 } else { 1 };
    if let Some(f) = s.foot
        && f != foot
    {
        return Err(WalkError::InfeasibleStep {
            step: i,
            constraint: StepConstraint::Alternation,
            detail: format!(
                "step names the {} foot, expected the {} foot",
                f.name(),
                foot.name()
            ),
        });
    }
    let support = feet[idx(foot.other())];
    let pose = match frame {
        PlanFrame::Relative => support.compose(&Pose2::new(s.x, s.y, s.theta)),
        PlanFrame::Absolute => Pose2::new(s.x, s.y, wrap_angle(s.theta)),
    };
    let ss = s.single_support.unwrap_or(params.single_support);
    let ds = s.double_support.unwrap_or(if i == 0 {
        params.first_shift
    } else {
        params.double_support
    });
    let h = s.step_height.unwrap_or(params.step_height);
    let bad = |what: &str, v: f64| WalkError::InfeasibleStep {
        step: i,
        constraint: StepConstraint::Timing,
        detail: format!("{what} = {v} out of range"),
    };
    if !(ss.is_finite() && params.ticks(ss) >= 4 + 2 * (params.ticks(params.zmp_smoothing) / 2)) {
        return Err(bad("single_support", ss));
    }
    if !(ds.is_finite() && ds >= 0.0 && (i > 0 || params.ticks(ds) >= 1)) {
        return Err(bad("double_support", ds));
    }
    if !(h.is_finite() && (0.0..=0.5).contains(&h)) {
        return Err(bad("step_height", h));
    }
    if let Some(w) = s.waist_height {
        let (lo, hi) = WAIST_HEIGHT_RANGE;
        if !(w.is_finite() && (lo..=hi).contains(&w)) {
            return Err(WalkError::InfeasibleStep {
                step: i,
                constraint: StepConstraint::Kinematics,
                detail: format!("waist_height = {w} m outside [{lo}, {hi}] m"),
            });
        }
    }
    let step = Footstep {
        foot,
        from: feet[idx(foot)],
        pose,
        support,
        single_support: ss,
        double_support: ds,
        step_height: h,
        waist_height: s.waist_height,
    };
    feet[idx(foot)] = pose;
    Ok(step)
}

/// A resolved footstep: which foot moves, from where to where, on which support.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Footstep {
    /// The swing foot.
    pub foot: Foot,
    /// Its pose before the step (world).
    pub from: Pose2,
    /// Its pose after the step (world): the footstep.
    pub pose: Pose2,
    /// The support sole during the step (world).
    pub support: Pose2,
    /// Single-support time (s).
    pub single_support: f64,
    /// Double-support time before the step (s).
    pub double_support: f64,
    /// Apex height of the swing (m).
    pub step_height: f64,
    /// Waist height change reached over this step (see [`StepSpec::waist_height`]).
    pub waist_height: Option<f64>,
}

/// Sole rectangle of a pose.
pub fn sole_rect(p: &Pose2, params: &WalkParams) -> SoleRect {
    SoleRect {
        centre: nalgebra::Vector2::new(p.x, p.y),
        yaw: p.theta,
        length: params.sole_length,
        width: params.sole_width,
    }
}

/// Geometric checks of one step (index `i`): reach, crossing, turn, overlap at landing and
/// along the swing path (sampled).
pub fn check_geometry(i: usize, s: &Footstep, params: &WalkParams) -> Result<(), WalkError> {
    let err = |constraint, detail: String| WalkError::InfeasibleStep {
        step: i,
        constraint,
        detail,
    };
    let rel = s.support.relative(&s.pose);
    let lateral = rel.y * s.foot.side(); // > 0 when on the proper side
    if rel.x > params.max_step_forward || -rel.x > params.max_step_backward {
        return Err(err(
            StepConstraint::ReachForward,
            format!(
                "dx = {:.4} m from the support sole, allowed [-{}, {}]",
                rel.x, params.max_step_backward, params.max_step_forward
            ),
        ));
    }
    if lateral < params.min_step_width {
        return Err(err(
            StepConstraint::Crossing,
            format!(
                "{} sole {:.4} m to the {} of the support sole's axis, need >= {} m",
                s.foot.name(),
                lateral,
                s.foot.name(),
                params.min_step_width
            ),
        ));
    }
    if lateral > params.max_step_width {
        return Err(err(
            StepConstraint::ReachLateral,
            format!(
                "lateral distance {lateral:.4} m > {} m",
                params.max_step_width
            ),
        ));
    }
    if rel.theta.abs() > params.max_turn {
        return Err(err(
            StepConstraint::Turn,
            format!(
                "relative yaw {:.4} rad > {} rad",
                rel.theta, params.max_turn
            ),
        ));
    }
    let support = sole_rect(&s.support, params);
    for k in 0..=20 {
        let sg = quintic(k as f64 / 20.0);
        let p = Pose2::new(
            s.from.x + sg * (s.pose.x - s.from.x),
            s.from.y + sg * (s.pose.y - s.from.y),
            s.from.theta + sg * wrap_angle(s.pose.theta - s.from.theta),
        );
        if sole_rect(&p, params).overlaps(&support) {
            return Err(err(
                StepConstraint::Overlap,
                format!(
                    "swing sole at ({:.4}, {:.4}, {:.4}) ({}% of its path) overlaps the support sole at ({:.4}, {:.4}, {:.4})",
                    p.x,
                    p.y,
                    p.theta,
                    k * 5,
                    s.support.x,
                    s.support.y,
                    s.support.theta
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const L0: Pose2 = Pose2::new(0.0, 0.095, 0.0);
    const R0: Pose2 = Pose2::new(0.0, -0.095, 0.0);

    #[test]
    fn relative_and_absolute_agree() {
        let p = WalkParams::default();
        let rel = PlanSpec::from_toml_str(
            "frame = \"relative\"\nfirst_swing = \"right\"\n[[step]]\nx = 0.1\ny = -0.19\n[[step]]\nx = 0.2\ny = 0.19\ntheta = 0.1\nsingle_support = 0.9\n",
            "test",
        )
        .unwrap();
        let steps = rel.resolve(&p, L0, R0).unwrap();
        assert_eq!(steps[0].foot, Foot::Right);
        assert!((steps[0].pose.x - 0.1).abs() < 1e-12 && (steps[0].pose.y + 0.095).abs() < 1e-12);
        assert!((steps[1].pose.x - 0.3).abs() < 1e-12 && (steps[1].pose.y - 0.095).abs() < 1e-12);
        assert_eq!(steps[1].single_support, 0.9);
        let abs = PlanSpec {
            frame: PlanFrame::Absolute,
            first_swing: Foot::Right,
            steps: steps
                .iter()
                .map(|s| StepSpec::new(s.pose.x, s.pose.y, s.pose.theta))
                .collect(),
        };
        let steps2 = abs.resolve(&p, L0, R0).unwrap();
        for (a, b) in steps.iter().zip(steps2.iter()) {
            assert!(
                (a.pose.x - b.pose.x).abs() < 1e-12 && (a.pose.theta - b.pose.theta).abs() < 1e-12
            );
        }
    }

    #[test]
    fn unknown_fields_rejected() {
        assert!(
            PlanSpec::from_toml_str("[[step]]\nx = 0.1\ny = -0.19\nheight = 0.1\n", "t").is_err()
        );
        assert!(PlanSpec::from_toml_str("framee = \"relative\"\n", "t").is_err());
    }

    #[test]
    fn geometry_rejections_name_step_and_constraint() {
        let p = WalkParams::default();
        let cases: [(f64, f64, f64, StepConstraint); 5] = [
            (0.6, -0.19, 0.0, StepConstraint::ReachForward),
            (0.0, 0.05, 0.0, StepConstraint::Crossing), // right foot to the left of the left
            (0.0, -0.6, 0.0, StepConstraint::ReachLateral),
            (0.0, -0.19, 1.0, StepConstraint::Turn),
            (0.0, -0.145, 0.5, StepConstraint::Overlap),
        ];
        for (x, y, th, want) in cases {
            let mut plan = PlanSpec::straight(3, 0.2, 0.19);
            plan.steps[2] = StepSpec::new(x, y, th);
            // step 2 is a right step from the left support
            let steps = plan.resolve(&p, L0, R0).unwrap();
            assert!(check_geometry(0, &steps[0], &p).is_ok());
            assert!(check_geometry(1, &steps[1], &p).is_ok());
            match check_geometry(2, &steps[2], &p) {
                Err(WalkError::InfeasibleStep {
                    step, constraint, ..
                }) => {
                    assert_eq!(step, 2);
                    assert_eq!(constraint, want, "case ({x}, {y}, {th})");
                }
                other => panic!("case ({x}, {y}, {th}): {other:?}"),
            }
        }
    }

    #[test]
    fn pose_compose_relative_roundtrip() {
        let a = Pose2::new(0.3, -0.2, 2.9);
        let b = Pose2::new(-0.1, 0.4, -2.8);
        let r = a.relative(&b);
        let b2 = a.compose(&r);
        assert!((b2.x - b.x).abs() < 1e-12 && (b2.y - b.y).abs() < 1e-12);
        assert!(wrap_angle(b2.theta - b.theta).abs() < 1e-12);
    }
}
