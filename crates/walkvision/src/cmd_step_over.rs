//! `walkvision step-over ...`: walk up to a box obstacle, step over it with the CoM lowered
//! and walk on (Verrelst et al. 2006; Stasse et al. 2008, sec. 4), on the HRP-2 model.
//!
//! - `walkvision step-over --obstacle WIDTH,HEIGHT[,LENGTH] [--distance M] [--out DIR]`
//!   plans the crossing (`walk::step_over::plan_step_over`), realises it with both preview
//!   stages and writes `trajectory.csv` (the format of `walkvision walk`: time, base pose,
//!   joints by URDF name, planned CoM, ZMP reference, multi-body ZMP, support phase),
//!   `footsteps.csv`, `summary.json` (feasible or the limiting constraint, minimum
//!   leg-obstacle distance with the link and time, ZMP margins and errors, the chosen step
//!   length, CoM lowering, apex and sole pitches) and `clearance.svg`, a side view of the
//!   legs over the obstacle.
//! - `--scenario scenarios/step_over_*.toml` reads the obstacle, distance and parameters
//!   from a file instead.
//! - `--sim` runs the same motion on the simulated robot (`stabilizer::step_over`): the
//!   obstacle is a static box in the scene (`--scene`, default `scenes/empty_room.toml`),
//!   the plan is made from the simulated robot's posture on its floor, and the stabilizer
//!   closes the loop (`--no-stabilizer`: open loop, reported as it is). Writes beside the
//!   planned files `measured.csv` (the same columns: the simulated robot's true state, the
//!   ZMP measured by the ankle F/T sensors), `zmp.svg`, `com.svg`, `forces.svg`, `clearance_sim.svg`
//!   (the simulated legs over the obstacle) and a `sim` section in `summary.json`: fall,
//!   whether any contact feature of the robot touched the box and the largest force from
//!   it, the smallest exact distance between the simulated legs and the box (link, time),
//!   foot slip, the F/T ZMP against the support polygon, final waist error.
//!
//! The model is the URDF with the `armature.toml` beside it (when present): the planner
//! checks the swing legs' torques against the effort limits with it.
//!
//! A refused obstacle still writes `summary.json` (`"feasible": false`, the constraint and
//! its message) and the command exits with an error, before anything moves.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use model::Model;
use serde::Serialize;
use walk::WalkParams;
use walk::step_over::{
    LegCollision, Obstacle, ObstacleSize, StepOver, StepOverParams, StepOverScenario,
    obstacle_ahead, plan_step_over,
};

use crate::plot::{self, Polygon, Series};
use sim::Scene;
use stabilizer::StabilizerParams;
use stabilizer::closed_loop::ClosedLoopError;
use stabilizer::step_over::{StepOverSimConfig, run_step_over};

/// Arguments of `walkvision step-over`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Obstacle size `WIDTH,HEIGHT[,LENGTH]` (m): width along the walking direction,
    /// height, length across (default 0.6).
    #[arg(long, value_name = "W,H[,L]", required_unless_present = "scenario")]
    obstacle: Option<String>,
    /// Distance from the robot's toes to the obstacle's near face (m).
    #[arg(long, value_name = "M", default_value_t = 0.5)]
    distance: f64,
    /// Safety margin around the obstacle (m).
    #[arg(long, value_name = "M", default_value_t = 0.03)]
    margin: f64,
    /// Scenario file (`scenarios/step_over_*.toml`); overrides --obstacle/--distance/--margin.
    #[arg(long, value_name = "FILE.toml")]
    scenario: Option<PathBuf>,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "out/step_over")]
    out: PathBuf,
    /// Run the motion on the simulated robot, the obstacle in the scene.
    #[arg(long)]
    sim: bool,
    /// Scene of `--sim` (the obstacle is added to it).
    #[arg(
        long,
        value_name = "FILE.toml",
        default_value = "scenes/empty_room.toml"
    )]
    scene: PathBuf,
    /// With `--sim`: run open loop (no stabilizer).
    #[arg(long)]
    no_stabilizer: bool,
    /// With `--sim`: seed of the sensor noise (default: the scene's).
    #[arg(long)]
    seed: Option<u64>,
    /// Robot model.
    #[arg(long, value_name = "FILE", default_value = "robots/hrp2/hrp2.urdf")]
    urdf: PathBuf,
    /// Initial posture; default: `half_sitting.toml` beside the URDF.
    #[arg(long, value_name = "FILE")]
    posture: Option<PathBuf>,
    /// Do not write the plot.
    #[arg(long)]
    no_plots: bool,
}

