//! Path planning on the 2-D walking projection of the world model (the paper's Path Planner
//! Server, Stasse et al. 2008, sec. 8: "a general A* for basic displacement").
//!
//! # Model
//!
//! A [`CostMap`] is built once per map from a [`world::Grid2d`]: the exact Euclidean distance
//! `d` of every cell centre to the nearest obstacle cell (occupied, and unknown when
//! [`UnknownCells::Blocked`]) by the separable distance transform of Meijster, Roerdink and
//! Hesselink (2000) in integer cell units. A cell is *blocked* when it is an obstacle or
//! `d < robot_radius` (the obstacles inflated by the footprint's radius); otherwise stepping
//! into it costs its step length times
//! `1 + clearance_weight * max(0, 1 - (d - robot_radius) / clearance)` (paths keep
//! `clearance` metres away from the inflated obstacles when it is cheap to), plus
//! `unknown_cost` per metre on unknown cells when [`UnknownCells::Costly`].
//! [`CostMap::update`] brings it up to date after a map change by recomputing only the
//! columns with a changed cell and the rows whose distances changed; in a row where obstacles
//! were only added, only the cells the new obstacles came nearer to (from the lower envelope
//! of the changed columns alone), and the moves only over the columns whose cost changed
//! (equal to a rebuild, tested bit for bit).
//!
//! [`Planner::plan`] runs A* on the 8-connected grid (steps of `r` and `r sqrt 2`; a diagonal
//! step needs both cells it cuts past to be free) with the octile-distance heuristic, which
//! is admissible and consistent because every cost factor is at least 1, so the returned path
//! is optimal. A start or goal outside the grid or in an inflated obstacle, or a goal enclosed
//! away from the start, is refused with the reason. The planner's buffers (one 16-byte node
//! per cell holding `g`, a generation stamp, and the cell's cost factor and moves copied from
//! the map whenever [`CostMap::id`] changes, so relaxing an edge reads one cache line and
//! nothing is cleared per query; a circular bucket queue of a power-of-two size on
//! `f` with lazy deletion, O(1) per push and pop, label correcting so that the result stays
//! exactly optimal) are sized by the first map and reused.
//!
//! [`smooth()`] turns the A* path into a polyline by line-of-sight shortcuts on the inflated
//! grid that cost no more than the stretch they replace (so the clearance A* chose is kept),
//! and [`footsteps()`] turns that polyline into alternating footsteps within the pattern
//! generator's own limits ([`walk::WalkParams`], checked by
//! [`walk::footsteps::check_geometry`]), turning on the spot where a step cannot turn enough,
//! with every sole kept [`StepParams::foot_clearance`] away from obstacle cells; see the
//! [`footsteps`](mod@footsteps) module. [`Planner::plan_footsteps`] runs the three.

#![warn(missing_docs)]

mod costmap;
pub mod footsteps;
mod smooth;

use walk::{Pose2, WalkParams};

pub use costmap::{CostMap, UpdateStats};
pub use footsteps::{FootstepPlan, PlannedStep, StepParams, footsteps};

use costmap::MOVES;
pub use smooth::smooth;

