//! Rigid-body algorithms: free functions over `(&Model, &mut Data, q, v, a)`.
//!
//! None of them allocates. Vectors passed in must have the model's sizes (`nq`, `nv`);
//! sizes are checked with `debug_assert!` only, since these are per-tick functions.

use nalgebra::{DVector, Matrix3, Matrix6, Matrix6xX, Vector2, Vector3, Vector6};

use crate::data::{Data, InertiaAtOrigin};
use crate::model::{FrameIndex, JointKind, Model, free_flyer_placement};
use crate::spatial::{Force, Motion, Se3, skew};

/// In which frame a Jacobian or a velocity is expressed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReferenceFrame {
    /// The frame itself (body coordinates).
    Local,
    /// At the frame's origin, with world-aligned axes (the usual choice for task-space
    /// control: linear part = velocity of the frame origin in world coordinates).
    LocalWorldAligned,
    /// At the world origin, world axes (spatial coordinates).
    World,
}

/// Rotation about the unit axis `a` by the angle whose `(sin, cos)` is given (Rodrigues).
#[inline]
fn axis_rotation(a: &Vector3<f64>, (s, c): (f64, f64)) -> Matrix3<f64> {
    let t = 1.0 - c;
    let (x, y, z) = (a.x, a.y, a.z);
    Matrix3::new(
        t * x * x + c,
        t * x * y - s * z,
        t * x * z + s * y,
        t * x * y + s * z,
        t * y * y + c,
        t * y * z - s * x,
        t * x * z - s * y,
        t * y * z + s * x,
        t * z * z + c,
    )
}

/// Which unit axis `a` is, if any: 0, 1, 2 for x, y, z; 3 for a general axis.
#[inline(always)]
fn unit_axis(a: &Vector3<f64>) -> u8 {
    if a.y == 0.0 && a.z == 0.0 && a.x == 1.0 {
        0
    } else if a.x == 0.0 && a.z == 0.0 && a.y == 1.0 {
        1
    } else if a.x == 0.0 && a.y == 0.0 && a.z == 1.0 {
        2
    } else {
        3
    }
}

/// `rot * axis`: for a unit axis (most URDF joints) a column of `rot`, no product.
#[inline(always)]
fn world_axis(rot: &Matrix3<f64>, axis: &Vector3<f64>) -> Vector3<f64> {
    match unit_axis(axis) {
        k @ 0..=2 => rot.column(k as usize).into_owned(),
        _ => rot * axis,
    }
}

/// `m0 * R(axis, theta)` given `(sin theta, cos theta)`, with the product written out for
/// the unit axes (most URDF joints): a rotation about `x`, `y` or `z` mixes only two columns
/// of `m0`.
#[inline(always)]
fn rotate_about(m0: &Matrix3<f64>, axis: &Vector3<f64>, (s, c): (f64, f64)) -> Matrix3<f64> {
    let (c0, c1, c2) = (m0.column(0), m0.column(1), m0.column(2));
    match unit_axis(axis) {
        0 => Matrix3::from_columns(&[c0.into_owned(), c1 * c + c2 * s, c2 * c - c1 * s]),
        1 => Matrix3::from_columns(&[c0 * c - c2 * s, c1.into_owned(), c0 * s + c2 * c]),
        2 => Matrix3::from_columns(&[c0 * c + c1 * s, c1 * c - c0 * s, c2.into_owned()]),
        _ => m0 * axis_rotation(axis, (s, c)),
    }
}

/// The placement of joint `j` relative to its parent for configuration `q`.
///
/// Always inlined: returned through memory from an out-of-line call, the 12 numbers cost a
/// store and a reload per joint on every tree pass (measured on the frame Jacobian).
#[inline(always)]
fn joint_placement(model: &Model, j: usize, q: &DVector<f64>) -> Se3 {
    let iq = model.idx_q[j];
    let m0 = &model.placements[j];
    match model.kinds[j] {
        JointKind::Revolute { axis } => {
            Se3::new(rotate_about(&m0.rot, &axis, q[iq].sin_cos()), m0.trans)
        }
        JointKind::Prismatic { axis } => Se3::new(m0.rot, m0.trans + m0.rot * (axis * q[iq])),
        JointKind::FreeFlyer => m0.mul(&free_flyer_placement(q, iq)),
        JointKind::Universe => Se3::identity(),
    }
}

/// The placement of joint `j` in its parent (`liMi`) and in the world (`oMi`) from the
/// parent's world placement `omp`.
///
/// For a revolute joint `oMi.rot = (oMp.rot m0.rot) R(axis, q)`: when the joint's origin
/// carries no rotation (most URDF joints, every HRP-2 joint) the product with `m0.rot` is
/// skipped and the joint rotation mixes two columns of the parent's rotation (12 products
/// instead of the 39 of building `liMi` and multiplying it out).
#[inline(always)]
fn joint_placements(model: &Model, j: usize, q: &DVector<f64>, omp: &Se3) -> (Se3, Se3) {
    let m0 = &model.placements[j];
    match model.kinds[j] {
        JointKind::Revolute { axis } => {
            // One sine and cosine for both rotations.
            let sc = q[model.idx_q[j]].sin_cos();
            let identity = m0.rot == Matrix3::identity();
            let li_rot = rotate_about(&m0.rot, &axis, sc);
            let base = if identity { omp.rot } else { omp.rot * m0.rot };
            let o_rot = rotate_about(&base, &axis, sc);
            (
                Se3::new(li_rot, m0.trans),
                Se3::new(o_rot, omp.rot * m0.trans + omp.trans),
            )
        }
        _ => {
            let li = joint_placement(model, j, q);
            (li, omp.mul(&li))
        }
    }
}

