//! The high-level controllers of the ball grasp (Stasse et al. 2008, sec. 7): gaze, neck
//! limits, approach, closing, success check and retry, as one data-driven state machine
//! over tasks of a [`Stack`].
//!
//! ## Tasks (added once by [`GraspController::new`], switched at run time)
//! | task | feature | reference |
//! |---|---|---|
//! | `gaze` | [`FeatureKind::VisualPoint`] of the ball in the left camera, target the image centre, moving the head joints (the chest too with `neck.gaze_moves_chest`) | `-lambda e + ff`, `ff = -(ds/dp) p'_ball` (the ball's own motion in the image) |
//! | `chest` | posture of the chest yaw and pitch | target `q_chest + ratio (q_head - clamp(q_head, band))`: the chest takes over the head's deflection beyond the band |
//! | `finger` | posture of the gripper joint | target ramped at `finger_speed` to open or closed |
//! | `gripper position` | [`FeatureKind::Position`] of the grasp frame | target the predicted ball (minus the grasp offset), first `standoff` back along the approach axis (the pre-grasp), `ff` its velocity |
//! | `gripper orientation` | [`FeatureKind::Orientation`] of the grasp frame | fixed in the waist frame |
//!
//! Priorities and gains are parameters ([`GraspParams`], TOML); the defaults put them
//! below the walk ([`crate::WalkingStack::WALK_PRIORITY`] = 2) and above the upper-body
//! posture (10): chest and finger 3, gaze 4, gripper position 5, orientation 6. Every
//! insertion and removal goes through [`Stack::insert`] / [`Stack::remove`], so it is
//! smooth (Mansard-Chaumette).
//!
//! ## Phases ([`GraspPhase`])
//! ```text
//! Searching --ball--> Tracking --in reach--> Approaching --near for dwell--> Closing
//!     ^                  ^  ^                     |                          |     |
//!     +----no ball-------+  +----out of reach-----+      success (torque,    |     | failure
//!                        |                                contact, blocked) v     v
//!                        +------- after retreat_time (attempts left) --- Retreating
//!                                                                      Holding   Failed
//! ```
//! *In reach*: at some time within the next `lead_time` seconds the predicted ball is
//! within `reach_radius` of the shoulder moved by the walk's velocity (the ball comes
//! near the walking path), so the approach starts before the ball is within reach; until
//! it is, the gripper's target waits on the line from the shoulder to the ball,
//! `max_extension` from the shoulder. *Out of reach*: the ball beyond `leave_radius` (or
//! lost) for `leave_after` seconds. *Success* after `check_after` seconds of closing
//! (with `close.wait_for_finger`, once the finger has stopped too):
//! the finger's measured joint torque is at least `torque_min`, the gripper touches
//! something, and the finger stopped more than `blocked_margin` short of its closed angle
//! (something is between the fingers); otherwise the cause is reported
//! ([`GraspFailure`]), the finger opens, the gripper tasks are removed and, after
//! `retreat_time`, the approach starts again, up to `max_attempts`. With
//! `close.miss_angle` a finger closing past that angle is `Missed` at once (nothing
//! between the jaws stopped it); with `close.retry_in_place` a failed attempt keeps the
//! gripper tasks in, backs the pre-grasp point off to `retry_standoff` while the finger
//! opens and moves in again (`Retreating -> Approaching`), so that a retry fits in the
//! seconds the walk leaves within reach. While holding, the
//! gripper target is fixed in the waist frame (the ball is carried along the walk) and a
//! lost contact for `check_after` is a drop.
//!
//! [`GraspController::tick`] never allocates.

use model::{Data, FrameIndex, Model, Se3, forward_kinematics, frame_placement};
use nalgebra::{DVector, Matrix2x3, Matrix3, Rotation3, Vector3};
use serde::Deserialize;

use crate::error::SotError;
use crate::feature::{BODY_TO_OPTICAL, Feature, FeatureKind};
use crate::lie::log3;
use crate::perception::BallEstimate;
use crate::stack::{Stack, TaskId};
use crate::task::{Gain, Task};

/// Peak acceleration of a minimum-jerk profile over unit distance and unit time
/// (`10 sqrt(3) / 3`).
const MIN_JERK_PEAK: f64 = 5.773_502_691_896_258;

/// Fraction of the finger joint's acceleration limit that its target's profile may use.
pub const FINGER_HEADROOM: f64 = 0.5;

/// Time step of the reach test's scan of its horizon (s).
pub const REACH_SAMPLE: f64 = 0.05;

/// Priorities of the grasp's tasks (smaller = more important).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Priorities {
    /// Chest task. Default 3.
    pub chest: i32,
    /// Finger task. Default 3.
    pub finger: i32,
    /// Gaze. Default 4.
    pub gaze: i32,
    /// Gripper position. Default 5.
    pub gripper_position: i32,
    /// Gripper orientation. Default 6.
    pub gripper_orientation: i32,
}

impl Default for Priorities {
    fn default() -> Self {
        Self {
            chest: 3,
            finger: 3,
            gaze: 4,
            gripper_position: 5,
            gripper_orientation: 6,
        }
    }
}

/// Gains of the grasp's tasks (1/s).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Gains {
    /// Gaze. Default 4.
    pub gaze: f64,
    /// Chest. Default 2.
    pub chest: f64,
    /// Finger. Default 20.
    pub finger: f64,
    /// Gripper position. Default 2.
    pub gripper_position: f64,
    /// Gripper orientation. Default 1.
    pub gripper_orientation: f64,
    /// Largest angular rate of the gaze's reference (rad/s): a far-off ball is brought to
    /// the image centre at this rate. Default 0.5.
    pub gaze_max_rate: f64,
    /// Largest speed of the gripper position's reference (m/s) on top of the ball's own
    /// velocity. Default 0.25.
    pub gripper_max_speed: f64,
    /// Largest acceleration of the gripper position's reference (m/s^2): the reference
    /// follows the approach's goal as a critically damped second-order system whose
    /// acceleration is clamped to this, so the arm is never asked for more than its
    /// drives give (HRP-2's arm joints: about 1.4 rad/s^2, 0.7 m/s^2 at the hand).
    /// Default 0.5.
    pub gripper_max_acceleration: f64,
    /// Natural frequency of that second-order reference (rad/s). Default 3.
    pub gripper_reference_rate: f64,
    /// Largest distance (m) by which the gripper position's reference leads the grasp
    /// point (anti-windup). Default 0.03.
    pub gripper_max_lead: f64,
    /// Largest angular acceleration of the gripper orientation's reference (rad/s^2):
    /// from the hand's orientation when the approach starts, the reference turns to the
    /// approach orientation along the geodesic with a minimum-jerk profile whose
    /// duration keeps its peak acceleration (`5.77 angle / T^2`) at this (at least
    /// 0.5 s), with its angular velocity as feed-forward. Default 2.
    pub gripper_max_angular_acceleration: f64,
    /// Damping of the gaze's and the gripper tasks' least squares (the reaching arm and
    /// the gaze pass near singularities; the walk's tasks above stay undamped). Default
    /// 0.05.
    pub damping: f64,
    /// Fraction of each grasp joint's torque-limited acceleration allowed, `effort /
    /// armature` (the arm, chest, head and finger joints; joints without armature are
    /// not bounded), so that the command stays within what the drives can follow (a
    /// simulated or real robot; a kinematic one needs none). Default `None`: no bound.
    pub acceleration_scale: Option<f64>,
    /// Largest acceleration of those joints (rad/s^2), on top of `acceleration_scale`'s
    /// bound: a light joint (HRP-2's head: 1.1 kg m^2 of armature) could otherwise change
    /// its velocity by over 0.4 rad/s in one tick when its braking before a position limit
    /// or a switch's blend asks for it, more than the walk itself ever does. Default
    /// `None`: no bound.
    pub max_acceleration: Option<f64>,
}

