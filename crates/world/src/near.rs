//! The near field of the ray mode, judged voxel by voxel (or a block at once) with the same
//! result as walking every ray.
//!
//! Near the sensor tens to hundreds of rays cross each voxel, and walking all of them is most
//! of a frame's work. Here the rays are binned by direction in the image of a virtual pinhole
//! camera at the sensor origin (the depth camera itself for a depth image, whose rays are
//! binned as they are made, each in its pixel's bin), and each binned ray gets a *skip
//! depth* `z_s` (in the camera's depth `z`, voxel units): the nearest ray end of its tile of
//! [`TILE`] x [`TILE_V`] bins (columns by rows), capped where fewer than [`VOXEL_COST`] rays
//! cross a voxel. The ray is walked from the origin until it is past `Z_A + m`, `m` a voxel's
//! depth extent in the view (at most its diagonal) and a hair more ([`MARGIN_SLACK`]), and
//! from its point at depth `z_s` (a hair nearer) to its end; the voxels it visits in between,
//! and the first voxel of its far walk, whose bit the walk leaves unset, lie at depths from
//! `Z_A` on and begin (their nearest depth) before `z_s`. Those voxels are found by the voxel
//! pass instead: every voxel whose nearest depth is within `Z_A..=Z(v)`, `Z(v)` the largest
//! skip depth of the bins its projection covers (at least the skip depth of each ray
//! crossing it), is judged free when some ray's walk passes through it before its last
//! voxel.
//!
//! The pass goes block by block (8^3 voxels). A block is skipped when no skip depth of its
//! bins reaches it; it is free whole when every bin its projection covers holds rays ending
//! beyond it, each voxel's centre is in a bin (the bounding rectangle of its projection is
//! within the image, or it lies wholly inside the planes bounding the binned rays'
//! directions, [`Slab::cone`]) and it is near enough that the ray of the bin of each voxel's
//! centre passes within 0.45 voxel of the centre (then that ray crosses the voxel's inscribed
//! sphere, well inside it, and ends past it); otherwise its voxels are judged one by one: free
//! when near enough and the ray of the bin of its centre (a depth camera's) ends past it, as
//! in a block, else by testing the rays of the bins the voxel's projection covers against its
//! box (the ray through its centre almost always answers at once).
//!
//! The result is exactly the set of the walks because (1) a box test is only trusted when the
//! segment's parameter interval in the box is wider than [`DELTA`] and its ends are
//! [`DELTA`] away from the segment's: floating-point crossing parameters err by ~1e-15, so the
//! walk is in that box there; undecided cases walk the ray; (2) the walk restarted at
//! `z_s` starts at a point away from every face and computes each crossing
//! parameter from the key alone ([`Dda`]), bit for bit as the walk from the origin; (3) the
//! bins searched for a voxel's rays are those its projection covers, widened by a bin on each
//! side, or for a depth camera (each ray through its pixel's centre) those whose centre is
//! in the projection, give or take [`CENTRE_SLACK`], far more than the rounding; (4) a near
//! walk is skipped only when it would set no bit ([`NearMemo`]: every voxel of its key box
//! left unmarked is one its segment misses by more than [`DELTA`], or one wholly outside the
//! planes of (5), for a depth camera's rays with the top and bottom ones through the bin rows
//! of the memo's chunk of rays, which bound their directions); (5) a cube is left
//! unjudged when it lies wholly outside one of the four planes through the origin that bound
//! the binned rays' directions ([`Slab::cone`]; by more than [`CONE_SLACK`], far more than
//! the rounding): no binned ray's walk visits it (at the frustum's border the bounding
//! rectangle of a voxel's projection still covers bins, whose rays all miss it).

use std::ops::ControlFlow;
use std::sync::atomic::{AtomicU64, Ordering};

use rayon::prelude::*;

use crate::insert::{
    Dda, Origin, RAY_CHUNK, Ray, ScratchGrid, Slabs, floor, floor_i32, get_bit, mark_walk,
    mark_walk_after, par_fill, set_bit, set_bit_owned, walk_voxels,
};
use crate::map::BLOCK_BITS;

/// Depth (voxel units) before which every ray is walked (with the narrowed bins of a depth
/// camera the pass judges the voxels this near cheaper than the walks: 0.5 took fewer
/// instructions than 2 on the benchmark frame and on the 18 frames of the near-field test).
const Z_A: f64 = 0.5;
/// Depth margin of the walked ends, relative: a voxel's depth extent in the view (at most
/// `sqrt(3)`) times `1 + MARGIN_SLACK`, plus `MARGIN_SLACK`.
const MARGIN_SLACK: f64 = 1e-6;
/// Ray-parameter margin of a trusted box test.
const DELTA: f64 = 1e-9;
/// Cost of judging one voxel of the slab, in ray steps (the cost model choosing `z_s`).
const VOXEL_COST: f64 = 6.0;
/// Rays steeper than this cosine to the virtual camera's axis are walked whole.
const MIN_COS: f64 = 0.7;
/// Columns (bins) of the tiles whose nearest ray end is the skip depth of their rays.
const TILE: usize = 8;
/// Rows (bins) of the tiles: fewer than their columns (on the benchmark frame, a camera
/// pitched down at the floor, whose depth changes faster down the image than across it;
/// with far walks from the skip depth itself, 8 x 4 took 189.7 M instructions and 0.71 M
/// branch mispredictions, 8 x 2 193.0 M and 0.69 M, 8 x 8 190.6 M and 0.77 M, 16 x 4
/// 189.0 M and 0.79 M, 16 x 2 190.9 M and 0.77 M, 4 x 4 196.4 M and 0.64 M, 4 x 2 201.0 M
/// and 0.64 M: nearer skip depths make shorter, less mispredicted far walks and more voxels
/// judged).
const TILE_V: usize = 4;
// (A cell of the pyramid's level 1 covers bins of one tile: [`NearScratch::level1_with_skips`].)
const _: () = assert!(TILE.is_multiple_of(2) && TILE_V.is_multiple_of(2));
/// Slack (bins) of the test that the centre of a depth camera's pixel lies in a voxel's
/// projection: far more than the rounding of the rays' directions (~1e-12 bin).
const CENTRE_SLACK: f64 = 1e-3;
/// Slack (voxels) of the test that a cube lies outside the binned rays' directions
/// ([`Slab::cone`]): far more than the rounding of the rays' directions and of the test
/// (~1e-12 voxel at the depths judged).
const CONE_SLACK: f64 = 1e-6;
/// Largest distance (voxels) from a voxel's centre of the ray that proves a block free.
const ACCEPT_OFFSET: f64 = 0.45;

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
    /// Whether each ray goes through its bin's centre (a depth camera's pixels); else it is
    /// anywhere in its bin (a view derived from a cloud).
    pub centred: bool,
}

/// A binned ray of a cloud, in bin order: the depth of its end in the view, rounded to an
/// `f32` (within a relative `2^-24` of it: [`ZR_SLACK`]), and its index (8 bytes; the box
/// tests, which read the ray's end, are few). A depth camera's rays need none: they are in
/// bin order themselves ([`NearScratch::rays_are_bins`]).
#[derive(Clone, Copy, Debug, Default)]
struct Packed {
    zr: f32,
    ray: u32,
}

/// Ray `i`, whose end is at depth `zr` in the view, packed.
#[inline(always)]
fn pack(i: usize, zr: f64) -> Packed {
    Packed {
        zr: zr as f32,
        ray: i as u32,
    }
}

/// Relative slack of a depth compared with a packed ray's ([`Packed::zr`]): far more than
/// the `f32` rounding (`2^-24`).
const ZR_SLACK: f64 = 1e-6;

/// A tile's nearest ray end lowered to `zr` (positive).
#[inline(always)]
fn tile_min(t: &AtomicU64, zr: f64) {
    if zr.to_bits() < t.load(Ordering::Relaxed) {
        t.fetch_min(zr.to_bits(), Ordering::Relaxed);
    }
}

/// The near field's parameters for a view.
struct Params {
    /// Bins.
    n_bins: usize,
    /// Depth margin of the walked ends.
    margin: f64,
    /// Rays ending nearer than this are walked whole.
    z_first: f64,
    /// Largest skip depth.
    z_cap: f64,
}

impl Params {
    /// `None` when the near field would not pay.
    fn of(view: &View) -> Option<Self> {
        let az = view.axes[2];
        let n_bins = view.w.checked_mul(view.h)?;
        if n_bins == 0 || n_bins > (1 << 24) {
            return None;
        }
        // Beyond z_cap fewer than VOXEL_COST bins (rays) cross a voxel: walking is cheaper.
        // A voxel's depth extent in the view: its walked ends' margin.
        let margin =
            (az[0].abs() + az[1].abs() + az[2].abs()) * (1.0 + MARGIN_SLACK) + MARGIN_SLACK;
        let z_first = Z_A + 2.0 * margin + 1.0;
        let z_cap = (view.fu * view.fv / VOXEL_COST).sqrt();
        if z_cap.is_nan() || z_cap <= z_first {
            return None;
        }
        Some(Self {
            n_bins,
            margin,
            z_first,
            z_cap,
        })
    }
}

/// Bins a depth camera's rays as they are made ([`NearScratch::camera`]).
#[derive(Clone, Copy)]
pub(crate) struct CameraBinner<'a> {
    o: [f64; 3],
    az: [f64; 3],
    z_first: f64,
    /// Whether some pixel's direction is near [`MIN_COS`] or steeper (else no ray is: the
    /// test is left out).
    steep: bool,
    /// Tiles per row.
    tw: usize,
    tile: &'a [AtomicU64],
}

/// A depth camera's near-field buffers, split between the chunks of its ray creation: per
/// ray (from a chunk's first ray) and per pixel (from its first pixel).
pub(crate) struct CameraRays<'a> {
    zr: &'a mut [f64],
    tile_of: &'a mut [u32],
    /// Per pixel: the index of the first ray of its pixel or after.
    start: &'a mut [u32],
    /// Per pixel: the pyramid's entry of its bin (level 0), but its skip depth.
    mip: &'a mut [[f32; 3]],
}

