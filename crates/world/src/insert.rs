//! Ray insertion: depth images and point clouds, 3-D DDA, per-frame key deduplication.

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicU64, Ordering};

use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;

use crate::WorldError;
use crate::map::{
    BLOCK_BITS, BLOCK_VOXELS, KEY_MAX, KEY_MIN, LogOddsModel, OccupancyMap, VoxelKey,
};
use crate::near::{NearMemo, NearScratch, View};

/// Pinhole intrinsics of a depth camera (pixels; the pixel `(u, v)` has its centre at
/// integer coordinates, as in OpenCV and ROS `camera_info`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PinholeIntrinsics {
    /// Focal length along the image x axis (px).
    pub fx: f64,
    /// Focal length along the image y axis (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
}

impl PinholeIntrinsics {
    /// Checks that the focal lengths are finite and positive and the principal point finite.
    pub fn validate(&self) -> Result<(), WorldError> {
        for (name, value, positive) in [
            ("fx", self.fx, true),
            ("fy", self.fy, true),
            ("cx", self.cx, false),
            ("cy", self.cy, false),
        ] {
            if !value.is_finite() || (positive && value <= 0.0) {
                return Err(WorldError::InvalidParameter { name, value });
            }
        }
        Ok(())
    }
}

/// A depth image: `depth[v * width + u]` is the z coordinate (m) of the point seen by pixel
/// `(u, v)` in the camera's optical frame (x right, y down, z forward), the convention of TUM
/// RGB-D and ROS depth images.
///
/// `0` and `±inf` mean "no reading" (ROS REP 117 uses `+inf` for no return and `-inf` for too
/// close; neither says where a surface is). A `NaN` or a negative depth is a producer error and
/// is refused with the pixel named: a 16-bit PNG cannot contain one, so it can only come from a
/// broken float pipeline, and silently dropping it would hide the fault.
#[derive(Clone, Copy, Debug)]
pub struct DepthImage<'a> {
    width: usize,
    height: usize,
    depth: &'a [f32],
}

impl<'a> DepthImage<'a> {
    /// A depth image view; fails when `depth.len() != width * height`.
    pub fn new(width: usize, height: usize, depth: &'a [f32]) -> Result<Self, WorldError> {
        if width.checked_mul(height) != Some(depth.len()) {
            return Err(WorldError::DepthSize {
                width,
                height,
                len: depth.len(),
            });
        }
        Ok(Self {
            width,
            height,
            depth,
        })
    }

    /// Width (px).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height (px).
    pub fn height(&self) -> usize {
        self.height
    }

    /// The depth values, row-major.
    pub fn data(&self) -> &'a [f32] {
        self.depth
    }
}

/// Options of one insertion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InsertOptions {
    /// Rays longer than this (m) are free up to this range and mark no occupied voxel
    /// (OctoMap's `maxrange`); `None` = unlimited.
    pub max_range: Option<f64>,
}

impl Default for InsertOptions {
    fn default() -> Self {
        Self {
            max_range: Some(5.0),
        }
    }
}

/// What one insertion did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct InsertStats {
    /// Rays cast (valid readings).
    pub rays: usize,
    /// Pixels without a reading (0 or infinite depth).
    pub no_reading: usize,
    /// Rays cut at the maximum range.
    pub clipped: usize,
    /// Distinct voxels updated as free.
    pub free_voxels: usize,
    /// Distinct voxels updated as occupied.
    pub occupied_voxels: usize,
    /// Whether the dense per-frame scratch was used (else the hashed one).
    pub dense: bool,
    /// Voxels judged (one by one, or in cubes proved free whole) instead of by walking the
    /// rays through them (0 when every ray was walked whole); the map is the same either way.
    pub judged_voxels: usize,
}

/// Per axis a walk's crossing offset, step (as a float) and inverse direction
/// ([`Dda::slabs`]).
pub(crate) type Slabs = ([f64; 3], [f64; 3], [f64; 3]);

/// An Amanatides-Woo voxel walk from `from` to `to` (voxel units): current and end keys, step
/// direction, and per axis the current key as a float, `c = (step > 0) - from` and the inverse
/// direction, so that the ray parameter of the next crossing on an axis is
/// `(key + c) * inv`, a function of the key alone: a walk started at any voxel of the ray
/// ([`Dda::at`]) computes bit for bit the crossings of the walk from the start.
/// `remaining` is the number of steps left (`|end - key|` summed over the axes). The step is
/// the sign of the direction `to - from`: from any voxel of the segment `end - key` has that
/// sign or is 0 (an axis never stepped: its next crossing is infinite).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Dda {
    pub(crate) key: [i32; 3],
    pub(crate) end: [i32; 3],
    step: [i32; 3],
    kf: [f64; 3],
    c: [f64; 3],
    inv: [f64; 3],
    pub(crate) remaining: u32,
}

impl Dda {
    /// The walk from the voxel of `from`.
    #[inline(always)]
    pub(crate) fn new(from: [f64; 3], to: [f64; 3]) -> Self {
        Self::at(from, to, from.map(floor_i32))
    }

    /// The walk of the segment `from -> to` continued from `key`, a voxel of the segment
    /// (the caller makes sure the segment is inside it, away from its faces).
    #[inline(always)]
    pub(crate) fn at(from: [f64; 3], to: [f64; 3], key: [i32; 3]) -> Self {
        Self::unkeyed(from, to).rekey(key)
    }

    /// The segment `from -> to`'s end key and inverse direction, the rest of a walk's state
    /// for [`Dda::rekey`] to fill in.
    #[inline(always)]
    pub(crate) fn unkeyed(from: [f64; 3], to: [f64; 3]) -> Self {
        // (Written out per axis: `array::map` is not always inlined in the walks.)
        let end = |a: usize| floor_i32(to[a]);
        let d = [to[0] - from[0], to[1] - from[1], to[2] - from[2]];
        let inv = |a: usize| 1.0 / d[a];
        // (On an axis whose direction is 0 the key is the end's: never stepped.)
        let up = |a: usize| u8::from(d[a] > 0.0);
        let step = |a: usize| 2 * i32::from(up(a)) - 1;
        // (`1 - from` or `0 - from`, as a difference, not a select: `0 - from` is `-from`
        // but for the sign of a zero, which `key + c` does not see, `key` never being -0.)
        let c = |a: usize| f64::from(up(a)) - from[a];
        Dda {
            key: [0; 3],
            end: [end(0), end(1), end(2)],
            step: [step(0), step(1), step(2)],
            kf: [0.0; 3],
            c: [c(0), c(1), c(2)],
            inv: [inv(0), inv(1), inv(2)],
            remaining: 0,
        }
    }

    /// The walk of the same segment continued from `key`, a voxel of the segment: the key's
    /// state (the key as floats, steps left), the end, the steps, the crossing offsets and
    /// the inverse direction kept, so that restarting a walk mid-ray costs no division.
    #[inline(always)]
    pub(crate) fn rekey(&self, key: [i32; 3]) -> Self {
        let mut w = *self;
        w.key = key;
        w.remaining = 0;
        for (a, &k) in key.iter().enumerate() {
            w.kf[a] = f64::from(k);
            // (`end - key` has the step's sign, or is 0.)
            w.remaining += ((w.end[a] - k) * w.step[a]) as u32;
        }
        w
    }

    /// Per axis the crossing offset `c`, the step (as a float) and the inverse direction
    /// `1 / (to - from)` (infinite where it is 0): the ray leaves the slab of key `k` on that
    /// axis at the parameter `(k + c) * inv` and enters it at `(k + c - step) * inv`.
    #[inline(always)]
    pub(crate) fn slabs(&self) -> Slabs {
        (self.c, self.step.map(f64::from), self.inv)
    }

    /// The ray parameter of the next crossing on each axis (infinite once the end key is
    /// reached on it).
    #[inline(always)]
    fn t_next(&self) -> [f64; 3] {
        let t = |a: usize| {
            if self.key[a] == self.end[a] {
                f64::INFINITY
            } else {
                (self.kf[a] + self.c[a]) * self.inv[a]
            }
        };
        [t(0), t(1), t(2)]
    }
}