fn default_length() -> f64 {
    0.6
}

use crate::paths::read;

fn parse_size(s: &str) -> Result<(f64, f64, Option<f64>)> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| {
            x.trim()
                .parse::<f64>()
                .with_context(|| format!("--obstacle: `{x}` is not a number"))
        })
        .collect::<Result<_>>()?;
    match v.as_slice() {
        [w, h] => Ok((*w, *h, None)),
        [w, h, l] => Ok((*w, *h, Some(*l))),
        _ => bail!("--obstacle takes WIDTH,HEIGHT[,LENGTH], got `{s}`"),
    }
}

#[derive(Serialize)]
struct Summary {
    feasible: bool,
    obstacle: Obstacle,
    #[serde(skip_serializing_if = "Option::is_none")]
    constraint: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    message: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    plan: Option<PlanSummary>,
    planning_ms: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    sim: Option<SimSummary>,
}

#[derive(Serialize)]
struct SimSummary {
    scene: String,
    seed: u64,
    /// The closed loop's summary (fall, waist error, slip, ZMP margins, stabilizer on/off).
    #[serde(flatten)]
    run: stabilizer::closed_loop::Summary,
    /// Contact with and distance to the obstacle.
    obstacle: stabilizer::step_over::ObstacleReport,
}

#[derive(Serialize)]
struct PlanSummary {
    step_length: f64,
    com_lowering: f64,
    apex_clearance: f64,
    trailing_toe_down_pitch: f64,
    leading_toe_up_pitch: f64,
    candidates: usize,
    crossing_steps: [usize; 2],
    min_clearance: walk::step_over::ClearanceReport,
    zmp_margin_min: f64,
    zmp_error_first_stage_max: f64,
    zmp_error_max: f64,
    swing_torque: walk::step_over::SwingTorque,
    ticks: usize,
    duration: f64,
}

/// Run `walkvision step-over`.
pub fn run(a: Args) -> Result<()> {
    let robot = crate::paths::load_robot(&a.urdf, a.posture.as_deref(), true)?;
    let (model, q0) = (robot.model, robot.q0);
    let (size, distance, sp, wp) = match &a.scenario {
        Some(f) => {
            let f = read(f)?;
            let s = StepOverScenario::from_toml_str(&f.text, &f.name())?;
            let o = s.obstacle;
            (
                (o.width, o.height, o.length, o.margin),
                s.distance,
                s.step_over,
                s.walk,
            )
        }
        None => {
            let text = a
                .obstacle
                .as_deref()
                .context("--obstacle or --scenario is required")?;
            let (w, h, l) = parse_size(text)?;
            (
                (w, h, l.unwrap_or(default_length()), a.margin),
                a.distance,
                StepOverParams::default(),
                WalkParams::default(),
            )
        }
    };
    let (w, h, length, margin) = size;
    let osize = ObstacleSize {
        width: w,
        height: h,
        length,
        margin,
    };
    if a.sim {
        return run_sim(&a, osize, distance, sp, wp);
    }
    // the obstacle's near face `distance` ahead of the front toe, centred between the feet
    let mut data = model::Data::new(&model);
    model::forward_kinematics(&model, &mut data, &q0);
    model::update_frame_placements(&model, &mut data);
    let sole = |n: &str| -> Result<nalgebra::Vector3<f64>> {
        let f = model
            .frame_id(n)
            .with_context(|| format!("the model has no frame `{n}`"))?;
        Ok(data.omf[f].trans)
    };
    let (l, r) = (sole("l_sole")?, sole("r_sole")?);
    let pose = |p: &nalgebra::Vector3<f64>| walk::Pose2::new(p.x, p.y, 0.0);
    let obstacle = obstacle_ahead(&osize, distance, pose(&l), pose(&r), wp.sole_length);
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let t0 = Instant::now();
    let res = plan_step_over(&model, &wp, &sp, &q0, &obstacle);
    let planning_ms = t0.elapsed().as_secs_f64() * 1e3;
    let s = match res {
        Ok(s) => s,
        Err(e) => {
            let summary = Summary {
                feasible: false,
                obstacle,
                constraint: Some(e.constraint().to_string()),
                message: Some(e.to_string()),
                plan: None,
                planning_ms,
                sim: None,
            };
            write_json(&a.out.join("summary.json"), &summary)?;
            bail!("obstacle {w} x {h} m refused ({}): {e}", e.constraint());
        }
    };
    write_planned(&a.out, &model, &s, a.no_plots)?;
    let summary = Summary {
        feasible: true,
        obstacle,
        constraint: None,
        message: None,
        plan: Some(plan_summary(&s)),
        planning_ms,
        sim: None,
    };
    write_json(&a.out.join("summary.json"), &summary)?;
    print_plan(w, h, &s, planning_ms, &a.out);
    Ok(())
}

