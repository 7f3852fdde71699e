//! The z-buffer rasteriser.
//!
//! Per camera and frame:
//! 1. **Setup** (in parallel over [`SETUP_CHUNKS`] fixed runs of instances of about equal
//!    triangle counts, each run in scene order into its own buffers, then concatenated in
//!    scene order, so the triangle list does not depend on the threads): each instance's
//!    vertices go to the optical frame; instances whose bounding sphere is outside the frustum are skipped;
//!    back-facing triangles (`n . p0 >= 0` for the outward normal `n` and a vertex `p0`,
//!    the camera at the origin) are dropped; the rest are clipped (Sutherland–Hodgman)
//!    against `z = near` and four side planes a guard band of [`GUARD`] px outside the
//!    image (so the fixed-point screen coordinates stay small), projected, snapped to
//!    1/256 px and split into a fan. Per triangle the attributes are set up as affine
//!    functions of the pixel `(u, v)`: `1/z` from the triangle's plane (`n . p = d` gives
//!    `1/z = n . ((u - cx)/fx, (v - cy)/fy, 1) / d`, exact in f64 for planar triangles),
//!    and `a/z` for the texture coordinates and the shading intensity (perspective
//!    correct: `a = g . p + h` on the plane, so `a/z = g . dir + h / z`).
//! 2. **Rasterisation** on horizontal bands of [`BAND_ROWS`] rows, in parallel (rayon):
//!    each band walks the triangle list in order (a compact array of the triangles' row
//!    ranges skips those outside the band), with integer edge functions at pixel centres
//!    (exact, so a pixel's coverage does not depend on where the band starts; on a row of
//!    a triangle at least [`SPAN_MIN`] px wide the covered run of pixels is solved from the
//!    three edge functions with exact integer divisions instead of testing every pixel of
//!    the bounding box) and the top-left fill rule (a pixel exactly on an edge belongs to the
//!    triangle for which that edge is a top or a left edge, so a shared edge draws every
//!    pixel once); the depth test keeps the larger `1/z` (strictly: the first triangle in
//!    scene order wins a tie), and only the triangle index is stored.
//! 3. **Shading** (deferred, same band, row by row, run by run of pixels of one triangle, so
//!    the triangle's constants and the row's terms are loaded once per run): per pixel of
//!    the surviving triangle: depth `z`, texture coordinates, mip level from their analytic
//!    derivatives (from the squared footprint's binary exponent, no square root), texture
//!    colour, Lambert intensity (interpolated from the vertices), id.
//!
//! The output is bit-identical for any number of threads: every pixel is computed by the
//! same operations in the same order whatever band carries it.

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use super::mesh::Mesh;
use super::texture::Texture;

/// Rows per band of parallel work.
pub const BAND_ROWS: usize = 16;
/// Runs of instances set up in parallel (fixed, so the result is the same on any number
/// of threads).
pub const SETUP_CHUNKS: usize = 8;
/// Bounding-box width (px) from which a triangle's rows are solved for their covered run
/// rather than scanned pixel by pixel.
pub const SPAN_MIN: i64 = 8;
/// Guard band of the side clipping planes (px).
pub const GUARD: f64 = 16.0;
/// Sub-pixel bits of the snapped screen coordinates.
const SUB: i64 = 256;
/// No triangle at a pixel.
const NONE: u32 = u32::MAX;

/// The pinhole geometry the rasteriser draws with (no distortion).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Focal length x (px).
    pub fx: f64,
    /// Focal length y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// Near distance (m).
    pub near: f64,
    /// Far distance (m).
    pub far: f64,
}

/// A posed, textured mesh.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Instance {
    pub mesh: usize,
    pub rot: Matrix3<f64>,
    pub trans: Vector3<f64>,
    pub color: [f32; 3],
    pub texture: u32,
    pub id: u32,
    /// Radius of the mesh's bounding sphere about its origin.
    pub bound: f64,
}

