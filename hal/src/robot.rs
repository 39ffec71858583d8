//! Robot specifications as data: joint names and order, limits, default pose, kinematics and
//! mass properties of the Unitree Go2 and Go1.
//!
//! Every number comes from the robots' public sources: Unitree's URDFs, the MuJoCo menagerie
//! models, and the unitree_rl_gym and walk-these-ways configs. The simulated
//! robot's MJCF is generated from this data, so the simulator and the safety limits can never
//! disagree about the robot.

#![allow(
    clippy::approx_constant,
    reason = "joint limits are the URDF's own four-decimal figures, kept as published"
)]

use crate::types::{JOINT_COUNT, JointArray};
use serde::{Deserialize, Serialize};

/// The robots this runtime knows (the default: the Go2 the product is built for).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RobotKind {
    /// Unitree Go2.
    #[default]
    Go2,
    /// Unitree Go1.
    Go1,
}

impl RobotKind {
    /// The specification of this robot.
    pub fn spec(self) -> &'static RobotSpec {
        match self {
            RobotKind::Go2 => &GO2,
            RobotKind::Go1 => &GO1,
        }
    }

    /// The lowercase name used in configs and manifests (`go2`, `go1`).
    pub fn name(self) -> &'static str {
        match self {
            RobotKind::Go2 => "go2",
            RobotKind::Go1 => "go1",
        }
    }

    /// Parse `go2` / `go1`.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "go2" => Some(RobotKind::Go2),
            "go1" => Some(RobotKind::Go1),
            _ => None,
        }
    }
}

impl std::fmt::Display for RobotKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Leg prefixes in SDK order.
pub const LEG_NAMES: [&str; 4] = ["FR", "FL", "RR", "RL"];

/// Joint names in SDK order (`FR_hip_joint`, `FR_thigh_joint`, `FR_calf_joint`, `FL_hip_joint`,
/// …), the names used by the URDF and MJCF descriptions and by skill manifests.
pub const SDK_JOINT_NAMES: [&str; JOINT_COUNT] = [
    "FR_hip_joint",
    "FR_thigh_joint",
    "FR_calf_joint",
    "FL_hip_joint",
    "FL_thigh_joint",
    "FL_calf_joint",
    "RR_hip_joint",
    "RR_thigh_joint",
    "RR_calf_joint",
    "RL_hip_joint",
    "RL_thigh_joint",
    "RL_calf_joint",
];

/// Mass properties of one rigid body: mass, centre of mass and principal inertia.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertial {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Centre of mass in the body frame, m (for the left/front variant; mirrored per leg).
    pub com_m: [f64; 3],
    /// Orientation of the principal axes (w, x, y, z).
    pub principal_axes_wxyz: [f64; 4],
    /// Principal moments of inertia, kg·m².
    pub principal_inertia_kg_m2: [f64; 3],
}

/// Everything the runtime and the simulator need to know about one robot.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotSpec {
    /// Which robot.
    pub kind: RobotKind,
    /// Joint names in SDK order.
    pub joint_names: [&'static str; JOINT_COUNT],
    /// Lower joint position limit, rad.
    pub position_min_rad: JointArray,
    /// Upper joint position limit, rad.
    pub position_max_rad: JointArray,
    /// Torque bound the safety layer enforces, N·m (the lower of the published figures).
    pub torque_limit_nm: JointArray,
    /// Peak torque of the actuators as simulated, N·m.
    pub actuator_peak_torque_nm: JointArray,
    /// Joint velocity limit, rad/s.
    pub velocity_limit_rad_s: JointArray,
    /// The legged_gym default pose (action = 0 target), rad, SDK order.
    pub default_position_rad: JointArray,
    /// A crouched pose with the base resting low, rad, SDK order: stand-up starts near it.
    pub crouch_position_rad: JointArray,
    /// Hip (abduction) joint origins in the base frame, m, per leg in SDK order.
    pub hip_origin_m: [[f64; 3]; 4],
    /// Thigh joint origin in the hip frame (y for a left leg; negated for right legs), m.
    pub thigh_offset_y_m: f64,
    /// Thigh length (thigh joint to calf joint, along −z), m.
    pub thigh_length_m: f64,
    /// Calf length (calf joint to foot centre, along −z), m.
    pub calf_length_m: f64,
    /// Foot collision sphere radius, m.
    pub foot_radius_m: f64,
    /// Base collision box full size (x, y, z), m.
    pub base_box_m: [f64; 3],
    /// IMU position in the base frame, m.
    pub imu_position_m: [f64; 3],
    /// Base link mass properties.
    pub base: Inertial,
    /// Hip link (left-front variant).
    pub hip: Inertial,
    /// Thigh link (left variant).
    pub thigh: Inertial,
    /// Calf link including the foot (left variant).
    pub calf: Inertial,
    /// Joint armature (reflected rotor inertia), kg·m².
    pub armature_kg_m2: f64,
    /// Joint viscous damping, N·m·s/rad.
    pub joint_damping_nm_s_rad: f64,
    /// Joint dry friction, N·m.
    pub joint_friction_nm: f64,
}