impl CameraRays<'_> {
    /// The first `rays` rays and `pixels` pixels, and the rest.
    pub(crate) fn split(self, rays: usize, pixels: usize) -> (Self, Self) {
        let (zr0, zr1) = self.zr.split_at_mut(rays);
        let (t0, t1) = self.tile_of.split_at_mut(rays);
        let (s0, s1) = self.start.split_at_mut(pixels);
        let (m0, m1) = self.mip.split_at_mut(pixels);
        (
            CameraRays {
                zr: zr0,
                tile_of: t0,
                start: s0,
                mip: m0,
            },
            CameraRays {
                zr: zr1,
                tile_of: t1,
                start: s1,
                mip: m1,
            },
        )
    }

    /// The first `rays` rays and `pixels` pixels only (a chunk's: the compiler then knows
    /// every buffer's length, no bounds check per ray).
    #[inline(always)]
    pub(crate) fn fit(&mut self, rays: usize, pixels: usize) {
        self.zr = &mut std::mem::take(&mut self.zr)[..rays];
        self.tile_of = &mut std::mem::take(&mut self.tile_of)[..rays];
        self.start = &mut std::mem::take(&mut self.start)[..pixels];
        self.mip = &mut std::mem::take(&mut self.mip)[..pixels];
    }

    /// Pixel `k` (of the chunk), whose rays (none or one) are from ray `i` on (of the
    /// frame): its bin's offset (its pyramid entry is written by [`Self::empty`] or
    /// [`CameraBinner::bin`]).
    #[inline(always)]
    pub(crate) fn pixel(&mut self, k: usize, i: usize) {
        self.start[k] = i as u32;
    }

    /// Pixel `k` (of the chunk) has no ray: its bin's pyramid entry empty.
    #[inline(always)]
    pub(crate) fn empty(&mut self, k: usize) {
        self.mip[k] = [-1.0; 3];
    }
}

impl CameraBinner<'_> {
    /// Bins ray `j` of `out`, ending at `end`, of pixel `(u, v)` (pixel `k` of `out`, its
    /// pyramid entry written either way): as
    /// [`NearScratch::plan`] bins a ray, its bin the pixel's (the bin of the direction of the
    /// pixel's centre), and its bin's pyramid entry as [`NearScratch::pyramid`] makes it (but
    /// the skip depth); a ray left unbinned has depth `NaN` (its pixel's bin holds it: the
    /// passes over a bin's rays skip it).
    #[inline(always)]
    pub(crate) fn bin(
        &self,
        out: &mut CameraRays<'_>,
        j: usize,
        end: [f64; 3],
        (u, v): (usize, usize),
        k: usize,
    ) {
        let o = self.o;
        let d = [end[0] - o[0], end[1] - o[1], end[2] - o[2]];
        self.bin_at(out, j, (dot(&d, &self.az), &d), (u, v), k);
    }

    /// [`Self::bin`] for two rays of consecutive pixels (`k`, `k + 1` of `out`; `(u, v)`,
    /// `(u + 1, v)`), `j` and `j + 1`: their depths in two lanes.
    #[inline(always)]
    pub(crate) fn bin2(
        &self,
        out: &mut CameraRays<'_>,
        j: usize,
        ends: &[[f64; 3]; 2],
        (u, v): (usize, usize),
        k: usize,
    ) {
        let o = self.o;
        let d = |l: usize| [ends[l][0] - o[0], ends[l][1] - o[1], ends[l][2] - o[2]];
        let d = [d(0), d(1)];
        let zr = [dot(&d[0], &self.az), dot(&d[1], &self.az)];
        self.bin_at(out, j, (zr[0], &d[0]), (u, v), k);
        self.bin_at(out, j + 1, (zr[1], &d[1]), (u + 1, v), k + 1);
    }

    /// [`Self::bin`] of a ray whose end is at depth `zr` in the view and `d` from the origin.
    #[inline(always)]
    fn bin_at(
        &self,
        out: &mut CameraRays<'_>,
        j: usize,
        (zr, d): (f64, &[f64; 3]),
        (u, v): (usize, usize),
        k: usize,
    ) {
        if !(zr > self.z_first && (!self.steep || zr * zr >= MIN_COS * MIN_COS * dot(d, d))) {
            out.zr[j] = f64::NAN;
            out.empty(k);
            return;
        }
        out.zr[j] = zr;
        let ti = (v / TILE_V) * self.tw + u / TILE;
        out.tile_of[j] = ti as u32;
        tile_min(&self.tile[ti], zr);
        // (One ray per pixel: its bin's largest and smallest ray end.)
        out.mip[k] = [zr as f32 + 0.01, zr as f32 - 0.01, -1.0];
    }
}

/// What the binning found in one chunk of rays.
#[derive(Clone, Copy, Debug)]
struct Chunk {
    /// Rays binned.
    binned: usize,
    /// The bins of its first and last binned rays.
    first: u32,
    last: u32,
    /// Whether its binned rays come in bin order.
    sorted: bool,
}

impl Default for Chunk {
    fn default() -> Self {
        Self {
            binned: 0,
            first: 0,
            last: 0,
            sorted: true,
        }
    }
}

/// The near field of one frame.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Slab {
    view: View,
    /// The largest skip depth.
    z_max: f64,
    /// Depth margin of the walked ends: more than a voxel's depth extent.
    pub(crate) margin: f64,
    /// Depth up to which a block can be proved free whole.
    z_accept: f64,
    /// Largest skip depth: a tile's nearest ray end is capped there.
    z_cap: f64,
    /// The four planes through the origin bounding the binned rays' directions (the
    /// outermost bins' centres for a depth camera, the image's edges for a cloud's view), in
    /// the world frame: a point `p` (voxel units, from the origin) is inside when
    /// `n . p >= 0` for each normal `n`.
    cone: [[f64; 3]; 4],
    /// Per plane: the sum of its normal's absolute components (a cube of side `s` reaches
    /// `s / 2` times it beyond its centre along the normal) and the slack of the test.
    cone_pad: [(f64, f64); 4],
}

impl Slab {
    /// The largest skip depth.
    pub(crate) fn z_cap(&self) -> f64 {
        self.z_cap
    }
}

/// Workspace of the near field, reused across frames.
#[derive(Debug, Default)]
pub(crate) struct NearScratch {
    /// Per ray: the depth of its end in the view, `NaN` when it is walked whole.
    pub(crate) zr: Vec<f64>,
    /// Per binned ray: its tile (whose skip depth is the ray's: [`NearScratch::skip_depth_in`]).
    pub(crate) tile_of: Vec<u32>,
    bin: Vec<u32>,
    /// Per bin: the index of its first ray in bin order (of `packed`; of the rays
    /// themselves when `rays_are_bins`).
    start: Vec<u32>,
    /// The binned rays in bin order (a cloud's; a depth camera's rays are in pixel order,
    /// their bins': `rays_are_bins`).
    packed: Vec<Packed>,
    /// Whether the rays are in bin order (a depth camera's, binned as they were made, one
    /// per pixel, those walked whole `NaN` in `zr`): no `packed`.
    rays_are_bins: bool,
    /// Per tile: the nearest ray end (the bits of a positive float; infinite when none).
    pub(crate) tile: Vec<AtomicU64>,
    /// Per chunk of rays: what the binning found.
    chunks: Vec<Chunk>,
    /// Per chunk of rays: its binned rays.
    counts: Vec<usize>,
    /// Pyramid over the bins, level 0 per bin: the largest ray-end depth, the smallest (-1
    /// where a bin holds no ray) and the largest skip depth (-1 where none; a depth
    /// camera's level 0 leaves it -1: [`NearScratch::level0_skips`]), each rounded outward.
    mip: Vec<[f32; 3]>,
    levels: Vec<(usize, usize, usize)>,
    /// Whether level 0 of the pyramid holds the bins' skip depths (else, a depth camera's,
    /// only level 1 and up: queries read level 1 and up, [`Self::query`]).
    level0_skips: bool,
}

/// `x as usize` for a float in `0..2^32` (a bin, a tile; saturating above): through `u32`,
/// three instructions where the conversion to `usize` takes fourteen.
#[inline(always)]
fn idx(x: f64) -> usize {
    x as u32 as usize
}

/// `i as f64` for an index below `2^32` (a bin, a tile).
#[inline(always)]
fn fidx(i: usize) -> f64 {
    f64::from(i as u32)
}

#[inline(always)]
fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The planes bounding the binned rays' directions in `view` (see [`Slab::cone`]), their
/// normals' absolute sums and the slack of a test against them: [`CONE_SLACK`] times the
/// normal's length.
fn cone(view: &View) -> ([[f64; 3]; 4], [(f64, f64); 4]) {
    cone_of_rows(view, (0, view.h - 1))
}

