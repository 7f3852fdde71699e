//! `PathPlanner`: the paper's Path Planner Server (Stasse et al. 2008, sec. 2 and 8) as a
//! component: A* on the world model's 2-D walking map ([`plan::Planner`]), the path
//! smoothed and turned into footsteps within the pattern generator's limits, sent to the
//! motion generator on `footsteps`.
//!
//! ## Goals
//! A goal comes on `nav_goal` ([`NavGoal`](crate::msg::NavGoal), a new id is a new goal) or from the
//! configuration (`goal`, sent to itself at `goal_at_s`). A goal is refused, with the
//! reason on `nav_status` ([`NavStatus::reason`](crate::msg::NavStatus::reason)) and before any step is sent, when the
//! planner finds it inside an (inflated) obstacle, enclosed, or without feasible
//! footsteps; a non-finite goal never passes the transport's validation.
//!
//! ## Walking in segments
//! The robot walks the plan in segments of at most `segment_steps` steps, each ended by a
//! closing step that puts the feet side by side, and stands between them: every segment
//! starts from a measured standing pose (the waist's x, y, yaw of the robot state), so a
//! replanned path always starts from where the robot is, and the pattern generator never
//! has to replace steps it is walking.
//!
//! ## Replanning
//! After each map update the cost map is brought up to date
//! ([`plan::CostMap::update`]) and the remaining path is checked: when its cost on the new
//! map is higher than when it was planned (an obstacle appeared along it or closer to it;
//! a path that only became cheaper is kept), the next segment is planned again from A*
//! (counted in `replans`); when a step still to be walked lost its sole clearance the walk
//! is stopped at once (`stop`) and replanned from where the robot stands. Otherwise the
//! next segment follows the same smoothed path (footsteps only, no search).

use std::time::Instant;

use plan::{CostMap, PlanParams, Planner, StepParams, UnknownCells};
use serde::Deserialize;
use walk::{Pose2, WalkParams};
use world::{Grid2d, Occupancy};

use super::cfg_err;
use crate::component::{Component, ComponentSpec, Io};
use crate::error::Result;
use crate::msg::{
    Foot, Footstep, FootstepMode, MAX_FOOTSTEPS, MapUpdate, NavState, WalkPhase, map_cell,
};
use crate::topic::Topic;

/// Configuration of [`PathPlanner`].
#[derive(Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Component name.
    pub name: String,
    /// Rate (Hz).
    pub rate_hz: f64,
    /// A goal `[x, y, yaw]` to go to without a `nav_goal` message (none by default).
    pub goal: Option<[f64; 3]>,
    /// When the configured goal is taken (s of node time): after the robot has looked
    /// around.
    pub goal_at_s: f64,
    /// Robot footprint radius the obstacles are inflated by (m).
    pub robot_radius: f64,
    /// Distance beyond the inflated obstacles over which the clearance cost decays (m).
    pub clearance: f64,
    /// Extra cost factor next to an inflated obstacle.
    pub clearance_weight: f64,
    /// Extra cost per metre through unknown cells; none = unknown cells are blocked.
    pub unknown_cost: Option<f64>,
    /// Smallest distance from a sole to an obstacle cell (m).
    pub foot_clearance: f64,
    /// Body advance per step (m).
    pub step_length: f64,
    /// Distance between the soles side by side (m).
    pub step_width: f64,
    /// Steps per segment (a closing step is added).
    pub segment_steps: usize,
    /// Margin of unknown cells around the map, the start and the goal (m).
    pub margin: f64,
    /// Pattern-generator step limits (as the motion generator's `walk`).
    pub walk: WalkParams,
    /// The goal counts as reached within this distance of the waist (m).
    pub goal_tolerance: f64,
    /// Id of the first footstep sent.
    pub first_step_id: u64,
    /// Cells within this distance of the waist are free (the robot stands on them) (m).
    pub stand_radius: f64,
    /// When the robot stands inside an inflated obstacle (the map grew an obstacle next to
    /// it), the plan starts with a straight walk to the nearest cell outside the inflation
    /// within this distance that the line reaches without crossing an obstacle cell (m); 0
    /// refuses such a start.
    pub escape_radius: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            name: "planner".into(),
            rate_hz: 100.0,
            goal: None,
            goal_at_s: 0.0,
            robot_radius: 0.35,
            clearance: 0.3,
            clearance_weight: 2.0,
            unknown_cost: Some(2.0),
            foot_clearance: 0.05,
            step_length: 0.2,
            step_width: 0.19,
            segment_steps: 8,
            margin: 1.0,
            walk: WalkParams::default(),
            goal_tolerance: 0.1,
            first_step_id: 1,
            stand_radius: 0.15,
            escape_radius: 0.0,
        }
    }
}

