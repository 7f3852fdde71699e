//! Shared helpers of the integration tests: the HRP-2 model and its half-sitting posture.
#![allow(dead_code)]

use nalgebra::DVector;
use walk::{WalkSample, WalkTrajectory};

/// Path of a file under the workspace's `robots/hrp2`.
pub fn robot_file(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../robots/hrp2")
        .join(name)
}

/// The HRP-2 model and the half-sitting configuration.
pub fn hrp2() -> (model::Model, DVector<f64>) {
    let m =
        model::Model::from_urdf_file(robot_file("hrp2.urdf"), model::urdf::RootJoint::FreeFlyer)
            .expect("hrp2.urdf");
    let q0 = model::posture::Posture::from_file(robot_file("half_sitting.toml"))
        .expect("half_sitting.toml")
        .configuration(&m)
        .expect("posture");
    (m, q0)
}

/// Max |error| per axis over the samples after `skip`.
pub fn max_err(s: &[WalkSample], f: impl Fn(&WalkSample) -> nalgebra::Vector2<f64>) -> (f64, f64) {
    let (mut x, mut y) = (0.0f64, 0.0f64);
    for k in s {
        let e = f(k) - k.zmp_ref;
        x = x.max(e.x.abs());
        y = y.max(e.y.abs());
    }
    (x, y)
}

/// Summary line of a walk.
pub fn report(name: &str, w: &WalkTrajectory) {
    let s = &w.samples[2..w.samples.len() - 2];
    let c = max_err(s, |k| k.zmp_cart);
    let f = max_err(s, |k| k.zmp_first);
    let z = max_err(s, |k| k.zmp);
    let margin = s.iter().map(|k| k.margin).fold(f64::INFINITY, f64::min);
    eprintln!(
        "{name}: {} ticks; max |p - p_ref| cart ({:.4}, {:.4}) mb1 ({:.4}, {:.4}) mb2 ({:.4}, {:.4}) m; min margin {:.4} m",
        w.samples.len(),
        c.0,
        c.1,
        f.0,
        f.1,
        z.0,
        z.1,
        margin
    );
}

/// The initial soles `(left, right)` of the half-sitting posture.
pub fn initial_soles(m: &model::Model, q0: &DVector<f64>) -> (walk::Pose2, walk::Pose2) {
    let mut d = model::Data::new(m);
    model::forward_kinematics(m, &mut d, q0);
    model::update_frame_placements(m, &mut d);
    let f = |n: &str| {
        let p = d.omf[m.frame_id(n).unwrap()];
        walk::Pose2::new(p.trans.x, p.trans.y, walk::wholebody::yaw_of(&p.rot))
    };
    (f("l_sole"), f("r_sole"))
}

/// Check the physical properties every walk must have; returns the minimum margin.
pub fn check_walk(
    name: &str,
    m: &model::Model,
    w: &WalkTrajectory,
    params: &walk::WalkParams,
) -> f64 {
    report(name, w);
    let s = &w.samples;
    // joint limits
    for k in s {
        for i in 7..m.nq {
            assert!(
                k.q[i] >= m.lower_position_limit[i] - 1e-9
                    && k.q[i] <= m.upper_position_limit[i] + 1e-9,
                "{name}: q[{i}] = {} outside limits at tick {}",
                k.q[i],
                k.index
            );
        }
    }
    // feet never collide; swing foot above ground and below the apex
    let hmax = w
        .footsteps
        .iter()
        .map(|f| f.step_height)
        .fold(0.0, f64::max);
    let gz = s[0].left.z;
    for k in s {
        let l = walk::footsteps::sole_rect(&k.left.pose2(), params);
        let r = walk::footsteps::sole_rect(&k.right.pose2(), params);
        assert!(!l.overlaps(&r), "{name}: soles overlap at tick {}", k.index);
        for f in [&k.left, &k.right] {
            assert!(
                f.z >= gz - 1e-12 && f.z <= gz + hmax + 1e-9,
                "{name}: sole z {} at tick {}",
                f.z,
                k.index
            );
        }
        match k.support {
            walk::Support::Left => assert!((k.left.z - gz).abs() < 1e-12),
            walk::Support::Right => assert!((k.right.z - gz).abs() < 1e-12),
            walk::Support::Double => {
                assert!((k.left.z - gz).abs() < 1e-12 && (k.right.z - gz).abs() < 1e-12)
            }
        }
    }
    // the model's CoM equals the planned CoM horizontally (every stage realises its CoM)
    {
        let worst = s
            .iter()
            .map(|k| ((k.com_model - k.com).xy()).norm())
            .fold(0.0, f64::max);
        eprintln!("{name}: model CoM off the plan by at most {worst:.2e} m");
        assert!(worst < 5e-4, "{name}: model CoM off the plan by {worst} m");
    }
    // the realised soles are where they were planned
    let mut d = model::Data::new(m);
    for k in s.iter().step_by(37) {
        model::forward_kinematics(m, &mut d, &k.q);
        model::update_frame_placements(m, &mut d);
        let pl = d.omf[m.frame_id("l_sole").unwrap()].trans;
        let pr = d.omf[m.frame_id("r_sole").unwrap()].trans;
        assert!((pl - nalgebra::Vector3::new(k.left.x, k.left.y, k.left.z)).norm() < 1e-9);
        assert!((pr - nalgebra::Vector3::new(k.right.x, k.right.y, k.right.z)).norm() < 1e-9);
    }
    // ends standing in double support with the CoM between the feet
    let last = s.last().unwrap();
    assert_eq!(last.support, walk::Support::Double);
    let mid = nalgebra::Vector2::new(
        0.5 * (last.left.x + last.right.x),
        0.5 * (last.left.y + last.right.y),
    );
    assert!(
        (last.com.xy() - mid).norm() < 0.05,
        "{name}: final CoM {:?} vs mid-feet {mid:?}",
        last.com
    );
    assert!(
        last.com_vel.norm() < 5e-3,
        "{name}: still moving at the end: {:?}",
        last.com_vel
    );
    s.iter().map(|k| k.margin).fold(f64::INFINITY, f64::min)
}
