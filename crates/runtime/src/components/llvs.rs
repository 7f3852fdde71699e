//! `Llvs`: the low-level vision server of the paper's fig. 2 (Stasse et al. 2008, sec. 2
//! and 7) as a component: image acquisition of a synchronised stereo pair, rectification,
//! the pink-ball detector with 3-D reconstruction, disparity at a lower rate, and images
//! for the logs.
//!
//! ## Acquisition (simulation)
//! The component renders the robot's cameras itself with [`sim::render`], from the scene
//! file of its configuration and the robot configuration `q` of the latest `state`
//! message (what the `sim-robot` component publishes at 1 kHz): at each capture instant
//! (`rate_hz` of the node clock, 30 Hz by default) the left and right cameras (and the
//! wide-angle one when configured) are posed by the forward kinematics of that one `q` and
//! rendered, so the pair is synchronised. The capture time stamp is the `stamp_ns` of that
//! state message. Free objects of the scene are drawn at the poses that message carries
//! (`objects`, filled by `sim-robot`), so a ball that rolls or falls is seen where it is;
//! a state without them (a real robot) leaves them at their initial poses. Static scene
//! objects, the robot's own links and the pixel noise are as the simulator's renderer
//! draws them.
//!
//! The component ticks at `tick_hz` (1 kHz by default, the robot's rate, so that the
//! in-process scheduler keeps its 1 ms base step) and captures at the first tick at or
//! after each capture instant `k / rate_hz`.
//!
//! ## Processing (per captured pair)
//! - Rectification of both images when the cameras have lens distortion
//!   ([`vision::rectify`]; an undistorted parallel pair is already rectified).
//! - Ball detection ([`vision::ball`]): HSV segmentation, circles in both images, stereo
//!   match, triangulated centre with its covariance; published on `ball` (topic
//!   [`Topic::Ball`]) for every pair, found or not (with the reason).
//! - Every `1 / disparity_rate_hz` (off by default), census SGM ([`vision::sgm`]) on the
//!   grey pair: a [`DepthSummary`](crate::msg::DepthSummary) on `depth` with a point cloud on a pixel grid,
//!   and (when `cloud_stride > 0`) the same points with the left image's colours as a
//!   `foxglove.PointCloud` on `cloud` ([`PointCloud`](crate::msg::PointCloud), left
//!   rectified optical frame, `frame_id` = the left camera), for Foxglove's 3-D panel.
//! - Every `1 / log_images_hz` (off by default), the images (`image_left`, `image_right`,
//!   `image_wide`: `foxglove.RawImage`) and their calibrations (`calibration_*`:
//!   `foxglove.CameraCalibration`) for the MCAP log, and the ball of that capture drawn
//!   on the left and right images (`annotations_left`, `annotations_right`:
//!   `foxglove.ImageAnnotations`, [`ImageAnnotations`]): its
//!   image circle, the projection of the sphere centre and a text with its distance, or
//!   only a text with the reason when no ball was found; every annotation carries the
//!   image's time stamp, so Foxglove's image panel draws it on that image.
//!
//! All buffers (frames, rectified images, detector, SGM workspace, message bodies) are
//! sized in `new`/`start`; `tick` allocates nothing. The summary reports the frames
//! processed, the detection rate, the per-frame wall time of rendering and processing
//! and, with `truth_sphere`, the 3-D error against the scene's sphere (or free object)
//! of that name, at its pose of the capture.

use std::time::Instant;

use super::{Schedule, Stats};

use camera::{GrayImage, Image, RgbImage, StereoCalibration};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::Deserialize;
use sim::render::{Frame, Renderer};
use sim::{Scene, Simulator};
use vision::ball::{BallDetector, BallParams, Detection, NotFound};
use vision::color::HsvRange;
use vision::depth::StereoGeometry;
use vision::rectify::RectifyMap;
use vision::sgm::{Paths, Sgm, SgmParams};

use super::cfg_err;
use crate::component::{Component, ComponentSpec, Io};
use crate::error::{Result, RuntimeError};
use crate::msg::{
    CameraCalibration, CameraImage, FoxgloveColor, FoxglovePoint2, FoxgloveTime, ImageAnnotations,
    MAX_CLOUD_POINTS, PackedElementField, PointsAnnotation, TextAnnotation, numeric_type,
    points_type,
};
use crate::topic::{Slot, Topic};

/// Configuration of the ball detector.
#[derive(Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields, default)]
pub struct BallConfig {
    /// Colour preset of [`HsvRange::preset`] (`pink`, `red`, `orange`, `yellow`, `green`,
    /// `blue`).
    pub color: String,
    /// Smallest blob (pixels).
    pub min_area: usize,
    /// Largest disparity (px) accepted for a match.
    pub max_disparity: f64,
    /// The ball's known radius (m): when set, a pair where only one image shows the ball
    /// (the other camera's view blocked, e.g. by the reaching arm) is located from that
    /// image and the radius ([`vision::ball::single_view`]) and published as found with
    /// `single_view = true`. None (default): such pairs are not found.
    pub single_view_radius: Option<f64>,
}

