//! Rendering the scene's cameras: RGB, metric depth and object ids.
//!
//! # The renderer, and why
//! A z-buffer rasteriser over triangles, written here ([`raster`]). Ray casting was
//! measured first: parry3d's ray casts give about 3 M rays/s on this machine's two
//! threads, i.e. 10 frames/s at 640 x 480 for one camera, far from a 30 Hz stereo pair
//! with a wide-angle camera beside it. A rasteriser touches each visible triangle once
//! per band instead of testing every ray against a bounding-volume hierarchy, and its
//! cost is dominated by the shading of the visible pixels (deferred: one texture lookup
//! per pixel whatever the overdraw). Measured with `cargo bench -p walkvision-sim --bench
//! render` on the 2-core VM (shared, loaded), furnished room (about 230 primitives plus
//! the robot): see the crate's README row; the goals are a 640 x 480 stereo pair with
//! depth in <= 15 ms on two cores and a 320 x 240 wide-angle frame in <= 3 ms.
//!
//! Ray casts stay as the test oracle: the tests compare the rendered depth with analytic
//! ray/plane and ray/box intersections at every pixel.
//!
//! # Conventions
//! - The camera frame is *optical*: z forward along the optical axis, x right, y down
//!   (the URDF camera frames are x forward, y left, z up: see
//!   [`crate::camera::body_from_optical`]).
//! - Pixel `(u, v)` has its centre at integer coordinates (`u` along a row, `v` down);
//!   pixel `(u, v)` shows the point on the ray `((u - cx) / fx, (v - cy) / fy, 1)` of the
//!   undistorted camera. Coverage is sampled at pixel centres only (no anti-aliasing), so
//!   a rendered edge is where the projected geometry is, to the 1/256 px snapping.
//! - Depth ([`DepthImage`]) is the distance along the optical axis `z` in metres (not
//!   the distance to the optical centre), `f32::INFINITY` where nothing is hit (or
//!   beyond `far`); computed per pixel from the triangle's plane in f64, so it is exact
//!   for planar surfaces up to the f32 rounding (`6e-8` relative).
//! - Object ids ([`IdImage`]): `0` = nothing, `1` = the ground, then in scene order:
//!   the `[[box]]` tables, the walls' boxes (each wall's pieces as
//!   [`Wall::boxes`](crate::scene::Wall::boxes) gives them), `[[sphere]]`,
//!   `[[cylinder]]`, the free objects `[[object]]`, then the robot's geometries in the
//!   model's order. [`Renderer::id_name`] names an id (`ground`, `box:table.top`,
//!   `wall:north.left`, `sphere:...`, `cylinder:...`, `object:ball`,
//!   `robot:RARM_LINK6`).
//!
//! # What is drawn
//! The ground as a square of half side [`GROUND_HALF_SIZE`] m (seen from above), every
//! static box (walls with their doors), sphere and cylinder, the free objects posed from
//! the simulator's state, and the robot's *visual* geometries (boxes, cylinders,
//! spheres, capsules; mesh files are not loaded; the collision geometries when the model
//! has no visual ones) posed from the forward kinematics of the robot's current
//! configuration, so the cameras see the robot's own hands. All cameras of one call to
//! [`Renderer::render`] see the same state: a stereo pair is synchronised.
//!
//! # Shading, noise, distortion
//! Lambert shading with one directional light ([`Renderer::light`], towards the light)
//! and an ambient term ([`Renderer::ambient`]): `I = a + (1 - a) max(0, n . l)`, per
//! vertex, interpolated perspective-correctly; colour = appearance colour x texture x I
//! ([`texture`]: bilinear lookups in mip-maps). Optional additive Gaussian pixel noise
//! (`noise_std` grey levels per channel, Box–Muller on a counter-based hash of the
//! seed, the simulation time and the pixel, so a frame is reproducible and independent
//! of threads). Optional `plumb_bob` distortion: the view is rendered undistorted onto a
//! larger canvas that covers the distorted image's field of view, then remapped through
//! the inverse map (each output pixel's undistorted position from
//! [`Distortion::invert`](camera::Distortion::invert)): bilinear for RGB, nearest for
//! depth and ids (so depth in a distorted image is that of a ray up to half a canvas
//! pixel away).

pub mod mesh;
pub mod raster;
pub mod texture;

use std::collections::HashMap;
use std::path::Path;