fn plan_summary(s: &StepOver) -> PlanSummary {
    let m = &s.motion;
    PlanSummary {
        step_length: s.plan.step_length,
        com_lowering: s.plan.lowering,
        apex_clearance: s.plan.apex,
        trailing_toe_down_pitch: s.plan.pitch.0,
        leading_toe_up_pitch: s.plan.pitch.1,
        candidates: s.plan.candidates,
        crossing_steps: s.plan.crossing,
        min_clearance: s.clearance.clone(),
        zmp_margin_min: s.zmp_margin,
        zmp_error_first_stage_max: s.zmp_error_first,
        zmp_error_max: s.zmp_error,
        swing_torque: m.swing_torque.clone(),
        ticks: m.samples.len(),
        duration: m.samples.last().map(|k| k.t).unwrap_or(0.0),
    }
}

/// trajectory.csv, footsteps.csv and the planned side view.
fn write_planned(out: &Path, model: &Model, s: &StepOver, no_plots: bool) -> Result<()> {
    write_trajectory(&out.join("trajectory.csv"), model, s)?;
    write_footsteps(&out.join("footsteps.csv"), s)?;
    if !no_plots {
        let qs: Vec<(f64, &nalgebra::DVector<f64>)> =
            s.motion.samples.iter().map(|k| (k.t, &k.q)).collect();
        write_side_view(
            &out.join("clearance.svg"),
            model,
            s,
            &qs,
            "planned",
            (s.clearance.distance, &s.clearance.link, s.clearance.t),
        )?;
    }
    Ok(())
}

fn print_plan(w: f64, h: f64, s: &StepOver, planning_ms: f64, out: &Path) {
    println!(
        "stepped over {w} x {h} m: step {:.3} m, CoM lowered {:.3} m, apex +{:.3} m; min clearance {:.4} m ({} at {:.3} s); ZMP margin >= {:.4} m; max ZMP error {:.4} m (stage 1 {:.4} m); swing torque {:.2} x limit ({}); planned in {planning_ms:.0} ms -> {}",
        s.plan.step_length,
        s.plan.lowering,
        s.plan.apex,
        s.clearance.distance,
        s.clearance.link,
        s.clearance.t,
        s.zmp_margin,
        s.zmp_error,
        s.zmp_error_first,
        s.motion.swing_torque.ratio,
        s.motion.swing_torque.joint,
        out.display()
    );
}