/// Walks the voxels of the segment `from -> to` (in voxel units, i.e. metres divided by the
/// resolution) with the 3-D DDA of Amanatides and Woo (1987), calling `visit(key, is_last)`
/// for the start voxel and every voxel stepped into, the last being the end voxel. When the
/// start and end voxels coincide, only `visit(start, true)` is called.
///
/// The number of steps along each axis is exactly `|end_key - start_key|` on that axis (an
/// axis whose end key is reached is never stepped again), so the walk always ends in the end
/// voxel, whatever the rounding of the crossing parameters.
#[inline]
pub(crate) fn walk_voxels<B>(
    from: [f64; 3],
    to: [f64; 3],
    visit: impl FnMut([i32; 3], bool) -> ControlFlow<B>,
) -> ControlFlow<B> {
    walk_from(Dda::new(from, to), visit)
}

/// [`walk_voxels`] from the current state of a walk.
#[inline]
pub(crate) fn walk_from<B>(
    w: Dda,
    mut visit: impl FnMut([i32; 3], bool) -> ControlFlow<B>,
) -> ControlFlow<B> {
    let mut remaining = w.remaining;
    if remaining == 0 {
        return visit(w.key, true);
    }
    visit(w.key, false)?;
    // The state in locals (not arrays indexed by the axis) keeps it in registers.
    let [mut tx, mut ty, mut tz] = w.t_next();
    let [mut kx, mut ky, mut kz] = w.key;
    let [mut fx, mut fy, mut fz] = w.kf;
    let [ex, ey, ez] = w.end;
    let [sx, sy, sz] = w.step;
    let [cx, cy, cz] = w.c;
    let [ix, iy, iz] = w.inv;
    while remaining > 0 {
        if tx <= ty && tx <= tz {
            kx += sx;
            fx += f64::from(sx);
            tx = if kx == ex {
                f64::INFINITY
            } else {
                (fx + cx) * ix
            };
        } else if ty <= tz {
            ky += sy;
            fy += f64::from(sy);
            ty = if ky == ey {
                f64::INFINITY
            } else {
                (fy + cy) * iy
            };
        } else {
            kz += sz;
            fz += f64::from(sz);
            tz = if kz == ez {
                f64::INFINITY
            } else {
                (fz + cz) * iz
            };
        }
        remaining -= 1;
        visit([kx, ky, kz], remaining == 0)?;
    }
    ControlFlow::Continue(())
}

/// `x.floor()` for the coordinates of the map (`|x| < 2^51`; `-0.0` gives `0.0`), inlined:
/// without SSE4.1 `f64::floor` is a library call, and the ray mode takes some ten floors per
/// ray. Adding and subtracting `1.5 * 2^52` rounds to the nearest integer (no saturating
/// conversion to an integer and back); the nearest is the floor or one above it.
#[inline(always)]
pub(crate) fn floor(x: f64) -> f64 {
    const ROUND: f64 = 6_755_399_441_055_744.0;
    let t = (x + ROUND) - ROUND;
    // (Branch-free: whether the nearest is above `x` is a coin toss for the rays' ends.)
    t - std::hint::select_unpredictable(t > x, 1.0, 0.0)
}

/// `floor(x) as i32` for the coordinates of the map (`|x| < 2^31`), inlined: the sum of
/// [`floor`] holds the nearest integer in its low bits (two's complement), one is taken off
/// when it is above `x`; no saturating conversion.
#[inline(always)]
pub(crate) fn floor_i32(x: f64) -> i32 {
    const ROUND: f64 = 6_755_399_441_055_744.0;
    let y = x + ROUND;
    // (Truncated to the low 32 bits on purpose: the nearest integer's two's complement.)
    let nearest = y.to_bits() as i32;
    nearest - i32::from((y - ROUND) > x)
}

/// Rays per chunk of the parallel passes over the rays.
pub(crate) const RAY_CHUNK: usize = 4096;

/// Rays per chunk of the near field's walk pass, each with a near-walk memo of its own
/// ([`NearMemo`]; on the benchmark frame 4096 took 177.8 M instructions per frame, 2048
/// 178.1 M, 8192 178.4 M, 1024 179.2 M).
const WALK_CHUNK: usize = 4096;

/// Pixels per chunk of the parallel ray creation.
const PIXEL_CHUNK: usize = 4096;

/// Whether a depth value is a reading (not 0, not infinite; `NaN` is refused before).
#[inline(always)]
fn is_reading(d: f32) -> bool {
    // (On the bits of |d|: neither 0 nor infinite, two integer comparisons; the float tests
    // compiled to a classification of a dozen instructions.)
    let a = d.to_bits() & 0x7fff_ffff;
    (a != 0) & (a != f32::INFINITY.to_bits())
}

/// Output buffers that [`par_fill`] splits between consecutive input chunks.
pub(crate) trait FillOut: Send + Sized {
    /// The first `items` items (of the first `chunks` input chunks) and the rest.
    fn split(self, items: usize, chunks: usize) -> (Self, Self);
}

impl<T: Send> FillOut for &mut [T] {
    fn split(self, items: usize, _chunks: usize) -> (Self, Self) {
        self.split_at_mut(items)
    }
}

impl<A: FillOut, B: FillOut> FillOut for (A, B) {
    fn split(self, items: usize, chunks: usize) -> (Self, Self) {
        let (a0, a1) = self.0.split(items, chunks);
        let (b0, b1) = self.1.split(items, chunks);
        ((a0, b0), (a1, b1))
    }
}

/// Fills `out` in parallel from consecutive input chunks `first..first + counts.len()`,
/// chunk `i` writing the next `counts[i]` items (`f(i, its first item's index, its part of
/// out)`): a compaction whose output order is the input order, without locks (the parts are
/// split off `out`).
pub(crate) fn par_fill<O: FillOut>(
    out: O,
    counts: &[usize],
    (first, item): (usize, usize),
    f: &(impl Fn(usize, usize, O) + Sync),
) {
    match counts.len() {
        0 => {}
        1 => f(first, item, out),
        n => {
            let mid = n / 2;
            let left = counts[..mid].iter().sum();
            let (a, b) = out.split(left, mid);
            rayon::join(
                || par_fill(a, &counts[..mid], (first, item), f),
                || par_fill(b, &counts[mid..], (first + mid, item + left), f),
            );
        }
    }
}

/// The buffers a depth image's ray creation fills when it bins the rays of the near field
/// on the way ([`NearScratch::camera`]): per ray, per pixel.
pub(crate) struct CameraOut<'a> {
    rays: &'a mut [Ray],
    /// Per ray: whether it was cut at the maximum range.
    clipped: &'a mut [bool],
    near: crate::near::CameraRays<'a>,
    /// Per chunk of pixels: the key bounds of its rays.
    bounds: &'a mut [Bounds],
}

impl FillOut for CameraOut<'_> {
    fn split(self, items: usize, chunks: usize) -> (Self, Self) {
        let (a, b) = self.rays.split_at_mut(items);
        let (g, h) = self.clipped.split_at_mut(items);
        let (c, d) = self.near.split(items, chunks * PIXEL_CHUNK);
        let (e, f) = self.bounds.split_at_mut(chunks);
        (
            CameraOut {
                rays: a,
                clipped: g,
                near: c,
                bounds: e,
            },
            CameraOut {
                rays: b,
                clipped: h,
                near: d,
                bounds: f,
            },
        )
    }
}

/// The key bounds of a chunk of rays (the floors of the least and largest end coordinates,
/// voxel units) and its rays cut at the maximum range.
pub(crate) type Bounds = ([f64; 3], [f64; 3], usize);

/// The bounds of no ray (before [`floor_bounds`]).
const NO_BOUNDS: Bounds = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3], 0);

/// The ray `r`, cut at the maximum range or not (`clipped`), added to bounds (before
/// [`floor_bounds`]).
#[inline(always)]
fn add_bounds(b: &mut Bounds, r: &Ray, clipped: bool) {
    // (Finite ends, no NaN: plain comparisons, not the NaN-aware min and max.)
    for a in 0..3 {
        let e = r.end[a];
        b.0[a] = if e < b.0[a] { e } else { b.0[a] };
        b.1[a] = if e > b.1[a] { e } else { b.1[a] };
    }
    b.2 += usize::from(clipped);
}

/// The key bounds of the extreme coordinates (floor is monotonic: the floor of the extremes
/// is the extreme floor).
#[inline(always)]
fn floor_bounds(b: Bounds) -> Bounds {
    (b.0.map(floor), b.1.map(floor), b.2)
}

/// One ray of a frame in voxel units: its end point (whether it was cut at the max range is
/// kept aside, per ray: the ray buffer is the frame's largest, 24 bytes a ray).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Ray {
    pub(crate) end: [f64; 3],
}

