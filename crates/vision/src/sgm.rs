//! Semi-global matching (Hirschmüller, "Stereo Processing by Semiglobal Matching and
//! Mutual Information", PAMI 2008) on a rectified grey pair.
//!
//! - **Cost**: the Hamming distance of 9x7 census transforms (62 bits per pixel, the
//!   centre excluded), `C(p, d) = popcount(census_l(x, y) ^ census_r(x - d, y))`, 0..62.
//! - **Aggregation** along `r` paths:
//!   `L_r(p, d) = C(p, d) + min(L_r(p-r, d), L_r(p-r, d±1) + P1, min_k L_r(p-r, k) + P2)
//!   - min_k L_r(p-r, k)`, summed into `S(p, d)`. [`Paths::Four`] runs the four paths that
//!   come from above and the left (→, ↓, ↘, ↙) in one top-to-bottom sweep with two rows of
//!   path state and no cost volume; [`Paths::Eight`] adds the four opposite paths in a
//!   bottom-to-top sweep over a stored `S` volume (`i16`, `W H D`).
//! - **Selection**: winner-takes-all over `S`; **uniqueness**: the best must beat the best
//!   outside `d±1` by `uniqueness_percent`; **sub-pixel**: the parabola through `S(d-1),
//!   S(d), S(d+1)`; **left-right check**: the right image's winner along the same `S`
//!   diagonal (`d_R(x - d) = argmin_k S(x - d + k, k)`) must agree within
//!   `lr_max_diff`; **speckles**: 4-connected regions of disparities within
//!   `speckle_range` of each other smaller than `speckle_size` pixels are invalidated.
//! - Invalid pixels are `f32::INFINITY` (the Middlebury convention).
//!
//! - **Penalties**: `P2` is intensity-adaptive ([`SgmParams::p2_edge_scale`]): cheaper
//!   jumps across grey-level edges. **Texture**: windows without horizontal texture are
//!   invalid ([`SgmParams::texture`]); by default the threshold scales with the left
//!   image's own noise level, estimated from its flattest blocks.
//!
//! ## Layout and speed
//! Costs and path values are `u8` with the disparity innermost (`L <= C + P2 <= 255`,
//! hence `P2 <= 191`), processed as `[u8; 32]` chunks (`pminub`, saturating `paddusb`;
//! 32 lanes per AVX2 register); the four paths' sum per pixel is `i16` (at most `8 x
//! 255`). Per pixel the census costs, the four recurrences and their sum stay in the
//! first-level cache; the three paths from the previous row are updated in place, so a
//! row's state is about `3 W (D + 2)` bytes. The number of disparities is padded to a
//! multiple of 32 internally. The portable kernels are written once as
//! `#[inline(always)]` bodies and compiled twice, for the baseline target and with
//! `#[target_feature(enable = "avx2")]`; with AVX2 (found by `is_x86_feature_detected!`)
//! the sweep and the selection run hand-written intrinsics (module `sgm_avx2`: costs
//! by `vpshufb` from nibble planes of the right census, the paths' sum by `maddubs`,
//! argmin and uniqueness as bit masks, sub-pixel parabolas eight at a time). The sweep
//! that produces the final sums (the only one with four paths, the bottom-to-top one with
//! eight) also selects each pixel's winner (uniqueness and the parabola's integers)
//! from its sums still in registers; the selection pass then does the texture test, the
//! left-right check and the sub-pixel division. Integer
//! arithmetic only (and the same IEEE operations for the sub-pixel offset), so every
//! build gives bit-identical output (unit test). Speckles are found by union-find over
//! each row's runs of close pixels, in raster order (tested against a flood fill).
//!
//! ## Threads
//! The image is cut into [`SgmParams::bands`] horizontal bands computed in parallel with
//! rayon; each band starts its vertical paths `band_overlap` rows above (below) its
//! first (last) row so the paths arrive warmed up. The result depends on the band count,
//! never on the number of threads that run them: same input and parameters give
//! bit-identical output.

use crate::error::{VisionError, same_size};
use camera::{GrayImage, Image};
use rayon::prelude::*;

/// Disparity chunk of the `i16` sums: the vector width the selection loops are written for.
const CH: usize = 16;
/// Disparity chunk of the `u8` costs and path values (one AVX2 register, two SSE2 ones).
const LANES: usize = 32;
/// Pixels per block of the AVX2 selection's sub-pixel pass (the winners' rows are padded
/// to a multiple of it).
pub(crate) const SELECT_BLOCK: usize = 32;
/// Guard value around each pixel's path vector (`min(guard, x) = x`, `guard + P1`
/// saturates).
const GUARD: u8 = u8::MAX;
/// Cost given to disparities that look outside the right image (`x - d < 0`) and to the
/// padding disparities.
const OUTSIDE_COST: u8 = 64;
/// Largest `P2`: path values stay in `0..=OUTSIDE_COST + P2`, which must fit a `u8`.
const P2_MAX: i16 = 255 - OUTSIDE_COST as i16;

/// Which aggregation paths run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Paths {
    /// Left-to-right, top-to-bottom and the two downward diagonals: one sweep, no cost
    /// volume (the fast default; OpenCV's `MODE_SGBM` uses five).
    Four,
    /// The four above plus their opposites (Hirschmüller's recommended eight), with a
    /// stored aggregated volume: about twice the time and `2 W H D` bytes.
    Eight,
}

/// Parameters of [`Sgm`].
#[derive(Clone, Debug, PartialEq)]
pub struct SgmParams {
    /// Number of disparity levels: disparities `0..num_disparities` (>= 2).
    pub num_disparities: usize,
    /// Small-change penalty (census units, 0..62 per pixel).
    pub p1: i16,
    /// Large-change penalty (> `p1`).
    pub p2: i16,
    /// Aggregation paths.
    pub paths: Paths,
    /// Uniqueness margin in percent (0 disables): the best cost must be below
    /// `(100 - u) / 100` times the best cost outside `d ± 1`.
    pub uniqueness_percent: u32,
    /// Maximum left-right disagreement in pixels (negative disables the check).
    pub lr_max_diff: i32,
    /// Speckle regions smaller than this are invalidated (0 disables).
    pub speckle_size: usize,
    /// Disparity difference (pixels) within which neighbours belong to one region.
    pub speckle_range: f32,
    /// Horizontal bands processed in parallel (>= 1; 1 is exact).
    pub bands: usize,
    /// Rows each band's vertical paths start before the band (when `bands > 1`).
    pub band_overlap: usize,
    /// Intensity-adaptive `P2` (0 = constant): between a pixel and its predecessor on a
    /// path that differ by `|ΔI|` grey levels, the large-change penalty is
    /// `max(p1 + 1, p2 * s / (s + |ΔI|))` with `s` this value, so that disparity jumps are
    /// cheaper across intensity edges, where depth edges usually are (Hirschmüller 2008,
    /// sec. 3.3).
    pub p2_edge_scale: u16,
    /// The texture test: a pixel whose census window (9x7) sums less than a threshold of
    /// horizontal grey-level differences `|I(x+1, y) - I(x-1, y)|` is invalid.
    /// Untextured regions (a plain wall's top band) have no information to match, and SGM
    /// fills them from their neighbours, right or wrong.
    pub texture: Texture,
}

/// How [`SgmParams::texture`] sets the texture threshold.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Texture {
    /// No texture test.
    Off,
    /// A fixed threshold (window sum of grey-level differences; 0 disables).
    Fixed(u16),
    /// This many window-sum units per grey level of the left image's noise standard
    /// deviation `sigma`, at least the quantisation noise of 8-bit grey levels
    /// (`1 / sqrt(12)`: 23 for the default 80, so that the threshold of a noise-free
    /// render is not 0). A window
    /// of pure Gaussian noise sums to about `63 x 2 sigma / sqrt(pi) = 71 sigma`, so 80
    /// invalidates windows with no more texture than the sensor noise makes. `sigma` is
    /// estimated from the image (see [`noise_sigma`]): a fixed threshold set for one
    /// camera's noise invalidates a cleaner camera's smooth but matchable surfaces.
    PerNoiseSigma(u16),
}

impl Default for SgmParams {
    fn default() -> Self {
        Self {
            num_disparities: 128,
            p1: 7,
            p2: 100,
            paths: Paths::Four,
            uniqueness_percent: 2,
            lr_max_diff: 2,
            speckle_size: 100,
            speckle_range: 2.0,
            bands: 1,
            band_overlap: 32,
            p2_edge_scale: 8,
            texture: Texture::PerNoiseSigma(80),
        }
    }
}

