//! Seeded rooms for navigation scenarios: a base scene (walls, floor, robot, cameras) with
//! its `[[box]]` obstacles replaced by boxes drawn from the scenario seed between a start
//! and a goal. The first box stands across the straight line from the start to the goal;
//! every box keeps `keep_clear` from the start and the goal; a room is accepted only when
//! a disc of `robot_radius + clearance + map_tolerance` can go round (A* on the true
//! footprints), else the next draw of the same seed is tried. The same seed gives the same
//! room, bit for bit.

use std::path::Path;

use plan::{CostMap, PlanParams, Planner, UnknownCells};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use sim::Scene;
use world::{Grid2d, Occupancy};

use crate::error::{Result, RuntimeError};

/// How a scenario's room is generated (`[room]` of a scenario file).
#[derive(Deserialize, Serialize, Clone, Debug)]
#[serde(deny_unknown_fields)]
pub struct RoomSpec {
    /// Base scene file (relative to the scenario file): walls, floor, robot, cameras. Every
    /// component `scene` naming this file gets the generated room instead.
    pub scene: String,
    /// Start body pose `[x, y, yaw]` (the robot's place in the base scene).
    pub start: [f64; 3],
    /// Goal body pose `[x, y, yaw]`.
    pub goal: [f64; 3],
    /// Number of boxes.
    #[serde(default = "default_obstacles")]
    pub obstacles: usize,
    /// Area the box centres are drawn in, `[x_min, y_min, x_max, y_max]` (m).
    pub area: [f64; 4],
    /// Smallest distance of a box to the start and goal positions (m).
    #[serde(default = "default_keep_clear")]
    pub keep_clear: f64,
    /// Radius of the robot the room must let through (m).
    #[serde(default = "default_robot_radius")]
    pub robot_radius: f64,
    /// Clearance the robot must be able to keep from every box and wall on its way (m):
    /// added to `robot_radius` in the passability check.
    #[serde(default)]
    pub clearance: f64,
    /// How much larger than the true boxes the robot's own map may draw them (m: stereo
    /// foreground fattening and the map's cell size): added too, so that a room accepted
    /// here is still passable on the map the robot builds.
    #[serde(default)]
    pub map_tolerance: f64,
}

fn default_obstacles() -> usize {
    4
}
fn default_keep_clear() -> f64 {
    0.9
}
fn default_robot_radius() -> f64 {
    0.45
}

fn bad(reason: impl Into<String>) -> RuntimeError {
    RuntimeError::Config {
        what: "[room]".into(),
        reason: reason.into(),
    }
}

/// A generator's base scene `base_text` (named `scene` in the errors), as a TOML document
/// to edit and as a parsed scene; errors are `section`'s (`[room]`, `[pendulum]`).
pub(crate) fn parse_base(
    section: &str,
    scene: &str,
    base_text: &str,
) -> Result<(toml::Value, Scene)> {
    let err = |reason: String| RuntimeError::Config {
        what: section.into(),
        reason,
    };
    let doc = toml::from_str(base_text).map_err(|e| err(format!("base scene {scene}: {e}")))?;
    let base = Scene::from_toml_str(base_text).map_err(|e| err(format!("base scene: {e}")))?;
    Ok((doc, base))
}

/// A generated box: centre `(x, y)`, size `(sx, sy, sz)`, yaw.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Obstacle {
    x: f64,
    y: f64,
    size: [f64; 3],
    yaw: f64,
}

fn point_box_2d(px: f64, py: f64, o: &Obstacle) -> f64 {
    let (s, c) = o.yaw.sin_cos();
    let (dx, dy) = (px - o.x, py - o.y);
    let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
    let qx = lx.abs() - 0.5 * o.size[0];
    let qy = ly.abs() - 0.5 * o.size[1];
    qx.max(0.0).hypot(qy.max(0.0)) + qx.max(qy).min(0.0)
}

