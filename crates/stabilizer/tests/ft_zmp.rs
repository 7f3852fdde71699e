//! The ZMP measured from the ankle F/T sensors against the true centre of pressure of the
//! simulator's contact forces, over a stabilized walk.
//!
//! The simulated sensor reads the wrench transmitted from the foot (contact wrench less the
//! foot's gravity and inertia), in the sensor frame. The measured ZMP adds back the foot's
//! weight and inertia ([`stabilizer::SensorLoad`], 1.2 kg at its CoM from the model, its
//! acceleration from the robot's kinematics) and leaves out a foot whose compensated
//! vertical force is below 10 N. Regression: with the raw readings and the
//! unloaded foot summed in, the swing foot's (minus) weight sat on a lever of a whole step
//! (0.2 m lateral, up to 0.2 m fore-aft), and the F/T ZMP was off by up to 8.7 mm laterally,
//! always outward, in single support (RMS 4.4 mm fore-aft); the support foot's own weight
//! added ~2 mm fore-aft.
//!
//! Remaining error: the F/T noise (1 N, 0.05 N m std: `sqrt(0.05^2 + (0.105 * 1)^2) / 570 N`
//! = 0.2 mm std at full load, 0.8 mm max measured in single support; more at the weight
//! transfers, where a lightly loaded foot's noise counts: 1.6 mm max measured).

use std::path::PathBuf;

use sim::{Scene, Simulator};
use stabilizer::StabilizerParams;
use stabilizer::closed_loop::{ClosedLoopConfig, run};
use walk::{PlanSpec, WalkParams};

fn scenario(name: &str) -> PlanSpec {
    PlanSpec::from_toml_file(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../scenarios")
            .join(name),
    )
    .expect("scenario")
}

/// Largest |F/T ZMP - true CoP| (m) in single support (one foot carries more than 300 N,
/// the other none) and over all loaded ticks.
fn ft_error(name: &str) -> (f64, f64) {
    let scene = Scene::from_file(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenes/empty_room.toml"),
    )
    .expect("scene");
    let mut s = Simulator::new(&scene, 0).expect("sim");
    let cfg = ClosedLoopConfig {
        plan: scenario(name),
        walk: WalkParams::default(),
        stabilizer: Some(StabilizerParams::default()),
        duration: None,
        pushes: vec![],
        record: true,
    };
    let r = run(&mut s, &cfg).expect("run");
    assert!(!r.summary.fell);
    let (mut single, mut all, mut n_single) = (0.0f64, 0.0f64, 0usize);
    for c in &r.contacts {
        if !(c.zmp_ft.x.is_finite() && c.cop.x.is_finite()) {
            continue;
        }
        let e = (c.zmp_ft - c.cop).norm();
        let (fr, fl) = (c.right_force.z, c.left_force.z);
        if (fr > 300.0 && fl == 0.0) || (fl > 300.0 && fr == 0.0) {
            single = single.max(e);
            n_single += 1;
        }
        // Transitions included, but only once both feet are clearly loaded or unloaded
        // (a foot whose compensated reading is below `FT_MIN_FOOT_FORCE` = 10 N is left out of
        // the F/T ZMP).
        if (fr == 0.0 || fr > 30.0) && (fl == 0.0 || fl > 30.0) {
            all = all.max(e);
        }
    }
    assert!(
        n_single > 500,
        "{name}: only {n_single} single-support ticks"
    );
    eprintln!(
        "{name}: |F/T ZMP - CoP| max {:.2} mm in single support ({n_single} ticks), {:.2} mm over all loaded ticks; \
         outside the polygon: F/T ZMP {:.2} mm, true CoP {:.2} mm",
        single * 1e3,
        all * 1e3,
        r.summary.max_zmp_margin_violation * 1e3,
        r.summary.max_cop_margin_violation * 1e3
    );
    (single, all)
}

/// In single support the F/T ZMP is within 1 mm of the true centre of pressure, over the
/// whole walk within 2 mm (measured 0.71-0.79 mm and 1.28-1.57 mm).
#[test]
fn ft_zmp_matches_the_true_centre_of_pressure() {
    for name in ["walk_straight.toml", "walk_turn.toml", "walk_sideways.toml"] {
        let (single, all) = ft_error(name);
        assert!(single <= 0.001, "{name}: {single} m in single support");
        assert!(all <= 0.002, "{name}: {all} m over the walk");
    }
}
