//! Walks of the pattern generator on the simulated HRP-2, closed by the stabilizer:
//! final waist within 5 cm of the plan, foot slip <= 1 cm per stance, the true centre of
//! pressure inside the support polygon of the loaded feet and the F/T-measured ZMP within
//! 2 mm of it (its measured error bound), no fall; and the
//! stabilizer tracks the plan better than the open loop does.
//!
//! Regressions: (1) the attitude estimate integrated one instantaneous gyro sample per 5 ms
//! control period; the samples alias the contact vibrations and the estimate drifted by
//! 1.5 deg over a walk, so the body attitude feedback leaned the robot forward (CoM 2.5 cm
//! ahead of the plan). (2) Without the foot force difference control the swing foot,
//! landing ~3 mm lower than planned (sinkage and roll of the support foot in the compliant
//! contact), touched down ~0.07 s early under position control, levered the robot back
//! onto the old support foot and delayed the weight transfer; the CoM overshot outward
//! and the ZMP rocked to the sole's outer edge (the sideways walk left the polygon by
//! 11 mm).
//!
//! The walks use the pattern generator's nominal timing (0.78 s single support, 0.02 s
//! double support). Regression: with leg effort limits of 216 N m the swing ankle, which
//! must accelerate its 22.5 kg m^2 reflected rotor inertia, saturated and the robot fell;
//! the URDF's limits are now chosen so that the nominal walk's torques fit.

use std::path::PathBuf;

use sim::{Scene, Simulator};
use stabilizer::StabilizerParams;
use stabilizer::closed_loop::{ClosedLoopConfig, ClosedLoopRun, Summary, run};
use walk::{PlanSpec, WalkParams};

