//! Spatial algebra: rigid transforms, spatial motions, forces and inertias.
//!
//! Conventions (see `ARCHITECTURE.md`): spatial vectors are ordered `[linear; angular]`.
//! An [`Se3`] `aMb` maps coordinates expressed in frame `b` to frame `a`:
//! `p_a = rot * p_b + trans`. Motions and forces are expressed at the origin of the frame
//! they are expressed in.

use nalgebra::{Matrix3, Matrix6, UnitQuaternion, Vector3, Vector6};

/// Skew-symmetric matrix `[v]x` such that `[v]x w = v x w`.
#[inline]
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// A rigid transform `aMb` (rotation matrix + translation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Se3 {
    /// Rotation `aRb`.
    pub rot: Matrix3<f64>,
    /// Position of `b`'s origin in `a`.
    pub trans: Vector3<f64>,
}

impl Default for Se3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Se3 {
    /// The identity transform.
    #[inline]
    pub fn identity() -> Self {
        Self {
            rot: Matrix3::identity(),
            trans: Vector3::zeros(),
        }
    }

    /// A transform from a rotation matrix and a translation.
    #[inline]
    pub fn new(rot: Matrix3<f64>, trans: Vector3<f64>) -> Self {
        Self { rot, trans }
    }

    /// A transform from a unit quaternion and a translation.
    #[inline]
    pub fn from_quat(q: &UnitQuaternion<f64>, trans: Vector3<f64>) -> Self {
        Self {
            rot: *q.to_rotation_matrix().matrix(),
            trans,
        }
    }

    /// A transform from URDF roll-pitch-yaw (`R = Rz(yaw) Ry(pitch) Rx(roll)`) and xyz.
    pub fn from_rpy_xyz(rpy: [f64; 3], xyz: [f64; 3]) -> Self {
        let r = nalgebra::Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]);
        Self {
            rot: *r.matrix(),
            trans: Vector3::new(xyz[0], xyz[1], xyz[2]),
        }
    }

    /// The rotation as a unit quaternion.
    pub fn quaternion(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_matrix(&self.rot)
    }

    /// Composition `self * other` (`aMb * bMc = aMc`).
    #[inline]
    pub fn mul(&self, other: &Se3) -> Se3 {
        Se3 {
            rot: self.rot * other.rot,
            trans: self.rot * other.trans + self.trans,
        }
    }

    /// Inverse transform `bMa`.
    #[inline]
    pub fn inverse(&self) -> Se3 {
        let rt = self.rot.transpose();
        Se3 {
            rot: rt,
            trans: -(rt * self.trans),
        }
    }

    /// Transform a point from `b` to `a`.
    #[inline]
    pub fn act_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot * p + self.trans
    }

    /// Transform a point from `a` to `b`.
    #[inline]
    pub fn act_inv_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot.transpose() * (p - self.trans)
    }

    /// Express a motion given in `b` in `a` (`aXb v`).
    #[inline]
    pub fn act_motion(&self, m: &Motion) -> Motion {
        let ang = self.rot * m.ang;
        Motion {
            lin: self.rot * m.lin + self.trans.cross(&ang),
            ang,
        }
    }

    /// Express a motion given in `a` in `b` (`bXa v`).
    #[inline]
    pub fn act_inv_motion(&self, m: &Motion) -> Motion {
        let rt = self.rot.transpose();
        Motion {
            lin: rt * (m.lin - self.trans.cross(&m.ang)),
            ang: rt * m.ang,
        }
    }

    /// Express a force given in `b` in `a` (`aXb^* f`).
    #[inline]
    pub fn act_force(&self, f: &Force) -> Force {
        let lin = self.rot * f.lin;
        Force {
            lin,
            ang: self.rot * f.ang + self.trans.cross(&lin),
        }
    }

    /// Express a force given in `a` in `b`.
    #[inline]
    pub fn act_inv_force(&self, f: &Force) -> Force {
        let rt = self.rot.transpose();
        Force {
            lin: rt * f.lin,
            ang: rt * (f.ang - self.trans.cross(&f.lin)),
        }
    }

    /// The 6x6 motion action matrix `aXb` ([linear; angular] order).
    pub fn action_matrix(&self) -> Matrix6<f64> {
        let mut x = Matrix6::zeros();
        x.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rot);
        x.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.rot);
        x.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(skew(&self.trans) * self.rot));
        x
    }
}

/// A spatial motion (twist or spatial acceleration), `[linear; angular]`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Motion {
    /// Linear part (velocity of the point at the frame origin).
    pub lin: Vector3<f64>,
    /// Angular part.
    pub ang: Vector3<f64>,
}