use camera::{CameraInfo, DepthImage, Distortion, IdImage, PinholeCamera, RgbImage};
use model::{Data, Se3};
use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};
use rayon::prelude::*;

use crate::camera::body_from_optical;
use crate::error::{SimError, invalid};
use crate::scene::{Appearance, CameraSpec, Scene, StaticBox};
use crate::world::Simulator;
use mesh::Mesh;
use raster::{Instance, Intrinsics, Workspace};
use texture::{Texture, mix64};

/// Half side of the ground square (m).
pub const GROUND_HALF_SIZE: f64 = 500.0;

/// One camera's images.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Colour image.
    pub rgb: RgbImage,
    /// Depth along the optical axis (m), `inf` = nothing.
    pub depth: DepthImage,
    /// Object ids (see the module docs).
    pub ids: IdImage,
}

impl Frame {
    /// A black frame of the given size.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            rgb: RgbImage::new(width, height, [0; 3]),
            depth: DepthImage::new(width, height, f32::INFINITY),
            ids: IdImage::new(width, height, 0),
        }
    }
}

/// A camera to render through: the output camera model, clipping distances, noise, and
/// the prepared canvas and remap of a distorted camera.
#[derive(Clone, Debug)]
pub struct View {
    /// The output camera (intrinsics, size, distortion).
    pub camera: PinholeCamera,
    /// Near distance (m).
    pub near: f64,
    /// Far distance (m).
    pub far: f64,
    /// Pixel noise standard deviation (8-bit levels).
    pub noise_std: f64,
    /// Noise seed.
    pub seed: u64,
    canvas: Intrinsics,
    /// Canvas position (px) of each output pixel, `NaN` where the distortion model does
    /// not invert; empty without distortion.
    remap: Vec<[f32; 2]>,
    canvas_frame: Option<Frame>,
}

impl View {
    /// Prepare a view. `key` names the camera in errors (e.g. `camera[1]`).
    ///
    /// # Errors
    /// [`SimError::InvalidValue`] for impossible intrinsics, clipping distances or a
    /// distortion that does not invert at the image border.
    pub fn new(
        camera: PinholeCamera,
        near: f64,
        far: f64,
        noise_std: f64,
        seed: u64,
        key: &str,
    ) -> Result<Self, SimError> {
        camera
            .validate()
            .map_err(|e| invalid(key.to_string(), e.to_string()))?;
        if !(near.is_finite() && near > 0.0 && far > near) {
            return Err(invalid(
                format!("{key}.near"),
                format!("need 0 < near < far, got near {near}, far {far}"),
            ));
        }
        if !(noise_std.is_finite() && noise_std >= 0.0) {
            return Err(invalid(
                format!("{key}.noise_std"),
                format!("{noise_std} must be >= 0"),
            ));
        }
        let mut view = Self {
            camera,
            near,
            far,
            noise_std,
            seed,
            canvas: Intrinsics {
                fx: camera.fx,
                fy: camera.fy,
                cx: camera.cx,
                cy: camera.cy,
                width: camera.width,
                height: camera.height,
                near,
                far,
            },
            remap: Vec::new(),
            canvas_frame: None,
        };
        if !camera.distortion.is_none() {
            view.prepare_distortion(key)?;
        }
        Ok(view)
    }

    /// A view from a scene camera; `index` is its position in the scene (noise seed
    /// `seed + index`).
    ///
    /// # Errors
    /// As [`View::new`].
    pub fn from_spec(spec: &CameraSpec, index: usize, seed: u64) -> Result<Self, SimError> {
        let key = format!("camera[{index}]");
        let mut cam = PinholeCamera {
            width: spec.width as usize,
            height: spec.height as usize,
            fx: spec.fx,
            fy: spec.fy,
            cx: spec.cx,
            cy: spec.cy,
            distortion: Distortion::None,
        };
        if let Some(d) = &spec.distortion {
            cam.distortion = Distortion::from_coefficients(d);
        }
        Self::new(
            cam,
            spec.near,
            spec.far,
            spec.noise_std,
            mix64(seed ^ mix64(index as u64)),
            &key,
        )
    }

