//! The ball detector (the paper's sec. 7 pink ball): colour segmentation in both
//! rectified images, the ball's image circle in each, the stereo match along the epipolar
//! line, triangulation of the sphere centre with a covariance.
//!
//! ## Image circle
//! A blob's boundary pixels (those with a 4-neighbour outside the blob and inside the
//! image) are fitted with a circle by RANSAC (deterministic sample order) followed by an
//! algebraic least-squares refit on the inliers, so that an occluder's straight edge or
//! the image border do not bias the centre. An unoccluded blob (>= 90 % inliers, not at
//! the border) uses its area centroid and moment ellipse instead, which average over all
//! its pixels.
//!
//! ## Sphere centre
//! A sphere's silhouette is an ellipse elongated along the radial direction from the
//! principal point, and its centre is not the projection of the sphere's centre. With
//! `t` the silhouette centre's radial distance (normalised coordinates) and `a` its
//! radial semi-axis, the silhouette's radial ends `t ± a` are the tangent rays at angles
//! `theta ± alpha`, so the centre's direction is `tan((atan(t - a) + atan(t + a)) / 2)`.
//!
//! ## Triangulation and covariance
//! With rectified left/right centres `(u_l, v_l)`, `(u_r, v_r)`: `d = u_l - u_r + doffs`,
//! `z = f_x B / d`, `x = (u_l - c_x) z / f_x`, `y = ((v_l + v_r)/2 - c_y) z / f_y`.
//! The centres' standard deviations are `sigma_edge sqrt(2 / n)` pixels for `n` fitted
//! boundary points (floor `min_sigma_px`), and the 3x3 covariance is `J diag(s^2) J^T`
//! with `J = d(x, y, z) / d(u_l, v_l, u_r, v_r)` ([`triangulation_jacobian`]).

use crate::color::{Blob, Components, HsvClassifier, HsvRange, segment_roi};
use crate::depth::StereoGeometry;
use crate::error::{VisionError, same_size};
use camera::{GrayImage, RgbImage};
use nalgebra::{Matrix3, Matrix3x4, Vector4};

/// Parameters of [`BallDetector`].
#[derive(Clone, Debug, PartialEq)]
pub struct BallParams {
    /// The ball's colour.
    pub color: HsvRange,
    /// Smallest blob (pixels) considered.
    pub min_area: usize,
    /// Largest vertical disagreement (pixels) of the two centres, plus 10 % of the radius.
    pub max_row_diff: f64,
    /// Largest disparity (pixels) accepted for a match.
    pub max_disparity: f64,
    /// Standard deviation of one boundary pixel's position about the true edge (pixels).
    pub sigma_edge_px: f64,
    /// Floor of a centre's standard deviation (pixels).
    pub min_sigma_px: f64,
    /// Smallest fraction of boundary pixels on the fitted circle for a blob to be a ball.
    pub min_inlier_fraction: f64,
}

impl Default for BallParams {
    fn default() -> Self {
        Self {
            color: HsvRange {
                hue_min: 300.0,
                hue_max: 350.0,
                sat_min: 0.35,
                val_min: 0.25,
            },
            min_area: 12,
            max_row_diff: 2.0,
            max_disparity: 256.0,
            sigma_edge_px: 0.3,
            min_sigma_px: 0.03,
            min_inlier_fraction: 0.45,
        }
    }
}

/// A ball's circle in one image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageCircle {
    /// Silhouette centre `(u, v)` (pixels).
    pub centre: [f64; 2],
    /// Radius (pixels).
    pub radius: f64,
    /// The sphere centre's projection (after the silhouette correction).
    pub sphere_centre: [f64; 2],
    /// Standard deviation of the centre (pixels, per axis).
    pub sigma_px: f64,
    /// Boundary points on the circle / all boundary points.
    pub inlier_fraction: f64,
    /// Whether the blob was treated as occluded or cut by the border (circle fit) rather
    /// than whole (centroid).
    pub partial: bool,
    /// The blob.
    pub blob: Blob,
}

/// A detected ball.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ball {
    /// In the left rectified image.
    pub left: ImageCircle,
    /// In the right rectified image.
    pub right: ImageCircle,
    /// Disparity of the centres (pixels).
    pub disparity: f64,
    /// Sphere centre in the left rectified optical frame (m).
    pub position: [f64; 3],
    /// Its covariance (m^2).
    pub covariance: Matrix3<f64>,
}

