//! The compliant contact model and the point/sphere-versus-shape queries.
//!
//! # Geometry
//! Every moving body carries *contact features*: spheres given by a centre in the body
//! frame and a radius (a box corner is a sphere of radius 0, a ball one sphere, a capsule
//! two). Each feature is tested against *target shapes* (the ground plane, static boxes,
//! spheres and cylinders, and the shapes of the free objects) with closed-form signed
//! distances: plane, sphere, box (closest point / deepest face), cylinder, capsule. This
//! covers ball-plane, box-plane, sphere-box and box-box (corners of each box against the
//! other; edge-edge crossings without a corner inside are missed, which is acceptable for
//! resting and sliding boxes and is the usual simplification of point-contact simulators).
//!
//! # Pairs and two-way forces
//! Every pair applies `f` to the feature's body and `-f` to the target's body at the same
//! world point (the feature's deepest point), with the same law, the pair's friction and
//! restitution (geometric means of the two surfaces') and the velocity of the feature's
//! point relative to the target's material point there. The pairs are:
//! - robot contact points (corners, rims, surface samples of `contact_links`) against the
//!   ground, static shapes and free objects (`-f` on the object);
//! - free objects' features against the ground, static shapes, the other objects, and the
//!   robot's *link shapes* (every collision box, cylinder, sphere, capsule of the robot,
//!   moving with its body; `-f` on the link's body as an external wrench, so the F/T
//!   sensors feel it). A free ball is tested only this way (sphere against box/cylinder,
//!   exact), not through the robot's points, so a ball on a hand is not counted twice;
//!   a box object is tested both ways (its corners in the links, the links' corners in
//!   it), as box-box between objects, and so is a capsule (a bar: the robot's points on
//!   its whole length, its end spheres on the links; an end cap touching a link's corner
//!   may then be counted by both queries, the same approximation as box-box);
//! - with `robot.self_collision` (off by default), the sample points of each
//!   `self_collision_links` shape (corners plus a face grid, rims plus rings and caps)
//!   against the shapes of the links on other kinematic branches (left leg against right
//!   leg), `f` on one body and `-f` on the other.
//!
//! The anchor of the friction spring is kept in the target's frame, so a contact on a
//! moving link or object sticks to the material point, not to the world.
//!
//! # Normal force: Hunt–Crossley
//! With the penetration `δ > 0` and its rate `δ̇` (positive when approaching),
//! `f_n = max(0, k δ^1.5 (1 + d δ̇))`. The exponent 1.5 is Hertz's for curved bodies; the
//! damping grows with the penetration, so the force is continuous at touch-down and at
//! separation (no sticky pull and no force jump, unlike a linear spring-damper), and the
//! dissipated energy reproduces a coefficient of restitution. The dissipation `d` (s/m)
//! is set at the onset of each contact from the restitution `e` and the impact speed
//! `v_in`: `d = χ(e) / v_in`, where `χ(e)` inverts the exact dimensionless impact of the
//! law ([`hunt_crossley_chi`]; the closed-form approximations of Hunt–Crossley, Lankarani–
//! Nikravesh or Flores et al. are off by several per cent at moderate `e`); `v_in` is
//! bounded below by `min_impact_speed` (resting contacts) and `d` above by
//! `max_dissipation`.
//!
//! # Tangential force: spring-damper anchored at the stick point, Coulomb cone
//! At the onset the contact point is recorded as an *anchor* (in the target's frame).
//! The tangential force is `f_t = -k_t Δ_t - c_t v_t` with `Δ_t` the tangential part of the
//! contact point's displacement from the anchor and `v_t` the tangential slip velocity.
//! When `|f_t| > μ f_n` the contact slides: the force is projected onto the cone,
//! `f_t = μ f_n f̂_t`, and the anchor is moved so that the spring alone gives that force.
//! Both `k_t = f_n / l` and `c_t = d_t f_n` are proportional to the normal force (an
//! elasto-plastic "bristle" model, Dupont et al. 2002): the stick displacement before
//! sliding, `μ l`, and the tangential natural frequency `sqrt(g / l)` of a resting body are
//! then independent of its mass. Static friction is exact (a body under a tangential load
//! below `μ f_n` settles at a fixed displacement `Δ_t = l f_t / f_n` and does not creep),
//! which a regularised viscous Coulomb law `f_t = -μ f_n v_t / max(|v_t|, ε)` cannot give.
//!
//! For the pairs with a free object the spring's displacement is the integrated slip of
//! the two material points (`Δ_t += v_t h`) rather than the geometric point's distance
//! from the anchor: a spinning ball's geometric contact point stays put, so only the
//! material slip makes the spring and the damper one conservative law plus a dissipation
//! (see [`ContactLaw::force_limited`], `tests/contact_energy.rs`).

