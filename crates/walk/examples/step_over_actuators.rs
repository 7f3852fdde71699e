//! Step-over plans against the actuators (issue 9, item 4): for each obstacle, whether the
//! planner crosses it with every swing-leg torque within the URDF effort limit (armature
//! included), the single support it chose, the peak torque ratio of every swing-leg joint,
//! or the constraint that refused it; with `--scan`, the widest obstacle at 5 cm height and
//! the highest at 10 cm width (1 cm / 0.5 cm steps) under that rule.
//!
//! `cargo run --release -p walkvision-walk --example step_over_actuators [-- W,H[,GAP] ... | --scan]`
//! (default: the README's five obstacles, 10x5, 15x5, 10x10, 20x5 and 10x11 with a 3 cm
//! approach gap). `--ratio R` sets `max_swing_torque_ratio` (default 1.0).

use walk::step_over::{Obstacle, StepOverParams, plan_step_over};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/hrp2");
    let mut m =
        model::Model::from_urdf_file(root.join("hrp2.urdf"), model::urdf::RootJoint::FreeFlyer)?;
    model::posture::Armature::from_file(root.join("armature.toml"))?.apply(&mut m)?;
    let q0 =
        model::posture::Posture::from_file(root.join("half_sitting.toml"))?.configuration(&m)?;
    let wp = walk::WalkParams::default();
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let mut ratio = 1.0;
    if let Some(i) = args.iter().position(|a| a == "--ratio") {
        ratio = args.get(i + 1).ok_or("--ratio needs a value")?.parse()?;
        args.drain(i..i + 2);
    }
    let scan = args.iter().any(|a| a == "--scan");
    args.retain(|a| a != "--scan");
    let mut list: Vec<(f64, f64, f64)> = Vec::new();
    for a in &args {
        let v: Vec<f64> = a
            .split(',')
            .map(str::parse)
            .collect::<Result<_, _>>()
            .map_err(|e| format!("{a}: {e}"))?;
        match v[..] {
            [w, h] => list.push((w, h, 0.01)),
            [w, h, g] => list.push((w, h, g)),
            _ => return Err(format!("{a}: expected W,H or W,H,GAP").into()),
        }
    }
    if list.is_empty() && !scan {
        list = vec![
            (0.10, 0.05, 0.01),
            (0.15, 0.05, 0.01),
            (0.10, 0.10, 0.01),
            (0.20, 0.05, 0.01),
            (0.10, 0.11, 0.03),
        ];
    }
    let plan = |w: f64, h: f64, gap: f64| {
        let sp = StepOverParams {
            approach_gap: gap,
            max_swing_torque_ratio: ratio,
            ..StepOverParams::default()
        };
        let t0 = std::time::Instant::now();
        let r = plan_step_over(&m, &wp, &sp, &q0, &Obstacle::new(0.6, w, h));
        (r, t0.elapsed().as_secs_f64())
    };
    for &(w, h, gap) in &list {
        let (r, secs) = plan(w, h, gap);
        match r {
            Ok(s) => {
                let st = &s.motion.swing_torque;
                println!(
                    "{w:.3} x {h:.3} (gap {gap:.2}): planned, single support {:.1} s, peak {:.3} x limit at {} ({:.1} / {:.1} N m, t {:.3} s); clearance {:.4} m ({}), ZMP margin {:.4} m, lowering {:.3} m; {} candidates, {secs:.1} s",
                    s.plan.single_support,
                    st.ratio,
                    st.joint,
                    st.torque,
                    st.limit,
                    st.t,
                    s.clearance.distance,
                    s.clearance.link,
                    s.zmp_margin,
                    s.plan.lowering,
                    s.plan.candidates
                );
                let per: Vec<String> = st
                    .per_joint
                    .iter()
                    .map(|p| format!("{} {:.2}", p.joint, p.ratio))
                    .collect();
                println!("    per joint: {}", per.join(", "));
            }
            Err(e) => println!(
                "{w:.3} x {h:.3} (gap {gap:.2}): refused [{}]: {e} ({secs:.1} s)",
                e.constraint()
            ),
        }
    }
    if scan {
        let mut widest = None;
        for k in 10..=25 {
            let w = k as f64 * 0.01;
            let (r, _) = plan(w, 0.05, 0.01);
            match r {
                Ok(s) => {
                    println!(
                        "scan width {w:.2} x 0.05: planned ({:.1} s, {:.3} x at {})",
                        s.plan.single_support,
                        s.motion.swing_torque.ratio,
                        s.motion.swing_torque.joint
                    );
                    widest = Some(w);
                }
                Err(e) => {
                    println!(
                        "scan width {w:.2} x 0.05: refused [{}]: {e}",
                        e.constraint()
                    );
                    break;
                }
            }
        }
        println!("widest at 5 cm: {widest:?}");
        for gap in [0.01, 0.03] {
            let mut highest = None;
            for k in 16..=26 {
                let h = k as f64 * 0.005;
                let (r, _) = plan(0.10, h, gap);
                match r {
                    Ok(s) => {
                        println!(
                            "scan height 0.10 x {h:.3} (gap {gap:.2}): planned ({:.1} s, {:.3} x at {})",
                            s.plan.single_support,
                            s.motion.swing_torque.ratio,
                            s.motion.swing_torque.joint
                        );
                        highest = Some(h);
                    }
                    Err(e) => {
                        println!(
                            "scan height 0.10 x {h:.3} (gap {gap:.2}): refused [{}]: {e}",
                            e.constraint()
                        );
                        break;
                    }
                }
            }
            println!("highest at 10 cm width (gap {gap:.2}): {highest:?}");
        }
    }
    Ok(())
}
