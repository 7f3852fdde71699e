//! The projective update: each voxel of the camera's field of view is compared with the range
//! map (the paper's World Model Server, Stasse et al. 2008, sec. 5: "comparing the voxels in
//! the field of view with the range map"), instead of casting every ray.
//!
//! For every voxel whose block meets the viewing frustum, the voxel centre `c` is projected
//! into the depth image (nearest pixel). With that pixel's depth `d` (a valid reading):
//! - *occupied* when the pixel's measured point lies in the voxel (the ray mode's end voxel of
//!   that pixel) and is within the maximum range;
//! - *free* otherwise when `c` is in front of the measured surface (`z_c < d`) and within the
//!   maximum range;
//! - untouched when behind the surface, outside the image or on a pixel without a reading.
//!
//! The work is one projection per voxel of the frustum instead of one DDA step per voxel of
//! every ray (tens of rays per voxel at VGA and 2.5 cm), and the blocks are independent, so
//! it is spread over threads with no shared state. It is an approximation of the ray mode: a
//! voxel is judged by the one pixel its centre projects to, so voxels that some ray only
//! clips at a corner, or that are an end voxel of a pixel other than their own, can differ.
//! `cargo bench -p walkvision-world --bench insert` prints the agreement of the two modes on
//! the benchmark frame.

use nalgebra::{Isometry3, Vector3};
use rayon::prelude::*;

use crate::WorldError;
use crate::insert::{DepthImage, InsertOptions, InsertStats, Inserter, PinholeIntrinsics};
use crate::map::{BLOCK_BITS, BLOCK_EDGE, BLOCK_VOXELS, KEY_MAX, KEY_MIN, OccupancyMap};

/// The updates of one block found by the projective pass: free and occupied voxel bits.
#[derive(Clone, Copy, Debug)]
pub(crate) struct BlockUpdate {
    coord: [i32; 3],
    free: [u64; BLOCK_VOXELS / 64],
    occ: [u64; BLOCK_VOXELS / 64],
}

/// Edge of the depth tiles (px) whose bounds let whole blocks be judged at once.
const TILE: usize = 8;

/// Per tile of `TILE x TILE` pixels: the smallest and largest valid depth and whether every
/// pixel has a reading.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Tile {
    min: f32,
    max: f32,
    all_valid: bool,
}

/// The camera seen from a voxel: what each projection needs.
struct View<'a> {
    depth: &'a [f32],
    tiles: &'a [Tile],
    tiles_w: usize,
    width: usize,
    height: usize,
    k: PinholeIntrinsics,
    /// `camera_from_world`.
    cam: Isometry3<f64>,
    world_from_camera: Isometry3<f64>,
    /// Squared maximum range (m²), infinite when unlimited.
    max_range2: f64,
    max_z: f64,
    inv_res: f64,
    res: f64,
}

impl View<'_> {
    /// The update of the voxel `key` with centre `c` (camera frame): `Some(true)` occupied,
    /// `Some(false)` free, `None` untouched.
    #[inline]
    fn judge(&self, key: [i32; 3], c: &Vector3<f64>) -> Option<bool> {
        if c.z <= 0.0 {
            return None;
        }
        // Nearest pixel: `floor(x + 0.5)`, the conversion truncating non-negative values.
        let iz = 1.0 / c.z;
        let uf = self.k.fx * c.x * iz + self.k.cx + 0.5;
        let vf = self.k.fy * c.y * iz + self.k.cy + 0.5;
        if !(uf >= 0.0 && vf >= 0.0 && uf < self.width as f64 && vf < self.height as f64) {
            return None;
        }
        let (ui, vi) = (uf as usize, vf as usize);
        let d = f64::from(self.depth[vi * self.width + ui]);
        if d == 0.0 || d.is_infinite() {
            return None;
        }
        let (u, v) = (ui as f64, vi as f64);
        // Near the surface: is the pixel's measured point in this voxel?
        if (c.z - d).abs() <= self.res {
            let p = Vector3::new(
                (u - self.k.cx) / self.k.fx * d,
                (v - self.k.cy) / self.k.fy * d,
                d,
            );
            let w = self.world_from_camera * nalgebra::Point3::from(p);
            let pk = [0, 1, 2].map(|a| (w[a] * self.inv_res).floor() as i32);
            if pk == key {
                return (p.norm_squared() <= self.max_range2).then_some(true);
            }
        }
        (c.z < d && c.norm_squared() <= self.max_range2).then_some(false)
    }

    /// Whether a block (centre `c` in the camera frame, bounding radius `r`) can meet the
    /// frustum: in front of the camera, within the depth and range, inside the four side
    /// planes.
    fn block_visible(&self, c: &Vector3<f64>, r: f64) -> bool {
        if c.z + r <= 0.0 || c.z - r > self.max_z || c.norm() - r > self.max_range2.sqrt() {
            return false;
        }
        // Side planes through the optical centre and the image borders (pixel centres +- 0.5).
        let k = &self.k;
        let (u0, u1) = (-0.5 - k.cx, self.width as f64 - 0.5 - k.cx);
        let (v0, v1) = (-0.5 - k.cy, self.height as f64 - 0.5 - k.cy);
        let planes = [
            Vector3::new(k.fx, 0.0, -u0),
            Vector3::new(-k.fx, 0.0, u1),
            Vector3::new(0.0, k.fy, -v0),
            Vector3::new(0.0, -k.fy, v1),
        ];
        planes.iter().all(|n| n.dot(c) >= -r * n.norm())
    }
}