    fn prepare_distortion(&mut self, key: &str) -> Result<(), SimError> {
        let c = self.camera;
        let d = c.distortion;
        let (w, h) = (c.width, c.height);
        let undist = |u: f64, v: f64| -> Option<Vector2<f64>> {
            d.invert(Vector2::new((u - c.cx) / c.fx, (v - c.cy) / c.fy))
        };
        // Bounds of the undistorted field of view from the border (pixel edges).
        let (mut lo, mut hi) = (
            Vector2::repeat(f64::INFINITY),
            Vector2::repeat(-f64::INFINITY),
        );
        let mut border = Vec::new();
        for i in 0..=w {
            border.push((i as f64 - 0.5, -0.5));
            border.push((i as f64 - 0.5, h as f64 - 0.5));
        }
        for j in 0..=h {
            border.push((-0.5, j as f64 - 0.5));
            border.push((w as f64 - 0.5, j as f64 - 0.5));
        }
        for (u, v) in border {
            let n = undist(u, v).ok_or_else(|| {
                invalid(
                    format!("{key}.distortion"),
                    format!("the distortion does not invert at the image border pixel ({u}, {v})"),
                )
            })?;
            lo = lo.inf(&n);
            hi = hi.sup(&n);
        }
        let margin = 2.0;
        let cw = ((hi.x - lo.x) * c.fx).ceil() + 2.0 * margin + 1.0;
        let ch = ((hi.y - lo.y) * c.fy).ceil() + 2.0 * margin + 1.0;
        if !(cw.is_finite() && ch.is_finite()) || cw > 4.0 * w as f64 || ch > 4.0 * h as f64 {
            return Err(invalid(
                format!("{key}.distortion"),
                format!(
                    "the undistorted field of view needs a {cw} x {ch} canvas (over 4x the image)"
                ),
            ));
        }
        self.canvas = Intrinsics {
            fx: c.fx,
            fy: c.fy,
            cx: -lo.x * c.fx + margin,
            cy: -lo.y * c.fy + margin,
            width: cw as usize,
            height: ch as usize,
            near: self.near,
            far: self.far,
        };
        self.remap = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                let p = match undist(u as f64, v as f64) {
                    Some(n) => [
                        (self.canvas.fx * n.x + self.canvas.cx) as f32,
                        (self.canvas.fy * n.y + self.canvas.cy) as f32,
                    ],
                    None => [f32::NAN; 2],
                };
                self.remap.push(p);
            }
        }
        self.canvas_frame = Some(Frame::new(self.canvas.width, self.canvas.height));
        Ok(())
    }

    /// The undistorted pinhole the rasteriser draws with (the output camera itself
    /// without distortion, a larger canvas with it).
    pub fn canvas(&self) -> &Intrinsics {
        &self.canvas
    }

    /// The ROS `camera_info` of this view (`R = I`, `P = [K | 0]`).
    pub fn camera_info(&self, name: &str) -> CameraInfo {
        CameraInfo::from_camera(name, &self.camera)
    }
}

/// A camera of the scene: its view and the robot frame carrying it.
#[derive(Clone, Debug)]
pub struct SceneCamera {
    /// Name (the scene's `camera.name`).
    pub name: String,
    /// The robot frame's parent joint.
    joint: usize,
    /// The frame's placement in the joint, composed with the optical rotation.
    placement: Se3,
    /// The view.
    pub view: View,
    /// Pose of the optical frame in the world at the last [`Renderer::pose`].
    pub pose: Se3,
}

/// The relative pose of two cameras of a stereo pair.
#[derive(Clone, Debug, PartialEq)]
pub struct StereoExtrinsics {
    /// Left camera's name.
    pub left: String,
    /// Right camera's name.
    pub right: String,
    /// Rotation of the right optical frame in the left optical frame.
    pub rotation: Matrix3<f64>,
    /// Position of the right optical centre in the left optical frame (m).
    pub translation: Vector3<f64>,
}

impl StereoExtrinsics {
    /// Distance between the optical centres (m).
    pub fn baseline(&self) -> f64 {
        self.translation.norm()
    }

    /// Whether the optical axes are parallel and the right camera lies on the left one's
    /// +x axis (within `tol`, radians and relative), i.e. the pair needs no rectifying
    /// rotation.
    pub fn is_parallel(&self, tol: f64) -> bool {
        let b = self.baseline();
        (self.rotation - Matrix3::identity()).norm() <= tol
            && self.translation.x > 0.0
            && self.translation.y.hypot(self.translation.z) <= tol * b
    }