impl Default for BallConfig {
    fn default() -> Self {
        Self {
            color: "pink".into(),
            min_area: BallParams::default().min_area,
            max_disparity: BallParams::default().max_disparity,
            single_view_radius: None,
        }
    }
}

/// Configuration of [`Llvs`].
#[derive(Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields, default)]
pub struct LlvsConfig {
    /// Component name.
    pub name: String,
    /// Scene file (as the `sim-robot`'s: relative to the scenario file in a scenario):
    /// the cameras and what they see.
    pub scene: String,
    /// Noise seed of the rendered images (default: the scene's sensor seed).
    pub seed: Option<u64>,
    /// Capture rate (Hz of the node clock).
    pub rate_hz: f64,
    /// Tick rate (Hz): how often the component checks whether a capture is due. Keep it a
    /// divisor-friendly rate of the robot's (1 kHz) so the in-process base step stays 1 ms.
    pub tick_hz: f64,
    /// Left camera (a scene `[[camera]]` name).
    pub left: String,
    /// Right camera.
    pub right: String,
    /// Wide-angle camera, rendered for the logs only (none by default).
    pub wide: Option<String>,
    /// Scale of the rendered images, in `(0, 1]` (0.25: a 640 x 480 camera gives 160 x
    /// 120), intrinsics scaled with it.
    pub image_scale: f64,
    /// Ball detector.
    pub ball: BallConfig,
    /// Disparity rate (Hz); none = no disparity.
    pub disparity_rate_hz: Option<f64>,
    /// SGM disparity levels.
    pub max_disparity: usize,
    /// SGM with 8 paths instead of 4.
    pub eight_paths: bool,
    /// Point cloud grid step (px); 0 = no cloud in the depth summary.
    pub cloud_stride: usize,
    /// Points farther than this are left out of the cloud (m).
    pub cloud_max_depth: f64,
    /// Rate of the images logged on `image_*` / `calibration_*` (Hz); none = no images.
    pub log_images_hz: Option<f64>,
    /// Name of the scene's `[[sphere]]` or free `[[object]]` that is the ball, for the
    /// 3-D error in the summary (evaluation only: the detector never reads it).
    pub truth_sphere: Option<String>,
    /// Delay (s of the node clock) between a capture and the publication of its ball
    /// message: the detection's computation time, modelled on the simulated clock so
    /// in-process runs stay deterministic (0: published at the capture's tick). Below the
    /// capture period.
    pub publish_delay_s: f64,
}

impl Default for LlvsConfig {
    fn default() -> Self {
        Self {
            name: "llvs".into(),
            scene: "scenes/furnished_room.toml".into(),
            seed: None,
            rate_hz: 30.0,
            tick_hz: 1000.0,
            left: "left".into(),
            right: "right".into(),
            wide: None,
            image_scale: 1.0,
            ball: BallConfig::default(),
            disparity_rate_hz: None,
            max_disparity: 64,
            eight_paths: false,
            cloud_stride: 8,
            cloud_max_depth: 10.0,
            log_images_hz: None,
            truth_sphere: None,
            publish_delay_s: 0.0,
        }
    }
}

/// Where the ball truly is (evaluation only).
#[derive(Clone, Copy, Debug)]
enum Truth {
    /// A static `[[sphere]]`'s centre.
    Fixed(Vector3<f64>),
    /// A free `[[object]]` (index in the scene's objects), at its pose of the capture.
    Object(usize),
}

/// A period in ns from a rate, with a clear error for 0, negative or non-finite rates.
fn rate_period(what: &str, key: &str, rate: f64) -> Result<u64> {
    if !(rate.is_finite() && rate > 0.0 && rate <= 1000.0) {
        return Err(cfg_err(
            what,
            format!("{key} = {rate} must be a rate in (0, 1000] Hz"),
        ));
    }
    Ok((1e9 / rate).round() as u64)
}

fn reason_of(n: NotFound) -> &'static str {
    match n {
        NotFound::NoBlob => "no_blob",
        NotFound::OnlyLeft => "only_left",
        NotFound::OnlyRight => "only_right",
        NotFound::NoStereoMatch => "no_stereo_match",
        NotFound::OutsideImage => "outside_image",
    }
}

/// Rectification of one camera when it is needed.
struct Rectifier {
    map: RectifyMap,
    out: RgbImage,
}

/// SGM and its buffers.
struct Disparity {
    schedule: Schedule,
    sgm: Sgm,
    gray_l: GrayImage,
    gray_r: GrayImage,
    disp: Image<f32>,
    depths: Vec<f32>,
    stats_ms: Stats,
}

/// See the module documentation.
pub struct Llvs {
    cfg: LlvsConfig,
    capture: Schedule,
    log: Option<Schedule>,
    tick_period_ns: u64,
    sim: Simulator,
    renderer: Renderer,
    cams: [usize; 2],
    wide: Option<usize>,
    frames: Vec<Frame>,
    rectify: [Option<Rectifier>; 2],
    calib: StereoCalibration,
    wide_calib: Option<camera::CameraInfo>,
    geom: StereoGeometry,
    detector: BallDetector,
    disparity: Option<Disparity>,
    truth: Option<Truth>,
    nq: usize,
    /// The ball of the latest capture, `Err(reason)` when none was found.
    last_ball: std::result::Result<vision::ball::Ball, &'static str>,
    // counters and statistics
    frames_processed: u64,
    found: u64,
    not_found: [u64; 7],
    last_capture_ns: Option<u64>,
    error_m: Stats,
    render_ms: Stats,
    process_ms: Stats,
    images_logged: u64,
    /// Node time at which the ball message of the latest capture is due (a delay).
    ball_due_ns: Option<u64>,
    single_views: u64,
}

