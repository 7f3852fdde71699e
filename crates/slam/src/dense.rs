//! The dense kernels of the EKF update, written for speed: the covariance downdate
//! `P -= (P H^T) W` on the lower triangle, mirrored to the upper one in the same pass.
//!
//! The downdate keeps a block of 8 rows of 4 columns of `P` in registers while it runs over
//! the measurement rows (each load of `P H^T` serves the 4 columns; the block is loaded and
//! stored once, not once per measurement row), writes the finished block to its mirror at
//! once, and on x86-64 with AVX2 (found at run time) the same code is compiled for 256-bit
//! vectors. Every element sees the same operations in the same order as the plain loop
//! (a multiply, then a subtraction, per measurement row in increasing order; no fused
//! multiply-add), so every path gives the same bits (tested).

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

/// Columns of `P` updated together by the mirrored downdate (they share each load of `PHt`).
const COLS: usize = 4;
/// Rows of those columns kept in registers (`COLS x ROWS` accumulators).
const ROWS: usize = 8;

/// [`lower_downdate`] followed by [`mirror_lower`] in one pass: the same operations on
/// every element of the lower triangle in the same order (so the same bits), with `COLS`
/// columns updated together so that each block of `PHt` loaded serves all of them, and each
/// finished block written at once to its mirror in the upper triangle (its rows are
/// contiguous there: `COLS` entries of one column), so that no separate transpose pass
/// reads the triangle again.
#[allow(clippy::too_many_arguments)]
pub(crate) fn lower_downdate_mirrored(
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
            mirrored_avx2(p, ldp, pht, ldh, w, ldw, n, rows)
        };
        return;
    }
    mirrored_kernel(p, ldp, pht, ldh, w, ldw, n, rows);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments, unsafe_code)]
unsafe fn mirrored_avx2(
    p: &mut [f64],
    ldp: usize,
    pht: &[f64],
    ldh: usize,
    w: &[f64],
    ldw: usize,
    n: usize,
    rows: usize,
) {
    mirrored_kernel(p, ldp, pht, ldh, w, ldw, n, rows);
}

/// One element range `i0..i1` of column `j`, downdated in place and mirrored.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn column_piece(
    p: &mut [f64],
    ldp: usize,
    pht: &[f64],
    ldh: usize,
    w: &[f64],
    ldw: usize,
    j: usize,
    i0: usize,
    i1: usize,
    rows: usize,
) {
    for k in 0..rows {
        let wk = w[k * ldw + j];
        if wk == 0.0 {
            continue;
        }
        let h = &pht[k * ldh + i0..k * ldh + i1];
        for (c, hv) in p[j * ldp + i0..j * ldp + i1].iter_mut().zip(h) {
            *c -= hv * wk;
        }
    }
    for i in i0.max(j + 1)..i1 {
        p[i * ldp + j] = p[j * ldp + i];
    }
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn mirrored_kernel(
    p: &mut [f64],
    ldp: usize,
    pht: &[f64],
    ldh: usize,
    w: &[f64],
    ldw: usize,
    n: usize,
    rows: usize,
) {
    let mut j0 = 0;
    while j0 + COLS <= n {
        // The small triangle on the diagonal: rows j0..j0 + COLS.
        for j in j0..j0 + COLS {
            column_piece(p, ldp, pht, ldh, w, ldw, j, j, j0 + COLS, rows);
        }
        // Full blocks of ROWS rows for the COLS columns together.
        let mut i = j0 + COLS;
        while i + ROWS <= n {
            let mut acc = [[0.0f64; ROWS]; COLS];
            for (c, a) in acc.iter_mut().enumerate() {
                let o = (j0 + c) * ldp + i;
                a.copy_from_slice(&p[o..o + ROWS]);
            }
            for k in 0..rows {
                let h: &[f64; ROWS] = pht[k * ldh + i..k * ldh + i + ROWS]
                    .try_into()
                    .expect("a block of PHt");
                let wk: &[f64; COLS] = w[k * ldw + j0..k * ldw + j0 + COLS]
                    .try_into()
                    .expect("a block of W");
                if wk.iter().all(|&wc| wc != 0.0) {
                    // The common case, without a branch per column.
                    for (a, &wc) in acc.iter_mut().zip(wk) {
                        for t in 0..ROWS {
                            a[t] -= h[t] * wc;
                        }
                    }
                } else {
                    for (a, &wc) in acc.iter_mut().zip(wk) {
                        if wc == 0.0 {
                            continue;
                        }
                        for t in 0..ROWS {
                            a[t] -= h[t] * wc;
                        }
                    }
                }
            }
            for (c, a) in acc.iter().enumerate() {
                let o = (j0 + c) * ldp + i;
                p[o..o + ROWS].copy_from_slice(a);
            }
            for t in 0..ROWS {
                let o = (i + t) * ldp + j0;
                for (dst, a) in p[o..o + COLS].iter_mut().zip(&acc) {
                    *dst = a[t];
                }
            }
            i += ROWS;
        }
        // The rows left below the last full block.
        for j in j0..j0 + COLS {
            column_piece(p, ldp, pht, ldh, w, ldw, j, i, n, rows);
        }
        j0 += COLS;
    }
    // The last columns (fewer than COLS).
    for j in j0..n {
        column_piece(p, ldp, pht, ldh, w, ldw, j, j, n, rows);
    }
}

/// Tile edge of the mirror (a tile of each triangle stays in cache while it is copied).
#[cfg(test)]
const TILE: usize = 32;

/// Copies the strict lower triangle of the `n x n` column-major `p` (leading dimension
/// `ldp`) onto the upper one, tile by tile (the reference of the fused mirror).
#[cfg(test)]
fn mirror_lower(p: &mut [f64], ldp: usize, n: usize) {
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
    fn the_mirrored_downdate_gives_the_two_passes_bits_on_every_path() {
        for (n, rows, ldp, ldh, ldw) in [
            (1, 1, 1, 1, 1),
            (3, 2, 5, 4, 4),
            (4, 1, 4, 4, 4),
            (15, 3, 17, 16, 4),
            (16, 2, 16, 16, 2),
            (37, 8, 40, 41, 9),
            (100, 28, 113, 100, 30),
            (101, 27, 101, 105, 101),
        ] {
            let p0 = fill(3 + n as u64, ldp * n);
            let pht = fill(17 + rows as u64, ldh * rows);
            let ldw = ldw.max(n);
            let w = fill(31 + n as u64, ldw * rows);
            let mut a = p0.clone();
            reference(&mut a, ldp, &pht, ldh, &w, ldw, n, rows);
            mirror_lower(&mut a, ldp, n);
            let mut b = p0.clone();
            lower_downdate_mirrored(&mut b, ldp, &pht, ldh, &w, ldw, n, rows);
            let mut c = p0.clone();
            mirrored_kernel(&mut c, ldp, &pht, ldh, &w, ldw, n, rows);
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
