//! The report of a grasp run (`walkvision run scenarios/grasp_ball.toml`): when a run has
//! a `grasp-referee` component, a `grasp` section is added to `summary.json` (the verdict:
//! grasped, time to grasp, held at the end, fall, failure causes, the capture-to-command
//! latencies, the upper tasks' errors while reaching, every task switch with its largest
//! joint-velocity change against the plain walk's, the ball estimate's error) and four
//! plots are drawn from the run's MCAP log:
//!
//! - `grasp_task_errors.svg`: each grasp task's error while it is in the stack, its
//!   insertions (solid) and removals (dashed) marked, and the CoM / feet errors;
//! - `grasp_switches.svg`: the joint-velocity norm and the change between two ticks
//!   around each switch (0.1 s before, 0.2 s after), with the plain walk's largest change;
//! - `grasp_ball.svg`: the ball's estimate (predicted to each control tick) against the
//!   true ball, x, y, z and the error;
//! - `grasp_image_track.svg`: the ball's pixel position in the left image over time,
//!   stereo and single-view fixes apart.

use std::path::Path;

use anyhow::{Context, Result};
use runtime::msg::{BallDetection, GRASP_TASKS, GraspStatus, RobotState};
use runtime::scenario::RunSummary;
use serde_json::{Value, json};

use crate::nav_report::component;
use crate::plot::{self, Panel, Series};

/// The perception-to-action bound (s).
const MAX_LATENCY: f64 = 0.040;
/// The bounds on the upper tasks while the arm reaches (m).
const MAX_COM_ERROR: f64 = 2e-3;
const MAX_FEET_ERROR: f64 = 1e-3;

/// The `grasp` section, `None` when the run had no grasp referee.
pub fn section(s: &RunSummary) -> Option<Value> {
    let r = component(s, "held_at_end")?;
    let m = component(s, "plain_walk_jump");
    let llvs = component(s, "frames_processed");
    let f = |v: Option<&Value>, k: &str| v.and_then(|v| v.get(k)).and_then(Value::as_f64);
    let plain = f(m, "plain_walk_jump");
    let largest = f(Some(r), "largest_switch_change").unwrap_or(0.0);
    let n_switches = r
        .get("switches")
        .and_then(Value::as_array)
        .map_or(0, Vec::len);
    let grasped_at = f(Some(r), "grasped_at_s");
    let start = f(m, "walk_start_s").unwrap_or(0.0);
    let steps_end = f(m, "steps_end_s").map(|e| e + start);
    let latency = r.get("latency_s").cloned().unwrap_or(Value::Null);
    let lat_max = latency.get("max").and_then(Value::as_f64);
    let com = f(Some(r), "com_error_reaching_m");
    let feet = f(Some(r), "feet_error_reaching_m");
    let gripper_inserted = r
        .get("switches")
        .and_then(Value::as_array)
        .is_some_and(|a| {
            a.iter().any(|s| {
                s["task"].as_str() == Some("gripper_position")
                    && s["inserted"].as_bool() == Some(true)
            })
        });
    let fell = r.get("fell").and_then(Value::as_bool).unwrap_or(false) || s.fallen;
    Some(json!({
        "grasped": r.get("grasped"),
        "grasped_at_s": grasped_at,
        "time_to_grasp_s": grasped_at.map(|g| g - start),
        "grasped_while_walking": match (grasped_at, steps_end) {
            (Some(g), Some(e)) => Some(g < e),
            _ => None,
        },
        "held_at_end": r.get("held_at_end"),
        "ball_gripper_end_m": r.get("ball_gripper_end_m"),
        "fell": fell,
        "failure_causes": r.get("failure_causes"),
        "failures": r.get("failures"),
        "phases": m.and_then(|m| m.get("phases")),
        "string_cut_at_s": r.get("string_cut_at_s"),
        "latency_s": latency,
        "latency_within_40ms": lat_max.map(|l| l <= MAX_LATENCY + 1e-9),
        "task_errors": {
            "com_error_reaching_m": com,
            "feet_error_reaching_m": feet,
            "com_error_m": r.get("com_error_m"),
            "feet_error_m": r.get("feet_error_m"),
            "upper_tasks_undisturbed": com.zip(feet).map(|(c, f)| c < MAX_COM_ERROR && f < MAX_FEET_ERROR),
        },
        "gripper_tasks_inserted": gripper_inserted,
        "switches": r.get("switches"),
        "switch_count": n_switches,
        "largest_switch_change": largest,
        "largest_switch_change_with_walk": r.get("largest_switch_change_with_walk"),
        "plain_walk_jump": plain,
        "every_switch_below_plain_walk": plain.map(|p| largest < p),
        "ball_estimate_error_m": r.get("ball_estimate_error_m"),
        "ball_estimate_error_fresh_m": r.get("ball_estimate_error_fresh_m"),
        "hand_ball_min_m": r.get("hand_ball_min_m"),
        "detections_used": f(m, "detections_used"),
        "single_view_detections": f(m, "single_view_detections"),
        "llvs_detection_rate": f(llvs, "detection_rate"),
    }))
}

