//! Spatial algebra in the Featherstone convention, angular part first.
//!
//! * [`Motion`] — spatial velocity / acceleration `(ω, v)`: `v` is the linear velocity of the point at the
//!   origin of the frame the motion is expressed in.
//! * [`Force`] — spatial force `(n, f)`: `n` is the moment about the frame origin.
//! * [`Se3`] — rigid transform `a_M_b` with `p_a = R p_b + t` (rotation and translation of frame `b` in `a`).
//! * [`Inertia`] — rigid-body spatial inertia as `(m, h = m c, I_o)`, `I_o` about the frame origin.
//! * [`ArticulatedInertia`] — a general symmetric 6×6 inertia in 3×3 blocks, for ABA.
//!
//! All operations are on fixed-size `nalgebra` types and allocate nothing.

use nalgebra::{Matrix3, Matrix6, Rotation3, Vector3, Vector6};

/// 3-vector of `f64`.
pub type Vec3 = Vector3<f64>;
/// 3×3 matrix of `f64`.
pub type Mat3 = Matrix3<f64>;

/// Skew-symmetric matrix `[a]×` with `[a]× b = a × b`.
#[inline]
#[must_use]
pub fn skew(a: &Vec3) -> Mat3 {
    Mat3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// Spatial motion vector (angular, linear).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Motion {
    /// Angular part ω.
    pub angular: Vec3,
    /// Linear part: velocity (or spatial acceleration) of the point at the frame origin.
    pub linear: Vec3,
}

/// Spatial force vector (moment about the frame origin, force).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Force {
    /// Moment about the origin of the frame the force is expressed in.
    pub angular: Vec3,
    /// Linear force.
    pub linear: Vec3,
}

impl Motion {
    /// The zero motion.
    pub const ZERO: Self = Self { angular: Vec3::new(0.0, 0.0, 0.0), linear: Vec3::new(0.0, 0.0, 0.0) };

    /// Builds a motion from its angular and linear parts.
    #[inline]
    #[must_use]
    pub fn new(angular: Vec3, linear: Vec3) -> Self {
        Self { angular, linear }
    }

    /// Motion cross product `self × m` (derivative of a motion carried by `self`).
    #[inline]
    #[must_use]
    pub fn cross_motion(&self, m: &Motion) -> Motion {
        Motion {
            angular: self.angular.cross(&m.angular),
            linear: self.angular.cross(&m.linear) + self.linear.cross(&m.angular),
        }
    }

    /// Force cross product `self ×* f`.
    #[inline]
    #[must_use]
    pub fn cross_force(&self, f: &Force) -> Force {
        Force {
            angular: self.angular.cross(&f.angular) + self.linear.cross(&f.linear),
            linear: self.angular.cross(&f.linear),
        }
    }

    /// Scales both parts.
    #[inline]
    #[must_use]
    pub fn scale(&self, s: f64) -> Motion {
        Motion { angular: self.angular * s, linear: self.linear * s }
    }

    /// As a 6-vector `[angular; linear]`.
    #[must_use]
    pub fn to_vector6(&self) -> Vector6<f64> {
        Vector6::new(self.angular.x, self.angular.y, self.angular.z, self.linear.x, self.linear.y, self.linear.z)
    }
}

impl std::ops::Add for Motion {
    type Output = Motion;
    #[inline]
    fn add(self, o: Motion) -> Motion {
        Motion { angular: self.angular + o.angular, linear: self.linear + o.linear }
    }
}
impl std::ops::AddAssign for Motion {
    #[inline]
    fn add_assign(&mut self, o: Motion) {
        self.angular += o.angular;
        self.linear += o.linear;
    }
}
impl std::ops::Sub for Motion {
    type Output = Motion;
    #[inline]
    fn sub(self, o: Motion) -> Motion {
        Motion { angular: self.angular - o.angular, linear: self.linear - o.linear }
    }
}

impl Force {
    /// The zero force.
    pub const ZERO: Self = Self { angular: Vec3::new(0.0, 0.0, 0.0), linear: Vec3::new(0.0, 0.0, 0.0) };

    /// Power pairing `f · m = n·ω + f·v`.
    #[inline]
    #[must_use]
    pub fn dot(&self, m: &Motion) -> f64 {
        self.angular.dot(&m.angular) + self.linear.dot(&m.linear)
    }

    /// Scales both parts.
    #[inline]
    #[must_use]
    pub fn scale(&self, s: f64) -> Force {
        Force { angular: self.angular * s, linear: self.linear * s }
    }
}