impl Motion {
    /// Zero motion.
    #[inline]
    pub fn zero() -> Self {
        Self {
            lin: Vector3::zeros(),
            ang: Vector3::zeros(),
        }
    }
    /// From linear and angular parts.
    #[inline]
    pub fn new(lin: Vector3<f64>, ang: Vector3<f64>) -> Self {
        Self { lin, ang }
    }
    /// As a 6-vector `[lin; ang]`.
    #[inline]
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(
            self.lin.x, self.lin.y, self.lin.z, self.ang.x, self.ang.y, self.ang.z,
        )
    }
    /// From a 6-vector `[lin; ang]`.
    #[inline]
    pub fn from_vector(v: &Vector6<f64>) -> Self {
        Self {
            lin: Vector3::new(v[0], v[1], v[2]),
            ang: Vector3::new(v[3], v[4], v[5]),
        }
    }
    /// Motion cross product `self x m`.
    #[inline]
    pub fn cross_motion(&self, m: &Motion) -> Motion {
        Motion {
            lin: self.ang.cross(&m.lin) + self.lin.cross(&m.ang),
            ang: self.ang.cross(&m.ang),
        }
    }
    /// Force cross product `self x* f`.
    #[inline]
    pub fn cross_force(&self, f: &Force) -> Force {
        Force {
            lin: self.ang.cross(&f.lin),
            ang: self.ang.cross(&f.ang) + self.lin.cross(&f.lin),
        }
    }
}

impl std::ops::Add for Motion {
    type Output = Motion;
    #[inline]
    fn add(self, o: Motion) -> Motion {
        Motion {
            lin: self.lin + o.lin,
            ang: self.ang + o.ang,
        }
    }
}
impl std::ops::Sub for Motion {
    type Output = Motion;
    #[inline]
    fn sub(self, o: Motion) -> Motion {
        Motion {
            lin: self.lin - o.lin,
            ang: self.ang - o.ang,
        }
    }
}
impl std::ops::Mul<f64> for Motion {
    type Output = Motion;
    #[inline]
    fn mul(self, s: f64) -> Motion {
        Motion {
            lin: self.lin * s,
            ang: self.ang * s,
        }
    }
}

/// A spatial force (wrench), `[force; torque]`, torque about the frame origin.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Force {
    /// Linear part (force).
    pub lin: Vector3<f64>,
    /// Angular part (moment about the frame origin).
    pub ang: Vector3<f64>,
}

impl Force {
    /// Zero force.
    #[inline]
    pub fn zero() -> Self {
        Self {
            lin: Vector3::zeros(),
            ang: Vector3::zeros(),
        }
    }
    /// From linear and angular parts.
    #[inline]
    pub fn new(lin: Vector3<f64>, ang: Vector3<f64>) -> Self {
        Self { lin, ang }
    }
    /// A pure force `f` applied at point `p` (both in the same frame), as a wrench about
    /// that frame's origin.
    #[inline]
    pub fn at_point(f: Vector3<f64>, p: &Vector3<f64>) -> Self {
        Self {
            lin: f,
            ang: p.cross(&f),
        }
    }
    /// As a 6-vector `[lin; ang]`.
    #[inline]
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(
            self.lin.x, self.lin.y, self.lin.z, self.ang.x, self.ang.y, self.ang.z,
        )
    }
    /// Dot product with a motion (power).
    #[inline]
    pub fn dot(&self, m: &Motion) -> f64 {
        self.lin.dot(&m.lin) + self.ang.dot(&m.ang)
    }
}

impl std::ops::Add for Force {
    type Output = Force;
    #[inline]
    fn add(self, o: Force) -> Force {
        Force {
            lin: self.lin + o.lin,
            ang: self.ang + o.ang,
        }
    }
}
impl std::ops::Sub for Force {
    type Output = Force;
    #[inline]
    fn sub(self, o: Force) -> Force {
        Force {
            lin: self.lin - o.lin,
            ang: self.ang - o.ang,
        }
    }
}
impl std::ops::AddAssign for Force {
    #[inline]
    fn add_assign(&mut self, o: Force) {
        self.lin += o.lin;
        self.ang += o.ang;
    }
}
impl std::ops::SubAssign for Force {
    #[inline]
    fn sub_assign(&mut self, o: Force) {
        self.lin -= o.lin;
        self.ang -= o.ang;
    }
}

/// Spatial inertia of a rigid body, expressed in a body frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertia {
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass in the body frame (m).
    pub lever: Vector3<f64>,
    /// Rotational inertia about the centre of mass, in body-frame axes (kg m^2).
    pub inertia_com: Matrix3<f64>,
}