/// Time series of a run, from its MCAP log.
#[derive(Default)]
struct Traces {
    t: Vec<f64>,
    statuses: Vec<GraspStatus>,
    /// The true ball at each status (the latest state before it).
    truth: Vec<[f64; 3]>,
    /// Ball fixes: capture time, pixel, single view.
    track: Vec<(f64, [f64; 2], bool)>,
}

fn read_traces(mcap: &Path, ball_index: usize) -> Result<Traces> {
    let msgs =
        runtime::record::read_mcap(mcap).with_context(|| format!("reading {}", mcap.display()))?;
    let mut tr = Traces::default();
    let mut ball = [f64::NAN; 3];
    for (topic, _, bytes) in &msgs {
        let name = topic.rsplit('/').next().unwrap_or("");
        match name {
            "state" => {
                let s: RobotState = serde_json::from_slice(bytes)?;
                if let Some(o) = s.objects.get(ball_index) {
                    ball = [o[0], o[1], o[2]];
                }
            }
            "grasp_status" => {
                let s: GraspStatus = serde_json::from_slice(bytes)?;
                tr.t.push(s.time);
                tr.truth.push(ball);
                tr.statuses.push(s);
            }
            "ball" => {
                let b: BallDetection = serde_json::from_slice(bytes)?;
                if b.found {
                    tr.track
                        .push((b.capture_ns as f64 * 1e-9, b.pixel, b.single_view));
                }
            }
            _ => {}
        }
    }
    Ok(tr)
}

/// Vertical marker lines at `times` from `lo` to `hi`.
fn markers(
    times: &[f64],
    lo: f64,
    hi: f64,
    color: usize,
    dashed: bool,
    label: &str,
) -> Vec<Series> {
    times
        .iter()
        .enumerate()
        .map(|(i, &t)| {
            let s = Series::line(
                if i == 0 { label } else { "" },
                vec![t, t],
                vec![lo, hi],
                color,
            );
            if dashed { s.dashed() } else { s }
        })
        .collect()
}