impl std::ops::Add for Force {
    type Output = Force;
    #[inline]
    fn add(self, o: Force) -> Force {
        Force { angular: self.angular + o.angular, linear: self.linear + o.linear }
    }
}
impl std::ops::AddAssign for Force {
    #[inline]
    fn add_assign(&mut self, o: Force) {
        self.angular += o.angular;
        self.linear += o.linear;
    }
}
impl std::ops::Sub for Force {
    type Output = Force;
    #[inline]
    fn sub(self, o: Force) -> Force {
        Force { angular: self.angular - o.angular, linear: self.linear - o.linear }
    }
}

/// Rigid transform `a_M_b`: `p_a = rotation · p_b + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Se3 {
    /// `R_a_b`: columns are the axes of `b` in `a`.
    pub rotation: Mat3,
    /// Origin of `b` in `a` coordinates.
    pub translation: Vec3,
}

impl Default for Se3 {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Se3 {
    /// The identity transform.
    pub const IDENTITY: Self = Self {
        rotation: Mat3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        translation: Vec3::new(0.0, 0.0, 0.0),
    };

    /// Builds a transform from a rotation matrix and a translation.
    #[inline]
    #[must_use]
    pub fn new(rotation: Mat3, translation: Vec3) -> Self {
        Self { rotation, translation }
    }

    /// URDF `<origin xyz rpy>`: `R = Rz(yaw) Ry(pitch) Rx(roll)`.
    #[must_use]
    pub fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Self {
        let r = Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]);
        Self { rotation: *r.matrix(), translation: Vec3::new(xyz[0], xyz[1], xyz[2]) }
    }

    /// Composition `a_M_c = a_M_b * b_M_c`.
    #[inline]
    #[must_use]
    pub fn compose(&self, b_m_c: &Se3) -> Se3 {
        Se3 {
            rotation: self.rotation * b_m_c.rotation,
            translation: self.rotation * b_m_c.translation + self.translation,
        }
    }

    /// Inverse `b_M_a`.
    #[inline]
    #[must_use]
    pub fn inverse(&self) -> Se3 {
        let rt = self.rotation.transpose();
        Se3 { rotation: rt, translation: -(rt * self.translation) }
    }

    /// `a_M_b⁻¹ * a_M_c = b_M_c` without forming the inverse.
    #[inline]
    #[must_use]
    pub fn inverse_compose(&self, a_m_c: &Se3) -> Se3 {
        let rt = self.rotation.transpose();
        Se3 { rotation: rt * a_m_c.rotation, translation: rt * (a_m_c.translation - self.translation) }
    }

    /// Point `p_b` to `p_a`.
    #[inline]
    #[must_use]
    pub fn act_point(&self, p_b: &Vec3) -> Vec3 {
        self.rotation * p_b + self.translation
    }

    /// Motion expressed in `b` to the same motion expressed in `a`.
    #[inline]
    #[must_use]
    pub fn act_motion(&self, m: &Motion) -> Motion {
        let w = self.rotation * m.angular;
        Motion { angular: w, linear: self.rotation * m.linear + self.translation.cross(&w) }
    }

    /// Motion expressed in `a` to the same motion expressed in `b`.
    #[inline]
    #[must_use]
    pub fn act_inv_motion(&self, m: &Motion) -> Motion {
        let rt = self.rotation.transpose();
        Motion { angular: rt * m.angular, linear: rt * (m.linear - self.translation.cross(&m.angular)) }
    }

    /// Force expressed in `b` to the same force expressed in `a`.
    #[inline]
    #[must_use]
    pub fn act_force(&self, f: &Force) -> Force {
        let lin = self.rotation * f.linear;
        Force { angular: self.rotation * f.angular + self.translation.cross(&lin), linear: lin }
    }

    /// Force expressed in `a` to the same force expressed in `b`.
    #[inline]
    #[must_use]
    pub fn act_inv_force(&self, f: &Force) -> Force {
        let rt = self.rotation.transpose();
        Force { angular: rt * (f.angular - self.translation.cross(&f.linear)), linear: rt * f.linear }
    }

    /// Rigid-body inertia expressed in `b` to the same inertia expressed in `a`.
    #[must_use]
    pub fn act_inertia(&self, y: &Inertia) -> Inertia {
        let r = &self.rotation;
        let t = &self.translation;
        let h = r * y.h;
        // R I Rᵀ for a symmetric I: A = R I, then only the upper triangle of A Rᵀ.
        let a = r * y.inertia_origin;
        let th = t.dot(&h);
        let tt = t.dot(t);
        let diag = 2.0 * th + y.mass * tt;
        // I_a = R I_o Rᵀ − (t hᵀ + h tᵀ − 2 (h·t) 1) − m (t tᵀ − |t|² 1)
        let mut ia = Mat3::zeros();
        for i in 0..3 {
            for j in i..3 {
                let rot = a[(i, 0)] * r[(j, 0)] + a[(i, 1)] * r[(j, 1)] + a[(i, 2)] * r[(j, 2)];
                let mut v = rot - (t[i] * h[j] + h[i] * t[j]) - y.mass * t[i] * t[j];
                if i == j {
                    v += diag;
                }
                ia[(i, j)] = v;
                ia[(j, i)] = v;
            }
        }
        Inertia { mass: y.mass, h: h + t * y.mass, inertia_origin: ia }
    }

    /// Articulated inertia expressed in `b` to the same inertia expressed in `a` (`Xᵀ I X`).
    #[must_use]
    pub fn act_articulated(&self, y: &ArticulatedInertia) -> ArticulatedInertia {
        let r = &self.rotation;
        let rt = r.transpose();
        let a = r * y.aa * rt;
        let b = r * y.al * rt;
        let c = r * y.ll * rt;
        let tx = skew(&self.translation);
        let b_t = b * tx;
        let tc = tx * c;
        ArticulatedInertia { aa: a - b_t - b_t.transpose() - tc * tx, al: b + tc, ll: c }
    }

    /// 6×6 motion transform `X` mapping `b` coordinates to `a` coordinates (angular first).
    #[must_use]
    pub fn to_motion_matrix(&self) -> Matrix6<f64> {
        let mut x = Matrix6::zeros();
        let tr = skew(&self.translation) * self.rotation;
        x.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        x.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.rotation);
        x.fixed_view_mut::<3, 3>(3, 0).copy_from(&tr);
        x
    }
}