/// The joint motion `S_i qd_i` (local frame) for one-DOF joints and the free-flyer.
#[inline]
fn joint_motion(model: &Model, j: usize, x: &DVector<f64>) -> Motion {
    let iv = model.idx_v[j];
    match model.kinds[j] {
        JointKind::Revolute { axis } => Motion::new(Vector3::zeros(), axis * x[iv]),
        JointKind::Prismatic { axis } => Motion::new(axis * x[iv], Vector3::zeros()),
        JointKind::FreeFlyer => Motion::new(
            Vector3::new(x[iv], x[iv + 1], x[iv + 2]),
            Vector3::new(x[iv + 3], x[iv + 4], x[iv + 5]),
        ),
        JointKind::Universe => Motion::zero(),
    }
}

/// The unit motion subspace `S` of a one-DOF joint (local).
#[inline]
fn joint_subspace(kind: &JointKind) -> Motion {
    match kind {
        JointKind::Revolute { axis } => Motion::new(Vector3::zeros(), *axis),
        JointKind::Prismatic { axis } => Motion::new(*axis, Vector3::zeros()),
        _ => Motion::zero(),
    }
}

/// Column `k` (0..6) of the free-flyer's motion subspace (the identity).
#[inline]
fn unit_motion(k: usize) -> Motion {
    let mut v = Vector6::zeros();
    v[k] = 1.0;
    Motion::from_vector(&v)
}

/// Forward kinematics: fills `data.limi` and `data.omi` for configuration `q`.
pub fn forward_kinematics(model: &Model, data: &mut Data, q: &DVector<f64>) {
    debug_assert_eq!(q.len(), model.nq);
    for j in 1..model.njoints {
        let p = model.parents[j];
        (data.limi[j], data.omi[j]) = joint_placements(model, j, q, &data.omi[p]);
    }
}

/// Forward kinematics with velocities: also fills `data.v` (local body velocities).
pub fn forward_kinematics_v(model: &Model, data: &mut Data, q: &DVector<f64>, v: &DVector<f64>) {
    debug_assert_eq!(v.len(), model.nv);
    data.v[0] = Motion::zero();
    for j in 1..model.njoints {
        let p = model.parents[j];
        (data.limi[j], data.omi[j]) = joint_placements(model, j, q, &data.omi[p]);
        let vj = joint_motion(model, j, v);
        let vp = data.limi[j].act_inv_motion(&data.v[p]);
        data.v[j] = vp + vj;
        data.c[j] = data.v[j].cross_motion(&vj);
    }
}

/// Forward kinematics with velocities and accelerations: also fills `data.a` (local body
/// accelerations, gravity not included).
pub fn forward_kinematics_va(
    model: &Model,
    data: &mut Data,
    q: &DVector<f64>,
    v: &DVector<f64>,
    a: &DVector<f64>,
) {
    debug_assert_eq!(a.len(), model.nv);
    data.v[0] = Motion::zero();
    data.a[0] = Motion::zero();
    for j in 1..model.njoints {
        let p = model.parents[j];
        (data.limi[j], data.omi[j]) = joint_placements(model, j, q, &data.omi[p]);
        let vj = joint_motion(model, j, v);
        let vp = data.limi[j].act_inv_motion(&data.v[p]);
        data.v[j] = vp + vj;
        data.c[j] = data.v[j].cross_motion(&vj);
        let ap = data.limi[j].act_inv_motion(&data.a[p]);
        data.a[j] = ap + joint_motion(model, j, a) + data.c[j];
    }
}

/// World placements of all frames (`data.omf`) from `data.omi` (call a forward kinematics
/// first).
pub fn update_frame_placements(model: &Model, data: &mut Data) {
    for (k, f) in model.frames.iter().enumerate() {
        data.omf[k] = data.omi[f.parent_joint].mul(&f.placement);
    }
}

/// World placement of one frame from `data.omi` (call a forward kinematics first).
#[inline]
pub fn frame_placement(model: &Model, data: &Data, frame: FrameIndex) -> Se3 {
    let f = &model.frames[frame];
    data.omi[f.parent_joint].mul(&f.placement)
}

/// Spatial velocity of a frame (after [`forward_kinematics_v`]).
pub fn frame_velocity(model: &Model, data: &Data, frame: FrameIndex, rf: ReferenceFrame) -> Motion {
    let f = &model.frames[frame];
    let v_local = f.placement.act_inv_motion(&data.v[f.parent_joint]);
    let omf = data.omi[f.parent_joint].mul(&f.placement);
    match rf {
        ReferenceFrame::Local => v_local,
        ReferenceFrame::LocalWorldAligned => {
            Motion::new(omf.rot * v_local.lin, omf.rot * v_local.ang)
        }
        ReferenceFrame::World => omf.act_motion(&v_local),
    }
}

/// Classical acceleration of a frame origin and angular acceleration, world-aligned, after
/// [`forward_kinematics_va`]: `[a_origin; alpha]` where `a_origin = d/dt (v_origin)`.
pub fn frame_classical_acceleration(model: &Model, data: &Data, frame: FrameIndex) -> Motion {
    let f = &model.frames[frame];
    let v = f.placement.act_inv_motion(&data.v[f.parent_joint]);
    let a = f.placement.act_inv_motion(&data.a[f.parent_joint]);
    let omf = data.omi[f.parent_joint].mul(&f.placement);
    let lin = a.lin + v.ang.cross(&v.lin);
    Motion::new(omf.rot * lin, omf.rot * a.ang)
}