/// Writes the four plots into `out` from the run's log.
pub fn draw(s: &RunSummary, out: &Path) -> Result<()> {
    let (Some(r), Some(mcap)) = (component(s, "held_at_end"), s.mcap.as_ref()) else {
        return Ok(());
    };
    let ball_index = r.get("ball_index").and_then(Value::as_u64).unwrap_or(0) as usize;
    let tr = read_traces(mcap, ball_index)?;
    let plain = component(s, "plain_walk_jump")
        .and_then(|m| m.get("plain_walk_jump"))
        .and_then(Value::as_f64);
    let switches: Vec<(f64, usize, bool)> = r
        .get("switches")
        .and_then(Value::as_array)
        .map(|a| {
            a.iter()
                .filter_map(|s| {
                    let task = GRASP_TASKS
                        .iter()
                        .position(|n| Some(*n) == s["task"].as_str())?;
                    Some((s["t"].as_f64()?, task, s["inserted"].as_bool()?))
                })
                .collect()
        })
        .unwrap_or_default();
    // Task errors.
    let mut panels = Vec::new();
    for (i, name) in GRASP_TASKS.iter().enumerate() {
        let y: Vec<f64> = tr
            .statuses
            .iter()
            .map(|s| {
                if s.active[i] {
                    s.task_errors[i]
                } else {
                    f64::NAN
                }
            })
            .collect();
        let hi = y
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max)
            .max(1e-3);
        let ins: Vec<f64> = switches
            .iter()
            .filter(|s| s.1 == i && s.2)
            .map(|s| s.0)
            .collect();
        let rem: Vec<f64> = switches
            .iter()
            .filter(|s| s.1 == i && !s.2)
            .map(|s| s.0)
            .collect();
        let mut series = vec![Series::line(format!("{name} error"), tr.t.clone(), y, i)];
        series.extend(markers(&ins, 0.0, hi, 2, false, "inserted"));
        series.extend(markers(&rem, 0.0, hi, 3, true, "removed"));
        panels.push(Panel {
            y_label: format!("{name} [rad or m]"),
            series,
        });
    }
    panels.push(Panel {
        y_label: "upper tasks [m]".into(),
        series: vec![
            Series::line(
                "CoM error (command vs walk)",
                tr.t.clone(),
                tr.statuses.iter().map(|s| s.com_error).collect(),
                0,
            ),
            Series::line(
                "feet error",
                tr.t.clone(),
                tr.statuses.iter().map(|s| s.feet_error).collect(),
                1,
            ),
        ],
    });
    plot::stacked_plots(
        &out.join("grasp_task_errors.svg"),
        "grasp: task errors while in the stack (insertions solid, removals dashed)",
        "time [s]",
        &panels,
    )?;
    // Joint velocities around each switch (the switches of one tick drawn once).
    let mut groups: Vec<(f64, String)> = Vec::new();
    for &(ts, task, inserted) in &switches {
        let name = format!("{}{}", if inserted { "+" } else { "-" }, GRASP_TASKS[task]);
        match groups.last_mut() {
            Some((t, label)) if (*t - ts).abs() < 1e-9 => {
                label.push(' ');
                label.push_str(&name);
            }
            _ => groups.push((ts, name)),
        }
    }
    let mut norm = Vec::new();
    let mut change = Vec::new();
    for (k, (ts, label)) in groups.iter().enumerate() {
        let ts = *ts;
        let (x, (n, c)): (Vec<f64>, (Vec<f64>, Vec<f64>)) =
            tr.t.iter()
                .zip(&tr.statuses)
                .filter(|(t, _)| **t >= ts - 0.1 && **t <= ts + 0.2)
                .map(|(t, s)| (t - ts, (s.velocity_norm, s.velocity_change)))
                .unzip();
        let label = format!("{label} @ {ts:.2} s");
        norm.push(Series::line(label.clone(), x.clone(), n, k));
        change.push(Series::line(label, x, c, k));
    }
    if let Some(p) = plain {
        change.push(Series::line("plain walk's largest", vec![-0.1, 0.2], vec![p, p], 7).dashed());
    }
    let rows = u32::try_from(groups.len()).unwrap_or(40);
    plot::stacked_plots_sized(
        &out.join("grasp_switches.svg"),
        (1000, (560 + 40 * rows).min(1600)),
        "grasp: joint velocities around each task switch",
        "time from the switch [s]",
        &[
            Panel {
                y_label: "|qdot| [rad/s]".into(),
                series: norm,
            },
            Panel {
                y_label: "change per tick [rad/s]".into(),
                series: change,
            },
        ],
    )?;
    // The ball: estimate against truth.
    let est = |k: usize| -> Vec<f64> {
        tr.statuses
            .iter()
            .map(|s| {
                if s.ball_tracked {
                    s.ball_estimate[k]
                } else {
                    f64::NAN
                }
            })
            .collect()
    };
    let truth = |k: usize| -> Vec<f64> { tr.truth.iter().map(|p| p[k]).collect() };
    let err: Vec<f64> = tr
        .statuses
        .iter()
        .zip(&tr.truth)
        .map(|(s, p)| {
            if s.ball_tracked {
                let d: f64 = (0..3).map(|k| (s.ball_estimate[k] - p[k]).powi(2)).sum();
                d.sqrt()
            } else {
                f64::NAN
            }
        })
        .collect();
    let mut panels = Vec::new();
    for (k, axis) in ["x", "y", "z"].iter().enumerate() {
        panels.push(Panel {
            y_label: format!("ball {axis} [m]"),
            series: vec![
                Series::line("true", tr.t.clone(), truth(k), 0),
                Series::line("estimate (predicted to the tick)", tr.t.clone(), est(k), 1).dashed(),
            ],
        });
    }
    panels.push(Panel {
        y_label: "error [m]".into(),
        series: vec![Series::line("|estimate - true|", tr.t.clone(), err, 3)],
    });
    plot::stacked_plots(
        &out.join("grasp_ball.svg"),
        "grasp: the ball's estimate against the truth (world frame)",
        "time [s]",
        &panels,
    )?;
    // The image track.
    let pick = |single: bool, k: usize| -> (Vec<f64>, Vec<f64>) {
        tr.track
            .iter()
            .filter(|f| f.2 == single)
            .map(|f| (f.0, f.1[k]))
            .unzip()
    };
    let mut panels = Vec::new();
    for (k, axis) in ["u (right)", "v (down)"].iter().enumerate() {
        let (ts, ps) = pick(false, k);
        let (t1, p1) = pick(true, k);
        panels.push(Panel {
            y_label: format!("{axis} [px]"),
            series: vec![
                Series::points("stereo", ts, ps, 0),
                Series::points("single view", t1, p1, 3),
            ],
        });
    }
    plot::stacked_plots(
        &out.join("grasp_image_track.svg"),
        "grasp: the ball's centre in the left image",
        "capture time [s]",
        &panels,
    )?;
    Ok(())
}

