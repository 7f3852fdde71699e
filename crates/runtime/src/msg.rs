//! Typed messages exchanged between components.
//!
//! Every message starts with a [`Header`]; on the wire (Zenoh, MCAP) each message is one JSON
//! object whose field names are exactly the Rust field names below (see `docs/protocol.md`).
//! Conventions are those of `ARCHITECTURE.md`: SI units, z up, quaternions (w, x, y, z),
//! spatial vectors [linear; angular], joint arrays in the model's joint order (actuated
//! joints only, free-flyer excluded).
//!
//! Receivers never apply a message that fails [`Message::validate`]: wrong schema name,
//! wrong version ([`SCHEMA_VERSION`]), wrong robot, NaN/infinite numbers or oversize arrays.

use serde::{Deserialize, Serialize, de::DeserializeOwned};

use crate::error::{Result, RuntimeError};

/// Version of the message schemas spoken by this build. Bumped on any incompatible change;
/// messages with another version are rejected. Version 2 added the footstep and request
/// ids and their acknowledgements in [`WalkingStatus`].
pub const SCHEMA_VERSION: u32 = 2;

/// Largest joint array accepted in any message (HRP-2 has 30 actuated joints).
pub const MAX_JOINTS: usize = 64;
/// Largest number of free-object poses in a [`RobotState`].
pub const MAX_OBJECTS: usize = 256;

/// Largest number of footsteps accepted in one [`FootstepRequest`].
pub const MAX_FOOTSTEPS: usize = 64;

/// `Clone` whose `clone_from` reuses the capacity of every vector and string, so that
/// copying a message into a preallocated slot does not allocate (derived `Clone` would).
macro_rules! reuse_clone {
    ($ty:ident { $($f:ident),* }) => {
        impl Clone for $ty {
            fn clone(&self) -> Self {
                Self { $($f: self.$f.clone()),* }
            }
            fn clone_from(&mut self, o: &Self) {
                $(self.$f.clone_from(&o.$f);)*
            }
        }
    };
}

reuse_clone!(Header {
    schema,
    version,
    robot,
    stamp_ns,
    seq
});
reuse_clone!(JointCommand {
    header,
    position,
    velocity,
    torque
});
reuse_clone!(SensorReading {
    header,
    joint_position,
    joint_velocity,
    imu_orientation,
    imu_angular_velocity,
    imu_linear_acceleration,
    right_foot_wrench,
    left_foot_wrench,
    joint_torque,
    gripper_contact
});
reuse_clone!(RobotState {
    header,
    q,
    v,
    com,
    fallen,
    objects
});
reuse_clone!(FootstepRequest {
    header,
    id,
    mode,
    steps
});
reuse_clone!(WalkingStatus {
    header,
    phase,
    support,
    steps_done,
    steps_remaining,
    sensors_ok,
    request_id,
    request_result,
    last_step_done,
    current_step
});
reuse_clone!(Ping {
    header,
    count,
    data
});

/// Common header of every message. Filled by the runtime when a message is published, so
/// components never write it themselves.
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Header {
    /// Schema name, e.g. `"walkvision.RobotState"` ([`Message::SCHEMA`]).
    pub schema: String,
    /// Schema version ([`SCHEMA_VERSION`]).
    pub version: u32,
    /// Name of the robot this message is about (the `<robot>` of the key expression).
    pub robot: String,
    /// Time stamp in ns: simulated time in-process, UNIX time in distributed mode.
    pub stamp_ns: u64,
    /// Per-publisher sequence number, starting at 0 when the publisher starts.
    pub seq: u64,
}

/// A typed message of the bus.
pub trait Message:
    Serialize + DeserializeOwned + Clone + Default + std::fmt::Debug + Send + 'static
{
    /// Schema name carried in [`Header::schema`].
    const SCHEMA: &'static str;
    /// JSON Schema (draft 2020-12) of the message, as registered in MCAP for Foxglove.
    const JSON_SCHEMA: &'static str;
    /// The header.
    fn header(&self) -> &Header;
    /// The header, mutably.
    fn header_mut(&mut self) -> &mut Header;
    /// Checks the body: finite numbers and array lengths. `topic` names the culprit.
    fn check_body(&self, topic: &'static str) -> Result<()>;

    /// Full validation of a received message against this build and this robot.
    fn validate(&self, topic: &'static str, robot: &str) -> Result<()> {
        let h = self.header();
        if h.schema != Self::SCHEMA {
            return Err(RuntimeError::WrongSchema {
                topic,
                expected: Self::SCHEMA,
                found: h.schema.clone(),
            });
        }
        if h.version != SCHEMA_VERSION {
            return Err(RuntimeError::WrongVersion {
                topic,
                expected: SCHEMA_VERSION,
                found: h.version,
            });
        }
        if h.robot != robot {
            return Err(RuntimeError::WrongRobot {
                topic,
                expected: robot.to_owned(),
                found: h.robot.clone(),
            });
        }
        self.check_body(topic)
    }
}

fn finite(topic: &'static str, field: &'static str, xs: &[f64]) -> Result<()> {
    match xs.iter().find(|x| !x.is_finite()) {
        Some(&value) => Err(RuntimeError::NonFinite {
            topic,
            field,
            value,
        }),
        None => Ok(()),
    }
}

fn max_len(topic: &'static str, field: &'static str, len: usize, max: usize) -> Result<()> {
    if len > max {
        Err(RuntimeError::BadLength {
            topic,
            field,
            expected: max,
            found: len,
        })
    } else {
        Ok(())
    }
}

fn same_len_or_empty(topic: &'static str, field: &'static str, len: usize, n: usize) -> Result<()> {
    if len != 0 && len != n {
        Err(RuntimeError::BadLength {
            topic,
            field,
            expected: n,
            found: len,
        })
    } else {
        Ok(())
    }
}

macro_rules! json_schema {
    ($title:literal, $props:literal, $req:literal) => {
        concat!(
            r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":""#,
            $title,
            r#"","type":"object","properties":{"header":"#,
            r#"{"type":"object","properties":{"schema":{"type":"string"},"version":{"type":"integer"},"robot":{"type":"string"},"stamp_ns":{"type":"integer"},"seq":{"type":"integer"}}},"#,
            $props,
            r#"},"required":["header","#,
            $req,
            "]}"
        )
    };
}

/// Joint-space command to the robot: desired positions (rad or m), optionally desired rates
/// and feed-forward torques. Sent by the motion generator at its rate (200 Hz).
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct JointCommand {
    /// Header.
    pub header: Header,
    /// Desired joint positions, model joint order, actuated joints only.
    pub position: Vec<f64>,
    /// Desired joint rates (rad/s); empty = zero.
    #[serde(default)]
    pub velocity: Vec<f64>,
    /// Feed-forward joint torques (N m); empty = zero.
    #[serde(default)]
    pub torque: Vec<f64>,
}

impl Message for JointCommand {
    const SCHEMA: &'static str = "walkvision.JointCommand";
    const JSON_SCHEMA: &'static str = json_schema!(
        "walkvision.JointCommand",
        r#""position":{"type":"array","items":{"type":"number"}},"velocity":{"type":"array","items":{"type":"number"}},"torque":{"type":"array","items":{"type":"number"}}"#,
        r#""position""#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, topic: &'static str) -> Result<()> {
        let n = self.position.len();
        max_len(topic, "position", n, MAX_JOINTS)?;
        same_len_or_empty(topic, "velocity", self.velocity.len(), n)?;
        same_len_or_empty(topic, "torque", self.torque.len(), n)?;
        finite(topic, "position", &self.position)?;
        finite(topic, "velocity", &self.velocity)?;
        finite(topic, "torque", &self.torque)
    }
}

/// Proprioceptive readings of the robot, published at the control rate (1 kHz).
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SensorReading {
    /// Header.
    pub header: Header,
    /// Measured joint positions (encoders), model joint order.
    pub joint_position: Vec<f64>,
    /// Measured joint rates (rad/s).
    pub joint_velocity: Vec<f64>,
    /// Waist IMU orientation in the world, quaternion (w, x, y, z).
    pub imu_orientation: [f64; 4],
    /// Waist IMU angular velocity in the IMU frame (rad/s).
    pub imu_angular_velocity: [f64; 3],
    /// Waist IMU specific force in the IMU frame (m/s^2).
    pub imu_linear_acceleration: [f64; 3],
    /// Right ankle force/torque sensor, [f; tau] in the sensor frame (N, N m).
    pub right_foot_wrench: [f64; 6],
    /// Left ankle force/torque sensor, [f; tau] in the sensor frame (N, N m).
    pub left_foot_wrench: [f64; 6],
    /// Measured joint torques (N m; the drives' applied torques), model joint order;
    /// empty (and absent from the JSON) when not measured.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub joint_torque: Vec<f64>,
    /// Whether the gripper touches something (its contact sensing; in simulation, any
    /// contact between the robot and a free object). Optional, default false.
    #[serde(default)]
    pub gripper_contact: bool,
}