/// Workspace of insertions (the "data" of the model/data split): ray buffer and per-frame
/// deduplication sets, sized by the first frames and reused.
///
/// Each frame's rays are cast in parallel (rayon) into a dense bit set over the frame's key
/// bounding box (one "free" and one "occupied" bit per voxel, set with atomic operations).
/// Because set union does not depend on order, the set and thus the map are the same whatever
/// the number of threads. The bits are then applied block by block: occupied where the
/// occupied bit is set (occupied wins, as in OctoMap's `computeUpdate`), free elsewhere, each
/// voxel updated once per frame. When the bounding box exceeds the scratch limit (very long
/// rays), a hashed key set is used instead, with the same result.
#[derive(Debug)]
pub struct Inserter {
    rays: Vec<Ray>,
    /// Per ray: whether it was cut at the maximum range.
    clipped: Vec<bool>,
    /// Per chunk of pixels: its readings (the parallel ray creation).
    chunk_counts: Vec<usize>,
    /// Per chunk of pixels: the key bounds of its rays (made with the rays of a depth image).
    chunk_bounds: Vec<Bounds>,
    /// Per column, then per row, of a depth image: the pixel's direction (`x / z`, `y / z`).
    pixel_dirs: Vec<f64>,
    /// Per block of the scratch: the map block it updates (`u32::MAX`: none).
    targets: Vec<u32>,
    /// Per block of the map: the scratch block that updates it (`u32::MAX`: none).
    owner: Vec<u32>,
    free_bits: Vec<AtomicU64>,
    occ_bits: Vec<AtomicU64>,
    /// The dense scratch's per-axis offsets ([`ScratchGrid`]).
    grid_offs: Vec<usize>,
    scratch_limit: usize,
    hashed: HashMap<VoxelKey, bool>,
    /// Block updates of the projective mode ([`Inserter::insert_depth_projected`]).
    pub(crate) projected: Vec<crate::project::BlockUpdate>,
    /// Depth tiles of the projective mode.
    pub(crate) tiles: Vec<crate::project::Tile>,
    /// Ray bins of the near field ([`crate::near`]).
    near: NearScratch,
    /// Whether the near field is judged voxel by voxel (else every ray is walked whole).
    near_field: bool,
}

impl Default for Inserter {
    fn default() -> Self {
        Self::new()
    }
}

/// Default scratch limit: 2^27 voxels (2 x 16 MiB of bits), a 5 m ray range at 2.5 cm fits.
const DEFAULT_SCRATCH_LIMIT: usize = 1 << 27;

impl Inserter {
    /// An empty workspace with the default scratch limit.
    pub fn new() -> Self {
        Self::with_scratch_limit(DEFAULT_SCRATCH_LIMIT)
    }

    /// A workspace whose dense scratch covers at most `voxels` voxels (0 = always hashed).
    pub fn with_scratch_limit(voxels: usize) -> Self {
        Self {
            rays: Vec::new(),
            clipped: Vec::new(),
            chunk_counts: Vec::new(),
            chunk_bounds: Vec::new(),
            pixel_dirs: Vec::new(),
            targets: Vec::new(),
            owner: Vec::new(),
            free_bits: Vec::new(),
            occ_bits: Vec::new(),
            grid_offs: Vec::new(),
            scratch_limit: voxels,
            hashed: HashMap::new(),
            projected: Vec::new(),
            tiles: Vec::new(),
            near: NearScratch::default(),
            near_field: true,
        }
    }

    /// Sizes the per-frame buffers for frames of up to `rays` rays no longer than `max_range`
    /// (m) at `resolution` (m), so that inserting such frames does not allocate (the dense
    /// scratch up to its limit: a frame's key box is at most `2 max_range / resolution + 1`
    /// voxels along each axis; a table of one entry per map block grows with the map, as the
    /// map's blocks do).
    pub fn reserve(&mut self, rays: usize, max_range: f64, resolution: f64) {
        self.rays.reserve(rays.saturating_sub(self.rays.len()));
        self.clipped
            .reserve(rays.saturating_sub(self.clipped.len()));
        let chunks = rays.div_ceil(PIXEL_CHUNK);
        self.chunk_counts
            .reserve(chunks.saturating_sub(self.chunk_counts.len()));
        self.chunk_bounds
            .reserve(chunks.saturating_sub(self.chunk_bounds.len()));
        let span = (2.0 * max_range / resolution).ceil();
        if span.is_finite() && span > 0.0 && span < f64::from(KEY_MAX) {
            let blocks = (span as usize + 1).div_ceil(1 << BLOCK_BITS) + 1;
            let voxels = blocks.pow(3).saturating_mul(BLOCK_VOXELS);
            if voxels <= self.scratch_limit {
                let more = blocks.pow(3).saturating_sub(self.targets.len());
                self.targets.reserve(more);
                let words = voxels / 64;
                if self.free_bits.len() < words {
                    self.free_bits.resize_with(words, || AtomicU64::new(0));
                    self.occ_bits.resize_with(words, || AtomicU64::new(0));
                }
                let offs = 3 * (blocks << BLOCK_BITS);
                self.grid_offs
                    .reserve(offs.saturating_sub(self.grid_offs.len()));
            }
            self.near.reserve(rays);
        }
    }

    /// Chooses whether the ray mode judges the voxels near the sensor one by one (the default)
    /// or walks every ray whole; both give the same map (the walk is the reference the tests
    /// compare with).
    pub fn set_near_field(&mut self, on: bool) {
        self.near_field = on;
    }