/// Errors of the planner.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum PlanError {
    /// A parameter is out of its domain.
    #[error("invalid parameter {name} = {value}")]
    InvalidParameter {
        /// Which parameter.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// The start or goal is outside the map.
    #[error("{which} ({x:.3}, {y:.3}) m is outside the map")]
    OutsideMap {
        /// "start" or "goal".
        which: &'static str,
        /// x (m).
        x: f64,
        /// y (m).
        y: f64,
    },
    /// The start or goal is closer to an obstacle than the robot's radius.
    #[error(
        "{which} ({x:.3}, {y:.3}) m is inside an inflated obstacle: {distance:.3} m from the \
         nearest obstacle, the robot needs {radius:.3} m"
    )]
    InObstacle {
        /// "start" or "goal".
        which: &'static str,
        /// x (m).
        x: f64,
        /// y (m).
        y: f64,
        /// Distance to the nearest obstacle (m).
        distance: f64,
        /// Robot radius (m).
        radius: f64,
    },
    /// No path: the goal is enclosed.
    #[error(
        "goal ({x:.3}, {y:.3}) m is unreachable: enclosed by obstacles (the {reachable} cells \
         reachable from the start do not include it)"
    )]
    Unreachable {
        /// x (m).
        x: f64,
        /// y (m).
        y: f64,
        /// Cells reachable from the start.
        reachable: usize,
    },
    /// No feasible footstep sequence along the path.
    #[error("no feasible footsteps at step {step}: {reason}")]
    Footsteps {
        /// Index of the step that could not be placed.
        step: usize,
        /// Why.
        reason: String,
    },
    /// A sole would come closer to an obstacle than allowed.
    #[error(
        "step {step}: the sole at ({x:.3}, {y:.3}) m would be {clearance:.3} m from an \
         obstacle, the feet need {needed:.3} m (inflate obstacles more)"
    )]
    FootClearance {
        /// Index of the step (0 = the initial soles).
        step: usize,
        /// Sole x (m).
        x: f64,
        /// Sole y (m).
        y: f64,
        /// Its clearance (m).
        clearance: f64,
        /// The required clearance (m).
        needed: f64,
    },
}

/// What unknown cells are to the planner.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum UnknownCells {
    /// Obstacles (inflated like occupied cells): the safe choice for walking.
    Blocked,
    /// Traversable at an extra cost (per metre walked on them), to explore.
    Costly(f64),
}

/// Planner parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanParams {
    /// Radius of the circle that covers the robot's footprint while walking (m).
    pub robot_radius: f64,
    /// Distance beyond the inflated obstacles over which the clearance cost decays (m).
    pub clearance: f64,
    /// Extra cost factor next to an inflated obstacle (0 = shortest paths).
    pub clearance_weight: f64,
    /// How unknown cells are treated.
    pub unknown: UnknownCells,
}

impl Default for PlanParams {
    fn default() -> Self {
        Self {
            robot_radius: 0.35,
            clearance: 0.3,
            clearance_weight: 2.0,
            unknown: UnknownCells::Blocked,
        }
    }
}

/// A planned path.
#[derive(Clone, Debug, PartialEq)]
pub struct Path {
    /// Cells from start to goal.
    pub cells: Vec<(usize, usize)>,
    /// Cell centres (m).
    pub points: Vec<(f64, f64)>,
    /// Total cost (metres weighted by the cost factors).
    pub cost: f64,
    /// Length (m).
    pub length: f64,
    /// Cells expanded by the search.
    pub expanded: usize,
}

/// A* workspace (the planner's Data), reused between queries: no allocation per node, and
/// none per query once sized by the first map.
#[derive(Debug, Default)]
pub struct Planner {
    /// Per cell: cost so far, the map's cost factor and moves, stamp (one cache line holds
    /// four cells: relaxing an edge reads one line, not one per array).
    nodes: Vec<Node>,
    /// Per cell: the move (index in `MOVES`) by which it was last reached.
    parent: Vec<u8>,
    generation: u32,
    /// [`CostMap::id`] of the map the nodes' costs and moves were copied from.
    map_id: u64,
    /// The open list: a circular array of buckets of width `delta` on `f` (Dial's queue),
    /// each a stack of cell indices; stale entries are skipped when popped.
    buckets: Vec<Vec<u32>>,
}

/// A* state of one cell, with the map's data for it.
#[derive(Clone, Copy, Debug, Default)]
struct Node {
    g: f64,
    /// The cost factor of entering the cell ([`CostMap::cost32`]).
    cost: f32,
    /// Bits 0..8: the cell's allowed moves; bits 8..32: the stamp below.
    /// `generation` = reached this query, `generation + 1` = expanded with its current `g`;
    /// older = untouched.
    stamp_moves: u32,
}