/// Why no ball was reported.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NotFound {
    /// No blob of the colour in either image.
    NoBlob,
    /// Only in the left image.
    OnlyLeft,
    /// Only in the right image.
    OnlyRight,
    /// Blobs in both, but none pair up along the epipolar line.
    NoStereoMatch,
    /// Blobs only at the border whose circle lies mostly outside the image.
    OutsideImage,
}

impl NotFound {
    /// A short description.
    pub fn describe(&self) -> &'static str {
        match self {
            Self::NoBlob => "no blob of the colour",
            Self::OnlyLeft => "ball only in the left image",
            Self::OnlyRight => "ball only in the right image",
            Self::NoStereoMatch => "no left/right blob pair on one epipolar line",
            Self::OutsideImage => "ball outside the image",
        }
    }
}

/// Result of a stereo detection.
// Not boxed: a detection per frame must not allocate, and 400 bytes copy cheaply.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Detection {
    /// A ball.
    Found(Ball),
    /// No ball, and why.
    NotFound(NotFound),
}

/// The detector: parameters plus masks, labellers and point buffers sized once.
#[derive(Debug)]
pub struct BallDetector {
    params: BallParams,
    mask: GrayImage,
    /// The colour test of `params.color` as tables.
    classifier: HsvClassifier,
    comps_l: Components,
    comps_r: Components,
    points: Vec<[f64; 2]>,
    inliers: Vec<[f64; 2]>,
    circles_l: Vec<ImageCircle>,
    circles_r: Vec<ImageCircle>,
}

/// Up to this many blobs per image are fitted.
const MAX_CANDIDATES: usize = 8;

impl BallDetector {
    /// A detector for `width x height` images.
    pub fn new(params: BallParams, width: usize, height: usize) -> Self {
        Self {
            classifier: HsvClassifier::new(params.color),
            params,
            mask: GrayImage::new(width, height, 0),
            comps_l: Components::new(width, height),
            comps_r: Components::new(width, height),
            points: Vec::with_capacity(8 * (width + height)),
            inliers: Vec::with_capacity(8 * (width + height)),
            circles_l: Vec::with_capacity(MAX_CANDIDATES),
            circles_r: Vec::with_capacity(MAX_CANDIDATES),
        }
    }

    /// The parameters.
    pub fn params(&self) -> &BallParams {
        &self.params
    }

    /// The candidates of the last [`BallDetector::detect`] in the left and the right
    /// image (largest first): for a [`single_view`] fix when the pair did not match.
    pub fn candidates(&self) -> (&[ImageCircle], &[ImageCircle]) {
        (&self.circles_l, &self.circles_r)
    }

    /// Ball candidates in one image (largest first), fitted; does not allocate.
    ///
    /// # Errors
    /// Size mismatch.
    pub fn detect_mono(&mut self, img: &RgbImage) -> Result<&[ImageCircle], VisionError> {
        same_size("ball image", img.dims(), self.mask.dims())?;
        let Self {
            params,
            classifier,
            mask,
            comps_l,
            points,
            inliers,
            circles_l,
            ..
        } = self;
        candidates(
            params, classifier, img, mask, comps_l, points, inliers, circles_l,
        )?;
        Ok(&self.circles_l)
    }

