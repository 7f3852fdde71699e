//! Debug: timeline of a crossing and joint values along stage 1.
use walk::step_over::*;

fn main() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/hrp2");
    let m = model::Model::from_urdf_file(root.join("hrp2.urdf"), model::urdf::RootJoint::FreeFlyer).unwrap();
    let q0 = model::posture::Posture::from_file(root.join("half_sitting.toml")).unwrap().configuration(&m).unwrap();
    let a: Vec<f64> = std::env::args().skip(1).map(|a| a.parse().unwrap()).collect();
    let o = Obstacle::new(0.6, a[0], a[1]);
    let sp = StepOverParams::default();
    let wp = walk_params_for(&walk::WalkParams::default(), &sp);
    let mut rl = Realiser::new(&m, &wp, &q0).unwrap();
    let e = o.enlarged();
    let length = wp.sole_length + e.width + 2.0 * sp.approach_gap + a[4];
    let (plan, cr) = crossing_footsteps(&o, &sp, wp.sole_length, rl.initial_feet(), length).unwrap();
    let r = rl.reference(&plan).unwrap();
    for (i, s) in r.timeline.steps().iter().enumerate() {
        println!("step {i} {:?} from {:.3} to {:.3} swing [{:.3}, {:.3}]", s.foot, s.from.x, s.pose.x, r.swing_start(i, wp.dt), r.swing_end(i, wp.dt));
    }
    println!("crossing {cr:?}");
    let h = crossing_height(&r, cr, rl.zc, a[2], &sp, wp.dt).unwrap();
    let sw = crossing_swings(&r, cr, &o, a[3], (a[5], a[6]), &wp, &sp, rl.ground_z).unwrap();
    let mut q = q0.clone();
    let none = motion::Checks { obstacle: None, min_knee: None };
    let names: Vec<&str> = m.actuated_joint_names().collect();
    let k0 = (r.swing_start(cr[0], wp.dt) / wp.dt) as usize - 100;
    let k1 = (r.swing_end(cr[1], wp.dt) / wp.dt) as usize + 100;
    for k in (k0..k1).step_by(20) {
        let res = rl.check_ticks(&r, &mut std::iter::once(k), &h, &sw, &none);
        let (x, _) = r.stage1[k];
        let (l, rr, sup, _, _) = rl.feet(&r, k, &sw);
        // joint values by re-solving
        let _ = &mut q;
        println!("t {:.3} com {:.3} L ({:.3},{:.3}) R ({:.3},{:.3}) {:?} {:?}", k as f64 * wp.dt, x[0], l.x, l.z, rr.x, rr.z, sup, res.err().map(|e| e.to_string()));
    }
    let _ = names;
}
