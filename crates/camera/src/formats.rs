//! Image file formats, from and to bytes: PNG (8-bit grey / RGB / RGBA / palette, 16-bit
//! grey as TUM RGB-D depth maps use it) and Middlebury PFM (32-bit float, the format of
//! the Middlebury stereo disparities; infinity marks invalid pixels).

use crate::error::CameraError;
use crate::image::{GrayImage, Image, RgbImage, rgb_to_luma};

/// A decoded image file, in the layout it was stored in (alpha dropped, palettes
/// expanded, 16-bit colour reduced to 8 bits).
#[derive(Clone, Debug, PartialEq)]
pub enum DecodedImage {
    /// 8-bit grey.
    Gray8(GrayImage),
    /// 16-bit grey (depth maps).
    Gray16(Image<u16>),
    /// 8-bit RGB.
    Rgb8(RgbImage),
}

impl DecodedImage {
    /// `(width, height)`.
    pub fn dims(&self) -> (usize, usize) {
        match self {
            DecodedImage::Gray8(i) => i.dims(),
            DecodedImage::Gray16(i) => i.dims(),
            DecodedImage::Rgb8(i) => i.dims(),
        }
    }

    /// As 8-bit grey (luma of colour images; 16-bit values scaled by 1/257).
    pub fn to_gray(&self) -> GrayImage {
        match self {
            DecodedImage::Gray8(i) => i.clone(),
            DecodedImage::Gray16(i) => i.map(|&v| ((u32::from(v) + 128) / 257) as u8),
            DecodedImage::Rgb8(i) => i.map(|p| rgb_to_luma(*p)),
        }
    }

    /// As 8-bit RGB.
    pub fn to_rgb(&self) -> RgbImage {
        match self {
            DecodedImage::Rgb8(i) => i.clone(),
            other => other.to_gray().to_rgb(),
        }
    }
}

fn png_err(e: impl std::fmt::Display) -> CameraError {
    CameraError::Png(e.to_string())
}

/// Decode a PNG file.
///
/// # Errors
/// [`CameraError::Png`] for a malformed file.
pub fn decode_png(bytes: &[u8]) -> Result<DecodedImage, CameraError> {
    let mut decoder = png::Decoder::new(bytes);
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().map_err(png_err)?;
    let mut buf = vec![0u8; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).map_err(png_err)?;
    let (w, h) = (info.width as usize, info.height as usize);
    let line = info.line_size;
    let sixteen = info.bit_depth == png::BitDepth::Sixteen;
    let channels = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => {
            return Err(CameraError::Png("palette not expanded".into()));
        }
    };
    let bps = if sixteen { 2 } else { 1 };
    if info.bit_depth as u8 > 16 || line < w * channels * bps || buf.len() < line * h {
        return Err(CameraError::Png("inconsistent line size".into()));
    }
    let sample = |row: &[u8], i: usize| -> u16 {
        if sixteen {
            u16::from_be_bytes([row[2 * i], row[2 * i + 1]])
        } else {
            u16::from(row[i])
        }
    };
    let to8 = |v: u16| -> u8 { if sixteen { (v >> 8) as u8 } else { v as u8 } };
    let rows = buf.chunks_exact(line).take(h);
    Ok(match channels {
        1 | 2 if sixteen && channels == 1 => {
            let mut data = Vec::with_capacity(w * h);
            for row in rows {
                data.extend((0..w).map(|u| sample(row, u)));
            }
            DecodedImage::Gray16(Image::from_vec(w, h, data)?)
        }
        1 | 2 => {
            let mut data = Vec::with_capacity(w * h);
            for row in rows {
                data.extend((0..w).map(|u| to8(sample(row, u * channels))));
            }
            DecodedImage::Gray8(Image::from_vec(w, h, data)?)
        }
        _ => {
            let mut data = Vec::with_capacity(w * h);
            for row in rows {
                data.extend((0..w).map(|u| {
                    let i = u * channels;
                    [
                        to8(sample(row, i)),
                        to8(sample(row, i + 1)),
                        to8(sample(row, i + 2)),
                    ]
                }));
            }
            DecodedImage::Rgb8(Image::from_vec(w, h, data)?)
        }
    })
}