    /// The ball in a rectified pair.
    ///
    /// # Errors
    /// Size mismatch of the images.
    pub fn detect(
        &mut self,
        left: &RgbImage,
        right: &RgbImage,
        geom: &StereoGeometry,
    ) -> Result<Detection, VisionError> {
        same_size("ball left image", left.dims(), self.mask.dims())?;
        same_size("ball right image", right.dims(), self.mask.dims())?;
        let Self {
            params,
            classifier,
            mask,
            comps_l,
            comps_r,
            points,
            inliers,
            circles_l,
            circles_r,
        } = self;
        let nl = candidates(
            params, classifier, left, mask, comps_l, points, inliers, circles_l,
        )?;
        let nr = candidates(
            params, classifier, right, mask, comps_r, points, inliers, circles_r,
        )?;
        match (circles_l.is_empty(), circles_r.is_empty()) {
            (true, true) => {
                return Ok(Detection::NotFound(if nl + nr > 0 {
                    NotFound::OutsideImage
                } else {
                    NotFound::NoBlob
                }));
            }
            (false, true) => return Ok(Detection::NotFound(NotFound::OnlyLeft)),
            (true, false) => return Ok(Detection::NotFound(NotFound::OnlyRight)),
            _ => {}
        }
        let mut best: Option<(f64, usize, usize)> = None;
        for (i, l) in circles_l.iter().enumerate() {
            for (j, r) in circles_r.iter().enumerate() {
                let d = l.centre[0] - r.centre[0] + geom.doffs;
                let tol = params.max_row_diff + 0.1 * l.radius.max(r.radius);
                let ratio = l.radius / r.radius;
                if d <= 0.0
                    || d > params.max_disparity
                    || (l.centre[1] - r.centre[1]).abs() > tol
                    || !(0.6..=1.6).contains(&ratio)
                {
                    continue;
                }
                let score = (l.blob.area + r.blob.area) as f64;
                if best.is_none_or(|(s, _, _)| score > s) {
                    best = Some((score, i, j));
                }
            }
        }
        let Some((_, i, j)) = best else {
            return Ok(Detection::NotFound(NotFound::NoStereoMatch));
        };
        let (mut l, mut r) = (circles_l[i], circles_r[j]);
        // Both sides use the same estimator so their biases cancel in the disparity.
        if l.partial != r.partial {
            let p = l.partial || r.partial;
            l = refit(params, left, comps_l, l.blob, points, inliers, Some(p)).unwrap_or(l);
            r = refit(params, right, comps_r, r.blob, points, inliers, Some(p)).unwrap_or(r);
        }
        l.sphere_centre = sphere_centre(l.centre, l.radius, geom.cx, geom.cy, geom.fx, geom.fy);
        r.sphere_centre = sphere_centre(
            r.centre,
            r.radius,
            geom.cx + geom.doffs,
            geom.cy,
            geom.fx,
            geom.fy,
        );
        let q = Vector4::new(
            l.sphere_centre[0],
            l.sphere_centre[1],
            r.sphere_centre[0],
            r.sphere_centre[1],
        );
        let Some(position) = triangulate(geom, &q) else {
            return Ok(Detection::NotFound(NotFound::NoStereoMatch));
        };
        let j = triangulation_jacobian(geom, &q);
        let s = Vector4::new(l.sigma_px, l.sigma_px, r.sigma_px, r.sigma_px);
        let sd = Matrix3x4::from_fn(|a, b| j[(a, b)] * s[b] * s[b]);
        let covariance = sd * j.transpose();
        Ok(Detection::Found(Ball {
            left: l,
            right: r,
            disparity: q[0] - q[2] + geom.doffs,
            position,
            covariance,
        }))
    }
}

/// Step (pixels) of the coarse colour search: the grid finds every blob that contains a
/// 3x3 square (a disc of radius 2.2 px or more, about the default 12-pixel
/// [`BallParams::min_area`]).
const COARSE_STEP: usize = 3;

/// Candidates of one image into `out`; returns how many blobs were seen at all.
///
/// Coarse to fine: the colour test on a `COARSE_STEP` grid, then segmentation and
/// labelling at full resolution only in the box around the grid's hits (grown by two
/// steps, so the blobs' pixels between and beyond the samples are inside it).
#[allow(clippy::too_many_arguments)]
fn candidates(
    params: &BallParams,
    classifier: &HsvClassifier,
    img: &RgbImage,
    mask: &mut GrayImage,
    comps: &mut Components,
    points: &mut Vec<[f64; 2]>,
    inliers: &mut Vec<[f64; 2]>,
    out: &mut Vec<ImageCircle>,
) -> Result<usize, VisionError> {
    out.clear();
    let (w, h) = img.dims();
    let px = img.data();
    let s = COARSE_STEP;
    let mut hit = [usize::MAX, usize::MAX, 0, 0];
    for v in (s / 2..h).step_by(s) {
        for u in (s / 2..w).step_by(s) {
            if classifier.contains(px[v * w + u]) {
                hit = [hit[0].min(u), hit[1].min(v), hit[2].max(u), hit[3].max(v)];
            }
        }
    }
    if hit[0] == usize::MAX {
        return Ok(0);
    }
    let roi = [
        hit[0].saturating_sub(2 * s),
        hit[1].saturating_sub(2 * s),
        (hit[2] + 2 * s + 1).min(w),
        (hit[3] + 2 * s + 1).min(h),
    ];
    segment_roi(img, classifier, roi, mask)?;
    let n = comps.label_roi(mask, roi, params.min_area)?.len();
    for k in 0..n.min(MAX_CANDIDATES) {
        let blob = comps.blobs()[k];
        if let Some(c) = refit(params, img, comps, blob, points, inliers, None) {
            out.push(c);
        }
    }
    Ok(n)
}

