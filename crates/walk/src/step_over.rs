//! # Stepping over large obstacles with a lowered CoM
//!
//! Verrelst et al., *Dynamically stepping over obstacles by the humanoid robot HRP-2*
//! (Humanoids 2006), as summarised by Stasse et al. (IJHR 2008, sec. 3.4 and 4): the first
//! preview stage (cart-table) is the dynamic model of a planner that chooses the footsteps
//! around the obstacle, the CoM (waist) height during the crossing and the swing-foot paths,
//! and a collision checker verifies the legs against the obstacle; the second preview
//! stage compensates the error the lowered waist causes in the cart-table model.
//!
//! ## The plan
//! In the obstacle frame (x = walking direction), with the obstacle **enlarged** by its
//! safety margin (default 3 cm on every side and on top), a gap `g`
//! ([`StepOverParams::approach_gap`]) and sole length `l_s`:
//! 1. approach steps (at most [`StepOverParams::approach_step`] long) end with both feet
//!    side by side, toes `g` before the enlarged box;
//! 2. the leading crossing step has length `L = l_s + w_enl + 2 g + e`, `e >= 0` searched,
//!    so the heel lands `g + e` after the enlarged box; `L <=`
//!    [`StepOverParams::max_step_length`];
//! 3. the trailing step brings the other foot beside it; both crossing steps have a single
//!    support of [`StepOverParams::crossing_single_support`] (1.8 s);
//! 4. the waist is lowered by `Δz` with a quintic before the leading foot lifts off and
//!    raised back after the trailing foot lands ([`ComHeightProfile`]);
//! 5. the crossing swing paths rise, pass `apex` above the enlarged box and descend
//!    ([`CrossingSwing`]).
//!
//! The search ([`plan_step_over`]) runs over `e`, `Δz` (coarse, then refined) and `apex`:
//! for each candidate the stage-1 motion is realised (leg IK: reach and joint limits; knee
//! stretch) over the crossing with the legs' collision geometry checked against the **real**
//! obstacle (parry3d-f64; distance >= [`StepOverParams::min_clearance`]); the first
//! candidate that passes is realised with both stages and verified again on the final
//! motion, together with the multi-body ZMP margin and the swing legs' joint torques
//! against their effort limits ([`SwingTorque`], [`StepOverParams::max_swing_torque_ratio`],
//! 1.0 by default: the planned motion fits the actuators). When the torques do not fit,
//! the search is repeated with longer crossing single supports
//! ([`StepOverParams::retime_single_supports`]); the chosen one is
//! [`StepOverPlan::single_support`]. An obstacle that no candidate crosses is refused before anything moves, with the
//! constraint that stopped the best candidate ([`StepOverError::Infeasible`]).
//!
//! ## Realisation: search in batch, final motion streamed
//! The search realises many candidates' stage-1 motions at strided ticks, which only a batch
//! pipeline can do cheaply: [`motion::Realiser`] composes the generator's parts (timeline,
//! first preview stage, the whole-body layer's [`crate::wholebody::WholeBody::realise_soles`])
//! for that. The chosen candidate's final two-stage motion comes from the streaming
//! [`crate::WalkGenerator`] itself, through its shaping hooks
//! ([`crate::WalkGenerator::with_shaping`], [`motion::StepOverShaping`]): the waist height
//! `waist_z0 + Δz(t)` and the crossing swing paths in the whole-body realisation of both
//! stages, the preview stages keeping the nominal `z_c`. The batch [`Realiser::run`] agrees
//! with it to 0.1 mm (`tests/step_over_streaming.rs`).

use thiserror::Error;

pub mod collision;
pub mod height;
pub mod motion;
pub mod obstacle;
pub mod swing;

pub use collision::LegCollision;
pub use height::ComHeightProfile;
pub use motion::{JointTorquePeak, MotionSample, Realiser, StepOverMotion, SwingTorque};
pub use obstacle::Obstacle;
pub use swing::CrossingSwing;

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use crate::footsteps::{Foot, PlanFrame, PlanSpec, Pose2, StepSpec};
use crate::params::WalkParams;
use motion::{Checks, Reference};

