//! World model: a 3-D occupancy map built from range data (the paper's World Model Server,
//! Stasse et al. 2008, sec. 5), with OctoMap's sensor model and file format.
//!
//! # Model
//!
//! Each voxel (edge [`MapParams::resolution`], default 2.5 cm) holds the log-odds
//! `l = ln(p / (1 - p))` of being occupied, unknown until first observed. A range reading from
//! sensor origin `o` to end point `e` is a ray: every voxel it crosses before `e`'s voxel gets
//! a miss, `l += ln(0.4 / 0.6) = -0.405`; `e`'s voxel gets a hit, `l += ln(0.7 / 0.3) =
//! 0.847`; then `l` is clamped to `[ln(0.1192 / 0.8808), ln(0.971 / 0.029)] = [-2.0, 3.51]`.
//! A voxel is occupied when `l >= ln(0.5 / 0.5) = 0` (OctoMap's `isNodeOccupied`), free when
//! below. Rays longer than [`InsertOptions::max_range`] are cut there and give misses only.
//! Within one frame each voxel is updated once, a hit winning over misses (OctoMap's
//! `computeUpdate`). Voxel keys follow OctoMap: `floor(x / res)`, 16 bits per axis centred on
//! the origin, so maps span ±819 m at 2.5 cm.
//!
//! Rays are traversed with the 3-D DDA of Amanatides and Woo (1987) ([`ray_keys`]). Depth
//! images are in the optical frame (x right, y down, z forward) with pinhole intrinsics;
//! poses are `world_from_sensor` [`nalgebra::Isometry3`].
//!
//! # Storage, and why
//!
//! Voxels live in hashed dense blocks of 8³ `f32` log-odds (`NaN` = unknown). Insertion casts
//! all rays of a frame in parallel into a dense per-frame bit set (free, occupied) over the
//! frame's key bounding box, block-major so that each map block is looked up once per frame;
//! the set union makes the result independent of the thread count. OctoMap's octree is only
//! built when writing a `.bt` ([`write_bt`]). The choice was measured on a 640 x 480 depth
//! frame of a 6 x 5 x 3 m room, rays 1.1-3.8 m deep, max range 4 m, 2.5 cm, on the 2-core
//! x86_64 VM shared with other builds (load average 15-20, so absolute times are several
//! times those of an idle machine; `cargo bench -p walkvision-world --bench insert` and
//! `tools/check_octomap.py rate`):
//!
//! | storage / per-frame deduplication                      | one frame | vs OctoMap (same run) |
//! |--------------------------------------------------------|-----------|-----------------------|
//! | hashed 8³ blocks + dense bit set, 2 threads (used)     | 0.70-0.82 s | 8.0x                |
//! | hashed 8³ blocks + hashed key set (`HashMap`), 1 thread | 30 s     | 0.2x                  |
//! | OctoMap 1.10 octree, `insertPointCloud` (Python binding) | 5.7 s   | 1x                    |
//!
//! A per-voxel hash lookup per ray step (OctoMap's `KeySet`, or our hashed fallback) costs
//! tens of nanoseconds; a bit test in a cache-resident dense set costs a few, and the octree
//! descent per update that OctoMap then pays is replaced by one hash lookup per 512 voxels.
//! On the same cloud the two maps are identical (occupied and free voxel sets, Jaccard 1.0).
//!
//! # Two update modes
//!
//! The ray mode above ([`Inserter::insert_depth`], [`Inserter::insert_points`]) is OctoMap's
//! and equals it voxel for voxel. It walks every ray, so one VGA frame costs some 60 M DDA
//! steps, most of them in voxels near the camera that tens of rays cross: about 0.2 s of CPU
//! (both threads) on the benchmark frame. [`Inserter::insert_depth_projected`] is the update
//! the paper describes, "comparing the voxels in the field of view with the range map": each
//! voxel of the frustum is projected into the depth image, free in front of the reading,
//! occupied when the pixel's measured point is in it, and whole 8³ blocks are judged at once
//! from the depth bounds of 8 x 8-pixel tiles ([`project`]). On the benchmark frame it takes
//! 16-18 ms of CPU for both threads (47-90 ms wall with the machine's load average at 12)
//! and gives 96.1 % of the voxels known in either map the same state as the ray mode (every
//! voxel it calls occupied is occupied in the ray mode, which has 6 % more occupied voxels:
//! end voxels of pixels other than the voxel's own). Use the ray mode where the map must be
//! OctoMap's, the projective mode where the frame rate matters.
//!
//! In the ray mode, most voxels in front of the surfaces are judged instead of walked: the
//! rays are binned by direction (the depth camera's pixels, or a view derived from a cloud),
//! each ray is walked only near the origin and over its last stretch (from the depth of the
//! nearest surface of its 8 x 4-bin tile), and the voxels the walks skip are judged in an
//! octree pass over the 8^3 blocks: a cube is skipped when no ray skips it, proved free whole
//! when the ray of each voxel centre's bin passes within 0.45 voxel of the centre and ends
//! beyond the cube, and otherwise split, down to single voxels, which a box test against the
//! rays of their bins decides (undecided cases walk that ray). The map is the same as walking
//! every ray (tested on 18 frames and their clouds); [`Inserter::set_near_field`] switches it
//! off.
//!
//! # Files
//!
//! [`write_bt`] / [`read_bt`]: OctoMap binary trees, read by octovis, `octomap_server`, RViz
//! and OctoMap's own library (`tools/check_octomap.py`). [`write_ply`]: occupied voxel
//! centres. [`grid_png`]: the 2-D walking projection ([`OccupancyMap::project_2d`]).
//!
//! ```
//! use world::{DepthImage, InsertOptions, Inserter, MapParams, Occupancy, OccupancyMap,
//!             PinholeIntrinsics};
//! use nalgebra::{Isometry3, Point3};
//!
//! let mut map = OccupancyMap::new(MapParams::default())?;
//! // A 4 x 3 camera looking along +z at a wall 2 m away.
//! let depth = vec![2.0f32; 12];
//! let image = DepthImage::new(4, 3, &depth)?;
//! let k = PinholeIntrinsics { fx: 4.0, fy: 4.0, cx: 1.5, cy: 1.0 };
//! let stats = Inserter::new().insert_depth(
//!     &mut map, &image, &k, &Isometry3::identity(), &InsertOptions::default())?;
//! assert_eq!(stats.rays, 12);
//! // Pixel (2, 1) sees the wall at (0.25, 0, 2); its ray crosses (0.12, 0, 0.96).
//! assert_eq!(map.state_at(&Point3::new(0.25, 0.0, 2.01)), Occupancy::Occupied);
//! assert_eq!(map.state_at(&Point3::new(0.12, 0.0, 0.96)), Occupancy::Free);
//! assert_eq!(map.state_at(&Point3::new(0.0, 1.0, 1.0)), Occupancy::Unknown);
//! # Ok::<(), world::WorldError>(())
//! ```

