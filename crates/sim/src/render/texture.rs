//! Textures: procedural ones baked into periodic tiles, and image files.
//!
//! Every texture is a square, power-of-two tile of linear RGB *modulation* values (the
//! surface colour of [`Appearance::color`](crate::scene::Appearance) multiplies it),
//! wrapped around at the edges so that it tiles seamlessly, with a full mip-map chain
//! (2x2 box filter). Lookups are bilinear in the mip level whose texel size is nearest
//! to the pixel's footprint (the footprint comes from the analytic derivatives of the
//! perspective-correct texture coordinates): this keeps far-away, strongly textured
//! floors from aliasing into noise that differs between the two cameras of a stereo pair,
//! at the cost of some blur at grazing angles (the larger of the two axes' footprints is
//! used; no anisotropic filtering).
//!
//! The procedural textures ([`TEXTURE_NAMES`](crate::scene::TEXTURE_NAMES)) are built from
//! periodic band-limited value noise (a hashed lattice, smoothstep interpolation, summed
//! over octaves of doubling frequency) plus structure, so that stereo matching and
//! feature tracking find detail at every scale:
//! - `plain`: constant 1 (a single texel).
//! - `checker`: 8 x 8 squares per tile, values 1 and 0.35 (calibration boards, tests).
//! - `noise`: six octaves of value noise, from 4 to 128 cycles per tile, in `[0.4, 1.6]`.
//! - `speckle`: mild noise plus random dark and bright dots (64 cells per tile).
//! - `wood`: four planks per tile with staggered joints, dark gaps, per-plank tone and a
//!   noise-warped grain.
//! - `plaster`: low-contrast noise from 8 to 256 cycles per tile plus per-texel grain.
//! - `bricks`: 8 courses of 4 bricks per tile, half-brick bond, light mortar, per-brick
//!   tone and noise.

use camera::formats::decode_png;

use crate::error::SimError;

/// Texels per side of a baked procedural tile.
pub const PROCEDURAL_SIZE: usize = 512;
/// Largest side of an image texture after resampling to a power of two.
pub const MAX_IMAGE_SIZE: usize = 1024;

/// A square, power-of-two, periodic RGB tile with its mip-map chain. Grey textures (the
/// procedural ones) keep one channel: a third of the memory, so the lookups of a frame
/// stay in the caches; a lookup gives the same value in the three channels, bit for bit
/// what the three channels would give.
#[derive(Clone, Debug)]
pub struct Texture {
    /// Level 0 first; level `l` has side `size >> l` (RGB textures; empty when grey).
    levels: Vec<Vec<[f32; 3]>>,
    /// The same for a grey texture (empty when RGB).
    grey: Vec<Vec<f32>>,
    size: usize,
}

/// Bilinear interpolation weights and texel indices of a lookup.
struct Lookup {
    level: usize,
    n: usize,
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
    fx: f32,
    fy: f32,
}

