//! The mutable workspace of the algorithms, sized once from a [`Model`].

use nalgebra::{DMatrix, DVector, Matrix3, Matrix3xX, Matrix6, Matrix6xX, Vector3, Vector6};

use crate::model::Model;
use crate::spatial::{Force, Inertia, Motion, Se3};

/// Workspace and results of the algorithms. Every buffer is allocated by [`Data::new`] and
/// reused; no algorithm allocates afterwards.
///
/// Per-joint quantities are indexed by joint (0 = universe). Unless said otherwise, motions
/// and forces are expressed in the joint's own frame, at its origin.
#[derive(Clone, Debug)]
pub struct Data {
    /// Placement of each joint frame relative to its parent joint frame (`liMi`).
    pub limi: Vec<Se3>,
    /// Placement of each joint frame in the world (`oMi`).
    pub omi: Vec<Se3>,
    /// Placement of each frame in the world (`oMf`), filled by
    /// [`crate::update_frame_placements`].
    pub omf: Vec<Se3>,
    /// Spatial velocity of each body (local).
    pub v: Vec<Motion>,
    /// Spatial acceleration of each body (local), gravity not included; filled by
    /// [`crate::forward_kinematics_va`] and the CoM / centroidal functions built on it (RNEA
    /// and ABA work with [`Data::a_gf`]).
    pub a: Vec<Motion>,
    /// Spatial acceleration of each body (local), minus gravity (`a - g`), used by RNEA and
    /// ABA.
    pub a_gf: Vec<Motion>,
    /// Velocity-product acceleration `c_i = v_i x (S_i qd_i)` (local).
    pub c: Vec<Motion>,
    /// Spatial force transmitted by each joint to its body (local), after RNEA.
    pub f: Vec<Force>,
    /// Composite inertia of each subtree expressed in the world frame (filled by
    /// [`crate::ccrba`]).
    pub oycrb: Vec<Inertia>,
    /// CRBA: composite inertia of each subtree, world frame, about the world origin.
    pub(crate) oyc: Vec<InertiaAtOrigin>,
    /// Mass of each subtree (kg); `mass[0]` is the total mass.
    pub mass: Vec<f64>,
    /// Centre of mass of each subtree, in the world frame.
    pub com_subtree: Vec<Vector3<f64>>,
    /// Centre of mass of the whole model, world frame.
    pub com: Vector3<f64>,
    /// Velocity of the centre of mass, world frame.
    pub vcom: Vector3<f64>,
    /// Acceleration of the centre of mass, world frame.
    pub acom: Vector3<f64>,
    /// CoM Jacobian (3 x nv), world frame.
    pub jcom: Matrix3xX<f64>,
    /// Joint Jacobians (6 x nv): column k is the world-frame spatial motion (at the world
    /// origin) produced by a unit rate of DOF k.
    pub j: Matrix6xX<f64>,
    /// Joint-space mass matrix (nv x nv), armature included, written by [`crate::crba`].
    /// Read-only for callers: `crba` writes only the entries of ancestor pairs and relies
    /// on the others staying zero.
    pub m: DMatrix<f64>,
    /// Joint torques / generalised forces (nv), output of RNEA.
    pub tau: DVector<f64>,
    /// Nonlinear effects `C(q, v) v + g(q)` (nv).
    pub nle: DVector<f64>,
    /// Gravity torques `g(q)` (nv).
    pub g: DVector<f64>,
    /// Joint accelerations (nv), output of ABA.
    pub ddq: DVector<f64>,
    /// Centroidal momentum matrix (6 x nv), at the CoM, world-aligned.
    pub ag: Matrix6xX<f64>,
    /// Centroidal momentum `[P; L_G]` at the CoM, world-aligned.
    pub hg: Force,
    /// Rate of change of the centroidal momentum at the CoM, world-aligned.
    pub dhg: Force,
    /// ABA: articulated-body inertia of each body (local, 6x6).
    pub ia: Vec<Matrix6<f64>>,
    /// ABA: bias force of each body (local).
    pub pa: Vec<Vector6<f64>>,
    /// ABA: `U_i = IA_i S_i` for one-DOF joints.
    pub u_vec: Vec<Vector6<f64>>,
    /// ABA: `1 / D_i` for one-DOF joints.
    pub d_inv: Vec<f64>,
    /// ABA: `u_i = tau_i - S_i^T pA_i` for one-DOF joints.
    pub u_scalar: Vec<f64>,
    /// ABA: the free-flyer's `u` (6-vector).
    pub u_root: Vector6<f64>,
    /// Scratch (nv).
    pub tmp_nv: DVector<f64>,
}