impl Default for Inertia {
    fn default() -> Self {
        Self::zero()
    }
}

impl Inertia {
    /// The zero inertia (a massless body).
    pub fn zero() -> Self {
        Self {
            mass: 0.0,
            lever: Vector3::zeros(),
            inertia_com: Matrix3::zeros(),
        }
    }

    /// From mass, CoM and rotational inertia about the CoM.
    pub fn new(mass: f64, lever: Vector3<f64>, inertia_com: Matrix3<f64>) -> Self {
        Self {
            mass,
            lever,
            inertia_com,
        }
    }

    /// `I * v`: the momentum of this body moving with `v` (both in the body frame).
    #[inline]
    pub fn mul_motion(&self, v: &Motion) -> Force {
        // h = m (v + w x c) ; L = Ic w + c x h
        let lin = self.mass * (v.lin - self.lever.cross(&v.ang));
        let ang = self.inertia_com * v.ang + self.lever.cross(&lin);
        Force { lin, ang }
    }

    /// This inertia expressed in frame `a`, given `aMb` (self expressed in `b`).
    #[inline]
    pub fn se3_action(&self, m: &Se3) -> Inertia {
        Inertia {
            mass: self.mass,
            lever: m.act_point(&self.lever),
            inertia_com: m.rot * self.inertia_com * m.rot.transpose(),
        }
    }

    /// Sum of two inertias expressed in the same frame.
    pub fn add(&self, o: &Inertia) -> Inertia {
        let m = self.mass + o.mass;
        if m <= 0.0 {
            return Inertia {
                mass: 0.0,
                lever: Vector3::zeros(),
                inertia_com: self.inertia_com + o.inertia_com,
            };
        }
        let c = (self.mass * self.lever + o.mass * o.lever) / m;
        let d1 = self.lever - c;
        let d2 = o.lever - c;
        let par = |mass: f64, d: &Vector3<f64>| -> Matrix3<f64> {
            mass * (Matrix3::identity() * d.dot(d) - d * d.transpose())
        };
        Inertia {
            mass: m,
            lever: c,
            inertia_com: self.inertia_com + par(self.mass, &d1) + o.inertia_com + par(o.mass, &d2),
        }
    }

    /// The 6x6 spatial inertia matrix ([linear; angular] order).
    pub fn matrix(&self) -> Matrix6<f64> {
        let mut out = Matrix6::zeros();
        let c = skew(&self.lever);
        out.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(Matrix3::identity() * self.mass));
        out.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-self.mass * c));
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&(self.mass * c));
        out.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(self.inertia_com - self.mass * c * c));
        out
    }

    /// Kinetic energy `1/2 v^T I v`.
    #[inline]
    pub fn kinetic_energy(&self, v: &Motion) -> f64 {
        0.5 * self.mul_motion(v).dot(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_se3() -> Se3 {
        Se3::from_rpy_xyz([0.3, -0.2, 1.1], [0.1, -0.4, 0.7])
    }

    #[test]
    fn motion_action_matches_matrix() {
        let m = sample_se3();
        let v = Motion::new(Vector3::new(0.1, 0.2, 0.3), Vector3::new(-0.5, 0.4, 0.9));
        let a = m.act_motion(&v).to_vector();
        let b = m.action_matrix() * v.to_vector();
        assert!((a - b).norm() < 1e-12);
        let back = m.act_inv_motion(&m.act_motion(&v));
        assert!((back.to_vector() - v.to_vector()).norm() < 1e-12);
    }

    #[test]
    fn inertia_matrix_matches_mul_and_power_invariant() {
        let i = Inertia::new(
            2.5,
            Vector3::new(0.1, -0.05, 0.2),
            Matrix3::new(0.3, 0.01, 0.0, 0.01, 0.2, 0.02, 0.0, 0.02, 0.25),
        );
        let v = Motion::new(Vector3::new(0.3, -0.1, 0.2), Vector3::new(0.7, 0.1, -0.4));
        let a = i.mul_motion(&v).to_vector();
        let b = i.matrix() * v.to_vector();
        assert!((a - b).norm() < 1e-12);
        let m = sample_se3();
        let e1 = i.kinetic_energy(&v);
        let e2 = i.se3_action(&m).kinetic_energy(&m.act_motion(&v));
        assert!((e1 - e2).abs() < 1e-12);
        let f = i.mul_motion(&v);
        let p1 = f.dot(&v);
        let p2 = m.act_force(&f).dot(&m.act_motion(&v));
        assert!((p1 - p2).abs() < 1e-12);
    }
}
