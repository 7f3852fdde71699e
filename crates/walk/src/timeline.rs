//! The reference timeline: for every tick `n` the ZMP reference, the two sole poses and the
//! support phase, generated on demand from the footstep queue (no per-tick allocation).
//!
//! Phases, in ticks of `T`:
//! ```text
//! [0, n_stand)                  stand, ZMP at the stance point between the feet
//! step i: [s_i, s_i + ds_i)     double support, ZMP linear from the previous support sole
//!                               (or the stance point) to the support sole of step i
//!         [.., s_i+ds_i+ss_i)   single support, ZMP at the support sole, swing foot moving
//! [e, e + n_last)               double support, ZMP linear from the last support sole to the
//!                               final stance point
//! [e + n_last, total)           stand
//! ```
//! The ZMP reference on a sole is its centre plus
//! ([`WalkParams::zmp_offset_x`], inward [`WalkParams::zmp_offset_inward`]) in the sole frame.
//! The stance point is the initial CoM projection expressed in the frame midway between the
//! initial soles (so the walk starts exactly at the initial posture), carried to the same
//! place between the final soles. The raw reference is smoothed by a centred moving average
//! over [`WalkParams::zmp_smoothing`] (odd number of samples `2h + 1`). Because the
//! smoothed reference is still in transit `h` ticks into each single support, the swing
//! foot stays flat on the ground for the first and the last `h` ticks of single support
//! (they count as double support, [`Support::Double`]) and swings over the remaining
//! `ss - 2h` ticks: the ZMP reference moves only while both feet are on the ground.

use nalgebra::Vector2;

use crate::error::WalkError;
use crate::footsteps::{
    Foot, Footstep, PlanFrame, Pose2, StepSpec, check_geometry, resolve_step, wrap_angle,
};
use crate::params::WalkParams;
use crate::swing::swing_pose;

/// Which feet carry the robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Support {
    /// Both feet on the ground.
    Double,
    /// Left foot only (right foot swinging).
    Left,
    /// Right foot only.
    Right,
}

impl Support {
    /// `double`, `left` or `right`.
    pub fn name(self) -> &'static str {
        match self {
            Support::Double => "double",
            Support::Left => "left",
            Support::Right => "right",
        }
    }
}

/// World pose of a sole: position of its centre (m) and yaw (rad).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct FootPose {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// z (m).
    pub z: f64,
    /// Yaw (rad).
    pub yaw: f64,
}

impl FootPose {
    /// Planar part.
    pub fn pose2(&self) -> Pose2 {
        Pose2::new(self.x, self.y, self.yaw)
    }
    fn on_ground(p: &Pose2, z: f64) -> Self {
        Self {
            x: p.x,
            y: p.y,
            z,
            yaw: p.theta,
        }
    }
}

/// The reference at one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefSample {
    /// ZMP reference (smoothed), world (m).
    pub zmp: Vector2<f64>,
    /// Left sole.
    pub left: FootPose,
    /// Right sole.
    pub right: FootPose,
    /// Support phase.
    pub support: Support,
}

/// The footstep queue and its phase table.
#[derive(Clone, Debug)]
pub struct Timeline {
    params: WalkParams,
    ground_z: f64,
    left0: Pose2,
    right0: Pose2,
    stance: Pose2,
    centre0: Vector2<f64>,
    centre_end: Vector2<f64>,
    steps: Vec<Footstep>,
    starts: Vec<usize>,
    nds: Vec<usize>,
    nss: Vec<usize>,
    n_stand: usize,
    n_last: usize,
    n_final: usize,
    half_window: usize,
    end_tick: usize,
    feet_now: [Pose2; 2],
    next_foot: Foot,
    first_swing: Foot,
}

fn mid(a: &Pose2, b: &Pose2) -> Pose2 {
    Pose2::new(
        0.5 * (a.x + b.x),
        0.5 * (a.y + b.y),
        wrap_angle(a.theta + 0.5 * wrap_angle(b.theta - a.theta)),
    )
}

