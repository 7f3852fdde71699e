//! `WorldModel`: the paper's World Model Server (Stasse et al. 2008, sec. 2 and 5) as a
//! component. It "receives an estimation of the vision system position and an associated
//! range map" and updates the occupancy map of the `world` crate; after every range map
//! that changed the 2-D walking map it publishes the changed window of that map on `map`
//! ([`MapUpdate`](crate::msg::MapUpdate)).
//!
//! ## Range maps and poses
//! - **Range maps**: the point clouds of the low-level vision server's disparity maps
//!   (`depth`, [`crate::msg::DepthSummary::cloud`], in the left rectified optical frame, on
//!   a pixel grid; the LLVS's `cloud_stride` sets the resolution).
//! - **Pose of the vision system** (`pose_source`): `state`, the robot state of the
//!   capture instant (the simulator's ground truth or odometry today): the component keeps
//!   the last `history` states (1 kHz) and poses the camera by forward kinematics of the
//!   one whose stamp is the capture time (the LLVS stamps its pairs with the state they
//!   were rendered from), else the nearest within `max_pose_gap_ms`. `slam`: the pose of
//!   the `slam` component ([`crate::msg::SlamPose`] on `slam_pose`, MonoSLAM on the
//!   wide-angle camera `slam_camera`) whose capture time is nearest the range map's (within
//!   `max_pose_gap_ms`; the component keeps the last `history` of them), composed with the
//!   fixed head transform of the model from that camera to the range map's (`camera`,
//!   computed once from the scene's robot and checked to be rigid). The SLAM's frame is the
//!   world's: the filter starts at its origin, which the component anchors at the camera
//!   pose of the robot's known initial posture. A range map that arrives before the SLAM
//!   pose of its capture waits for it (up to `max_slam_wait_ms` of node time, its slot left
//!   unread); only poses that went through the filter (empty `reason`) are used. The robot
//!   state of the capture is still needed for the body filter below (the joint angles are
//!   known; only the floating base comes from the SLAM).
//! - The robot model and the camera mount come from the scene file; nothing else of the
//!   scene is read (the room is what the cameras see).
//!
//! ## Insertion
//! Points nearer the waist than `self_radius` in the floor plane are the robot's own body
//! (hands, arms) and are dropped; the rest are inserted as rays from the camera centre
//! (free along the ray, occupied at its end, rays longer than `max_range` free only). A
//! range map with a non-finite point, or without a pose, is counted and skipped (the
//! reason in the summary and on stderr once), never inserted half.
//!
//! ## Map updates
//! The 2-D map is the occupancy map projected between `z_min` and `z_max`
//! ([`world::OccupancyMap::project_2d`]). Each update carries the bounding window of the
//! cells that changed since the previous one (whole grid when the grid grew, and every
//! `full_every` updates so a late subscriber catches up).

use std::time::Instant;

use nalgebra::{DVector, Isometry3, Point3, Translation3, UnitQuaternion};
use serde::Deserialize;
use sim::camera::RobotCamera;
use sim::{Scene, Simulator};
use world::{Grid2d, InsertOptions, Inserter, MapParams, Occupancy, OccupancyMap};

use super::cfg_err;
use crate::component::{Component, ComponentSpec, Io};
use crate::error::Result;
use crate::msg::{MAX_CLOUD_POINTS, MAX_MAP_CELLS, map_cell};
use crate::topic::Topic;

/// Where the pose of the vision system comes from.
#[derive(Deserialize, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum PoseSource {
    /// The robot state of the capture instant (simulator ground truth / odometry).
    #[default]
    State,
    /// The `slam` component's camera pose (`slam_pose`) through the fixed head transform.
    Slam,
}

/// Configuration of [`WorldModel`].
#[derive(Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields, default)]
pub struct WorldModelConfig {
    /// Component name.
    pub name: String,
    /// Tick rate (Hz); 1000 keeps every robot state of the history.
    pub rate_hz: f64,
    /// Scene file with the robot and its cameras (relative to the scenario file).
    pub scene: String,
    /// The camera whose optical frame the range maps are in (the LLVS's left camera).
    pub camera: String,
    /// Pose source.
    pub pose_source: PoseSource,
    /// The camera of the SLAM poses (`pose_source = "slam"`), rigidly mounted with `camera`.
    pub slam_camera: String,
    /// Longest wait (node time, ms) of a range map for the SLAM pose of its capture.
    pub max_slam_wait_ms: f64,
    /// Robot states kept to find the capture instant's.
    pub history: usize,
    /// Largest gap between a capture time and the nearest state kept (ms).
    pub max_pose_gap_ms: f64,
    /// Voxel edge (m).
    pub resolution: f64,
    /// Rays longer than this are free only (m).
    pub max_range: f64,
    /// Lowest voxel centre height of the 2-D projection (m): above the floor.
    pub z_min: f64,
    /// Highest (m): the robot's height.
    pub z_max: f64,
    /// Points nearer the waist than this in the floor plane are the robot's body (m).
    pub self_radius: f64,
    /// Every this many updates the whole grid is sent.
    pub full_every: u64,
    /// Map blocks (8^3 voxels each) allocated up front, so that ticks do not allocate while
    /// the map grows up to that size.
    pub reserve_blocks: usize,
    /// Occupancy probability a voxel needs to be an obstacle of the walking map. The 3-D
    /// map keeps OctoMap's threshold (0.5: one hit makes a voxel occupied); the walking map
    /// can ask for more evidence: 0.8 (log-odds 1.39) takes two hits net of misses (one hit
    /// is 0.85, a miss -0.41), so a single wrong disparity (a speckle at a texture-less
    /// patch, a mismatch at an image border) never blocks the way, while a surface seen in
    /// two range maps does.
    pub obstacle_probability: f64,
}