impl Node {
    fn stamp(self) -> u32 {
        self.stamp_moves >> 8
    }

    fn moves(self) -> u8 {
        self.stamp_moves as u8
    }

    fn set_stamp(&mut self, stamp: u32) {
        self.stamp_moves = stamp << 8 | (self.stamp_moves & 0xff);
    }
}

/// Largest stamp (24 bits).
const MAX_STAMP: u32 = (1 << 24) - 1;

/// Most buckets of the circular open list (bounds its memory whatever the cost factors); a
/// power of two.
const MAX_BUCKETS: usize = 4096;

impl Planner {
    /// An empty workspace.
    pub fn new() -> Self {
        Self::default()
    }

    /// The optimal path from `start` to `goal` (world x, y (m)) on the cost map.
    ///
    /// The open list is a bucket queue on `f = g + h` (buckets `delta` wide, at most an
    /// eighth of a cell): popping is O(1), but within a bucket the order is not exact, so a
    /// cell may be reached again with a smaller `g` after its expansion; it is then reopened
    /// (label correcting), and the search stops only once every open entry has
    /// `f >= g(goal)`. With the admissible heuristic this returns an optimal path exactly.
    pub fn plan(
        &mut self,
        map: &CostMap,
        start: (f64, f64),
        goal: (f64, f64),
    ) -> Result<Path, PlanError> {
        let locate = |which: &'static str, (x, y): (f64, f64)| {
            let (i, j) = map
                .cell_of(x, y)
                .ok_or(PlanError::OutsideMap { which, x, y })?;
            if map.blocked(i, j) {
                return Err(PlanError::InObstacle {
                    which,
                    x,
                    y,
                    distance: map.distance()[j * map.width + i],
                    radius: map.robot_radius(),
                });
            }
            Ok((i, j))
        };
        let s = locate("start", start)?;
        let t = locate("goal", goal)?;
        let (w, n) = (map.width, map.width * map.height);
        if self.nodes.len() != n || self.map_id != map.id() {
            self.nodes.clear();
            self.nodes.extend(
                map.cost32()
                    .iter()
                    .zip(map.moves())
                    .map(|(&cost, &moves)| Node {
                        g: 0.0,
                        cost,
                        stamp_moves: u32::from(moves),
                    }),
            );
            self.parent.clear();
            self.parent.resize(n, 0);
            self.map_id = map.id();
            self.generation = 0;
        } else if self.generation >= MAX_STAMP - 2 {
            for node in &mut self.nodes {
                node.set_stamp(0);
            }
            self.generation = 0;
        }
        self.generation += 2;
        let (open, closed) = (self.generation, self.generation + 1);
        let r = map.resolution;
        let (ti, tj) = (t.0 as i64, t.1 as i64);
        let diag = std::f64::consts::SQRT_2 - 1.0;
        let heuristic = |i: i64, j: i64| {
            let dx = (i - ti).abs() as f64;
            let dy = (j - tj).abs() as f64;
            r * (dx.max(dy) + diag * dx.min(dy))
        };
        let wi = w as isize;
        let mut offset = [0isize; 8];
        let mut step = [0.0f64; 8];
        let mut dh = [(0i64, 0i64); 8];
        for (k, &(di, dj)) in MOVES.iter().enumerate() {
            offset[k] = di as isize + dj as isize * wi;
            step[k] = if k < 4 {
                r
            } else {
                std::f64::consts::SQRT_2 * r
            };
            dh[k] = (i64::from(di), i64::from(dj));
        }
        // Bucket width and count: along an edge `f` grows by at most the step times the
        // largest cost factor plus the step (the heuristic is 1-Lipschitz), so every open
        // entry lies within that span above the current bucket.
        let max_rise = std::f64::consts::SQRT_2 * r * (map.max_cost_factor() + 1.0);
        let delta = (r / 8.0).max(max_rise / (MAX_BUCKETS - 3) as f64);
        // A power of two, so that the circular index is a mask (not a division).
        let nb = ((max_rise / delta).ceil() as usize + 3)
            .next_power_of_two()
            .min(MAX_BUCKETS);
        let mask = nb - 1;
        if self.buckets.len() < nb {
            self.buckets.resize_with(nb, Vec::new);
        }
        let buckets = &mut self.buckets[..nb];
        for b in buckets.iter_mut() {
            b.clear();
        }
        // Row and column of a cell index without an integer division: `(c + 1/2) / w` is at
        // least `1 / (2w)` away from an integer, far more than its rounding error.
        let inv_w = 1.0 / w as f64;
        let si = s.1 * w + s.0;
        let target = t.1 * w + t.0;
        let f0 = heuristic(s.0 as i64, s.1 as i64);
        // Absolute bucket of an `f` (never below the start's: `f` does not decrease along
        // edges with a consistent heuristic; the `max` guards rounding).
        let inv_delta = 1.0 / delta;
        let bucket_of = |f: f64| ((f - f0) * inv_delta).max(0.0) as usize;
        self.nodes[si].g = 0.0;
        self.nodes[si].set_stamp(open);
        buckets[0].push(si as u32);
        let mut live = 1usize;
        let mut cur = 0usize;
        let mut expanded = 0usize;
        let mut g_goal = f64::INFINITY;
        while live > 0 {
            // The lowest non-empty bucket; every open entry has `f >= f0 + cur * delta`.
            while buckets[cur & mask].is_empty() {
                cur += 1;
            }
            if f0 + cur as f64 * delta >= g_goal {
                break;
            }
            let c = buckets[cur & mask].pop().expect("non-empty bucket") as usize;
            live -= 1;
            let node = self.nodes[c];
            if node.stamp() == closed {
                continue;
            }
            let gc = node.g;
            let cj = ((c as f64 + 0.5) * inv_w) as usize;
            let (ci, cj) = ((c - cj * w) as i64, cj as i64);
            if gc + heuristic(ci, cj) >= g_goal {
                continue;
            }
            self.nodes[c].set_stamp(closed);
            expanded += 1;
            if c == target {
                g_goal = gc;
                continue;
            }
            let mut bits = node.moves();
            while bits != 0 {
                let m = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let nc = (c as isize + offset[m]) as usize;
                let node = &mut self.nodes[nc];
                let ng = gc + step[m] * f64::from(node.cost);
                if node.stamp() < open || ng < node.g {
                    node.g = ng;
                    node.set_stamp(open);
                    self.parent[nc] = m as u8;
                    let f = ng + heuristic(ci + dh[m].0, cj + dh[m].1);
                    let b = bucket_of(f).max(cur);
                    buckets[b & mask].push(nc as u32);
                    live += 1;
                }
            }
        }
        if g_goal.is_infinite() {
            return Err(PlanError::Unreachable {
                x: goal.0,
                y: goal.1,
                reachable: self.nodes.iter().filter(|n| n.stamp() == closed).count(),
            });
        }
        let mut cells = Vec::new();
        let mut c = target;
        loop {
            cells.push((c % w, c / w));
            if c == si {
                break;
            }
            c = (c as isize - offset[usize::from(self.parent[c])]) as usize;
        }
        cells.reverse();
        let points: Vec<(f64, f64)> = cells.iter().map(|&(i, j)| map.center(i, j)).collect();
        let length = points
            .windows(2)
            .map(|p| (p[1].0 - p[0].0).hypot(p[1].1 - p[0].1))
            .sum();
        Ok(Path {
            cells,
            points,
            cost: self.nodes[target].g,
            length,
            expanded,
        })
    }
}

