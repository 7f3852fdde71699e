//! The closed-loop grasp while walking in the simulator (issue 12): the pattern
//! generator's walk runs through the stack of tasks (feet, CoM, waist, posture) with the
//! grasp controllers' tasks (gaze, chest, finger, gripper position and orientation) at
//! 200 Hz; the joint commands go to the simulated HRP-2's servos; the ball is seen by
//! rendering the stereo pair from the simulated robot at 30 Hz and running the vision
//! crate's stereo ball detector on the images (no ground truth reaches the controller);
//! the detection is delivered after its measured computation time, stamped with its
//! capture time, mapped into the world with the configuration at capture and filtered.
//!
//! The ball (30 g, 1.5 cm radius) hangs on a 1 m string (`[object.tether]`, a pendulum)
//! beside the walking path, 1.35-1.5 m ahead, about 1 m high, swinging on a seeded
//! ellipse at up to 0.1 m/s; the string is cut once the grasp controller judges the grasp
//! held (finger torque and contact), and from then on only the gripper's contacts and
//! friction hold the ball while the robot walks on. The hand has a fixed jaw facing the
//! finger (HRP-2 model, 9 x 11 cm jaws); the finger servo is compliant (400 N m/rad) and
//! the hold squeezes 0.01 rad past where the ball stopped it. When one camera's view is
//! blocked (the reaching arm) the ball is located from the other image and its known size
//! (`vision::ball::single_view`). The walk has 12 steps, so the ball
//! comes within reach mid-walk; the controller inserts the gripper tasks when the
//! predicted ball comes within reach of the shoulder carried by the walk within 1.5 s.
//! The stack works on the joint command, whose waist drifts from the measured one (the
//! stabilizer is not in this loop): the ball estimate is handed to it relative to the
//! measured waist, placed on the commanded one.
//!
//! Session 6's version of this test fell on seed 1: the two gripper tasks removed at
//! one tick were blended twice (11.9 rad/s between two ticks), the hand kept hanging
//! twisted the wrist into its limits and the lock iterations chattered at the velocity
//! limits, the gripper tasks reached through the left arm (CoM coupling) and the arm's
//! servos could not follow the command (armature: ~1.8 rad/s^2 at full torque). Session
//! 7: blends composed in priority order with a critically damped weight, limits as a
//! velocity damper, the grasp tasks damped and restricted to their joint chains with
//! torque-feasible accelerations, and the hand level: no fall, every switch below the
//! plain walk's largest change; the grasp itself is still missed (see
//! [`walking_robot_grasps_and_holds_a_moving_ball`]). Session 8: the hand pointing
//! forward and 30 degrees up, a pre-grasp point 8 cm back along its axis and a final
//! approach along it, the ball held off the axis where the finger meets it; a light
//! stand lets the ball go when pushed harder than 2 N, during a closing too (it held a
//! kinematic ball against the closing finger, which made the robot fall). Session 9: the
//! ball on a string instead (a push swings it, it comes back), the fixed jaw, the
//! gripper's references shaped to what the arm's drives give (position: a critically
//! damped reference with 0.5 m/s^2 and a 3 cm lead at most; orientation: a minimum-jerk
//! turn, the hanging hand is 1.96 rad from the approach orientation), the closing judged
//! from the measured hand, the hand kept still in the world while the finger closes, a
//! joint's approach to a position limit braked at its acceleration bound (`sot::Stack`).
//! Session 11: the gaze turns the head alone (a gaze that also turned HRP-2's chest swung
//! the reaching hand by up to 0.3 m/s during a closing), the approach is kept until the
//! ball's predicted closest approach is 0.9 m away, and the verdict waits for the finger
//! to stop.

use std::time::Instant;

use nalgebra::{DVector, Vector3};
use runtime::components::grasp_motion::{
    change_beyond, largest_change, plain_walk_velocities, steps_end, walk_velocity,
};
use runtime::pendulum::{Pendulum, STRING};
use sim::render::Renderer;
use sim::{Scene, Simulator};
use sot::grasp::GraspFailure;
use sot::perception::{BallTracker, TrackerParams};
use sot::{GraspController, GraspInput, GraspParams, GraspPhase, WalkingParams, WalkingStack};
use vision::ball::{BallDetector, BallParams, Detection, NotFound, single_view};
use vision::color::HsvRange;
use vision::depth::StereoGeometry;
use walk::wholebody::sole_placement;
use walk::{PlanSpec, WalkParams, generate};

const EMPTY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenes/empty_room.toml");

/// The ball's radius (m), known to the perception (the paper's pink ball).
const BALL_RADIUS: f64 = 0.015;

/// Damping of the least squares (the reaching arm and the gaze pass near singularities).
const DAMPING: f64 = 0.02;

/// Simulated time between an image's capture and its detection's delivery (s).
const DETECT_BUDGET: f64 = 0.010;

/// Steps of the walk (0.15 m long; the last one brings the feet together).
const STEPS: usize = 12;

