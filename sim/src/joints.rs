//! The NAO's 24 modelled joints (hands left out), in one canonical order.
//!
//! Every per-joint array in the simulator (`[f64; NUM_JOINTS]`) is indexed by [`Joint`].
//! `RHipYawPitch` is coupled to `LHipYawPitch` (one motor on the real robot); its command is
//! ignored and LHipYawPitch takes priority, as Aldebaran's documentation states.

use serde::{Deserialize, Serialize};

/// Number of modelled joints.
pub const NUM_JOINTS: usize = 24;

/// A NAO joint. The discriminant is the index into per-joint arrays.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[allow(missing_docs)]
pub enum Joint {
    HeadYaw = 0,
    HeadPitch,
    LShoulderPitch,
    LShoulderRoll,
    LElbowYaw,
    LElbowRoll,
    LWristYaw,
    RShoulderPitch,
    RShoulderRoll,
    RElbowYaw,
    RElbowRoll,
    RWristYaw,
    LHipYawPitch,
    LHipRoll,
    LHipPitch,
    LKneePitch,
    LAnklePitch,
    LAnkleRoll,
    RHipYawPitch,
    RHipRoll,
    RHipPitch,
    RKneePitch,
    RAnklePitch,
    RAnkleRoll,
}

/// Joint groups with separate servo gains.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointGroup {
    /// Head and arms.
    Upper,
    /// Legs.
    Leg,
}

impl Joint {
    /// All joints in canonical order.
    pub const ALL: [Joint; NUM_JOINTS] = [
        Joint::HeadYaw,
        Joint::HeadPitch,
        Joint::LShoulderPitch,
        Joint::LShoulderRoll,
        Joint::LElbowYaw,
        Joint::LElbowRoll,
        Joint::LWristYaw,
        Joint::RShoulderPitch,
        Joint::RShoulderRoll,
        Joint::RElbowYaw,
        Joint::RElbowRoll,
        Joint::RWristYaw,
        Joint::LHipYawPitch,
        Joint::LHipRoll,
        Joint::LHipPitch,
        Joint::LKneePitch,
        Joint::LAnklePitch,
        Joint::LAnkleRoll,
        Joint::RHipYawPitch,
        Joint::RHipRoll,
        Joint::RHipPitch,
        Joint::RKneePitch,
        Joint::RAnklePitch,
        Joint::RAnkleRoll,
    ];

    /// The left leg's 6 joints, hip to ankle.
    pub const LEFT_LEG: [Joint; 6] = [
        Joint::LHipYawPitch,
        Joint::LHipRoll,
        Joint::LHipPitch,
        Joint::LKneePitch,
        Joint::LAnklePitch,
        Joint::LAnkleRoll,
    ];

    /// The right leg's 6 joints, hip to ankle.
    pub const RIGHT_LEG: [Joint; 6] = [
        Joint::RHipYawPitch,
        Joint::RHipRoll,
        Joint::RHipPitch,
        Joint::RKneePitch,
        Joint::RAnklePitch,
        Joint::RAnkleRoll,
    ];

    /// The 12 leg joints, left then right.
    pub const LEGS: [Joint; 12] = {
        let mut legs = [Joint::LHipYawPitch; 12];
        let mut i = 0;
        while i < 6 {
            legs[i] = Self::LEFT_LEG[i];
            legs[i + 6] = Self::RIGHT_LEG[i];
            i += 1;
        }
        legs
    };

    /// Index into per-joint arrays.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The NAO's name for this joint (as in the URDF and in robot logs).
    pub fn name(self) -> &'static str {
        JOINT_NAMES[self as usize]
    }

    /// Looks a joint up by its NAO name.
    pub fn from_name(name: &str) -> Option<Joint> {
        JOINT_NAMES
            .iter()
            .position(|n| *n == name)
            .map(|i| Joint::ALL[i])
    }

    /// Servo group of the joint.
    pub fn group(self) -> JointGroup {
        if self.index() >= Joint::LHipYawPitch.index() {
            JointGroup::Leg
        } else {
            JointGroup::Upper
        }
    }

    /// Whether this is a leg joint.
    pub fn is_leg(self) -> bool {
        self.group() == JointGroup::Leg
    }

    /// The same joint on the other side of the body (head joints map to themselves).
    pub fn mirror(self) -> Joint {
        let name = self.name();
        let swapped = if let Some(rest) = name.strip_prefix('L') {
            format!("R{rest}")
        } else if let Some(rest) = name.strip_prefix('R') {
            format!("L{rest}")
        } else {
            return self;
        };
        Joint::from_name(&swapped).unwrap_or(self)
    }
}

const JOINT_NAMES: [&str; NUM_JOINTS] = [
    "HeadYaw",
    "HeadPitch",
    "LShoulderPitch",
    "LShoulderRoll",
    "LElbowYaw",
    "LElbowRoll",
    "LWristYaw",
    "RShoulderPitch",
    "RShoulderRoll",
    "RElbowYaw",
    "RElbowRoll",
    "RWristYaw",
    "LHipYawPitch",
    "LHipRoll",
    "LHipPitch",
    "LKneePitch",
    "LAnklePitch",
    "LAnkleRoll",
    "RHipYawPitch",
    "RHipRoll",
    "RHipPitch",
    "RKneePitch",
    "RAnklePitch",
    "RAnkleRoll",
];

/// A value per joint.
pub type JointArray = [f64; NUM_JOINTS];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_order_matches_indices() {
        for (i, j) in Joint::ALL.iter().enumerate() {
            assert_eq!(j.index(), i);
            assert_eq!(Joint::from_name(j.name()), Some(*j));
        }
        assert_eq!(Joint::from_name("LHand"), None);
    }

    #[test]
    fn mirror_swaps_sides_and_keeps_head() {
        assert_eq!(Joint::LKneePitch.mirror(), Joint::RKneePitch);
        assert_eq!(Joint::RShoulderRoll.mirror(), Joint::LShoulderRoll);
        assert_eq!(Joint::HeadYaw.mirror(), Joint::HeadYaw);
        assert!(Joint::LEGS.iter().all(|j| j.is_leg()));
        assert!(!Joint::HeadPitch.is_leg());
    }
}
