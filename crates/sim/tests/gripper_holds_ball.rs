//! The gripper really holds a ball (issue 12, item 4): a light ball between HRP-2's finger
//! (`RARM_LINK6`) and wrist (`RARM_LINK5`) link shapes, held by the contact law's normal
//! forces and anchored friction alone, no weld.
//!
//! A fixed-base robot hangs its right arm (the gripper pointing down, the worst case: the
//! ball hangs by friction). The ball is handed over weightless in the corner between the
//! wrist's bottom face and the open finger; the finger closes; then the ball gets its
//! weight and the arm swings forward and back. Without closing, the same ball drops.

mod common;

use nalgebra::Vector3;
use sim::{Scene, Simulator};

struct Run {
    /// Ball centre in the wrist frame at the start of the swing and at the end (m).
    start_in_wrist: Vector3<f64>,
    end_in_wrist: Vector3<f64>,
    /// Ball height drop from the hand-over to the end (m).
    drop: f64,
    /// Finger angle and torque at the end.
    finger: f64,
    finger_torque: f64,
    /// Contacts between the robot and the ball at the end.
    contacts: usize,
    /// Largest speed of the ball relative to the wrist over the last 0.2 s of the still
    /// hold (m/s).
    jitter: f64,
    /// Largest spin of the ball then (rad/s).
    spin: f64,
}

/// The simulator `s` (its scene `scene`) rebuilt with a ball of `radius` and `mass` at world
/// position `c`, the robot carried over.
fn with_ball(
    mut s: Simulator,
    scene: &mut Scene,
    c: &Vector3<f64>,
    radius: f64,
    mass: f64,
) -> Simulator {
    scene.objects = Scene::from_toml_str(&format!(
        "[[object]]\nshape = {{ type = \"sphere\", radius = {radius} }}\nmass = {mass}\nfriction = 1.0\nrestitution = 0.2\nposition = [{}, {}, {}]\n",
        c.x, c.y, c.z
    ))
    .unwrap()
    .objects;
    let robot = s.robot.take();
    Simulator::with_robot(scene, robot, 0).unwrap()
}

fn run(close: bool, radius: f64, x_in_wrist: f64, mass: f64, substeps: usize) -> Run {
    let robot = common::fixed_hrp2(&[]);
    let mut scene = Scene::from_toml_str("").unwrap();
    scene.ground.height = -10.0;
    scene.simulation.substeps = substeps;
    let mut s = Simulator::with_robot(&scene, Some(robot), 0).unwrap();
    let (wrist_frame, finger_j, shoulder_j) = {
        let r = s.robot.as_ref().unwrap();
        let m = &r.model;
        (
            m.frame_id("RARM_LINK5").unwrap(),
            m.joint_id("RARM_JOINT6").unwrap(),
            m.joint_id("RARM_JOINT0").unwrap(),
        )
    };
    let (iq_f, iv_f, iq_s) = {
        let m = &s.robot.as_ref().unwrap().model;
        (m.idx_q[finger_j], m.idx_v[finger_j], m.idx_q[shoulder_j])
    };
    let open = 0.0;
    let mut q_ref = s.robot.as_ref().unwrap().q.clone();
    q_ref[iq_f] = open;
    {
        let r = s.robot.as_mut().unwrap();
        r.set_configuration(&q_ref);
    }
    let wrist = |s: &mut Simulator| {
        let r = s.robot.as_mut().unwrap();
        r.begin_step();
        r.frame_placement(wrist_frame)
    };
    // The ball 0.2 mm below the wrist's bottom face (z = -0.165 in the wrist frame), at the
    // back of it, where the closing finger meets it at about 0.3 rad.
    let w0 = wrist(&mut s);
    let c_wrist = Vector3::new(x_in_wrist, 0.0, -0.165 - radius - 0.0002);
    let c = w0.act_point(&c_wrist);
    let mut s = with_ball(s, &mut scene, &c, radius, mass);
    let g = s.gravity;
    let dt = s.dt;
    let steps = |t: f64| (t / dt).round() as usize;
    // Weightless ball while the finger closes (1 s).
    s.gravity = Vector3::zeros();
    for k in 0..steps(1.0) {
        if close {
            q_ref[iq_f] = (open + 0.6 * k as f64 * dt).min(1.0);
        }
        s.set_joint_targets(&q_ref, None).unwrap();
        s.step();
    }
    // Its weight, then held still for 1 s.
    s.gravity = g;
    let z0 = s.objects[0].position.z;
    let (mut jitter, mut spin): (f64, f64) = (0.0, 0.0);
    for k in 0..steps(1.0) {
        s.set_joint_targets(&q_ref, None).unwrap();
        s.step();
        if k > steps(0.8) {
            let r = s.robot.as_mut().unwrap();
            r.begin_step();
            let j5 = r.model.frames[wrist_frame].parent_joint;
            let v_hand = r.point_velocity(j5, &s.objects[0].position);
            jitter = jitter.max((s.objects[0].velocity - v_hand).norm());
            spin = spin.max(s.objects[0].angular_velocity.norm());
        }
    }
    let w = wrist(&mut s);
    let start_in_wrist = w.act_inv_point(&s.objects[0].position);
    // The arm swings forward 0.6 rad and back over 2 s.
    for k in 0..steps(2.0) {
        let t = k as f64 * dt;
        q_ref[iq_s] = -0.3 * (1.0 - (std::f64::consts::PI * t).cos());
        s.set_joint_targets(&q_ref, None).unwrap();
        s.step();
    }
    for _ in 0..steps(0.5) {
        s.set_joint_targets(&q_ref, None).unwrap();
        s.step();
    }
    let w = wrist(&mut s);
    let r = s.robot.as_ref().unwrap();
    Run {
        start_in_wrist,
        end_in_wrist: w.act_inv_point(&s.objects[0].position),
        drop: z0 - s.objects[0].position.z,
        finger: r.q[iq_f],
        finger_torque: r.tau_applied[iv_f],
        contacts: s.robot_object_contact(0).0,
        jitter,
        spin,
    }
}