/// A spatial inertia about the origin of the frame it is expressed in: mass, first moment
/// `h = m c` and rotational inertia `I_O` about the origin. Sums of inertias in one frame
/// are plain sums of these ten numbers (no parallel-axis terms).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct InertiaAtOrigin {
    /// Mass.
    pub(crate) m: f64,
    /// First moment `m c`.
    pub(crate) h: Vector3<f64>,
    /// Rotational inertia about the origin.
    pub(crate) i: Matrix3<f64>,
}

impl InertiaAtOrigin {
    /// The inertia `inertia` (given in a body frame) expressed in frame `a` given `aMb`.
    #[inline]
    pub(crate) fn from_body(inertia: &Inertia, m: &Se3) -> Self {
        let c = m.act_point(&inertia.lever);
        let r = &m.rot;
        // R I_c R^T is symmetric: A = R I_c, then the six entries A R^T above the diagonal.
        let a = r * inertia.inertia_com;
        let mass = inertia.mass;
        let mc = c * mass;
        // I_O = I_c + m (|c|^2 1 - c c^T)
        let d = mc.dot(&c);
        let e = |p: usize, q: usize| {
            a[(p, 0)] * r[(q, 0)] + a[(p, 1)] * r[(q, 1)] + a[(p, 2)] * r[(q, 2)] - mc[p] * c[q]
        };
        let (i01, i02, i12) = (e(0, 1), e(0, 2), e(1, 2));
        let i = Matrix3::new(
            e(0, 0) + d,
            i01,
            i02,
            i01,
            e(1, 1) + d,
            i12,
            i02,
            i12,
            e(2, 2) + d,
        );
        Self { m: mass, h: mc, i }
    }

    /// `self += o`.
    #[inline]
    pub(crate) fn add_assign(&mut self, o: &Self) {
        self.m += o.m;
        self.h += o.h;
        self.i += o.i;
    }

    /// The momentum `Y v` of the motion `v = [lin; ang]` (at the origin).
    #[inline]
    pub(crate) fn mul_motion(&self, lin: &Vector3<f64>, ang: &Vector3<f64>) -> [f64; 6] {
        let fl = lin * self.m - self.h.cross(ang);
        let fa = self.i * ang + self.h.cross(lin);
        [fl.x, fl.y, fl.z, fa.x, fa.y, fa.z]
    }
}

impl Data {
    /// Allocate a workspace for `model`.
    pub fn new(model: &Model) -> Self {
        let n = model.njoints;
        let nv = model.nv;
        Self {
            limi: vec![Se3::identity(); n],
            omi: vec![Se3::identity(); n],
            omf: vec![Se3::identity(); model.frames.len()],
            v: vec![Motion::zero(); n],
            a: vec![Motion::zero(); n],
            a_gf: vec![Motion::zero(); n],
            c: vec![Motion::zero(); n],
            f: vec![Force::zero(); n],
            oycrb: vec![Inertia::zero(); n],
            oyc: vec![InertiaAtOrigin::default(); n],
            mass: vec![0.0; n],
            com_subtree: vec![Vector3::zeros(); n],
            com: Vector3::zeros(),
            vcom: Vector3::zeros(),
            acom: Vector3::zeros(),
            jcom: Matrix3xX::zeros(nv),
            j: Matrix6xX::zeros(nv),
            m: DMatrix::zeros(nv, nv),
            tau: DVector::zeros(nv),
            nle: DVector::zeros(nv),
            g: DVector::zeros(nv),
            ddq: DVector::zeros(nv),
            ag: Matrix6xX::zeros(nv),
            hg: Force::zero(),
            dhg: Force::zero(),
            ia: vec![Matrix6::zeros(); n],
            pa: vec![Vector6::zeros(); n],
            u_vec: vec![Vector6::zeros(); n],
            d_inv: vec![0.0; n],
            u_scalar: vec![0.0; n],
            u_root: Vector6::zeros(),
            tmp_nv: DVector::zeros(nv),
        }
    }
}