impl Default for WorldModelConfig {
    fn default() -> Self {
        Self {
            name: "world_model".into(),
            rate_hz: 1000.0,
            scene: "scenes/navigation_room.toml".into(),
            camera: "left".into(),
            pose_source: PoseSource::State,
            slam_camera: "wide".into(),
            max_slam_wait_ms: 200.0,
            history: 256,
            max_pose_gap_ms: 5.0,
            resolution: 0.05,
            max_range: 3.5,
            z_min: 0.15,
            z_max: 1.6,
            self_radius: 0.45,
            full_every: 20,
            reserve_blocks: 4096,
            obstacle_probability: 0.5,
        }
    }
}

/// See the module documentation.
pub struct WorldModel {
    cfg: WorldModelConfig,
    period_ns: u64,
    sim: Simulator,
    camera: RobotCamera,
    map: OccupancyMap,
    inserter: Inserter,
    options: InsertOptions,
    /// Ring of (stamp, q) of the latest robot states.
    stamps: Vec<u64>,
    qs: Vec<Vec<f64>>,
    head: usize,
    filled: usize,
    /// Ring of (capture stamp, camera pose of `camera` in the world) from the SLAM poses.
    slam_stamps: Vec<u64>,
    slam_poses: Vec<Isometry3<f64>>,
    slam_head: usize,
    slam_filled: usize,
    /// The fixed head transform: `camera`'s optical frame in `slam_camera`'s.
    slam_to_camera: Isometry3<f64>,
    skipped_no_slam_pose: u64,
    points: Vec<Point3<f64>>,
    grid: Option<Grid2d>,
    /// The next 2-D projection (swapped with `grid` when published).
    spare: Grid2d,
    /// Configuration buffer for the forward kinematics of the capture instant.
    q: DVector<f64>,
    updates: u64,
    frames: u64,
    skipped_no_pose: u64,
    skipped_bad: u64,
    last_error: String,
    points_in: u64,
    points_self: u64,
    insert_ms: Vec<f64>,
}

impl std::fmt::Debug for WorldModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorldModel")
            .field("name", &self.cfg.name)
            .field("frames", &self.frames)
            .finish()
    }
}

fn cell_code(o: Occupancy) -> u8 {
    match o {
        Occupancy::Unknown => map_cell::UNKNOWN,
        Occupancy::Free => map_cell::FREE,
        Occupancy::Occupied => map_cell::OCCUPIED,
    }
}

/// An empty 2-D grid with room for the largest map published.
fn empty_grid() -> Grid2d {
    Grid2d {
        x0: 0.0,
        y0: 0.0,
        resolution: 0.0,
        width: 0,
        height: 0,
        cells: Vec::with_capacity(MAX_MAP_CELLS),
    }
}

/// The bounding window `[i0, j0, w, h]` of the cells where `a` and `b` (same size) differ.
fn changed_window(a: &Grid2d, b: &Grid2d) -> Option<[usize; 4]> {
    let (mut i0, mut j0, mut i1, mut j1) = (usize::MAX, usize::MAX, 0, 0);
    for j in 0..a.height {
        for i in 0..a.width {
            if a.get(i, j) != b.get(i, j) {
                i0 = i0.min(i);
                j0 = j0.min(j);
                i1 = i1.max(i);
                j1 = j1.max(j);
            }
        }
    }
    (i0 != usize::MAX).then(|| [i0, j0, i1 - i0 + 1, j1 - j0 + 1])
}

impl WorldModel {
    /// The occupancy map.
    pub fn map(&self) -> &OccupancyMap {
        &self.map
    }

    /// The latest 2-D walking map published.
    pub fn grid(&self) -> Option<&Grid2d> {
        self.grid.as_ref()
    }

    fn remember_state(&mut self, io: &Io) {
        let Some(s) = io.inbox.state.latest() else {
            return;
        };
        let stamp = s.header.stamp_ns;
        let last = (self.head + self.stamps.len() - 1) % self.stamps.len();
        if self.filled > 0 && self.stamps[last] == stamp {
            return;
        }
        if s.q.len() != self.qs[self.head].len() {
            return;
        }
        self.stamps[self.head] = stamp;
        self.qs[self.head].copy_from_slice(&s.q);
        self.head = (self.head + 1) % self.stamps.len();
        self.filled = (self.filled + 1).min(self.stamps.len());
    }