/// Joint Jacobians: fills `data.j` (world frame) and the placements.
pub fn compute_joint_jacobians(model: &Model, data: &mut Data, q: &DVector<f64>) {
    forward_kinematics(model, data, q);
    for j in 1..model.njoints {
        let iv = model.idx_v[j];
        let m = &data.omi[j];
        match model.kinds[j] {
            JointKind::FreeFlyer => {
                for k in 0..6 {
                    let col = m.act_motion(&unit_motion(k)).to_vector();
                    data.j.set_column(iv + k, &col);
                }
            }
            JointKind::Revolute { .. } | JointKind::Prismatic { .. } => {
                let col = m.act_motion(&joint_subspace(&model.kinds[j])).to_vector();
                data.j.set_column(iv, &col);
            }
            JointKind::Universe => {}
        }
    }
}

/// Jacobian of a frame (6 x nv) in the requested reference frame, written into `out`
/// (call [`compute_joint_jacobians`] first). Columns of DOFs that do not move the frame are
/// zero.
pub fn frame_jacobian(
    model: &Model,
    data: &Data,
    frame: FrameIndex,
    rf: ReferenceFrame,
    out: &mut Matrix6xX<f64>,
) {
    debug_assert_eq!(out.ncols(), model.nv);
    out.fill(0.0);
    let f = &model.frames[frame];
    let omf = data.omi[f.parent_joint].mul(&f.placement);
    let mut j = f.parent_joint;
    while j > 0 {
        let iv = model.idx_v[j];
        let nv = model.kinds[j].nv();
        for k in iv..iv + nv {
            let col = data.j.column(k);
            let m = Motion::new(
                Vector3::new(col[0], col[1], col[2]),
                Vector3::new(col[3], col[4], col[5]),
            );
            let out_m = match rf {
                ReferenceFrame::World => m,
                ReferenceFrame::LocalWorldAligned => {
                    Motion::new(m.lin + m.ang.cross(&omf.trans), m.ang)
                }
                ReferenceFrame::Local => omf.act_inv_motion(&m),
            };
            out.set_column(k, &out_m.to_vector());
        }
        j = model.parents[j];
    }
}

/// Subtree masses and centres of mass from the current `data.omi`.
fn subtree_coms(model: &Model, data: &mut Data) {
    for j in 0..model.njoints {
        let inertia = &model.inertias[j];
        data.mass[j] = inertia.mass;
        data.com_subtree[j] = data.omi[j].act_point(&inertia.lever) * inertia.mass;
    }
    for j in (1..model.njoints).rev() {
        let p = model.parents[j];
        data.mass[p] += data.mass[j];
        let c = data.com_subtree[j];
        data.com_subtree[p] += c;
    }
    for j in 0..model.njoints {
        if data.mass[j] > 0.0 {
            data.com_subtree[j] /= data.mass[j];
        } else {
            data.com_subtree[j] = data.omi[j].trans;
        }
    }
    data.com = data.com_subtree[0];
}

/// Centre of mass (world frame) at configuration `q`; also fills subtree masses and CoMs.
pub fn center_of_mass(model: &Model, data: &mut Data, q: &DVector<f64>) -> Vector3<f64> {
    forward_kinematics(model, data, q);
    subtree_coms(model, data);
    data.com
}

/// Centre of mass and its velocity (world frame), into `data.com` and `data.vcom`.
pub fn center_of_mass_v(model: &Model, data: &mut Data, q: &DVector<f64>, v: &DVector<f64>) {
    forward_kinematics_v(model, data, q, v);
    subtree_coms(model, data);
    let mut p = Vector3::zeros();
    for j in 1..model.njoints {
        let i = &model.inertias[j];
        let vl = data.v[j].lin + data.v[j].ang.cross(&i.lever);
        p += data.omi[j].rot * vl * i.mass;
    }
    data.vcom = if data.mass[0] > 0.0 {
        p / data.mass[0]
    } else {
        p
    };
}

/// Centre of mass, velocity and acceleration (world frame): `data.com`, `data.vcom`,
/// `data.acom`.
pub fn center_of_mass_va(
    model: &Model,
    data: &mut Data,
    q: &DVector<f64>,
    v: &DVector<f64>,
    a: &DVector<f64>,
) {
    forward_kinematics_va(model, data, q, v, a);
    subtree_coms(model, data);
    let mut p = Vector3::zeros();
    let mut dp = Vector3::zeros();
    for j in 1..model.njoints {
        let i = &model.inertias[j];
        let vj = &data.v[j];
        let aj = &data.a[j];
        let vl = vj.lin + vj.ang.cross(&i.lever);
        let al = aj.lin + aj.ang.cross(&i.lever) + vj.ang.cross(&vl);
        p += data.omi[j].rot * vl * i.mass;
        dp += data.omi[j].rot * al * i.mass;
    }
    let m = data.mass[0].max(f64::MIN_POSITIVE);
    data.vcom = p / m;
    data.acom = dp / m;
}

