//! Round trips and definitions of the types rosbags does not have (services, the action).
#![allow(clippy::unwrap_used)]

use saner_shared::ros::builtin_interfaces::{Duration, Time};
use saner_shared::ros::control_msgs::{
    FollowJointTrajectoryFeedback, FollowJointTrajectoryGoal, FollowJointTrajectoryResult,
    JointComponentTolerance, JointTolerance,
};
use saner_shared::ros::std_srvs::{TriggerRequest, TriggerResponse};
use saner_shared::ros::trajectory_msgs::{JointTrajectory, JointTrajectoryPoint};
use saner_shared::ros::{RosMessage, decode, encode};

#[test]
fn trigger_request_is_one_byte() {
    let bytes = encode(&TriggerRequest::default()).unwrap();
    assert_eq!(bytes, [0, 1, 0, 0, 0]);
    assert_eq!(
        decode::<TriggerRequest>(&bytes).unwrap(),
        TriggerRequest::default()
    );
    let response = TriggerResponse {
        success: true,
        message: "ok".into(),
    };
    let bytes = encode(&response).unwrap();
    // bool, 3 bytes of padding, length 3, "ok\0".
    assert_eq!(bytes, [0, 1, 0, 0, 1, 0, 0, 0, 3, 0, 0, 0, b'o', b'k', 0]);
    assert_eq!(decode::<TriggerResponse>(&bytes).unwrap(), response);
    assert_eq!(TriggerRequest::TYPE, "std_srvs/srv/Trigger_Request");
}

#[test]
fn follow_joint_trajectory_round_trips() {
    let goal = FollowJointTrajectoryGoal {
        trajectory: JointTrajectory {
            joint_names: vec!["joint_lift".into()],
            points: vec![JointTrajectoryPoint {
                positions: vec![0.7],
                time_from_start: Duration { sec: 1, nanosec: 0 },
                ..Default::default()
            }],
            ..Default::default()
        },
        path_tolerance: vec![JointTolerance {
            name: "joint_lift".into(),
            position: 0.01,
            ..Default::default()
        }],
        component_goal_tolerance: vec![JointComponentTolerance {
            joint_name: "position".into(),
            component: JointComponentTolerance::ROTATION,
            position: 0.1,
            ..Default::default()
        }],
        goal_time_tolerance: Duration { sec: 0, nanosec: 5 },
        ..Default::default()
    };
    assert_eq!(
        decode::<FollowJointTrajectoryGoal>(&encode(&goal).unwrap()).unwrap(),
        goal
    );
    let result = FollowJointTrajectoryResult {
        error_code: FollowJointTrajectoryResult::INVALID_JOINTS,
        error_string: "no joint_arm".into(),
    };
    assert_eq!(
        decode::<FollowJointTrajectoryResult>(&encode(&result).unwrap()).unwrap(),
        result
    );
    let feedback = FollowJointTrajectoryFeedback {
        joint_names: vec!["a".into()],
        multi_dof_joint_names: vec!["position".into()],
        ..Default::default()
    };
    assert_eq!(
        decode::<FollowJointTrajectoryFeedback>(&encode(&feedback).unwrap()).unwrap(),
        feedback
    );
}

#[test]
fn action_definition_lists_every_nested_type_once() {
    let text = FollowJointTrajectoryGoal::definition();
    let sections: Vec<&str> = text.lines().filter_map(|l| l.strip_prefix("MSG: ")).collect();
    assert_eq!(
        sections,
        [
            "trajectory_msgs/JointTrajectory",
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "trajectory_msgs/JointTrajectoryPoint",
            "builtin_interfaces/Duration",
            "trajectory_msgs/MultiDOFJointTrajectory",
            "trajectory_msgs/MultiDOFJointTrajectoryPoint",
            "geometry_msgs/Transform",
            "geometry_msgs/Vector3",
            "geometry_msgs/Quaternion",
            "geometry_msgs/Twist",
            "control_msgs/JointTolerance",
            "control_msgs/JointComponentTolerance",
        ]
    );
    assert!(text.starts_with("trajectory_msgs/JointTrajectory trajectory\n"));
    assert!(text.contains(&format!("{}\nMSG: control_msgs/JointTolerance\n", "=".repeat(80))));
}

#[test]
fn time_conversions() {
    assert_eq!(
        Time::from_nanos(1_700_000_000_123_456_789),
        Some(Time {
            sec: 1_700_000_000,
            nanosec: 123_456_789
        })
    );
    assert_eq!(Time::from_nanos(u64::MAX), None);
    assert_eq!(Time { sec: 3, nanosec: 4 }.to_nanos(), Some(3_000_000_004));
    assert_eq!(Time { sec: -1, nanosec: 0 }.to_nanos(), None);
    assert_eq!(
        Time {
            sec: 0,
            nanosec: 1_000_000_000
        }
        .to_nanos(),
        None
    );
}