/// Why a step-over is refused or failed. Every variant names the culprit.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum StepOverError {
    /// An obstacle dimension is invalid.
    #[error("invalid obstacle: {field} = {value}: {message}")]
    InvalidObstacle {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is wrong.
        message: String,
    },
    /// A step-over parameter is invalid.
    #[error("invalid step-over parameter `{name}` = {value}: {message}")]
    Param {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is wrong.
        message: String,
    },
    /// The robot is already too close to (or past) the obstacle to place its feet before it.
    #[error("obstacle too close: the toes would have to move back {distance:.4} m")]
    TooClose {
        /// How far back (m).
        distance: f64,
    },
    /// The situation is outside what the planner handles.
    #[error("unsupported: {0}")]
    Unsupported(String),
    /// The crossing step would be longer than the reach bound.
    #[error(
        "leg reach: the crossing step needs {required:.4} m, longer than the {max:.4} m allowed"
    )]
    StepTooLong {
        /// Length needed (m).
        required: f64,
        /// Bound (m).
        max: f64,
    },
    /// A leg cannot reach its sole (IK).
    #[error("leg reach at t = {t:.3} s: {leg}: {reason} (shortfall {shortfall:.4} m)")]
    LegReach {
        /// The leg (its sole frame).
        leg: String,
        /// What limited it.
        reason: String,
        /// By how much (m).
        shortfall: f64,
        /// Time (s).
        t: f64,
    },
    /// A joint limit prevents the motion.
    #[error(
        "joint limit at t = {t:.3} s: {joint} at {value:.4} rad, limits [{lower:.4}, {upper:.4}]"
    )]
    JointLimit {
        /// The joint.
        joint: String,
        /// Required value (rad).
        value: f64,
        /// Lower limit (rad).
        lower: f64,
        /// Upper limit (rad).
        upper: f64,
        /// Time (s).
        t: f64,
    },
    /// A knee would be (nearly) stretched.
    #[error("knee stretch at t = {t:.3} s: {joint} at {angle:.4} rad < {min:.4} rad")]
    KneeStretch {
        /// The knee joint.
        joint: String,
        /// Its angle (rad).
        angle: f64,
        /// Smallest angle allowed (rad).
        min: f64,
        /// Time (s).
        t: f64,
    },
    /// A leg link comes too close to the real obstacle.
    #[error(
        "collision at t = {t:.3} s: link {link} at {distance:.4} m from the obstacle (need {required:.4} m)"
    )]
    Collision {
        /// The link.
        link: String,
        /// Its distance (m).
        distance: f64,
        /// Required clearance (m).
        required: f64,
        /// Time (s).
        t: f64,
    },
    /// The multi-body ZMP leaves the support polygon (or its margin).
    #[error("ZMP margin at t = {t:.3} s: {margin:.4} m < {required:.4} m")]
    ZmpMargin {
        /// Signed distance to the polygon boundary (m, positive inside).
        margin: f64,
        /// Required margin (m).
        required: f64,
        /// Time (s).
        t: f64,
    },
    /// The motion asks a swing-leg joint for more torque than allowed.
    #[error(
        "actuator torque at t = {t:.3} s: {joint} needs {torque:.1} N m, {ratio:.2} times its {limit:.1} N m limit (allowed {allowed:.2})"
    )]
    Torque {
        /// The joint.
        joint: String,
        /// Torque (N m).
        torque: f64,
        /// Effort limit (N m).
        limit: f64,
        /// `|torque| / limit`.
        ratio: f64,
        /// Allowed ratio.
        allowed: f64,
        /// Time (s).
        t: f64,
    },
    /// No candidate crosses the obstacle; `limiting` is the failure of the candidate that
    /// got furthest.
    #[error("no feasible step-over among {candidates} candidates; limiting constraint: {limiting}")]
    Infeasible {
        /// Candidates tried.
        candidates: usize,
        /// The limiting failure.
        limiting: Box<StepOverError>,
    },
    /// A scenario file could not be read or parsed.
    #[error("step-over scenario {file}: {message}")]
    Scenario {
        /// The file.
        file: String,
        /// What is wrong.
        message: String,
    },
    /// The pattern generator refused something (a footstep, a parameter).
    #[error("walk: {0}")]
    Walk(#[from] crate::WalkError),
    /// The model lacks something.
    #[error("model: {0}")]
    Model(#[from] model::ModelError),
}

impl StepOverError {
    /// Short name of the constraint (`"collision"`, `"joint limit"`, ...).
    pub fn constraint(&self) -> &'static str {
        match self {
            StepOverError::InvalidObstacle { .. } => "invalid obstacle",
            StepOverError::Param { .. } => "parameter",
            StepOverError::TooClose { .. } => "too close",
            StepOverError::Unsupported(_) => "unsupported",
            StepOverError::StepTooLong { .. } | StepOverError::LegReach { .. } => "leg reach",
            StepOverError::JointLimit { .. } => "joint limit",
            StepOverError::KneeStretch { .. } => "knee stretch",
            StepOverError::Collision { .. } => "collision",
            StepOverError::ZmpMargin { .. } => "ZMP margin",
            StepOverError::Torque { .. } => "actuator torque",
            StepOverError::Infeasible { limiting, .. } => limiting.constraint(),
            StepOverError::Scenario { .. } => "scenario",
            StepOverError::Walk(_) => "walk",
            StepOverError::Model(_) => "model",
        }
    }

    /// Time (s) at which a motion constraint failed, if any.
    pub fn time(&self) -> Option<f64> {
        match self {
            StepOverError::LegReach { t, .. }
            | StepOverError::JointLimit { t, .. }
            | StepOverError::KneeStretch { t, .. }
            | StepOverError::Collision { t, .. }
            | StepOverError::ZmpMargin { t, .. }
            | StepOverError::Torque { t, .. } => Some(*t),
            StepOverError::Infeasible { limiting, .. } => limiting.time(),
            _ => None,
        }
    }
}

