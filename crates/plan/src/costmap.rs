//! The cost map: exact Euclidean distance to the obstacles (Meijster, Roerdink and Hesselink
//! 2000, in integer cell units), the inflated obstacles, the clearance cost and the moves
//! A* may take from each cell; rebuilt incrementally where the grid changed.

use std::sync::atomic::{AtomicU64, Ordering};

use world::{Grid2d, Occupancy};

use crate::{PlanError, PlanParams, UnknownCells};

/// Move `k` of the 8-connected grid: `(di, dj)`; moves 4..8 are diagonal.
pub(crate) const MOVES: [(i32, i32); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (-1, 1),
    (1, -1),
    (-1, -1),
];

/// The per-cell cost factors of a grid for given parameters (`INFINITY` = blocked).
#[derive(Clone, Debug)]
pub struct CostMap {
    /// Grid geometry: lower-left corner x (m).
    pub x0: f64,
    /// Lower-left corner y (m).
    pub y0: f64,
    /// Cell edge (m).
    pub resolution: f64,
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    params: PlanParams,
    /// Cell states as last built from.
    cells: Vec<Occupancy>,
    /// Cost per metre of entering each cell, `>= 1`, `INFINITY` when blocked; every value is
    /// an `f32` widened, so that [`CostMap::cost32`] holds the same numbers in half the memory.
    cost: Vec<f64>,
    /// `cost` as `f32` (exactly): what A* reads, half the cache footprint.
    cost32: Vec<f32>,
    /// Distance of each cell centre to the nearest obstacle cell centre (m).
    distance: Vec<f64>,
    /// The same squared, in cells (exact integers).
    squared: Vec<u64>,
    /// Vertical distance (cells) to the nearest obstacle in the column, row-major like the
    /// cells; `INF` when the column has none.
    column: Vec<u32>,
    /// Bit `k` set when [`MOVES`]`[k]` from the cell is allowed (in the grid, into a free
    /// cell, a diagonal not cutting past a blocked cell).
    moves: Vec<u8>,
    /// Changes whenever the contents change (see [`CostMap::id`]).
    id: u64,
    scratch: Scratch,
}

/// The next [`CostMap::id`].
static NEXT_ID: AtomicU64 = AtomicU64::new(1);

fn next_id() -> u64 {
    NEXT_ID.fetch_add(1, Ordering::Relaxed)
}

/// Buffers of the row pass, reused.
#[derive(Clone, Debug, Default)]
struct Scratch {
    s: Vec<u32>,
    t: Vec<u32>,
    sq: Vec<u64>,
    col: Vec<u32>,
    g2: Vec<u64>,
    envelope: Vec<(i64, i64, f64)>,
    rows: Vec<bool>,
    grew: Vec<bool>,
    spans: Vec<(usize, usize)>,
}

/// What [`CostMap::update`] recomputed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UpdateStats {
    /// Cells whose state changed.
    pub changed_cells: usize,
    /// Columns whose vertical distances were recomputed.
    pub columns: usize,
    /// Rows whose distances and costs were recomputed.
    pub rows: usize,
    /// Whether the whole map was rebuilt (its geometry changed).
    pub rebuilt: bool,
}

impl CostMap {
    /// Builds the cost map of a grid.
    pub fn new(grid: &Grid2d, p: &PlanParams) -> Result<Self, PlanError> {
        validate(p)?;
        let (w, h) = (grid.width, grid.height);
        if grid.cells.len() != w * h {
            return Err(PlanError::InvalidParameter {
                name: "grid cells (must be width x height)",
                value: grid.cells.len() as f64,
            });
        }
        let mut m = Self {
            x0: grid.x0,
            y0: grid.y0,
            resolution: grid.resolution,
            width: w,
            height: h,
            params: *p,
            cells: grid.cells.clone(),
            cost: vec![f64::INFINITY; w * h],
            cost32: vec![f32::INFINITY; w * h],
            distance: vec![f64::INFINITY; w * h],
            squared: vec![0; w * h],
            column: vec![0; w * h],
            moves: vec![0; w * h],
            id: next_id(),
            scratch: Scratch::default(),
        };
        m.all_columns();
        for j in 0..h {
            m.row_pass(j);
        }
        for j in 0..h {
            m.moves_row(j, 0, w);
        }
        Ok(m)
    }