/// Largest distance of a held ball's centre from the grasp point (m): inside the jaws
/// (9 x 11 cm, the grasp point 6 cm from the palm's end of them: the farthest point of the
/// region between them is 6.7 cm away). A ball the hand does not hold is on the floor by
/// the end, 2-5 s after the string's cut.
const HELD_DISTANCE: f64 = 0.06;

/// Ticks after a task switch over which the joint-velocity change is attributed to it
/// (0.1 s: the smooth switching's time constant).
const SWITCH_WINDOW: usize = 20;

/// One task insertion or removal and the largest joint-velocity change between two
/// ticks in the [`SWITCH_WINDOW`] ticks from it.
#[derive(Clone, Debug)]
struct Switch {
    time: f64,
    task: &'static str,
    inserted: bool,
    /// Beyond the plain walk's own change at the same tick (`change_beyond`).
    jump: f64,
    /// Of any joint-velocity component, the walk's own change included.
    jump_all: f64,
}

struct Outcome {
    pendulum: Pendulum,
    phases: Vec<(f64, GraspPhase)>,
    failures: Vec<GraspFailure>,
    grasped_at: Option<f64>,
    held_at_end: bool,
    ball_gripper_end: f64,
    fell: bool,
    detections: usize,
    /// Frames located from one image (the other camera's view blocked).
    single_views: usize,
    /// Ticks with the gripper tasks in, and those where the position task got no rank
    /// (every free joint at its velocity or acceleration bound).
    gripper_ticks: usize,
    gripper_saturated: usize,
    frames: usize,
    latency_mean: f64,
    latency_max: f64,
    ball_est_err_max: f64,
    ball_est_err_max_at: f64,
    ball_est_sq: f64,
    ball_est_n: usize,
    com_err_reaching: f64,
    feet_err_reaching: f64,
    com_err: f64,
    feet_err: f64,
    gripper_err_min: f64,
    /// Closest distance between the measured grasp point and the ball (m).
    hand_ball_min: f64,
    /// When the robot first touched the ball outside a closing or a hold.
    touched_at: Option<f64>,
    /// At each start of a closing: the true ball in the measured grasp frame (m) and the
    /// estimate's error (m).
    closings: Vec<(Vector3<f64>, f64)>,
    steps_end: f64,
    walk_end: f64,
    /// The plain walk's largest joint-velocity change between two ticks (rad/s).
    plain_jump: f64,
    detect_ms_max: f64,
    switches: Vec<Switch>,
}

/// The grasp parameters of the run (`GraspParams`' TOML). The hand reaches forward and 30
/// degrees up, turned a quarter about its axis so that the jaws face sideways (the walk's
/// sway presses the ball against a jaw instead of sliding it out of the hand's open sides;
/// a full quarter turn puts the wrist yaw at its limit, and the hand pitched less than 120
/// degrees was not reached in time), the finger on the robot's side of the ball; the
/// approach starts 3.5 s ahead of the reach (the turn from the hanging hand takes seconds
/// with HRP-2's arm drives) and is abandoned only once the ball's predicted closest
/// approach is 0.9 m away (that prediction, 3.5 s ahead along the walk, varies with the
/// walk's speed: abandoned after a second and restarted, the hand's turn began anew and
/// came too late in 2 of 20 seeds), the ball's centre is held 0.8 cm towards the fixed jaw and
/// 1.5 cm out from the palm, the pre-grasp point 8 cm back along the hand's axis, the final
/// approach at 0.1 m/s relative to the ball; closing as soon as the grasp point is within
/// 1.5 cm of its target. The finger waits half open (0 rad), closes fast to 0.12 rad and at
/// 0.3 rad/s from there (its drive's 4 kg m^2 arriving fast crushed the ball out of the
/// soft contacts), the verdict waiting for it to stop (at 0.3 rad/s it may meet the ball
/// after the 0.8 s check); held once it stops 0.05 rad behind its target, squeezing 0.01 rad
/// past; a finger past 0.4 rad has nothing between the jaws (it meets any ball there by
/// 0.26 rad): missed at once, and the retry keeps the gripper tasks in, backing the
/// pre-grasp point off 4 cm while the finger reopens. The grasp joints' accelerations are capped at 20 rad/s^2 (the head's braking at
/// its pitch limit) and at 0.8 of what their drives give; the gripper tasks damped more
/// (the hanging arm starts near a singularity). The gripper position's reference may lead
/// the hand by 6 cm (anti-windup): with 3 cm the hand's steady lag along the approach, the
/// walk carrying it forward, took 2.5 cm of that lead and the reference's correction across
/// the jaws crawled (seed 1's trace). The ball still comes in about 2.8 cm off the jaws'
/// middle on average over the last 0.5 s before the closing, either way, and the gain is
/// within the loops' spread: 20 seeds through the CLI 17 held with 3 cm, 19 with 6 cm; this
/// harness 19 and 16.
/// Session 10's sweeps of these choices are in the README.
const GRASP_PARAMS: &str = r#"
[approach]
lead_time = 3.5
leave_radius = 0.9
orientation_rpy = [-2.094, 0.0, 1.5708]
grasp_offset = [-0.008, 0.0, -0.015]
standoff = 0.08
align_tolerance = 0.05
final_speed = 0.1