/// Parameters of the step-over planner; defaults from `shared/reference/hrp2.md` and the
/// paper. Units: m, s, rad.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StepOverParams {
    /// Single support of the two crossing steps (s). Default 1.8: at 1.5 s the swing ankle
    /// (reflected rotor inertia 22.6 kg m²) needed up to 2.1 times its torque limit near
    /// the heel strike and the simulated robot fell there.
    pub crossing_single_support: f64,
    /// Double support before the trailing crossing step and before the step after it (s).
    /// Default 0.3.
    pub crossing_double_support: f64,
    /// Longest approach / departure step (m). Default 0.2.
    pub approach_step: f64,
    /// Gap between the toe (before) or heel (after) and the enlarged obstacle (m). Default
    /// 0.01.
    pub approach_gap: f64,
    /// Steps after the crossing (the last brings the feet together). Default 2.
    pub steps_after: usize,
    /// Reach bound on the crossing step length (m). Default 0.6.
    pub max_step_length: f64,
    /// Extra crossing step lengths `e` tried, in order (m). Default [0, 0.03, 0.06].
    pub extra_lengths: Vec<f64>,
    /// Coarse CoM lowering candidates `Δz`, ascending (m). Default 0, 0.05, ..., 0.25.
    pub lowerings: Vec<f64>,
    /// Refinement step of the lowering between the last failing and the first passing
    /// coarse value (m). Default 0.01; 0 disables refinement.
    pub lowering_refine: f64,
    /// Apex clearances above the enlarged box tried, in order (m). Default [0.02, 0.04,
    /// 0.07, 0.10].
    pub apexes: Vec<f64>,
    /// Sole pitches `(trailing foot toe down about the toe, leading foot toe up at
    /// touch-down about the heel)` of the crossing swings tried, in order (rad). Default
    /// (0, 0), (0.4, 0.2), (0.7, 0.3), (1.0, 0.3).
    pub pitches: Vec<(f64, f64)>,
    /// Duration of the lowering, ending at the leading foot's lift-off (s). Default 1.6.
    pub lower_duration: f64,
    /// Duration of the raising, starting at the trailing foot's touch-down (s). Default 1.6.
    pub raise_duration: f64,
    /// Start of the crossing swing's horizontal motion (fraction of the swing). Default 0.2.
    pub swing_horizontal_start: f64,
    /// End of the crossing swing's horizontal motion. Default 0.65: the descent after it is
    /// long enough for the ankle's torque (see [`StepOverParams::crossing_single_support`]).
    pub swing_horizontal_end: f64,
    /// Minimum distance between any leg link and the real obstacle (m). Default 0.03.
    pub min_clearance: f64,
    /// Smallest knee angle (rad): a nearly stretched knee is refused (near the stretch the
    /// knee angle turns sharply and the leg's accelerations spoil the ZMP). Default 0.35.
    pub min_knee: f64,
    /// Smallest margin of the final multi-body ZMP inside the support polygon (m).
    /// Default 0.0.
    pub min_zmp_margin: f64,
    /// Largest torque of a swing-leg joint allowed, relative to its effort limit, on the
    /// final motion ([`SwingTorque`]; with the model's armature, which dominates the swing
    /// ankle's and hip's inertia). Default 1.0: planned motions fit the actuators (a servo
    /// asked for more saturates and then tracks badly). Values above 1 rely on the
    /// actuator's saturation (the simulated robot survived brief peaks of 1.31 at the
    /// trailing foot's lift-off, not 2.1 at a heel strike).
    pub max_swing_torque_ratio: f64,
    /// Longer single supports of the crossing steps tried, in order, when the motion at
    /// [`StepOverParams::crossing_single_support`] asks a swing-leg joint for more than
    /// [`StepOverParams::max_swing_torque_ratio`] (a slower swing needs smaller
    /// accelerations; the swing's shape is kept). Default [2.0, 2.2, 2.5, 2.8]; the
    /// values not above `crossing_single_support` are skipped.
    pub retime_single_supports: Vec<f64>,
    /// Tick stride of the stage-1 checks during the search (the final motion is checked at
    /// every tick). Default 2.
    pub search_stride: usize,
}

