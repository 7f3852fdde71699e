//! Debug: tracking of the swing foot.
use sim::{Scene, Simulator};
use stabilizer::closed_loop::{ClosedLoopConfig, run};
use walk::{PlanSpec, WalkParams};
fn main() {
    let scene = Scene::from_file("scenes/empty_room.toml").unwrap();
    let mut s = Simulator::new(&scene, 0).unwrap();
    let cfg = ClosedLoopConfig {
        plan: PlanSpec::straight(10, 0.2, 0.19),
        walk: WalkParams::default(),
        stabilizer: None,
        duration: Some(5.2),
        pushes: vec![],
        record: true,
    };
    let r = run(&mut s, &cfg).unwrap();
    let model = s.robot.as_ref().unwrap().model.clone();
    let mut d = model::Data::new(&model);
    let fr = model.frame_id("r_sole").unwrap();
    for (i, m) in r.measured.iter().enumerate() {
        if m.t > 4.0 && i % 4 == 0 {
            let p = &r.planned[i];
            model::forward_kinematics(&model, &mut d, &m.q);
            let sm = model::frame_placement(&model, &d, fr);
            model::forward_kinematics(&model, &mut d, &p.q);
            let sp = model::frame_placement(&model, &d, fr);
            let mut maxe: f64 = 0.0;
            let mut arg = 0;
            for k in 7..19 {
                let e = (m.q[k] - p.q[k]).abs();
                if e > maxe {
                    maxe = e;
                    arg = k - 7;
                }
            }
            let c = &r.contacts[i];
            println!(
                "t {:.3} {} rsole m {:.4} {:.4} {:.4} p {:.4} {:.4} {:.4} pitch m {:.4} maxerr {:.4} j{} fR {:.0} fL {:.0} base z {:.4} {:.4}",
                m.t,
                m.support,
                sm.trans.x,
                sm.trans.y,
                sm.trans.z,
                sp.trans.x,
                sp.trans.y,
                sp.trans.z,
                sm.rot[(0, 2)],
                maxe,
                arg,
                c.right_force.z,
                c.left_force.z,
                m.q[2],
                p.q[2]
            );
        }
    }
}
