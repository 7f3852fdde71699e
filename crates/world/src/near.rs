//! The near field of the ray mode, judged voxel by voxel with the same result as walking every
//! ray.
//!
//! Near the sensor tens to hundreds of rays cross each voxel, and walking all of them is most
//! of a frame's work. Here the rays are binned by direction in the image of a virtual pinhole
//! camera at the sensor origin (the depth camera itself for a depth image). In the camera's
//! depth `z` (voxel units), the voxels lying wholly in a slab `z_a <= z <= z_s` are judged
//! one by one: a voxel is free when some ray's walk passes through it before its last voxel,
//! found by testing the rays of the bins its projection covers against the voxel's box (the
//! ray through its centre almost always answers at once). Each ray is still walked from the
//! origin until it is past `z_a + MARGIN` and from `z_s - MARGIN` to its end; the voxels it
//! visits in between lie wholly in the slab (a voxel's depth extent is at most its diagonal,
//! less than `MARGIN`), where the voxel pass finds them.
//!
//! The result is exactly the set of the walks because (1) a box test is only trusted when the
//! segment's parameter interval in the box is wider than [`DELTA`] and its ends are
//! [`DELTA`] away from the segment's: floating-point crossing parameters err by ~1e-15, so the
//! walk is in that box there; undecided cases walk the ray; (2) the walk restarted at
//! `z_s - MARGIN` starts at a point away from every face and computes each crossing
//! parameter from the key alone ([`Dda`]), bit for bit as the walk from the origin.

use std::ops::ControlFlow;
use std::sync::atomic::AtomicU64;

use rayon::prelude::*;

use crate::insert::{Dda, Ray, ScratchGrid, get_bit, mark_walk, set_bit, walk_voxels};

/// Depth (voxel units) before which every ray is walked.
const Z_A: f64 = 2.0;
/// Depth margin of the walked ends: more than a voxel's depth extent (at most `sqrt(3)`).
const MARGIN: f64 = 1.75;
/// Ray-parameter margin of a trusted box test.
const DELTA: f64 = 1e-9;
/// Cost of judging one voxel of the slab, in ray steps (the cost model choosing `z_s`).
const VOXEL_COST: f64 = 6.0;
/// Rays steeper than this cosine to the virtual camera's axis are walked whole.
const MIN_COS: f64 = 0.7;

/// A virtual pinhole camera at the sensor origin whose image bins the rays by direction.
#[derive(Clone, Copy, Debug)]
pub(crate) struct View {
    /// Rows: the camera's x, y and z axes in the world frame.
    pub axes: [[f64; 3]; 3],
    /// Bins per unit of `x / z`.
    pub fu: f64,
    /// Bins per unit of `y / z`.
    pub fv: f64,
    /// `x / z` of the left edge of bin column 0.
    pub x0: f64,
    /// `y / z` of the top edge of bin row 0.
    pub y0: f64,
    /// Bin columns.
    pub w: usize,
    /// Bin rows.
    pub h: usize,
}

/// A binned ray: direction (end - origin, voxel units), its inverse, the depth of its end in
/// the view and its index.
#[derive(Clone, Copy, Debug, Default)]
struct Packed {
    d: [f64; 3],
    inv: [f64; 3],
    zr: f64,
    ray: u32,
}

/// The slab of one frame.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Slab {
    view: View,
    z_s: f64,
}

/// Workspace of the near field, reused across frames.
#[derive(Debug, Default)]
pub(crate) struct NearScratch {
    /// Per ray: the depth of its end in the view, `NaN` when it is walked whole.
    pub(crate) zr: Vec<f64>,
    bin: Vec<u32>,
    start: Vec<u32>,
    packed: Vec<Packed>,
    mip: Vec<f32>,
    levels: Vec<(usize, usize, usize)>,
    saved: Vec<[f64; 3]>,
}

