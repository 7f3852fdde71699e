//! Debug: print the standing robot's state.
use sim::{Scene, Simulator};
fn main() {
    let scene = Scene::from_file("scenes/empty_room.toml").unwrap();
    let mut s = Simulator::new(&scene, 0).unwrap();
    let fr = s.robot.as_ref().unwrap().model.frame_id("r_sole").unwrap();
    for k in 0..3000 {
        s.step();
        if (k > 1000 && k < 1060 && k % 3 == 0) || k % 1000 == 0 {
            let r = s.robot.as_ref().unwrap();
            let m = r.frame_placement(fr);
            let nt = s.targets.len();
            let _ = nt;
            println!(
                "t {:.3} sole {:.5} {:.5} {:.6} base {:.5} {:.5} {:.5} rot_xz {:.5} ft {:?} fz {:.1} contacts {}",
                s.time,
                m.trans.x,
                m.trans.y,
                m.trans.z,
                r.q[0],
                r.q[1],
                r.q[2],
                m.rot[(0, 2)],
                s.readings.ft_true[0].force.as_slice(),
                s.robot_normal_force(6),
                s.active_robot_contacts()
            );
        }
    }
}