/// [`cone`] of the binned rays of the bin rows `first..=last` only.
fn cone_of_rows(view: &View, (first, last): (usize, usize)) -> ([[f64; 3]; 4], [(f64, f64); 4]) {
    let [ax, ay, az] = view.axes;
    // A depth camera's rays go through its pixels' centres; a cloud's anywhere in a bin.
    let inset = if view.centred { 0.5 } else { 0.0 };
    let (u_lo, u_hi) = (
        view.x0 + inset / view.fu,
        view.x0 + (fidx(view.w) - inset) / view.fu,
    );
    let (v_lo, v_hi) = (
        view.y0 + (fidx(first) + inset) / view.fv,
        view.y0 + (fidx(last + 1) - inset) / view.fv,
    );
    // x - u_lo z >= 0, u_hi z - x >= 0, and the same for y.
    let plane = |s: f64, e: &[f64; 3], k: f64| [0, 1, 2].map(|a| s * e[a] - s * k * az[a]);
    let cone = [
        plane(1.0, &ax, u_lo),
        plane(-1.0, &ax, u_hi),
        plane(1.0, &ay, v_lo),
        plane(-1.0, &ay, v_hi),
    ];
    let pad = cone.map(|n| {
        (
            n[0].abs() + n[1].abs() + n[2].abs(),
            CONE_SLACK * dot(&n, &n).sqrt(),
        )
    });
    (cone, pad)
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
    /// Reserves the buffers for frames of up to `rays` rays.
    pub(crate) fn reserve(&mut self, rays: usize) {
        let bins = 2 * rays + 1024;
        let more = |len: usize, want: usize| want.saturating_sub(len);
        self.zr.reserve(more(self.zr.len(), rays));
        self.tile_of.reserve(more(self.tile_of.len(), rays));
        self.bin.reserve(more(self.bin.len(), rays));
        self.packed.reserve(more(self.packed.len(), rays));
        self.start.reserve(more(self.start.len(), bins + 1));
        self.tile
            .reserve(more(self.tile.len(), bins / (TILE * TILE_V) + 64));
        self.mip.reserve(more(self.mip.len(), 2 * bins + 64));
        let chunks = rays.div_ceil(RAY_CHUNK);
        self.chunks.reserve(more(self.chunks.len(), chunks));
        self.counts.reserve(more(self.counts.len(), chunks));
        self.levels.reserve(more(self.levels.len(), 64));
    }

    /// Bins the rays of a frame and chooses the slab; `None` (every ray walked whole) when
    /// the near field would not pay. `view` is the depth camera's, or `None` to derive one
    /// from the rays' mean direction.
    ///
    /// With `prebinned` the rays are a depth camera's (`view`), binned as they were made
    /// ([`NearScratch::camera`]).
    pub(crate) fn plan(
        &mut self,
        o: [f64; 3],
        rays: &[Ray],
        view: Option<View>,
        prebinned: bool,
    ) -> Option<Slab> {
        let view = match view {
            Some(v) => v,
            None => derive_view(o, rays)?,
        };
        let Params {
            n_bins,
            margin,
            z_first,
            z_cap,
        } = Params::of(&view)?;
        if !prebinned {
            self.rays_are_bins = false;
            self.bin_rays(o, rays, &view, z_first);
        }
        let tile = &self.tile;
        // Skip depths: the nearest ray end of the tile, capped.
        let skip = |t: &AtomicU64| f64::from_bits(t.load(Ordering::Relaxed)).min(z_cap);
        let z_max = tile
            .iter()
            .filter(|t| t.load(Ordering::Relaxed) != f64::INFINITY.to_bits())
            .map(skip)
            .fold(f64::NEG_INFINITY, f64::max);
        if z_max == f64::NEG_INFINITY {
            return None;
        }
        // A block is free whole when the ray of each voxel centre's bin passes within
        // ACCEPT_OFFSET of the centre: at depth z it is at most z * spread off.
        let spread = (1.0 / (view.fu * view.fu) + 1.0 / (view.fv * view.fv)).sqrt()
            * if view.centred { 0.5 } else { 1.0 };
        let z_accept = ACCEPT_OFFSET / spread;
        if !prebinned {
            self.sort_bins(rays, n_bins);
        }
        self.pyramid(&view, prebinned, z_cap);
        let (cone, cone_pad) = cone(&view);
        Some(Slab {
            view,
            margin,
            z_max,
            z_accept,
            z_cap,
            cone,
            cone_pad,
        })
    }

    /// The buffers of a frame's `n` rays and of the tiles, resized without clearing (every
    /// entry is written).
    fn size(&mut self, view: &View, n: usize) {
        self.zr.resize(n, f64::NAN);
        self.tile_of.resize(n, 0);
        let n_tiles = view.w.div_ceil(TILE) * view.h.div_ceil(TILE_V);
        // (A positive float's bits order as the float: the minimum is an integer minimum.)
        self.tile.clear();
        self.tile
            .resize_with(n_tiles, || AtomicU64::new(f64::INFINITY.to_bits()));
    }

    /// Sizes the buffers for a depth camera's `n` rays (`view` its camera, `o` the origin)
    /// that its ray creation bins on the way: the binner and the buffers it fills, per ray
    /// (in pixel order) and per pixel (the bins' offsets: each ray is in its pixel's bin, the
    /// bin whose centre it goes through). `None` when the near field would not pay.
    pub(crate) fn camera(
        &mut self,
        o: [f64; 3],
        view: &View,
        n: usize,
    ) -> Option<(CameraBinner<'_>, CameraRays<'_>)> {
        let Params {
            n_bins, z_first, ..
        } = Params::of(view)?;
        self.size(view, n);
        self.start.resize(n_bins + 1, 0);
        self.start[n_bins] = n as u32;
        self.size_pyramid(view);
        // The largest tangents of the pixels' directions (their centres'); a ray's cosine is
        // its pixel's but for the rounding (~1e-15), far less than the 1 % spared.
        let tan =
            |t0: f64, f: f64, n: usize| (t0 + 0.5 / f).abs().max((t0 + (fidx(n) - 0.5) / f).abs());
        let (tx, ty) = (tan(view.x0, view.fu, view.w), tan(view.y0, view.fv, view.h));
        // (`NaN`: steep.)
        let flat = 1.0 / (1.0 + tx * tx + ty * ty) >= 1.01 * MIN_COS * MIN_COS;
        let steep = !flat;
        let binner = CameraBinner {
            o,
            az: view.axes[2],
            z_first,
            steep,
            tw: view.w.div_ceil(TILE),
            tile: &self.tile,
        };
        self.rays_are_bins = true;
        let rays = CameraRays {
            zr: &mut self.zr,
            tile_of: &mut self.tile_of,
            start: &mut self.start[..n_bins],
            mip: &mut self.mip[..n_bins],
        };
        Some((binner, rays))
    }

    /// Bins the rays and finds the tiles' nearest ray ends, in parallel (a VGA frame has
    /// 300 k rays), and per chunk of rays whether its binned rays come in bin order.
    fn bin_rays(&mut self, o: [f64; 3], rays: &[Ray], view: &View, z_first: f64) {
        let [ax, ay, az] = view.axes;
        let n = rays.len();
        self.size(view, n);
        self.bin.resize(n, u32::MAX);
        self.chunks.resize(n.div_ceil(RAY_CHUNK), Chunk::default());
        let tw = view.w.div_ceil(TILE);
        let tile = &self.tile;
        rays.par_chunks(RAY_CHUNK)
            .zip(self.zr.par_chunks_mut(RAY_CHUNK))
            .zip(self.bin.par_chunks_mut(RAY_CHUNK))
            .zip(self.tile_of.par_chunks_mut(RAY_CHUNK))
            .zip(self.chunks.par_iter_mut())
            .for_each(|((((rays, zrs), bins), tiles), chunk)| {
                *chunk = Chunk::default();
                for (((r, zr_out), bin_out), tile_out) in rays.iter().zip(zrs).zip(bins).zip(tiles)
                {
                    (*zr_out, *bin_out) = (f64::NAN, u32::MAX);
                    let d = [r.end[0] - o[0], r.end[1] - o[1], r.end[2] - o[2]];
                    let zr = dot(&d, &az);
                    if !(zr > z_first && zr * zr >= MIN_COS * MIN_COS * dot(&d, &d)) {
                        continue;
                    }
                    let u = floor((dot(&d, &ax) / zr - view.x0) * view.fu);
                    let v = floor((dot(&d, &ay) / zr - view.y0) * view.fv);
                    if !(u >= 0.0 && v >= 0.0 && u < fidx(view.w) && v < fidx(view.h)) {
                        continue;
                    }
                    let (u, v) = (idx(u), idx(v));
                    let b = (v * view.w + u) as u32;
                    (*zr_out, *bin_out) = (zr, b);
                    chunk.sorted &= chunk.binned == 0 || b >= chunk.last;
                    chunk.first = if chunk.binned == 0 { b } else { chunk.first };
                    chunk.last = b;
                    chunk.binned += 1;
                    let ti = (v / TILE_V) * tw + u / TILE;
                    *tile_out = ti as u32;
                    tile_min(&tile[ti], zr);
                }
            });
    }

    /// The binned rays in bin order (`packed`) and the offsets of the bins (`start`): in
    /// parallel when the chunks of rays are in bin order one after the other (a depth
    /// image), else a serial counting sort.
    fn sort_bins(&mut self, rays: &[Ray], n_bins: usize) {
        let mut sorted = true;
        let mut last = 0;
        for c in self.chunks.iter().filter(|c| c.binned > 0) {
            sorted &= c.sorted && c.first >= last;
            last = c.last;
        }
        let binned: usize = self.chunks.iter().map(|c| c.binned).sum();
        self.packed.resize(binned, Packed::default());
        self.start.resize(n_bins + 1, 0);
        if sorted {
            self.counts.clear();
            self.counts.extend(self.chunks.iter().map(|c| c.binned));
            let (bin, zr) = (&self.bin, &self.zr);
            par_fill(
                &mut self.packed[..],
                &self.counts,
                (0, 0),
                &|chunk, _, out: &mut [Packed]| {
                    let first = chunk * RAY_CHUNK;
                    let rays_in = first..(first + RAY_CHUNK).min(rays.len());
                    let binned_in = rays_in.filter(|&i| bin[i] != u32::MAX);
                    for (i, slot) in binned_in.zip(out) {
                        *slot = pack(i, zr[i]);
                    }
                },
            );
            // start[b]: the binned rays in bins before b.
            let (packed, bin) = (&self.packed, &self.bin);
            let bin_of = |p: &Packed| bin[p.ray as usize];
            self.start
                .par_chunks_mut(RAY_CHUNK)
                .enumerate()
                .for_each(|(c, starts)| {
                    let b0 = (c * RAY_CHUNK) as u32;
                    let mut j = packed.partition_point(|p| bin_of(p) < b0);
                    for (b, s) in (b0..).zip(starts) {
                        while j < packed.len() && bin_of(&packed[j]) < b {
                            j += 1;
                        }
                        *s = j as u32;
                    }
                });
            return;
        }
        self.start.fill(0);
        for &b in &self.bin {
            if b != u32::MAX {
                self.start[b as usize + 1] += 1;
            }
        }
        for i in 0..n_bins {
            self.start[i + 1] += self.start[i];
        }
        // Fill with a moving cursor per bin (start[b] advanced, then restored).
        for (i, &b) in self.bin.iter().enumerate() {
            if b == u32::MAX {
                continue;
            }
            let slot = &mut self.start[b as usize];
            self.packed[*slot as usize] = pack(i, self.zr[i]);
            *slot += 1;
        }
        for i in (1..=n_bins).rev() {
            self.start[i] = self.start[i - 1];
        }
        self.start[0] = 0;
    }

    /// The pyramid's levels (level 0: per bin; each level halves the last) and its size.
    fn size_pyramid(&mut self, view: &View) {
        self.levels.clear();
        let (mut w, mut h, mut off) = (view.w, view.h, 0);
        self.levels.push((off, w, h));
        while w > 1 || h > 1 {
            off += w * h;
            (w, h) = (w.div_ceil(2), h.div_ceil(2));
            self.levels.push((off, w, h));
        }
        self.mip.resize(off + 1, [0.0; 3]);
    }

    /// The pyramid over the bins, in parallel over the bins and the rows. With `prebinned`
    /// its level 0 was made as the rays were binned ([`CameraBinner::bin`]) but for the skip
    /// depths: those of the bins' tiles (`z_cap` the skip depths' cap), as its rays'.
    fn pyramid(&mut self, view: &View, prebinned: bool, z_cap: f64) {
        let n_bins = view.w * view.h;
        if prebinned {
            self.level1_with_skips(view, z_cap);
            self.upper_levels(2);
        } else {
            self.size_pyramid(view);
            self.level0_skips = true;
            self.level0(n_bins, z_cap);
            self.upper_levels(1);
        }
    }

    /// A prebinned pyramid's level 1 from level 0 and the skip depths of the bins' tiles
    /// (`z_cap` their cap), level 0's own skip depths left unwritten (-1) but for an image
    /// of one bin ([`NearScratch::level0_skips`]): one pass over level 0, in parallel over
    /// the rows of level 1 (each from two rows of level 0).
    fn level1_with_skips(&mut self, view: &View, z_cap: f64) {
        let (tile, tw) = (&self.tile, view.w.div_ceil(TILE));
        let (w0, h0) = (view.w, view.h);
        let skips = |v: usize, row: &mut [[f32; 3]]| {
            // (Per tile its skip depth once, then its bins' in the row.)
            let tiles = &tile[(v / TILE_V) * tw..][..tw];
            for (bins, t) in row.chunks_mut(TILE).zip(tiles) {
                let t = f64::from_bits(t.load(Ordering::Relaxed));
                let skip = t.min(z_cap) as f32 + 0.01;
                for m in bins {
                    // (A bin holding a ray: a positive ray end.)
                    m[2] = if m[0] > 0.0 { skip } else { m[2] };
                }
            }
        };
        let Some(&(off1, w1, h1)) = self.levels.get(1) else {
            self.level0_skips = true;
            self.mip[..w0 * h0]
                .par_chunks_mut(w0)
                .enumerate()
                .for_each(|(v, row)| skips(v, row));
            return;
        };
        // Level 0's skip depths are not written (queries read level 1 and up): a cell of
        // level 1 covers bins of one tile (whose sides are even), its skip depth the tile's
        // when one of them holds a ray (a positive ray end), else -1, as the largest of
        // theirs would be.
        self.level0_skips = false;
        let (below, next) = self.mip.split_at_mut(off1);
        next[..w1 * h1]
            .par_chunks_mut(w1)
            .zip(below[..w0 * h0].par_chunks(2 * w0))
            .enumerate()
            .for_each(|(v, (row, pair))| {
                let two = pair.len() > w0;
                // (A missing second row or column: the first again, the same extremes.)
                let r0 = &pair[..w0];
                let r1 = if two { &pair[w0..2 * w0] } else { r0 };
                let tiles = &tile[(2 * v / TILE_V) * tw..][..tw];
                let skip = |u: usize| {
                    let t = f64::from_bits(tiles[u / (TILE / 2)].load(Ordering::Relaxed));
                    t.min(z_cap) as f32 + 0.01
                };
                let with_skip =
                    |u: usize, m: [f32; 3]| [m[0], m[1], if m[0] > 0.0 { skip(u) } else { -1.0 }];
                // (Pairs of columns as exact chunks: no bounds checks; an odd last column
                // alone, its own pair.)
                let pairs = r0.chunks_exact(2).zip(r1.chunks_exact(2));
                for (u, (cell, (p0, p1))) in row.iter_mut().zip(pairs).enumerate() {
                    let m = combine(combine(p0[0], p0[1]), combine(p1[0], p1[1]));
                    *cell = with_skip(u, m);
                }
                if w0 % 2 == 1 {
                    row[w1 - 1] = with_skip(w1 - 1, combine(r0[w0 - 1], r1[w0 - 1]));
                }
            });
    }

    /// The pyramid's level 0 from the binned rays.
    fn level0(&mut self, n_bins: usize, z_cap: f64) {
        let (packed, start, tile_of, tile) = (&self.packed, &self.start, &self.tile_of, &self.tile);
        let skip = |t: u32| f64::from_bits(tile[t as usize].load(Ordering::Relaxed)).min(z_cap);
        self.mip[..n_bins]
            .par_chunks_mut(RAY_CHUNK)
            .enumerate()
            .for_each(|(c, cells)| {
                for (b, m) in (c * RAY_CHUNK..).zip(cells) {
                    let rays_in = &packed[start[b] as usize..start[b + 1] as usize];
                    *m = [-1.0, f32::INFINITY, -1.0];
                    // (A depth camera's rays left unbinned are among them, at -inf.)
                    for p in rays_in.iter().filter(|p| p.zr > f32::NEG_INFINITY) {
                        m[0] = m[0].max(p.zr + 0.01);
                        m[1] = m[1].min(p.zr - 0.01);
                        m[2] = m[2].max(skip(tile_of[p.ray as usize]) as f32 + 0.01);
                    }
                    if m[1] == f32::INFINITY {
                        m[1] = -1.0;
                    }
                }
            });
    }

    /// The pyramid's levels from level `first` on (each from the one below).
    fn upper_levels(&mut self, first: usize) {
        for l in first..self.levels.len() {
            let (off0, w0, h0) = self.levels[l - 1];
            let (off1, w1, _) = self.levels[l];
            let (done, next) = self.mip.split_at_mut(off1);
            let below = &done[off0..];
            next[..w1 * self.levels[l].2]
                .par_chunks_mut(w1)
                .enumerate()
                .for_each(|(v, row)| {
                    // (A missing second row or column: the first again, the same extremes.)
                    let r0 = &below[2 * v * w0..][..w0];
                    let r1 = if 2 * v + 1 < h0 {
                        &below[(2 * v + 1) * w0..][..w0]
                    } else {
                        r0
                    };
                    for (u, cell) in row.iter_mut().enumerate() {
                        let (a, b) = (2 * u, (2 * u + 1).min(w0 - 1));
                        *cell = combine(combine(r0[a], r0[b]), combine(r1[a], r1[b]));
                    }
                });
        }
    }

    /// The bin rows (first and last) of the rays `rays` when the rays are in bin order
    /// themselves (a depth camera's, [`NearScratch::rays_are_bins`]), else `None`.
    pub(crate) fn rows_of(
        &self,
        slab: &Slab,
        rays: std::ops::Range<usize>,
    ) -> Option<(usize, usize)> {
        if !self.rays_are_bins || rays.is_empty() {
            return None;
        }
        // The bin of ray i: the last whose first ray is at or before i.
        let bin = |i: usize| self.start.partition_point(|&s| s as usize <= i) - 1;
        let w = slab.view.w;
        Some((bin(rays.start) / w, bin(rays.end - 1) / w))
    }

    /// The skip depth of a binned ray of tile `t` ([`NearScratch::tile_of`]): the tile's
    /// nearest ray end (`tile`: [`NearScratch::tile`], the slice copied out of the workspace
    /// once per chunk of rays, not reloaded per ray), capped at `z_cap` ([`Slab::z_cap`]).
    #[inline(always)]
    pub(crate) fn skip_depth_in(tile: &[AtomicU64], z_cap: f64, t: u32) -> f64 {
        // (No NaN: a positive or infinite nearest end, a finite cap; a plain comparison.)
        let z = f64::from_bits(tile[t as usize].load(Ordering::Relaxed));
        if z < z_cap { z } else { z_cap }
    }

    /// Walks the near-field ends of a binned ray (`zr`: its end's depth in the view, `zs`
    /// its skip depth): from depth `zs` (a hair nearer) to the end (the first voxel's bit left to the
    /// voxel pass: see the module docs), with the occupied bit of its end unless it was cut
    /// at the maximum range (`clipped`; nor again when the chunk's last ray to set one ended
    /// in the same voxel, [`NearMemo`]), then from the origin to
    /// `Z_A + margin` (the near walk's memo decides from the bits set so far, whatever
    /// their order: [`NearMemo`]).
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn mark_ends(
        origin: Origin,
        (r, clipped): (&Ray, bool),
        (zr, zs): (f64, f64),
        margin: f64,
        grid: &ScratchGrid,
        free: &[AtomicU64],
        occ: &[AtomicU64],
        memo: &mut NearMemo,
    ) {
        let o = origin.at;
        // (The walk's state made only where walked: most far walks set no bit, most near
        // walks are skipped.)
        let end = [
            floor_i32(r.end[0]),
            floor_i32(r.end[1]),
            floor_i32(r.end[2]),
        ];
        // (A reciprocal: the parameters err by an ulp, far less than the margins' slack.)
        let inv_zr = 1.0 / zr;
        let t_stop = (Z_A + margin) * inv_zr;
        let d = [r.end[0] - o[0], r.end[1] - o[1], r.end[2] - o[2]];
        // (The far end first, then the near: the bits' union is the same in any order.)
        // (A hair nearer than `zs`: the voxels skipped begin, their nearest depth, before
        // it by far more than the rounding of the depths.)
        let t_r = (zs - MARGIN_SLACK) * inv_zr;
        if t_r < 1.0 {
            // (The first point tried is almost always inside a voxel: the retries, and the
            // step between them, out of line.)
            let key = match inside_key(o, d, t_r) {
                Some(k) => k,
                None => restart_key(origin, end, d, t_r, grid, free),
            };
            // The voxel of a point at depth `zs` (or a hair nearer) begins before `zs`, far
            // beyond `Z_A`: the voxel pass judges it (its bins hold this ray's, whose skip
            // depth is `zs`), its bit is left to it; so with fewer than two steps left the
            // walk sets no bit (the last voxel's is not its).
            // (Integers: one step or none left when their squares sum to at most 1.)
            let sq = |a: usize| {
                let t = i64::from(end[a] - key[a]);
                t * t
            };
            if sq(0) + sq(1) + sq(2) > 1 {
                mark_walk_after(&Dda::unkeyed(o, r.end).rekey(key), grid, free);
            }
        }
        // (Not again for the end voxel of the chunk's last ray that set one: neighbouring
        // pixels' rays mostly end in the same voxel.)
        if !clipped && end != memo.last_end {
            set_bit(occ, grid.index_by_tables(end));
            memo.last_end = end;
        }
        memo.near_walk(origin, &r.end, t_stop, d, grid, free);
    }

    /// Judges the voxels within the key box `lo..=hi` that some binned ray skips (see the
    /// module docs), block by block, setting the free bit of those some binned ray's walk
    /// passes through before its last voxel; the number of voxels judged (one by one:
    /// neither occupied nor already marked free by a walk; or in blocks proved free whole).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn judge(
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
        // Half extents of a voxel in the view's frame.
        let h = r.map(|row| 0.5 * (row[0].abs() + row[1].abs() + row[2].abs()));
        let b_lo = lo.map(|c| c >> BLOCK_BITS);
        let b_hi = hi.map(|c| c >> BLOCK_BITS);
        let nb = [0, 1, 2].map(|a| (b_hi[a] - b_lo[a] + 1) as usize);
        // Per level of the cubes' children (their parent's side 2, 4, 8), per child: its
        // centre from its parent's in the view's frame, a quarter of the parent's side
        // along each axis (+ or -, as the child's bits).
        // And likewise its distances from the planes bounding the binned rays' directions.
        let mut child_offs = [[[0.0; 3]; 8]; BLOCK_BITS as usize];
        let mut cone_offs = [[[0.0; 4]; 8]; BLOCK_BITS as usize];
        for l in 0..BLOCK_BITS as usize {
            let q = f64::from(1u32 << l) * 0.5;
            for child in 0..8 {
                let delta = [0, 1, 2].map(|a| if child >> a & 1 == 1 { q } else { -q });
                child_offs[l][child] = [dot(&r[0], &delta), dot(&r[1], &delta), dot(&r[2], &delta)];
                cone_offs[l][child] = slab.cone.map(|n| dot(&n, &delta));
            }
        }
        let pass = Pass {
            scratch: self,
            o,
            rays,
            slab,
            grid,
            free,
            occ,
            h,
            child_offs,
            cone_offs,
        };
        (0..nb[0] * nb[1] * nb[2])
            .into_par_iter()
            .map(|bi| {
                let bc = [
                    b_lo[0] + (bi % nb[0]) as i32,
                    b_lo[1] + ((bi / nb[0]) % nb[1]) as i32,
                    b_lo[2] + (bi / (nb[0] * nb[1])) as i32,
                ];
                let k0 = bc.map(|c| c << BLOCK_BITS);
                let half = 0.5 * f64::from(1u32 << BLOCK_BITS);
                let centre = [0, 1, 2].map(|a| f64::from(k0[a]) + half);
                let rel = [0, 1, 2].map(|a| centre[a] - o[a]);
                let c = (pass.to_view(centre), slab.cone.map(|n| dot(&n, &rel)));
                pass.cube::<false>(
                    k0,
                    c,
                    BLOCK_BITS,
                    (false, f64::INFINITY, (0, false)),
                    NO_PARENT,
                )
            })
            .sum()
    }

    /// Whether the ray of the bin of the direction of `c` (a point in the view's frame, in
    /// front of it; a depth camera's rays, one through each bin's centre) ends beyond the
    /// depth `z` by more than 0.01 voxel (the pyramid's rounding outward: far more than the
    /// depths' rounding); false when the direction is outside the image or its bin holds no
    /// binned ray.
    #[inline(always)]
    fn centre_ray_beyond(&self, view: &View, c: &[f64; 3], z: f64) -> bool {
        let iz = 1.0 / c[2];
        let u = (c[0] * iz - view.x0) * view.fu;
        let v = (c[1] * iz - view.y0) * view.fv;
        // (Branch-free: `&`, not `&&`.)
        if !((u >= 0.0) & (u < fidx(view.w)) & (v >= 0.0) & (v < fidx(view.h))) {
            return false;
        }
        let b = idx(v) * view.w + idx(u);
        let i = self.start[b] as usize;
        // (`NaN` for a ray walked whole: not beyond.)
        i < self.start[b + 1] as usize && self.zr[i] > z + 0.01
    }

    /// The bins (widened by one on each side) that the projection `t` of a box in front of
    /// the view ([`project`]) covers, within the image; `None` when it misses the image.
    #[inline(always)]
    fn bins_of(&self, view: &View, t: &Proj) -> Option<Bins> {
        let axis = |(tmin, tmax): (f64, f64), t0: f64, f: f64, n: usize| {
            let (a, b) = if view.centred {
                // Rays through bin centres, and voxel centres in bins, are in the bins of
                // the projection, give or take the rounding (CENTRE_SLACK is far more).
                (
                    floor((tmin - t0) * f - CENTRE_SLACK),
                    floor((tmax - t0) * f + CENTRE_SLACK),
                )
            } else {
                (floor((tmin - t0) * f) - 1.0, floor((tmax - t0) * f) + 1.0)
            };
            let top = fidx(n) - 1.0;
            // (Finite, no NaN: plain comparisons, not the NaN-aware max and min.)
            let (lo, hi) = (if a > 0.0 { a } else { 0.0 }, if b < top { b } else { top });
            (b >= 0.0 && a <= top).then(|| (idx(lo), idx(hi), a >= 0.0 && b <= top))
        };
        let (u0, u1, iu) = axis(t.u, view.x0, view.fu, view.w)?;
        let (v0, v1, iv) = axis(t.v, view.y0, view.fv, view.h)?;
        Some(Bins {
            u0,
            u1,
            v0,
            v1,
            inside: iu && iv,
        })
    }

    /// The pyramid's entries combined over (at least) the bins `b`, from the finest level
    /// at which they span at most `CELLS` x `CELLS` cells.
    #[inline(always)]
    fn query<const CELLS: usize>(&self, b: &Bins) -> [f32; 3] {
        // Below the level l of the bit length of span / CELLS the wider axis spans at least
        // CELLS cells (floor(a / 2^l) - floor(b / 2^l) >= floor((a - b) / 2^l)); at l it
        // spans at most CELLS (span >> l < CELLS, plus one), at l + 1 fewer (at most
        // (CELLS - 1) / 2 + 1): the level is l or the next, no loop.
        let span = (b.u1 - b.u0).max(b.v1 - b.v0);
        let l = (usize::BITS - (span / CELLS).leading_zeros()) as usize;
        let wide = |lo: usize, hi: usize| (hi >> l) - (lo >> l) >= CELLS;
        // (Level 1 at least when level 0 holds no skip depths, [`Self::level0_skips`]: its
        // cells cover the bins' and more, its extremes as far out or farther, which every
        // use of a query allows.)
        let level = (l + usize::from(wide(b.u0, b.u1) | wide(b.v0, b.v1)))
            .max(usize::from(!self.level0_skips));
        let (off, w, _) = self.levels[level];
        // At that level the bins span at most CELLS cells a side: the first, the last and
        // (CELLS = 3) the one after the first (or the last again: the same extremes), no
        // loop of one to CELLS rounds whose end the branch predictor cannot tell.
        let (u0, u1, v0, v1) = (b.u0 >> level, b.u1 >> level, b.v0 >> level, b.v1 >> level);
        let row = |v: usize| {
            let r = &self.mip[off + v * w..][..=u1];
            let m = combine(r[u0], r[u1]);
            if CELLS == 3 {
                combine(m, r[(u0 + 1).min(u1)])
            } else {
                m
            }
        };
        let m = combine(row(v0), row(v1));
        if CELLS == 3 {
            combine(m, row((v0 + 1).min(v1)))
        } else {
            m
        }
    }

    /// Whether some binned ray's walk passes through voxel `k` (nearest depth `zlo` and
    /// projection `t` in the view, [`project`]) before its last voxel.
    #[allow(clippy::too_many_arguments)]
    fn crossed(
        &self,
        o: [f64; 3],
        rays: &[Ray],
        view: &View,
        zlo: f64,
        t: &Proj,
        k: [i32; 3],
        bins: Bins,
    ) -> bool {
        if self.rays_are_bins {
            self.crossed_in::<true>(o, rays, view, zlo, t, k, bins)
        } else {
            self.crossed_in::<false>(o, rays, view, zlo, t, k, bins)
        }
    }

    /// [`Self::crossed`], `RAYS_ARE_BINS` as `rays_are_bins`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn crossed_in<const RAYS_ARE_BINS: bool>(
        &self,
        o: [f64; 3],
        rays: &[Ray],
        view: &View,
        zlo: f64,
        t: &Proj,
        k: [i32; 3],
        bins: Bins,
    ) -> bool {
        let Bins {
            mut u0,
            mut u1,
            mut v0,
            mut v1,
            ..
        } = bins;
        if view.centred {
            // Each ray goes through its bin's centre: only the bins whose centre is in the
            // voxel's projection (give or take CENTRE_SLACK) hold rays that can cross it.
            let narrow = |(tmin, tmax): (f64, f64), t0: f64, f: f64, a: usize, b: usize| {
                // (Integer floors: the voxel, at least Z_A deep, has a projection a few focal
                // lengths wide that meets the image, its bin coordinates far within 2^31.)
                let first = -floor_i32(-((tmin - t0) * f - 0.5 - CENTRE_SLACK));
                let last = floor_i32((tmax - t0) * f - 0.5 + CENTRE_SLACK);
                let (first, last) = (first.max(a as i32), last.min(b as i32));
                (first <= last).then_some((first as usize, last as usize))
            };
            let nu = narrow(t.u, view.x0, view.fu, u0, u1);
            let nv = narrow(t.v, view.y0, view.fv, v0, v1);
            let (Some(nu), Some(nv)) = (nu, nv) else {
                return false;
            };
            ((u0, u1), (v0, v1)) = (nu, nv);
        }
        // Whether a ray of `rays_in` (of the bins' rays, in bin order) walks through the voxel
        // before its last voxel.
        // Whether ray `i` walks through the voxel before its last voxel.
        // (First without a division: a ray surely crossing it or missing it, [`sure_test`].)
        let v = [0, 1, 2].map(|a| f64::from(k[a]) + 0.5 - o[a]);
        let vv = dot(&v, &v);
        let crosses = |i: usize| {
            let r = &rays[i];
            if let Some(x) = sure_test(o, &r.end, &v, vv) {
                return x;
            }
            match box_test(o, &r.end, k) {
                Some(x) => x,
                None => exact(o, r, k),
            }
        };
        // (A ray ending nearer than the voxel cannot cross it: its depth is below `zlo`, a
        // packed depth, within ZR_SLACK of it, below `z_lo`. The others are tested.)
        let z_lo = zlo * (1.0 - ZR_SLACK);
        // Whether a ray of the bins `b0..=b1` (in bin order) crosses it.
        let any_crosses = |(b0, b1): (usize, usize)| {
            let rays_in = self.start[b0] as usize..self.start[b1 + 1] as usize;
            if RAYS_ARE_BINS {
                // (`NaN` for the rays walked whole: none of the bins'.)
                let zr = &self.zr[rays_in.clone()];
                zr.iter().zip(rays_in).any(|(&z, i)| z >= zlo && crosses(i))
            } else {
                self.packed[rays_in]
                    .iter()
                    .any(|p| f64::from(p.zr) >= z_lo && crosses(p.ray as usize))
            }
        };
        let row_rays = |v: usize, u0: usize, u1: usize| (v * view.w + u0, v * view.w + u1);
        // The bin of the projection's middle first (about the centre's direction: it
        // answers for most voxels).
        // (Integer floors, as in the narrowing.)
        let clamp = |x: f64, a: usize, b: usize| (floor_i32(x).max(a as i32) as usize).min(b);
        let mid = |(tmin, tmax): (f64, f64)| 0.5 * (tmin + tmax);
        let uc = clamp((mid(t.u) - view.x0) * view.fu, u0, u1);
        let vc = clamp((mid(t.v) - view.y0) * view.fv, v0, v1);
        if any_crosses(row_rays(vc, uc, uc)) {
            return true;
        }
        // No ray reaching the voxel's depth in the whole range: occluded.
        let bins = Bins {
            u0,
            u1,
            v0,
            v1,
            inside: bins.inside,
        };
        if self.query::<2>(&bins)[0] < zlo as f32 {
            return false;
        }
        // Then the rays of every bin of the range, a row's bins at once (their rays are
        // consecutive in bin order).
        // (The middle row's and those below first, then those above it from the nearest:
        // nearer the centre, likelier to cross.)
        (vc..=v1).any(|v| any_crosses(row_rays(v, u0, u1)))
            || (v0..vc).rev().any(|v| any_crosses(row_rays(v, u0, u1)))
    }
}