impl Default for Gains {
    fn default() -> Self {
        Self {
            gaze: 4.0,
            chest: 2.0,
            finger: 20.0,
            gripper_position: 2.0,
            gripper_orientation: 1.0,
            gaze_max_rate: 0.5,
            gripper_max_speed: 0.25,
            gripper_max_acceleration: 0.5,
            gripper_reference_rate: 3.0,
            gripper_max_angular_acceleration: 2.0,
            gripper_max_lead: 0.03,
            damping: 0.05,
            acceleration_scale: None,
            max_acceleration: None,
        }
    }
}

/// The neck-limit controller.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NeckParams {
    /// The chest task is inserted when a head joint's deflection from the middle of its
    /// range exceeds this fraction of the half range. Default 0.8.
    pub enter: f64,
    /// It is removed when both are back below this fraction (hysteresis). Default 0.6.
    pub leave: f64,
    /// Chest angle per radian of head deflection beyond `leave`. Default 1.
    pub chest_ratio: f64,
    /// Whether the gaze may move the chest joints too. Default `false`: the gaze turns the
    /// head and the chest is this controller's (the paper's division of the work), so a
    /// gaze never swings the shoulder, and the reaching hand with it (HRP-2's chest turned
    /// by the gaze at 0.67 rad/s moved the hand by 0.3 m/s during a closing, more than the
    /// arm's drives could make up for).
    pub gaze_moves_chest: bool,
}

impl Default for NeckParams {
    fn default() -> Self {
        Self {
            enter: 0.8,
            leave: 0.6,
            chest_ratio: 1.0,
            gaze_moves_chest: false,
        }
    }
}

/// The approach.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ApproachParams {
    /// The ball is in reach within this distance of the shoulder (m). Default 0.6.
    pub reach_radius: f64,
    /// The approach is abandoned beyond this distance (m). Default 0.7.
    pub leave_radius: f64,
    /// ... once the ball has been beyond `leave_radius` (or lost) this long (s), so that
    /// a missed frame or a ball back and forth across the radius does not switch the
    /// gripper tasks out and in again. Default 0.3.
    pub leave_after: f64,
    /// Horizon of the reach test along the ball's and the walk's motion (s): the ball is
    /// in reach when, at some time within it (sampled every [`REACH_SAMPLE`] s), the
    /// predicted ball is within `reach_radius` of the shoulder carried by the walk, so
    /// the approach starts before the walk brings the ball within reach. Default 1.5.
    pub lead_time: f64,
    /// The gripper's target is kept within this distance of the shoulder (m): a ball
    /// farther away is approached along the line from the shoulder, the hand waiting at
    /// the edge of the workspace while the walk brings the ball closer. Default 0.6.
    pub max_extension: f64,
    /// Where the ball's centre is held, in the grasp frame (m). Default zero.
    pub grasp_offset: [f64; 3],
    /// Orientation of the grasp frame in the waist frame (roll, pitch, yaw; rad); `None`
    /// keeps the one it has when the approach starts.
    pub orientation_rpy: Option<[f64; 3]>,
    /// The pre-grasp: the gripper is first sent this far (m) back from its grasp target
    /// along `approach_axis`, then moves in along the axis once it is there, so that the
    /// hand does not push the ball on its way (the ball enters between the open jaws).
    /// Default 0: straight to the grasp target.
    pub standoff: f64,
    /// Direction of the final approach in the grasp frame (normalised on use). Default
    /// `[0, 0, -1]` (HRP-2's hand points along its grasp frame's -z).
    pub approach_axis: [f64; 3],
    /// A ball estimate whose position standard deviation (the root of the covariance's
    /// trace) exceeds this (m) counts as lost. Default 0.1.
    pub max_ball_sigma: f64,
    /// The final approach moves in while the grasp frame is within this distance of
    /// its pre-grasp point (m). Default 0.02.
    pub align_tolerance: f64,
    /// Speed of the final approach's pre-grasp point along the axis, relative to the
    /// ball (m/s). Default 0.1.
    pub final_speed: f64,
}

impl Default for ApproachParams {
    fn default() -> Self {
        Self {
            reach_radius: 0.6,
            leave_radius: 0.7,
            leave_after: 0.3,
            lead_time: 1.5,
            max_extension: 0.6,
            grasp_offset: [0.0; 3],
            orientation_rpy: None,
            standoff: 0.0,
            approach_axis: [0.0, 0.0, -1.0],
            max_ball_sigma: 0.1,
            align_tolerance: 0.02,
            final_speed: 0.1,
        }
    }
}