#[inline(always)]
fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Axes of a view looking along `z` (unit).
fn axes_along(z: [f64; 3]) -> [[f64; 3]; 3] {
    let a = if z[0].abs() < 0.6 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    // x = normalise(a - (a.z) z), y = z x x.
    let p = dot(&a, &z);
    let mut x = [a[0] - p * z[0], a[1] - p * z[1], a[2] - p * z[2]];
    let n = dot(&x, &x).sqrt();
    x = x.map(|c| c / n);
    let y = [
        z[1] * x[2] - z[2] * x[1],
        z[2] * x[0] - z[0] * x[2],
        z[0] * x[1] - z[1] * x[0],
    ];
    [x, y, z]
}

impl NearScratch {
    /// Reserves the buffers for frames of up to `rays` rays whose ends lie at most `depth`
    /// voxels from the sensor.
    pub(crate) fn reserve(&mut self, rays: usize, depth: usize) {
        let bins = 2 * rays + 1024;
        let more = |len: usize, want: usize| want.saturating_sub(len);
        self.zr.reserve(more(self.zr.len(), rays));
        self.bin.reserve(more(self.bin.len(), rays));
        self.packed.reserve(more(self.packed.len(), rays));
        self.start.reserve(more(self.start.len(), bins + 1));
        self.mip.reserve(more(self.mip.len(), 2 * bins + 64));
        self.levels.reserve(more(self.levels.len(), 64));
        self.saved.reserve(more(self.saved.len(), depth + 2));
    }