impl Planner {
    /// A* from the `start` to the `goal` body pose, the path smoothed ([`smooth()`]) and
    /// turned into footsteps ([`footsteps()`]) within the pattern generator's limits.
    pub fn plan_footsteps(
        &mut self,
        map: &CostMap,
        start: Pose2,
        goal: Pose2,
        walk: &WalkParams,
        steps: &StepParams,
    ) -> Result<(Path, FootstepPlan), PlanError> {
        let path = self.plan(map, (start.x, start.y), (goal.x, goal.y))?;
        let smoothed = smooth(map, &path, (start.x, start.y), (goal.x, goal.y));
        let plan = footsteps(map, &smoothed, start, goal, walk, steps)?;
        Ok((path, plan))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use world::{Grid2d, Occupancy};

    /// A grid from rows of text, the first row at the top (highest y): `#` occupied, `.`
    /// free, `?` unknown.
    fn grid(rows: &[&str]) -> Grid2d {
        let height = rows.len();
        let width = rows[0].len();
        let mut cells = vec![Occupancy::Free; width * height];
        for (r, row) in rows.iter().enumerate() {
            let j = height - 1 - r;
            for (i, ch) in row.chars().enumerate() {
                cells[j * width + i] = match ch {
                    '#' => Occupancy::Occupied,
                    '?' => Occupancy::Unknown,
                    _ => Occupancy::Free,
                };
            }
        }
        Grid2d {
            x0: 0.0,
            y0: 0.0,
            resolution: 1.0,
            width,
            height,
            cells,
        }
    }

    /// Parameters of a plain shortest path (no inflation, no clearance cost).
    pub(crate) fn shortest() -> PlanParams {
        PlanParams {
            robot_radius: 0.0,
            clearance: 0.0,
            clearance_weight: 0.0,
            unknown: UnknownCells::Blocked,
        }
    }

    #[test]
    fn open_grid_cost_is_the_octile_distance() {
        let g = grid(&[
            "..........",
            "..........",
            "..........",
            "..........",
            "..........",
        ]);
        let m = CostMap::new(&g, &shortest()).unwrap();
        let p = Planner::new().plan(&m, (0.5, 0.5), (9.5, 3.5)).unwrap();
        let expect = 6.0 + 3.0 * std::f64::consts::SQRT_2;
        assert!((p.cost - expect).abs() < 1e-12, "{}", p.cost);
        assert_eq!(p.cells.first(), Some(&(0, 0)));
        assert_eq!(p.cells.last(), Some(&(9, 3)));
    }

    #[test]
    fn wall_with_a_gap_gives_the_hand_computed_cost() {
        // Start bottom-left, goal bottom-right, a wall at column 4 open only at the top row.
        let g = grid(&[
            ".........",
            "....#....",
            "....#....",
            "....#....",
            "....#....",
        ]);
        let m = CostMap::new(&g, &shortest()).unwrap();
        let p = Planner::new().plan(&m, (0.5, 0.5), (8.5, 0.5)).unwrap();
        // (0,0) -> (3,3) diagonal: 3 sqrt2; (3,3)->(3,4) up: 1 (no corner cut past (4,3));
        // (3,4)->(4,4)->(5,4): 2; (5,4)->(5,3) down 1; (5,3)->(8,0): 3 sqrt2.
        let expect = 6.0 * std::f64::consts::SQRT_2 + 4.0;
        assert!((p.cost - expect).abs() < 1e-12, "{} vs {expect}", p.cost);
    }

    #[test]
    fn enclosed_goal_is_refused_with_the_reason() {
        let g = grid(&[".......", "..###..", "..#.#..", "..###..", "......."]);
        let m = CostMap::new(&g, &shortest()).unwrap();
        let e = Planner::new().plan(&m, (0.5, 0.5), (3.5, 2.5)).unwrap_err();
        assert!(matches!(e, PlanError::Unreachable { .. }), "{e}");
        assert!(e.to_string().contains("enclosed"), "{e}");
        let e = Planner::new().plan(&m, (0.5, 0.5), (2.5, 2.5)).unwrap_err();
        assert!(e.to_string().contains("inside an inflated obstacle"), "{e}");
        let e = Planner::new()
            .plan(&m, (0.5, 0.5), (30.0, 2.5))
            .unwrap_err();
        assert!(e.to_string().contains("outside"), "{e}");
    }

    #[test]
    fn inflation_and_unknown_policy() {
        let g = grid(&[
            ".........",
            ".........",
            "....#....",
            ".........",
            ".........",
        ]);
        let mut p = shortest();
        p.robot_radius = 1.5;
        let m = CostMap::new(&g, &p).unwrap();
        assert!(m.blocked(4, 1) && m.blocked(3, 3) && !m.blocked(2, 2) && !m.blocked(4, 0));
        // Exact Euclidean distances.
        assert!((m.distance()[0] - (16.0f64 + 4.0).sqrt()).abs() < 1e-12);
        let u = grid(&["....?....", "....?....", "....?...."]);
        let blocked = CostMap::new(&u, &shortest()).unwrap();
        assert!(
            Planner::new()
                .plan(&blocked, (0.5, 1.5), (8.5, 1.5))
                .is_err()
        );
        let mut costly = shortest();
        costly.unknown = UnknownCells::Costly(2.0);
        let m = CostMap::new(&u, &costly).unwrap();
        let path = Planner::new().plan(&m, (0.5, 1.5), (8.5, 1.5)).unwrap();
        assert!((path.cost - (7.0 + 3.0)).abs() < 1e-12, "{}", path.cost);
    }

    /// Dijkstra over the same graph, for comparison.
    fn dijkstra(m: &CostMap, s: (usize, usize), t: (usize, usize)) -> f64 {
        let (w, h) = (m.width, m.height);
        let mut dist = vec![f64::INFINITY; w * h];
        let mut done = vec![false; w * h];
        dist[s.1 * w + s.0] = 0.0;
        while let Some(c) = (0..w * h)
            .filter(|&c| !done[c] && dist[c].is_finite())
            .min_by(|&a, &b| dist[a].total_cmp(&dist[b]))
        {
            done[c] = true;
            let (ci, cj) = ((c % w) as isize, (c / w) as isize);
            for di in -1..=1isize {
                for dj in -1..=1isize {
                    let (ni, nj) = (ci + di, cj + dj);
                    if (di, dj) == (0, 0)
                        || ni < 0
                        || nj < 0
                        || ni >= w as isize
                        || nj >= h as isize
                    {
                        continue;
                    }
                    let nc = nj as usize * w + ni as usize;
                    if m.cost()[nc].is_infinite() {
                        continue;
                    }
                    if di != 0
                        && dj != 0
                        && (m.cost()[cj as usize * w + ni as usize].is_infinite()
                            || m.cost()[nj as usize * w + ci as usize].is_infinite())
                    {
                        continue;
                    }
                    let step = if di != 0 && dj != 0 {
                        std::f64::consts::SQRT_2
                    } else {
                        1.0
                    };
                    let g = dist[c] + step * m.resolution * m.cost()[nc];
                    if g < dist[nc] {
                        dist[nc] = g;
                    }
                }
            }
        }
        dist[t.1 * w + t.0]
    }

    /// A seeded 14 x 11 grid of 0.5 m cells, each occupied with probability `occupied`, and
    /// the planning parameters of the property tests (no inflation, 1 m clearance cost).
    fn random_grid(seed: u64, occupied: f64) -> (Grid2d, PlanParams) {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::SmallRng::seed_from_u64(seed);
        let (w, h) = (14usize, 11usize);
        let cells = (0..w * h)
            .map(|_| {
                if rng.random_bool(occupied) {
                    Occupancy::Occupied
                } else {
                    Occupancy::Free
                }
            })
            .collect();
        let g = Grid2d {
            x0: 0.0,
            y0: 0.0,
            resolution: 0.5,
            width: w,
            height: h,
            cells,
        };
        let p = PlanParams {
            robot_radius: 0.0,
            clearance: 1.0,
            clearance_weight: 1.5,
            unknown: UnknownCells::Blocked,
        };
        (g, p)
    }

    proptest::proptest! {
        #[test]
        fn replanning_after_a_change_is_optimal(
            seed in 0u64..1000,
            changes in proptest::collection::vec((0usize..14, 0usize..11, proptest::bool::ANY), 1..25),
        ) {
            let (g0, p) = random_grid(seed, 0.2);
            let (w, h) = (g0.width, g0.height);
            let mut m = CostMap::new(&g0, &p).unwrap();
            let mut planner = Planner::new();
            let (s, t) = ((0usize, 0usize), (w - 1, h - 1));
            // A first query on the old map fills the planner's nodes.
            let _ = planner.plan(&m, m.center(s.0, s.1), m.center(t.0, t.1));
            let mut g1 = g0.clone();
            for &(i, j, occupied) in &changes {
                if (i, j) != s && (i, j) != t {
                    g1.cells[j * w + i] = if occupied { Occupancy::Occupied } else { Occupancy::Free };
                }
            }
            m.update(&g1).unwrap();
            let (a, b) = (m.center(s.0, s.1), m.center(t.0, t.1));
            let again = planner.plan(&m, a, b);
            let fresh = Planner::new().plan(&CostMap::new(&g1, &p).unwrap(), a, b);
            proptest::prop_assert_eq!(&again, &fresh);
            match again {
                Ok(path) => {
                    let reference = dijkstra(&m, s, t);
                    proptest::prop_assert!((path.cost - reference).abs() < 1e-9,
                        "replanned {} vs Dijkstra {}", path.cost, reference);
                }
                Err(PlanError::Unreachable { .. }) => proptest::prop_assert!(dijkstra(&m, s, t).is_infinite()),
                Err(PlanError::InObstacle { .. }) => proptest::prop_assert!(m.blocked(s.0, s.1) || m.blocked(t.0, t.1)),
                Err(e) => proptest::prop_assert!(false, "{}", e),
            }
            // Back to the old map, then two changes without a query between.
            m.update(&g0).unwrap();
            let back = planner.plan(&m, a, b);
            proptest::prop_assert_eq!(&back, &Planner::new().plan(&CostMap::new(&g0, &p).unwrap(), a, b));
            m.update(&g1).unwrap();
            m.update(&g0).unwrap();
            m.update(&g1).unwrap();
            proptest::prop_assert_eq!(&planner.plan(&m, a, b), &fresh);
        }
    }

    proptest::proptest! {
        #[test]
        fn a_star_cost_equals_dijkstra(seed in 0u64..1000) {
            let (g, p) = random_grid(seed, 0.25);
            let (w, h) = (g.width, g.height);
            let m = CostMap::new(&g, &p).unwrap();
            let free: Vec<usize> = (0..w * h).filter(|&c| !m.cost()[c].is_infinite()).collect();
            proptest::prop_assume!(free.len() >= 2);
            let (a, b) = (free[0], free[free.len() - 1]);
            let (s, t) = ((a % w, a / w), (b % w, b / w));
            let reference = dijkstra(&m, s, t);
            let result = Planner::new().plan(&m, m.center(s.0, s.1), m.center(t.0, t.1));
            match result {
                Ok(path) => proptest::prop_assert!((path.cost - reference).abs() < 1e-9,
                    "A* {} vs Dijkstra {}", path.cost, reference),
                Err(PlanError::Unreachable { .. }) => proptest::prop_assert!(reference.is_infinite()),
                Err(e) => proptest::prop_assert!(false, "{}", e),
            }
        }
    }
}