impl SgmParams {
    /// Check the ranges.
    ///
    /// # Errors
    /// [`VisionError::Parameter`] naming the culprit.
    pub fn validate(&self) -> Result<(), VisionError> {
        let bad = |name, value: f64, reason| {
            Err(VisionError::Parameter {
                name,
                value,
                reason,
            })
        };
        if self.num_disparities < 2 || self.num_disparities > 1024 {
            return bad(
                "num_disparities",
                self.num_disparities as f64,
                "must be in 2..=1024",
            );
        }
        if self.p1 < 0 || self.p1 > 1000 {
            return bad("p1", f64::from(self.p1), "must be in 0..=1000");
        }
        if self.p2 <= self.p1 || self.p2 > P2_MAX {
            return bad("p2", f64::from(self.p2), "must be in (p1, 191]");
        }
        if self.uniqueness_percent >= 100 {
            return bad(
                "uniqueness_percent",
                f64::from(self.uniqueness_percent),
                "must be below 100",
            );
        }
        if !(self.speckle_range.is_finite() && self.speckle_range >= 0.0) {
            return bad(
                "speckle_range",
                f64::from(self.speckle_range),
                "must be finite and >= 0",
            );
        }
        if self.bands == 0 {
            return bad("bands", 0.0, "must be at least 1");
        }
        Ok(())
    }

    /// `P2` by intensity difference `|ΔI|` (see [`SgmParams::p2_edge_scale`]).
    fn p2_table(&self) -> [u8; 256] {
        let p2 = u32::from(self.p2.unsigned_abs());
        let floor = u32::from(self.p1.unsigned_abs()) + 1;
        let s = u32::from(self.p2_edge_scale);
        std::array::from_fn(|di| {
            if s == 0 {
                p2 as u8
            } else {
                (p2 * s / (s + di as u32)).max(floor).min(p2) as u8
            }
        })
    }

    fn padded_disparities(&self) -> usize {
        self.num_disparities.div_ceil(LANES) * LANES
    }
}

/// A band's path state and row buffers (sized once).
#[derive(Debug)]
struct BandWork {
    /// The current pixel's matching costs (`D`).
    cost: Vec<u8>,
    /// The current pixel's sum over the paths of this sweep (`D`).
    acc: Vec<i16>,
    /// Aggregated costs of the row (`W D`).
    sum: Vec<i16>,
    /// The vertical path (0) and the diagonals from the pixel behind (1) and ahead (2) in
    /// the sweep's order: the previous row's values, overwritten in place by the current
    /// row's, `(D + 2)` per pixel with a guard at each end (`W`, `W + 1` and `W + 2` slots:
    /// the AVX2 sweep rotates the behind diagonal's and pads the ahead diagonal's).
    vert: [Vec<u8>; 3],
    vert_min: [Vec<u8>; 3],
    /// The AVX2 sweep's grey rows (current and previous) padded by one on each side, and
    /// its `P2` towards each path's predecessor (`4 W`).
    grey_pad: [Vec<u8>; 2],
    p2_rows: Vec<u8>,
    /// The previous row's slot of the current pixel (the vertical path's source) and that
    /// of the pixel behind (the behind diagonal's source), `D + 2` each.
    tmp: Vec<u8>,
    saved: Vec<u8>,
    /// The horizontal path at the previous and current pixel.
    h_prev: Vec<u8>,
    h_cur: Vec<u8>,
    /// Right-image minima along the diagonals, indexed `W - 1 - x_r + d`.
    right_best: Vec<i16>,
    /// Aggregated volume of the band (eight paths only).
    volume: Vec<i16>,
    /// The right census row as nibble planes (the AVX2 sweep's scratch, `16 (W + D)`).
    planes: Vec<u8>,
    /// The left census row as lookup-table offsets (the AVX2 sweep's scratch, `16 W`).
    nibbles: Vec<u8>,
    /// The AVX2 selection's winners of a row: disparity, validity mask, sub-pixel
    /// numerator and denominator (`W` rounded up to [`SELECT_BLOCK`] each).
    win: [Vec<i32>; 4],
}

impl BandWork {
    fn new(width: usize, dp: usize, volume_rows: usize) -> Self {
        let stride = dp + 2;
        let path = || vec![GUARD; width * stride];
        Self {
            cost: vec![0; dp],
            acc: vec![0; dp],
            sum: vec![0; width * dp],
            vert: [
                path(),
                vec![GUARD; (width + 1) * stride],
                vec![GUARD; (width + 2) * stride],
            ],
            vert_min: [vec![0; width], vec![0; width + 1], vec![0; width + 2]],
            grey_pad: [vec![0; width + 2], vec![0; width + 2]],
            p2_rows: vec![0; 4 * width],
            tmp: vec![GUARD; stride],
            saved: vec![GUARD; stride],
            h_prev: vec![GUARD; stride],
            h_cur: vec![GUARD; stride],
            right_best: vec![0; width + dp],
            volume: vec![0; volume_rows * width * dp],
            planes: vec![0; 16 * (width + dp)],
            nibbles: vec![0; 16 * width],
            win: std::array::from_fn(|_| vec![0; width.div_ceil(SELECT_BLOCK) * SELECT_BLOCK]),
        }
    }
}

/// Semi-global matcher: parameters plus a workspace sized for one image size.
#[derive(Debug)]
pub struct Sgm {
    params: SgmParams,
    width: usize,
    height: usize,
    census_l: Vec<u64>,
    /// Right census, each row reversed and padded by `D` copies of its first pixel (the
    /// portable sweep's layout).
    census_r_rev: Vec<u64>,
    /// The same as 8 byte planes per row, `8 (W + D)` bytes a row (the AVX2 sweep's
    /// layout: it splits a row into nibble planes for its cost lookups, which take 32
    /// disparities of one nibble at a time).
    census_r_bytes: Vec<u8>,
    census_scratch: Vec<u8>,
    /// Per pixel: the texture sum of [`SgmParams::texture`].
    texture: Vec<u16>,
    /// The horizontal 9-sums of the texture (`W H`).
    texture_rows: Vec<u16>,
    /// A row of horizontal differences padded by 4 on each side (`W + 8`).
    texture_grad: Vec<u16>,
    /// Scratch of [`noise_sigma`]: one entry per sampled block.
    noise_blocks: Vec<u32>,
    /// The texture threshold of the last call (0: no test).
    texture_threshold: u16,
    /// [`Ctx::unique_t`] for every possible sum (`0..=8 x 255`).
    unique_t: Vec<i16>,
    bands: Vec<BandWork>,
    speckle: SpeckleWork,
    /// Whether the AVX2 build of the kernels may run (tests compare it with the baseline).
    simd: bool,
}

