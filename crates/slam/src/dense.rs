//! The dense kernels of the EKF update, written for speed: the covariance downdate
//! `P -= (P H^T) W` on the lower triangle, and its mirror to the upper one.
//!
//! The downdate keeps a block of 16 rows of a column of `P` in registers while it runs over
//! the measurement rows (instead of loading and storing the column once per measurement
//! row), and on x86-64 with AVX2 (found at run time) the same code is compiled for 256-bit
//! vectors. Every element sees the same operations in the same order as the plain loop
//! (a multiply, then a subtraction, per measurement row in increasing order; no fused
//! multiply-add), so every path gives the same bits (tested).

/// Rows of a column kept in registers by the downdate.
const BLOCK: usize = 16;

/// `y -= a x` (element by element: a multiply, then a subtraction).
#[inline]
pub(crate) fn axpy_neg(y: &mut [f64], a: f64, x: &[f64]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y -= a * x;
    }
}

/// `y += x a` (the product, then the addition).
#[inline]
pub(crate) fn axpy(y: &mut [f64], a: f64, x: &[f64]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += x * a;
    }
}

/// `y /= d`.
#[inline]
pub(crate) fn divide(y: &mut [f64], d: f64) {
    for y in y.iter_mut() {
        *y /= d;
    }
}

/// `P[i, j] -= sum_k PHt[i, k] W[k, j]` for `j <= i < n` (the lower triangle, column-major
/// `P` with leading dimension `ldp`, `PHt` an `n x rows` column-major block with leading
/// dimension `ldh`, `W` given as its transpose, an `n x rows` column-major block with
/// leading dimension `ldw`: `W[k, j] = w[k ldw + j]`), terms with `W[k, j] == 0` skipped.
#[allow(clippy::too_many_arguments)]
pub(crate) fn lower_downdate(
    p: &mut [f64],
    ldp: usize,
    pht: &[f64],
    ldh: usize,
    w: &[f64],
    ldw: usize,
    n: usize,
    rows: usize,
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 is available (checked just above).
        #[allow(unsafe_code)]
        unsafe {
            lower_downdate_avx2(p, ldp, pht, ldh, w, ldw, n, rows)
        };
        return;
    }
    lower_downdate_kernel(p, ldp, pht, ldh, w, ldw, n, rows);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments, unsafe_code)]
