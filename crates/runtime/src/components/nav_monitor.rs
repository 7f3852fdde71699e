//! `NavMonitor`: the referee of a navigation scenario. It reads the true room (the scene
//! file the simulator runs) and the robot state, and measures what the robot itself never
//! sees: the smallest distance between the robot's body and the static boxes (obstacles
//! and walls), the contacts, the path walked and the final distance to the goal. It
//! publishes nothing; its summary is the scenario's verdict.
//!
//! The robot's body is the simulator's own description of it: the corners of every link's
//! collision box plus surface samples every `sample_spacing` over them (the features the
//! simulator tests for contact), posed by forward kinematics of each state. A distance is
//! the exact distance of those points to the (possibly yawed) boxes, so the figure
//! over-estimates the true body-to-box distance by at most half the sample spacing's
//! diagonal.

use nalgebra::{Rotation3, Vector3};
use serde::Deserialize;
use sim::{Scene, Simulator};

use crate::component::{Component, ComponentSpec, Io};
use crate::error::{Result, RuntimeError};
use crate::topic::Topic;

/// Configuration of [`NavMonitor`].
#[derive(Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields, default)]
pub struct NavMonitorConfig {
    /// Component name.
    pub name: String,
    /// Rate (Hz) of the distance checks.
    pub rate_hz: f64,
    /// The true scene (the simulator's).
    pub scene: String,
    /// Goal `[x, y, yaw]` the final distance is measured to.
    pub goal: [f64; 3],
    /// Surface sample spacing over the links' collision boxes (m).
    pub sample_spacing: f64,
    /// Interval of the path samples kept (s).
    pub path_every_s: f64,
}

impl Default for NavMonitorConfig {
    fn default() -> Self {
        Self {
            name: "nav_monitor".into(),
            rate_hz: 50.0,
            scene: "scenes/navigation_room.toml".into(),
            goal: [0.0; 3],
            sample_spacing: 0.03,
            path_every_s: 0.2,
        }
    }
}

struct BoxGeom {
    name: String,
    centre: Vector3<f64>,
    /// World from box rotation.
    rot: Rotation3<f64>,
    half: Vector3<f64>,
}

impl BoxGeom {
    /// Signed distance of `p` to the box (negative inside).
    fn distance(&self, p: &Vector3<f64>) -> f64 {
        let l = self.rot.inverse() * (p - self.centre);
        let q = l.abs() - self.half;
        q.map(|v| v.max(0.0)).norm() + q.max().min(0.0)
    }
}

/// See the module documentation.
pub struct NavMonitor {
    cfg: NavMonitorConfig,
    period_ns: u64,
    sim: Simulator,
    boxes: Vec<BoxGeom>,
    min_distance: f64,
    closest_box: String,
    min_at_s: f64,
    contact_ticks: u64,
    checks: u64,
    path: Vec<[f64; 2]>,
    next_path_ns: u64,
    last_xy: Option<[f64; 2]>,
    walked: f64,
    final_xy: Option<[f64; 2]>,
    fallen: bool,
    /// Largest horizontal distance of a body point (sphere surface) from the waist's
    /// vertical axis: the footprint radius the planner has to inflate by.
    body_radius: f64,
}

impl std::fmt::Debug for NavMonitor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NavMonitor")
            .field("name", &self.cfg.name)
            .finish()
    }
}

impl Component for NavMonitor {
    type Config = NavMonitorConfig;