/// The voxel pass of one frame (see [`NearScratch::judge`]).
struct Pass<'a> {
    scratch: &'a NearScratch,
    o: [f64; 3],
    rays: &'a [Ray],
    slab: &'a Slab,
    grid: &'a ScratchGrid<'a>,
    free: &'a [AtomicU64],
    occ: &'a [AtomicU64],
    /// Half extents of a voxel in the view's frame.
    h: [f64; 3],
    /// Per level (the parent's side 2, 4, 8), per child of a cube: its centre less its
    /// parent's in the view's frame.
    child_offs: [[[f64; 3]; 8]; BLOCK_BITS as usize],
    /// Per level and child likewise: its centre's distances from the planes bounding the
    /// binned rays' directions ([`Slab::cone`]) less its parent's.
    cone_offs: [[[f64; 4]; 8]; BLOCK_BITS as usize],
}

impl Pass<'_> {
    /// A point (voxel units) in the view's frame.
    #[inline(always)]
    fn to_view(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.slab.view.axes;
        let rel = [p[0] - self.o[0], p[1] - self.o[1], p[2] - self.o[2]];
        [dot(&r[0], &rel), dot(&r[1], &rel), dot(&r[2], &rel)]
    }

    /// Judges the cube of `2^bits` voxels a side at key `k0` (aligned to its size inside a
    /// block; `c` its centre in the view's frame, [`Self::to_view`], or for a child made from
    /// its parent's, [`Pass::child_offs`], and `cd` the centre's distances from the planes of
    /// [`Slab::cone`], likewise, [`Pass::cone_offs`]): skipped when no ray skips it, free
    /// whole when proved so, else its eight halves, down to single voxels. The number of
    /// voxels judged.
    /// `in_cone`: the cube is known to lie wholly inside the planes bounding the binned rays'
    /// directions (a half of a cube found so, by more than the slack: no test against them).
    /// `reach_above`: the largest skip depth of its parent's bins (which hold its own bins:
    /// a cube nearest beyond it is skipped by no ray; infinite for a block, or below a cube
    /// in front of the view's plane). `ONE`: whether `bits` is 0 (a single voxel: its own
    /// code, no test of `bits` per call); `one`: a single voxel's scratch index and whether
    /// it is marked (free by a walk, or a ray's end), read with its siblings' by its parent;
    /// `(parent_inside, parent_nearest)`: whether its parent's bins are within the image and
    /// their nearest ray end (they hold its own bins: a cube of side 2 or more proved free from
    /// them needs no projection and pyramid query of its own; [`NO_PARENT`] when unknown; a
    /// single voxel is proved by the ray of its centre's bin instead).
    fn cube<const ONE: bool>(
        &self,
        k0: [i32; 3],
        (c, cd): ([f64; 3], [f64; 4]),
        bits: u32,
        (mut in_cone, reach_above, one): (bool, f64, (usize, bool)),
        (parent_inside, parent_nearest): (bool, f32),
    ) -> usize {
        let bits = if ONE { 0 } else { bits };
        let side = f64::from(1u32 << bits);
        // (Written out per axis: `array::map` is not always inlined.)
        let hs = [side * self.h[0], side * self.h[1], side * self.h[2]];
        let (znear, zfar) = (c[2] - hs[2], c[2] + hs[2]);
        let slab = self.slab;
        // (Beyond the largest skip depth of its parent's bins, which hold its own: no ray
        // skips it.)
        if zfar < Z_A || znear > slab.z_max || znear > reach_above {
            return 0;
        }
        // (The largest skip depth of its bins, for its children; none found in front of the
        // view's plane.)
        let mut reach_here = f64::INFINITY;
        // (Whether its bins are within the image and their nearest ray end, for its
        // children; none known in front of the view's plane.)
        let mut here = NO_PARENT;
        if znear > 0.0 {
            // A voxel a walk has marked, or a ray's end, is left as it is (checked first:
            // near the surfaces the walks have marked most voxels).
            // (The scratch index of a single voxel and whether it is marked, from its
            // parent's: `one`; a cube's is not needed.)
            let i = if ONE {
                let (i, marked) = one;
                if marked {
                    return 0;
                }
                i
            } else {
                0
            };
            if ONE {
                // One voxel: beginning beyond its parent's largest skip depth
                // (`reach_above`, tested above) no ray skips it; proved free by the ray of
                // its centre's bin.
                if znear < Z_A {
                    return 0;
                }
                if self.scratch.rays_are_bins
                    && zfar <= slab.z_accept
                    && self.scratch.centre_ray_beyond(&slab.view, &c, zfar)
                {
                    set_bit_owned(self.free, i);
                    return 1;
                }
            }
            if !in_cone {
                in_cone = match self.cone_test(&cd, side) {
                    // Wholly outside the binned rays' directions (the frustum's border: the
                    // projection's bounding rectangle still covers some bins).
                    None => return 0,
                    Some(inside) => inside,
                };
            }
            if !ONE
                && (parent_inside | in_cone)
                // (A cube proved free whole from its parent's bins likewise.)
                & (znear >= Z_A)
                & (zfar <= slab.z_accept)
                & (f64::from(parent_nearest) > zfar)
            {
                self.set_cube(k0, bits);
                return 1 << (3 * bits);
            }
            let t = project(&c, &hs);
            let Some(bins) = self.scratch.bins_of(&slab.view, &t) else {
                // No binned ray in its directions.
                return 0;
            };
            let [_, nearest, reach] = self.scratch.query::<3>(&bins);
            here = (bins.inside, nearest);
            if znear > f64::from(reach) {
                return 0;
            }
            reach_here = f64::from(reach);
            let proved = (bins.inside || in_cone)
                && znear >= Z_A
                && zfar <= slab.z_accept
                && f64::from(nearest) > zfar;
            if ONE {
                // One voxel: judged when it begins in the depths its rays skip.
                if znear < Z_A {
                    return 0;
                }
                if proved
                    || self
                        .scratch
                        .crossed(self.o, self.rays, &slab.view, znear, &t, k0, bins)
                {
                    set_bit_owned(self.free, i);
                }
                return 1;
            }
            if proved {
                self.set_cube(k0, bits);
                return 1 << (3 * bits);
            }
        } else if ONE {
            // In front of the view's plane: walked.
            return 0;
        }
        let half = 1 << (bits - 1);
        let child = |child: i32| {
            let k = |a: usize| k0[a] + if child >> a & 1 == 1 { half } else { 0 };
            [k(0), k(1), k(2)]
        };
        // (A child's centre in the view's frame from its parent's: three additions, not a
        // rotation; the few ulps it differs by are far below the margins' slack.)
        let offs = &self.child_offs[bits as usize - 1];
        let cone_offs = &self.cone_offs[bits as usize - 1];
        let centre = |child: i32| {
            let (off, co) = (&offs[child as usize], &cone_offs[child as usize]);
            (
                [c[0] + off[0], c[1] + off[1], c[2] + off[2]],
                [cd[0] + co[0], cd[1] + co[1], cd[2] + co[2], cd[3] + co[3]],
            )
        };
        if bits == 1 {
            // The eight voxels' marks (free by a walk, or a ray's end): in the block-major
            // scratch (see [`Self::set_cube`]) two rows of two bits in each of two words.
            let i = self.grid.index(k0);
            let (w, at) = (i >> 6, i & 63);
            let marks = |w: usize| {
                let m = self.free[w].load(Ordering::Relaxed) | self.occ[w].load(Ordering::Relaxed);
                (m >> at) & 0x303
            };
            let m = [marks(w), marks(w + 1)];
            if m[0] & m[1] == 0x303 {
                // Its eight voxels would each be left as they are.
                return 0;
            }
            (0..8)
                .map(|j| {
                    let (x, y, z) = (j as usize & 1, j as usize >> 1 & 1, j as usize >> 2);
                    let bit = x + 8 * y;
                    let one = (i + bit + 64 * z, m[z] >> bit & 1 == 1);
                    self.cube::<true>(child(j), centre(j), 0, (in_cone, reach_here, one), here)
                })
                .sum()
        } else {
            let above = (in_cone, reach_here, (0, false));
            (0..8)
                .map(|j| self.cube::<false>(child(j), centre(j), bits - 1, above, here))
                .sum()
        }
    }

    /// The cube of side `side` whose centre is `cd` from the planes bounding the binned rays'
    /// directions ([`Slab::cone`]; made from its parent's, [`Pass::cone_offs`]: the few ulps
    /// they differ by are far below [`CONE_SLACK`]) against them: `None` when wholly outside
    /// one of them, else whether it
    /// is wholly inside all four (by more than the slack). Inside, each voxel centre's
    /// direction is in a bin of the image, whatever the bounding rectangle of its projection
    /// says.
    #[inline(always)]
    fn cone_test(&self, cd: &[f64; 4], side: f64) -> Option<bool> {
        let slab = self.slab;
        let half = 0.5 * side;
        // Per plane: how far the cube reaches beyond it, and whether it is inside.
        let beyond = |j: usize| {
            let (pad, slack) = slab.cone_pad[j];
            let d = cd[j];
            (d + half * pad < -slack, d - half * pad > slack)
        };
        let (b0, b1, b2, b3) = (beyond(0), beyond(1), beyond(2), beyond(3));
        if b0.0 | b1.0 | b2.0 | b3.0 {
            return None;
        }
        Some(b0.1 & b1.1 & b2.1 & b3.1)
    }

    /// Sets the free bits of the cube of `2^bits` voxels a side at `k0` (aligned): in the
    /// block-major scratch a block's voxel `(x, y, z)` is bit `8 y + x` of its word `z`.
    fn set_cube(&self, k0: [i32; 3], bits: u32) {
        let i = self.grid.index(k0);
        let side = 1usize << bits;
        let row = if side == 64 {
            u64::MAX
        } else {
            (1u64 << side) - 1
        };
        let mut mask = 0u64;
        for j in 0..side {
            mask |= row << (8 * j);
        }
        mask <<= i & 63;
        let w0 = i >> 6;
        // (The block is this task's alone during the pass: no locked instruction.)
        for w in &self.free[w0..w0 + side] {
            w.store(w.load(Ordering::Relaxed) | mask, Ordering::Relaxed);
        }
    }
}