use nalgebra::{Matrix3, Vector3};

use crate::scene::ContactSettings;

/// A contact feature: a sphere rigidly attached to a body (radius 0 = a point).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Feature {
    /// Centre in the body frame (m).
    pub center: Vector3<f64>,
    /// Radius (m).
    pub radius: f64,
}

/// A target shape, in its own frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// The half-space below the plane `z = 0` of the shape's frame.
    HalfSpace,
    /// A box of half extents `half`.
    Box {
        /// Half side lengths (m).
        half: Vector3<f64>,
    },
    /// A sphere.
    Sphere {
        /// Radius (m).
        radius: f64,
    },
    /// A cylinder along z, of half length `half_length`.
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Half length (m).
        half_length: f64,
    },
    /// A capsule along z: the segment `[-half_length, half_length]` thickened by `radius`.
    Capsule {
        /// Radius (m).
        radius: f64,
        /// Half length of the segment (m).
        half_length: f64,
    },
}

impl Shape {
    /// Radius of a sphere around the shape's origin that contains it (`inf` for the
    /// half-space).
    pub fn bounding_radius(&self) -> f64 {
        match self {
            Shape::HalfSpace => f64::INFINITY,
            Shape::Box { half } => half.norm(),
            Shape::Sphere { radius } => *radius,
            Shape::Cylinder {
                radius,
                half_length,
            } => (radius * radius + half_length * half_length).sqrt(),
            Shape::Capsule {
                radius,
                half_length,
            } => radius + half_length,
        }
    }

    /// Whether the shape is smooth (sphere, capsule): used to avoid testing the same pair
    /// of smooth shapes twice.
    pub fn is_smooth(&self) -> bool {
        matches!(self, Shape::Sphere { .. } | Shape::Capsule { .. })
    }

    /// Signed distance from the point `p` (in the shape's frame) to the shape's surface
    /// (negative inside) and the outward unit normal at the closest surface point.
    pub fn signed_distance(&self, p: &Vector3<f64>) -> (f64, Vector3<f64>) {
        match self {
            Shape::HalfSpace => (p.z, Vector3::z()),
            Shape::Sphere { radius } => sphere_sd(p, *radius),
            Shape::Capsule {
                radius,
                half_length,
            } => {
                let c = Vector3::new(0.0, 0.0, p.z.clamp(-half_length, *half_length));
                sphere_sd(&(p - c), *radius)
            }
            Shape::Box { half } => {
                let q = p.abs() - half;
                if q.x > 0.0 || q.y > 0.0 || q.z > 0.0 {
                    let clamped = Vector3::new(
                        p.x.clamp(-half.x, half.x),
                        p.y.clamp(-half.y, half.y),
                        p.z.clamp(-half.z, half.z),
                    );
                    let d = p - clamped;
                    let n = d.norm();
                    (n, d / n)
                } else {
                    // Inside: the nearest face.
                    let (mut axis, mut best) = (0, q.x);
                    if q.y > best {
                        axis = 1;
                        best = q.y;
                    }
                    if q.z > best {
                        axis = 2;
                        best = q.z;
                    }
                    let mut n = Vector3::zeros();
                    n[axis] = if p[axis] >= 0.0 { 1.0 } else { -1.0 };
                    (best, n)
                }
            }
            Shape::Cylinder {
                radius,
                half_length,
            } => {
                let rho = (p.x * p.x + p.y * p.y).sqrt();
                let dr = rho - radius;
                let dz = p.z.abs() - half_length;
                let radial = if rho > 1e-12 {
                    Vector3::new(p.x / rho, p.y / rho, 0.0)
                } else {
                    Vector3::x()
                };
                let axial = Vector3::new(0.0, 0.0, p.z.signum());
                if dr > 0.0 && dz > 0.0 {
                    let d = (dr * dr + dz * dz).sqrt();
                    (d, (radial * dr + axial * dz) / d)
                } else if dr > dz {
                    (dr, radial)
                } else {
                    (dz, axial)
                }
            }
        }
    }
}

