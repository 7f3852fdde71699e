//! `walkvision sim`: run a footstep plan on the simulated robot (`walkvision sim render`:
//! the cameras' images, see `cmd_sim_render`).
//!
//! The pattern generator (`walk`) plans the walk from the robot's initial posture in the
//! scene; the stabilizer closes the loop on the simulated F/T sensors and IMU (unless
//! `--no-stabilizer`); the simulator (`sim`) integrates the physics. Writes, in `--out`:
//!
//! - `planned.csv` and `measured.csv`, in the pattern generator's `trajectory.csv` columns
//!   (`t, base_x, base_y, base_z, base_qw, base_qx, base_qy, base_qz, <joints>, com_x,
//!   com_y, com_z, zmp_ref_x, zmp_ref_y, zmp_x, zmp_y, support`); in `measured.csv` the
//!   configuration and CoM are the simulated robot's true state and `zmp_x, zmp_y` the ZMP
//!   measured from the (noisy) ankle F/T sensors;
//! - `contacts.csv`: contact force per foot (world) and its centre of pressure, and the
//!   F/T ZMP;
//! - `stabilizer.csv` (with the stabilizer): per tick the desired ZMP, DCM error, CoM
//!   offset, estimated tilt, ankle and waist attitude corrections, the foot height
//!   difference and the desired vertical forces (`--stabilizer FILE.toml` sets its
//!   parameters);
//! - `summary.json`: fall, final waist error, foot slip per stance, ZMP margin violation,
//!   push results;
//! - `zmp.svg`, `com.svg`, `forces.svg` unless `--no-plots`.
//!
//! `--push N` applies a lateral force of N newtons for 0.1 s; `--push-search` finds, by
//! bisection, the largest lateral push survived while standing and while walking (the
//! smallest over four phases of one step).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use nalgebra::Vector3;
use sim::{Push, Scene, Simulator};
use stabilizer::StabilizerParams;
use stabilizer::closed_loop::{ClosedLoopConfig, ClosedLoopRun, Row, run as run_loop};
use walk::{PlanSpec, WalkParams};

use crate::paths::{read, read_toml};
use crate::plot::{Panel, Series, stacked_plots};

/// Subcommands of `walkvision sim`.
#[derive(clap::Subcommand, Debug)]
pub enum SimCommand {
    /// Render the scene's cameras (RGB, depth, ids, calibration) at one simulated time.
    Render(crate::cmd_sim_render::Args),
}

/// Arguments of `walkvision sim`.
#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    /// `render`: the cameras' images instead of a walk.
    #[command(subcommand)]
    command: Option<SimCommand>,
    /// Scene file.
    #[arg(
        long,
        value_name = "FILE.toml",
        default_value = "scenes/empty_room.toml"
    )]
    scene: PathBuf,
    /// Footstep plan (walk crate format); default: 10 straight steps of 0.2 m.
    #[arg(long, value_name = "FILE.toml")]
    steps: Option<PathBuf>,
    /// Walk parameters (a TOML table of `WalkParams` fields).
    #[arg(long, value_name = "FILE.toml")]
    params: Option<PathBuf>,
    /// Single-support time (s), overriding the parameters (default: the parameters', 0.78 s
    /// unless `--params` says otherwise).
    #[arg(long, value_name = "S")]
    single_support: Option<f64>,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "out/sim")]
    out: PathBuf,
    /// Stabilizer parameters (a TOML table of `StabilizerParams` fields; default: the
    /// defaults).
    #[arg(long, value_name = "FILE.toml")]
    stabilizer: Option<PathBuf>,
    /// Run open loop (no stabilizer).
    #[arg(long)]
    no_stabilizer: bool,
    /// Seed of the sensor noise (default: the scene's).
    #[arg(long)]
    seed: Option<u64>,
    /// Simulated duration (s); default: the whole walk.
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Lateral push (N, +y) on the waist for 0.1 s at `--push-time`.
    #[arg(long, value_name = "N")]
    push: Option<f64>,
    /// Time of the push (s).
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    push_time: f64,
    /// Find by bisection the largest lateral push (0.1 s) survived standing and walking.
    #[arg(long)]
    push_search: bool,
    /// Do not write plots.
    #[arg(long)]
    no_plots: bool,
}

