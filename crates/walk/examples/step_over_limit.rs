//! The largest obstacle the step-over planner crosses at a given width (default 0.10 m):
//! scans heights upwards in 1 cm steps from 5 cm and prints, for each, the plan or the
//! constraint that stops it, then the largest height crossed.
//!
//! `cargo run --release -p walkvision-walk --example step_over_limit [-- WIDTH]`

use walk::step_over::{Obstacle, StepOverParams, plan_step_over};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/hrp2");
    let m =
        model::Model::from_urdf_file(root.join("hrp2.urdf"), model::urdf::RootJoint::FreeFlyer)?;
    let q0 =
        model::posture::Posture::from_file(root.join("half_sitting.toml"))?.configuration(&m)?;
    let width: f64 = match std::env::args().nth(1) {
        Some(a) => a.parse()?,
        None => 0.10,
    };
    let (wp, sp) = (walk::WalkParams::default(), StepOverParams::default());
    let mut best: Option<f64> = None;
    let mut stop = None;
    for k in 5..=40 {
        let h = k as f64 * 0.01;
        match plan_step_over(&m, &wp, &sp, &q0, &Obstacle::new(0.6, width, h)) {
            Ok(s) => {
                println!(
                    "{width:.2} x {h:.2}: crossed (L {:.3} m, lowering {:.3} m, apex {:.3} m, pitch {:?}; clearance {:.4} m at {} ; ZMP error {:.4} m)",
                    s.plan.step_length,
                    s.plan.lowering,
                    s.plan.apex,
                    s.plan.pitch,
                    s.clearance.distance,
                    s.clearance.link,
                    s.zmp_error
                );
                best = Some(h);
            }
            Err(e) => {
                println!("{width:.2} x {h:.2}: refused [{}]: {e}", e.constraint());
                if stop.is_none() {
                    stop = Some((h, e.to_string()));
                }
            }
        }
    }
    match best {
        Some(h) => println!("largest height crossed at width {width:.2} m: {h:.2} m"),
        None => println!("no height crossed at width {width:.2} m"),
    }
    if let Some((h, e)) = stop {
        println!("first refusal: {h:.2} m: {e}");
    }
    Ok(())
}