impl RobotSpec {
    /// Total mass, kg.
    pub fn total_mass_kg(&self) -> f64 {
        self.base.mass_kg + 4.0 * (self.hip.mass_kg + self.thigh.mass_kg + self.calf.mass_kg)
    }

    /// Index of the joint named `name` in SDK order.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joint_names.iter().position(|n| *n == name)
    }

    /// Clamp joint targets to the position limits.
    pub fn clamp_position(&self, position_rad: &JointArray) -> JointArray {
        core::array::from_fn(|i| {
            position_rad[i].clamp(self.position_min_rad[i], self.position_max_rad[i])
        })
    }
}

/// One value per joint type, repeated for the four legs.
const fn per_leg(hip: f64, thigh: f64, calf: f64) -> JointArray {
    [
        hip, thigh, calf, hip, thigh, calf, hip, thigh, calf, hip, thigh, calf,
    ]
}

/// Front and rear thighs can differ (Go2); right hips mirror left ones.
const fn legs(
    front_right: [f64; 3],
    front_left: [f64; 3],
    rear_right: [f64; 3],
    rear_left: [f64; 3],
) -> JointArray {
    [
        front_right[0],
        front_right[1],
        front_right[2],
        front_left[0],
        front_left[1],
        front_left[2],
        rear_right[0],
        rear_right[1],
        rear_right[2],
        rear_left[0],
        rear_left[1],
        rear_left[2],
    ]
}

/// The legged_gym / walk-these-ways default pose shared by both robots.
const LEGGED_GYM_DEFAULT: JointArray = legs(
    [-0.1, 0.8, -1.5],
    [0.1, 0.8, -1.5],
    [-0.1, 1.0, -1.5],
    [0.1, 1.0, -1.5],
);

/// Unitree's SDK2 stand example, crouched target (`_targetPos_1`), SDK order.
const CROUCH: JointArray = legs(
    [0.0, 1.36, -2.65],
    [0.0, 1.36, -2.65],
    [-0.2, 1.36, -2.65],
    [0.2, 1.36, -2.65],
);

/// Unitree Go2: URDF limits and kinematics (unitree_rl_gym / unitree_ros), MJCF mass properties
/// (MuJoCo menagerie, identical to unitree_mujoco).
pub static GO2: RobotSpec = RobotSpec {
    kind: RobotKind::Go2,
    joint_names: SDK_JOINT_NAMES,
    position_min_rad: legs(
        [-1.0472, -1.5708, -2.7227],
        [-1.0472, -1.5708, -2.7227],
        [-1.0472, -0.5236, -2.7227],
        [-1.0472, -0.5236, -2.7227],
    ),
    position_max_rad: legs(
        [1.0472, 3.4907, -0.83776],
        [1.0472, 3.4907, -0.83776],
        [1.0472, 4.5379, -0.83776],
        [1.0472, 4.5379, -0.83776],
    ),
    // URDF effort; the knee's 35.55 is the lower of the two published figures (the MuJoCo
    // models use 45.43 as the actuator peak).
    torque_limit_nm: per_leg(23.7, 23.7, 35.55),
    actuator_peak_torque_nm: per_leg(23.7, 23.7, 45.43),
    velocity_limit_rad_s: per_leg(30.1, 30.1, 20.07),
    default_position_rad: LEGGED_GYM_DEFAULT,
    crouch_position_rad: CROUCH,
    hip_origin_m: [
        [0.1934, -0.0465, 0.0],
        [0.1934, 0.0465, 0.0],
        [-0.1934, -0.0465, 0.0],
        [-0.1934, 0.0465, 0.0],
    ],
    thigh_offset_y_m: 0.0955,
    thigh_length_m: 0.213,
    calf_length_m: 0.213,
    foot_radius_m: 0.022,
    base_box_m: [0.3762, 0.0935, 0.114],
    imu_position_m: [-0.02557, 0.0, 0.04232],
    base: Inertial {
        mass_kg: 6.921,
        com_m: [0.021112, 0.0, -0.005366],
        principal_axes_wxyz: [-0.000543471, 0.713435, -0.00173769, 0.700719],
        principal_inertia_kg_m2: [0.107027, 0.0980771, 0.0244531],
    },
    hip: Inertial {
        mass_kg: 0.678,
        com_m: [-0.0054, 0.00194, -0.000105],
        principal_axes_wxyz: [0.497014, 0.499245, 0.505462, 0.498237],
        principal_inertia_kg_m2: [0.00088403, 0.000596003, 0.000479967],
    },
    thigh: Inertial {
        mass_kg: 1.152,
        com_m: [-0.00374, -0.0223, -0.0327],
        principal_axes_wxyz: [0.829533, 0.0847635, -0.0200632, 0.551623],
        principal_inertia_kg_m2: [0.00594973, 0.00584149, 0.000878787],
    },
    calf: Inertial {
        mass_kg: 0.241352,
        com_m: [0.00629595, -0.000622121, -0.141417],
        principal_axes_wxyz: [0.710672, 0.00154099, -0.00450087, 0.703508],
        principal_inertia_kg_m2: [0.0014901, 0.00146356, 5.31397e-05],
    },
    armature_kg_m2: 0.01,
    joint_damping_nm_s_rad: 0.1,
    joint_friction_nm: 0.2,
};

