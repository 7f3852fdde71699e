//! The closed loop: the pattern generator's walk, the stabilizer and the simulated robot.
//!
//! Every control period `T` (the generator's, 5 ms): take the next planned sample, feed it
//! with the last sensor readings to the [`Stabilizer`] (unless disabled), send the
//! corrected joint targets (with the planned joint velocities as velocity targets) to the
//! simulator's servos, and run `T / dt` simulation steps. Both the planned and the
//! measured (true) motion are recorded, with the contact forces per foot and the ZMP
//! measured from the ankle F/T sensors, and summarised in [`Summary`].
//!
//! [`run`] generates the walk of a footstep plan with the pattern generator
//! ([`walk::generate`]) and replays it; [`run_trajectory`] replays any precomputed
//! trajectory of [`WalkSample`]s (e.g. a step-over motion, see [`crate::step_over`]) and
//! calls an observer after every simulation step.

use model::Se3;
use nalgebra::{DVector, Vector2, Vector3};
use serde::Serialize;
use sim::{Push, Simulator};
use walk::footsteps::sole_rect;
use walk::polygon::ConvexPolygon;
use walk::{PlanSpec, WalkParams, WalkSample};

use crate::{
    SolePlan, Stabilizer, StabilizerError, StabilizerInput, StabilizerParams, Support, Wrench,
};

/// Errors of a closed-loop run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ClosedLoopError {
    /// The pattern generator refused the plan.
    #[error("pattern generator: {0}")]
    Walk(#[from] walk::WalkError),
    /// The simulator failed.
    #[error("simulator: {0}")]
    Sim(#[from] sim::SimError),
    /// The stabilizer failed.
    #[error("stabilizer: {0}")]
    Stabilizer(#[from] StabilizerError),
    /// The scene has no robot.
    #[error("the scene has no robot")]
    NoRobot,
    /// The step-over planner refused the obstacle (before anything moved).
    #[error("step-over: {0}")]
    StepOver(#[from] walk::step_over::StepOverError),
    /// A trajectory to replay has no sample.
    #[error("the trajectory to replay is empty")]
    EmptyTrajectory,
}

/// One recorded row (planned or measured), in trajectory.csv's columns.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// Time (s).
    pub t: f64,
    /// Configuration (nq): base x y z qw qx qy qz, joints.
    pub q: DVector<f64>,
    /// CoM (world).
    pub com: Vector3<f64>,
    /// ZMP reference.
    pub zmp_ref: Vector2<f64>,
    /// ZMP (planned: the plan's multi-body ZMP; measured: from the F/T sensors, NaN when
    /// unloaded).
    pub zmp: Vector2<f64>,
    /// Support phase name (`double`, `left`, `right`).
    pub support: &'static str,
}

/// Contact forces per foot at one control tick.
#[derive(Clone, Debug, PartialEq)]
pub struct ContactRow {
    /// Time (s).
    pub t: f64,
    /// Total contact force on the right foot (world, N).
    pub right_force: Vector3<f64>,
    /// Total contact force on the left foot (world, N).
    pub left_force: Vector3<f64>,
    /// Centre of pressure of the right foot on the ground (NaN when unloaded).
    pub right_cop: Vector2<f64>,
    /// Centre of pressure of the left foot.
    pub left_cop: Vector2<f64>,
    /// ZMP from the (noisy) ankle F/T sensors, the feet's weight compensated.
    pub zmp_ft: Vector2<f64>,
    /// The true centre of pressure of both feet on the floor plane, from the simulator's
    /// contact forces (NaN when no foot is loaded): what `zmp_ft` measures.
    pub cop: Vector2<f64>,
}

/// The slip of one stance phase of one foot.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StanceSlip {
    /// `right` or `left`.
    pub foot: &'static str,
    /// Start of the stance (s).
    pub start: f64,
    /// End of the stance (s).
    pub end: f64,
    /// Largest horizontal displacement of the sole frame from its position at the start
    /// of the stance (m).
    pub slip: f64,
}

/// Result of a push.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PushResult {
    /// Force (world, N).
    pub force: [f64; 3],
    /// Start (s).
    pub start: f64,
    /// Duration (s).
    pub duration: f64,
    /// Whether the robot was standing at the end of the run.
    pub survived: bool,
}