/// Per chunk of rays, the near walks' shortcut: for the voxel keys `k` near the origin
/// (within 4 voxels on each axis), which voxels of the key box between the origin's key and
/// `k` have not been marked free (none, or a few named; else too many).
///
/// A binned ray's near walk (from the origin to the ray parameter `t_stop`, short of its
/// last voxel) steps along each axis from the origin's key towards the voxel it is in at
/// `t_stop`, so it visits only voxels of that box, and only voxels its segment passes
/// through: when every voxel of the box left unmarked is one the segment misses by more
/// than [`DELTA`] in the ray parameter (the walk's crossing parameters err by ~1e-15), the
/// walk would set no bit and is skipped. The voxel at `t_stop` is read off the ray's point
/// there when that point is more than `1e-6` inside it on every axis (then the walk's voxel
/// at `t_stop` is that one); else the ray is walked.
#[derive(Clone, Debug)]
pub(crate) struct NearMemo {
    /// Per key offset (`k - origin + 4`, 3 bits per axis): the unmarked voxels of its box
    /// ([`MEMO_MISSING`] at most, as key offsets, 9 bits of 16 each, bit 9 set; 0: none),
    /// or `u64::MAX`: unknown or too many.
    missing: [u64; 512],
    /// Per key offset: how many of `missing` are named.
    count: [u8; 512],
    /// Per key offset: walks since its box was last checked.
    tries: [u8; 512],
    /// The last voxel at `t_stop` whose box has no unmarked voxel, as the bounds of its
    /// inside 1e-6 from its faces (`NaN`: none yet).
    done: ([f64; 3], [f64; 3]),
    /// The planes bounding the directions of the binned rays it serves (those of
    /// [`Slab::cone`], or of the bin rows of its rays) and their pads: a voxel wholly outside
    /// them is one no walk it serves visits, never named.
    cone: [[f64; 3]; 4],
    cone_pad: [(f64, f64); 4],
    /// The end key of the last of its rays whose occupied bit was set (none yet: a key off
    /// the map).
    last_end: [i32; 3],
}

