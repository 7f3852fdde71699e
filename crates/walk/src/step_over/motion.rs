//! [`Realiser`]: the batch realisation of a walk with a time-varying waist height and
//! custom swing paths, built from the pattern generator's own parts, for the planner's
//! search; [`StepOverShaping`]: the same shaping as hooks of the streaming
//! [`crate::WalkGenerator`], which realises the final motion ([`Realiser::run_streaming`]).
//!
//! The batch pipeline composes the generator's building blocks in the same order: the
//! [`Timeline`] (ZMP reference, soles, phases), the first [`PreviewController`] on the
//! cart-table of **nominal** height `z_c`, the whole-body realisation (the waist-from-CoM
//! rule, offset and refinement of [`WholeBody`], with the waist height moved by `Δz(t)` and
//! the swing sole of the crossing steps replaced by a [`CrossingSwing`], which may pitch),
//! the multi-body ZMP ([`model::multibody_zmp`], `v` and `a` by central differences of
//! `q`), and the second preview controller on the ZMP error, whose CoM correction is
//! realised again. Being a batch, it sees the whole reference and needs no priming stand;
//! its stage-1 checks at strided ticks are what makes the search cheap.

use nalgebra::{DVector, Vector2, Vector3};

use model::{Data, Model, Se3, center_of_mass, forward_kinematics, multibody_zmp};

use super::collision::LegCollision;
use super::{ComHeightProfile, CrossingSwing, Obstacle, StepOverError};
use crate::footsteps::{Footstep, PlanSpec, Pose2, sole_rect};
use crate::generator::{Shaping, WalkGenerator, WalkSample};
use crate::params::WalkParams;
use crate::polygon::ConvexPolygon;
use crate::preview::{CartTable, PreviewController, PreviewGains};
use crate::timeline::{FootPose, RefSample, Support, Timeline};
use crate::wholebody::{LEFT_LEG, RIGHT_LEG, WholeBody, mean_yaw, sole_placement};

/// Knee joints (for the knee-stretch check): right, left.
pub const KNEES: [&str; 2] = ["RLEG_JOINT3", "LLEG_JOINT3"];

/// One tick of a realised motion.
#[derive(Clone, Debug, PartialEq)]
pub struct MotionSample {
    /// Tick index.
    pub index: usize,
    /// Time (s).
    pub t: f64,
    /// Final configuration `[x y z qw qx qy qz, joints]`.
    pub q: DVector<f64>,
    /// Planned CoM: stage 1 + stage-2 correction horizontally, `ground + z_c + Δz(t)`
    /// vertically (world, m).
    pub com: Vector3<f64>,
    /// ZMP reference (m).
    pub zmp_ref: Vector2<f64>,
    /// Cart-table ZMP of stage 1 (m).
    pub zmp_cart: Vector2<f64>,
    /// Multi-body ZMP of the stage-1 motion (m).
    pub zmp_first: Vector2<f64>,
    /// Multi-body ZMP of the final motion (m).
    pub zmp: Vector2<f64>,
    /// Left sole.
    pub left: FootPose,
    /// Right sole.
    pub right: FootPose,
    /// Support phase.
    pub support: Support,
    /// Signed distance of [`MotionSample::zmp`] to the support polygon's boundary (m,
    /// positive inside).
    pub margin: f64,
    /// Smallest distance between the legs and the real obstacle (m; infinite without one).
    pub clearance: f64,
    /// Geometry of that smallest distance: index into [`StepOverMotion::links`].
    pub clearance_geometry: Option<usize>,
}

/// A realised motion.
#[derive(Clone, Debug)]
pub struct StepOverMotion {
    /// Every tick.
    pub samples: Vec<MotionSample>,
    /// Resolved footsteps.
    pub footsteps: Vec<Footstep>,
    /// Nominal cart-table height `z_c` (m).
    pub com_height: f64,
    /// Ground height (m).
    pub ground_z: f64,
    /// Names of the link of each collision geometry (see [`MotionSample::clearance_geometry`]).
    pub links: Vec<String>,
    /// The largest torque the motion asks of a swing-leg joint, relative to its effort
    /// limit (see [`SwingTorque`]).
    pub swing_torque: SwingTorque,
}