    /// Inserts a depth image seen from `world_from_camera` (the pose of the optical frame:
    /// x right, y down, z forward).
    pub fn insert_depth(
        &mut self,
        map: &mut OccupancyMap,
        depth: &DepthImage<'_>,
        intrinsics: &PinholeIntrinsics,
        world_from_camera: &Isometry3<f64>,
        options: &InsertOptions,
    ) -> Result<InsertStats, WorldError> {
        let max_range = check_depth_params(intrinsics, world_from_camera, options)?;
        // In parallel over chunks of pixels: the readings of each chunk counted (and whether
        // it holds a `NaN` or negative depth: the serial scan finds the first only then),
        // then each chunk's rays written into its own part of the ray buffer, in pixel order.
        let counts = &mut self.chunk_counts;
        counts.clear();
        counts.resize(depth.depth.len().div_ceil(PIXEL_CHUNK), 0);
        let bad = depth
            .depth
            .par_chunks(PIXEL_CHUNK)
            .zip(counts.par_iter_mut())
            .map(|(px, n)| {
                *n = px.iter().filter(|d| is_reading(**d)).count();
                // (`!(d >= 0)`: NaN or negative; a fold without early exit, vectorised.)
                px.iter().fold(false, |bad, &d| {
                    let fine = d >= 0.0;
                    bad | !fine
                })
            })
            .reduce(|| false, |a, b| a | b);
        if bad {
            check_depth_values(depth)?;
        }
        let inv = 1.0 / map.resolution();
        let origin = world_from_camera.translation.vector;
        let rot = *world_from_camera.rotation.to_rotation_matrix().matrix();
        let w = depth.width;
        let mut rays = std::mem::take(&mut self.rays);
        let valid: usize = counts.iter().sum();
        let no_reading = depth.depth.len() - valid;
        // (Overwritten whole: resizing without clearing writes only a longer tail.)
        rays.resize(valid, Ray::default());
        let mut clipped = std::mem::take(&mut self.clipped);
        clipped.resize(valid, false);
        // Per column and row: (u - cx) / fx and (v - cy) / fy, the same values as per pixel.
        let dirs = &mut self.pixel_dirs;
        dirs.clear();
        dirs.extend((0..w).map(|u| (u as f64 - intrinsics.cx) / intrinsics.fx));
        dirs.extend((0..depth.height).map(|v| (v as f64 - intrinsics.cy) / intrinsics.fy));
        let (xs, ys) = dirs.split_at(w);
        // The depth camera bins the rays of the near field: bin (u, v) is pixel (u, v).
        let view = View {
            axes: [0, 1, 2].map(|i| [rot[(0, i)], rot[(1, i)], rot[(2, i)]]),
            fu: intrinsics.fx,
            fv: intrinsics.fy,
            x0: (-0.5 - intrinsics.cx) / intrinsics.fx,
            y0: (-0.5 - intrinsics.cy) / intrinsics.fy,
            w,
            h: depth.height,
            centred: true,
        };
        let range = range_of(max_range);
        let ray_at = |d: f32, x: f64, y: f64| {
            let d = f64::from(d);
            let p_cam = Vector3::new(x * d, y * d, d);
            make_ray(&(rot * p_cam), &origin, range, inv)
        };
        // (The pixel of each chunk's first.)
        let pixel = |chunk: usize| (chunk * PIXEL_CHUNK % w, chunk * PIXEL_CHUNK / w);
        let pixels = |chunk: usize| {
            let first = chunk * PIXEL_CHUNK;
            &depth.depth[first..(first + PIXEL_CHUNK).min(depth.depth.len())]
        };
        let o = [origin.x * inv, origin.y * inv, origin.z * inv];
        let binning = if self.near_field {
            self.near.camera(o, &view, valid)
        } else {
            None
        };
        let prebinned = binning.is_some();
        let bounds = &mut self.chunk_bounds;
        bounds.resize(counts.len(), NO_BOUNDS);
        match binning {
            Some((binner, near)) => {
                let out = CameraOut {
                    rays: &mut rays,
                    clipped: &mut clipped,
                    near,
                    bounds,
                };
                par_fill(out, counts, (0, 0), &|chunk, item, out: CameraOut<'_>| {
                    // (Local copies: not reloaded from the closures' captures per pixel.)
                    let (rot, origin, range, inv, w) = (rot, origin, range, inv, w);
                    let ray_at = |d: f32, x: f64, y: f64| {
                        let d = f64::from(d);
                        let p_cam = Vector3::new(x * d, y * d, d);
                        make_ray(&(rot * p_cam), &origin, range, inv)
                    };
                    let binner = &{ binner };
                    let (mut u, mut v) = pixel(chunk);
                    let CameraOut {
                        rays,
                        clipped,
                        mut near,
                        bounds,
                    } = out;
                    let px = pixels(chunk);
                    near.fit(rays.len(), px.len());
                    let clipped = &mut clipped[..rays.len()];
                    let mut b = NO_BOUNDS;
                    let mut j = 0;
                    // Row by row (the pixels of the chunk in row `v` from column `u` on:
                    // the row's direction once, the columns' zipped with the pixels).
                    let mut k = 0;
                    'rows: while k < px.len() {
                        let n = (w - u).min(px.len() - k);
                        let y = ys[v];
                        // (Indexed, both slices `n` long: zipped iterators the compiler
                        // set up again after each ray.)
                        let (row_px, row_xs) = (&px[k..k + n], &xs[u..u + n]);
                        let mut i = 0;
                        while i < n {
                            let (d, x) = (row_px[i], row_xs[i]);
                            let k = k + i;
                            // Two pixels at once when both are readings whose rays are short
                            // of the range (most: the same arithmetic in two lanes).
                            if i + 1 < n
                                && j + 1 < rays.len()
                                && is_reading(d)
                                && is_reading(row_px[i + 1])
                                && let Some(ends) = pair_ends(
                                    [d, row_px[i + 1]],
                                    [x, row_xs[i + 1]],
                                    y,
                                    &rot,
                                    &origin,
                                    range,
                                    inv,
                                )
                            {
                                for (l, &end) in ends.iter().enumerate() {
                                    let ray = Ray { end };
                                    near.pixel(k + l, item + j + l);
                                    rays[j + l] = ray;
                                    clipped[j + l] = false;
                                    add_bounds(&mut b, &ray, false);
                                }
                                binner.bin2(&mut near, j, &ends, (u + i, v), k);
                                (i, j) = (i + 2, j + 2);
                                continue;
                            }
                            let col = u + i;
                            i += 1;
                            near.pixel(k, item + j);
                            if !is_reading(d) {
                                near.empty(k);
                                continue;
                            }
                            let Some(slot) = rays.get_mut(j) else {
                                near.empty(k);
                                break 'rows;
                            };
                            // (The ray kept as a value: not read back from the buffer.)
                            let (ray, cut) = ray_at(d, x, y);
                            *slot = ray;
                            clipped[j] = cut;
                            binner.bin(&mut near, j, ray.end, (col, v), k);
                            add_bounds(&mut b, &ray, cut);
                            j += 1;
                        }
                        (k, u, v) = (k + n, 0, v + 1);
                    }
                    bounds[0] = floor_bounds(b);
                });
            }
            None => par_fill(
                (&mut rays[..], &mut clipped[..]),
                counts,
                (0, 0),
                &|chunk, _, (out, cuts): (&mut [Ray], &mut [bool])| {
                    let (mut u, mut v) = pixel(chunk);
                    let mut slots = out.iter_mut().zip(cuts);
                    for &d in pixels(chunk) {
                        let (x, y) = (xs[u], ys[v]);
                        u += 1;
                        if u == w {
                            (u, v) = (0, v + 1);
                        }
                        if !is_reading(d) {
                            continue;
                        }
                        let Some((slot, cut)) = slots.next() else {
                            break;
                        };
                        (*slot, *cut) = ray_at(d, x, y);
                    }
                },
            ),
        }
        let chunk_bounds = std::mem::take(&mut self.chunk_bounds);
        let result = self.cast(
            map,
            &origin,
            (&rays, &clipped),
            no_reading,
            (Some(view), prebinned),
            prebinned.then_some(&chunk_bounds[..]),
        );
        self.chunk_bounds = chunk_bounds;
        self.rays = rays;
        self.clipped = clipped;
        result
    }

    /// The checks of a depth insertion (intrinsics, pose, range, no `NaN` or negative depth);
    /// the maximum range.
    pub(crate) fn validate_depth(
        &self,
        depth: &DepthImage<'_>,
        intrinsics: &PinholeIntrinsics,
        world_from_camera: &Isometry3<f64>,
        options: &InsertOptions,
    ) -> Result<Option<f64>, WorldError> {
        let max_range = check_depth_params(intrinsics, world_from_camera, options)?;
        check_depth_values(depth)?;
        Ok(max_range)
    }

    /// Inserts a point cloud given in the sensor frame, the sensor at `world_from_sensor`.
    /// A non-finite coordinate is refused with the point's index.
    pub fn insert_points(
        &mut self,
        map: &mut OccupancyMap,
        points_sensor: &[Point3<f64>],
        world_from_sensor: &Isometry3<f64>,
        options: &InsertOptions,
    ) -> Result<InsertStats, WorldError> {
        check_pose(world_from_sensor)?;
        let max_range = check_range(options)?;
        if let Some(i) = points_sensor
            .iter()
            .position(|p| !p.coords.iter().all(|c| c.is_finite()))
        {
            return Err(WorldError::InvalidPoint {
                index: i,
                point: [points_sensor[i].x, points_sensor[i].y, points_sensor[i].z],
            });
        }
        let inv = 1.0 / map.resolution();
        let origin = world_from_sensor.translation.vector;
        let rot = *world_from_sensor.rotation.to_rotation_matrix().matrix();
        let mut rays = std::mem::take(&mut self.rays);
        let mut clipped = std::mem::take(&mut self.clipped);
        rays.clear();
        clipped.clear();
        let range = range_of(max_range);
        for p in points_sensor {
            let (r, cut) = make_ray(&(rot * p.coords), &origin, range, inv);
            rays.push(r);
            clipped.push(cut);
        }
        let result = self.cast(map, &origin, (&rays, &clipped), 0, (None, false), None);
        self.rays = rays;
        self.clipped = clipped;
        result
    }

    /// The frame's rays `rays` (from `origin`, m; per ray whether it was cut at the maximum
    /// range, `clipped`) cast: `(view, prebinned)` the view of the
    /// near field (none: derived from the rays) and whether the rays were binned as they were
    /// made; `bounds` per chunk of rays ([`Bounds`]) when the ray creation found them, else
    /// found here.
    fn cast(
        &mut self,
        map: &mut OccupancyMap,
        origin: &Vector3<f64>,
        (rays, clipped): (&[Ray], &[bool]),
        no_reading: usize,
        (view, prebinned): (Option<View>, bool),
        bounds: Option<&[Bounds]>,
    ) -> Result<InsertStats, WorldError> {
        let inv = 1.0 / map.resolution();
        let o = [origin.x * inv, origin.y * inv, origin.z * inv];
        // Key bounds of the frame (origin and every end point) and the clipped rays, in
        // parallel.
        let init = (o.map(floor), o.map(floor), 0);
        let join = |a: Bounds, b: Bounds| {
            let lo = [0, 1, 2].map(|i| a.0[i].min(b.0[i]));
            let hi = [0, 1, 2].map(|i| a.1[i].max(b.1[i]));
            (lo, hi, a.2 + b.2)
        };
        let (lo, hi, n_clipped) = match bounds {
            Some(b) => b.iter().copied().fold(init, join),
            None => rays
                .par_chunks(RAY_CHUNK)
                .zip(clipped.par_chunks(RAY_CHUNK))
                .map(|(chunk, cuts)| {
                    let mut b = NO_BOUNDS;
                    for (r, &cut) in chunk.iter().zip(cuts) {
                        add_bounds(&mut b, r, cut);
                    }
                    floor_bounds(b)
                })
                .reduce(|| init, join),
        };
        for a in 0..3 {
            if lo[a] < f64::from(KEY_MIN) || hi[a] > f64::from(KEY_MAX) {
                return Err(WorldError::OutOfRange {
                    coordinate: if lo[a] < f64::from(KEY_MIN) {
                        lo[a]
                    } else {
                        hi[a]
                    } * map.resolution(),
                });
            }
        }
        let mut stats = InsertStats {
            rays: rays.len(),
            no_reading,
            clipped: n_clipped,
            ..InsertStats::default()
        };
        if rays.is_empty() {
            return Ok(stats);
        }
        // Dense scratch over whole blocks.
        let b_lo = lo.map(|c| (c as i32) >> BLOCK_BITS);
        let b_hi = hi.map(|c| (c as i32) >> BLOCK_BITS);
        let nb = [0, 1, 2].map(|a| (b_hi[a] - b_lo[a] + 1) as usize);
        let voxels = nb[0]
            .checked_mul(nb[1])
            .and_then(|n| n.checked_mul(nb[2]))
            .and_then(|n| n.checked_mul(BLOCK_VOXELS));
        match voxels {
            Some(n) if n <= self.scratch_limit => {
                stats.dense = true;
                let mut offs = std::mem::take(&mut self.grid_offs);
                let grid = ScratchGrid::new(b_lo, nb, &mut offs);
                let keys = (lo.map(|c| c as i32), hi.map(|c| c as i32));
                let rays = (rays, clipped);
                self.cast_dense(map, o, rays, &grid, keys, (view, prebinned), n, &mut stats);
                self.grid_offs = offs;
            }
            _ => self.cast_hashed(map, o, (rays, clipped), &mut stats),
        }
        Ok(stats)
    }

    #[allow(clippy::too_many_arguments)]
    fn cast_dense(
        &mut self,
        map: &mut OccupancyMap,
        o: [f64; 3],
        (rays, clipped): (&[Ray], &[bool]),
        grid: &ScratchGrid,
        (key_lo, key_hi): ([i32; 3], [i32; 3]),
        (view, prebinned): (Option<View>, bool),
        voxels: usize,
        stats: &mut InsertStats,
    ) {
        let words = voxels / 64;
        if self.free_bits.len() < words {
            self.free_bits.resize_with(words, || AtomicU64::new(0));
            self.occ_bits.resize_with(words, || AtomicU64::new(0));
        }
        let free = &self.free_bits[..words];
        let occ = &self.occ_bits[..words];
        // The near field judged voxel by voxel when it pays, the rest of the rays walked.
        let origin = Origin {
            at: o,
            key: o.map(|c| floor(c) as i32),
        };
        let slab = if self.near_field {
            self.near.plan(o, rays, view, prebinned)
        } else {
            None
        };
        match slab {
            Some(slab) => {
                let margin = slab.margin;
                let near = &self.near;
                rays.par_chunks(WALK_CHUNK)
                    .zip(clipped.par_chunks(WALK_CHUNK))
                    .zip(near.zr.par_chunks(WALK_CHUNK))
                    .zip(near.tile_of.par_chunks(WALK_CHUNK))
                    .enumerate()
                    .for_each(|(c, (((chunk, cuts), zr), tiles))| {
                        // (Local copies: not reloaded from the closure's captures per ray.)
                        let (origin, margin, free, occ) = (origin, margin, free, occ);
                        let grid = &{ *grid };
                        // (The memo of the chunk's rays: their bin rows bound their
                        // directions.)
                        let first = c * WALK_CHUNK;
                        let rows = near.rows_of(&slab, first..first + chunk.len());
                        let mut memo = NearMemo::new(&slab, rows);
                        let (tile, z_cap) = (&near.tile[..], slab.z_cap());
                        // (By index, the four slices the chunk's length: no bounds checks,
                        // one counter.)
                        let n = chunk.len();
                        let (cuts, zr, tiles) = (&cuts[..n], &zr[..n], &tiles[..n]);
                        for i in 0..n {
                            let (r, cut, z, t) = (&chunk[i], cuts[i], zr[i], tiles[i]);
                            if z.is_nan() {
                                mark_ray(origin, r, cut, grid, free, occ);
                            } else {
                                NearScratch::mark_ends(
                                    origin,
                                    (r, cut),
                                    (z, NearScratch::skip_depth_in(tile, z_cap, t)),
                                    margin,
                                    grid,
                                    free,
                                    occ,
                                    &mut memo,
                                );
                            }
                        }
                    });
                stats.judged_voxels = self
                    .near
                    .judge(o, rays, &slab, grid, key_lo, key_hi, free, occ);
            }
            None => rays
                .par_chunks(2048)
                .zip(clipped.par_chunks(2048))
                .for_each(|(chunk, cuts)| {
                    for (r, &cut) in chunk.iter().zip(cuts) {
                        mark_ray(origin, r, cut, grid, free, occ);
                    }
                }),
        }
        // Apply block by block (8 words per block), clearing the scratch as we go: which
        // scratch blocks hold bits (in parallel), their map blocks found or created (in
        // scratch order, serial: the map's index), then the blocks updated in parallel,
        // each map block by the one scratch block that names it.
        let words_per_block = BLOCK_VOXELS / 64;
        let targets = &mut self.targets;
        targets.resize(words / words_per_block, 0);
        targets
            .par_chunks_mut(RAY_CHUNK)
            .enumerate()
            .for_each(|(c, out)| {
                for (blk, m) in (c * RAY_CHUNK..).zip(out) {
                    let ws = blk * words_per_block..(blk + 1) * words_per_block;
                    let any = ws.into_iter().any(|w| {
                        free[w].load(Ordering::Relaxed) | occ[w].load(Ordering::Relaxed) != 0
                    });
                    *m = if any { 0 } else { u32::MAX };
                }
            });
        // (Room for the blocks first: growing the map one block at a time copies it.)
        map.reserve_blocks(targets.iter().filter(|&&m| m != u32::MAX).count());
        map.block_indices(targets, |blk| grid.block_coord(blk));
        let owner = &mut self.owner;
        if owner.len() < map.blocks.len() {
            // Sized to the map's capacity at once, so that a map growing within the room
            // reserved for it (`OccupancyMap::reserve_blocks`) costs no allocation here.
            owner.resize(map.blocks.capacity().max(map.blocks.len()), u32::MAX);
        }
        for (blk, &bi) in targets.iter().enumerate() {
            if bi != u32::MAX {
                owner[bi as usize] = blk as u32;
            }
        }
        let model = map.model;
        let owner = &owner[..map.blocks.len()];
        let (free_voxels, occupied_voxels) = map
            .blocks
            .par_iter_mut()
            .zip(owner.par_iter())
            .filter(|(_, blk)| **blk != u32::MAX)
            .map(|(block, &blk)| {
                let w0 = blk as usize * words_per_block;
                let (mut n_free, mut n_occ) = (0, 0);
                for (j, vs) in block.chunks_exact_mut(64).enumerate() {
                    let f = free[w0 + j].swap(0, Ordering::Relaxed);
                    let oc = occ[w0 + j].swap(0, Ordering::Relaxed);
                    n_free += (f & !oc).count_ones() as usize;
                    n_occ += oc.count_ones() as usize;
                    update_word(&model, vs, f | oc, oc);
                }
                (n_free, n_occ)
            })
            .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        stats.free_voxels += free_voxels;
        stats.occupied_voxels += occupied_voxels;
        // The owners cleared for the next frame (only where set).
        for &bi in targets.iter() {
            if bi != u32::MAX {
                self.owner[bi as usize] = u32::MAX;
            }
        }
    }

    fn cast_hashed(
        &mut self,
        map: &mut OccupancyMap,
        o: [f64; 3],
        (rays, clipped): (&[Ray], &[bool]),
        stats: &mut InsertStats,
    ) {
        let set = &mut self.hashed;
        set.clear();
        for (r, &cut) in rays.iter().zip(clipped) {
            let _ = walk_voxels::<()>(o, r.end, |k, last| {
                let key = VoxelKey::new(k[0], k[1], k[2]);
                if last && !cut {
                    set.insert(key, true);
                } else if !last {
                    set.entry(key).or_insert(false);
                }
                ControlFlow::Continue(())
            });
        }
        for (&k, &occupied) in set.iter() {
            map.update(k, occupied);
            if occupied {
                stats.occupied_voxels += 1;
            } else {
                stats.free_voxels += 1;
            }
        }
        set.clear();
    }
}

