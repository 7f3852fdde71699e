//! Whole-body realisation: planned CoM + sole poses + upper-body posture → configuration.
//!
//! As in Kajita et al. 2003 (sec. IV) the waist is rigidly tied to the CoM horizontally:
//! `waist_xy = com_xy + Rz(ψ) o`, with the waist yaw `ψ` the mean of the two sole yaws, the
//! waist height constant (its height at the initial posture), waist roll and pitch zero,
//! and the upper-body joints held at the initial posture. The offset `o` (in the waist's
//! yaw frame) is first taken at the initial posture (`o = waist - com` there), then, at
//! every tick, refined by [`crate::WalkParams::com_iterations`] fixed-point iterations
//! `o ← o + J⁻¹ Rz(ψ)ᵀ (com_plan - com_model)`, where `J` is the 2 x 2 Jacobian of the
//! model's horizontal CoM with respect to the waist's horizontal position (feet fixed),
//! measured once by finite differences at the initial posture. The offset is warm-started
//! from the previous tick (one offset per pipeline stage), so the model's actual CoM
//! equals the planned CoM horizontally to well below a millimetre. The legs are then given
//! by the leg IK ([`model::ik::LegIk`]).

use nalgebra::{DVector, Matrix2, Matrix3, Rotation3, Vector2, Vector3};

use model::ik::LegIk;
use model::{
    Data, FrameIndex, Model, Se3, center_of_mass, forward_kinematics, update_frame_placements,
};

use crate::error::{StepConstraint, WalkError};
use crate::footsteps::{Footstep, Pose2, wrap_angle};
use crate::legs_model::LegsModel;
use crate::params::WalkParams;
use crate::timeline::FootPose;

/// Names of the HRP-2 leg chains: `(hip joint, sole frame)` for the left and right legs.
pub const LEFT_LEG: (&str, &str) = ("LLEG_JOINT0", "l_sole");
/// Right leg chain.
pub const RIGHT_LEG: (&str, &str) = ("RLEG_JOINT0", "r_sole");

/// Yaw of a rotation matrix (rotation about z of its x axis).
pub fn yaw_of(r: &Matrix3<f64>) -> f64 {
    r[(1, 0)].atan2(r[(0, 0)])
}

/// The sole placement of a [`FootPose`] (flat on the ground, yaw only).
pub fn sole_placement(f: &FootPose) -> Se3 {
    Se3::new(
        *Rotation3::from_axis_angle(&Vector3::z_axis(), f.yaw).matrix(),
        Vector3::new(f.x, f.y, f.z),
    )
}

/// Mean of two yaws (on the circle).
pub fn mean_yaw(a: f64, b: f64) -> f64 {
    wrap_angle(a + 0.5 * wrap_angle(b - a))
}

/// The whole-body layer: leg IK, CoM refinement and a model workspace.
#[derive(Clone, Debug)]
pub struct WholeBody {
    left: LegIk,
    right: LegIk,
    data: Data,
    left_frame: FrameIndex,
    right_frame: FrameIndex,
    /// Waist height (world z), constant.
    pub waist_z: f64,
    /// Initial waist-minus-CoM offset in the waist yaw frame (m).
    pub offset0: Vector2<f64>,
    jinv: Matrix2<f64>,
    iterations: usize,
    qleg: [f64; 6],
    /// The legs-only model, when enabled ([`WholeBody::use_legs_model`]).
    legs: Option<LegsModel>,
}

