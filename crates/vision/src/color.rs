//! HSV colour segmentation, 8-connected components and blob statistics.
//!
//! HSV: `V = max(R, G, B) / 255`, `S = (max - min) / max`, hue in degrees `[0, 360)` on the
//! usual hexagonal model. A [`HsvRange`] whose `hue_min > hue_max` wraps through 0
//! (red). Segmentation first rejects on `S` and `V` with integer arithmetic, so hue is
//! computed only for saturated, bright-enough pixels.

use crate::error::{VisionError, same_size};
use camera::{GrayImage, Image, RgbImage};

/// A box in HSV space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HsvRange {
    /// Lowest hue (degrees).
    pub hue_min: f32,
    /// Highest hue (degrees); below `hue_min` means the range wraps through 0.
    pub hue_max: f32,
    /// Lowest saturation (0..1).
    pub sat_min: f32,
    /// Lowest value (0..1).
    pub val_min: f32,
}

impl HsvRange {
    /// A named preset: `pink` (hue 300-350, the paper's ball), `red` (345-15),
    /// `orange` (15-40), `yellow` (45-70), `green` (80-160), `blue` (190-250).
    ///
    /// # Errors
    /// [`VisionError::UnknownColor`].
    pub fn preset(name: &str) -> Result<Self, VisionError> {
        let (a, b, s, v) = match name.to_ascii_lowercase().as_str() {
            "pink" | "magenta" => (300.0, 350.0, 0.35, 0.25),
            "red" => (345.0, 15.0, 0.5, 0.2),
            "orange" => (15.0, 40.0, 0.5, 0.3),
            "yellow" => (45.0, 70.0, 0.5, 0.3),
            "green" => (80.0, 160.0, 0.4, 0.2),
            "blue" => (190.0, 250.0, 0.4, 0.2),
            _ => return Err(VisionError::UnknownColor(name.to_string())),
        };
        Ok(Self {
            hue_min: a,
            hue_max: b,
            sat_min: s,
            val_min: v,
        })
    }

    /// Whether a pixel is inside.
    #[inline]
    pub fn contains(&self, p: [u8; 3]) -> bool {
        let (r, g, b) = (i32::from(p[0]), i32::from(p[1]), i32::from(p[2]));
        let mx = r.max(g).max(b);
        let mn = r.min(g).min(b);
        let delta = mx - mn;
        if (mx as f32) < self.val_min * 255.0
            || (delta as f32) < self.sat_min * mx as f32
            || delta == 0
        {
            return false;
        }
        let h = hue(r, g, b, mx, delta);
        if self.hue_min <= self.hue_max {
            h >= self.hue_min && h <= self.hue_max
        } else {
            h >= self.hue_min || h <= self.hue_max
        }
    }
}

fn hue(r: i32, g: i32, b: i32, mx: i32, delta: i32) -> f32 {
    let d = delta as f32;
    let h = if mx == r {
        60.0 * ((g - b) as f32 / d)
    } else if mx == g {
        60.0 * ((b - r) as f32 / d + 2.0)
    } else {
        60.0 * ((r - g) as f32 / d + 4.0)
    };
    if h < 0.0 { h + 360.0 } else { h }
}

/// RGB to `(h degrees, s, v)`.
pub fn rgb_to_hsv(p: [u8; 3]) -> (f32, f32, f32) {
    let (r, g, b) = (i32::from(p[0]), i32::from(p[1]), i32::from(p[2]));
    let mx = r.max(g).max(b);
    let mn = r.min(g).min(b);
    let delta = mx - mn;
    let v = mx as f32 / 255.0;
    if mx == 0 || delta == 0 {
        return (0.0, 0.0, v);
    }
    (hue(r, g, b, mx, delta), delta as f32 / mx as f32, v)
}

/// The mask (255 inside the range) of an RGB image.
///
/// # Errors
/// Size mismatch.
pub fn segment(img: &RgbImage, range: &HsvRange, mask: &mut GrayImage) -> Result<(), VisionError> {
    same_size("segment mask", mask.dims(), img.dims())?;
    for (m, &p) in mask.data_mut().iter_mut().zip(img.data()) {
        *m = if range.contains(p) { 255 } else { 0 };
    }
    Ok(())
}