impl std::fmt::Debug for Llvs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Llvs")
            .field("name", &self.cfg.name)
            .field("scene", &self.cfg.scene)
            .field("frames_processed", &self.frames_processed)
            .finish()
    }
}

const REASONS: [&str; 7] = [
    "no_blob",
    "only_left",
    "only_right",
    "no_stereo_match",
    "outside_image",
    "no_robot_state",
    "bad_robot_state",
];

fn scale_camera(c: &mut sim::scene::CameraSpec, s: f64) {
    if s == 1.0 {
        return;
    }
    // Pixel centres at integer coordinates: u' + 1/2 = s (u + 1/2).
    c.width = ((f64::from(c.width) * s).round() as u32).max(1);
    c.height = ((f64::from(c.height) * s).round() as u32).max(1);
    c.fx *= s;
    c.fy *= s;
    c.cx = (c.cx + 0.5) * s - 0.5;
    c.cy = (c.cy + 0.5) * s - 0.5;
}

fn row_major<const R: usize, const C: usize, const N: usize>(
    m: &nalgebra::SMatrix<f64, R, C>,
) -> [f64; N] {
    let mut out = [0.0; N];
    for r in 0..R {
        for c in 0..C {
            out[r * C + c] = m[(r, c)];
        }
    }
    out
}

fn fill_calibration(out: &mut CameraCalibration, info: &camera::CameraInfo, frame_id: &str) {
    out.frame_id.clear();
    out.frame_id.push_str(frame_id);
    out.width = info.width as u32;
    out.height = info.height as u32;
    out.distortion_model.clear();
    out.distortion_model.push_str(&info.distortion_model);
    out.d.clone_from(&info.d);
    out.k = row_major::<3, 3, 9>(&info.k);
    out.r = row_major::<3, 3, 9>(&info.r);
    out.p = row_major::<3, 4, 12>(&info.p);
}

fn prepare_image(out: &mut CameraImage, frame_id: &str, img: &RgbImage) {
    out.frame_id.clear();
    out.frame_id.push_str(frame_id);
    out.width = img.width() as u32;
    out.height = img.height() as u32;
    out.encoding.clear();
    out.encoding.push_str("rgb8");
    out.step = 3 * img.width() as u32;
    out.data.clear();
    out.data.reserve_exact(3 * img.data().len());
}

/// Bytes per point of the Foxglove cloud: `x, y, z` (float32) and `red, green, blue,
/// alpha` (uint8).
const CLOUD_POINT_BYTES: u32 = 16;

fn prepare_cloud(out: &mut crate::msg::PointCloud, frame_id: &str, points: usize) {
    out.frame_id.clear();
    out.frame_id.push_str(frame_id);
    out.point_stride = CLOUD_POINT_BYTES;
    out.fields.clear();
    for (name, offset, kind) in [
        ("x", 0, numeric_type::FLOAT32),
        ("y", 4, numeric_type::FLOAT32),
        ("z", 8, numeric_type::FLOAT32),
        ("red", 12, numeric_type::UINT8),
        ("green", 13, numeric_type::UINT8),
        ("blue", 14, numeric_type::UINT8),
        ("alpha", 15, numeric_type::UINT8),
    ] {
        out.fields.push(PackedElementField {
            name: name.into(),
            offset,
            kind,
        });
    }
    out.data.clear();
    out.data.reserve_exact(points * CLOUD_POINT_BYTES as usize);
}

/// Colour of the ball's annotations (magenta outline, yellow centre, white text).
const BALL_OUTLINE: FoxgloveColor = FoxgloveColor::new(1.0, 0.0, 1.0, 1.0);
const BALL_CENTRE: FoxgloveColor = FoxgloveColor::new(1.0, 1.0, 0.0, 1.0);
const TEXT: FoxgloveColor = FoxgloveColor::new(1.0, 1.0, 1.0, 1.0);
const TEXT_BACKGROUND: FoxgloveColor = FoxgloveColor::new(0.0, 0.0, 0.0, 0.6);

/// One points annotation (the sphere centre) and one text, with room for their contents,
/// so that [`fill_annotations`] never allocates.
fn prepare_annotations(out: &mut ImageAnnotations) {
    out.circles.clear();
    out.circles.reserve_exact(1);
    out.points.clear();
    out.points.push(PointsAnnotation {
        kind: points_type::POINTS,
        points: Vec::with_capacity(1),
        outline_color: BALL_CENTRE,
        thickness: 5.0,
        ..PointsAnnotation::default()
    });
    out.texts.clear();
    out.texts.push(TextAnnotation {
        text: String::with_capacity(64),
        font_size: 14.0,
        text_color: TEXT,
        background_color: TEXT_BACKGROUND,
        ..TextAnnotation::default()
    });
}