    /// Brings the map up to date with `grid` (the same map, changed), recomputing only what
    /// the change touches: the vertical distances of the columns with a changed cell, the
    /// distances and costs of the rows where those changed (or a cell changed), the moves
    /// next to them. The result equals [`CostMap::new`] on `grid`. A grid of another
    /// geometry is rebuilt in full.
    pub fn update(&mut self, grid: &Grid2d) -> Result<UpdateStats, PlanError> {
        let (w, h) = (self.width, self.height);
        if grid.width != w
            || grid.height != h
            || grid.x0 != self.x0
            || grid.y0 != self.y0
            || grid.resolution != self.resolution
            || grid.cells.len() != w * h
        {
            *self = Self::new(grid, &self.params)?;
            return Ok(UpdateStats {
                changed_cells: w * h,
                columns: self.width,
                rows: self.height,
                rebuilt: true,
            });
        }
        let mut stats = UpdateStats::default();
        let mut rows = std::mem::take(&mut self.scratch.rows);
        rows.clear();
        rows.resize(h, false);
        let mut cols = Vec::new();
        for (j, row_changed) in rows.iter_mut().enumerate() {
            let (a, b) = (
                &self.cells[j * w..(j + 1) * w],
                &grid.cells[j * w..(j + 1) * w],
            );
            if a == b {
                continue;
            }
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                if x != y {
                    stats.changed_cells += 1;
                    *row_changed = true;
                    cols.push(i);
                }
            }
        }
        if stats.changed_cells == 0 {
            self.scratch.rows = rows;
            return Ok(stats);
        }
        self.cells.copy_from_slice(&grid.cells);
        self.id = next_id();
        cols.sort_unstable();
        cols.dedup();
        stats.columns = cols.len();
        let mut old = std::mem::take(&mut self.scratch.col);
        let mut grew = std::mem::take(&mut self.scratch.grew);
        grew.clear();
        grew.resize(h, false);
        // The vertical distances of the changed columns, row by row (contiguous accesses when
        // the columns are), the old values kept row-major to compare.
        let nc = cols.len();
        old.clear();
        for j in 0..h {
            old.extend(cols.iter().map(|&i| self.column[j * w + i]));
        }
        self.column_passes(&cols);
        for (j, o) in old.chunks_exact(nc).enumerate() {
            for (&i, &o) in cols.iter().zip(o) {
                let new = self.column[j * w + i];
                if o != new {
                    rows[j] = true;
                    grew[j] |= new > o;
                }
            }
        }
        self.scratch.col = old;
        // Per row, the columns whose cost may have changed (`lo..hi`, empty when lo >= hi).
        let mut spans = std::mem::take(&mut self.scratch.spans);
        spans.clear();
        spans.resize(h, (w, 0));
        for (j, &changed) in rows.iter().enumerate() {
            if changed {
                spans[j] = if grew[j] {
                    self.row_pass(j);
                    (0, w)
                } else {
                    self.row_added(j, &cols)
                };
                stats.rows += 1;
            }
        }
        self.scratch.grew = grew;
        // Moves depend on the costs of the cell and its eight neighbours.
        for j in 0..h {
            let (mut lo, mut hi) = spans[j];
            for n in [j.wrapping_sub(1), j + 1] {
                if let Some(&(a, b)) = spans.get(n) {
                    (lo, hi) = (lo.min(a), hi.max(b));
                }
            }
            if lo < hi {
                self.moves_row(j, lo.saturating_sub(1), (hi + 1).min(w));
            }
        }
        self.scratch.spans = spans;
        self.scratch.rows = rows;
        Ok(stats)
    }

    fn obstacle(&self, s: Occupancy) -> bool {
        s == Occupancy::Occupied
            || (s == Occupancy::Unknown && self.params.unknown == UnknownCells::Blocked)
    }

    /// `INF` of the integer distances: more than any distance in the grid.
    fn inf(&self) -> u32 {
        (self.width + self.height) as u32
    }

    /// Vertical distances of the columns `cols` (two scans, row by row).
    fn column_passes(&mut self, cols: &[usize]) {
        let (w, h, inf) = (self.width, self.height, self.inf());
        for j in 0..h {
            for &i in cols {
                let c = j * w + i;
                self.column[c] = if self.obstacle(self.cells[c]) {
                    0
                } else if j == 0 {
                    inf
                } else {
                    (self.column[c - w] + 1).min(inf)
                };
            }
        }
        for j in (0..h.saturating_sub(1)).rev() {
            for &i in cols {
                let c = j * w + i;
                let below = self.column[c + w] + 1;
                if below < self.column[c] {
                    self.column[c] = below;
                }
            }
        }
    }

    /// Vertical distances of every column, row by row (contiguous, vectorisable).
    fn all_columns(&mut self) {
        let (w, h, inf) = (self.width, self.height, self.inf());
        let blocked_unknown = self.params.unknown == UnknownCells::Blocked;
        for j in 0..h {
            let (done, rest) = self.column.split_at_mut(j * w);
            let row = &mut rest[..w];
            let cells = &self.cells[j * w..(j + 1) * w];
            let prev = (j > 0).then(|| &done[(j - 1) * w..]);
            for i in 0..w {
                let s = cells[i];
                let obstacle =
                    s == Occupancy::Occupied || (s == Occupancy::Unknown && blocked_unknown);
                row[i] = if obstacle {
                    0
                } else {
                    prev.map_or(inf, |p| (p[i] + 1).min(inf))
                };
            }
        }
        for j in (0..h.saturating_sub(1)).rev() {
            let (head, tail) = self.column.split_at_mut((j + 1) * w);
            let row = &mut head[j * w..];
            for (d, b) in row.iter_mut().zip(&tail[..w]) {
                *d = (*d).min(b + 1);
            }
        }
    }

    /// Squared distances of row `j` from the column distances (lower envelope of
    /// parabolas), then the metric distance and the cost of each cell of the row.
    fn row_pass(&mut self, j: usize) {
        let w = self.width;
        let Scratch { s, t, sq, g2, .. } = &mut self.scratch;
        s.resize(w, 0);
        t.resize(w, 0);
        sq.resize(w, 0);
        g2.clear();
        g2.extend(
            self.column[j * w..(j + 1) * w]
                .iter()
                .map(|&g| u64::from(g) * u64::from(g)),
        );
        let f = |x: u64, i: usize| {
            let d = x.abs_diff(i as u64);
            d * d + g2[i]
        };
        // Meijster's separator: the first x at which parabola u is below parabola i (< u).
        let sep = |i: usize, u: usize| {
            let (gi, gu) = (g2[i] as i64, g2[u] as i64);
            let (i, u) = (i as i64, u as i64);
            (u * u - i * i + gu - gi).div_euclid(2 * (u - i))
        };
        let mut q: isize = 0;
        s[0] = 0;
        t[0] = 0;
        for u in 1..w {
            while q >= 0
                && f(u64::from(t[q as usize]), s[q as usize] as usize)
                    > f(u64::from(t[q as usize]), u)
            {
                q -= 1;
            }
            if q < 0 {
                q = 0;
                s[0] = u as u32;
            } else {
                let x = 1 + sep(s[q as usize] as usize, u);
                if x < w as i64 {
                    q += 1;
                    s[q as usize] = u as u32;
                    t[q as usize] = x as u32;
                }
            }
        }
        for u in (0..w).rev() {
            sq[u] = f(u as u64, s[q as usize] as usize);
            if u as u32 == t[q as usize] {
                q -= 1;
            }
        }
        for (i, &sqi) in sq.iter().enumerate().take(w) {
            self.squared[j * w + i] = sqi;
        }
        for i in 0..w {
            self.finish(j * w + i);
        }
    }

    /// The distance and cost of cell `c` from its squared distance and state.
    fn finish(&mut self, c: usize) {
        let inf = u64::from(self.inf());
        let sqi = self.squared[c];
        let p = &self.params;
        let dist = if sqi >= inf * inf {
            f64::INFINITY
        } else {
            (sqi as f64).sqrt() * self.resolution
        };
        self.distance[c] = dist;
        let s = self.cells[c];
        let obstacle = s == Occupancy::Occupied
            || (s == Occupancy::Unknown && p.unknown == UnknownCells::Blocked);
        let cost = if obstacle || dist < p.robot_radius {
            f64::INFINITY
        } else {
            let near = if p.clearance > 0.0 {
                (1.0 - (dist - p.robot_radius) / p.clearance).max(0.0)
            } else {
                0.0
            };
            let unknown = match (s, p.unknown) {
                (Occupancy::Unknown, UnknownCells::Costly(k)) => k,
                _ => 0.0,
            };
            1.0 + p.clearance_weight * near + unknown
        };
        let cost = cost as f32;
        self.cost32[c] = cost;
        self.cost[c] = f64::from(cost);
    }

    /// Row `j` after obstacles were only added in the columns `cols` (sorted; no column
    /// distance of the row grew): each squared distance is the smaller of the old one and the
    /// lower envelope of the parabolas of those columns alone, which is exact because the
    /// other columns' parabolas are unchanged. Cells whose distance dropped, and the cells of
    /// `cols` (their state may have changed), get their distance and cost recomputed; returns
    /// the span of columns recomputed (`lo..hi`, empty when none).
    fn row_added(&mut self, j: usize, cols: &[usize]) -> (usize, usize) {
        let w = self.width;
        let inf = self.inf();
        let mut env = std::mem::take(&mut self.scratch.envelope);
        env.clear();
        // Lower envelope (Felzenszwalb and Huttenlocher): parabola `env[k]` (apex column,
        // squared height, first x) is the lowest from its x on; where two are equal at an
        // integer either gives the same value.
        for &u in cols {
            let g = self.column[j * w + u];
            if g >= inf {
                continue;
            }
            let (hu, uu) = (i64::from(g) * i64::from(g), u as i64);
            loop {
                let Some(&(vv, hv, from)) = env.last() else {
                    env.push((uu, hu, f64::NEG_INFINITY));
                    break;
                };
                let x = ((hu + uu * uu) - (hv + vv * vv)) as f64 / (2 * (uu - vv)) as f64;
                if x <= from {
                    env.pop();
                } else {
                    env.push((uu, hu, x));
                    break;
                }
            }
        }
        let mut k = 0;
        let mut span = (w, 0);
        let mut next = cols.iter().peekable();
        for x in 0..w {
            let c = j * w + x;
            let in_cols = next.peek() == Some(&&x);
            if in_cols {
                next.next();
            }
            let lower = if env.is_empty() {
                false
            } else {
                while k + 1 < env.len() && env[k + 1].2 <= x as f64 {
                    k += 1;
                }
                let (v, hv, _) = env[k];
                let d = (x as i64 - v).unsigned_abs();
                let e = d * d + hv as u64;
                let lower = e < self.squared[c];
                if lower {
                    self.squared[c] = e;
                }
                lower
            };
            if lower || in_cols {
                self.finish(c);
                span = (span.0.min(x), x + 1);
            }
        }
        self.scratch.envelope = env;
        span
    }

    /// The allowed moves of the cells `lo..hi` of row `j`.
    fn moves_row(&mut self, j: usize, lo: usize, hi: usize) {
        let (w, h) = (self.width, self.height);
        let row = |j: usize| &self.cost[j * w..(j + 1) * w];
        let here = row(j);
        let below = (j > 0).then(|| row(j - 1));
        let above = (j + 1 < h).then(|| row(j + 1));
        let free = |r: Option<&[f64]>, i: usize| r.is_some_and(|r| r[i].is_finite());
        let out = &mut self.moves[j * w..(j + 1) * w];
        for i in lo..hi {
            if !here[i].is_finite() {
                out[i] = 0;
                continue;
            }
            let l = i > 0 && here[i - 1].is_finite();
            let r = i + 1 < w && here[i + 1].is_finite();
            let u = free(above, i);
            let d = free(below, i);
            let ur = r && u && free(above, i + 1);
            let ul = l && u && free(above, i.wrapping_sub(1));
            let dr = r && d && free(below, i + 1);
            let dl = l && d && free(below, i.wrapping_sub(1));
            // Bits in the order of MOVES.
            out[i] = u8::from(r)
                | u8::from(l) << 1
                | u8::from(u) << 2
                | u8::from(d) << 3
                | u8::from(ur) << 4
                | u8::from(ul) << 5
                | u8::from(dr) << 6
                | u8::from(dl) << 7;
        }
    }

    /// The cell containing `(x, y)`, if inside.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let i = ((x - self.x0) / self.resolution).floor();
        let j = ((y - self.y0) / self.resolution).floor();
        (i >= 0.0 && j >= 0.0 && (i as usize) < self.width && (j as usize) < self.height)
            .then_some((i as usize, j as usize))
    }

    /// The centre of a cell (m).
    pub fn center(&self, i: usize, j: usize) -> (f64, f64) {
        (
            self.x0 + (i as f64 + 0.5) * self.resolution,
            self.y0 + (j as f64 + 0.5) * self.resolution,
        )
    }

    /// Whether a cell is blocked (in an inflated obstacle).
    pub fn blocked(&self, i: usize, j: usize) -> bool {
        self.cost[j * self.width + i].is_infinite()
    }

    /// A lower bound of the distance from `(x, y)` to the nearest obstacle cell (m): the
    /// distance between the two cell centres, minus the point's offset from its cell centre,
    /// minus half a cell diagonal; `None` outside the map, infinite without obstacles.
    pub fn clearance_at(&self, x: f64, y: f64) -> Option<f64> {
        let (i, j) = self.cell_of(x, y)?;
        let (cx, cy) = self.center(i, j);
        Some(
            self.distance[j * self.width + i]
                - (x - cx).hypot(y - cy)
                - self.resolution * std::f64::consts::FRAC_1_SQRT_2,
        )
    }

    /// The robot radius the obstacles are inflated by (m).
    pub fn robot_radius(&self) -> f64 {
        self.params.robot_radius
    }

    /// An upper bound of every finite cost factor: `1 + clearance_weight + unknown cost`.
    pub fn max_cost_factor(&self) -> f64 {
        let unknown = match self.params.unknown {
            UnknownCells::Costly(k) => k,
            UnknownCells::Blocked => 0.0,
        };
        1.0 + self.params.clearance_weight + unknown
    }

    /// An identifier of the map's contents, unique in the process: a new one for each
    /// [`CostMap::new`] and for each [`CostMap::update`] that changes something, kept by a
    /// clone (which has the same contents). The planner copies the costs and moves it reads
    /// into its own cache-friendly nodes only when this changes.
    pub fn id(&self) -> u64 {
        self.id
    }

    /// The parameters the map was built with.
    pub fn params(&self) -> &PlanParams {
        &self.params
    }

    /// Cost per metre of entering each cell (row-major from the lowest y), `>= 1`,
    /// `INFINITY` when blocked.
    pub fn cost(&self) -> &[f64] {
        &self.cost
    }

    /// [`CostMap::cost`] as `f32` (the same values: every cost is rounded to `f32`).
    pub fn cost32(&self) -> &[f32] {
        &self.cost32
    }

    /// Distance of each cell centre to the nearest obstacle cell centre (m), exact
    /// (Euclidean); `INFINITY` on a grid without obstacles.
    pub fn distance(&self) -> &[f64] {
        &self.distance
    }

    /// The allowed-move bits of each cell (bit `k`: [`MOVES`]`[k]`).
    pub(crate) fn moves(&self) -> &[u8] {
        &self.moves
    }
}