impl Default for StepOverParams {
    fn default() -> Self {
        Self {
            crossing_single_support: 1.8,
            crossing_double_support: 0.3,
            approach_step: 0.2,
            approach_gap: 0.01,
            steps_after: 2,
            max_step_length: 0.6,
            extra_lengths: vec![0.0, 0.03, 0.06],
            lowerings: vec![0.0, 0.05, 0.10, 0.15, 0.20, 0.25],
            lowering_refine: 0.01,
            apexes: vec![0.02, 0.04, 0.07, 0.10],
            pitches: vec![(0.0, 0.0), (0.4, 0.2), (0.7, 0.3), (1.0, 0.3)],
            lower_duration: 1.6,
            raise_duration: 1.6,
            swing_horizontal_start: 0.2,
            swing_horizontal_end: 0.65,
            min_clearance: 0.03,
            min_knee: 0.35,
            min_zmp_margin: 0.0,
            max_swing_torque_ratio: 1.0,
            retime_single_supports: vec![2.0, 2.2, 2.5, 2.8],
            search_stride: 2,
        }
    }
}

impl StepOverParams {
    /// Check ranges.
    pub fn validate(&self) -> Result<(), StepOverError> {
        let bad = |name: &'static str, value: f64, message: &str| {
            Err(StepOverError::Param {
                name,
                value,
                message: message.into(),
            })
        };
        for (n, v) in [
            ("crossing_single_support", self.crossing_single_support),
            ("approach_step", self.approach_step),
            ("max_step_length", self.max_step_length),
            ("lower_duration", self.lower_duration),
            ("raise_duration", self.raise_duration),
            ("max_swing_torque_ratio", self.max_swing_torque_ratio),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(n, v, "must be finite and > 0");
            }
        }
        for (n, v) in [
            ("crossing_double_support", self.crossing_double_support),
            ("approach_gap", self.approach_gap),
            ("min_clearance", self.min_clearance),
            ("min_knee", self.min_knee),
            ("lowering_refine", self.lowering_refine),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(n, v, "must be finite and >= 0");
            }
        }
        let (a, b) = (self.swing_horizontal_start, self.swing_horizontal_end);
        if !(0.0 < a && a < b && b < 1.0) {
            return bad(
                "swing_horizontal_end",
                b,
                "need 0 < swing_horizontal_start < swing_horizontal_end < 1",
            );
        }
        if self.extra_lengths.is_empty()
            || self.lowerings.is_empty()
            || self.apexes.is_empty()
            || self.pitches.is_empty()
        {
            return bad(
                "extra_lengths",
                0.0,
                "extra_lengths, lowerings and apexes must not be empty",
            );
        }
        if self.lowerings.windows(2).any(|w| w[1] <= w[0])
            || self.lowerings.iter().any(|v| !v.is_finite() || *v < 0.0)
        {
            return bad(
                "lowerings",
                self.lowerings[0],
                "must be >= 0 and strictly ascending",
            );
        }
        if self.search_stride == 0 {
            return bad("search_stride", 0.0, "must be >= 1");
        }
        if let Some(&t) = self
            .retime_single_supports
            .iter()
            .find(|t| !(t.is_finite() && **t > 0.0))
        {
            return bad("retime_single_supports", t, "must be finite and > 0");
        }
        Ok(())
    }
}

fn default_obstacle_length() -> f64 {
    0.6
}

fn default_obstacle_margin() -> f64 {
    0.03
}

/// Size of a scenario's obstacle (m); its position comes from
/// [`StepOverScenario::distance`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSize {
    /// Along the walking direction (m).
    pub width: f64,
    /// Height (m).
    pub height: f64,
    /// Across (m). Default 0.6.
    #[serde(default = "default_obstacle_length")]
    pub length: f64,
    /// Safety margin (m). Default 0.03.
    #[serde(default = "default_obstacle_margin")]
    pub margin: f64,
}

/// A step-over scenario (`scenarios/step_over_*.toml`): an obstacle `distance` ahead of the
/// robot's toes, centred between its feet, and any subset of the planner's and the walk's
/// parameters.
///
/// ```toml
/// name = "paper: 10 x 5 cm"
/// distance = 0.5
/// [obstacle]
/// width = 0.10
/// height = 0.05
/// [step_over]          # optional, StepOverParams fields
/// min_clearance = 0.03
/// [walk]               # optional, WalkParams fields
/// single_support = 0.78
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepOverScenario {
    /// Name (free text).
    #[serde(default)]
    pub name: String,
    /// Distance from the front toe to the obstacle's near face (m).
    pub distance: f64,
    /// The obstacle's size.
    pub obstacle: ObstacleSize,
    /// Planner parameters. Default [`StepOverParams::default`].
    #[serde(default)]
    pub step_over: StepOverParams,
    /// Walk parameters. Default [`WalkParams::default`].
    #[serde(default)]
    pub walk: WalkParams,
}

