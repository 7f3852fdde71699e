//! A box room with two box obstacles, rendered analytically (shared by the bench and the
//! `insert_rate` example, which feeds the same frame to OctoMap via tools/check_octomap.py).

#![allow(dead_code)]

use nalgebra::{Isometry3, Matrix3, Rotation3, UnitQuaternion, Vector3};
use world::{Occupancy, OccupancyMap, PinholeIntrinsics};

/// Image size of the benchmark frame (VGA, as a Kinect / TUM RGB-D frame).
pub const W: usize = 640;
/// Image height.
pub const H: usize = 480;

/// TUM-like VGA intrinsics.
pub fn intrinsics() -> PinholeIntrinsics {
    PinholeIntrinsics {
        fx: 525.0,
        fy: 525.0,
        cx: 319.5,
        cy: 239.5,
    }
}

/// Boxes `[lo, hi]`: the room (its inside is free) first, then the obstacles. The walls are
/// offset from the voxel grid so that single- and double-precision end points fall in the
/// same voxels (OctoMap's point clouds are `float`).
pub fn boxes() -> [([f64; 3], [f64; 3]); 3] {
    let o = [0.0101, 0.0127, 0.0093];
    let shift = |(lo, hi): ([f64; 3], [f64; 3])| {
        (
            [lo[0] + o[0], lo[1] + o[1], lo[2] + o[2]],
            [hi[0] + o[0], hi[1] + o[1], hi[2] + o[2]],
        )
    };
    [
        shift(([0.0, 0.0, 0.0], [6.0, 5.0, 3.0])),
        shift(([4.2, 2.2, 0.0], [4.8, 2.8, 0.8])),
        shift(([1.0, 3.6, 0.0], [1.4, 4.4, 1.6])),
    ]
}

/// Distance along the unit ray `o + t d` to the first surface.
pub fn cast(o: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
    let b = boxes();
    let mut t_best = f64::INFINITY;
    for a in 0..3 {
        if d[a] > 0.0 {
            t_best = t_best.min((b[0].1[a] - o[a]) / d[a]);
        } else if d[a] < 0.0 {
            t_best = t_best.min((b[0].0[a] - o[a]) / d[a]);
        }
    }
    for (lo, hi) in &b[1..] {
        let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
        for a in 0..3 {
            if d[a].abs() < 1e-15 {
                if o[a] < lo[a] || o[a] > hi[a] {
                    t0 = f64::INFINITY;
                }
            } else {
                let (s0, s1) = ((lo[a] - o[a]) / d[a], (hi[a] - o[a]) / d[a]);
                t0 = t0.max(s0.min(s1));
                t1 = t1.min(s0.max(s1));
            }
        }
        if t0 <= t1 && t0 < t_best {
            t_best = t0;
        }
    }
    t_best
}

/// The benchmark camera: at the room's centre, 1.2 m high, yawed 0.3 rad, pitched down 0.35.
pub fn pose() -> Isometry3<f64> {
    let body = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.3)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), 0.35);
    let optical = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    Isometry3::from_parts(
        Vector3::new(3.0, 2.5, 1.2).into(),
        UnitQuaternion::from_matrix(&(body.matrix() * optical)),
    )
}

/// The depth image (z depth in the optical frame) of the room from `pose()`.
pub fn render() -> Vec<f32> {
    let k = intrinsics();
    let pose = pose();
    let o = pose.translation.vector;
    let mut depth = vec![0.0f32; W * H];
    for v in 0..H {
        for u in 0..W {
            let ray = Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
            let dir = pose.rotation * ray;
            let n = dir.norm();
            depth[v * W + u] = (cast(&o, &(dir / n)) / n) as f32;
        }
    }
    depth
}

/// How two maps of the same frame agree: over the voxels known in either, the fraction with
/// the same state, and the same for the occupied and the free voxels of `a`.
pub struct Agreement {
    /// Voxels known in either map.
    pub union: usize,
    /// Voxels with the same state in both.
    pub same: usize,
    /// Occupied voxels of `a`, and how many of them are occupied in `b`.
    pub occupied: (usize, usize),
    /// Free voxels of `a`, and how many of them are free in `b`.
    pub free: (usize, usize),
    /// Occupied voxels of `b`, and how many of them are occupied in `a`.
    pub occupied_b: (usize, usize),
}

impl std::fmt::Display for Agreement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "same state {:.2} % of {} voxels known in either; occupied of A in B {:.2} % of {}, \
             of B in A {:.2} % of {}; free of A in B {:.2} % of {}",
            100.0 * self.same as f64 / self.union.max(1) as f64,
            self.union,
            100.0 * self.occupied.1 as f64 / self.occupied.0.max(1) as f64,
            self.occupied.0,
            100.0 * self.occupied_b.1 as f64 / self.occupied_b.0.max(1) as f64,
            self.occupied_b.0,
            100.0 * self.free.1 as f64 / self.free.0.max(1) as f64,
            self.free.0,
        )
    }
}

/// The agreement of map `b` with map `a`.
pub fn agreement(a: &OccupancyMap, b: &OccupancyMap) -> Agreement {
    let mut r = Agreement {
        union: 0,
        same: 0,
        occupied: (0, 0),
        free: (0, 0),
        occupied_b: (0, 0),
    };
    a.for_each_known(|k, _| {
        let (sa, sb) = (a.state(k), b.state(k));
        r.union += 1;
        r.same += usize::from(sa == sb);
        match sa {
            Occupancy::Occupied => {
                r.occupied.0 += 1;
                r.occupied.1 += usize::from(sb == Occupancy::Occupied);
            }
            Occupancy::Free => {
                r.free.0 += 1;
                r.free.1 += usize::from(sb == Occupancy::Free);
            }
            Occupancy::Unknown => {}
        }
    });
    b.for_each_known(|k, _| {
        let sa = a.state(k);
        if sa == Occupancy::Unknown {
            r.union += 1;
        }
        if b.state(k) == Occupancy::Occupied {
            r.occupied_b.0 += 1;
            r.occupied_b.1 += usize::from(sa == Occupancy::Occupied);
        }
    });
    r
}