/// The largest `|τ_j| / τ_max,j` over the joints of the swing leg during single support,
/// with `τ` from inverse dynamics ([`model::rnea`], armature included when the model has
/// it) of the planned motion (`v`, `a` by central differences of `q`). The swing leg
/// carries no contact, so these torques are exact for the plan (the stance leg's depend on
/// the contact wrench and are not included).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SwingTorque {
    /// `max |τ| / τ_max` (0 when the motion has no single support).
    pub ratio: f64,
    /// The joint.
    pub joint: String,
    /// Its torque (N m).
    pub torque: f64,
    /// Its effort limit (N m).
    pub limit: f64,
    /// Time (s).
    pub t: f64,
    /// The peak of every swing-leg joint (both legs, each while it swings), in the model's
    /// joint order.
    pub per_joint: Vec<JointTorquePeak>,
}

/// The largest `|τ| / τ_max` of one joint over the single supports in which its leg swings.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct JointTorquePeak {
    /// The joint.
    pub joint: String,
    /// `max |τ| / τ_max`.
    pub ratio: f64,
    /// The torque at that instant (N m).
    pub torque: f64,
    /// Effort limit (N m).
    pub limit: f64,
    /// Time (s).
    pub t: f64,
}

/// A pattern-generator error as a step-over constraint (with its time).
fn map_walk(e: crate::WalkError, dt: f64) -> StepOverError {
    match e {
        crate::WalkError::Realisation { tick, source, .. } => map_model(source, tick as f64 * dt),
        other => StepOverError::Walk(other),
    }
}

impl StepOverMotion {
    /// The motion as pattern-generator samples ([`WalkSample`]), e.g. to replay it on a
    /// simulator with a stabilizer. What a [`MotionSample`] does not carry is computed:
    /// the planned CoM's velocity and acceleration by central differences of
    /// [`MotionSample::com`] over one tick (one-sided, zero acceleration, at the ends), and
    /// the model's CoM at `q` ([`WalkSample::com_model`]) by [`center_of_mass`] on `model`
    /// (the model the motion was planned for).
    pub fn walk_samples(&self, model: &Model) -> Vec<WalkSample> {
        let mut data = Data::new(model);
        let n = self.samples.len();
        let mut out = Vec::with_capacity(n);
        for (k, s) in self.samples.iter().enumerate() {
            let (km, kp) = (k.saturating_sub(1), (k + 1).min(n.saturating_sub(1)));
            let (pm, pp) = (&self.samples[km], &self.samples[kp]);
            let span = pp.t - pm.t;
            let com_vel = if span > 0.0 {
                (pp.com - pm.com) / span
            } else {
                Vector3::zeros()
            };
            let com_acc = if km < k && kp > k {
                let h = 0.5 * span;
                (pp.com - 2.0 * s.com + pm.com) / (h * h)
            } else {
                Vector3::zeros()
            };
            out.push(WalkSample {
                index: s.index,
                t: s.t,
                q: s.q.clone(),
                com: s.com,
                com_vel,
                com_acc,
                com_model: center_of_mass(model, &mut data, &s.q),
                zmp_ref: s.zmp_ref,
                zmp_cart: s.zmp_cart,
                zmp_first: s.zmp_first,
                zmp: s.zmp,
                left: s.left,
                right: s.right,
                support: s.support,
                margin: s.margin,
            });
        }
        out
    }
}

/// The reference of a plan and its stage-1 CoM (independent of the waist height and of the
/// swing paths, which only enter the whole-body realisation).
#[derive(Clone, Debug)]
pub struct Reference {
    /// The timeline.
    pub timeline: Timeline,
    /// The reference at every tick `0 ..= N + N_L`.
    pub refs: Vec<RefSample>,
    /// Stage-1 cart-table states `(x, y)` at every tick `0 .. N`.
    pub stage1: Vec<(Vector3<f64>, Vector3<f64>)>,
    /// Stage-1 cart-table ZMP.
    pub zmp_cart: Vec<Vector2<f64>>,
    /// Per step: `(first tick, number of ticks)` of its swing (the part of single support
    /// where the swing sole moves; the timeline's smoothing edges excluded).
    pub swing_ticks: Vec<(usize, usize)>,
}

