//! Planar geometry: poses, twists and the small vector helpers every module uses.
//!
//! Conventions (fixed once for the whole code base, see the README):
//! - angles are counter-clockwise positive about +Z, in radians;
//! - the frame F is inertial, fixed to the granite table;
//! - the velocity of a point `p` of a rigid body moving with twist `(v_o, omega)` at the
//!   reference point `o` is `v_o + omega x (p - o) = v_o + omega * perp(p - o)`.

use glam::DVec2;

/// `perp(r) = z x r = (-r.y, r.x)`: rotates a vector by +90 degrees.
#[inline]
pub fn perp(r: DVec2) -> DVec2 {
    DVec2::new(-r.y, r.x)
}

/// Planar cross product `a x b` (the Z component).
#[inline]
pub fn cross(a: DVec2, b: DVec2) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Rotates `v` by the angle `theta` (radians, counter-clockwise).
#[inline]
pub fn rotate(theta: f64, v: DVec2) -> DVec2 {
    let (s, c) = theta.sin_cos();
    DVec2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// Wraps an angle into `(-pi, pi]`.
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    let mut w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w -= std::f64::consts::TAU;
    }
    w
}

/// The pose of a frame in a parent frame: origin `p` and orientation `theta` (radians).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// Origin of the frame, in the parent frame (m).
    pub p: DVec2,
    /// Angle from the parent's X axis to this frame's X axis (rad, CCW).
    pub theta: f64,
}

impl Pose {
    /// A pose from its coordinates.
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self {
            p: DVec2::new(x, y),
            theta,
        }
    }

    /// The identity pose.
    pub const IDENTITY: Pose = Pose::new(0.0, 0.0, 0.0);

    /// `self * other`: `other` is given in this frame; the result is in this frame's parent.
    #[inline]
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            p: self.p + rotate(self.theta, other.p),
            theta: self.theta + other.theta,
        }
    }

    /// The inverse pose: the parent expressed in this frame.
    #[inline]
    pub fn inverse(&self) -> Pose {
        Pose {
            p: -rotate(-self.theta, self.p),
            theta: -self.theta,
        }
    }

    /// Maps a point given in this frame to the parent frame.
    #[inline]
    pub fn transform(&self, local: DVec2) -> DVec2 {
        self.p + rotate(self.theta, local)
    }

    /// Maps a vector (direction) given in this frame to the parent frame.
    #[inline]
    pub fn rotate_vec(&self, local: DVec2) -> DVec2 {
        rotate(self.theta, local)
    }
}

/// The velocity state of a rigid body: the velocity `v` of a named reference point and the
/// angular rate `omega` (rad/s, CCW).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    /// Velocity of the reference point, in F (m/s).
    pub v: DVec2,
    /// Angular rate (rad/s, CCW).
    pub omega: f64,
}

impl Twist {
    /// A twist from its components.
    pub const fn new(vx: f64, vy: f64, omega: f64) -> Self {
        Self {
            v: DVec2::new(vx, vy),
            omega,
        }
    }

    /// The velocity of the point at offset `r` from the reference point.
    #[inline]
    pub fn velocity_at(&self, r: DVec2) -> DVec2 {
        self.v + self.omega * perp(r)
    }

    /// The same rigid velocity field, referred to the point at offset `r`.
    #[inline]
    pub fn shifted(&self, r: DVec2) -> Twist {
        Twist {
            v: self.velocity_at(r),
            omega: self.omega,
        }
    }

    /// As the paper's rate vector `(vx, vy, omega)`.
    pub fn to_array(&self) -> [f64; 3] {
        [self.v.x, self.v.y, self.omega]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn compose_and_inverse_cancel() {
        let a = Pose::new(1.0, -2.0, 0.7);
        let b = Pose::new(0.3, 0.4, -1.9);
        let c = a.compose(&b).compose(&b.inverse());
        assert_relative_eq!(c.p.x, a.p.x, epsilon = 1e-14);
        assert_relative_eq!(c.p.y, a.p.y, epsilon = 1e-14);
        assert_relative_eq!(c.theta, a.theta, epsilon = 1e-14);
        let i = a.compose(&a.inverse());
        assert!(i.p.length() < 1e-14 && i.theta.abs() < 1e-14);
    }

    #[test]
    fn point_velocity_matches_finite_difference() {
        // A body spinning CCW about its reference point: a point on +X moves towards +Y.
        let tw = Twist::new(0.1, -0.2, 0.5);
        let r = DVec2::new(0.3, 0.1);
        let h = 1e-6;
        let p = |t: f64| tw.v * t + rotate(tw.omega * t, r);
        let fd = (p(h) - p(-h)) / (2.0 * h);
        let v = tw.velocity_at(r);
        assert_relative_eq!(fd.x, v.x, epsilon = 1e-9);
        assert_relative_eq!(fd.y, v.y, epsilon = 1e-9);
    }

    #[test]
    fn wrap_angle_range() {
        for k in -20..20 {
            let a = k as f64 * 0.77;
            let w = wrap_angle(a);
            assert!(w > -std::f64::consts::PI - 1e-12 && w <= std::f64::consts::PI);
            assert_relative_eq!(w.sin(), a.sin(), epsilon = 1e-12);
            assert_relative_eq!(w.cos(), a.cos(), epsilon = 1e-12);
        }
    }
}