#![warn(missing_docs)]

mod bt;
mod export;
mod insert;
mod map;
mod near;
pub mod project;
mod query;

pub use bt::{BT_HEADER, DEFAULT_MAX_READ_VOXELS, TreeStats, read_bt, tree_stats, write_bt};
pub use export::{PlyFormat, grid_png, write_ply};
pub use insert::{DepthImage, InsertOptions, InsertStats, Inserter, PinholeIntrinsics, ray_keys};
pub use map::{
    BLOCK_EDGE, KEY_MAX, KEY_MIN, MapParams, Occupancy, OccupancyMap, VoxelCounts, VoxelKey,
    log_odds, probability,
};
pub use query::{Frustum, FrustumVoxels, Grid2d, RayHit};

/// Errors of the world model.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WorldError {
    /// A parameter is out of its domain.
    #[error("invalid parameter {name} = {value}")]
    InvalidParameter {
        /// Which parameter.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// The depth buffer does not match the image size.
    #[error("depth image {width} x {height} needs {} values, got {len}", width * height)]
    DepthSize {
        /// Width (px).
        width: usize,
        /// Height (px).
        height: usize,
        /// Values given.
        len: usize,
    },
    /// A depth value is NaN or negative.
    #[error("invalid depth {value} at pixel (u, v) = ({u}, {v}): NaN or negative")]
    InvalidDepth {
        /// Column.
        u: usize,
        /// Row.
        v: usize,
        /// The value.
        value: f32,
    },
    /// A point of a cloud is not finite.
    #[error("point {index} of the cloud is not finite: {point:?}")]
    InvalidPoint {
        /// Index in the cloud.
        index: usize,
        /// The point.
        point: [f64; 3],
    },
    /// A pose is not finite.
    #[error("sensor pose is not finite (translation {translation:?})")]
    InvalidPose {
        /// Its translation.
        translation: [f64; 3],
    },
    /// A ray query with a zero or non-finite direction or origin.
    #[error("invalid ray: origin {origin:?}, direction {direction:?}")]
    InvalidRay {
        /// Origin.
        origin: [f64; 3],
        /// Direction.
        direction: [f64; 3],
    },
    /// A coordinate beyond the 16-bit key range of the map.
    #[error("coordinate {coordinate} m is outside the map's key range (±32768 voxels)")]
    OutOfRange {
        /// The coordinate (m).
        coordinate: f64,
    },
    /// The map has no known voxel.
    #[error("the map is empty (no voxel observed)")]
    EmptyMap,
    /// A size does not fit the format.
    #[error("size {0} is too large for the format")]
    TooLarge(usize),
    /// A malformed `.bt` file.
    #[error("bad OctoMap .bt: {0}")]
    BadBt(String),
    /// PNG encoding failed.
    #[error("PNG encoding: {0}")]
    Png(String),
    /// Reading or writing failed.
    #[error("I/O: {0}")]
    Io(#[from] std::io::Error),
}