fn sphere_sd(p: &Vector3<f64>, radius: f64) -> (f64, Vector3<f64>) {
    let n = p.norm();
    if n > 1e-12 {
        (n - radius, p / n)
    } else {
        (-radius, Vector3::z())
    }
}

/// A rigid placement (rotation matrix + translation) of a target shape in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation world <- shape.
    pub rot: Matrix3<f64>,
    /// Origin of the shape frame in the world (m).
    pub trans: Vector3<f64>,
}

impl Pose {
    /// The identity.
    pub fn identity() -> Self {
        Self {
            rot: Matrix3::identity(),
            trans: Vector3::zeros(),
        }
    }
    /// World point from shape-frame point.
    #[inline]
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot * p + self.trans
    }
    /// Shape-frame point from world point.
    #[inline]
    pub fn apply_inv(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot.tr_mul(&(p - self.trans))
    }
}

/// The geometric result of a feature-versus-shape query, in world coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Penetration {
    /// Penetration depth `δ > 0` (m).
    pub depth: f64,
    /// Unit normal, from the target towards the feature.
    pub normal: Vector3<f64>,
    /// The feature's deepest point (where forces are applied).
    pub point: Vector3<f64>,
}

/// Query a feature (centre `c` in the world, radius `r`) against a shape placed at `pose`.
#[inline]
pub fn penetration(shape: &Shape, pose: &Pose, c: &Vector3<f64>, r: f64) -> Option<Penetration> {
    let pl = pose.apply_inv(c);
    let (d, n_local) = shape.signed_distance(&pl);
    let depth = r - d;
    if depth <= 0.0 {
        return None;
    }
    let normal = pose.rot * n_local;
    Some(Penetration {
        depth,
        normal,
        point: c - normal * r,
    })
}

/// The parameters of the contact law (from [`ContactSettings`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactLaw {
    /// Hunt–Crossley stiffness (N / m^1.5).
    pub stiffness: f64,
    /// Lower bound of the impact speed (m/s).
    pub min_impact_speed: f64,
    /// Upper bound of the dissipation (s/m).
    pub max_dissipation: f64,
    /// Stick length `l` (m): `k_t = f_n / l`.
    pub stick_length: f64,
    /// Tangential damping per unit normal force (s/m).
    pub tangential_damping: f64,
}

impl From<&ContactSettings> for ContactLaw {
    fn from(s: &ContactSettings) -> Self {
        Self {
            stiffness: s.stiffness,
            min_impact_speed: s.min_impact_speed,
            max_dissipation: s.max_dissipation,
            stick_length: s.stick_length,
            tangential_damping: s.tangential_damping,
        }
    }
}

/// Bounds of the explicit contact terms for a light body.
///
/// The contact force is integrated explicitly (semi-implicit Euler), which is stable for a
/// damping `c` only while `c h / m < 2` and for a stiffness `k` while `k h^2 / m < 4`, with
/// `m` the pair's effective mass and `h` the step. The law's damping grows with the normal
/// force (`c_n = k δ^1.5 d`, `c_t = f_n d_t`) and so does its tangential stiffness
/// (`k_t = f_n / l`): a light ball squeezed hard (a 50 g ball pinched with 200 N in a
/// gripper: `c_n h / m` ~ 20) would have each step reverse and amplify its relative
/// velocity, creating energy (the ball was shot out at 128 m/s,
/// `tests/gripper_holds_ball.rs`). With a `PairLimit` the damping terms are bounded by
/// `m / (2 h)` and the tangential stiffness by `m / (2 h^2)` (a quarter and an eighth of
/// the stability limits, leaving room for a few simultaneous contacts on one body):
/// below those bounds the law is unchanged; above, the damping is what the step can
/// resolve (a contact's relative velocity is at most halved per step, never reversed) and
/// the stick spring is softer (a longer elastic stick before sliding). The normal
/// stiffness is not bounded (it sets the penetration); a light body under a large force
/// needs a step with `1.5 k δ^0.5 h^2 / m < 4`, e.g. 4 substeps of 1 ms for a 50 g ball
/// at 200 N.
///
/// The mass that matters is the body's *effective mass at the contact point*,
/// `1 / (1/m + rho^2 / I)` for a point at `rho` from the centre of mass off the line of
/// the force: `2 m / 7` for a tangential force on a sphere (it spins), `m / 4` at a box
/// corner; [`PairLimit::point_mass`] takes `m / 4` for every free object. (With the
/// body's whole mass the ball of the gripper test, pinched by two contacts, spun up and
/// rolled out of the grasp.)
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairLimit {
    /// Effective mass of the pair at the contact point (kg): `m1 m2 / (m1 + m2)` of the
    /// two bodies' point masses, or the lighter body's against a much heavier one.
    pub mass: f64,
    /// The integration step (s).
    pub step: f64,
}

