//! Joint order of a policy, mapped by name to the robot's SDK order.

use dribble_hal::{JOINT_COUNT, RobotSpec};

/// The permutation between a policy's joint order and the robot's SDK order, built from joint
/// names (never from an assumed convention): `policy[i]` is `sdk[policy_to_sdk[i]]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct JointMap {
    /// SDK index of each policy joint.
    pub policy_to_sdk: [usize; JOINT_COUNT],
    /// Policy index of each SDK joint.
    pub sdk_to_policy: [usize; JOINT_COUNT],
}

impl JointMap {
    /// Map `policy_order` (joint names) onto `robot`'s joints.
    pub fn by_name(policy_order: &[String], robot: &RobotSpec) -> Result<Self, String> {
        if policy_order.len() != JOINT_COUNT {
            return Err(format!(
                "{} joint names, the {} has {JOINT_COUNT}",
                policy_order.len(),
                robot.kind
            ));
        }
        let mut policy_to_sdk = [0; JOINT_COUNT];
        let mut sdk_to_policy = [usize::MAX; JOINT_COUNT];
        for (i, name) in policy_order.iter().enumerate() {
            let sdk = robot.joint_index(name).ok_or_else(|| {
                format!(
                    "unknown joint '{name}'; the {} has {}",
                    robot.kind,
                    robot.joint_names.join(", ")
                )
            })?;
            if sdk_to_policy[sdk] != usize::MAX {
                return Err(format!("joint '{name}' is listed twice"));
            }
            policy_to_sdk[i] = sdk;
            sdk_to_policy[sdk] = i;
        }
        Ok(Self {
            policy_to_sdk,
            sdk_to_policy,
        })
    }

    /// Reorder SDK-order values into policy order.
    pub fn to_policy<T: Copy>(&self, sdk: &[T; JOINT_COUNT]) -> [T; JOINT_COUNT] {
        core::array::from_fn(|i| sdk[self.policy_to_sdk[i]])
    }

    /// Reorder policy-order values into SDK order.
    pub fn to_sdk<T: Copy>(&self, policy: &[T; JOINT_COUNT]) -> [T; JOINT_COUNT] {
        core::array::from_fn(|i| policy[self.sdk_to_policy[i]])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dribble_hal::robot::GO2;

    /// Isaac Gym / legged_gym order (FL, FR, RL, RR).
    pub(crate) fn isaac_order() -> Vec<String> {
        ["FL", "FR", "RL", "RR"]
            .iter()
            .flat_map(|leg| ["hip", "thigh", "calf"].map(|j| format!("{leg}_{j}_joint")))
            .collect()
    }

    #[test]
    fn isaac_gym_order_on_sdk_robot_is_the_walk_these_ways_permutation() {
        let map = JointMap::by_name(&isaac_order(), &GO2).unwrap();
        let p = [3, 4, 5, 0, 1, 2, 9, 10, 11, 6, 7, 8];
        assert_eq!(map.policy_to_sdk, p);
        assert_eq!(map.sdk_to_policy, p);
        let sdk: [usize; 12] = core::array::from_fn(|i| i * 10);
        let policy = map.to_policy(&sdk);
        assert_eq!(policy, [30, 40, 50, 0, 10, 20, 90, 100, 110, 60, 70, 80]);
        assert_eq!(map.to_sdk(&policy), sdk);
    }

    #[test]
    fn sdk_order_is_identity_and_bad_names_are_named() {
        let sdk: Vec<String> = GO2.joint_names.iter().map(|s| s.to_string()).collect();
        let map = JointMap::by_name(&sdk, &GO2).unwrap();
        assert_eq!(map.policy_to_sdk, core::array::from_fn(|i| i));
        let mut bad = sdk.clone();
        bad[4] = "FL_knee_joint".into();
        let err = JointMap::by_name(&bad, &GO2).unwrap_err();
        assert!(err.starts_with("unknown joint 'FL_knee_joint'"), "{err}");
        let mut dup = sdk;
        dup[4] = "FR_hip_joint".into();
        assert_eq!(
            JointMap::by_name(&dup, &GO2).unwrap_err(),
            "joint 'FR_hip_joint' is listed twice"
        );
    }
}