impl Message for SensorReading {
    const SCHEMA: &'static str = "walkvision.SensorReading";
    const JSON_SCHEMA: &'static str = json_schema!(
        "walkvision.SensorReading",
        r#""joint_position":{"type":"array","items":{"type":"number"}},"joint_velocity":{"type":"array","items":{"type":"number"}},"imu_orientation":{"type":"array","items":{"type":"number"},"minItems":4,"maxItems":4},"imu_angular_velocity":{"type":"array","items":{"type":"number"}},"imu_linear_acceleration":{"type":"array","items":{"type":"number"}},"right_foot_wrench":{"type":"array","items":{"type":"number"}},"left_foot_wrench":{"type":"array","items":{"type":"number"}},"joint_torque":{"type":"array","items":{"type":"number"}},"gripper_contact":{"type":"boolean"}"#,
        r#""joint_position","joint_velocity","imu_orientation","imu_angular_velocity","imu_linear_acceleration","right_foot_wrench","left_foot_wrench""#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, topic: &'static str) -> Result<()> {
        let n = self.joint_position.len();
        max_len(topic, "joint_position", n, MAX_JOINTS)?;
        same_len_or_empty(topic, "joint_velocity", self.joint_velocity.len(), n)?;
        finite(topic, "joint_position", &self.joint_position)?;
        finite(topic, "joint_velocity", &self.joint_velocity)?;
        finite(topic, "imu_orientation", &self.imu_orientation)?;
        finite(topic, "imu_angular_velocity", &self.imu_angular_velocity)?;
        finite(
            topic,
            "imu_linear_acceleration",
            &self.imu_linear_acceleration,
        )?;
        finite(topic, "right_foot_wrench", &self.right_foot_wrench)?;
        finite(topic, "left_foot_wrench", &self.left_foot_wrench)?;
        same_len_or_empty(topic, "joint_torque", self.joint_torque.len(), n)?;
        finite(topic, "joint_torque", &self.joint_torque)
    }
}

/// Whole-body state of the robot (ground truth in simulation, estimate on hardware).
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RobotState {
    /// Header.
    pub header: Header,
    /// Configuration `[x, y, z, qw, qx, qy, qz, joints...]` (free-flyer first).
    pub q: Vec<f64>,
    /// Velocity `[v_base_local, omega_base_local, joint rates]`.
    pub v: Vec<f64>,
    /// Centre of mass in the world (m).
    pub com: [f64; 3],
    /// True once the robot is considered fallen (waist too low or tilted).
    pub fallen: bool,
    /// Simulation only: the poses of the scene's free objects (`[[object]]`, in the
    /// scene's order), `[x, y, z, qw, qx, qy, qz]` (centre in the world, orientation
    /// world <- body), so that a camera renderer draws them where they are. Empty (and
    /// absent from the JSON) from a real robot.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub objects: Vec<[f64; 7]>,
}

impl Message for RobotState {
    const SCHEMA: &'static str = "walkvision.RobotState";
    const JSON_SCHEMA: &'static str = json_schema!(
        "walkvision.RobotState",
        r#""q":{"type":"array","items":{"type":"number"}},"v":{"type":"array","items":{"type":"number"}},"com":{"type":"array","items":{"type":"number"},"minItems":3,"maxItems":3},"fallen":{"type":"boolean"},"objects":{"type":"array","items":{"type":"array","items":{"type":"number"},"minItems":7,"maxItems":7}}"#,
        r#""q","v","com","fallen""#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, topic: &'static str) -> Result<()> {
        max_len(topic, "q", self.q.len(), MAX_JOINTS + 7)?;
        max_len(topic, "v", self.v.len(), MAX_JOINTS + 6)?;
        finite(topic, "q", &self.q)?;
        finite(topic, "v", &self.v)?;
        max_len(topic, "objects", self.objects.len(), MAX_OBJECTS)?;
        finite(topic, "objects", self.objects.as_flattened())?;
        finite(topic, "com", &self.com)
    }
}

/// Which foot.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Foot {
    /// Left foot.
    #[default]
    Left,
    /// Right foot.
    Right,
}

/// One footstep: where a sole lands, in the world frame.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Footstep {
    /// Step id, > 0, chosen by the client: strictly increasing in execution order, within
    /// a request and across the requests sent to one motion generator. The motion
    /// generator walks each id at most once (see `docs/protocol.md`, *Exactly-once steps*).
    pub id: u64,
    /// Swing foot.
    pub foot: Foot,
    /// Sole centre x in the world (m).
    pub x: f64,
    /// Sole centre y in the world (m).
    pub y: f64,
    /// Sole yaw in the world (rad).
    pub yaw: f64,
}

/// What to do with the steps of a [`FootstepRequest`].
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum FootstepMode {
    /// Append the steps to the queue.
    #[default]
    Append,
    /// Replace the steps not yet started.
    Replace,
    /// Drop the queue and stop in double support as soon as possible (steps ignored).
    Stop,
}

/// Request to the motion generator (from the planner or any client).
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FootstepRequest {
    /// Header.
    pub header: Header,
    /// Request id chosen by the client (echoed in [`WalkingStatus::request_id`] once the
    /// motion generator has handled the request).
    pub id: u64,
    /// Append, replace or stop.
    pub mode: FootstepMode,
    /// Steps, in execution order.
    #[serde(default)]
    pub steps: Vec<Footstep>,
}

impl Message for FootstepRequest {
    const SCHEMA: &'static str = "walkvision.FootstepRequest";
    const JSON_SCHEMA: &'static str = json_schema!(
        "walkvision.FootstepRequest",
        r#""id":{"type":"integer"},"mode":{"type":"string","enum":["append","replace","stop"]},"steps":{"type":"array","items":{"type":"object","properties":{"id":{"type":"integer","minimum":1},"foot":{"type":"string","enum":["left","right"]},"x":{"type":"number"},"y":{"type":"number"},"yaw":{"type":"number"}},"required":["id","foot","x","y","yaw"]}}"#,
        r#""id","mode""#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, topic: &'static str) -> Result<()> {
        max_len(topic, "steps", self.steps.len(), MAX_FOOTSTEPS)?;
        let mut prev = 0;
        for s in &self.steps {
            finite(topic, "steps", &[s.x, s.y, s.yaw])?;
            if s.id <= prev {
                return Err(RuntimeError::BadStepId {
                    topic,
                    id: s.id,
                    previous: prev,
                });
            }
            prev = s.id;
        }
        Ok(())
    }
}

/// Phase of the motion generator.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum WalkPhase {
    /// Not started yet (no sensor data seen).
    #[default]
    Idle,
    /// Standing in double support, ready.
    Standing,
    /// Executing footsteps.
    Walking,
    /// Finishing the current step to stop in double support.
    Stopping,
    /// Stopped because of a fault (sensor timeout, fall); needs a restart.
    Fault,
}

/// Current support phase.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Support {
    /// Both feet on the ground.
    #[default]
    Double,
    /// Left foot on the ground, right swinging.
    Left,
    /// Right foot on the ground, left swinging.
    Right,
}

/// How the motion generator handled the latest footstep request
/// ([`WalkingStatus::request_result`]).
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RequestResult {
    /// No request handled yet.
    #[default]
    None,
    /// Accepted: its new steps are queued (steps already walked or queued were skipped).
    Accepted,
    /// Every step was already walked or queued: nothing new to do (a resent request).
    Duplicate,
    /// Refused by the engine (infeasible step, too late to append, `replace` while
    /// walking): its steps are not walked.
    Rejected,
    /// Not handled: no fresh sensor data, or the motion generator is not ready (idle,
    /// fault). Send it again later.
    Ignored,
    /// A `stop` request, applied.
    Stopped,
}

/// Status of the motion generator, published at its rate.
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WalkingStatus {
    /// Header.
    pub header: Header,
    /// Phase.
    pub phase: WalkPhase,
    /// Support phase.
    pub support: Support,
    /// Steps completed since the motion generator (re)initialised from the measured state.
    pub steps_done: u32,
    /// Steps queued, not yet completed.
    pub steps_remaining: u32,
    /// Whether sensor data are arriving in time.
    pub sensors_ok: bool,
    /// Id of the latest footstep request handled (0: none yet).
    pub request_id: u64,
    /// How it was handled.
    pub request_result: RequestResult,
    /// Acknowledgement: id of the latest step completed (walked by this process, or found
    /// already walked from the measured feet after a restart); 0 = none. Every step with a
    /// smaller or equal id is done or was skipped; it survives the motion generator's
    /// re-initialisations (sensor timeout, engine fault) within its process.
    pub last_step_done: u64,
    /// Id of the step in progress or next to start (0: none).
    pub current_step: u64,
}

impl Message for WalkingStatus {
    const SCHEMA: &'static str = "walkvision.WalkingStatus";
    const JSON_SCHEMA: &'static str = json_schema!(
        "walkvision.WalkingStatus",
        r#""phase":{"type":"string","enum":["idle","standing","walking","stopping","fault"]},"support":{"type":"string","enum":["double","left","right"]},"steps_done":{"type":"integer"},"steps_remaining":{"type":"integer"},"sensors_ok":{"type":"boolean"},"request_id":{"type":"integer"},"request_result":{"type":"string","enum":["none","accepted","duplicate","rejected","ignored","stopped"]},"last_step_done":{"type":"integer"},"current_step":{"type":"integer"}"#,
        r#""phase","support","steps_done","steps_remaining","sensors_ok","request_id","request_result","last_step_done","current_step""#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, _topic: &'static str) -> Result<()> {
        Ok(())
    }
}

/// A generic test message: a counter value and a payload (used by the counter/echo test
/// components and the round-trip benchmark).
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Ping {
    /// Header.
    pub header: Header,
    /// Counter value.
    pub count: u64,
    /// Payload values.
    #[serde(default)]
    pub data: Vec<f64>,
}

