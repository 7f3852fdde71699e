//! Debug: closed-loop walk diagnostics.
use sim::{Scene, Simulator};
use stabilizer::StabilizerParams;
use stabilizer::closed_loop::{ClosedLoopConfig, run};
use walk::{PlanSpec, WalkParams};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let stab = args.get(1).map(|s| s == "on").unwrap_or(true);
    let dur: Option<f64> = args.get(2).and_then(|s| s.parse().ok());
    let scene = Scene::from_file("scenes/empty_room.toml").unwrap();
    let mut s = Simulator::new(&scene, 0).unwrap();
    let cfg = ClosedLoopConfig {
        plan: PlanSpec::straight(10, 0.2, 0.19),
        walk: {
            let mut w = WalkParams::default();
            if let Ok(x) = std::env::var("SS") {
                w.single_support = x.parse().unwrap();
            }
            w
        },
        stabilizer: stab.then(|| {
            toml::from_str::<StabilizerParams>(&std::env::var("STAB").unwrap_or_default()).unwrap()
        }),
        duration: dur,
        pushes: vec![],
        record: true,
    };
    let r = run(&mut s, &cfg).unwrap();
    for (i, m) in r.measured.iter().enumerate() {
        if i % 40 == 0 {
            let p = &r.planned[i];
            let d = r.diagnostics.get(i).copied().unwrap_or_default();
            println!(
                "t {:.2} {} com {:.4} {:.4} {:.4} plan {:.4} {:.4} zref {:.4} {:.4} zft {:.4} {:.4} pd {:.4} {:.4} dc {:.4} {:.4} tilt {:.4} {:.4} ankR {:.3} {:.3} att {:.3} {:.3}",
                m.t,
                m.support,
                m.com.x,
                m.com.y,
                m.com.z,
                p.com.x,
                p.com.y,
                m.zmp_ref.x,
                m.zmp_ref.y,
                m.zmp.x,
                m.zmp.y,
                d.zmp_desired.x,
                d.zmp_desired.y,
                d.com_offset.x,
                d.com_offset.y,
                d.tilt.x,
                d.tilt.y,
                d.ankle_right.x,
                d.ankle_right.y,
                d.attitude_correction.x,
                d.attitude_correction.y
            );
        }
    }
    println!(
        "{:?}",
        (
            r.summary.fell,
            r.summary.fall_time,
            r.summary.final_waist_error,
            r.summary.max_foot_slip,
            r.summary.max_zmp_margin_violation
        )
    );
}
