//! AVX2 kernels of the SGM selection, written with `std::arch` intrinsics (the portable
//! versions in [`crate::sgm`] compute the same integers; a unit test compares the two).
//! Every function requires AVX2: callers run them only after
//! `is_x86_feature_detected!("avx2")`.

#![allow(unsafe_code)]

use std::arch::x86_64::*;

/// Reduces the array `$v` pairwise into `$v[0]` with the intrinsic `$op`, as a balanced tree
/// (no dependency chain through the operations).
macro_rules! tree_reduce {
    ($v:ident, $op:ident) => {{
        let mut m = $v.len();
        while m > 1 {
            let half = m.div_ceil(2);
            for j in 0..m / 2 {
                $v[j] = $op($v[j], $v[j + half]);
            }
            m = half;
        }
    }};
}

/// 16 lanes of `i16` per register.
const L: usize = 16;

#[inline]
#[target_feature(enable = "avx2")]
fn load(s: &[i16]) -> __m256i {
    let s = &s[..L];
    // SAFETY: `s` holds 16 readable `i16` (32 bytes); unaligned loads are allowed.
    unsafe { _mm256_loadu_si256(s.as_ptr().cast()) }
}

#[inline]
#[target_feature(enable = "avx2")]
fn store(d: &mut [i16], v: __m256i) {
    let d = &mut d[..L];
    // SAFETY: `d` holds 16 writable `i16` (32 bytes); unaligned stores are allowed.
    unsafe { _mm256_storeu_si256(d.as_mut_ptr().cast(), v) }
}

/// Index and value of the smallest entry of `s` (the first one on ties); the length a
/// non-zero multiple of 16 and the entries non-negative.
///
/// # Safety
/// The CPU must support AVX2.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn argmin(s: &[i16]) -> (usize, i16) {
    let mut acc = _mm256_set1_epi16(i16::MAX);
    for c in s.chunks_exact(L) {
        acc = _mm256_min_epi16(acc, load(c));
    }
    // Non-negative values: the unsigned minimum of the two halves, then `phminposuw`.
    let half = _mm_min_epu16(
        _mm256_castsi256_si128(acc),
        _mm256_extracti128_si256::<1>(acc),
    );
    let m = (_mm_cvtsi128_si32(_mm_minpos_epu16(half)) & 0xffff) as i16;
    let mv = _mm256_set1_epi16(m);
    for (j, c) in s.chunks_exact(L).enumerate() {
        let mask = _mm256_movemask_epi8(_mm256_cmpeq_epi16(load(c), mv)) as u32;
        if mask != 0 {
            return (j * L + mask.trailing_zeros() as usize / 2, m);
        }
    }
    (0, m)
}

/// Number of entries of `s` below `t`; the length a multiple of 16.
///
/// # Safety
/// The CPU must support AVX2.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn count_below(s: &[i16], t: i16) -> u32 {
    let tv = _mm256_set1_epi16(t);
    s.chunks_exact(L)
        .map(|c| (_mm256_movemask_epi8(_mm256_cmpgt_epi16(tv, load(c))) as u32).count_ones() / 2)
        .sum()
}

/// Bytes per `u8` register.
const B: usize = 32;

#[inline]
#[target_feature(enable = "avx2")]
fn load8(s: &[u8]) -> __m256i {
    let s = &s[..B];
    // SAFETY: `s` holds 32 readable bytes; unaligned loads are allowed.
    unsafe { _mm256_loadu_si256(s.as_ptr().cast()) }
}

#[inline]
#[target_feature(enable = "avx2")]
fn store8(d: &mut [u8], v: __m256i) {
    let d = &mut d[..B];
    // SAFETY: `d` holds 32 writable bytes; unaligned stores are allowed.
    unsafe { _mm256_storeu_si256(d.as_mut_ptr().cast(), v) }
}