/// The summary of a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// Whether the robot fell (CoM below 0.5 m, waist tilted more than 0.5 rad, or a body
    /// other than the feet touching something).
    pub fell: bool,
    /// Time of the fall (s), if any.
    pub fall_time: Option<f64>,
    /// Whether the stabilizer was on.
    pub stabilizer: bool,
    /// Simulated duration (s).
    pub duration: f64,
    /// Horizontal distance between the measured and planned waist at the end (m).
    pub final_waist_error: f64,
    /// Measured minus planned waist at the end (x, y, z) (m).
    pub final_waist_offset: [f64; 3],
    /// Slip of each stance phase.
    pub foot_slip: Vec<StanceSlip>,
    /// Largest slip over all stances (m).
    pub max_foot_slip: f64,
    /// Largest distance of the F/T-measured ZMP outside the planned support polygon (m;
    /// 0 when always inside).
    pub max_zmp_margin_violation: f64,
    /// Smallest margin of the F/T ZMP inside the support polygon (m; negative = outside).
    pub min_zmp_margin: f64,
    /// Largest distance of the true centre of pressure (simulator contact forces) outside
    /// the same support polygon (m; 0 when always inside).
    pub max_cop_margin_violation: f64,
    /// Ticks where the stabilizer's IK rejected the corrected pose.
    pub ik_failures: usize,
    /// Pushes applied.
    pub pushes: Vec<PushResult>,
    /// Wall-clock time of the simulation (s).
    pub wall_time: f64,
}

/// What to run.
#[derive(Clone, Debug)]
pub struct ClosedLoopConfig {
    /// Footstep plan.
    pub plan: PlanSpec,
    /// Pattern-generator parameters.
    pub walk: WalkParams,
    /// Stabilizer parameters; `None` = open loop.
    pub stabilizer: Option<StabilizerParams>,
    /// Stop after this simulated time (s); default: the walk's duration.
    pub duration: Option<f64>,
    /// Pushes.
    pub pushes: Vec<Push>,
    /// Keep recording rows (planned/measured/contacts); off for bisection runs.
    pub record: bool,
}

/// The recorded run.
#[derive(Clone, Debug)]
pub struct ClosedLoopRun {
    /// Planned rows.
    pub planned: Vec<Row>,
    /// Measured (true state) rows.
    pub measured: Vec<Row>,
    /// Contact rows.
    pub contacts: Vec<ContactRow>,
    /// Stabilizer diagnostics per tick (desired ZMP, CoM offset).
    pub diagnostics: Vec<crate::StabilizerOutput>,
    /// Summary.
    pub summary: Summary,
    /// Names of the actuated joints (CSV header).
    pub joint_names: Vec<String>,
}

fn support_of(s: walk::Support) -> Support {
    match s {
        walk::Support::Double => Support::Double,
        walk::Support::Left => Support::Left,
        walk::Support::Right => Support::Right,
    }
}

fn support_name(s: walk::Support) -> &'static str {
    match s {
        walk::Support::Double => "double",
        walk::Support::Left => "left",
        walk::Support::Right => "right",
    }
}

/// Vertical force (N) below which a foot's compensated F/T reading (weight and inertia of
/// the foot added back) is left out of the measured ZMP: a foot in the air reads noise
/// (1 N std) and what the compensation misses, which a lever of a step would turn into
/// millimetres of ZMP.
pub const FT_MIN_FOOT_FORCE: f64 = 10.0;

/// The specific force `a - g` (world) of the centre of mass of body `joint` (the foot
/// below an ankle sensor) in the state of the last readings: the kinematics of the
/// simulated robot (what encoder-based kinematics and its derivatives give a real robot,
/// here noise-free).
fn foot_specific_force(robot: &sim::Robot, joint: usize, gravity: Vector3<f64>) -> Vector3<f64> {
    if joint >= robot.data.a_gf.len() {
        return -gravity;
    }
    let p = robot.model.inertias[joint].lever;
    let (v, a) = (&robot.data.v[joint], &robot.data.a_gf[joint]);
    // Spatial to classical acceleration of the point p (body frame); `a_gf` already
    // contains `-g`.
    let acc = a.lin + a.ang.cross(&p) + v.ang.cross(&(v.lin + v.ang.cross(&p)));
    robot.data.omi[joint].rot * acc
}

