//! OctoMap binary trees (`.bt`), the format octovis, `octomap_server` and RViz load.
//!
//! Layout (from OctoMap's `AbstractOccupancyOcTree::writeBinaryConst` and
//! `OccupancyOcTreeBase::writeBinaryNode`): an ASCII header
//!
//! ```text
//! # Octomap OcTree binary file
//! # (comment lines)
//! id OcTree
//! size <number of nodes, root and inner nodes included>
//! res <resolution>
//! data
//! ```
//!
//! then the tree in depth-first pre-order from the root. Each written node is two bytes,
//! children 0-3 then 4-7, two bits per child at bit positions `2i` and `2i + 1` (`i` modulo 4):
//! `00` no child (unknown), bit `2i` only = free leaf, bit `2i + 1` only = occupied leaf, both
//! = inner node, whose own two bytes follow (after those of its preceding inner siblings'
//! subtrees). Child `i` of a node at depth `d` holds the keys whose bit `15 - d` is `i & 1` in
//! x, `(i >> 1) & 1` in y and `(i >> 2) & 1` in z; the tree has 16 levels and OctoMap's key is
//! our signed key plus 32768. OctoMap writes the maximum-likelihood tree, pruned: a node whose
//! eight children all exist and are leaves of the same state becomes a leaf; leaves read back
//! get the clamping bounds as log-odds.

use std::io::{BufRead, Write};

use crate::WorldError;
use crate::map::{KEY_MIN, MapParams, Occupancy, OccupancyMap, VoxelKey};

/// The first line of every `.bt` file.
pub const BT_HEADER: &str = "# Octomap OcTree binary file";
const TREE_DEPTH: u32 = 16;

/// Default cap on the voxels a `.bt` may expand to when read (pruned leaves are expanded).
pub const DEFAULT_MAX_READ_VOXELS: usize = 1 << 28;

/// Statistics of a written tree.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TreeStats {
    /// Nodes in the pruned tree (the header's `size`).
    pub nodes: usize,
    /// Leaves (occupied + free) in the pruned tree.
    pub leaves: usize,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Child {
    None,
    Free,
    Occupied,
    Inner,
}

impl Child {
    fn bits(self) -> u8 {
        match self {
            Child::None => 0b00,
            Child::Free => 0b01,
            Child::Occupied => 0b10,
            Child::Inner => 0b11,
        }
    }
}

/// Morton code of an OctoMap key: bit `3l` = x bit `l`, `3l + 1` = y bit `l`, `3l + 2` = z bit
/// `l`, so the three bits at level `l` are the child index.
fn morton(k: VoxelKey) -> u64 {
    let spread = |v: i32| -> u64 {
        let mut x = u64::from((v - KEY_MIN) as u16);
        x = (x | (x << 16)) & 0x0000_ff00_00ff;
        x = (x | (x << 8)) & 0x00f0_0f00_f00f;
        x = (x | (x << 4)) & 0x0c30_c30c_30c3;
        x = (x | (x << 2)) & 0x2492_4924_9249;
        x
    };
    spread(k.x) | (spread(k.y) << 1) | (spread(k.z) << 2)
}

/// Encodes the subtree of `voxels` (sorted Morton codes, all sharing the bits above `level`)
/// at `level` (0 = voxel). Writes an inner node's bytes into `out` and returns its kind.
fn encode(voxels: &[(u64, bool)], level: u32, out: &mut Vec<u8>, stats: &mut TreeStats) -> Child {
    if level == 0 {
        stats.nodes += 1;
        stats.leaves += 1;
        return if voxels[0].1 {
            Child::Occupied
        } else {
            Child::Free
        };
    }
    let at = out.len();
    out.extend_from_slice(&[0, 0]);
    let shift = 3 * (level - 1);
    let mut kinds = [Child::None; 8];
    let mut rest = voxels;
    let (nodes_before, leaves_before) = (stats.nodes, stats.leaves);
    for (c, kind) in kinds.iter_mut().enumerate() {
        let n = rest.partition_point(|v| ((v.0 >> shift) & 7) as usize == c);
        if n > 0 {
            *kind = encode(&rest[..n], level - 1, out, stats);
            rest = &rest[n..];
        }
    }
    let uniform =
        kinds[0] != Child::None && kinds[0] != Child::Inner && kinds.iter().all(|k| *k == kinds[0]);
    if uniform && level < TREE_DEPTH {
        // Prune: the eight equal leaves become one leaf (they wrote no bytes).
        out.truncate(at);
        stats.nodes = nodes_before + 1;
        stats.leaves = leaves_before + 1;
        return kinds[0];
    }
    for (c, kind) in kinds.iter().enumerate() {
        out[at + c / 4] |= kind.bits() << (2 * (c % 4));
    }
    stats.nodes += 1;
    Child::Inner
}