/// The ball of one image (its circle and the sphere centre's depth `z`, m) drawn as
/// Foxglove annotations stamped `t`; `Err(reason)`: only a text saying why not.
fn fill_annotations(
    out: &mut ImageAnnotations,
    t: FoxgloveTime,
    ball: std::result::Result<(vision::ball::ImageCircle, f64), &'static str>,
) {
    use std::fmt::Write;
    if out.points.len() != 1 || out.texts.len() != 1 {
        prepare_annotations(out);
    }
    out.circles.clear();
    let points = &mut out.points[0];
    points.timestamp = t;
    points.points.clear();
    let text = &mut out.texts[0];
    text.timestamp = t;
    text.text.clear();
    match ball {
        Ok((c, z)) => {
            out.circles.push(crate::msg::CircleAnnotation {
                timestamp: t,
                position: FoxglovePoint2::from_pixel(c.centre[0], c.centre[1]),
                diameter: 2.0 * c.radius,
                thickness: 2.0,
                fill_color: FoxgloveColor::default(),
                outline_color: BALL_OUTLINE,
            });
            points.points.push(FoxglovePoint2::from_pixel(
                c.sphere_centre[0],
                c.sphere_centre[1],
            ));
            text.position =
                FoxglovePoint2::from_pixel(c.centre[0] + c.radius + 4.0, c.centre[1] - c.radius);
            let _ = write!(text.text, "ball z = {z:.3} m");
        }
        Err(reason) => {
            text.position = FoxglovePoint2::from_pixel(4.0, 18.0);
            let _ = write!(text.text, "no ball: {reason}");
        }
    }
}

fn copy_image(out: &mut Slot<CameraImage>, img: &RgbImage, capture_ns: u64) {
    let m = out.msg_mut();
    m.timestamp = FoxgloveTime::from_ns(capture_ns);
    m.data.clear();
    m.data.extend(img.data().iter().flatten());
    out.send();
}

fn gray_into(src: &RgbImage, dst: &mut GrayImage) {
    for (d, &p) in dst.data_mut().iter_mut().zip(src.data()) {
        *d = camera::image::rgb_to_luma(p);
    }
}

