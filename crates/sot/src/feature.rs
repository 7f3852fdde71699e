//! Features: a value `s(q)` and its Jacobian `J = ds/dq` (so that `s' = J v`), and the
//! error `e = s - s*` that a task drives to zero.
//!
//! Every feature's Jacobian is with respect to the model's velocity `v` (free-flyer
//! `[v_local; omega_local]`, then joint rates), and the error's derivative is exactly
//! `e' = J v` for a constant target (property-tested against finite differences on HRP-2,
//! `tests/feature_jacobians.rs`).
//!
//! | feature | error `e` | Jacobian |
//! |---|---|---|
//! | [`FeatureKind::FramePose`] (6) | `log6(M*^{-1} M)` (local twist) | `Jr6^{-1}(e) J_local` |
//! | [`FeatureKind::Position`] (3) | `p - p*` (world) | linear rows, world-aligned |
//! | [`FeatureKind::Orientation`] (3) | `log3(R*^T R)` | `Jr3^{-1}(e) J_local,ang` |
//! | [`FeatureKind::Com`] (3) | `c - c*` (world) | the model's CoM Jacobian |
//! | [`FeatureKind::VisualPoint`] (2) | `(x, y) - (x*, y*)`, normalised image point | `L_s R6 J_cam,local` |
//! | [`FeatureKind::Posture`] (n) | `q_sel - q*` | selection of the joints' columns |
//!
//! The visual point uses the camera's *optical* frame (z along the optical axis, x right,
//! y down), rotated from the URDF body convention of the camera frame (x forward, y left,
//! z up) by `R = [[0,-1,0],[0,0,-1],[1,0,0]]`; with `(X, Y, Z)` the world point in the
//! optical frame, `x = X/Z`, `y = Y/Z` and the interaction matrix of a fixed point
//! (Chaumette and Hutchinson 2006):
//!
//! ```text
//! L_s = [[-1/Z, 0, x/Z, x y, -(1 + x^2), y], [0, -1/Z, y/Z, 1 + y^2, -x y, -x]]
//! ```
//!
//! Joint limits are not a feature here: the [`crate::Stack`] enforces them as the top
//! priority inequality (see its doc).

use model::{
    Data, FrameIndex, JointKind, Model, ReferenceFrame, Se3, frame_jacobian, frame_placement,
};
use nalgebra::{DMatrix, DVector, Matrix2x6, Matrix3, Matrix6, Matrix6xX, Vector2, Vector3};

use crate::error::SotError;
use crate::lie::{jr3_inv, jr6_inv, log3, log6};

/// The rotation from the camera's body convention to its optical frame.
pub const BODY_TO_OPTICAL: Matrix3<f64> =
    Matrix3::new(0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0);

/// What is measured, with its target.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub enum FeatureKind {
    /// 6-D placement of a frame; target in the world.
    FramePose {
        /// The frame.
        frame: FrameIndex,
        /// Desired placement (world).
        target: Se3,
    },
    /// Position of a frame origin (world).
    Position {
        /// The frame.
        frame: FrameIndex,
        /// Desired position (world, m).
        target: Vector3<f64>,
    },
    /// Orientation of a frame.
    Orientation {
        /// The frame.
        frame: FrameIndex,
        /// Desired orientation (world).
        target: Matrix3<f64>,
    },
    /// Centre of mass (world); select rows 0 and 1 for a horizontal CoM task.
    Com {
        /// Desired CoM (world, m).
        target: Vector3<f64>,
    },
    /// Image of a world point in a camera (normalised coordinates, optical frame).
    VisualPoint {
        /// The camera frame (URDF body convention: x along the optical axis).
        camera: FrameIndex,
        /// The point (world, m), assumed fixed over the tick.
        point: Vector3<f64>,
        /// Desired normalised image point `(x*, y*)` (`(0, 0)` = image centre).
        target: Vector2<f64>,
        /// Smallest depth accepted (m).
        min_depth: f64,
    },
    /// Selected joint positions.
    Posture {
        /// `(configuration index, velocity index)` of each selected joint.
        dofs: Vec<(usize, usize)>,
        /// Desired angles (rad), one per selected joint.
        target: DVector<f64>,
    },
}

/// A feature: its kind and target, and a scratch frame Jacobian.
#[derive(Clone, Debug)]
pub struct Feature {
    kind: FeatureKind,
    dim: usize,
    jac6: Matrix6xX<f64>,
}

fn frame_index(model: &Model, name: &str) -> Result<FrameIndex, SotError> {
    model
        .frame_id(name)
        .ok_or_else(|| SotError::UnknownFrameName(name.to_string()))
}

fn check_frame(model: &Model, frame: FrameIndex) -> Result<(), SotError> {
    if frame < model.frames.len() {
        Ok(())
    } else {
        Err(SotError::UnknownFrame {
            index: frame,
            count: model.frames.len(),
        })
    }
}