    /// Index in the ring of the state nearest `t`, within the allowed gap.
    fn state_at(&self, t: u64) -> Option<usize> {
        let n = self.stamps.len();
        let gap = (self.cfg.max_pose_gap_ms * 1e6) as u64;
        (0..self.filled)
            .map(|k| (self.head + n - 1 - k) % n)
            .min_by_key(|&i| self.stamps[i].abs_diff(t))
            .filter(|&i| self.stamps[i].abs_diff(t) <= gap)
    }

    fn remember_slam_pose(&mut self, io: &mut Io) {
        if self.cfg.pose_source != PoseSource::Slam {
            return;
        }
        let Some(m) = io.inbox.slam_pose.take() else {
            return;
        };
        if !m.reason.is_empty() || m.camera != self.cfg.slam_camera {
            return;
        }
        let [w, x, y, z] = m.orientation;
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        let pose = Isometry3::from_parts(Translation3::from(m.position), q);
        let n = self.slam_stamps.len();
        self.slam_stamps[self.slam_head] = m.capture_ns;
        self.slam_poses[self.slam_head] = pose * self.slam_to_camera;
        self.slam_head = (self.slam_head + 1) % n;
        self.slam_filled = (self.slam_filled + 1).min(n);
    }

    /// The SLAM pose of `camera` nearest `t` within the allowed gap, and the latest capture
    /// time of the SLAM poses kept.
    fn slam_pose_at(&self, t: u64) -> (Option<Isometry3<f64>>, Option<u64>) {
        let n = self.slam_stamps.len();
        let gap = (self.cfg.max_pose_gap_ms * 1e6) as u64;
        let latest = (self.slam_filled > 0).then(|| self.slam_stamps[(self.slam_head + n - 1) % n]);
        let pose = (0..self.slam_filled)
            .map(|k| (self.slam_head + n - 1 - k) % n)
            .min_by_key(|&i| self.slam_stamps[i].abs_diff(t))
            .filter(|&i| self.slam_stamps[i].abs_diff(t) <= gap)
            .map(|i| self.slam_poses[i]);
        (pose, latest)
    }

    fn skip(&mut self, reason: String) {
        if self.last_error.is_empty() {
            eprintln!("[{}] range map skipped: {reason}", self.cfg.name);
        }
        self.last_error = reason;
    }

