//! Rigid-body algorithms: free functions over `(&Model, &mut Data, q, v, a)`.
//!
//! None of them allocates. Vectors passed in must have the model's sizes (`nq`, `nv`);
//! sizes are checked with `debug_assert!` only, since these are per-tick functions.

use nalgebra::{DVector, Matrix3, Matrix6, Matrix6xX, Vector2, Vector3, Vector6};

use crate::data::Data;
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

/// Rotation about the unit axis `a` by `theta` (Rodrigues).
#[inline]
fn axis_rotation(a: &Vector3<f64>, theta: f64) -> Matrix3<f64> {
    let (s, c) = theta.sin_cos();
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

/// The placement of joint `j` relative to its parent for configuration `q`.
#[inline]
fn joint_placement(model: &Model, j: usize, q: &DVector<f64>) -> Se3 {
    let iq = model.idx_q[j];
    let m0 = &model.placements[j];
    match model.kinds[j] {
        JointKind::Revolute { axis } => {
            let r = axis_rotation(&axis, q[iq]);
            Se3::new(m0.rot * r, m0.trans)
        }
        JointKind::Prismatic { axis } => Se3::new(m0.rot, m0.trans + m0.rot * (axis * q[iq])),
        JointKind::FreeFlyer => m0.mul(&free_flyer_placement(q, iq)),
        JointKind::Universe => Se3::identity(),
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
        data.limi[j] = joint_placement(model, j, q);
        data.omi[j] = data.omi[p].mul(&data.limi[j]);
    }
}

/// Forward kinematics with velocities: also fills `data.v` (local body velocities).
pub fn forward_kinematics_v(model: &Model, data: &mut Data, q: &DVector<f64>, v: &DVector<f64>) {
    debug_assert_eq!(v.len(), model.nv);
    data.v[0] = Motion::zero();
    for j in 1..model.njoints {
        let p = model.parents[j];
        data.limi[j] = joint_placement(model, j, q);
        data.omi[j] = data.omi[p].mul(&data.limi[j]);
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
        data.limi[j] = joint_placement(model, j, q);
        data.omi[j] = data.omi[p].mul(&data.limi[j]);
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
    data.a[0] = Motion::zero();
    data.a_gf[0] = Motion::new(-model.gravity, Vector3::zeros());
    for j in 1..model.njoints {
        let p = model.parents[j];
        data.limi[j] = joint_placement(model, j, q);
        data.omi[j] = data.omi[p].mul(&data.limi[j]);
        let vj = match v {
            Some(v) => joint_motion(model, j, v),
            None => Motion::zero(),
        };
        let aj = match a {
            Some(a) => joint_motion(model, j, a),
            None => Motion::zero(),
        };
        data.v[j] = data.limi[j].act_inv_motion(&data.v[p]) + vj;
        data.c[j] = data.v[j].cross_motion(&vj);
        data.a[j] = data.limi[j].act_inv_motion(&data.a[p]) + aj + data.c[j];
        data.a_gf[j] = data.limi[j].act_inv_motion(&data.a_gf[p]) + aj + data.c[j];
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
            JointKind::Revolute { .. } | JointKind::Prismatic { .. } => {
                data.tau[iv] = data.f[j].dot(&joint_subspace(&model.kinds[j]));
            }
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
/// armature on the diagonal) into `data.m`.
///
/// Computed in the world frame, as Pinocchio does: composite inertias `oYc_i` of every
/// subtree and the world-frame motion subspaces `S_i` (the columns of `data.j`), then
/// `M_ji = S_j^T (oYc_i S_i)` for every ancestor `j` of `i`: one 6-vector product per entry,
/// no transform along the ancestor chain.
pub fn crba<'a>(model: &Model, data: &'a mut Data, q: &DVector<f64>) -> &'a nalgebra::DMatrix<f64> {
    forward_kinematics(model, data, q);
    for j in 0..model.njoints {
        data.oycrb[j] = model.inertias[j].se3_action(&data.omi[j]);
    }
    for j in (1..model.njoints).rev() {
        let p = model.parents[j];
        let y = data.oycrb[j];
        data.oycrb[p] = data.oycrb[p].add(&y);
    }
    for i in 1..model.njoints {
        let iv = model.idx_v[i];
        let m = data.omi[i];
        match model.kinds[i] {
            JointKind::FreeFlyer => {
                for k in 0..6 {
                    data.j
                        .set_column(iv + k, &m.act_motion(&unit_motion(k)).to_vector());
                }
            }
            ref kind => {
                data.j
                    .set_column(iv, &m.act_motion(&joint_subspace(kind)).to_vector());
            }
        }
    }
    data.m.fill(0.0);
    for i in 1..model.njoints {
        let iv = model.idx_v[i];
        for k in iv..iv + model.kinds[i].nv() {
            let s = motion_column(&data.j, k);
            let f = data.oycrb[i].mul_motion(&s);
            // Columns of i itself (k..) and of every ancestor.
            let mut j = i;
            loop {
                let jv = model.idx_v[j];
                for c in jv..jv + model.kinds[j].nv() {
                    if j == i && c < k {
                        continue;
                    }
                    let val = f.dot(&motion_column(&data.j, c));
                    data.m[(c, k)] = val;
                    data.m[(k, c)] = val;
                }
                j = model.parents[j];
                if j == 0 {
                    break;
                }
            }
        }
    }
    for k in 0..model.nv {
        data.m[(k, k)] += model.armature[k];
    }
    &data.m
}

/// Column `k` of a 6 x n matrix as a motion.
#[inline]
fn motion_column(j: &Matrix6xX<f64>, k: usize) -> Motion {
    let c = j.column(k);
    Motion::new(
        Vector3::new(c[0], c[1], c[2]),
        Vector3::new(c[3], c[4], c[5]),
    )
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
        data.limi[j] = joint_placement(model, j, q);
        data.omi[j] = data.omi[p].mul(&data.limi[j]);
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
            JointKind::Revolute { .. } | JointKind::Prismatic { .. } => {
                let s = joint_subspace(&model.kinds[j]).to_vector();
                let u = data.ia[j] * s;
                let mut d = s.dot(&u) + model.armature[iv];
                if let Some(extra) = extra_diagonal {
                    d += extra[iv];
                }
                let dinv = 1.0 / d;
                let uu = tau[iv] - s.dot(&data.pa[j]);
                data.u_vec[j] = u;
                data.d_inv[j] = dinv;
                data.u_scalar[j] = uu;
                if p > 0 {
                    let ia = data.ia[j] - u * u.transpose() * dinv;
                    let c = data.c[j].to_vector();
                    let pa = data.pa[j] + ia * c + u * (uu * dinv);
                    let xinv = data.limi[j].inverse().action_matrix();
                    let ia_p = xinv.transpose() * ia * xinv;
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

/// Jacobian of one frame from the configuration alone (forward kinematics, then only the
/// columns of the frame's supporting joints), written into `out` (6 x nv).
pub fn compute_frame_jacobian(
    model: &Model,
    data: &mut Data,
    q: &DVector<f64>,
    frame: FrameIndex,
    rf: ReferenceFrame,
    out: &mut Matrix6xX<f64>,
) {
    forward_kinematics(model, data, q);
    let f = &model.frames[frame];
    let mut j = f.parent_joint;
    while j > 0 {
        let iv = model.idx_v[j];
        let m = &data.omi[j];
        match model.kinds[j] {
            JointKind::FreeFlyer => {
                for k in 0..6 {
                    let col = m.act_motion(&unit_motion(k)).to_vector();
                    data.j.set_column(iv + k, &col);
                }
            }
            ref kind => {
                let col = m.act_motion(&joint_subspace(kind)).to_vector();
                data.j.set_column(iv, &col);
            }
        }
        j = model.parents[j];
    }
    frame_jacobian(model, data, frame, rf, out);
}