impl Feature {
    /// A feature of the given kind (checked against `model`).
    ///
    /// # Errors
    /// Unknown frames, non-finite targets, posture of mismatched sizes.
    pub fn new(model: &Model, kind: FeatureKind) -> Result<Self, SotError> {
        let dim = match &kind {
            FeatureKind::FramePose { frame, target } => {
                check_frame(model, *frame)?;
                crate::error::check_finite("target", target.trans.as_slice())?;
                crate::error::check_finite("target", target.rot.as_slice())?;
                6
            }
            FeatureKind::Position { frame, target } => {
                check_frame(model, *frame)?;
                crate::error::check_finite("target", target.as_slice())?;
                3
            }
            FeatureKind::Orientation { frame, target } => {
                check_frame(model, *frame)?;
                crate::error::check_finite("target", target.as_slice())?;
                3
            }
            FeatureKind::Com { target } => {
                crate::error::check_finite("target", target.as_slice())?;
                3
            }
            FeatureKind::VisualPoint {
                camera,
                point,
                target,
                min_depth,
            } => {
                check_frame(model, *camera)?;
                crate::error::check_finite("point", point.as_slice())?;
                crate::error::check_finite("target", target.as_slice())?;
                if !(min_depth.is_finite() && *min_depth > 0.0) {
                    return Err(SotError::BadParameter {
                        name: "min_depth",
                        value: *min_depth,
                        expected: "finite and > 0",
                    });
                }
                2
            }
            FeatureKind::Posture { dofs, target } => {
                if target.len() != dofs.len() {
                    return Err(SotError::SizeMismatch {
                        name: "posture target",
                        got: target.len(),
                        expected: dofs.len(),
                    });
                }
                crate::error::check_finite("posture target", target.as_slice())?;
                for &(iq, iv) in dofs {
                    if iq >= model.nq || iv >= model.nv {
                        return Err(SotError::SizeMismatch {
                            name: "posture dof index",
                            got: iq.max(iv),
                            expected: model.nv,
                        });
                    }
                }
                dofs.len()
            }
        };
        Ok(Self {
            kind,
            dim,
            jac6: Matrix6xX::zeros(model.nv),
        })
    }

    /// 6-D pose of the frame `frame` (by name).
    ///
    /// # Errors
    /// Unknown frame, non-finite target.
    pub fn frame_pose(model: &Model, frame: &str, target: Se3) -> Result<Self, SotError> {
        let frame = frame_index(model, frame)?;
        Self::new(model, FeatureKind::FramePose { frame, target })
    }

    /// Position of the frame `frame` (by name).
    ///
    /// # Errors
    /// Unknown frame, non-finite target.
    pub fn position(model: &Model, frame: &str, target: Vector3<f64>) -> Result<Self, SotError> {
        let frame = frame_index(model, frame)?;
        Self::new(model, FeatureKind::Position { frame, target })
    }

    /// Orientation of the frame `frame` (by name).
    ///
    /// # Errors
    /// Unknown frame, non-finite target.
    pub fn orientation(model: &Model, frame: &str, target: Matrix3<f64>) -> Result<Self, SotError> {
        let frame = frame_index(model, frame)?;
        Self::new(model, FeatureKind::Orientation { frame, target })
    }

    /// The centre of mass.
    ///
    /// # Errors
    /// Non-finite target.
    pub fn com(model: &Model, target: Vector3<f64>) -> Result<Self, SotError> {
        Self::new(model, FeatureKind::Com { target })
    }

    /// The image of `point` (world) in the camera frame `camera` (by name), minimum depth
    /// 5 cm.
    ///
    /// # Errors
    /// Unknown frame, non-finite point or target.
    pub fn visual_point(
        model: &Model,
        camera: &str,
        point: Vector3<f64>,
        target: Vector2<f64>,
    ) -> Result<Self, SotError> {
        let camera = frame_index(model, camera)?;
        Self::new(
            model,
            FeatureKind::VisualPoint {
                camera,
                point,
                target,
                min_depth: 0.05,
            },
        )
    }

    /// The posture of the named one-DOF joints, target read from the configuration `q`.
    ///
    /// # Errors
    /// Unknown or multi-DOF joints, `q` of the wrong size or non-finite.
    pub fn posture(model: &Model, joints: &[&str], q: &DVector<f64>) -> Result<Self, SotError> {
        if q.len() != model.nq {
            return Err(SotError::SizeMismatch {
                name: "q",
                got: q.len(),
                expected: model.nq,
            });
        }
        let mut dofs = Vec::with_capacity(joints.len());
        for name in joints {
            let j = model
                .joint_id(name)
                .filter(|&j| {
                    matches!(
                        model.kinds[j],
                        JointKind::Revolute { .. } | JointKind::Prismatic { .. }
                    )
                })
                .ok_or_else(|| SotError::UnknownJoint((*name).to_string()))?;
            dofs.push((model.idx_q[j], model.idx_v[j]));
        }
        let target = DVector::from_iterator(dofs.len(), dofs.iter().map(|&(iq, _)| q[iq]));
        Self::new(model, FeatureKind::Posture { dofs, target })
    }