impl StepOverScenario {
    /// Parse a TOML string (`origin` names it in errors).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, StepOverError> {
        toml::from_str(text).map_err(|e| StepOverError::Scenario {
            file: origin.to_string(),
            message: e.to_string(),
        })
    }

    /// Read and parse a file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, StepOverError> {
        let text = std::fs::read_to_string(path).map_err(|e| StepOverError::Scenario {
            file: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The obstacle in front of soles at `(left, right)` (world, facing +x).
    pub fn obstacle(&self, left: Pose2, right: Pose2, sole_length: f64) -> Obstacle {
        obstacle_ahead(&self.obstacle, self.distance, left, right, sole_length)
    }
}

/// An obstacle of `size` whose near face is `distance` ahead of the front toe of soles at
/// `(left, right)` (facing +x), centred between them.
pub fn obstacle_ahead(
    size: &ObstacleSize,
    distance: f64,
    left: Pose2,
    right: Pose2,
    sole_length: f64,
) -> Obstacle {
    let toe = left.x.max(right.x) + 0.5 * sole_length;
    Obstacle {
        x: toe + distance + 0.5 * size.width,
        y: 0.5 * (left.y + right.y),
        yaw: 0.0,
        width: size.width,
        height: size.height,
        length: size.length,
        margin: size.margin,
    }
}

/// A chosen step-over: footsteps, CoM height and swing paths.
#[derive(Clone, Debug)]
pub struct StepOverPlan {
    /// The obstacle (real size and margin).
    pub obstacle: Obstacle,
    /// The footsteps (absolute world poses).
    pub plan: PlanSpec,
    /// Indices of the leading and trailing crossing steps in `plan`.
    pub crossing: [usize; 2],
    /// Lift-off and touch-down times (s) of the leading and trailing crossing swings.
    pub crossing_times: [(f64, f64); 2],
    /// Crossing step length `L` (m).
    pub step_length: f64,
    /// CoM/waist lowering `Δz` during the crossing (m, >= 0).
    pub lowering: f64,
    /// Apex clearance of the swing paths above the enlarged box (m).
    pub apex: f64,
    /// Sole pitches `(lift, land)` of the crossing swings (rad).
    pub pitch: (f64, f64),
    /// The height profile.
    pub height: ComHeightProfile,
    /// The crossing swing paths `(step index, path)`.
    pub swings: Vec<(usize, CrossingSwing)>,
    /// Candidates evaluated by the search (over every timing tried).
    pub candidates: usize,
    /// Single support of the crossing steps (s): [`StepOverParams::crossing_single_support`]
    /// or the retimed value that made the swing torques fit.
    pub single_support: f64,
}

/// The smallest clearance of a motion and where it occurs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClearanceReport {
    /// Distance (m).
    pub distance: f64,
    /// Link.
    pub link: String,
    /// Time (s).
    pub t: f64,
}

/// A feasible step-over: the plan, its final (two-stage) motion and its figures.
#[derive(Clone, Debug)]
pub struct StepOver {
    /// The plan.
    pub plan: StepOverPlan,
    /// The realised motion.
    pub motion: StepOverMotion,
    /// Smallest leg-obstacle distance.
    pub clearance: ClearanceReport,
    /// Smallest ZMP margin of the final motion (m, positive inside).
    pub zmp_margin: f64,
    /// Largest `|p_mb - p_ref|` of the stage-1 motion (m).
    pub zmp_error_first: f64,
    /// Largest `|p_mb - p_ref|` of the final motion (m).
    pub zmp_error: f64,
}

/// Figures of a motion: `(min clearance, min ZMP margin, max |zmp_first - ref|, max |zmp - ref|)`.
pub fn motion_figures(m: &StepOverMotion) -> (ClearanceReport, f64, f64, f64) {
    let mut c = ClearanceReport {
        distance: f64::INFINITY,
        link: String::new(),
        t: 0.0,
    };
    let (mut margin, mut e1, mut e2) = (f64::INFINITY, 0.0f64, 0.0f64);
    for s in &m.samples {
        if s.clearance < c.distance {
            c.distance = s.clearance;
            c.t = s.t;
            c.link = s
                .clearance_geometry
                .and_then(|g| m.links.get(g))
                .cloned()
                .unwrap_or_default();
        }
        margin = margin.min(s.margin);
        e1 = e1.max((s.zmp_first - s.zmp_ref).norm());
        e2 = e2.max((s.zmp - s.zmp_ref).norm());
    }
    (c, margin, e1, e2)
}

/// The walk parameters used for a step-over: `base` with the forward reach raised to the
/// crossing bound.
pub fn walk_params_for(base: &WalkParams, sp: &StepOverParams) -> WalkParams {
    let mut p = base.clone();
    p.max_step_forward = p.max_step_forward.max(sp.max_step_length);
    p
}