impl Sgm {
    /// A matcher for `width x height` pairs.
    ///
    /// # Errors
    /// Invalid parameters or an image smaller than the census window.
    pub fn new(params: SgmParams, width: usize, height: usize) -> Result<Self, VisionError> {
        params.validate()?;
        if width < 9 || height < 7 {
            return Err(VisionError::Parameter {
                name: "image size",
                value: (width.min(height)) as f64,
                reason: "SGM needs at least 9x7 pixels",
            });
        }
        let dp = params.padded_disparities();
        let nb = params.bands.min(height);
        let rows_per = height.div_ceil(nb);
        let vol_rows = match params.paths {
            Paths::Four => 0,
            Paths::Eight => rows_per + 2 * params.band_overlap,
        };
        let bands = (0..nb)
            .map(|_| BandWork::new(width, dp, vol_rows))
            .collect();
        Ok(Self {
            width,
            height,
            census_l: vec![0; width * height],
            census_r_rev: vec![0; (width + dp) * height],
            census_r_bytes: vec![0; 8 * (width + dp) * height],
            census_scratch: vec![0; census_scratch_len(width)],
            texture: vec![0; width * height],
            texture_rows: vec![0; width * height],
            texture_grad: vec![0; width + 8],
            noise_blocks: Vec::with_capacity(noise_block_count(width, height)),
            texture_threshold: 0,
            unique_t: (0..=8 * i32::from(u8::MAX))
                .map(|b| {
                    let ratio = 100 - params.uniqueness_percent as i32;
                    ((b * 100 + ratio - 1) / ratio).min(i32::from(i16::MAX)) as i16
                })
                .collect(),
            bands,
            speckle: SpeckleWork::new(width, height),
            params,
            simd: true,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &SgmParams {
        &self.params
    }

    /// The texture threshold the last [`Sgm::compute`] applied (0: none; see
    /// [`SgmParams::texture`]).
    pub fn texture_threshold(&self) -> u16 {
        self.texture_threshold
    }

    /// Whether the AVX2 sweep runs (it reads the right census as byte planes, the
    /// portable one as reversed rows).
    fn fast_sweep(&self) -> bool {
        #[cfg(target_arch = "x86_64")]
        if self.simd && std::arch::is_x86_feature_detected!("avx2") {
            return self.params.padded_disparities() <= 4 * LANES;
        }
        false
    }

    /// Left-image disparity of a rectified pair into `out` (`f32::INFINITY` = invalid).
    /// Allocation-free.
    ///
    /// # Errors
    /// [`VisionError::SizeMismatch`] if the images or `out` differ from the workspace.
    pub fn compute(
        &mut self,
        left: &GrayImage,
        right: &GrayImage,
        out: &mut Image<f32>,
    ) -> Result<(), VisionError> {
        let dims = (self.width, self.height);
        same_size("SGM left image vs workspace", left.dims(), dims)?;
        same_size("SGM right image vs left", right.dims(), dims)?;
        same_size("SGM output vs left", out.dims(), dims)?;
        let (w, h) = dims;
        let dp = self.params.padded_disparities();
        if self.fast_sweep() {
            census_dispatch(
                right,
                &mut self.census_l,
                &mut self.census_scratch,
                Some((&mut self.census_r_bytes, dp)),
            );
        } else {
            census_transform(right, &mut self.census_l, &mut self.census_scratch);
            reverse_rows(&self.census_l, w, h, dp, &mut self.census_r_rev);
        }
        census_transform(left, &mut self.census_l, &mut self.census_scratch);
        self.texture_threshold = match self.params.texture {
            Texture::Off => 0,
            Texture::Fixed(t) => t,
            Texture::PerNoiseSigma(k) => {
                // At least the quantisation noise of 8-bit grey levels, 1 / sqrt(12).
                let sigma = noise_sigma(left, &mut self.noise_blocks).max(12f64.sqrt().recip());
                (f64::from(k) * sigma).round().min(f64::from(u16::MAX)) as u16
            }
        };
        if self.texture_threshold > 0 {
            texture_sums(
                left,
                &mut self.texture,
                &mut self.texture_rows,
                &mut self.texture_grad,
            );
        }
        let tex_min = self.texture_threshold;
        let texture = &self.texture;
        let unique_t = &self.unique_t;
        let nb = self.bands.len();
        let rows_per = h.div_ceil(nb);
        let params = &self.params;
        let census_l = &self.census_l;
        let p2_table = self.params.p2_table();
        let grey = left.data();
        let census_r = &self.census_r_rev;
        let census_r_bytes = &self.census_r_bytes;
        let simd = self.simd;
        let out_data = out.data_mut();
        let run_band = |b: usize, out_band: &mut [f32], work: &mut BandWork| {
            let y0 = b * rows_per;
            let y1 = (y0 + rows_per).min(h);
            let ctx = Ctx {
                params,
                w,
                h,
                dp,
                census_l,
                census_r,
                census_r_bytes,
                simd,
                grey,
                p2_table: &p2_table,
                texture,
                tex_min,
                unique_t,
            };
            ctx.band(work, y0, y1, out_band);
        };
        if nb == 1 {
            // One band runs on the calling thread (no hand-over to a pool thread).
            run_band(0, out_data, &mut self.bands[0]);
        } else {
            out_data
                .par_chunks_mut(rows_per * w)
                .zip(self.bands.par_iter_mut())
                .enumerate()
                .for_each(|(b, (out_band, work))| run_band(b, out_band, work));
        }
        if self.params.speckle_size > 0 {
            filter_speckles(
                out,
                self.params.speckle_size,
                self.params.speckle_range,
                &mut self.speckle,
            );
        }
        Ok(())
    }
}

/// Read-only context of a band's computation.
struct Ctx<'a> {
    params: &'a SgmParams,
    w: usize,
    h: usize,
    dp: usize,
    census_l: &'a [u64],
    /// The left image and the `P2` table by intensity difference.
    grey: &'a [u8],
    p2_table: &'a [u8; 256],
    texture: &'a [u16],
    /// The texture threshold (0: no test).
    tex_min: u16,
    /// By best cost `b`: the smallest cost `t` with `(100 - u) t >= 100 b` (a pixel is
    /// ambiguous if a cost outside `best ± 1` is below it).
    unique_t: &'a [i16],
    census_r: &'a [u64],
    census_r_bytes: &'a [u8],
    simd: bool,
}

impl Ctx<'_> {
    /// One band, with the widest instruction set the CPU has (the same integer arithmetic
    /// on every path, so the output does not depend on it).
    fn band(&self, work: &mut BandWork, y0: usize, y1: usize, out: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        if self.simd && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            #[allow(unsafe_code)]
            unsafe {
                self.band_avx2(work, y0, y1, out)
            };
            return;
        }
        self.band_body::<false>(work, y0, y1, out);
    }

    /// [`Self::band_body`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,popcnt")]
    fn band_avx2(&self, work: &mut BandWork, y0: usize, y1: usize, out: &mut [f32]) {
        self.band_body::<true>(work, y0, y1, out);
    }

    #[inline(always)]
    fn band_body<const AVX: bool>(
        &self,
        work: &mut BandWork,
        y0: usize,
        y1: usize,
        out: &mut [f32],
    ) {
        let overlap = if self.params.bands > 1 {
            self.params.band_overlap
        } else {
            0
        };
        let start = y0.saturating_sub(overlap);
        match self.params.paths {
            Paths::Four => {
                for y in start..y1 {
                    let fused = self.sweep_row::<AVX>(work, y, y == start, false, false, y >= y0);
                    if y >= y0 {
                        let row = &mut out[(y - y0) * self.w..(y - y0 + 1) * self.w];
                        self.select_row::<AVX>(work, y, row, fused);
                    }
                }
            }
            Paths::Eight => {
                let end = (y1 + overlap).min(self.h);
                let n = self.w * self.dp;
                for y in start..end {
                    self.sweep_row::<AVX>(work, y, y == start, false, false, false);
                    let k = y - start;
                    work.volume[k * n..(k + 1) * n].copy_from_slice(&work.sum);
                }
                for y in (start..end).rev() {
                    let k = y - start;
                    work.sum.copy_from_slice(&work.volume[k * n..(k + 1) * n]);
                    let select = y >= y0 && y < y1;
                    let fused = self.sweep_row::<AVX>(work, y, y + 1 == end, true, true, select);
                    if select {
                        let row = &mut out[(y - y0) * self.w..(y - y0 + 1) * self.w];
                        self.select_row::<AVX>(work, y, row, fused);
                    }
                }
            }
        }
    }