impl PairLimit {
    /// The effective mass at a contact point of a free object of mass `m` (a lower bound
    /// for spheres, capsules and boxes): `m / 4`.
    pub fn point_mass(m: f64) -> f64 {
        0.25 * m
    }
}

/// The persistent state of one (feature, target) pair.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ContactState {
    /// Whether the pair was in contact at the last evaluation.
    pub active: bool,
    /// Whether it was sliding (on the friction cone) at the last evaluation.
    pub sliding: bool,
    /// Stick anchor in the target's frame (m); for a pair with a [`PairLimit`] (a free
    /// object involved) the stick displacement instead (see [`ContactLaw::force_limited`]).
    pub anchor: Vector3<f64>,
    /// Hunt–Crossley dissipation fixed at the onset (s/m).
    pub dissipation: f64,
    /// Last normal force (N).
    pub normal_force: f64,
    /// Torsional stick angle about the normal (rad) of a soft-finger pair
    /// ([`ContactLaw::spin_torque`]).
    pub twist: f64,
}

impl ContactLaw {
    /// The dissipation `d` (s/m) that gives restitution `e` at impact speed `v_in`:
    /// `d = χ(e) / v_in` with `χ` from [`hunt_crossley_chi`], bounded by the law's limits.
    pub fn dissipation(&self, e: f64, v_in: f64) -> f64 {
        let v = v_in.max(self.min_impact_speed);
        if e <= 0.0 {
            return self.max_dissipation;
        }
        (hunt_crossley_chi(e) / v).min(self.max_dissipation)
    }

    /// The contact force on the feature (world), updating the pair's state.
    ///
    /// `pen` is the geometric query, `v_rel` the velocity of the feature's contact point
    /// relative to the target's material point there (world), `target` the target's pose
    /// (the anchor is stored in its frame), `mu` and `e` the pair's friction and
    /// restitution.
    #[inline]
    pub fn force(
        &self,
        state: &mut ContactState,
        pen: &Penetration,
        v_rel: &Vector3<f64>,
        target: &Pose,
        mu: f64,
        e: f64,
    ) -> Vector3<f64> {
        self.force_limited(state, pen, v_rel, target, mu, e, None)
    }

    /// [`ContactLaw::force`] with the damping and the tangential stiffness bounded for a
    /// pair of effective mass `limit.mass` integrated explicitly with the step `limit.step`
    /// (see [`PairLimit`]); `None` is [`ContactLaw::force`].
    ///
    /// With a limit (a free object in the pair) the stick spring measures the *material*
    /// slip: its displacement is the integral of the tangential relative velocity of the
    /// two bodies' material points at the contact, `Δ_t += v_t h` (kept in the target's
    /// frame, projected on the tangent plane each step), instead of the geometric contact
    /// point's distance from an anchor. A ball's geometric contact point does not move
    /// when the ball spins in place, so with the anchor the spring ignored the spin that
    /// the damper (on the material velocity) saw: the two forces were not the gradient and
    /// the dissipation of one potential, and a pinched ball spun up to ~300 rad/s from
    /// nothing (`tests/gripper_holds_ball.rs`). With the material slip the spring's work is
    /// exactly `-f_t . v_t h`, rolling without slip leaves it untouched, and the contact
    /// creates no energy. Robot-ground and robot-static pairs (points of radius 0, whose
    /// geometric point is material) keep the anchor.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub fn force_limited(
        &self,
        state: &mut ContactState,
        pen: &Penetration,
        v_rel: &Vector3<f64>,
        target: &Pose,
        mu: f64,
        e: f64,
        limit: Option<PairLimit>,
    ) -> Vector3<f64> {
        let (c_max, k_max) = limit.map_or((f64::INFINITY, f64::INFINITY), |l| {
            (0.5 * l.mass / l.step, 0.5 * l.mass / (l.step * l.step))
        });
        let n = pen.normal;
        let vn = v_rel.dot(&n);
        let depth_rate = -vn;
        if !state.active {
            state.active = true;
            state.anchor = if limit.is_some() {
                Vector3::zeros()
            } else {
                target.apply_inv(&pen.point)
            };
            state.dissipation = self.dissipation(e, depth_rate);
        }
        let fe = self.stiffness * pen.depth * pen.depth.sqrt();
        let fnorm = if fe * state.dissipation <= c_max {
            (fe * (1.0 + state.dissipation * depth_rate)).max(0.0)
        } else {
            (fe + c_max * depth_rate).max(0.0)
        };
        state.normal_force = fnorm;
        // Tangential part.
        let vt = v_rel - n * vn;
        if let Some(l) = limit {
            return n * fnorm + self.material_slip_force(state, &n, &vt, target, fnorm, mu, l);
        }
        let anchor_w = target.apply(&state.anchor);
        let mut disp = pen.point - anchor_w;
        disp -= n * disp.dot(&n);
        let kt = (fnorm / self.stick_length).min(k_max);
        let ct = (fnorm * self.tangential_damping).min(c_max);
        let mut ft = -disp * kt - vt * ct;
        let limit = mu * fnorm;
        let mag = ft.norm();
        state.sliding = false;
        if mag > limit {
            state.sliding = true;
            ft *= if mag > 0.0 { limit / mag } else { 0.0 };
            // Move the anchor so that the spring alone gives the cone force.
            if kt > 0.0 {
                let new_anchor = pen.point + ft / kt;
                state.anchor = target.apply_inv(&new_anchor);
            } else {
                state.anchor = target.apply_inv(&pen.point);
            }
        }
        n * fnorm + ft
    }
}

