//! Triangle meshes of the scene's primitives, built once in their own frames.
//!
//! Triangles are wound counter-clockwise seen from outside (the outward normal is
//! `(b - a) x (c - a)`), which the rasteriser uses for back-face culling: every mesh is a
//! closed surface (the ground is seen from above only), so a camera inside a body (the
//! HRP-2 cameras sit inside the head's box) sees through it. Texture coordinates are in
//! tiles: metric surface coordinates divided by the appearance's `texture_scale`.
//! Curved surfaces are tessellated ([`SPHERE_SEGMENTS`] around, [`SPHERE_RINGS`] from pole
//! to pole, [`CYLINDER_SEGMENTS`] around a cylinder) with smooth vertex normals for the
//! shading; their depth is that of the inscribed polyhedron (a chord error of
//! `r (1 - cos(pi / 32)) = 0.5 % r` at most).

use nalgebra::Vector3;

use crate::contact::Shape;

/// Segments around a sphere or capsule.
pub const SPHERE_SEGMENTS: usize = 32;
/// Rings of a sphere from pole to pole.
pub const SPHERE_RINGS: usize = 16;
/// Segments around a cylinder.
pub const CYLINDER_SEGMENTS: usize = 32;

/// A triangle mesh in its own frame.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    /// Vertex positions (m).
    pub positions: Vec<Vector3<f64>>,
    /// Unit vertex normals (for shading).
    pub normals: Vec<Vector3<f64>>,
    /// Texture coordinates (tiles).
    pub st: Vec<[f64; 2]>,
    /// Triangles, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    fn push(&mut self, p: Vector3<f64>, n: Vector3<f64>, st: [f64; 2]) -> u32 {
        self.positions.push(p);
        self.normals.push(n);
        self.st.push(st);
        (self.positions.len() - 1) as u32
    }

    /// Radius of a sphere about the origin containing the mesh.
    pub fn bound(&self) -> f64 {
        self.positions.iter().map(|p| p.norm()).fold(0.0, f64::max)
    }

    /// A box of half extents `half` centred at the origin; each face's texture axes are
    /// its two in-plane box axes.
    pub fn cuboid(half: &Vector3<f64>, scale: f64) -> Mesh {
        let mut m = Mesh::default();
        for a in 0..3 {
            let (iu, iv) = ((a + 1) % 3, (a + 2) % 3);
            for sign in [1.0, -1.0] {
                let mut n = Vector3::zeros();
                n[a] = sign;
                let corner = |su: f64, sv: f64| {
                    let mut p = Vector3::zeros();
                    p[a] = sign * half[a];
                    p[iu] = su * half[iu];
                    p[iv] = sv * half[iv];
                    p
                };
                let mut quad = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
                if sign < 0.0 {
                    quad.reverse();
                }
                let idx: Vec<u32> = quad
                    .iter()
                    .map(|&(su, sv)| {
                        let p = corner(su, sv);
                        m.push(p, n, [p[iu] / scale, p[iv] / scale])
                    })
                    .collect();
                m.triangles.push([idx[0], idx[1], idx[2]]);
                m.triangles.push([idx[0], idx[2], idx[3]]);
            }
        }
        m
    }

    /// A horizontal square of half side `half` in the plane `z = 0`, facing up; texture
    /// axes x and y.
    pub fn ground(half: f64, scale: f64) -> Mesh {
        let mut m = Mesh::default();
        let n = Vector3::z();
        let idx: Vec<u32> = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .iter()
            .map(|&(x, y)| {
                m.push(
                    Vector3::new(x * half, y * half, 0.0),
                    n,
                    [x * half / scale, y * half / scale],
                )
            })
            .collect();
        m.triangles.push([idx[0], idx[1], idx[2]]);
        m.triangles.push([idx[0], idx[2], idx[3]]);
        m
    }

    /// A band of a sphere of radius `r` centred at `(0, 0, z0)`, polar angle from `theta0`
    /// to `theta1` in `rings` rings; texture `s = r phi`, `t = r theta + t0` (metres / scale).
    #[allow(clippy::too_many_arguments)]
    fn sphere_band(
        &mut self,
        r: f64,
        z0: f64,
        theta0: f64,
        theta1: f64,
        rings: usize,
        t0: f64,
        scale: f64,
    ) {
        let segs = SPHERE_SEGMENTS;
        let base = self.positions.len() as u32;
        for i in 0..=rings {
            let th = theta0 + (theta1 - theta0) * i as f64 / rings as f64;
            for j in 0..=segs {
                let ph = std::f64::consts::TAU * j as f64 / segs as f64;
                let n = Vector3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos());
                let p = n * r + Vector3::new(0.0, 0.0, z0);
                self.push(p, n, [r * ph / scale, (r * th + t0) / scale]);
            }
        }
        let row = (segs + 1) as u32;
        for i in 0..rings as u32 {
            for j in 0..segs as u32 {
                let a = base + i * row + j;
                let b = a + row;
                let (c, d) = (b + 1, a + 1);
                self.triangles.push([a, b, c]);
                self.triangles.push([a, c, d]);
            }
        }
    }

    /// A sphere of radius `r` centred at the origin.
    pub fn sphere(r: f64, scale: f64) -> Mesh {
        let mut m = Mesh::default();
        m.sphere_band(r, 0.0, 0.0, std::f64::consts::PI, SPHERE_RINGS, 0.0, scale);
        m
    }

    /// The side of a cylinder along z from `-h` to `h` (texture `s = r phi`, `t = z`).
    fn cylinder_side(&mut self, r: f64, h: f64, scale: f64) {
        let segs = CYLINDER_SEGMENTS;
        let base = self.positions.len() as u32;
        for j in 0..=segs {
            let ph = std::f64::consts::TAU * j as f64 / segs as f64;
            let n = Vector3::new(ph.cos(), ph.sin(), 0.0);
            for z in [-h, h] {
                self.push(
                    n * r + Vector3::new(0.0, 0.0, z),
                    n,
                    [r * ph / scale, z / scale],
                );
            }
        }
        for j in 0..segs as u32 {
            let a = base + 2 * j;
            let (d, b) = (a + 1, a + 2);
            let c = b + 1;
            self.triangles.push([a, b, c]);
            self.triangles.push([a, c, d]);
        }
    }

    /// A closed cylinder of radius `r` along z from `-h` to `h`.
    pub fn cylinder(r: f64, h: f64, scale: f64) -> Mesh {
        let mut m = Mesh::default();
        m.cylinder_side(r, h, scale);
        let segs = CYLINDER_SEGMENTS;
        for sign in [1.0, -1.0] {
            let n = Vector3::new(0.0, 0.0, sign);
            let c = m.push(Vector3::new(0.0, 0.0, sign * h), n, [0.0, 0.0]);
            let first = m.positions.len() as u32;
            for j in 0..segs {
                let ph = std::f64::consts::TAU * j as f64 / segs as f64;
                let p = Vector3::new(r * ph.cos(), r * ph.sin(), sign * h);
                m.push(p, n, [p.x / scale, p.y / scale]);
            }
            for j in 0..segs as u32 {
                let (a, b) = (first + j, first + (j + 1) % segs as u32);
                if sign > 0.0 {
                    m.triangles.push([c, a, b]);
                } else {
                    m.triangles.push([c, b, a]);
                }
            }
        }
        m
    }

    /// A capsule along z: the segment `[-h, h]` thickened by `r`.
    pub fn capsule(r: f64, h: f64, scale: f64) -> Mesh {
        use std::f64::consts::{FRAC_PI_2, PI};
        let mut m = Mesh::default();
        let half_rings = SPHERE_RINGS / 2;
        m.sphere_band(r, h, 0.0, FRAC_PI_2, half_rings, 0.0, scale);
        m.cylinder_side(r, h, scale);
        m.sphere_band(r, -h, FRAC_PI_2, PI, half_rings, 2.0 * h, scale);
        m
    }

    /// The mesh of a contact shape (`None` for the half-space, which is drawn as the
    /// ground).
    pub fn from_shape(shape: &Shape, scale: f64) -> Option<Mesh> {
        match *shape {
            Shape::HalfSpace => None,
            Shape::Box { half } => Some(Mesh::cuboid(&half, scale)),
            Shape::Sphere { radius } => Some(Mesh::sphere(radius, scale)),
            Shape::Cylinder {
                radius,
                half_length,
            } => Some(Mesh::cylinder(radius, half_length, scale)),
            Shape::Capsule {
                radius,
                half_length,
            } => Some(Mesh::capsule(radius, half_length, scale)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The signed volume from the divergence theorem is positive (outward winding) and
    /// close to the solid's.
    fn volume(m: &Mesh) -> f64 {
        m.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| m.positions[i as usize]);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    #[test]
    fn meshes_are_closed_outward_and_have_the_right_volume() {
        use std::f64::consts::PI;
        let b = Mesh::cuboid(&Vector3::new(0.5, 1.0, 1.5), 1.0);
        assert!((volume(&b) - 6.0).abs() < 1e-12);
        let s = Mesh::sphere(1.0, 1.0);
        let v = volume(&s);
        assert!(v > 0.95 * 4.0 / 3.0 * PI && v < 4.0 / 3.0 * PI, "{v}");
        let c = Mesh::cylinder(1.0, 1.0, 1.0);
        let v = volume(&c);
        assert!(v > 0.99 * 2.0 * PI && v < 2.0 * PI, "{v}");
        let k = Mesh::capsule(0.5, 1.0, 1.0);
        let exact = PI * 0.25 * 2.0 + 4.0 / 3.0 * PI * 0.125;
        let v = volume(&k);
        assert!(v > 0.97 * exact && v < exact, "{v}");
    }
}