    /// One row of the four paths that come from the previous row and the previous pixel
    /// (left to right, or with `reverse` from the next row and pixel, right to left):
    /// their sum is written (`add`: added) into `work.sum`. Per pixel: the census costs,
    /// the four recurrences in `u8`, their sum in `i16`, all in the first-level cache;
    /// the three paths from the previous row are updated in place. With `select` the AVX2
    /// sweep also selects each pixel's winner from its final sums (into `work.win`;
    /// returns whether it did).
    #[inline(always)]
    fn sweep_row<const AVX: bool>(
        &self,
        work: &mut BandWork,
        y: usize,
        first: bool,
        reverse: bool,
        add: bool,
        select: bool,
    ) -> bool {
        let (w, dp) = (self.w, self.dp);
        let s = dp + 2;
        let nd = self.params.num_disparities;
        // Validated: 0 <= p1 < p2 <= P2_MAX < 256.
        let p1 = self.params.p1 as u8;
        let table = self.p2_table;
        let g = &self.grey[y * w..(y + 1) * w];
        // The row the vertical paths come from (unused on a band's first row).
        let yp = if reverse { y + 1 } else { y.wrapping_sub(1) };
        let gp = if first {
            g
        } else {
            &self.grey[yp * w..(yp + 1) * w]
        };
        let p2_of = |a: u8, b: u8| table[usize::from(a.abs_diff(b))];
        let cl = &self.census_l[y * w..(y + 1) * w];
        let cr = &self.census_r[y * (w + dp)..(y + 1) * (w + dp)];
        #[cfg(target_arch = "x86_64")]
        if AVX && dp <= 4 * LANES {
            use crate::sgm_avx2::{Row, Winners, sweep_row};
            // One sweep writes, the second of eight paths (the only reverse one) adds.
            debug_assert!(reverse == add);
            if first {
                // Every path starts from zeros (see `sweep_row`).
                for (v, m) in work.vert.iter_mut().zip(&mut work.vert_min) {
                    for slot in v.chunks_exact_mut(s) {
                        slot[1..=dp].fill(0);
                    }
                    m.fill(0);
                }
            }
            let [gpad, gppad] = &mut work.grey_pad;
            for (dst, src) in [(&mut *gpad, g), (&mut *gppad, gp)] {
                dst[1..=w].copy_from_slice(src);
            }
            let [v0, v1, v2] = &mut work.vert;
            let [win, ok, num, den] = &mut work.win;
            let [m0, m1, m2] = &mut work.vert_min;
            let n = 8 * (w + dp);
            let row = Row {
                cl,
                bytes: &self.census_r_bytes[y * n..(y + 1) * n],
                planes: &mut work.planes,
                nib: &mut work.nibbles,
                g: gpad,
                gp: gppad,
                table,
                p2: &mut work.p2_rows,
                p1,
                nd,
                outside: OUTSIDE_COST,
                y,
                sum: &mut work.sum,
                v: [v0, v1, v2],
                m: [m0, m1, m2],
                winners: select.then_some(Winners { win, ok, num, den }),
                unique_t: (self.params.uniqueness_percent > 0).then_some(self.unique_t),
            };
            // SAFETY: `AVX` is true only inside `Ctx::band_avx2`, which runs after
            // `is_x86_feature_detected!("avx2")`.
            #[allow(unsafe_code)]
            unsafe {
                match (dp / LANES, reverse) {
                    (1, false) => sweep_row::<1, 2, false>(row),
                    (2, false) => sweep_row::<2, 4, false>(row),
                    (3, false) => sweep_row::<3, 6, false>(row),
                    (_, false) => sweep_row::<4, 8, false>(row),
                    (1, true) => sweep_row::<1, 2, true>(row),
                    (2, true) => sweep_row::<2, 4, true>(row),
                    (3, true) => sweep_row::<3, 6, true>(row),
                    (_, true) => sweep_row::<4, 8, true>(row),
                }
            }
            return select;
        }
        let BandWork {
            cost,
            acc,
            sum,
            vert,
            vert_min,
            tmp,
            saved,
            h_prev,
            h_cur,
            ..
        } = work;
        let [v0, v1, v2] = vert;
        let [m0, m1, m2] = vert_min;
        let mut h_min = 0u8;
        let mut saved_min = 0u8;
        for i in 0..w {
            let x = if reverse { w - 1 - i } else { i };
            // cr[w - 1 - x + d] is the right census at x - d.
            pixel_cost(cl[x], &cr[w - 1 - x..w - 1 - x + dp], (x + 1).min(nd), cost);
            // Horizontal path.
            let gx = g[x];
            // The pixel behind in the sweep's order (x - 1 forward, x + 1 reverse).
            let xb = if reverse { x + 1 } else { x.wrapping_sub(1) };
            h_min = if i == 0 {
                start_path(cost, h_cur, acc, false)
            } else {
                step(cost, h_prev, h_min, p1, p2_of(gx, g[xb]), h_cur, acc, false)
            };
            std::mem::swap(h_prev, h_cur);
            // Vertical path: its source is this pixel's slot.
            let slot = &mut v0[x * s..(x + 1) * s];
            m0[x] = if first {
                start_path(cost, slot, acc, true)
            } else {
                tmp.copy_from_slice(slot);
                step(cost, tmp, m0[x], p1, p2_of(gx, gp[x]), slot, acc, true)
            };
            // Diagonal from the pixel behind: its slot was overwritten, the copy is saved.
            let slot = &mut v1[x * s..(x + 1) * s];
            let old_min = m1[x];
            tmp.copy_from_slice(slot);
            m1[x] = if first || i == 0 {
                start_path(cost, slot, acc, true)
            } else {
                step(
                    cost,
                    saved,
                    saved_min,
                    p1,
                    p2_of(gx, gp[xb]),
                    slot,
                    acc,
                    true,
                )
            };
            std::mem::swap(saved, tmp);
            saved_min = old_min;
            // Diagonal from the pixel ahead: its slot still holds the previous row.
            let ahead = if reverse {
                x.checked_sub(1)
            } else {
                (x + 1 < w).then_some(x + 1)
            };
            m2[x] = match ahead {
                Some(ax) if !first => {
                    let (dst, src) = if reverse {
                        let (a, b) = v2.split_at_mut(x * s);
                        (&mut b[..s], &a[ax * s..(ax + 1) * s])
                    } else {
                        let (a, b) = v2.split_at_mut(ax * s);
                        (&mut a[x * s..(x + 1) * s], &b[..s])
                    };
                    step(cost, src, m2[ax], p1, p2_of(gx, gp[ax]), dst, acc, true)
                }
                _ => start_path(cost, &mut v2[x * s..(x + 1) * s], acc, true),
            };
            let out = &mut sum[x * dp..(x + 1) * dp];
            if add {
                for (o, a) in out.iter_mut().zip(acc.iter()) {
                    *o += *a;
                }
            } else {
                out.copy_from_slice(acc);
            }
        }
        false
    }

    /// Winner-takes-all with uniqueness, sub-pixel refinement and the left-right check
    /// for the row in `work.sum` (`fused`: the AVX2 sweep has selected the winners).
    #[inline(always)]
    fn select_row<const AVX: bool>(
        &self,
        work: &mut BandWork,
        y: usize,
        out: &mut [f32],
        fused: bool,
    ) {
        let (w, dp) = (self.w, self.dp);
        let nd = self.params.num_disparities;
        let sum = &work.sum;
        // Right image: right_best[w - 1 - xr + d] = min over the diagonal S(xr + d, d).
        // The left-right check then asks whether that minimum is attained within
        // `lr_max_diff` of the left winner (the argmin test without storing argmins).
        k_diagonal_minima::<AVX>(sum, w, dp, &mut work.right_best);
        let tex_min = self.tex_min;
        let tex = &self.texture[y * w..(y + 1) * w];
        #[cfg(target_arch = "x86_64")]
        if AVX && fused {
            use crate::sgm_avx2::{Select, Winners, select_row};
            let [win, ok, num, den] = &mut work.win;
            let a = Select {
                sum,
                right_best: &work.right_best,
                lr_max_diff: self.params.lr_max_diff,
                nd,
                tex,
                tex_min,
                winners: Winners { win, ok, num, den },
                out,
            };
            // SAFETY: as in `k_argmin`.
            #[allow(unsafe_code)]
            unsafe {
                match dp / CH {
                    2 => select_row::<2>(a),
                    4 => select_row::<4>(a),
                    6 => select_row::<6>(a),
                    _ => select_row::<8>(a),
                }
            };
            return;
        }
        for (x, sx) in sum.chunks_exact(dp).enumerate() {
            let lim = (x + 1).min(nd);
            let (best_d, best) = k_argmin::<AVX>(&sx[..lim]);
            let mut valid = true;
            if self.params.uniqueness_percent > 0 {
                // best * 100 > ratio * v for some v outside best ± 1, i.e. v < t:
                let t = self.unique_t[best.max(0) as usize];
                if k_any_below_outside::<AVX>(&sx[..lim], best_d, t) {
                    valid = false;
                }
            }
            if valid && self.params.lr_max_diff >= 0 {
                let xr = x - best_d;
                let r = self.params.lr_max_diff as usize;
                let right_min = work.right_best[w - 1 - xr];
                // S(xr + k, k) for k within r of best_d (and inside the row).
                let lo = best_d.saturating_sub(r);
                let hi = (best_d + r).min(nd - 1).min(w - 1 - xr);
                let near = (lo..=hi)
                    .map(|k| sum[(xr + k) * dp + k])
                    .min()
                    .unwrap_or(i16::MAX);
                if near > right_min {
                    valid = false;
                }
            }
            if tex_min > 0 && tex[x] < tex_min {
                valid = false;
            }
            out[x] = if !valid {
                f32::INFINITY
            } else {
                subpixel(sx, best_d, lim)
            };
        }
    }
}