impl ContactLaw {
    /// The tangential force of a limited pair from the integrated material slip (see
    /// [`ContactLaw::force_limited`]); `state.anchor` holds the slip in the target's frame.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn material_slip_force(
        &self,
        state: &mut ContactState,
        n: &Vector3<f64>,
        vt: &Vector3<f64>,
        target: &Pose,
        fnorm: f64,
        mu: f64,
        l: PairLimit,
    ) -> Vector3<f64> {
        let c_max = 0.5 * l.mass / l.step;
        let k_max = 0.5 * l.mass / (l.step * l.step);
        let mut disp = target.rot * state.anchor + vt * l.step;
        disp -= n * disp.dot(n);
        let kt = (fnorm / self.stick_length).min(k_max);
        let ct = (fnorm * self.tangential_damping).min(c_max);
        let mut ft = -disp * kt - vt * ct;
        let cone = mu * fnorm;
        let mag = ft.norm();
        state.sliding = false;
        if mag > cone {
            state.sliding = true;
            ft *= cone / mag;
            // The spring alone gives the cone force.
            disp = if kt > 0.0 { -ft / kt } else { Vector3::zeros() };
        }
        state.anchor = target.rot.tr_mul(&disp);
        ft
    }
}

impl ContactLaw {
    /// The torsional friction of a soft contact (a "soft finger"): the torque (N m, about
    /// the normal, on the feature's body; the target gets its opposite) that resists the
    /// two bodies' relative spin `spin` (rad/s) about the normal. A point contact has none,
    /// so a sphere pinched at two points not diametrically opposite (a tilted finger and a
    /// fixed jaw) rolls about the line through them without slipping at either, and its
    /// centre walks out of the grasp (`tests/gripper_holds_ball.rs`). The contact patch of a
    /// sphere of radius `radius` pressed `depth` into a flat has the Hertz radius
    /// `a = sqrt(radius depth)`; under the Hertz pressure the full-slip torque is
    /// `3 pi / 16 mu f_n a`. Below it a torsional bristle sticks (angle `twist`, stiffness
    /// making the stick angle `stick_length / a` at full slip, damping
    /// `tangential_damping f_n a^2`), both bounded like the tangential ones by the body's
    /// moment of inertia `inertia` (a quarter of it, for several contacts) and the step.
    #[allow(clippy::too_many_arguments)]
    pub fn spin_torque(
        &self,
        state: &mut ContactState,
        spin: f64,
        fnorm: f64,
        mu: f64,
        radius: f64,
        depth: f64,
        inertia: f64,
        step: f64,
    ) -> f64 {
        if fnorm <= 0.0 || radius <= 0.0 || depth <= 0.0 {
            state.twist = 0.0;
            return 0.0;
        }
        let a = (radius * depth).sqrt();
        let t_max = 3.0 * std::f64::consts::PI / 16.0 * mu * fnorm * a;
        let i_eff = 0.25 * inertia;
        let k = (t_max * a / self.stick_length).min(0.5 * i_eff / (step * step));
        let c = (self.tangential_damping * fnorm * a * a).min(0.5 * i_eff / step);
        state.twist += spin * step;
        let mut t = -k * state.twist - c * spin;
        if t.abs() > t_max {
            t = t.signum() * t_max;
            state.twist = if k > 0.0 { -t / k } else { 0.0 };
        }
        t
    }
}