/// Smallest of the 32 bytes, in byte 0 (byte 1 is 0).
#[inline]
#[target_feature(enable = "avx2")]
fn hmin8(v: __m256i) -> __m128i {
    let x = _mm_min_epu8(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
    // Each word's low byte the smaller of its two, its high byte 0 (the minimum with the
    // shifted word's 0): the words' minimum is the bytes'.
    let x = _mm_min_epu8(x, _mm_srli_epi16::<8>(x));
    _mm_minpos_epu16(x)
}

/// Byte 0 of `v`.
#[inline]
#[target_feature(enable = "avx2")]
fn byte0(v: __m128i) -> u8 {
    _mm_cvtsi128_si32(v) as u8
}

/// The SGM recurrence on 32 disparities (as `sgm::step`): `min(mid, min(lo, hi) + P1,
/// jump) - prev_min + C`, saturating.
#[inline]
#[target_feature(enable = "avx2")]
fn rec(
    c: __m256i,
    lo: __m256i,
    mid: __m256i,
    hi: __m256i,
    p1: __m256i,
    jump: __m256i,
    pmin: __m256i,
) -> __m256i {
    let side = _mm256_adds_epu8(_mm256_min_epu8(lo, hi), p1);
    let m = _mm256_min_epu8(_mm256_min_epu8(mid, side), jump);
    _mm256_adds_epu8(_mm256_sub_epi8(m, pmin), c)
}

/// `NIBBLE_POPCOUNT[16 v + i] = popcount(v ^ i)`: the census cost of a nibble, 16-byte
/// `vpshufb` tables (broadcast to both 128-bit lanes) at offsets `16 v`, padded so that
/// any `u8` offset leaves 16 readable bytes.
static NIBBLE_POPCOUNT: [u8; 256 + 16] = {
    let mut t = [0u8; 256 + 16];
    let mut k = 0;
    while k < 256 {
        t[k] = (((k / 16) ^ (k % 16)) as u8).count_ones() as u8;
        k += 1;
    }
    t
};

/// The left census of a row as table offsets: `out[16 x + p] = 16 x nibble p of
/// census(x)` (`16 W` bytes), four pixels at a time (nibbles split by mask and shift,
/// interleaved, scaled), the rest one by one.
#[inline]
#[target_feature(enable = "avx2")]
fn nibble_offsets(cl: &[u64], out: &mut [u8]) {
    let w = cl.len();
    let out = &mut out[..16 * w];
    let mask = _mm256_set1_epi8(15);
    let full = w / 4 * 4;
    for x in (0..full).step_by(4) {
        let v = {
            let s = &cl[x..x + 4];
            // SAFETY: four readable `u64` (32 bytes); unaligned loads are allowed.
            unsafe { _mm256_loadu_si256(s.as_ptr().cast()) }
        };
        let lo = _mm256_and_si256(v, mask);
        let hi = _mm256_and_si256(_mm256_srli_epi16::<4>(v), mask);
        // Per 128-bit lane: the first pixel's nibbles in order (unpacklo), the second's
        // (unpackhi); times 16 (no carry: every nibble is below 16).
        let a = _mm256_slli_epi16::<4>(_mm256_unpacklo_epi8(lo, hi));
        let b = _mm256_slli_epi16::<4>(_mm256_unpackhi_epi8(lo, hi));
        store8(&mut out[16 * x..], _mm256_permute2x128_si256::<0x20>(a, b));
        store8(
            &mut out[16 * x + 32..],
            _mm256_permute2x128_si256::<0x31>(a, b),
        );
    }
    for x in full..w {
        for p in 0..16 {
            out[16 * x + p] = (((cl[x] >> (4 * p)) & 15) as u8) << 4;
        }
    }
}

/// Inputs and outputs of [`sweep_row`]: one image row of the four-path sweep (see
/// `Ctx::sweep_row` in [`crate::sgm`], whose portable code computes the same integers).
pub(crate) struct Row<'a> {
    /// Left census of the row (`W`).
    pub cl: &'a [u64],
    /// Scratch: the left census as table offsets (`16 W`, see `nibble_offsets`).
    pub nib: &'a mut [u8],
    /// Right census of the row as 8 byte planes, each reversed and padded (`8 (W + D)`).
    pub bytes: &'a [u8],
    /// Scratch: the same as 16 nibble planes (`16 (W + D)`).
    pub planes: &'a mut [u8],
    /// Grey levels of the row and of the row the vertical paths come from, padded by one
    /// entry on each side (pixel `x` at `x + 1`; the pads are the penalties' neighbours at
    /// path starts, where any value gives the same result).
    pub g: &'a [u8],
    pub gp: &'a [u8],
    /// `P2` by intensity difference.
    pub table: &'a [u8; 256],
    /// Scratch: the row's `P2` towards the predecessor of each path (`4 W`).
    pub p2: &'a mut [u8],
    pub p1: u8,
    /// Number of disparities (the rest of `D` is padding).
    pub nd: usize,
    /// Cost of disparities that look outside the right image.
    pub outside: u8,
    /// The row's index (the behind diagonal's slots rotate with it).
    pub y: usize,
    /// The row's sums times 16 (`W D`; see [`sweep_row`]).
    pub sum: &'a mut [i16],
    /// Vertical path, behind diagonal, ahead diagonal: `W`, `W + 1` and `W + 2` slots of
    /// `D + 2` bytes, and their minima (`W`, `W + 1`, `W + 2`). The ahead diagonal keeps
    /// pixel `x` in slot `x + 1`; its slots 0 and `W + 1` hold zeros (see [`sweep_row`]).
    pub v: [&'a mut [u8]; 3],
    pub m: [&'a mut [u8]; 3],
    /// If given, the selection of each pixel from its final sums (the sweep's last pass).
    pub winners: Option<Winners<'a>>,
    /// Uniqueness threshold by best sum (`None`: no uniqueness test).
    pub unique_t: Option<&'a [i16]>,
}

/// One step of a path kept in place in its slot (the vertical path, the diagonal from the
/// pixel behind): the slot holds the previous pixel's costs along the path, `pm` their
/// minimum (in every byte), `p2` the penalty between the two pixels (in every byte); the
/// slot takes the new costs and their minimum is returned (see [`hmin8`]).
#[target_feature(enable = "avx2")]
#[inline]
fn step_in_place<const NC: usize>(
    slot: &mut [u8],
    c: &[__m256i; NC],
    pm: __m256i,
    p2: __m256i,
    p1: __m256i,
) -> __m128i {
    let guard = _mm256_set1_epi8(-1);
    let jump = _mm256_adds_epu8(pm, p2);
    let mut lo = load8(&slot[0..]);
    let mut mn = guard;
    for (k, &ck) in c.iter().enumerate() {
        let mid = load8(&slot[1 + k * B..]);
        let hi = load8(&slot[2 + k * B..]);
        let next_lo = if k + 1 < NC {
            load8(&slot[(k + 1) * B..])
        } else {
            guard
        };
        let v = rec(ck, lo, mid, hi, p1, jump, pm);
        store8(&mut slot[1 + k * B..], v);
        mn = _mm256_min_epu8(mn, v);
        lo = next_lo;
    }
    hmin8(mn)
}

/// Adds the census costs of nibble `P` to `c`: the table of `popcount(left nibble ^ i)`
/// (at offset `off`, 16 times the left nibble) looked up by the right nibbles at `pl`
/// (`32 NC` bytes of plane `P`).
///
/// # Safety
/// The CPU must support AVX2; `pl` must point to `32 NC` readable bytes.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn lookup<const P: usize, const NC: usize>(c: &mut [__m256i; NC], off: u8, pl: *const u8) {
    let t = {
        let t = &NIBBLE_POPCOUNT[usize::from(off)..][..16];
        // SAFETY: 16 readable bytes; unaligned loads are allowed.
        _mm256_broadcastsi128_si256(unsafe { _mm_loadu_si128(t.as_ptr().cast()) })
    };
    for (k, ck) in c.iter_mut().enumerate() {
        // SAFETY: `k B + B <= 32 NC` bytes from `pl`; unaligned loads are allowed.
        let r = unsafe { _mm256_loadu_si256(pl.add(k * B).cast()) };
        *ck = _mm256_add_epi8(*ck, _mm256_shuffle_epi8(t, r));
    }
}

/// One row of the four-path sweep with `NC` chunks of 32 disparities (`D = 32 NC`, `NS =
/// 2 NC` chunks of 16 sums); `BACK`: from the row below and right to left, the sums added
/// into `sum` (the second sweep of eight paths), else from the row above and left to
/// right, the sums written.
///
/// Every path steps from its predecessor's values: a path's start (the band's first row,
/// a row's first pixel, the ahead diagonal's last pixel) steps from zeros with minimum
/// zero, which gives `L = C` as a start does (the caller zeros the paths before a band's
/// first row; the slots of the ahead diagonal's two pads stay zero). The sums are kept
/// times 16 (`maddubs` by 16 instead of 1; at most `16 x 8 x 255 < 2^15`) so that the
/// selection's keys `16 S + c` need no shift; the consumers of the sums compare them or
/// divide two of them.
///
/// # Safety
/// The CPU must support AVX2.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn sweep_row<const NC: usize, const NS: usize, const BACK: bool>(a: Row<'_>) {
    debug_assert!(NS == 2 * NC);
    let dp = NC * B;
    let mut winners = a.winners;
    let s = dp + 2;
    let w = a.cl.len();
    let n = w + dp;
    let mask = _mm256_set1_epi8(15);
    let (planes, bytes) = (&mut a.planes[..16 * n], &a.bytes[..8 * n]);
    for (b, src) in bytes.chunks_exact(n).enumerate() {
        let (lo, hi) = planes[2 * b * n..(2 * b + 2) * n].split_at_mut(n);
        let (sc, rest) = src.as_chunks::<B>();
        for (i, v) in sc.iter().enumerate() {
            let v = load8(v);
            store8(&mut lo[i * B..], _mm256_and_si256(v, mask));
            store8(
                &mut hi[i * B..],
                _mm256_and_si256(_mm256_srli_epi16::<4>(v), mask),
            );
        }
        let done = sc.len() * B;
        for (i, &v) in rest.iter().enumerate() {
            lo[done + i] = v & 15;
            hi[done + i] = v >> 4;
        }
    }
    let planes: &[u8] = planes;
    nibble_offsets(a.cl, a.nib);
    let nib: &[u8] = a.nib;
    let zero = _mm256_setzero_si256();
    let guard = _mm256_set1_epi8(-1);
    let p1 = _mm256_set1_epi8(a.p1 as i8);
    let outside = _mm256_set1_epi8(a.outside as i8);
    let iota = _mm256_setr_epi8(
        0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24,
        25, 26, 27, 28, 29, 30, 31,
    );
    let [v0, v1, v2] = a.v;
    let [m0, m1, m2] = a.m;
    // The per-pixel accesses below go through raw pointers (no bounds checks in the
    // loop): every index is checked against these lengths once, here and in the
    // `debug_assert!`s.
    assert!(v0.len() >= w * s && v1.len() >= (w + 1) * s && v2.len() >= (w + 2) * s);
    assert!(m0.len() >= w && m1.len() > w && m2.len() >= w + 2);
    assert!(a.g.len() >= w + 2 && a.gp.len() >= w + 2 && nib.len() >= 16 * w);
    assert!(a.sum.len() >= w * dp);
    if let Some(wn) = winners.as_ref() {
        assert!([wn.win.len(), wn.ok.len(), wn.num.len(), wn.den.len()] >= [w; 4]);
    }
    let unique_t = a.unique_t.inspect(|t| assert!(t.len() > 8 * 255));
    let (v0, v1, v2) = (v0.as_mut_ptr(), v1.as_mut_ptr(), v2.as_mut_ptr());
    let (m0, m1, m2) = (m0.as_mut_ptr(), m1.as_mut_ptr(), m2.as_mut_ptr());
    // `P2` between each pixel and its predecessor on the horizontal, vertical, behind and
    // ahead paths (padded grey indices: pixel `x` at `x + 1`, the pixel behind at `x`,
    // ahead at `x + 2`, or the other way round in reverse).
    let (xb, xa) = if BACK { (2, 0) } else { (0, 2) };
    let p2 = &mut a.p2[..4 * w];
    for (k, (row, off)) in [(a.g, xb), (a.gp, 1), (a.gp, xb), (a.gp, xa)]
        .into_iter()
        .enumerate()
    {
        let out = &mut p2[k * w..(k + 1) * w];
        // The differences (vectorised), then the table.
        for ((o, &gx), &gn) in out.iter_mut().zip(&a.g[1..=w]).zip(&row[off..off + w]) {
            *o = gx.abs_diff(gn);
        }
    }
    for v in p2.iter_mut() {
        *v = a.table[usize::from(*v)];
    }
    let p2 = p2.as_ptr();
    let (sum, w2) = (a.sum.as_mut_ptr(), 2 * w);
    // SAFETY (of every `unsafe` block in the loop): the pixel `x < W`, the padded indices
    // `x + 2 < W + 2`, the rotated slot `j <= W`, within the lengths asserted above; the
    // slices made from the pointers are distinct slots or rows.
    let slot = |p: *mut u8, k: usize| unsafe { std::slice::from_raw_parts_mut(p.add(k * s), s) };
    // A byte in every byte of a register: `vpbroadcastb` from memory (the compiler
    // goes through a general register otherwise).
    let bcast = |p: *const u8, k: usize| {
        let v: __m256i;
        // SAFETY: reads the byte at `p + k` (in bounds, see above); no other effect.
        unsafe {
            std::arch::asm!(
                "vpbroadcastb {v}, byte ptr [{p}]",
                v = out(ymm_reg) v,
                p = in(reg) p.add(k),
                options(pure, readonly, nostack, preserves_flags),
            )
        };
        v
    };
    let w1 = w + 1;
    let shift = a.y % w1;
    // Row `y` keeps the behind diagonal of pixel `x` in slot `(x - y) mod (W + 1)`, where
    // row `y - 1` (`y + 1` in reverse) left the pixel behind. The row's first pixel has
    // none: its slot is stale (last written two rows ago) and starts from zeros.
    {
        let x = if BACK { w - 1 } else { 0 };
        let j = (x + w1 - shift) % w1;
        slot(v1, j)[1..1 + dp].fill(0);
        unsafe { *m1.add(j) = 0 };
    }
    // The horizontal path, in registers: zeros before the row's first pixel.
    let mut h = [zero; NC];
    let mut h_min = zero;
    // Its values also in memory between guards (`D + 2` bytes, as a slot): the
    // neighbouring disparities `L(d ± 1)` by unaligned loads rather than lane shifts. A
    // pixel's stores are about a pixel's work (more than the reorder window) ahead of the
    // next pixel's loads, so the loads do not wait on them.
    let mut hs = [0u8; 4 * B + 2];
    const { assert!(NC <= 4) };
    (hs[0], hs[dp + 1]) = (u8::MAX, u8::MAX);
    let sixteen = _mm256_set1_epi8(16);
    let max = _mm256_set1_epi16(i16::MAX);
    for i in 0..w {
        let x = if BACK { w - 1 - i } else { i };
        let base = w - 1 - x;
        let lim = (x + 1).min(a.nd);
        // Census costs: per nibble plane, the table of `popcount(left nibble ^ i)` looked
        // up by the right nibbles.
        let mut c = [zero; NC];
        // SAFETY: as above (`16 x + 16 <= 16 W`).
        let offs = unsafe { &*nib.as_ptr().add(16 * x).cast::<[u8; 16]>() };
        debug_assert!(base + dp < n && planes.len() == 16 * n);
        // SAFETY: `base + dp <= W - 1 + D < n`, so the bytes `p n + base .. + D` lie in
        // plane `p` of `planes` (`16 n` bytes, sliced above).
        let pl = unsafe { planes.as_ptr().add(base) };
        // Unrolled over the 16 nibbles (constant shifts, no loop counter).
        macro_rules! nibbles {
            ($($p:literal)*) => {$(
                // SAFETY: as above.
                unsafe { lookup::<$p, NC>(&mut c, offs[$p], pl.add($p * n)) };
            )*};
        }
        nibbles!(0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15);
        if lim < dp {
            for (k, ck) in c.iter_mut().enumerate() {
                let t = lim as i32 - (k * B) as i32;
                if t <= 0 {
                    *ck = outside;
                } else if t < B as i32 {
                    let mask = _mm256_cmpgt_epi8(iota, _mm256_set1_epi8((t - 1) as i8));
                    *ck = _mm256_blendv_epi8(*ck, outside, mask);
                }
            }
        }
        // The padded slot of the ahead diagonal's source.
        let xa = x + xa;
        // Horizontal path, in registers.
        {
            let pm = h_min;
            let jump = _mm256_adds_epu8(pm, bcast(p2, x));
            let mut mn = guard;
            for (k, hk) in h.iter_mut().enumerate() {
                let v = rec(
                    c[k],
                    load8(&hs[k * B..]),
                    *hk,
                    load8(&hs[2 + k * B..]),
                    p1,
                    jump,
                    pm,
                );
                *hk = v;
                mn = _mm256_min_epu8(mn, v);
            }
            for (k, &hk) in h.iter().enumerate() {
                store8(&mut hs[1 + k * B..], hk);
            }
            h_min = _mm256_broadcastb_epi8(hmin8(mn));
        }
        // Vertical path, in place in this pixel's slot.
        let m = step_in_place(slot(v0, x), &c, bcast(m0, x), bcast(p2, w + x), p1);
        unsafe { *m0.add(x) = byte0(m) };
        // Diagonal from the pixel behind, in place like the vertical path.
        let j = {
            let t = x + w1 - shift;
            if t >= w1 { t - w1 } else { t }
        };
        debug_assert!(j <= w);
        let m = step_in_place(slot(v1, j), &c, bcast(m1, j), bcast(p2, w2 + x), p1);
        unsafe { *m1.add(j) = byte0(m) };
        // Diagonal from the pixel ahead (padded slot `xa`), which still holds the previous
        // row, into this pixel's (padded slot `x + 1`).
        {
            let (dst, src) = (slot(v2, x + 1), &*slot(v2, xa));
            let pm = bcast(m2, xa);
            let jump = _mm256_adds_epu8(pm, bcast(p2, w2 + w + x));
            let mut mn = guard;
            for (k, &ck) in c.iter().enumerate() {
                let v = rec(
                    ck,
                    load8(&src[k * B..]),
                    load8(&src[1 + k * B..]),
                    load8(&src[2 + k * B..]),
                    p1,
                    jump,
                    pm,
                );
                store8(&mut dst[1 + k * B..], v);
                mn = _mm256_min_epu8(mn, v);
            }
            unsafe { *m2.add(x + 1) = byte0(hmin8(mn)) };
        }
        // The four paths' sum in `i16`, times 16: the horizontal path from its registers,
        // the others from the slots just written. `unpack` + `maddubs` add two paths'
        // bytes as words, in the order (0-7, 16-23), (8-15, 24-31) of each 32
        // disparities; the lane permutation restores it.
        let out = unsafe { std::slice::from_raw_parts_mut(sum.add(x * dp), dp) };
        // Slices of the constant length `D`: the loads below need no bounds checks.
        let (s0, s1, s2) = (
            &slot(v0, x)[1..1 + dp],
            &slot(v1, j)[1..1 + dp],
            &slot(v2, x + 1)[1..1 + dp],
        );
        let mut sv = [zero; NS];
        for k in 0..NC {
            let (p0, p1, p2) = (
                load8(&s0[k * B..]),
                load8(&s1[k * B..]),
                load8(&s2[k * B..]),
            );
            let lo = _mm256_add_epi16(
                _mm256_maddubs_epi16(_mm256_unpacklo_epi8(h[k], p0), sixteen),
                _mm256_maddubs_epi16(_mm256_unpacklo_epi8(p1, p2), sixteen),
            );
            let hi = _mm256_add_epi16(
                _mm256_maddubs_epi16(_mm256_unpackhi_epi8(h[k], p0), sixteen),
                _mm256_maddubs_epi16(_mm256_unpackhi_epi8(p1, p2), sixteen),
            );
            let w0 = _mm256_permute2x128_si256::<0x20>(lo, hi);
            let w1 = _mm256_permute2x128_si256::<0x31>(lo, hi);
            for (j, v) in [w0, w1].into_iter().enumerate() {
                let o = &mut out[(2 * k + j) * L..];
                let v = if BACK {
                    _mm256_add_epi16(load(o), v)
                } else {
                    v
                };
                store(o, v);
                sv[2 * k + j] = v;
            }
        }
        if let Some(wn) = winners.as_mut() {
            // The selection (see [`Winners`]) of the candidates `0..lim` from the sums in
            // registers. Keys `16 S(d) + c` with `c = 2 j + h` for disparity `d = 16 j + 8
            // h + l` (chunk `j`, half `h`, lane `l < 8`) fit an `i16` below `i16::MAX`
            // (the key of a non-candidate): the smallest key holds the best sum and, among
            // the disparities that attain it, the smallest chunk and half; `phminposuw`
            // then gives the smallest lane: the first disparity attaining the minimum.
            let half_code = _mm256_setr_epi16(0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1);
            let mut keys: [__m256i; NS] = std::array::from_fn(|j| {
                _mm256_or_si256(
                    sv[j],
                    _mm256_add_epi16(half_code, _mm256_set1_epi16(2 * j as i16)),
                )
            });
            if lim < dp {
                // Disparities from `lim` on are not candidates.
                let iota = _mm256_setr_epi16(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
                let lv = _mm256_set1_epi16(lim as i16 - 1);
                for (j, kj) in keys.iter_mut().enumerate() {
                    let d = _mm256_add_epi16(iota, _mm256_set1_epi16((j * L) as i16));
                    *kj = _mm256_blendv_epi8(*kj, max, _mm256_cmpgt_epi16(d, lv));
                }
            }
            // A tree of minima; non-negative keys: the unsigned minimum of the halves,
            // then `phminposuw`.
            let mut mn = keys;
            tree_reduce!(mn, _mm256_min_epi16);
            let half = _mm_min_epu16(
                _mm256_castsi256_si128(mn[0]),
                _mm256_extracti128_si256::<1>(mn[0]),
            );
            let r = _mm_cvtsi128_si32(_mm_minpos_epu16(half)) as u32;
            let key = r & 0xffff;
            let best = (key & !15) as i32;
            let best_d = 8 * (key & 15) as usize + ((r >> 16) & 7) as usize;
            debug_assert!(best_d < lim);
            // The neighbours' sums (`i16::MAX`, above every sum, outside the candidates).
            // SAFETY: `best_d < lim <= D`, so `best_d - 1` and `best_d + 1` index `out`
            // where read.
            let (before, after) = unsafe {
                (
                    if best_d > 0 {
                        *out.get_unchecked(best_d - 1)
                    } else {
                        i16::MAX
                    },
                    if best_d + 1 < lim {
                        *out.get_unchecked(best_d + 1)
                    } else {
                        i16::MAX
                    },
                )
            };
            let (before, after) = (i32::from(before), i32::from(after));
            let mut valid = true;
            if let Some(ut) = unique_t {
                // Valid if every candidate below the threshold `t` is within `best_d ± 1`:
                // their count equals the count among those three. In sixteenths, capped
                // at `i16::MAX` (above every key and sum, not above the sentinels): `16 S <
                // 16 t` iff `key < 16 t` (`16 t` a multiple of 16, the key's code below
                // 16), and every sum is below the cap.
                // SAFETY: `best / 16 <= 8 x 255 < ut.len()`, asserted above.
                let t = i32::from(unsafe { *ut.get_unchecked((best >> 4) as usize) });
                let t = (t << 4).min(i32::from(i16::MAX));
                let tv = _mm256_set1_epi16(t as i16);
                // The negated count per lane, added as a tree (no chain through the
                // compares).
                let mut cnt: [__m256i; NS] =
                    std::array::from_fn(|j| _mm256_cmpgt_epi16(tv, keys[j]));
                tree_reduce!(cnt, _mm256_add_epi16);
                let c32 = _mm256_madd_epi16(cnt[0], _mm256_set1_epi16(-1));
                let c4 = _mm_add_epi32(
                    _mm256_castsi256_si128(c32),
                    _mm256_extracti128_si256::<1>(c32),
                );
                let c2 = _mm_add_epi32(c4, _mm_shuffle_epi32::<0x4E>(c4));
                let c1 = _mm_add_epi32(c2, _mm_shuffle_epi32::<0xB1>(c2));
                let below = _mm_cvtsi128_si32(c1);
                let near = i32::from(before < t) + i32::from(best < t) + i32::from(after < t);
                valid = below == near;
            }
            // The parabola through the neighbours (at the ends of the candidates, where a
            // neighbour is the sentinel, `select_row` drops it).
            unsafe {
                *wn.win.get_unchecked_mut(x) = best_d as i32;
                *wn.ok.get_unchecked_mut(x) = -i32::from(valid);
                *wn.num.get_unchecked_mut(x) = before - after;
                *wn.den.get_unchecked_mut(x) = 2 * (before - 2 * best + after);
            }
        }
    }
}

/// `rb[W - 1 - x + d] = min(rb[..], S(x, d))` over the row's sums `sum` (`W D`, `D = 16
/// NC`): the minima along the diagonals, for the left-right check. The `NC` registers
/// hold one window of `D` running minima, indices `W - 1 - x .. W - 1 - x + D`; from one
/// pixel to the next the whole window slides one lane up (so that no load overlaps the
/// previous pixel's stores), and the lane that leaves it at the top is final: no later
/// pixel reaches that index. Only `rb`'s entries `0..W - 1 + D` are written.
///
/// # Safety
/// The CPU must support AVX2.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn diagonal_minima<const NC: usize>(sum: &[i16], rb: &mut [i16]) {
    let dp = NC * L;
    let w = sum.len() / dp;
    let max = _mm256_set1_epi16(i16::MAX);
    let mut win = [max; NC];
    for (x, sx) in sum.chunks_exact(dp).enumerate() {
        if x > 0 {
            // The top lane holds index (W - 1 - (x - 1)) + D - 1.
            rb[w + dp - 1 - x] = _mm256_extract_epi16::<15>(win[NC - 1]) as i16;
            // Lane l of chunk j moves to l + 1 (lane 15 to lane 0 of chunk j + 1), the
            // bottom lane starts at the maximum.
            for j in (0..NC).rev() {
                let below = if j == 0 { max } else { win[j - 1] };
                win[j] = _mm256_alignr_epi8::<14>(
                    win[j],
                    _mm256_permute2x128_si256::<0x21>(below, win[j]),
                );
            }
        }
        for (j, wj) in win.iter_mut().enumerate() {
            *wj = _mm256_min_epi16(*wj, load(&sx[j * L..]));
        }
    }
    // The window of the last pixel (x = W - 1): indices 16 j + l.
    for (j, wj) in win.iter().enumerate() {
        store(&mut rb[j * L..], *wj);
    }
}