impl Reference {
    /// Number of ticks `N`.
    pub fn len(&self) -> usize {
        self.stage1.len()
    }

    /// Whether empty (never).
    pub fn is_empty(&self) -> bool {
        self.stage1.is_empty()
    }

    /// Time (s) of the start of step `i`'s swing.
    pub fn swing_start(&self, i: usize, dt: f64) -> f64 {
        self.swing_ticks[i].0 as f64 * dt
    }

    /// Time (s) of the end of step `i`'s swing (touch-down).
    pub fn swing_end(&self, i: usize, dt: f64) -> f64 {
        (self.swing_ticks[i].0 + self.swing_ticks[i].1) as f64 * dt
    }
}

/// Custom swing paths: `(step index, path)`.
pub type Swings = [(usize, CrossingSwing)];

/// What to verify at every realised tick.
#[derive(Clone, Copy, Debug)]
pub struct Checks<'a> {
    /// The real obstacle and the legs' geometry, with the required clearance (m).
    pub obstacle: Option<(&'a Obstacle, &'a LegCollision, f64)>,
    /// Smallest knee angle allowed (rad), `None` = no check.
    pub min_knee: Option<f64>,
}

/// The realisation pipeline (see the module doc).
#[derive(Clone, Debug)]
pub struct Realiser {
    model: Model,
    params: WalkParams,
    gains: PreviewGains,
    wb: WholeBody,
    offset0: Vector2<f64>,
    data: Data,
    q0: DVector<f64>,
    waist_z0: f64,
    /// Ground height (m).
    pub ground_z: f64,
    /// Nominal cart-table height (m).
    pub zc: f64,
    /// Initial horizontal CoM.
    pub c0: Vector2<f64>,
    /// Initial soles `(left, right)`.
    pub feet0: (FootPose, FootPose),
    knees: [usize; 2],
    /// Joint ranges `(hip, last joint of its subtree)` of the right and left legs.
    leg_joints: [(usize, usize); 2],
}

fn map_model(e: model::ModelError, t: f64) -> StepOverError {
    match e {
        model::ModelError::JointLimit {
            joint,
            value,
            lower,
            upper,
        } => StepOverError::JointLimit {
            joint,
            value,
            lower,
            upper,
            t,
        },
        model::ModelError::Unreachable {
            leg,
            reason,
            shortfall,
        } => StepOverError::LegReach {
            leg,
            reason,
            shortfall,
            t,
        },
        other => StepOverError::Model(other),
    }
}

/// The step-over's [`Shaping`] of the streaming [`WalkGenerator`]: the waist height
/// profile and the crossing swing paths (in place of the standard swing during the swing
/// ticks of their steps).
#[derive(Clone, Debug)]
pub struct StepOverShaping {
    /// The height profile (offsets from the nominal height).
    pub height: ComHeightProfile,
    /// The crossing swing paths `(step index, path)`.
    pub swings: Vec<(usize, CrossingSwing)>,
    /// Per step: `(first tick, number of ticks)` of its swing ([`Reference::swing_ticks`]).
    pub swing_ticks: Vec<(usize, usize)>,
    /// Per step: the swinging foot.
    pub feet: Vec<crate::Foot>,
}

impl StepOverShaping {
    /// The shaping of the plan whose reference is `r`.
    pub fn new(r: &Reference, height: &ComHeightProfile, swings: &Swings) -> Self {
        Self {
            height: height.clone(),
            swings: swings.to_vec(),
            swing_ticks: r.swing_ticks.clone(),
            feet: r.timeline.steps().iter().map(|s| s.foot).collect(),
        }
    }

    /// The soles at tick `k` of reference sample `s`: `(left, right, left placement,
    /// right placement)` with the crossing paths in place of the standard swing.
    pub fn feet_at(&self, k: usize, s: &RefSample) -> (FootPose, FootPose, Se3, Se3) {
        shaped_feet(&self.swing_ticks, &self.swings, |i| self.feet[i], k, s)
    }
}

