//! Probe: plan a step-over and print the figures.
use walk::step_over::{Obstacle, StepOverParams, plan_step_over};

fn main() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/hrp2");
    let m = model::Model::from_urdf_file(root.join("hrp2.urdf"), model::urdf::RootJoint::FreeFlyer)
        .unwrap();
    let q0 = model::posture::Posture::from_file(root.join("half_sitting.toml"))
        .unwrap()
        .configuration(&m)
        .unwrap();
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().unwrap())
        .collect();
    let (w, h) = (
        args.first().copied().unwrap_or(0.1),
        args.get(1).copied().unwrap_or(0.05),
    );
    let o = Obstacle::new(0.6, w, h);
    let t = std::time::Instant::now();
    match plan_step_over(
        &m,
        &walk::WalkParams::default(),
        &StepOverParams::default(),
        &q0,
        &o,
    ) {
        Ok(s) => println!(
            "{w}x{h}: L {:.3} low {:.3} apex {:.3} pitch {:?} cand {} clearance {:.4} {} t {:.2} margin {:.4} err1 {:.4} err2 {:.4} ({:?})",
            s.plan.step_length,
            s.plan.lowering,
            s.plan.apex,
            s.plan.pitch,
            s.plan.candidates,
            s.clearance.distance,
            s.clearance.link,
            s.clearance.t,
            s.zmp_margin,
            s.zmp_error_first,
            s.zmp_error,
            t.elapsed()
        ),
        Err(e) => println!("{w}x{h}: {e} ({:?})", t.elapsed()),
    }
}