/// Per pixel of a row, the selection's integers before the left-right check: the winner,
/// -1 where it passed the uniqueness test (0 where not), and the sub-pixel parabola's
/// `S(d-1) - S(d+1)` and `2 (S(d-1) - 2 S(d) + S(d+1))` (in sixteenths, from the sums as
/// [`sweep_row`] keeps them; meaningless at the ends of the candidates, where
/// [`select_row`] drops them). Written by the sweep ([`Row::winners`]).
pub(crate) struct Winners<'a> {
    pub win: &'a mut [i32],
    pub ok: &'a mut [i32],
    pub num: &'a mut [i32],
    pub den: &'a mut [i32],
}

/// Inputs and outputs of [`select_row`]: winner-takes-all, uniqueness, the left-right
/// check and sub-pixel refinement of one row (as `Ctx::select_row` in [`crate::sgm`],
/// whose portable code computes the same values).
pub(crate) struct Select<'a> {
    /// The row's sums (`W D`, times 16 as [`sweep_row`] writes them).
    pub sum: &'a [i16],
    /// Right-image minima along the diagonals, indexed `W - 1 - x_r + d`.
    pub right_best: &'a [i16],
    /// Maximum left-right disagreement (negative: no check).
    pub lr_max_diff: i32,
    /// Number of disparities (the rest of `D` is padding).
    pub nd: usize,
    /// Texture sums of the row and their threshold (0: no test).
    pub tex: &'a [u16],
    pub tex_min: u16,
    /// The row's winners (`W` each, padded to a multiple of 32), written by the sweep.
    pub winners: Winners<'a>,
    /// The row's disparities.
    pub out: &'a mut [f32],
}