/// Fit one blob; `force_partial` forces the circle-fit (`Some(true)`) or centroid
/// (`Some(false)`) estimator.
fn refit(
    params: &BallParams,
    img: &RgbImage,
    comps: &Components,
    blob: Blob,
    points: &mut Vec<[f64; 2]>,
    inliers: &mut Vec<[f64; 2]>,
    force_partial: Option<bool>,
) -> Option<ImageCircle> {
    let (w, h) = img.dims();
    let lab = comps.labels().data();
    let l = blob.label;
    points.clear();
    let [u0, v0, u1, v1] = blob.bbox;
    let mut border = 0usize;
    for v in v0..=v1 {
        for u in u0..=u1 {
            let k = v * w + u;
            if lab[k] != l {
                continue;
            }
            let mut outside = false;
            let mut at_border = false;
            for (du, dv) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                let (uu, vv) = (u as i64 + du, v as i64 + dv);
                if uu < 0 || vv < 0 || uu >= w as i64 || vv >= h as i64 {
                    at_border = true;
                } else if lab[vv as usize * w + uu as usize] != l {
                    outside = true;
                }
            }
            if at_border {
                border += 1;
            } else if outside {
                points.push([u as f64, v as f64]);
            }
        }
    }
    if points.len() < 6 {
        return None;
    }
    let (circle, n_in) = ransac_circle(points, inliers)?;
    let frac = n_in as f64 / points.len() as f64;
    if frac < params.min_inlier_fraction {
        return None;
    }
    // The boundary pixels' centres lie half a pixel inside the edge on average.
    let radius = circle[2] + 0.5;
    if radius.is_nan()
        || radius <= 1.0
        || blob.area as f64 > 1.6 * std::f64::consts::PI * radius * radius
    {
        return None;
    }
    // Mostly outside the image: the centre is not in it.
    if circle[0] < 0.0
        || circle[1] < 0.0
        || circle[0] > (w - 1) as f64
        || circle[1] > (h - 1) as f64
    {
        return None;
    }
    let partial = force_partial.unwrap_or(frac < 0.9 || border > 0);
    let n_used = if partial { n_in } else { points.len() };
    let sigma = (params.sigma_edge_px * (2.0 / n_used as f64).sqrt()).max(params.min_sigma_px);
    let (centre, radius) = if partial {
        ([circle[0], circle[1]], radius)
    } else {
        (blob.centroid, blob.ellipse_axes().0)
    };
    Some(ImageCircle {
        centre,
        radius,
        sphere_centre: centre,
        sigma_px: sigma,
        inlier_fraction: frac,
        partial,
        blob,
    })
}

/// Circle `[cx, cy, r]` through three points (`None` if collinear).
fn circle3(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> Option<[f64; 3]> {
    let d = 2.0 * (a[0] * (b[1] - c[1]) + b[0] * (c[1] - a[1]) + c[0] * (a[1] - b[1]));
    if d.abs() < 1e-9 {
        return None;
    }
    let (a2, b2, c2) = (
        a[0] * a[0] + a[1] * a[1],
        b[0] * b[0] + b[1] * b[1],
        c[0] * c[0] + c[1] * c[1],
    );
    let ux = (a2 * (b[1] - c[1]) + b2 * (c[1] - a[1]) + c2 * (a[1] - b[1])) / d;
    let uy = (a2 * (c[0] - b[0]) + b2 * (a[0] - c[0]) + c2 * (b[0] - a[0])) / d;
    Some([ux, uy, ((a[0] - ux).powi(2) + (a[1] - uy).powi(2)).sqrt()])
}

/// Algebraic least-squares circle (Kasa): `x^2 + y^2 + D x + E y + F = 0`, centred on the
/// points' mean for conditioning.
pub fn fit_circle(points: &[[f64; 2]]) -> Option<[f64; 3]> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), p| (a + p[0] / n, b + p[1] / n));
    let mut ata = Matrix3::<f64>::zeros();
    let mut atb = nalgebra::Vector3::<f64>::zeros();
    for p in points {
        let (x, y) = (p[0] - mx, p[1] - my);
        let row = nalgebra::Vector3::new(x, y, 1.0);
        ata += row * row.transpose();
        atb -= row * (x * x + y * y);
    }
    let s = ata.lu().solve(&atb)?;
    let (cx, cy) = (-s[0] / 2.0, -s[1] / 2.0);
    let r2 = cx * cx + cy * cy - s[2];
    (r2 > 0.0).then(|| [cx + mx, cy + my, r2.sqrt()])
}

