//! The occupancy map: OctoMap's sensor model in log-odds over hashed dense blocks.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use nalgebra::Point3;
use rayon::prelude::*;

use crate::WorldError;

/// Number of voxel-key bits of one block edge: blocks are `8 x 8 x 8` voxels.
pub const BLOCK_BITS: u32 = 3;
/// Voxels along one block edge.
pub const BLOCK_EDGE: i32 = 1 << BLOCK_BITS;
/// Voxels in one block.
pub const BLOCK_VOXELS: usize = 1 << (3 * BLOCK_BITS);
/// Smallest voxel key on each axis (OctoMap's key 0, as a signed key).
pub const KEY_MIN: i32 = -(1 << 15);
/// Largest voxel key on each axis (OctoMap's key 65535, as a signed key).
pub const KEY_MAX: i32 = (1 << 15) - 1;

/// The log-odds `ln(p / (1 - p))` of a probability.
#[inline]
pub fn log_odds(p: f64) -> f64 {
    (p / (1.0 - p)).ln()
}

/// The probability of a log-odds value.
#[inline]
pub fn probability(l: f64) -> f64 {
    1.0 - 1.0 / (1.0 + l.exp())
}

/// Integer index of a voxel. A signed key `k` is OctoMap's key `k + 32768`; the voxel with key
/// `k` on an axis spans `[k * res, (k + 1) * res)` metres, so its centre is `(k + 0.5) * res`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct VoxelKey {
    /// Key along x.
    pub x: i32,
    /// Key along y.
    pub y: i32,
    /// Key along z.
    pub z: i32,
}

impl VoxelKey {
    /// A key from its three components.
    #[inline]
    pub const fn new(x: i32, y: i32, z: i32) -> Self {
        Self { x, y, z }
    }

    /// The key as an array `[x, y, z]`.
    #[inline]
    pub const fn to_array(self) -> [i32; 3] {
        [self.x, self.y, self.z]
    }

    /// Whether every component lies in the 16-bit key range of OctoMap's tree.
    #[inline]
    pub fn in_range(self) -> bool {
        self.to_array()
            .iter()
            .all(|k| (KEY_MIN..=KEY_MAX).contains(k))
    }
}

/// The state of a voxel (or of a cell of a 2-D projection).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Occupancy {
    /// Never observed.
    Unknown,
    /// Observed, occupancy probability below the threshold.
    Free,
    /// Observed, occupancy probability at or above the threshold (OctoMap's `isNodeOccupied`).
    Occupied,
}

/// Parameters of the map: resolution and OctoMap's sensor model.
///
/// Defaults are OctoMap's (`AbstractOccupancyOcTree`'s constructor) and a 2.5 cm resolution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapParams {
    /// Voxel edge length (m).
    pub resolution: f64,
    /// Probability that a voxel containing a ray's end point is occupied.
    pub prob_hit: f64,
    /// Probability that a voxel traversed by a ray is occupied.
    pub prob_miss: f64,
    /// Lower clamping bound of the occupancy probability.
    pub clamp_min: f64,
    /// Upper clamping bound of the occupancy probability.
    pub clamp_max: f64,
    /// Occupancy probability at and above which a voxel is occupied.
    pub occupancy_threshold: f64,
}

impl Default for MapParams {
    fn default() -> Self {
        Self {
            resolution: 0.025,
            prob_hit: 0.7,
            prob_miss: 0.4,
            clamp_min: 0.1192,
            clamp_max: 0.971,
            occupancy_threshold: 0.5,
        }
    }
}

impl MapParams {
    /// OctoMap's defaults at the given resolution.
    pub fn with_resolution(resolution: f64) -> Self {
        Self {
            resolution,
            ..Self::default()
        }
    }