/// The soles at tick `k` of reference sample `s` with the crossing paths `swings` in place
/// of the standard swing during their swing ticks: `(left, right, left placement, right
/// placement)` (`foot_of(i)`: the swinging foot of step `i`). Does not allocate.
fn shaped_feet(
    swing_ticks: &[(usize, usize)],
    swings: &Swings,
    foot_of: impl Fn(usize) -> crate::Foot,
    k: usize,
    s: &RefSample,
) -> (FootPose, FootPose, Se3, Se3) {
    let (mut left, mut right) = (s.left, s.right);
    let (mut ml, mut mr) = (sole_placement(&left), sole_placement(&right));
    for (i, path) in swings {
        let (k0, len) = swing_ticks[*i];
        if k >= k0 && k < k0 + len {
            let tau = (k - k0) as f64 / len as f64;
            let (x, y, z, yaw) = path.pose(tau);
            let f = FootPose { x, y, z, yaw };
            match foot_of(*i) {
                crate::Foot::Left => {
                    left = f;
                    ml = path.sole(tau);
                }
                crate::Foot::Right => {
                    right = f;
                    mr = path.sole(tau);
                }
            }
        }
    }
    (left, right, ml, mr)
}

impl Shaping for StepOverShaping {
    fn height_offset(&self, t: f64) -> (f64, f64, f64) {
        (
            self.height.offset(t),
            self.height.velocity(t),
            self.height.acceleration(t),
        )
    }

    fn soles(&self, k: usize, r: &RefSample) -> Option<(FootPose, FootPose, Se3, Se3)> {
        let active = self.swings.iter().any(|(i, _)| {
            let (k0, len) = self.swing_ticks[*i];
            k >= k0 && k < k0 + len
        });
        active.then(|| self.feet_at(k, r))
    }
}

impl Realiser {
    /// Set up for `model` standing at `q0` (both feet flat on the ground).
    pub fn new(
        model: &Model,
        params: &WalkParams,
        q0: &DVector<f64>,
    ) -> Result<Self, StepOverError> {
        params.validate()?;
        if q0.len() != model.nq || !model.has_free_flyer() {
            return Err(StepOverError::Model(model::ModelError::Dimension {
                what: "initial configuration of a free-flyer model",
                expected: model.nq,
                got: q0.len(),
            }));
        }
        let mut wb = WholeBody::new(model, q0, params)?;
        let (lf, rf) = wb.soles(model, q0);
        let ground_z = 0.5 * (lf.z + rf.z);
        let mut data = Data::new(model);
        let com0 = model::center_of_mass(model, &mut data, q0);
        let zc = params.com_height.unwrap_or(com0.z - ground_z);
        let gains = PreviewGains::compute(
            CartTable::new(params.dt, zc, params.gravity),
            params.q_weight,
            params.r_weight,
            params.preview_len(),
        )?;
        let knee = |n: &str| {
            model.joint_id(n).map(|j| model.idx_q[j]).ok_or_else(|| {
                StepOverError::Model(model::ModelError::UnknownName {
                    what: "joint",
                    name: n.to_string(),
                })
            })
        };
        let knees = [knee(KNEES[0])?, knee(KNEES[1])?];
        let leg = |hip: &str| {
            model
                .joint_id(hip)
                .map(|j| (j, model.subtree_last[j]))
                .ok_or_else(|| {
                    StepOverError::Model(model::ModelError::UnknownName {
                        what: "joint",
                        name: hip.to_string(),
                    })
                })
        };
        let leg_joints = [leg(RIGHT_LEG.0)?, leg(LEFT_LEG.0)?];
        Ok(Self {
            model: model.clone(),
            params: params.clone(),
            gains,
            waist_z0: wb.waist_z,
            offset0: wb.offset0,
            wb,
            data,
            q0: q0.clone(),
            ground_z,
            zc,
            c0: Vector2::new(com0.x, com0.y),
            feet0: (lf, rf),
            knees,
            leg_joints,
        })
    }