/// With a grasp referee in the run: the `grasp` section of `summary.json`, the plots and
/// the terminal lines.
pub fn report(s: &RunSummary, out: &Path) -> Result<()> {
    let Some(g) = section(s) else {
        return Ok(());
    };
    let p = out.join("summary.json");
    let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
    let mut v: Value = serde_json::from_str(&text)?;
    v["grasp"] = g.clone();
    std::fs::write(&p, serde_json::to_string_pretty(&v)?)
        .with_context(|| format!("writing {}", p.display()))?;
    draw(s, out)?;
    let num = |x: &Value| x.as_f64().unwrap_or(f64::NAN);
    let yes = |x: &Value| {
        if x.as_bool().unwrap_or(false) {
            "yes"
        } else {
            "no"
        }
    };
    println!(
        "  grasp: grasped {}{}; held at end {} (ball {:.3} m from the gripper); fell {}; causes {}",
        yes(&g["grasped"]),
        g["grasped_at_s"]
            .as_f64()
            .map(|t| format!(" at {t:.2} s"))
            .unwrap_or_default(),
        yes(&g["held_at_end"]),
        num(&g["ball_gripper_end_m"]),
        yes(&g["fell"]),
        g["failure_causes"]
    );
    println!(
        "    {} switches, largest joint-velocity change {:.3} rad/s beyond the walk's own ({:.3} with it; plain walk's largest {:.3}); latency capture->command p50 {:.1} ms, max {:.1} ms",
        g["switch_count"],
        num(&g["largest_switch_change"]),
        num(&g["largest_switch_change_with_walk"]),
        num(&g["plain_walk_jump"]),
        num(&g["latency_s"]["p50"]) * 1e3,
        num(&g["latency_s"]["max"]) * 1e3
    );
    println!(
        "    while reaching: CoM {:.2e} m, feet {:.2e} m off the walk; ball estimate error (detection <= 0.1 s old) rms {:.1} mm, max {:.1} mm; closest hand-ball {:.3} m",
        num(&g["task_errors"]["com_error_reaching_m"]),
        num(&g["task_errors"]["feet_error_reaching_m"]),
        num(&g["ball_estimate_error_fresh_m"]["rms"]) * 1e3,
        num(&g["ball_estimate_error_fresh_m"]["max"]) * 1e3,
        num(&g["hand_ball_min_m"])
    );
    println!(
        "    plots: {}",
        [
            "grasp_task_errors.svg",
            "grasp_switches.svg",
            "grasp_ball.svg",
            "grasp_image_track.svg"
        ]
        .map(|f| out.join(f).display().to_string())
        .join(", ")
    );
    Ok(())
}