    /// Checks every value (finite, probabilities in (0, 1), ordered clamping bounds, hit above
    /// the threshold and miss below it).
    pub fn validate(&self) -> Result<(), WorldError> {
        if !(self.resolution.is_finite() && self.resolution > 0.0) {
            return Err(WorldError::InvalidParameter {
                name: "resolution",
                value: self.resolution,
            });
        }
        let probs = [
            ("prob_hit", self.prob_hit),
            ("prob_miss", self.prob_miss),
            ("clamp_min", self.clamp_min),
            ("clamp_max", self.clamp_max),
            ("occupancy_threshold", self.occupancy_threshold),
        ];
        for (name, value) in probs {
            if !(value > 0.0 && value < 1.0) {
                return Err(WorldError::InvalidParameter { name, value });
            }
        }
        if self.clamp_min >= self.clamp_max {
            return Err(WorldError::InvalidParameter {
                name: "clamp_min (must be below clamp_max)",
                value: self.clamp_min,
            });
        }
        if self.prob_hit <= self.occupancy_threshold {
            return Err(WorldError::InvalidParameter {
                name: "prob_hit (must exceed occupancy_threshold)",
                value: self.prob_hit,
            });
        }
        if self.prob_miss >= self.occupancy_threshold {
            return Err(WorldError::InvalidParameter {
                name: "prob_miss (must be below occupancy_threshold)",
                value: self.prob_miss,
            });
        }
        Ok(())
    }
}

/// The sensor model in single-precision log-odds, as OctoMap stores it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct LogOddsModel {
    pub hit: f32,
    pub miss: f32,
    pub min: f32,
    pub max: f32,
    pub threshold: f32,
}

impl LogOddsModel {
    fn new(p: &MapParams) -> Self {
        Self {
            hit: log_odds(p.prob_hit) as f32,
            miss: log_odds(p.prob_miss) as f32,
            min: log_odds(p.clamp_min) as f32,
            max: log_odds(p.clamp_max) as f32,
            threshold: log_odds(p.occupancy_threshold) as f32,
        }
    }

    /// One update of a voxel (`NaN` = unknown, which starts at 0, even odds).
    #[inline]
    pub fn update(&self, value: f32, occupied: bool) -> f32 {
        let base = if value.is_nan() { 0.0 } else { value };
        let delta = if occupied { self.hit } else { self.miss };
        (base + delta).clamp(self.min, self.max)
    }

    #[inline]
    pub fn state(&self, value: f32) -> Occupancy {
        if value.is_nan() {
            Occupancy::Unknown
        } else if value >= self.threshold {
            Occupancy::Occupied
        } else {
            Occupancy::Free
        }
    }
}

/// A small multiplicative hasher for block coordinates (the keys are trusted integers).
#[derive(Default, Clone, Copy)]
pub(crate) struct BlockHasher(u64);

impl Hasher for BlockHasher {
    #[inline]
    fn finish(&self) -> u64 {
        self.0
    }
    #[inline]
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }
    #[inline]
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
    #[inline]
    fn write_i32(&mut self, v: i32) {
        self.write_u64(u64::from(v as u32));
    }
}

pub(crate) type BlockIndex = HashMap<[i32; 3], u32, BuildHasherDefault<BlockHasher>>;

/// Block coordinate and in-block index of a voxel key.
#[inline]
pub(crate) fn split_key(k: VoxelKey) -> ([i32; 3], usize) {
    let m = BLOCK_EDGE - 1;
    let b = [k.x >> BLOCK_BITS, k.y >> BLOCK_BITS, k.z >> BLOCK_BITS];
    let i = (k.x & m) as usize
        | (((k.y & m) as usize) << BLOCK_BITS)
        | (((k.z & m) as usize) << (2 * BLOCK_BITS));
    (b, i)
}

/// The key of voxel `i` of block `b`.
#[inline]
pub(crate) fn join_key(b: [i32; 3], i: usize) -> VoxelKey {
    let m = (BLOCK_EDGE - 1) as usize;
    VoxelKey::new(
        (b[0] << BLOCK_BITS) | (i & m) as i32,
        (b[1] << BLOCK_BITS) | ((i >> BLOCK_BITS) & m) as i32,
        (b[2] << BLOCK_BITS) | ((i >> (2 * BLOCK_BITS)) & m) as i32,
    )
}