/// The pruned maximum-likelihood tree's data bytes and statistics.
fn tree_bytes(map: &OccupancyMap) -> (Vec<u8>, TreeStats) {
    let mut voxels = Vec::new();
    map.for_each_known(|k, v| {
        voxels.push((morton(k), map.classify(v) == Occupancy::Occupied));
    });
    voxels.sort_unstable_by_key(|v| v.0);
    let mut stats = TreeStats {
        nodes: 0,
        leaves: 0,
    };
    let mut out = Vec::new();
    if !voxels.is_empty() {
        encode(&voxels, TREE_DEPTH, &mut out, &mut stats);
    }
    (out, stats)
}

/// Writes the map as an OctoMap `.bt` (maximum likelihood, pruned, as `OcTree::writeBinary`).
pub fn write_bt(map: &OccupancyMap, mut w: impl Write) -> Result<TreeStats, WorldError> {
    let (data, stats) = tree_bytes(map);
    write!(
        w,
        "{BT_HEADER}\n# (feel free to add / change comments, but leave the first line as it is!)\n#\nid OcTree\nsize {}\nres {}\ndata\n",
        stats.nodes,
        map.resolution()
    )?;
    w.write_all(&data)?;
    Ok(stats)
}

/// Reads an OctoMap `.bt` into a map with OctoMap's default sensor model at the file's
/// resolution; leaves get the clamping bounds as log-odds, as OctoMap's `readBinary` does.
/// Pruned leaves are expanded into voxels; more than `max_voxels` is refused.
pub fn read_bt(mut r: impl BufRead, max_voxels: usize) -> Result<OccupancyMap, WorldError> {
    let mut line = Vec::new();
    r.read_until(b'\n', &mut line)?;
    if !line.starts_with(BT_HEADER.as_bytes()) {
        return Err(WorldError::BadBt(format!(
            "first line is {:?}, not {BT_HEADER:?}",
            String::from_utf8_lossy(&line).trim_end()
        )));
    }
    let (mut id, mut size, mut res) = (None, None, None);
    loop {
        line.clear();
        if r.read_until(b'\n', &mut line)? == 0 {
            return Err(WorldError::BadBt("header ends before `data`".into()));
        }
        let text = String::from_utf8_lossy(&line);
        let mut tokens = text.split_whitespace();
        match tokens.next() {
            None => {}
            Some(t) if t.starts_with('#') => {}
            Some("data") => break,
            Some("id") => id = tokens.next().map(str::to_owned),
            Some("size") => {
                let s = tokens.next().unwrap_or("");
                size =
                    Some(s.parse::<usize>().map_err(|_| {
                        WorldError::BadBt(format!("size {s:?} is not a node count"))
                    })?);
            }
            Some("res") => {
                let s = tokens.next().unwrap_or("");
                res = Some(
                    s.parse::<f64>()
                        .map_err(|_| WorldError::BadBt(format!("res {s:?} is not a number")))?,
                );
            }
            Some(other) => {
                return Err(WorldError::BadBt(format!(
                    "unknown header keyword {other:?}"
                )));
            }
        }
    }
    match id.as_deref() {
        Some("OcTree") => {}
        other => {
            return Err(WorldError::BadBt(format!(
                "tree id {other:?}: only OcTree is supported"
            )));
        }
    }
    let size = size.ok_or_else(|| WorldError::BadBt("no `size` in header".into()))?;
    let res = res.ok_or_else(|| WorldError::BadBt("no `res` in header".into()))?;
    let mut map = OccupancyMap::new(MapParams::with_resolution(res))?;
    let mut data = Vec::new();
    r.read_to_end(&mut data)?;
    let mut reader = NodeReader {
        data: &data,
        pos: 0,
        nodes: 0,
        voxels: 0,
        max_voxels,
    };
    if size > 0 {
        reader.nodes = 1;
        reader.node(&mut map, [0, 0, 0], 0)?;
    }
    if reader.nodes != size {
        return Err(WorldError::BadBt(format!(
            "header says {size} nodes, data has {}",
            reader.nodes
        )));
    }
    if reader.pos != data.len() {
        return Err(WorldError::BadBt(format!(
            "{} bytes after the tree",
            data.len() - reader.pos
        )));
    }
    Ok(map)
}

struct NodeReader<'a> {
    data: &'a [u8],
    pos: usize,
    nodes: usize,
    voxels: usize,
    max_voxels: usize,
}