#[derive(Clone, Copy, Debug)]
struct Setup {
    s: [f64; 3],
    t: [f64; 3],
    i: [f64; 3],
    w: [f64; 3],
    color: [f32; 3],
    texture: u32,
    id: u32,
}

#[derive(Clone, Copy, Debug)]
struct RasterTri {
    /// Per edge `A, B, C` of `E = A x + B y + C` (fixed point), minus the fill-rule bias.
    edge: [[i64; 3]; 3],
    w: [f64; 3],
    x0: i64,
    x1: i64,
    y0: i64,
    y1: i64,
    setup: u32,
}

/// Setup buffers of one run of instances.
#[derive(Clone, Debug, Default)]
struct Chunk {
    cam: Vec<Vector3<f64>>,
    inten: Vec<f64>,
    setups: Vec<Setup>,
    tris: Vec<RasterTri>,
    poly: Vec<Vector3<f64>>,
    tmp: Vec<Vector3<f64>>,
}

/// The rasteriser's buffers, sized on first use and reused.
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    chunks: Vec<Chunk>,
    /// Instance index where each chunk starts, and the number of instances last.
    bounds: Vec<usize>,
    setups: Vec<Setup>,
    tris: Vec<RasterTri>,
    /// First and last row of each triangle of `tris`.
    rows: Vec<[i32; 2]>,
    wbuf: Vec<f64>,
    sid: Vec<u32>,
    /// Rasterise with the baseline instruction set even where the CPU has AVX2 (the
    /// images are the same; for tests comparing the two).
    pub(crate) portable: bool,
}

impl Workspace {
    /// Number of triangles rasterised in the last frame (after culling and clipping).
    pub fn triangles(&self) -> usize {
        self.tris.len()
    }
}

/// Clip a convex polygon (camera frame) against `plane . (x, y, z) + off >= 0`.
fn clip(src: &[Vector3<f64>], dst: &mut Vec<Vector3<f64>>, plane: &Vector3<f64>, off: f64) {
    dst.clear();
    let n = src.len();
    for k in 0..n {
        let a = src[k];
        let b = src[(k + 1) % n];
        let da = plane.dot(&a) + off;
        let db = plane.dot(&b) + off;
        if da >= 0.0 {
            dst.push(a);
        }
        if (da >= 0.0) != (db >= 0.0) {
            let t = da / (da - db);
            dst.push(a + (b - a) * t);
        }
    }
}

/// The clipping planes `(normal, offset)` of a camera: near, then the four sides with the
/// guard band.
fn planes(c: &Intrinsics) -> [(Vector3<f64>, f64); 5] {
    let (w, h) = ((c.width - 1) as f64, (c.height - 1) as f64);
    [
        (Vector3::new(0.0, 0.0, 1.0), -c.near),
        (Vector3::new(c.fx, 0.0, c.cx + GUARD), 0.0),
        (Vector3::new(-c.fx, 0.0, w + GUARD - c.cx), 0.0),
        (Vector3::new(0.0, c.fy, c.cy + GUARD), 0.0),
        (Vector3::new(0.0, -c.fy, h + GUARD - c.cy), 0.0),
    ]
}

/// Split the instances into [`SETUP_CHUNKS`] runs of about equal triangle counts
/// (`bounds[k]..bounds[k + 1]`).
fn partition(bounds: &mut Vec<usize>, meshes: &[Mesh], instances: &[Instance]) {
    if bounds.len() == SETUP_CHUNKS + 1 && bounds[SETUP_CHUNKS] == instances.len() {
        return;
    }
    let total: usize = instances
        .iter()
        .map(|i| meshes[i.mesh].triangles.len())
        .sum();
    bounds.clear();
    bounds.push(0);
    let mut acc = 0;
    for (k, inst) in instances.iter().enumerate() {
        acc += meshes[inst.mesh].triangles.len();
        // Close run `j` once it holds its share of the triangles.
        while bounds.len() < SETUP_CHUNKS && acc * SETUP_CHUNKS >= total * bounds.len() {
            bounds.push(k + 1);
        }
    }
    while bounds.len() <= SETUP_CHUNKS {
        bounds.push(instances.len());
    }
}