impl NearMemo {
    /// A memo knowing nothing, for a frame's near field, serving the binned rays of the bin
    /// rows `rows` (first and last; `None`: any), which bound the directions of the walks it
    /// serves.
    pub(crate) fn new(slab: &Slab, rows: Option<(usize, usize)>) -> Self {
        let (cone, cone_pad) = match rows {
            Some(rows) => cone_of_rows(&slab.view, rows),
            None => (slab.cone, slab.cone_pad),
        };
        Self {
            missing: [u64::MAX; 512],
            count: [0; 512],
            tries: [0; 512],
            done: ([f64::NAN; 3], [f64::NAN; 3]),
            cone,
            cone_pad,
            last_end: [i32::MIN; 3],
        }
    }
}

/// Walks after which a key box is checked again.
const RECHECK: u8 = 32;
/// Unmarked voxels of a key box named at most.
const MEMO_MISSING: usize = 4;

impl NearMemo {
    /// The near walk of a binned ray (`end` its end, `d` its direction from the origin), up to
    /// the ray parameter `t_stop`, skipped when it would set no bit.
    #[inline(always)]
    pub(crate) fn near_walk(
        &mut self,
        origin: Origin,
        end: &[f64; 3],
        t_stop: f64,
        d: [f64; 3],
        grid: &ScratchGrid,
        free: &[AtomicU64],
    ) {
        let o = origin.at;
        let p = [
            o[0] + t_stop * d[0],
            o[1] + t_stop * d[1],
            o[2] + t_stop * d[2],
        ];
        // (Branch-free: `&`, not `&&`.)
        let inside_of = |a: usize, c: f64| well_inside(p[a] - c);
        // At t_stop in the last voxel found with no unmarked one in its box (a neighbouring
        // pixel's ray, most often): the walk would set no bit (`NaN`: none yet).
        let (lo, hi) = self.done;
        let within = |a: usize| (p[a] > lo[a]) & (p[a] < hi[a]);
        if within(0) & within(1) & within(2) {
            return;
        }
        // (The walk's segment, [`Dda::unkeyed`], made only here: most near walks are done
        // above.)
        let w = Dda::unkeyed(o, *end);
        let k = [floor_i32(p[0]), floor_i32(p[1]), floor_i32(p[2])];
        let inside = |a: usize| inside_of(a, f64::from(k[a]));
        let rel = [0, 1, 2].map(|a| (k[a] - origin.key[a] + 4) as u32);
        let known = inside(0) & inside(1) & inside(2) & ((rel[0] | rel[1] | rel[2]) < 8);
        let i = (rel[0] | (rel[1] << 3) | (rel[2] << 6)) as usize & 511;
        if known {
            let missing = self.missing[i];
            if missing == 0 {
                // (A box's voxels, once marked, stay so: none unmarked for good.)
                // (The voxel's inside, 1e-6 from its faces, as `well_inside` tests: a point
                // within it is within the voxel, whatever the rounding of its bounds.)
                self.done = (
                    k.map(|c| f64::from(c) + 1e-6),
                    k.map(|c| f64::from(c) + (1.0 - 1e-6)),
                );
                return;
            }
            let slabs = w.slabs();
            if missing != u64::MAX
                && (0..usize::from(self.count[i])).all(|j| {
                    let m = (missing >> (16 * j)) as i32;
                    let v = [0, 1, 2].map(|a| origin.key[a] + ((m >> (3 * a)) & 7) - 4);
                    segment_misses(o, (d, &slabs), t_stop, v)
                })
            {
                return;
            }
        }
        mark_walk(&w.rekey(origin.key), t_stop, grid, free);
        if known {
            let tries = &mut self.tries[i];
            *tries = tries.wrapping_add(1);
            if *tries % RECHECK == 1 {
                self.check(origin, k, i, grid, free);
            }
        }
    }