    fn insert(&mut self, io: &mut Io) -> Result<bool> {
        let slam_pose = match (self.cfg.pose_source, io.inbox.depth.latest()) {
            (PoseSource::Slam, Some(d)) if io.inbox.depth.is_fresh() => {
                let capture = d.capture_ns;
                let (pose, latest) = self.slam_pose_at(capture);
                let gap = (self.cfg.max_pose_gap_ms * 1e6) as u64;
                let waited = io.inbox.depth.age_ns(io.now_ns).unwrap_or(0);
                let wait = (self.cfg.max_slam_wait_ms * 1e6) as u64;
                if pose.is_none() && latest.is_none_or(|l| l + gap < capture) && waited <= wait {
                    // The SLAM has not processed this capture yet: wait for it.
                    return Ok(false);
                }
                pose
            }
            _ => None,
        };
        let Some(d) = io.inbox.depth.take() else {
            return Ok(false);
        };
        if d.cloud.is_empty() {
            return Ok(false);
        }
        let capture = d.capture_ns;
        if let Some(k) = d
            .cloud
            .iter()
            .position(|p| !p.iter().all(|c| c.is_finite()))
        {
            self.skipped_bad += 1;
            let reason = format!(
                "point {k} of the range map captured at {capture} ns is not finite: {:?}",
                d.cloud[k]
            );
            self.skip(reason);
            return Ok(false);
        }
        let Some(i) = self.state_at(capture) else {
            self.skipped_no_pose += 1;
            self.skip(format!(
                "no robot state within {} ms of the capture time {capture} ns",
                self.cfg.max_pose_gap_ms
            ));
            return Ok(false);
        };
        if self.cfg.pose_source == PoseSource::Slam && slam_pose.is_none() {
            self.skipped_no_slam_pose += 1;
            self.skip(format!(
                "no SLAM pose within {} ms of the capture time {capture} ns",
                self.cfg.max_pose_gap_ms
            ));
            return Ok(false);
        }
        let t0 = Instant::now();
        let robot = self
            .sim
            .robot
            .as_mut()
            .ok_or_else(|| cfg_err(&self.cfg.name, "no robot"))?;
        self.q.as_mut_slice().copy_from_slice(&self.qs[i]);
        robot.set_configuration(&self.q);
        let pose = self.camera.optical_pose_in_world(robot);
        let (bx, by) = (self.qs[i][0], self.qs[i][1]);
        // The state's pose: the body filter (the camera relative to the waist, through the
        // joints); the inserted pose is the SLAM's when that is the source.
        let state_iso = iso_of(&pose);
        let iso = slam_pose.unwrap_or(state_iso);
        self.points.clear();
        let r2 = self.cfg.self_radius * self.cfg.self_radius;
        for p in d.cloud.iter().take(MAX_CLOUD_POINTS) {
            let pc = Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let pw = state_iso * pc;
            self.points_in += 1;
            if (pw.x - bx).powi(2) + (pw.y - by).powi(2) < r2 {
                self.points_self += 1;
                continue;
            }
            self.points.push(pc);
        }
        match self
            .inserter
            .insert_points(&mut self.map, &self.points, &iso, &self.options)
        {
            Ok(_) => {}
            Err(e) => {
                self.skipped_bad += 1;
                self.skip(format!("range map captured at {capture} ns: {e}"));
                return Ok(false);
            }
        }
        self.frames += 1;
        if let Err(e) = walking_map_into(
            &self.map,
            self.cfg.z_min,
            self.cfg.z_max,
            self.cfg.obstacle_probability,
            &mut self.spare,
        ) {
            self.skip(format!("2-D projection: {e}"));
            return Ok(false);
        }
        let grid = &self.spare;
        // The first 4096 range maps (the buffer is not grown while running).
        if self.insert_ms.len() < self.insert_ms.capacity() {
            self.insert_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        let same_frame = self.grid.as_ref().is_some_and(|g| {
            g.width == grid.width && g.height == grid.height && g.x0 == grid.x0 && g.y0 == grid.y0
        });
        let full_due = self.updates.is_multiple_of(self.cfg.full_every.max(1));
        let window = if same_frame && !full_due {
            match self.grid.as_ref().and_then(|g| changed_window(g, grid)) {
                Some(w) => Some(w),
                None => return Ok(false),
            }
        } else {
            None
        };
        if grid.width * grid.height > MAX_MAP_CELLS {
            self.skip(format!(
                "the 2-D map has {} x {} cells (more than {MAX_MAP_CELLS}): not published",
                grid.width, grid.height
            ));
            return Ok(false);
        }
        let m = io.outbox.map.msg_mut();
        m.capture_ns = capture;
        m.frames = self.frames;
        m.resolution = grid.resolution;
        m.x0 = grid.x0;
        m.y0 = grid.y0;
        m.width = grid.width as u32;
        m.height = grid.height as u32;
        m.full = window.is_none();
        let [i0, j0, w, h] = window.unwrap_or([0, 0, grid.width, grid.height]);
        m.window = [i0 as u32, j0 as u32, w as u32, h as u32];
        m.cells.clear();
        for j in j0..j0 + h {
            for i in i0..i0 + w {
                m.cells.push(cell_code(grid.get(i, j)));
            }
        }
        let (occ, free, _) = grid.counts();
        m.occupied = occ as u32;
        m.free = free as u32;
        io.outbox.map.send();
        self.updates += 1;
        match &mut self.grid {
            Some(g) => std::mem::swap(g, &mut self.spare),
            None => self.grid = Some(std::mem::replace(&mut self.spare, empty_grid())),
        }
        Ok(true)
    }
}

fn iso_of(pose: &model::Se3) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(pose.trans),
        UnitQuaternion::from_matrix(&pose.rot),
    )
}

/// The walking map of `map`: [`OccupancyMap::project_2d`] between `z_min` and `z_max`, with
/// a voxel an obstacle only from occupancy probability `obstacle_probability` on: a cell is
/// occupied when a voxel of its column in the band is that likely occupied, free when none
/// is and one of them is free, unknown otherwise (a column of voxels occupied on too little
/// evidence stays unknown: costly to the planner, not blocked). At the map's own threshold
/// it is `project_2d` itself.
fn walking_map_into(
    map: &OccupancyMap,
    z_min: f64,
    z_max: f64,
    obstacle_probability: f64,
    out: &mut Grid2d,
) -> std::result::Result<(), world::WorldError> {
    if obstacle_probability <= map.params().occupancy_threshold
        || !(z_min.is_finite() && z_max.is_finite() && z_max >= z_min)
    {
        return map.project_2d_into(z_min, z_max, out);
    }
    let Some((lo, hi)) = map.key_bounds(false) else {
        return Err(world::WorldError::EmptyMap);
    };
    let r = map.resolution();
    let width = (hi.x - lo.x + 1) as usize;
    let height = (hi.y - lo.y + 1) as usize;
    out.x0 = f64::from(lo.x) * r;
    out.y0 = f64::from(lo.y) * r;
    out.resolution = r;
    out.width = width;
    out.height = height;
    out.cells.clear();
    out.cells.resize(width * height, Occupancy::Unknown);
    let obstacle = world::log_odds(obstacle_probability) as f32;
    let free = world::log_odds(map.params().occupancy_threshold) as f32;
    let cells = &mut out.cells;
    map.for_each_known(|k, l| {
        let zc = (f64::from(k.z) + 0.5) * r;
        if zc < z_min || zc > z_max {
            return;
        }
        let c = &mut cells[(k.y - lo.y) as usize * width + (k.x - lo.x) as usize];
        if l >= obstacle {
            *c = Occupancy::Occupied;
        } else if l < free && *c == Occupancy::Unknown {
            *c = Occupancy::Free;
        }
    });
    Ok(())
}