/// Footprint grid of static boxes (walls and obstacles) at `res`, over `bounds`.
fn truth_grid(boxes: &[Obstacle], bounds: [f64; 4], res: f64) -> Grid2d {
    let width = ((bounds[2] - bounds[0]) / res).ceil() as usize;
    let height = ((bounds[3] - bounds[1]) / res).ceil() as usize;
    let mut cells = vec![Occupancy::Free; width * height];
    for j in 0..height {
        for i in 0..width {
            let (x, y) = (
                bounds[0] + (i as f64 + 0.5) * res,
                bounds[1] + (j as f64 + 0.5) * res,
            );
            if boxes.iter().any(|o| point_box_2d(x, y, o) <= 0.5 * res) {
                cells[j * width + i] = Occupancy::Occupied;
            }
        }
    }
    Grid2d {
        x0: bounds[0],
        y0: bounds[1],
        resolution: res,
        width,
        height,
        cells,
    }
}

const APPEARANCE: [(&str, [f64; 3]); 4] = [
    ("wood", [0.6, 0.45, 0.3]),
    ("speckle", [0.7, 0.6, 0.4]),
    ("speckle", [0.35, 0.45, 0.6]),
    ("wood", [0.5, 0.55, 0.35]),
];

/// The robot's file paths (`urdf`, `posture`, `armature`) of the scene table `t` read
/// from `base_file`, made to resolve from anywhere (a generated scene is written
/// elsewhere).
pub(crate) fn absolute_robot_paths(
    t: &mut toml::map::Map<String, toml::Value>,
    base_file: &assets::DataFile,
) {
    if let Some(r) = t.get_mut("robot").and_then(|r| r.as_table_mut()) {
        for key in ["urdf", "posture", "armature"] {
            if let Some(toml::Value::String(p)) = r.get_mut(key) {
                *p = base_file.join(Path::new(p.as_str())).display().to_string();
            }
        }
    }
}

