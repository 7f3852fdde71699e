//! The report of a navigation run (`walkvision run scenarios/navigate.toml`): when a run
//! has a `nav-monitor` component, a `navigation` section is added to `summary.json` (the
//! verdict: distance to the goal, smallest robot-obstacle distance from the simulator's
//! geometry, contacts, plans, replans, planning times) and `navigate.svg` is drawn (the
//! robot's final 2-D map, the last path planned, the path walked, the true boxes).

use std::path::Path;

use anyhow::{Context, Result};
use runtime::scenario::RunSummary;
use serde_json::{Value, json};

use crate::plot::{self, Cells, Polygon, Series};

/// Goal tolerance and clearance of the "done when" (m).
const GOAL_TOLERANCE: f64 = 0.10;
const MIN_CLEARANCE: f64 = 0.05;

/// The summary of the run's component that reports `key` (its kind's signature field).
pub(crate) fn component<'a>(s: &'a RunSummary, key: &str) -> Option<&'a Value> {
    s.components
        .iter()
        .map(|(_, v)| v)
        .find(|v| v.get(key).is_some())
}

/// The `navigation` section, `None` when the run had no nav monitor.
pub fn section(s: &RunSummary) -> Option<Value> {
    let mon = component(s, "min_distance_to_obstacles")?;
    let planner = component(s, "replans");
    let wm = component(s, "points_on_the_robot");
    let f = |v: Option<&Value>, k: &str| v.and_then(|v| v.get(k)).and_then(Value::as_f64);
    let dist = f(Some(mon), "distance_to_goal");
    let clearance = f(Some(mon), "min_distance_to_obstacles");
    let contacts = f(Some(mon), "checks_in_contact").unwrap_or(0.0);
    let fallen = mon.get("fallen").and_then(Value::as_bool).unwrap_or(false) || s.fallen;
    let success = dist.is_some_and(|d| d <= GOAL_TOLERANCE)
        && clearance.is_some_and(|c| c >= MIN_CLEARANCE)
        && contacts == 0.0
        && !fallen;
    Some(json!({
        "success": success,
        "distance_to_goal_m": dist,
        "min_distance_to_obstacles_m": clearance,
        "closest_obstacle": mon.get("closest_obstacle"),
        "contacts": contacts,
        "fallen": fallen,
        "walked_m": f(Some(mon), "walked_m"),
        "planner_state": planner.and_then(|p| p.get("state")),
        "planner_reason": planner.and_then(|p| p.get("reason")),
        "plans": f(planner, "plans"),
        "replans": f(planner, "replans"),
        "stops": f(planner, "stops"),
        "escapes": f(planner, "escapes"),
        "path_deviation_m": planner.and_then(|p| p.get("path_deviation_m")),
        "body_radius_m": f(Some(mon), "body_radius"),
        "plan_ms": planner.and_then(|p| p.get("plan_ms")).map(|m| json!({
            "median": m.get("median"), "max": m.get("max"), "n": m.get("n"),
        })),
        "range_maps_inserted": f(wm, "frames"),
        "map_updates": f(wm, "updates"),
        "insert_ms": wm.and_then(|w| w.get("insert_and_project_ms")),
        "criteria": { "goal_within_m": GOAL_TOLERANCE, "clearance_at_least_m": MIN_CLEARANCE },
    }))
}

fn xy(v: Option<&Value>) -> (Vec<f64>, Vec<f64>) {
    v.and_then(Value::as_array)
        .map(|a| {
            a.iter()
                .filter_map(|p| Some((p.get(0)?.as_f64()?, p.get(1)?.as_f64()?)))
                .unzip()
        })
        .unwrap_or_default()
}

/// Writes `out/navigate.svg`; `room` is the true scene of the run (for the boxes).
pub fn draw(s: &RunSummary, room: Option<&Path>, out: &Path) -> Result<()> {
    let Some(mon) = component(s, "min_distance_to_obstacles") else {
        return Ok(());
    };
    let mut cells = Vec::new();
    if let Some(g) = component(s, "points_on_the_robot").and_then(|w| w.get("grid"))
        && let (Some(x0), Some(y0), Some(r), Some(rows)) = (
            g.get("x0").and_then(Value::as_f64),
            g.get("y0").and_then(Value::as_f64),
            g.get("resolution").and_then(Value::as_f64),
            g.get("rows").and_then(Value::as_array),
        )
    {
        let n = rows.len();
        let mut occ = Vec::new();
        let mut free = Vec::new();
        for (k, row) in rows.iter().enumerate() {
            let j = n - 1 - k;
            let Some(row) = row.as_str() else { continue };
            for (i, c) in row.chars().enumerate() {
                let ll = (x0 + i as f64 * r, y0 + j as f64 * r);
                let ur = (ll.0 + r, ll.1 + r);
                match c {
                    '#' => occ.push((ll, ur)),
                    '.' => free.push((ll, ur)),
                    _ => {}
                }
            }
        }
        cells.push(Cells {
            label: "mapped free".into(),
            rects: free,
            color_index: 2,
            opacity: 0.12,
        });
        cells.push(Cells {
            label: "mapped occupied".into(),
            rects: occ,
            color_index: 7,
            opacity: 0.85,
        });
    }
    let mut polys = Vec::new();
    if let Some(p) = room {
        let scene = sim::Scene::from_file(p).with_context(|| format!("reading {}", p.display()))?;
        for b in scene.all_static_boxes() {
            polys.push(Polygon::rectangle(
                "true boxes and walls",
                (b.position[0], b.position[1]),
                (0.5 * b.size[0], 0.5 * b.size[1]),
                b.rpy[2],
                1,
            ));
        }
    }
    let (wx, wy) = xy(mon.get("path"));
    let (px, py) = xy(component(s, "replans").and_then(|p| p.get("path")));
    let goal = mon.get("goal").and_then(Value::as_array);
    let g = |k: usize| {
        goal.and_then(|a| a.get(k))
            .and_then(Value::as_f64)
            .unwrap_or(0.0)
    };
    let series = [
        Series::line("last path planned", px, py, 8).dashed(),
        Series::line("waist path walked", wx, wy, 0),
        Series::points("goal", vec![g(0)], vec![g(1)], 3),
    ];
    let nav = section(s).unwrap_or(Value::Null);
    let title = format!(
        "navigate: goal {:.3} m away, closest {:.3} m, {} replans",
        nav["distance_to_goal_m"].as_f64().unwrap_or(f64::NAN),
        nav["min_distance_to_obstacles_m"]
            .as_f64()
            .unwrap_or(f64::NAN),
        nav["replans"].as_f64().unwrap_or(0.0)
    );
    plot::xy_plot_with_cells(
        &out.join("navigate.svg"),
        (1100, 860),
        &title,
        &cells,
        &series,
        &polys,
    )
}