#[allow(clippy::too_many_arguments)]
/// Build the triangle list of one view. `cam_rot`, `cam_trans`: the optical frame's pose
/// in the world; `light`: unit vector towards the light (world).
pub(crate) fn setup(
    ws: &mut Workspace,
    meshes: &[Mesh],
    instances: &[Instance],
    cam_rot: &Matrix3<f64>,
    cam_trans: &Vector3<f64>,
    c: &Intrinsics,
    light: &Vector3<f64>,
    ambient: f64,
) {
    partition(&mut ws.bounds, meshes, instances);
    ws.chunks.resize_with(SETUP_CHUNKS, Chunk::default);
    let bounds = &ws.bounds;
    ws.chunks.par_iter_mut().enumerate().for_each(|(k, ch)| {
        setup_run(
            ch,
            meshes,
            &instances[bounds[k]..bounds[k + 1]],
            cam_rot,
            cam_trans,
            c,
            light,
            ambient,
        );
    });
    ws.setups.clear();
    ws.tris.clear();
    ws.rows.clear();
    for ch in &ws.chunks {
        let offset = ws.setups.len() as u32;
        ws.setups.extend_from_slice(&ch.setups);
        for t in &ch.tris {
            ws.tris.push(RasterTri {
                setup: t.setup + offset,
                ..*t
            });
            ws.rows.push([t.y0 as i32, t.y1 as i32]);
        }
    }
}