/// Sub-pixel disparity: the vertex of the parabola through `S(d-1), S(d), S(d+1)` around
/// the winner `d` (`d` itself at the ends of the candidates `0..lim`).
#[inline(always)]
pub(crate) fn subpixel(sx: &[i16], best_d: usize, lim: usize) -> f32 {
    if best_d > 0 && best_d + 1 < lim {
        let a = f32::from(sx[best_d - 1]);
        let b = f32::from(sx[best_d]);
        let c = f32::from(sx[best_d + 1]);
        let den = a - 2.0 * b + c;
        let off = if den > 0.0 {
            ((a - c) / (2.0 * den)).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        best_d as f32 + off
    } else {
        best_d as f32
    }
}

/// Census Hamming costs of one pixel against `r[d]` (the right census at `x - d`);
/// disparities from `lim` on look outside the right image.
#[inline(always)]
fn pixel_cost(a: u64, r: &[u64], lim: usize, out: &mut [u8]) {
    for (o, &rv) in out.iter_mut().zip(r) {
        *o = (a ^ rv).count_ones() as u8;
    }
    out[lim..].fill(OUTSIDE_COST);
}

/// Path start: `L = C`; adds (`add`) or writes `L` into `acc`; returns `min L`.
#[inline(always)]
fn start_path(c: &[u8], out: &mut [u8], acc: &mut [i16], add: bool) -> u8 {
    let dp = c.len();
    out[1..dp + 1].copy_from_slice(c);
    let mut mn = [u8::MAX; LANES];
    let (cc, _) = c.as_chunks::<LANES>();
    let (ac, _) = acc.as_chunks_mut::<LANES>();
    for (c, a) in cc.iter().zip(ac.iter_mut()) {
        for l in 0..LANES {
            a[l] = if add {
                a[l] + i16::from(c[l])
            } else {
                i16::from(c[l])
            };
            mn[l] = mn[l].min(c[l]);
        }
    }
    hmin(&mn)
}

/// One step of the SGM recurrence for one pixel: `out[1 + d] = L(p, d)` from `prev[1 + d]
/// = L(p - r, d)` (guards at 0 and `D + 1`); adds (`add`) or writes `L` into `acc` and
/// returns `min_d L`. In `u8`: every term of the minimum is at least `prev_min`, so the
/// subtraction cannot wrap, and `L <= C + P2 <= 255`; `prev_min + P2` may saturate at 255,
/// which then exceeds the other terms as the exact sum would.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn step(
    c: &[u8],
    prev: &[u8],
    prev_min: u8,
    p1: u8,
    p2: u8,
    out: &mut [u8],
    acc: &mut [i16],
    add: bool,
) -> u8 {
    let dp = c.len();
    let lo = &prev[0..dp];
    let mid = &prev[1..dp + 1];
    let hi = &prev[2..dp + 2];
    let o = &mut out[1..dp + 1];
    let jump = prev_min.saturating_add(p2);
    let mut mn = [u8::MAX; LANES];
    let (oc, _) = o.as_chunks_mut::<LANES>();
    let (cc, _) = c.as_chunks::<LANES>();
    let (ac, _) = acc.as_chunks_mut::<LANES>();
    let (lc, _) = lo.as_chunks::<LANES>();
    let (mc, _) = mid.as_chunks::<LANES>();
    let (hc, _) = hi.as_chunks::<LANES>();
    for (((((o, c), a), l), m), hh) in oc
        .iter_mut()
        .zip(cc)
        .zip(ac.iter_mut())
        .zip(lc)
        .zip(mc)
        .zip(hc)
    {
        for k in 0..LANES {
            let side = l[k].min(hh[k]).saturating_add(p1);
            let v = (m[k].min(side).min(jump).wrapping_sub(prev_min)).saturating_add(c[k]);
            o[k] = v;
            a[k] = if add {
                a[k] + i16::from(v)
            } else {
                i16::from(v)
            };
            mn[k] = mn[k].min(v);
        }
    }
    hmin(&mn)
}

#[inline(always)]
fn hmin(v: &[u8; LANES]) -> u8 {
    let mut m = v[0];
    for &x in &v[1..] {
        m = m.min(x);
    }
    m
}

/// Index and value of the smallest entry (the first one on ties): the minimum over
/// 16-lane chunks, then the first chunk holding it.
#[inline(always)]
fn argmin(s: &[i16]) -> (usize, i16) {
    let (sc, rest) = s.as_chunks::<CH>();
    let mut acc = [i16::MAX; CH];
    for ch in sc {
        min_into(&mut acc, ch);
    }
    let m = rest.iter().fold(hmin16(&acc), |a, &v| a.min(v));
    for (j, ch) in sc.iter().enumerate() {
        let mask = eq_mask(ch, m);
        if mask != 0 {
            return (j * CH + mask.trailing_zeros() as usize, m);
        }
    }
    let l = rest.iter().position(|&v| v == m).unwrap_or(0);
    (sc.len() * CH + l, m)
}

/// `b = min(b, s)` lane by lane (a function of two references, so that the compiler
/// knows they do not alias and vectorises it).
#[inline(always)]
fn min_into(b: &mut [i16; CH], s: &[i16; CH]) {
    for l in 0..CH {
        b[l] = b[l].min(s[l]);
    }
}

/// `acc += (s < t)` lane by lane.
#[inline(always)]
fn count_below(acc: &mut [i16; CH], s: &[i16; CH], t: i16) {
    for l in 0..CH {
        acc[l] += i16::from(s[l] < t);
    }
}

/// Bit `l` set where `s[l] == m`.
#[inline(always)]
fn eq_mask(s: &[i16; CH], m: i16) -> u32 {
    let mut eq = [0u8; CH];
    for l in 0..CH {
        eq[l] = u8::from(s[l] == m);
    }
    (0..CH).fold(0u32, |a, l| a | (u32::from(eq[l]) << l))
}

#[inline(always)]
fn hmin16(v: &[i16; CH]) -> i16 {
    let mut m = v[0];
    for &x in &v[1..] {
        m = m.min(x);
    }
    m
}

/// [`argmin`], with the AVX2 kernel when `AVX` (whole chunks only).
#[inline(always)]
fn k_argmin<const AVX: bool>(s: &[i16]) -> (usize, i16) {
    #[cfg(target_arch = "x86_64")]
    if AVX && !s.is_empty() && s.len().is_multiple_of(CH) {
        // SAFETY: `AVX` is true only inside `Ctx::band_avx2`, which runs after
        // `is_x86_feature_detected!("avx2")`.
        #[allow(unsafe_code)]
        return unsafe { crate::sgm_avx2::argmin(s) };
    }
    argmin(s)
}

/// `rb[w - 1 - x + d] = min(rb[..], S(x, d))` over the row's sums, with the AVX2 kernel
/// when `AVX` (up to 128 disparities).
#[inline(always)]
fn k_diagonal_minima<const AVX: bool>(sum: &[i16], w: usize, dp: usize, rb: &mut [i16]) {
    #[cfg(target_arch = "x86_64")]
    if AVX && dp <= 8 * CH {
        use crate::sgm_avx2::diagonal_minima;
        // SAFETY: as in `k_argmin`.
        #[allow(unsafe_code)]
        unsafe {
            match dp / CH {
                2 => diagonal_minima::<2>(sum, rb),
                4 => diagonal_minima::<4>(sum, rb),
                6 => diagonal_minima::<6>(sum, rb),
                _ => diagonal_minima::<8>(sum, rb),
            }
        };
        return;
    }
    rb.fill(i16::MAX);
    for (x, sx) in sum.chunks_exact(dp).enumerate() {
        let base = w - 1 - x;
        let (bc, _) = rb[base..base + dp].as_chunks_mut::<CH>();
        let (sc, _) = sx.as_chunks::<CH>();
        for (b, s) in bc.iter_mut().zip(sc) {
            min_into(b, s);
        }
    }
}

/// [`any_below_outside`], with the AVX2 kernel when `AVX` (whole chunks only).
#[inline(always)]
fn k_any_below_outside<const AVX: bool>(s: &[i16], best: usize, t: i16) -> bool {
    #[cfg(target_arch = "x86_64")]
    if AVX && s.len().is_multiple_of(CH) {
        // SAFETY: as in `k_argmin`.
        #[allow(unsafe_code)]
        let all = unsafe { crate::sgm_avx2::count_below(s, t) };
        return all > count_near(s, best, t);
    }
    any_below_outside(s, best, t)
}

/// Entries within `best ± 1` below `t`.
#[inline(always)]
fn count_near(s: &[i16], best: usize, t: i16) -> u32 {
    s[best.saturating_sub(1)..(best + 2).min(s.len())]
        .iter()
        .map(|&v| u32::from(v < t))
        .sum()
}

/// Whether an entry of `s` with `|d - best| > 1` is below `t`: all entries below `t`
/// counted over 16-lane chunks, minus those within `best ± 1`.
#[inline(always)]
fn any_below_outside(s: &[i16], best: usize, t: i16) -> bool {
    let (sc, rest) = s.as_chunks::<CH>();
    let mut acc = [0i16; CH];
    for ch in sc {
        count_below(&mut acc, ch, t);
    }
    let all: u32 = acc.iter().map(|&c| c as u32).sum::<u32>()
        + rest.iter().map(|&v| u32::from(v < t)).sum::<u32>();
    all > count_near(s, best, t)
}

/// Side of the blocks of [`noise_sigma`].
const NOISE_BLOCK: usize = 8;
/// Step between the blocks of [`noise_sigma`] (a quarter of the image is sampled).
const NOISE_STEP: usize = 16;
/// The percentile of the blocks' estimates taken as the image's noise.
const NOISE_PERCENTILE: usize = 5;

/// Number of blocks [`noise_sigma`] samples in a `w x h` image.
pub fn noise_block_count(w: usize, h: usize) -> usize {
    let n = |len: usize| {
        if len >= NOISE_BLOCK + 2 {
            (len - NOISE_BLOCK - 2) / NOISE_STEP + 1
        } else {
            0
        }
    };
    n(w) * n(h)
}