    /// A small YAML document: names, baseline (m), rotation (row-major) and translation
    /// of the right optical frame in the left one.
    pub fn to_yaml(&self) -> String {
        let r = &self.rotation;
        let t = &self.translation;
        format!(
            "# Right camera's optical frame in the left camera's optical frame (z forward, x right, y down).\n\
             left: {}\nright: {}\nbaseline: {:.9}\nparallel: {}\n\
             rotation:\n  rows: 3\n  cols: 3\n  data: [{:.12}, {:.12}, {:.12}, {:.12}, {:.12}, {:.12}, {:.12}, {:.12}, {:.12}]\n\
             translation: [{:.9}, {:.9}, {:.9}]\n",
            self.left,
            self.right,
            self.baseline(),
            self.is_parallel(1e-9),
            r[(0, 0)],
            r[(0, 1)],
            r[(0, 2)],
            r[(1, 0)],
            r[(1, 1)],
            r[(1, 2)],
            r[(2, 0)],
            r[(2, 1)],
            r[(2, 2)],
            t.x,
            t.y,
            t.z
        )
    }
}

#[derive(Clone, Copy, Debug)]
struct RobotPart {
    instance: usize,
    joint: usize,
    placement: Se3,
}

/// The renderer: meshes and textures of a scene built once, posed per frame from the
/// simulator, drawn through the scene's cameras.
#[derive(Clone, Debug)]
pub struct Renderer {
    meshes: Vec<Mesh>,
    textures: Vec<Texture>,
    instances: Vec<Instance>,
    names: Vec<String>,
    first_object: usize,
    robot_parts: Vec<RobotPart>,
    fk: Option<Data>,
    /// The scene's cameras.
    pub cameras: Vec<SceneCamera>,
    /// Unit vector towards the light (world); default `normalize(0.4, 0.25, 1)`.
    pub light: Vector3<f64>,
    /// Ambient fraction in `[0, 1]`; default 0.4.
    pub ambient: f64,
    /// Colour where nothing is hit; default black.
    pub background: [u8; 3],
    ws: Workspace,
}

fn rot_rpy(rpy: &[f64; 3]) -> Matrix3<f64> {
    *Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).matrix()
}

struct TextureCache<'a> {
    textures: Vec<Texture>,
    index: HashMap<String, u32>,
    load: &'a mut dyn FnMut(&Path) -> Result<Vec<u8>, String>,
}

impl TextureCache<'_> {
    fn get(&mut self, a: &Appearance, key: &str) -> Result<u32, SimError> {
        let id = match &a.texture_image {
            Some(p) => format!("image:{}", p.display()),
            None => format!("{}:{}", a.texture, a.texture_seed),
        };
        if let Some(&i) = self.index.get(&id) {
            return Ok(i);
        }
        let tex = match &a.texture_image {
            Some(p) => {
                let k = format!("{key}.appearance.texture_image");
                let bytes = (self.load)(p)
                    .map_err(|e| invalid(k.clone(), format!("cannot read {}: {e}", p.display())))?;
                Texture::from_png(&bytes, &k)?
            }
            None => Texture::procedural(
                &a.texture,
                a.texture_seed,
                &format!("{key}.appearance.texture"),
            )?,
        };
        let i = self.textures.len() as u32;
        self.textures.push(tex);
        self.index.insert(id, i);
        Ok(i)
    }
}

struct Builder {
    meshes: Vec<Mesh>,
    instances: Vec<Instance>,
    names: Vec<String>,
}