/// Closing, the success check and the retry.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CloseParams {
    /// Closing starts when the grasp frame is this close to its target (m). Default
    /// 0.015.
    pub distance: f64,
    /// ... for this long (s). Default 0.1.
    pub dwell: f64,
    /// Closing starts at once when the gripper touches something while its grasp frame
    /// is within this distance of its target (m): the ball is already between the jaws
    /// (or resting on the lower one), and waiting would let it roll or be pushed out.
    /// Default 0.03.
    pub contact_distance: f64,
    /// Open finger angle (rad). Default -0.2.
    pub finger_open: f64,
    /// Closed finger angle (rad). Default 1.0.
    pub finger_closed: f64,
    /// Speed of the finger's target (rad/s). Default 2.
    pub finger_speed: f64,
    /// Acceleration of the finger's target (rad/s^2): its speed ramps up and down, so the
    /// finger's joint velocity changes by at most `finger_acceleration dt` per tick;
    /// capped at [`FINGER_HEADROOM`] times the stack's acceleration limit of the finger
    /// joint. Default 8.
    pub finger_acceleration: f64,
    /// Finger angle (rad) from which a closing finger moves at `touch_speed` at most: the
    /// angle just before the finger meets a ball between the jaws. The finger's drive
    /// reflects a large armature (HRP-2's gripper: 4 kg m^2, over a tonne at the finger's
    /// face), so a finger arriving fast crushes a light ball through the soft contacts
    /// however compliant its servo; the target decelerates to `touch_speed` on the way.
    /// `None` (default): at `finger_speed` up to closed.
    pub touch_angle: Option<f64>,
    /// Speed of the finger's target past `touch_angle` while closing or holding (rad/s).
    /// Default 0.2.
    pub touch_speed: f64,
    /// The grasp is judged this long after closing starts (s), or later, once the finger
    /// has stopped, when `wait_for_finger` is set. Default 0.8.
    pub check_after: f64,
    /// Whether the verdict waits, past `check_after`, until the finger has stopped
    /// (slower than `held_speed`) or closed, or `check_timeout` has passed: a finger
    /// still closing at `touch_speed` with no contact yet may yet meet the ball, and
    /// declaring `NoContact` then opens it on a ball still between the jaws. Default
    /// `false`: judged at `check_after`.
    pub wait_for_finger: bool,
    /// Longest time from the closing's start to the verdict when waiting for the finger
    /// (s). Default 4.
    pub check_timeout: f64,
    /// Smallest finger joint torque of a grasp (N m, magnitude). Default 0.3.
    pub torque_min: f64,
    /// The finger must stop at least this short of closed (rad). Default 0.05.
    pub blocked_margin: f64,
    /// The grasp is judged held before `check_after` once the finger, in contact and
    /// with the torque, has stopped (slower than `held_speed`) this far behind its
    /// target (rad: something stops it). Default 0.15.
    pub held_lag: f64,
    /// Speed below which the finger counts as stopped (rad/s). Default 0.05.
    pub held_speed: f64,
    /// Once held, the finger's target is this far (rad) past the angle where the ball
    /// stopped it, so that the grip is the finger servo's stiffness times it rather than
    /// the drive's full torque (with HRP-2's 16 N m a 30 g ball is crushed by over 200 N
    /// and squirts out of the soft contacts). `None`: fully closed. Default `None`.
    pub hold_squeeze: Option<f64>,
    /// Finger angle (rad) past which nothing lies between the jaws: a ball between
    /// them would have stopped the finger before it, so the attempt is judged `Missed`
    /// at once instead of once the finger has closed (at `touch_speed` that takes
    /// seconds the walk does not leave for a retry). For HRP-2's hand and the paper's
    /// 3 cm ball the finger meets any ball between the jaws by 0.26 rad. `None`
    /// (default): judged when the finger has closed.
    pub miss_angle: Option<f64>,
    /// Time with the finger open and the gripper tasks out before a retry (s). Default 1.
    /// With `retry_in_place`, the least time before the approach moves in again.
    pub retreat_time: f64,
    /// Whether a failed attempt keeps the gripper tasks in (no switch): the pre-grasp
    /// point backs off to `retry_standoff` along the approach axis, the finger opens, and
    /// the final approach moves in again once the finger is back within
    /// `retry_open_margin` of open and `retreat_time` has passed. Default `false`: the
    /// tasks are removed and the approach starts anew from `Searching`.
    pub retry_in_place: bool,
    /// The pre-grasp distance of a retry in place (m). Default 0.04.
    pub retry_standoff: f64,
    /// How far (rad) from open the finger may be when a retry in place moves in again.
    /// Default 0.05.
    pub retry_open_margin: f64,
    /// Attempts before giving up. Default 3.
    pub max_attempts: u32,
}

impl Default for CloseParams {
    fn default() -> Self {
        Self {
            distance: 0.015,
            dwell: 0.1,
            contact_distance: 0.03,
            finger_open: -0.2,
            finger_closed: 1.0,
            finger_speed: 2.0,
            finger_acceleration: 8.0,
            touch_angle: None,
            touch_speed: 0.2,
            check_after: 0.8,
            wait_for_finger: false,
            check_timeout: 4.0,
            torque_min: 0.3,
            blocked_margin: 0.05,
            held_lag: 0.15,
            held_speed: 0.05,
            hold_squeeze: None,
            miss_angle: None,
            retreat_time: 1.0,
            retry_in_place: false,
            retry_standoff: 0.04,
            retry_open_margin: 0.05,
            max_attempts: 3,
        }
    }
}

/// Parameters of the grasp controllers (a TOML table; every key has a default).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraspParams {
    /// Camera frame of the gaze. Default `camera_left`.
    pub camera: String,
    /// Grasp frame. Default `r_gripper`.
    pub gripper_frame: String,
    /// Gripper joint. Default `RARM_JOINT6`.
    pub finger_joint: String,
    /// Frame of the shoulder (reach test). Default `RARM_LINK0`.
    pub shoulder_frame: String,
    /// Head yaw and pitch joints. Default `HEAD_JOINT0`, `HEAD_JOINT1`.
    pub head_joints: [String; 2],
    /// Chest yaw and pitch joints. Default `CHEST_JOINT0`, `CHEST_JOINT1`.
    pub chest_joints: [String; 2],
    /// Task priorities.
    pub priorities: Priorities,
    /// Task gains.
    pub gains: Gains,
    /// Neck-limit controller.
    pub neck: NeckParams,
    /// Approach.
    pub approach: ApproachParams,
    /// Closing and retry.
    pub close: CloseParams,
}

impl Default for GraspParams {
    fn default() -> Self {
        Self {
            camera: "camera_left".into(),
            gripper_frame: "r_gripper".into(),
            finger_joint: "RARM_JOINT6".into(),
            shoulder_frame: "RARM_LINK0".into(),
            head_joints: ["HEAD_JOINT0".into(), "HEAD_JOINT1".into()],
            chest_joints: ["CHEST_JOINT0".into(), "CHEST_JOINT1".into()],
            priorities: Priorities::default(),
            gains: Gains::default(),
            neck: NeckParams::default(),
            approach: ApproachParams::default(),
            close: CloseParams::default(),
        }
    }
}

impl GraspParams {
    /// Parse from TOML text (missing keys take their defaults; unknown keys are errors)
    /// and validate.
    ///
    /// # Errors
    /// [`SotError::Parameters`] naming the key, or a value out of range.
    pub fn from_toml_str(text: &str) -> Result<Self, SotError> {
        let p: Self = toml::from_str(text).map_err(|e| SotError::Parameters(e.to_string()))?;
        p.validate()?;
        Ok(p)
    }