/// CoM Jacobian (3 x nv, world frame) into `data.jcom`; also `data.com` and `data.j`.
pub fn jacobian_center_of_mass<'a>(
    model: &Model,
    data: &'a mut Data,
    q: &DVector<f64>,
) -> &'a nalgebra::Matrix3xX<f64> {
    compute_joint_jacobians(model, data, q);
    subtree_coms(model, data);
    let total = data.mass[0].max(f64::MIN_POSITIVE);
    for j in 1..model.njoints {
        let iv = model.idx_v[j];
        let nv = model.kinds[j].nv();
        let w = data.mass[j] / total;
        let c = data.com_subtree[j];
        for k in iv..iv + nv {
            let col = data.j.column(k);
            let lin = Vector3::new(col[0], col[1], col[2]);
            let ang = Vector3::new(col[3], col[4], col[5]);
            let v = (lin + ang.cross(&c)) * w;
            data.jcom.set_column(k, &v);
        }
    }
    &data.jcom
}

/// The RNEA passes with optional external forces; `a` may be `None` for zero.
fn rnea_impl(
    model: &Model,
    data: &mut Data,
    q: &DVector<f64>,
    v: Option<&DVector<f64>>,
    a: Option<&DVector<f64>>,
    fext: Option<&[Force]>,
) {
    data.v[0] = Motion::zero();
    data.a_gf[0] = Motion::new(-model.gravity, Vector3::zeros());
    for j in 1..model.njoints {
        let p = model.parents[j];
        let (x, o) = joint_placements(model, j, q, &data.omi[p]);
        data.limi[j] = x;
        data.omi[j] = o;
        let vp = x.act_inv_motion(&data.v[p]);
        let ap = x.act_inv_motion(&data.a_gf[p]);
        let (vj, aj) = match model.kinds[j] {
            // One-DOF joints: S qd and S qdd written out (half of each motion is zero).
            JointKind::Revolute { axis } => {
                let iv = model.idx_v[j];
                let qd = v.map_or(0.0, |v| v[iv]);
                let qdd = a.map_or(0.0, |a| a[iv]);
                let wj = axis * qd;
                let vi = Motion::new(vp.lin, vp.ang + wj);
                let c = Motion::new(vi.lin.cross(&wj), vi.ang.cross(&wj));
                data.v[j] = vi;
                data.c[j] = c;
                data.a_gf[j] = Motion::new(ap.lin + c.lin, ap.ang + axis * qdd + c.ang);
                (None, None)
            }
            _ => {
                let vj = match v {
                    Some(v) => joint_motion(model, j, v),
                    None => Motion::zero(),
                };
                let aj = match a {
                    Some(a) => joint_motion(model, j, a),
                    None => Motion::zero(),
                };
                (Some(vj), Some(aj))
            }
        };
        if let (Some(vj), Some(aj)) = (vj, aj) {
            let vi = vp + vj;
            let c = vi.cross_motion(&vj);
            data.v[j] = vi;
            data.c[j] = c;
            data.a_gf[j] = ap + aj + c;
        }
        let inertia = &model.inertias[j];
        let h = inertia.mul_motion(&data.v[j]);
        let mut f = inertia.mul_motion(&data.a_gf[j]) + data.v[j].cross_force(&h);
        if let Some(fe) = fext {
            f -= fe[j];
        }
        data.f[j] = f;
    }
    data.f[0] = Force::zero();
    for j in (1..model.njoints).rev() {
        let iv = model.idx_v[j];
        match model.kinds[j] {
            JointKind::FreeFlyer => {
                let fv = data.f[j].to_vector();
                for k in 0..6 {
                    data.tau[iv + k] = fv[k];
                }
            }
            JointKind::Revolute { axis } => data.tau[iv] = axis.dot(&data.f[j].ang),
            JointKind::Prismatic { axis } => data.tau[iv] = axis.dot(&data.f[j].lin),
            JointKind::Universe => {}
        }
        let p = model.parents[j];
        let fp = data.limi[j].act_force(&data.f[j]);
        data.f[p] += fp;
    }
}

/// Inverse dynamics (RNEA): `tau = M(q) a + C(q, v) v + g(q)`, armature included; for a
/// floating base the first six entries are the wrench the root joint must supply, in the
/// root frame. Returns `&data.tau`.
pub fn rnea<'a>(
    model: &Model,
    data: &'a mut Data,
    q: &DVector<f64>,
    v: &DVector<f64>,
    a: &DVector<f64>,
) -> &'a DVector<f64> {
    rnea_with_armature(model, data, q, v, a, None)
}

/// Inverse dynamics with external forces: `fext[j]` is the spatial force applied to body `j`,
/// expressed in its joint frame (one entry per joint, index 0 ignored).
pub fn rnea_ext<'a>(
    model: &Model,
    data: &'a mut Data,
    q: &DVector<f64>,
    v: &DVector<f64>,
    a: &DVector<f64>,
    fext: &[Force],
) -> &'a DVector<f64> {
    debug_assert_eq!(fext.len(), model.njoints);
    rnea_with_armature(model, data, q, v, a, Some(fext))
}

/// The RNEA passes plus the armature's `armature .* a`.
fn rnea_with_armature<'a>(
    model: &Model,
    data: &'a mut Data,
    q: &DVector<f64>,
    v: &DVector<f64>,
    a: &DVector<f64>,
    fext: Option<&[Force]>,
) -> &'a DVector<f64> {
    rnea_impl(model, data, q, Some(v), Some(a), fext);
    for k in 0..model.nv {
        data.tau[k] += model.armature[k] * a[k];
    }
    &data.tau
}

/// Nonlinear effects `C(q, v) v + g(q)` into `data.nle`.
pub fn nonlinear_effects<'a>(
    model: &Model,
    data: &'a mut Data,
    q: &DVector<f64>,
    v: &DVector<f64>,
) -> &'a DVector<f64> {
    rnea_impl(model, data, q, Some(v), None, None);
    data.nle.copy_from(&data.tau);
    &data.nle
}

