//! The legs-only model of a walking configuration: the pattern generator holds every
//! joint but the legs' at the initial posture, so for its kinematics and dynamics the
//! upper body is one rigid body with the waist. [`LegsModel`] is that reduced model: a
//! free-flyer root whose body lumps the waist and every non-leg body at the posture `q0`,
//! and the two leg subtrees as they are. Its centre of mass and its multi-body ZMP equal
//! the full model's (to rounding) for every configuration whose non-leg joints are those
//! of `q0`, at a fraction of the cost (13 bodies instead of the full tree's).

use nalgebra::{DVector, Vector2, Vector3};

use model::{
    Data, Inertia, JointIndex, JointKind, Model, center_of_mass, forward_kinematics, multibody_zmp,
};

use crate::error::WalkError;

/// The reduced model, its workspace and the index maps from the full model.
#[derive(Clone, Debug)]
pub struct LegsModel {
    model: Model,
    data: Data,
    /// `(full index, reduced index, count)` of the configuration blocks copied.
    map_q: Vec<(usize, usize, usize)>,
    /// The same for velocities.
    map_v: Vec<(usize, usize, usize)>,
    q: DVector<f64>,
    v: DVector<f64>,
    a: DVector<f64>,
    /// Scratch for [`LegsModel::multibody_zmp_of_three`].
    q_prev: DVector<f64>,
    q_next: DVector<f64>,
    dv0: DVector<f64>,
    dv1: DVector<f64>,
}

impl LegsModel {
    /// Reduce `full` (free-flyer root) at the posture `q0` to the root body and the
    /// subtrees of the joints `hips`.
    ///
    /// # Errors
    /// [`WalkError::Model`] when the model has no free-flyer root or a hip is not in it.
    pub fn new(full: &Model, q0: &DVector<f64>, hips: &[&str]) -> Result<Self, WalkError> {
        let dim = || {
            WalkError::Model(model::ModelError::Dimension {
                what: "initial configuration of a free-flyer model",
                expected: full.nq,
                got: q0.len(),
            })
        };
        if !full.has_free_flyer() || q0.len() != full.nq || full.njoints < 2 {
            return Err(dim());
        }
        let mut hip_ids: Vec<JointIndex> = Vec::with_capacity(hips.len());
        for h in hips {
            let j = full.joint_id(h).ok_or_else(|| {
                WalkError::Model(model::ModelError::UnknownName {
                    what: "joint",
                    name: (*h).to_string(),
                })
            })?;
            hip_ids.push(j);
        }
        let in_leg = |j: JointIndex| hip_ids.iter().any(|&h| j >= h && j <= full.subtree_last[h]);
        let mut d = Data::new(full);
        forward_kinematics(full, &mut d, q0);
        let root = 1;
        let root_inv = d.omi[root].inverse();
        // the root body with every non-leg body lumped in, in the root frame
        let mut lumped = Inertia::zero();
        for j in 1..full.njoints {
            if !in_leg(j) {
                let m = root_inv.mul(&d.omi[j]);
                lumped = lumped.add(&full.inertias[j].se3_action(&m));
            }
        }
        let mut model = Model::new(&format!("{} (legs)", full.name));
        model.gravity = full.gravity;
        let r = model.add_joint(
            0,
            JointKind::FreeFlyer,
            &full.names[root],
            &full.body_names[root],
            full.placements[root],
            lumped,
            (f64::NEG_INFINITY, f64::INFINITY),
            f64::INFINITY,
            f64::INFINITY,
        );
        let mut map_q = vec![(full.idx_q[root], model.idx_q[r], 7)];
        let mut map_v = vec![(full.idx_v[root], model.idx_v[r], 6)];
        let mut to_reduced = vec![usize::MAX; full.njoints];
        to_reduced[root] = r;
        for &h in &hip_ids {
            for j in h..=full.subtree_last[h] {
                let p = full.parents[j];
                let (parent, placement) = if j == h {
                    // the hip's parent, wherever it is in the lumped body, at q0
                    (r, root_inv.mul(&d.omi[p]).mul(&full.placements[j]))
                } else {
                    (to_reduced[p], full.placements[j])
                };
                let kind = full.kinds[j];
                let (iq, iv) = (full.idx_q[j], full.idx_v[j]);
                let limits = if kind.nq() == 1 {
                    (full.lower_position_limit[iq], full.upper_position_limit[iq])
                } else {
                    (f64::NEG_INFINITY, f64::INFINITY)
                };
                let (vl, el) = if kind.nv() >= 1 {
                    (full.velocity_limit[iv], full.effort_limit[iv])
                } else {
                    (f64::INFINITY, f64::INFINITY)
                };
                let k = model.add_joint(
                    parent,
                    kind,
                    &full.names[j],
                    &full.body_names[j],
                    placement,
                    full.inertias[j],
                    limits,
                    vl,
                    el,
                );
                to_reduced[j] = k;
                if kind.nq() > 0 {
                    map_q.push((iq, model.idx_q[k], kind.nq()));
                }
                if kind.nv() > 0 {
                    map_v.push((iv, model.idx_v[k], kind.nv()));
                }
            }
        }
        let data = Data::new(&model);
        let (nq, nv) = (model.nq, model.nv);
        Ok(Self {
            model,
            data,
            map_q,
            map_v,
            q: DVector::zeros(nq),
            v: DVector::zeros(nv),
            a: DVector::zeros(nv),
            q_prev: DVector::zeros(nq),
            q_next: DVector::zeros(nq),
            dv0: DVector::zeros(nv),
            dv1: DVector::zeros(nv),
        })
    }