/// The sensor-model update of the voxels `vs` (64) whose bit is set in `bits`, occupied where
/// set in `occ`; a word of free voxels updated as a whole.
#[inline]
fn update_word(model: &LogOddsModel, vs: &mut [f32], bits: u64, occ: u64) {
    if bits == u64::MAX && occ == 0 {
        for v in vs {
            *v = model.update(*v, false);
        }
        return;
    }
    let mut bits = bits;
    while bits != 0 {
        let t = bits.trailing_zeros() as usize;
        bits &= bits - 1;
        vs[t] = model.update(vs[t], occ & (1 << t) != 0);
    }
}

/// Sets a bit of the scratch (a load first: most bits near the sensor are already set).
#[inline(always)]
pub(crate) fn set_bit(bits: &[AtomicU64], i: usize) {
    let (w, bit) = (i >> 6, 1u64 << (i & 63));
    if bits[w].load(Ordering::Relaxed) & bit == 0 {
        bits[w].fetch_or(bit, Ordering::Relaxed);
    }
}

/// Sets a bit of the scratch that no other thread writes meanwhile (the voxel pass: each
/// block is judged by one task): a plain load and store, no locked instruction.
#[inline(always)]
pub(crate) fn set_bit_owned(bits: &[AtomicU64], i: usize) {
    let (w, bit) = (i >> 6, 1u64 << (i & 63));
    let old = bits[w].load(Ordering::Relaxed);
    bits[w].store(old | bit, Ordering::Relaxed);
}

