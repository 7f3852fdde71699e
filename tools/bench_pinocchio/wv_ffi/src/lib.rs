//! C ABI over walkvision-model for the same-process benchmark against Pinocchio
//! (tools/bench_pinocchio/bench.cpp). Every `wv_*` function takes the handle returned by
//! `wv_new`; the timed entry point is `wv_run`, which makes `n` calls of one algorithm
//! inside Rust (so no FFI crossing is timed per call).

use std::ffi::{CStr, c_char};

use model::*;
use nalgebra::{DVector, Matrix6xX};

/// The algorithms, numbered as in bench.cpp.
const FK: i32 = 0;
const RNEA: i32 = 1;
const CRBA: i32 = 2;
const ABA: i32 = 3;
const COM_JCOM: i32 = 4;
const FRAME_JAC: i32 = 5;
const ZMP: i32 = 6;

/// The model, its workspace and the benchmark states.
pub struct Bench {
    m: Model,
    d: Data,
    frame: FrameIndex,
    jac: Matrix6xX<f64>,
    qs: Vec<DVector<f64>>,
    vs: Vec<DVector<f64>>,
    as_: Vec<DVector<f64>>,
    taus: Vec<DVector<f64>>,
    names: Vec<std::ffi::CString>,
}

fn cstr(p: *const c_char) -> String {
    // SAFETY: the caller passes a NUL-terminated string.
    unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
}

/// Load `urdf` with a free-flyer root, apply `armature` (a walkvision armature.toml; empty
/// string: none) and select `frame`. Returns null (and prints why) on failure.
#[unsafe(no_mangle)]
pub extern "C" fn wv_new(
    urdf: *const c_char,
    armature: *const c_char,
    frame: *const c_char,
) -> *mut Bench {
    let (urdf, armature, frame) = (cstr(urdf), cstr(armature), cstr(frame));
    let mut m = match Model::from_urdf_file(&urdf, RootJoint::FreeFlyer) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("wv_new: {urdf}: {e}");
            return std::ptr::null_mut();
        }
    };
    if !armature.is_empty() {
        let r = model::posture::Armature::from_file(&armature).and_then(|a| a.apply(&mut m));
        if let Err(e) = r {
            eprintln!("wv_new: {armature}: {e}");
            return std::ptr::null_mut();
        }
    }
    let Some(frame) = m.frame_id(&frame) else {
        eprintln!("wv_new: no frame {frame}");
        return std::ptr::null_mut();
    };
    let names = m
        .names
        .iter()
        .map(|n| std::ffi::CString::new(n.as_str()).unwrap_or_default())
        .collect();
    let d = Data::new(&m);
    let jac = Matrix6xX::zeros(m.nv);
    Box::into_raw(Box::new(Bench {
        m,
        d,
        frame,
        jac,
        qs: Vec::new(),
        vs: Vec::new(),
        as_: Vec::new(),
        taus: Vec::new(),
        names,
    }))
}

fn bench<'a>(h: *mut Bench) -> &'a mut Bench {
    // SAFETY: h comes from wv_new and is used by one thread.
    unsafe { &mut *h }
}

/// Free a handle.
#[unsafe(no_mangle)]
pub extern "C" fn wv_free(h: *mut Bench) {
    if !h.is_null() {
        // SAFETY: h comes from wv_new.
        drop(unsafe { Box::from_raw(h) });
    }
}

/// `[nq, nv, njoints]`.
#[unsafe(no_mangle)]
pub extern "C" fn wv_dims(h: *mut Bench, out: *mut usize) {
    let b = bench(h);
    // SAFETY: out has room for 3.
    let o = unsafe { std::slice::from_raw_parts_mut(out, 3) };
    o.copy_from_slice(&[b.m.nq, b.m.nv, b.m.njoints]);
}

/// Joint `j`: its name, and `[idx_q, idx_v, nq, nv]`; lower/upper limit of its first
/// coordinate and its first DOF's armature into `lim = [lo, hi, armature]`.
#[unsafe(no_mangle)]
pub extern "C" fn wv_joint(
    h: *mut Bench,
    j: usize,
    idx: *mut usize,
    lim: *mut f64,
) -> *const c_char {
    let b = bench(h);
    let m = &b.m;
    // SAFETY: idx has room for 4, lim for 3.
    let (idx, lim) = unsafe {
        (
            std::slice::from_raw_parts_mut(idx, 4),
            std::slice::from_raw_parts_mut(lim, 3),
        )
    };
    idx.copy_from_slice(&[m.idx_q[j], m.idx_v[j], m.kinds[j].nq(), m.kinds[j].nv()]);
    if m.kinds[j].nq() > 0 {
        lim[0] = m.lower_position_limit[m.idx_q[j]];
        lim[1] = m.upper_position_limit[m.idx_q[j]];
        lim[2] = m.armature[m.idx_v[j]];
    }
    b.names[j].as_ptr()
}