impl Message for Ping {
    const SCHEMA: &'static str = "walkvision.Ping";
    const JSON_SCHEMA: &'static str = json_schema!(
        "walkvision.Ping",
        r#""count":{"type":"integer"},"data":{"type":"array","items":{"type":"number"}}"#,
        r#""count""#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, topic: &'static str) -> Result<()> {
        max_len(topic, "data", self.data.len(), 1 << 16)?;
        finite(topic, "data", &self.data)
    }
}

// ---------------------------------------------------------------------------------------
// Low-level vision server (the LLVS component, `components::llvs`).

/// Largest image accepted in a [`CameraImage`] (bytes of `data`): 4096 x 4096 RGB.
pub const MAX_IMAGE_BYTES: usize = 4096 * 4096 * 3;

/// Largest point cloud accepted in a [`DepthSummary`].
pub const MAX_CLOUD_POINTS: usize = 1 << 16;

reuse_clone!(BallDetection {
    header,
    capture_ns,
    camera,
    found,
    reason,
    position,
    covariance,
    position_world,
    pixel,
    radius_px,
    disparity,
    single_view
});
reuse_clone!(DepthSummary {
    header,
    capture_ns,
    camera,
    width,
    height,
    valid_fraction,
    depth_min,
    depth_median,
    depth_max,
    cloud
});
reuse_clone!(CameraImage {
    header,
    timestamp,
    frame_id,
    width,
    height,
    encoding,
    step,
    data
});
reuse_clone!(CameraCalibration {
    header,
    timestamp,
    frame_id,
    width,
    height,
    distortion_model,
    d,
    k,
    r,
    p
});

/// The ball seen by the low-level vision server in one synchronised stereo pair (the
/// paper's sec. 7 pink ball), or an explicit "not found" with the reason. Published once
/// per processed pair.
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BallDetection {
    /// Header (`stamp_ns` = publish time).
    pub header: Header,
    /// Capture time of the image pair (ns, the clock of [`Header::stamp_ns`]): the stamp of
    /// the robot state the pair was rendered from in simulation.
    pub capture_ns: u64,
    /// Name of the left camera of the pair (the frame of `position`).
    pub camera: String,
    /// Whether a ball was found.
    pub found: bool,
    /// Empty when found; otherwise why not (`no_blob`, `only_left`, `only_right`,
    /// `no_stereo_match`, `outside_image`, `no_robot_state`, `bad_robot_state`).
    pub reason: String,
    /// Sphere centre in the left rectified optical frame (x right, y down, z forward; m).
    pub position: [f64; 3],
    /// Its covariance (m^2), row-major 3x3.
    pub covariance: [f64; 9],
    /// Sphere centre in the world frame (m), through the camera pose of the capture.
    pub position_world: [f64; 3],
    /// Projection of the sphere centre in the left rectified image (px).
    pub pixel: [f64; 2],
    /// Radius of the ball's image circle in the left image (px).
    pub radius_px: f64,
    /// Disparity of the two centres (px); 0 for a single-view fix.
    pub disparity: f64,
    /// Whether the ball was located from one image and its known size (the other
    /// camera's view blocked, e.g. by the reaching arm) rather than by stereo; `pixel` and
    /// `radius_px` are then those of the image it was seen in. Optional, default false.
    #[serde(default)]
    pub single_view: bool,
}

impl Message for BallDetection {
    const SCHEMA: &'static str = "walkvision.BallDetection";
    const JSON_SCHEMA: &'static str = json_schema!(
        "walkvision.BallDetection",
        r#""capture_ns":{"type":"integer"},"camera":{"type":"string"},"found":{"type":"boolean"},"reason":{"type":"string"},"position":{"type":"array","items":{"type":"number"},"minItems":3,"maxItems":3},"covariance":{"type":"array","items":{"type":"number"},"minItems":9,"maxItems":9},"position_world":{"type":"array","items":{"type":"number"},"minItems":3,"maxItems":3},"pixel":{"type":"array","items":{"type":"number"},"minItems":2,"maxItems":2},"radius_px":{"type":"number"},"disparity":{"type":"number"},"single_view":{"type":"boolean"}"#,
        r#""capture_ns","camera","found","reason","position","covariance","position_world","pixel","radius_px","disparity""#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, topic: &'static str) -> Result<()> {
        finite(topic, "position", &self.position)?;
        finite(topic, "covariance", &self.covariance)?;
        finite(topic, "position_world", &self.position_world)?;
        finite(topic, "pixel", &self.pixel)?;
        finite(topic, "radius_px", &[self.radius_px])?;
        finite(topic, "disparity", &[self.disparity])
    }
}

/// Largest landmark list accepted in a [`SlamPose`].
pub const MAX_SLAM_LANDMARKS: usize = 4096;

reuse_clone!(SlamPose {
    header,
    capture_ns,
    camera,
    tracked,
    reason,
    position,
    orientation,
    position_std,
    matched,
    features,
    landmarks
});

/// The camera pose estimated by the `slam` component (MonoSLAM on the wide-angle camera,
/// fed by the predicted camera motion), once per processed frame, tracked or not.
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SlamPose {
    /// Header (`stamp_ns` = publish time).
    pub header: Header,
    /// Capture time of the frame (ns, the stamp of the robot state it was rendered from).
    pub capture_ns: u64,
    /// Name of the camera (its optical frame: x right, y down, z forward).
    pub camera: String,
    /// Whether the frame was tracked (enough features matched); `false` is a lost frame.
    pub tracked: bool,
    /// Empty when the frame went through the filter; otherwise why not (`no_robot_state`,
    /// `bad_robot_state`, `bad_planned_state`, `bad_odometry`).
    pub reason: String,
    /// Estimated position of the optical frame in the world (m).
    pub position: [f64; 3],
    /// Estimated orientation of the optical frame in the world, quaternion `(w, x, y, z)`.
    pub orientation: [f64; 4],
    /// Standard deviations of `position` (m), from the filter's covariance.
    pub position_std: [f64; 3],
    /// Features matched in this frame.
    pub matched: u32,
    /// Features in the map.
    pub features: u32,
    /// The map's landmarks in the world (m; inverse-depth ones at their current depth);
    /// empty unless the component is configured to publish them.
    pub landmarks: Vec<[f64; 3]>,
}

impl Message for SlamPose {
    const SCHEMA: &'static str = "walkvision.SlamPose";
    const JSON_SCHEMA: &'static str = json_schema!(
        "walkvision.SlamPose",
        r#""capture_ns":{"type":"integer"},"camera":{"type":"string"},"tracked":{"type":"boolean"},"reason":{"type":"string"},"position":{"type":"array","items":{"type":"number"},"minItems":3,"maxItems":3},"orientation":{"type":"array","items":{"type":"number"},"minItems":4,"maxItems":4},"position_std":{"type":"array","items":{"type":"number"},"minItems":3,"maxItems":3},"matched":{"type":"integer"},"features":{"type":"integer"},"landmarks":{"type":"array","items":{"type":"array","items":{"type":"number"},"minItems":3,"maxItems":3}}"#,
        r#""capture_ns","camera","tracked","reason","position","orientation","position_std","matched","features","landmarks""#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, topic: &'static str) -> Result<()> {
        finite(topic, "position", &self.position)?;
        finite(topic, "orientation", &self.orientation)?;
        finite(topic, "position_std", &self.position_std)?;
        max_len(topic, "landmarks", self.landmarks.len(), MAX_SLAM_LANDMARKS)?;
        match self.landmarks.iter().flatten().find(|x| !x.is_finite()) {
            Some(&x) => Err(RuntimeError::NonFinite {
                topic,
                field: "landmarks",
                value: x,
            }),
            None => Ok(()),
        }
    }
}

/// Summary of one disparity map of the stereo pair (semi-global matching), with an
/// optional subsampled point cloud. Published at the disparity rate.
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DepthSummary {
    /// Header.
    pub header: Header,
    /// Capture time of the image pair (ns), as in [`BallDetection::capture_ns`].
    pub capture_ns: u64,
    /// Name of the left camera (the frame of `cloud`).
    pub camera: String,
    /// Disparity map width (px).
    pub width: u32,
    /// Disparity map height (px).
    pub height: u32,
    /// Fraction of the pixels with a valid disparity.
    pub valid_fraction: f64,
    /// Smallest depth of a valid pixel (m); 0 when none is valid.
    pub depth_min: f64,
    /// Median depth of the valid pixels (m); 0 when none is valid.
    pub depth_median: f64,
    /// Largest depth of a valid pixel (m); 0 when none is valid.
    pub depth_max: f64,
    /// Points (x, y, z) in the left rectified optical frame (m), on a regular pixel grid;
    /// empty when the cloud is off.
    #[serde(default)]
    pub cloud: Vec<[f32; 3]>,
}