/// Whether a bit of the scratch is set.
#[inline(always)]
pub(crate) fn get_bit(bits: &[AtomicU64], i: usize) -> bool {
    bits[i >> 6].load(Ordering::Relaxed) & (1u64 << (i & 63)) != 0
}

/// Sets the scratch bits of one ray: the same walk as [`walk_voxels`] (the dedup tests
/// compare the two paths): the free bit of every voxel before the last, the occupied bit of
/// the last unless the ray was cut at the maximum range (`clipped`).
#[inline]
fn mark_ray(
    o: Origin,
    r: &Ray,
    clipped: bool,
    grid: &ScratchGrid,
    free: &[AtomicU64],
    occ: &[AtomicU64],
) {
    let w = Dda::at(o.at, r.end, o.key);
    mark_walk(&w, f64::INFINITY, grid, free);
    if !clipped {
        set_bit(occ, grid.index(w.end));
    }
}

/// The origin of a frame's rays (voxel units) and its key.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Origin {
    pub(crate) at: [f64; 3],
    pub(crate) key: [i32; 3],
}

/// Sets the free bits of the walk `w` from its current voxel on, every voxel but the last,
/// and stops early once the next crossing lies beyond the ray parameter `t_stop` (all the
/// voxels the walk is in at parameters up to `t_stop` are then marked). Specialised so that
/// the scratch index is updated per axis.
#[inline(always)]
pub(crate) fn mark_walk(w: &Dda, t_stop: f64, grid: &ScratchGrid, free: &[AtomicU64]) {
    mark_walk_in::<true>(w, t_stop, grid, free);
}

/// [`mark_walk`] to the end but for the current voxel, whose bit is left as it is.
#[inline(always)]
pub(crate) fn mark_walk_after(w: &Dda, grid: &ScratchGrid, free: &[AtomicU64]) {
    mark_walk_in::<false>(w, f64::INFINITY, grid, free);
}

/// [`mark_walk`], the current voxel's bit set only with `FIRST`.
#[inline(always)]
fn mark_walk_in<const FIRST: bool>(w: &Dda, t_stop: f64, grid: &ScratchGrid, free: &[AtomicU64]) {
    let mut remaining = w.remaining;
    if remaining == 0 {
        return;
    }
    // (The keys as their positions in the grid's tables, [`ScratchGrid::at`]: no offset
    // added per step, and one slice, one pointer and one length, at hand.)
    let tab = grid.tab;
    let at = |a: usize| grid.at(a, w.key[a]) as i32;
    let (mut kx, mut ky, mut kz) = (at(0), at(1), at(2));
    let (mut ox, mut oy, mut oz) = (tab[kx as usize], tab[ky as usize], tab[kz as usize]);
    if FIRST {
        set_bit(free, ox + oy + oz);
    }
    let [mut tx, mut ty, mut tz] = w.t_next();
    let [mut fx, mut fy, mut fz] = w.kf;
    // (The end key is only compared, never looked up: not checked.)
    let [ex, ey, ez] = [0, 1, 2].map(|a| w.end[a] + grid.start[a]);
    let [sx, sy, sz] = w.step;
    let [dx, dy, dz] = w.step.map(f64::from);
    let [cx, cy, cz] = w.c;
    let [ix, iy, iz] = w.inv;
    while remaining > 1 {
        if tx <= ty && tx <= tz {
            if tx > t_stop {
                return;
            }
            kx += sx;
            fx += dx;
            tx = if kx == ex {
                f64::INFINITY
            } else {
                (fx + cx) * ix
            };
            ox = tab[kx as usize];
        } else if ty <= tz {
            if ty > t_stop {
                return;
            }
            ky += sy;
            fy += dy;
            ty = if ky == ey {
                f64::INFINITY
            } else {
                (fy + cy) * iy
            };
            oy = tab[ky as usize];
        } else {
            if tz > t_stop {
                return;
            }
            kz += sz;
            fz += dz;
            tz = if kz == ez {
                f64::INFINITY
            } else {
                (fz + cz) * iz
            };
            oz = tab[kz as usize];
        }
        remaining -= 1;
        set_bit(free, ox + oy + oz);
    }
}

/// Block-major layout of the dense scratch: `index = block * 512 + in-block index`, the sum
/// of a part per axis (the block's offset along it and the key's bits in the block), each
/// looked up in a table over the axis's keys (no shifts and multiplications per step).
#[derive(Clone, Copy)]
pub(crate) struct ScratchGrid<'a> {
    b_lo: [i32; 3],
    nb: [usize; 3],
    /// The first key of each axis's table (the first block's).
    base: [i32; 3],
    /// The three axes' tables one after the other (x, y, z): per axis, per key from
    /// `base`, its part of the index (one slice: one pointer and one length for a walk to
    /// keep at hand, not three of each).
    tab: &'a [usize],
    /// Per axis, where its table starts in `tab` less its first key: key `k`'s part is at
    /// `k + start`.
    start: [i32; 3],
    /// Per axis, its table's length (keys `base..base + len`).
    len: [usize; 3],
}

impl<'a> ScratchGrid<'a> {
    /// The grid of the `nb` blocks from block `b_lo`, its tables written into `offs`.
    pub(crate) fn new(b_lo: [i32; 3], nb: [usize; 3], offs: &'a mut Vec<usize>) -> Self {
        let side = 1usize << BLOCK_BITS;
        let m = side - 1;
        // Block strides (in blocks) along each axis.
        let stride = [1, nb[0], nb[0] * nb[1]];
        offs.clear();
        for a in 0..3 {
            offs.extend((0..nb[a] * side).map(|j| {
                ((j >> BLOCK_BITS) * stride[a]) << (3 * BLOCK_BITS)
                    | (j & m) << (a as u32 * BLOCK_BITS)
            }));
        }
        let base = b_lo.map(|b| b << BLOCK_BITS);
        let len = nb.map(|n| n * side);
        let at = [0, len[0], len[0] + len[1]];
        Self {
            b_lo,
            nb,
            base,
            tab: offs,
            start: [0, 1, 2].map(|a| at[a] as i32 - base[a]),
            len,
        }
    }

