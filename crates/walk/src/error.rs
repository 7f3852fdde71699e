//! The walk crate's error type.

use thiserror::Error;

/// Which feasibility constraint a footstep violates (see [`WalkError::InfeasibleStep`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum StepConstraint {
    /// The step is longer (forward/backward) than [`crate::WalkParams::max_step_forward`] /
    /// [`crate::WalkParams::max_step_backward`].
    ReachForward,
    /// The lateral distance between the feet exceeds [`crate::WalkParams::max_step_width`].
    ReachLateral,
    /// The swing foot would be on the wrong side of the support foot, or closer to its axis
    /// than [`crate::WalkParams::min_step_width`].
    Crossing,
    /// The two sole rectangles overlap (at landing or along the swing path).
    Overlap,
    /// The relative yaw of the two feet exceeds [`crate::WalkParams::max_turn`].
    Turn,
    /// The leg inverse kinematics has no solution, or needs a joint beyond its limits, at a
    /// posture the step passes through.
    Kinematics,
    /// The feet do not alternate (an absolute plan names the same foot twice in a row).
    Alternation,
    /// A per-step timing or height override is out of range.
    Timing,
}

impl std::fmt::Display for StepConstraint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = match self {
            StepConstraint::ReachForward => "forward/backward reach",
            StepConstraint::ReachLateral => "lateral reach",
            StepConstraint::Crossing => "feet crossing",
            StepConstraint::Overlap => "feet overlapping",
            StepConstraint::Turn => "relative yaw (turn) limit",
            StepConstraint::Kinematics => "leg kinematics / joint limits",
            StepConstraint::Alternation => "feet alternation",
            StepConstraint::Timing => "timing / height override",
        };
        f.write_str(s)
    }
}

/// Everything that can go wrong in the walking pattern generator.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum WalkError {
    /// A parameter is out of range.
    #[error("invalid walk parameter `{name}` = {value}: {message}")]
    Param {
        /// The parameter (field of [`crate::WalkParams`]).
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is wrong with it.
        message: String,
    },
    /// A footstep cannot be realised; nothing has moved.
    #[error("footstep {step} rejected ({constraint}): {detail}")]
    InfeasibleStep {
        /// Index of the offending step in the plan (0 = first step).
        step: usize,
        /// The constraint that failed.
        constraint: StepConstraint,
        /// Numbers behind the verdict.
        detail: String,
    },
    /// A footstep file could not be read or parsed.
    #[error("footstep file {path}: {message}")]
    PlanFile {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// The Riccati equation could not be solved to the required accuracy.
    #[error("discrete algebraic Riccati equation did not converge: {0}")]
    Riccati(String),
    /// Steps were appended too late: the preview window has already passed the end of the
    /// current plan (or the walk has been stopped).
    #[error("cannot append steps: {0}")]
    TooLate(String),
    /// More steps than the preallocated capacity.
    #[error("step capacity {capacity} exceeded ({requested} steps requested)")]
    Capacity {
        /// Preallocated capacity (steps).
        capacity: usize,
        /// Steps that would be needed.
        requested: usize,
    },
    /// The robot model lacks something the generator needs (frame, joint, posture).
    #[error("model: {0}")]
    Model(#[from] model::ModelError),
    /// The whole-body realisation failed at a tick (the leg IK had no solution).
    #[error("whole-body realisation failed at tick {tick} (t = {time:.3} s): {source}")]
    Realisation {
        /// Tick index of the timeline.
        tick: usize,
        /// Its time (s).
        time: f64,
        /// The IK error.
        source: model::ModelError,
    },
    /// The multi-body ZMP is undefined (no vertical ground reaction) at a tick.
    #[error("multi-body ZMP undefined at tick {0}")]
    ZmpUndefined(usize),
}