    /// Names the unmarked voxels of the key box of `k` (offset `i`), when few.
    #[cold]
    #[inline(never)]
    fn check(
        &mut self,
        origin: Origin,
        k: [i32; 3],
        i: usize,
        grid: &ScratchGrid,
        free: &[AtomicU64],
    ) {
        let (lo, hi) = (
            [0, 1, 2].map(|a| origin.key[a].min(k[a])),
            [0, 1, 2].map(|a| origin.key[a].max(k[a])),
        );
        let (mut named, mut n) = (0u64, 0usize);
        'scan: for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                for x in lo[0]..=hi[0] {
                    if get_bit(free, grid.index([x, y, z])) {
                        continue;
                    }
                    // Wholly outside the binned rays' directions: no walk of theirs visits it
                    // (by more than the slack, far more than the walks' rounding).
                    let rel = [
                        f64::from(x) + 0.5 - origin.at[0],
                        f64::from(y) + 0.5 - origin.at[1],
                        f64::from(z) + 0.5 - origin.at[2],
                    ];
                    let outside = (0..4).any(|j| {
                        let (pad, slack) = self.cone_pad[j];
                        dot(&self.cone[j], &rel) + 0.5 * pad < -slack
                    });
                    if outside {
                        continue;
                    }
                    if n == MEMO_MISSING {
                        n += 1;
                        break 'scan;
                    }
                    let r = [x, y, z];
                    let off = [0, 1, 2].map(|a| (r[a] - origin.key[a] + 4) as u64);
                    // (Bit 9 set: a named voxel is never 0, `missing == 0` is "none".)
                    named |= (off[0] | (off[1] << 3) | (off[2] << 6) | (1 << 9)) << (16 * n);
                    n += 1;
                }
            }
        }
        if n <= MEMO_MISSING {
            (self.missing[i], self.count[i]) = (named, n as u8);
        }
    }
}