/// Rigid-body spatial inertia about the origin of the frame it is expressed in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertia {
    /// Mass, kg.
    pub mass: f64,
    /// First moment `m c`, kg m (c = centre of mass).
    pub h: Vec3,
    /// Rotational inertia about the frame origin, kg m².
    pub inertia_origin: Mat3,
}

impl Default for Inertia {
    fn default() -> Self {
        Self::ZERO
    }
}

impl Inertia {
    /// The zero (massless) inertia.
    pub const ZERO: Self = Self {
        mass: 0.0,
        h: Vec3::new(0.0, 0.0, 0.0),
        inertia_origin: Mat3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    };

    /// From mass, centre of mass and rotational inertia about the centre of mass (all in the same frame).
    #[must_use]
    pub fn from_com(mass: f64, com: Vec3, inertia_com: Mat3) -> Self {
        let cx = skew(&com);
        Self { mass, h: com * mass, inertia_origin: inertia_com - cx * cx * mass }
    }

    /// Centre of mass (origin when massless).
    #[must_use]
    pub fn com(&self) -> Vec3 {
        if self.mass > 0.0 { self.h / self.mass } else { Vec3::zeros() }
    }

    /// Rotational inertia about the centre of mass.
    #[must_use]
    pub fn inertia_com(&self) -> Mat3 {
        let c = self.com();
        let cx = skew(&c);
        self.inertia_origin + cx * cx * self.mass
    }

    /// Momentum `I m` of a motion.
    #[inline]
    #[must_use]
    pub fn apply(&self, m: &Motion) -> Force {
        Force {
            angular: self.inertia_origin * m.angular + self.h.cross(&m.linear),
            linear: m.linear * self.mass + m.angular.cross(&self.h),
        }
    }

    /// True when mass and rotational inertia are zero.
    #[must_use]
    pub fn is_zero(&self) -> bool {
        self.mass == 0.0 && self.h == Vec3::zeros() && self.inertia_origin == Mat3::zeros()
    }

    /// As a symmetric 6×6 matrix (angular first).
    #[must_use]
    pub fn to_matrix6(&self) -> Matrix6<f64> {
        ArticulatedInertia::from(*self).to_matrix6()
    }
}

impl std::ops::Add for Inertia {
    type Output = Inertia;
    fn add(self, o: Inertia) -> Inertia {
        Inertia { mass: self.mass + o.mass, h: self.h + o.h, inertia_origin: self.inertia_origin + o.inertia_origin }
    }
}
impl std::ops::AddAssign for Inertia {
    fn add_assign(&mut self, o: Inertia) {
        self.mass += o.mass;
        self.h += o.h;
        self.inertia_origin += o.inertia_origin;
    }
}

/// Symmetric 6×6 inertia `[[aa, al], [alᵀ, ll]]` (angular first), as used by the articulated-body algorithm.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ArticulatedInertia {
    /// Angular-angular block (symmetric).
    pub aa: Mat3,
    /// Angular-linear block.
    pub al: Mat3,
    /// Linear-linear block (symmetric).
    pub ll: Mat3,
}

impl From<Inertia> for ArticulatedInertia {
    fn from(y: Inertia) -> Self {
        Self { aa: y.inertia_origin, al: skew(&y.h), ll: Mat3::identity() * y.mass }
    }
}

impl ArticulatedInertia {
    /// `I m`.
    #[inline]
    #[must_use]
    pub fn apply(&self, m: &Motion) -> Force {
        Force {
            angular: self.aa * m.angular + self.al * m.linear,
            linear: self.al.tr_mul(&m.angular) + self.ll * m.linear,
        }
    }