impl Llvs {
    /// The renderer (cameras, poses of the last capture).
    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }

    /// The rectified stereo calibration of the pair.
    pub fn calibration(&self) -> &StereoCalibration {
        &self.calib
    }

    fn rectified(&self, k: usize) -> &RgbImage {
        match &self.rectify[k] {
            Some(r) => &r.out,
            None => &self.frames[k].rgb,
        }
    }

    fn publish_not_found(&mut self, io: &mut Io, capture_ns: u64, reason: &'static str) {
        self.last_ball = Err(reason);
        if let Some(i) = REASONS.iter().position(|r| *r == reason) {
            self.not_found[i] += 1;
        }
        let m = io.outbox.ball.msg_mut();
        m.capture_ns = capture_ns;
        m.found = false;
        m.reason.clear();
        m.reason.push_str(reason);
        m.position = [0.0; 3];
        m.covariance = [0.0; 9];
        m.position_world = [0.0; 3];
        m.pixel = [0.0; 2];
        m.radius_px = 0.0;
        m.disparity = 0.0;
        m.single_view = false;
        self.emit_ball(io, capture_ns);
    }

    /// Publishes the ball message now, or once the configured delay after the capture.
    fn emit_ball(&mut self, io: &mut Io, capture_ns: u64) {
        if self.cfg.publish_delay_s > 0.0 {
            self.ball_due_ns = Some(capture_ns + (self.cfg.publish_delay_s * 1e9).round() as u64);
        } else {
            io.outbox.ball.send();
        }
    }

    /// The single-view fallback: the ball of known `radius` from one image, a whole blob
    /// preferred, the left image first. Returns whether it was published.
    fn publish_single_view(
        &mut self,
        io: &mut Io,
        capture_ns: u64,
        radius: f64,
        pose: &model::Se3,
    ) -> bool {
        let (l, r) = self.detector.candidates();
        let pick = [(l.first(), false), (r.first(), true)]
            .into_iter()
            .filter_map(|(c, right)| c.map(|c| (*c, right)))
            .min_by_key(|(c, right)| (c.partial, *right));
        let Some((c, right)) = pick else {
            return false;
        };
        let Some((p, cov)) = vision::ball::single_view(&self.geom, &c, right, radius) else {
            return false;
        };
        if !(p[2] > 0.0 && p.iter().all(|x| x.is_finite())) {
            return false;
        }
        self.single_views += 1;
        let pv = Vector3::from(p);
        let pw = pose.act_point(&pv);
        if let Some(truth) = self.truth_position() {
            self.error_m.add((pv - pose.act_inv_point(&truth)).norm());
        }
        let g = &self.geom;
        let m = io.outbox.ball.msg_mut();
        m.capture_ns = capture_ns;
        m.found = true;
        m.reason.clear();
        m.position = p;
        m.covariance = row_major::<3, 3, 9>(&cov);
        m.position_world = [pw.x, pw.y, pw.z];
        // Where the centre projects in the left image (the track is the left image's).
        m.pixel = [g.fx * p[0] / p[2] + g.cx, g.fy * p[1] / p[2] + g.cy];
        m.radius_px = c.radius;
        m.disparity = 0.0;
        m.single_view = true;
        self.emit_ball(io, capture_ns);
        true
    }

    fn truth_position(&self) -> Option<Vector3<f64>> {
        self.truth.map(|t| match t {
            Truth::Fixed(p) => p,
            Truth::Object(i) => self.sim.objects[i].position,
        })
    }

    fn depth_summary(&mut self, io: &mut Io, capture_ns: u64) -> Result<()> {
        let Some(d) = self.disparity.as_mut() else {
            return Ok(());
        };
        let t0 = Instant::now();
        let left = match &self.rectify[0] {
            Some(r) => &r.out,
            None => &self.frames[0].rgb,
        };
        let right = match &self.rectify[1] {
            Some(r) => &r.out,
            None => &self.frames[1].rgb,
        };
        gray_into(left, &mut d.gray_l);
        gray_into(right, &mut d.gray_r);
        d.sgm
            .compute(&d.gray_l, &d.gray_r, &mut d.disp)
            .map_err(|e| RuntimeError::Component {
                component: self.cfg.name.clone(),
                reason: e.to_string(),
            })?;
        let geom = &self.geom;
        let (w, h) = d.disp.dims();
        d.depths.clear();
        let m = io.outbox.depth.msg_mut();
        m.cloud.clear();
        let fox = io.outbox.cloud.msg_mut();
        fox.timestamp = FoxgloveTime::from_ns(capture_ns);
        fox.data.clear();
        let stride = self.cfg.cloud_stride;
        let colours = left.data();
        for (i, &disp) in d.disp.data().iter().enumerate() {
            let (u, v) = (i % w, i / w);
            if let Some(p) = geom.point(u as f64, v as f64, f64::from(disp)) {
                d.depths.push(p[2] as f32);
                if stride > 0
                    && u % stride == 0
                    && v % stride == 0
                    && p[2] <= self.cfg.cloud_max_depth
                    && m.cloud.len() < MAX_CLOUD_POINTS
                {
                    let xyz = [p[0] as f32, p[1] as f32, p[2] as f32];
                    m.cloud.push(xyz);
                    for c in xyz {
                        fox.data.extend_from_slice(&c.to_le_bytes());
                    }
                    fox.data.extend_from_slice(&colours[i]);
                    fox.data.push(255);
                }
            }
        }
        m.capture_ns = capture_ns;
        m.width = w as u32;
        m.height = h as u32;
        m.valid_fraction = d.depths.len() as f64 / (w * h).max(1) as f64;
        if d.depths.is_empty() {
            m.depth_min = 0.0;
            m.depth_median = 0.0;
            m.depth_max = 0.0;
        } else {
            let n = d.depths.len();
            let (lo, mid, hi) = d.depths.select_nth_unstable_by(n / 2, f32::total_cmp);
            m.depth_median = f64::from(*mid);
            m.depth_min = f64::from(lo.iter().copied().fold(*mid, f32::min));
            m.depth_max = f64::from(hi.iter().copied().fold(*mid, f32::max));
        }
        io.outbox.depth.send();
        if stride > 0 {
            io.outbox.cloud.send();
        }
        d.stats_ms.add(t0.elapsed().as_secs_f64() * 1e3);
        Ok(())
    }

    fn log_images(&mut self, io: &mut Io, capture_ns: u64) {
        let t = FoxgloveTime::from_ns(capture_ns);
        copy_image(&mut io.outbox.image_left, self.rectified(0), capture_ns);
        copy_image(&mut io.outbox.image_right, self.rectified(1), capture_ns);
        io.outbox.calibration_left.msg_mut().timestamp = t;
        io.outbox.calibration_left.send();
        io.outbox.calibration_right.msg_mut().timestamp = t;
        io.outbox.calibration_right.send();
        if self.wide.is_some() {
            copy_image(&mut io.outbox.image_wide, &self.frames[2].rgb, capture_ns);
            io.outbox.calibration_wide.msg_mut().timestamp = t;
            io.outbox.calibration_wide.send();
        }
        let ball = self.last_ball.map(|b| (b.left, b.right, b.position[2]));
        for (k, slot) in [
            &mut io.outbox.annotations_left,
            &mut io.outbox.annotations_right,
        ]
        .into_iter()
        .enumerate()
        {
            let seen = ball.map(|(l, r, z)| (if k == 0 { l } else { r }, z));
            fill_annotations(slot.msg_mut(), t, seen);
            slot.send();
        }
        self.images_logged += 1;
    }

    fn process(&mut self, io: &mut Io) -> Result<()> {
        let (capture_ns, nq) = match io.inbox.state.latest() {
            Some(s) => (s.header.stamp_ns, s.q.len()),
            None => {
                self.publish_not_found(io, io.now_ns, "no_robot_state");
                return Ok(());
            }
        };
        if nq != self.nq {
            self.publish_not_found(io, capture_ns, "bad_robot_state");
            return Ok(());
        }
        let t0 = Instant::now();
        if let Some(robot) = self.sim.robot.as_mut() {
            robot
                .q
                .as_mut_slice()
                .copy_from_slice(&io.inbox.state.msg().q);
        }
        let objects = &io.inbox.state.msg().objects;
        if objects.len() == self.sim.objects.len() {
            for (b, o) in self.sim.objects.iter_mut().zip(objects) {
                b.position = Vector3::new(o[0], o[1], o[2]);
                b.orientation =
                    UnitQuaternion::from_quaternion(Quaternion::new(o[3], o[4], o[5], o[6]));
            }
        }
        self.sim.time = capture_ns as f64 * 1e-9;
        // One state for every camera: the pair is synchronised.
        self.renderer.pose(&self.sim);
        let time = self.sim.time;
        for (slot, &cam) in self.cams.iter().enumerate() {
            self.renderer
                .render_camera(cam, time, &mut self.frames[slot]);
        }
        if let Some(w) = self.wide {
            self.renderer.render_camera(w, time, &mut self.frames[2]);
        }
        let t1 = Instant::now();
        for (k, r) in self.rectify.iter_mut().enumerate() {
            if let Some(r) = r {
                r.map
                    .apply_rgb(&self.frames[k].rgb, [0; 3], &mut r.out)
                    .map_err(|e| RuntimeError::Component {
                        component: self.cfg.name.clone(),
                        reason: e.to_string(),
                    })?;
            }
        }
        let left = match &self.rectify[0] {
            Some(r) => &r.out,
            None => &self.frames[0].rgb,
        };
        let right = match &self.rectify[1] {
            Some(r) => &r.out,
            None => &self.frames[1].rgb,
        };
        let det =
            self.detector
                .detect(left, right, &self.geom)
                .map_err(|e| RuntimeError::Component {
                    component: self.cfg.name.clone(),
                    reason: e.to_string(),
                })?;
        self.frames_processed += 1;
        self.last_capture_ns = Some(capture_ns);
        let pose = self.renderer.cameras[self.cams[0]].pose;
        match det {
            Detection::Found(b) => {
                self.found += 1;
                self.last_ball = Ok(b);
                let p = Vector3::from(b.position);
                let pw = pose.act_point(&p);
                if let Some(truth) = self.truth_position() {
                    let t_cam = pose.act_inv_point(&truth);
                    self.error_m.add((p - t_cam).norm());
                }
                let m = io.outbox.ball.msg_mut();
                m.capture_ns = capture_ns;
                m.found = true;
                m.reason.clear();
                m.position = b.position;
                m.covariance = row_major::<3, 3, 9>(&b.covariance);
                m.position_world = [pw.x, pw.y, pw.z];
                m.pixel = b.left.sphere_centre;
                m.radius_px = b.left.radius;
                m.disparity = b.disparity;
                m.single_view = false;
                self.emit_ball(io, capture_ns);
            }
            Detection::NotFound(n) => {
                let one_view = matches!(
                    n,
                    NotFound::OnlyLeft | NotFound::OnlyRight | NotFound::NoStereoMatch
                );
                let fixed = match self.cfg.ball.single_view_radius {
                    Some(radius) if one_view => {
                        self.publish_single_view(io, capture_ns, radius, &pose)
                    }
                    _ => false,
                };
                if fixed {
                    self.last_ball = Err(reason_of(n));
                } else {
                    self.publish_not_found(io, capture_ns, reason_of(n));
                }
            }
        }
        let now = io.now_ns;
        if self.disparity.as_mut().is_some_and(|d| d.schedule.due(now)) {
            self.depth_summary(io, capture_ns)?;
        }
        if self.log.as_mut().is_some_and(|l| l.due(now)) {
            self.log_images(io, capture_ns);
        }
        let t2 = Instant::now();
        self.render_ms.add((t1 - t0).as_secs_f64() * 1e3);
        self.process_ms.add((t2 - t1).as_secs_f64() * 1e3);
        Ok(())
    }
}