unsafe fn lower_downdate_avx2(
    p: &mut [f64],
    ldp: usize,
    pht: &[f64],
    ldh: usize,
    w: &[f64],
    ldw: usize,
    n: usize,
    rows: usize,
) {
    lower_downdate_kernel(p, ldp, pht, ldh, w, ldw, n, rows);
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn lower_downdate_kernel(
    p: &mut [f64],
    ldp: usize,
    pht: &[f64],
    ldh: usize,
    w: &[f64],
    ldw: usize,
    n: usize,
    rows: usize,
) {
    for j in 0..n {
        let col = &mut p[j * ldp..j * ldp + n];
        let mut i = j;
        while i + BLOCK <= n {
            let mut acc = [0.0f64; BLOCK];
            acc.copy_from_slice(&col[i..i + BLOCK]);
            for k in 0..rows {
                let wk = w[k * ldw + j];
                if wk == 0.0 {
                    continue;
                }
                let h: &[f64; BLOCK] = pht[k * ldh + i..k * ldh + i + BLOCK]
                    .try_into()
                    .expect("a block of PHt");
                for t in 0..BLOCK {
                    acc[t] -= h[t] * wk;
                }
            }
            col[i..i + BLOCK].copy_from_slice(&acc);
            i += BLOCK;
        }
        for k in 0..rows {
            let wk = w[k * ldw + j];
            if wk == 0.0 {
                continue;
            }
            let h = &pht[k * ldh + i..k * ldh + n];
            for (c, hv) in col[i..n].iter_mut().zip(h) {
                *c -= hv * wk;
            }
        }
    }
}

/// Tile edge of the mirror (a tile of each triangle stays in cache while it is copied).
const TILE: usize = 32;

/// Copies the strict lower triangle of the `n x n` column-major `p` (leading dimension
/// `ldp`) onto the upper one, tile by tile.
pub(crate) fn mirror_lower(p: &mut [f64], ldp: usize, n: usize) {
    for jb in (0..n).step_by(TILE) {
        for ib in (jb..n).step_by(TILE) {
            for j in jb..(jb + TILE).min(n) {
                for i in ib.max(j + 1)..(ib + TILE).min(n) {
                    p[i * ldp + j] = p[j * ldp + i];
                }
            }
        }
    }
}

/// `P <- (P + P^T) / 2` on the diagonal block `start..start + len` of the column-major `p`
/// (leading dimension `ldp`): each pair of mirrored entries gets their mean.
pub(crate) fn symmetrise_block(p: &mut [f64], ldp: usize, start: usize, len: usize) {
    for j in start..start + len {
        for i in j + 1..start + len {
            let m = 0.5 * (p[j * ldp + i] + p[i * ldp + j]);
            p[j * ldp + i] = m;
            p[i * ldp + j] = m;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic pseudo-random sequence in [-1, 1), with exact zeros now and then.
    fn fill(seed: u64, len: usize) -> Vec<f64> {
        let mut s = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (0..len)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let u = (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0;
                if s.is_multiple_of(11) { 0.0 } else { u }
            })
            .collect()
    }

    /// The plain loop the kernels replace.
    #[allow(clippy::too_many_arguments)]
    fn reference(
        p: &mut [f64],
        ldp: usize,
        pht: &[f64],
        ldh: usize,
        w: &[f64],
        ldw: usize,
        n: usize,
        rows: usize,
    ) {
        for j in 0..n {
            for k in 0..rows {
                let wkj = w[k * ldw + j];
                if wkj == 0.0 {
                    continue;
                }
                for i in j..n {
                    p[j * ldp + i] -= pht[k * ldh + i] * wkj;
                }
            }
        }
    }

    #[test]
    fn downdate_gives_the_plain_loops_bits_on_every_path() {
        for (n, rows, ldp, ldh, ldw) in [
            (1, 1, 1, 1, 1),
            (15, 3, 17, 16, 4),
            (16, 2, 16, 16, 2),
            (37, 8, 40, 41, 9),
            (100, 28, 113, 100, 30),
        ] {
            let p0 = fill(n as u64, ldp * n);
            let pht = fill(7 + rows as u64, ldh * rows);
            let ldw = ldw.max(n);
            let w = fill(99 + n as u64, ldw * rows);
            let mut a = p0.clone();
            reference(&mut a, ldp, &pht, ldh, &w, ldw, n, rows);
            let mut b = p0.clone();
            lower_downdate(&mut b, ldp, &pht, ldh, &w, ldw, n, rows);
            let mut c = p0.clone();
            lower_downdate_kernel(&mut c, ldp, &pht, ldh, &w, ldw, n, rows);
            for (k, ((x, y), z)) in a.iter().zip(&b).zip(&c).enumerate() {
                assert_eq!(x.to_bits(), y.to_bits(), "n {n} rows {rows} element {k}");
                assert_eq!(
                    x.to_bits(),
                    z.to_bits(),
                    "n {n} rows {rows} element {k} (portable)"
                );
            }
        }
    }

    #[test]
    fn symmetrise_block_averages_the_block_only() {
        let (n, ldp) = (20, 23);
        let p0 = fill(5, ldp * n);
        let mut p = p0.clone();
        symmetrise_block(&mut p, ldp, 4, 7);
        for j in 0..n {
            for i in 0..ldp {
                let inside = (4..11).contains(&i) && (4..11).contains(&j) && i != j;
                let want = if inside {
                    0.5 * (p0[j * ldp + i] + p0[i * ldp + j])
                } else {
                    p0[j * ldp + i]
                };
                assert_eq!(p[j * ldp + i].to_bits(), want.to_bits(), "({i}, {j})");
            }
        }
    }

    #[test]
    fn mirror_copies_the_lower_triangle_only() {
        for (n, ldp) in [(1, 1), (5, 7), (32, 32), (33, 35), (70, 70)] {
            let p0 = fill(n as u64, ldp * n);
            let mut p = p0.clone();
            mirror_lower(&mut p, ldp, n);
            for j in 0..n {
                for i in 0..ldp {
                    let want = if i < n && i < j {
                        p0[i * ldp + j]
                    } else {
                        p0[j * ldp + i]
                    };
                    assert_eq!(
                        p[j * ldp + i].to_bits(),
                        want.to_bits(),
                        "({i}, {j}) of {n}"
                    );
                }
            }
        }
    }
}