/// The dimensionless Hunt–Crossley dissipation `χ = d v_in` that gives the coefficient of
/// restitution `e` (for a free two-body impact, gravity neglected during the contact).
///
/// Scaling `δ = L x`, `t = T τ` with `L / T = v_in` and `m L / T² = k L^1.5` turns
/// `m δ̈ = -k δ^1.5 (1 + d δ̇)` into `x'' = -x^1.5 (1 + χ x')`, `x(0) = 0`, `x'(0) = 1`,
/// whose exit speed is `e(χ)`, independent of `k`, `m` and `v_in`. `e(χ)` is tabulated once
/// (RK4) and inverted by linear interpolation; closed-form approximations (Hunt–Crossley
/// 1975, Lankarani–Nikravesh 1990, Flores et al. 2011) are off by up to ~7 % in `e` at
/// `e = 0.5`, which the bounce test would see.
pub fn hunt_crossley_chi(e: f64) -> f64 {
    static TABLE: std::sync::OnceLock<Vec<(f64, f64)>> = std::sync::OnceLock::new();
    let table = TABLE.get_or_init(|| {
        let mut t = Vec::with_capacity(401);
        for i in 0..=400 {
            let chi = 0.05 * i as f64;
            t.push((chi, exit_speed(chi)));
        }
        t
    });
    if e >= 1.0 {
        return 0.0;
    }
    for w in table.windows(2) {
        let ((c0, e0), (c1, e1)) = (w[0], w[1]);
        if e <= e0 && e >= e1 {
            let s = if e0 > e1 { (e0 - e) / (e0 - e1) } else { 0.0 };
            return c0 + s * (c1 - c0);
        }
    }
    table.last().map(|x| x.0).unwrap_or(0.0)
}

/// Exit speed of the dimensionless Hunt–Crossley impact (see [`hunt_crossley_chi`]).
fn exit_speed(chi: f64) -> f64 {
    let f = |x: f64, v: f64| -> f64 {
        let xp = x.max(0.0);
        -(xp * xp.sqrt()) * (1.0 + chi * v).max(0.0)
    };
    let (mut x, mut v) = (0.0f64, 1.0f64);
    let h = 1e-3;
    for _ in 0..100_000 {
        let (k1x, k1v) = (v, f(x, v));
        let (k2x, k2v) = (v + 0.5 * h * k1v, f(x + 0.5 * h * k1x, v + 0.5 * h * k1v));
        let (k3x, k3v) = (v + 0.5 * h * k2v, f(x + 0.5 * h * k2x, v + 0.5 * h * k2v));
        let (k4x, k4v) = (v + h * k3v, f(x + h * k3x, v + h * k3v));
        let xn = x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
        let vn = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        if xn <= 0.0 && vn < 0.0 {
            // Linear interpolation of the crossing.
            let s = x / (x - xn);
            return -(v + s * (vn - v));
        }
        if vn >= 0.0 && xn > 0.0 && v < 0.0 {
            // Stopped inside (fully plastic): no rebound.
            return 0.0;
        }
        x = xn;
        v = vn;
    }
    0.0
}

/// Combine two surfaces' friction coefficients (geometric mean).
#[inline]
pub fn combine_friction(a: f64, b: f64) -> f64 {
    (a * b).sqrt()
}