/// The 2-D grid as text rows (top row = highest y): `#` occupied, `.` free, ` ` unknown.
pub fn grid_rows(g: &Grid2d) -> Vec<String> {
    (0..g.height)
        .rev()
        .map(|j| {
            (0..g.width)
                .map(|i| match g.get(i, j) {
                    Occupancy::Occupied => '#',
                    Occupancy::Free => '.',
                    Occupancy::Unknown => ' ',
                })
                .collect()
        })
        .collect()
}

/// `camera`'s optical frame in `cfg.slam_camera`'s, from the robot model: the fixed head
/// transform between the SLAM's camera and the range maps' (an error unless the two are
/// rigidly mounted together: the transform must not change with the joints).
fn head_transform(
    scene: &Scene,
    sim: &Simulator,
    cfg: &WorldModelConfig,
    camera: &RobotCamera,
) -> Result<Isometry3<f64>> {
    let name = &cfg.name;
    let spec = scene
        .cameras
        .iter()
        .find(|c| c.name == cfg.slam_camera)
        .ok_or_else(|| {
            cfg_err(
                name,
                format!(
                    "slam_camera = {:?}: no such [[camera]] in {}",
                    cfg.slam_camera, cfg.scene
                ),
            )
        })?;
    let mut robot = sim
        .robot
        .clone()
        .ok_or_else(|| cfg_err(&cfg.scene, "the scene has no robot to carry the camera"))?;
    let slam_cam = RobotCamera::new(spec, &robot).map_err(|e| cfg_err(name, e))?;
    let q0 = robot.q.clone();
    robot.set_configuration(&q0);
    let relative = |robot: &sim::Robot| {
        iso_of(&slam_cam.optical_pose_in_world(robot)).inverse()
            * iso_of(&camera.optical_pose_in_world(robot))
    };
    let t0 = relative(&robot);
    // Every joint moved by 0.2 rad: a rigid mount keeps the transform.
    let mut q = robot.q.clone();
    for v in q.iter_mut().skip(7) {
        *v += 0.2;
    }
    robot.set_configuration(&q);
    let t1 = relative(&robot);
    let moved =
        (t1.translation.vector - t0.translation.vector).norm() + t1.rotation.angle_to(&t0.rotation);
    if moved.is_nan() || moved >= 1e-9 {
        return Err(cfg_err(
            name,
            format!(
                "slam_camera = {:?} and camera = {:?} are not rigidly mounted together \
                 (their transform changes with the joints by {moved:.3e})",
                cfg.slam_camera, cfg.camera
            ),
        ));
    }
    Ok(t0)
}

impl Component for WorldModel {
    type Config = WorldModelConfig;