impl Texture {
    /// A grey texture from a square power-of-two level 0 (row-major, `size * size`).
    fn from_grey_level0(size: usize, level0: Vec<f32>) -> Self {
        debug_assert!(size.is_power_of_two() && level0.len() == size * size);
        let mut levels = vec![level0];
        let mut n = size;
        while n > 1 {
            let prev = &levels[levels.len() - 1];
            let m = n / 2;
            let mut next = vec![0.0f32; m * m];
            for y in 0..m {
                for x in 0..m {
                    let mut acc = 0.0f32;
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        acc += 0.25 * prev[(2 * y + dy) * n + 2 * x + dx];
                    }
                    next[y * m + x] = acc;
                }
            }
            levels.push(next);
            n = m;
        }
        Self {
            levels: Vec::new(),
            grey: levels,
            size,
        }
    }

    /// A texture from a square power-of-two level 0 (row-major, `size * size` texels).
    fn from_level0(size: usize, level0: Vec<[f32; 3]>) -> Self {
        debug_assert!(size.is_power_of_two() && level0.len() == size * size);
        let mut levels = vec![level0];
        let mut n = size;
        while n > 1 {
            let prev = &levels[levels.len() - 1];
            let m = n / 2;
            let mut next = vec![[0.0f32; 3]; m * m];
            for y in 0..m {
                for x in 0..m {
                    let mut acc = [0.0f32; 3];
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let p = prev[(2 * y + dy) * n + 2 * x + dx];
                        for c in 0..3 {
                            acc[c] += 0.25 * p[c];
                        }
                    }
                    next[y * m + x] = acc;
                }
            }
            levels.push(next);
            n = m;
        }
        Self {
            levels,
            grey: Vec::new(),
            size,
        }
    }

    /// Side of level 0 (texels).
    pub fn size(&self) -> usize {
        self.size
    }

    /// Number of mip levels.
    pub fn levels(&self) -> usize {
        self.levels.len().max(self.grey.len())
    }

    /// Whether the texture is grey (one channel).
    pub fn is_grey(&self) -> bool {
        !self.grey.is_empty()
    }

    /// The constant texture 1.
    pub fn plain() -> Self {
        Self::from_grey_level0(1, vec![1.0])
    }

    /// A procedural texture by name (one of [`TEXTURE_NAMES`](crate::scene::TEXTURE_NAMES)).
    ///
    /// # Errors
    /// [`SimError::InvalidValue`] naming `key` for an unknown name.
    pub fn procedural(name: &str, seed: u64, key: &str) -> Result<Self, SimError> {
        if name == "plain" {
            return Ok(Self::plain());
        }
        let n = PROCEDURAL_SIZE;
        let f: fn(f64, f64, u64) -> f64 = match name {
            "checker" => checker,
            "noise" => noise,
            "speckle" => speckle,
            "wood" => wood,
            "plaster" => plaster,
            "bricks" => bricks,
            _ => {
                return Err(SimError::InvalidValue {
                    key: key.to_string(),
                    message: format!("unknown texture '{name}'"),
                });
            }
        };
        let mut level0 = Vec::with_capacity(n * n);
        for y in 0..n {
            for x in 0..n {
                // Texel centres in tile coordinates [0, 1).
                let s = (x as f64 + 0.5) / n as f64;
                let t = (y as f64 + 0.5) / n as f64;
                let v = f(s, t, seed).clamp(0.0, 2.0) as f32;
                level0.push(v);
            }
        }
        Ok(Self::from_grey_level0(n, level0))
    }

    /// A texture from PNG bytes (grey, RGB or RGBA; 8 or 16 bit), resampled bilinearly
    /// (periodically) to the power-of-two square of the larger side (at most
    /// [`MAX_IMAGE_SIZE`]); the image's first row is the tile's `t = 0` edge.
    ///
    /// # Errors
    /// [`SimError::InvalidValue`] naming `key` when the bytes are not a PNG image.
    pub fn from_png(bytes: &[u8], key: &str) -> Result<Self, SimError> {
        let img = decode_png(bytes)
            .map_err(|e| SimError::InvalidValue {
                key: key.to_string(),
                message: format!("cannot decode the texture image: {e}"),
            })?
            .to_rgb();
        let (w, h) = img.dims();
        let n = w.max(h).next_power_of_two().min(MAX_IMAGE_SIZE);
        let src: Vec<[f32; 3]> = img
            .data()
            .iter()
            .map(|p| {
                [
                    p[0] as f32 / 255.0,
                    p[1] as f32 / 255.0,
                    p[2] as f32 / 255.0,
                ]
            })
            .collect();
        let at = |x: i64, y: i64| {
            src[(y.rem_euclid(h as i64) as usize) * w + x.rem_euclid(w as i64) as usize]
        };
        let mut level0 = Vec::with_capacity(n * n);
        for y in 0..n {
            for x in 0..n {
                let sx = (x as f64 + 0.5) * w as f64 / n as f64 - 0.5;
                let sy = (y as f64 + 0.5) * h as f64 / n as f64 - 0.5;
                let (x0, y0) = (sx.floor(), sy.floor());
                let (fx, fy) = ((sx - x0) as f32, (sy - y0) as f32);
                let (x0, y0) = (x0 as i64, y0 as i64);
                let mut out = [0.0f32; 3];
                for (dx, dy, wgt) in [
                    (0, 0, (1.0 - fx) * (1.0 - fy)),
                    (1, 0, fx * (1.0 - fy)),
                    (0, 1, (1.0 - fx) * fy),
                    (1, 1, fx * fy),
                ] {
                    let p = at(x0 + dx, y0 + dy);
                    for c in 0..3 {
                        out[c] += wgt * p[c];
                    }
                }
                level0.push(out);
            }
        }
        Ok(Self::from_level0(n, level0))
    }

    /// Bilinear sample at tile coordinates `(s, t)` (any real values: the tile repeats)
    /// in the mip level for a footprint of `footprint` tiles per pixel.
    #[inline(always)]
    pub fn sample(&self, s: f64, t: f64, footprint: f64) -> [f32; 3] {
        self.sample_sq(s, t, footprint * footprint)
    }

    /// [`Texture::sample`] from the *squared* footprint (tiles² per pixel), which the
    /// rasteriser has without a square root.
    #[inline(always)]
    pub fn sample_sq(&self, s: f64, t: f64, footprint2: f64) -> [f32; 3] {
        self.sample_sq_hw::<false>(s, t, footprint2)
    }

    /// [`Texture::sample_sq`]; `HW`: use the hardware `floor` (only where the CPU has
    /// SSE4.1; the same values).
    #[inline(always)]
    pub(crate) fn sample_sq_hw<const HW: bool>(&self, s: f64, t: f64, footprint2: f64) -> [f32; 3] {
        if let Some(g) = self.grey.first() {
            if self.size == 1 {
                return [g[0]; 3];
            }
            return [self.sample_grey::<HW>(s, t, footprint2); 3];
        }
        if self.size == 1 {
            return self.levels[0][0];
        }
        let l = self.lookup::<HW>(s, t, footprint2);
        let (n, data) = (l.n, &self.levels[l.level]);
        let (a, b) = (data[l.y0 * n + l.x0], data[l.y0 * n + l.x1]);
        let (c, d) = (data[l.y1 * n + l.x0], data[l.y1 * n + l.x1]);
        let mut out = [0.0f32; 3];
        for k in 0..3 {
            let top = a[k] + l.fx * (b[k] - a[k]);
            let bot = c[k] + l.fx * (d[k] - c[k]);
            out[k] = top + l.fy * (bot - top);
        }
        out
    }

    /// The one channel of a grey texture with `size > 1` (see [`Texture::sample_sq`]).
    #[inline(always)]
    pub(crate) fn sample_grey<const HW: bool>(&self, s: f64, t: f64, footprint2: f64) -> f32 {
        let l = self.lookup::<HW>(s, t, footprint2);
        let (n, data) = (l.n, &self.grey[l.level]);
        let (a, b) = (data[l.y0 * n + l.x0], data[l.y0 * n + l.x1]);
        let (c, d) = (data[l.y1 * n + l.x0], data[l.y1 * n + l.x1]);
        let top = a + l.fx * (b - a);
        let bot = c + l.fx * (d - c);
        top + l.fy * (bot - top)
    }

    /// Mip level, texels and weights of a lookup (`size > 1`) for a squared footprint of
    /// `footprint2` tiles² per pixel: the level whose texel is nearest to the footprint in
    /// the logarithm, `round(log2(texels)) = floor(log2(2 texels²) / 2)`, read from the
    /// binary exponent (no square root, no logarithm).
    #[inline(always)]
    fn lookup<const HW: bool>(&self, s: f64, t: f64, footprint2: f64) -> Lookup {
        let texels2 = footprint2 * (self.size * self.size) as f64;
        let level = if texels2 <= 2.0 {
            0
        } else {
            let e = ((texels2 * 2.0).to_bits() >> 52) as i64 - 1023;
            ((e >> 1).max(0) as usize).min(self.levels() - 1)
        };
        let n = self.size >> level;
        let mask = n - 1;
        // Texel coordinates; the integer part wraps with the mask (two's complement).
        let x = s * n as f64 - 0.5;
        let y = t * n as f64 - 0.5;
        let (xf, yf) = if HW {
            (x.floor(), y.floor())
        } else {
            (floor(x), floor(y))
        };
        let x0 = (xf as i64 as usize) & mask;
        let y0 = (yf as i64 as usize) & mask;
        Lookup {
            level,
            n,
            x0,
            x1: (x0 + 1) & mask,
            y0,
            y1: (y0 + 1) & mask,
            fx: (x - xf) as f32,
            fy: (y - yf) as f32,
        }
    }
}