/// Combine two surfaces' restitutions (geometric mean).
#[inline]
pub fn combine_restitution(a: f64, b: f64) -> f64 {
    (a * b).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_signed_distance_outside_inside() {
        let s = Shape::Box {
            half: Vector3::new(1.0, 2.0, 3.0),
        };
        let (d, n) = s.signed_distance(&Vector3::new(0.0, 0.0, 3.5));
        assert!((d - 0.5).abs() < 1e-12 && (n - Vector3::z()).norm() < 1e-12);
        let (d, n) = s.signed_distance(&Vector3::new(0.9, 0.0, 0.0));
        assert!((d + 0.1).abs() < 1e-12 && (n - Vector3::x()).norm() < 1e-12);
        let (d, _) = s.signed_distance(&Vector3::new(2.0, 3.0, 3.0));
        assert!((d - 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn cylinder_and_capsule_distances() {
        let c = Shape::Cylinder {
            radius: 0.5,
            half_length: 1.0,
        };
        assert!((c.signed_distance(&Vector3::new(1.0, 0.0, 0.0)).0 - 0.5).abs() < 1e-12);
        assert!((c.signed_distance(&Vector3::new(0.0, 0.0, 1.2)).0 - 0.2).abs() < 1e-12);
        assert!((c.signed_distance(&Vector3::new(0.4, 0.0, 0.0)).0 + 0.1).abs() < 1e-12);
        let k = Shape::Capsule {
            radius: 0.5,
            half_length: 1.0,
        };
        assert!((k.signed_distance(&Vector3::new(0.0, 0.0, 2.0)).0 - 0.5).abs() < 1e-12);
    }

    #[test]
    fn normal_force_is_continuous_and_never_pulls() {
        let law = ContactLaw::from(&ContactSettings::default());
        let mut st = ContactState::default();
        let pen = Penetration {
            depth: 1e-3,
            normal: Vector3::z(),
            point: Vector3::zeros(),
        };
        // Separating fast: the force is clamped at zero, never negative.
        let f = law.force(
            &mut st,
            &pen,
            &Vector3::new(0.0, 0.0, 100.0),
            &Pose::identity(),
            1.0,
            0.5,
        );
        assert!(f.z >= 0.0);
        let mut st = ContactState::default();
        let f = law.force(
            &mut st,
            &pen,
            &Vector3::zeros(),
            &Pose::identity(),
            1.0,
            0.5,
        );
        assert!((f.z - law.stiffness * 1e-3f64.powf(1.5)).abs() < 1e-9);
    }

    #[test]
    fn tangential_force_is_inside_the_cone() {
        let law = ContactLaw::from(&ContactSettings::default());
        let mut st = ContactState::default();
        let pen = Penetration {
            depth: 1e-3,
            normal: Vector3::z(),
            point: Vector3::zeros(),
        };
        law.force(
            &mut st,
            &pen,
            &Vector3::zeros(),
            &Pose::identity(),
            0.5,
            0.5,
        );
        let moved = Penetration {
            point: Vector3::new(0.01, 0.0, 0.0),
            ..pen
        };
        let f = law.force(
            &mut st,
            &moved,
            &Vector3::new(1.0, 0.0, 0.0),
            &Pose::identity(),
            0.5,
            0.5,
        );
        let ft = (f.x * f.x + f.y * f.y).sqrt();
        assert!(st.sliding);
        assert!((ft - 0.5 * f.z).abs() < 1e-9 * f.z.max(1.0));
        assert!(f.x < 0.0);
    }

    /// Torsional friction: a spin is resisted (the torque opposes it), sticks below the
    /// full-slip torque `3 pi / 16 mu f_n a` and is clamped to it beyond; nothing without a
    /// normal force.
    #[test]
    fn the_soft_contacts_torsional_friction_sticks_then_slips_at_its_limit() {
        let law = ContactLaw::from(&ContactSettings::default());
        let (r, depth, fnorm, mu): (f64, f64, f64, f64) = (0.015, 1e-3, 50.0, 1.0);
        let a = (r * depth).sqrt();
        let t_max = 3.0 * std::f64::consts::PI / 16.0 * mu * fnorm * a;
        let inertia = 0.4 * 0.03 * r * r;
        let h = 1.25e-4;
        let mut st = ContactState::default();
        let t = law.spin_torque(&mut st, 0.01, fnorm, mu, r, depth, inertia, h);
        assert!(
            t < 0.0 && t.abs() < t_max,
            "a slow spin: {t} (limit {t_max})"
        );
        let mut st = ContactState::default();
        let mut last = 0.0;
        for _ in 0..100_000 {
            last = law.spin_torque(&mut st, 50.0, fnorm, mu, r, depth, inertia, h);
        }
        assert!(
            (last + t_max).abs() < 1e-12,
            "a fast spin slips at the limit: {last}"
        );
        let mut st = ContactState::default();
        assert_eq!(
            law.spin_torque(&mut st, 5.0, 0.0, mu, r, depth, inertia, h),
            0.0
        );
    }
}