/// Generates the room of `seed` from `spec`, the base scene's text being `base_text` and
/// its file `base_file` (robot paths are made absolute). Returns the scene TOML text.
pub fn generate(
    spec: &RoomSpec,
    base_text: &str,
    base_file: &assets::DataFile,
    seed: u64,
) -> Result<String> {
    let (mut doc, base) = parse_base("[room]", &spec.scene, base_text)?;
    let walls: Vec<Obstacle> = base
        .walls
        .iter()
        .flat_map(|w| w.boxes())
        .map(|b| Obstacle {
            x: b.position[0],
            y: b.position[1],
            size: b.size,
            yaw: b.rpy[2],
        })
        .collect();
    let [ax0, ay0, ax1, ay1] = spec.area;
    if !(ax1 > ax0 && ay1 > ay0) || spec.obstacles == 0 || spec.obstacles > 20 {
        return Err(bad(
            "area must be [x_min, y_min, x_max, y_max], obstacles 1..=20",
        ));
    }
    let bounds = walls
        .iter()
        .fold([ax0 - 1.0, ay0 - 1.0, ax1 + 1.0, ay1 + 1.0], |b, w| {
            let r = 0.5 * w.size[0].hypot(w.size[1]);
            [
                b[0].min(w.x - r),
                b[1].min(w.y - r),
                b[2].max(w.x + r),
                b[3].max(w.y + r),
            ]
        });
    let (s, g) = (spec.start, spec.goal);
    let mut rng = SmallRng::seed_from_u64(seed ^ 0x6e61_7672_6f6f_6d00);
    for (key, v) in [
        ("robot_radius", spec.robot_radius),
        ("clearance", spec.clearance),
        ("map_tolerance", spec.map_tolerance),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(bad(format!("{key} = {v} must be >= 0 m")));
        }
    }
    let params = PlanParams {
        robot_radius: spec.robot_radius + spec.clearance + spec.map_tolerance,
        clearance: 0.0,
        clearance_weight: 0.0,
        unknown: UnknownCells::Blocked,
    };
    let mut planner = Planner::new();
    let mut chosen = None;
    for _attempt in 0..200 {
        let mut boxes: Vec<Obstacle> = Vec::with_capacity(spec.obstacles);
        while boxes.len() < spec.obstacles {
            let first = boxes.is_empty();
            let size = [
                rng.random_range(0.3..0.8),
                rng.random_range(if first { 0.8 } else { 0.3 }..1.4),
                rng.random_range(0.5..1.2),
            ];
            let (x, y) = if first {
                // Across the straight line (its centre within 0.1 m of it, and it holds a
                // disc of 0.15 m), in the line's middle.
                let t = rng.random_range(0.35..0.65);
                (
                    s[0] + t * (g[0] - s[0]),
                    s[1] + t * (g[1] - s[1]) + rng.random_range(-0.1..0.1),
                )
            } else {
                (rng.random_range(ax0..ax1), rng.random_range(ay0..ay1))
            };
            let o = Obstacle {
                x,
                y,
                size,
                yaw: rng.random_range(-0.8..0.8),
            };
            let clear = [(s[0], s[1]), (g[0], g[1])]
                .iter()
                .all(|&(px, py)| point_box_2d(px, py, &o) >= spec.keep_clear);
            if clear {
                boxes.push(o);
            }
        }
        let all: Vec<Obstacle> = walls.iter().chain(boxes.iter()).copied().collect();
        let grid = truth_grid(&all, bounds, 0.05);
        let Ok(cost) = CostMap::new(&grid, &params) else {
            continue;
        };
        if planner.plan(&cost, (s[0], s[1]), (g[0], g[1])).is_ok() {
            chosen = Some(boxes);
            break;
        }
    }
    let boxes =
        chosen.ok_or_else(|| bad(format!("no passable room in 200 draws of seed {seed}")))?;
    let t = doc
        .as_table_mut()
        .ok_or_else(|| bad("base scene is not a table"))?;
    let mut list = Vec::new();
    for (k, o) in boxes.iter().enumerate() {
        let (tex, col) = APPEARANCE[k % APPEARANCE.len()];
        let text = format!(
            "name = \"obstacle{k}\"\nsize = [{}, {}, {}]\nposition = [{}, {}, {}]\nrpy = [0.0, 0.0, {}]\n\
             appearance = {{ color = [{}, {}, {}, 1.0], texture = \"{tex}\", texture_seed = {} }}\n",
            o.size[0],
            o.size[1],
            o.size[2],
            o.x,
            o.y,
            0.5 * o.size[2],
            o.yaw,
            col[0],
            col[1],
            col[2],
            20 + k
        );
        list.push(toml::from_str::<toml::Value>(&text).map_err(|e| bad(e.to_string()))?);
    }
    t.insert("box".into(), toml::Value::Array(list));
    t.insert(
        "name".into(),
        toml::Value::String(format!("{}_seed{seed}", base.name)),
    );
    absolute_robot_paths(t, base_file);
    let text = toml::to_string(&doc).map_err(|e| bad(e.to_string()))?;
    // The result must be a valid scene.
    Scene::from_toml_str(&text).map_err(|e| bad(format!("generated room: {e}")))?;
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> RoomSpec {
        RoomSpec {
            scene: "builtin:scenes/navigation_room.toml".into(),
            start: [-2.3, 0.0, 0.0],
            goal: [2.2, 0.0, 0.0],
            obstacles: 4,
            area: [-1.4, -2.0, 1.4, 2.0],
            keep_clear: 0.9,
            robot_radius: 0.45,
            clearance: 0.0,
            map_tolerance: 0.0,
        }
    }

    #[test]
    fn rooms_are_seeded_passable_and_block_the_straight_line() {
        let file = assets::read(Path::new(&spec().scene)).unwrap();
        let a = generate(&spec(), &file.text, &file, 3).unwrap();
        let b = generate(&spec(), &file.text, &file, 3).unwrap();
        let c = generate(&spec(), &file.text, &file, 4).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
        let scene = Scene::from_toml_str(&a).unwrap();
        assert_eq!(scene.boxes.len(), 4);
        let first = &scene.boxes[0];
        let o = Obstacle {
            x: first.position[0],
            y: first.position[1],
            size: first.size,
            yaw: first.rpy[2],
        };
        // the straight line crosses the first box
        let crosses = (0..=100).any(|k| {
            let t = f64::from(k) / 100.0;
            point_box_2d(-2.3 + 4.5 * t, 0.0, &o) <= 0.0
        });
        assert!(crosses, "{o:?}");
        for b in &scene.boxes {
            let o = Obstacle {
                x: b.position[0],
                y: b.position[1],
                size: b.size,
                yaw: b.rpy[2],
            };
            assert!(point_box_2d(-2.3, 0.0, &o) >= 0.9 && point_box_2d(2.2, 0.0, &o) >= 0.9);
        }
    }
}