/// The smallest of `N` values (a tree of minima: no chain through the loads).
#[inline(always)]
fn tree_min<const N: usize>(v: [i16; N]) -> i16 {
    let mut m = v;
    let mut n = N;
    while n > 1 {
        let half = n.div_ceil(2);
        for j in 0..n / 2 {
            m[j] = m[j].min(m[j + half]);
        }
        n = half;
    }
    m[0]
}

/// The left-right check of the pixels `xs` with `lr_max_diff = r = N / 2` (`N` odd):
/// the minimum of `S(x_r + k, k)` for `k` within `r` of the winner (clamped to the
/// candidates and the row; repeated entries do not change a minimum) against the
/// diagonal's, `right_best` (see [`Select`]); `ok` cleared where it fails. `S(x_r + k, k)`
/// lies at `x_r D + k (D + 1)`: away from the ends (the usual case) the `N` loads of one
/// slice, no clamping.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn lr_check<const N: usize>(
    sum: &[i16],
    right_best: &[i16],
    win: &[i32],
    ok: &mut [i32],
    xs: std::ops::Range<usize>,
    dp: usize,
    nd: usize,
    w: usize,
) {
    let r = N / 2;
    let st = dp + 1;
    let (sum, right_best) = (&sum[..w * dp], &right_best[..w]);
    assert!(nd <= dp);
    for (x, (&bd, o)) in xs.clone().zip(win[xs.clone()].iter().zip(&mut ok[xs])) {
        let bd = bd as usize;
        // A winner is a candidate: `bd <= x`, `bd < nd`.
        debug_assert!(bd <= x && bd < nd);
        let xr = x - bd;
        let right_min = right_best[w - 1 - xr];
        let near = if bd >= r && bd + r < nd && x + r < w {
            // From `S(x - r, bd - r)` to `S(x + r, bd + r)`, at `(x + r) D + bd + r < W D`
            // (`bd + r < nd <= D`).
            let c = sum[(x - r) * dp + bd - r..].as_ptr();
            // SAFETY: `c + k (D + 1)` for `k < N` lies within `sum`, as above.
            tree_min::<N>(std::array::from_fn(|k| unsafe { *c.add(k * st) }))
        } else {
            let lo = bd.saturating_sub(r);
            let hi = (bd + r).min(nd - 1).min(w - 1 - xr);
            let diag = &sum[xr * dp..];
            tree_min::<N>(std::array::from_fn(|k| diag[(lo + k).min(hi) * st]))
        };
        *o &= -i32::from(near <= right_min);
    }
}