/// [`setup`] of one run of instances into `ch` (setup indices local to the run).
#[allow(clippy::too_many_arguments)]
fn setup_run(
    ch: &mut Chunk,
    meshes: &[Mesh],
    instances: &[Instance],
    cam_rot: &Matrix3<f64>,
    cam_trans: &Vector3<f64>,
    c: &Intrinsics,
    light: &Vector3<f64>,
    ambient: f64,
) {
    ch.setups.clear();
    ch.tris.clear();
    let planes = planes(c);
    let mut poly = std::mem::take(&mut ch.poly);
    let mut tmp = std::mem::take(&mut ch.tmp);
    let rt = cam_rot.transpose();
    for inst in instances {
        let mesh = &meshes[inst.mesh];
        let rc = rt * inst.rot;
        let tc = rt * (inst.trans - cam_trans);
        // Frustum culling of the bounding sphere.
        if inst.bound.is_finite() {
            let culled = planes
                .iter()
                .any(|(n, off)| (n.dot(&tc) + off) / n.norm() < -inst.bound)
                || tc.z - inst.bound > c.far;
            if culled {
                continue;
            }
        }
        ch.cam.clear();
        ch.inten.clear();
        for (p, n) in mesh.positions.iter().zip(&mesh.normals) {
            ch.cam.push(rc * p + tc);
            let nw = inst.rot * n;
            ch.inten
                .push(ambient + (1.0 - ambient) * nw.dot(light).max(0.0));
        }
        for tri in &mesh.triangles {
            let [i0, i1, i2] = tri.map(|i| i as usize);
            let (p0, p1, p2) = (ch.cam[i0], ch.cam[i1], ch.cam[i2]);
            let e1 = p1 - p0;
            let e2 = p2 - p0;
            let n = e1.cross(&e2);
            let d = n.dot(&p0);
            // Front-facing iff the camera (origin) is on the outer side: n . (0 - p0) > 0.
            if d.is_nan() || d >= 0.0 {
                continue;
            }
            // Trivial reject / accept against the planes.
            let mut all_in = true;
            let mut out = false;
            for (pn, off) in &planes {
                let ins = [p0, p1, p2].map(|p| pn.dot(&p) + off >= 0.0);
                if !ins[0] && !ins[1] && !ins[2] {
                    out = true;
                    break;
                }
                all_in &= ins[0] && ins[1] && ins[2];
            }
            if out {
                continue;
            }
            poly.clear();
            poly.extend_from_slice(&[p0, p1, p2]);
            if !all_in {
                for (pn, off) in &planes {
                    clip(&poly, &mut tmp, pn, *off);
                    std::mem::swap(&mut poly, &mut tmp);
                    if poly.len() < 3 {
                        break;
                    }
                }
                if poly.len() < 3 {
                    continue;
                }
            }
            // Affine attribute functions of the pixel (u, v).
            let wu = n.x / (c.fx * d);
            let wv = n.y / (c.fy * d);
            let wc = (n.z - n.x * c.cx / c.fx - n.y * c.cy / c.fy) / d;
            let w = [wu, wv, wc];
            let nn = n.dot(&n);
            let b1 = e2.cross(&n) / nn;
            let b2 = n.cross(&e1) / nn;
            let affine = |a0: f64, a1: f64, a2: f64| -> [f64; 3] {
                let g = b1 * (a1 - a0) + b2 * (a2 - a0);
                let h = a0 - g.dot(&p0);
                [
                    g.x / c.fx + h * wu,
                    g.y / c.fy + h * wv,
                    g.z - g.x * c.cx / c.fx - g.y * c.cy / c.fy + h * wc,
                ]
            };
            let (st0, st1, st2) = (mesh.st[i0], mesh.st[i1], mesh.st[i2]);
            let setup_index = ch.setups.len() as u32;
            ch.setups.push(Setup {
                s: affine(st0[0], st1[0], st2[0]),
                t: affine(st0[1], st1[1], st2[1]),
                i: affine(ch.inten[i0], ch.inten[i1], ch.inten[i2]),
                w,
                color: inst.color,
                texture: inst.texture,
                id: inst.id,
            });
            // Project and snap, then fan.
            let snap = |p: &Vector3<f64>| -> (i64, i64) {
                let u = c.fx * p.x / p.z + c.cx;
                let v = c.fy * p.y / p.z + c.cy;
                (
                    (u * SUB as f64).round() as i64,
                    (v * SUB as f64).round() as i64,
                )
            };
            let q0 = snap(&poly[0]);
            for k in 1..poly.len() - 1 {
                let (mut q1, mut q2) = (snap(&poly[k]), snap(&poly[k + 1]));
                let area = (q1.0 - q0.0) * (q2.1 - q0.1) - (q1.1 - q0.1) * (q2.0 - q0.0);
                if area == 0 {
                    continue;
                }
                if area < 0 {
                    std::mem::swap(&mut q1, &mut q2);
                }
                let vs = [q0, q1, q2];
                let mut edge = [[0i64; 3]; 3];
                for e in 0..3 {
                    let (a, b) = (vs[e], vs[(e + 1) % 3]);
                    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
                    // E(p) = dx (py - ay) - dy (px - ax), > 0 inside.
                    let top_left = dy < 0 || (dy == 0 && dx > 0);
                    edge[e] = [-dy, dx, dy * a.0 - dx * a.1 - if top_left { 0 } else { 1 }];
                }
                let minx = q0.0.min(q1.0).min(q2.0);
                let maxx = q0.0.max(q1.0).max(q2.0);
                let miny = q0.1.min(q1.1).min(q2.1);
                let maxy = q0.1.max(q1.1).max(q2.1);
                let x0 = (minx + SUB - 1).div_euclid(SUB).max(0);
                let x1 = maxx.div_euclid(SUB).min(c.width as i64 - 1);
                let y0 = (miny + SUB - 1).div_euclid(SUB).max(0);
                let y1 = maxy.div_euclid(SUB).min(c.height as i64 - 1);
                if x0 > x1 || y0 > y1 {
                    continue;
                }
                ch.tris.push(RasterTri {
                    edge,
                    w,
                    x0,
                    x1,
                    y0,
                    y1,
                    setup: setup_index,
                });
            }
        }
    }
    ch.poly = poly;
    ch.tmp = tmp;
}