/// The planned CoM height above the supporting soles (their mean height in double
/// support): the stabilizer's `z_c` for this tick. The step-over lowers the waist by
/// several centimetres; a walk on flat ground keeps it near the generator's `z_c`.
pub fn planned_com_height(s: &WalkSample) -> f64 {
    let ground = match s.support {
        walk::Support::Double => 0.5 * (s.right.z + s.left.z),
        walk::Support::Right => s.right.z,
        walk::Support::Left => s.left.z,
    };
    s.com.z - ground
}

fn sole_plan(f: &walk::FootPose) -> SolePlan {
    SolePlan {
        position: Vector3::new(f.x, f.y, f.z),
        yaw: f.yaw,
    }
}

/// How to run a precomputed trajectory (see [`run_trajectory`]).
#[derive(Clone, Debug)]
pub struct TrajectoryConfig {
    /// Pattern-generator parameters of the trajectory (control period `dt`, sole size for
    /// the support polygons).
    pub walk: WalkParams,
    /// Stabilizer parameters; `None` = open loop.
    pub stabilizer: Option<StabilizerParams>,
    /// Stop after this simulated time (s); default: the trajectory's duration.
    pub duration: Option<f64>,
    /// Pushes.
    pub pushes: Vec<Push>,
    /// Keep recording rows (planned/measured/contacts); off for bisection runs.
    pub record: bool,
}

impl ClosedLoopConfig {
    /// The part of the configuration that [`run_trajectory`] needs.
    pub fn trajectory_config(&self) -> TrajectoryConfig {
        TrajectoryConfig {
            walk: self.walk.clone(),
            stabilizer: self.stabilizer.clone(),
            duration: self.duration,
            pushes: self.pushes.clone(),
            record: self.record,
        }
    }
}

/// A planned trajectory to replay: one sample per control period `walk.dt`, starting at
/// the simulated robot's current posture.
#[derive(Clone, Copy, Debug)]
pub struct PlannedTrajectory<'a> {
    /// The samples (configuration, CoM with its velocity, ZMP reference, soles, support).
    pub samples: &'a [WalkSample],
    /// Cart-table CoM height `z_c` the trajectory was planned with (m): the stabilizer's
    /// LIPM height.
    pub com_height: f64,
}

/// Generate the walk of `cfg.plan` with the pattern generator ([`walk::generate`]) from
/// the simulated robot's posture, then run it with [`run_trajectory`].
///
/// # Errors
/// Pattern-generator, simulator or stabilizer errors.
pub fn run(sim: &mut Simulator, cfg: &ClosedLoopConfig) -> Result<ClosedLoopRun, ClosedLoopError> {
    let robot = sim.robot.as_ref().ok_or(ClosedLoopError::NoRobot)?;
    let traj = walk::generate(&robot.model, &cfg.walk, &cfg.plan, &robot.q)?;
    run_trajectory(
        sim,
        &PlannedTrajectory {
            samples: &traj.samples,
            com_height: traj.com_height,
        },
        &cfg.trajectory_config(),
        &mut |_| {},
    )
}