impl WholeBody {
    /// Set up from the initial configuration `q0` (which fixes the upper body, the waist
    /// height and the initial offset).
    pub fn new(model: &Model, q0: &DVector<f64>, params: &WalkParams) -> Result<Self, WalkError> {
        let left = LegIk::new(model, LEFT_LEG.0, LEFT_LEG.1)?;
        let right = LegIk::new(model, RIGHT_LEG.0, RIGHT_LEG.1)?;
        let frame = |name: &str| {
            model.frame_id(name).ok_or_else(|| {
                WalkError::Model(model::ModelError::UnknownName {
                    what: "frame",
                    name: name.to_string(),
                })
            })
        };
        let left_frame = frame(LEFT_LEG.1)?;
        let right_frame = frame(RIGHT_LEG.1)?;
        let mut data = Data::new(model);
        let com = center_of_mass(model, &mut data, q0);
        let mut wb = Self {
            left,
            right,
            data,
            left_frame,
            right_frame,
            waist_z: q0[2],
            offset0: Vector2::zeros(),
            jinv: Matrix2::identity(),
            iterations: params.com_iterations,
            qleg: [0.0; 6],
            legs: None,
        };
        let (lf, rf) = wb.soles(model, q0);
        let yaw = mean_yaw(lf.yaw, rf.yaw);
        let (s, c) = yaw.sin_cos();
        let d = Vector2::new(q0[0] - com.x, q0[1] - com.y);
        wb.offset0 = Vector2::new(c * d.x + s * d.y, -s * d.x + c * d.y);
        // J = d com_xy / d waist_xy with the feet fixed, by central differences.
        let mut q = q0.clone();
        let h = 1e-4;
        let mut jac = Matrix2::zeros();
        for k in 0..2 {
            let mut cols = [Vector2::zeros(); 2];
            for (n, sgn) in [1.0, -1.0].iter().enumerate() {
                let mut waist = Vector2::new(q0[0], q0[1]);
                waist[k] += sgn * h;
                wb.place(model, &waist, yaw, &lf, &rf, &mut q, 0)?;
                let cm = center_of_mass(model, &mut wb.data, &q);
                cols[n] = Vector2::new(cm.x, cm.y);
            }
            let col = (cols[0] - cols[1]) / (2.0 * h);
            jac.set_column(k, &col);
        }
        wb.jinv = jac.try_inverse().ok_or_else(|| WalkError::Param {
            name: "com_iterations",
            value: params.com_iterations as f64,
            message: "CoM/waist Jacobian singular at the initial posture".into(),
        })?;
        Ok(wb)
    }

    /// The two sole poses `(left, right)` of a configuration.
    pub fn soles(&mut self, model: &Model, q: &DVector<f64>) -> (FootPose, FootPose) {
        forward_kinematics(model, &mut self.data, q);
        update_frame_placements(model, &mut self.data);
        let f = |m: &Se3| FootPose {
            x: m.trans.x,
            y: m.trans.y,
            z: m.trans.z,
            yaw: yaw_of(&m.rot),
        };
        (
            f(&self.data.omf[self.left_frame]),
            f(&self.data.omf[self.right_frame]),
        )
    }

    /// From now on, compute the CoM (and [`WholeBody::multibody_zmp`]) on the legs-only
    /// model of `model` at `q0` ([`LegsModel`]): the same values for every configuration
    /// whose non-leg joints are those of `q0` (the pattern generator's), at a fraction of
    /// the cost. Only for callers that hold the upper body at `q0`.
    ///
    /// # Errors
    /// As [`LegsModel::new`].
    pub fn use_legs_model(&mut self, model: &Model, q0: &DVector<f64>) -> Result<(), WalkError> {
        self.legs = Some(LegsModel::new(model, q0, &[LEFT_LEG.0, RIGHT_LEG.0])?);
        Ok(())
    }

    fn com(&mut self, model: &Model, q: &DVector<f64>) -> Vector3<f64> {
        match self.legs.as_mut() {
            Some(l) => l.center_of_mass(q),
            None => center_of_mass(model, &mut self.data, q),
        }
    }

    /// The multi-body ZMP of `(q, v, a)` on `z = ground_z` (on the legs-only model when
    /// enabled). Never allocates.
    pub fn multibody_zmp(
        &mut self,
        model: &Model,
        q: &DVector<f64>,
        v: &DVector<f64>,
        a: &DVector<f64>,
        ground_z: f64,
    ) -> Option<Vector2<f64>> {
        match self.legs.as_mut() {
            Some(l) => l.multibody_zmp(q, v, a, ground_z),
            None => model::multibody_zmp(model, &mut self.data, q, v, a, ground_z),
        }
    }

    /// The legs-only model, when enabled.
    pub fn legs_model_mut(&mut self) -> Option<&mut LegsModel> {
        self.legs.as_mut()
    }