impl Component for Llvs {
    type Config = LlvsConfig;

    fn new(cfg: LlvsConfig) -> Result<Self> {
        let name = cfg.name.clone();
        rate_period(&name, "rate_hz", cfg.rate_hz)?;
        let tick_period_ns = super::period_ns(&name, cfg.tick_hz)?;
        if cfg.rate_hz > cfg.tick_hz {
            return Err(cfg_err(
                &name,
                format!(
                    "rate_hz {} is above tick_hz {}: captures would be dropped",
                    cfg.rate_hz, cfg.tick_hz
                ),
            ));
        }
        if let Some(r) = cfg.disparity_rate_hz {
            rate_period(&name, "disparity_rate_hz", r)?;
        }
        if !(cfg.publish_delay_s.is_finite()
            && cfg.publish_delay_s >= 0.0
            && cfg.publish_delay_s < 1.0 / cfg.rate_hz)
        {
            return Err(cfg_err(
                &name,
                format!(
                    "publish_delay_s = {} must be in [0, 1 / rate_hz) s",
                    cfg.publish_delay_s
                ),
            ));
        }
        if let Some(r) = cfg.ball.single_view_radius
            && !(r.is_finite() && r > 0.0)
        {
            return Err(cfg_err(
                &name,
                format!("ball.single_view_radius = {r} must be > 0 m"),
            ));
        }
        if let Some(r) = cfg.log_images_hz {
            rate_period(&name, "log_images_hz", r)?;
        }
        if !(cfg.image_scale.is_finite() && cfg.image_scale > 0.0 && cfg.image_scale <= 1.0) {
            return Err(cfg_err(
                &name,
                format!("image_scale = {} must be in (0, 1]", cfg.image_scale),
            ));
        }
        if !(cfg.cloud_max_depth.is_finite() && cfg.cloud_max_depth > 0.0) {
            return Err(cfg_err(
                &name,
                format!("cloud_max_depth = {} must be > 0 m", cfg.cloud_max_depth),
            ));
        }
        let mut scene = Scene::from_file(&cfg.scene)
            .map_err(|e| cfg_err(format!("{name} scene {}", cfg.scene), e))?;
        let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
        let find = |key: &str, cam: &str| -> Result<usize> {
            names.iter().position(|n| n == cam).ok_or_else(|| {
                cfg_err(
                    &name,
                    format!(
                        "{key} = {cam:?}: scene {} has no such [[camera]] (it has: {})",
                        cfg.scene,
                        if names.is_empty() {
                            "none".to_string()
                        } else {
                            names.join(", ")
                        }
                    ),
                )
            })
        };
        let li = find("left", &cfg.left)?;
        let ri = find("right", &cfg.right)?;
        if li == ri {
            return Err(cfg_err(&name, "left and right name the same camera"));
        }
        let wi = cfg.wide.as_deref().map(|w| find("wide", w)).transpose()?;
        for c in &mut scene.cameras {
            scale_camera(c, cfg.image_scale);
        }
        let truth = match &cfg.truth_sphere {
            None => None,
            Some(s) => Some(
                scene
                    .spheres
                    .iter()
                    .find(|x| &x.name == s)
                    .map(|x| Truth::Fixed(Vector3::from(x.position)))
                    .or_else(|| {
                        scene
                            .objects
                            .iter()
                            .position(|o| &o.name == s)
                            .map(Truth::Object)
                    })
                    .ok_or_else(|| {
                        cfg_err(
                            &name,
                            format!(
                                "truth_sphere = {s:?}: no [[sphere]] or [[object]] of that name"
                            ),
                        )
                    })?,
            ),
        };
        let seed = cfg.seed.unwrap_or(scene.sensors.seed);
        let sim = Simulator::new(&scene, seed).map_err(|e| cfg_err(&cfg.scene, e))?;
        let nq =
            sim.robot.as_ref().map(|r| r.q.len()).ok_or_else(|| {
                cfg_err(&cfg.scene, "the scene has no robot to carry the cameras")
            })?;
        let renderer = Renderer::with_seed(&scene, &sim, seed, &mut |p: &std::path::Path| {
            std::fs::read(p).map_err(|e| format!("{}: {e}", p.display()))
        })
        .map_err(|e| cfg_err(format!("{name} renderer"), e))?;
        let calib = renderer.stereo_calibration(li, ri).ok_or_else(|| {
            let e = renderer.stereo_extrinsics(li, ri);
            cfg_err(
                &name,
                format!(
                    "cameras {:?} and {:?} are not a parallel stereo pair (right camera at \
                     {:?} m in the left optical frame); the LLVS needs one",
                    cfg.left,
                    cfg.right,
                    e.translation.as_slice()
                ),
            )
        })?;
        let geom = StereoGeometry::from_calibration(&calib);
        let mut frames = vec![renderer.new_frame(li), renderer.new_frame(ri)];
        if let Some(w) = wi {
            frames.push(renderer.new_frame(w));
        }
        let (w, h) = frames[0].rgb.dims();
        let rectifier = |info: &camera::CameraInfo| -> Result<Option<Rectifier>> {
            if info.d.iter().all(|&x| x == 0.0) {
                return Ok(None);
            }
            let map = RectifyMap::new(info).map_err(|e| cfg_err(&name, e))?;
            Ok(Some(Rectifier {
                map,
                out: RgbImage::new(info.width, info.height, [0; 3]),
            }))
        };
        let rectify = [rectifier(&calib.left)?, rectifier(&calib.right)?];
        let color = HsvRange::preset(&cfg.ball.color)
            .map_err(|e| cfg_err(format!("{name} ball.color"), e))?;
        if !(cfg.ball.max_disparity.is_finite() && cfg.ball.max_disparity > 0.0) {
            return Err(cfg_err(
                &name,
                format!(
                    "ball.max_disparity = {} must be > 0",
                    cfg.ball.max_disparity
                ),
            ));
        }
        let params = BallParams {
            color,
            min_area: cfg.ball.min_area.max(1),
            max_disparity: cfg.ball.max_disparity,
            ..BallParams::default()
        };
        let detector = BallDetector::new(params, w, h);
        let disparity = match cfg.disparity_rate_hz {
            None => None,
            Some(rate) => {
                let params = SgmParams {
                    num_disparities: cfg.max_disparity,
                    paths: if cfg.eight_paths {
                        Paths::Eight
                    } else {
                        Paths::Four
                    },
                    ..SgmParams::default()
                };
                let sgm = Sgm::new(params, w, h)
                    .map_err(|e| cfg_err(format!("{name} max_disparity"), e))?;
                Some(Disparity {
                    schedule: Schedule::new(rate),
                    sgm,
                    gray_l: GrayImage::new(w, h, 0),
                    gray_r: GrayImage::new(w, h, 0),
                    disp: Image::new(w, h, f32::INFINITY),
                    depths: Vec::with_capacity(w * h),
                    stats_ms: Stats::default(),
                })
            }
        };
        let wide_calib = wi.map(|k| {
            let c = &renderer.cameras[k];
            c.view.camera_info(&c.name)
        });
        Ok(Self {
            capture: Schedule::new(cfg.rate_hz),
            log: cfg.log_images_hz.map(Schedule::new),
            tick_period_ns,
            sim,
            renderer,
            cams: [li, ri],
            wide: wi,
            frames,
            rectify,
            calib,
            wide_calib,
            geom,
            detector,
            disparity,
            truth,
            nq,
            last_ball: Err("no_capture"),
            frames_processed: 0,
            found: 0,
            not_found: [0; 7],
            last_capture_ns: None,
            error_m: Stats::default(),
            render_ms: Stats::default(),
            process_ms: Stats::default(),
            images_logged: 0,
            ball_due_ns: None,
            single_views: 0,
            cfg,
        })
    }