    /// Bins the rays of a frame and chooses the slab; `None` (every ray walked whole) when
    /// the near field would not pay. `view` is the depth camera's, or `None` to derive one
    /// from the rays' mean direction.
    pub(crate) fn plan(&mut self, o: [f64; 3], rays: &[Ray], view: Option<View>) -> Option<Slab> {
        self.zr.clear();
        self.zr.resize(rays.len(), f64::NAN);
        let view = match view {
            Some(v) => v,
            None => derive_view(o, rays)?,
        };
        let [ax, ay, az] = view.axes;
        let n_bins = view.w.checked_mul(view.h)?;
        if n_bins == 0 || n_bins > (1 << 24) {
            return None;
        }
        // Bin and cost model: per depth bucket, the steps the slab would save.
        self.bin.clear();
        self.bin.resize(rays.len(), u32::MAX);
        let mut zmax = 0.0f64;
        let z_first = Z_A + 2.0 * MARGIN + 1.0;
        for (i, r) in rays.iter().enumerate() {
            let d = [r.end[0] - o[0], r.end[1] - o[1], r.end[2] - o[2]];
            let zr = dot(&d, &az);
            let len = dot(&d, &d).sqrt();
            if !(zr > z_first && zr >= MIN_COS * len) {
                continue;
            }
            let u = ((dot(&d, &ax) / zr - view.x0) * view.fu).floor();
            let v = ((dot(&d, &ay) / zr - view.y0) * view.fv).floor();
            if !(u >= 0.0 && v >= 0.0 && u < view.w as f64 && v < view.h as f64) {
                continue;
            }
            self.zr[i] = zr;
            self.bin[i] = (v as usize * view.w + u as usize) as u32;
            zmax = zmax.max(zr);
        }
        let buckets = (zmax.ceil() as usize + 2).min(1 << 14);
        self.saved.clear();
        self.saved.resize(buckets, [0.0; 3]);
        let mut total = 0.0;
        for (r, &zr) in rays.iter().zip(&self.zr) {
            let steps: f64 = (0..3).map(|a| (r.end[a] - o[a]).abs()).sum();
            total += steps;
            if zr.is_nan() {
                continue;
            }
            let b = (zr.floor() as usize).min(buckets - 1);
            // Saved if the slab reaches past the ray's end, per unit of slab depth otherwise.
            self.saved[b][0] += steps * (1.0 - (Z_A + MARGIN) / zr);
            self.saved[b][1] += steps / zr;
            self.saved[b][2] += 1.0;
        }
        // The slab ends before the nearest surfaces (all but 1 % of the rays end beyond it):
        // voxels at surfaces need many box tests to be judged, walking is cheaper there.
        let binned: f64 = self.saved.iter().map(|s| s[2]).sum();
        let mut seen = 0.0;
        let mut z_cap = 0.0;
        for (b, s) in self.saved.iter().enumerate() {
            seen += s[2];
            if seen > 0.01 * binned {
                z_cap = b as f64;
                break;
            }
        }
        // Slab end z_s minimising voxels judged + steps walked.
        let area = view.w as f64 / view.fu * (view.h as f64 / view.fv);
        let mut suffix: f64 = self.saved.iter().map(|s| s[1]).sum();
        let mut prefix = 0.0;
        let mut best = (total, None);
        for (b, s) in self.saved.iter().enumerate() {
            // z_s - MARGIN = b: rays ending below b are saved whole.
            let zm = b as f64;
            if zm > Z_A + MARGIN + 1.0 && zm + MARGIN <= z_cap {
                let z_s = zm + MARGIN;
                let saved = prefix + (zm - Z_A - MARGIN) * suffix;
                let cost = VOXEL_COST * area * (z_s.powi(3) - Z_A.powi(3)) / 3.0 + (total - saved);
                if cost < best.0 {
                    best = (cost, Some(z_s));
                }
            }
            prefix += s[0];
            suffix -= s[1];
        }
        let z_s = best.1?;
        // Bins: offsets and the binned rays in bin order.
        self.start.clear();
        self.start.resize(n_bins + 1, 0);
        for &b in &self.bin {
            if b != u32::MAX {
                self.start[b as usize + 1] += 1;
            }
        }
        for i in 0..n_bins {
            self.start[i + 1] += self.start[i];
        }
        let binned = self.start[n_bins] as usize;
        self.packed.clear();
        self.packed.resize(binned, Packed::default());
        // Fill with a moving cursor per bin (start[b] advanced, then restored).
        for (i, r) in rays.iter().enumerate() {
            let b = self.bin[i];
            if b == u32::MAX {
                continue;
            }
            let slot = &mut self.start[b as usize];
            let d = [r.end[0] - o[0], r.end[1] - o[1], r.end[2] - o[2]];
            self.packed[*slot as usize] = Packed {
                d,
                inv: d.map(|c| 1.0 / c),
                zr: self.zr[i],
                ray: i as u32,
            };
            *slot += 1;
        }
        for i in (1..=n_bins).rev() {
            self.start[i] = self.start[i - 1];
        }
        self.start[0] = 0;
        // Max-depth pyramid of the bins (level 0: per bin).
        self.mip.clear();
        self.levels.clear();
        self.mip.resize(n_bins, -1.0);
        for p in &self.packed {
            let b = self.bin[p.ray as usize] as usize;
            self.mip[b] = self.mip[b].max(p.zr as f32 + 0.01);
        }
        let (mut w, mut h, mut off) = (view.w, view.h, 0);
        self.levels.push((off, w, h));
        while w > 1 || h > 1 {
            let (w2, h2) = (w.div_ceil(2), h.div_ceil(2));
            let off2 = self.mip.len();
            for v in 0..h2 {
                for u in 0..w2 {
                    let mut m = -1.0f32;
                    for (du, dv) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let (uu, vv) = (2 * u + du, 2 * v + dv);
                        if uu < w && vv < h {
                            m = m.max(self.mip[off + vv * w + uu]);
                        }
                    }
                    self.mip.push(m);
                }
            }
            (w, h, off) = (w2, h2, off2);
            self.levels.push((off, w, h));
        }
        Some(Slab { view, z_s })
    }

    /// Walks the near-field ends of a binned ray (`zr`: its end's depth in the view): from
    /// the origin to `Z_A + MARGIN` and from `z_s - MARGIN` to the end; the occupied bit of
    /// its end unless it was cut at the maximum range.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn mark_ends(
        o: [f64; 3],
        r: &Ray,
        zr: f64,
        slab: &Slab,
        grid: &ScratchGrid,
        free: &[AtomicU64],
        occ: &[AtomicU64],
    ) {
        mark_walk(&Dda::new(o, r.end), (Z_A + MARGIN) / zr, grid, free);
        let t_r = (slab.z_s - MARGIN) / zr;
        if t_r < 1.0 {
            let d = [r.end[0] - o[0], r.end[1] - o[1], r.end[2] - o[2]];
            let len = dot(&d, &d).sqrt();
            let mut t = t_r;
            let mut walk = None;
            for _ in 0..16 {
                let p = [0, 1, 2].map(|a| o[a] + t * d[a]);
                if p.iter().all(|c| {
                    let f = c - c.floor();
                    f > 1e-6 && f < 1.0 - 1e-6
                }) {
                    walk = Some(Dda::at(o, r.end, p.map(|c| c.floor() as i32)));
                    break;
                }
                // Starting earlier on the ray is always safe.
                t -= 0.01 / len;
            }
            let walk = walk.unwrap_or_else(|| Dda::new(o, r.end));
            mark_walk(&walk, f64::INFINITY, grid, free);
        }
        if !r.clipped {
            set_bit(occ, grid.index(r.end.map(|c| c.floor() as i32)));
        }
    }

    /// Judges the voxels lying wholly in the slab within the key box `lo..=hi`, setting the
    /// free bit of those some binned ray's walk passes through before its last voxel; the
    /// number of voxels judged (neither occupied nor already marked free by a walk).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn judge_slab(
        &self,
        o: [f64; 3],
        rays: &[Ray],
        slab: &Slab,
        grid: &ScratchGrid,
        lo: [i32; 3],
        hi: [i32; 3],
        free: &[AtomicU64],
        occ: &[AtomicU64],
    ) -> usize {
        let view = &slab.view;
        let r = view.axes;
        let h = r.map(|row| 0.5 * (row[0].abs() + row[1].abs() + row[2].abs()));
        let g = [r[0][0], r[1][0], r[2][0]];
        let (xmin, xmax) = (view.x0, view.x0 + view.w as f64 / view.fu);
        let (ymin, ymax) = (view.y0, view.y0 + view.h as f64 / view.fv);
        (lo[2]..=hi[2])
            .into_par_iter()
            .map(|kz| {
                let mut judged = 0;
                for ky in lo[1]..=hi[1] {
                    let rel = [
                        0.5 - o[0],
                        f64::from(ky) + 0.5 - o[1],
                        f64::from(kz) + 0.5 - o[2],
                    ];
                    let b = [dot(&r[0], &rel), dot(&r[1], &rel), dot(&r[2], &rel)];
                    // Linear conditions a + c kx >= 0 on the row (slab, and the box meeting the
                    // bins' cone), solved conservatively; each voxel is then checked exactly.
                    let conds = [
                        (b[2] - h[2] - Z_A, g[2]),
                        (slab.z_s - b[2] - h[2], -g[2]),
                        (
                            b[0] + h[0] - xmin * b[2] + xmin.abs() * h[2],
                            g[0] - xmin * g[2],
                        ),
                        (
                            xmax * b[2] + xmax.abs() * h[2] - b[0] + h[0],
                            xmax * g[2] - g[0],
                        ),
                        (
                            b[1] + h[1] - ymin * b[2] + ymin.abs() * h[2],
                            g[1] - ymin * g[2],
                        ),
                        (
                            ymax * b[2] + ymax.abs() * h[2] - b[1] + h[1],
                            ymax * g[2] - g[1],
                        ),
                    ];
                    let (mut x_lo, mut x_hi) = (f64::from(lo[0]), f64::from(hi[0]));
                    for (a, c) in conds {
                        if c > 1e-12 {
                            x_lo = x_lo.max((-a / c).floor() - 1.0);
                        } else if c < -1e-12 {
                            x_hi = x_hi.min((-a / c).ceil() + 1.0);
                        } else if a < -1e-9 {
                            x_hi = x_lo - 1.0;
                        }
                    }
                    if x_lo > x_hi {
                        continue;
                    }
                    for kx in x_lo as i32..=x_hi as i32 {
                        let x = f64::from(kx);
                        let c = [b[0] + x * g[0], b[1] + x * g[1], b[2] + x * g[2]];
                        if c[2] - h[2] < Z_A || c[2] + h[2] > slab.z_s {
                            continue;
                        }
                        let k = [kx, ky, kz];
                        let i = grid.index(k);
                        if get_bit(occ, i) || get_bit(free, i) {
                            continue;
                        }
                        judged += 1;
                        if self.crossed(o, rays, view, &c, &h, k) {
                            set_bit(free, i);
                        }
                    }
                }
                judged
            })
            .sum()
    }

    /// Whether some binned ray's walk passes through voxel `k` (centre `c` and half extents
    /// `h` in the view's frame) before its last voxel.
    fn crossed(
        &self,
        o: [f64; 3],
        rays: &[Ray],
        view: &View,
        c: &[f64; 3],
        h: &[f64; 3],
        k: [i32; 3],
    ) -> bool {
        let (zlo, zhi) = (c[2] - h[2], c[2] + h[2]);
        let range = |lo: f64, hi: f64, t0: f64, f: f64, n: usize| -> Option<(usize, usize)> {
            let tmin = if lo >= 0.0 { lo / zhi } else { lo / zlo };
            let tmax = if hi >= 0.0 { hi / zlo } else { hi / zhi };
            let a = ((tmin - t0) * f).floor() - 1.0;
            let b = ((tmax - t0) * f).floor() + 1.0;
            let top = n as f64 - 1.0;
            (b >= 0.0 && a <= top).then(|| (a.max(0.0) as usize, b.min(top) as usize))
        };
        let Some((u0, u1)) = range(c[0] - h[0], c[0] + h[0], view.x0, view.fu, view.w) else {
            return false;
        };
        let Some((v0, v1)) = range(c[1] - h[1], c[1] + h[1], view.y0, view.fv, view.h) else {
            return false;
        };
        let test_bin = |u: usize, v: usize| -> bool {
            let b = v * view.w + u;
            let rays_in = &self.packed[self.start[b] as usize..self.start[b + 1] as usize];
            rays_in.iter().any(|p| {
                p.zr >= zlo
                    && match box_test(o, p, k) {
                        Some(x) => x,
                        None => exact(o, &rays[p.ray as usize], k),
                    }
            })
        };
        // The bins around the centre's direction first.
        let clampf = |x: f64, a: usize, b: usize| (x.max(a as f64) as usize).min(b);
        let uc = clampf(((c[0] / c[2] - view.x0) * view.fu).floor(), u0, u1);
        let vc = clampf(((c[1] / c[2] - view.y0) * view.fv).floor(), v0, v1);
        if test_bin(uc, vc) {
            return true;
        }
        for (du, dv) in [
            (-1, 0),
            (1, 0),
            (0, -1),
            (0, 1),
            (-1, -1),
            (1, -1),
            (-1, 1),
            (1, 1),
        ] {
            let (u, v) = (uc as i64 + du, vc as i64 + dv);
            if u >= u0 as i64
                && u <= u1 as i64
                && v >= v0 as i64
                && v <= v1 as i64
                && test_bin(u as usize, v as usize)
            {
                return true;
            }
        }
        // No ray reaching the voxel's depth in the whole range: occluded.
        let zf = zlo as f32;
        let mut level = 0;
        while ((u1 >> level) - (u0 >> level)) > 1 || ((v1 >> level) - (v0 >> level)) > 1 {
            level += 1;
        }
        let (off, w, _) = self.levels[level];
        let mut reach = false;
        for v in (v0 >> level)..=(v1 >> level) {
            for u in (u0 >> level)..=(u1 >> level) {
                reach |= self.mip[off + v * w + u] >= zf;
            }
        }
        if !reach {
            return false;
        }
        for v in v0..=v1 {
            for u in u0..=u1 {
                if self.mip[v * view.w + u] >= zf && test_bin(u, v) {
                    return true;
                }
            }
        }
        false
    }
}