impl Message for DepthSummary {
    const SCHEMA: &'static str = "walkvision.DepthSummary";
    const JSON_SCHEMA: &'static str = json_schema!(
        "walkvision.DepthSummary",
        r#""capture_ns":{"type":"integer"},"camera":{"type":"string"},"width":{"type":"integer"},"height":{"type":"integer"},"valid_fraction":{"type":"number"},"depth_min":{"type":"number"},"depth_median":{"type":"number"},"depth_max":{"type":"number"},"cloud":{"type":"array","items":{"type":"array","items":{"type":"number"},"minItems":3,"maxItems":3}}"#,
        r#""capture_ns","camera","width","height","valid_fraction","depth_min","depth_median","depth_max""#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, topic: &'static str) -> Result<()> {
        max_len(topic, "cloud", self.cloud.len(), MAX_CLOUD_POINTS)?;
        finite(
            topic,
            "depth",
            &[
                self.valid_fraction,
                self.depth_min,
                self.depth_median,
                self.depth_max,
            ],
        )?;
        match self.cloud.iter().flatten().find(|x| !x.is_finite()) {
            Some(&x) => Err(RuntimeError::NonFinite {
                topic,
                field: "cloud",
                value: f64::from(x),
            }),
            None => Ok(()),
        }
    }
}

// ---------------------------------------------------------------------------------------
// World model and path planner (`components::world_model`, `components::planner`).

/// Largest number of cells carried by one [`MapUpdate`] (a 1024 x 1024 window).
pub const MAX_MAP_CELLS: usize = 1 << 20;

/// Cell states of [`MapUpdate::cells`].
pub mod map_cell {
    /// Not observed.
    pub const UNKNOWN: u8 = 0;
    /// Observed free.
    pub const FREE: u8 = 1;
    /// Occupied (an obstacle between the floor and the robot's height).
    pub const OCCUPIED: u8 = 2;
}

reuse_clone!(MapUpdate {
    header,
    capture_ns,
    frames,
    resolution,
    x0,
    y0,
    width,
    height,
    full,
    window,
    cells,
    occupied,
    free
});
reuse_clone!(NavGoal {
    header,
    id,
    x,
    y,
    yaw
});
reuse_clone!(NavStatus {
    header,
    goal_id,
    state,
    reason,
    plans,
    replans,
    last_plan_ms,
    steps_sent,
    distance_to_goal
});

/// An update of the world model's 2-D walking map (the projection of the occupancy map
/// between the floor and the robot's height), published after each range map inserted
/// that changed it. Only the changed window of cells is carried (`full` = the whole grid):
/// a receiver keeps its own copy of the grid and patches it.
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MapUpdate {
    /// Header.
    pub header: Header,
    /// Capture time of the latest range map inserted (ns).
    pub capture_ns: u64,
    /// Range maps inserted so far.
    pub frames: u64,
    /// Cell edge (m).
    pub resolution: f64,
    /// World x of the grid's lower-left corner (m).
    pub x0: f64,
    /// World y of the grid's lower-left corner (m).
    pub y0: f64,
    /// Cells of the whole grid along x.
    pub width: u32,
    /// Cells of the whole grid along y.
    pub height: u32,
    /// Whether `cells` is the whole grid (else a window of a grid of the same origin and
    /// size as the previous update's).
    pub full: bool,
    /// The window carried: first column, first row, columns, rows.
    pub window: [u32; 4],
    /// Window cells, row-major from the lowest y ([`map_cell`] values); base64 in JSON.
    #[serde(with = "base64_bytes")]
    pub cells: Vec<u8>,
    /// Occupied cells of the whole grid.
    pub occupied: u32,
    /// Free cells of the whole grid.
    pub free: u32,
}

impl Message for MapUpdate {
    const SCHEMA: &'static str = "walkvision.MapUpdate";
    const JSON_SCHEMA: &'static str = json_schema!(
        "walkvision.MapUpdate",
        r#""capture_ns":{"type":"integer"},"frames":{"type":"integer"},"resolution":{"type":"number"},"x0":{"type":"number"},"y0":{"type":"number"},"width":{"type":"integer"},"height":{"type":"integer"},"full":{"type":"boolean"},"window":{"type":"array","items":{"type":"integer"},"minItems":4,"maxItems":4},"cells":{"type":"string","contentEncoding":"base64"},"occupied":{"type":"integer"},"free":{"type":"integer"}"#,
        r#""capture_ns","frames","resolution","x0","y0","width","height","full","window","cells","occupied","free""#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, topic: &'static str) -> Result<()> {
        finite(topic, "x0", &[self.x0, self.y0, self.resolution])?;
        max_len(topic, "cells", self.cells.len(), MAX_MAP_CELLS)?;
        let [i0, j0, w, h] = self.window.map(|v| v as usize);
        let (gw, gh) = (self.width as usize, self.height as usize);
        if i0 + w > gw || j0 + h > gh || (self.full && (i0, j0, w, h) != (0, 0, gw, gh)) {
            return Err(RuntimeError::Malformed {
                topic,
                reason: format!("window {:?} outside the {gw} x {gh} grid", self.window),
            });
        }
        if self.cells.len() != w * h {
            return Err(RuntimeError::BadLength {
                topic,
                field: "cells",
                expected: w * h,
                found: self.cells.len(),
            });
        }
        if let Some(c) = self.cells.iter().find(|&&c| c > map_cell::OCCUPIED) {
            return Err(RuntimeError::Malformed {
                topic,
                reason: format!("cell value {c} (0 unknown, 1 free, 2 occupied)"),
            });
        }
        Ok(())
    }
}

/// A navigation goal for the path planner: a body pose on the floor (world frame).
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct NavGoal {
    /// Header.
    pub header: Header,
    /// Goal id chosen by the client (> 0; a new id is a new goal), echoed in
    /// [`NavStatus::goal_id`].
    pub id: u64,
    /// Goal x (m).
    pub x: f64,
    /// Goal y (m).
    pub y: f64,
    /// Goal heading (rad).
    pub yaw: f64,
}

impl Message for NavGoal {
    const SCHEMA: &'static str = "walkvision.NavGoal";
    const JSON_SCHEMA: &'static str = json_schema!(
        "walkvision.NavGoal",
        r#""id":{"type":"integer"},"x":{"type":"number"},"y":{"type":"number"},"yaw":{"type":"number"}"#,
        r#""id","x","y","yaw""#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, topic: &'static str) -> Result<()> {
        finite(topic, "goal", &[self.x, self.y, self.yaw])
    }
}

/// What the path planner is doing ([`NavStatus::state`]).
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum NavState {
    /// No goal.
    #[default]
    Idle,
    /// A goal, waiting for a map or for the robot to stand.
    Waiting,
    /// Walking a segment of the plan.
    Walking,
    /// Goal reached (the robot stands at it).
    Reached,
    /// Goal refused (`reason` says why): unreachable, inside an obstacle, off the map.
    Refused,
}

/// Status of the path planner, published at its rate.
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct NavStatus {
    /// Header.
    pub header: Header,
    /// Id of the current goal (0: none).
    pub goal_id: u64,
    /// State.
    pub state: NavState,
    /// Why the goal was refused (empty otherwise).
    pub reason: String,
    /// Plans made (A*, smoothing, footsteps) for this goal.
    pub plans: u32,
    /// Of which replans, made because the map changed along the remaining path.
    pub replans: u32,
    /// Wall time of the latest plan (ms).
    pub last_plan_ms: f64,
    /// Footsteps sent to the motion generator for this goal.
    pub steps_sent: u32,
    /// Distance from the robot's waist to the goal in the floor plane (m).
    pub distance_to_goal: f64,
}

impl Message for NavStatus {
    const SCHEMA: &'static str = "walkvision.NavStatus";
    const JSON_SCHEMA: &'static str = json_schema!(
        "walkvision.NavStatus",
        r#""goal_id":{"type":"integer"},"state":{"type":"string","enum":["idle","waiting","walking","reached","refused"]},"reason":{"type":"string"},"plans":{"type":"integer"},"replans":{"type":"integer"},"last_plan_ms":{"type":"number"},"steps_sent":{"type":"integer"},"distance_to_goal":{"type":"number"}"#,
        r#""goal_id","state","reason","plans","replans","last_plan_ms","steps_sent","distance_to_goal""#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, topic: &'static str) -> Result<()> {
        finite(
            topic,
            "last_plan_ms",
            &[self.last_plan_ms, self.distance_to_goal],
        )
    }
}

/// A time stamp as Foxglove's schemas write it: seconds and nanoseconds.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct FoxgloveTime {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds, `0..1_000_000_000`.
    pub nsec: u32,
}