    /// Check the values.
    ///
    /// # Errors
    /// [`SotError::BadParameter`] naming the first value out of range.
    pub fn validate(&self) -> Result<(), SotError> {
        let positive: [(&'static str, f64); 32] = [
            ("close.touch_speed", self.close.touch_speed),
            ("close.held_speed", self.close.held_speed),
            ("close.held_lag", self.close.held_lag),
            ("approach.align_tolerance", self.approach.align_tolerance),
            ("approach.final_speed", self.approach.final_speed),
            (
                "gains.acceleration_scale",
                self.gains.acceleration_scale.unwrap_or(1.0),
            ),
            (
                "gains.max_acceleration",
                self.gains.max_acceleration.unwrap_or(1.0),
            ),
            ("close.finger_acceleration", self.close.finger_acceleration),
            ("approach.max_extension", self.approach.max_extension),
            ("gains.gaze_max_rate", self.gains.gaze_max_rate),
            ("gains.gripper_max_speed", self.gains.gripper_max_speed),
            (
                "gains.gripper_max_acceleration",
                self.gains.gripper_max_acceleration,
            ),
            (
                "gains.gripper_reference_rate",
                self.gains.gripper_reference_rate,
            ),
            (
                "gains.gripper_max_angular_acceleration",
                self.gains.gripper_max_angular_acceleration,
            ),
            ("gains.gripper_max_lead", self.gains.gripper_max_lead),
            ("gains.gaze", self.gains.gaze),
            ("gains.chest", self.gains.chest),
            ("gains.finger", self.gains.finger),
            ("gains.gripper_position", self.gains.gripper_position),
            ("gains.gripper_orientation", self.gains.gripper_orientation),
            ("neck.enter", self.neck.enter),
            ("neck.leave", self.neck.leave),
            ("approach.reach_radius", self.approach.reach_radius),
            ("approach.leave_radius", self.approach.leave_radius),
            ("approach.max_ball_sigma", self.approach.max_ball_sigma),
            ("close.distance", self.close.distance),
            ("close.contact_distance", self.close.contact_distance),
            ("close.finger_speed", self.close.finger_speed),
            ("close.check_after", self.close.check_after),
            ("close.check_timeout", self.close.check_timeout),
            ("close.torque_min", self.close.torque_min),
            ("close.retreat_time", self.close.retreat_time),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(SotError::BadParameter {
                    name,
                    value,
                    expected: "finite and > 0",
                });
            }
        }
        let non_negative: [(&'static str, f64); 9] = [
            ("approach.standoff", self.approach.standoff),
            ("approach.leave_after", self.approach.leave_after),
            ("gains.damping", self.gains.damping),
            ("neck.chest_ratio", self.neck.chest_ratio),
            ("approach.lead_time", self.approach.lead_time),
            ("close.dwell", self.close.dwell),
            ("close.blocked_margin", self.close.blocked_margin),
            ("close.retry_standoff", self.close.retry_standoff),
            ("close.retry_open_margin", self.close.retry_open_margin),
        ];
        for (name, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(SotError::BadParameter {
                    name,
                    value,
                    expected: "finite and >= 0",
                });
            }
        }
        if self.neck.leave >= self.neck.enter || self.neck.enter >= 1.0 {
            return Err(SotError::BadParameter {
                name: "neck.leave",
                value: self.neck.leave,
                expected: "0 < leave < enter < 1",
            });
        }
        if self.approach.leave_radius < self.approach.reach_radius {
            return Err(SotError::BadParameter {
                name: "approach.leave_radius",
                value: self.approach.leave_radius,
                expected: ">= approach.reach_radius",
            });
        }
        if self.close.finger_closed.is_nan() || self.close.finger_closed <= self.close.finger_open {
            return Err(SotError::BadParameter {
                name: "close.finger_closed",
                value: self.close.finger_closed,
                expected: "> close.finger_open",
            });
        }
        crate::error::check_finite("approach.grasp_offset", &self.approach.grasp_offset)?;
        crate::error::check_finite("approach.approach_axis", &self.approach.approach_axis)?;
        let axis_norm = Vector3::from(self.approach.approach_axis).norm();
        if axis_norm < 1e-9 {
            return Err(SotError::BadParameter {
                name: "approach.approach_axis",
                value: axis_norm,
                expected: "a non-zero vector",
            });
        }
        if let Some(a) = self.close.touch_angle {
            let (lo, hi) = (
                self.close.finger_open.min(self.close.finger_closed),
                self.close.finger_open.max(self.close.finger_closed),
            );
            if !(a.is_finite() && (lo..=hi).contains(&a)) {
                return Err(SotError::BadParameter {
                    name: "close.touch_angle",
                    value: a,
                    expected: "finite, between close.finger_open and close.finger_closed",
                });
            }
        }
        if let Some(a) = self.close.miss_angle {
            let (lo, hi) = (self.close.finger_open, self.close.finger_closed);
            if !(a.is_finite() && a > lo && a <= hi) {
                return Err(SotError::BadParameter {
                    name: "close.miss_angle",
                    value: a,
                    expected: "finite, above close.finger_open and at most close.finger_closed",
                });
            }
        }
        if let Some(rpy) = &self.approach.orientation_rpy {
            crate::error::check_finite("approach.orientation_rpy", rpy)?;
        }
        if self.close.max_attempts == 0 {
            return Err(SotError::BadParameter {
                name: "close.max_attempts",
                value: 0.0,
                expected: ">= 1",
            });
        }
        Ok(())
    }
}

/// The phase of the grasp.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum GraspPhase {
    /// No ball estimate: no gaze.
    Searching,
    /// Gaze on the ball, out of reach.
    Tracking,
    /// Gripper tasks in, moving to the ball.
    Approaching,
    /// Closing the finger.
    Closing,
    /// The ball is held.
    Holding,
    /// A failed attempt: finger open, gripper tasks out, waiting to retry.
    Retreating,
    /// Every attempt failed.
    Failed,
}

/// Why an attempt failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GraspFailure {
    /// The finger closed fully: nothing between the fingers.
    Missed,
    /// The finger stopped but its torque stayed below `torque_min`.
    NoTorque,
    /// The gripper touches nothing.
    NoContact,
    /// The ball was lost after it was held.
    Dropped,
}

/// Measurements and references for one tick.
#[derive(Clone, Copy, Debug)]
pub struct GraspInput<'a> {
    /// Control time (s).
    pub time: f64,
    /// Control period (s).
    pub dt: f64,
    /// The configuration the stack is solved at (the command).
    pub q: &'a DVector<f64>,
    /// The ball predicted to `time`, if it is tracked.
    pub ball: Option<BallEstimate>,
    /// Velocity of the walk (e.g. the generator's CoM velocity), world (m/s).
    pub walk_velocity: Vector3<f64>,
    /// Measured gripper joint angle (rad).
    pub finger_angle: f64,
    /// Measured gripper joint torque (N m).
    pub finger_torque: f64,
    /// Whether the gripper touches something (contact or wrist force sensing).
    pub gripper_contact: bool,
    /// The measured grasp point (m), in the frame of `q` and the ball (a robot whose
    /// joints lag their commands: the closing is judged where the hand is, the targets
    /// are set on the command). `None`: the command's.
    pub gripper_measured: Option<Vector3<f64>>,
}

/// What a tick did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraspStatus {
    /// Phase after the tick.
    pub phase: GraspPhase,
    /// Whether the phase changed at this tick.
    pub changed: bool,
    /// Attempts that failed so far.
    pub failed_attempts: u32,
    /// The cause of the last failure.
    pub last_failure: Option<GraspFailure>,
    /// Whether the chest task is in.
    pub chest_active: bool,
    /// Distance from the grasp point to its target, when approaching or closing (m).
    pub gripper_error: Option<f64>,
}