fn stabilizer_params(a: &Args) -> Result<Option<StabilizerParams>> {
    if a.no_stabilizer {
        return Ok(None);
    }
    let p = match &a.stabilizer {
        Some(p) => {
            let sp = read_toml::<StabilizerParams>(p)?;
            sp.validate()
                .with_context(|| format!("checking {}", p.display()))?;
            sp
        }
        None => StabilizerParams::default(),
    };
    Ok(Some(p))
}

fn load(a: &Args) -> Result<(Scene, PlanSpec, WalkParams, u64)> {
    let scene = Scene::from_file(&a.scene)?;
    let plan = match &a.steps {
        Some(p) => {
            let f = read(p)?;
            PlanSpec::from_toml_str(&f.text, &f.name())?
        }
        None => PlanSpec::straight(10, 0.2, 0.21),
    };
    let mut params = match &a.params {
        Some(p) => read_toml::<WalkParams>(p)?,
        None => WalkParams::default(),
    };
    if let Some(ss) = a.single_support {
        params.single_support = ss;
    }
    let seed = a.seed.unwrap_or(scene.sensors.seed);
    Ok((scene, plan, params, seed))
}

fn lateral_push(force: f64, start: f64) -> Push {
    Push {
        joint: 1,
        force: Vector3::new(0.0, force, 0.0),
        start,
        duration: 0.1,
    }
}

/// Whether the robot survives a lateral push of `force` at `start`, simulated until
/// `duration` (or the end of the walk).
fn survives(
    scene: &Scene,
    seed: u64,
    cfg: &ClosedLoopConfig,
    force: f64,
    start: f64,
    duration: Option<f64>,
) -> Result<bool> {
    let mut sim = Simulator::new(scene, seed)?;
    let mut c = cfg.clone();
    c.pushes = vec![lateral_push(force, start)];
    c.duration = duration;
    c.record = false;
    Ok(!run_loop(&mut sim, &c)?.summary.fell)
}

