//! Exports: occupied voxels as PLY point clouds, the 2-D projection as PNG.

use std::io::Write;

use crate::WorldError;
use crate::map::{Occupancy, OccupancyMap};
use crate::query::Grid2d;

/// PLY encoding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlyFormat {
    /// `format ascii 1.0`: readable, about 3x larger.
    Ascii,
    /// `format binary_little_endian 1.0`: `float x y z` (+ `uchar red green blue`).
    BinaryLittleEndian,
}

/// Writes the centres of the occupied voxels (sorted by key) as a PLY vertex list, optionally
/// coloured by height (blue at the lowest occupied voxel to red at the highest). Returns the
/// number of vertices.
pub fn write_ply(
    map: &OccupancyMap,
    format: PlyFormat,
    color_by_height: bool,
    mut w: impl Write,
) -> Result<usize, WorldError> {
    let keys = map.occupied_keys();
    let (zlo, zhi) = keys.iter().fold((i32::MAX, i32::MIN), |(lo, hi), k| {
        (lo.min(k.z), hi.max(k.z))
    });
    let fmt = match format {
        PlyFormat::Ascii => "ascii",
        PlyFormat::BinaryLittleEndian => "binary_little_endian",
    };
    write!(
        w,
        "ply\nformat {fmt} 1.0\ncomment walkvision occupied voxel centres, resolution {} m\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\n",
        map.resolution(),
        keys.len()
    )?;
    if color_by_height {
        w.write_all(b"property uchar red\nproperty uchar green\nproperty uchar blue\n")?;
    }
    w.write_all(b"end_header\n")?;
    for k in &keys {
        let c = map.center_of(*k);
        let xyz = [c.x as f32, c.y as f32, c.z as f32];
        let rgb = height_color(k.z, zlo, zhi);
        match format {
            PlyFormat::Ascii => {
                write!(w, "{} {} {}", xyz[0], xyz[1], xyz[2])?;
                if color_by_height {
                    write!(w, " {} {} {}", rgb[0], rgb[1], rgb[2])?;
                }
                w.write_all(b"\n")?;
            }
            PlyFormat::BinaryLittleEndian => {
                for v in xyz {
                    w.write_all(&v.to_le_bytes())?;
                }
                if color_by_height {
                    w.write_all(&rgb)?;
                }
            }
        }
    }
    Ok(keys.len())
}

/// Blue-cyan-green-yellow-red ramp over `[lo, hi]`.
fn height_color(z: i32, lo: i32, hi: i32) -> [u8; 3] {
    let t = if hi > lo {
        f64::from(z - lo) / f64::from(hi - lo)
    } else {
        0.5
    };
    let seg = t * 4.0;
    let idx = (seg as u32).min(3);
    let up = (255.0 * (seg - f64::from(idx))).round() as u8;
    let down = 255 - up;
    match idx {
        0 => [0, up, 255],
        1 => [0, 255, down],
        2 => [up, 255, 0],
        _ => [255, down, 0],
    }
}

/// Encodes the grid as an 8-bit greyscale PNG: occupied black (0), free white (255), unknown
/// grey (128); the image's top row is the grid's highest y, so x points right and y up.
pub fn grid_png(grid: &Grid2d) -> Result<Vec<u8>, WorldError> {
    let (w, h) = (
        u32::try_from(grid.width).map_err(|_| WorldError::TooLarge(grid.width))?,
        u32::try_from(grid.height).map_err(|_| WorldError::TooLarge(grid.height))?,
    );
    let mut pixels = Vec::with_capacity(grid.width * grid.height);
    for j in (0..grid.height).rev() {
        pixels.extend((0..grid.width).map(|i| match grid.get(i, j) {
            Occupancy::Occupied => 0u8,
            Occupancy::Free => 255,
            Occupancy::Unknown => 128,
        }));
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc
            .write_header()
            .map_err(|e| WorldError::Png(e.to_string()))?;
        writer
            .write_image_data(&pixels)
            .map_err(|e| WorldError::Png(e.to_string()))?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::{MapParams, VoxelKey};

    #[test]
    fn ply_lists_occupied_centres() {
        let mut m = OccupancyMap::new(MapParams::with_resolution(0.5)).unwrap();
        m.update(VoxelKey::new(0, 0, 0), true);
        m.update(VoxelKey::new(1, 0, 2), true);
        m.update(VoxelKey::new(1, 1, 1), false);
        let mut buf = Vec::new();
        assert_eq!(write_ply(&m, PlyFormat::Ascii, false, &mut buf).unwrap(), 2);
        let text = String::from_utf8(buf).unwrap();
        assert!(text.contains("element vertex 2\n"));
        assert!(
            text.ends_with("end_header\n0.25 0.25 0.25\n0.75 0.25 1.25\n"),
            "{text}"
        );
        let mut bin = Vec::new();
        write_ply(&m, PlyFormat::BinaryLittleEndian, true, &mut bin).unwrap();
        let body = &bin[bin.windows(11).position(|w| w == b"end_header\n").unwrap() + 11..];
        assert_eq!(body.len(), 2 * 15);
        assert_eq!(&body[..4], &0.25f32.to_le_bytes());
        assert_eq!(&body[12..15], &[0, 0, 255]);
        assert_eq!(&body[27..30], &[255, 0, 0]);
    }
}