/// `x.floor()` without the library call that the baseline x86-64 target (no SSE4.1
/// `roundsd`) makes of it: through the integer conversion when `|x| < 2^52`, where it is
/// exact (the same value as `f64::floor`, tested; only the sign of a zero result may
/// differ, `floor(-0.0) = +0.0`, which no lookup below can tell apart), `f64::floor`
/// otherwise (large, infinite or NaN).
#[inline]
pub(crate) fn floor(x: f64) -> f64 {
    if x.abs() < 4_503_599_627_370_496.0 {
        let t = x as i64 as f64;
        if t > x { t - 1.0 } else { t }
    } else {
        x.floor()
    }
}

/// A 64-bit mix (splitmix64's finaliser).
#[inline]
pub(crate) fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A hash of a lattice point to `[0, 1)`.
#[inline]
fn hash01(seed: u64, x: i64, y: i64) -> f64 {
    let h = mix64(seed ^ mix64((x as u64).wrapping_mul(0x1000_0000_01B3) ^ mix64(y as u64)));
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Periodic value noise in `[0, 1]` at tile coordinates `(s, t)` with `freq` lattice
/// cells per tile (the lattice wraps around every `freq` cells).
fn value_noise(s: f64, t: f64, freq: i64, seed: u64) -> f64 {
    let x = s * freq as f64;
    let y = t * freq as f64;
    let (xf, yf) = (x.floor(), y.floor());
    let (fx, fy) = (x - xf, y - yf);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let (x0, y0) = ((xf as i64).rem_euclid(freq), (yf as i64).rem_euclid(freq));
    let (x1, y1) = ((x0 + 1) % freq, (y0 + 1) % freq);
    let a = hash01(seed, x0, y0);
    let b = hash01(seed, x1, y0);
    let c = hash01(seed, x0, y1);
    let d = hash01(seed, x1, y1);
    let top = a + sx * (b - a);
    let bot = c + sx * (d - c);
    top + sy * (bot - top)
}

/// Fractal sum of `octaves` octaves of periodic value noise from `freq` cycles per tile
/// (amplitude halving per octave), normalised to `[0, 1]`.
fn fbm(s: f64, t: f64, freq: i64, octaves: u32, seed: u64) -> f64 {
    let (mut sum, mut amp, mut norm) = (0.0, 1.0, 0.0);
    for o in 0..octaves {
        sum += amp * value_noise(s, t, freq << o, mix64(seed.wrapping_add(o as u64)));
        norm += amp;
        amp *= 0.5;
    }
    sum / norm
}

fn checker(s: f64, t: f64, _seed: u64) -> f64 {
    let (i, j) = ((s * 8.0).floor() as i64, (t * 8.0).floor() as i64);
    if (i + j).rem_euclid(2) == 0 {
        1.0
    } else {
        0.35
    }
}

fn noise(s: f64, t: f64, seed: u64) -> f64 {
    0.4 + 1.2 * fbm(s, t, 4, 6, seed)
}

fn speckle(s: f64, t: f64, seed: u64) -> f64 {
    let base = 0.8 + 0.25 * fbm(s, t, 8, 4, seed);
    let cells = 64.0;
    let (cx, cy) = ((s * cells).floor(), (t * cells).floor());
    let (fx, fy) = (s * cells - cx, t * cells - cy);
    let h = mix64(seed ^ 0x5bd1_e995 ^ mix64((cx as i64 * 7919 + cy as i64) as u64));
    let present = (h & 0xff) < 90;
    let ox = 0.3 + 0.4 * ((h >> 8) & 0xff) as f64 / 255.0;
    let oy = 0.3 + 0.4 * ((h >> 16) & 0xff) as f64 / 255.0;
    let r = 0.15 + 0.2 * ((h >> 24) & 0xff) as f64 / 255.0;
    if present && (fx - ox).hypot(fy - oy) < r {
        if (h >> 32) & 1 == 0 { 0.25 } else { 1.5 }
    } else {
        base
    }
}

fn wood(s: f64, t: f64, seed: u64) -> f64 {
    let planks = 4.0;
    let row = (t * planks).floor();
    let v = t * planks - row;
    let h = mix64(seed ^ mix64(row as u64 ^ 0xabcd));
    let offset = (h & 0xffff) as f64 / 65536.0;
    let u = (s + offset).rem_euclid(1.0);
    let tone = 0.85 + 0.3 * ((h >> 16) & 0xffff) as f64 / 65536.0;
    // Dark gaps between planks and at the (staggered) plank ends.
    if !(0.012..=0.988).contains(&v) || !(0.003..=0.997).contains(&u) {
        return 0.3;
    }
    let warp = fbm(s, t, 4, 3, seed ^ 0x77);
    let grain = (std::f64::consts::TAU * (t * 48.0 + 6.0 * warp)).sin();
    let fine = fbm(s, t, 32, 3, seed ^ 0x99);
    tone * (0.78 + 0.12 * grain + 0.25 * (fine - 0.5))
}

fn plaster(s: f64, t: f64, seed: u64) -> f64 {
    let grain = hash01(seed ^ 0x1234, (s * 512.0) as i64, (t * 512.0) as i64) - 0.5;
    0.8 + 0.3 * (fbm(s, t, 8, 6, seed) - 0.5) + 0.12 * grain
}

fn bricks(s: f64, t: f64, seed: u64) -> f64 {
    let courses = 8.0;
    let per_row = 4.0;
    let row = (t * courses).floor();
    let v = t * courses - row;
    let shift = if row as i64 % 2 == 0 { 0.0 } else { 0.5 };
    let x = s * per_row + shift;
    let col = x.floor();
    let u = x - col;
    let mortar_v = 0.06;
    let mortar_u = mortar_v * per_row / courses;
    if v < mortar_v || u < mortar_u {
        return 1.1 + 0.1 * (fbm(s, t, 64, 2, seed ^ 0x3) - 0.5);
    }
    let h = mix64(seed ^ mix64((row as i64 * 131 + col.rem_euclid(per_row) as i64) as u64));
    let tone = 0.75 + 0.3 * (h & 0xffff) as f64 / 65536.0;
    tone * (0.85 + 0.3 * (fbm(s, t, 16, 4, seed) - 0.5))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn procedural_textures_tile_seamlessly_and_have_detail() {
        for name in ["noise", "speckle", "wood", "plaster", "bricks"] {
            let tex = Texture::procedural(name, 3, "k").unwrap();
            assert_eq!(tex.size(), PROCEDURAL_SIZE);
            // Periodic: the tile repeats exactly.
            for (s, t) in [(0.1, 0.2), (0.77, 0.5)] {
                assert_eq!(tex.sample(s, t, 0.0), tex.sample(s + 3.0, t - 2.0, 0.0));
            }
            // Detail: neighbouring texels differ (high-frequency content).
            let n = PROCEDURAL_SIZE as f64;
            let diffs: f64 = (0..200)
                .map(|i| {
                    let s = (i as f64 * 2.37 + 0.5) / n;
                    let a = tex.sample(s, 0.31, 0.0)[0];
                    let b = tex.sample(s + 2.0 / n, 0.31, 0.0)[0];
                    (a - b).abs() as f64
                })
                .sum::<f64>()
                / 200.0;
            assert!(diffs > 0.005, "{name}: mean neighbour difference {diffs}");
        }
    }

    #[test]
    fn fast_floor_equals_the_library_floor() {
        let mut h = 7u64;
        for k in 0..200_000u64 {
            h = mix64(h ^ k);
            // Values of every magnitude and sign, integers and their neighbours.
            let e = (h % 120) as i32 - 60;
            let m = (h >> 8) as f64 / (1u64 << 56) as f64 - 0.5;
            let x = m * 2f64.powi(e);
            for y in [
                x,
                x.round(),
                x.round() + 1e-12,
                x.round() - 1e-12,
                -x,
                x * 1e6,
            ] {
                assert_eq!(floor(y), y.floor(), "{y:e}");
            }
        }
        for y in [
            0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 4.5e15, -4.5e15, 1e300, -1e300,
        ] {
            assert_eq!(floor(y), y.floor(), "{y:e}");
        }
        assert!(floor(f64::NAN).is_nan());
        assert_eq!(floor(f64::INFINITY), f64::INFINITY);
        assert_eq!(floor(f64::NEG_INFINITY), f64::NEG_INFINITY);
    }

    #[test]
    fn mip_chain_preserves_the_mean() {
        let tex = Texture::procedural("checker", 0, "k").unwrap();
        assert_eq!(tex.levels(), 10);
        let top = tex.sample(0.3, 0.3, 10.0);
        assert!((top[0] - 0.675).abs() < 1e-4, "{top:?}");
    }

    #[test]
    fn unknown_name_and_bad_image_name_the_key() {
        let e = Texture::procedural("marble", 0, "box[2].appearance.texture").unwrap_err();
        assert!(e.to_string().contains("box[2].appearance.texture"), "{e}");
        let e = Texture::from_png(b"not a png", "ground.appearance.texture_image").unwrap_err();
        assert!(
            e.to_string().contains("ground.appearance.texture_image"),
            "{e}"
        );
    }
}