fn encode(
    width: usize,
    height: usize,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<Vec<u8>, CameraError> {
    let mut out = Vec::new();
    {
        let w = u32::try_from(width).map_err(png_err)?;
        let h = u32::try_from(height).map_err(png_err)?;
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(color);
        enc.set_depth(depth);
        enc.set_compression(png::Compression::Fast);
        let mut writer = enc.write_header().map_err(png_err)?;
        writer.write_image_data(data).map_err(png_err)?;
        writer.finish().map_err(png_err)?;
    }
    Ok(out)
}

/// Encode an 8-bit grey image as PNG.
///
/// # Errors
/// [`CameraError::Png`] if the encoder fails.
pub fn encode_png_gray(image: &GrayImage) -> Result<Vec<u8>, CameraError> {
    encode(
        image.width(),
        image.height(),
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        image.data(),
    )
}

/// Encode a 16-bit grey image as PNG (big-endian samples, as PNG stores them).
///
/// # Errors
/// [`CameraError::Png`] if the encoder fails.
pub fn encode_png_gray16(image: &Image<u16>) -> Result<Vec<u8>, CameraError> {
    let bytes: Vec<u8> = image.data().iter().flat_map(|v| v.to_be_bytes()).collect();
    encode(
        image.width(),
        image.height(),
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &bytes,
    )
}

/// Encode an RGB image as PNG.
///
/// # Errors
/// [`CameraError::Png`] if the encoder fails.
pub fn encode_png_rgb(image: &RgbImage) -> Result<Vec<u8>, CameraError> {
    let bytes: Vec<u8> = image.data().iter().flatten().copied().collect();
    encode(
        image.width(),
        image.height(),
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &bytes,
    )
}

/// Depth in metres to a 16-bit depth PNG image with `scale` units per metre (TUM RGB-D:
/// 5000; ROS/OpenNI millimetres: 1000); no reading (non-finite, non-positive, or beyond
/// the 16-bit range) becomes 0.
pub fn depth_to_u16(depth: &Image<f32>, scale: f64) -> Image<u16> {
    depth.map(|&z| {
        let v = f64::from(z) * scale;
        if z.is_finite() && z > 0.0 && v < 65535.5 {
            v.round() as u16
        } else {
            0
        }
    })
}

/// A 16-bit depth image with `scale` units per metre to metres (0 becomes infinity: no
/// reading).
pub fn depth_from_u16(raw: &Image<u16>, scale: f64) -> Image<f32> {
    raw.map(|&v| {
        if v == 0 {
            f32::INFINITY
        } else {
            (f64::from(v) / scale) as f32
        }
    })
}

/// Decode a PFM file (`Pf` grey or `PF` colour, of which the first channel is kept),
/// rows top to bottom in the result (PFM stores them bottom to top).
///
/// # Errors
/// [`CameraError::Pfm`] for a malformed header or a short file.
pub fn decode_pfm(bytes: &[u8]) -> Result<Image<f32>, CameraError> {
    // The header is three whitespace-separated tokens after the magic, then one
    // whitespace byte before the data.
    let mut pos = 0usize;
    let mut token = || -> Result<String, CameraError> {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if start == pos {
            return Err(CameraError::Pfm("truncated header".into()));
        }
        Ok(String::from_utf8_lossy(&bytes[start..pos]).into_owned())
    };
    let magic = token()?;
    let channels = match magic.as_str() {
        "Pf" => 1,
        "PF" => 3,
        other => return Err(CameraError::Pfm(format!("bad magic '{other}'"))),
    };
    let parse_dim = |s: String, what: &str| -> Result<usize, CameraError> {
        s.parse::<usize>()
            .ok()
            .filter(|&v| v > 0 && v < 1 << 20)
            .ok_or_else(|| CameraError::Pfm(format!("bad {what} '{s}'")))
    };
    let w = parse_dim(token()?, "width")?;
    let h = parse_dim(token()?, "height")?;
    let scale_s = token()?;
    let scale: f64 = scale_s
        .parse()
        .ok()
        .filter(|s: &f64| s.is_finite() && *s != 0.0)
        .ok_or_else(|| CameraError::Pfm(format!("bad scale '{scale_s}'")))?;
    let data = bytes
        .get(pos + 1..)
        .ok_or_else(|| CameraError::Pfm("no data".into()))?;
    let need = w * h * channels * 4;
    if data.len() < need {
        return Err(CameraError::Pfm(format!(
            "{w}x{h}x{channels} needs {need} data bytes, file has {}",
            data.len()
        )));
    }
    let little = scale < 0.0;
    let mut out = vec![0f32; w * h];
    for v in 0..h {
        let src_row = h - 1 - v;
        for u in 0..w {
            let i = (src_row * w + u) * channels * 4;
            let b = [data[i], data[i + 1], data[i + 2], data[i + 3]];
            out[v * w + u] = if little {
                f32::from_le_bytes(b)
            } else {
                f32::from_be_bytes(b)
            };
        }
    }
    Image::from_vec(w, h, out)
}

/// Encode a grey PFM (`Pf`, little-endian, scale -1), rows bottom to top as the format
/// wants.
pub fn encode_pfm(image: &Image<f32>) -> Vec<u8> {
    let (w, h) = image.dims();
    let mut out = format!("Pf\n{w} {h}\n-1.0\n").into_bytes();
    out.reserve(w * h * 4);
    for v in (0..h).rev() {
        for &x in image.row(v) {
            out.extend_from_slice(&x.to_le_bytes());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trips() {
        let g = Image::from_vec(3, 2, vec![0u8, 10, 20, 30, 40, 255]).unwrap();
        assert_eq!(
            decode_png(&encode_png_gray(&g).unwrap()).unwrap(),
            DecodedImage::Gray8(g)
        );
        let d = Image::from_vec(2, 2, vec![0u16, 5000, 65535, 1234]).unwrap();
        assert_eq!(
            decode_png(&encode_png_gray16(&d).unwrap()).unwrap(),
            DecodedImage::Gray16(d)
        );
        let c = Image::from_vec(2, 1, vec![[1u8, 2, 3], [200, 100, 50]]).unwrap();
        assert_eq!(
            decode_png(&encode_png_rgb(&c).unwrap()).unwrap(),
            DecodedImage::Rgb8(c)
        );
    }

    #[test]
    fn malformed_png_is_an_error() {
        assert!(matches!(decode_png(b"not a png"), Err(CameraError::Png(_))));
        let c = Image::new(4, 4, [9u8, 9, 9]);
        let bytes = encode_png_rgb(&c).unwrap();
        assert!(decode_png(&bytes[..bytes.len() / 2]).is_err());
    }

    #[test]
    fn depth_scaling() {
        let z = Image::from_vec(3, 1, vec![1.0f32, f32::INFINITY, 20.0]).unwrap();
        let raw = depth_to_u16(&z, 5000.0);
        assert_eq!(raw.data(), &[5000, 0, 0]);
        let back = depth_from_u16(&raw, 5000.0);
        assert_eq!(back.data()[0], 1.0);
        assert!(back.data()[1].is_infinite());
    }

    #[test]
    fn pfm_round_trips_and_flips_rows() {
        let im = Image::from_vec(2, 2, vec![1.0f32, 2.0, f32::INFINITY, -4.5]).unwrap();
        let bytes = encode_pfm(&im);
        assert_eq!(decode_pfm(&bytes).unwrap(), im);
        // The first stored row is the image's bottom row.
        let header_len = b"Pf\n2 2\n-1.0\n".len();
        assert_eq!(
            &bytes[header_len..header_len + 4],
            &f32::INFINITY.to_le_bytes()
        );
        // Big-endian files (positive scale) read too.
        let mut be = b"Pf\n1 1\n1.0\n".to_vec();
        be.extend_from_slice(&3.25f32.to_be_bytes());
        assert_eq!(decode_pfm(&be).unwrap().data(), &[3.25]);
        assert!(decode_pfm(b"P6\n1 1\n1.0\n").is_err());
        assert!(
            decode_pfm(b"Pf\n4 4\n-1.0\n\0\0")
                .unwrap_err()
                .to_string()
                .contains("needs")
        );
    }
}