/// Set `count` states: `q` (count x nq), `v`, `a` (count x nv), row-major. `tau` is
/// computed here as `rnea(q, v, a)` and copied into `tau_out` (count x nv) for the other side.
#[unsafe(no_mangle)]
pub extern "C" fn wv_set_states(
    h: *mut Bench,
    count: usize,
    q: *const f64,
    v: *const f64,
    a: *const f64,
    tau_out: *mut f64,
) {
    let b = bench(h);
    let (nq, nv) = (b.m.nq, b.m.nv);
    // SAFETY: sizes as documented.
    let (q, v, a, t) = unsafe {
        (
            std::slice::from_raw_parts(q, count * nq),
            std::slice::from_raw_parts(v, count * nv),
            std::slice::from_raw_parts(a, count * nv),
            std::slice::from_raw_parts_mut(tau_out, count * nv),
        )
    };
    b.qs = (0..count)
        .map(|k| DVector::from_column_slice(&q[k * nq..(k + 1) * nq]))
        .collect();
    b.vs = (0..count)
        .map(|k| DVector::from_column_slice(&v[k * nv..(k + 1) * nv]))
        .collect();
    b.as_ = (0..count)
        .map(|k| DVector::from_column_slice(&a[k * nv..(k + 1) * nv]))
        .collect();
    b.taus = (0..count)
        .map(|k| rnea(&b.m, &mut b.d, &b.qs[k], &b.vs[k], &b.as_[k]).clone())
        .collect();
    for k in 0..count {
        t[k * nv..(k + 1) * nv].copy_from_slice(b.taus[k].as_slice());
    }
}

/// One call of algorithm `algo` on state `k`; returns a value that depends on the result.
#[inline(always)]
fn call(b: &mut Bench, algo: i32, k: usize) -> f64 {
    let (m, d) = (&b.m, &mut b.d);
    let (q, v, a, tau) = (&b.qs[k], &b.vs[k], &b.as_[k], &b.taus[k]);
    match algo {
        FK => {
            forward_kinematics(m, d, q);
            d.omi[m.njoints - 1].trans.x
        }
        RNEA => rnea(m, d, q, v, a)[m.nv - 1],
        CRBA => crba(m, d, q)[(6, m.nv - 1)],
        ABA => aba(m, d, q, v, tau, None)[m.nv - 1],
        COM_JCOM => jacobian_center_of_mass(m, d, q)[(0, m.nv - 1)],
        FRAME_JAC => {
            compute_frame_jacobian(
                m,
                d,
                q,
                b.frame,
                ReferenceFrame::LocalWorldAligned,
                &mut b.jac,
            );
            b.jac[(0, 6)]
        }
        ZMP => multibody_zmp(m, d, q, v, a, 0.0).map_or(0.0, |p| p.x),
        _ => f64::NAN,
    }
}

/// `n` calls of `algo`, on states `start, start + 1, ...` (cyclically); returns the sum of
/// the per-call values (kept so that nothing is optimised away).
#[unsafe(no_mangle)]
pub extern "C" fn wv_run(h: *mut Bench, algo: i32, n: usize, start: usize) -> f64 {
    let b = bench(h);
    let count = b.qs.len();
    let mut s = 0.0;
    let mut k = start % count;
    for _ in 0..n {
        s += call(b, algo, k);
        k += 1;
        if k == count {
            k = 0;
        }
    }
    s
}

/// The full result of `algo` on state `k`, into `out` (walkvision indexing):
/// FK: 12 per joint (translation, rotation column-major); RNEA, ABA: nv; CRBA: nv x nv
/// column-major; CoM + Jcom: 3 + 3 nv; frame Jacobian: 6 nv column-major; ZMP: the contact
/// wrench at the world origin (6), then the ZMP on z = 0 (2).
/// Returns the number of values written.
#[unsafe(no_mangle)]
pub extern "C" fn wv_output(h: *mut Bench, algo: i32, k: usize, out: *mut f64) -> usize {
    let b = bench(h);
    call(b, algo, k);
    let (m, d) = (&b.m, &b.d);
    let vals: Vec<f64> = match algo {
        FK => (0..m.njoints)
            .flat_map(|j| {
                let o = d.omi[j];
                o.trans
                    .iter()
                    .chain(o.rot.iter())
                    .copied()
                    .collect::<Vec<_>>()
            })
            .collect(),
        RNEA => d.tau.iter().copied().collect(),
        CRBA => d.m.iter().copied().collect(),
        ABA => d.ddq.iter().copied().collect(),
        COM_JCOM => d.com.iter().chain(d.jcom.iter()).copied().collect(),
        FRAME_JAC => b.jac.iter().copied().collect(),
        ZMP => {
            let w = required_external_wrench(m, &mut b.d, &b.qs[k], &b.vs[k], &b.as_[k]);
            let p = zmp_of_wrench(&w, 0.0).map_or([f64::NAN; 2], |p| [p.x, p.y]);
            w.to_vector().iter().copied().chain(p).collect()
        }
        _ => Vec::new(),
    };
    // SAFETY: the caller gives room for the documented size.
    let o = unsafe { std::slice::from_raw_parts_mut(out, vals.len()) };
    o.copy_from_slice(&vals);
    vals.len()
}