/// The box test of a ray against voxel `k`: `Some(true)` when the walk passes through it
/// before its last voxel, `Some(false)` when it does not, `None` when too close to call.
#[inline]
fn box_test(o: [f64; 3], p: &Packed, k: [i32; 3]) -> Option<bool> {
    let (mut enter, mut exit) = (f64::NEG_INFINITY, f64::INFINITY);
    for a in 0..3 {
        if p.d[a] == 0.0 {
            // The walk never steps on this axis: its key is the origin's.
            if o[a].floor() as i32 != k[a] {
                return Some(false);
            }
            continue;
        }
        let t0 = (f64::from(k[a]) - o[a]) * p.inv[a];
        let t1 = (f64::from(k[a]) + 1.0 - o[a]) * p.inv[a];
        enter = enter.max(t0.min(t1));
        exit = exit.min(t0.max(t1));
    }
    if exit < enter - DELTA || exit < -DELTA || enter > 1.0 + DELTA {
        return Some(false);
    }
    if exit - enter > DELTA && enter.abs() > DELTA && exit.abs() > DELTA {
        if exit < 1.0 - DELTA {
            return Some(true);
        }
        if enter < 1.0 - DELTA && exit > 1.0 + DELTA {
            // The ray ends inside: its last voxel.
            return Some(false);
        }
    }
    None
}