impl FoxgloveTime {
    /// From nanoseconds (saturating at `u32::MAX` seconds).
    pub fn from_ns(ns: u64) -> Self {
        Self {
            sec: (ns / 1_000_000_000).min(u64::from(u32::MAX)) as u32,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
    /// In nanoseconds.
    pub fn to_ns(self) -> u64 {
        u64::from(self.sec) * 1_000_000_000 + u64::from(self.nsec)
    }
}

/// A camera image, logged for people (Foxglove's image panel). The message *is* a
/// `foxglove.RawImage` in Foxglove's JSON encoding (its fields, `data` in base64) with
/// walkvision's header beside them; the schema name is Foxglove's so Foxglove shows it.
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraImage {
    /// Header.
    pub header: Header,
    /// Capture time of the image.
    pub timestamp: FoxgloveTime,
    /// Frame of the image: the camera's name.
    pub frame_id: String,
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Pixel encoding (`rgb8`, `mono8`).
    pub encoding: String,
    /// Bytes per row.
    pub step: u32,
    /// Pixels, row-major; base64 in JSON.
    #[serde(with = "base64_bytes")]
    pub data: Vec<u8>,
}

impl Message for CameraImage {
    const SCHEMA: &'static str = "foxglove.RawImage";
    const JSON_SCHEMA: &'static str = concat!(
        r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"foxglove.RawImage","description":"A raw image (walkvision header beside Foxglove's fields)","type":"object","properties":{"header":{"type":"object"},"timestamp":"#,
        r#"{"type":"object","title":"time","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}}"#,
        r#","frame_id":{"type":"string"},"width":{"type":"integer","minimum":0},"height":{"type":"integer","minimum":0},"encoding":{"type":"string"},"step":{"type":"integer","minimum":0},"data":{"type":"string","contentEncoding":"base64"}}}"#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, topic: &'static str) -> Result<()> {
        max_len(topic, "data", self.data.len(), MAX_IMAGE_BYTES)?;
        let channels = match self.encoding.as_str() {
            "rgb8" | "bgr8" => 3,
            "mono8" => 1,
            _ => {
                return Err(RuntimeError::Malformed {
                    topic,
                    reason: format!("encoding {:?} (rgb8, bgr8 or mono8)", self.encoding),
                });
            }
        };
        let row = self.width as usize * channels;
        if (self.step as usize) < row {
            return Err(RuntimeError::BadLength {
                topic,
                field: "step",
                expected: row,
                found: self.step as usize,
            });
        }
        let n = self.step as usize * self.height as usize;
        if self.data.len() != n {
            return Err(RuntimeError::BadLength {
                topic,
                field: "data",
                expected: n,
                found: self.data.len(),
            });
        }
        Ok(())
    }
}

/// A camera's calibration as Foxglove's `foxglove.CameraCalibration` (JSON encoding;
/// the fields of ROS `sensor_msgs/CameraInfo`), with walkvision's header beside them.
/// Published with each logged image of the camera.
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraCalibration {
    /// Header.
    pub header: Header,
    /// Capture time of the image it goes with.
    pub timestamp: FoxgloveTime,
    /// Frame: the camera's name.
    pub frame_id: String,
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Distortion model (`plumb_bob`).
    pub distortion_model: String,
    /// Distortion coefficients `[k1, k2, p1, p2, k3]`.
    #[serde(rename = "D")]
    pub d: Vec<f64>,
    /// Intrinsic matrix K, row-major 3x3.
    #[serde(rename = "K")]
    pub k: [f64; 9],
    /// Rectification rotation R, row-major 3x3.
    #[serde(rename = "R")]
    pub r: [f64; 9],
    /// Projection matrix P of the rectified image, row-major 3x4.
    #[serde(rename = "P")]
    pub p: [f64; 12],
}

impl Message for CameraCalibration {
    const SCHEMA: &'static str = "foxglove.CameraCalibration";
    const JSON_SCHEMA: &'static str = concat!(
        r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"foxglove.CameraCalibration","description":"Camera calibration (walkvision header beside Foxglove's fields)","type":"object","properties":{"header":{"type":"object"},"timestamp":"#,
        r#"{"type":"object","title":"time","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}}"#,
        r#","frame_id":{"type":"string"},"width":{"type":"integer","minimum":0},"height":{"type":"integer","minimum":0},"distortion_model":{"type":"string"},"D":{"type":"array","items":{"type":"number"}},"K":{"type":"array","items":{"type":"number"},"minItems":9,"maxItems":9},"R":{"type":"array","items":{"type":"number"},"minItems":9,"maxItems":9},"P":{"type":"array","items":{"type":"number"},"minItems":12,"maxItems":12}}}"#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, topic: &'static str) -> Result<()> {
        max_len(topic, "D", self.d.len(), 16)?;
        finite(topic, "D", &self.d)?;
        finite(topic, "K", &self.k)?;
        finite(topic, "R", &self.r)?;
        finite(topic, "P", &self.p)
    }
}

// ---------------------------------------------------------------------------------------
// Foxglove overlays of the LLVS: annotations on the logged images and the point cloud.

/// Largest number of each kind of annotation in one [`ImageAnnotations`].
pub const MAX_ANNOTATIONS: usize = 256;

/// A colour as Foxglove's `foxglove.Color`: components in `[0, 1]`.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FoxgloveColor {
    /// Red.
    pub r: f64,
    /// Green.
    pub g: f64,
    /// Blue.
    pub b: f64,
    /// Alpha (opacity).
    pub a: f64,
}

impl FoxgloveColor {
    /// A colour from its components.
    pub const fn new(r: f64, g: f64, b: f64, a: f64) -> Self {
        Self { r, g, b, a }
    }
    fn components(&self) -> [f64; 4] {
        [self.r, self.g, self.b, self.a]
    }
}

/// A point of an image as Foxglove's `foxglove.Point2`: pixels, with the origin at the
/// **top-left corner** of the top-left pixel (so the centre of walkvision's pixel `(u, v)`,
/// whose centre is at integer coordinates, is `(u + 0.5, v + 0.5)`).
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FoxglovePoint2 {
    /// x (px, to the right).
    pub x: f64,
    /// y (px, down).
    pub y: f64,
}

impl FoxglovePoint2 {
    /// The Foxglove point of walkvision's pixel coordinates `(u, v)` (pixel centres at
    /// integers): `(u + 0.5, v + 0.5)`.
    pub fn from_pixel(u: f64, v: f64) -> Self {
        Self {
            x: u + 0.5,
            y: v + 0.5,
        }
    }
    /// Back to walkvision's pixel coordinates.
    pub fn to_pixel(self) -> [f64; 2] {
        [self.x - 0.5, self.y - 0.5]
    }
}

/// `foxglove.CircleAnnotation`: a circle drawn on an image.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CircleAnnotation {
    /// Time stamp: that of the image it belongs to.
    pub timestamp: FoxgloveTime,
    /// Centre ([`FoxglovePoint2`] convention).
    pub position: FoxglovePoint2,
    /// Diameter (px).
    pub diameter: f64,
    /// Line thickness (px).
    pub thickness: f64,
    /// Fill colour (alpha 0: not filled).
    pub fill_color: FoxgloveColor,
    /// Outline colour.
    pub outline_color: FoxgloveColor,
}

/// Kinds of [`PointsAnnotation`] (Foxglove's `PointsAnnotationType`, an integer in JSON).
pub mod points_type {
    /// Individual points.
    pub const POINTS: u8 = 1;
    /// A closed polygon.
    pub const LINE_LOOP: u8 = 2;
    /// An open polyline.
    pub const LINE_STRIP: u8 = 3;
    /// Independent segments (pairs of points).
    pub const LINE_LIST: u8 = 4;
}

/// `foxglove.PointsAnnotation`: points or lines drawn on an image.
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PointsAnnotation {
    /// Time stamp: that of the image it belongs to.
    pub timestamp: FoxgloveTime,
    /// Kind ([`points_type`]).
    #[serde(rename = "type")]
    pub kind: u8,
    /// The points ([`FoxglovePoint2`] convention).
    pub points: Vec<FoxglovePoint2>,
    /// Colour of the points or lines.
    pub outline_color: FoxgloveColor,
    /// Per-point colours (empty: `outline_color` for all).
    pub outline_colors: Vec<FoxgloveColor>,
    /// Fill colour of a closed polygon.
    pub fill_color: FoxgloveColor,
    /// Size of the points or thickness of the lines (px).
    pub thickness: f64,
}

/// `foxglove.TextAnnotation`: text drawn on an image.
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TextAnnotation {
    /// Time stamp: that of the image it belongs to.
    pub timestamp: FoxgloveTime,
    /// Bottom-left origin of the text ([`FoxglovePoint2`] convention).
    pub position: FoxglovePoint2,
    /// The text.
    pub text: String,
    /// Font size (px).
    pub font_size: f64,
    /// Text colour.
    pub text_color: FoxgloveColor,
    /// Background colour.
    pub background_color: FoxgloveColor,
}

reuse_clone!(PointsAnnotation {
    timestamp,
    kind,
    points,
    outline_color,
    outline_colors,
    fill_color,
    thickness
});
reuse_clone!(TextAnnotation {
    timestamp,
    position,
    text,
    font_size,
    text_color,
    background_color
});
reuse_clone!(ImageAnnotations {
    header,
    circles,
    points,
    texts
});

/// Overlays of one logged camera image as Foxglove's `foxglove.ImageAnnotations` (JSON
/// encoding), with walkvision's header beside them: the LLVS draws the ball it detected
/// (the image circle, the sphere centre's projection, its distance) on `annotations_left`
/// / `annotations_right`, every annotation stamped with the image's `timestamp`, so that
/// Foxglove's image panel shows it on that image. Empty lists: nothing detected.
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ImageAnnotations {
    /// Header.
    pub header: Header,
    /// Circles.
    pub circles: Vec<CircleAnnotation>,
    /// Points and lines.
    pub points: Vec<PointsAnnotation>,
    /// Texts.
    pub texts: Vec<TextAnnotation>,
}

fn check_colors(topic: &'static str, field: &'static str, cs: &[FoxgloveColor]) -> Result<()> {
    for c in cs {
        finite(topic, field, &c.components())?;
    }
    Ok(())
}

fn check_points(topic: &'static str, field: &'static str, ps: &[FoxglovePoint2]) -> Result<()> {
    for p in ps {
        finite(topic, field, &[p.x, p.y])?;
    }
    Ok(())
}