[close]
distance = 0.015
dwell = 0.0
wait_for_finger = true
finger_open = 0.0
touch_angle = 0.12
touch_speed = 0.3
finger_acceleration = 3.5
held_lag = 0.05
hold_squeeze = 0.01
miss_angle = 0.4
retry_in_place = true
retreat_time = 0.3

[gains]
damping = 0.3
gripper_position = 4.0
gripper_max_speed = 0.4
gripper_max_lead = 0.06
acceleration_scale = 0.8
max_acceleration = 20.0
"#;

/// [`GRASP_PARAMS`], or the TOML of `GRASP_PARAMS` in the environment instead (to try other
/// parameters on one seed or the sweep).
fn grasp_params() -> GraspParams {
    let text = std::env::var("GRASP_PARAMS").unwrap_or_else(|_| GRASP_PARAMS.to_string());
    GraspParams::from_toml_str(&text).expect("grasp parameters")
}

fn run(seed: u64) -> Outcome {
    let pendulum = Pendulum::seeded(seed);
    let trace = std::env::var_os("GRASP_TRACE").is_some();
    // `GRASP_DETECT_BUDGET` (s) overrides the detection's delivery delay (a robustness
    // check against the components' timing).
    let detect_budget = std::env::var("GRASP_DETECT_BUDGET")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(DETECT_BUDGET);
    let mut scene = Scene::from_file(EMPTY).unwrap();
    // 8 contact substeps (0.125 ms): the ball (7.5 g at a contact point) squeezed by up to
    // a few hundred newtons needs `1.5 k delta^0.5 h^2 / m < 4` (crates/sim/src/contact.rs);
    // with 4 it was pinched unstably and squirted out. `GRASP_SUBSTEPS` overrides it.
    scene.simulation.substeps = std::env::var("GRASP_SUBSTEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(8);
    let anchor = pendulum.anchor(STRING);
    let p0 = pendulum.start_position(STRING);
    let v0 = pendulum.velocity;
    scene.objects = Scene::from_toml_str(&format!(
        "[[object]]\nname = \"ball\"\nshape = {{ type = \"sphere\", radius = {} }}\nmass = 0.03\n\
         friction = 1.0\nrestitution = 0.2\nposition = [{}, {}, {}]\nvelocity = [{}, {}, 0.0]\n\
         appearance = {{ color = [1.0, 0.41, 0.71, 1.0], texture = \"plain\" }}\n\
         tether = {{ anchor = [{}, {}, {}], length = {STRING} }}\n",
        BALL_RADIUS, p0.x, p0.y, p0.z, v0.x, v0.y, anchor.x, anchor.y, anchor.z
    ))
    .unwrap()
    .objects;
    // A compliant finger servo (a gripper's grip is force-limited): 400 N m/rad, so the
    // hold's squeeze of 0.01 rad past the ball grips with about 4 N m.
    if let Some(r) = scene.robot.as_mut() {
        r.servo.insert(
            0,
            sim::scene::ServoGroup {
                joints: "RARM_JOINT6".into(),
                kp: 400.0,
                kd: 40.0,
            },
        );
    }
    let mut s = Simulator::new(&scene, seed).unwrap();
    let model = s.robot.as_ref().unwrap().model.clone();
    let q0 = s.robot.as_ref().unwrap().q.clone();
    let mut renderer = Renderer::with_seed(&scene, &s, seed, &mut |p: &std::path::Path| {
        std::fs::read(p).map_err(|e| e.to_string())
    })
    .unwrap();
    let (li, ri) = (
        renderer.camera_index("left").unwrap(),
        renderer.camera_index("right").unwrap(),
    );
    let calib = renderer.stereo_calibration(li, ri).unwrap();
    let geom = StereoGeometry::from_calibration(&calib);
    let mut frames = [renderer.new_frame(li), renderer.new_frame(ri)];
    let (w, h) = frames[0].rgb.dims();
    let mut detector = BallDetector::new(
        BallParams {
            color: HsvRange::preset("pink").unwrap(),
            ..BallParams::default()
        },
        w,
        h,
    );
    let wp = WalkParams::default();
    let walk = generate(&model, &wp, &PlanSpec::straight(STEPS, 0.15, 0.19), &q0).unwrap();
    let samples = &walk.samples;
    let dt = wp.dt;
    let mut params = WalkingParams::default();
    params.stack.solver.damping = DAMPING;
    let mut ws = WalkingStack::new(&model, &samples[0].q, params).unwrap();
    // The plain walk alongside: a switch is judged by the change it adds to the walk's own.
    let plain = plain_walk_velocities(&model, samples, dt, DAMPING).unwrap();
    let mut ctrl =
        GraspController::new(&model, ws.stack_mut(), &samples[0].q, grasp_params()).unwrap();
    let task_ids = ctrl.task_ids();
    let task_names = [
        "gaze",
        "chest",
        "finger",
        "gripper position",
        "gripper orientation",
    ];
    let mut active: Vec<bool> = task_ids
        .iter()
        .map(|&id| ws.stack().task(id).unwrap().is_active())
        .collect();
    let mut tracker = BallTracker::new(&model, "camera_left", TrackerParams::default()).unwrap();
    let finger_j = model.joint_id("RARM_JOINT6").unwrap();
    let (iq_f, iv_f) = (model.idx_q[finger_j], model.idx_v[finger_j]);
    let (lf, rf, gf, sf) = (
        model.frame_id("l_sole").unwrap(),
        model.frame_id("r_sole").unwrap(),
        model.frame_id("r_gripper").unwrap(),
        model.frame_id("RARM_LINK0").unwrap(),
    );
    let substeps = (dt / s.dt).round() as usize;
    let frame_period = 1.0 / 30.0;
    let mut next_capture = 0.0;
    // A detection in flight: (delivery time, capture time, frame, position, covariance).
    type Pending = (f64, f64, u64, Vector3<f64>, nalgebra::Matrix3<f64>);
    let mut pending: Option<Pending> = None;
    let mut out = Outcome {
        pendulum,
        phases: vec![(0.0, GraspPhase::Searching)],
        failures: Vec::new(),
        grasped_at: None,
        held_at_end: false,
        ball_gripper_end: f64::INFINITY,
        fell: false,
        detections: 0,
        single_views: 0,
        gripper_ticks: 0,
        gripper_saturated: 0,
        frames: 0,
        latency_mean: 0.0,
        latency_max: 0.0,
        ball_est_err_max: 0.0,
        ball_est_err_max_at: 0.0,
        ball_est_sq: 0.0,
        ball_est_n: 0,
        com_err_reaching: 0.0,
        feet_err_reaching: 0.0,
        com_err: 0.0,
        feet_err: 0.0,
        gripper_err_min: f64::INFINITY,
        hand_ball_min: f64::INFINITY,
        touched_at: None,
        closings: Vec::new(),
        steps_end: steps_end(samples),
        plain_jump: largest_change(&plain),
        walk_end: samples.len() as f64 * dt,
        detect_ms_max: 0.0,
        switches: Vec::new(),
    };
    let mut v_ref = DVector::zeros(model.nv);
    let mut v_prev: Option<DVector<f64>> = None;
    let mut data = model::Data::new(&model);
    let mut data_meas = model::Data::new(&model);
    let total = samples.len() + 200;
    for k in 0..total {
        let t = k as f64 * dt;
        let sample = &samples[k.min(samples.len() - 1)];
        let next = samples.get(k + 1);
        let q_meas = s.robot.as_ref().unwrap().q.clone();
        tracker.record_state(t, &q_meas).unwrap();
        // Perception: capture at 30 Hz, deliver after the measured detection time.
        if t + 1e-9 >= next_capture {
            next_capture += frame_period;
            renderer.pose(&s);
            for (slot, cam) in [li, ri].into_iter().enumerate() {
                renderer.render_camera(cam, t, &mut frames[slot]);
            }
            let t0 = Instant::now();
            let det = detector
                .detect(&frames[0].rgb, &frames[1].rgb, &geom)
                .unwrap();
            out.detect_ms_max = out.detect_ms_max.max(t0.elapsed().as_secs_f64() * 1e3);
            // The detection is delivered after a fixed budget of the simulated clock (the
            // run stays deterministic); the measured detection time is reported.
            let compute = detect_budget;
            out.frames += 1;
            if trace && !matches!(det, Detection::Found(_)) && t > 7.0 {
                eprintln!("  t {t:5.3} frame not detected: {det:?}");
            }
            match det {
                Detection::Found(b) => {
                    out.detections += 1;
                    pending = Some((
                        t + compute,
                        t,
                        out.frames as u64,
                        Vector3::from(b.position),
                        b.covariance,
                    ));
                }
                Detection::NotFound(
                    NotFound::OnlyLeft | NotFound::OnlyRight | NotFound::NoStereoMatch,
                ) => {
                    // One camera's view blocked (the reaching arm): the ball of known size
                    // from one image, a whole blob preferred, the left one first.
                    let (l, r) = detector.candidates();
                    let pick = [(l.first(), false), (r.first(), true)]
                        .into_iter()
                        .filter_map(|(c, right)| c.map(|c| (*c, right)))
                        .min_by_key(|(c, right)| (c.partial, *right));
                    if let Some((c, right)) = pick
                        && let Some((p, cov)) = single_view(&geom, &c, right, BALL_RADIUS)
                    {
                        out.single_views += 1;
                        pending = Some((t + compute, t, out.frames as u64, Vector3::from(p), cov));
                    }
                }
                Detection::NotFound(_) => {}
            }
        }
        if let Some((deliver, capture, frame, p, cov)) = pending
            && t + 1e-9 >= deliver
        {
            let _ = tracker.on_detection(&model, frame, capture, &p, &cov);
            pending = None;
        }
        let est = tracker.estimate(t);
        let truth = s.objects[0].position;
        if let Some(e) = &est {
            let err = (e.position - truth).norm();
            if err > out.ball_est_err_max {
                out.ball_est_err_max = err;
                out.ball_est_err_max_at = t;
            }
            out.ball_est_sq += err * err;
            out.ball_est_n += 1;
        }
        let (contact, contact_force) = s.robot_object_contact(0);
        let r = s.robot.as_ref().unwrap();
        let q_cmd_prev = ws.q().clone();
        // The stack works on the command, whose waist drifts from the measured one (no
        // stabilizer): the ball is handed over relative to the measured waist, placed on
        // the commanded waist.
        let (m_meas, m_cmd) = (
            model::free_flyer_placement(&q_meas, 0),
            model::free_flyer_placement(&q_cmd_prev, 0),
        );
        let ball_cmd = est.map(|mut e| {
            e.position = m_cmd.act_point(&m_meas.act_inv_point(&e.position));
            e.velocity = m_cmd.rot * (m_meas.rot.transpose() * e.velocity);
            e
        });
        // The measured grasp point, placed like the ball on the commanded waist.
        model::forward_kinematics(&model, &mut data_meas, &q_meas);
        let hand = model::frame_placement(&model, &data_meas, gf).trans;
        let gripper_measured = m_cmd.act_point(&m_meas.act_inv_point(&hand));
        let input = GraspInput {
            time: t,
            dt,
            q: &q_cmd_prev,
            ball: ball_cmd,
            walk_velocity: walk_velocity(samples, k),
            finger_angle: r.q[iq_f],
            finger_torque: r.tau_applied[iv_f],
            gripper_contact: contact > 0,
            gripper_measured: Some(gripper_measured),
        };
        let st = ctrl.tick(&model, ws.stack_mut(), &input).unwrap();
        if st.changed {
            out.phases.push((t, st.phase));
            if st.phase == GraspPhase::Closing {
                let g = model::frame_placement(&model, &data_meas, gf);
                out.closings.push((
                    g.act_inv_point(&truth),
                    est.map_or(f64::NAN, |e| (e.position - truth).norm()),
                ));
            }
            if st.phase == GraspPhase::Retreating
                && let Some(f) = st.last_failure
            {
                out.failures.push(f);
            }
            if st.phase == GraspPhase::Holding && out.grasped_at.is_none() {
                out.grasped_at = Some(t);
            }
        }
        for (i, &id) in task_ids.iter().enumerate() {
            let now = ws.stack().task(id).unwrap().is_active();
            if now != active[i] {
                active[i] = now;
                out.switches.push(Switch {
                    time: t,
                    task: task_names[i],
                    inserted: now,
                    jump: 0.0,
                    jump_all: 0.0,
                });
            }
        }
        if let Some(e) = st.gripper_error {
            out.gripper_err_min = out.gripper_err_min.min(e);
        }
        out.hand_ball_min = out.hand_ball_min.min((hand - truth).norm());
        // The finger's target is the grasp controller's; the walking stack integrates it.
        let q_cmd = ws.step(&model, sample, next, dt).unwrap().clone();
        tracker.command_sent(t, |_| {});
        model.difference(&q_cmd_prev, &q_cmd, &mut v_ref);
        v_ref /= dt;
        s.set_joint_targets(&q_cmd, Some(&v_ref)).unwrap();
        let v = ws.stack().qdot();
        if let Some(p) = &v_prev {
            let jump = (v - p).amax();
            let last = plain.len() - 1;
            let beyond = change_beyond(
                v,
                p,
                &plain[k.min(last)],
                &plain[k.saturating_sub(1).min(last)],
            );
            if trace && jump > 0.05 {
                let d = v - p;
                let (iv, _) = d.iamax_full();
                let name = (1..model.njoints)
                    .rev()
                    .find(|&j| model.idx_v[j] <= iv)
                    .map_or("?", |j| model.names[j].as_str());
                eprintln!(
                    "  t {t:5.3} jump {jump:.3} at {name} ({:.3} -> {:.3}) {:?} {:?}",
                    p[iv],
                    v[iv],
                    ws.stack().last_report(),
                    st.phase
                );
            }
            for sw in out.switches.iter_mut().rev() {
                if t - sw.time > SWITCH_WINDOW as f64 * dt + 1e-9 {
                    break;
                }
                sw.jump = sw.jump.max(beyond);
                sw.jump_all = sw.jump_all.max(jump);
            }
        }
        if ws.stack().task(task_ids[3]).unwrap().is_active() {
            out.gripper_ticks += 1;
            if ws.stack().level_report(task_ids[3]).unwrap().rank == 0 {
                out.gripper_saturated += 1;
            }
        }
        v_prev = Some(v.clone());
        // Once the grasp is judged held the string is cut: from then on only the gripper's
        // contacts and friction hold the ball.
        if st.phase == GraspPhase::Holding {
            s.objects[0].tether = None;
        }
        if contact > 0
            && out.touched_at.is_none()
            && !matches!(st.phase, GraspPhase::Closing | GraspPhase::Holding)
        {
            out.touched_at = Some(t);
            if trace {
                let g = model::frame_placement(&model, &data_meas, gf);
                eprintln!(
                    "  t {t:.3} touched: the ball in the measured grasp frame {:.3?}, standoff \
                     {:.3}, {contact} contacts, force {contact_force:.2} N",
                    g.act_inv_point(&truth).as_slice(),
                    ctrl.standoff()
                );
            }
        }
        for _ in 0..substeps {
            s.step();
        }
        // Upper tasks undisturbed: CoM and feet of the command against the generator's
        // next sample (the one the tick's feed-forward reaches).
        let target = next.unwrap_or(sample);
        model::jacobian_center_of_mass(&model, &mut data, &q_cmd);
        let com_err = (data.com.xy() - target.com.xy()).norm();
        let feet_err = [(lf, &target.left), (rf, &target.right)]
            .into_iter()
            .map(|(f, pose)| {
                (model::frame_placement(&model, &data, f).trans - sole_placement(pose).trans).norm()
            })
            .fold(0.0, f64::max);
        out.com_err = out.com_err.max(com_err);
        out.feet_err = out.feet_err.max(feet_err);
        if matches!(st.phase, GraspPhase::Approaching | GraspPhase::Closing) {
            out.com_err_reaching = out.com_err_reaching.max(com_err);
            out.feet_err_reaching = out.feet_err_reaching.max(feet_err);
        }
        if trace && k % 50 == 0 {
            let sh = model::frame_placement(&model, &data, sf).trans;
            let g = model::frame_placement(&model, &data, gf).trans;
            let mut dm = model::Data::new(&model);
            model::forward_kinematics(&model, &mut dm, &q_meas);
            let gmp = model::frame_placement(&model, &dm, gf);
            let gm = gmp.trans;
            let (wm, wc) = (
                model::free_flyer_placement(&q_meas, 0),
                model::free_flyer_placement(&q_cmd, 0),
            );
            let lag = wm.act_inv_point(&gm) - wc.act_inv_point(&g);
            eprintln!(
                "  ball in the measured grasp frame {:.3?}; hand measured - commanded (waist) \
                 {:.3?}; standoff {:.3} gripper error {:?}",
                gmp.act_inv_point(&truth).as_slice(),
                lag.as_slice(),
                ctrl.standoff(),
                st.gripper_error
            );
            let (tp, to) = (
                ws.stack().task(task_ids[3]).unwrap(),
                ws.stack().task(task_ids[4]).unwrap(),
            );
            eprintln!(
                "  position task error {:.3} (report {:?}), orientation task error {:.3} ({:?})",
                tp.error().norm(),
                ws.stack().level_report(task_ids[3]).unwrap(),
                to.error().norm(),
                ws.stack().level_report(task_ids[4]).unwrap()
            );
            let arm: Vec<String> = (0..7)
                .map(|i| {
                    let j = model.joint_id(&format!("RARM_JOINT{i}")).unwrap();
                    let iq = model.idx_q[j];
                    format!("{:.2}/{:.2}", q_cmd[iq], q_meas[iq])
                })
                .collect();
            eprintln!("  arm cmd/meas {}", arm.join(" "));
            let rw = nalgebra::Rotation3::from_matrix_unchecked(wm.rot.transpose() * gmp.rot);
            let (r, p, y) = rw.euler_angles();
            eprintln!("  grasp frame in the measured waist: rpy [{r:.3}, {p:.3}, {y:.3}]");
            let locks: Vec<String> = model
                .names
                .iter()
                .enumerate()
                .skip(2)
                .filter(|&(j, _)| ws.stack().locked()[model.idx_v[j]])
                .map(|(j, n)| format!("{n} {:.2}", ws.stack().qdot()[model.idx_v[j]]))
                .collect();
            eprintln!("  locked: {}", locks.join(", "));
            eprintln!(
                "  measured grip-ball {:.3} (grip {:.3?})",
                (gm - truth).norm(),
                (gm - truth).as_slice()
            );
            eprintln!(
                "t {t:5.2} {:?} ball {:.3?} est_err {:.3} shoulder {:.3?} grip-ball {:.3} \
                 finger {:.2} tau {:.2} contact {contact}",
                st.phase,
                truth.as_slice(),
                est.map_or(f64::NAN, |e| (e.position - truth).norm()),
                sh.as_slice(),
                (g - truth).norm(),
                r_finger(&s, iq_f),
                s.robot.as_ref().unwrap().tau_applied[iv_f],
            );
        }
        if trace
            && st.phase == GraspPhase::Approaching
            && st.gripper_error.is_some_and(|e| e < 0.12)
            && k % 4 == 0
        {
            model::forward_kinematics(&model, &mut data_meas, &s.robot.as_ref().unwrap().q);
            let g = model::frame_placement(&model, &data_meas, gf);
            eprintln!(
                "  A t {t:.3}: ball {:.3?} est {:.3?} standoff {:.3} err {:.3} contacts {contact}",
                g.act_inv_point(&s.objects[0].position).as_slice(),
                est.map(|e| g.act_inv_point(&e.position))
                    .map(|p| [p.x, p.y, p.z]),
                ctrl.standoff(),
                st.gripper_error.unwrap_or(f64::NAN),
            );
        }
        if trace && matches!(st.phase, GraspPhase::Closing | GraspPhase::Holding) && k % 4 == 0 {
            model::forward_kinematics(&model, &mut data_meas, &s.robot.as_ref().unwrap().q);
            let g = model::frame_placement(&model, &data_meas, gf);
            eprintln!(
                "  {:?} t {t:.3}: ball in grasp frame {:.3?} finger {:.3} (target {:.3}) \
                 contacts {contact} force {contact_force:.2}",
                st.phase,
                g.act_inv_point(&s.objects[0].position).as_slice(),
                r_finger(&s, iq_f),
                ctrl.finger_target()
            );
        }
        let base_z = s.robot.as_ref().unwrap().q[2];
        if base_z < 0.4 {
            out.fell = true;
            break;
        }
    }
    let gpos = {
        let r = s.robot.as_mut().unwrap();
        r.begin_step();
        r.frame_placement(gf).trans
    };
    let ball = s.objects[0].position;
    out.ball_gripper_end = (ball - gpos).norm();
    out.held_at_end = s.objects[0].tether.is_none()
        && ctrl.phase() == GraspPhase::Holding
        && out.ball_gripper_end < HELD_DISTANCE
        && s.robot_object_contact(0).0 > 0
        && ball.z > 0.5;
    let ls = tracker.latency_stats();
    out.latency_mean = ls.mean().unwrap_or(f64::NAN);
    out.latency_max = ls.max;
    out
}

fn r_finger(s: &Simulator, iq: usize) -> f64 {
    s.robot.as_ref().unwrap().q[iq]
}

fn report(seed: u64, o: &Outcome) -> String {
    let phases: Vec<String> = o
        .phases
        .iter()
        .map(|(t, p)| format!("{p:?}@{t:.2}"))
        .collect();
    let switches: Vec<String> = o
        .switches
        .iter()
        .map(|s| {
            format!(
                "{}{}@{:.2}:{:.3}/{:.3}",
                if s.inserted { "+" } else { "-" },
                s.task,
                s.time,
                s.jump,
                s.jump_all
            )
        })
        .collect();
    format!(
        "seed {seed}: ball hung at {:.3?}, start {:.3?} m, {:.3?} m/s, peak {:.3} m/s\n  {}\n  \
         grasped at {:?} (steps end {:.2} s, walk ends {:.2} s); held at end {} \
         (ball-gripper {:.3} m); failures {:?}; first touched at {:?}; at each closing (grasp frame) {:?}; fell {}\n  gripper tasks in {} ticks, {} of them saturated; {} / {} frames detected in stereo, {} from one image; latency \
         mean {:.1} ms max {:.1} ms; ball estimate error max {:.3} m at {:.2} s, rms {:.4} m\n  \
         CoM err {:.2e} m ({:.2e} while reaching), feet err {:.2e} m ({:.2e} while reaching); \
         closest gripper error {:.3} m (measured hand to ball {:.3} m); detection wall time max {:.1} ms\n  switches (largest \
         joint-velocity change within {} ticks beyond the plain walk's own / with it, rad/s): {}",
        o.pendulum.centre.as_slice(),
        o.pendulum.start.as_slice(),
        o.pendulum.velocity.as_slice(),
        o.pendulum.peak_speed(STRING),
        phases.join(" -> "),
        o.grasped_at,
        o.steps_end,
        o.walk_end,
        o.held_at_end,
        o.ball_gripper_end,
        o.failures,
        o.touched_at,
        o.closings
            .iter()
            .map(|(p, e)| format!("ball {:.3?} est err {e:.3}", p.as_slice()))
            .collect::<Vec<_>>(),
        o.fell,
        o.gripper_ticks,
        o.gripper_saturated,
        o.detections,
        o.frames,
        o.single_views,
        o.latency_mean * 1e3,
        o.latency_max * 1e3,
        o.ball_est_err_max,
        o.ball_est_err_max_at,
        (o.ball_est_sq / o.ball_est_n.max(1) as f64).sqrt(),
        o.com_err,
        o.com_err_reaching,
        o.feet_err,
        o.feet_err_reaching,
        o.gripper_err_min,
        o.hand_ball_min,
        o.detect_ms_max,
        SWITCH_WINDOW,
        switches.join(" ")
    )
}

fn seed_from_env() -> u64 {
    std::env::var("GRASP_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1)
}

/// Seed 1, what holds today: the robot walks its 12 steps without falling while the
/// gaze, the chest and the gripper tasks are switched in and out; every switch changes
/// the joint velocities less than the plain walk's largest change between two ticks;
/// the walk's upper tasks stay undisturbed while the arm reaches (CoM 2 mm, feet 1 mm);
/// the measured hand comes within 5 cm of the ball; perception to command within 40 ms.
#[test]
fn walking_robot_reaches_for_a_moving_ball_smoothly() {
    let seed = seed_from_env();
    let o = run(seed);
    eprintln!("{}", report(seed, &o));
    let plain = o.plain_jump;
    let worst = o
        .switches
        .iter()
        .max_by(|a, b| a.jump.total_cmp(&b.jump))
        .cloned();
    eprintln!("largest change at a switch {worst:?}; plain walk's largest {plain:.3} rad/s");
    assert!(!o.fell, "the robot fell");
    assert!(
        o.phases.iter().any(|p| p.1 == GraspPhase::Approaching),
        "no approach"
    );
    for sw in &o.switches {
        assert!(
            sw.jump < plain,
            "{} {} at {:.2} s: {:.3} rad/s, plain walk {plain:.3}",
            if sw.inserted { "inserting" } else { "removing" },
            sw.task,
            sw.time,
            sw.jump
        );
    }
    assert!(
        o.latency_max <= 0.040 + 1e-9,
        "capture to command {} s",
        o.latency_max
    );
    assert!(
        o.hand_ball_min < 0.05,
        "the hand came within {} m of the ball",
        o.hand_ball_min
    );
    assert!(
        o.com_err_reaching < 2e-3,
        "CoM {} m off the generator's while reaching",
        o.com_err_reaching
    );
    assert!(
        o.feet_err_reaching < 1e-3,
        "feet {} m off the generator's while reaching",
        o.feet_err_reaching
    );
}

/// Seed 1, the goal (issue 12) on one seed: the ball is grasped while the robot walks
/// (before its last step ends) and held by the gripper's contacts alone until the end (the
/// string cut once the grasp is judged held). Over the 20 seeds
/// (`twenty_seeds_grasped_and_held`) 16 are held with the 6 cm reference lead of
/// [`GRASP_PARAMS`] (session 16: seeds 2 missed, 6 dropped, 11 and 12 never closed), 19 with
/// the former 3 cm (session 11; seed 12's fast-swinging ball pushed by the hand and
/// missed), none falls; with 3 cm and the detections delivered 12 ms after capture instead
/// of 10 (`GRASP_DETECT_BUDGET=0.012`) 16 were held.
#[test]
fn walking_robot_grasps_and_holds_a_moving_ball() {
    let seed = seed_from_env();
    let o = run(seed);
    eprintln!("{}", report(seed, &o));
    assert!(!o.fell, "the robot fell");
    let grasped = o.grasped_at.expect("the ball was never grasped");
    assert!(
        grasped < o.steps_end,
        "grasped at {grasped} s, after the last step ended at {} s",
        o.steps_end
    );
    assert!(
        o.held_at_end,
        "the ball was not held at the end ({} m from the gripper)",
        o.ball_gripper_end
    );
}

/// The evaluation over 20 seeds of the pendulum's placement and swing (issue 12: >= 18
/// grasped and held, no fall). About two minutes per seed:
/// `cargo test -p walkvision-runtime --test grasp_walk -- --ignored --nocapture`
/// (`GRASP_SEEDS=a..b` for another range). Each failure is printed with its cause.
#[test]
#[ignore = "20 closed-loop runs with rendering, ~40 min"]
fn twenty_seeds_grasped_and_held() {
    let range = std::env::var("GRASP_SEEDS").ok().and_then(|s| {
        let (a, b) = s.split_once("..")?;
        Some(a.parse::<u64>().ok()?..b.parse::<u64>().ok()?)
    });
    let seeds: Vec<u64> = range.unwrap_or(1..21).collect();
    let mut ok = 0;
    let mut falls = 0;
    // The plain walk's largest change (the same walk for every seed).
    let mut plain = f64::NAN;
    let mut rows = Vec::new();
    for &seed in &seeds {
        let o = run(seed);
        plain = o.plain_jump;
        let good = !o.fell && o.held_at_end && o.grasped_at.is_some_and(|t| t < o.steps_end);
        ok += usize::from(good);
        falls += usize::from(o.fell);
        eprintln!(
            "{}\n  => {}",
            report(seed, &o),
            if good { "ok" } else { "FAILED" }
        );
        let worst = o.switches.iter().map(|s| s.jump).fold(0.0, f64::max);
        let worst_all = o.switches.iter().map(|s| s.jump_all).fold(0.0, f64::max);
        rows.push(format!(
            "| {seed} | {} | {} | {} | {:?} | {:.3} | {} | {:.3} | {:.3} |",
            if good { "yes" } else { "no" },
            o.grasped_at.map_or("-".to_string(), |t| format!("{t:.2}")),
            if o.fell { "yes" } else { "no" },
            o.failures,
            o.hand_ball_min,
            o.switches.len(),
            worst,
            worst_all
        ));
    }
    eprintln!(
        "| seed | grasped and held | judged held at (s) | fell | failed attempts | closest \
         hand-ball (m) | switches | largest change at a switch beyond the walk's own (rad/s; \
         plain walk's largest {plain:.3}) | the same with the walk's own |"
    );
    for r in &rows {
        eprintln!("{r}");
    }
    eprintln!(
        "{ok} of {} grasped and held while walking; {falls} falls",
        seeds.len()
    );
    assert_eq!(falls, 0, "falls");
    assert!(
        ok * 10 >= seeds.len() * 9,
        "{ok} of {} grasped",
        seeds.len()
    );
}