/// [`HsvRange::contains`] with its value and saturation tests as integer tables: the same
/// answer for every pixel, the hue (floating point) computed only for the pixels that
/// pass them.
#[derive(Clone, Debug)]
pub struct HsvClassifier {
    range: HsvRange,
    /// Per `max(R, G, B)`: whether the value test passes, and the smallest
    /// `max - min` that passes the saturation test (256 = none).
    delta_min: [u16; 256],
}

impl HsvClassifier {
    /// The tables of `range`.
    pub fn new(range: HsvRange) -> Self {
        let delta_min = std::array::from_fn(|mx| {
            let v_ok = (mx as f32) >= range.val_min * 255.0;
            // The smallest delta in 1..=mx with !(delta < sat_min * mx), as in `contains`.
            let d = (1..=mx as u16)
                .find(|&d| f32::from(d) >= range.sat_min * mx as f32)
                .unwrap_or(256);
            if v_ok { d } else { 256 }
        });
        Self { range, delta_min }
    }

    /// The range.
    pub fn range(&self) -> &HsvRange {
        &self.range
    }

    /// Whether a pixel is inside (equal to [`HsvRange::contains`]).
    #[inline]
    pub fn contains(&self, p: [u8; 3]) -> bool {
        let mx = p[0].max(p[1]).max(p[2]);
        let mn = p[0].min(p[1]).min(p[2]);
        if u16::from(mx - mn) < self.delta_min[usize::from(mx)] {
            return false;
        }
        let (r, g, b) = (i32::from(p[0]), i32::from(p[1]), i32::from(p[2]));
        let h = hue(r, g, b, i32::from(mx), i32::from(mx - mn));
        let range = &self.range;
        if range.hue_min <= range.hue_max {
            h >= range.hue_min && h <= range.hue_max
        } else {
            h >= range.hue_min || h <= range.hue_max
        }
    }
}

/// The mask of an image inside `roi = [u0, v0, u1, v1)` only (the rest of `mask` is left
/// as it is). The ROI's outermost ring is set to 0 where it is not the image border, so
/// that components labelled inside the ROI never reach its edge.
///
/// # Errors
/// Size mismatch, or a ROI outside the image.
pub fn segment_roi(
    img: &RgbImage,
    classifier: &HsvClassifier,
    roi: [usize; 4],
    mask: &mut GrayImage,
) -> Result<(), VisionError> {
    same_size("segment mask", mask.dims(), img.dims())?;
    let (w, h) = img.dims();
    let [u0, v0, u1, v1] = check_roi(roi, w, h)?;
    let px = img.data();
    let m = mask.data_mut();
    for v in v0..v1 {
        let ring_row = (v == v0 && v0 > 0) || (v + 1 == v1 && v1 < h);
        for u in u0..u1 {
            let ring = ring_row || (u == u0 && u0 > 0) || (u + 1 == u1 && u1 < w);
            let k = v * w + u;
            m[k] = if !ring && classifier.contains(px[k]) {
                255
            } else {
                0
            };
        }
    }
    Ok(())
}

fn check_roi(roi: [usize; 4], w: usize, h: usize) -> Result<[usize; 4], VisionError> {
    let [u0, v0, u1, v1] = roi;
    if u0 >= u1 || v0 >= v1 || u1 > w || v1 > h {
        return Err(VisionError::Parameter {
            name: "region of interest",
            value: u1.max(v1) as f64,
            reason: "must be a non-empty box inside the image",
        });
    }
    Ok(roi)
}

/// Statistics of one connected component.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Blob {
    /// Label in the label image (1-based).
    pub label: u32,
    /// Pixel count.
    pub area: usize,
    /// Centroid `(u, v)` (pixels).
    pub centroid: [f64; 2],
    /// Bounding box `[u_min, v_min, u_max, v_max]` (inclusive).
    pub bbox: [usize; 4],
    /// Second central moments `[mu_uu, mu_uv, mu_vv]` (pixels^2, per pixel).
    pub moments: [f64; 3],
}