    /// The walk parameters.
    pub fn params(&self) -> &WalkParams {
        &self.params
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Waist height at the initial posture (world z, m).
    pub fn waist_z0(&self) -> f64 {
        self.waist_z0
    }

    /// Resolve `plan` into a timeline (geometric checks of [`crate::footsteps::check_geometry`]),
    /// sample its reference and run the first preview stage.
    pub fn reference(&self, plan: &PlanSpec) -> Result<Reference, StepOverError> {
        let p = &self.params;
        let mut timeline = Timeline::new(
            p,
            self.feet0.0.pose2(),
            self.feet0.1.pose2(),
            self.ground_z,
            self.c0,
            plan.first_swing,
        );
        timeline.append(&plan.steps, plan.frame, None, |_, _| Ok(()))?;
        let n = timeline.total();
        let nl = p.preview_len();
        let refs: Vec<RefSample> = (0..=n + nl).map(|k| timeline.sample(k)).collect();
        let mut ctrl = PreviewController::at_rest(&self.gains, self.c0);
        let mut stage1 = Vec::with_capacity(n);
        let mut zmp_cart = Vec::with_capacity(n);
        for k in 0..n {
            stage1.push((ctrl.x, ctrl.y));
            zmp_cart.push(ctrl.zmp(&self.gains));
            ctrl.step(&self.gains, refs[k].zmp, |j| refs[k + j].zmp);
        }
        let h = timeline.half_window();
        let swing_ticks = timeline
            .steps()
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let nds = p.ticks(s.double_support).max(if i == 0 { 1 } else { 0 });
                let nss = p.ticks(s.single_support);
                (timeline.step_start(i) + nds + h, nss - 2 * h)
            })
            .collect();
        Ok(Reference {
            timeline,
            refs,
            stage1,
            zmp_cart,
            swing_ticks,
        })
    }

    /// The soles and support at tick `k`, with the crossing paths `swings` in place of the
    /// standard swing: `(left, right, support, left sole placement, right sole placement)`
    /// (the planar [`FootPose`]s give the pivot of a pitched sole).
    pub fn feet(
        &self,
        r: &Reference,
        k: usize,
        swings: &Swings,
    ) -> (FootPose, FootPose, Support, Se3, Se3) {
        let s = &r.refs[k];
        let steps = r.timeline.steps();
        let (left, right, ml, mr) = shaped_feet(&r.swing_ticks, swings, |i| steps[i].foot, k, s);
        (left, right, s.support, ml, mr)
    }

    /// Realise the horizontal CoM `com` at tick `k` with the waist lowered by the height
    /// profile; checks the knees and the clearance. Returns the clearance and its geometry.
    #[allow(clippy::too_many_arguments)]
    fn realise_at(
        &mut self,
        r: &Reference,
        k: usize,
        com: &Vector2<f64>,
        height: &ComHeightProfile,
        swings: &Swings,
        checks: &Checks,
        offset: &mut Vector2<f64>,
        q: &mut DVector<f64>,
    ) -> Result<(f64, usize), StepOverError> {
        let t = k as f64 * self.params.dt;
        let (left, right, _, ml, mr) = self.feet(r, k, swings);
        // the generator's whole-body layer, with the waist lowered and the shaped soles
        self.wb.waist_z = self.waist_z0 + height.offset(t);
        let yaw = mean_yaw(left.yaw, right.yaw);
        let res = self
            .wb
            .realise_soles(&self.model, com, yaw, &ml, &mr, offset, q, k);
        self.wb.waist_z = self.waist_z0;
        res.map_err(|e| map_walk(e, self.params.dt))?;
        if let Some(min) = checks.min_knee {
            for (i, &iq) in self.knees.iter().enumerate() {
                if q[iq] < min {
                    return Err(StepOverError::KneeStretch {
                        joint: KNEES[i].to_string(),
                        angle: q[iq],
                        min,
                        t,
                    });
                }
            }
        }
        if let Some((obs, col, req)) = checks.obstacle {
            forward_kinematics(&self.model, &mut self.data, q);
            let c = col.min_distance(&self.data, obs, self.ground_z);
            if c.distance < req {
                return Err(StepOverError::Collision {
                    link: col.link_name(c.geometry).to_string(),
                    distance: c.distance,
                    required: req,
                    t,
                });
            }
            return Ok((c.distance, c.geometry));
        }
        Ok((f64::INFINITY, usize::MAX))
    }

    /// Stage-1 feasibility of the ticks `ticks` (in that order): leg IK (reach, joint
    /// limits), knee stretch and clearance. Stops at the first failure.
    pub fn check_ticks(
        &mut self,
        r: &Reference,
        ticks: &mut dyn Iterator<Item = usize>,
        height: &ComHeightProfile,
        swings: &Swings,
        checks: &Checks,
    ) -> Result<f64, StepOverError> {
        let mut q = self.q0.clone();
        let mut offset = self.offset0;
        let mut best = f64::INFINITY;
        for k in ticks {
            let (x, y) = r.stage1[k];
            let com = Vector2::new(x[0], y[0]);
            let (d, _) =
                self.realise_at(r, k, &com, height, swings, checks, &mut offset, &mut q)?;
            best = best.min(d);
        }
        Ok(best)
    }

    /// The swing legs' torque peak of the motion `qs` (see [`SwingTorque`]).
    fn swing_torque(&mut self, r: &Reference, qs: &[DVector<f64>]) -> SwingTorque {
        let m = &self.model;
        let n = qs.len();
        let nv = m.nv;
        let dt = self.params.dt;
        let (mut d0, mut d1) = (DVector::zeros(nv), DVector::zeros(nv));
        let (mut v, mut a) = (DVector::zeros(nv), DVector::zeros(nv));
        let mut best = SwingTorque {
            ratio: 0.0,
            joint: String::new(),
            torque: 0.0,
            limit: 0.0,
            t: 0.0,
            per_joint: Vec::new(),
        };
        let (l0, l1) = (self.leg_joints[0], self.leg_joints[1]);
        let mut peaks: Vec<JointTorquePeak> = (l0.0..=l0.1)
            .chain(l1.0..=l1.1)
            .map(|j| JointTorquePeak {
                joint: m.names[j].clone(),
                ratio: 0.0,
                torque: 0.0,
                limit: m.effort_limit[m.idx_v[j]],
                t: 0.0,
            })
            .collect();
        peaks.sort_by_key(|p| m.names.iter().position(|n| *n == p.joint));
        for k in 1..n.saturating_sub(1) {
            let legs = match r.refs[k].support {
                Support::Double => continue,
                Support::Left => self.leg_joints[0],
                Support::Right => self.leg_joints[1],
            };
            m.difference(&qs[k - 1], &qs[k], &mut d0);
            m.difference(&qs[k], &qs[k + 1], &mut d1);
            for j in 0..nv {
                v[j] = (d0[j] + d1[j]) / (2.0 * dt);
                a[j] = (d1[j] - d0[j]) / (dt * dt);
            }
            let tau = model::rnea(m, &mut self.data, &qs[k], &v, &a);
            for j in legs.0..=legs.1 {
                let iv = m.idx_v[j];
                let lim = m.effort_limit[iv];
                if lim <= 0.0 {
                    continue;
                }
                let ratio = tau[iv].abs() / lim;
                if let Some(p) = peaks.iter_mut().find(|p| p.joint == m.names[j])
                    && ratio > p.ratio
                {
                    p.ratio = ratio;
                    p.torque = tau[iv];
                    p.t = k as f64 * dt;
                }
                if ratio > best.ratio {
                    best.ratio = ratio;
                    best.joint.clone_from(&m.names[j]);
                    best.torque = tau[iv];
                    best.limit = lim;
                    best.t = k as f64 * dt;
                }
            }
        }
        best.per_joint = peaks;
        best
    }

    fn mb_zmps(&mut self, qs: &[DVector<f64>]) -> Result<Vec<Vector2<f64>>, StepOverError> {
        let n = qs.len();
        let nv = self.model.nv;
        let dt = self.params.dt;
        let (mut d0, mut d1) = (DVector::zeros(nv), DVector::zeros(nv));
        let (mut v, mut a) = (DVector::zeros(nv), DVector::zeros(nv));
        let mut out = vec![Vector2::zeros(); n];
        for k in 0..n {
            let (km, kp) = (k.saturating_sub(1), (k + 1).min(n - 1));
            self.model.difference(&qs[km], &qs[k], &mut d0);
            self.model.difference(&qs[k], &qs[kp], &mut d1);
            for j in 0..nv {
                v[j] = (d0[j] + d1[j]) / (2.0 * dt);
                a[j] = if km < k && kp > k {
                    (d1[j] - d0[j]) / (dt * dt)
                } else {
                    0.0
                };
            }
            out[k] = multibody_zmp(&self.model, &mut self.data, &qs[k], &v, &a, self.ground_z)
                .ok_or(StepOverError::Walk(crate::WalkError::ZmpUndefined(k)))?;
        }
        Ok(out)
    }

    /// The whole two-stage motion (one stage if `two_stage` is false: the final motion is
    /// then the stage-1 motion). Checks run on the final motion.
    pub fn run(
        &mut self,
        r: &Reference,
        height: &ComHeightProfile,
        swings: &Swings,
        two_stage: bool,
        checks: &Checks,
        collision: Option<&LegCollision>,
    ) -> Result<StepOverMotion, StepOverError> {
        let n = r.len();
        let none = Checks {
            obstacle: None,
            min_knee: None,
        };
        // stage 1
        let mut qs1 = Vec::with_capacity(n);
        let mut q = self.q0.clone();
        let mut offset = self.offset0;
        for k in 0..n {
            let (x, y) = r.stage1[k];
            let com = Vector2::new(x[0], y[0]);
            let c1 = if two_stage { &none } else { checks };
            self.realise_at(r, k, &com, height, swings, c1, &mut offset, &mut q)?;
            qs1.push(q.clone());
        }
        let zmp1 = self.mb_zmps(&qs1)?;
        // stage 2
        let mut corr = vec![Vector2::zeros(); n];
        let qs2 = if two_stage {
            let err: Vec<Vector2<f64>> = (0..n).map(|k| r.refs[k].zmp - zmp1[k]).collect();
            let mut ctrl = PreviewController::at_rest(&self.gains, Vector2::zeros());
            let mut qs2 = Vec::with_capacity(n);
            let mut offset = self.offset0;
            for k in 0..n {
                corr[k] = ctrl.com();
                ctrl.step(&self.gains, err[k], |j| err[(k + j).min(n - 1)]);
            }
            for (k, c) in corr.iter().enumerate() {
                let (x, y) = r.stage1[k];
                let com = Vector2::new(x[0], y[0]) + c;
                self.realise_at(r, k, &com, height, swings, checks, &mut offset, &mut q)?;
                qs2.push(q.clone());
            }
            qs2
        } else {
            qs1.clone()
        };
        let zmp2 = if two_stage {
            self.mb_zmps(&qs2)?
        } else {
            zmp1.clone()
        };
        let swing_torque = self.swing_torque(r, &qs2);
        let links: Vec<String> = collision
            .map(|c| (0..c.len()).map(|i| c.link_name(i).to_string()).collect())
            .unwrap_or_default();
        let mut samples = Vec::with_capacity(n);
        for k in 0..n {
            let t = k as f64 * self.params.dt;
            let (left, right, support, _, _) = self.feet(r, k, swings);
            let (l, rr) = (
                sole_rect(&left.pose2(), &self.params),
                sole_rect(&right.pose2(), &self.params),
            );
            let poly = match support {
                Support::Double => ConvexPolygon::hull_of(&l, &rr),
                Support::Left => ConvexPolygon::from_rect(&l),
                Support::Right => ConvexPolygon::from_rect(&rr),
            };
            let (mut clearance, mut link) = (f64::INFINITY, None);
            if let (Some((obs, col, _)), Some(_)) = (checks.obstacle, collision) {
                forward_kinematics(&self.model, &mut self.data, &qs2[k]);
                let c = col.min_distance(&self.data, obs, self.ground_z);
                clearance = c.distance;
                link = Some(c.geometry);
            }
            let (x, y) = r.stage1[k];
            samples.push(MotionSample {
                index: k,
                t,
                q: qs2[k].clone(),
                com: Vector3::new(
                    x[0] + corr[k].x,
                    y[0] + corr[k].y,
                    self.ground_z + self.zc + height.offset(t),
                ),
                zmp_ref: r.refs[k].zmp,
                zmp_cart: r.zmp_cart[k],
                zmp_first: zmp1[k],
                zmp: zmp2[k],
                left,
                right,
                support,
                margin: poly.margin(&zmp2[k]),
                clearance,
                clearance_geometry: link,
            });
        }
        Ok(StepOverMotion {
            samples,
            footsteps: r.timeline.steps().to_vec(),
            com_height: self.zc,
            ground_z: self.ground_z,
            links,
            swing_torque,
        })
    }

    /// The final motion of `plan` (whose reference is `r`) from the streaming
    /// [`WalkGenerator`] with the [`StepOverShaping`] of `height` and `swings` (both
    /// preview stages unless the walk parameters say one), checked at every tick: leg IK
    /// (reach, joint limits), knee stretch and clearance, as [`Realiser::run`] does.
    pub fn run_streaming(
        &mut self,
        plan: &PlanSpec,
        r: &Reference,
        height: &ComHeightProfile,
        swings: &Swings,
        checks: &Checks,
        collision: Option<&LegCollision>,
    ) -> Result<StepOverMotion, StepOverError> {
        let dt = self.params.dt;
        let shaping = std::sync::Arc::new(StepOverShaping::new(r, height, swings));
        let mut g = WalkGenerator::with_shaping(&self.model, &self.params, plan, &self.q0, shaping)
            .map_err(|e| map_walk(e, dt))?;
        let mut samples = Vec::with_capacity(g.total_ticks());
        let mut qs = Vec::with_capacity(g.total_ticks());
        loop {
            let s = match g.tick() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => return Err(map_walk(e, dt)),
            };
            let t = s.t;
            if let Some(min) = checks.min_knee {
                for (i, &iq) in self.knees.iter().enumerate() {
                    if s.q[iq] < min {
                        return Err(StepOverError::KneeStretch {
                            joint: KNEES[i].to_string(),
                            angle: s.q[iq],
                            min,
                            t,
                        });
                    }
                }
            }
            let (mut clearance, mut link) = (f64::INFINITY, None);
            if let Some((obs, col, req)) = checks.obstacle {
                forward_kinematics(&self.model, &mut self.data, &s.q);
                let c = col.min_distance(&self.data, obs, self.ground_z);
                if c.distance < req {
                    return Err(StepOverError::Collision {
                        link: col.link_name(c.geometry).to_string(),
                        distance: c.distance,
                        required: req,
                        t,
                    });
                }
                clearance = c.distance;
                link = Some(c.geometry);
            }
            qs.push(s.q.clone());
            samples.push(MotionSample {
                index: s.index,
                t,
                q: s.q.clone(),
                com: s.com,
                zmp_ref: s.zmp_ref,
                zmp_cart: s.zmp_cart,
                zmp_first: s.zmp_first,
                zmp: s.zmp,
                left: s.left,
                right: s.right,
                support: s.support,
                margin: s.margin,
                clearance,
                clearance_geometry: link,
            });
        }
        let swing_torque = self.swing_torque(r, &qs);
        let links: Vec<String> = collision
            .map(|c| (0..c.len()).map(|i| c.link_name(i).to_string()).collect())
            .unwrap_or_default();
        Ok(StepOverMotion {
            samples,
            footsteps: g.footsteps().to_vec(),
            com_height: self.zc,
            ground_z: self.ground_z,
            links,
            swing_torque,
        })
    }

    /// Sole poses of the initial posture as planar poses `(left, right)`.
    pub fn initial_feet(&self) -> (Pose2, Pose2) {
        (self.feet0.0.pose2(), self.feet0.1.pose2())
    }
}