/// Selection of one row with `NC` chunks of 16 disparities (`D = 16 NC <= 128`, `NC`
/// even) from the winners the sweep has selected: the texture test, the left-right check,
/// and the sub-pixel parabolas solved eight at a time (one vector division instead of a
/// scalar one per pixel; the same IEEE operations on the same exact integers, or their
/// multiples by 16, as `sgm::subpixel`).
///
/// # Safety
/// The CPU must support AVX2.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn select_row<const NC: usize>(a: Select<'_>) {
    const PB: usize = crate::sgm::SELECT_BLOCK;
    let dp = NC * L;
    let w = a.out.len();
    let Winners { win, ok, num, den } = a.winners;
    // Padded to whole blocks: the last block's vector loads stay inside.
    debug_assert!([win.len(), ok.len(), num.len(), den.len()] == [w.div_ceil(PB) * PB; 4]);
    let mut res = [0f32; PB];
    for x0 in (0..w).step_by(PB) {
        let n = (w - x0).min(PB);
        // (Every texture sum passes a threshold of 0: no test.)
        for (o, &t) in ok[x0..x0 + n].iter_mut().zip(&a.tex[x0..x0 + n]) {
            *o &= -i32::from(t >= a.tex_min);
        }
        if a.lr_max_diff >= 0 {
            // Left-right check, a second pass over the block so that its loads (along
            // the diagonals, up to `D` pixels back) do not wait on each other.
            let (s, rb, xs) = (a.sum, a.right_best, x0..x0 + n);
            match a.lr_max_diff {
                0 => lr_check::<1>(s, rb, win, ok, xs, dp, a.nd, w),
                1 => lr_check::<3>(s, rb, win, ok, xs, dp, a.nd, w),
                2 => lr_check::<5>(s, rb, win, ok, xs, dp, a.nd, w),
                3 => lr_check::<7>(s, rb, win, ok, xs, dp, a.nd, w),
                r => {
                    let r = r as usize;
                    for x in xs {
                        let best_d = win[x] as usize;
                        let xr = x - best_d;
                        let right_min = rb[w - 1 - xr];
                        let lo = best_d.saturating_sub(r);
                        let hi = (best_d + r).min(a.nd - 1).min(w - 1 - xr);
                        let diag = &s[xr * dp..];
                        let near = (0..=2 * r)
                            .map(|o| diag[(lo + o).min(hi) * (dp + 1)])
                            .min()
                            .unwrap_or(i16::MAX);
                        ok[x] &= -i32::from(near <= right_min);
                    }
                }
            }
        }
        let zero = _mm256_setzero_ps();
        let (lo, hi) = (_mm256_set1_ps(-0.5), _mm256_set1_ps(0.5));
        let inf = _mm256_set1_ps(f32::INFINITY);
        let ld = |s: &[i32], g: usize| {
            let s = &s[x0 + 8 * g..x0 + 8 * g + 8];
            // SAFETY: eight readable `i32`.
            unsafe { _mm256_loadu_si256(s.as_ptr().cast()) }
        };
        let iota = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let (zero_i, nd1) = (_mm256_setzero_si256(), _mm256_set1_epi32(a.nd as i32 - 1));
        for g in 0..n.div_ceil(8) {
            let wv = ld(win, g);
            let xv = _mm256_add_epi32(iota, _mm256_set1_epi32((x0 + 8 * g) as i32));
            // A parabola only inside the candidates `0..min(x + 1, nd)`: `0 < d < x` and
            // `d < nd - 1` (the sweep leaves the ends' integers unmasked).
            let inside = _mm256_and_si256(
                _mm256_and_si256(_mm256_cmpgt_epi32(wv, zero_i), _mm256_cmpgt_epi32(xv, wv)),
                _mm256_cmpgt_epi32(nd1, wv),
            );
            let nv = _mm256_cvtepi32_ps(ld(num, g));
            let dv = _mm256_cvtepi32_ps(_mm256_and_si256(ld(den, g), inside));
            // `den > 0`: the offset of the vertex, clamped; otherwise 0.
            let off = _mm256_min_ps(_mm256_max_ps(_mm256_div_ps(nv, dv), lo), hi);
            let off = _mm256_and_ps(off, _mm256_cmp_ps::<_CMP_GT_OQ>(dv, zero));
            let d = _mm256_add_ps(_mm256_cvtepi32_ps(wv), off);
            let d = _mm256_blendv_ps(inf, d, _mm256_castsi256_ps(ld(ok, g)));
            // SAFETY: eight writable `f32` at `8 g < PB`.
            unsafe { _mm256_storeu_ps(res[8 * g..8 * g + 8].as_mut_ptr(), d) };
        }
        a.out[x0..x0 + n].copy_from_slice(&res[..n]);
    }
}