    fn spec(&self) -> ComponentSpec {
        let mut publishes = vec![Topic::Ball];
        if self.disparity.is_some() {
            publishes.push(Topic::Depth);
        }
        if self.log.is_some() {
            publishes.extend([
                Topic::ImageLeft,
                Topic::ImageRight,
                Topic::CalibrationLeft,
                Topic::CalibrationRight,
            ]);
            if self.wide.is_some() {
                publishes.extend([Topic::ImageWide, Topic::CalibrationWide]);
            }
            publishes.extend([Topic::AnnotationsLeft, Topic::AnnotationsRight]);
        }
        if self.disparity.is_some() && self.cfg.cloud_stride > 0 {
            publishes.push(Topic::Cloud);
        }
        ComponentSpec {
            name: self.cfg.name.clone(),
            period_ns: self.tick_period_ns,
            subscribes: vec![Topic::State],
            publishes,
        }
    }

    fn start(&mut self, io: &mut Io) -> Result<()> {
        // Preallocate the message bodies: the names, the image buffers and the cloud.
        let left = self.cfg.left.clone();
        io.outbox.ball.msg_mut().camera.clone_from(&left);
        io.outbox.ball.msg_mut().reason.reserve(32);
        if let Some(d) = &self.disparity {
            let m = io.outbox.depth.msg_mut();
            m.camera.clone_from(&left);
            let (w, h) = d.disp.dims();
            let s = self.cfg.cloud_stride;
            if s > 0 {
                let n = (w.div_ceil(s) * h.div_ceil(s)).min(MAX_CLOUD_POINTS);
                m.cloud.reserve_exact(n);
                prepare_cloud(io.outbox.cloud.msg_mut(), &left, n);
            }
        }
        if self.log.is_some() {
            let (l, r) = (self.cfg.left.clone(), self.cfg.right.clone());
            prepare_image(io.outbox.image_left.msg_mut(), &l, &self.frames[0].rgb);
            prepare_image(io.outbox.image_right.msg_mut(), &r, &self.frames[1].rgb);
            fill_calibration(io.outbox.calibration_left.msg_mut(), &self.calib.left, &l);
            fill_calibration(io.outbox.calibration_right.msg_mut(), &self.calib.right, &r);
            if let (Some(wname), Some(info)) = (self.cfg.wide.clone(), self.wide_calib.as_ref()) {
                prepare_image(io.outbox.image_wide.msg_mut(), &wname, &self.frames[2].rgb);
                fill_calibration(io.outbox.calibration_wide.msg_mut(), info, &wname);
            }
            prepare_annotations(io.outbox.annotations_left.msg_mut());
            prepare_annotations(io.outbox.annotations_right.msg_mut());
        }
        Ok(())
    }

    fn tick(&mut self, io: &mut Io) -> Result<()> {
        if self.ball_due_ns.is_some_and(|t| io.now_ns >= t) {
            self.ball_due_ns = None;
            io.outbox.ball.send();
        }
        if !self.capture.due(io.now_ns) {
            return Ok(());
        }
        self.process(io)
    }

    fn stop(&mut self, _io: &mut Io) -> Result<()> {
        Ok(())
    }

    fn summary(&self) -> serde_json::Value {
        let not_found = super::reason_counts(&REASONS, &self.not_found);
        let (w, h) = self.frames[0].rgb.dims();
        serde_json::json!({
            "frames_processed": self.frames_processed,
            "balls_found": self.found,
            "single_views": self.single_views,
            "detection_rate": self.found as f64 / self.frames_processed.max(1) as f64,
            "not_found": not_found,
            "image_size": [w, h],
            "last_capture_ns": self.last_capture_ns,
            "ball_error_m": self.truth.map(|_| self.error_m.json()),
            "render_ms": self.render_ms.json(),
            "process_ms": self.process_ms.json(),
            "disparity_ms": self.disparity.as_ref().map(|d| d.stats_ms.json()),
            "images_logged": self.images_logged,
        })
    }
}