    /// The scratch index of key `k` (in the grid's blocks): computed, not looked up (the
    /// tables serve the walks, which update one axis's part per step; for a single key the
    /// arithmetic takes fewer instructions than three bounds-checked loads).
    #[inline]
    pub(crate) fn index(&self, k: [i32; 3]) -> usize {
        let r = |a: usize| (k[a] - self.base[a]) as usize;
        let (x, y, z) = (r(0), r(1), r(2));
        let m = (1 << BLOCK_BITS) - 1;
        let block =
            ((z >> BLOCK_BITS) * self.nb[1] + (y >> BLOCK_BITS)) * self.nb[0] + (x >> BLOCK_BITS);
        block << (3 * BLOCK_BITS) | (z & m) << (2 * BLOCK_BITS) | (y & m) << BLOCK_BITS | (x & m)
    }

    /// [`Self::index`] as the sum of the tables' parts (three bounds-checked loads: cheaper
    /// than the arithmetic where a walk has the tables at hand).
    #[inline(always)]
    pub(crate) fn index_by_tables(&self, k: [i32; 3]) -> usize {
        self.off_x(k[0]) + self.off_y(k[1]) + self.off_z(k[2])
    }

    /// Key `k` of axis `a` as its position in [`Self::tab`] (checked against the axis's
    /// own table in debug builds; in release only the whole slice's bounds are checked).
    #[inline(always)]
    fn at(&self, a: usize, k: i32) -> usize {
        debug_assert!(
            ((k - self.base[a]) as usize) < self.len[a],
            "key {k} off axis {a}"
        );
        (k + self.start[a]) as usize
    }

    /// The x part of [`Self::index`].
    #[inline(always)]
    fn off_x(&self, k: i32) -> usize {
        self.tab[self.at(0, k)]
    }

    /// The y part of [`Self::index`].
    #[inline(always)]
    fn off_y(&self, k: i32) -> usize {
        self.tab[self.at(1, k)]
    }

    /// The z part of [`Self::index`].
    #[inline(always)]
    fn off_z(&self, k: i32) -> usize {
        self.tab[self.at(2, k)]
    }

    #[inline]
    fn block_coord(&self, b: usize) -> [i32; 3] {
        let bx = b % self.nb[0];
        let by = (b / self.nb[0]) % self.nb[1];
        let bz = b / (self.nb[0] * self.nb[1]);
        [
            self.b_lo[0] + bx as i32,
            self.b_lo[1] + by as i32,
            self.b_lo[2] + bz as i32,
        ]
    }
}

/// The maximum range `r` (m) and the square below which a ray is short of it ([`make_ray`]).
type Range = Option<(f64, f64)>;

/// The [`Range`] of a maximum range: no square root for a ray well short of it (its length's
/// square below the range's by 1e-12, far more than the roundings, decides as `len > r`
/// would).
fn range_of(max_range: Option<f64>) -> Range {
    max_range.map(|r| (r, r * r * (1.0 - 1e-12)))
}

/// The ray to `ray_world` (m, from `origin`) in voxel units (`inv` voxels a metre), cut at the
/// range; whether it was cut.
fn make_ray(
    ray_world: &Vector3<f64>,
    origin: &Vector3<f64>,
    range: Range,
    inv: f64,
) -> (Ray, bool) {
    let len2 = ray_world.norm_squared();
    let (v, clipped) = match range {
        Some((_, short2)) if len2 < short2 => (*ray_world, false),
        Some((r, _)) => {
            // (`norm` is the square root of `norm_squared`.)
            let len = len2.sqrt();
            if len > r {
                (ray_world * (r / len), true)
            } else {
                (*ray_world, false)
            }
        }
        None => (*ray_world, false),
    };
    let end = origin + v;
    (
        Ray {
            end: [end.x * inv, end.y * inv, end.z * inv],
        },
        clipped,
    )
}

/// The ray ends ([`make_ray`]'s, bit for bit: the same operations in the same order) of two
/// pixels' depths `d`, their directions `(x, y)` (`x / z`, `y / z`), seen by a camera rotated
/// by `rot` at `origin`; `None` unless both rays are short of the range (then [`make_ray`]
/// makes each).
#[inline(always)]
fn pair_ends(
    d: [f32; 2],
    x: [f64; 2],
    y: f64,
    rot: &nalgebra::Matrix3<f64>,
    origin: &Vector3<f64>,
    range: Range,
    inv: f64,
) -> Option<[[f64; 3]; 2]> {
    // (Lane by lane: two-wide vector arithmetic.)
    let d = [f64::from(d[0]), f64::from(d[1])];
    let p = [[x[0] * d[0], y * d[0], d[0]], [x[1] * d[1], y * d[1], d[1]]];
    let row = |r: usize, l: usize| {
        (rot[(r, 0)] * p[l][0] + rot[(r, 1)] * p[l][1]) + rot[(r, 2)] * p[l][2]
    };
    let v = [
        [row(0, 0), row(1, 0), row(2, 0)],
        [row(0, 1), row(1, 1), row(2, 1)],
    ];
    if let Some((_, short2)) = range {
        let len2 = |l: usize| (v[l][0] * v[l][0] + v[l][1] * v[l][1]) + v[l][2] * v[l][2];
        if !((len2(0) < short2) & (len2(1) < short2)) {
            return None;
        }
    }
    let end = |l: usize| {
        [
            (origin.x + v[l][0]) * inv,
            (origin.y + v[l][1]) * inv,
            (origin.z + v[l][2]) * inv,
        ]
    };
    Some([end(0), end(1)])
}

/// The checks of a depth insertion but the depth values' (intrinsics, pose, range); the
/// maximum range.
fn check_depth_params(
    intrinsics: &PinholeIntrinsics,
    world_from_camera: &Isometry3<f64>,
    options: &InsertOptions,
) -> Result<Option<f64>, WorldError> {
    intrinsics.validate()?;
    check_pose(world_from_camera)?;
    check_range(options)
}

/// The first `NaN` or negative depth of an image refused, with its pixel.
fn check_depth_values(depth: &DepthImage<'_>) -> Result<(), WorldError> {
    match depth.depth.iter().position(|d| d.is_nan() || *d < 0.0) {
        Some(i) => Err(WorldError::InvalidDepth {
            u: i % depth.width,
            v: i / depth.width,
            value: depth.depth[i],
        }),
        None => Ok(()),
    }
}

fn check_pose(pose: &Isometry3<f64>) -> Result<(), WorldError> {
    let t = pose.translation.vector;
    let q = pose.rotation.coords;
    if t.iter().chain(q.iter()).all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(WorldError::InvalidPose {
            translation: [t.x, t.y, t.z],
        })
    }
}

fn check_range(options: &InsertOptions) -> Result<Option<f64>, WorldError> {
    match options.max_range {
        Some(r) if !(r.is_finite() && r > 0.0) => Err(WorldError::InvalidParameter {
            name: "max_range",
            value: r,
        }),
        r => Ok(r),
    }
}

/// The voxel keys of the segment `from -> to` (m) in traversal order, end voxel included.
pub fn ray_keys(map: &OccupancyMap, from: &Point3<f64>, to: &Point3<f64>) -> Vec<VoxelKey> {
    let inv = 1.0 / map.resolution();
    let mut keys = Vec::new();
    let _ = walk_voxels::<()>(
        [from.x * inv, from.y * inv, from.z * inv],
        [to.x * inv, to.y * inv, to.z * inv],
        |k, _| {
            keys.push(VoxelKey::new(k[0], k[1], k[2]));
            ControlFlow::Continue(())
        },
    );
    keys
}