impl Blob {
    /// Radius of the disc of the same area, `sqrt(area / pi)`.
    pub fn equivalent_radius(&self) -> f64 {
        (self.area as f64 / std::f64::consts::PI).sqrt()
    }

    /// Semi-axes `(major, minor)` of the ellipse with the same second moments (a filled
    /// ellipse of semi-axes `a, b` has moment eigenvalues `a^2/4, b^2/4`).
    pub fn ellipse_axes(&self) -> (f64, f64) {
        let [a, b, c] = self.moments;
        let tr = 0.5 * (a + c);
        let disc = (0.25 * (a - c) * (a - c) + b * b).sqrt();
        (
            2.0 * (tr + disc).max(0.0).sqrt(),
            2.0 * (tr - disc).max(0.0).sqrt(),
        )
    }

    /// Whether the bounding box touches the image border.
    pub fn touches_border(&self, width: usize, height: usize) -> bool {
        self.bbox[0] == 0
            || self.bbox[1] == 0
            || self.bbox[2] + 1 >= width
            || self.bbox[3] + 1 >= height
    }
}

#[derive(Clone, Copy, Debug, Default)]
struct Acc {
    n: u64,
    su: u64,
    sv: u64,
    suu: u64,
    suv: u64,
    svv: u64,
    bbox: [usize; 4],
}

/// 8-connected component labelling (two passes with union-find) of a mask, with blob
/// statistics; a workspace sized once.
#[derive(Debug)]
pub struct Components {
    labels: Image<u32>,
    parent: Vec<u32>,
    acc: Vec<Acc>,
    blobs: Vec<Blob>,
}

impl Components {
    /// A labeller for `width x height` masks.
    pub fn new(width: usize, height: usize) -> Self {
        let cap = width * height / 2 + 2;
        Self {
            labels: Image::new(width, height, 0),
            parent: Vec::with_capacity(cap),
            acc: Vec::with_capacity(cap),
            blobs: Vec::with_capacity(cap),
        }
    }

    /// The label image of the last call (0 = background, blob labels 1..).
    pub fn labels(&self) -> &Image<u32> {
        &self.labels
    }

    /// The blobs of the last call, largest first (ties by label), at least `min_area`
    /// pixels each.
    pub fn blobs(&self) -> &[Blob] {
        &self.blobs
    }