/// The footsteps for a crossing of length `length` (see the module doc), absolute world
/// poses, with the indices of the two crossing steps.
pub fn crossing_footsteps(
    obstacle: &Obstacle,
    sp: &StepOverParams,
    sole_length: f64,
    feet0: (Pose2, Pose2),
    length: f64,
) -> Result<(PlanSpec, [usize; 2]), StepOverError> {
    let frame = obstacle.frame();
    let (l0, r0) = (frame.relative(&feet0.0), frame.relative(&feet0.1));
    for f in [&l0, &r0] {
        if crate::footsteps::wrap_angle(f.theta).abs() > 1e-3 {
            return Err(StepOverError::Unsupported(format!(
                "the robot must face the obstacle (relative yaw {:.4} rad)",
                f.theta
            )));
        }
    }
    let e = obstacle.enlarged();
    let x_t = e.near() - sp.approach_gap - 0.5 * sole_length;
    let x_s = l0.x.max(r0.x);
    let d = x_t - x_s;
    if d < -1e-9 {
        return Err(StepOverError::TooClose { distance: -d });
    }
    let world = |x: f64, y: f64| {
        let (wx, wy) = frame.point(x, y);
        (wx, wy, frame.theta)
    };
    let mut steps = Vec::new();
    let ys = |f: Foot| if f == Foot::Left { l0.y } else { r0.y };
    let mut foot = Foot::Right;
    let push = |steps: &mut Vec<StepSpec>, foot: Foot, x: f64, ss: Option<f64>, ds: Option<f64>| {
        let (wx, wy, th) = world(x, ys(foot));
        let mut s = StepSpec::new(wx, wy, th);
        s.foot = Some(foot);
        s.single_support = ss;
        s.double_support = ds;
        steps.push(s);
    };
    let n = if d > 1e-6 {
        (d / sp.approach_step).ceil() as usize
    } else {
        0
    };
    for k in 1..=n {
        push(&mut steps, foot, x_s + d * k as f64 / n as f64, None, None);
        foot = foot.other();
    }
    if n > 0 || (l0.x - r0.x).abs() > 1e-6 {
        push(&mut steps, foot, x_t, None, None);
        foot = foot.other();
    }
    let i1 = steps.len();
    let x_c = x_t + length;
    let (ss, ds) = (
        Some(sp.crossing_single_support),
        Some(sp.crossing_double_support),
    );
    push(&mut steps, foot, x_c, ss, None);
    foot = foot.other();
    push(&mut steps, foot, x_c, ss, ds);
    foot = foot.other();
    let m = sp.steps_after;
    for k in 0..m {
        // forward steps, the last one beside the other foot
        let x = if k + 1 == m && m > 1 {
            x_c + sp.approach_step * (m - 1) as f64
        } else {
            x_c + sp.approach_step * (k + 1) as f64
        };
        push(&mut steps, foot, x, None, if k == 0 { ds } else { None });
        foot = foot.other();
    }
    Ok((
        PlanSpec {
            frame: PlanFrame::Absolute,
            first_swing: Foot::Right,
            steps,
        },
        [i1, i1 + 1],
    ))
}

/// The height profile of a crossing: lowered by `lowering` over
/// [`StepOverParams::lower_duration`] ending at the leading lift-off, raised over
/// [`StepOverParams::raise_duration`] from the trailing touch-down.
pub fn crossing_height(
    r: &Reference,
    crossing: [usize; 2],
    zc: f64,
    lowering: f64,
    sp: &StepOverParams,
    dt: f64,
) -> Result<ComHeightProfile, StepOverError> {
    let mut h = ComHeightProfile::constant(zc);
    if lowering > 0.0 {
        let t1 = r.swing_start(crossing[0], dt);
        let t0 = (t1 - sp.lower_duration).max(0.0);
        let t2 = r.swing_end(crossing[1], dt);
        h.push(t0, t1, -lowering)?;
        h.push(t2, t2 + sp.raise_duration, 0.0)?;
    }
    Ok(h)
}

/// The crossing swing paths for `apex` and the sole pitches `(trailing toe down, leading
/// toe up)`.
#[allow(clippy::too_many_arguments)]
pub fn crossing_swings(
    r: &Reference,
    crossing: [usize; 2],
    obstacle: &Obstacle,
    apex: f64,
    pitch: (f64, f64),
    wp: &WalkParams,
    sp: &StepOverParams,
    ground_z: f64,
) -> Result<Vec<(usize, CrossingSwing)>, StepOverError> {
    crossing
        .iter()
        .map(|&i| {
            let s = &r.timeline.steps()[i];
            CrossingSwing::plan(
                s.from,
                s.pose,
                ground_z,
                obstacle,
                apex,
                wp.sole_length,
                wp.sole_width,
                sp.swing_horizontal_start,
                sp.swing_horizontal_end,
            )
            .map(|p| {
                // the trailing foot lifts toe down; the leading foot lands heel first
                if i == crossing[0] {
                    (i, p.with_pitch(0.0, pitch.1))
                } else {
                    (i, p.with_pitch(pitch.0, 0.0))
                }
            })
        })
        .collect()
}