/// One byte plane of the census (as `sgm::census_plane`): bit `i` of `out[x]` set where
/// `srcs[i][x] < centre[x]` (unsigned: where `max(s, c) != s`), 32 pixels at a time, the
/// rest one by one.
///
/// # Safety
/// The CPU must support AVX2.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn census_plane<const K: usize>(srcs: [&[u8]; K], centre: &[u8], out: &mut [u8]) {
    let w = out.len();
    let srcs = srcs.map(|s| &s[..w]);
    let centre = &centre[..w];
    let full = w / B * B;
    let ptrs = srcs.map(|s| s.as_ptr());
    for x in (0..full).step_by(B) {
        let c = load8(&centre[x..]);
        let mut acc = _mm256_setzero_si256();
        for (bit, p) in ptrs.iter().enumerate() {
            // SAFETY: `x + 32 <= W`, the length of every source; unaligned loads are allowed.
            let v = unsafe { _mm256_loadu_si256(p.add(x).cast()) };
            let ge = _mm256_cmpeq_epi8(_mm256_max_epu8(v, c), v);
            acc = _mm256_or_si256(acc, _mm256_andnot_si256(ge, _mm256_set1_epi8(1 << bit)));
        }
        store8(&mut out[x..], acc);
    }
    for x in full..w {
        let c = centre[x];
        out[x] = srcs
            .iter()
            .enumerate()
            .fold(0, |acc, (bit, s)| acc | (u8::from(s[x] < c) << bit));
    }
}