/// The grasp controllers (see the module doc).
#[derive(Clone, Debug)]
pub struct GraspController {
    params: GraspParams,
    data: Data,
    camera: FrameIndex,
    gripper: FrameIndex,
    shoulder: FrameIndex,
    finger_q: usize,
    head: [(usize, f64, f64); 2],
    chest_q: [usize; 2],
    gaze: TaskId,
    chest: TaskId,
    finger: TaskId,
    position: TaskId,
    orientation: TaskId,
    phase: GraspPhase,
    since: f64,
    near_since: Option<f64>,
    lost_since: Option<f64>,
    standoff: f64,
    /// The gripper position's reference and its velocity while approaching.
    reference: Option<(Vector3<f64>, Vector3<f64>)>,
    /// Where the gripper stays while closing, from the first touch (world).
    closing_still: Option<Vector3<f64>>,
    /// The orientation's turn: start (waist frame), rotation vector to the goal (in the
    /// start frame), start time and duration.
    turn: Option<(Matrix3<f64>, Vector3<f64>, f64, f64)>,
    finger_prev: Option<f64>,
    finger_target: f64,
    finger_rate: f64,
    hold_in_waist: Vector3<f64>,
    /// The finger's angle when the grasp was judged held.
    hold_angle: f64,
    orientation_in_waist: Matrix3<f64>,
    failed: u32,
    last_failure: Option<GraspFailure>,
    chest_active: bool,
    /// Retreating with the gripper tasks kept in (`close.retry_in_place`).
    retrying: bool,
}

fn joint_q(model: &Model, name: &str) -> Result<usize, SotError> {
    model
        .joint_id(name)
        .filter(|&j| {
            matches!(
                model.kinds[j],
                model::JointKind::Revolute { .. } | model::JointKind::Prismatic { .. }
            )
        })
        .map(|j| model.idx_q[j])
        .ok_or_else(|| SotError::UnknownJoint(name.to_string()))
}

fn frame(model: &Model, name: &str) -> Result<FrameIndex, SotError> {
    model
        .frame_id(name)
        .ok_or_else(|| SotError::UnknownFrameName(name.to_string()))
}