/// Run a precomputed trajectory on the simulator (whose robot must stand in the
/// trajectory's first posture) with the stabilizer of `cfg` (or open loop).
///
/// `observe` is called after every simulation step (every `sim.dt`) with the simulator,
/// for measurements the loop does not make itself (e.g. distances to an obstacle).
///
/// # Errors
/// An empty trajectory ([`ClosedLoopError::EmptyTrajectory`]), simulator or stabilizer
/// errors.
pub fn run_trajectory(
    sim: &mut Simulator,
    traj: &PlannedTrajectory<'_>,
    cfg: &TrajectoryConfig,
    observe: &mut dyn FnMut(&Simulator),
) -> Result<ClosedLoopRun, ClosedLoopError> {
    let wall = std::time::Instant::now();
    let robot = sim.robot.as_ref().ok_or(ClosedLoopError::NoRobot)?;
    let model = robot.model.clone();
    let q0 = robot.q.clone();
    let samples = traj.samples;
    if samples.is_empty() {
        return Err(ClosedLoopError::EmptyTrajectory);
    }
    if let Some(s) = samples.iter().find(|s| s.q.len() != model.nq) {
        return Err(ClosedLoopError::Sim(sim::SimError::Dimension {
            what: "trajectory configuration",
            expected: model.nq,
            got: s.q.len(),
        }));
    }
    let period = cfg.walk.dt;
    let substeps = ((period / sim.dt).round() as usize).max(1);
    let mut stab = match &cfg.stabilizer {
        Some(p) => {
            let mut p = p.clone();
            p.dt = period;
            p.com_height = traj.com_height;
            Some(Stabilizer::new(&model, &p)?)
        }
        None => None,
    };
    for p in &cfg.pushes {
        sim.pushes.push(*p);
    }
    let duration = cfg.duration.unwrap_or(samples.len() as f64 * period);
    let nticks = (duration / period).round() as usize;
    let fr = model.frame_id("r_sole").ok_or(sim::SimError::UnknownName {
        what: "frame",
        name: "r_sole".into(),
    })?;
    let fl = model.frame_id("l_sole").ok_or(sim::SimError::UnknownName {
        what: "frame",
        name: "l_sole".into(),
    })?;
    let ft_r = model.frame_id("r_ankle_ft");
    let ft_l = model.frame_id("l_ankle_ft");
    let foot_joints = [model.frames[fr].parent_joint, model.frames[fl].parent_joint];
    let joint_names: Vec<String> = model.actuated_joint_names().map(str::to_string).collect();
    let mut planned = Vec::new();
    let mut measured = Vec::new();
    let mut contacts = Vec::new();
    let mut diagnostics = Vec::new();
    let mut v_ref = DVector::zeros(model.nv);
    let mut q_cmd = q0.clone();
    let mut fell = false;
    let mut fall_time = None;
    let mut slips = Vec::new();
    let mut stance_start: [Option<(f64, Vector2<f64>, f64)>; 2] = [None, None];
    let mut max_violation: f64 = 0.0;
    let mut max_cop_violation: f64 = 0.0;
    let loads = [
        crate::SensorLoad::of_frame(&model, "r_ankle_ft").ok(),
        crate::SensorLoad::of_frame(&model, "l_ankle_ft").ok(),
    ];
    let gravity = sim.gravity;
    let mut min_margin = f64::INFINITY;
    let mut last_sample: &WalkSample = &samples[0];
    let mut gyro_mean = Vector3::zeros();
    let mut accel_mean = Vector3::zeros();
    let mut ft_mean = [Wrench::default(); 2];
    for k in 0..nticks {
        let s = &samples[k.min(samples.len() - 1)];
        let s_next = &samples[(k + 1).min(samples.len() - 1)];
        last_sample = s;
        // Planned joint velocities as velocity targets.
        {
            let robot = sim.robot.as_ref().ok_or(ClosedLoopError::NoRobot)?;
            for &j in &robot.actuated {
                let (iq, iv) = (model.idx_q[j], model.idx_v[j]);
                v_ref[iv] = if k + 1 < samples.len() {
                    (s_next.q[iq] - s.q[iq]) / period
                } else {
                    0.0
                };
            }
        }
        match stab.as_mut() {
            Some(st) if k > 0 => {
                let input = StabilizerInput {
                    q_plan: &s.q,
                    com: s.com,
                    com_vel: s.com_vel,
                    zmp_ref: s.zmp_ref,
                    right: sole_plan(&s.right),
                    left: sole_plan(&s.left),
                    support: support_of(s.support),
                    com_height: st
                        .params()
                        .follow_planned_com_height
                        .then(|| planned_com_height(s)),
                    ft_right: ft_mean[0],
                    ft_left: ft_mean[1],
                    gyro: gyro_mean,
                    accel: accel_mean,
                };
                q_cmd.copy_from(st.tick(&input)?);
                if cfg.record {
                    diagnostics.push(*st.output());
                }
            }
            _ => q_cmd.copy_from(&s.q),
        }
        sim.set_joint_targets(&q_cmd, Some(&v_ref))?;
        // The sensors as the controller receives them: the mean of the 1 kHz samples over
        // the control period (a single instantaneous sample aliases the contact
        // vibrations; integrating such gyro samples drifted by 1.5 deg over a walk).
        gyro_mean = Vector3::zeros();
        accel_mean = Vector3::zeros();
        ft_mean = [Wrench::default(); 2];
        let w = 1.0 / substeps as f64;
        for _ in 0..substeps {
            sim.step();
            let r = &sim.readings;
            gyro_mean += r.imu.gyro * w;
            accel_mean += r.imu.accel * w;
            for (m, f) in ft_mean.iter_mut().zip(&r.ft) {
                m.force += f.force * w;
                m.torque += f.torque * w;
            }
            observe(sim);
        }
        // Measurements after the control period. The F/T sensor poses first: `data` still
        // holds the kinematics of the state the last readings were taken in (`com()` below
        // moves it to the new state).
        let robot = sim.robot.as_mut().ok_or(ClosedLoopError::NoRobot)?;
        // ZMP from the F/T sensors (noisy), at the measured sensor poses, each foot's weight
        // below its sensor added back (the sensor does not weigh it).
        let mut sensors = [Se3::identity(); 2];
        let mut wrenches = [Wrench::default(); 2];
        for (i, f) in [ft_r, ft_l].iter().enumerate() {
            if let (Some(f), Some(load)) = (f, &loads[i]) {
                sensors[i] = robot.frame_placement(*f);
                let w = Wrench {
                    force: sim.readings.ft[i].force,
                    torque: sim.readings.ft[i].torque,
                };
                let sf = foot_specific_force(robot, foot_joints[i], gravity);
                wrenches[i] = load.contact_wrench(&sensors[i], &w, &sf);
            }
        }
        let zmp_ft = crate::zmp_from_wrenches(&sensors, &wrenches, 0.0, FT_MIN_FOOT_FORCE)
            .unwrap_or(Vector2::new(f64::NAN, f64::NAN));
        let com = robot.com();
        let t = sim.time;
        let sole_w = [
            robot.frame_placement(fr).trans,
            robot.frame_placement(fl).trans,
        ];
        let waist = robot.q.fixed_rows::<3>(0).into_owned();
        let qb = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            robot.q[3], robot.q[4], robot.q[5], robot.q[6],
        ));
        let tilt = (qb * Vector3::z()).angle(&Vector3::z());
        // Support polygon of the loaded feet (measured sole poses, contact force > 30 N)
        // and the margin of the F/T-measured ZMP.
        let fz_feet = [
            sim.robot_contact_wrench[foot_joints[0]].lin.z,
            sim.robot_contact_wrench[foot_joints[1]].lin.z,
        ];
        let cop = {
            let w =
                sim.robot_contact_wrench[foot_joints[0]] + sim.robot_contact_wrench[foot_joints[1]];
            if w.lin.z > 1.0 {
                Vector2::new(-w.ang.y / w.lin.z, w.ang.x / w.lin.z)
            } else {
                Vector2::new(f64::NAN, f64::NAN)
            }
        };
        {
            let robot = sim.robot.as_ref().ok_or(ClosedLoopError::NoRobot)?;
            let rect = |f: usize| {
                let m = robot.frame_placement(f);
                let yaw = m.rot[(1, 0)].atan2(m.rot[(0, 0)]);
                sole_rect(&walk::Pose2::new(m.trans.x, m.trans.y, yaw), &cfg.walk)
            };
            let poly = match (fz_feet[0] > 30.0, fz_feet[1] > 30.0) {
                (true, true) => Some(ConvexPolygon::hull_of(&rect(fl), &rect(fr))),
                (true, false) => Some(ConvexPolygon::from_rect(&rect(fr))),
                (false, true) => Some(ConvexPolygon::from_rect(&rect(fl))),
                (false, false) => None,
            };
            if let Some(poly) = poly {
                if zmp_ft.x.is_finite() {
                    let m = poly.margin(&zmp_ft);
                    min_margin = min_margin.min(m);
                    max_violation = max_violation.max(-m);
                }
                if cop.x.is_finite() {
                    max_cop_violation = max_cop_violation.max(-poly.margin(&cop));
                }
            }
        }
        // Stance slip bookkeeping.
        for i in 0..2 {
            let in_stance = matches!(
                (s.support, i),
                (walk::Support::Double, _) | (walk::Support::Right, 0) | (walk::Support::Left, 1)
            );
            match (&mut stance_start[i], in_stance) {
                (None, true) => stance_start[i] = Some((t, sole_w[i].xy(), 0.0)),
                (Some((_, p0, m)), true) => *m = m.max((sole_w[i].xy() - *p0).norm()),
                (Some((t0, _, m)), false) => {
                    slips.push(StanceSlip {
                        foot: if i == 0 { "right" } else { "left" },
                        start: *t0,
                        end: t,
                        slip: *m,
                    });
                    stance_start[i] = None;
                }
                (None, false) => {}
            }
        }
        if !fell && (com.z < 0.5 || tilt > 0.5 || sim.robot_touches_except(&foot_joints)) {
            fell = true;
            fall_time = Some(t);
        }
        if cfg.record {
            let support = support_name(s.support);
            planned.push(Row {
                t,
                q: s.q.clone(),
                com: s.com,
                zmp_ref: s.zmp_ref,
                zmp: s.zmp,
                support,
            });
            let robot = sim.robot.as_ref().ok_or(ClosedLoopError::NoRobot)?;
            measured.push(Row {
                t,
                q: robot.q.clone(),
                com,
                zmp_ref: s.zmp_ref,
                zmp: zmp_ft,
                support,
            });
            let w = [
                sim.robot_contact_wrench[foot_joints[0]],
                sim.robot_contact_wrench[foot_joints[1]],
            ];
            let foot_cop = |f: &model::Force| {
                if f.lin.z > 1.0 {
                    Vector2::new(-f.ang.y / f.lin.z, f.ang.x / f.lin.z)
                } else {
                    Vector2::new(f64::NAN, f64::NAN)
                }
            };
            contacts.push(ContactRow {
                t,
                right_force: w[0].lin,
                left_force: w[1].lin,
                right_cop: foot_cop(&w[0]),
                left_cop: foot_cop(&w[1]),
                zmp_ft,
                cop,
            });
        }
        let _ = waist;
        if fell && k > 0 && t > fall_time.unwrap_or(t) + 1.0 {
            break;
        }
    }
    for (i, st) in stance_start.iter().enumerate() {
        if let Some((t0, _, m)) = *st {
            slips.push(StanceSlip {
                foot: if i == 0 { "right" } else { "left" },
                start: t0,
                end: sim.time,
                slip: m,
            });
        }
    }
    let robot = sim.robot.as_ref().ok_or(ClosedLoopError::NoRobot)?;
    let off = Vector3::new(
        robot.q[0] - last_sample.q[0],
        robot.q[1] - last_sample.q[1],
        robot.q[2] - last_sample.q[2],
    );
    let max_slip = slips.iter().map(|s| s.slip).fold(0.0, f64::max);
    let pushes = cfg
        .pushes
        .iter()
        .map(|p| PushResult {
            force: [p.force.x, p.force.y, p.force.z],
            start: p.start,
            duration: p.duration,
            survived: !fell,
        })
        .collect();
    let summary = Summary {
        fell,
        fall_time,
        stabilizer: stab.is_some(),
        duration: sim.time,
        final_waist_error: off.xy().norm(),
        final_waist_offset: [off.x, off.y, off.z],
        foot_slip: slips,
        max_foot_slip: max_slip,
        max_zmp_margin_violation: max_violation,
        max_cop_margin_violation: max_cop_violation,
        min_zmp_margin: if min_margin.is_finite() {
            min_margin
        } else {
            0.0
        },
        ik_failures: stab.as_ref().map(|s| s.output().ik_failures).unwrap_or(0),
        pushes,
        wall_time: wall.elapsed().as_secs_f64(),
    };
    Ok(ClosedLoopRun {
        planned,
        measured,
        contacts,
        diagnostics,
        summary,
        joint_names,
    })
}