/// Gravity torques `g(q)` into `data.g`.
pub fn gravity_torques<'a>(
    model: &Model,
    data: &'a mut Data,
    q: &DVector<f64>,
) -> &'a DVector<f64> {
    rnea_impl(model, data, q, None, None, None);
    data.g.copy_from(&data.tau);
    &data.g
}

/// Composite rigid-body algorithm: the joint-space mass matrix `M(q)` (full, symmetric,
/// armature on the diagonal) into `data.m`; also fills the placements and the world-frame
/// motion subspaces (`data.j`).
///
/// Computed in the world frame: the composite inertia `oYc_i` of every subtree about the
/// world origin (mass, first moment, rotational inertia: subtrees add up without
/// parallel-axis terms), the world-frame motion subspaces `S_i` (the columns of `data.j`),
/// then `M_ji = S_j^T (oYc_i S_i)` for every ancestor `j` of `i`: one 6-vector product per
/// entry, no transform along the ancestor chain. Only the entries of ancestor pairs are
/// written; the others stay as `Data::new` made them (zero): treat `data.m` as read-only.
pub fn crba<'a>(model: &Model, data: &'a mut Data, q: &DVector<f64>) -> &'a nalgebra::DMatrix<f64> {
    debug_assert_eq!(q.len(), model.nq);
    let n = model.njoints;
    let nv = model.nv;
    data.oyc[0] = InertiaAtOrigin::from_body(&model.inertias[0], &Se3::identity());
    for i in 1..n {
        let p = model.parents[i];
        (data.limi[i], data.omi[i]) = joint_placements(model, i, q, &data.omi[p]);
        let o = data.omi[i];
        data.oyc[i] = InertiaAtOrigin::from_body(&model.inertias[i], &o);
        let iv = model.idx_v[i];
        let cols = data.j.as_mut_slice();
        let mut put = |k: usize, lin: Vector3<f64>, ang: Vector3<f64>| {
            cols[6 * k..6 * k + 6].copy_from_slice(&[lin.x, lin.y, lin.z, ang.x, ang.y, ang.z]);
        };
        match model.kinds[i] {
            JointKind::Revolute { axis } => {
                let w = world_axis(&o.rot, &axis);
                put(iv, o.trans.cross(&w), w);
            }
            JointKind::Prismatic { axis } => put(iv, o.rot * axis, Vector3::zeros()),
            JointKind::FreeFlyer => {
                for k in 0..3 {
                    let r = o.rot.column(k).into_owned();
                    put(iv + k, r, Vector3::zeros());
                    put(iv + 3 + k, o.trans.cross(&r), r);
                }
            }
            JointKind::Universe => {}
        }
    }
    for i in (1..n).rev() {
        let p = model.parents[i];
        let y = data.oyc[i];
        data.oyc[p].add_assign(&y);
    }
    let (s, _) = data.j.as_slice().as_chunks::<6>();
    let m = data.m.as_mut_slice();
    // The structural zeros (pairs of DOFs of which neither supports the other) are never
    // written: `Data::new` zeroes `data.m` and no algorithm writes into it but this one
    // (as in Pinocchio; a caller that writes into `data.m` must zero it again).
    let dot6 = |a: &[f64; 6], b: &[f64; 6]| -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]
    };
    // With a free-flyer root (DOFs 0..6), its six world-frame columns are (r_j, 0) and
    // (p x r_j, r_j) (r_j the base's rotation columns, p its position): the six entries of
    // every other column against them are R^T f_lin and R^T (f_ang - p x f_lin), 24
    // products instead of six 6-vector dot products (and over half of the chain steps).
    let ff = n > 1 && model.parents[1] == 0 && matches!(model.kinds[1], JointKind::FreeFlyer);
    let base = data.omi[if ff { 1 } else { 0 }];
    let first_non_ff = if ff { 6 } else { 0 };
    for i in 1..n {
        let iv = model.idx_v[i];
        let y = &data.oyc[i];
        for k in iv..iv + model.kinds[i].nv() {
            let sk = &s[k];
            let f = y.mul_motion(
                &Vector3::new(sk[0], sk[1], sk[2]),
                &Vector3::new(sk[3], sk[4], sk[5]),
            );
            // The DOFs of i itself up to k, then those of every ancestor (the support
            // chain of k): M is filled completely (both triangles); the entries of
            // non-ancestor pairs are zero.
            let mut c = k;
            while c != usize::MAX && c >= first_non_ff {
                let val = dot6(&f, &s[c]);
                m[k * nv + c] = val;
                m[c * nv + k] = val;
                c = model.dof_parent[c];
            }
            if c != usize::MAX {
                // The free-flyer's block (k is below it, or one of its own DOFs).
                let fl = Vector3::new(f[0], f[1], f[2]);
                let g = Vector3::new(f[3], f[4], f[5]) - base.trans.cross(&fl);
                let rt = base.rot.transpose();
                let (a, b) = (rt * fl, rt * g);
                let vals = [a.x, a.y, a.z, b.x, b.y, b.z];
                for (j, &val) in vals.iter().enumerate().take(c + 1) {
                    m[k * nv + j] = val;
                    m[j * nv + k] = val;
                }
            }
        }
    }
    for k in 0..nv {
        m[k * nv + k] += model.armature[k];
    }
    &data.m
}

/// `T X` for `T = [t]x`: the cross product of `t` with each column of `x`.
#[inline(always)]
fn skew_mul(t: &Vector3<f64>, x: &Matrix3<f64>) -> Matrix3<f64> {
    Matrix3::from_columns(&[
        t.cross(&x.column(0)),
        t.cross(&x.column(1)),
        t.cross(&x.column(2)),
    ])
}