impl Builder {
    /// A static box (of the scene or of a wall) as a textured cuboid.
    fn add_box(
        &mut self,
        sb: &StaticBox,
        key: &str,
        name: String,
        tc: &mut TextureCache,
    ) -> Result<(), SimError> {
        let half = Vector3::from(sb.size) * 0.5;
        self.add(
            Mesh::cuboid(&half, sb.appearance.texture_scale),
            rot_rpy(&sb.rpy),
            Vector3::from(sb.position),
            &sb.appearance,
            key,
            name,
            tc,
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn add(
        &mut self,
        mesh: Mesh,
        rot: Matrix3<f64>,
        trans: Vector3<f64>,
        a: &Appearance,
        key: &str,
        name: String,
        tc: &mut TextureCache,
    ) -> Result<(), SimError> {
        let texture = tc.get(a, key)?;
        let bound = if key == "ground" {
            f64::INFINITY
        } else {
            mesh.bound()
        };
        self.instances.push(Instance {
            mesh: self.meshes.len(),
            rot,
            trans,
            color: color(a),
            texture,
            id: self.names.len() as u32,
            bound,
        });
        self.meshes.push(mesh);
        self.names.push(name);
        Ok(())
    }
}

fn color(a: &Appearance) -> [f32; 3] {
    [a.color[0] as f32, a.color[1] as f32, a.color[2] as f32]
}

impl Renderer {
    /// Build the meshes and textures of `scene` and resolve its cameras on the robot of
    /// `sim` (which must have been built from the same scene). `load` reads an image
    /// texture file (the library does no I/O of its own; pass `|p| std::fs::read(p)
    /// .map_err(|e| e.to_string())`). The noise seeds derive from `sim`'s sensor seed.
    ///
    /// # Errors
    /// [`SimError::InvalidValue`] naming the key: unknown texture name, unreadable or
    /// undecodable texture image, camera frame not in the robot (or no robot), bad
    /// camera parameters; [`SimError::Dimension`] if `sim` has a different number of
    /// objects than `scene`.
    pub fn new(
        scene: &Scene,
        sim: &Simulator,
        load: &mut dyn FnMut(&Path) -> Result<Vec<u8>, String>,
    ) -> Result<Self, SimError> {
        Self::with_seed(scene, sim, scene.sensors.seed, load)
    }

    /// As [`Renderer::new`] with an explicit noise seed.
    ///
    /// # Errors
    /// As [`Renderer::new`].
    pub fn with_seed(
        scene: &Scene,
        sim: &Simulator,
        seed: u64,
        load: &mut dyn FnMut(&Path) -> Result<Vec<u8>, String>,
    ) -> Result<Self, SimError> {
        let mut tc = TextureCache {
            textures: Vec::new(),
            index: HashMap::new(),
            load,
        };
        let mut b = Builder {
            meshes: Vec::new(),
            instances: Vec::new(),
            names: vec!["none".to_string()],
        };
        let g = &scene.ground;
        b.add(
            Mesh::ground(GROUND_HALF_SIZE, g.appearance.texture_scale),
            Matrix3::identity(),
            Vector3::new(0.0, 0.0, g.height),
            &g.appearance,
            "ground",
            "ground".into(),
            &mut tc,
        )?;
        let label = |kind: &str, name: &str, i: usize| {
            if name.is_empty() {
                format!("{kind}[{i}]")
            } else {
                format!("{kind}:{name}")
            }
        };
        for (i, sb) in scene.boxes.iter().enumerate() {
            b.add_box(sb, &format!("box[{i}]"), label("box", &sb.name, i), &mut tc)?;
        }
        for (i, w) in scene.walls.iter().enumerate() {
            for sb in w.boxes() {
                b.add_box(
                    &sb,
                    &format!("wall[{i}]"),
                    label("wall", &sb.name, i),
                    &mut tc,
                )?;
            }
        }
        for (i, s) in scene.spheres.iter().enumerate() {
            b.add(
                Mesh::sphere(s.radius, s.appearance.texture_scale),
                Matrix3::identity(),
                Vector3::from(s.position),
                &s.appearance,
                &format!("sphere[{i}]"),
                label("sphere", &s.name, i),
                &mut tc,
            )?;
        }
        for (i, c) in scene.cylinders.iter().enumerate() {
            b.add(
                Mesh::cylinder(c.radius, 0.5 * c.length, c.appearance.texture_scale),
                rot_rpy(&c.rpy),
                Vector3::from(c.position),
                &c.appearance,
                &format!("cylinder[{i}]"),
                label("cylinder", &c.name, i),
                &mut tc,
            )?;
        }
        if sim.objects.len() != scene.objects.len() {
            return Err(SimError::Dimension {
                what: "simulator objects versus scene objects",
                expected: scene.objects.len(),
                got: sim.objects.len(),
            });
        }
        let first_object = b.instances.len();
        for (i, (o, body)) in scene.objects.iter().zip(&sim.objects).enumerate() {
            let Some(mesh) = Mesh::from_shape(&body.shape, o.appearance.texture_scale) else {
                continue;
            };
            let pose = body.pose();
            b.add(
                mesh,
                pose.rot,
                pose.trans,
                &o.appearance,
                &format!("object[{i}]"),
                label("object", &o.name, i),
                &mut tc,
            )?;
        }
        let mut robot_parts = Vec::new();
        let mut cameras = Vec::new();
        let mut fk = None;
        if let Some(robot) = &sim.robot {
            let m = &robot.model;
            let has_visual = m
                .geometries
                .iter()
                .any(|g| g.role == model::GeometryRole::Visual);
            let role = if has_visual {
                model::GeometryRole::Visual
            } else {
                model::GeometryRole::Collision
            };
            let mut seen: HashMap<&str, usize> = HashMap::new();
            for g in m.geometries.iter().filter(|g| g.role == role) {
                let mesh = match g.shape {
                    model::Shape::Box { size } => Mesh::cuboid(&(size * 0.5), 1.0),
                    model::Shape::Sphere { radius } => Mesh::sphere(radius, 1.0),
                    model::Shape::Cylinder { radius, length } => {
                        Mesh::cylinder(radius, 0.5 * length, 1.0)
                    }
                    model::Shape::Capsule { radius, length } => {
                        Mesh::capsule(radius, 0.5 * length, 1.0)
                    }
                    model::Shape::Mesh { .. } => continue,
                };
                let rgba = g.rgba.unwrap_or([0.6, 0.6, 0.6, 1.0]);
                let a = Appearance {
                    color: rgba,
                    ..Appearance::default()
                };
                let k = seen.entry(g.link.as_str()).or_insert(0);
                let name = if *k == 0 {
                    format!("robot:{}", g.link)
                } else {
                    format!("robot:{}/{}", g.link, k)
                };
                *k += 1;
                robot_parts.push(RobotPart {
                    instance: b.instances.len(),
                    joint: g.parent_joint,
                    placement: g.placement,
                });
                b.add(
                    mesh,
                    Matrix3::identity(),
                    Vector3::zeros(),
                    &a,
                    "robot",
                    name,
                    &mut tc,
                )?;
            }
            fk = Some(robot.data.clone());
        }
        for (i, spec) in scene.cameras.iter().enumerate() {
            let key = format!("camera[{i}].frame");
            let robot = sim.robot.as_ref().ok_or_else(|| {
                invalid(
                    key.clone(),
                    format!("frame '{}' needs a robot; the scene has none", spec.frame),
                )
            })?;
            let f = robot.model.frame_id(&spec.frame).ok_or_else(|| {
                invalid(key.clone(), format!("unknown robot frame '{}'", spec.frame))
            })?;
            let frame = &robot.model.frames[f];
            cameras.push(SceneCamera {
                name: spec.name.clone(),
                joint: frame.parent_joint,
                placement: frame
                    .placement
                    .mul(&Se3::new(body_from_optical(), Vector3::zeros())),
                view: View::from_spec(spec, i, seed)?,
                pose: Se3::identity(),
            });
        }
        let mut r = Self {
            meshes: b.meshes,
            textures: tc.textures,
            instances: b.instances,
            names: b.names,
            first_object,
            robot_parts,
            fk,
            cameras,
            light: Vector3::new(0.4, 0.25, 1.0).normalize(),
            ambient: 0.4,
            background: [0; 3],
            ws: Workspace::default(),
        };
        r.pose(sim);
        Ok(r)
    }

    /// Pose the free objects, the robot's links and the cameras from the simulator's
    /// current state (forward kinematics of the robot's configuration `q`).
    pub fn pose(&mut self, sim: &Simulator) {
        let mut k = self.first_object;
        for body in &sim.objects {
            if Mesh::from_shape(&body.shape, 1.0).is_none() {
                continue;
            }
            let p = body.pose();
            self.instances[k].rot = p.rot;
            self.instances[k].trans = p.trans;
            k += 1;
        }
        if let (Some(robot), Some(fk)) = (&sim.robot, self.fk.as_mut()) {
            model::forward_kinematics(&robot.model, fk, &robot.q);
            for part in &self.robot_parts {
                let m = fk.omi[part.joint].mul(&part.placement);
                self.instances[part.instance].rot = m.rot;
                self.instances[part.instance].trans = m.trans;
            }
            for c in &mut self.cameras {
                c.pose = fk.omi[c.joint].mul(&c.placement);
            }
        }
    }

    /// Index of the camera named `name`.
    pub fn camera_index(&self, name: &str) -> Option<usize> {
        self.cameras.iter().position(|c| c.name == name)
    }

    /// The name of object id `id` (see the module docs), `None` if out of range.
    pub fn id_name(&self, id: u32) -> Option<&str> {
        self.names.get(id as usize).map(String::as_str)
    }

    /// All id names, indexed by id (`[0]` = `none`).
    pub fn id_names(&self) -> &[String] {
        &self.names
    }

    /// Number of meshes and of their triangles.
    pub fn triangle_count(&self) -> (usize, usize) {
        (
            self.meshes.len(),
            self.meshes.iter().map(|m| m.triangles.len()).sum(),
        )
    }

    /// A frame sized for camera `cam`.
    pub fn new_frame(&self, cam: usize) -> Frame {
        let c = &self.cameras[cam].view.camera;
        Frame::new(c.width, c.height)
    }

    /// Pose the scene from `sim` and render every camera into `frames` (one per camera,
    /// resized when needed): all from the same state.
    pub fn render(&mut self, sim: &Simulator, frames: &mut Vec<Frame>) {
        self.pose(sim);
        frames.resize_with(self.cameras.len(), || Frame::new(1, 1));
        for (k, frame) in frames.iter_mut().enumerate() {
            self.render_camera(k, sim.time, frame);
        }
    }

    /// Render camera `cam` at its pose from the last [`Renderer::pose`]; `time` keys the
    /// pixel noise.
    ///
    /// # Panics
    /// If `cam` is out of range (a programming error: use [`Renderer::camera_index`]).
    pub fn render_camera(&mut self, cam: usize, time: f64, frame: &mut Frame) {
        let pose = self.cameras[cam].pose;
        let header = self.cameras[cam].view.clone_header();
        let mut view = std::mem::replace(&mut self.cameras[cam].view, header);
        self.render_view(&mut view, &pose, time, frame);
        self.cameras[cam].view = view;
    }

    /// Render the posed scene through `view` with its optical frame at `world_from_optical`;
    /// `time` keys the pixel noise.
    pub fn render_view(
        &mut self,
        view: &mut View,
        world_from_optical: &Se3,
        time: f64,
        frame: &mut Frame,
    ) {
        let (w, h) = (view.camera.width, view.camera.height);
        if frame.rgb.dims() != (w, h) || frame.depth.dims() != (w, h) || frame.ids.dims() != (w, h)
        {
            *frame = Frame::new(w, h);
        }
        raster::setup(
            &mut self.ws,
            &self.meshes,
            &self.instances,
            &world_from_optical.rot,
            &world_from_optical.trans,
            &view.canvas,
            &self.light,
            self.ambient,
        );
        match view.canvas_frame.as_mut() {
            None => raster::rasterise(
                &mut self.ws,
                &view.canvas,
                &self.textures,
                self.background,
                frame.rgb.data_mut(),
                frame.depth.data_mut(),
                frame.ids.data_mut(),
            ),
            Some(canvas) => {
                raster::rasterise(
                    &mut self.ws,
                    &view.canvas,
                    &self.textures,
                    self.background,
                    canvas.rgb.data_mut(),
                    canvas.depth.data_mut(),
                    canvas.ids.data_mut(),
                );
                remap(&view.remap, canvas, frame, self.background);
            }
        }
        if view.noise_std > 0.0 {
            add_noise(
                frame.rgb.data_mut(),
                w,
                view.noise_std,
                view.seed ^ mix64(time.to_bits()),
            );
        }
    }

    /// Rasterise with the baseline x86-64 instruction set only (`true`) or with AVX2 where
    /// the CPU has it (`false`, the default). The images are bit-identical either way (the
    /// same floating-point operations); this exists so that tests can check that.
    pub fn set_portable(&mut self, portable: bool) {
        self.ws.portable = portable;
    }

    /// Number of triangles drawn in the last view (after culling and clipping).
    pub fn last_triangle_count(&self) -> usize {
        self.ws.triangles()
    }

    /// The relative pose of cameras `left` and `right` (after [`Renderer::pose`]).
    pub fn stereo_extrinsics(&self, left: usize, right: usize) -> StereoExtrinsics {
        let (l, r) = (&self.cameras[left], &self.cameras[right]);
        let rel = l.pose.inverse().mul(&r.pose);
        StereoExtrinsics {
            left: l.name.clone(),
            right: r.name.clone(),
            rotation: rel.rot,
            translation: rel.trans,
        }
    }

    /// The rectified stereo calibration of two cameras with parallel axes
    /// ([`camera::StereoCalibration::parallel`]), `None` when the axes are not parallel
    /// (the extrinsics then say how they are placed).
    pub fn stereo_calibration(
        &self,
        left: usize,
        right: usize,
    ) -> Option<camera::StereoCalibration> {
        let e = self.stereo_extrinsics(left, right);
        if !e.is_parallel(1e-9) {
            return None;
        }
        let mut s = camera::StereoCalibration::parallel(
            &self.cameras[left].view.camera,
            &self.cameras[right].view.camera,
            e.baseline(),
        )
        .ok()?;
        s.left.name = e.left;
        s.right.name = e.right;
        Some(s)
    }
}

impl View {
    /// A copy without the large buffers (used while a view is borrowed out).
    fn clone_header(&self) -> View {
        View {
            camera: self.camera,
            near: self.near,
            far: self.far,
            noise_std: self.noise_std,
            seed: self.seed,
            canvas: self.canvas,
            remap: Vec::new(),
            canvas_frame: None,
        }
    }
}

/// Remap the undistorted canvas into the distorted output: bilinear RGB, nearest depth
/// and ids.
fn remap(map: &[[f32; 2]], canvas: &Frame, out: &mut Frame, background: [u8; 3]) {
    let (cw, ch) = canvas.rgb.dims();
    let w = out.rgb.width();
    let crgb = canvas.rgb.data();
    let cdep = canvas.depth.data();
    let cids = canvas.ids.data();
    out.rgb
        .data_mut()
        .par_chunks_mut(w)
        .zip(out.depth.data_mut().par_chunks_mut(w))
        .zip(out.ids.data_mut().par_chunks_mut(w))
        .enumerate()
        .for_each(|(v, ((rgb, dep), ids))| {
            for u in 0..w {
                let [x, y] = map[v * w + u];
                if !(x >= 0.0 && y >= 0.0 && x <= (cw - 1) as f32 && y <= (ch - 1) as f32) {
                    rgb[u] = background;
                    dep[u] = f32::INFINITY;
                    ids[u] = 0;
                    continue;
                }
                let (xn, yn) = ((x + 0.5) as usize, (y + 0.5) as usize);
                let (xn, yn) = (xn.min(cw - 1), yn.min(ch - 1));
                dep[u] = cdep[yn * cw + xn];
                ids[u] = cids[yn * cw + xn];
                let (x0, y0) = (x.floor() as usize, y.floor() as usize);
                let (x1, y1) = ((x0 + 1).min(cw - 1), (y0 + 1).min(ch - 1));
                let (fx, fy) = (x - x0 as f32, y - y0 as f32);
                let (a, b) = (crgb[y0 * cw + x0], crgb[y0 * cw + x1]);
                let (c, d) = (crgb[y1 * cw + x0], crgb[y1 * cw + x1]);
                let mut p = [0u8; 3];
                for k in 0..3 {
                    let top = a[k] as f32 + fx * (b[k] as f32 - a[k] as f32);
                    let bot = c[k] as f32 + fx * (d[k] as f32 - c[k] as f32);
                    p[k] = (top + fy * (bot - top) + 0.5).clamp(0.0, 255.0) as u8;
                }
                rgb[u] = p;
            }
        });
}

/// Uniform in (0, 1] from a hash.
#[inline]
fn unit(h: u64) -> f64 {
    ((h >> 11) as f64 + 1.0) / (1u64 << 53) as f64
}

/// Additive Gaussian noise (Box–Muller on a counter-based hash of `key` and the pixel).
fn add_noise(rgb: &mut [[u8; 3]], width: usize, std: f64, key: u64) {
    rgb.par_chunks_mut(width).enumerate().for_each(|(v, row)| {
        for (u, p) in row.iter_mut().enumerate() {
            let idx = (v * width + u) as u64;
            let h0 = mix64(key ^ mix64(idx.wrapping_mul(2)));
            let h1 = mix64(key ^ mix64(idx.wrapping_mul(2) + 1));
            let h2 = mix64(h0 ^ 0x2545_f491_4f6c_dd1d);
            let h3 = mix64(h1 ^ 0x2545_f491_4f6c_dd1d);
            let r0 = (-2.0 * unit(h0).ln()).sqrt();
            let r1 = (-2.0 * unit(h1).ln()).sqrt();
            let (s0, c0) = (std::f64::consts::TAU * unit(h2)).sin_cos();
            let c1 = (std::f64::consts::TAU * unit(h3)).cos();
            let g = [r0 * c0, r0 * s0, r1 * c1];
            for k in 0..3 {
                p[k] = (p[k] as f64 + std * g[k]).round().clamp(0.0, 255.0) as u8;
            }
        }
    });
}