/// Largest survived push (N) by bisection on [0, hi], to 5 N.
fn bisect(
    scene: &Scene,
    seed: u64,
    cfg: &ClosedLoopConfig,
    start: f64,
    duration: Option<f64>,
) -> Result<f64> {
    let (mut lo, mut hi) = (0.0, 1000.0);
    if survives(scene, seed, cfg, hi, start, duration)? {
        return Ok(hi);
    }
    while hi - lo > 5.0 {
        let mid = 0.5 * (lo + hi);
        if survives(scene, seed, cfg, mid, start, duration)? {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(lo)
}

/// Run `walkvision sim`.
pub fn run(a: Args) -> Result<()> {
    if let Some(SimCommand::Render(r)) = a.command {
        return crate::cmd_sim_render::run(r);
    }
    let (scene, plan, params, seed) = load(&a)?;
    let mut cfg = ClosedLoopConfig {
        plan,
        walk: params,
        stabilizer: stabilizer_params(&a)?,
        duration: a.duration,
        pushes: a
            .push
            .map(|f| vec![lateral_push(f, a.push_time)])
            .unwrap_or_default(),
        record: true,
    };
    let mut sim = Simulator::new(&scene, seed)?;
    let result = run_loop(&mut sim, &cfg)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    write_rows(
        &a.out.join("planned.csv"),
        &result.joint_names,
        &result.planned,
    )?;
    write_rows(
        &a.out.join("measured.csv"),
        &result.joint_names,
        &result.measured,
    )?;
    write_contacts(&a.out.join("contacts.csv"), &result)?;
    if !result.diagnostics.is_empty() {
        write_diagnostics(&a.out.join("stabilizer.csv"), &result)?;
    }
    let mut summary = serde_json::to_value(&result.summary)?;
    if a.push_search {
        // Standing: a push at 1 s, during the initial stand (the walk starts after it),
        // judged 2.5 s later. Walking: pushes at four phases of one step, from the middle
        // of the walk on; the figure is the smallest of the four.
        cfg.record = false;
        let standing = bisect(&scene, seed, &cfg, 1.0, Some(3.5))?;
        let step = cfg.walk.single_support + cfg.walk.double_support;
        let mid = 0.5 * result.summary.duration;
        let mut phases = Vec::new();
        for i in 0..4 {
            let t = mid + step * i as f64 / 4.0;
            phases.push((t, bisect(&scene, seed, &cfg, t, None)?));
        }
        let walking = phases.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        eprintln!(
            "largest lateral push (0.1 s) survived: standing {standing:.0} N, walking {walking:.0} N (smallest over {})",
            phases
                .iter()
                .map(|(t, f)| format!("{f:.0} N at {t:.2} s"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        summary["push_search"] = serde_json::json!({
            "duration_s": 0.1,
            "direction": "+y (lateral, on the waist)",
            "standing_max_N": standing,
            "standing_time_s": 1.0,
            "walking_max_N": walking,
            "walking_phases": phases
                .iter()
                .map(|(t, f)| serde_json::json!({"time_s": t, "max_N": f}))
                .collect::<Vec<_>>(),
            "resolution_N": 5.0,
        });
    }
    let text = serde_json::to_string_pretty(&summary)?;
    std::fs::write(a.out.join("summary.json"), &text)
        .with_context(|| format!("writing {}", a.out.join("summary.json").display()))?;
    if !a.no_plots {
        plots(&a.out, &result, "walk")?;
    }
    let s = &result.summary;
    eprintln!(
        "{}: fell {}, final waist error {:.4} m, max foot slip {:.5} m, max ZMP violation {:.4} m, {:.1} s simulated in {:.2} s; wrote {}",
        if s.stabilizer {
            "stabilized"
        } else {
            "open loop"
        },
        s.fell,
        s.final_waist_error,
        s.max_foot_slip,
        s.max_zmp_margin_violation,
        s.duration,
        s.wall_time,
        a.out.display()
    );
    Ok(())
}

fn write_rows(path: &Path, joints: &[String], rows: &[Row]) -> Result<()> {
    let mut s = String::with_capacity(rows.len() * 600);
    s.push_str("t,base_x,base_y,base_z,base_qw,base_qx,base_qy,base_qz");
    for n in joints {
        s.push(',');
        s.push_str(n);
    }
    s.push_str(",com_x,com_y,com_z,zmp_ref_x,zmp_ref_y,zmp_x,zmp_y,support\n");
    for r in rows {
        write!(s, "{:.3}", r.t)?;
        for v in r.q.iter() {
            write!(s, ",{v:.9}")?;
        }
        writeln!(
            s,
            ",{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{}",
            r.com.x, r.com.y, r.com.z, r.zmp_ref.x, r.zmp_ref.y, r.zmp.x, r.zmp.y, r.support
        )?;
    }
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
}

fn write_contacts(path: &Path, r: &ClosedLoopRun) -> Result<()> {
    let mut s = String::from(
        "t,right_fx,right_fy,right_fz,left_fx,left_fy,left_fz,right_cop_x,right_cop_y,left_cop_x,left_cop_y,zmp_ft_x,zmp_ft_y\n",
    );
    for c in &r.contacts {
        writeln!(
            s,
            "{:.3},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
            c.t,
            c.right_force.x,
            c.right_force.y,
            c.right_force.z,
            c.left_force.x,
            c.left_force.y,
            c.left_force.z,
            c.right_cop.x,
            c.right_cop.y,
            c.left_cop.x,
            c.left_cop.y,
            c.zmp_ft.x,
            c.zmp_ft.y
        )?;
    }
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
}

/// The stabilizer's per-tick diagnostics (from the second control tick on, when the first
/// sensor readings exist), time-aligned with `measured.csv`.
fn write_diagnostics(path: &Path, r: &ClosedLoopRun) -> Result<()> {
    let mut s = String::from(
        "t,zmp_desired_x,zmp_desired_y,dcm_error_x,dcm_error_y,com_offset_x,com_offset_y,tilt_roll,tilt_pitch,ankle_right_roll,ankle_right_pitch,ankle_left_roll,ankle_left_pitch,attitude_roll,attitude_pitch,foot_height_difference,desired_force_right,desired_force_left\n",
    );
    for (d, m) in r.diagnostics.iter().zip(r.measured.iter().skip(1)) {
        writeln!(
            s,
            "{:.3},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.3},{:.3}",
            m.t,
            d.zmp_desired.x,
            d.zmp_desired.y,
            d.dcm_error.x,
            d.dcm_error.y,
            d.com_offset.x,
            d.com_offset.y,
            d.tilt.x,
            d.tilt.y,
            d.ankle_right.x,
            d.ankle_right.y,
            d.ankle_left.x,
            d.ankle_left.y,
            d.attitude_correction.x,
            d.attitude_correction.y,
            d.foot_height_difference,
            d.desired_forces.x,
            d.desired_forces.y
        )?;
    }
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
}

/// `zmp.svg` (reference, planned multi-body, F/T-measured), `com.svg` (planned vs
/// simulated) and `forces.svg` (vertical foot forces) of a closed-loop run; `what` names the
/// run in the titles.
pub(crate) fn plots(out: &Path, r: &ClosedLoopRun, what: &str) -> Result<()> {
    let t: Vec<f64> = r.measured.iter().map(|x| x.t).collect();
    let col = |rows: &[Row], f: &dyn Fn(&Row) -> f64| rows.iter().map(f).collect::<Vec<f64>>();
    let axis = |k: usize, name: &str| Panel {
        y_label: format!("ZMP {name} [m]"),
        series: vec![
            Series::line(
                "reference",
                t.clone(),
                col(&r.planned, &|x| x.zmp_ref[k]),
                0,
            )
            .dashed(),
            Series::line(
                "planned (multi-body)",
                t.clone(),
                col(&r.planned, &|x| x.zmp[k]),
                1,
            ),
            Series::line(
                "measured (F/T)",
                t.clone(),
                col(&r.measured, &|x| x.zmp[k]),
                3,
            ),
        ],
    };
    stacked_plots(
        &out.join("zmp.svg"),
        &format!("{what}: ZMP, reference, plan, measured"),
        "time [s]",
        &[axis(0, "x"), axis(1, "y")],
    )?;
    let com = |k: usize, name: &str| Panel {
        y_label: format!("CoM {name} [m]"),
        series: vec![
            Series::line("planned", t.clone(), col(&r.planned, &|x| x.com[k]), 0).dashed(),
            Series::line("measured", t.clone(), col(&r.measured, &|x| x.com[k]), 3),
        ],
    };
    stacked_plots(
        &out.join("com.svg"),
        &format!("{what}: CoM, plan vs simulated robot"),
        "time [s]",
        &[com(0, "x"), com(1, "y"), com(2, "z")],
    )?;
    let tc: Vec<f64> = r.contacts.iter().map(|c| c.t).collect();
    let forces = Panel {
        y_label: "vertical force [N]".into(),
        series: vec![
            Series::line(
                "right foot",
                tc.clone(),
                r.contacts.iter().map(|c| c.right_force.z).collect(),
                0,
            ),
            Series::line(
                "left foot",
                tc.clone(),
                r.contacts.iter().map(|c| c.left_force.z).collect(),
                1,
            ),
        ],
    };
    stacked_plots(
        &out.join("forces.svg"),
        &format!("{what}: contact forces"),
        "time [s]",
        &[forces],
    )?;
    Ok(())
}