    /// The model workspace (also used by the generator for the multi-body ZMP).
    pub fn data_mut(&mut self) -> &mut Data {
        &mut self.data
    }

    /// The CoM/waist Jacobian inverse used by the refinement.
    pub fn jacobian_inverse(&self) -> Matrix2<f64> {
        self.jinv
    }

    /// Waist at `waist_xy` with yaw `yaw`, legs from the IK; writes base and legs of `q`.
    #[allow(clippy::too_many_arguments)]
    fn place(
        &mut self,
        _model: &Model,
        waist_xy: &Vector2<f64>,
        yaw: f64,
        left: &FootPose,
        right: &FootPose,
        q: &mut DVector<f64>,
        tick: usize,
    ) -> Result<(), WalkError> {
        self.place_soles(
            waist_xy,
            yaw,
            &sole_placement(left),
            &sole_placement(right),
            q,
            tick,
        )
    }

    /// As [`WholeBody::place`] with any sole placements (e.g. pitched soles).
    fn place_soles(
        &mut self,
        waist_xy: &Vector2<f64>,
        yaw: f64,
        left: &Se3,
        right: &Se3,
        q: &mut DVector<f64>,
        tick: usize,
    ) -> Result<(), WalkError> {
        let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
        let waist = Se3::new(
            *rot.matrix(),
            Vector3::new(waist_xy.x, waist_xy.y, self.waist_z),
        );
        let err = |e: model::ModelError| WalkError::Realisation {
            tick,
            time: f64::NAN,
            source: e,
        };
        self.left.solve(&waist, left, &mut self.qleg).map_err(err)?;
        self.left.write_into(&self.qleg, q);
        self.right
            .solve(&waist, right, &mut self.qleg)
            .map_err(err)?;
        self.right.write_into(&self.qleg, q);
        let quat = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        q[0] = waist_xy.x;
        q[1] = waist_xy.y;
        q[2] = self.waist_z;
        q[3] = quat.w;
        q[4] = quat.i;
        q[5] = quat.j;
        q[6] = quat.k;
        Ok(())
    }

    /// As [`WholeBody::realise`] with any sole placements (world; e.g. pitched soles of a
    /// step over an obstacle) and the waist yaw `yaw`, at the current
    /// [`WholeBody::waist_z`]. Never allocates.
    #[allow(clippy::too_many_arguments)]
    pub fn realise_soles(
        &mut self,
        model: &Model,
        com_xy: &Vector2<f64>,
        yaw: f64,
        left: &Se3,
        right: &Se3,
        offset: &mut Vector2<f64>,
        q: &mut DVector<f64>,
        tick: usize,
    ) -> Result<Vector3<f64>, WalkError> {
        self.realise_soles_opt(model, com_xy, yaw, left, right, offset, q, tick, true)
    }

    /// [`WholeBody::realise_soles`]; with `final_com` false the model's CoM of the final
    /// `q` is not computed (NaN is returned): one kinematics pass less, for a caller that
    /// does not need it. `q` and `offset` are the same either way.
    #[allow(clippy::too_many_arguments)]
    pub fn realise_soles_opt(
        &mut self,
        model: &Model,
        com_xy: &Vector2<f64>,
        yaw: f64,
        left: &Se3,
        right: &Se3,
        offset: &mut Vector2<f64>,
        q: &mut DVector<f64>,
        tick: usize,
        final_com: bool,
    ) -> Result<Vector3<f64>, WalkError> {
        let (s, c) = yaw.sin_cos();
        let mut com = Vector3::repeat(f64::NAN);
        for it in 0..=self.iterations {
            let o = Vector2::new(c * offset.x - s * offset.y, s * offset.x + c * offset.y);
            let waist = com_xy + o;
            self.place_soles(&waist, yaw, left, right, q, tick)?;
            if it == self.iterations && !final_com {
                break;
            }
            com = self.com(model, q);
            if it < self.iterations {
                let e = com_xy - Vector2::new(com.x, com.y);
                let el = Vector2::new(c * e.x + s * e.y, -s * e.x + c * e.y);
                *offset += self.jinv * el;
            }
        }
        Ok(com)
    }