impl GraspController {
    /// The controllers, their tasks added to `stack` (the finger task active, holding the
    /// finger open; the others waiting) at the configuration `q0`. Allocates (setup).
    ///
    /// # Errors
    /// Invalid parameters, unknown frames or joints.
    pub fn new(
        model: &Model,
        stack: &mut Stack,
        q0: &DVector<f64>,
        params: GraspParams,
    ) -> Result<Self, SotError> {
        params.validate()?;
        let camera = frame(model, &params.camera)?;
        let gripper = frame(model, &params.gripper_frame)?;
        let shoulder = frame(model, &params.shoulder_frame)?;
        let finger_q = joint_q(model, &params.finger_joint)?;
        // (`joint_q` found it: a revolute or prismatic joint of the model.)
        let finger_v = model.idx_v[model
            .joint_id(&params.finger_joint)
            .ok_or_else(|| SotError::UnknownJoint(params.finger_joint.clone()))?];
        let mut head = [(0, 0.0, 0.0); 2];
        for (h, name) in head.iter_mut().zip(&params.head_joints) {
            let iq = joint_q(model, name)?;
            let (lo, hi) = (
                model.lower_position_limit[iq],
                model.upper_position_limit[iq],
            );
            let (mid, half) = if lo.is_finite() && hi.is_finite() {
                (0.5 * (lo + hi), 0.5 * (hi - lo))
            } else {
                (0.0, f64::INFINITY)
            };
            *h = (iq, mid, half);
        }
        let chest_q = [
            joint_q(model, &params.chest_joints[0])?,
            joint_q(model, &params.chest_joints[1])?,
        ];
        let g = &params.gains;
        let pr = &params.priorities;
        let gaze = stack.add_task(
            Task::new(
                "gaze",
                Feature::visual_point(
                    model,
                    &params.camera,
                    Vector3::new(1.0, 0.0, 0.0),
                    nalgebra::Vector2::zeros(),
                )?,
                Gain::Constant(g.gaze),
            )?,
            pr.gaze,
            false,
        )?;
        let chest_names = [
            params.chest_joints[0].as_str(),
            params.chest_joints[1].as_str(),
        ];
        let chest = stack.add_task(
            Task::new(
                "chest",
                Feature::posture(model, &chest_names, q0)?,
                Gain::Constant(g.chest),
            )?,
            pr.chest,
            false,
        )?;
        let mut q_open = q0.clone();
        q_open[finger_q] = params.close.finger_open;
        let finger = stack.add_task(
            Task::new(
                "finger",
                Feature::posture(model, &[params.finger_joint.as_str()], &q_open)?,
                Gain::Constant(g.finger),
            )?,
            pr.finger,
            true,
        )?;
        let position = stack.add_task(
            Task::new(
                "gripper position",
                Feature::position(model, &params.gripper_frame, Vector3::zeros())?,
                Gain::Constant(g.gripper_position),
            )?,
            pr.gripper_position,
            false,
        )?;
        let orientation = stack.add_task(
            Task::new(
                "gripper orientation",
                Feature::orientation(model, &params.gripper_frame, Matrix3::identity())?,
                Gain::Constant(g.gripper_orientation),
            )?,
            pr.gripper_orientation,
            false,
        )?;
        // The gaze moves the head and chest, the gripper the chest and arm: the joints
        // between the root and their frames.
        let chain = |f: FrameIndex| {
            let mut mask = vec![false; model.nv];
            let mut j = model.frames[f].parent_joint;
            while j != 0 {
                if matches!(
                    model.kinds[j],
                    model::JointKind::Revolute { .. } | model::JointKind::Prismatic { .. }
                ) {
                    mask[model.idx_v[j]] = true;
                }
                j = model.parents[j];
            }
            mask
        };
        let (mut cam_mask, grip_mask) = (chain(camera), chain(gripper));
        if !params.neck.gaze_moves_chest {
            // (`joint_q` found them above.)
            for name in &params.chest_joints {
                if let Some(j) = model.joint_id(name) {
                    cam_mask[model.idx_v[j]] = false;
                }
            }
        }
        if g.acceleration_scale.is_some() || g.max_acceleration.is_some() {
            let mut accel = stack.acceleration_limits().clone();
            for iv in 0..model.nv {
                let ours = cam_mask[iv] || grip_mask[iv] || iv == finger_v;
                if !ours {
                    continue;
                }
                let arm = model.armature.get(iv).copied().unwrap_or(0.0);
                let effort = model.effort_limit[iv];
                if let Some(scale) = g.acceleration_scale
                    && arm > 0.0
                    && effort.is_finite()
                {
                    accel[iv] = accel[iv].min(scale * effort / arm);
                }
                if let Some(max) = g.max_acceleration {
                    accel[iv] = accel[iv].min(max);
                }
            }
            stack.set_acceleration_limits(&accel)?;
        }
        for (id, mask) in [
            (gaze, &cam_mask),
            (position, &grip_mask),
            (orientation, &grip_mask),
        ] {
            let t = stack.task_mut(id)?;
            t.set_damping(Some(g.damping))?;
            t.set_joint_mask(Some(mask))?;
        }
        let finger_target = q0[finger_q];
        // The finger's target asks for at most half the acceleration the stack allows its
        // joint (the rest is the posture task's feedback): else the joint cannot follow the
        // decelerating target, overshoots it and its position limit stops it within a tick.
        let mut params = params;
        let limit = stack.acceleration_limits()[finger_v];
        if limit.is_finite() {
            params.close.finger_acceleration = params
                .close
                .finger_acceleration
                .min(FINGER_HEADROOM * limit);
        }
        Ok(Self {
            data: Data::new(model),
            camera,
            gripper,
            shoulder,
            finger_q,
            head,
            chest_q,
            gaze,
            chest,
            finger,
            position,
            orientation,
            phase: GraspPhase::Searching,
            since: 0.0,
            near_since: None,
            lost_since: None,
            standoff: 0.0,
            reference: None,
            closing_still: None,
            turn: None,
            finger_prev: None,
            finger_target,
            finger_rate: 0.0,
            hold_in_waist: Vector3::zeros(),
            hold_angle: 0.0,
            orientation_in_waist: Matrix3::identity(),
            failed: 0,
            last_failure: None,
            chest_active: false,
            retrying: false,
            params,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &GraspParams {
        &self.params
    }

    /// The phase.
    pub fn phase(&self) -> GraspPhase {
        self.phase
    }

    /// The ids of the tasks: gaze, chest, finger, gripper position, gripper orientation.
    pub fn task_ids(&self) -> [TaskId; 5] {
        [
            self.gaze,
            self.chest,
            self.finger,
            self.position,
            self.orientation,
        ]
    }

    fn enter(&mut self, phase: GraspPhase, time: f64) {
        self.phase = phase;
        self.closing_still = None;
        self.since = time;
        self.near_since = None;
        self.lost_since = None;
    }

    /// The grasp judged held: the gripper stays at `grip_in_waist`, the finger squeezes
    /// past `finger_angle`.
    fn hold(&mut self, grip_in_waist: &Vector3<f64>, finger_angle: f64, time: f64) {
        self.hold_in_waist = *grip_in_waist;
        self.hold_angle = finger_angle;
        self.enter(GraspPhase::Holding, time);
    }

    fn set_gripper_tasks(&mut self, stack: &mut Stack, on: bool) -> Result<(), SotError> {
        self.reference = None;
        self.turn = None;
        for id in [self.position, self.orientation] {
            if on {
                stack.insert(id)?;
            } else {
                stack.remove(id)?;
            }
        }
        Ok(())
    }

    /// One control tick, before [`Stack::tick`] at `input.q`: updates the targets and
    /// feed-forwards, switches tasks, advances the phase. Never allocates.
    ///
    /// # Errors
    /// A wrong-sized `q`, and those of the stack's task access.
    pub fn tick(
        &mut self,
        model: &Model,
        stack: &mut Stack,
        input: &GraspInput<'_>,
    ) -> Result<GraspStatus, SotError> {
        if input.q.len() != model.nq {
            return Err(SotError::SizeMismatch {
                name: "q",
                got: input.q.len(),
                expected: model.nq,
            });
        }
        let q = input.q;
        let t = input.time;
        let before = self.phase;
        forward_kinematics(model, &mut self.data, q);
        let cam = frame_placement(model, &self.data, self.camera);
        let grip = frame_placement(model, &self.data, self.gripper);
        let shoulder = frame_placement(model, &self.data, self.shoulder).trans;
        let waist = if model.has_free_flyer() {
            model::free_flyer_placement(q, 0)
        } else {
            Se3::identity()
        };
        let p = &self.params;
        let gains = p.gains;
        let ball = input.ball.filter(|b| {
            // A ball behind the camera cannot be gazed at; an estimate coasting so long
            // that its position is uncertain beyond `max_ball_sigma` is a lost ball (its
            // predicted motion would lead the gaze and the hand anywhere).
            let var = b.covariance[(0, 0)] + b.covariance[(1, 1)] + b.covariance[(2, 2)];
            (BODY_TO_OPTICAL * cam.act_inv_point(&b.position)).z > 0.1
                && var.sqrt() <= p.approach.max_ball_sigma
        });

        // Gaze.
        match &ball {
            Some(b) => {
                let po = BODY_TO_OPTICAL * cam.act_inv_point(&b.position);
                let (x, y, z) = (po.x / po.z, po.y / po.z, po.z);
                let ds_dp = Matrix2x3::new(1.0 / z, 0.0, -x / z, 0.0, 1.0 / z, -y / z)
                    * BODY_TO_OPTICAL
                    * cam.rot.transpose();
                let mut ff = -(ds_dp * b.velocity);
                // The target moves from the ball's image towards the centre so that the
                // reference rate `gain |s - s*|` stays below `gaze_max_rate (1 + |s|^2)`
                // (the angular rate `gaze_max_rate`: `d tan(a) / da = 1 + tan^2(a)`).
                let sv = nalgebra::Vector2::new(x, y);
                let n2 = sv.norm_squared();
                let scale = (gains.gaze_max_rate * (1.0 + n2) / (gains.gaze * n2.sqrt())).min(1.0);
                // The feed-forward too: the ball's image moves at most at `gaze_max_rate`.
                let ff_max = gains.gaze_max_rate * (1.0 + n2);
                if ff.norm() > ff_max {
                    ff *= ff_max / ff.norm();
                }
                let task = stack.task_mut(self.gaze)?;
                if let FeatureKind::VisualPoint { point, target, .. } =
                    task.feature_mut().kind_mut()
                {
                    *point = b.position;
                    *target = sv * (1.0 - scale);
                }
                task.set_feed_forward(ff.as_slice())?;
                stack.insert(self.gaze)?;
            }
            None => stack.remove(self.gaze)?,
        }

        // Neck limits: the chest takes over the head's deflection beyond the band.
        let mut worst: f64 = 0.0;
        let mut excess = [0.0; 2];
        for (k, &(iq, mid, half)) in self.head.iter().enumerate() {
            let d = (q[iq] - mid) / half;
            worst = worst.max(d.abs());
            let band = p.neck.leave * half;
            excess[k] = q[iq] - q[iq].clamp(mid - band, mid + band);
        }
        if !self.chest_active && worst > p.neck.enter && ball.is_some() {
            self.chest_active = true;
            stack.insert(self.chest)?;
        } else if self.chest_active && (worst < p.neck.leave || ball.is_none()) {
            self.chest_active = false;
            stack.remove(self.chest)?;
        }
        if self.chest_active {
            let ratio = p.neck.chest_ratio;
            let chest_q = self.chest_q;
            let task = stack.task_mut(self.chest)?;
            if let FeatureKind::Posture { target, .. } = task.feature_mut().kind_mut() {
                for k in 0..2 {
                    target[k] = q[chest_q[k]] + ratio * excess[k];
                }
            }
        }

        // Phases.
        let c = p.close;
        let a = p.approach;
        let offset = Vector3::from(a.grasp_offset);
        let lead = a.lead_time;
        // The closest the predicted ball comes to the shoulder carried by the walk within
        // the horizon.
        let reach_distance = |b: &BallEstimate| {
            let rel = b.position - shoulder;
            let rel_v = b.velocity - input.walk_velocity;
            let n = (lead / REACH_SAMPLE).ceil() as usize;
            (0..=n)
                .map(|i| (rel + rel_v * (i as f64 * REACH_SAMPLE).min(lead)).norm())
                .fold(f64::INFINITY, f64::min)
        };
        let mut gripper_error = None;
        match self.phase {
            GraspPhase::Searching => {
                if ball.is_some() {
                    self.enter(GraspPhase::Tracking, t);
                }
            }
            GraspPhase::Tracking => match &ball {
                None => self.enter(GraspPhase::Searching, t),
                Some(b) if reach_distance(b) < a.reach_radius => {
                    // The hand's orientation in the waist frame now: the turn's start.
                    let start = waist.rot.transpose() * grip.rot;
                    self.orientation_in_waist = match a.orientation_rpy {
                        Some(rpy) => *Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).matrix(),
                        None => start,
                    };
                    self.set_gripper_tasks(stack, true)?;
                    let phi = log3(&(start.transpose() * self.orientation_in_waist));
                    let duration = (MIN_JERK_PEAK * phi.norm()
                        / gains.gripper_max_angular_acceleration)
                        .sqrt()
                        .max(0.5);
                    self.turn = Some((start, phi, t, duration));
                    self.standoff = a.standoff;
                    self.enter(GraspPhase::Approaching, t);
                }
                Some(_) => {}
            },
            GraspPhase::Approaching => match &ball {
                Some(b) if reach_distance(b) <= a.leave_radius => {
                    self.lost_since = None;
                    let target = b.position - grip.rot * offset;
                    let err = (input.gripper_measured.unwrap_or(grip.trans) - target).norm();
                    gripper_error = Some(err);
                    // A touch near the target closes at once (the ball is between the
                    // jaws, or has just been pushed off its support onto the lower jaw).
                    if input.gripper_contact && err < c.contact_distance {
                        self.enter(GraspPhase::Closing, t);
                    } else if err < c.distance {
                        let since = *self.near_since.get_or_insert(t);
                        if t - since >= c.dwell {
                            self.enter(GraspPhase::Closing, t);
                        }
                    } else {
                        self.near_since = None;
                    }
                }
                _ => {
                    // Abandoned once it lasts `leave_after` (the targets meanwhile stay).
                    let since = *self.lost_since.get_or_insert(t);
                    if t - since >= a.leave_after {
                        self.set_gripper_tasks(stack, false)?;
                        self.enter(
                            if ball.is_some() {
                                GraspPhase::Tracking
                            } else {
                                GraspPhase::Searching
                            },
                            t,
                        );
                    }
                }
            },
            GraspPhase::Closing => {
                if let Some(b) = &ball {
                    gripper_error = Some((grip.trans - (b.position - grip.rot * offset)).norm());
                }
                // The finger held back by something between the jaws, pressing on it, in
                // contact: held at once; otherwise judged at `check_after`. Meanwhile the
                // gripper keeps following the ball (or stays put when it is lost).
                let stalled = self
                    .finger_prev
                    .is_some_and(|a| ((input.finger_angle - a) / input.dt).abs() < c.held_speed);
                // The finger short of closed: something between the jaws (or still closing).
                let blocked = input.finger_angle < c.finger_closed - c.blocked_margin;
                let held_back =
                    stalled && self.finger_target - input.finger_angle > c.held_lag && blocked;
                let early =
                    held_back && input.gripper_contact && input.finger_torque.abs() >= c.torque_min;
                if early {
                    self.hold(&waist.act_inv_point(&grip.trans), input.finger_angle, t);
                } else if c.miss_angle.is_some_and(|m| input.finger_angle > m) {
                    self.fail(stack, GraspFailure::Missed, t)?;
                } else if t - self.since >= c.check_after
                    && (!c.wait_for_finger
                        || stalled
                        || !blocked
                        || t - self.since >= c.check_timeout)
                {
                    let torque = input.finger_torque.abs() >= c.torque_min;
                    let failure = if !blocked {
                        Some(GraspFailure::Missed)
                    } else if !input.gripper_contact {
                        Some(GraspFailure::NoContact)
                    } else if !torque {
                        Some(GraspFailure::NoTorque)
                    } else {
                        None
                    };
                    match failure {
                        None => self.hold(&waist.act_inv_point(&grip.trans), input.finger_angle, t),
                        Some(f) => self.fail(stack, f, t)?,
                    }
                }
            }
            GraspPhase::Holding => {
                if input.gripper_contact {
                    self.lost_since = None;
                } else {
                    let since = *self.lost_since.get_or_insert(t);
                    if t - since >= c.check_after {
                        self.fail(stack, GraspFailure::Dropped, t)?;
                    }
                }
            }
            GraspPhase::Retreating if self.retrying => {
                // The gripper tasks kept in: backing off to the retry's pre-grasp point
                // while the finger opens; in again once it is open, or abandoned as an
                // approach is.
                match &ball {
                    Some(b) if reach_distance(b) <= a.leave_radius => {
                        self.lost_since = None;
                        if t - self.since >= c.retreat_time
                            && input.finger_angle <= c.finger_open + c.retry_open_margin
                        {
                            self.retrying = false;
                            self.enter(GraspPhase::Approaching, t);
                        }
                    }
                    _ => {
                        let since = *self.lost_since.get_or_insert(t);
                        if t - since >= a.leave_after {
                            self.retrying = false;
                            self.set_gripper_tasks(stack, false)?;
                            self.enter(GraspPhase::Searching, t);
                        }
                    }
                }
            }
            GraspPhase::Retreating => {
                if t - self.since >= c.retreat_time {
                    if self.failed >= c.max_attempts {
                        self.enter(GraspPhase::Failed, t);
                    } else {
                        self.enter(GraspPhase::Searching, t);
                    }
                }
            }
            GraspPhase::Failed => {}
        }

        // Gripper targets.
        match self.phase {
            GraspPhase::Approaching | GraspPhase::Closing | GraspPhase::Retreating
                if self.phase != GraspPhase::Retreating || self.retrying =>
            {
                // While closing, from the first touch (or a lost ball) the gripper's goal
                // stays where its reference was then, in the world: the ball is between
                // the jaws and hangs or rests there; the estimate, its view blocked by the
                // hand, would drag it out.
                if self.phase == GraspPhase::Closing
                    && (input.gripper_contact || ball.is_none())
                    && self.closing_still.is_none()
                {
                    self.closing_still =
                        Some(self.reference.map_or(grip.trans, |(p_ref, _)| p_ref));
                }
                let goal_ff = match (self.closing_still, &ball) {
                    (Some(still), _) => Some((still, Vector3::zeros())),
                    (None, Some(b)) => {
                        // The grasp frame's target orientation places the offset and the
                        // approach axis (the current one would make the target wobble with
                        // the hand's orientation error).
                        let rot = waist.rot * self.orientation_in_waist;
                        let grasp_goal = b.position - rot * offset;
                        // The pre-grasp point: back from the grasp target along the
                        // approach axis; it moves in once the gripper is there.
                        let axis = rot * Vector3::from(a.approach_axis).normalize();
                        let mut goal = grasp_goal - axis * self.standoff;
                        if self.phase == GraspPhase::Approaching
                            && (grip.trans - goal).norm() < a.align_tolerance
                        {
                            self.standoff = (self.standoff - a.final_speed * input.dt).max(0.0);
                        }
                        let mut ff = b.velocity;
                        let from_shoulder = goal - shoulder;
                        let reach = from_shoulder.norm();
                        if reach > a.max_extension {
                            // Out of reach yet: wait at the edge of the workspace, on the
                            // approach line when it crosses the workspace (the hand aligned
                            // with the ball already, the walk bringing the ball in along
                            // the hand's axis), else on the line to the ball; carried by
                            // the walk.
                            let g = grasp_goal - shoulder;
                            let ag = axis.dot(&g);
                            let disc = ag * ag - g.norm_squared() + a.max_extension.powi(2);
                            goal = if disc >= 0.0 && ag - disc.sqrt() >= self.standoff {
                                grasp_goal - axis * (ag - disc.sqrt())
                            } else {
                                shoulder + from_shoulder * (a.max_extension / reach)
                            };
                            ff = input.walk_velocity;
                        }
                        Some((goal, ff))
                    }
                    (None, None) => None,
                };
                if let Some((goal, ff)) = goal_ff {
                    // The reference: critically damped towards the goal, its acceleration
                    // and its speed relative to the goal's clamped.
                    let (p_ref, v_ref) = self
                        .reference
                        .get_or_insert((grip.trans, input.walk_velocity));
                    let w = gains.gripper_reference_rate;
                    let mut acc = (goal - *p_ref) * (w * w) + (ff - *v_ref) * (2.0 * w);
                    let an = acc.norm();
                    if an > gains.gripper_max_acceleration {
                        acc *= gains.gripper_max_acceleration / an;
                    }
                    *v_ref += acc * input.dt;
                    let rel = *v_ref - ff;
                    if rel.norm() > gains.gripper_max_speed {
                        *v_ref = ff + rel * (gains.gripper_max_speed / rel.norm());
                    }
                    *p_ref += *v_ref * input.dt;
                    // Anti-windup: the reference leads the hand by at most
                    // `gripper_max_lead` (a hand slowed by its drives is not asked for ever
                    // more speed by a reference running away from it).
                    let lead = *p_ref - grip.trans;
                    if lead.norm() > gains.gripper_max_lead {
                        *p_ref = grip.trans + lead * (gains.gripper_max_lead / lead.norm());
                    }
                    let (target, ff) = (*p_ref, *v_ref);
                    let task = stack.task_mut(self.position)?;
                    if let FeatureKind::Position { target: tg, .. } = task.feature_mut().kind_mut()
                    {
                        *tg = target;
                    }
                    task.set_feed_forward(ff.as_slice())?;
                }
            }
            GraspPhase::Holding => {
                let target = waist.act_point(&self.hold_in_waist);
                let task = stack.task_mut(self.position)?;
                if let FeatureKind::Position { target: tg, .. } = task.feature_mut().kind_mut() {
                    *tg = target;
                }
                task.set_feed_forward(input.walk_velocity.as_slice())?;
            }
            _ => {}
        }
        if matches!(
            self.phase,
            GraspPhase::Approaching | GraspPhase::Closing | GraspPhase::Holding
        ) || (self.phase == GraspPhase::Retreating && self.retrying)
        {
            // Along the turn: `R(s) = R0 exp(s phi)`, its body angular velocity `phi ds/dt`.
            let (r_w, omega) = match self.turn {
                Some((start, phi, t0, duration)) if t - t0 < duration => {
                    let tau = ((t - t0) / duration).clamp(0.0, 1.0);
                    let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
                    let ds = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / duration;
                    (start * *Rotation3::new(phi * s).matrix(), phi * ds)
                }
                _ => (self.orientation_in_waist, Vector3::zeros()),
            };
            let task = stack.task_mut(self.orientation)?;
            if let FeatureKind::Orientation { target, .. } = task.feature_mut().kind_mut() {
                *target = waist.rot * r_w;
            }
            task.set_feed_forward(omega.as_slice())?;
        }

        // Finger: its target ramps to open or closed.
        let goal = match self.phase {
            GraspPhase::Closing => c.finger_closed,
            // Held: squeezed `hold_squeeze` past where the ball stopped the finger (a
            // compliant finger servo turns it into a moderate grip), or fully closed.
            GraspPhase::Holding => c.hold_squeeze.map_or(c.finger_closed, |sq| {
                (self.hold_angle + sq).min(c.finger_closed)
            }),
            _ => c.finger_open,
        };
        // Trapezoidal speed profile: the speed that still stops at the goal, ramped at
        // the acceleration.
        let d = goal - self.finger_target;
        let acc = c.finger_acceleration;
        let dv = acc * input.dt;
        let mut cap = c.finger_speed.min((2.0 * acc * d.abs()).sqrt());
        if matches!(self.phase, GraspPhase::Closing | GraspPhase::Holding)
            && let Some(a) = c.touch_angle
        {
            // Arriving at the touch angle at `touch_speed`, and no faster past it (the
            // hold's squeeze too).
            // (The distance left after this tick's step: the rate changes by at most
            // `acc dt` a tick, so the deceleration starts a tick early.)
            let before = (a - self.finger_target) * (c.finger_closed - c.finger_open).signum()
                - self.finger_rate.abs() * input.dt;
            cap = cap.min(if before > 0.0 {
                (c.touch_speed * c.touch_speed + 2.0 * acc * before).sqrt()
            } else {
                c.touch_speed
            });
        }
        let wanted = d.signum() * cap;
        self.finger_rate += (wanted - self.finger_rate).clamp(-dv, dv);
        let step = self.finger_rate * input.dt;
        if (d > 0.0 && step >= d) || (d < 0.0 && step <= d) || d == 0.0 {
            self.finger_target = goal;
            self.finger_rate = 0.0;
        } else {
            self.finger_target += step;
        }
        self.finger_prev = Some(input.finger_angle);
        let (ft, fr) = (self.finger_target, self.finger_rate);
        let task = stack.task_mut(self.finger)?;
        if let FeatureKind::Posture { target, .. } = task.feature_mut().kind_mut() {
            target[0] = ft;
        }
        task.set_feed_forward(&[fr])?;

        Ok(GraspStatus {
            phase: self.phase,
            changed: self.phase != before,
            failed_attempts: self.failed,
            last_failure: self.last_failure,
            chest_active: self.chest_active,
            gripper_error,
        })
    }

    fn fail(&mut self, stack: &mut Stack, f: GraspFailure, t: f64) -> Result<(), SotError> {
        self.failed += 1;
        self.last_failure = Some(f);
        let c = &self.params.close;
        if c.retry_in_place && self.failed < c.max_attempts {
            // The tasks stay in (their references too): only the pre-grasp point backs off.
            self.retrying = true;
            self.standoff = c.retry_standoff;
        } else {
            self.set_gripper_tasks(stack, false)?;
        }
        self.enter(GraspPhase::Retreating, t);
        Ok(())
    }

    /// The pre-grasp point's distance back from the grasp target along the approach
    /// axis (m): `approach.standoff` when the approach starts, zero once the gripper has
    /// moved in.
    pub fn standoff(&self) -> f64 {
        self.standoff
    }

    /// The finger's commanded target (rad).
    pub fn finger_target(&self) -> f64 {
        self.finger_target
    }

    /// Index of the gripper joint in the configuration (to read its measured angle).
    pub fn finger_q_index(&self) -> usize {
        self.finger_q
    }
}
