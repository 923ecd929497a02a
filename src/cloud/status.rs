//! Per-frame status flags of the ground-plane stage: expected conditions (no plane, too few
//! points, stale IMU, fallbacks used) reported as bits, never as errors or panics.

use std::fmt;

/// A set of status flags (bit set). `GroundStatus::OK` (no bit set) is a normal frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct GroundStatus(pub u32);

impl GroundStatus {
    /// Nothing to report.
    pub const OK: Self = Self(0);
    /// No plausible floor plane this frame (nothing is marked ground; the grid is not updated).
    pub const NO_PLANE: Self = Self(1 << 0);
    /// Fewer candidate points than `ground.min_candidates` survived filtering.
    pub const TOO_FEW_POINTS: Self = Self(1 << 1);
    /// The depth image holds no valid measurement at all.
    pub const NO_DEPTH: Self = Self(1 << 2);
    /// IMU samples have been seen before but the latest is older than `attitude.stale_after_ms`.
    pub const IMU_STALE: Self = Self(1 << 3);
    /// No IMU (never seen one): levelled by the previous plane or as a level camera.
    pub const IMU_MISSING: Self = Self(1 << 4);
    /// Levelled as a level camera (no IMU, no previous plane).
    pub const LEVEL_FALLBACK: Self = Self(1 << 5);
    /// Levelled with the previous frame's plane instead of the IMU.
    pub const PRIOR_LEVELLING: Self = Self(1 << 6);
    /// The previous frame's plane was kept because no acceptable new plane was found.
    pub const PRIOR_USED: Self = Self(1 << 7);
    /// A plane was rejected because it jumped too far from the previous one.
    pub const JUMP_REJECTED: Self = Self(1 << 8);
    /// A larger plane (table top, seat) was rejected because points lay below it.
    pub const HIGHER_PLANE_REJECTED: Self = Self(1 << 9);
    /// The prior was forgotten (too many frames without a plane).
    pub const PRIOR_RESET: Self = Self(1 << 10);
    /// The gravity direction was given by the caller (`--gravity`).
    pub const GRAVITY_GIVEN: Self = Self(1 << 11);
    /// Without gravity: the frame was re-levelled by its first plane and refitted
    /// (`ground.relevel_no_imu`); the plane and levelling reported are the refit's.
    pub const RELEVELLED: Self = Self(1 << 12);

    const NAMES: [(Self, &'static str); 13] = [
        (Self::NO_PLANE, "no-plane"),
        (Self::TOO_FEW_POINTS, "too-few-points"),
        (Self::NO_DEPTH, "no-depth"),
        (Self::IMU_STALE, "imu-stale"),
        (Self::IMU_MISSING, "imu-missing"),
        (Self::LEVEL_FALLBACK, "level-fallback"),
        (Self::PRIOR_LEVELLING, "prior-levelling"),
        (Self::PRIOR_USED, "prior-used"),
        (Self::JUMP_REJECTED, "jump-rejected"),
        (Self::HIGHER_PLANE_REJECTED, "higher-plane-rejected"),
        (Self::PRIOR_RESET, "prior-reset"),
        (Self::GRAVITY_GIVEN, "gravity-given"),
        (Self::RELEVELLED, "relevelled"),
    ];

    /// Whether every bit of `other` is set.
    pub fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    /// Set the bits of `other`.
    pub fn insert(&mut self, other: Self) {
        self.0 |= other.0;
    }

    /// No bit set.
    pub fn is_ok(self) -> bool {
        self.0 == 0
    }

    /// The names of the set flags (for logs and JSON), in bit order.
    pub fn names(self) -> impl Iterator<Item = &'static str> {
        Self::NAMES
            .into_iter()
            .filter(move |(f, _)| self.contains(*f))
            .map(|(_, n)| n)
    }
}

impl std::ops::BitOr for GroundStatus {
    type Output = Self;
    fn bitor(self, rhs: Self) -> Self {
        Self(self.0 | rhs.0)
    }
}

impl fmt::Display for GroundStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_ok() {
            return f.write_str("ok");
        }
        for (i, n) in self.names().enumerate() {
            if i > 0 {
                f.write_str("|")?;
            }
            f.write_str(n)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_combine_and_print() {
        let mut s = GroundStatus::OK;
        assert_eq!(s.to_string(), "ok");
        s.insert(GroundStatus::NO_PLANE);
        s.insert(GroundStatus::IMU_STALE);
        assert!(s.contains(GroundStatus::NO_PLANE));
        assert!(!s.contains(GroundStatus::PRIOR_USED));
        assert_eq!(s.to_string(), "no-plane|imu-stale");
    }
}