/// `foxglove.Color` and `foxglove.Point2` JSON Schemas (inlined where they are used).
macro_rules! fox_color {
    () => {
        r#"{"title":"foxglove.Color","type":"object","properties":{"r":{"type":"number"},"g":{"type":"number"},"b":{"type":"number"},"a":{"type":"number"}}}"#
    };
}
macro_rules! fox_point2 {
    () => {
        r#"{"title":"foxglove.Point2","type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"}}}"#
    };
}
macro_rules! fox_time {
    () => {
        r#"{"type":"object","title":"time","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}}"#
    };
}

impl Message for ImageAnnotations {
    const SCHEMA: &'static str = "foxglove.ImageAnnotations";
    const JSON_SCHEMA: &'static str = concat!(
        r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"foxglove.ImageAnnotations","description":"Annotations of an image (walkvision header beside Foxglove's fields)","type":"object","properties":{"header":{"type":"object"},"#,
        r#""circles":{"type":"array","items":{"title":"foxglove.CircleAnnotation","type":"object","properties":{"timestamp":"#,
        fox_time!(),
        r#","position":"#,
        fox_point2!(),
        r#","diameter":{"type":"number"},"thickness":{"type":"number"},"fill_color":"#,
        fox_color!(),
        r#","outline_color":"#,
        fox_color!(),
        r#"}}},"points":{"type":"array","items":{"title":"foxglove.PointsAnnotation","type":"object","properties":{"timestamp":"#,
        fox_time!(),
        r#","type":{"title":"foxglove.PointsAnnotationType","type":"integer","oneOf":[{"title":"UNKNOWN","const":0},{"title":"POINTS","const":1},{"title":"LINE_LOOP","const":2},{"title":"LINE_STRIP","const":3},{"title":"LINE_LIST","const":4}]},"points":{"type":"array","items":"#,
        fox_point2!(),
        r#"},"outline_color":"#,
        fox_color!(),
        r#","outline_colors":{"type":"array","items":"#,
        fox_color!(),
        r#"},"fill_color":"#,
        fox_color!(),
        r#","thickness":{"type":"number"}}}},"texts":{"type":"array","items":{"title":"foxglove.TextAnnotation","type":"object","properties":{"timestamp":"#,
        fox_time!(),
        r#","position":"#,
        fox_point2!(),
        r#","text":{"type":"string"},"font_size":{"type":"number"},"text_color":"#,
        fox_color!(),
        r#","background_color":"#,
        fox_color!(),
        r#"}}}}}"#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, topic: &'static str) -> Result<()> {
        max_len(topic, "circles", self.circles.len(), MAX_ANNOTATIONS)?;
        max_len(topic, "points", self.points.len(), MAX_ANNOTATIONS)?;
        max_len(topic, "texts", self.texts.len(), MAX_ANNOTATIONS)?;
        for c in &self.circles {
            check_points(topic, "circles.position", &[c.position])?;
            finite(topic, "circles.diameter", &[c.diameter, c.thickness])?;
            check_colors(topic, "circles.color", &[c.fill_color, c.outline_color])?;
        }
        for p in &self.points {
            max_len(topic, "points.points", p.points.len(), MAX_ANNOTATIONS)?;
            same_len_or_empty(
                topic,
                "points.outline_colors",
                p.outline_colors.len(),
                p.points.len(),
            )?;
            if p.kind > points_type::LINE_LIST {
                return Err(RuntimeError::Malformed {
                    topic,
                    reason: format!("points annotation type {} (0 to 4)", p.kind),
                });
            }
            check_points(topic, "points.points", &p.points)?;
            check_colors(topic, "points.outline_colors", &p.outline_colors)?;
            check_colors(topic, "points.color", &[p.outline_color, p.fill_color])?;
            finite(topic, "points.thickness", &[p.thickness])?;
        }
        for t in &self.texts {
            max_len(topic, "texts.text", t.text.len(), 1024)?;
            check_points(topic, "texts.position", &[t.position])?;
            finite(topic, "texts.font_size", &[t.font_size])?;
            check_colors(topic, "texts.color", &[t.text_color, t.background_color])?;
        }
        Ok(())
    }
}

/// Numeric types of a [`PackedElementField`] (Foxglove's `NumericType`, an integer in
/// JSON).
pub mod numeric_type {
    /// Unsigned 8-bit integer.
    pub const UINT8: u8 = 1;
    /// 32-bit float (little-endian).
    pub const FLOAT32: u8 = 7;
}

/// `foxglove.PackedElementField`: one field of each element of a packed byte array.
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PackedElementField {
    /// Name (`x`, `y`, `z`, `red`, `green`, `blue`, `alpha`).
    pub name: String,
    /// Byte offset in the element.
    pub offset: u32,
    /// Type ([`numeric_type`]).
    #[serde(rename = "type")]
    pub kind: u8,
}

/// `foxglove.Vector3`.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FoxgloveVector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `foxglove.Quaternion` (note the order of Foxglove's fields: x, y, z, w).
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FoxgloveQuaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for FoxgloveQuaternion {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `foxglove.Pose`.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FoxglovePose {
    /// Position.
    pub position: FoxgloveVector3,
    /// Orientation.
    pub orientation: FoxgloveQuaternion,
}

reuse_clone!(PackedElementField { name, offset, kind });
reuse_clone!(PointCloud {
    header,
    timestamp,
    frame_id,
    pose,
    point_stride,
    fields,
    data
});

/// A point cloud as Foxglove's `foxglove.PointCloud` (JSON encoding, `data` in base64),
/// with walkvision's header beside it: the LLVS publishes the disparity map's points on
/// `cloud` at the disparity rate, in the left rectified optical frame (`frame_id` = the
/// left camera's name), each point `x, y, z` (float32, m) and the left image's colour
/// `red, green, blue, alpha` (uint8): 16 bytes per point.
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PointCloud {
    /// Header.
    pub header: Header,
    /// Capture time of the image pair.
    pub timestamp: FoxgloveTime,
    /// Frame of the points.
    pub frame_id: String,
    /// Origin of the cloud in that frame (identity here).
    pub pose: FoxglovePose,
    /// Bytes per point.
    pub point_stride: u32,
    /// Fields of each point.
    pub fields: Vec<PackedElementField>,
    /// Points; base64 in JSON.
    #[serde(with = "base64_bytes")]
    pub data: Vec<u8>,
}

impl Message for PointCloud {
    const SCHEMA: &'static str = "foxglove.PointCloud";
    const JSON_SCHEMA: &'static str = concat!(
        r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"foxglove.PointCloud","description":"A point cloud (walkvision header beside Foxglove's fields)","type":"object","properties":{"header":{"type":"object"},"timestamp":"#,
        fox_time!(),
        r#","frame_id":{"type":"string"},"pose":{"title":"foxglove.Pose","type":"object","properties":{"position":{"title":"foxglove.Vector3","type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"orientation":{"title":"foxglove.Quaternion","type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}},"point_stride":{"type":"integer","minimum":0},"fields":{"type":"array","items":{"title":"foxglove.PackedElementField","type":"object","properties":{"name":{"type":"string"},"offset":{"type":"integer","minimum":0},"type":{"title":"foxglove.NumericType","type":"integer","oneOf":[{"title":"UNKNOWN","const":0},{"title":"UINT8","const":1},{"title":"INT8","const":2},{"title":"UINT16","const":3},{"title":"INT16","const":4},{"title":"UINT32","const":5},{"title":"INT32","const":6},{"title":"FLOAT32","const":7},{"title":"FLOAT64","const":8}]}}}},"data":{"type":"string","contentEncoding":"base64"}}}"#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, topic: &'static str) -> Result<()> {
        let stride = self.point_stride as usize;
        max_len(
            topic,
            "data",
            self.data.len(),
            MAX_CLOUD_POINTS * stride.max(1),
        )?;
        max_len(topic, "fields", self.fields.len(), 16)?;
        let p = &self.pose;
        finite(
            topic,
            "pose",
            &[
                p.position.x,
                p.position.y,
                p.position.z,
                p.orientation.x,
                p.orientation.y,
                p.orientation.z,
                p.orientation.w,
            ],
        )?;
        if stride == 0 || !self.data.len().is_multiple_of(stride) {
            return Err(RuntimeError::Malformed {
                topic,
                reason: format!(
                    "{} bytes of data are not a whole number of {stride}-byte points",
                    self.data.len()
                ),
            });
        }
        for f in &self.fields {
            let size = match f.kind {
                numeric_type::UINT8 | 2 => 1,
                3 | 4 => 2,
                5 | 6 | numeric_type::FLOAT32 => 4,
                8 => 8,
                k => {
                    return Err(RuntimeError::Malformed {
                        topic,
                        reason: format!("field {:?}: numeric type {k} (1 to 8)", f.name),
                    });
                }
            };
            if f.offset as usize + size > stride {
                return Err(RuntimeError::Malformed {
                    topic,
                    reason: format!(
                        "field {:?} at byte {} does not fit a {stride}-byte point",
                        f.name, f.offset
                    ),
                });
            }
        }
        Ok(())
    }
}

/// Serde of a byte vector as a base64 string (RFC 4648, standard alphabet, padded), as
/// Foxglove's JSON encoding writes `bytes` fields. Encoding streams into the serializer
/// (no intermediate string).
pub mod base64_bytes {
    use serde::{Deserializer, Serializer, de};

    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

    struct Encoded<'a>(&'a [u8]);

    impl std::fmt::Display for Encoded<'_> {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            let mut out = [0u8; 256];
            for chunk in self.0.chunks(192) {
                let mut n = 0;
                for g in chunk.chunks(3) {
                    let b = [g[0], *g.get(1).unwrap_or(&0), *g.get(2).unwrap_or(&0)];
                    let x = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
                    for k in 0..4 {
                        out[n + k] = if k <= g.len() {
                            ALPHABET[((x >> (18 - 6 * k)) & 63) as usize]
                        } else {
                            b'='
                        };
                    }
                    n += 4;
                }
                // The alphabet is ASCII.
                f.write_str(std::str::from_utf8(&out[..n]).map_err(|_| std::fmt::Error)?)?;
            }
            Ok(())
        }
    }

    /// Encodes `bytes` as a base64 string.
    pub fn serialize<S: Serializer>(bytes: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&Encoded(bytes))
    }

    /// `bytes` as base64 text into `out` (cleared first).
    pub fn encode(bytes: &[u8], out: &mut String) {
        use std::fmt::Write;
        out.clear();
        let _ = write!(out, "{}", Encoded(bytes));
    }

    /// Decodes base64 text; `None` for a character outside the alphabet, misplaced
    /// padding or a length that is not a multiple of 4.
    pub fn decode(text: &[u8]) -> Option<Vec<u8>> {
        if !text.len().is_multiple_of(4) {
            return None;
        }
        let value = |c: u8| -> Option<u32> {
            Some(match c {
                b'A'..=b'Z' => c - b'A',
                b'a'..=b'z' => c - b'a' + 26,
                b'0'..=b'9' => c - b'0' + 52,
                b'+' => 62,
                b'/' => 63,
                _ => return None,
            } as u32)
        };
        let mut out = Vec::with_capacity(text.len() / 4 * 3);
        let groups = text.len() / 4;
        for (i, g) in text.chunks(4).enumerate() {
            let pad = g.iter().rev().take_while(|&&c| c == b'=').count();
            if pad > 2 || (pad > 0 && i + 1 != groups) {
                return None;
            }
            let mut x = 0u32;
            for &c in &g[..4 - pad] {
                x = (x << 6) | value(c)?;
            }
            x <<= 6 * pad as u32;
            let b = [(x >> 16) as u8, (x >> 8) as u8, x as u8];
            out.extend_from_slice(&b[..3 - pad]);
        }
        Some(out)
    }

    /// Decodes a base64 string.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        struct V;
        impl de::Visitor<'_> for V {
            type Value = Vec<u8>;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a base64 string")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Vec<u8>, E> {
                decode(v.as_bytes()).ok_or_else(|| E::custom("invalid base64"))
            }
        }
        d.deserialize_str(V)
    }
}