/// `X T` for `T = [t]x`, column by column (`T e_x = (0, t_z, -t_y)` etc.).
#[inline(always)]
fn mul_skew(x: &Matrix3<f64>, t: &Vector3<f64>) -> Matrix3<f64> {
    let (c0, c1, c2) = (x.column(0), x.column(1), x.column(2));
    Matrix3::from_columns(&[
        c1 * t.z - c2 * t.y,
        c2 * t.x - c0 * t.z,
        c0 * t.y - c1 * t.x,
    ])
}

/// A symmetric spatial matrix (an articulated-body inertia, `[linear; angular]` blocks
/// `[[A, B], [B^T, C]]`) given in a child frame, expressed in the parent frame for
/// `liMi = (R, t)`: `X* IA X^-1` with `X* = [[1, 0], [T, 1]] diag(R, R)`, `T = [t]x`,
/// computed by blocks: rotate `A' = R A R^T` (likewise `B'`, `C'`), then shift:
/// `[[A', B' - A' T], [., C' + T B' + (T B')^T - T A' T]]`.
#[inline]
fn spatial_matrix_to_parent(x: &Se3, ia: &Matrix6<f64>) -> Matrix6<f64> {
    let r = &x.rot;
    let rt = r.transpose();
    let a = r * ia.fixed_view::<3, 3>(0, 0) * rt;
    let b = r * ia.fixed_view::<3, 3>(0, 3) * rt;
    let c = r * ia.fixed_view::<3, 3>(3, 3) * rt;
    let t = &x.trans;
    let at = mul_skew(&a, t);
    let b2 = b - at;
    let e = skew_mul(t, &b);
    let lr = c + e + e.transpose() - skew_mul(t, &at);
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&a);
    out.fixed_view_mut::<3, 3>(0, 3).copy_from(&b2);
    out.fixed_view_mut::<3, 3>(3, 0).copy_from(&b2.transpose());
    out.fixed_view_mut::<3, 3>(3, 3).copy_from(&lr);
    out
}

/// Forward dynamics (articulated-body algorithm): `qdd` such that
/// `M qdd + C v + g = tau + sum J^T fext`, armature included; result in `data.ddq`.
/// `fext[j]` is the spatial force applied to body `j` in its joint frame.
pub fn aba<'a>(
    model: &Model,
    data: &'a mut Data,
    q: &DVector<f64>,
    v: &DVector<f64>,
    tau: &DVector<f64>,
    fext: Option<&[Force]>,
) -> &'a DVector<f64> {
    aba_with_diagonal(model, data, q, v, tau, fext, None)
}

/// [`aba`] with an extra term added to the joint-space diagonal (nv entries; the
/// free-flyer's are ignored): used by the simulator for implicit servo damping, where
/// `kd dt + kp dt^2` is added to the armature.
pub fn aba_with_diagonal<'a>(
    model: &Model,
    data: &'a mut Data,
    q: &DVector<f64>,
    v: &DVector<f64>,
    tau: &DVector<f64>,
    fext: Option<&[Force]>,
    extra_diagonal: Option<&DVector<f64>>,
) -> &'a DVector<f64> {
    data.v[0] = Motion::zero();
    for j in 1..model.njoints {
        let p = model.parents[j];
        (data.limi[j], data.omi[j]) = joint_placements(model, j, q, &data.omi[p]);
        let vj = joint_motion(model, j, v);
        data.v[j] = data.limi[j].act_inv_motion(&data.v[p]) + vj;
        data.c[j] = data.v[j].cross_motion(&vj);
        let inertia = &model.inertias[j];
        data.ia[j] = inertia.matrix();
        let h = inertia.mul_motion(&data.v[j]);
        let mut pa = data.v[j].cross_force(&h);
        if let Some(fe) = fext {
            pa -= fe[j];
        }
        data.pa[j] = pa.to_vector();
    }
    for j in (1..model.njoints).rev() {
        let iv = model.idx_v[j];
        let p = model.parents[j];
        match model.kinds[j] {
            JointKind::FreeFlyer => {
                for k in 0..6 {
                    data.u_root[k] = tau[iv + k] - data.pa[j][k];
                }
                // The free-flyer transmits nothing to the universe.
                continue;
            }
            JointKind::Revolute { axis } | JointKind::Prismatic { axis } => {
                let revolute = matches!(model.kinds[j], JointKind::Revolute { .. });
                let ia = &data.ia[j];
                let pa = &data.pa[j];
                // U = IA S, D = S^T U, u = tau - S^T pA, S = [0; axis] or [axis; 0].
                let (u, sp): (Vector6<f64>, f64) = if revolute {
                    let u = match unit_axis(&axis) {
                        a @ 0..=2 => ia.column(3 + a as usize).into_owned(),
                        _ => ia.fixed_columns::<3>(3) * axis,
                    };
                    (u, axis.dot(&pa.fixed_rows::<3>(3)))
                } else {
                    (
                        ia.fixed_columns::<3>(0) * axis,
                        axis.dot(&pa.fixed_rows::<3>(0)),
                    )
                };
                let mut d = if revolute {
                    axis.dot(&u.fixed_rows::<3>(3))
                } else {
                    axis.dot(&u.fixed_rows::<3>(0))
                } + model.armature[iv];
                if let Some(extra) = extra_diagonal {
                    d += extra[iv];
                }
                let dinv = 1.0 / d;
                let uu = tau[iv] - sp;
                data.u_vec[j] = u;
                data.d_inv[j] = dinv;
                data.u_scalar[j] = uu;
                if p > 0 {
                    let udinv = u * dinv;
                    let ia_a = ia - udinv * u.transpose();
                    let c = data.c[j].to_vector();
                    let pa = pa + ia_a * c + udinv * uu;
                    let ia_p = spatial_matrix_to_parent(&data.limi[j], &ia_a);
                    data.ia[p] += ia_p;
                    let fp = data.limi[j].act_force(&Force::new(
                        Vector3::new(pa[0], pa[1], pa[2]),
                        Vector3::new(pa[3], pa[4], pa[5]),
                    ));
                    data.pa[p] += fp.to_vector();
                }
            }
            JointKind::Universe => {}
        }
    }
    data.a_gf[0] = Motion::new(-model.gravity, Vector3::zeros());
    for j in 1..model.njoints {
        let iv = model.idx_v[j];
        let p = model.parents[j];
        let a_prime = data.limi[j].act_inv_motion(&data.a_gf[p]) + data.c[j];
        match model.kinds[j] {
            JointKind::FreeFlyer => {
                let ap = a_prime.to_vector();
                let rhs = data.u_root - data.ia[j] * ap;
                let qdd = match data.ia[j].cholesky() {
                    Some(ch) => ch.solve(&rhs),
                    None => Matrix6::<f64>::zeros() * rhs,
                };
                for k in 0..6 {
                    data.ddq[iv + k] = qdd[k];
                }
                data.a_gf[j] = a_prime + Motion::from_vector(&qdd);
            }
            JointKind::Revolute { .. } | JointKind::Prismatic { .. } => {
                let qdd =
                    (data.u_scalar[j] - data.u_vec[j].dot(&a_prime.to_vector())) * data.d_inv[j];
                data.ddq[iv] = qdd;
                data.a_gf[j] = a_prime + joint_subspace(&model.kinds[j]) * qdd;
            }
            JointKind::Universe => {}
        }
    }
    &data.ddq
}