/// `--sim`: plan from the simulated robot's posture and run the motion on the simulator.
fn run_sim(
    a: &Args,
    size: ObstacleSize,
    distance: f64,
    sp: StepOverParams,
    wp: WalkParams,
) -> Result<()> {
    let scene = Scene::from_file(&a.scene)?;
    let seed = a.seed.unwrap_or(scene.sensors.seed);
    let cfg = StepOverSimConfig {
        obstacle: size,
        distance,
        step_over: sp,
        walk: wp,
        stabilizer: (!a.no_stabilizer).then(StabilizerParams::default),
        settle: 1.0,
        record: true,
    };
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let t0 = Instant::now();
    let r = match run_step_over(&scene, seed, &cfg) {
        Ok(r) => r,
        Err(ClosedLoopError::StepOver(e)) => {
            let planning_ms = t0.elapsed().as_secs_f64() * 1e3;
            let summary = serde_json::json!({
                "feasible": false,
                "constraint": e.constraint(),
                "message": e.to_string(),
                "planning_ms": planning_ms,
            });
            write_json(&a.out.join("summary.json"), &summary)?;
            bail!(
                "obstacle {} x {} m refused ({}): {e}",
                size.width,
                size.height,
                e.constraint()
            );
        }
        Err(e) => return Err(e).context("step-over on the simulator"),
    };
    let elapsed_ms = t0.elapsed().as_secs_f64() * 1e3;
    let model = r
        .sim
        .robot
        .as_ref()
        .map(|x| x.model.clone())
        .context("the scene has no robot")?;
    let s = &r.plan;
    write_planned(&a.out, &model, s, a.no_plots)?;
    crate::trajectory_csv::write(
        &a.out.join("measured.csv"),
        &model,
        r.run.measured.iter().map(|k| crate::trajectory_csv::Row {
            t: k.t,
            q: &k.q,
            com: [k.com.x, k.com.y, k.com.z],
            zmp_ref: [k.zmp_ref.x, k.zmp_ref.y],
            zmp: [k.zmp.x, k.zmp.y],
            support: k.support,
        }),
    )?;
    let summary = Summary {
        feasible: true,
        obstacle: s.plan.obstacle,
        constraint: None,
        message: None,
        plan: Some(plan_summary(s)),
        planning_ms: elapsed_ms - r.run.summary.wall_time * 1e3,
        sim: Some(SimSummary {
            scene: a.scene.display().to_string(),
            seed,
            run: r.run.summary.clone(),
            obstacle: r.obstacle.clone(),
        }),
    };
    write_json(&a.out.join("summary.json"), &summary)?;
    if !a.no_plots {
        let qs: Vec<(f64, &nalgebra::DVector<f64>)> =
            r.run.measured.iter().map(|k| (k.t, &k.q)).collect();
        let o = &r.obstacle;
        write_side_view(
            &a.out.join("clearance_sim.svg"),
            &model,
            s,
            &qs,
            "simulated",
            (o.min_distance, &o.min_distance_link, o.min_distance_time),
        )?;
        crate::cmd_sim::plots(&a.out, &r.run, "step-over on the simulator")?;
    }
    let (sm, o) = (&r.run.summary, &r.obstacle);
    println!(
        "simulated step-over of {} x {} m ({}): fell {}, touched the obstacle {} (max force {:.1} N), min leg-obstacle distance {:.4} m ({} at {:.3} s), max foot slip {:.5} m, F/T ZMP outside the support polygon by at most {:.4} m, final waist error {:.4} m; {:.1} s simulated in {:.2} s -> {}",
        size.width,
        size.height,
        if sm.stabilizer {
            "stabilized"
        } else {
            "open loop"
        },
        sm.fell,
        o.touched,
        o.max_normal_force,
        o.min_distance,
        o.min_distance_link,
        o.min_distance_time,
        sm.max_foot_slip,
        sm.max_zmp_margin_violation,
        sm.final_waist_error,
        sm.duration,
        sm.wall_time,
        a.out.display()
    );
    Ok(())
}

fn write_json<T: Serialize>(path: &Path, v: &T) -> Result<()> {
    let s = serde_json::to_string_pretty(v)?;
    std::fs::write(path, s + "\n").with_context(|| format!("writing {}", path.display()))
}

fn write_trajectory(path: &Path, model: &Model, s: &StepOver) -> Result<()> {
    crate::trajectory_csv::write(
        path,
        model,
        s.motion.samples.iter().map(|k| crate::trajectory_csv::Row {
            t: k.t,
            q: &k.q,
            com: [k.com.x, k.com.y, k.com.z],
            zmp_ref: [k.zmp_ref.x, k.zmp_ref.y],
            zmp: [k.zmp.x, k.zmp.y],
            support: k.support.name(),
        }),
    )
}

