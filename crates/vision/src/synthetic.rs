//! Synthetic test scenes: a tiny analytic ray caster (planes, spheres, axis-aligned boxes
//! with solid value-noise textures, Lambert shading, optional pixel noise) that renders a
//! rectified stereo pair with exact disparity and occlusion masks, and the seeded pink-ball
//! scenes of the accuracy study.
//!
//! This is test data, not the simulator's renderer: tests, benches, the examples and
//! the OpenCV cross-check use it so that every figure has exact ground truth. Scenes are
//! in the left camera's optical frame (x right, y down, z forward, metres); the right
//! camera sits at `(baseline, 0, 0)` with the same intrinsics and orientation.
//!
//! Adaptive anti-aliasing: pixels whose object id differs from a 4-neighbour are
//! re-rendered with 4x4 samples, so silhouettes have fractional coverage as a real
//! camera's do.

use camera::{GrayImage, Image, RgbImage};
use nalgebra::Vector3;

/// A surface's appearance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Base colour (linear 0..1).
    pub colour: [f64; 3],
    /// Texture contrast (0 = flat colour): albedo `colour (1 - c/2 + c noise)`.
    pub contrast: f64,
    /// Texture frequency (cycles per metre).
    pub frequency: f64,
    /// Noise seed.
    pub seed: u32,
}

/// A primitive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Infinite plane `n . p = offset` (n unit).
    Plane {
        /// Unit normal.
        normal: [f64; 3],
        /// Offset.
        offset: f64,
    },
    /// Sphere.
    Sphere {
        /// Centre.
        centre: [f64; 3],
        /// Radius.
        radius: f64,
    },
    /// Axis-aligned box.
    Cuboid {
        /// Minimum corner.
        min: [f64; 3],
        /// Maximum corner.
        max: [f64; 3],
    },
}

/// An object: a shape with a material; its id is its index + 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Object {
    /// Geometry.
    pub shape: Shape,
    /// Appearance.
    pub material: Material,
}

/// A scene and the stereo rig that looks at it.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Objects.
    pub objects: Vec<Object>,
    /// Unit direction towards the light.
    pub light: [f64; 3],
    /// Ambient fraction.
    pub ambient: f64,
    /// Pixel noise standard deviation (grey levels).
    pub noise: f64,
    /// Seed of the pixel noise.
    pub noise_seed: u32,
}

/// One rendered view.
#[derive(Clone, Debug, PartialEq)]
pub struct View {
    /// Colour.
    pub rgb: RgbImage,
    /// Depth along z (m), infinity where nothing was hit.
    pub depth: Image<f32>,
    /// Object id per pixel (0 = nothing).
    pub ids: Image<u32>,
}

/// A rendered stereo pair with ground truth.
#[derive(Clone, Debug, PartialEq)]
pub struct StereoPair {
    /// Left view.
    pub left: View,
    /// Right view.
    pub right: View,
    /// Left disparity `f B / z` (pixels), infinity where nothing was hit.
    pub disparity: Image<f32>,
    /// 255 where the left pixel's surface point is visible in the right image.
    pub nonoccluded: GrayImage,
}

/// A pinhole rig: intrinsics shared by both cameras, and the baseline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rig {
    /// Width (pixels).
    pub width: usize,
    /// Height (pixels).
    pub height: usize,
    /// Focal length (pixels).
    pub f: f64,
    /// Principal point u.
    pub cx: f64,
    /// Principal point v.
    pub cy: f64,
    /// Baseline (m).
    pub baseline: f64,
}

impl Rig {
    /// 640x480, f = 500 px, B = 0.12 m (disparity 60 px at 1 m, 128 px at 0.47 m).
    pub fn vga() -> Self {
        Self {
            width: 640,
            height: 480,
            f: 500.0,
            cx: 319.5,
            cy: 239.5,
            baseline: 0.12,
        }
    }

    /// The rig's rectified stereo geometry (no disparity offset).
    pub fn geometry(&self) -> crate::depth::StereoGeometry {
        crate::depth::StereoGeometry {
            fx: self.f,
            fy: self.f,
            cx: self.cx,
            cy: self.cy,
            baseline: self.baseline,
            doffs: 0.0,
        }
    }
}

fn hash(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^ (x >> 16)
}