impl Timeline {
    /// An empty timeline (standing) with the initial soles, the initial CoM projection
    /// `com0` and the ground height. `first_swing` is the foot that moves first.
    pub fn new(
        params: &WalkParams,
        left0: Pose2,
        right0: Pose2,
        ground_z: f64,
        com0: Vector2<f64>,
        first_swing: Foot,
    ) -> Self {
        let m = mid(&left0, &right0);
        let stance = m.relative(&Pose2::new(com0.x, com0.y, m.theta));
        let n_stand = params.ticks(params.initial_stand);
        let cap = params.step_capacity;
        let mut t = Self {
            params: params.clone(),
            ground_z,
            left0,
            right0,
            stance,
            centre0: com0,
            centre_end: com0,
            steps: Vec::with_capacity(cap),
            starts: Vec::with_capacity(cap),
            nds: Vec::with_capacity(cap),
            nss: Vec::with_capacity(cap),
            n_stand,
            n_last: params.ticks(params.last_shift).max(1),
            n_final: params.ticks(params.final_stand),
            half_window: params.ticks(params.zmp_smoothing) / 2,
            end_tick: n_stand,
            feet_now: [left0, right0],
            next_foot: first_swing,
            first_swing,
        };
        t.update_end();
        t
    }

    fn update_end(&mut self) {
        self.end_tick = match self.steps.len() {
            0 => self.n_stand,
            n => self.starts[n - 1] + self.nds[n - 1] + self.nss[n - 1],
        };
        let m = mid(&self.feet_now[0], &self.feet_now[1]);
        let (x, y) = m.point(self.stance.x, self.stance.y);
        self.centre_end = Vector2::new(x, y);
    }

    /// Append steps (resolved against the last soles), after checking each one's geometry
    /// and running `check` on it (the kinematic check of the caller). `horizon` is the
    /// largest tick already read from the timeline; the new steps must start after it.
    pub fn append<F: FnMut(usize, &Footstep) -> Result<(), WalkError>>(
        &mut self,
        specs: &[StepSpec],
        frame: PlanFrame,
        horizon: Option<usize>,
        mut check: F,
    ) -> Result<(), WalkError> {
        if let Some(h) = horizon
            && h >= self.end_tick
        {
            return Err(WalkError::TooLate(format!(
                "the preview window (tick {h}) has passed the end of the plan (tick {})",
                self.end_tick
            )));
        }
        if self.steps.len() + specs.len() > self.steps.capacity() {
            return Err(WalkError::Capacity {
                capacity: self.steps.capacity(),
                requested: self.steps.len() + specs.len(),
            });
        }
        // Validate everything before changing anything.
        let mut feet = self.feet_now;
        let mut foot = self.next_foot;
        let base = self.steps.len();
        for (k, s) in specs.iter().enumerate() {
            let i = base + k;
            let st = resolve_step(s, frame, i, foot, &mut feet, &self.params)?;
            check_geometry(i, &st, &self.params)?;
            check(i, &st)?;
            foot = foot.other();
        }
        let mut feet = self.feet_now;
        let mut foot = self.next_foot;
        for (k, s) in specs.iter().enumerate() {
            let i = base + k;
            let st = resolve_step(s, frame, i, foot, &mut feet, &self.params)?;
            let start = self.end_tick_for_append();
            self.starts.push(start);
            self.nds.push(
                self.params
                    .ticks(st.double_support)
                    .max(if i == 0 { 1 } else { 0 }),
            );
            self.nss.push(self.params.ticks(st.single_support));
            self.steps.push(st);
            self.update_end_partial();
            foot = foot.other();
        }
        self.feet_now = feet;
        self.next_foot = foot;
        self.update_end();
        Ok(())
    }

    fn end_tick_for_append(&self) -> usize {
        match self.steps.len() {
            0 => self.n_stand,
            n => self.starts[n - 1] + self.nds[n - 1] + self.nss[n - 1],
        }
    }

    fn update_end_partial(&mut self) {
        let n = self.steps.len();
        self.end_tick = self.starts[n - 1] + self.nds[n - 1] + self.nss[n - 1];
    }

    /// Stop: drop every step whose double support starts after `horizon` (the largest
    /// tick already read). The walk then ends with the ZMP moving between the feet in
    /// double support. Returns the number of steps dropped.
    pub fn stop(&mut self, horizon: usize) -> usize {
        let keep = self.starts.iter().take_while(|s| **s <= horizon).count();
        let dropped = self.steps.len() - keep;
        if dropped == 0 {
            return 0;
        }
        self.steps.truncate(keep);
        self.starts.truncate(keep);
        self.nds.truncate(keep);
        self.nss.truncate(keep);
        let mut feet = [self.left0, self.right0];
        for s in &self.steps {
            feet[if s.foot == Foot::Left { 0 } else { 1 }] = s.pose;
        }
        self.next_foot = self
            .steps
            .last()
            .map(|s| s.foot.other())
            .unwrap_or(self.first_swing);
        self.feet_now = feet;
        self.update_end();
        dropped
    }

    /// The resolved steps.
    pub fn steps(&self) -> &[Footstep] {
        &self.steps
    }

    /// Tick at which step `i`'s double support starts.
    pub fn step_start(&self, i: usize) -> usize {
        self.starts[i]
    }