    fn find(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            let p = parent[i as usize];
            parent[i as usize] = parent[p as usize];
            i = p;
        }
        i
    }

    /// Label the non-zero pixels of `mask` and collect blobs of at least `min_area`
    /// pixels. Does not allocate beyond the capacity reserved in [`Components::new`].
    ///
    /// # Errors
    /// Size mismatch.
    pub fn label(&mut self, mask: &GrayImage, min_area: usize) -> Result<&[Blob], VisionError> {
        let (w, h) = mask.dims();
        self.label_roi(mask, [0, 0, w, h], min_area)
    }

    /// [`Components::label`] inside `roi = [u0, v0, u1, v1)` only: the label image
    /// outside the ROI is left as it is (stale), components are cut at the ROI's edge.
    ///
    /// # Errors
    /// Size mismatch, or a ROI outside the image.
    pub fn label_roi(
        &mut self,
        mask: &GrayImage,
        roi: [usize; 4],
        min_area: usize,
    ) -> Result<&[Blob], VisionError> {
        same_size("components mask", mask.dims(), self.labels.dims())?;
        let (w, h) = mask.dims();
        let [x0, y0, x1, y1] = check_roi(roi, w, h)?;
        self.parent.clear();
        self.parent.push(0);
        let m = mask.data();
        let lab = self.labels.data_mut();
        for y in y0..y1 {
            for x in x0..x1 {
                let k = y * w + x;
                if m[k] == 0 {
                    lab[k] = 0;
                    continue;
                }
                // Already-labelled neighbours: W, NW, N, NE.
                let mut best = 0u32;
                let mut nb = [0u32; 4];
                if x > x0 {
                    nb[0] = lab[k - 1];
                }
                if y > y0 {
                    nb[2] = lab[k - w];
                    if x > x0 {
                        nb[1] = lab[k - w - 1];
                    }
                    if x + 1 < x1 {
                        nb[3] = lab[k - w + 1];
                    }
                }
                for &n in &nb {
                    if n != 0 {
                        let r = Self::find(&mut self.parent, n);
                        best = if best == 0 { r } else { best.min(r) };
                    }
                }
                if best == 0 {
                    let l = self.parent.len() as u32;
                    self.parent.push(l);
                    lab[k] = l;
                } else {
                    lab[k] = best;
                    for &n in &nb {
                        if n != 0 {
                            let r = Self::find(&mut self.parent, n);
                            if r != best {
                                let (a, b) = (r.max(best), r.min(best));
                                self.parent[a as usize] = b;
                            }
                        }
                    }
                }
            }
        }
        // Flatten to consecutive labels.
        let n = self.parent.len();
        let mut next = 0u32;
        for i in 1..n {
            let p = self.parent[i];
            if p == i as u32 {
                next += 1;
                self.parent[i] = next;
            } else {
                // Roots have smaller indices, so the root is already renumbered.
                self.parent[i] = self.parent[p as usize];
            }
        }
        self.acc.clear();
        self.acc.resize(
            next as usize + 1,
            Acc {
                bbox: [usize::MAX, usize::MAX, 0, 0],
                ..Acc::default()
            },
        );
        for y in y0..y1 {
            for x in x0..x1 {
                let k = y * w + x;
                if lab[k] == 0 {
                    continue;
                }
                let l = self.parent[lab[k] as usize];
                lab[k] = l;
                let a = &mut self.acc[l as usize];
                let (u, v) = (x as u64, y as u64);
                a.n += 1;
                a.su += u;
                a.sv += v;
                a.suu += u * u;
                a.suv += u * v;
                a.svv += v * v;
                a.bbox[0] = a.bbox[0].min(x);
                a.bbox[1] = a.bbox[1].min(y);
                a.bbox[2] = a.bbox[2].max(x);
                a.bbox[3] = a.bbox[3].max(y);
            }
        }
        self.blobs.clear();
        for (l, a) in self.acc.iter().enumerate().skip(1) {
            if (a.n as usize) < min_area.max(1) {
                continue;
            }
            let n = a.n as f64;
            let (cu, cv) = (a.su as f64 / n, a.sv as f64 / n);
            self.blobs.push(Blob {
                label: l as u32,
                area: a.n as usize,
                centroid: [cu, cv],
                bbox: a.bbox,
                moments: [
                    a.suu as f64 / n - cu * cu,
                    a.suv as f64 / n - cu * cv,
                    a.svv as f64 / n - cv * cv,
                ],
            });
        }
        self.blobs
            .sort_unstable_by(|a, b| b.area.cmp(&a.area).then(a.label.cmp(&b.label)));
        Ok(&self.blobs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The table-driven classifier answers as `HsvRange::contains` on a dense RGB grid,
    /// for every preset (wrapping and not).
    #[test]
    fn classifier_equals_the_range_test() {
        for name in ["pink", "red", "orange", "yellow", "green", "blue"] {
            let range = HsvRange::preset(name).unwrap();
            let c = HsvClassifier::new(range);
            for r in (0..=255u8).step_by(3) {
                for g in (0..=255u8).step_by(3) {
                    for b in 0..=255u8 {
                        let p = [r, g, b];
                        assert_eq!(c.contains(p), range.contains(p), "{name} {p:?}");
                    }
                }
            }
        }
    }

    /// Labelling inside a ROI gives the blobs of the whole-image labelling that lie inside.
    #[test]
    fn roi_labelling_matches_the_full_image_inside() {
        let (w, h) = (40, 30);
        let mut mask = GrayImage::new(w, h, 0);
        for (x, y) in [
            (5, 5),
            (6, 5),
            (6, 6),
            (20, 12),
            (21, 13),
            (22, 14),
            (35, 25),
        ] {
            mask.data_mut()[y * w + x] = 255;
        }
        let mut full = Components::new(w, h);
        let all: Vec<Blob> = full.label(&mask, 1).unwrap().to_vec();
        let mut part = Components::new(w, h);
        let inside = part.label_roi(&mask, [2, 2, 30, 20], 1).unwrap();
        assert_eq!(inside.len(), 2);
        for b in inside {
            assert!(all.iter().any(|a| a.area == b.area && a.bbox == b.bbox));
        }
        assert!(part.label_roi(&mask, [0, 0, 41, 30], 1).is_err());
    }

    #[test]
    fn hsv_of_primaries_and_pink() {
        assert_eq!(rgb_to_hsv([255, 0, 0]), (0.0, 1.0, 1.0));
        assert_eq!(rgb_to_hsv([0, 255, 0]).0, 120.0);
        assert_eq!(rgb_to_hsv([0, 0, 255]).0, 240.0);
        let (h, s, _) = rgb_to_hsv([255, 105, 180]);
        assert!((h - 330.0).abs() < 0.5 && (s - 0.588).abs() < 0.01);
        let pink = HsvRange::preset("pink").unwrap();
        assert!(pink.contains([255, 105, 180]));
        assert!(pink.contains([120, 50, 85]));
        assert!(
            !pink.contains([200, 190, 195]),
            "pale grey-pink is not saturated"
        );
        assert!(!pink.contains([255, 0, 0]));
        // Red wraps through 0.
        let red = HsvRange::preset("red").unwrap();
        assert!(red.contains([255, 0, 10]) && red.contains([255, 20, 0]));
        assert!(HsvRange::preset("mauve").is_err());
    }

    #[test]
    fn components_are_8_connected_with_exact_statistics() {
        let (w, h) = (10, 8);
        let mut m = GrayImage::new(w, h, 0);
        // A U shape (merges late in the first pass) and a diagonal line.
        for (x, y) in [(1, 1), (1, 2), (1, 3), (2, 3), (3, 3), (3, 2), (3, 1)] {
            *m.get_mut(x, y).unwrap() = 255;
        }
        for i in 0..4 {
            *m.get_mut(6 + i, 2 + i).unwrap() = 255;
        }
        let mut c = Components::new(w, h);
        let blobs = c.label(&m, 1).unwrap().to_vec();
        assert_eq!(blobs.len(), 2);
        assert_eq!(blobs[0].area, 7);
        assert_eq!(blobs[0].bbox, [1, 1, 3, 3]);
        assert!((blobs[0].centroid[0] - 2.0).abs() < 1e-12);
        assert_eq!(blobs[1].area, 4);
        assert!((blobs[1].centroid[0] - 7.5).abs() < 1e-12);
        assert!(
            c.labels()
                .data()
                .iter()
                .filter(|&&l| l == blobs[1].label)
                .count()
                == 4
        );
        // Minimum area filters.
        assert_eq!(c.label(&m, 5).unwrap().len(), 1);
    }

    #[test]
    fn a_filled_disc_has_its_radius_as_both_axes() {
        let (w, h) = (80, 80);
        let mut m = GrayImage::new(w, h, 0);
        for y in 0..h {
            for x in 0..w {
                let (dx, dy) = (x as f64 - 40.0, y as f64 - 38.0);
                if dx * dx + dy * dy <= 20.0 * 20.0 {
                    *m.get_mut(x, y).unwrap() = 255;
                }
            }
        }
        let mut c = Components::new(w, h);
        let b = c.label(&m, 1).unwrap()[0];
        let (a, bb) = b.ellipse_axes();
        assert!(
            (a - 20.0).abs() < 0.3 && (bb - 20.0).abs() < 0.3,
            "{a} {bb}"
        );
        assert!((b.equivalent_radius() - 20.0).abs() < 0.2);
        assert!((b.centroid[0] - 40.0).abs() < 1e-9 && (b.centroid[1] - 38.0).abs() < 1e-9);
    }
}