/// Rasterise and shade the triangle list of [`setup`] into the images (row-major,
/// `width * height` each). Pixels without a surface get `background`, depth `inf`, id 0.
pub(crate) fn rasterise(
    ws: &mut Workspace,
    c: &Intrinsics,
    textures: &[Texture],
    background: [u8; 3],
    rgb: &mut [[u8; 3]],
    depth: &mut [f32],
    ids: &mut [u32],
) {
    let n = c.width * c.height;
    ws.wbuf.resize(n, 0.0);
    ws.sid.resize(n, NONE);
    let width = c.width;
    let chunk = BAND_ROWS * width;
    let ctx = BandCtx {
        tris: &ws.tris,
        rows: &ws.rows,
        setups: &ws.setups,
        textures,
        background,
        width,
        w_far: 1.0 / c.far,
        #[cfg(target_arch = "x86_64")]
        avx2: !ws.portable && std::arch::is_x86_feature_detected!("avx2"),
        #[cfg(not(target_arch = "x86_64"))]
        avx2: false,
    };
    rgb.par_chunks_mut(chunk)
        .zip(depth.par_chunks_mut(chunk))
        .zip(ids.par_chunks_mut(chunk))
        .zip(ws.wbuf.par_chunks_mut(chunk))
        .zip(ws.sid.par_chunks_mut(chunk))
        .enumerate()
        .for_each(|(band, ((((rgb, depth), ids), wb), sb))| {
            ctx.band(band, rgb, depth, ids, wb, sb);
        });
}

/// What every band of [`rasterise`] reads.
struct BandCtx<'a> {
    tris: &'a [RasterTri],
    rows: &'a [[i32; 2]],
    setups: &'a [Setup],
    textures: &'a [Texture],
    background: [u8; 3],
    width: usize,
    w_far: f64,
    /// Whether the CPU has AVX2 (and so SSE4.1's rounding instructions).
    avx2: bool,
}