/// The census of one row from its 8 byte planes (`planes[b W + x]` = byte `b` of pixel
/// `x`) into `out` (`W` values, `u64::from_le_bytes` of the pixel's 8 bytes): 32 pixels
/// at a time as an 8 x 32 byte transpose (bytes, words, double words interleaved), the
/// rest one by one.
///
/// # Safety
/// The CPU must support AVX2.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn pack_census_row(planes: &[u8], out: &mut [u64]) {
    let w = out.len();
    let planes = &planes[..8 * w];
    let full = w / B * B;
    let st = |o: &mut [u64], v: __m256i| {
        let o = &mut o[..4];
        // SAFETY: four writable `u64` (32 bytes); unaligned stores are allowed.
        unsafe { _mm256_storeu_si256(o.as_mut_ptr().cast(), v) }
    };
    for x0 in (0..full).step_by(B) {
        let p: [__m256i; 8] = std::array::from_fn(|b| load8(&planes[b * w + x0..]));
        // Byte pairs (planes 2i, 2i + 1) of pixels 0-7 | 16-23 and 8-15 | 24-31.
        let a: [[__m256i; 2]; 4] = std::array::from_fn(|i| {
            [
                _mm256_unpacklo_epi8(p[2 * i], p[2 * i + 1]),
                _mm256_unpackhi_epi8(p[2 * i], p[2 * i + 1]),
            ]
        });
        for (h, base) in [0usize, 8].into_iter().enumerate() {
            // Quads of planes 0-3 and 4-7: pixels base + 0-3 | 16 + base + 0-3, and
            // base + 4-7 | 16 + base + 4-7.
            let q = |lo: usize| {
                [
                    _mm256_unpacklo_epi16(a[lo][h], a[lo + 1][h]),
                    _mm256_unpackhi_epi16(a[lo][h], a[lo + 1][h]),
                ]
            };
            let (q0, q1) = (q(0), q(2));
            for k in 0..2 {
                // Pixels base + 4k + 0-1 | + 16, and base + 4k + 2-3 | + 16.
                let e = _mm256_unpacklo_epi32(q0[k], q1[k]);
                let f = _mm256_unpackhi_epi32(q0[k], q1[k]);
                let x = x0 + base + 4 * k;
                st(&mut out[x..], _mm256_permute2x128_si256::<0x20>(e, f));
                st(&mut out[x + 16..], _mm256_permute2x128_si256::<0x31>(e, f));
            }
        }
    }
    for (x, o) in out.iter_mut().enumerate().skip(full) {
        *o = u64::from_le_bytes(std::array::from_fn(|b| planes[b * w + x]));
    }
}