fn validate(p: &PlanParams) -> Result<(), PlanError> {
    for (name, value) in [
        ("robot_radius", p.robot_radius),
        ("clearance", p.clearance),
        ("clearance_weight", p.clearance_weight),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            return Err(PlanError::InvalidParameter { name, value });
        }
    }
    if let UnknownCells::Costly(c) = p.unknown
        && !(c.is_finite() && c >= 0.0)
    {
        return Err(PlanError::InvalidParameter {
            name: "unknown cost",
            value: c,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn random_grid(w: usize, h: usize, bits: &[u8]) -> Grid2d {
        let cells = (0..w * h)
            .map(|c| match bits[c % bits.len()] % 7 {
                0 => Occupancy::Occupied,
                1 => Occupancy::Unknown,
                _ => Occupancy::Free,
            })
            .collect();
        Grid2d {
            x0: -1.0,
            y0: 2.0,
            resolution: 0.1,
            width: w,
            height: h,
            cells,
        }
    }

    fn same(a: &CostMap, b: &CostMap) -> Result<(), TestCaseError> {
        prop_assert_eq!(&a.cells, &b.cells);
        for (x, y) in a.distance.iter().zip(&b.distance) {
            prop_assert_eq!(x.to_bits(), y.to_bits());
        }
        for (x, y) in a.cost.iter().zip(&b.cost) {
            prop_assert_eq!(x.to_bits(), y.to_bits());
        }
        for (x, y) in a.cost32.iter().zip(&a.cost) {
            prop_assert_eq!(f64::from(*x).to_bits(), y.to_bits());
        }
        prop_assert_eq!(&a.moves, &b.moves);
        prop_assert_eq!(&a.squared, &b.squared);
        Ok(())
    }

    proptest! {
        #[test]
        fn distance_is_the_brute_force_euclidean_distance(
            w in 1usize..30, h in 1usize..30, bits in proptest::collection::vec(0u8..40, 1..50),
        ) {
            let g = random_grid(w, h, &bits);
            let m = CostMap::new(&g, &PlanParams::default()).unwrap();
            for j in 0..h {
                for i in 0..w {
                    let mut best = f64::INFINITY;
                    for q in 0..h {
                        for p in 0..w {
                            if g.get(p, q) != Occupancy::Free {
                                let d = (p as f64 - i as f64).hypot(q as f64 - j as f64);
                                best = best.min(d * 0.1);
                            }
                        }
                    }
                    let d = m.distance()[j * w + i];
                    prop_assert!((d - best).abs() < 1e-12 || (d.is_infinite() && best.is_infinite()),
                        "({}, {}): {} vs {}", i, j, d, best);
                }
            }
        }

        #[test]
        fn update_equals_a_rebuild(
            w in 1usize..40, h in 1usize..40,
            bits in proptest::collection::vec(0u8..40, 1..60),
            changes in proptest::collection::vec((0usize..40, 0usize..40, 0u8..3), 0..30),
            costly in proptest::bool::ANY,
        ) {
            let mut p = PlanParams { robot_radius: 0.25, ..PlanParams::default() };
            if costly {
                p.unknown = UnknownCells::Costly(1.5);
            }
            let g0 = random_grid(w, h, &bits);
            let mut m = CostMap::new(&g0, &p).unwrap();
            let mut g1 = g0.clone();
            for &(i, j, s) in &changes {
                if i < w && j < h {
                    g1.cells[j * w + i] = [Occupancy::Free, Occupancy::Occupied, Occupancy::Unknown][s as usize];
                }
            }
            let stats = m.update(&g1).unwrap();
            prop_assert!(!stats.rebuilt);
            same(&m, &CostMap::new(&g1, &p).unwrap())?;
            // And back.
            m.update(&g0).unwrap();
            same(&m, &CostMap::new(&g0, &p).unwrap())?;
        }
    }

    #[test]
    fn a_change_far_from_other_obstacles_recomputes_only_near_rows() {
        let (w, h) = (200, 200);
        let mut g = Grid2d {
            x0: 0.0,
            y0: 0.0,
            resolution: 0.025,
            width: w,
            height: h,
            cells: vec![Occupancy::Free; w * h],
        };
        for i in 0..w {
            for j in [0, 1, 100, h - 2, h - 1] {
                g.cells[j * w + i] = Occupancy::Occupied;
            }
        }
        let mut m = CostMap::new(&g, &PlanParams::default()).unwrap();
        for j in 140..145 {
            for i in 90..110 {
                g.cells[j * w + i] = Occupancy::Occupied;
            }
        }
        let s = m.update(&g).unwrap();
        assert_eq!((s.changed_cells, s.columns), (100, 20));
        assert!(s.rows < 60, "{s:?}");
    }
}