fn to_msg_foot(f: walk::Foot) -> Foot {
    match f {
        walk::Foot::Left => Foot::Left,
        walk::Foot::Right => Foot::Right,
    }
}

/// The world model's grid as received (patched by every update).
fn patch(grid: &mut Option<Grid2d>, m: &MapUpdate) -> bool {
    let [i0, j0, w, h] = m.window.map(|v| v as usize);
    if m.full {
        let g = grid.get_or_insert_with(|| Grid2d {
            x0: 0.0,
            y0: 0.0,
            resolution: 0.0,
            width: 0,
            height: 0,
            cells: Vec::new(),
        });
        g.x0 = m.x0;
        g.y0 = m.y0;
        g.resolution = m.resolution;
        g.width = m.width as usize;
        g.height = m.height as usize;
        g.cells.clear();
        g.cells.resize(g.width * g.height, Occupancy::Unknown);
    }
    let Some(g) = grid.as_mut() else {
        return false;
    };
    if g.width != m.width as usize || g.height != m.height as usize || g.x0 != m.x0 {
        // A window of a grid we do not have (a lost full update): wait for the next full.
        return false;
    }
    for jj in 0..h {
        for ii in 0..w {
            g.cells[(j0 + jj) * g.width + i0 + ii] = match m.cells[jj * w + ii] {
                map_cell::FREE => Occupancy::Free,
                map_cell::OCCUPIED => Occupancy::Occupied,
                _ => Occupancy::Unknown,
            };
        }
    }
    true
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// No goal.
    Idle,
    /// Waiting for a map / for the robot to stand, then planning the next segment.
    Ready,
    /// A segment sent, waiting for its last step.
    Walking,
    /// Stop sent, waiting for the robot to stand.
    Stopping,
    Reached,
    Refused,
}

/// See the module documentation.
pub struct PathPlanner {
    cfg: PlannerConfig,
    period_ns: u64,
    params: PlanParams,
    steps: StepParams,
    planner: Planner,
    received: Option<Grid2d>,
    /// The planning grid (fixed extent per goal) and its cost map.
    grid: Option<Grid2d>,
    cost: Option<CostMap>,
    map_changed: bool,
    goal: Option<(u64, Pose2)>,
    config_goal_sent: bool,
    phase: Phase,
    reason: String,
    /// The smoothed path being followed, and its cost when planned.
    path: Vec<(f64, f64)>,
    path_cost: f64,
    /// The remaining path needs a new search.
    dirty: bool,
    next_id: u64,
    request_id: u64,
    segment: Vec<Footstep>,
    /// Id of the last step of the segment sent.
    segment_last: u64,
    plans: u32,
    replans: u32,
    stops: u32,
    plan_ms: Vec<f64>,
    steps_sent: u32,
    rejected: u32,
    pose: Pose2,
    have_pose: bool,
    /// Distance of the walking waist from the path it follows: largest, sum of squares,
    /// samples (measured while a segment is walked).
    deviation_max: f64,
    deviation_sq: f64,
    deviation_n: u64,
    /// Plans that began with a walk out of an inflated obstacle.
    escapes: u32,
    /// The segment being walked begins with such a walk (its first bodies are inside the
    /// inflation by design: only the soles are checked).
    segment_escapes: bool,
}

impl std::fmt::Debug for PathPlanner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PathPlanner")
            .field("name", &self.cfg.name)
            .field("phase", &self.phase)
            .finish()
    }
}

/// Waist pose in the floor plane from a configuration `[x, y, z, qw, qx, qy, qz, ..]`.
fn waist_pose(q: &[f64]) -> Option<Pose2> {
    if q.len() < 7 {
        return None;
    }
    let (w, x, y, z) = (q[3], q[4], q[5], q[6]);
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    Some(Pose2::new(q[0], q[1], yaw))
}

impl PathPlanner {
    fn status(&self, io: &mut Io) {
        let m = io.outbox.nav_status.msg_mut();
        m.goal_id = self.goal.map_or(0, |g| g.0);
        m.state = match self.phase {
            Phase::Idle => NavState::Idle,
            Phase::Ready => NavState::Waiting,
            Phase::Walking | Phase::Stopping => NavState::Walking,
            Phase::Reached => NavState::Reached,
            Phase::Refused => NavState::Refused,
        };
        m.reason.clone_from(&self.reason);
        m.plans = self.plans;
        m.replans = self.replans;
        m.last_plan_ms = self.plan_ms.last().copied().unwrap_or(0.0);
        m.steps_sent = self.steps_sent;
        m.distance_to_goal = match (self.goal, self.have_pose) {
            (Some((_, g)), true) => (g.x - self.pose.x).hypot(g.y - self.pose.y),
            _ => 0.0,
        };
        io.outbox.nav_status.send();
    }