/// What the tiles say of a whole block.
enum BlockVerdict {
    /// Every voxel free.
    AllFree,
    /// No voxel updated.
    Untouched,
    /// Judge voxel by voxel.
    Voxels,
}

impl View<'_> {
    /// Judges a block from the projections of its corners (camera frame) and the depth
    /// tiles they cover: all free when it lies inside the image, within the range and more
    /// than a voxel in front of every reading it projects to; untouched when more than a
    /// voxel behind all of them. Either verdict is what [`View::judge`] gives each voxel.
    fn block_verdict(&self, corners: &[Vector3<f64>; 8]) -> BlockVerdict {
        let (mut u0, mut u1, mut v0, mut v1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        let (mut z0, mut z1, mut r2) = (f64::MAX, f64::MIN, 0.0f64);
        for c in corners {
            if c.z <= 0.0 {
                return BlockVerdict::Voxels;
            }
            let (u, v) = (
                self.k.fx * c.x / c.z + self.k.cx,
                self.k.fy * c.y / c.z + self.k.cy,
            );
            (u0, u1, v0, v1) = (u0.min(u), u1.max(u), v0.min(v), v1.max(v));
            (z0, z1, r2) = (z0.min(c.z), z1.max(c.z), r2.max(c.norm_squared()));
        }
        // Pixels the voxel centres can round to, one pixel of margin.
        let (pu0, pu1) = ((u0 - 0.5).floor() as i64, (u1 + 1.5).floor() as i64);
        let (pv0, pv1) = ((v0 - 0.5).floor() as i64, (v1 + 1.5).floor() as i64);
        let inside = pu0 >= 0 && pv0 >= 0 && pu1 < self.width as i64 && pv1 < self.height as i64;
        let clip = |a: i64, n: usize| a.clamp(0, n as i64 - 1) as usize / TILE;
        let (tu0, tu1) = (clip(pu0, self.width), clip(pu1, self.width));
        let (tv0, tv1) = (clip(pv0, self.height), clip(pv1, self.height));
        let (mut dmin, mut dmax, mut all_valid) = (f32::INFINITY, f32::NEG_INFINITY, true);
        for tv in tv0..=tv1 {
            for t in &self.tiles[tv * self.tiles_w + tu0..=tv * self.tiles_w + tu1] {
                dmin = dmin.min(t.min);
                dmax = dmax.max(t.max);
                all_valid &= t.all_valid;
            }
        }
        if z0 - self.res > f64::from(dmax) {
            return BlockVerdict::Untouched;
        }
        if inside && all_valid && r2 <= self.max_range2 && z1 + self.res < f64::from(dmin) {
            return BlockVerdict::AllFree;
        }
        BlockVerdict::Voxels
    }
}