fn write_footsteps(path: &Path, s: &StepOver) -> Result<()> {
    let mut out = String::from("step,foot,x,y,theta,single_support,double_support,crossing\n");
    for (i, f) in s.motion.footsteps.iter().enumerate() {
        writeln!(
            out,
            "{i},{},{:.6},{:.6},{:.6},{:.3},{:.3},{}",
            f.foot.name(),
            f.pose.x,
            f.pose.y,
            f.pose.theta,
            f.single_support,
            f.double_support,
            s.plan.crossing.contains(&i)
        )?;
    }
    std::fs::write(path, out).with_context(|| format!("writing {}", path.display()))
}

/// Side view (x, z): the real and enlarged obstacle, the legs' outlines every 0.15 s of the
/// two crossing swings, the paths of the soles' toes and heels, and the legs at the
/// instant of minimum clearance.
fn write_side_view(
    path: &Path,
    model: &Model,
    s: &StepOver,
    qs: &[(f64, &nalgebra::DVector<f64>)],
    what: &str,
    min: (f64, &str, f64),
) -> Result<()> {
    let col = LegCollision::new(model, &["RLEG_JOINT0", "LLEG_JOINT0"])?;
    let mut data = model::Data::new(model);
    let o = &s.plan.obstacle;
    let e = o.enlarged();
    let gz = s.motion.ground_z;
    let mut polys = vec![
        Polygon::rectangle(
            "enlarged obstacle",
            (o.x, gz + 0.5 * e.height),
            (0.5 * e.width, 0.5 * e.height),
            0.0,
            7,
        ),
        Polygon::rectangle(
            "obstacle",
            (o.x, gz + 0.5 * o.height),
            (0.5 * o.width, 0.5 * o.height),
            0.0,
            3,
        ),
    ];
    let (ta, tb) = (s.plan.crossing_times[0].0, s.plan.crossing_times[1].1);
    let mut next = ta;
    let mut first = true;
    for &(t, q) in qs {
        if t + 1e-9 < next || t > tb {
            continue;
        }
        next += 0.15;
        model::forward_kinematics(model, &mut data, q);
        for g in 0..col.len() {
            polys.push(Polygon {
                label: if first && g == 0 {
                    format!("{what} legs every 0.15 s")
                } else {
                    String::new()
                },
                vertices: col.side_outline(&data, g),
                color_index: 0,
            });
        }
        first = false;
    }
    // the legs at the minimum clearance
    let (dmin, link, tmin) = min;
    if let Some(&(t, q)) = qs
        .iter()
        .min_by(|a, b| (a.0 - tmin).abs().total_cmp(&(b.0 - tmin).abs()))
    {
        model::forward_kinematics(model, &mut data, q);
        for g in 0..col.len() {
            polys.push(Polygon {
                label: if g == 0 {
                    format!("legs at min clearance {dmin:.3} m ({link}, t = {t:.2} s)")
                } else {
                    String::new()
                },
                vertices: col.side_outline(&data, g),
                color_index: 1,
            });
        }
    }
    let half = 0.5 * 0.2172;
    let mut series = Vec::new();
    for (name, left, c) in [("left", true, 2usize), ("right", false, 4)] {
        let (mut xs, mut zs, mut xh, mut zh) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for k in s
            .motion
            .samples
            .iter()
            .filter(|k| k.t >= ta - 0.5 && k.t <= tb + 0.5)
        {
            let f = if left { &k.left } else { &k.right };
            xs.push(f.x + half);
            zs.push(f.z);
            xh.push(f.x - half);
            zh.push(f.z);
        }
        series.push(Series::line(format!("{name} sole (pivot) toe"), xs, zs, c));
        series.push(Series::line(format!("{name} sole (pivot) heel"), xh, zh, c).dashed());
    }
    let title = format!(
        "step over {:.2} x {:.2} m ({what}): CoM lowered {:.3} m, min clearance {dmin:.3} m",
        o.width, o.height, s.plan.lowering
    );
    plot::xz_plot_equal_aspect(path, &title, &series, &polys)
}