    /// Realise the planned horizontal CoM `com_xy` with the given soles: writes the base
    /// and leg joints of `q` (the other joints are left as they are: the upper-body
    /// posture), refining `offset` (waist minus CoM in the waist yaw frame, warm start in
    /// and result out). Returns the model's CoM for the final `q`. Never allocates.
    #[allow(clippy::too_many_arguments)]
    pub fn realise(
        &mut self,
        model: &Model,
        com_xy: &Vector2<f64>,
        left: &FootPose,
        right: &FootPose,
        offset: &mut Vector2<f64>,
        q: &mut DVector<f64>,
        tick: usize,
    ) -> Result<Vector3<f64>, WalkError> {
        self.realise_opt(model, com_xy, left, right, offset, q, tick, true)
    }

    /// [`WholeBody::realise`]; with `final_com` false the model's CoM of the final `q` is
    /// not computed (NaN is returned): one kinematics pass less, for a caller that does not
    /// need it. `q` and `offset` are the same either way.
    #[allow(clippy::too_many_arguments)]
    pub fn realise_opt(
        &mut self,
        model: &Model,
        com_xy: &Vector2<f64>,
        left: &FootPose,
        right: &FootPose,
        offset: &mut Vector2<f64>,
        q: &mut DVector<f64>,
        tick: usize,
        final_com: bool,
    ) -> Result<Vector3<f64>, WalkError> {
        let yaw = mean_yaw(left.yaw, right.yaw);
        let (s, c) = yaw.sin_cos();
        let mut com = Vector3::repeat(f64::NAN);
        for it in 0..=self.iterations {
            let o = Vector2::new(c * offset.x - s * offset.y, s * offset.x + c * offset.y);
            let waist = com_xy + o;
            self.place(model, &waist, yaw, left, right, q, tick)?;
            if it == self.iterations && !final_com {
                break;
            }
            com = self.com(model, q);
            if it < self.iterations {
                let e = com_xy - Vector2::new(com.x, com.y);
                let el = Vector2::new(c * e.x + s * e.y, -s * e.x + c * e.y);
                *offset += self.jinv * el;
            }
        }
        Ok(com)
    }

    /// Kinematic check of a step: with the waist on the segment between the support sole
    /// and the swing sole (at 25, 50 and 75 % of the way, at the walking waist height),
    /// both at lift-off (swing sole at `from`) and at touch-down (at `pose`), both legs
    /// must have an IK solution within the joint limits.
    pub fn check_step(
        &mut self,
        model: &Model,
        i: usize,
        step: &Footstep,
        q_scratch: &mut DVector<f64>,
    ) -> Result<(), WalkError> {
        let on = |p: &Pose2| FootPose {
            x: p.x,
            y: p.y,
            z: 0.0,
            yaw: p.theta,
        };
        for swing in [&step.from, &step.pose] {
            let (sw, sp) = (on(swing), on(&step.support));
            let yaw = mean_yaw(sw.yaw, sp.yaw);
            let (s, c) = yaw.sin_cos();
            let o = Vector2::new(
                c * self.offset0.x - s * self.offset0.y,
                s * self.offset0.x + c * self.offset0.y,
            );
            for a in [0.25, 0.5, 0.75] {
                let com = Vector2::new(sp.x + a * (sw.x - sp.x), sp.y + a * (sw.y - sp.y));
                let (l, r) = if step.foot == crate::footsteps::Foot::Left {
                    (sw, sp)
                } else {
                    (sp, sw)
                };
                let waist = com + o;
                if let Err(WalkError::Realisation { source, .. }) =
                    self.place(model, &waist, yaw, &l, &r, q_scratch, 0)
                {
                    return Err(WalkError::InfeasibleStep {
                        step: i,
                        constraint: StepConstraint::Kinematics,
                        detail: format!(
                            "with the {} sole at ({:.3}, {:.3}, {:.3}) and the CoM {:.0}% of the way from the support sole: {source}",
                            step.foot.name(),
                            sw.x,
                            sw.y,
                            sw.yaw,
                            a * 100.0
                        ),
                    });
                }
            }
        }
        Ok(())
    }
}
