//! Image operations: Shi-Tomasi corner strength and zero-mean normalised cross-correlation.

use camera::GrayImage;

/// Shi-Tomasi score at `(u, v)`: the smaller eigenvalue of the structure tensor
/// `sum [gx^2 gx gy; gx gy gy^2]` over a `(2 half + 1)^2` window, with central-difference
/// gradients (grey levels per pixel, so the score is in grey levels squared per pixel^2
/// summed over the window). The caller keeps the window and its gradients inside the image.
pub fn shi_tomasi(img: &GrayImage, u: usize, v: usize, half: usize) -> f32 {
    structure_eigenvalues(img, u, v, half).0
}

/// The eigenvalues `(smaller, larger)` of the structure tensor at `(u, v)` over a
/// `(2 half + 1)^2` window (see [`shi_tomasi`]). A patch whose smaller eigenvalue is a
/// small fraction of the larger is an edge: it locates the image along one direction only.
pub fn structure_eigenvalues(img: &GrayImage, u: usize, v: usize, half: usize) -> (f32, f32) {
    let w = img.width();
    let d = img.data();
    let (mut a, mut b, mut c) = (0.0f32, 0.0f32, 0.0f32);
    for y in v - half..=v + half {
        let row = y * w;
        for x in u - half..=u + half {
            let gx = (d[row + x + 1] as f32 - d[row + x - 1] as f32) * 0.5;
            let gy = (d[row + w + x] as f32 - d[row - w + x] as f32) * 0.5;
            a += gx * gx;
            b += gx * gy;
            c += gy * gy;
        }
    }
    let m = 0.5 * (a + c);
    let r = (0.25 * (a - c) * (a - c) + b * b).sqrt();
    (m - r, m + r)
}

/// The strongest Shi-Tomasi corner in the pixel rectangle `[u0, u1) x [v0, v1)` (clipped so
/// that the score's window and a patch of half-size `margin` fit in the image), scanning
/// every `stride`-th pixel; `(u, v, score)`.
pub fn best_corner(
    img: &GrayImage,
    (u0, v0, u1, v1): (usize, usize, usize, usize),
    half: usize,
    margin: usize,
    stride: usize,
) -> Option<(usize, usize, f32)> {
    let m = margin.max(half + 1);
    let (w, h) = img.dims();
    if w <= 2 * m || h <= 2 * m {
        return None;
    }
    let (u0, v0) = (u0.max(m), v0.max(m));
    let (u1, v1) = (u1.min(w - m), v1.min(h - m));
    let mut best: Option<(usize, usize, f32)> = None;
    let stride = stride.max(1);
    let mut v = v0;
    while v < v1 {
        let mut u = u0;
        while u < u1 {
            let s = shi_tomasi(img, u, v, half);
            if best.is_none_or(|b| s > b.2) {
                best = Some((u, v, s));
            }
            u += stride;
        }
        v += stride;
    }
    best
}

/// Copy the zero-mean patch of half-size `half` centred on `(u, v)` into `out` and return its
/// norm (`sqrt(sum p^2)`); the caller keeps the patch inside the image.
pub fn store_patch(img: &GrayImage, u: usize, v: usize, half: usize, out: &mut [f32]) -> f32 {
    let w = img.width();
    let d = img.data();
    let mut k = 0;
    let mut sum = 0.0f32;
    for y in v - half..=v + half {
        for x in u - half..=u + half {
            out[k] = d[y * w + x] as f32;
            sum += out[k];
            k += 1;
        }
    }
    let mean = sum / k as f32;
    let mut n2 = 0.0f32;
    for p in out[..k].iter_mut() {
        *p -= mean;
        n2 += *p * *p;
    }
    n2.sqrt()
}

/// Zero-mean normalised cross-correlation of a stored zero-mean patch (`patch`, norm
/// `norm`) with the image window centred on `(u, v)`, in `[-1, 1]` (0 for a flat window).
pub fn zncc(img: &GrayImage, u: usize, v: usize, half: usize, patch: &[f32], norm: f32) -> f32 {
    let w = img.width();
    let d = img.data();
    let (mut s, mut s2, mut sp) = (0.0f32, 0.0f32, 0.0f32);
    let mut k = 0;
    for y in v - half..=v + half {
        let row = &d[y * w + u - half..=y * w + u + half];
        for &x in row {
            let x = x as f32;
            s += x;
            s2 += x * x;
            sp += x * patch[k];
            k += 1;
        }
    }
    let n = k as f32;
    let var = s2 - s * s / n;
    if var <= 1e-3 || norm <= 1e-3 {
        return 0.0;
    }
    sp / (var.sqrt() * norm)
}
