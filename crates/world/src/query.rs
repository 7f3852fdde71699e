//! Queries: ray casts, camera frustums and the 2-D walking projection.

use std::ops::ControlFlow;

use nalgebra::{Isometry3, Point3, Vector3};

use crate::WorldError;
use crate::insert::{PinholeIntrinsics, walk_voxels};
use crate::map::{BLOCK_BITS, Occupancy, OccupancyMap, VoxelKey, split_key};

/// The first occupied voxel along a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayHit {
    /// Key of the occupied voxel.
    pub key: VoxelKey,
    /// Its centre (m).
    pub center: Point3<f64>,
    /// Distance from the ray origin to the voxel centre (m).
    pub distance: f64,
}

/// Camera frustum for [`OccupancyMap::frustum_voxels`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frustum {
    /// Intrinsics of the camera.
    pub intrinsics: PinholeIntrinsics,
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// Pose of the optical frame (x right, y down, z forward) in the world.
    pub world_from_camera: Isometry3<f64>,
    /// Nearest depth (m).
    pub near: f64,
    /// Farthest depth (m).
    pub far: f64,
}

/// Voxels whose centres lie in a frustum, by state.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrustumVoxels {
    /// Unknown voxels (what a next view would explore), sorted.
    pub unknown: Vec<VoxelKey>,
    /// Occupied voxels, sorted.
    pub occupied: Vec<VoxelKey>,
    /// Number of free voxels.
    pub free: usize,
}

/// A 2-D grid in the world's x-y plane. Cell `(i, j)` (column `i` along x, row `j` along y)
/// covers `[x0 + i r, x0 + (i + 1) r) x [y0 + j r, y0 + (j + 1) r)`; `cells[j * width + i]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid2d {
    /// World x of the grid's lower-left corner (m).
    pub x0: f64,
    /// World y of the grid's lower-left corner (m).
    pub y0: f64,
    /// Cell edge (m).
    pub resolution: f64,
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// Cell states, row-major from the lowest y.
    pub cells: Vec<Occupancy>,
}

impl Grid2d {
    /// The state of cell `(i, j)`.
    pub fn get(&self, i: usize, j: usize) -> Occupancy {
        self.cells[j * self.width + i]
    }

    /// The cell containing world point `(x, y)`, if inside.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let i = ((x - self.x0) / self.resolution).floor();
        let j = ((y - self.y0) / self.resolution).floor();
        (i >= 0.0 && j >= 0.0 && (i as usize) < self.width && (j as usize) < self.height)
            .then_some((i as usize, j as usize))
    }

    /// Number of cells in each state `(occupied, free, unknown)`.
    pub fn counts(&self) -> (usize, usize, usize) {
        let mut c = (0, 0, 0);
        for s in &self.cells {
            match s {
                Occupancy::Occupied => c.0 += 1,
                Occupancy::Free => c.1 += 1,
                Occupancy::Unknown => c.2 += 1,
            }
        }
        c
    }
}

impl OccupancyMap {
    /// Casts a ray from `origin` along `direction` (any non-zero length) up to `max_range` (m)
    /// and returns the first occupied voxel. With `stop_at_unknown`, an unknown voxel ends the
    /// cast without a hit (the ray cannot see further), as OctoMap's `castRay` with
    /// `ignoreUnknownCells = false`.
    pub fn cast_ray(
        &self,
        origin: &Point3<f64>,
        direction: &Vector3<f64>,
        max_range: f64,
        stop_at_unknown: bool,
    ) -> Result<Option<RayHit>, WorldError> {
        let n = direction.norm();
        if !(n.is_finite() && n > 0.0 && origin.coords.iter().all(|c| c.is_finite())) {
            return Err(WorldError::InvalidRay {
                origin: [origin.x, origin.y, origin.z],
                direction: [direction.x, direction.y, direction.z],
            });
        }
        if !(max_range.is_finite() && max_range > 0.0) {
            return Err(WorldError::InvalidParameter {
                name: "max_range",
                value: max_range,
            });
        }
        let end = origin + direction * (max_range / n);
        self.key_of(origin)
            .zip(self.key_of(&end))
            .ok_or(WorldError::OutOfRange {
                coordinate: end.coords.amax(),
            })?;
        let inv = 1.0 / self.resolution();
        let flow = walk_voxels(
            [origin.x * inv, origin.y * inv, origin.z * inv],
            [end.x * inv, end.y * inv, end.z * inv],
            |k, _| {
                let key = VoxelKey::new(k[0], k[1], k[2]);
                match self.state(key) {
                    Occupancy::Occupied => ControlFlow::Break(Some(key)),
                    Occupancy::Unknown if stop_at_unknown => ControlFlow::Break(None),
                    _ => ControlFlow::Continue(()),
                }
            },
        );
        Ok(match flow {
            ControlFlow::Break(Some(key)) => {
                let center = self.center_of(key);
                Some(RayHit {
                    key,
                    center,
                    distance: (center - origin).norm(),
                })
            }
            _ => None,
        })
    }