/// RANSAC circle over `points` with a fixed sample sequence, refined by least squares on
/// the inliers (distance to the circle < 1 px); returns the circle and its inlier count.
fn ransac_circle(points: &[[f64; 2]], inliers: &mut Vec<[f64; 2]>) -> Option<([f64; 3], usize)> {
    let n = points.len();
    let count = |c: &[f64; 3]| {
        points
            .iter()
            .filter(|p| (((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2)).sqrt() - c[2]).abs() < 1.0)
            .count()
    };
    let mut best = fit_circle(points)?;
    let mut best_n = count(&best);
    let mut state = 0x9e37_79b9_7f4a_7c15u64 ^ n as u64;
    let mut next = |m: usize| {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((state >> 33) as usize) % m
    };
    if best_n < n * 95 / 100 {
        for _ in 0..48 {
            let (i, j, k) = (next(n), next(n), next(n));
            if i == j || j == k || i == k {
                continue;
            }
            if let Some(c) = circle3(points[i], points[j], points[k])
                && c[2] < 1.0e4
            {
                let m = count(&c);
                if m > best_n {
                    best = c;
                    best_n = m;
                }
            }
        }
    }
    for _ in 0..2 {
        inliers.clear();
        inliers.extend(points.iter().copied().filter(|p| {
            (((p[0] - best[0]).powi(2) + (p[1] - best[1]).powi(2)).sqrt() - best[2]).abs() < 1.0
        }));
        if let Some(c) = fit_circle(inliers) {
            let m = count(&c);
            if m >= best_n {
                best = c;
                best_n = m;
            }
        }
    }
    Some((best, best_n))
}

/// The projection of a sphere's centre from its silhouette's centre `c` and radial
/// semi-axis `a` (pixels), for a camera with principal point `(cx, cy)` and focal lengths
/// `(fx, fy)` (see the module docs).
pub fn sphere_centre(c: [f64; 2], a: f64, cx: f64, cy: f64, fx: f64, fy: f64) -> [f64; 2] {
    let (nx, ny) = ((c[0] - cx) / fx, (c[1] - cy) / fy);
    // Radial semi-axis in normalised units (fx ~ fy for the direction).
    let cone = TangentCone::of(nx, ny, a / (0.5 * (fx + fy)));
    if cone.t < 1e-9 {
        return c;
    }
    let s = cone.theta.tan() / cone.t;
    [cx + nx * s * fx, cy + ny * s * fy]
}

/// The cone of rays tangent to a sphere, from its silhouette: the silhouette's centre at
/// radial distance `t` from the principal point (normalised units), its radial ends at
/// `t +- a` the tangent rays at angles `theta +- alpha` (see the module docs).
struct TangentCone {
    t: f64,
    theta: f64,
    alpha: f64,
}

impl TangentCone {
    /// The cone of a silhouette centred at normalised `(nx, ny)` with radial semi-axis `a`
    /// (normalised).
    fn of(nx: f64, ny: f64, a: f64) -> Self {
        let t = (nx * nx + ny * ny).sqrt();
        let (lo, hi) = ((t - a).atan(), (t + a).atan());
        Self {
            t,
            theta: 0.5 * (lo + hi),
            alpha: 0.5 * (hi - lo),
        }
    }
}