/// A 3-D occupancy map.
///
/// Voxels are stored in hashed dense blocks of [`BLOCK_EDGE`]³ single-precision log-odds
/// (`NaN` = unknown). Updates follow OctoMap: a hit adds `logodds(prob_hit)`, a miss adds
/// `logodds(prob_miss)`, the result is clamped to `[logodds(clamp_min), logodds(clamp_max)]`,
/// and a voxel is occupied when its log-odds is at or above `logodds(occupancy_threshold)`.
#[derive(Clone, Debug)]
pub struct OccupancyMap {
    params: MapParams,
    pub(crate) model: LogOddsModel,
    inv_resolution: f64,
    pub(crate) index: BlockIndex,
    pub(crate) coords: Vec<[i32; 3]>,
    pub(crate) blocks: Vec<[f32; BLOCK_VOXELS]>,
}

impl OccupancyMap {
    /// An empty map (every voxel unknown). Fails on invalid parameters.
    pub fn new(params: MapParams) -> Result<Self, WorldError> {
        params.validate()?;
        Ok(Self {
            params,
            model: LogOddsModel::new(&params),
            inv_resolution: 1.0 / params.resolution,
            index: BlockIndex::default(),
            coords: Vec::new(),
            blocks: Vec::new(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &MapParams {
        &self.params
    }

    /// Voxel edge length (m).
    pub fn resolution(&self) -> f64 {
        self.params.resolution
    }

    /// The key of the voxel containing a point (OctoMap's `coordToKey`: `floor(c / res)`);
    /// `None` when the point is not finite or outside the 16-bit key range.
    pub fn key_of(&self, p: &Point3<f64>) -> Option<VoxelKey> {
        let f = |c: f64| -> Option<i32> {
            let k = (c * self.inv_resolution).floor();
            (k >= f64::from(KEY_MIN) && k <= f64::from(KEY_MAX)).then_some(k as i32)
        };
        Some(VoxelKey::new(f(p.x)?, f(p.y)?, f(p.z)?))
    }

    /// The centre of a voxel (m).
    pub fn center_of(&self, k: VoxelKey) -> Point3<f64> {
        let r = self.params.resolution;
        Point3::new(
            (f64::from(k.x) + 0.5) * r,
            (f64::from(k.y) + 0.5) * r,
            (f64::from(k.z) + 0.5) * r,
        )
    }

    /// The log-odds of a voxel, `None` when unknown.
    pub fn log_odds(&self, k: VoxelKey) -> Option<f32> {
        let (b, i) = split_key(k);
        let v = self.blocks[*self.index.get(&b)? as usize][i];
        (!v.is_nan()).then_some(v)
    }

    /// The state of a voxel.
    pub fn state(&self, k: VoxelKey) -> Occupancy {
        let (b, i) = split_key(k);
        match self.index.get(&b) {
            Some(&bi) => self.model.state(self.blocks[bi as usize][i]),
            None => Occupancy::Unknown,
        }
    }

    /// The state of the voxel containing a point (unknown outside the key range).
    pub fn state_at(&self, p: &Point3<f64>) -> Occupancy {
        self.key_of(p).map_or(Occupancy::Unknown, |k| self.state(k))
    }

    /// The state of a log-odds value under this map's threshold.
    pub(crate) fn classify(&self, v: f32) -> Occupancy {
        self.model.state(v)
    }

    /// Index of the block with coordinate `b`, created (all unknown) if absent.
    #[inline]
    pub(crate) fn block_mut_index(&mut self, b: [i32; 3]) -> usize {
        if let Some(&i) = self.index.get(&b) {
            return i as usize;
        }
        let i = self.blocks.len();
        self.blocks.push([f32::NAN; BLOCK_VOXELS]);
        self.coords.push(b);
        self.index.insert(b, i as u32);
        i
    }

    /// For every entry of `want` not `u32::MAX`: the index of the block with coordinate
    /// `coord(entry's position)`, the missing blocks created all unknown (their voxels
    /// written in parallel: a frame can create thousands).
    pub(crate) fn block_indices(&mut self, want: &mut [u32], coord: impl Fn(usize) -> [i32; 3]) {
        let first_new = self.coords.len();
        for (i, w) in want.iter_mut().enumerate() {
            if *w == u32::MAX {
                continue;
            }
            let b = coord(i);
            *w = match self.index.get(&b) {
                Some(&j) => j,
                None => {
                    let j = self.coords.len() as u32;
                    self.coords.push(b);
                    self.index.insert(b, j);
                    j
                }
            };
        }
        let new = self.coords.len() - first_new;
        self.blocks
            .par_extend((0..new).into_par_iter().map(|_| [f32::NAN; BLOCK_VOXELS]));
    }

    /// Applies one sensor-model update (hit or miss) to a voxel.
    pub fn update(&mut self, k: VoxelKey, occupied: bool) {
        let (b, i) = split_key(k);
        let bi = self.block_mut_index(b);
        let m = self.model;
        let v = &mut self.blocks[bi][i];
        *v = m.update(*v, occupied);
    }

    /// Sets a voxel's log-odds directly (clamped to the model's bounds; `NaN` makes it unknown).
    pub fn set_log_odds(&mut self, k: VoxelKey, value: f32) {
        let (b, i) = split_key(k);
        let bi = self.block_mut_index(b);
        self.blocks[bi][i] = if value.is_nan() {
            f32::NAN
        } else {
            value.clamp(self.model.min, self.model.max)
        };
    }

    /// Calls `f(key, log_odds)` for every known voxel, in block-creation order.
    pub fn for_each_known(&self, mut f: impl FnMut(VoxelKey, f32)) {
        for (b, block) in self.coords.iter().zip(&self.blocks) {
            for (i, &v) in block.iter().enumerate() {
                if !v.is_nan() {
                    f(join_key(*b, i), v);
                }
            }
        }
    }

    /// Counts of known voxels.
    pub fn counts(&self) -> VoxelCounts {
        let mut c = VoxelCounts::default();
        self.for_each_known(|_, v| match self.model.state(v) {
            Occupancy::Occupied => c.occupied += 1,
            _ => c.free += 1,
        });
        c
    }

    /// Whether no voxel is known.
    pub fn is_empty(&self) -> bool {
        self.blocks.iter().all(|b| b.iter().all(|v| v.is_nan()))
    }

    /// The keys of all occupied voxels, sorted.
    pub fn occupied_keys(&self) -> Vec<VoxelKey> {
        let mut keys = Vec::new();
        self.for_each_known(|k, v| {
            if self.model.state(v) == Occupancy::Occupied {
                keys.push(k);
            }
        });
        keys.sort_unstable();
        keys
    }

    /// Inclusive key bounds `(min, max)` of the known voxels (`None` when empty), optionally of
    /// the occupied ones only.
    pub fn key_bounds(&self, occupied_only: bool) -> Option<(VoxelKey, VoxelKey)> {
        let mut lo = [i32::MAX; 3];
        let mut hi = [i32::MIN; 3];
        let mut any = false;
        self.for_each_known(|k, v| {
            if occupied_only && self.model.state(v) != Occupancy::Occupied {
                return;
            }
            any = true;
            for (a, c) in k.to_array().into_iter().enumerate() {
                lo[a] = lo[a].min(c);
                hi[a] = hi[a].max(c);
            }
        });
        any.then(|| {
            (
                VoxelKey::new(lo[0], lo[1], lo[2]),
                VoxelKey::new(hi[0], hi[1], hi[2]),
            )
        })
    }

    /// Axis-aligned bounding box `(min corner, max corner)` (m) of the known voxels.
    pub fn bounding_box(&self, occupied_only: bool) -> Option<(Point3<f64>, Point3<f64>)> {
        let (lo, hi) = self.key_bounds(occupied_only)?;
        let r = self.params.resolution;
        let c = |k: i32| f64::from(k) * r;
        Some((
            Point3::new(c(lo.x), c(lo.y), c(lo.z)),
            Point3::new(c(hi.x + 1), c(hi.y + 1), c(hi.z + 1)),
        ))
    }

    /// Replaces every known value by its maximum-likelihood value (`clamp_max` when occupied,
    /// `clamp_min` when free), as OctoMap's `toMaxLikelihood` does before writing a `.bt`.
    pub fn to_max_likelihood(&mut self) {
        let m = self.model;
        for block in &mut self.blocks {
            for v in block.iter_mut() {
                if !v.is_nan() {
                    *v = if m.state(*v) == Occupancy::Occupied {
                        m.max
                    } else {
                        m.min
                    };
                }
            }
        }
    }

    /// Number of allocated blocks.
    pub fn block_count(&self) -> usize {
        self.blocks.len()
    }

    /// Reserves room for `additional` more blocks (of 8^3 voxels each), so that
    /// a map growing up to that size does not allocate while it is updated.
    pub fn reserve_blocks(&mut self, additional: usize) {
        self.blocks.reserve(additional);
        self.coords.reserve(additional);
        self.index.reserve(additional);
    }
}

impl PartialEq for OccupancyMap {
    /// Same parameters and the same log-odds (bit for bit) in every voxel; how the voxels are
    /// laid out in blocks does not matter.
    fn eq(&self, other: &Self) -> bool {
        let same_side = |a: &Self, b: &Self| {
            a.coords
                .iter()
                .zip(&a.blocks)
                .all(|(c, block)| match b.index.get(c) {
                    Some(&j) => block
                        .iter()
                        .zip(b.blocks[j as usize].iter())
                        .all(|(x, y)| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan())),
                    None => block.iter().all(|v| v.is_nan()),
                })
        };
        self.params == other.params && same_side(self, other) && same_side(other, self)
    }
}

/// Numbers of known voxels by state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct VoxelCounts {
    /// Occupied voxels.
    pub occupied: usize,
    /// Free voxels.
    pub free: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_odds_of_octomap_defaults() {
        assert!((log_odds(0.7) - 0.847_297_860_387_203_8).abs() < 1e-12);
        assert!((log_odds(0.4) + 0.405_465_108_108_164_4).abs() < 1e-12);
        assert!((probability(log_odds(0.3)) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn keys_follow_octomap_floor_convention() {
        let map = OccupancyMap::new(MapParams::default()).unwrap();
        assert_eq!(
            map.key_of(&Point3::new(0.0, -0.001, 0.0249)),
            Some(VoxelKey::new(0, -1, 0))
        );
        assert_eq!(map.key_of(&Point3::new(f64::NAN, 0.0, 0.0)), None);
        assert_eq!(map.key_of(&Point3::new(1e6, 0.0, 0.0)), None);
        let c = map.center_of(VoxelKey::new(-1, 0, 2));
        assert!((c - Point3::new(-0.0125, 0.0125, 0.0625)).norm() < 1e-12);
    }

    #[test]
    fn updates_clamp_and_classify() {
        let mut map = OccupancyMap::new(MapParams::default()).unwrap();
        let k = VoxelKey::new(3, -9, 17);
        assert_eq!(map.state(k), Occupancy::Unknown);
        map.update(k, true);
        assert_eq!(map.state(k), Occupancy::Occupied);
        // 0.847 - 2 x 0.405 > 0: still occupied; a third miss makes it free.
        map.update(k, false);
        map.update(k, false);
        assert_eq!(map.state(k), Occupancy::Occupied);
        map.update(k, false);
        assert_eq!(map.state(k), Occupancy::Free);
        for _ in 0..50 {
            map.update(k, true);
        }
        assert_eq!(map.log_odds(k), Some(log_odds(0.971) as f32));
        for _ in 0..50 {
            map.update(k, false);
        }
        assert_eq!(map.log_odds(k), Some(log_odds(0.1192) as f32));
    }

    #[test]
    fn split_and_join_are_inverse() {
        for k in [
            VoxelKey::new(0, 0, 0),
            VoxelKey::new(-1, 7, 8),
            VoxelKey::new(KEY_MIN, KEY_MAX, -12345),
        ] {
            let (b, i) = split_key(k);
            assert_eq!(join_key(b, i), k);
        }
    }

    #[test]
    fn invalid_parameters_are_named() {
        let e = OccupancyMap::new(MapParams::with_resolution(-1.0)).unwrap_err();
        assert!(e.to_string().contains("resolution"), "{e}");
        let p = MapParams {
            prob_hit: 0.4,
            ..MapParams::default()
        };
        assert!(
            OccupancyMap::new(p)
                .unwrap_err()
                .to_string()
                .contains("prob_hit")
        );
    }
}