fn lattice(ix: i32, iy: i32, iz: i32, seed: u32) -> f64 {
    let h = hash(
        (ix as u32).wrapping_mul(0x8da6_b343)
            ^ (iy as u32).wrapping_mul(0xd816_3841)
            ^ (iz as u32).wrapping_mul(0xcb1a_b31f)
            ^ seed.wrapping_mul(0x1656_67b1),
    );
    f64::from(h) / f64::from(u32::MAX)
}

/// Solid value noise in `[0, 1]`: trilinear interpolation (smoothstep weights) of
/// hashed lattice values, five octaves (detail down to 1/16 of the base period).
pub fn value_noise(p: [f64; 3], seed: u32) -> f64 {
    let mut total = 0.0;
    let mut amp = 0.5;
    let mut norm = 0.0;
    let mut freq = 1.0;
    for o in 0..5 {
        let q = [p[0] * freq, p[1] * freq, p[2] * freq];
        let i = [q[0].floor(), q[1].floor(), q[2].floor()];
        let f = [q[0] - i[0], q[1] - i[1], q[2] - i[2]];
        let s = f.map(|t| t * t * (3.0 - 2.0 * t));
        let (x, y, z) = (i[0] as i32, i[1] as i32, i[2] as i32);
        let sd = seed.wrapping_add(o * 7919);
        let mut acc = 0.0;
        for (dz, wz) in [(0, 1.0 - s[2]), (1, s[2])] {
            for (dy, wy) in [(0, 1.0 - s[1]), (1, s[1])] {
                for (dx, wx) in [(0, 1.0 - s[0]), (1, s[0])] {
                    acc += wx * wy * wz * lattice(x + dx, y + dy, z + dz, sd);
                }
            }
        }
        total += amp * acc;
        norm += amp;
        amp *= 0.5;
        freq *= 2.03;
    }
    total / norm
}

impl Scene {
    /// First hit of the ray `o + t dir` (t > 1e-9): `(t, object index, normal)`.
    pub fn intersect(
        &self,
        o: &Vector3<f64>,
        dir: &Vector3<f64>,
    ) -> Option<(f64, usize, Vector3<f64>)> {
        let mut best: Option<(f64, usize, Vector3<f64>)> = None;
        for (k, obj) in self.objects.iter().enumerate() {
            let hit = match obj.shape {
                Shape::Plane { normal, offset } => {
                    let n = Vector3::from(normal);
                    let den = n.dot(dir);
                    if den.abs() < 1e-12 {
                        None
                    } else {
                        let t = (offset - n.dot(o)) / den;
                        Some((t, if den < 0.0 { n } else { -n }))
                    }
                }
                Shape::Sphere { centre, radius } => {
                    let c = Vector3::from(centre);
                    let oc = o - c;
                    let b = oc.dot(dir);
                    let cc = oc.norm_squared() - radius * radius;
                    let a = dir.norm_squared();
                    let disc = b * b - a * cc;
                    if disc < 0.0 {
                        None
                    } else {
                        let sq = disc.sqrt();
                        let t0 = (-b - sq) / a;
                        let t = if t0 > 1e-9 { t0 } else { (-b + sq) / a };
                        Some((t, (o + dir * t - c) / radius))
                    }
                }
                Shape::Cuboid { min, max } => {
                    let mut t0 = f64::NEG_INFINITY;
                    let mut t1 = f64::INFINITY;
                    let mut axis = 0;
                    let mut ok = true;
                    for a in 0..3 {
                        if dir[a].abs() < 1e-15 {
                            if o[a] < min[a] || o[a] > max[a] {
                                ok = false;
                            }
                            continue;
                        }
                        let (mut ta, mut tb) = ((min[a] - o[a]) / dir[a], (max[a] - o[a]) / dir[a]);
                        if ta > tb {
                            std::mem::swap(&mut ta, &mut tb);
                        }
                        if ta > t0 {
                            t0 = ta;
                            axis = a;
                        }
                        t1 = t1.min(tb);
                    }
                    if !ok || t0 > t1 || t0 <= 1e-9 {
                        None
                    } else {
                        let mut n = Vector3::zeros();
                        n[axis] = -dir[axis].signum();
                        Some((t0, n))
                    }
                }
            };
            if let Some((t, n)) = hit
                && t > 1e-9
                && best.as_ref().is_none_or(|b| t < b.0)
            {
                best = Some((t, k, n));
            }
        }
        best
    }

