//! FollowJointTrajectory goals read as the Stretch driver reads them: its joint names, its
//! modes, its error codes.

use saner_shared::ros::control_msgs::{FollowJointTrajectoryGoal, FollowJointTrajectoryResult};

/// The driver's modes (stretch.md §9.3); goals run only in position mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Mode {
    Position,
    Navigation,
    Trajectory,
}

impl Mode {
    pub(super) fn name(self) -> &'static str {
        match self {
            Self::Position => "position",
            Self::Navigation => "navigation",
            Self::Trajectory => "trajectory",
        }
    }
}

/// What one trajectory point asks of each value of [`StretchJoints::to_array`]; `None` keeps
/// the joint where it is.
pub type PointTargets = [Option<f64>; 8];

/// The targets of every point of a goal, as the driver's position mode reads joint names
/// (stretch.md §9.2), or the result code and text it answers a bad goal with.
pub fn goal_targets(goal: &FollowJointTrajectoryGoal) -> Result<Vec<PointTargets>, (i32, String)> {
    let invalid_joints = |s: String| (FollowJointTrajectoryResult::INVALID_JOINTS, s);
    let invalid_goal = |s: String| (FollowJointTrajectoryResult::INVALID_GOAL, s);
    let trajectory = &goal.trajectory;
    if trajectory.points.is_empty() {
        return Err(invalid_goal("the trajectory has no points".into()));
    }
    if !goal.multi_dof_trajectory.joint_names.is_empty() {
        return Err(invalid_joints(
            "the simulated base does not move (multi_dof_trajectory)".into(),
        ));
    }
    let names = &trajectory.joint_names;
    if names.is_empty() {
        return Err(invalid_joints("the trajectory names no joints".into()));
    }
    let has = |n: &str| names.iter().any(|x| x == n);
    if has("joint_arm") && has("wrist_extension") {
        return Err(invalid_joints("joint_arm and wrist_extension together".into()));
    }
    let segments = ["joint_arm_l0", "joint_arm_l1", "joint_arm_l2", "joint_arm_l3"];
    let segment_count = segments.iter().filter(|s| has(s)).count();
    if segment_count != 0 && segment_count != 4 {
        return Err(invalid_joints(
            "the arm's segments must be given all four or none".into(),
        ));
    }
    if segment_count == 4 && (has("joint_arm") || has("wrist_extension")) {
        return Err(invalid_joints(
            "the arm given both by segments and as a whole".into(),
        ));
    }
    let fingers = [
        "joint_gripper_finger_left",
        "joint_gripper_finger_right",
        "gripper_aperture",
    ];
    if fingers.iter().filter(|f| has(f)).count() > 1 {
        return Err(invalid_joints("more than one gripper joint".into()));
    }
    let mut seen = std::collections::HashSet::new();
    for name in names {
        if !seen.insert(name) {
            return Err(invalid_joints(format!("{name} given twice")));
        }
    }
    let mut points = Vec::with_capacity(trajectory.points.len());
    for (p, point) in trajectory.points.iter().enumerate() {
        if point.positions.len() != names.len() {
            return Err(invalid_goal(format!(
                "point {p} has {} positions for {} joints",
                point.positions.len(),
                names.len()
            )));
        }
        let mut targets: PointTargets = [None; 8];
        let mut arm_sum = 0.0;
        for (name, &value) in names.iter().zip(&point.positions) {
            if !value.is_finite() {
                return Err(invalid_goal(format!("point {p}: {name} is {value}")));
            }
            let slot = match name.as_str() {
                "joint_lift" => 0,
                "joint_arm" | "wrist_extension" => 1,
                n if segments.contains(&n) => {
                    arm_sum += value;
                    continue;
                }
                "joint_wrist_yaw" => 2,
                "joint_wrist_pitch" => 3,
                "joint_wrist_roll" => 4,
                "joint_gripper_finger_left" | "joint_gripper_finger_right" => 5,
                "gripper_aperture" => {
                    return Err(invalid_joints(
                        "gripper_aperture is not simulated: give the finger angle".into(),
                    ));
                }
                "joint_head_pan" => 6,
                "joint_head_tilt" => 7,
                "translate_mobile_base" | "rotate_mobile_base" => {
                    return Err(invalid_joints(format!(
                        "{name}: the simulated base does not move"
                    )));
                }
                other => return Err(invalid_joints(format!("no command group for joint {other}"))),
            };
            targets[slot] = Some(value);
        }
        if segment_count == 4 {
            targets[1] = Some(arm_sum);
        }
        points.push(targets);
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use saner_shared::ros::trajectory_msgs::{JointTrajectory, JointTrajectoryPoint};

    fn goal(names: &[&str], points: &[&[f64]]) -> FollowJointTrajectoryGoal {
        FollowJointTrajectoryGoal {
            trajectory: JointTrajectory {
                joint_names: names.iter().map(|n| (*n).to_owned()).collect(),
                points: points
                    .iter()
                    .map(|p| JointTrajectoryPoint {
                        positions: p.to_vec(),
                        ..JointTrajectoryPoint::default()
                    })
                    .collect(),
                ..JointTrajectory::default()
            },
            ..FollowJointTrajectoryGoal::default()
        }
    }

    #[test]
    fn joint_names_are_read_as_the_position_mode_driver_reads_them() {
        let t = goal_targets(&goal(
            &["joint_lift", "joint_arm", "joint_gripper_finger_right"],
            &[&[0.5, 0.2, 0.1]],
        ))
        .unwrap();
        assert_eq!(
            t,
            vec![[Some(0.5), Some(0.2), None, None, None, Some(0.1), None, None]]
        );
        let segments = goal(
            &[
                "joint_arm_l0",
                "joint_arm_l1",
                "joint_arm_l2",
                "joint_arm_l3",
                "joint_head_tilt",
            ],
            &[&[0.1, 0.1, 0.1, 0.05, -0.5], &[0.0, 0.0, 0.0, 0.0, 0.0]],
        );
        let t = goal_targets(&segments).unwrap();
        assert_eq!(t.len(), 2);
        assert!((t[0][1].unwrap() - 0.35).abs() < 1e-12);
        assert_eq!(t[0][7], Some(-0.5));
    }

    #[test]
    fn bad_goals_get_the_drivers_error_codes() {
        let joints = FollowJointTrajectoryResult::INVALID_JOINTS;
        let invalid = FollowJointTrajectoryResult::INVALID_GOAL;
        for (g, code) in [
            (goal(&["joint_arm", "wrist_extension"], &[&[0.1, 0.1]]), joints),
            (goal(&["joint_arm_l0", "joint_arm_l1"], &[&[0.1, 0.1]]), joints),
            (
                goal(&["joint_gripper_finger_left", "gripper_aperture"], &[&[0.1, 0.1]]),
                joints,
            ),
            (goal(&["joint_lift", "joint_lift"], &[&[0.1, 0.1]]), joints),
            (goal(&["translate_mobile_base"], &[&[0.1]]), joints),
            (goal(&["joint_elbow"], &[&[0.1]]), joints),
            (goal(&["joint_lift"], &[]), invalid),
            (goal(&["joint_lift"], &[&[0.1, 0.2]]), invalid),
            (goal(&["joint_lift"], &[&[f64::NAN]]), invalid),
        ] {
            let (c, text) = goal_targets(&g).unwrap_err();
            assert_eq!(c, code, "{text}");
        }
    }
}