fn scene() -> Scene {
    Scene::from_file(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenes/empty_room.toml"))
        .expect("scene")
}

fn params() -> WalkParams {
    WalkParams::default()
}

fn run_walk(plan: PlanSpec, stabilized: bool) -> ClosedLoopRun {
    let mut s = Simulator::new(&scene(), 0).expect("sim");
    let cfg = ClosedLoopConfig {
        plan,
        walk: params(),
        stabilizer: stabilized.then(StabilizerParams::default),
        duration: None,
        pushes: vec![],
        record: true,
    };
    let r = run(&mut s, &cfg).expect("run");
    eprintln!("{}", serde_json::to_string(&r.summary).unwrap_or_default());
    r
}

/// Tracking of the plan: RMS distance of the F/T ZMP from the reference over the single
/// supports, and the largest horizontal CoM error (m).
struct Tracking {
    zmp_rms: f64,
    com_max: f64,
}

fn tracking(r: &ClosedLoopRun) -> Tracking {
    let (mut s2, mut n, mut com_max) = (0.0, 0usize, 0.0f64);
    for (p, m) in r.planned.iter().zip(&r.measured) {
        com_max = com_max.max((m.com.xy() - p.com.xy()).norm());
        if p.support != "double" && m.zmp.x.is_finite() {
            s2 += (m.zmp - p.zmp_ref).norm_squared();
            n += 1;
        }
    }
    Tracking {
        zmp_rms: (s2 / n.max(1) as f64).sqrt(),
        com_max,
    }
}

fn check(s: &Summary) {
    assert!(!s.fell, "fell at {:?}", s.fall_time);
    assert!(
        s.final_waist_error < 0.05,
        "final waist error {} m",
        s.final_waist_error
    );
    assert!(s.max_foot_slip <= 0.01, "foot slip {} m", s.max_foot_slip);
    // The true centre of pressure (contact forces) is inside by construction (the contact
    // points lie in the sole rectangles of the polygon); the F/T ZMP may leave it by its
    // measurement error, at most 1.6 mm over these walks (tests/ft_zmp.rs: 0.8 mm in single
    // support, where the F/T noise alone is 0.2 mm std at full load; up to 1.6 mm at the
    // weight transfers, where a lightly loaded foot's noise counts more): 2 mm allowed.
    assert!(
        s.max_cop_margin_violation <= 5e-4,
        "true CoP outside by {} m",
        s.max_cop_margin_violation
    );
    assert!(
        s.max_zmp_margin_violation <= 0.002,
        "ZMP outside by {} m",
        s.max_zmp_margin_violation
    );
}

/// The stabilized walk passes [`check`] and tracks the plan better than the open loop:
/// ZMP RMS error at most 35 %, CoM error at most 40 % of the open loop's (measured: 14-17 %
/// and 16-30 %).
fn check_against_open_loop(name: &str, plan: PlanSpec) {
    let st = run_walk(plan.clone(), true);
    check(&st.summary);
    let ol = run_walk(plan, false);
    let (a, b) = (tracking(&st), tracking(&ol));
    eprintln!(
        "{name}: ZMP RMS error {:.4} m (open loop {:.4}), max CoM error {:.4} m (open loop {:.4})",
        a.zmp_rms, b.zmp_rms, a.com_max, b.com_max
    );
    assert!(
        a.zmp_rms <= 0.35 * b.zmp_rms,
        "ZMP RMS error {} m stabilized vs {} m open loop",
        a.zmp_rms,
        b.zmp_rms
    );
    assert!(
        a.com_max <= 0.4 * b.com_max,
        "CoM error {} m stabilized vs {} m open loop",
        a.com_max,
        b.com_max
    );
}

fn scenario(name: &str) -> PlanSpec {
    PlanSpec::from_toml_file(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../scenarios")
            .join(name),
    )
    .expect("scenario")
}

#[test]
fn straight_ten_steps() {
    check_against_open_loop("straight", scenario("walk_straight.toml"));
}

#[test]
fn turn_on_a_one_metre_radius() {
    check_against_open_loop("turn", scenario("walk_turn.toml"));
}

#[test]
fn sideways() {
    let plan = scenario("walk_sideways.toml");
    let r = run_walk(plan.clone(), true);
    check(&r.summary);
    // The walk went where it was planned: 3 x 0.08 m to the left.
    let end = r.measured.last().expect("rows").q[1] - r.measured[0].q[1];
    assert!((end - 0.24).abs() < 0.05, "moved {end} m sideways");
    check_against_open_loop("sideways", plan);
}

/// The plan's stance width must be the initial one (sole centres 0.21 m apart in
/// half-sitting): with 0.19 m, as the CLI default once had, the right foot steps 2 cm
/// inwards (the ZMP reference on it at y = -0.085 m instead of -0.105 m) and the whole walk
/// runs 1 cm left of the start.
#[test]
fn straight_plan_keeps_the_initial_stance_width() {
    let plan = scenario("walk_straight.toml");
    let default = PlanSpec::straight(10, 0.2, 0.21);
    assert_eq!(plan.steps.len(), default.steps.len());
    for (i, (s, d)) in plan.steps.iter().zip(&default.steps).enumerate() {
        assert!((s.y.abs() - 0.21).abs() < 1e-12, "step {i}: y = {}", s.y);
        assert!(
            (s.x - d.x).abs() < 1e-12 && (s.y - d.y).abs() < 1e-12,
            "step {i}"
        );
    }
    let r = run_walk(plan, true);
    let y_end = r.planned.last().expect("rows").q[1];
    assert!(y_end.abs() < 1e-3, "planned waist ends at y = {y_end}");
}

/// A lateral push of 130 N for 0.1 s on the waist in the middle of the straight walk
/// (t = 7.39 s, early in a left single support): the open loop falls (it survives at most
/// ~82 N at this phase), the stabilized robot walks on (up to ~180 N).
#[test]
fn lateral_push_while_walking_is_survived_only_with_the_stabilizer() {
    let push = |stabilized: bool| {
        let mut s = Simulator::new(&scene(), 0).expect("sim");
        let cfg = ClosedLoopConfig {
            plan: scenario("walk_straight.toml"),
            walk: params(),
            stabilizer: stabilized.then(StabilizerParams::default),
            duration: None,
            pushes: vec![sim::Push {
                joint: 1,
                force: nalgebra::Vector3::new(0.0, 130.0, 0.0),
                start: 7.39,
                duration: 0.1,
            }],
            record: false,
        };
        run(&mut s, &cfg).expect("run").summary
    };
    let st = push(true);
    assert!(!st.fell, "stabilized robot fell at {:?}", st.fall_time);
    assert!(st.final_waist_error < 0.05, "{}", st.final_waist_error);
    let ol = push(false);
    assert!(
        ol.fell,
        "the open loop survived the push: the test proves nothing"
    );
}