impl BandCtx<'_> {
    /// Rasterise and shade band `band` with the widest instruction set the CPU has (the
    /// same floating-point operations on every path: no fused multiply-adds, and the
    /// hardware `floor` equals [`super::texture::floor`]; so the images do not depend on
    /// it).
    #[allow(clippy::too_many_arguments)]
    fn band(
        &self,
        band: usize,
        rgb: &mut [[u8; 3]],
        depth: &mut [f32],
        ids: &mut [u32],
        wb: &mut [f64],
        sb: &mut [u32],
    ) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: the CPU supports AVX2 (`is_x86_feature_detected!` in `rasterise`).
            #[allow(unsafe_code)]
            unsafe {
                self.band_avx2(band, rgb, depth, ids, wb, sb)
            };
            return;
        }
        self.band_body::<false>(band, rgb, depth, ids, wb, sb);
    }

    /// [`Self::band_body`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    fn band_avx2(
        &self,
        band: usize,
        rgb: &mut [[u8; 3]],
        depth: &mut [f32],
        ids: &mut [u32],
        wb: &mut [f64],
        sb: &mut [u32],
    ) {
        self.band_body::<true>(band, rgb, depth, ids, wb, sb);
    }

    /// One band; `HW`: the hardware `floor` may be used (SSE4.1).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn band_body<const HW: bool>(
        &self,
        band: usize,
        rgb: &mut [[u8; 3]],
        depth: &mut [f32],
        ids: &mut [u32],
        wb: &mut [f64],
        sb: &mut [u32],
    ) {
        let (tris, rows, setups, textures) = (self.tris, self.rows, self.setups, self.textures);
        let (width, w_far, background) = (self.width, self.w_far, self.background);
        let ys = (band * BAND_ROWS) as i64;
        let ye = ys + (sb.len() / width) as i64 - 1;
        wb.fill(0.0);
        sb.fill(NONE);
        let (ys32, ye32) = (ys as i32, ye as i32);
        for (tri, r) in tris.iter().zip(rows) {
            if r[1] < ys32 || r[0] > ye32 {
                continue;
            }
            let [e0, e1, e2] = tri.edge;
            let px0 = tri.x0 * SUB;
            let wide = tri.x1 - tri.x0 >= SPAN_MIN;
            for y in tri.y0.max(ys)..=tri.y1.min(ye) {
                let py = y * SUB;
                if wide {
                    // The covered run: E(x) = A SUB x + (B py + C) >= 0 for each edge.
                    let (mut xs, mut xe) = (tri.x0, tri.x1);
                    for e in [e0, e1, e2] {
                        let ax = e[0] * SUB;
                        let rest = e[1] * py + e[2];
                        if ax > 0 {
                            // x >= ceil(-rest / ax)
                            xs = xs.max(-(rest.div_euclid(ax)));
                        } else if ax < 0 {
                            // x <= floor(rest / -ax)
                            xe = xe.min(rest.div_euclid(-ax));
                        } else if rest < 0 {
                            xe = xs - 1;
                        }
                    }
                    let row = (y - ys) as usize * width;
                    let wy = tri.w[1] * y as f64 + tri.w[2];
                    for x in xs..=xe {
                        let wv = tri.w[0] * x as f64 + wy;
                        let k = row + x as usize;
                        if wv > wb[k] && wv >= w_far {
                            wb[k] = wv;
                            sb[k] = tri.setup;
                        }
                    }
                    continue;
                }
                let mut a = e0[0] * px0 + e0[1] * py + e0[2];
                let mut b = e1[0] * px0 + e1[1] * py + e1[2];
                let mut d = e2[0] * px0 + e2[1] * py + e2[2];
                let (sa, sb_, sd) = (e0[0] * SUB, e1[0] * SUB, e2[0] * SUB);
                let row = (y - ys) as usize * width;
                let wy = tri.w[1] * y as f64 + tri.w[2];
                for x in tri.x0..=tri.x1 {
                    if (a | b | d) >= 0 {
                        let wv = tri.w[0] * x as f64 + wy;
                        let k = row + x as usize;
                        if wv > wb[k] && wv >= w_far {
                            wb[k] = wv;
                            sb[k] = tri.setup;
                        }
                    }
                    a += sa;
                    b += sb_;
                    d += sd;
                }
            }
        }
        // Deferred shading, row by row.
        let rows_out = sb
            .chunks(width)
            .zip(rgb.chunks_mut(width))
            .zip(depth.chunks_mut(width))
            .zip(ids.chunks_mut(width));
        for (row, (((srow, rgb), depth), ids)) in rows_out.enumerate() {
            shade_row::<HW>(
                (ys as usize + row) as f64,
                srow,
                setups,
                textures,
                background,
                rgb,
                depth,
                ids,
            );
        }
    }
}