/// The noise standard deviation of `img` in grey levels: Immerkær's estimator ("Fast
/// noise variance estimation", CVIU 1996), `sigma = sqrt(pi / 2) / 6 mean |I * N|` with
/// `N = [1 -2 1; -2 4 -2; 1 -2 1]` (blind to planes and ramps; on white noise its
/// response has standard deviation `6 sigma`), computed on 8x8 blocks every 16 pixels.
/// Texture only adds to a block's value, so the image's noise is taken from its flattest
/// blocks: the 5th percentile of the blocks' values. Blocks without any variation
/// (saturated or synthetic flat areas) carry no information on the noise and are left
/// out; 0 if every block is flat. On pure noise the 5th percentile lies about 15 %
/// below `sigma` (the spread of a 64-pixel mean); [`Texture::PerNoiseSigma`] is set
/// with that estimate. `scratch` holds one entry per block
/// ([`noise_block_count`]; no allocation once it has that capacity).
pub fn noise_sigma(img: &GrayImage, scratch: &mut Vec<u32>) -> f64 {
    let (w, h) = img.dims();
    let d = img.data();
    scratch.clear();
    let mut y0 = 1;
    while y0 + NOISE_BLOCK < h {
        let mut x0 = 1;
        while x0 + NOISE_BLOCK < w {
            let mut sum = 0u32;
            for y in y0..y0 + NOISE_BLOCK {
                let a = &d[(y - 1) * w..y * w];
                let b = &d[y * w..(y + 1) * w];
                let c = &d[(y + 1) * w..(y + 2) * w];
                for x in x0..x0 + NOISE_BLOCK {
                    let px = |r: &[u8], i: usize| i32::from(r[i]);
                    let corners = px(a, x - 1) + px(a, x + 1) + px(c, x - 1) + px(c, x + 1);
                    let edges = px(a, x) + px(c, x) + px(b, x - 1) + px(b, x + 1);
                    sum += (4 * px(b, x) - 2 * edges + corners).unsigned_abs();
                }
            }
            if sum > 0 {
                scratch.push(sum);
            }
            x0 += NOISE_STEP;
        }
        y0 += NOISE_STEP;
    }
    if scratch.is_empty() {
        return 0.0;
    }
    let k = scratch.len() * NOISE_PERCENTILE / 100;
    let (_, &mut v, _) = scratch.select_nth_unstable(k);
    let mean = f64::from(v) / (NOISE_BLOCK * NOISE_BLOCK) as f64;
    mean * (std::f64::consts::PI / 2.0).sqrt() / 6.0
}

/// Per pixel, the sum over the 9x7 census window (borders clamped) of the horizontal
/// grey-level differences `|I(x+1, y) - I(x-1, y)|` (at most 255 x 63, fits a `u16`).
/// `rows` holds `W H` values of scratch (the horizontal sums).
fn texture_sums(img: &GrayImage, out: &mut [u16], rows: &mut [u16], grad: &mut [u16]) {
    let (w, h) = img.dims();
    let data = img.data();
    // Horizontal 9-sums of the differences per row (nine shifted copies of the row's
    // differences, padded by 4 clamped entries on each side, added whole-row so that
    // they vectorise), then vertical 7-sums of whole rows (running sums over the clamped
    // rows, row-wise for the same reason).
    let grad = &mut grad[..w + 8];
    for y in 0..h {
        let row = &data[y * w..(y + 1) * w];
        let g = |x: usize| u16::from(row[(x + 1).min(w - 1)].abs_diff(row[x.saturating_sub(1)]));
        let (inner, tail) = grad[4..].split_at_mut(w);
        if w > 2 {
            inner[0] = g(0);
            inner[w - 1] = g(w - 1);
            for ((o, &a), &b) in inner[1..w - 1].iter_mut().zip(&row[2..]).zip(&row[..w - 2]) {
                *o = u16::from(a.abs_diff(b));
            }
        } else {
            for (x, o) in inner.iter_mut().enumerate() {
                *o = g(x);
            }
        }
        let (first, last) = (inner[0], inner[w - 1]);
        tail.fill(last);
        grad[..4].fill(first);
        let o = &mut rows[y * w..(y + 1) * w];
        o.copy_from_slice(&grad[..w]);
        for i in 1..9 {
            for (v, &d) in o.iter_mut().zip(&grad[i..i + w]) {
                *v += d;
            }
        }
    }
    let clamp = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
    let row = |y: isize| &rows[clamp(y, h) * w..(clamp(y, h) + 1) * w];
    let (first, rest) = out.split_at_mut(w);
    first.fill(0);
    for dy in -3..=3 {
        for (o, &v) in first.iter_mut().zip(row(dy)) {
            *o += v;
        }
    }
    let mut prev = &*first;
    for (y, o) in rest.chunks_exact_mut(w).enumerate() {
        // Row y + 1 from row y: add row y + 5 - 1 = y + 4, drop row y - 3.
        let yi = y as isize;
        for (((o, &p), &a), &d) in o.iter_mut().zip(prev).zip(row(yi + 4)).zip(row(yi - 3)) {
            *o = p + a - d;
        }
        prev = o;
    }
}

/// 9x7 census of `img` into `out` (`W H`), borders replicated. Bit `k` is set when the
/// `k`-th window pixel (row-major, centre skipped) is darker than the centre. `scratch`
/// holds [`census_scratch_len`] bytes: the bits are gathered eight offsets at a time in
/// byte planes (16 lanes per SSE2 vector) and then packed into the `u64`s; each window
/// row is first copied with its border pixels replicated 4 times on both sides, so
/// that every column is a shifted contiguous slice.
///
/// # Panics
/// If `out.len() != W H` or `scratch` is shorter (caller's sizing error).
pub fn census_transform(img: &GrayImage, out: &mut [u64], scratch: &mut [u8]) {
    census_dispatch(img, out, scratch, None);
}

/// [`census_transform`], or with `byte_planes = Some((planes, D))` instead the census as
/// 8 byte planes per row (`8 (W + D)` bytes a row, plane `b` holding bits `8b..8b+8`),
/// each row reversed (`W - 1 - x`) and padded by `D` copies of its pixel 0 (`out` is
/// then scratch).
fn census_dispatch(
    img: &GrayImage,
    out: &mut [u64],
    scratch: &mut [u8],
    byte_planes: Option<(&mut [u8], usize)>,
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        #[allow(unsafe_code)]
        unsafe {
            census_avx2(img, out, scratch, byte_planes)
        };
        return;
    }
    census_body::<false>(img, out, scratch, byte_planes);
}

/// [`census_body`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn census_avx2(
    img: &GrayImage,
    out: &mut [u64],
    scratch: &mut [u8],
    byte_planes: Option<(&mut [u8], usize)>,
) {
    census_body::<true>(img, out, scratch, byte_planes);
}

/// Scratch bytes of [`census_transform`] for images `w` wide.
pub fn census_scratch_len(w: usize) -> usize {
    8 * w + 7 * (w + 8)
}

/// One byte plane of the census: bit `i` of `out[x]` set where `srcs[i][x] < centre[x]`
/// (all bits of a byte gathered in registers, one store; vectorised over `x`, by hand in
/// the AVX2 build).
#[inline(always)]
fn census_plane<const K: usize, const AVX: bool>(srcs: [&[u8]; K], centre: &[u8], out: &mut [u8]) {
    #[cfg(target_arch = "x86_64")]
    if AVX {
        // SAFETY: `AVX` is true only inside `census_avx2`, which runs after
        // `is_x86_feature_detected!("avx2")`.
        #[allow(unsafe_code)]
        unsafe {
            crate::sgm_avx2::census_plane(srcs, centre, out)
        };
        return;
    }
    let w = out.len();
    let srcs = srcs.map(|s| &s[..w]);
    let centre = &centre[..w];
    for x in 0..w {
        let c = centre[x];
        let mut acc = 0u8;
        for (bit, s) in srcs.iter().enumerate() {
            acc |= u8::from(s[x] < c) << bit;
        }
        out[x] = acc;
    }
}

#[inline(always)]
fn census_body<const AVX: bool>(
    img: &GrayImage,
    out: &mut [u64],
    scratch: &mut [u8],
    mut byte_planes: Option<(&mut [u8], usize)>,
) {
    let (w, h) = img.dims();
    let data = img.data();
    let (planes, padded) = scratch[..census_scratch_len(w)].split_at_mut(8 * w);
    let pw = w + 8;
    for y in 0..h {
        let centre = &data[y * w..(y + 1) * w];
        // The window's 7 rows, each padded by 4 replicated pixels on both sides.
        for (r, dst) in padded.chunks_exact_mut(pw).enumerate() {
            let yy = (y + r).saturating_sub(3).min(h - 1);
            let row = &data[yy * w..(yy + 1) * w];
            dst[..4].fill(row[0]);
            dst[4..w + 4].copy_from_slice(row);
            dst[w + 4..].fill(row[w - 1]);
        }
        let padded: &[u8] = padded;
        // Window pixel `k` (row-major, the centre, 31, skipped) as a shifted row slice.
        let src = |k: usize| {
            let q = if k < 31 { k } else { k + 1 };
            let start = (q / 9) * pw + q % 9;
            &padded[start..start + w]
        };
        for (b, plane) in planes.chunks_exact_mut(w).enumerate() {
            // Plane `b` holds bits `8 b .. 8 b + 8` (the last one 6 of the 62).
            if b < 7 {
                census_plane::<8, AVX>(std::array::from_fn(|i| src(8 * b + i)), centre, plane);
            } else {
                census_plane::<6, AVX>(std::array::from_fn(|i| src(56 + i)), centre, plane);
            }
        }
        if let Some((bytes, dp)) = byte_planes.as_mut() {
            let n = w + *dp;
            let rows = &mut bytes[y * 8 * n..(y + 1) * 8 * n];
            for (src, dst) in planes.chunks_exact(w).zip(rows.chunks_exact_mut(n)) {
                for (d, &v) in dst.iter_mut().zip(src.iter().rev()) {
                    *d = v;
                }
                dst[w..].fill(src[0]);
            }
            // The byte planes are all the AVX2 sweep reads of this image.
            continue;
        }
        let o = &mut out[y * w..(y + 1) * w];
        #[cfg(target_arch = "x86_64")]
        if AVX {
            // SAFETY: `AVX` is true only inside `census_avx2`, which runs after
            // `is_x86_feature_detected!("avx2")`.
            #[allow(unsafe_code)]
            unsafe {
                crate::sgm_avx2::pack_census_row(planes, o)
            };
            continue;
        }
        for (x, ov) in o.iter_mut().enumerate() {
            *ov = u64::from_le_bytes([
                planes[x],
                planes[w + x],
                planes[2 * w + x],
                planes[3 * w + x],
                planes[4 * w + x],
                planes[5 * w + x],
                planes[6 * w + x],
                planes[7 * w + x],
            ]);
        }
    }
}