    fn new(cfg: NavMonitorConfig) -> Result<Self> {
        let name = cfg.name.clone();
        let period_ns = super::period_ns(&name, cfg.rate_hz)?;
        let bad = |reason: String| RuntimeError::Config {
            what: name.clone(),
            reason,
        };
        if !(cfg.sample_spacing.is_finite() && cfg.sample_spacing >= 0.005) {
            return Err(bad(format!(
                "sample_spacing = {} must be >= 0.005 m",
                cfg.sample_spacing
            )));
        }
        if !(cfg.path_every_s.is_finite() && cfg.path_every_s > 0.0) {
            return Err(bad(format!(
                "path_every_s = {} must be > 0",
                cfg.path_every_s
            )));
        }
        if !cfg.goal.iter().all(|v| v.is_finite()) {
            return Err(bad(format!("goal {:?} is not finite", cfg.goal)));
        }
        let mut scene =
            Scene::from_file(&cfg.scene).map_err(|e| bad(format!("scene {}: {e}", cfg.scene)))?;
        let boxes = scene
            .all_static_boxes()
            .into_iter()
            .map(|b| BoxGeom {
                name: b.name.clone(),
                centre: Vector3::from(b.position),
                rot: Rotation3::from_euler_angles(b.rpy[0], b.rpy[1], b.rpy[2]),
                half: Vector3::from(b.size) * 0.5,
            })
            .collect();
        scene.boxes.clear();
        scene.walls.clear();
        scene.objects.clear();
        scene.cameras.clear();
        if let Some(r) = scene.robot.as_mut() {
            r.surface_sample_spacing = cfg.sample_spacing;
        }
        let sim = Simulator::new(&scene, 0).map_err(|e| bad(e.to_string()))?;
        if sim.robot.is_none() {
            return Err(bad(format!("scene {} has no robot", cfg.scene)));
        }
        Ok(Self {
            period_ns,
            sim,
            boxes,
            min_distance: f64::INFINITY,
            closest_box: String::new(),
            min_at_s: 0.0,
            contact_ticks: 0,
            checks: 0,
            path: Vec::with_capacity(4096),
            next_path_ns: 0,
            last_xy: None,
            walked: 0.0,
            final_xy: None,
            fallen: false,
            body_radius: 0.0,
            cfg,
        })
    }

    fn spec(&self) -> ComponentSpec {
        ComponentSpec {
            name: self.cfg.name.clone(),
            period_ns: self.period_ns,
            subscribes: vec![Topic::State],
            publishes: vec![],
        }
    }

    fn start(&mut self, _io: &mut Io) -> Result<()> {
        Ok(())
    }

    fn tick(&mut self, io: &mut Io) -> Result<()> {
        let Some(s) = io.inbox.state.take() else {
            return Ok(());
        };
        let Some(robot) = self.sim.robot.as_mut() else {
            return Ok(());
        };
        if s.q.len() != robot.q.len() {
            return Ok(());
        }
        self.fallen |= s.fallen;
        robot.q.as_mut_slice().copy_from_slice(&s.q);
        let q = robot.q.clone_owned();
        robot.set_configuration(&q);
        self.checks += 1;
        let mut tick_min = f64::INFINITY;
        let mut tick_box = 0;
        let (wx, wy) = (s.q[0], s.q[1]);
        for f in &robot.features {
            let p = robot.data.omi[f.joint].act_point(&f.feature.center);
            self.body_radius = self
                .body_radius
                .max((p.x - wx).hypot(p.y - wy) + f.feature.radius);
            for (k, b) in self.boxes.iter().enumerate() {
                let d = b.distance(&p) - f.feature.radius;
                if d < tick_min {
                    tick_min = d;
                    tick_box = k;
                }
            }
        }
        if tick_min <= 0.0 {
            self.contact_ticks += 1;
        }
        if tick_min < self.min_distance {
            self.min_distance = tick_min;
            self.closest_box.clone_from(&self.boxes[tick_box].name);
            self.min_at_s = s.header.stamp_ns as f64 * 1e-9;
        }
        let xy = [s.q[0], s.q[1]];
        self.final_xy = Some(xy);
        if io.now_ns >= self.next_path_ns {
            self.next_path_ns = io.now_ns + (self.cfg.path_every_s * 1e9) as u64;
            if let Some(l) = self.last_xy {
                self.walked += (xy[0] - l[0]).hypot(xy[1] - l[1]);
            }
            self.last_xy = Some(xy);
            self.path.push(xy);
        }
        Ok(())
    }

    fn stop(&mut self, _io: &mut Io) -> Result<()> {
        Ok(())
    }

    fn summary(&self) -> serde_json::Value {
        let end = self.final_xy;
        let g = self.cfg.goal;
        serde_json::json!({
            "goal": g,
            "final_position": end,
            "distance_to_goal": end.map(|p| (p[0] - g[0]).hypot(p[1] - g[1])),
            "min_distance_to_obstacles": if self.min_distance.is_finite() { Some(self.min_distance) } else { None },
            "closest_obstacle": self.closest_box,
            "closest_at_s": self.min_at_s,
            "contact_checks": self.checks,
            "checks_in_contact": self.contact_ticks,
            "fallen": self.fallen,
            "walked_m": self.walked,
            "path": self.path,
            "body_points": self.sim.robot.as_ref().map_or(0, |r| r.features.len()),
            "body_radius": self.body_radius,
        })
    }
}
