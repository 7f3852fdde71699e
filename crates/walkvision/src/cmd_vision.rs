//! `walkvision vision ...`: the low-level vision on image files.
//!
//! - `walkvision vision disparity LEFT.png RIGHT.png --max-disp N [--calib FILE] --out DIR`:
//!   semi-global matching of the (rectified, or rectified here from a ROS calibration)
//!   pair: `disparity.pfm` (Middlebury PFM, invalid = inf), `disparity.png` (turbo colour
//!   map), and with a calibration `depth.png` (turbo colour map, near = red),
//!   `depth_mm.png` (16-bit millimetres, 0 = invalid) and `cloud.ply`. `--gt FILE.pfm`
//!   prints bad-2px on the pixels with finite ground truth (and on the non-occluded ones
//!   with `--mask mask0nocc.png`, where 255 = non-occluded).
//! - `walkvision vision edges IMAGE --out DIR`: `sobel.png` (gradient magnitude) and
//!   `canny.png`.
//! - `walkvision vision detect IMAGE [--right IMAGE --calib FILE] --color pink --out DIR`:
//!   `blobs.json` (the blobs and, with a pair, the ball's 3-D position and covariance or
//!   `found: false` with the reason) and `detect.png` (boxes, crosses, the ball's circle).
//!
//! `--calib` takes a directory holding `left.yaml` and `right.yaml` (ROS camera_info), a
//! comma-separated pair `LEFT.yaml,RIGHT.yaml`, or a Middlebury 2014 `calib.txt`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use camera::formats::{
    decode_pfm, decode_png, encode_pfm, encode_png_gray, encode_png_gray16, encode_png_rgb,
};
use camera::{CameraInfo, GrayImage, Image, RgbImage, StereoCalibration};
use serde_json::json;
use vision::ball::{BallDetector, BallParams, Detection, ImageCircle};
use vision::color::{Blob, HsvRange};
use vision::depth::{
    PlyFormat, StereoGeometry, colorize, disparity_to_depth, point_cloud, write_ply,
};
use vision::filter::{Canny, CannyParams, magnitude, sobel, to_f32};
use vision::middlebury::MiddleburyCalib;
use vision::rectify::RectifyMap;
use vision::sgm::{Paths, Sgm, SgmParams};

/// Arguments of `walkvision vision`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    command: VisionCommand,
}

#[derive(clap::Subcommand, Debug)]
enum VisionCommand {
    /// Disparity of a stereo pair by semi-global matching.
    Disparity(DisparityArgs),
    /// Sobel gradient magnitude and Canny edges of an image.
    Edges(EdgesArgs),
    /// Colour blobs and, with a calibrated pair, the ball's 3-D position.
    Detect(DetectArgs),
}

#[derive(clap::Args, Debug)]
struct DisparityArgs {
    /// Left image (PNG).
    left: PathBuf,
    /// Right image (PNG).
    right: PathBuf,
    /// Number of disparity levels (disparities 0..N); defaults to a Middlebury calib's
    /// ndisp.
    #[arg(long)]
    max_disp: Option<usize>,
    /// Stereo calibration: a directory with left.yaml/right.yaml, `L.yaml,R.yaml`, or a
    /// Middlebury calib.txt.
    #[arg(long)]
    calib: Option<PathBuf>,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Ground-truth disparity (PFM, inf = unknown) for bad-2px.
    #[arg(long)]
    gt: Option<PathBuf>,
    /// Non-occlusion mask (PNG, 255 = non-occluded) for bad-2px.
    #[arg(long)]
    mask: Option<PathBuf>,
    /// Use eight aggregation paths instead of four.
    #[arg(long)]
    eight_paths: bool,
    /// Horizontal bands matched in parallel (1 = exact single sweep).
    #[arg(long, default_value_t = 1)]
    bands: usize,
    /// Small-change penalty P1.
    #[arg(long, default_value_t = SgmParams::default().p1)]
    p1: i16,
    /// Large-change penalty P2.
    #[arg(long, default_value_t = SgmParams::default().p2)]
    p2: i16,
    /// Uniqueness margin (percent).
    #[arg(long, default_value_t = SgmParams::default().uniqueness_percent)]
    uniqueness: u32,
    /// Speckle filter: smallest region kept (pixels; 0 disables).
    #[arg(long, default_value_t = SgmParams::default().speckle_size)]
    speckle_size: usize,
    /// Farthest point written to the cloud (m).
    #[arg(long, default_value_t = 20.0)]
    max_depth: f64,
}