// ---------------------------------------------------------------------------------------
// The grasp while walking (the `grasp-motion` and `grasp-referee` components).

/// Number of grasp tasks reported in a [`GraspStatus`] ([`GRASP_TASKS`]).
pub const N_GRASP_TASKS: usize = 5;

/// Names of the grasp tasks, in the order of [`GraspStatus::active`] and
/// [`GraspStatus::task_errors`].
pub const GRASP_TASKS: [&str; N_GRASP_TASKS] = [
    "gaze",
    "chest",
    "finger",
    "gripper_position",
    "gripper_orientation",
];

reuse_clone!(GraspStatus {
    header,
    time,
    phase,
    phase_changed,
    active,
    task_errors,
    failed_attempts,
    last_failure,
    gripper_error,
    ball_tracked,
    ball_estimate,
    detection_age_s,
    latency_s,
    velocity_change,
    switch_change,
    velocity_norm,
    com_error,
    feet_error
});

/// Status of the grasp while walking, published by the `grasp-motion` component at its
/// control rate (200 Hz), one per joint command.
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GraspStatus {
    /// Header.
    pub header: Header,
    /// Control time of the tick (s, from the component's start).
    pub time: f64,
    /// Grasp phase: `searching`, `tracking`, `approaching`, `closing`, `holding`,
    /// `retreating` or `failed`.
    pub phase: String,
    /// Whether the phase changed at this tick.
    pub phase_changed: bool,
    /// Whether each grasp task is in the stack, in the order of [`GRASP_TASKS`].
    pub active: [bool; N_GRASP_TASKS],
    /// Norm of each grasp task's error (rad or m), same order (an inactive task's too).
    pub task_errors: [f64; N_GRASP_TASKS],
    /// Grasp attempts that failed so far.
    pub failed_attempts: u32,
    /// Cause of the last failure: empty, `missed`, `no_torque`, `no_contact`, `dropped`.
    pub last_failure: String,
    /// Distance from the grasp point to its target while approaching or closing (m).
    #[serde(default)]
    pub gripper_error: Option<f64>,
    /// Whether the ball is tracked (a filter estimate exists).
    pub ball_tracked: bool,
    /// The ball's estimate predicted to `time`, world frame (m); zeros when not tracked.
    pub ball_estimate: [f64; 3],
    /// Time since the capture of the latest detection the tracker used (s).
    #[serde(default)]
    pub detection_age_s: Option<f64>,
    /// Capture-to-command latency (s) of a detection first used by this tick's command.
    #[serde(default)]
    pub latency_s: Option<f64>,
    /// Largest change of a joint-velocity component since the previous tick (rad/s or
    /// m/s).
    pub velocity_change: f64,
    /// Largest change of a joint-velocity component since the previous tick beyond the
    /// plain walk's own change at this tick (the same walk through the stack with no other
    /// task, computed alongside): what the grasp's tasks and their switches add to the
    /// walk (rad/s or m/s). The walk's own smooth ramps (a knee's 24 rad/s^2) cancel.
    pub switch_change: f64,
    /// Norm of the stack's joint velocity (rad/s, m/s mixed).
    pub velocity_norm: f64,
    /// Horizontal distance of the command's CoM from the walk's reference (m).
    pub com_error: f64,
    /// Largest distance of a commanded sole from the walk's reference (m).
    pub feet_error: f64,
}

impl Message for GraspStatus {
    const SCHEMA: &'static str = "walkvision.GraspStatus";
    const JSON_SCHEMA: &'static str = json_schema!(
        "walkvision.GraspStatus",
        r#""time":{"type":"number"},"phase":{"type":"string","enum":["searching","tracking","approaching","closing","holding","retreating","failed"]},"phase_changed":{"type":"boolean"},"active":{"type":"array","items":{"type":"boolean"},"minItems":5,"maxItems":5},"task_errors":{"type":"array","items":{"type":"number"},"minItems":5,"maxItems":5},"failed_attempts":{"type":"integer"},"last_failure":{"type":"string"},"gripper_error":{"type":["number","null"]},"ball_tracked":{"type":"boolean"},"ball_estimate":{"type":"array","items":{"type":"number"},"minItems":3,"maxItems":3},"detection_age_s":{"type":["number","null"]},"latency_s":{"type":["number","null"]},"velocity_change":{"type":"number"},"switch_change":{"type":"number"},"velocity_norm":{"type":"number"},"com_error":{"type":"number"},"feet_error":{"type":"number"}"#,
        r#""time","phase","phase_changed","active","task_errors","failed_attempts","last_failure","ball_tracked","ball_estimate","velocity_change","switch_change","velocity_norm","com_error","feet_error""#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, topic: &'static str) -> Result<()> {
        finite(topic, "time", &[self.time])?;
        finite(topic, "task_errors", &self.task_errors)?;
        finite(topic, "ball_estimate", &self.ball_estimate)?;
        for (field, v) in [
            ("gripper_error", self.gripper_error),
            ("detection_age_s", self.detection_age_s),
            ("latency_s", self.latency_s),
        ] {
            if let Some(v) = v {
                finite(topic, field, &[v])?;
            }
        }
        finite(
            topic,
            "velocity_change",
            &[
                self.velocity_change,
                self.switch_change,
                self.velocity_norm,
                self.com_error,
                self.feet_error,
            ],
        )
    }
}

reuse_clone!(SceneCommand {
    header,
    object,
    cut_tether
});

/// Simulation only: an experimenter's action on the scene, applied by the simulated
/// robot (`sim-robot`) at its next tick; a real robot ignores it.
#[derive(Serialize, Deserialize, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneCommand {
    /// Header.
    pub header: Header,
    /// Name of the scene's free `[[object]]` acted on.
    pub object: String,
    /// Cut the object's string (`[object.tether]`): from then on it is free.
    pub cut_tether: bool,
}

impl Message for SceneCommand {
    const SCHEMA: &'static str = "walkvision.SceneCommand";
    const JSON_SCHEMA: &'static str = json_schema!(
        "walkvision.SceneCommand",
        r#""object":{"type":"string"},"cut_tether":{"type":"boolean"}"#,
        r#""object","cut_tether""#
    );
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn check_body(&self, topic: &'static str) -> Result<()> {
        max_len(topic, "object", self.object.len(), 256)
    }
}

/// Decodes and validates a JSON payload. Never panics on hostile input.
pub fn decode<M: Message>(topic: &'static str, robot: &str, bytes: &[u8]) -> Result<M> {
    let m: M = serde_json::from_slice(bytes).map_err(|e| RuntimeError::Malformed {
        topic,
        reason: e.to_string(),
    })?;
    m.validate(topic, robot)?;
    Ok(m)
}