/// Centroidal momentum `[P; L_G]` (at the CoM, world-aligned) into `data.hg`; also
/// `data.com`, `data.vcom`.
pub fn centroidal_momentum(
    model: &Model,
    data: &mut Data,
    q: &DVector<f64>,
    v: &DVector<f64>,
) -> Force {
    forward_kinematics_v(model, data, q, v);
    subtree_coms(model, data);
    let mut h = Force::zero();
    for j in 1..model.njoints {
        let hj = model.inertias[j].mul_motion(&data.v[j]);
        h += data.omi[j].act_force(&hj);
    }
    let c = data.com;
    data.hg = Force::new(h.lin, h.ang - c.cross(&h.lin));
    data.vcom = h.lin / data.mass[0].max(f64::MIN_POSITIVE);
    data.hg
}

/// Rate of change of the centroidal momentum (at the CoM, world-aligned) into `data.dhg`;
/// also `data.hg`. Equals the total external wrench (gravity included) at the CoM.
pub fn centroidal_momentum_rate(
    model: &Model,
    data: &mut Data,
    q: &DVector<f64>,
    v: &DVector<f64>,
    a: &DVector<f64>,
) -> Force {
    forward_kinematics_va(model, data, q, v, a);
    subtree_coms(model, data);
    let mut h = Force::zero();
    let mut dh = Force::zero();
    for j in 1..model.njoints {
        let i = &model.inertias[j];
        let hj = i.mul_motion(&data.v[j]);
        let dhj = i.mul_motion(&data.a[j]) + data.v[j].cross_force(&hj);
        h += data.omi[j].act_force(&hj);
        dh += data.omi[j].act_force(&dhj);
    }
    let c = data.com;
    data.hg = Force::new(h.lin, h.ang - c.cross(&h.lin));
    data.dhg = Force::new(dh.lin, dh.ang - c.cross(&dh.lin));
    data.dhg
}

/// Centroidal momentum matrix `A_g` (6 x nv) with `h_g = A_g v`, into `data.ag`.
pub fn ccrba<'a>(model: &Model, data: &'a mut Data, q: &DVector<f64>) -> &'a Matrix6xX<f64> {
    compute_joint_jacobians(model, data, q);
    subtree_coms(model, data);
    for j in 0..model.njoints {
        data.oycrb[j] = model.inertias[j].se3_action(&data.omi[j]);
    }
    for j in (1..model.njoints).rev() {
        let p = model.parents[j];
        let y = data.oycrb[j];
        data.oycrb[p] = data.oycrb[p].add(&y);
    }
    let c = data.com;
    for j in 1..model.njoints {
        let iv = model.idx_v[j];
        for k in iv..iv + model.kinds[j].nv() {
            let col = data.j.column(k);
            let m = Motion::new(
                Vector3::new(col[0], col[1], col[2]),
                Vector3::new(col[3], col[4], col[5]),
            );
            let h = data.oycrb[j].mul_motion(&m);
            let hg = Force::new(h.lin, h.ang - c.cross(&h.lin));
            data.ag.set_column(k, &hg.to_vector());
        }
    }
    &data.ag
}

/// The total wrench that the environment must apply for the motion `(q, v, a)` under
/// gravity, at the world origin, world frame (the reaction at the root: for a floating base,
/// the contact wrench; for a fixed base, the wrench on the mounting).
pub fn required_external_wrench(
    model: &Model,
    data: &mut Data,
    q: &DVector<f64>,
    v: &DVector<f64>,
    a: &DVector<f64>,
) -> Force {
    rnea_impl(model, data, q, Some(v), Some(a), None);
    data.f[0]
}