/// Shade one row `y` from its triangle indices `srow`, run by run of pixels of one
/// triangle (the triangle's constants and the row's terms of its affine functions are
/// loaded once per run; every value is the same as evaluating the affine functions in
/// full at the pixel).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn shade_row<const HW: bool>(
    y: f64,
    srow: &[u32],
    setups: &[Setup],
    textures: &[Texture],
    background: [u8; 3],
    rgb: &mut [[u8; 3]],
    depth: &mut [f32],
    ids: &mut [u32],
) {
    let width = srow.len();
    let mut col = 0;
    while col < width {
        let s = srow[col];
        let mut end = col + 1;
        while end < width && srow[end] == s {
            end += 1;
        }
        if s == NONE {
            rgb[col..end].fill(background);
            depth[col..end].fill(f32::INFINITY);
            ids[col..end].fill(0);
            col = end;
            continue;
        }
        let st = &setups[s as usize];
        let tex = &textures[st.texture as usize];
        // The row's terms: `a0 x + a1 y + a2 = (a0 x + (a1 y)) + a2`.
        let (wy, sy, ty, iy) = (st.w[1] * y, st.s[1] * y, st.t[1] * y, st.i[1] * y);
        ids[col..end].fill(st.id);
        let constant = tex.size() == 1;
        let grey = tex.is_grey();
        // The texture coordinates' derivatives: with `A = a0 x + ar` (`ar = a1 y + a2`)
        // for `A` in `S, T, W`, `d(S/W)/dx = (s0 W - S w0) / W^2 = (s0 wr - sr w0) / W^2`
        // (constant numerator along the row) and `d(S/W)/dy = (s1 W - S w1) / W^2`, whose
        // numerator is affine in `x`: `(s1 w0 - w1 s0) x + (s1 wr - w1 sr)`.
        let (wr, sr, tr) = (wy + st.w[2], sy + st.s[2], ty + st.t[2]);
        let (nsx, ntx) = (st.s[0] * wr - sr * st.w[0], st.t[0] * wr - tr * st.w[0]);
        let nx2 = nsx * nsx + ntx * ntx;
        let (nsy0, nsy1) = (
            st.s[1] * st.w[0] - st.w[1] * st.s[0],
            st.s[1] * wr - st.w[1] * sr,
        );
        let (nty0, nty1) = (
            st.t[1] * st.w[0] - st.w[1] * st.t[0],
            st.t[1] * wr - st.w[1] * tr,
        );
        for k in col..end {
            let x = k as f64;
            let w = st.w[0] * x + wy + st.w[2];
            let inv = 1.0 / w;
            let inten = ((st.i[0] * x + iy + st.i[2]) * inv) as f32;
            let texel = if constant {
                tex.sample_sq(0.0, 0.0, 0.0)
            } else {
                let ss = (st.s[0] * x + sy + st.s[2]) * inv;
                let tt = (st.t[0] * x + ty + st.t[2]) * inv;
                let (nsy, nty) = (nsy0 * x + nsy1, nty0 * x + nty1);
                let inv2 = inv * inv;
                let fp2 = nx2.max(nsy * nsy + nty * nty) * (inv2 * inv2);
                if grey {
                    [tex.sample_grey::<HW>(ss, tt, fp2); 3]
                } else {
                    tex.sample_sq_hw::<HW>(ss, tt, fp2)
                }
            };
            rgb[k] = to_rgb8(&st.color, &texel, inten);
            depth[k] = inv as f32;
        }
        col = end;
    }
}

/// The 8-bit colour `color * texel * inten * 255 + 0.5` per channel (in that order),
/// truncated and saturated to `0..=255`, NaN to 0: what `as u8` does, in one SSE2 register
/// on x86-64.
#[inline(always)]
fn to_rgb8(color: &[f32; 3], texel: &[f32; 3], inten: f32) -> [u8; 3] {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::*;
        // SAFETY: SSE2 is part of the x86-64 baseline.
        #[allow(unsafe_code, unused_unsafe)]
        unsafe {
            let c = _mm_setr_ps(color[0], color[1], color[2], 0.0);
            let t = _mm_setr_ps(texel[0], texel[1], texel[2], 0.0);
            let v = _mm_mul_ps(
                _mm_mul_ps(_mm_mul_ps(c, t), _mm_set1_ps(inten)),
                _mm_set1_ps(255.0),
            );
            let v = _mm_add_ps(v, _mm_set1_ps(0.5));
            // `minps(a, b)` gives `b` when either is NaN: a NaN stays NaN, and the conversion
            // takes NaN, -inf and other negative values to values that pack to 0.
            let v = _mm_min_ps(_mm_set1_ps(255.0), v);
            let i = _mm_cvttps_epi32(v);
            let p = _mm_packus_epi16(_mm_packs_epi32(i, i), _mm_setzero_si128());
            let bits = _mm_cvtsi128_si32(p) as u32;
            [bits as u8, (bits >> 8) as u8, (bits >> 16) as u8]
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let mut out = [0u8; 3];
        for ch in 0..3 {
            // `as u8` saturates to 0..=255 (and takes NaN to 0).
            out[ch] = (color[ch] * texel[ch] * inten * 255.0 + 0.5) as u8;
        }
        out
    }
}