/// Spread a plain census (`W H`) into reversed, padded rows: `out[y (W + D) + W - 1 - x]
/// = census(x, y)`, and the `D` entries after a row repeat its pixel 0.
fn reverse_rows(plain: &[u64], w: usize, h: usize, dp: usize, out: &mut [u64]) {
    for y in 0..h {
        let src = &plain[y * w..(y + 1) * w];
        let dst = &mut out[y * (w + dp)..(y + 1) * (w + dp)];
        for (d, s) in dst[..w].iter_mut().zip(src.iter().rev()) {
            *d = *s;
        }
        dst[w..].fill(src[0]);
    }
}

/// Workspace of the speckle filter.
#[derive(Debug)]
struct SpeckleWork {
    /// Per run (a maximal horizontal run of finite pixels, each within range of the one
    /// before it): the union-find forest (roots point to themselves; a parent's index is
    /// at most its child's) and, at the roots, the region's size.
    parent: Vec<u32>,
    size: Vec<u32>,
    /// Per run: its first and last pixel's column.
    start: Vec<u32>,
    end: Vec<u32>,
    /// The runs of row `y` are `first[y]..first[y + 1]`.
    first: Vec<u32>,
    /// Per pixel of the current row (0 or 1, padded with 0 to whole words): finite, within
    /// range of the pixel to the left, within range of the pixel above.
    bytes: [Vec<u8>; 3],
    /// The same as bits (`W / 64` words rounded up).
    bits: [Vec<u64>; 3],
}

impl SpeckleWork {
    fn new(w: usize, h: usize) -> Self {
        let words = w.div_ceil(64);
        Self {
            parent: vec![0; w * h],
            size: vec![0; w * h],
            start: vec![0; w * h],
            end: vec![0; w * h],
            first: vec![0; h + 1],
            bytes: std::array::from_fn(|_| vec![0; 64 * words]),
            bits: std::array::from_fn(|_| vec![0; words]),
        }
    }
}

/// The root of `p`'s tree, halving the path on the way.
#[inline(always)]
fn find_root(parent: &mut [u32], mut p: u32) -> u32 {
    loop {
        let q = parent[p as usize];
        if q == p {
            return p;
        }
        let g = parent[q as usize];
        parent[p as usize] = g;
        p = g;
    }
}

/// Whether a bit of `bits` in `lo..=hi` is set.
#[inline(always)]
fn any_bit(bits: &[u64], lo: usize, hi: usize) -> bool {
    let (a, b) = (lo / 64, hi / 64);
    let first = !0u64 << (lo % 64);
    let last = !0u64 >> (63 - hi % 64);
    if a == b {
        bits[a] & first & last != 0
    } else {
        bits[a] & first != 0 || bits[a + 1..b].iter().any(|&v| v != 0) || bits[b] & last != 0
    }
}

/// Bytes of 0 or 1 into bits (bit `i` of word `k` from byte `64 k + i`): eight bytes at a
/// time by one multiplication (byte `i` of the product's top byte is bit `i`; no carries
/// reach it).
fn pack_bits(bytes: &[u8], bits: &mut [u64]) {
    for (word, chunk) in bits.iter_mut().zip(bytes.chunks_exact(64)) {
        let (groups, _) = chunk.as_chunks::<8>();
        *word = groups.iter().enumerate().fold(0, |acc, (i, g)| {
            acc | ((u64::from_le_bytes(*g).wrapping_mul(0x0102_0408_1020_4080) >> 56) << (8 * i))
        });
    }
}

/// Invalidate (set to infinity) 4-connected regions of finite disparities, neighbours
/// within `range` of each other, of fewer than `max_size` pixels. Per row, the pixels'
/// tests (finite, close to the left, close above) are vector compares packed into bit
/// words; its runs (maximal sequences of finite pixels each close to its left
/// neighbour) are read off the bits and joined in a union-find forest over runs to the
/// runs above that they touch through a pixel close to the one above it (the smaller
/// root index wins, path halving; sizes at the roots). A final pass over the runs clears
/// those of small regions: the same regions as a flood fill (tested), with work per run
/// rather than per pixel.
fn filter_speckles(disp: &mut Image<f32>, max_size: usize, range: f32, work: &mut SpeckleWork) {
    let (w, h) = disp.dims();
    let d = disp.data_mut();
    let words = w.div_ceil(64);
    let SpeckleWork {
        parent,
        size,
        start,
        end,
        first,
        bytes,
        bits,
    } = work;
    // `|a - b| <= range` is false when either is infinite (`range` is finite).
    let close = |a: f32, b: f32| u8::from((a - b).abs() <= range);
    let mut runs = 0usize;
    for y in 0..h {
        first[y] = runs as u32;
        let row = &d[y * w..(y + 1) * w];
        let [fin, left, up] = bytes;
        for (f, &v) in fin[..w].iter_mut().zip(row) {
            *f = u8::from(v.abs() < f32::INFINITY);
        }
        left[0] = 0;
        for ((l, &a), &b) in left[1..w].iter_mut().zip(&row[1..]).zip(row) {
            *l = close(a, b);
        }
        if y > 0 {
            let above = &d[(y - 1) * w..y * w];
            for ((u, &a), &b) in up[..w].iter_mut().zip(row).zip(above) {
                *u = close(a, b);
            }
        } else {
            up[..w].fill(0);
        }
        for (b, bi) in bytes.iter().zip(bits.iter_mut()) {
            pack_bits(b, bi);
        }
        let [fin, left, up] = &*bits;
        // Runs start at finite pixels not close to their left neighbour, and end at finite
        // pixels whose right neighbour is not close to them (the starts and ends
        // alternate, a one-pixel run has both).
        let upper = first[y.saturating_sub(1)] as usize..runs;
        let mut j = upper.start;
        let mut next_start = None;
        for k in 0..words {
            let starts = fin[k] & !left[k];
            let next_left = if k + 1 < words { left[k + 1] } else { 0 };
            let ends = fin[k] & !((left[k] >> 1) | (next_left << 63));
            let (mut s_bits, mut e_bits) = (starts, ends);
            while e_bits != 0 {
                // The next run's start, in this word or carried over from an earlier one.
                let s = match next_start.take() {
                    Some(s) => s,
                    None => {
                        let s = 64 * k + s_bits.trailing_zeros() as usize;
                        s_bits &= s_bits - 1;
                        s
                    }
                };
                let e = 64 * k + e_bits.trailing_zeros() as usize;
                e_bits &= e_bits - 1;
                let a = runs;
                runs += 1;
                (parent[a], size[a], start[a], end[a]) =
                    (a as u32, (e + 1 - s) as u32, s as u32, e as u32);
                // The runs above that overlap this one, in order: joined if some pixel of
                // the overlap is close to the one above it.
                while j < upper.end && (end[j] as usize) < s {
                    j += 1;
                }
                while j < upper.end && (start[j] as usize) <= e {
                    let (lo, hi) = ((start[j] as usize).max(s), (end[j] as usize).min(e));
                    if any_bit(up, lo, hi) {
                        let (ra, rb) = (find_root(parent, a as u32), find_root(parent, j as u32));
                        if ra != rb {
                            let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
                            parent[hi as usize] = lo;
                            size[lo as usize] += size[hi as usize];
                        }
                    }
                    if end[j] as usize > e {
                        // It reaches past this run: the next one may touch it too.
                        break;
                    }
                    j += 1;
                }
            }
            if s_bits != 0 {
                // A run that continues into the next word.
                debug_assert!(s_bits.count_ones() == 1 && next_start.is_none());
                next_start = Some(64 * k + s_bits.trailing_zeros() as usize);
            }
        }
    }
    first[h] = runs as u32;
    // Flatten in order (a parent precedes its child, so it points to its root already)
    // and clear the runs of small regions.
    for y in 0..h {
        for a in first[y] as usize..first[y + 1] as usize {
            let r = parent[parent[a] as usize];
            parent[a] = r;
            if (size[r as usize] as usize) < max_size {
                d[y * w + start[a] as usize..=y * w + end[a] as usize].fill(f32::INFINITY);
            }
        }
    }
}