    fn refuse(&mut self, reason: String) {
        eprintln!("[{}] goal refused: {reason}", self.cfg.name);
        self.reason = reason;
        self.phase = Phase::Refused;
    }

    /// The planning grid: the received map embedded in an extent that covers it, the
    /// robot and the goal with a margin (unknown outside the map).
    fn rebuild_grid(&mut self) {
        let (Some(r), Some((_, goal))) = (self.received.as_ref(), self.goal) else {
            return;
        };
        let res = r.resolution;
        let extent = match &self.grid {
            Some(g) if g.resolution == res => (g.x0, g.y0, g.width, g.height),
            _ => {
                let m = self.cfg.margin;
                let xs = [r.x0, r.x0 + r.width as f64 * res, self.pose.x, goal.x];
                let ys = [r.y0, r.y0 + r.height as f64 * res, self.pose.y, goal.y];
                let lo = |v: &[f64]| {
                    ((v.iter().copied().fold(f64::INFINITY, f64::min) - m) / res).floor() * res
                };
                let hi = |v: &[f64]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max) + m;
                let (x0, y0) = (lo(&xs), lo(&ys));
                let w = ((hi(&xs) - x0) / res).ceil() as usize;
                let h = ((hi(&ys) - y0) / res).ceil() as usize;
                (x0, y0, w, h)
            }
        };
        let (x0, y0, w, h) = extent;
        let g = self.grid.get_or_insert_with(|| Grid2d {
            x0,
            y0,
            resolution: res,
            width: w,
            height: h,
            cells: vec![Occupancy::Unknown; w * h],
        });
        // The robot stands on the cells under its feet: free, whatever the map says (stereo
        // noise at its feet). Only `stand_radius`: a larger disc would erase obstacles the
        // robot is about to pass.
        let under = self.cfg.stand_radius;
        for j in 0..h {
            for i in 0..w {
                let (cx, cy) = (x0 + (i as f64 + 0.5) * res, y0 + (j as f64 + 0.5) * res);
                g.cells[j * w + i] = if (cx - self.pose.x).hypot(cy - self.pose.y) <= under {
                    Occupancy::Free
                } else {
                    r.cell_of(cx, cy)
                        .map_or(Occupancy::Unknown, |(a, b)| r.get(a, b))
                };
            }
        }
    }

    fn refresh_cost(&mut self) -> std::result::Result<(), String> {
        let Some(g) = self.grid.as_ref() else {
            return Ok(());
        };
        match self.cost.as_mut() {
            Some(c) => c.update(g).map(|_| ()).map_err(|e| e.to_string()),
            None => {
                self.cost = Some(CostMap::new(g, &self.params).map_err(|e| e.to_string())?);
                Ok(())
            }
        }
    }

    /// Cost of the remaining path from the robot on the current cost map (INFINITY when
    /// blocked or off the map).
    fn remaining_cost(&self) -> f64 {
        let Some(c) = self.cost.as_ref() else {
            return f64::INFINITY;
        };
        let k = self.nearest_on_path();
        let mut total = 0.0;
        let step = 0.5 * c.resolution;
        for w in self.path[k..].windows(2) {
            let (a, b) = (w[0], w[1]);
            let len = (b.0 - a.0).hypot(b.1 - a.1);
            let n = (len / step).ceil().max(1.0) as usize;
            for s in 0..n {
                let t = (s as f64 + 0.5) / n as f64;
                let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
                let Some((i, j)) = c.cell_of(x, y) else {
                    return f64::INFINITY;
                };
                total += c.cost()[j * c.width + i] * len / n as f64;
            }
        }
        total
    }

    /// The nearest point outside the inflated obstacles within `escape_radius` of `from`
    /// that a straight line from `from` reaches without crossing an obstacle cell, when
    /// `from` itself is inside them (`None` when it is not, or no such point exists).
    fn escape_point(&self, cost: &CostMap, from: (f64, f64)) -> Option<(f64, f64)> {
        let (i0, j0) = cost.cell_of(from.0, from.1)?;
        if !cost.blocked(i0, j0) || self.cfg.escape_radius <= 0.0 {
            return None;
        }
        let r = cost.resolution;
        let n = (self.cfg.escape_radius / r).ceil() as i64;
        let mut best: Option<(f64, (f64, f64))> = None;
        for dj in -n..=n {
            for di in -n..=n {
                let (i, j) = (i0 as i64 + di, j0 as i64 + dj);
                if i < 0 || j < 0 || i as usize >= cost.width || j as usize >= cost.height {
                    continue;
                }
                let (i, j) = (i as usize, j as usize);
                let c = cost.center(i, j);
                let d = (c.0 - from.0).hypot(c.1 - from.1);
                if d > self.cfg.escape_radius
                    || cost.blocked(i, j)
                    || best.is_some_and(|(b, _)| b <= d)
                {
                    continue;
                }
                // The line must not cross an obstacle cell (distance 0 to the obstacles).
                let steps = (d / (0.25 * r)).ceil().max(1.0) as usize;
                let clear = (0..=steps).all(|k| {
                    let t = k as f64 / steps as f64;
                    let (x, y) = (from.0 + t * (c.0 - from.0), from.1 + t * (c.1 - from.1));
                    cost.cell_of(x, y)
                        .is_some_and(|(a, b)| cost.distance()[b * cost.width + a] > 0.0)
                });
                if clear {
                    best = Some((d, c));
                }
            }
        }
        best.map(|(_, c)| c)
    }

    /// A* and footsteps from `start`, through the escape point first when `start` is
    /// inside an inflated obstacle.
    fn search(
        &mut self,
        start: Pose2,
        goal: Pose2,
    ) -> std::result::Result<plan::FootstepPlan, String> {
        let Some(cost) = self.cost.as_ref() else {
            return Err("no map".into());
        };
        let Some(from) = self.escape_point(cost, (start.x, start.y)) else {
            return self
                .planner
                .plan_footsteps(cost, start, goal, &self.cfg.walk, &self.steps)
                .map(|(_, fp)| fp)
                .map_err(|e| e.to_string());
        };
        let path = self
            .planner
            .plan(cost, from, (goal.x, goal.y))
            .map_err(|e| format!("from the escape point ({:.2}, {:.2}): {e}", from.0, from.1))?;
        let mut poly = plan::smooth(cost, &path, from, (goal.x, goal.y));
        poly.insert(0, (start.x, start.y));
        self.escapes += 1;
        plan::footsteps(cost, &poly, start, goal, &self.cfg.walk, &self.steps)
            .map_err(|e| e.to_string())
    }

    /// Distance from the waist to the path being followed (m), `None` without a path.
    fn distance_to_path(&self) -> Option<f64> {
        let (px, py) = (self.pose.x, self.pose.y);
        self.path
            .windows(2)
            .map(|w| {
                let (a, b) = (w[0], w[1]);
                let (dx, dy) = (b.0 - a.0, b.1 - a.1);
                let l2 = dx * dx + dy * dy;
                let t = if l2 > 0.0 {
                    (((px - a.0) * dx + (py - a.1) * dy) / l2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                (px - a.0 - t * dx).hypot(py - a.1 - t * dy)
            })
            .min_by(f64::total_cmp)
    }

    fn nearest_on_path(&self) -> usize {
        self.path
            .iter()
            .enumerate()
            .min_by(|a, b| {
                let d = |p: &(f64, f64)| (p.0 - self.pose.x).hypot(p.1 - self.pose.y);
                d(a.1).total_cmp(&d(b.1))
            })
            .map_or(0, |(k, _)| k)
    }

    /// Plans the next segment from the standing pose and fills `self.segment`.
    fn plan_segment(&mut self) -> std::result::Result<(), String> {
        let Some((_, goal)) = self.goal else {
            return Ok(());
        };
        self.rebuild_grid();
        self.refresh_cost()?;
        if self.cost.is_none() {
            return Err("no map".into());
        }
        let t0 = Instant::now();
        let start = self.pose;
        let search = self.path.is_empty() || self.dirty;
        let escapes = self.escapes;
        let fp = if search {
            let fp = self.search(start, goal)?;
            if !self.path.is_empty() {
                self.replans += 1;
            }
            self.plans += 1;
            fp
        } else {
            let k = self.nearest_on_path();
            let mut rest = Vec::with_capacity(self.path.len() - k + 1);
            rest.push((start.x, start.y));
            rest.extend(self.path[(k + 1).min(self.path.len())..].iter().copied());
            if rest.len() < 2 {
                rest.push((goal.x, goal.y));
            }
            let Some(cost) = self.cost.as_ref() else {
                return Err("no map".into());
            };
            match plan::footsteps(cost, &rest, start, goal, &self.cfg.walk, &self.steps) {
                Ok(fp) => fp,
                Err(_) => {
                    // The old path no longer gives feasible steps from here: search again.
                    self.dirty = true;
                    return self.plan_segment();
                }
            }
        };
        self.plan_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        self.segment_escapes = self.escapes > escapes;
        self.path.clone_from(&fp.path);
        self.dirty = false;
        self.path_cost = self.remaining_cost();
        // The segment: up to `segment_steps` steps, then the feet side by side.
        self.segment.clear();
        let n = fp.steps.len();
        let k = if n <= self.cfg.segment_steps + 3 {
            n
        } else {
            self.cfg.segment_steps
        };
        let push = |seg: &mut Vec<Footstep>, id: &mut u64, foot: walk::Foot, p: Pose2| {
            seg.push(Footstep {
                id: *id,
                foot: to_msg_foot(foot),
                x: p.x,
                y: p.y,
                yaw: p.theta,
            });
            *id += 1;
        };
        let mut id = self.next_id;
        for s in &fp.steps[..k] {
            push(&mut self.segment, &mut id, s.foot, s.pose);
        }
        if k < n && k > 0 {
            let last = &fp.steps[k - 1];
            let other = match last.foot {
                walk::Foot::Left => walk::Foot::Right,
                walk::Foot::Right => walk::Foot::Left,
            };
            let feet = plan::footsteps::feet_at(&last.body, self.steps.step_width);
            let p = match other {
                walk::Foot::Left => feet[0],
                walk::Foot::Right => feet[1],
            };
            push(&mut self.segment, &mut id, other, p);
        }
        self.segment.truncate(MAX_FOOTSTEPS);
        Ok(())
    }

    fn send_segment(&mut self, io: &mut Io) {
        let Some(last) = self.segment.last() else {
            return;
        };
        self.request_id += 1;
        let m = io.outbox.footsteps.msg_mut();
        m.id = self.request_id;
        m.mode = FootstepMode::Append;
        m.steps.clone_from(&self.segment);
        io.outbox.footsteps.send();
        self.segment_last = last.id;
        self.next_id = last.id + 1;
        self.steps_sent += self.segment.len() as u32;
        self.phase = Phase::Walking;
    }

    fn send_stop(&mut self, io: &mut Io) {
        self.request_id += 1;
        let m = io.outbox.footsteps.msg_mut();
        m.id = self.request_id;
        m.mode = FootstepMode::Stop;
        m.steps.clear();
        io.outbox.footsteps.send();
        self.stops += 1;
        self.phase = Phase::Stopping;
    }

    /// Whether a step of the segment not yet walked lost its sole clearance, or puts the
    /// body (midway between the feet) inside an inflated obstacle: the footprint and its
    /// margin would touch what the map now holds.
    fn segment_unsafe(&self, last_done: u64) -> bool {
        let Some(c) = self.cost.as_ref() else {
            return false;
        };
        let half = 0.5 * self.steps.step_width;
        self.segment.iter().filter(|s| s.id > last_done).any(|s| {
            let pose = Pose2::new(s.x, s.y, s.yaw);
            let (bx, by) = pose.point(0.0, if s.foot == Foot::Left { -half } else { half });
            let body_blocked =
                !self.segment_escapes && c.cell_of(bx, by).is_some_and(|(i, j)| c.blocked(i, j));
            body_blocked
                || plan::footsteps::sole_clearance(c, &pose, &self.cfg.walk)
                    < self.cfg.foot_clearance
        })
    }

    fn on_map(&mut self, io: &mut Io) {
        let Some(m) = io.inbox.map.take() else {
            return;
        };
        if !patch(&mut self.received, m) {
            return;
        }
        self.map_changed = true;
    }
}

impl Component for PathPlanner {
    type Config = PlannerConfig;

    fn new(cfg: PlannerConfig) -> Result<Self> {
        let name = cfg.name.clone();
        let period_ns = super::period_ns(&name, cfg.rate_hz)?;
        let params = PlanParams {
            robot_radius: cfg.robot_radius,
            clearance: cfg.clearance,
            clearance_weight: cfg.clearance_weight,
            unknown: match cfg.unknown_cost {
                Some(c) => UnknownCells::Costly(c),
                None => UnknownCells::Blocked,
            },
        };
        let steps = StepParams {
            step_length: cfg.step_length,
            step_width: cfg.step_width,
            foot_clearance: cfg.foot_clearance,
        };
        // Check the parameters once on a small free grid.
        let probe = Grid2d {
            x0: 0.0,
            y0: 0.0,
            resolution: 0.05,
            width: 4,
            height: 4,
            cells: vec![Occupancy::Free; 16],
        };
        CostMap::new(&probe, &params).map_err(|e| cfg_err(&name, e))?;
        cfg.walk.validate().map_err(|e| cfg_err(&name, e))?;
        if cfg.segment_steps == 0 || cfg.segment_steps + 4 > MAX_FOOTSTEPS {
            return Err(cfg_err(
                &name,
                format!(
                    "segment_steps = {} must be in 1..={}",
                    cfg.segment_steps,
                    MAX_FOOTSTEPS - 4
                ),
            ));
        }
        if !(cfg.escape_radius.is_finite() && cfg.escape_radius >= 0.0) {
            return Err(cfg_err(
                &name,
                format!("escape_radius = {} must be >= 0", cfg.escape_radius),
            ));
        }
        for (key, v) in [
            ("margin", cfg.margin),
            ("goal_tolerance", cfg.goal_tolerance),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(cfg_err(&name, format!("{key} = {v} must be > 0")));
            }
        }
        if let Some(g) = cfg.goal
            && !g.iter().all(|v| v.is_finite())
        {
            return Err(cfg_err(&name, format!("goal {g:?} is not finite")));
        }
        if cfg.first_step_id == 0 {
            return Err(cfg_err(&name, "first_step_id must be > 0"));
        }
        Ok(Self {
            period_ns,
            params,
            steps,
            planner: Planner::new(),
            received: None,
            grid: None,
            cost: None,
            map_changed: false,
            goal: None,
            config_goal_sent: false,
            phase: Phase::Idle,
            reason: String::new(),
            path: Vec::new(),
            path_cost: 0.0,
            dirty: false,
            next_id: cfg.first_step_id,
            request_id: 0,
            segment: Vec::with_capacity(MAX_FOOTSTEPS),
            segment_last: 0,
            plans: 0,
            replans: 0,
            stops: 0,
            plan_ms: Vec::with_capacity(1024),
            steps_sent: 0,
            rejected: 0,
            pose: Pose2::new(0.0, 0.0, 0.0),
            have_pose: false,
            deviation_max: 0.0,
            deviation_sq: 0.0,
            deviation_n: 0,
            escapes: 0,
            segment_escapes: false,
            cfg,
        })
    }

    fn spec(&self) -> ComponentSpec {
        ComponentSpec {
            name: self.cfg.name.clone(),
            period_ns: self.period_ns,
            subscribes: vec![Topic::Map, Topic::NavGoal, Topic::WalkStatus, Topic::State],
            publishes: vec![Topic::Footsteps, Topic::NavStatus],
        }
    }

    fn start(&mut self, _io: &mut Io) -> Result<()> {
        Ok(())
    }

    fn tick(&mut self, io: &mut Io) -> Result<()> {
        if let Some(p) = io.inbox.state.latest().and_then(|s| waist_pose(&s.q)) {
            self.pose = p;
            self.have_pose = true;
        }
        self.on_map(io);
        if self.phase == Phase::Walking
            && let Some(d) = self.distance_to_path()
        {
            self.deviation_max = self.deviation_max.max(d);
            self.deviation_sq += d * d;
            self.deviation_n += 1;
        }
        // A new goal.
        let mut new_goal = None;
        if let Some(g) = io.inbox.nav_goal.take()
            && self.goal.is_none_or(|(id, _)| id != g.id)
        {
            new_goal = Some((g.id, Pose2::new(g.x, g.y, g.yaw)));
        }
        if !self.config_goal_sent
            && let Some(g) = self.cfg.goal
            && io.now_ns as f64 * 1e-9 >= self.cfg.goal_at_s
        {
            self.config_goal_sent = true;
            new_goal = Some((1, Pose2::new(g[0], g[1], g[2])));
        }
        if let Some(g) = new_goal {
            self.goal = Some(g);
            self.grid = None;
            self.cost = None;
            self.path.clear();
            self.reason.clear();
            self.plans = 0;
            self.replans = 0;
            self.steps_sent = 0;
            self.phase = match self.phase {
                Phase::Walking | Phase::Stopping => {
                    self.send_stop(io);
                    Phase::Stopping
                }
                _ => Phase::Ready,
            };
        }
        let status = io.inbox.walk_status.latest().map(|s| {
            (
                s.phase,
                s.steps_remaining,
                s.sensors_ok,
                s.last_step_done,
                s.request_result,
                s.request_id,
            )
        });
        let standing = status.is_some_and(|(phase, remaining, ok, ..)| {
            phase == WalkPhase::Standing && remaining == 0 && ok
        });
        let last_done = status.map_or(0, |s| s.3);
        if self.map_changed && self.goal.is_some() && self.grid.is_some() {
            self.map_changed = false;
            self.rebuild_grid();
            if self.refresh_cost().is_ok() && !self.path.is_empty() {
                let c = self.remaining_cost();
                if c > self.path_cost * (1.0 + 1e-9) + 1e-9 {
                    self.dirty = true;
                }
                if self.phase == Phase::Walking && self.segment_unsafe(last_done) {
                    self.dirty = true;
                    self.send_stop(io);
                }
            }
        }
        if let Some((.., result, request_id)) = status
            && result == crate::msg::RequestResult::Rejected
            && request_id == self.request_id
            && self.phase == Phase::Walking
        {
            // The motion generator refused the segment: plan again from where it stands.
            self.rejected += 1;
            self.dirty = true;
            self.phase = Phase::Ready;
            if self.rejected > 5 {
                self.refuse("the motion generator refused the footsteps 6 times".into());
            }
        }
        match self.phase {
            Phase::Walking if standing && last_done >= self.segment_last => {
                self.phase = Phase::Ready;
            }
            Phase::Stopping if standing => self.phase = Phase::Ready,
            _ => {}
        }
        if self.phase == Phase::Ready && standing && self.received.is_some() && self.have_pose {
            let Some((_, goal)) = self.goal else {
                return Ok(());
            };
            let d = (goal.x - self.pose.x).hypot(goal.y - self.pose.y);
            if d <= self.cfg.goal_tolerance && self.plans > 0 {
                self.phase = Phase::Reached;
            } else {
                match self.plan_segment() {
                    Ok(()) if self.segment.is_empty() => self.phase = Phase::Reached,
                    Ok(()) => self.send_segment(io),
                    Err(e) => self.refuse(e),
                }
            }
        }
        self.status(io);
        Ok(())
    }

    fn stop(&mut self, _io: &mut Io) -> Result<()> {
        Ok(())
    }

    fn summary(&self) -> serde_json::Value {
        let mut ms = self.plan_ms.clone();
        ms.sort_by(f64::total_cmp);
        serde_json::json!({
            "state": format!("{:?}", self.phase).to_lowercase(),
            "reason": self.reason,
            "goal": self.goal.map(|(id, g)| serde_json::json!({"id": id, "x": g.x, "y": g.y, "yaw": g.theta})),
            "plans": self.plans,
            "replans": self.replans,
            "stops": self.stops,
            "escapes": self.escapes,
            "segments_rejected": self.rejected,
            "steps_sent": self.steps_sent,
            "plan_ms": {
                "n": ms.len(),
                "median": ms.get(ms.len() / 2).copied().unwrap_or(0.0),
                "max": ms.last().copied().unwrap_or(0.0),
                "all": self.plan_ms,
            },
            "path_deviation_m": {
                "max": self.deviation_max,
                "rms": if self.deviation_n > 0 { (self.deviation_sq / self.deviation_n as f64).sqrt() } else { 0.0 },
            },
            "path": self.path,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{MapUpdate, Message, RobotState, WalkingStatus};

    /// A full map update of a `w x h` grid at 5 cm from (-1, -1.5), free except where
    /// `occupied(x, y)`.
    fn map(w: usize, h: usize, occupied: impl Fn(f64, f64) -> bool) -> MapUpdate {
        let r = 0.05;
        let mut cells = Vec::with_capacity(w * h);
        for j in 0..h {
            for i in 0..w {
                let (x, y) = (-1.0 + (i as f64 + 0.5) * r, -1.5 + (j as f64 + 0.5) * r);
                cells.push(if occupied(x, y) {
                    map_cell::OCCUPIED
                } else {
                    map_cell::FREE
                });
            }
        }
        MapUpdate {
            resolution: r,
            x0: -1.0,
            y0: -1.5,
            width: w as u32,
            height: h as u32,
            full: true,
            window: [0, 0, w as u32, h as u32],
            cells,
            ..MapUpdate::default()
        }
    }

    fn planner_to(goal: [f64; 3]) -> PathPlanner {
        PathPlanner::new(PlannerConfig {
            goal: Some(goal),
            ..PlannerConfig::default()
        })
        .unwrap()
    }

    /// One tick with the robot standing at the origin and `m` as the map.
    fn tick(p: &mut PathPlanner, io: &mut Io, m: &MapUpdate) {
        let mut q = vec![0.0; 37];
        q[2] = 0.6;
        q[3] = 1.0;
        io.inbox.state.deliver(
            &RobotState {
                q,
                ..RobotState::default()
            },
            0,
        );
        io.inbox.walk_status.deliver(
            &WalkingStatus {
                phase: WalkPhase::Standing,
                sensors_ok: true,
                ..WalkingStatus::default()
            },
            0,
        );
        m.check_body("map").unwrap();
        io.inbox.map.deliver(m, 0);
        p.tick(io).unwrap();
    }

    #[test]
    fn a_goal_behind_a_wall_gets_footsteps_round_it_in_a_segment() {
        let mut p = planner_to([2.5, 0.0, 0.0]);
        let mut io = Io::default();
        // A wall across the straight line, open at y > 0.6.
        let m = map(100, 60, |x, y| (1.0..1.1).contains(&x) && y < 0.6);
        tick(&mut p, &mut io, &m);
        let st = io.outbox.nav_status.msg();
        assert_eq!(st.state, NavState::Walking, "{}", st.reason);
        assert!(io.outbox.footsteps.is_fresh());
        let req = io.outbox.footsteps.msg();
        assert_eq!(req.mode, FootstepMode::Append);
        // 8 steps and the closing step, ids from 1, feet alternating then side by side
        assert_eq!(req.steps.len(), 9, "{:?}", req.steps);
        assert!(req.steps.windows(2).all(|w| w[1].id == w[0].id + 1));
        assert_eq!(req.steps[0].id, 1);
        let (a, b) = (req.steps[7], req.steps[8]);
        assert_ne!(a.foot, b.foot);
        assert!(
            ((a.x - b.x).hypot(a.y - b.y) - 0.19).abs() < 1e-6,
            "{a:?} {b:?}"
        );
        assert_eq!(p.plans, 1);
        assert_eq!(p.replans, 0);
        // the path goes round the wall's open end
        assert!(p.path.iter().any(|&(_, y)| y > 0.6 + 0.35), "{:?}", p.path);
    }

    #[test]
    fn a_goal_inside_an_obstacle_or_enclosed_is_refused_with_the_reason() {
        for (goal, occupied, expect) in [
            (
                [2.5, 0.0, 0.0],
                Box::new(|x: f64, y: f64| (x - 2.5).hypot(y) < 0.2)
                    as Box<dyn Fn(f64, f64) -> bool>,
                "inside an inflated obstacle",
            ),
            (
                [2.5, 0.0, 0.0],
                Box::new(|x: f64, y: f64| {
                    let d = (x - 2.5).hypot(y);
                    (0.8..0.9).contains(&d)
                }),
                "unreachable",
            ),
        ] {
            let mut p = planner_to(goal);
            let mut io = Io::default();
            tick(&mut p, &mut io, &map(100, 60, occupied));
            let st = io.outbox.nav_status.msg();
            assert_eq!(st.state, NavState::Refused);
            assert!(st.reason.contains(expect), "{}", st.reason);
            assert!(!io.outbox.footsteps.is_fresh(), "no step before a refusal");
        }
    }

    #[test]
    fn a_start_inside_an_inflated_obstacle_escapes_only_when_allowed() {
        // A wall 0.25 m behind the robot: inside the 0.35 m inflation.
        let wall = |x: f64, y: f64| (-0.3..-0.25).contains(&x) && y.abs() < 0.5;
        let mut p = planner_to([2.5, 0.0, 0.0]);
        let mut io = Io::default();
        tick(&mut p, &mut io, &map(100, 60, wall));
        let st = io.outbox.nav_status.msg();
        assert_eq!(st.state, NavState::Refused);
        assert!(st.reason.contains("start"), "{}", st.reason);
        let mut p = PathPlanner::new(PlannerConfig {
            goal: Some([2.5, 0.0, 0.0]),
            escape_radius: 0.3,
            ..PlannerConfig::default()
        })
        .unwrap();
        let mut io = Io::default();
        tick(&mut p, &mut io, &map(100, 60, wall));
        let st = io.outbox.nav_status.msg();
        assert_eq!(st.state, NavState::Walking, "{}", st.reason);
        assert_eq!(p.escapes, 1);
        // the path walks out of the inflation first: its second point is the nearest cell
        // outside it, ahead of the robot, away from the wall
        let (x, y) = p.path[1];
        let c = p.cost.as_ref().unwrap();
        let (i, j) = c.cell_of(x, y).unwrap();
        assert!(!c.blocked(i, j), "{:?}", p.path);
        assert!(x > 0.0 && x.hypot(y) <= 0.3, "{:?}", p.path);
    }

    #[test]
    fn a_change_off_the_path_does_not_replan_one_on_it_does() {
        let mut p = planner_to([2.5, 0.0, 0.0]);
        let mut io = Io::default();
        let m = map(100, 60, |x, y| (1.0..1.1).contains(&x) && y < 0.6);
        tick(&mut p, &mut io, &m);
        assert_eq!(p.phase, Phase::Walking);
        let remaining = p.remaining_cost();
        // a box far from the path (below the wall): not along the path, no replan
        let mut m2 = map(100, 60, |x, y| {
            ((1.0..1.1).contains(&x) && y < 0.6) || ((0.0..0.2).contains(&x) && y < -1.2)
        });
        m2.full = true;
        io.inbox.map.deliver(&m2, 0);
        p.tick(&mut io).unwrap();
        assert!(!p.dirty);
        assert!((p.remaining_cost() - remaining).abs() < 1e-9);
        // a box on the path: the remaining path costs more, a replan is due
        let (px, py) = p.path[p.path.len() / 2];
        let m3 = map(100, 60, |x, y| {
            ((1.0..1.1).contains(&x) && y < 0.6) || (x - px).hypot(y - py) < 0.1
        });
        io.inbox.map.deliver(&m3, 0);
        p.tick(&mut io).unwrap();
        assert!(p.dirty);
    }
}