#[test]
fn the_closed_gripper_holds_a_light_ball_through_an_arm_swing() {
    let (radius, x, mass) = (0.015, 0.0, 0.03);
    let held = run(true, radius, x, mass, 4);
    let dropped = run(false, radius, x, mass, 4);
    println!(
        "closed: ball in the wrist frame {:?} -> {:?} m, drop {:.4} m, finger {:.3} rad, torque \
         {:.2} N m, {} contacts, jitter {:.2e} m/s, spin {:.0} rad/s; open: drop {:.3} m, {} contacts",
        held.start_in_wrist.as_slice(),
        held.end_in_wrist.as_slice(),
        held.drop,
        held.finger,
        held.finger_torque,
        held.contacts,
        held.jitter,
        held.spin,
        dropped.drop,
        dropped.contacts
    );
    assert!(
        held.contacts >= 2,
        "the ball is not pinched: {} contacts",
        held.contacts
    );
    // Measured: 8 mm of settling in the grasp over the swing.
    assert!(
        (held.end_in_wrist - held.start_in_wrist).norm() < 0.015,
        "the ball slipped in the hand by {:.4} m",
        (held.end_in_wrist - held.start_in_wrist).norm()
    );
    assert!(held.drop < 0.02, "the held ball dropped {} m", held.drop);
    assert!(
        held.finger < 0.95,
        "the finger closed fully ({}): nothing between the fingers",
        held.finger
    );
    assert!(
        held.finger_torque.abs() > 0.3,
        "finger torque {}",
        held.finger_torque
    );
    // The still hand's ball creates no energy: with the stick spring on the geometric
    // contact point (not the material one) it spun at ~300 rad/s (0.12 J); with the
    // material slip (`sim::contact`, measured: 1 rad/s, 2.6 cm/s).
    let inertia = 0.4 * mass * radius * radius;
    let kinetic = 0.5 * mass * held.jitter * held.jitter + 0.5 * inertia * held.spin * held.spin;
    assert!(
        held.spin < 10.0,
        "the held ball spins at {} rad/s",
        held.spin
    );
    assert!(
        kinetic < 1e-4,
        "the held ball's kinetic energy in the hand is {kinetic} J"
    );
    assert!(
        dropped.drop > 0.5,
        "the ball should fall from the open hand"
    );
    assert_eq!(dropped.contacts, 0);
}

