//! `control_msgs` as in its `humble` branch (4.8): the `FollowJointTrajectory` action the
//! Stretch driver serves, with the multi-DOF trajectory and the component tolerances (the
//! Foxy-era layout lacked them; a field-list mismatch silently garbles CDR).

use crate::ros::builtin_interfaces::Duration;
use crate::ros::schema::ros_message;
use crate::ros::std_msgs::Header;
use crate::ros::trajectory_msgs::{
    JointTrajectory, JointTrajectoryPoint, MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint,
};
use serde::{Deserialize, Serialize};

/// `control_msgs/msg/JointTolerance`. Zero means the server's default, negative no limit.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointTolerance {
    pub name: String,
    pub position: f64,
    pub velocity: f64,
    pub acceleration: f64,
}
ros_message!(
    JointTolerance,
    "control_msgs/msg/JointTolerance",
    "string name\nfloat64 position\nfloat64 velocity\nfloat64 acceleration\n",
    []
);

/// `control_msgs/msg/JointComponentTolerance`: a tolerance on one component of a multi-DOF joint.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointComponentTolerance {
    pub joint_name: String,
    /// One of the `JointComponentTolerance::*` constants.
    pub component: u16,
    pub position: f64,
    pub velocity: f64,
    pub acceleration: f64,
}
ros_message!(
    JointComponentTolerance,
    "control_msgs/msg/JointComponentTolerance",
    "uint16 X_AXIS=1\nuint16 Y_AXIS=2\nuint16 Z_AXIS=3\nuint16 TRANSLATION=4\nuint16 ROTATION=5\nstring joint_name\nuint16 component\nfloat64 position\nfloat64 velocity\nfloat64 acceleration\n",
    []
);

impl JointComponentTolerance {
    pub const X_AXIS: u16 = 1;
    pub const Y_AXIS: u16 = 2;
    pub const Z_AXIS: u16 = 3;
    pub const TRANSLATION: u16 = 4;
    pub const ROTATION: u16 = 5;
}

/// `control_msgs/action/FollowJointTrajectory_Goal`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FollowJointTrajectoryGoal {
    pub trajectory: JointTrajectory,
    pub multi_dof_trajectory: MultiDOFJointTrajectory,
    pub path_tolerance: Vec<JointTolerance>,
    pub component_path_tolerance: Vec<JointComponentTolerance>,
    pub goal_tolerance: Vec<JointTolerance>,
    pub component_goal_tolerance: Vec<JointComponentTolerance>,
    pub goal_time_tolerance: Duration,
}
ros_message!(
    FollowJointTrajectoryGoal,
    "control_msgs/action/FollowJointTrajectory_Goal",
    "trajectory_msgs/JointTrajectory trajectory\ntrajectory_msgs/MultiDOFJointTrajectory multi_dof_trajectory\ncontrol_msgs/JointTolerance[] path_tolerance\ncontrol_msgs/JointComponentTolerance[] component_path_tolerance\ncontrol_msgs/JointTolerance[] goal_tolerance\ncontrol_msgs/JointComponentTolerance[] component_goal_tolerance\nbuiltin_interfaces/Duration goal_time_tolerance\n",
    [
        JointTrajectory,
        MultiDOFJointTrajectory,
        JointTolerance,
        JointComponentTolerance,
        Duration
    ]
);

/// `control_msgs/action/FollowJointTrajectory_Result`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct FollowJointTrajectoryResult {
    /// One of the `FollowJointTrajectoryResult::*` codes (the Stretch driver also sends -100,
    /// "hardware failed to start trajectory").
    pub error_code: i32,
    pub error_string: String,
}
ros_message!(
    FollowJointTrajectoryResult,
    "control_msgs/action/FollowJointTrajectory_Result",
    "int32 SUCCESSFUL=0\nint32 INVALID_GOAL=-1\nint32 INVALID_JOINTS=-2\nint32 OLD_HEADER_TIMESTAMP=-3\nint32 PATH_TOLERANCE_VIOLATED=-4\nint32 GOAL_TOLERANCE_VIOLATED=-5\nint32 error_code\nstring error_string\n",
    []
);

impl FollowJointTrajectoryResult {
    pub const SUCCESSFUL: i32 = 0;
    pub const INVALID_GOAL: i32 = -1;
    pub const INVALID_JOINTS: i32 = -2;
    pub const OLD_HEADER_TIMESTAMP: i32 = -3;
    pub const PATH_TOLERANCE_VIOLATED: i32 = -4;
    pub const GOAL_TOLERANCE_VIOLATED: i32 = -5;
}

/// `control_msgs/action/FollowJointTrajectory_Feedback`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FollowJointTrajectoryFeedback {
    pub header: Header,
    pub joint_names: Vec<String>,
    pub desired: JointTrajectoryPoint,
    pub actual: JointTrajectoryPoint,
    pub error: JointTrajectoryPoint,
    pub multi_dof_joint_names: Vec<String>,
    pub multi_dof_desired: MultiDOFJointTrajectoryPoint,
    pub multi_dof_actual: MultiDOFJointTrajectoryPoint,
    pub multi_dof_error: MultiDOFJointTrajectoryPoint,
}
ros_message!(
    FollowJointTrajectoryFeedback,
    "control_msgs/action/FollowJointTrajectory_Feedback",
    "std_msgs/Header header\nstring[] joint_names\ntrajectory_msgs/JointTrajectoryPoint desired\ntrajectory_msgs/JointTrajectoryPoint actual\ntrajectory_msgs/JointTrajectoryPoint error\nstring[] multi_dof_joint_names\ntrajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_desired\ntrajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_actual\ntrajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_error\n",
    [Header, JointTrajectoryPoint, MultiDOFJointTrajectoryPoint]
);