#[derive(clap::Args, Debug)]
struct EdgesArgs {
    /// Image (PNG).
    image: PathBuf,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Gaussian sigma before the gradient (pixels).
    #[arg(long, default_value_t = CannyParams::default().sigma)]
    sigma: f32,
    /// Canny low threshold (Sobel magnitude).
    #[arg(long, default_value_t = CannyParams::default().low)]
    low: f32,
    /// Canny high threshold (Sobel magnitude).
    #[arg(long, default_value_t = CannyParams::default().high)]
    high: f32,
}

#[derive(clap::Args, Debug)]
struct DetectArgs {
    /// Left (or only) image (PNG).
    image: PathBuf,
    /// Right image of the pair (needs --calib).
    #[arg(long)]
    right: Option<PathBuf>,
    /// Stereo calibration (as for `disparity`).
    #[arg(long)]
    calib: Option<PathBuf>,
    /// Colour preset: pink, red, orange, yellow, green, blue.
    #[arg(long, default_value = "pink")]
    color: String,
    /// Smallest blob (pixels).
    #[arg(long, default_value_t = BallParams::default().min_area)]
    min_area: usize,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
}

/// Run `walkvision vision`.
pub fn run(args: Args) -> Result<()> {
    match args.command {
        VisionCommand::Disparity(a) => disparity(a),
        VisionCommand::Edges(a) => edges(a),
        VisionCommand::Detect(a) => detect(a),
    }
}

fn read_rgb(path: &Path) -> Result<RgbImage> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(decode_png(&bytes)
        .with_context(|| format!("decoding {}", path.display()))?
        .to_rgb())
}

fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

fn make_out(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))
}

/// A stereo calibration, and the Middlebury extras when it came from a calib.txt.
struct Calib {
    stereo: StereoCalibration,
    ndisp: Option<usize>,
}