    /// Tick at which the last shift (ZMP back between the feet) starts.
    pub fn end_tick(&self) -> usize {
        self.end_tick
    }

    /// Total length in ticks (end of the final stand).
    pub fn total(&self) -> usize {
        self.end_tick + self.n_last + self.n_final
    }

    /// The soles after the last planned step, `[left, right]`.
    pub fn final_feet(&self) -> [Pose2; 2] {
        self.feet_now
    }

    /// Half-width `h` of the smoothing window (samples).
    pub fn half_window(&self) -> usize {
        self.half_window
    }

    fn support_zmp(&self, i: usize) -> Vector2<f64> {
        let s = &self.steps[i];
        let sup = s.foot.other();
        let (x, y) = s.support.point(
            self.params.zmp_offset_x,
            -sup.side() * self.params.zmp_offset_inward,
        );
        Vector2::new(x, y)
    }

    /// Index of the step whose phases contain tick `n`, if any.
    fn step_at(&self, n: usize) -> Option<usize> {
        let k = self.starts.partition_point(|s| *s <= n);
        if k == 0 {
            return None;
        }
        let i = k - 1;
        if n < self.starts[i] + self.nds[i] + self.nss[i] {
            Some(i)
        } else {
            None
        }
    }

    /// The raw (unsmoothed) ZMP reference at tick `n` (ticks past the end hold the last
    /// value).
    pub fn raw_zmp(&self, n: usize) -> Vector2<f64> {
        if n < self.n_stand || self.steps.is_empty() && n < self.end_tick {
            return self.centre0;
        }
        if let Some(i) = self.step_at(n) {
            let k = n - self.starts[i];
            let target = self.support_zmp(i);
            if k < self.nds[i] {
                let prev = if i == 0 {
                    self.centre0
                } else {
                    self.support_zmp(i - 1)
                };
                let a = k as f64 / self.nds[i] as f64;
                return prev + (target - prev) * a;
            }
            return target;
        }
        // final phase
        let prev = match self.steps.len() {
            0 => self.centre0,
            n => self.support_zmp(n - 1),
        };
        let k = n.saturating_sub(self.end_tick);
        let a = (k as f64 / self.n_last as f64).min(1.0);
        prev + (self.centre_end - prev) * a
    }

    /// The smoothed ZMP reference at tick `n`: the mean of the raw reference over
    /// `n - h ..= n + h` (ticks before 0 hold the first value).
    pub fn zmp(&self, n: usize) -> Vector2<f64> {
        let h = self.half_window;
        if h == 0 {
            return self.raw_zmp(n);
        }
        let mut s = Vector2::zeros();
        for k in 0..=2 * h {
            let m = (n + k).saturating_sub(h);
            s += self.raw_zmp(m);
        }
        s / (2 * h + 1) as f64
    }