/// Relative range error floor of a single view of a whole blob (the silhouette's radius
/// off the fitted circle's by a few per cent off axis).
const SINGLE_VIEW_RANGE_FLOOR: f64 = 0.03;
/// ... and of a partial one (hidden in part or cut by the border: its circle's radius is
/// fitted to part of the boundary).
const SINGLE_VIEW_RANGE_FLOOR_PARTIAL: f64 = 0.1;
/// Floor of a single view's centre standard deviation (pixels): the detector's
/// `sigma_px` is the fit's noise alone, while a single view's direction also carries the
/// fit's bias (measured 0.1-0.4 mm at 0.45-1.6 m on synthetic renders, 0.2-1 px).
const SINGLE_VIEW_MIN_SIGMA_PX: f64 = 0.5;
/// ... and its floor for a partial blob, as a fraction of the radius.
const SINGLE_VIEW_PARTIAL_SIGMA: f64 = 0.05;

/// The centre of a sphere of known radius `sphere_radius` (m) from its circle in one
/// rectified image, in the left rectified optical frame (m), with its covariance (m^2):
/// for a ball the stereo pair cannot match (one camera's view blocked, e.g. by the
/// robot's own arm reaching for it). The direction is the sphere centre's projection
/// ([`sphere_centre`]); the range comes from the angular radius `alpha` of the tangent
/// cone, `alpha = (atan(t + a) - atan(t - a)) / 2` with `t` the silhouette centre's and
/// `a` the circle's radius in normalised units, `D = R / sin(alpha)`. Its standard
/// deviation is `D cot(alpha) sigma_alpha` (`sigma_alpha` from the circle's
/// `sigma_px`), with a floor of 3 % of `D` (10 % for a partial blob); across the ray
/// `D sigma_px / f`, `sigma_px` at least 0.5 px (5 % of the radius when partial). `right`
/// says the circle is in the right image (its centre is shifted by the baseline).
/// `None` for a degenerate circle (radius not positive, a cone of half-angle 60 degrees
/// or more) or a non-positive sphere radius.
pub fn single_view(
    geom: &StereoGeometry,
    circle: &ImageCircle,
    right: bool,
    sphere_radius: f64,
) -> Option<([f64; 3], Matrix3<f64>)> {
    let cx = if right { geom.cx + geom.doffs } else { geom.cx };
    let f = 0.5 * (geom.fx + geom.fy);
    if !(circle.radius > 0.0 && sphere_radius > 0.0 && f > 0.0) {
        return None;
    }
    let (nx, ny) = (
        (circle.centre[0] - cx) / geom.fx,
        (circle.centre[1] - geom.cy) / geom.fy,
    );
    let an = circle.radius / f;
    let TangentCone { t, alpha, .. } = TangentCone::of(nx, ny, an);
    if !(alpha > 0.0 && alpha < std::f64::consts::FRAC_PI_3) {
        return None;
    }
    let range = sphere_radius / alpha.sin();
    // The cone's axis: the sphere centre's direction, through its projection.
    let sc = sphere_centre(circle.centre, circle.radius, cx, geom.cy, geom.fx, geom.fy);
    let dir = nalgebra::Vector3::new((sc[0] - cx) / geom.fx, (sc[1] - geom.cy) / geom.fy, 1.0)
        .normalize();
    // d alpha / d a (pixels) at the circle: the derivative of the two arctangents.
    let dalpha = 0.5 * (1.0 / (1.0 + (t + an).powi(2)) + 1.0 / (1.0 + (t - an).powi(2))) / f;
    let (sigma_px, floor) = if circle.partial {
        (
            circle
                .sigma_px
                .max(SINGLE_VIEW_MIN_SIGMA_PX)
                .max(SINGLE_VIEW_PARTIAL_SIGMA * circle.radius),
            SINGLE_VIEW_RANGE_FLOOR_PARTIAL,
        )
    } else {
        (
            circle.sigma_px.max(SINGLE_VIEW_MIN_SIGMA_PX),
            SINGLE_VIEW_RANGE_FLOOR,
        )
    };
    let sigma_range = (range / alpha.tan() * dalpha * sigma_px).max(floor * range);
    let sigma_across = range * sigma_px / f;
    let along = dir * dir.transpose();
    let cov = along * sigma_range.powi(2) + (Matrix3::identity() - along) * sigma_across.powi(2);
    let mut p = dir * range;
    if right {
        // The right rectified frame is the left one moved by the baseline along x.
        p.x += geom.baseline;
    }
    Some(([p.x, p.y, p.z], cov))
}