impl NodeReader<'_> {
    /// Reads the node at `depth` whose keys (OctoMap's, unsigned) start at `base`.
    fn node(
        &mut self,
        map: &mut OccupancyMap,
        base: [u32; 3],
        depth: u32,
    ) -> Result<(), WorldError> {
        if depth >= TREE_DEPTH {
            return Err(WorldError::BadBt(format!(
                "inner node at depth {depth}, below the 16 levels of a tree"
            )));
        }
        let bytes = self
            .data
            .get(self.pos..self.pos + 2)
            .ok_or_else(|| WorldError::BadBt(format!("data truncated at byte {}", self.pos)))?;
        let code = u16::from(bytes[0]) | (u16::from(bytes[1]) << 8);
        self.pos += 2;
        let half = 1u32 << (TREE_DEPTH - 1 - depth);
        let mut inner = Vec::new();
        for c in 0..8u32 {
            let child_base = [
                base[0] + (c & 1) * half,
                base[1] + ((c >> 1) & 1) * half,
                base[2] + ((c >> 2) & 1) * half,
            ];
            match (code >> (2 * c)) & 3 {
                0 => continue,
                3 => inner.push(child_base),
                bits => {
                    let occupied = bits == 2;
                    let n = (half as usize).pow(3);
                    self.voxels += n;
                    if self.voxels > self.max_voxels {
                        return Err(WorldError::BadBt(format!(
                            "tree expands to more than {} voxels",
                            self.max_voxels
                        )));
                    }
                    let v = if occupied {
                        map.model.max
                    } else {
                        map.model.min
                    };
                    for z in 0..half {
                        for y in 0..half {
                            for x in 0..half {
                                let k = VoxelKey::new(
                                    (child_base[0] + x) as i32 + KEY_MIN,
                                    (child_base[1] + y) as i32 + KEY_MIN,
                                    (child_base[2] + z) as i32 + KEY_MIN,
                                );
                                map.set_log_odds(k, v);
                            }
                        }
                    }
                }
            }
            self.nodes += 1;
        }
        for b in inner {
            self.node(map, b, depth + 1)?;
        }
        Ok(())
    }
}

/// The statistics of the tree [`write_bt`] would write.
pub fn tree_stats(map: &OccupancyMap) -> TreeStats {
    tree_bytes(map).1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map_with(voxels: &[(VoxelKey, bool)]) -> OccupancyMap {
        let mut m = OccupancyMap::new(MapParams::with_resolution(0.1)).unwrap();
        for &(k, occ) in voxels {
            m.update(k, occ);
        }
        m
    }

    #[test]
    fn one_voxel_tree_has_sixteen_inner_nodes_and_a_leaf() {
        let m = map_with(&[(VoxelKey::new(0, 0, 0), true)]);
        let mut buf = Vec::new();
        let s = write_bt(&m, &mut buf).unwrap();
        assert_eq!(
            s,
            TreeStats {
                nodes: 17,
                leaves: 1
            }
        );
        let text = String::from_utf8_lossy(&buf);
        assert!(text.starts_with(BT_HEADER));
        assert!(text.contains("size 17\nres 0.1\ndata\n"));
        // Key (32768, 32768, 32768): at the root, child 7 (all three top bits set), then
        // child 0 down to the voxel, which is an occupied leaf in child slot 0.
        let data = &buf[buf.len() - 32..];
        assert_eq!(&data[..2], &[0, 0b1100_0000]);
        assert_eq!(&data[2..4], &[0b11, 0]);
        assert_eq!(&data[30..], &[0b10, 0]);
    }

    #[test]
    fn eight_equal_siblings_are_pruned() {
        let mut v = Vec::new();
        for c in 0..8 {
            v.push((VoxelKey::new(c & 1, (c >> 1) & 1, (c >> 2) & 1), false));
        }
        let m = map_with(&v);
        let s = tree_stats(&m);
        assert_eq!(
            s,
            TreeStats {
                nodes: 16,
                leaves: 1
            }
        );
        // One different sibling: no pruning.
        let mut v2 = v.clone();
        v2[3].1 = true;
        let m2 = map_with(&v2);
        assert_eq!(
            tree_stats(&m2),
            TreeStats {
                nodes: 24,
                leaves: 8
            }
        );
        let mut buf = Vec::new();
        write_bt(&m, &mut buf).unwrap();
        let back = read_bt(&buf[..], DEFAULT_MAX_READ_VOXELS).unwrap();
        let mut ml = m.clone();
        ml.to_max_likelihood();
        assert_eq!(back, ml);
    }

    #[test]
    fn corrupt_files_are_refused_with_the_reason() {
        let m = map_with(&[(VoxelKey::new(5, -3, 2), true)]);
        let mut buf = Vec::new();
        write_bt(&m, &mut buf).unwrap();
        let e = read_bt(&buf[..buf.len() - 1], 1000).unwrap_err();
        assert!(e.to_string().contains("truncated"), "{e}");
        let mut extra = buf.clone();
        extra.push(0);
        assert!(
            read_bt(&extra[..], 1000)
                .unwrap_err()
                .to_string()
                .contains("after")
        );
        let mut renamed = buf.clone();
        let at = renamed.windows(9).position(|w| w == b"id OcTree").unwrap();
        renamed.splice(at..at + 9, b"id Foo".iter().copied());
        assert!(
            read_bt(&renamed[..], 1000)
                .unwrap_err()
                .to_string()
                .contains("Foo")
        );
        assert!(read_bt(&b"hello\n"[..], 1000).is_err());
    }
}