    /// The full reference at tick `n`.
    pub fn sample(&self, n: usize) -> RefSample {
        let zmp = self.zmp(n);
        let gz = self.ground_z;
        let mut feet = [
            FootPose::on_ground(&self.left0, gz),
            FootPose::on_ground(&self.right0, gz),
        ];
        let mut support = Support::Double;
        let idx = |f: Foot| if f == Foot::Left { 0 } else { 1 };
        let k = self.starts.partition_point(|s| *s <= n);
        if k == 0 {
            // before the first step: initial soles
        } else if let Some(i) = self.step_at(n) {
            let s = &self.steps[i];
            feet[idx(s.foot.other())] = FootPose::on_ground(&s.support, gz);
            let kk = n - self.starts[i];
            if kk < self.nds[i] + self.half_window {
                feet[idx(s.foot)] = FootPose::on_ground(&s.from, gz);
            } else if kk >= self.nds[i] + self.nss[i] - self.half_window {
                feet[idx(s.foot)] = FootPose::on_ground(&s.pose, gz);
            } else {
                let h = self.half_window;
                let tau = (kk - self.nds[i] - h) as f64 / (self.nss[i] - 2 * h) as f64;
                let (x, y, z, yaw) = swing_pose(
                    &s.from,
                    &s.pose,
                    s.step_height,
                    gz,
                    self.params.swing_horizontal_start,
                    self.params.swing_horizontal_end,
                    tau,
                );
                feet[idx(s.foot)] = FootPose { x, y, z, yaw };
                support = if s.foot == Foot::Left {
                    Support::Right
                } else {
                    Support::Left
                };
            }
        } else {
            feet = [
                FootPose::on_ground(&self.feet_now[0], gz),
                FootPose::on_ground(&self.feet_now[1], gz),
            ];
        }
        RefSample {
            zmp,
            left: feet[0],
            right: feet[1],
            support,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::footsteps::PlanSpec;

    fn timeline(plan: &PlanSpec) -> Timeline {
        let p = WalkParams::default();
        let mut t = Timeline::new(
            &p,
            Pose2::new(0.0, 0.095, 0.0),
            Pose2::new(0.0, -0.095, 0.0),
            0.0,
            Vector2::new(0.01, 0.0),
            plan.first_swing,
        );
        t.append(&plan.steps, plan.frame, None, |_, _| Ok(()))
            .unwrap();
        t
    }

    #[test]
    fn zmp_starts_and_ends_between_feet_and_sits_on_support() {
        let plan = PlanSpec::straight(4, 0.2, 0.19);
        let t = timeline(&plan);
        assert!((t.zmp(0) - Vector2::new(0.01, 0.0)).norm() < 1e-15);
        let end = t.zmp(t.total() - 1);
        let f = t.final_feet();
        assert!((end.y - 0.5 * (f[0].y + f[1].y)).abs() < 1e-12);
        assert!((end.x - (0.5 * (f[0].x + f[1].x) + 0.01)).abs() < 1e-12);
        // mid single support of step 1 (left foot swinging): ZMP on the right sole
        let i = 1;
        let n = t.step_start(i) + t.nds[i] + t.nss[i] / 2;
        let s = t.sample(n);
        assert_eq!(s.support, Support::Right);
        assert!((s.zmp.x - s.right.x).abs() < 1e-12 && (s.zmp.y - s.right.y).abs() < 1e-12);
        assert!(s.left.z > 0.0 && s.right.z == 0.0);
    }

    proptest::proptest! {
        /// For random feasible plans the ZMP reference stays inside the support polygon of
        /// the planned feet (hull in double support) with at least 4 cm of margin.
        #[test]
        fn zmp_reference_inside_support_polygon(
            steps in proptest::collection::vec((-0.2f64..0.3, 0.17f64..0.3, -0.3f64..0.3), 1..6)
        ) {
            let p = WalkParams::default();
            let mut foot = Foot::Right;
            let mut specs = Vec::new();
            for (dx, dy, dt) in steps {
                specs.push(StepSpec::new(dx, foot.side() * dy, dt));
                foot = foot.other();
            }
            let plan = PlanSpec { frame: PlanFrame::Relative, first_swing: Foot::Right, steps: specs };
            let mut t = Timeline::new(
                &p,
                Pose2::new(0.0, 0.105, 0.0),
                Pose2::new(0.0, -0.105, 0.0),
                0.0,
                Vector2::new(0.0, 0.0),
                Foot::Right,
            );
            if t.append(&plan.steps, plan.frame, None, |_, _| Ok(())).is_err() {
                return Ok(()); // geometrically infeasible draw (e.g. overlapping turn)
            }
            for n in 0..t.total() {
                let s = t.sample(n);
                let l = crate::footsteps::sole_rect(&s.left.pose2(), &p);
                let r = crate::footsteps::sole_rect(&s.right.pose2(), &p);
                let poly = match s.support {
                    Support::Double => crate::polygon::ConvexPolygon::hull_of(&l, &r),
                    Support::Left => crate::polygon::ConvexPolygon::from_rect(&l),
                    Support::Right => crate::polygon::ConvexPolygon::from_rect(&r),
                };
                let m = poly.margin(&s.zmp);
                proptest::prop_assert!(m >= 0.04, "tick {} margin {} support {:?}", n, m, s.support);
            }
        }
    }

    #[test]
    fn smoothing_is_a_centred_mean() {
        let plan = PlanSpec::straight(3, 0.2, 0.19);
        let t = timeline(&plan);
        let h = t.half_window();
        assert_eq!(h, 5);
        let n = t.step_start(1) + 2;
        let mut m = Vector2::zeros();
        for k in n - h..=n + h {
            m += t.raw_zmp(k);
        }
        assert!((t.zmp(n) - m / 11.0).norm() < 1e-15);
    }

    #[test]
    fn stop_drops_unseen_steps() {
        let plan = PlanSpec::straight(6, 0.2, 0.19);
        let mut t = timeline(&plan);
        let h = t.step_start(2) + 10;
        let dropped = t.stop(h);
        assert_eq!(dropped, 3);
        assert_eq!(t.steps().len(), 3);
        assert!(
            t.append(
                &[StepSpec::new(0.2, 0.19, 0.0)],
                PlanFrame::Relative,
                Some(t.end_tick()),
                |_, _| Ok(())
            )
            .is_err()
        );
    }
}