/// Multi-body ZMP of the motion `(q, v, a)` on the horizontal plane `z = ground_z`: the
/// point of that plane about which the required contact wrench has no horizontal moment.
/// With the contact wrench `(f, n)` at the world origin:
/// `p_x = (z0 f_x - n_y) / f_z`, `p_y = (n_x + z0 f_y) / f_z`.
/// Returns `None` when `f_z <= 1e-9` (no support force, e.g. in flight).
pub fn multibody_zmp(
    model: &Model,
    data: &mut Data,
    q: &DVector<f64>,
    v: &DVector<f64>,
    a: &DVector<f64>,
    ground_z: f64,
) -> Option<Vector2<f64>> {
    let w = required_external_wrench(model, data, q, v, a);
    zmp_of_wrench(&w, ground_z)
}

/// The ZMP on the plane `z = ground_z` of a contact wrench given at the world origin.
pub fn zmp_of_wrench(w: &Force, ground_z: f64) -> Option<Vector2<f64>> {
    let (f, n) = (w.lin, w.ang);
    if f.z.is_nan() || f.z <= 1e-9 {
        return None;
    }
    Some(Vector2::new(
        (ground_z * f.x - n.y) / f.z,
        (n.x + ground_z * f.y) / f.z,
    ))
}

/// Total kinetic energy `1/2 v^T M v` (after [`forward_kinematics_v`]).
pub fn kinetic_energy(model: &Model, data: &Data) -> f64 {
    (1..model.njoints)
        .map(|j| model.inertias[j].kinetic_energy(&data.v[j]))
        .sum()
}

/// Potential energy `-m g . c` (after a forward kinematics).
pub fn potential_energy(model: &Model, data: &Data) -> f64 {
    (1..model.njoints)
        .map(|j| {
            let i = &model.inertias[j];
            -i.mass * model.gravity.dot(&data.omi[j].act_point(&i.lever))
        })
        .sum()
}

/// The skew matrix, re-exported for users of the spatial algebra.
pub fn skew_matrix(v: &Vector3<f64>) -> Matrix3<f64> {
    skew(v)
}

/// Jacobian of one frame from the configuration alone, written into `out` (6 x nv; the
/// columns of DOFs that do not move the frame are zero).
///
/// Only the frame's supporting chain is computed, as Pinocchio's `computeFrameJacobian`
/// does: `data.limi` and `data.omi` are updated for the joints from the root to the frame's
/// parent joint and are left as they were for every other joint; `data.j` is not touched.
/// Call [`forward_kinematics`] (or [`compute_joint_jacobians`]) when the whole tree's
/// placements are needed afterwards.
pub fn compute_frame_jacobian(
    model: &Model,
    data: &mut Data,
    q: &DVector<f64>,
    frame: FrameIndex,
    rf: ReferenceFrame,
    out: &mut Matrix6xX<f64>,
) {
    debug_assert_eq!(q.len(), model.nq);
    debug_assert_eq!(out.ncols(), model.nv);
    let f = &model.frames[frame];
    let leaf = f.parent_joint;
    // Joints are in depth-first order: the supports of `leaf` are the joints `i <= leaf`
    // whose subtree contains it, met from the root down.
    for i in 1..=leaf {
        if model.subtree_last[i] >= leaf {
            let p = model.parents[i];
            (data.limi[i], data.omi[i]) = joint_placements(model, i, q, &data.omi[p]);
        }
    }
    let omf = data.omi[leaf].mul(&f.placement);
    let p_f = omf.trans;
    let rt = omf.rot.transpose();
    // Every column starts at zero (one contiguous fill, cheaper than a pass over the
    // joints); the support chain's columns are then written in place.
    let (cols, _) = out.as_mut_slice().as_chunks_mut::<6>();
    cols.fill([0.0; 6]);
    // One column from the world-frame motion `(lin, ang)` of a unit joint velocity,
    // the linear part taken at the world origin.
    let column = |lin: Vector3<f64>, ang: Vector3<f64>| -> [f64; 6] {
        let (l, a) = match rf {
            ReferenceFrame::World => (lin, ang),
            ReferenceFrame::LocalWorldAligned => (lin + ang.cross(&p_f), ang),
            ReferenceFrame::Local => (rt * (lin - p_f.cross(&ang)), rt * ang),
        };
        [l.x, l.y, l.z, a.x, a.y, a.z]
    };
    let mut i = leaf;
    while i != 0 {
        let iv = model.idx_v[i];
        let o = &data.omi[i];
        match model.kinds[i] {
            JointKind::Revolute { axis } => {
                let w = world_axis(&o.rot, &axis);
                // For the world-aligned frame the linear part is w x (p_f - p_i): one
                // cross product instead of two.
                cols[iv] = match rf {
                    ReferenceFrame::LocalWorldAligned => {
                        let l = w.cross(&(p_f - o.trans));
                        [l.x, l.y, l.z, w.x, w.y, w.z]
                    }
                    _ => column(o.trans.cross(&w), w),
                };
            }
            JointKind::Prismatic { axis } => cols[iv] = column(o.rot * axis, Vector3::zeros()),
            JointKind::FreeFlyer => {
                for k in 0..3 {
                    let r = o.rot.column(k).into_owned();
                    cols[iv + k] = column(r, Vector3::zeros());
                    cols[iv + 3 + k] = column(o.trans.cross(&r), r);
                }
            }
            JointKind::Universe => {}
        }
        i = model.parents[i];
    }
}