    /// The unknown and occupied voxels whose centres project into the image with a depth in
    /// `[near, far]`.
    pub fn frustum_voxels(&self, f: &Frustum) -> Result<FrustumVoxels, WorldError> {
        f.intrinsics.validate()?;
        if !(f.near >= 0.0 && f.far > f.near && f.far.is_finite()) {
            return Err(WorldError::InvalidParameter {
                name: "frustum far (must exceed near >= 0)",
                value: f.far,
            });
        }
        let k = &f.intrinsics;
        let (w, h) = (f.width as f64, f.height as f64);
        // Frustum corners (pixel-area corners at -0.5 and w - 0.5) at near and far.
        let mut lo = Point3::new(f64::MAX, f64::MAX, f64::MAX);
        let mut hi = Point3::new(f64::MIN, f64::MIN, f64::MIN);
        for d in [f.near, f.far] {
            for (u, v) in [
                (-0.5, -0.5),
                (w - 0.5, -0.5),
                (-0.5, h - 0.5),
                (w - 0.5, h - 0.5),
            ] {
                let p = f.world_from_camera
                    * Point3::new((u - k.cx) / k.fx * d, (v - k.cy) / k.fy * d, d);
                lo = lo.inf(&p);
                hi = hi.sup(&p);
            }
        }
        let (klo, khi) = self
            .key_of(&lo)
            .zip(self.key_of(&hi))
            .ok_or(WorldError::OutOfRange {
                coordinate: hi.coords.amax().max(-lo.coords.amin()),
            })?;
        let camera_from_world = f.world_from_camera.inverse();
        let mut out = FrustumVoxels::default();
        let mut cached: Option<([i32; 3], Option<usize>)> = None;
        for z in klo.z..=khi.z {
            for y in klo.y..=khi.y {
                for x in klo.x..=khi.x {
                    let key = VoxelKey::new(x, y, z);
                    let p = camera_from_world * self.center_of(key);
                    if p.z < f.near || p.z > f.far {
                        continue;
                    }
                    let u = k.fx * p.x / p.z + k.cx;
                    let v = k.fy * p.y / p.z + k.cy;
                    if !(u >= -0.5 && u < w - 0.5 && v >= -0.5 && v < h - 0.5) {
                        continue;
                    }
                    let (b, i) = split_key(key);
                    let bi = match cached {
                        Some((cb, bi)) if cb == b => bi,
                        _ => {
                            let bi = self.index.get(&b).map(|&i| i as usize);
                            cached = Some((b, bi));
                            bi
                        }
                    };
                    let state =
                        bi.map_or(Occupancy::Unknown, |bi| self.classify(self.blocks[bi][i]));
                    match state {
                        Occupancy::Unknown => out.unknown.push(key),
                        Occupancy::Occupied => out.occupied.push(key),
                        Occupancy::Free => out.free += 1,
                    }
                }
            }
        }
        out.unknown.sort_unstable();
        out.occupied.sort_unstable();
        Ok(out)
    }

    /// Projects the map onto the floor plane for walking: a cell is occupied when any voxel of
    /// its column with centre height in `[z_min, z_max]` is occupied, free when none is and at
    /// least one is free, unknown otherwise. Set `z_min` just above the floor (e.g. one or two
    /// voxels) so the floor itself is not an obstacle, and `z_max` at the robot's height. The
    /// grid spans the x-y bounds of the known voxels, at the map's resolution.
    pub fn project_2d(&self, z_min: f64, z_max: f64) -> Result<Grid2d, WorldError> {
        let mut g = Grid2d {
            x0: 0.0,
            y0: 0.0,
            resolution: self.resolution(),
            width: 0,
            height: 0,
            cells: Vec::new(),
        };
        self.project_2d_into(z_min, z_max, &mut g)?;
        Ok(g)
    }

    /// [`Self::project_2d`] into an existing grid, reusing its cell buffer (no allocation once
    /// the buffer has held a grid as large). On error the grid is left as it was.
    pub fn project_2d_into(
        &self,
        z_min: f64,
        z_max: f64,
        out: &mut Grid2d,
    ) -> Result<(), WorldError> {
        if !(z_min.is_finite() && z_max.is_finite() && z_max >= z_min) {
            return Err(WorldError::InvalidParameter {
                name: "z_max (must be finite and >= z_min)",
                value: z_max,
            });
        }
        let r = self.resolution();
        let Some((lo, hi)) = self.key_bounds(false) else {
            return Err(WorldError::EmptyMap);
        };
        let width = (hi.x - lo.x + 1) as usize;
        let height = (hi.y - lo.y + 1) as usize;
        let cells = &mut out.cells;
        cells.clear();
        cells.resize(width * height, Occupancy::Unknown);
        let edge = 1i32 << BLOCK_BITS;
        for (b, block) in self.coords.iter().zip(&self.blocks) {
            let bz0 = f64::from(b[2] * edge) * r;
            if bz0 > z_max || bz0 + f64::from(edge) * r < z_min {
                continue;
            }
            for (i, &v) in block.iter().enumerate() {
                if v.is_nan() {
                    continue;
                }
                let key = crate::map::join_key(*b, i);
                let zc = (f64::from(key.z) + 0.5) * r;
                if zc < z_min || zc > z_max {
                    continue;
                }
                let c = &mut cells[(key.y - lo.y) as usize * width + (key.x - lo.x) as usize];
                match self.classify(v) {
                    Occupancy::Occupied => *c = Occupancy::Occupied,
                    Occupancy::Free if *c == Occupancy::Unknown => *c = Occupancy::Free,
                    _ => {}
                }
            }
        }
        out.x0 = f64::from(lo.x) * r;
        out.y0 = f64::from(lo.y) * r;
        out.resolution = r;
        out.width = width;
        out.height = height;
        Ok(())
    }
}