/// The key of the voxel of the point `o + t d` when the point is more than `1e-6` inside it
/// on every axis (then a walk of the segment is in that voxel there).
#[inline(always)]
fn inside_key(o: [f64; 3], d: [f64; 3], t: f64) -> Option<[i32; 3]> {
    let p = [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]];
    let k = [floor_i32(p[0]), floor_i32(p[1]), floor_i32(p[2])];
    // (Branch-free: `&`, not `&&`.)
    let inside = |a: usize| well_inside(p[a] - f64::from(k[a]));
    (inside(0) & inside(1) & inside(2)).then_some(k)
}

/// Whether a point's offset `f` in its voxel along an axis is more than `1e-6` inside it
/// (`1e-6 < f < 1 - 1e-6`, as `|f - 0.5| < 0.5 - 1e-6`: one comparison, not two; the forms
/// differ by the rounding of `f - 0.5`, far below the margin, which only has to exceed the
/// walks' ~1e-15).
#[inline(always)]
fn well_inside(f: f64) -> bool {
    (f - 0.5).abs() < 0.5 - 1e-6
}

/// The key a far walk restarts from when the point at `t_r` is too near a face
/// ([`inside_key`]): points ever earlier on the ray (starting earlier is always safe, each
/// 0.01 voxel nearer: after 15 tries still at depths far beyond `Z_A`, whose voxel the voxel
/// pass judges), the origin's key after 16 tries, whose voxel's bit is then set here (the
/// walk leaves its first voxel's bit to the voxel pass, which does not judge the origin's;
/// `end` is the ray's end key).
#[cold]
#[inline(never)]
fn restart_key(
    origin: Origin,
    end: [i32; 3],
    d: [f64; 3],
    t_r: f64,
    grid: &ScratchGrid,
    free: &[AtomicU64],
) -> [i32; 3] {
    let step = 0.01 / dot(&d, &d).sqrt();
    let mut t = t_r;
    for _ in 1..16 {
        t -= step;
        if let Some(k) = inside_key(origin.at, d, t) {
            return k;
        }
    }
    // (Unless the origin's voxel is the ray's last, `end`.)
    if origin.key != end {
        set_bit(free, grid.index(origin.key));
    }
    origin.key
}

/// Whether the segment `o + t d`, `t` in `0..=t_stop`, misses voxel `k` by more than
/// [`DELTA`] in the parameter (then no walk of it visits the voxel up to `t_stop`); `slabs`
/// the walk's crossing offsets, steps and inverse direction ([`Dda::slabs`]: no division
/// here; the parameters err by a few ulps, far below [`DELTA`]).
#[inline(always)]
fn segment_misses(
    o: [f64; 3],
    (d, (c, step, inv)): ([f64; 3], &Slabs),
    t_stop: f64,
    k: [i32; 3],
) -> bool {
    // Per axis the slab's parameters (everything when the walk never steps on the axis, its
    // key there the origin's), `None` when that key is not the voxel's.
    let slab = |a: usize| {
        if d[a] == 0.0 {
            return (floor_i32(o[a]) == k[a]).then_some((f64::NEG_INFINITY, f64::INFINITY));
        }
        let kc = f64::from(k[a]) + c[a];
        Some(((kc - step[a]) * inv[a], kc * inv[a]))
    };
    let (Some(x), Some(y), Some(z)) = (slab(0), slab(1), slab(2)) else {
        return true;
    };
    let (enter, exit) = slabs_meet(x, y, z);
    exit < enter - DELTA || exit < -DELTA || enter > t_stop + DELTA
}

/// The parameter interval where three axes' slabs `(enter, exit)` overlap: the latest entry
/// and the earliest exit (finite or infinite, no `NaN`: plain comparisons).
#[inline(always)]
fn slabs_meet(x: (f64, f64), y: (f64, f64), z: (f64, f64)) -> (f64, f64) {
    let max = |p: f64, q: f64| if p > q { p } else { q };
    let min = |p: f64, q: f64| if p < q { p } else { q };
    (max(max(x.0, y.0), z.0), min(min(x.1, y.1), z.1))
}

/// The parent's "bins within the image" and nearest ray end handed to a cube when unknown
/// (a block; a cube in front of the view's plane): a nearest end that proves nothing.
const NO_PARENT: (bool, f32) = (false, f32::NEG_INFINITY);

/// A range of bins.
#[derive(Clone, Copy, Debug)]
struct Bins {
    u0: usize,
    u1: usize,
    v0: usize,
    v1: usize,
    /// Whether the range was not cut at the image's border.
    inside: bool,
}

/// The projection of a box in front of the view: the ranges of `x / z` and `y / z` over it.
#[derive(Clone, Copy, Debug)]
struct Proj {
    u: (f64, f64),
    v: (f64, f64),
}

/// The projection of the box of centre `c` and half extents `h` in the view's frame
/// (`c[2] > h[2]`): one division for the two reciprocal depths (the ranges err by a few
/// ulps, far less than the bins' slack: [`CENTRE_SLACK`], or a bin for a cloud).
#[inline(always)]
fn project(c: &[f64; 3], h: &[f64; 3]) -> Proj {
    let (zlo, zhi) = (c[2] - h[2], c[2] + h[2]);
    let q = 1.0 / (zlo * zhi);
    let (inv_lo, inv_hi) = (zhi * q, zlo * q);
    let axis = |lo: f64, hi: f64| {
        (
            lo * if lo >= 0.0 { inv_hi } else { inv_lo },
            hi * if hi >= 0.0 { inv_lo } else { inv_hi },
        )
    };
    Proj {
        u: axis(c[0] - h[0], c[0] + h[0]),
        v: axis(c[1] - h[1], c[1] + h[1]),
    }
}

/// Two pyramid cells combined: the larger ray end, the smaller, the larger skip depth.
#[inline]
fn combine(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    // (No NaN in the pyramid: plain comparisons, not the NaN-aware max and min.)
    let max = |x: f32, y: f32| if x > y { x } else { y };
    let min = |x: f32, y: f32| if x < y { x } else { y };
    [max(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2])]
}

/// The box test of the ray from `o` to `end` against voxel `k`: `Some(true)` when the walk
/// passes through it before its last voxel, `Some(false)` when it does not, `None` when too
/// close to call.
#[inline(always)]
fn box_test(o: [f64; 3], end: &[f64; 3], k: [i32; 3]) -> Option<bool> {
    // Per axis the slab's parameters (everything when the walk never steps on the axis, its
    // key there the origin's), `None` when that key is not the voxel's.
    let slab = |a: usize| {
        let d = end[a] - o[a];
        if d == 0.0 {
            return (floor(o[a]) as i32 == k[a]).then_some((f64::NEG_INFINITY, f64::INFINITY));
        }
        let inv = 1.0 / d;
        let t0 = (f64::from(k[a]) - o[a]) * inv;
        let t1 = (f64::from(k[a]) + 1.0 - o[a]) * inv;
        // (Finite, no NaN: plain comparisons; the direction's sign orders the two.)
        Some(if inv > 0.0 { (t0, t1) } else { (t1, t0) })
    };
    let (Some(x), Some(y), Some(z)) = (slab(0), slab(1), slab(2)) else {
        return Some(false);
    };
    let (enter, exit) = slabs_meet(x, y, z);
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

/// Squared distance (voxels) from a voxel's centre within which a ray surely crosses it
/// ([`sure_test`]): the inscribed sphere's radius 0.5 less a margin.
const SURE_IN2: f64 = 0.45 * 0.45;
/// Squared distance (voxels) from a voxel's centre beyond which a point is surely outside it
/// ([`sure_test`]): the circumscribed sphere's radius (`3 / 4` squared) and a margin.
const SURE_OUT2: f64 = 0.75 + 1e-3;

/// The box test of the ray from `o` to `end` against the voxel of centre `o + v` (`vv` the
/// square of `v`) where it is sure without a division, else `None` (then [`box_test`]
/// decides). `Some(false)` when the ray's line passes farther from the centre than the
/// circumscribed sphere's radius and a margin: it misses the voxel by more than 5e-4 voxel,
/// no walk of it visits the voxel (a walk's voxels are those its line passes through, give or
/// take the rounding of the crossings, ~1e-12 voxel). `Some(true)` when the line passes
/// within 0.45 voxel of the centre (a chord of the inscribed sphere, wholly in the voxel, at
/// least 0.43 voxel long: the walk visits the voxel) and both ends lie beyond the
/// circumscribed sphere along it, the origin before and the end after (the end's voxel,
/// the walk's last, is another). The products err by far less than the margins (for rays
/// within 2^11 voxels: below 1e-2 against at least 1e-3 times the squared length).
#[inline(always)]
fn sure_test(o: [f64; 3], end: &[f64; 3], v: &[f64; 3], vv: f64) -> Option<bool> {
    let d = [end[0] - o[0], end[1] - o[1], end[2] - o[2]];
    let dd = dot(&d, &d);
    // `s / |d|`: how far along the ray the centre's foot is, `e / |d|` from it to the end;
    // `q / dd` the squared distance of the centre from the line.
    let s = dot(v, &d);
    let e = dd - s;
    let q = vv * dd - s * s;
    if q > SURE_OUT2 * dd {
        return Some(false);
    }
    let near = q < SURE_IN2 * dd;
    let before = (s > 0.0) & (s * s > SURE_OUT2 * dd);
    let after = (e > 0.0) & (e * e > SURE_OUT2 * dd);
    (near & before & after).then_some(true)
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
        centred: false,
    })
}