/// A ball pinched between the fixed jaw and the closing finger (HRP-2's hand), its weight
/// along the jaws' open side (gravity turned along the hand's y): the finger meets it
/// tilted (about 0.2 rad), so the two contact points are not diametrically opposite, and
/// with point contacts alone the ball rolled about the line through them without slipping
/// at either, its centre walking out along the open side at 0.3 m/s^2 while it spun up to
/// 90 rad/s. The soft contacts' torsional friction (`ContactLaw::spin_torque`) holds it.
#[test]
fn a_ball_pinched_off_centre_does_not_roll_out_along_the_jaws() {
    for substeps in [4, 8] {
        let robot = common::fixed_hrp2(&[]);
        let mut scene = Scene::from_toml_str("").unwrap();
        scene.ground.height = -10.0;
        scene.simulation.substeps = substeps;
        let mut s = Simulator::with_robot(&scene, Some(robot), 0).unwrap();
        let (wrist_frame, iq_f, iv_f) = {
            let m = &s.robot.as_ref().unwrap().model;
            let j = m.joint_id("RARM_JOINT6").unwrap();
            (m.frame_id("RARM_LINK5").unwrap(), m.idx_q[j], m.idx_v[j])
        };
        let mut q_ref = s.robot.as_ref().unwrap().q.clone();
        q_ref[iq_f] = 0.0;
        {
            let r = s.robot.as_mut().unwrap();
            r.set_configuration(&q_ref);
            // A compliant finger servo, as in the grasp scene.
            r.kp[iv_f] = 400.0;
            r.kd[iv_f] = 40.0;
        }
        let wrist = |s: &mut Simulator| {
            let r = s.robot.as_mut().unwrap();
            r.begin_step();
            r.frame_placement(wrist_frame)
        };
        // Against the jaw's inner face (x = -0.025 in the wrist frame), 3 cm below the palm.
        let c = wrist(&mut s).act_point(&Vector3::new(-0.025 + 0.0152, 0.0, -0.195));
        let mut s = with_ball(s, &mut scene, &c, 0.015, 0.03);
        let g = s.gravity;
        let dt = s.dt;
        // Weightless while the finger closes; it stops where both jaws touch, squeezed
        // 0.01 rad further (about 24 N).
        s.gravity = Vector3::zeros();
        let mut stop = None;
        for k in 0..1500 {
            if stop.is_none() && s.robot_object_contact(0).0 >= 2 {
                stop = Some(s.robot.as_ref().unwrap().q[iq_f]);
            }
            q_ref[iq_f] = stop.map_or((0.3 * k as f64 * dt).min(1.0), |a| a + 0.01);
            s.set_joint_targets(&q_ref, None).unwrap();
            s.step();
        }
        let stop = stop.expect("the finger never pinched the ball");
        assert!(
            stop > 0.1,
            "the finger met the ball at {stop} rad, not tilted"
        );
        // Its weight along the hand's y (the arm hangs: the wrist's y is the world's).
        s.gravity = Vector3::new(0.0, -g.norm(), 0.0);
        let p0 = wrist(&mut s).act_inv_point(&s.objects[0].position);
        let mut spin: f64 = 0.0;
        for _ in 0..2000 {
            s.set_joint_targets(&q_ref, None).unwrap();
            s.step();
            spin = spin.max(s.objects[0].angular_velocity.norm());
        }
        let moved = (wrist(&mut s).act_inv_point(&s.objects[0].position) - p0).norm();
        println!(
            "substeps {substeps}: finger stopped at {stop:.3} rad; over 2 s the ball moved \
             {moved:.2e} m in the hand, spin at most {spin:.2e} rad/s, {} contacts",
            s.robot_object_contact(0).0
        );
        assert_eq!(
            s.robot_object_contact(0).0,
            2,
            "substeps {substeps}: not pinched"
        );
        assert!(
            moved < 1e-3,
            "substeps {substeps}: the ball moved {moved} m in the hand"
        );
        assert!(
            spin < 1.0,
            "substeps {substeps}: the ball spun at {spin} rad/s"
        );
    }
}