    /// Linear colour seen along a ray, with the hit's `(t, index)`.
    fn shade(&self, o: &Vector3<f64>, dir: &Vector3<f64>) -> ([f64; 3], Option<(f64, usize)>) {
        let Some((t, k, n)) = self.intersect(o, dir) else {
            return ([0.05, 0.05, 0.07], None);
        };
        let p = o + dir * t;
        let m = &self.objects[k].material;
        let tex = if m.contrast > 0.0 {
            let q = p * m.frequency;
            1.0 - 0.5 * m.contrast + m.contrast * value_noise([q.x, q.y, q.z], m.seed)
        } else {
            1.0
        };
        let lam = n.dot(&Vector3::from(self.light)).max(0.0);
        let s = self.ambient + (1.0 - self.ambient) * lam;
        (
            m.colour.map(|c| (c * tex * s).clamp(0.0, 1.0)),
            Some((t, k)),
        )
    }

    /// Render the view of a camera at `origin` (orientation of the left camera).
    pub fn render(&self, rig: &Rig, origin: [f64; 3]) -> View {
        let (w, h) = (rig.width, rig.height);
        let o = Vector3::from(origin);
        let ray = |u: f64, v: f64| Vector3::new((u - rig.cx) / rig.f, (v - rig.cy) / rig.f, 1.0);
        let mut col = vec![[0.0f64; 3]; w * h];
        let mut depth = Image::new(w, h, f32::INFINITY);
        let mut ids = Image::new(w, h, 0u32);
        for v in 0..h {
            for u in 0..w {
                let d = ray(u as f64, v as f64);
                let (c, hit) = self.shade(&o, &d);
                col[v * w + u] = c;
                if let Some((t, k)) = hit {
                    // The ray's z component is 1, so t is the depth.
                    depth.data_mut()[v * w + u] = t as f32;
                    ids.data_mut()[v * w + u] = k as u32 + 1;
                }
            }
        }
        let id = ids.data();
        for v in 0..h {
            for u in 0..w {
                let k = v * w + u;
                let edge = (u > 0 && id[k - 1] != id[k])
                    || (u + 1 < w && id[k + 1] != id[k])
                    || (v > 0 && id[k - w] != id[k])
                    || (v + 1 < h && id[k + w] != id[k]);
                if edge {
                    let mut acc = [0.0; 3];
                    for sy in 0..4 {
                        for sx in 0..4 {
                            let d = ray(
                                u as f64 + (sx as f64 + 0.5) / 4.0 - 0.5,
                                v as f64 + (sy as f64 + 0.5) / 4.0 - 0.5,
                            );
                            let (c, _) = self.shade(&o, &d);
                            for i in 0..3 {
                                acc[i] += c[i] / 16.0;
                            }
                        }
                    }
                    col[k] = acc;
                }
            }
        }
        let seed = self.noise_seed ^ hash(origin[0].to_bits() as u32);
        let rgb = Image::from_vec(
            w,
            h,
            col.iter()
                .enumerate()
                .map(|(k, c)| {
                    // Approximately Gaussian noise: the sum of 4 uniforms, centred.
                    let mut n = 0.0;
                    for j in 0..4u32 {
                        n += f64::from(hash((k as u32).wrapping_mul(4).wrapping_add(j) ^ seed))
                            / f64::from(u32::MAX);
                    }
                    let noise = (n - 2.0) * self.noise * 3.0f64.sqrt();
                    c.map(|x| (x * 255.0 + noise).round().clamp(0.0, 255.0) as u8)
                })
                .collect(),
        )
        .unwrap_or_else(|_| RgbImage::new(w, h, [0; 3]));
        View { rgb, depth, ids }
    }

