//! [`LegCollision`]: distance between the legs' collision geometry and an obstacle box
//! (parry3d-f64, GJK/EPA on the exact shapes).
//!
//! The legs' geometries are the model's [`GeometryRole::Collision`] objects carried by the
//! joints of the subtrees of the two hip joints; each is placed at
//! `data.omi[parent_joint] * placement` (forward kinematics must have been run on `data`).

use parry3d_f64::math::{Pose, Rotation, Vector};
use parry3d_f64::query;
use parry3d_f64::shape::{Ball, Capsule, Cuboid, Cylinder, Shape};

use model::{Data, GeometryRole, Model, Se3, Shape as ModelShape};

use super::{Obstacle, StepOverError};

#[derive(Clone, Debug)]
enum LinkShape {
    Cuboid(Cuboid),
    Cylinder(Cylinder),
    Ball(Ball),
    Capsule(Capsule),
}

impl LinkShape {
    fn shape(&self) -> &dyn Shape {
        match self {
            LinkShape::Cuboid(s) => s,
            LinkShape::Cylinder(s) => s,
            LinkShape::Ball(s) => s,
            LinkShape::Capsule(s) => s,
        }
    }
}

#[derive(Clone, Debug)]
struct LinkGeometry {
    link: String,
    joint: usize,
    /// Placement in the joint frame, with parry's y-axis convention for cylinders folded in.
    placement: Se3,
    shape: LinkShape,
}

/// Convert a model placement to a parry pose.
pub fn to_pose(m: &Se3) -> Pose {
    let q = nalgebra::UnitQuaternion::from_matrix(&m.rot);
    Pose::from_parts(
        Vector::new(m.trans.x, m.trans.y, m.trans.z),
        Rotation::from_xyzw(q.i, q.j, q.k, q.w),
    )
}

/// The legs' collision geometry, and the obstacle box.
#[derive(Clone, Debug)]
pub struct LegCollision {
    links: Vec<LinkGeometry>,
}

/// The smallest distance found by [`LegCollision::min_distance`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Clearance {
    /// Distance (m); 0 when touching or penetrating.
    pub distance: f64,
    /// Index of the geometry (see [`LegCollision::link_name`]).
    pub geometry: usize,
}

impl LegCollision {
    /// Collect the collision geometries under the hip joints `hips` (e.g. `RLEG_JOINT0`,
    /// `LLEG_JOINT0`).
    pub fn new(model: &Model, hips: &[&str]) -> Result<Self, StepOverError> {
        let mut links = Vec::new();
        for hip in hips {
            let j0 = model.joint_id(hip).ok_or_else(|| {
                StepOverError::Model(model::ModelError::UnknownName {
                    what: "joint",
                    name: (*hip).to_string(),
                })
            })?;
            let last = model.subtree_last[j0];
            for g in &model.geometries {
                if g.role != GeometryRole::Collision || g.parent_joint < j0 || g.parent_joint > last
                {
                    continue;
                }
                let (shape, fix) = match &g.shape {
                    ModelShape::Box { size } => (
                        LinkShape::Cuboid(Cuboid::new(Vector::new(
                            0.5 * size.x,
                            0.5 * size.y,
                            0.5 * size.z,
                        ))),
                        false,
                    ),
                    ModelShape::Cylinder { radius, length } => (
                        LinkShape::Cylinder(Cylinder::new(0.5 * length, *radius)),
                        true,
                    ),
                    ModelShape::Sphere { radius } => (LinkShape::Ball(Ball::new(*radius)), false),
                    ModelShape::Capsule { radius, length } => (
                        LinkShape::Capsule(Capsule::new_z(0.5 * length, *radius)),
                        false,
                    ),
                    ModelShape::Mesh { .. } => continue,
                };
                // parry's cylinders lie along y; the URDF's along z: rotate +90° about x.
                let placement = if fix {
                    let rx = nalgebra::Rotation3::from_axis_angle(
                        &nalgebra::Vector3::x_axis(),
                        std::f64::consts::FRAC_PI_2,
                    );
                    g.placement
                        .mul(&Se3::new(*rx.matrix(), nalgebra::Vector3::zeros()))
                } else {
                    g.placement
                };
                links.push(LinkGeometry {
                    link: g.link.clone(),
                    joint: g.parent_joint,
                    placement,
                    shape,
                });
            }
        }
        if links.is_empty() {
            return Err(StepOverError::Param {
                name: "collision geometry",
                value: 0.0,
                message: "the legs have no collision geometry".into(),
            });
        }
        Ok(Self { links })
    }