/// Encodes a message as JSON into `buf` (cleared first; its capacity is reused).
pub fn encode_into<M: Message>(m: &M, buf: &mut Vec<u8>) {
    buf.clear();
    // Serialising plain structs of numbers and strings into a Vec cannot fail.
    let _ = serde_json::to_writer(&mut *buf, m);
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn base64_matches_the_rfc_4648_test_vectors() {
        let cases = [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ];
        let mut s = String::new();
        for (plain, coded) in cases {
            base64_bytes::encode(plain.as_bytes(), &mut s);
            assert_eq!(s, coded);
            assert_eq!(
                base64_bytes::decode(coded.as_bytes()).unwrap(),
                plain.as_bytes()
            );
        }
        for bad in ["Zg=", "Zg==Zg==", "Z===", "Zm9v!A==", "=Zm9"] {
            assert!(base64_bytes::decode(bad.as_bytes()).is_none(), "{bad}");
        }
    }

    proptest! {
        #[test]
        fn base64_round_trips(data in proptest::collection::vec(any::<u8>(), 0..1000)) {
            let mut s = String::new();
            base64_bytes::encode(&data, &mut s);
            prop_assert_eq!(s.len(), data.len().div_ceil(3) * 4);
            prop_assert_eq!(base64_bytes::decode(s.as_bytes()).unwrap(), data);
        }
    }

    #[test]
    fn camera_images_round_trip_as_json_and_are_checked() {
        let mut m = CameraImage {
            timestamp: FoxgloveTime::from_ns(1_500_000_001),
            frame_id: "left".into(),
            width: 2,
            height: 2,
            encoding: "rgb8".into(),
            step: 6,
            data: (0..12).collect(),
            ..CameraImage::default()
        };
        m.header.schema = CameraImage::SCHEMA.into();
        m.header.version = SCHEMA_VERSION;
        m.header.robot = "hrp2".into();
        let mut buf = Vec::new();
        encode_into(&m, &mut buf);
        let v: serde_json::Value = serde_json::from_slice(&buf).unwrap();
        assert_eq!(v["data"], "AAECAwQFBgcICQoL");
        assert_eq!(v["timestamp"]["sec"], 1);
        assert_eq!(v["timestamp"]["nsec"], 500_000_001);
        let back: CameraImage = decode("image_left", "hrp2", &buf).unwrap();
        assert_eq!(back, m);
        m.data.pop();
        let e = m.check_body("image_left").unwrap_err().to_string();
        assert!(e.contains("data"), "{e}");
        m.data.push(0);
        m.encoding = "yuv422".into();
        let e = m.check_body("image_left").unwrap_err().to_string();
        assert!(e.contains("yuv422"), "{e}");
        // hostile base64 is a decoding error, never a panic
        let bad = String::from_utf8(buf)
            .unwrap()
            .replace("AAECAwQFBgcICQoL", "AA*=");
        assert!(decode::<CameraImage>("image_left", "hrp2", bad.as_bytes()).is_err());
    }

    #[test]
    fn vision_messages_reject_non_finite_values() {
        let b = BallDetection {
            position: [0.0, f64::NAN, 1.0],
            ..BallDetection::default()
        };
        assert!(b.check_body("ball").is_err());
        let d = DepthSummary {
            cloud: vec![[0.0, 0.0, f32::INFINITY]],
            ..DepthSummary::default()
        };
        let e = d.check_body("depth").unwrap_err().to_string();
        assert!(e.contains("cloud"), "{e}");
        assert!(DepthSummary::default().check_body("depth").is_ok());
        // the JSON schemas are valid JSON
        for s in [
            BallDetection::JSON_SCHEMA,
            DepthSummary::JSON_SCHEMA,
            CameraImage::JSON_SCHEMA,
            CameraCalibration::JSON_SCHEMA,
        ] {
            serde_json::from_str::<serde_json::Value>(s).unwrap();
        }
    }

    fn request(ids: &[u64]) -> FootstepRequest {
        FootstepRequest {
            header: Header {
                schema: FootstepRequest::SCHEMA.into(),
                version: SCHEMA_VERSION,
                robot: "r".into(),
                ..Header::default()
            },
            id: 1,
            mode: FootstepMode::Append,
            steps: ids
                .iter()
                .map(|&id| Footstep {
                    id,
                    ..Footstep::default()
                })
                .collect(),
        }
    }

    #[test]
    fn step_ids_must_be_positive_and_increasing() {
        assert!(request(&[1, 2, 5]).validate("footsteps", "r").is_ok());
        for (ids, bad, prev) in [(&[0u64][..], 0, 0), (&[3, 3], 3, 3), (&[4, 2], 2, 4)] {
            match request(ids).validate("footsteps", "r") {
                Err(RuntimeError::BadStepId { id, previous, .. }) => {
                    assert_eq!((id, previous), (bad, prev))
                }
                other => panic!("{ids:?}: {other:?}"),
            }
        }
    }

    #[test]
    fn a_request_without_ids_is_malformed() {
        let json = br#"{"header":{"schema":"walkvision.FootstepRequest","version":2,"robot":"r","stamp_ns":0,"seq":0},"mode":"append","steps":[{"foot":"left","x":0.0,"y":0.0,"yaw":0.0}]}"#;
        let e = decode::<FootstepRequest>("footsteps", "r", json).unwrap_err();
        assert!(e.to_string().contains("id"), "{e}");
    }

    fn stamped<M: Message>(mut m: M) -> M {
        let h = m.header_mut();
        h.schema = M::SCHEMA.into();
        h.version = SCHEMA_VERSION;
        h.robot = "hrp2".into();
        m
    }

    #[test]
    fn image_annotations_are_foxglove_json_and_are_checked() {
        let t = FoxgloveTime::from_ns(2_000_000_003);
        let m = stamped(ImageAnnotations {
            circles: vec![CircleAnnotation {
                timestamp: t,
                position: FoxglovePoint2::from_pixel(10.0, 20.0),
                diameter: 8.0,
                thickness: 2.0,
                fill_color: FoxgloveColor::default(),
                outline_color: FoxgloveColor::new(1.0, 0.0, 1.0, 1.0),
            }],
            points: vec![PointsAnnotation {
                timestamp: t,
                kind: points_type::POINTS,
                points: vec![FoxglovePoint2::from_pixel(10.5, 19.0)],
                thickness: 4.0,
                ..PointsAnnotation::default()
            }],
            texts: vec![TextAnnotation {
                timestamp: t,
                text: "ball".into(),
                ..TextAnnotation::default()
            }],
            ..ImageAnnotations::default()
        });
        let mut buf = Vec::new();
        encode_into(&m, &mut buf);
        let v: serde_json::Value = serde_json::from_slice(&buf).unwrap();
        // Foxglove's field names, pixel corners as the origin, enums as integers.
        assert_eq!(v["circles"][0]["position"]["x"], 10.5);
        assert_eq!(v["circles"][0]["position"]["y"], 20.5);
        assert_eq!(v["circles"][0]["outline_color"]["r"], 1.0);
        assert_eq!(v["points"][0]["type"], 1);
        assert_eq!(v["points"][0]["points"][0]["x"], 11.0);
        assert_eq!(v["texts"][0]["timestamp"]["nsec"], 3);
        let back: ImageAnnotations = decode("annotations_left", "hrp2", &buf).unwrap();
        assert_eq!(back, m);
        let schema: serde_json::Value =
            serde_json::from_str(ImageAnnotations::JSON_SCHEMA).unwrap();
        assert_eq!(schema["title"], "foxglove.ImageAnnotations");
        let mut bad = back.clone();
        bad.points[0].kind = 9;
        let e = bad.check_body("annotations_left").unwrap_err().to_string();
        assert!(e.contains("type 9"), "{e}");
        let mut bad = back.clone();
        bad.circles[0].diameter = f64::NAN;
        assert!(bad.check_body("annotations_left").is_err());
        let mut bad = back;
        bad.points[0].outline_colors = vec![FoxgloveColor::default(); 2];
        assert!(bad.check_body("annotations_left").is_err());
    }

    #[test]
    fn point_clouds_are_foxglove_json_and_are_checked() {
        let mut m = stamped(PointCloud {
            timestamp: FoxgloveTime::from_ns(7),
            frame_id: "left".into(),
            point_stride: 12,
            fields: ["x", "y", "z"]
                .iter()
                .enumerate()
                .map(|(i, n)| PackedElementField {
                    name: (*n).into(),
                    offset: 4 * i as u32,
                    kind: numeric_type::FLOAT32,
                })
                .collect(),
            data: [1.0f32, 2.0, 3.0]
                .iter()
                .flat_map(|x| x.to_le_bytes())
                .collect(),
            ..PointCloud::default()
        });
        let mut buf = Vec::new();
        encode_into(&m, &mut buf);
        let v: serde_json::Value = serde_json::from_slice(&buf).unwrap();
        assert_eq!(v["fields"][2]["type"], 7);
        assert_eq!(v["pose"]["orientation"]["w"], 1.0);
        assert!(v["data"].is_string());
        let back: PointCloud = decode("cloud", "hrp2", &buf).unwrap();
        assert_eq!(back, m);
        m.data.push(0);
        let e = m.check_body("cloud").unwrap_err().to_string();
        assert!(e.contains("13 bytes"), "{e}");
        m.data.pop();
        m.fields[2].offset = 10;
        let e = m.check_body("cloud").unwrap_err().to_string();
        assert!(e.contains("\"z\""), "{e}");
        m.fields[2].offset = 8;
        m.fields[2].kind = 0;
        assert!(m.check_body("cloud").is_err());
    }
}