    /// Render the rectified pair with exact disparity and the non-occlusion mask.
    pub fn render_pair(&self, rig: &Rig) -> StereoPair {
        let left = self.render(rig, [0.0; 3]);
        let right = self.render(rig, [rig.baseline, 0.0, 0.0]);
        let (w, h) = (rig.width, rig.height);
        let mut disparity = Image::new(w, h, f32::INFINITY);
        let mut nonoccluded = GrayImage::new(w, h, 0);
        let or = Vector3::new(rig.baseline, 0.0, 0.0);
        for v in 0..h {
            for u in 0..w {
                let z = f64::from(left.depth.data()[v * w + u]);
                if !z.is_finite() {
                    continue;
                }
                let d = rig.f * rig.baseline / z;
                disparity.data_mut()[v * w + u] = d as f32;
                let p = Vector3::new(
                    (u as f64 - rig.cx) / rig.f * z,
                    (v as f64 - rig.cy) / rig.f * z,
                    z,
                );
                let ur = u as f64 - d;
                if ur < 0.0 {
                    continue;
                }
                let dir = p - or;
                let visible = self
                    .intersect(&or, &dir)
                    .is_none_or(|(t, _, _)| t > 1.0 - 1e-6);
                if visible {
                    nonoccluded.data_mut()[v * w + u] = 255;
                }
            }
        }
        StereoPair {
            left,
            right,
            disparity,
            nonoccluded,
        }
    }
}

fn mat(colour: [f64; 3], contrast: f64, frequency: f64, seed: u32) -> Material {
    Material {
        colour,
        contrast,
        frequency,
        seed,
    }
}

/// A textured room corner in front of the rig: floor, back wall at `z = 4.5`, a slanted
/// wall, boxes and spheres from 0.6 m to 4.5 m (disparities about 13..100 px for
/// [`Rig::vga`]); `variant` moves the objects.
pub fn textured_scene(variant: u32) -> Scene {
    let v = f64::from(variant);
    let jitter = |k: u32| lattice(k as i32, variant as i32, 3, 77) - 0.5;
    let mut objects = vec![
        Object {
            shape: Shape::Plane {
                normal: [0.0, -1.0, 0.0],
                offset: -0.6,
            },
            material: mat([0.6, 0.55, 0.5], 0.9, 15.0, 1 + variant),
        },
        Object {
            shape: Shape::Plane {
                normal: [0.0, 0.0, -1.0],
                offset: -4.5,
            },
            material: mat([0.5, 0.6, 0.7], 0.9, 12.0, 2 + variant),
        },
        Object {
            shape: Shape::Plane {
                normal: [0.8, 0.0, -0.6],
                offset: -2.6 - 0.2 * v.sin(),
            },
            material: mat([0.7, 0.65, 0.4], 0.9, 18.0, 3 + variant),
        },
    ];
    for k in 0..4u32 {
        let x = -0.9 + 0.6 * f64::from(k) + 0.2 * jitter(k);
        let z = 1.2 + 0.6 * f64::from(k) + 0.4 * jitter(k + 10);
        objects.push(Object {
            shape: Shape::Cuboid {
                min: [x, 0.1 - 0.2 * jitter(k + 20), z],
                max: [x + 0.35, 0.6, z + 0.3],
            },
            material: mat(
                [0.4 + 0.1 * f64::from(k), 0.5, 0.45],
                0.9,
                27.0,
                10 + k + variant,
            ),
        });
    }
    for k in 0..3u32 {
        objects.push(Object {
            shape: Shape::Sphere {
                centre: [
                    -0.5 + 0.5 * f64::from(k) + 0.2 * jitter(k + 30),
                    -0.25 + 0.2 * jitter(k + 40),
                    0.9 + 0.5 * f64::from(k) + 0.2 * jitter(k + 50),
                ],
                radius: 0.12 + 0.03 * f64::from(k),
            },
            material: mat([0.55, 0.6, 0.5], 0.9, 36.0, 20 + k + variant),
        });
    }
    Scene {
        objects,
        light: {
            let l = Vector3::new(-0.3, -0.8, -0.5).normalize();
            [l.x, l.y, l.z]
        },
        ambient: 0.35,
        noise: 1.0,
        noise_seed: 99 + variant,
    }
}

/// The pink ball's colour (hot pink, linear 0..1).
pub const PINK: [f64; 3] = [1.0, 0.41, 0.71];

/// One seeded ball case: the scene and the ball's true centre.
#[derive(Clone, Debug, PartialEq)]
pub struct BallCase {
    /// The scene (a textured room, the ball, sometimes an occluder).
    pub scene: Scene,
    /// True ball centre (left camera frame, m).
    pub centre: [f64; 3],
    /// Ball radius (m).
    pub radius: f64,
    /// Whether an occluding box covers part of the ball in the left image.
    pub occluded: bool,
}