fn read_calib(path: &Path) -> Result<Calib> {
    let read_info = |p: &Path| -> Result<CameraInfo> {
        let text =
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
        CameraInfo::from_yaml(&text).with_context(|| format!("parsing {}", p.display()))
    };
    let pair = |l: &Path, r: &Path| -> Result<Calib> {
        let stereo = StereoCalibration::new(read_info(l)?, read_info(r)?)
            .with_context(|| format!("stereo calibration {} + {}", l.display(), r.display()))?;
        Ok(Calib {
            stereo,
            ndisp: None,
        })
    };
    let s = path.to_string_lossy();
    if let Some((l, r)) = s.split_once(',') {
        return pair(Path::new(l), Path::new(r));
    }
    if path.is_dir() {
        let (l, r) = (path.join("left.yaml"), path.join("right.yaml"));
        if l.exists() && r.exists() {
            return pair(&l, &r);
        }
        let m = path.join("calib.txt");
        if m.exists() {
            return read_calib(&m);
        }
        bail!(
            "calibration directory {} has neither left.yaml + right.yaml nor calib.txt",
            path.display()
        );
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    if text.contains("cam0") && text.contains("cam1") {
        let m =
            MiddleburyCalib::parse(&text).with_context(|| format!("parsing {}", path.display()))?;
        Ok(Calib {
            stereo: m.stereo()?,
            ndisp: m.ndisp,
        })
    } else {
        bail!(
            "{}: not a Middlebury calib.txt; give a directory with left.yaml/right.yaml or LEFT.yaml,RIGHT.yaml",
            path.display()
        )
    }
}

/// Rectify the pair if the calibration says so; checks the sizes.
fn rectify_pair(
    calib: &StereoCalibration,
    l: RgbImage,
    r: RgbImage,
) -> Result<(RgbImage, RgbImage)> {
    let want = (calib.left.width, calib.left.height);
    if l.dims() != want {
        bail!(
            "left image is {}x{} but the calibration is for {}x{}",
            l.width(),
            l.height(),
            want.0,
            want.1
        );
    }
    let ml = RectifyMap::new(&calib.left)?;
    let mr = RectifyMap::new(&calib.right)?;
    let rect = |m: &RectifyMap, im: RgbImage| -> Result<RgbImage> {
        if m.is_identity(1e-3) {
            return Ok(im);
        }
        let mut out = RgbImage::new(im.width(), im.height(), [0; 3]);
        m.apply_rgb(&im, [0; 3], &mut out)?;
        Ok(out)
    };
    Ok((rect(&ml, l)?, rect(&mr, r)?))
}

fn bad2(disp: &Image<f32>, gt: &Image<f32>, mask: Option<&GrayImage>) -> (f64, usize, f64) {
    let (mut n, mut bad, mut invalid) = (0usize, 0usize, 0usize);
    for (i, (&d, &g)) in disp.data().iter().zip(gt.data()).enumerate() {
        if !g.is_finite() || mask.is_some_and(|m| m.data()[i] != 255) {
            continue;
        }
        n += 1;
        if !d.is_finite() {
            invalid += 1;
            bad += 1;
        } else if (d - g).abs() > 2.0 {
            bad += 1;
        }
    }
    let pct = |k: usize| {
        if n == 0 {
            f64::NAN
        } else {
            100.0 * k as f64 / n as f64
        }
    };
    (pct(bad), n, pct(invalid))
}

fn disparity(a: DisparityArgs) -> Result<()> {
    let left = read_rgb(&a.left)?;
    let right = read_rgb(&a.right)?;
    if left.dims() != right.dims() {
        bail!(
            "left image {} is {}x{} but right image {} is {}x{}",
            a.left.display(),
            left.width(),
            left.height(),
            a.right.display(),
            right.width(),
            right.height()
        );
    }
    let calib = a.calib.as_deref().map(read_calib).transpose()?;
    let (left, right) = match &calib {
        Some(c) => rectify_pair(&c.stereo, left, right)?,
        None => (left, right),
    };
    let nd = a
        .max_disp
        .or(calib.as_ref().and_then(|c| c.ndisp))
        .context("give --max-disp N (the number of disparity levels)")?;
    let params = SgmParams {
        num_disparities: nd,
        p1: a.p1,
        p2: a.p2,
        paths: if a.eight_paths {
            Paths::Eight
        } else {
            Paths::Four
        },
        uniqueness_percent: a.uniqueness,
        speckle_size: a.speckle_size,
        bands: a.bands,
        ..SgmParams::default()
    };
    let (w, h) = left.dims();
    let mut sgm = Sgm::new(params, w, h).context("setting up SGM")?;
    let (lg, rg) = (left.to_gray(), right.to_gray());
    let mut disp = Image::new(w, h, f32::INFINITY);
    let t0 = Instant::now();
    sgm.compute(&lg, &rg, &mut disp)?;
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    make_out(&a.out)?;
    write(&a.out.join("disparity.pfm"), &encode_pfm(&disp))?;
    write(
        &a.out.join("disparity.png"),
        &encode_png_rgb(&colorize(&disp, 0.0, nd as f32))?,
    )?;
    let valid = disp.data().iter().filter(|d| d.is_finite()).count();
    let mut report = json!({
        "width": w, "height": h, "num_disparities": nd,
        "paths": if a.eight_paths { 8 } else { 4 }, "bands": a.bands,
        "sgm_ms": ms, "valid_fraction": valid as f64 / (w * h) as f64,
    });
    println!(
        "SGM {w}x{h}, {nd} disparities: {ms:.1} ms, {:.1} % valid",
        100.0 * valid as f64 / (w * h) as f64
    );
    if let Some(c) = &calib {
        let geom = StereoGeometry::from_calibration(&c.stereo);
        let mut depth = Image::new(w, h, f32::INFINITY);
        disparity_to_depth(&disp, &geom, &mut depth)?;
        let mut finite: Vec<f32> = depth
            .data()
            .iter()
            .copied()
            .filter(|z| z.is_finite())
            .collect();
        finite.sort_by(f32::total_cmp);
        let (lo, hi) = if finite.is_empty() {
            (0.0, 1.0)
        } else {
            (finite[finite.len() / 50], finite[finite.len() * 49 / 50])
        };
        // Near = red: colour-map the inverse.
        let inv = depth.map(|&z| {
            if z.is_finite() {
                hi + lo - z
            } else {
                f32::INFINITY
            }
        });
        write(
            &a.out.join("depth.png"),
            &encode_png_rgb(&colorize(&inv, lo, hi))?,
        )?;
        let mm = depth.map(|&z| {
            if z.is_finite() {
                (f64::from(z) * 1000.0).round().clamp(0.0, 65535.0) as u16
            } else {
                0
            }
        });
        write(&a.out.join("depth_mm.png"), &encode_png_gray16(&mm)?)?;
        let mut cloud = Vec::new();
        point_cloud(&disp, &left, &geom, a.max_depth, &mut cloud)?;
        let mut bytes = Vec::new();
        write_ply(&cloud, PlyFormat::BinaryLittleEndian, &mut bytes)?;
        write(&a.out.join("cloud.ply"), &bytes)?;
        report["cloud_points"] = json!(cloud.len());
    }
    if let Some(gt_path) = &a.gt {
        let bytes =
            std::fs::read(gt_path).with_context(|| format!("reading {}", gt_path.display()))?;
        let gt = decode_pfm(&bytes).with_context(|| format!("decoding {}", gt_path.display()))?;
        if gt.dims() != disp.dims() {
            bail!(
                "ground truth {} is {}x{}, the pair {w}x{h}",
                gt_path.display(),
                gt.width(),
                gt.height()
            );
        }
        let (all, n_all, inv_all) = bad2(&disp, &gt, None);
        println!(
            "bad-2px (all pixels with ground truth, n = {n_all}): {all:.2} % ({inv_all:.2} % invalid)"
        );
        report["bad2_all"] = json!(all);
        report["invalid_all"] = json!(inv_all);
        if let Some(mp) = &a.mask {
            let m = read_rgb(mp)?.to_gray();
            if m.dims() != disp.dims() {
                bail!(
                    "mask {} is {}x{}, the pair {w}x{h}",
                    mp.display(),
                    m.width(),
                    m.height()
                );
            }
            let (nocc, n, inv) = bad2(&disp, &gt, Some(&m));
            println!("bad-2px (non-occluded, n = {n}): {nocc:.2} % ({inv:.2} % invalid)");
            report["bad2_nonoccluded"] = json!(nocc);
            report["invalid_nonoccluded"] = json!(inv);
        }
    }
    write(
        &a.out.join("disparity.json"),
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    Ok(())
}

fn edges(a: EdgesArgs) -> Result<()> {
    let img = read_rgb(&a.image)?.to_gray();
    let (w, h) = img.dims();
    let params = CannyParams {
        sigma: a.sigma,
        low: a.low,
        high: a.high,
    };
    let mut canny = Canny::new(params, w, h)?;
    let mut e = GrayImage::new(w, h, 0);
    canny.detect(&img, &mut e)?;
    let mut f = Image::new(w, h, 0.0f32);
    to_f32(&img, &mut f)?;
    let (mut gx, mut gy, mut mag) = (f.clone(), f.clone(), f.clone());
    sobel(&f, &mut gx, &mut gy)?;
    magnitude(&gx, &gy, &mut mag)?;
    let peak = mag.data().iter().copied().fold(0.0f32, f32::max).max(1.0);
    let m8 = mag.map(|&v| (v / peak * 255.0).round() as u8);
    make_out(&a.out)?;
    write(&a.out.join("sobel.png"), &encode_png_gray(&m8)?)?;
    write(&a.out.join("canny.png"), &encode_png_gray(&e)?)?;
    let n = e.data().iter().filter(|&&v| v == 255).count();
    println!(
        "{w}x{h}: {n} edge pixels ({:.2} %)",
        100.0 * n as f64 / (w * h) as f64
    );
    Ok(())
}

fn blob_json(b: &Blob) -> serde_json::Value {
    json!({
        "area": b.area, "centroid": b.centroid, "bbox": b.bbox,
        "moments": b.moments, "equivalent_radius": b.equivalent_radius(),
    })
}

fn circle_json(c: &ImageCircle) -> serde_json::Value {
    json!({
        "centre": c.centre, "radius": c.radius, "sphere_centre": c.sphere_centre,
        "sigma_px": c.sigma_px, "inlier_fraction": c.inlier_fraction, "partial": c.partial,
        "blob": blob_json(&c.blob),
    })
}

fn draw_box(img: &mut RgbImage, b: [usize; 4], c: [u8; 3]) {
    for u in b[0]..=b[2] {
        for v in [b[1], b[3]] {
            if let Some(p) = img.get_mut(u, v) {
                *p = c;
            }
        }
    }
    for v in b[1]..=b[3] {
        for u in [b[0], b[2]] {
            if let Some(p) = img.get_mut(u, v) {
                *p = c;
            }
        }
    }
}

fn draw_cross(img: &mut RgbImage, at: [f64; 2], size: i64, c: [u8; 3]) {
    let (u, v) = (at[0].round() as i64, at[1].round() as i64);
    for k in -size..=size {
        for (x, y) in [(u + k, v), (u, v + k)] {
            if x >= 0
                && y >= 0
                && let Some(p) = img.get_mut(x as usize, y as usize)
            {
                *p = c;
            }
        }
    }
}

fn draw_circle(img: &mut RgbImage, at: [f64; 2], r: f64, c: [u8; 3]) {
    let n = (2.0 * std::f64::consts::PI * r).ceil().max(8.0) as usize * 2;
    for i in 0..n {
        let a = i as f64 / n as f64 * std::f64::consts::TAU;
        let (x, y) = ((at[0] + r * a.cos()).round(), (at[1] + r * a.sin()).round());
        if x >= 0.0
            && y >= 0.0
            && let Some(p) = img.get_mut(x as usize, y as usize)
        {
            *p = c;
        }
    }
}

fn detect(a: DetectArgs) -> Result<()> {
    let range = HsvRange::preset(&a.color)?;
    let params = BallParams {
        color: range,
        min_area: a.min_area,
        ..BallParams::default()
    };
    let left = read_rgb(&a.image)?;
    make_out(&a.out)?;
    let (report, annotated) = match (&a.right, &a.calib) {
        (Some(_), None) => bail!("--right needs --calib (the stereo calibration)"),
        (None, Some(_)) => bail!("--calib needs --right (the right image)"),
        (None, None) => {
            let (w, h) = left.dims();
            let mut det = BallDetector::new(params, w, h);
            let t0 = Instant::now();
            let circles = det.detect_mono(&left)?.to_vec();
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            let mut img = left.clone();
            for c in &circles {
                draw_box(&mut img, c.blob.bbox, [0, 255, 0]);
                draw_cross(&mut img, c.centre, 6, [255, 255, 0]);
                draw_circle(&mut img, c.centre, c.radius, [0, 255, 255]);
            }
            let found = !circles.is_empty();
            (
                json!({
                    "found": found, "mode": "mono", "color": a.color, "detect_ms": ms,
                    "reason": if found { serde_json::Value::Null } else { json!("no blob of the colour") },
                    "candidates": circles.iter().map(circle_json).collect::<Vec<_>>(),
                }),
                img,
            )
        }
        (Some(rp), Some(cp)) => {
            let right = read_rgb(rp)?;
            if right.dims() != left.dims() {
                bail!(
                    "left image {} is {}x{} but right image {} is {}x{}",
                    a.image.display(),
                    left.width(),
                    left.height(),
                    rp.display(),
                    right.width(),
                    right.height()
                );
            }
            let calib = read_calib(cp)?;
            let (l, r) = rectify_pair(&calib.stereo, left, right)?;
            let geom = StereoGeometry::from_calibration(&calib.stereo);
            let (w, h) = l.dims();
            let mut det = BallDetector::new(params, w, h);
            let t0 = Instant::now();
            let result = det.detect(&l, &r, &geom)?;
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            let mut img = l.clone();
            let report = match result {
                Detection::Found(b) => {
                    draw_box(&mut img, b.left.blob.bbox, [0, 255, 0]);
                    draw_circle(&mut img, b.left.centre, b.left.radius, [0, 255, 255]);
                    draw_cross(&mut img, b.left.sphere_centre, 8, [255, 255, 0]);
                    let cov: Vec<[f64; 3]> = (0..3)
                        .map(|i| {
                            [
                                b.covariance[(i, 0)],
                                b.covariance[(i, 1)],
                                b.covariance[(i, 2)],
                            ]
                        })
                        .collect();
                    println!(
                        "ball at ({:.4}, {:.4}, {:.4}) m (left rectified optical frame), sigma_z {:.4} m",
                        b.position[0],
                        b.position[1],
                        b.position[2],
                        b.covariance[(2, 2)].sqrt()
                    );
                    json!({
                        "found": true, "mode": "stereo", "color": a.color, "detect_ms": ms,
                        "position_m": b.position, "covariance_m2": cov, "disparity_px": b.disparity,
                        "left": circle_json(&b.left), "right": circle_json(&b.right),
                        "frame": "left rectified optical (x right, y down, z forward)",
                    })
                }
                Detection::NotFound(why) => {
                    println!("no ball: {}", why.describe());
                    json!({
                        "found": false, "mode": "stereo", "color": a.color, "detect_ms": ms,
                        "reason": why.describe(),
                    })
                }
            };
            (report, img)
        }
    };
    write(
        &a.out.join("blobs.json"),
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    write(&a.out.join("detect.png"), &encode_png_rgb(&annotated)?)?;
    Ok(())
}