    /// Number of geometries.
    pub fn len(&self) -> usize {
        self.links.len()
    }

    /// Whether there is no geometry (never, after [`LegCollision::new`]).
    pub fn is_empty(&self) -> bool {
        self.links.is_empty()
    }

    /// The link carrying geometry `i`.
    pub fn link_name(&self, i: usize) -> &str {
        &self.links[i].link
    }

    /// World pose of geometry `i` (parry convention) given forward kinematics in `data`.
    pub fn pose(&self, data: &Data, i: usize) -> Pose {
        let l = &self.links[i];
        to_pose(&data.omi[l.joint].mul(&l.placement))
    }

    /// Smallest distance between the legs and the box `obstacle` (its real size; the
    /// margin is ignored) standing on the floor at `ground_z`.
    pub fn min_distance(&self, data: &Data, obstacle: &Obstacle, ground_z: f64) -> Clearance {
        let b = Cuboid::new(Vector::new(
            0.5 * obstacle.width,
            0.5 * obstacle.length,
            0.5 * obstacle.height,
        ));
        let pb = to_pose(&obstacle.centre(ground_z));
        let mut best = Clearance {
            distance: f64::INFINITY,
            geometry: 0,
        };
        for (i, l) in self.links.iter().enumerate() {
            let p = to_pose(&data.omi[l.joint].mul(&l.placement));
            let d = query::distance(&p, l.shape.shape(), &pb, &b)
                .map(|r| r.distance)
                .unwrap_or(0.0);
            if d < best.distance {
                best = Clearance {
                    distance: d,
                    geometry: i,
                };
            }
        }
        best
    }

    /// Side-view outline (x, z) of geometry `i`: the corners of its bounding box projected
    /// on the x-z plane, as a convex polygon (for plots).
    pub fn side_outline(&self, data: &Data, i: usize) -> Vec<(f64, f64)> {
        let l = &self.links[i];
        let m = data.omi[l.joint].mul(&l.placement);
        let h = match &l.shape {
            LinkShape::Cuboid(c) => {
                nalgebra::Vector3::new(c.half_extents.x, c.half_extents.y, c.half_extents.z)
            }
            LinkShape::Cylinder(c) => nalgebra::Vector3::new(c.radius, c.half_height, c.radius),
            LinkShape::Ball(b) => nalgebra::Vector3::new(b.radius, b.radius, b.radius),
            LinkShape::Capsule(c) => {
                let r = c.radius;
                nalgebra::Vector3::new(r, r, c.half_height() + r)
            }
        };
        let mut pts = Vec::with_capacity(8);
        for sx in [-1.0, 1.0] {
            for sy in [-1.0, 1.0] {
                for sz in [-1.0, 1.0] {
                    let p = m.act_point(&nalgebra::Vector3::new(sx * h.x, sy * h.y, sz * h.z));
                    pts.push((p.x, p.z));
                }
            }
        }
        convex_hull(pts)
    }
}

fn convex_hull(mut p: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    p.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut h: Vec<(f64, f64)> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = h.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in iter {
            while h.len() >= start + 2 && cross(h[h.len() - 2], h[h.len() - 1], q) <= 0.0 {
                h.pop();
            }
            h.push(q);
        }
        h.pop();
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_conversion_and_hull() {
        let r = nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 1.1);
        let m = Se3::new(*r.matrix(), nalgebra::Vector3::new(0.1, 0.2, 0.3));
        let p = to_pose(&m);
        let v = p.transform_point(Vector::new(0.4, -0.5, 0.6));
        let w = m.act_point(&nalgebra::Vector3::new(0.4, -0.5, 0.6));
        assert!(
            (v.x - w.x).abs() < 1e-12 && (v.y - w.y).abs() < 1e-12 && (v.z - w.z).abs() < 1e-12
        );
        let h = convex_hull(vec![
            (0.0, 0.0),
            (1.0, 0.0),
            (1.0, 1.0),
            (0.0, 1.0),
            (0.5, 0.5),
        ]);
        assert_eq!(h.len(), 4);
    }
}