/// Unitree Go1: walk-these-ways / unitree_ros URDF limits and kinematics, MuJoCo menagerie mass
/// properties and actuator limits (23.7 / 23.7 / 35.55 N·m).
pub static GO1: RobotSpec = RobotSpec {
    kind: RobotKind::Go1,
    joint_names: SDK_JOINT_NAMES,
    position_min_rad: per_leg(-0.802851, -1.0472, -2.69653),
    position_max_rad: per_leg(0.802851, 4.18879, -0.91630),
    torque_limit_nm: per_leg(23.7, 23.7, 35.55),
    actuator_peak_torque_nm: per_leg(23.7, 23.7, 35.55),
    velocity_limit_rad_s: per_leg(21.0, 21.0, 21.0),
    default_position_rad: LEGGED_GYM_DEFAULT,
    crouch_position_rad: CROUCH,
    hip_origin_m: [
        [0.1881, -0.04675, 0.0],
        [0.1881, 0.04675, 0.0],
        [-0.1881, -0.04675, 0.0],
        [-0.1881, 0.04675, 0.0],
    ],
    thigh_offset_y_m: 0.08,
    thigh_length_m: 0.213,
    calf_length_m: 0.213,
    foot_radius_m: 0.023,
    base_box_m: [0.3762, 0.0935, 0.114],
    imu_position_m: [-0.01592, -0.06659, -0.00617],
    base: Inertial {
        mass_kg: 5.204,
        com_m: [0.0223, 0.002, -0.0005],
        principal_axes_wxyz: [-0.00342088, 0.705204, 0.000106698, 0.708996],
        principal_inertia_kg_m2: [0.0716565, 0.0630105, 0.0168101],
    },
    hip: Inertial {
        mass_kg: 0.68,
        com_m: [-0.0049166, -0.00762615, -8.865e-05],
        principal_axes_wxyz: [0.482891, 0.495027, 0.514169, 0.507341],
        principal_inertia_kg_m2: [0.000734064, 0.000468438, 0.000398719],
    },
    thigh: Inertial {
        mass_kg: 1.009,
        com_m: [-0.00304722, -0.019315, -0.0305004],
        principal_axes_wxyz: [0.753383, 0.0775126, -0.0272313, 0.65243],
        principal_inertia_kg_m2: [0.00478717, 0.00460903, 0.000709268],
    },
    calf: Inertial {
        mass_kg: 0.195862,
        com_m: [0.00429862, 0.000976676, -0.146197],
        principal_axes_wxyz: [0.691246, 0.00357467, 0.00511118, 0.722592],
        principal_inertia_kg_m2: [0.00149767, 0.00148468, 3.58427e-05],
    },
    armature_kg_m2: 0.01,
    joint_damping_nm_s_rad: 0.1,
    joint_friction_nm: 0.2,
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn total_masses_match_the_reference_models() {
        // The MuJoCo menagerie MJCF totals: 15.206 kg and 12.743 kg.
        assert!(
            (GO2.total_mass_kg() - 15.206).abs() < 1e-3,
            "{}",
            GO2.total_mass_kg()
        );
        assert!(
            (GO1.total_mass_kg() - 12.743).abs() < 1e-3,
            "{}",
            GO1.total_mass_kg()
        );
    }

    #[test]
    fn default_pose_in_sdk_order_matches_the_crc_test_vector() {
        // `B_default_pose` of hal/unitree/tests/data/lowcmd_vectors.json, motors 0..11.
        let expected = [
            -0.1, 0.8, -1.5, 0.1, 0.8, -1.5, -0.1, 1.0, -1.5, 0.1, 1.0, -1.5,
        ];
        assert_eq!(GO2.default_position_rad, expected);
        for spec in [&GO2, &GO1] {
            assert_eq!(
                spec.clamp_position(&spec.default_position_rad),
                spec.default_position_rad
            );
        }
    }

    #[test]
    fn joint_names_are_sdk_order() {
        assert_eq!(GO2.joint_index("FR_hip_joint"), Some(0));
        assert_eq!(GO2.joint_index("FL_calf_joint"), Some(5));
        assert_eq!(GO2.joint_index("RL_thigh_joint"), Some(10));
        assert_eq!(GO2.joint_index("nope"), None);
    }
}