    /// `self -= u uᵀ / d` for a force-like column `u`.
    #[inline]
    pub fn sub_rank_one(&mut self, u: &Force, inv_d: f64) {
        let ua = u.angular * inv_d;
        let ul = u.linear * inv_d;
        self.aa -= ua * u.angular.transpose();
        self.al -= ua * u.linear.transpose();
        self.ll -= ul * u.linear.transpose();
    }

    /// Adds another articulated inertia.
    #[inline]
    pub fn add_assign(&mut self, o: &ArticulatedInertia) {
        self.aa += o.aa;
        self.al += o.al;
        self.ll += o.ll;
    }

    /// As a symmetric 6×6 matrix.
    #[must_use]
    pub fn to_matrix6(&self) -> Matrix6<f64> {
        let mut x = Matrix6::zeros();
        x.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.aa);
        x.fixed_view_mut::<3, 3>(0, 3).copy_from(&self.al);
        x.fixed_view_mut::<3, 3>(3, 0).copy_from(&self.al.transpose());
        x.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.ll);
        x
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn sample_se3() -> Se3 {
        Se3::from_xyz_rpy([0.3, -0.2, 0.5], [0.4, -1.1, 2.0])
    }
    fn sample_inertia() -> Inertia {
        let i = Mat3::new(0.3, 0.01, -0.02, 0.01, 0.2, 0.03, -0.02, 0.03, 0.25);
        Inertia::from_com(2.5, Vec3::new(0.1, -0.05, 0.2), i)
    }

    #[test]
    fn motion_and_force_transforms_match_6x6() {
        let x = sample_se3();
        let m = Motion::new(Vec3::new(0.1, 0.2, -0.3), Vec3::new(1.0, -2.0, 0.5));
        let xm = x.to_motion_matrix();
        let got = x.act_motion(&m).to_vector6();
        assert!((got - xm * m.to_vector6()).norm() < 1e-14);
        let back = x.act_inv_motion(&x.act_motion(&m));
        assert!((back.to_vector6() - m.to_vector6()).norm() < 1e-14);
        // Force transform is X^{-T}: power is invariant.
        let f = Force { angular: Vec3::new(0.5, -0.1, 0.7), linear: Vec3::new(-1.0, 3.0, 2.0) };
        let fa = x.act_force(&f);
        let ma = x.act_motion(&m);
        assert!((fa.dot(&ma) - f.dot(&m)).abs() < 1e-13);
        let fb = x.act_inv_force(&fa);
        assert!((fb.angular - f.angular).norm() < 1e-14 && (fb.linear - f.linear).norm() < 1e-14);
    }

    #[test]
    fn inertia_transform_is_consistent_with_momentum() {
        let x = sample_se3();
        let y = sample_inertia();
        let m = Motion::new(Vec3::new(0.1, 0.2, -0.3), Vec3::new(1.0, -2.0, 0.5));
        // momentum computed in b then moved to a == inertia moved to a applied to the motion in a.
        let ha = x.act_force(&y.apply(&m));
        let ya = x.act_inertia(&y);
        let ha2 = ya.apply(&x.act_motion(&m));
        assert!((ha.angular - ha2.angular).norm() < 1e-13);
        assert!((ha.linear - ha2.linear).norm() < 1e-13);
        // Articulated transform agrees with the rigid one.
        let art = x.act_articulated(&ArticulatedInertia::from(y));
        assert!((art.to_matrix6() - ya.to_matrix6()).norm() < 1e-13);
        // and with X^{-T} I X^{-1}.
        let xi = x.inverse().to_motion_matrix();
        let full = xi.transpose() * y.to_matrix6() * xi;
        assert!((full - ya.to_matrix6()).norm() < 1e-13);
        // com / inertia about com round trip.
        let yc = Inertia::from_com(y.mass, y.com(), y.inertia_com());
        assert!((yc.inertia_origin - y.inertia_origin).norm() < 1e-15);
    }

    #[test]
    fn cross_products_match_definitions() {
        let v = Motion::new(Vec3::new(0.3, -0.7, 0.2), Vec3::new(0.1, 0.4, -0.9));
        let m = Motion::new(Vec3::new(-0.2, 0.5, 0.6), Vec3::new(1.1, -0.3, 0.4));
        let f = Force { angular: Vec3::new(0.2, 0.1, -0.4), linear: Vec3::new(0.3, -0.6, 0.8) };
        // duality: (v ×* f) · m = -f · (v × m)
        let lhs = v.cross_force(&f).dot(&m);
        let rhs = -f.dot(&v.cross_motion(&m));
        assert!((lhs - rhs).abs() < 1e-14);
    }
}