/// How far a failing candidate got (for choosing the limiting constraint to report):
/// later failures are "further"; collisions and reach failures rank by time.
fn progress(e: &StepOverError) -> f64 {
    e.time().unwrap_or(f64::NEG_INFINITY)
}

/// Plan a step-over of `obstacle` by `model` standing at `q0`: search the candidates (see
/// the module doc), realise the first feasible one with both preview stages and verify it.
/// When every candidate's final motion asks a swing-leg joint for more torque than
/// [`StepOverParams::max_swing_torque_ratio`] times its effort limit, the search is run
/// again with the longer crossing single supports of
/// [`StepOverParams::retime_single_supports`], in order.
/// Nothing moves when it fails: the error names the limiting constraint (for the torque,
/// the joint, its torque and its limit at the longest single support tried).
pub fn plan_step_over(
    model: &model::Model,
    walk: &WalkParams,
    sp: &StepOverParams,
    q0: &DVector<f64>,
    obstacle: &Obstacle,
) -> Result<StepOver, StepOverError> {
    obstacle.validate()?;
    sp.validate()?;
    let mut timed = sp.clone();
    let mut candidates = 0;
    let longer = sp
        .retime_single_supports
        .iter()
        .copied()
        .filter(|t| *t > sp.crossing_single_support);
    let mut last_err = None;
    for t in std::iter::once(sp.crossing_single_support).chain(longer) {
        timed.crossing_single_support = t;
        let mut torque = None;
        match plan_step_over_timed(model, walk, &timed, q0, obstacle, &mut torque) {
            Ok(mut s) => {
                s.plan.candidates += candidates;
                return Ok(s);
            }
            Err(StepOverError::Infeasible {
                candidates: n,
                limiting,
            }) => {
                candidates += n;
                // A candidate that passed everything but the torque check: a slower swing
                // may fit; that torque is then what refuses the obstacle.
                let retime = torque.is_some();
                last_err = Some(StepOverError::Infeasible {
                    candidates,
                    limiting: torque.map(Box::new).unwrap_or(limiting),
                });
                if !retime {
                    break;
                }
            }
            Err(e) => return Err(e),
        }
    }
    Err(last_err.unwrap_or(StepOverError::Unsupported("no timing tried".into())))
}

