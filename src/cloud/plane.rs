//! The plane type `n . p + d = 0` with a unit normal `n` that points up, away from the floor, so
//! that `n . p + d` is a point's height above the floor and `d` the camera's height.

use glam::{Mat3, Vec3};

/// A plane `normal . p + d = 0`; `normal` is unit length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Unit normal pointing up (away from the floor).
    pub normal: Vec3,
    /// Offset: the height of the frame's origin above the plane, metres.
    pub d: f32,
}

impl Plane {
    /// Signed distance of `p` (positive on the side the normal points to).
    #[inline]
    pub fn height(&self, p: Vec3) -> f32 {
        self.normal.dot(p) + self.d
    }

    /// The plane through three points with its normal oriented towards `up`; `None` when the
    /// points are (nearly) collinear.
    pub fn from_points(a: Vec3, b: Vec3, c: Vec3, up: Vec3) -> Option<Self> {
        let n = (b - a).cross(c - a);
        let len = n.length();
        if len.is_nan() || len <= 1e-9 {
            return None;
        }
        let mut n = n / len;
        if n.dot(up) < 0.0 {
            n = -n;
        }
        Some(Self {
            normal: n,
            d: -n.dot(a),
        })
    }

    /// Express the plane in the frame `b` given `b_from_a` (a rotation): the same physical plane.
    pub fn rotated(&self, b_from_a: Mat3) -> Self {
        Self {
            normal: (b_from_a * self.normal).normalize_or_zero(),
            d: self.d,
        }
    }

    /// Angle between this plane's normal and `dir` (unit), degrees.
    pub fn angle_to_deg(&self, dir: Vec3) -> f32 {
        self.normal.dot(dir).clamp(-1.0, 1.0).acos().to_degrees()
    }

    /// Whether normal and offset are finite and the normal is unit length.
    pub fn is_valid(&self) -> bool {
        self.normal.is_finite() && self.d.is_finite() && (self.normal.length() - 1.0).abs() < 1e-3
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_points_give_oriented_plane() {
        // Floor 1 m below a camera whose y axis points down.
        let up = Vec3::new(0.0, -1.0, 0.0);
        let p = Plane::from_points(
            Vec3::new(0.0, 1.0, 1.0),
            Vec3::new(1.0, 1.0, 2.0),
            Vec3::new(-1.0, 1.0, 3.0),
            up,
        )
        .expect("plane");
        assert!((p.normal - up).length() < 1e-6);
        assert!((p.d - 1.0).abs() < 1e-6);
        assert!((p.height(Vec3::new(0.0, 0.5, 1.0)) - 0.5).abs() < 1e-6);
        assert!(Plane::from_points(Vec3::ZERO, Vec3::X, 2.0 * Vec3::X, up).is_none());
    }
}