/// The 3-D point of rectified centres `q = (u_l, v_l, u_r, v_r)`.
pub fn triangulate(geom: &StereoGeometry, q: &Vector4<f64>) -> Option<[f64; 3]> {
    geom.point(q[0], 0.5 * (q[1] + q[3]), q[0] - q[2])
}

/// `d(x, y, z) / d(u_l, v_l, u_r, v_r)` of [`triangulate`].
pub fn triangulation_jacobian(geom: &StereoGeometry, q: &Vector4<f64>) -> Matrix3x4<f64> {
    let de = q[0] - q[2] + geom.doffs;
    let z = geom.fx * geom.baseline / de;
    let x = (q[0] - geom.cx) * z / geom.fx;
    let y = (0.5 * (q[1] + q[3]) - geom.cy) * z / geom.fy;
    let hy = 0.5 * z / geom.fy;
    Matrix3x4::new(
        z / geom.fx - x / de,
        0.0,
        x / de,
        0.0,
        -y / de,
        hy,
        y / de,
        hy,
        -z / de,
        0.0,
        z / de,
        0.0,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn geom() -> StereoGeometry {
        StereoGeometry {
            fx: 500.0,
            fy: 510.0,
            cx: 320.0,
            cy: 240.0,
            baseline: 0.12,
            doffs: 1.5,
        }
    }

    proptest! {
        #[test]
        fn jacobian_matches_finite_differences(
            ul in 50.0f64..600.0, vl in 20.0f64..460.0, d in 5.0f64..120.0, dv in -1.0f64..1.0
        ) {
            let g = geom();
            let q = Vector4::new(ul, vl, ul - d, vl + dv);
            let j = triangulation_jacobian(&g, &q);
            let h = 1e-5;
            for k in 0..4 {
                let mut a = q;
                let mut b = q;
                a[k] += h;
                b[k] -= h;
                let pa = triangulate(&g, &a).unwrap();
                let pb = triangulate(&g, &b).unwrap();
                for r in 0..3 {
                    let fd = (pa[r] - pb[r]) / (2.0 * h);
                    prop_assert!((fd - j[(r, k)]).abs() < 1e-6 * (1.0 + fd.abs()), "{r} {k}: {fd} vs {}", j[(r, k)]);
                }
            }
        }

        #[test]
        fn circle_fit_recovers_a_circle(cx in -50.0f64..50.0, cy in -50.0f64..50.0, r in 2.0f64..80.0) {
            let pts: Vec<[f64; 2]> = (0..40)
                .map(|i| {
                    let a = i as f64 * 0.157;
                    [cx + r * a.cos(), cy + r * a.sin()]
                })
                .collect();
            let c = fit_circle(&pts).unwrap();
            prop_assert!((c[0] - cx).abs() < 1e-6 && (c[1] - cy).abs() < 1e-6 && (c[2] - r).abs() < 1e-6);
        }
    }

    #[test]
    fn sphere_centre_inverts_the_silhouette_of_an_off_axis_sphere() {
        // A sphere of radius 0.1 at (0.6, 0.3, 1.0): its tangent cone seen from the origin.
        let (fx, cx, cy) = (500.0, 320.0, 240.0);
        let c = nalgebra::Vector3::<f64>::new(0.6, 0.3, 1.0);
        let dist = c.norm();
        let alpha = (0.1 / dist).asin();
        let theta = (c.xy().norm() / c.z).atan();
        let e = c.xy() / c.xy().norm();
        let (t1, t2) = ((theta - alpha).tan(), (theta + alpha).tan());
        let mid = 0.5 * (t1 + t2);
        let semi = 0.5 * (t2 - t1) * fx;
        let sil = [cx + e.x * mid * fx, cy + e.y * mid * fx];
        let got = sphere_centre(sil, semi, cx, cy, fx, fx);
        let want = [cx + c.x / c.z * fx, cy + c.y / c.z * fx];
        assert!(
            (got[0] - want[0]).abs() < 1e-9 && (got[1] - want[1]).abs() < 1e-9,
            "{got:?} {want:?}"
        );
        // The correction is not negligible here.
        assert!((sil[0] - want[0]).abs() > 0.5);
    }
}