/// A small deterministic generator (SplitMix64) for the cases.
#[derive(Clone, Debug)]
pub struct SplitMix(u64);

impl SplitMix {
    /// From a seed.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in `[a, b)`.
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.uniform()
    }
}

/// Case `index` of the seeded ball study: a 6 cm-radius pink ball at depth 0.5-3 m
/// (uniform), anywhere its centre projects into both images with a 10 % margin; in one
/// case out of three a grey box hides up to about a third of it.
pub fn ball_case(seed: u64, index: u64, rig: &Rig) -> BallCase {
    let mut rng = SplitMix::new(seed ^ index.wrapping_mul(0x2545_f491_4f6c_dd1d));
    let radius = 0.06;
    let z = rng.range(0.5, 3.0);
    // u in both images with margin: u_l in [0.1 W + d, 0.9 W].
    let d = rig.f * rig.baseline / z;
    let u = rng.range(0.1 * rig.width as f64 + d, 0.9 * rig.width as f64);
    let v = rng.range(0.1 * rig.height as f64, 0.9 * rig.height as f64);
    let centre = [(u - rig.cx) / rig.f * z, (v - rig.cy) / rig.f * z, z];
    let mut scene = textured_scene((index % 5) as u32);
    // Remove the room's spheres and boxes (they could hide the ball entirely); keep the
    // floor and walls pushed behind the ball.
    scene.objects.truncate(2);
    scene.objects[0].shape = Shape::Plane {
        normal: [0.0, -1.0, 0.0],
        offset: -(centre[1] + radius + 0.05).max(0.6),
    };
    scene.objects.push(Object {
        shape: Shape::Sphere { centre, radius },
        material: mat(PINK, 0.1, 20.0, 5),
    });
    let occluded = index % 3 == 2;
    if occluded {
        // A box edge at a random fraction across the ball, in front of it.
        let side = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        let cover = rng.range(0.2, 0.6) * radius * 2.0;
        let zb = z - radius - rng.range(0.05, 0.3).min(z - radius - 0.2).max(0.02);
        let scale = zb / z;
        let edge = (centre[0] + side * (radius - cover)) * scale;
        let (x0, x1) = if side > 0.0 {
            (edge, edge + 1.0)
        } else {
            (edge - 1.0, edge)
        };
        scene.objects.push(Object {
            shape: Shape::Cuboid {
                min: [x0, centre[1] * scale - 0.5, zb - 0.02],
                max: [x1, centre[1] * scale + 0.5, zb],
            },
            material: mat([0.45, 0.45, 0.47], 0.8, 10.0, 6),
        });
    }
    BallCase {
        scene,
        centre,
        radius,
        occluded,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rendered_depth_and_disparity_are_exact() {
        let rig = Rig {
            width: 64,
            height: 48,
            f: 50.0,
            cx: 31.5,
            cy: 23.5,
            baseline: 0.1,
        };
        let scene = Scene {
            objects: vec![Object {
                shape: Shape::Plane {
                    normal: [0.0, 0.0, -1.0],
                    offset: -2.0,
                },
                material: mat([0.5; 3], 0.5, 3.0, 1),
            }],
            light: [0.0, 0.0, -1.0],
            ambient: 0.3,
            noise: 0.0,
            noise_seed: 0,
        };
        let pair = scene.render_pair(&rig);
        assert!(
            pair.left
                .depth
                .data()
                .iter()
                .all(|&z| (z - 2.0).abs() < 1e-6)
        );
        assert!(
            pair.disparity
                .data()
                .iter()
                .all(|&d| (d - 2.5).abs() < 1e-5)
        );
        // The first 3 columns look outside the right image.
        assert_eq!(pair.nonoccluded.data()[0], 0);
        assert_eq!(pair.nonoccluded.data()[10], 255);
        // The texture is solid: the right image at u - d shows the left's u.
        let l = pair.left.rgb.data()[10 * 64 + 30];
        let r = pair.right.rgb.data()[10 * 64 + 30 - 2];
        let r2 = pair.right.rgb.data()[10 * 64 + 30 - 3];
        let mid = (f64::from(r[0]) + f64::from(r2[0])) / 2.0;
        assert!((f64::from(l[0]) - mid).abs() < 12.0, "{l:?} {r:?} {r2:?}");
    }
}