/// The flood-fill speckle filter (the oracle of [`filter_speckles`]'s test).
#[cfg(test)]
fn filter_speckles_flood(disp: &mut Image<f32>, max_size: usize, range: f32) {
    let (w, h) = disp.dims();
    let d = disp.data_mut();
    let mut label = vec![0u32; w * h];
    let (mut stack, mut members) = (Vec::new(), Vec::new());
    let mut next = 1u32;
    for start in 0..w * h {
        if label[start] != 0 || !d[start].is_finite() {
            continue;
        }
        stack.clear();
        members.clear();
        stack.push(start);
        label[start] = next;
        while let Some(p) = stack.pop() {
            members.push(p);
            let (x, y) = (p % w, p / w);
            let dv = d[p];
            let mut visit = |q: usize, stack: &mut Vec<usize>| {
                if label[q] == 0 && d[q].is_finite() && (d[q] - dv).abs() <= range {
                    label[q] = next;
                    stack.push(q);
                }
            };
            if x > 0 {
                visit(p - 1, &mut stack);
            }
            if x + 1 < w {
                visit(p + 1, &mut stack);
            }
            if y > 0 {
                visit(p - w, &mut stack);
            }
            if y + 1 < h {
                visit(p + w, &mut stack);
            }
        }
        if members.len() < max_size {
            for &m in &members {
                d[m] = f32::INFINITY;
            }
        }
        next += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{Rig, textured_scene};

    /// A 160x96 rig, for quick pairs.
    fn tiny_rig() -> Rig {
        Rig {
            width: 160,
            height: 96,
            f: 125.0,
            cx: 79.5,
            cy: 47.5,
            baseline: 0.12,
        }
    }

    /// A flat (untextured) band gets no disparity with the texture threshold, and keeps
    /// SGM's fill-in without it; the textured rest is unaffected.
    #[test]
    fn untextured_band_is_invalid() {
        let rig = tiny_rig();
        let pair = textured_scene(1).render_pair(&rig);
        let (mut l, mut r) = (pair.left.rgb.to_gray(), pair.right.rgb.to_gray());
        // Rows 10..30 a uniform grey in both images (a wall's top under even light).
        for img in [&mut l, &mut r] {
            let w = img.width();
            for v in &mut img.data_mut()[10 * w..30 * w] {
                *v = 140;
            }
        }
        let run = |texture| {
            let params = SgmParams {
                num_disparities: 48,
                texture,
                ..SgmParams::default()
            };
            let mut sgm = Sgm::new(params, rig.width, rig.height).unwrap();
            let mut out = Image::new(rig.width, rig.height, 0.0f32);
            sgm.compute(&l, &r, &mut out).unwrap();
            out
        };
        let valid = |img: &Image<f32>, rows: std::ops::Range<usize>| {
            let w = img.width();
            img.data()[rows.start * w..rows.end * w]
                .iter()
                .filter(|d| d.is_finite())
                .count()
        };
        let (with, without) = (run(Texture::Fixed(80)), run(Texture::Off));
        // Rows 14..26: the band minus the window's reach into textured rows.
        assert_eq!(valid(&with, 14..26), 0);
        assert!(valid(&without, 14..26) > 0);
        let (a, b) = (valid(&with, 50..90), valid(&without, 50..90));
        assert!(a <= b && (b - a) * 50 < b, "{a} vs {b}");
        // The default threshold, from the image's noise, does the same.
        let auto = run(SgmParams::default().texture);
        assert_eq!(valid(&auto, 14..26), 0);
        let a = valid(&auto, 50..90);
        assert!(a <= b && (b - a) * 50 < b, "{a} vs {b}");
    }

    /// The noise estimate: within 25 % (below) of the standard deviation of seeded noise
    /// on a shaded ramp, unmoved by strong texture on half the image, 0 on a flat image.
    #[test]
    fn noise_sigma_follows_the_noise() {
        let (w, h) = (320, 240);
        let mut scratch = Vec::with_capacity(noise_block_count(w, h));
        for sigma in [0.7, 1.5, 3.0] {
            let mut s = 0x9e37_79b9_7f4a_7c15u64 ^ (sigma * 10.0) as u64;
            let mut gauss = || {
                // Sum of 12 uniforms minus 6: approximately standard normal.
                let mut t = -6.0;
                for _ in 0..12 {
                    s = s
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    t += (s >> 11) as f64 / (1u64 << 53) as f64;
                }
                t
            };
            let mut img = GrayImage::new(w, h, 0);
            for (i, v) in img.data_mut().iter_mut().enumerate() {
                let (x, y) = (i % w, i / w);
                // A ramp, and on the right half a checkerboard texture of 4-pixel cells.
                let mut g = 60.0 + 0.3 * x as f64 + 0.1 * y as f64;
                if x >= w / 2 && ((x / 4) + (y / 4)) % 2 == 0 {
                    g += 40.0;
                }
                *v = (g + sigma * gauss()).round().clamp(0.0, 255.0) as u8;
            }
            let est = noise_sigma(&img, &mut scratch);
            assert!(
                est > 0.75 * sigma && est < 1.02 * sigma,
                "sigma {sigma}: estimate {est}"
            );
        }
        assert_eq!(noise_sigma(&GrayImage::new(w, h, 90), &mut scratch), 0.0);
    }

    proptest::proptest! {
        /// The union-find speckle filter removes the same regions as a flood fill, on
        /// random images of a few disparity levels with holes.
        #[test]
        fn speckles_match_flood_fill(
            w in 1usize..150,
            h in 1usize..30,
            seed in 0u64..1_000_000,
            max_size in 0usize..40,
        ) {
            let mut img = Image::new(w, h, 0.0f32);
            let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            for v in img.data_mut() {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let r = (s >> 33) % 9;
                *v = if r == 0 { f32::INFINITY } else { r as f32 * 1.5 };
            }
            let mut a = img.clone();
            let mut work = SpeckleWork::new(w, h);
            filter_speckles(&mut a, max_size, 2.0, &mut work);
            let mut b = img;
            filter_speckles_flood(&mut b, max_size, 2.0);
            proptest::prop_assert!(a.data().iter().zip(b.data()).all(|(x, y)| x.to_bits() == y.to_bits()));
        }
    }

    /// The census of the AVX2 build (vector transpose of the byte planes) equals the
    /// baseline build's, on widths with and without a tail of fewer than 32 pixels.
    #[test]
    fn census_builds_agree() {
        for (w, h) in [(64, 9), (75, 12), (9, 7)] {
            let mut img = GrayImage::new(w, h, 0);
            let mut s = 12345u64 + w as u64;
            for v in img.data_mut() {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                *v = (s >> 56) as u8;
            }
            let mut scratch = vec![0; census_scratch_len(w)];
            let (mut a, mut b) = (vec![0u64; w * h], vec![1u64; w * h]);
            census_transform(&img, &mut a, &mut scratch);
            census_body::<false>(&img, &mut b, &mut scratch, None);
            assert_eq!(a, b, "{w}x{h}");
        }
    }

    /// The AVX2 build of the kernels and the baseline one give bit-identical disparities
    /// (on a CPU without AVX2 both runs take the baseline).
    #[test]
    fn simd_and_baseline_kernels_agree() {
        let rig = tiny_rig();
        let pair = textured_scene(2).render_pair(&rig);
        let (l, r) = (pair.left.rgb.to_gray(), pair.right.rgb.to_gray());
        // 48 and 100: padded disparities (masked lanes); 128: eight 16-lane chunks.
        for (paths, num_disparities) in [
            (Paths::Four, 48),
            (Paths::Eight, 48),
            (Paths::Four, 100),
            (Paths::Four, 128),
        ] {
            let params = SgmParams {
                num_disparities,
                paths,
                ..SgmParams::default()
            };
            let run = |simd: bool| {
                let mut sgm = Sgm::new(params.clone(), rig.width, rig.height).unwrap();
                sgm.simd = simd;
                let mut out = Image::new(rig.width, rig.height, 0.0f32);
                sgm.compute(&l, &r, &mut out).unwrap();
                out
            };
            let (a, b) = (run(true), run(false));
            assert!(a.data().iter().any(|d| d.is_finite()));
            assert!(
                a.data()
                    .iter()
                    .zip(b.data())
                    .all(|(x, y)| x.to_bits() == y.to_bits()),
                "{paths:?} {num_disparities}"
            );
        }
    }
}