    fn new(cfg: WorldModelConfig) -> Result<Self> {
        let name = cfg.name.clone();
        let period_ns = super::period_ns(&name, cfg.rate_hz)?;
        if cfg.history == 0 || cfg.history > 100_000 {
            return Err(cfg_err(
                &name,
                format!("history = {} must be in 1..=100000", cfg.history),
            ));
        }
        for (key, v) in [
            ("max_pose_gap_ms", cfg.max_pose_gap_ms),
            ("max_slam_wait_ms", cfg.max_slam_wait_ms + 1.0),
            ("max_range", cfg.max_range),
            ("self_radius", cfg.self_radius + 1.0),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(cfg_err(&name, format!("{key} = {v} must be > 0")));
            }
        }
        let mut map = OccupancyMap::new(MapParams::with_resolution(cfg.resolution))
            .map_err(|e| cfg_err(&name, e))?;
        if cfg.reserve_blocks > 1 << 20 {
            return Err(cfg_err(
                &name,
                format!(
                    "reserve_blocks = {} must be at most 2^20",
                    cfg.reserve_blocks
                ),
            ));
        }
        map.reserve_blocks(cfg.reserve_blocks);
        let p = cfg.obstacle_probability;
        if !(p >= map.params().occupancy_threshold && p < map.params().clamp_max) {
            return Err(cfg_err(
                &name,
                format!(
                    "obstacle_probability = {p} must be in [{}, {}) (the map's threshold to its upper clamp)",
                    map.params().occupancy_threshold,
                    map.params().clamp_max
                ),
            ));
        }
        if !(cfg.z_min.is_finite() && cfg.z_max.is_finite() && cfg.z_max > cfg.z_min) {
            return Err(cfg_err(
                &name,
                format!("z_min {} .. z_max {} is not a band", cfg.z_min, cfg.z_max),
            ));
        }
        let mut scene = Scene::from_file(&cfg.scene)
            .map_err(|e| cfg_err(format!("{name} scene {}", cfg.scene), e))?;
        // Only the robot and its cameras are used: the room is what the cameras see.
        scene.boxes.clear();
        scene.spheres.clear();
        scene.cylinders.clear();
        scene.walls.clear();
        scene.objects.clear();
        let spec = scene
            .cameras
            .iter()
            .find(|c| c.name == cfg.camera)
            .cloned()
            .ok_or_else(|| {
                cfg_err(
                    &name,
                    format!(
                        "camera = {:?}: no such [[camera]] in {}",
                        cfg.camera, cfg.scene
                    ),
                )
            })?;
        let sim = Simulator::new(&scene, 0).map_err(|e| cfg_err(&cfg.scene, e))?;
        let robot = sim
            .robot
            .as_ref()
            .ok_or_else(|| cfg_err(&cfg.scene, "the scene has no robot to carry the camera"))?;
        let camera = RobotCamera::new(&spec, robot).map_err(|e| cfg_err(&name, e))?;
        let nq = robot.q.len();
        let slam_to_camera = if cfg.pose_source == PoseSource::Slam {
            head_transform(&scene, &sim, &cfg, &camera)?
        } else {
            Isometry3::identity()
        };
        let mut inserter = Inserter::new();
        inserter.reserve(MAX_CLOUD_POINTS, cfg.max_range, cfg.resolution);
        Ok(Self {
            options: InsertOptions {
                max_range: Some(cfg.max_range),
            },
            period_ns,
            sim,
            camera,
            map,
            inserter,
            stamps: vec![0; cfg.history],
            qs: vec![vec![0.0; nq]; cfg.history],
            head: 0,
            filled: 0,
            slam_stamps: vec![0; cfg.history],
            slam_poses: vec![Isometry3::identity(); cfg.history],
            slam_head: 0,
            slam_filled: 0,
            slam_to_camera,
            skipped_no_slam_pose: 0,
            points: Vec::with_capacity(MAX_CLOUD_POINTS),
            grid: None,
            spare: empty_grid(),
            q: DVector::zeros(nq),
            updates: 0,
            frames: 0,
            skipped_no_pose: 0,
            skipped_bad: 0,
            last_error: String::new(),
            points_in: 0,
            points_self: 0,
            insert_ms: Vec::with_capacity(4096),
            cfg,
        })
    }

    fn spec(&self) -> ComponentSpec {
        ComponentSpec {
            name: self.cfg.name.clone(),
            period_ns: self.period_ns,
            subscribes: match self.cfg.pose_source {
                PoseSource::State => vec![Topic::State, Topic::Depth],
                PoseSource::Slam => vec![Topic::State, Topic::Depth, Topic::SlamPose],
            },
            publishes: vec![Topic::Map],
        }
    }

    fn start(&mut self, io: &mut Io) -> Result<()> {
        let cells = &mut io.outbox.map.msg_mut().cells;
        cells.reserve(MAX_MAP_CELLS.saturating_sub(cells.len()));
        Ok(())
    }

    fn tick(&mut self, io: &mut Io) -> Result<()> {
        self.remember_state(io);
        self.remember_slam_pose(io);
        self.insert(io)?;
        Ok(())
    }

    fn stop(&mut self, _io: &mut Io) -> Result<()> {
        Ok(())
    }

    fn summary(&self) -> serde_json::Value {
        let counts = self.map.counts();
        let mut ms = self.insert_ms.clone();
        ms.sort_by(f64::total_cmp);
        let pct = |p: f64| -> f64 {
            if ms.is_empty() {
                0.0
            } else {
                ms[((ms.len() - 1) as f64 * p).round() as usize]
            }
        };
        serde_json::json!({
            "frames": self.frames,
            "updates": self.updates,
            "pose_source": match self.cfg.pose_source {
                PoseSource::State => "state",
                PoseSource::Slam => "slam",
            },
            "skipped_no_pose": self.skipped_no_pose,
            "skipped_no_slam_pose": self.skipped_no_slam_pose,
            "skipped_bad": self.skipped_bad,
            "last_error": self.last_error,
            "points": self.points_in,
            "points_on_the_robot": self.points_self,
            "voxels": { "occupied": counts.occupied, "free": counts.free },
            "insert_and_project_ms": { "median": pct(0.5), "p95": pct(0.95), "max": pct(1.0) },
            "grid": self.grid.as_ref().map(|g| serde_json::json!({
                "x0": g.x0, "y0": g.y0, "resolution": g.resolution,
                "width": g.width, "height": g.height, "rows": grid_rows(g),
            })),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{DepthSummary, Message, RobotState, SlamPose};

    const SCENE: &str = "builtin:scenes/navigation_room.toml";

    fn model() -> (WorldModel, Vec<f64>) {
        let wm = WorldModel::new(WorldModelConfig {
            scene: SCENE.into(),
            ..WorldModelConfig::default()
        })
        .unwrap();
        let q = wm.sim.robot.as_ref().unwrap().q.as_slice().to_vec();
        (wm, q)
    }

    /// A flat patch of points 2 m in front of the camera (optical frame: z forward).
    fn wall_cloud() -> Vec<[f32; 3]> {
        let mut c = Vec::new();
        for a in -10..=10 {
            for b in -8..=8 {
                c.push([a as f32 * 0.05, b as f32 * 0.05, 2.0]);
            }
        }
        c
    }

    fn feed(wm: &mut WorldModel, io: &mut Io, q: &[f64], cloud: Vec<[f32; 3]>, stamp: u64) {
        let mut s = RobotState {
            q: q.to_vec(),
            ..RobotState::default()
        };
        s.header.stamp_ns = stamp;
        io.inbox.state.deliver(&s, stamp);
        let d = DepthSummary {
            capture_ns: stamp,
            cloud,
            ..DepthSummary::default()
        };
        io.inbox.depth.deliver(&d, stamp);
        io.now_ns = stamp;
        wm.tick(io).unwrap();
    }

    #[test]
    fn a_range_map_becomes_a_map_update_in_front_of_the_robot() {
        let (mut wm, q) = model();
        let mut io = Io::default();
        feed(&mut wm, &mut io, &q, wall_cloud(), 1_000_000);
        assert!(io.outbox.map.is_fresh());
        let m = io.outbox.map.msg();
        m.check_body("map").unwrap();
        assert!(m.full && m.frames == 1);
        assert!(m.occupied > 0 && m.free > 0, "{} {}", m.occupied, m.free);
        // the occupied cells are ~2 m ahead of the robot (it faces +x at x = -2.3), along
        // the camera's line of sight pitched down: between 1.5 and 2.1 m ahead
        let g = wm.grid().unwrap();
        let mut xs = Vec::new();
        for j in 0..g.height {
            for i in 0..g.width {
                if g.get(i, j) == Occupancy::Occupied {
                    xs.push(g.x0 + (i as f64 + 0.5) * g.resolution);
                }
            }
        }
        assert!(!xs.is_empty());
        for x in xs {
            assert!((x - q[0] > 1.4) && (x - q[0] < 2.2), "occupied at x = {x}");
        }
        // the same range map again changes nothing in 2-D: no update
        io.outbox.map.clear_fresh();
        feed(&mut wm, &mut io, &q, wall_cloud(), 2_000_000);
        assert!(!io.outbox.map.is_fresh() || !io.outbox.map.msg().full);
    }

    #[test]
    fn a_walking_map_obstacle_needs_the_evidence_asked_for() {
        let mut wm = WorldModel::new(WorldModelConfig {
            scene: SCENE.into(),
            obstacle_probability: 0.8,
            ..WorldModelConfig::default()
        })
        .unwrap();
        let q = wm.sim.robot.as_ref().unwrap().q.as_slice().to_vec();
        let occupied = |wm: &WorldModel| wm.grid().unwrap().counts().0;
        let mut io = Io::default();
        // one range map: one hit per wall voxel (log-odds 0.85 < 1.39): no obstacle yet,
        // though the 3-D map calls them occupied
        feed(&mut wm, &mut io, &q, wall_cloud(), 1_000_000);
        assert_eq!(occupied(&wm), 0);
        assert!(wm.map().counts().occupied > 0);
        // the same wall seen again: two hits, an obstacle
        feed(&mut wm, &mut io, &q, wall_cloud(), 2_000_000);
        assert!(occupied(&wm) > 0);
        // at the map's own threshold the walking map is project_2d's
        let (mut plain, q) = model();
        let mut io = Io::default();
        feed(&mut plain, &mut io, &q, wall_cloud(), 1_000_000);
        assert_eq!(
            plain.grid().unwrap(),
            &plain.map().project_2d(0.15, 1.6).unwrap()
        );
        assert!(
            WorldModel::new(WorldModelConfig {
                scene: SCENE.into(),
                obstacle_probability: 0.3,
                ..WorldModelConfig::default()
            })
            .is_err()
        );
    }

    #[test]
    fn bad_range_maps_are_skipped_with_the_reason_never_inserted() {
        let (mut wm, q) = model();
        let mut io = Io::default();
        let mut cloud = wall_cloud();
        cloud[7][1] = f32::NAN;
        feed(&mut wm, &mut io, &q, cloud, 1_000_000);
        assert!(!io.outbox.map.is_fresh());
        assert!(wm.map().is_empty());
        let s = wm.summary();
        assert_eq!(s["skipped_bad"], 1);
        assert!(s["last_error"].as_str().unwrap().contains("point 7"), "{s}");
        // a capture time with no robot state near it: skipped too
        let mut s2 = RobotState {
            q: q.clone(),
            ..RobotState::default()
        };
        s2.header.stamp_ns = 5_000_000;
        io.inbox.state.deliver(&s2, 5_000_000);
        let d = DepthSummary {
            capture_ns: 90_000_000,
            cloud: wall_cloud(),
            ..DepthSummary::default()
        };
        io.inbox.depth.deliver(&d, 90_000_000);
        wm.tick(&mut io).unwrap();
        assert_eq!(wm.summary()["skipped_no_pose"], 1);
        assert!(wm.map().is_empty());
    }

    /// The wide camera's true optical pose at `q` (what a perfect SLAM would publish).
    fn wide_pose(q: &[f64]) -> Isometry3<f64> {
        let scene = Scene::from_file(SCENE).unwrap();
        let spec = scene.cameras.iter().find(|c| c.name == "wide").unwrap();
        let mut sim = Simulator::new(&scene, 0).unwrap();
        let robot = sim.robot.as_mut().unwrap();
        let cam = RobotCamera::new(spec, robot).unwrap();
        robot.set_configuration(&DVector::from_column_slice(q));
        iso_of(&cam.optical_pose_in_world(robot))
    }

    fn slam_pose(pose: &Isometry3<f64>, capture_ns: u64, reason: &str) -> SlamPose {
        let q = pose.rotation.quaternion();
        let mut m = SlamPose {
            capture_ns,
            camera: "wide".into(),
            tracked: reason.is_empty(),
            reason: reason.into(),
            position: pose.translation.vector.into(),
            orientation: [q.w, q.i, q.j, q.k],
            ..SlamPose::default()
        };
        m.header.stamp_ns = capture_ns;
        m
    }

    fn slam_model() -> WorldModel {
        WorldModel::new(WorldModelConfig {
            scene: SCENE.into(),
            pose_source: PoseSource::Slam,
            ..WorldModelConfig::default()
        })
        .unwrap()
    }

    #[test]
    fn a_slam_pose_through_the_head_transform_maps_as_the_state() {
        let (mut by_state, q) = model();
        let mut io = Io::default();
        feed(&mut by_state, &mut io, &q, wall_cloud(), 1_000_000);
        // The SLAM's wide-camera pose of the same instant, then the range map.
        let mut wm = slam_model();
        assert!(wm.spec().subscribes.contains(&Topic::SlamPose));
        let mut io = Io::default();
        io.inbox
            .slam_pose
            .deliver(&slam_pose(&wide_pose(&q), 1_000_000, ""), 1_000_000);
        feed(&mut wm, &mut io, &q, wall_cloud(), 1_000_000);
        assert_eq!(wm.frames, 1);
        assert_eq!(by_state.map().occupied_keys(), wm.map().occupied_keys());
        assert_eq!(by_state.map().counts().free, wm.map().counts().free);
        assert_eq!(wm.summary()["pose_source"], "slam");
    }

    #[test]
    fn a_range_map_waits_for_the_slam_pose_of_its_capture() {
        let (_, q) = model();
        let mut wm = slam_model();
        let mut io = Io::default();
        // The range map first: it waits (its slot unread).
        feed(&mut wm, &mut io, &q, wall_cloud(), 1_000_000);
        assert_eq!(wm.frames, 0);
        assert!(io.inbox.depth.is_fresh());
        // The SLAM pose of its capture arrives: inserted.
        io.inbox
            .slam_pose
            .deliver(&slam_pose(&wide_pose(&q), 1_000_000, ""), 2_000_000);
        io.now_ns = 2_000_000;
        wm.tick(&mut io).unwrap();
        assert_eq!(wm.frames, 1);
        // A pose that did not go through the filter is not used: the next range map waits
        // up to max_slam_wait_ms, then is skipped with the reason.
        io.inbox.slam_pose.deliver(
            &slam_pose(&wide_pose(&q), 50_000_000, "no_robot_state"),
            50_000_000,
        );
        feed(&mut wm, &mut io, &q, wall_cloud(), 50_000_000);
        assert_eq!(wm.frames, 1);
        io.now_ns = 50_000_000 + 201_000_000;
        wm.tick(&mut io).unwrap();
        assert_eq!(wm.frames, 1);
        assert_eq!(wm.skipped_no_slam_pose, 1);
        assert!(wm.last_error.contains("no SLAM pose"), "{}", wm.last_error);
    }

    #[test]
    fn a_slam_camera_must_exist_and_be_rigid_with_the_range_camera() {
        let e = WorldModel::new(WorldModelConfig {
            scene: SCENE.into(),
            pose_source: PoseSource::Slam,
            slam_camera: "nope".into(),
            ..WorldModelConfig::default()
        })
        .unwrap_err();
        assert!(e.to_string().contains("slam_camera"), "{e}");
    }
}