/// [`plan_step_over`] at the single support `sp.crossing_single_support` only.
fn plan_step_over_timed(
    model: &model::Model,
    walk: &WalkParams,
    sp: &StepOverParams,
    q0: &DVector<f64>,
    obstacle: &Obstacle,
    torque_failure: &mut Option<StepOverError>,
) -> Result<StepOver, StepOverError> {
    let wp = walk_params_for(walk, sp);
    let mut rl = Realiser::new(model, &wp, q0)?;
    let col = LegCollision::new(
        model,
        &[crate::wholebody::RIGHT_LEG.0, crate::wholebody::LEFT_LEG.0],
    )?;
    let e = obstacle.enlarged();
    let base_length = wp.sole_length + e.width + 2.0 * sp.approach_gap;
    if base_length > sp.max_step_length {
        return Err(StepOverError::StepTooLong {
            required: base_length,
            max: sp.max_step_length,
        });
    }
    let dt = wp.dt;
    let checks = Checks {
        obstacle: Some((obstacle, &col, sp.min_clearance)),
        min_knee: Some(sp.min_knee),
    };
    let mut candidates = 0usize;
    let mut limiting: Option<StepOverError> = None;
    let note = |err: StepOverError, limiting: &mut Option<StepOverError>| {
        let better = match limiting {
            None => true,
            Some(l) => progress(&err) >= progress(l),
        };
        if better {
            *limiting = Some(err);
        }
    };
    for &extra in &sp.extra_lengths {
        let length = base_length + extra;
        if length > sp.max_step_length {
            note(
                StepOverError::StepTooLong {
                    required: length,
                    max: sp.max_step_length,
                },
                &mut limiting,
            );
            continue;
        }
        let (plan, crossing) =
            crossing_footsteps(obstacle, sp, wp.sole_length, rl.initial_feet(), length)?;
        let r = match rl.reference(&plan) {
            Ok(r) => r,
            Err(err) => {
                note(err, &mut limiting);
                continue;
            }
        };
        // ticks to check, the crossing first
        let (a0, a1) = (r.swing_ticks[crossing[0]], r.swing_ticks[crossing[1]]);
        let cross: Vec<usize> = (a0.0..a1.0 + a1.1).step_by(sp.search_stride).collect();
        let try_candidate = |lowering: f64,
                             apex: f64,
                             pitch: (f64, f64),
                             rl: &mut Realiser|
         -> Result<StepOverPlan, StepOverError> {
            let height = crossing_height(&r, crossing, rl.zc, lowering, sp, dt)?;
            let swings =
                crossing_swings(&r, crossing, obstacle, apex, pitch, &wp, sp, rl.ground_z)?;
            let t0 = height.transitions.first().map(|t| t.t0).unwrap_or(0.0);
            let t3 = height.transitions.last().map(|t| t.t1).unwrap_or(0.0);
            let (k0, k3) = (
                ((t0 / dt) as usize),
                ((t3 / dt).ceil() as usize).min(r.len()),
            );
            let rest = (k0..k3)
                .step_by(sp.search_stride)
                .filter(|k| *k < a0.0 || *k >= a1.0 + a1.1);
            let mut ticks = cross.iter().copied().chain(rest);
            rl.check_ticks(&r, &mut ticks, &height, &swings, &checks)?;
            Ok(StepOverPlan {
                obstacle: *obstacle,
                plan: plan.clone(),
                crossing,
                crossing_times: [
                    (r.swing_start(crossing[0], dt), r.swing_end(crossing[0], dt)),
                    (r.swing_start(crossing[1], dt), r.swing_end(crossing[1], dt)),
                ],
                step_length: length,
                lowering,
                apex,
                pitch,
                height,
                swings,
                candidates: 0,
                single_support: sp.crossing_single_support,
            })
        };
        let mut prev_fail: Option<f64> = None;
        for &low in &sp.lowerings {
            let mut found: Option<StepOverPlan> = None;
            'coarse: for &apex in &sp.apexes {
                for &pitch in &sp.pitches {
                    candidates += 1;
                    match try_candidate(low, apex, pitch, &mut rl) {
                        Ok(p) => {
                            found = Some(p);
                            break 'coarse;
                        }
                        Err(err) => note(err, &mut limiting),
                    }
                }
            }
            let Some(mut chosen) = found else {
                prev_fail = Some(low);
                continue;
            };
            // refine the lowering between the last failing coarse value and this one
            if let (Some(lo), true) = (prev_fail, sp.lowering_refine > 0.0) {
                let mut z = lo + sp.lowering_refine;
                'refine: while z < low - 1e-9 {
                    for &apex in &sp.apexes {
                        for &pitch in &sp.pitches {
                            candidates += 1;
                            if let Ok(p) = try_candidate(z, apex, pitch, &mut rl) {
                                chosen = p;
                                break 'refine;
                            }
                        }
                    }
                    z += sp.lowering_refine;
                }
            }
            // realise with both stages and verify the final motion
            let motion = rl.run_streaming(
                &plan,
                &r,
                &chosen.height,
                &chosen.swings,
                &checks,
                Some(&col),
            );
            match motion {
                Ok(motion) => {
                    let (clearance, zmp_margin, e1, e2) = motion_figures(&motion);
                    if zmp_margin < sp.min_zmp_margin {
                        let s = motion
                            .samples
                            .iter()
                            .min_by(|a, b| a.margin.total_cmp(&b.margin))
                            .map(|s| s.t)
                            .unwrap_or(0.0);
                        note(
                            StepOverError::ZmpMargin {
                                margin: zmp_margin,
                                required: sp.min_zmp_margin,
                                t: s,
                            },
                            &mut limiting,
                        );
                        prev_fail = Some(low);
                        continue;
                    }
                    let st = &motion.swing_torque;
                    if st.ratio > sp.max_swing_torque_ratio {
                        let err = || StepOverError::Torque {
                            joint: st.joint.clone(),
                            torque: st.torque,
                            limit: st.limit,
                            ratio: st.ratio,
                            allowed: sp.max_swing_torque_ratio,
                            t: st.t,
                        };
                        // the least excess seen at this timing
                        let better = match torque_failure {
                            Some(StepOverError::Torque { ratio, .. }) => st.ratio < *ratio,
                            _ => true,
                        };
                        if better {
                            *torque_failure = Some(err());
                        }
                        note(err(), &mut limiting);
                        prev_fail = Some(low);
                        continue;
                    }
                    chosen.candidates = candidates;
                    return Ok(StepOver {
                        plan: chosen,
                        motion,
                        clearance,
                        zmp_margin,
                        zmp_error_first: e1,
                        zmp_error: e2,
                    });
                }
                Err(err) => {
                    note(err, &mut limiting);
                    prev_fail = Some(low);
                }
            }
        }
    }
    Err(StepOverError::Infeasible {
        candidates,
        limiting: Box::new(limiting.unwrap_or(StepOverError::Unsupported("no candidate".into()))),
    })
}