/// Whether the walk of ray `r` visits voxel `k` before its last voxel (the full walk).
fn exact(o: [f64; 3], r: &Ray, k: [i32; 3]) -> bool {
    matches!(
        walk_voxels(o, r.end, |kk, last| if kk == k {
            ControlFlow::Break(!last)
        } else {
            ControlFlow::Continue(())
        }),
        ControlFlow::Break(true)
    )
}

/// A view along the rays' mean direction whose bins hold about one ray each.
fn derive_view(o: [f64; 3], rays: &[Ray]) -> Option<View> {
    let mut m = [0.0; 3];
    for r in rays {
        let d = [r.end[0] - o[0], r.end[1] - o[1], r.end[2] - o[2]];
        let n = dot(&d, &d).sqrt();
        if n > 0.0 {
            for a in 0..3 {
                m[a] += d[a] / n;
            }
        }
    }
    let n = dot(&m, &m).sqrt();
    // (`NaN` refused too.)
    if n.is_nan() || n <= 0.5 * rays.len() as f64 {
        return None;
    }
    let axes = axes_along(m.map(|c| c / n));
    let [ax, ay, az] = axes;
    let (mut x0, mut x1, mut y0, mut y1, mut count) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN, 0);
    for r in rays {
        let d = [r.end[0] - o[0], r.end[1] - o[1], r.end[2] - o[2]];
        let zr = dot(&d, &az);
        if zr >= MIN_COS * dot(&d, &d).sqrt() && zr > 0.0 {
            let (x, y) = (dot(&d, &ax) / zr, dot(&d, &ay) / zr);
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
            count += 1;
        }
    }
    if count < 64 || !(x1 > x0 && y1 > y0) {
        return None;
    }
    let f = (count as f64 / ((x1 - x0) * (y1 - y0))).sqrt();
    let w = ((x1 - x0) * f).floor() as usize + 1;
    let h = ((y1 - y0) * f).floor() as usize + 1;
    Some(View {
        axes,
        fu: f,
        fv: f,
        x0,
        y0,
        w,
        h,
    })
}