#[cfg(test)]
mod tests {
    /// The two-lane ray ends are [`make_ray`]'s, bit for bit.
    #[test]
    fn pair_ends_are_make_rays() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::SmallRng::seed_from_u64(7);
        for _ in 0..20_000 {
            let axis = Vector3::<f64>::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let rot: nalgebra::Matrix3<f64> = *nalgebra::Rotation3::new(axis * 3.0).matrix();
            let origin = Vector3::<f64>::new(
                rng.random_range(-20.0..20.0),
                rng.random_range(-20.0..20.0),
                rng.random_range(-3.0..3.0),
            );
            let d = [rng.random_range(0.1f32..6.0), rng.random_range(0.1f32..6.0)];
            let x: [f64; 2] = [rng.random_range(-0.7..0.7), rng.random_range(-0.7..0.7)];
            let y: f64 = rng.random_range(-0.6..0.6);
            let (range, inv) = (range_of(Some(5.0)), 1.0 / 0.025);
            let made = |l: usize| {
                let d = f64::from(d[l]);
                make_ray(
                    &(rot * Vector3::new(x[l] * d, y * d, d)),
                    &origin,
                    range,
                    inv,
                )
            };
            match pair_ends(d, x, y, &rot, &origin, range, inv) {
                Some(ends) => {
                    for (l, end) in ends.iter().enumerate() {
                        let (r, cut) = made(l);
                        assert!(!cut);
                        assert_eq!(end.map(f64::to_bits), r.end.map(f64::to_bits));
                    }
                }
                None => assert!(made(0).1 || made(1).1 || d.iter().any(|&d| d > 4.9)),
            }
        }
    }

    use super::*;
    use crate::map::{MapParams, Occupancy};
    use proptest::prelude::*;

    fn keys(from: [f64; 3], to: [f64; 3]) -> Vec<[i32; 3]> {
        let mut v = Vec::new();
        let _ = walk_voxels::<()>(from, to, |k, _| {
            v.push(k);
            ControlFlow::Continue(())
        });
        v
    }

    #[test]
    fn scratch_index_is_the_sum_of_the_walks_parts() {
        let mut offs = Vec::new();
        let (b_lo, nb) = ([-3, 2, -1], [3, 2, 4]);
        let grid = ScratchGrid::new(b_lo, nb, &mut offs);
        let mut seen = std::collections::HashSet::new();
        for z in b_lo[2] * 8..(b_lo[2] + nb[2] as i32) * 8 {
            for y in b_lo[1] * 8..(b_lo[1] + nb[1] as i32) * 8 {
                for x in b_lo[0] * 8..(b_lo[0] + nb[0] as i32) * 8 {
                    let i = grid.index([x, y, z]);
                    assert_eq!(i, grid.off_x(x) + grid.off_y(y) + grid.off_z(z));
                    assert!(i < nb.iter().product::<usize>() * 512 && seen.insert(i));
                }
            }
        }
    }

    #[test]
    fn axis_ray_visits_each_voxel_once() {
        let k = keys([0.5, 0.5, 0.5], [4.5, 0.5, 0.5]);
        assert_eq!(k, (0..=4).map(|x| [x, 0, 0]).collect::<Vec<_>>());
        let k = keys([0.5, 0.5, 0.5], [-2.5, 0.5, 0.5]);
        assert_eq!(k, (-3..=0).rev().map(|x| [x, 0, 0]).collect::<Vec<_>>());
        assert_eq!(keys([0.2, 0.3, 0.4], [0.7, 0.1, 0.9]), vec![[0, 0, 0]]);
    }

    proptest! {
        /// The inlined floors are `f64::floor` over the map's coordinates, at and next to the
        /// integers too.
        #[test]
        fn floor_is_the_library_floor(
            x in -1e12f64..1e12,
            xi in -2.1e9f64..2.1e9,
            k in -70_000i64..70_000,
        ) {
            prop_assert_eq!(floor(x), x.floor());
            prop_assert_eq!(floor_i32(xi), xi.floor() as i32);
            let k = k as f64;
            for y in [k, k - 1e-9, k + 1e-9, k.next_up(), k.next_down(), k + 0.5, k - 0.5] {
                prop_assert_eq!(floor(y), y.floor(), "{}", y);
                prop_assert_eq!(floor_i32(y), y.floor() as i32, "{}", y);
            }
        }

        /// A walk re-keyed at any voxel of its segment is bit for bit the walk started there,
        /// and visits exactly the rest of the walk from the start.
        #[test]
        fn rekey_equals_a_walk_started_at_the_key(
            a in proptest::array::uniform3(-20.0f64..20.0),
            b in proptest::array::uniform3(-20.0f64..20.0),
            pick in 0.0f64..1.0,
        ) {
            let k = keys(a, b);
            let i = ((k.len() - 1) as f64 * pick) as usize;
            let (x, y) = (Dda::new(a, b).rekey(k[i]), Dda::at(a, b, k[i]));
            prop_assert_eq!(format!("{x:?}"), format!("{y:?}"));
            // ... and continues the walk from the start exactly: the same remaining keys.
            let mut tail = Vec::new();
            let _ = walk_from::<()>(x, |kk, _| {
                tail.push(kk);
                ControlFlow::Continue(())
            });
            prop_assert_eq!(&tail[..], &k[i..]);
        }

        /// Consecutive voxels are face neighbours, the walk ends in the end voxel, and every
        /// voxel visited is crossed by the segment (its slab intervals overlap).
        #[test]
        fn dda_is_a_connected_exact_cover(
            a in proptest::array::uniform3(-20.0f64..20.0),
            b in proptest::array::uniform3(-20.0f64..20.0),
        ) {
            let k = keys(a, b);
            prop_assert_eq!(k[0], a.map(|c| c.floor() as i32));
            prop_assert_eq!(*k.last().unwrap(), b.map(|c| c.floor() as i32));
            for w in k.windows(2) {
                let d: i32 = (0..3).map(|i| (w[1][i] - w[0][i]).abs()).sum();
                prop_assert_eq!(d, 1);
            }
            for v in &k {
                let (mut t0, mut t1) = (0.0f64, 1.0f64);
                for i in 0..3 {
                    let d = b[i] - a[i];
                    let (lo, hi) = (f64::from(v[i]), f64::from(v[i]) + 1.0);
                    if d.abs() < 1e-12 {
                        prop_assert!(a[i] >= lo - 1e-9 && a[i] <= hi + 1e-9);
                    } else {
                        let (s0, s1) = ((lo - a[i]) / d, (hi - a[i]) / d);
                        t0 = t0.max(s0.min(s1));
                        t1 = t1.min(s0.max(s1));
                    }
                }
                prop_assert!(t0 <= t1 + 1e-9, "voxel {:?} not on segment", v);
            }
        }
    }

    #[test]
    fn occupied_wins_over_free_within_a_frame() {
        // Two rays: one ends in voxel V, the other passes through V further on.
        let mut map = OccupancyMap::new(MapParams::with_resolution(0.1)).unwrap();
        let pts = [Point3::new(0.55, 0.05, 0.05), Point3::new(1.05, 0.05, 0.05)];
        let pose = Isometry3::translation(0.05, 0.0, 0.0);
        let mut ins = Inserter::new();
        let s = ins
            .insert_points(&mut map, &pts, &pose, &InsertOptions::default())
            .unwrap();
        assert_eq!(s.occupied_voxels, 2);
        let k = map.key_of(&Point3::new(0.65, 0.05, 0.05)).unwrap();
        assert_eq!(map.state(k), Occupancy::Occupied);
        assert_eq!(map.log_odds(k), Some(map.model.hit));
        let f = map.key_of(&Point3::new(0.45, 0.05, 0.05)).unwrap();
        assert_eq!(map.log_odds(f), Some(map.model.miss));
    }

    #[test]
    fn clipped_rays_are_free_only() {
        let mut map = OccupancyMap::new(MapParams::with_resolution(0.1)).unwrap();
        let pts = [Point3::new(10.0, 0.05, 0.05)];
        let mut ins = Inserter::new();
        let opts = InsertOptions {
            max_range: Some(1.0),
        };
        let s = ins
            .insert_points(&mut map, &pts, &Isometry3::identity(), &opts)
            .unwrap();
        assert_eq!((s.clipped, s.occupied_voxels), (1, 0));
        assert_eq!(
            map.state_at(&Point3::new(0.55, 0.05, 0.05)),
            Occupancy::Free
        );
        assert_eq!(
            map.state_at(&Point3::new(1.5, 0.05, 0.05)),
            Occupancy::Unknown
        );
    }

    #[test]
    fn nan_depth_is_refused_with_its_pixel() {
        let mut map = OccupancyMap::new(MapParams::default()).unwrap();
        let mut d = vec![1.0f32; 12];
        d[7] = f32::NAN;
        let img = DepthImage::new(4, 3, &d).unwrap();
        let k = PinholeIntrinsics {
            fx: 10.0,
            fy: 10.0,
            cx: 2.0,
            cy: 1.5,
        };
        let e = Inserter::new()
            .insert_depth(
                &mut map,
                &img,
                &k,
                &Isometry3::identity(),
                &InsertOptions::default(),
            )
            .unwrap_err();
        assert!(e.to_string().contains("(3, 1)"), "{e}");
        assert!(map.is_empty());
        assert!(DepthImage::new(4, 4, &d).is_err());
    }
}