impl Inserter {
    /// Inserts a depth image by comparing the voxels in the field of view with it (see the
    /// module [`project`](self) documentation), seen from `world_from_camera` as in
    /// [`Inserter::insert_depth`]. Same errors as that function; the map gets at most one
    /// update per voxel, as in the ray mode. `stats.rays` counts the valid readings.
    pub fn insert_depth_projected(
        &mut self,
        map: &mut OccupancyMap,
        depth: &DepthImage<'_>,
        intrinsics: &PinholeIntrinsics,
        world_from_camera: &Isometry3<f64>,
        options: &InsertOptions,
    ) -> Result<InsertStats, WorldError> {
        self.projected_update(map, depth, intrinsics, world_from_camera, options, true)
    }

    /// [`Inserter::insert_depth_projected`], with whole blocks judged from the depth tiles
    /// when `use_tiles` (else every voxel is projected: the tests compare the two).
    fn projected_update(
        &mut self,
        map: &mut OccupancyMap,
        depth: &DepthImage<'_>,
        intrinsics: &PinholeIntrinsics,
        world_from_camera: &Isometry3<f64>,
        options: &InsertOptions,
        use_tiles: bool,
    ) -> Result<InsertStats, WorldError> {
        let max_range = self.validate_depth(depth, intrinsics, world_from_camera, options)?;
        let (w, h) = (depth.width(), depth.height());
        let mut stats = InsertStats {
            dense: true,
            ..InsertStats::default()
        };
        let mut max_z = 0.0f64;
        let tiles_w = w.div_ceil(TILE);
        let mut tiles = std::mem::take(&mut self.tiles);
        tiles.clear();
        tiles.resize(
            tiles_w * h.div_ceil(TILE),
            Tile {
                min: f32::INFINITY,
                max: f32::NEG_INFINITY,
                all_valid: true,
            },
        );
        for (i, &d) in depth.data().iter().enumerate() {
            let tile = &mut tiles[(i / w / TILE) * tiles_w + (i % w) / TILE];
            if d == 0.0 || d.is_infinite() {
                stats.no_reading += 1;
                tile.all_valid = false;
                continue;
            }
            tile.min = tile.min.min(d);
            tile.max = tile.max.max(d);
            stats.rays += 1;
            let d = f64::from(d);
            max_z = max_z.max(d);
            if let Some(r) = max_range {
                let (u, v) = ((i % w) as f64, (i / w) as f64);
                let x = (u - intrinsics.cx) / intrinsics.fx;
                let y = (v - intrinsics.cy) / intrinsics.fy;
                if d * d * (x * x + y * y + 1.0) > r * r {
                    stats.clipped += 1;
                }
            }
        }
        if stats.rays == 0 {
            self.tiles = tiles;
            return Ok(stats);
        }
        let res = map.resolution();
        let max_range2 = max_range.map_or(f64::INFINITY, |r| r * r);
        if let Some(r) = max_range {
            max_z = max_z.min(r);
        }
        let view = View {
            depth: depth.data(),
            tiles: &tiles,
            tiles_w,
            width: w,
            height: h,
            k: *intrinsics,
            cam: world_from_camera.inverse(),
            world_from_camera: *world_from_camera,
            max_range2,
            max_z: max_z + res,
            inv_res: 1.0 / res,
            res,
        };
        // Key bounds: the frustum's apex and its four corners at the far depth, one voxel of
        // margin.
        let o = world_from_camera.translation.vector;
        let (mut lo, mut hi) = (o, o);
        let zf = max_z + res;
        for (u, v) in [(-0.5, -0.5), (w as f64 - 0.5, -0.5), (-0.5, h as f64 - 0.5)]
            .into_iter()
            .chain([(w as f64 - 0.5, h as f64 - 0.5)])
        {
            let p = Vector3::new(
                (u - intrinsics.cx) / intrinsics.fx * zf,
                (v - intrinsics.cy) / intrinsics.fy * zf,
                zf,
            );
            let q = world_from_camera * nalgebra::Point3::from(p);
            lo = lo.inf(&q.coords);
            hi = hi.sup(&q.coords);
        }
        let mut b_lo = [0i32; 3];
        let mut nb = [0usize; 3];
        for a in 0..3 {
            let (kl, kh) = ((lo[a] / res).floor() - 1.0, (hi[a] / res).floor() + 1.0);
            if kl < f64::from(KEY_MIN) || kh > f64::from(KEY_MAX) {
                return Err(WorldError::OutOfRange {
                    coordinate: if kl < f64::from(KEY_MIN) {
                        lo[a]
                    } else {
                        hi[a]
                    },
                });
            }
            b_lo[a] = (kl as i32) >> BLOCK_BITS;
            nb[a] = (((kh as i32) >> BLOCK_BITS) - b_lo[a] + 1) as usize;
        }
        // Camera-frame steps of one voxel along the world axes.
        let rot = view.cam.rotation.to_rotation_matrix();
        let step = [0, 1, 2].map(|a| rot.matrix().column(a) * res);
        let radius = res * f64::from(BLOCK_EDGE) * 3f64.sqrt() / 2.0;
        let edge = f64::from(BLOCK_EDGE);
        let mut updates = std::mem::take(&mut self.projected);
        updates.clear();
        updates.par_extend((0..nb[0] * nb[1] * nb[2]).into_par_iter().filter_map(|b| {
            let coord = [
                b_lo[0] + (b % nb[0]) as i32,
                b_lo[1] + ((b / nb[0]) % nb[1]) as i32,
                b_lo[2] + (b / (nb[0] * nb[1])) as i32,
            ];
            let corner = coord.map(|c| f64::from(c) * edge);
            let centre = nalgebra::Point3::new(
                (corner[0] + edge / 2.0) * res,
                (corner[1] + edge / 2.0) * res,
                (corner[2] + edge / 2.0) * res,
            );
            if !view.block_visible(&(view.cam * centre).coords, radius) {
                return None;
            }
            // Centre of the block's first voxel, camera frame.
            let first = view.cam
                * nalgebra::Point3::new(
                    (corner[0] + 0.5) * res,
                    (corner[1] + 0.5) * res,
                    (corner[2] + 0.5) * res,
                );
            let mut u = BlockUpdate {
                coord,
                free: [0; BLOCK_VOXELS / 64],
                occ: [0; BLOCK_VOXELS / 64],
            };
            let span = step.map(|s| s * edge);
            let c0 =
                view.cam * nalgebra::Point3::new(corner[0] * res, corner[1] * res, corner[2] * res);
            let corners = [0, 1, 2, 3, 4, 5, 6, 7].map(|i| {
                let mut c = c0.coords;
                for (a, s) in span.iter().enumerate() {
                    if i >> a & 1 == 1 {
                        c += s;
                    }
                }
                c
            });
            let verdict = if use_tiles {
                view.block_verdict(&corners)
            } else {
                BlockVerdict::Voxels
            };
            match verdict {
                BlockVerdict::Untouched => return None,
                BlockVerdict::AllFree => {
                    u.free = [u64::MAX; BLOCK_VOXELS / 64];
                    return Some(u);
                }
                BlockVerdict::Voxels => {}
            }
            let mut any = false;
            let n = BLOCK_EDGE as usize;
            for z in 0..n {
                for y in 0..n {
                    let row = first.coords + step[1] * y as f64 + step[2] * z as f64;
                    for x in 0..n {
                        let c = row + step[0] * x as f64;
                        let key = [
                            (coord[0] << BLOCK_BITS) + x as i32,
                            (coord[1] << BLOCK_BITS) + y as i32,
                            (coord[2] << BLOCK_BITS) + z as i32,
                        ];
                        if let Some(occupied) = view.judge(key, &c) {
                            let i = x | y << BLOCK_BITS | z << (2 * BLOCK_BITS);
                            let bits = if occupied { &mut u.occ } else { &mut u.free };
                            bits[i >> 6] |= 1 << (i & 63);
                            any = true;
                        }
                    }
                }
            }
            any.then_some(u)
        }));
        let model = map.model;
        for u in &updates {
            let bi = map.block_mut_index(u.coord);
            let block = &mut map.blocks[bi];
            for j in 0..BLOCK_VOXELS / 64 {
                for (bits, occupied) in [(u.free[j], false), (u.occ[j], true)] {
                    let mut bits = bits;
                    while bits != 0 {
                        let t = bits.trailing_zeros() as usize;
                        bits &= bits - 1;
                        let v = &mut block[j * 64 + t];
                        *v = model.update(*v, occupied);
                        if occupied {
                            stats.occupied_voxels += 1;
                        } else {
                            stats.free_voxels += 1;
                        }
                    }
                }
            }
        }
        self.projected = updates;
        self.tiles = tiles;
        Ok(stats)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::{MapParams, Occupancy};
    use nalgebra::{Point3, UnitQuaternion};

    const W: usize = 160;
    const H: usize = 120;

    /// A camera at (0.01, 0.02, 1.0) looking along +x at a wall 2.3 m away and a box in
    /// front of it, some pixels without a reading.
    fn scene() -> (Vec<f32>, PinholeIntrinsics, Isometry3<f64>) {
        let (w, h) = (W, H);
        let k = PinholeIntrinsics {
            fx: 130.0,
            fy: 130.0,
            cx: 79.5,
            cy: 59.5,
        };
        let mut depth = vec![2.3f32; w * h];
        for v in 30..90 {
            for u in 50..110 {
                depth[v * w + u] = 1.37;
            }
        }
        for u in 0..w {
            depth[12 * w + u] = 0.0;
        }
        // Optical frame (z forward, x right, y down) looking along world +x.
        let rot = UnitQuaternion::from_matrix(&nalgebra::Matrix3::new(
            0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
        ));
        let pose = Isometry3::from_parts(Vector3::new(0.01, 0.02, 1.0).into(), rot);
        (depth, k, pose)
    }

    #[test]
    fn projective_mode_sees_the_surfaces_and_agrees_with_the_rays() {
        let (depth, k, pose) = scene();
        let img = DepthImage::new(W, H, &depth).unwrap();
        let opts = InsertOptions::default();
        let mut ins = Inserter::new();
        let mut proj = OccupancyMap::new(MapParams::default()).unwrap();
        let s = ins
            .insert_depth_projected(&mut proj, &img, &k, &pose, &opts)
            .unwrap();
        assert_eq!((s.rays, s.no_reading), (W * (H - 1), W));
        let mut rays = OccupancyMap::new(MapParams::default()).unwrap();
        ins.insert_depth(&mut rays, &img, &k, &pose, &opts).unwrap();
        // The box face seen by the optical axis, and the free space before it.
        let on_box = Point3::new(0.01 + 1.37 + 0.001, 0.02, 1.0);
        assert_eq!(proj.state_at(&on_box), Occupancy::Occupied);
        assert_eq!(proj.state_at(&Point3::new(0.8, 0.02, 1.0)), Occupancy::Free);
        assert_eq!(
            proj.state_at(&Point3::new(1.9, 0.02, 1.0)),
            Occupancy::Unknown
        );
        let (mut same, mut union) = (0usize, 0usize);
        rays.for_each_known(|key, _| {
            union += 1;
            same += usize::from(rays.state(key) == proj.state(key));
        });
        proj.for_each_known(|key, _| union += usize::from(rays.state(key) == Occupancy::Unknown));
        assert!(same as f64 >= 0.9 * union as f64, "{same} of {union}");
    }

    #[test]
    fn block_verdicts_equal_the_voxel_by_voxel_judgement() {
        let (depth, k, pose) = scene();
        let img = DepthImage::new(W, H, &depth).unwrap();
        for max_range in [Some(5.0), Some(1.6), None] {
            let opts = InsertOptions { max_range };
            let mut ins = Inserter::new();
            let mut a = OccupancyMap::new(MapParams::default()).unwrap();
            let mut b = OccupancyMap::new(MapParams::default()).unwrap();
            let sa = ins
                .projected_update(&mut a, &img, &k, &pose, &opts, true)
                .unwrap();
            let sb = ins
                .projected_update(&mut b, &img, &k, &pose, &opts, false)
                .unwrap();
            assert_eq!(sa, sb);
            assert!(a == b, "{max_range:?}");
        }
    }

    #[test]
    fn projective_mode_refuses_a_nan_depth() {
        let (mut depth, k, pose) = scene();
        depth[100] = f32::NAN;
        let img = DepthImage::new(W, H, &depth).unwrap();
        let mut map = OccupancyMap::new(MapParams::default()).unwrap();
        let e = Inserter::new()
            .insert_depth_projected(&mut map, &img, &k, &pose, &InsertOptions::default())
            .unwrap_err();
        assert!(e.to_string().contains("(100, 0)"), "{e}");
        assert!(map.is_empty());
    }
}