    /// The reduced model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    fn load_q(&mut self, q: &DVector<f64>) {
        Self::load(&self.map_q, q, &mut self.q);
    }

    fn load(map: &[(usize, usize, usize)], src: &DVector<f64>, dst: &mut DVector<f64>) {
        for &(f, r, n) in map {
            dst.rows_mut(r, n).copy_from(&src.rows(f, n));
        }
    }

    /// The multi-body ZMP at the middle of three full configurations `dt` apart (non-leg
    /// joints at `q0`), the velocity and acceleration by central differences, on the plane
    /// `z = ground_z`: the pattern generator's multi-body ZMP, computed in the reduced
    /// coordinates. Never allocates.
    pub fn multibody_zmp_of_three(
        &mut self,
        q_prev: &DVector<f64>,
        q: &DVector<f64>,
        q_next: &DVector<f64>,
        dt: f64,
        ground_z: f64,
    ) -> Option<Vector2<f64>> {
        Self::load(&self.map_q, q_prev, &mut self.q_prev);
        Self::load(&self.map_q, q, &mut self.q);
        Self::load(&self.map_q, q_next, &mut self.q_next);
        self.model.difference(&self.q_prev, &self.q, &mut self.dv0);
        self.model.difference(&self.q, &self.q_next, &mut self.dv1);
        for j in 0..self.model.nv {
            self.v[j] = (self.dv0[j] + self.dv1[j]) / (2.0 * dt);
            self.a[j] = (self.dv1[j] - self.dv0[j]) / (dt * dt);
        }
        multibody_zmp(
            &self.model,
            &mut self.data,
            &self.q,
            &self.v,
            &self.a,
            ground_z,
        )
    }

    /// The centre of mass (world) of the full configuration `q` (non-leg joints at `q0`).
    /// Never allocates.
    pub fn center_of_mass(&mut self, q: &DVector<f64>) -> Vector3<f64> {
        self.load_q(q);
        center_of_mass(&self.model, &mut self.data, &self.q)
    }

    /// The multi-body ZMP of the full motion `(q, v, a)` (non-leg joints at `q0`, at rest)
    /// on the plane `z = ground_z`. Never allocates.
    pub fn multibody_zmp(
        &mut self,
        q: &DVector<f64>,
        v: &DVector<f64>,
        a: &DVector<f64>,
        ground_z: f64,
    ) -> Option<Vector2<f64>> {
        self.load_q(q);
        Self::load(&self.map_v, v, &mut self.v);
        Self::load(&self.map_v, a, &mut self.a);
        multibody_zmp(
            &self.model,
            &mut self.data,
            &self.q,
            &self.v,
            &self.a,
            ground_z,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hrp2() -> (Model, DVector<f64>) {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/hrp2");
        let m = Model::from_urdf_file(root.join("hrp2.urdf"), model::urdf::RootJoint::FreeFlyer)
            .unwrap();
        let q0 = model::posture::Posture::from_file(root.join("half_sitting.toml"))
            .unwrap()
            .configuration(&m)
            .unwrap();
        (m, q0)
    }

    #[test]
    fn legs_model_has_the_full_models_com_and_multibody_zmp() {
        let (m, q0) = hrp2();
        let mut lm = LegsModel::new(&m, &q0, &["LLEG_JOINT0", "RLEG_JOINT0"]).unwrap();
        assert_eq!(lm.model().njoints, 14);
        assert!((lm.model().total_mass() - m.total_mass()).abs() < 1e-9);
        let mut d = Data::new(&m);
        let mut rng = 0x1234_5678_u64;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for _ in 0..20 {
            // base and legs anywhere, the rest at q0 and at rest
            let mut q = q0.clone();
            let (mut v, mut a) = (DVector::zeros(m.nv), DVector::zeros(m.nv));
            for k in 0..3 {
                q[k] += 0.2 * next();
            }
            let quat =
                nalgebra::UnitQuaternion::from_euler_angles(0.2 * next(), 0.2 * next(), next());
            q[3] = quat.w;
            q[4] = quat.i;
            q[5] = quat.j;
            q[6] = quat.k;
            for k in 0..6 {
                v[k] = next();
                a[k] = 3.0 * next();
            }
            for name in ["LLEG_JOINT", "RLEG_JOINT"] {
                for i in 0..6 {
                    let j = m.joint_id(&format!("{name}{i}")).unwrap();
                    q[m.idx_q[j]] += 0.3 * next();
                    v[m.idx_v[j]] = next();
                    a[m.idx_v[j]] = 5.0 * next();
                }
            }
            let c_full = center_of_mass(&m, &mut d, &q);
            let c_red = lm.center_of_mass(&q);
            assert!((c_full - c_red).norm() < 1e-12, "{c_full} {c_red}");
            let z_full = multibody_zmp(&m, &mut d, &q, &v, &a, 0.0).unwrap();
            let z_red = lm.multibody_zmp(&q, &v, &a, 0.0).unwrap();
            assert!((z_full - z_red).norm() < 1e-11, "{z_full} {z_red}");
        }
        // the generator's form: central differences of three configurations
        let dt = 0.005;
        let mut qs = [q0.clone(), q0.clone(), q0.clone()];
        for (i, q) in qs.iter_mut().enumerate() {
            q[0] += 0.01 * i as f64 * i as f64;
            let j = m.joint_id("LLEG_JOINT3").unwrap();
            q[m.idx_q[j]] += 0.02 * i as f64;
        }
        let (mut d0, mut d1) = (DVector::zeros(m.nv), DVector::zeros(m.nv));
        m.difference(&qs[0], &qs[1], &mut d0);
        m.difference(&qs[1], &qs[2], &mut d1);
        let v = (&d0 + &d1) / (2.0 * dt);
        let a = (&d1 - &d0) / (dt * dt);
        let z_full = multibody_zmp(&m, &mut d, &qs[1], &v, &a, 0.0).unwrap();
        let z_red = lm
            .multibody_zmp_of_three(&qs[0], &qs[1], &qs[2], dt, 0.0)
            .unwrap();
        assert!((z_full - z_red).norm() < 1e-10, "{z_full} {z_red}");
        // a hip that is not in the model
        assert!(LegsModel::new(&m, &q0, &["NO_SUCH_JOINT"]).is_err());
    }
}
