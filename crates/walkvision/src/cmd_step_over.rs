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
//! - `--sim` would replay the motion in the simulator: the simulator crate does not yet
//!   take a joint trajectory with a static box in its scene from here (see the report of
//!   issue #5), so the flag is refused with that message.
//!
//! A refused obstacle still writes `summary.json` (`"feasible": false`, the constraint and
//! its message) and the command exits with an error, before anything moves.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use model::Model;
use model::posture::Posture;
use model::urdf::RootJoint;
use serde::Serialize;
use walk::WalkParams;
use walk::step_over::{
    LegCollision, Obstacle, ObstacleSize, StepOver, StepOverParams, StepOverScenario,
    obstacle_ahead, plan_step_over,
};

use crate::plot::{self, Polygon, Series};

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
    /// Replay the motion in the simulator.
    #[arg(long)]
    sim: bool,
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

use crate::paths::resolve;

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
    ticks: usize,
    duration: f64,
}

/// Run `walkvision step-over`.
pub fn run(a: Args) -> Result<()> {
    let urdf = resolve(&a.urdf);
    let model = Model::from_urdf_file(&urdf, RootJoint::FreeFlyer)
        .with_context(|| format!("loading {}", urdf.display()))?;
    let posture_path = match &a.posture {
        Some(p) => resolve(p),
        None => urdf.with_file_name("half_sitting.toml"),
    };
    let q0 = Posture::from_file(&posture_path)
        .and_then(|p| p.configuration(&model))
        .with_context(|| format!("posture {}", posture_path.display()))?;
    let (size, distance, sp, wp) = match &a.scenario {
        Some(f) => {
            let s = StepOverScenario::from_file(&resolve(f))?;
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
    if a.sim {
        bail!(
            "--sim: the simulator (crate sim) cannot yet replay a planned joint trajectory with a static box from this command; run without --sim (see the issue #5 report)"
        );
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
    let (w, h, length, margin) = size;
    let pose = |p: &nalgebra::Vector3<f64>| walk::Pose2::new(p.x, p.y, 0.0);
    let obstacle = obstacle_ahead(
        &ObstacleSize {
            width: w,
            height: h,
            length,
            margin,
        },
        distance,
        pose(&l),
        pose(&r),
        wp.sole_length,
    );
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
            };
            write_json(&a.out.join("summary.json"), &summary)?;
            bail!("obstacle {w} x {h} m refused ({}): {e}", e.constraint());
        }
    };
    write_trajectory(&a.out.join("trajectory.csv"), &model, &s)?;
    write_footsteps(&a.out.join("footsteps.csv"), &s)?;
    let m = &s.motion;
    let summary = Summary {
        feasible: true,
        obstacle,
        constraint: None,
        message: None,
        plan: Some(PlanSummary {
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
            ticks: m.samples.len(),
            duration: m.samples.last().map(|k| k.t).unwrap_or(0.0),
        }),
        planning_ms,
    };
    write_json(&a.out.join("summary.json"), &summary)?;
    if !a.no_plots {
        write_side_view(&a.out.join("clearance.svg"), &model, &s)?;
    }
    println!(
        "stepped over {w} x {h} m: step {:.3} m, CoM lowered {:.3} m, apex +{:.3} m; min clearance {:.4} m ({} at {:.3} s); ZMP margin >= {:.4} m; max ZMP error {:.4} m (stage 1 {:.4} m); planned in {planning_ms:.0} ms -> {}",
        s.plan.step_length,
        s.plan.lowering,
        s.plan.apex,
        s.clearance.distance,
        s.clearance.link,
        s.clearance.t,
        s.zmp_margin,
        s.zmp_error,
        s.zmp_error_first,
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
fn write_side_view(path: &Path, model: &Model, s: &StepOver) -> Result<()> {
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
    for k in &s.motion.samples {
        if k.t + 1e-9 < next || k.t > tb {
            continue;
        }
        next += 0.15;
        model::forward_kinematics(model, &mut data, &k.q);
        for g in 0..col.len() {
            polys.push(Polygon {
                label: if first && g == 0 {
                    "legs every 0.15 s".into()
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
    if let Some(k) = s
        .motion
        .samples
        .iter()
        .min_by(|a, b| a.clearance.total_cmp(&b.clearance))
    {
        model::forward_kinematics(model, &mut data, &k.q);
        for g in 0..col.len() {
            polys.push(Polygon {
                label: if g == 0 {
                    format!(
                        "legs at min clearance {:.3} m ({}, t = {:.2} s)",
                        s.clearance.distance, s.clearance.link, k.t
                    )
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
        "step over {:.2} x {:.2} m: CoM lowered {:.3} m, min clearance {:.3} m",
        o.width, o.height, s.plan.lowering, s.clearance.distance
    );
    plot::xy_plot_equal_aspect(path, &title, &series, &polys)
}