    /// Number of columns of the Jacobian (the model's `nv`).
    pub fn jacobian_columns(&self) -> usize {
        self.jac6.ncols()
    }

    /// Dimension of the feature.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Kind and target.
    pub fn kind(&self) -> &FeatureKind {
        &self.kind
    }

    /// Kind and target, to change the target in place (per tick, without allocation). The
    /// kind must not be replaced by one of another dimension.
    pub fn kind_mut(&mut self) -> &mut FeatureKind {
        &mut self.kind
    }

    /// Error `e` (`dim`) and Jacobian `J` (`dim x nv`) at `q`. `data` must hold the joint
    /// Jacobians, placements and CoM Jacobian at `q` (call
    /// [`model::jacobian_center_of_mass`] first). Never allocates.
    ///
    /// # Errors
    /// [`SotError::PointBehindCamera`] for a visual point too close to or behind the
    /// camera (`task` names the task in the message).
    pub fn compute(
        &mut self,
        model: &Model,
        data: &Data,
        q: &DVector<f64>,
        task: &str,
        e: &mut DVector<f64>,
        j: &mut DMatrix<f64>,
    ) -> Result<(), SotError> {
        debug_assert_eq!(e.len(), self.dim);
        debug_assert_eq!(j.nrows(), self.dim);
        match &self.kind {
            FeatureKind::FramePose { frame, target } => {
                let m = frame_placement(model, data, *frame);
                let d = target.inverse().mul(&m);
                let (rho, phi) = log6(&d);
                for i in 0..3 {
                    e[i] = rho[i];
                    e[3 + i] = phi[i];
                }
                frame_jacobian(model, data, *frame, ReferenceFrame::Local, &mut self.jac6);
                let jl: Matrix6<f64> = jr6_inv(&rho, &phi);
                for c in 0..model.nv {
                    let col = self.jac6.column(c);
                    if col.iter().all(|x| *x == 0.0) {
                        j.column_mut(c).fill(0.0);
                    } else {
                        j.column_mut(c).copy_from(&(jl * col));
                    }
                }
            }
            FeatureKind::Position { frame, target } => {
                let m = frame_placement(model, data, *frame);
                let d = m.trans - target;
                e.copy_from(&d);
                frame_jacobian(
                    model,
                    data,
                    *frame,
                    ReferenceFrame::LocalWorldAligned,
                    &mut self.jac6,
                );
                j.copy_from(&self.jac6.fixed_rows::<3>(0));
            }
            FeatureKind::Orientation { frame, target } => {
                let m = frame_placement(model, data, *frame);
                let phi = log3(&(target.transpose() * m.rot));
                e.copy_from(&phi);
                frame_jacobian(model, data, *frame, ReferenceFrame::Local, &mut self.jac6);
                let jr = jr3_inv(&phi);
                for c in 0..model.nv {
                    let col = self.jac6.fixed_view::<3, 1>(3, c);
                    j.column_mut(c).copy_from(&(jr * col));
                }
            }
            FeatureKind::Com { target } => {
                e.copy_from(&(data.com - target));
                j.copy_from(&data.jcom);
            }
            FeatureKind::VisualPoint {
                camera,
                point,
                target,
                min_depth,
            } => {
                let m = frame_placement(model, data, *camera);
                let pb = m.act_inv_point(point);
                let po = BODY_TO_OPTICAL * pb;
                let z = po.z;
                if z.is_nan() || z < *min_depth {
                    return Err(SotError::PointBehindCamera {
                        task: task.to_string(),
                        depth: z,
                        min: *min_depth,
                    });
                }
                let x = po.x / z;
                let y = po.y / z;
                e[0] = x - target.x;
                e[1] = y - target.y;
                let l = Matrix2x6::new(
                    -1.0 / z,
                    0.0,
                    x / z,
                    x * y,
                    -(1.0 + x * x),
                    y,
                    0.0,
                    -1.0 / z,
                    y / z,
                    1.0 + y * y,
                    -x * y,
                    -x,
                );
                let mut lr = Matrix2x6::zeros();
                lr.fixed_view_mut::<2, 3>(0, 0)
                    .copy_from(&(l.fixed_view::<2, 3>(0, 0) * BODY_TO_OPTICAL));
                lr.fixed_view_mut::<2, 3>(0, 3)
                    .copy_from(&(l.fixed_view::<2, 3>(0, 3) * BODY_TO_OPTICAL));
                frame_jacobian(model, data, *camera, ReferenceFrame::Local, &mut self.jac6);
                for c in 0..model.nv {
                    j.column_mut(c).copy_from(&(lr * self.jac6.column(c)));
                }
            }
            FeatureKind::Posture { dofs, target } => {
                j.fill(0.0);
                for (r, &(iq, iv)) in dofs.iter().enumerate() {
                    e[r] = q[iq] - target[r];
                    j[(r, iv)] = 1.0;
                }
            }
        }
        Ok(())
    }
}
