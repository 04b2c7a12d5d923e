//! The agent's side of ROS 2: a [`Robot`] whose observations come from the Stretch driver's
//! and the RealSense node's topics, and whose motions are FollowJointTrajectory goals.
//!
//! Incoming messages are checked as they arrive, on the bridge's own threads: an image whose
//! encoding Saner cannot read, or whose size does not match its data, is dropped with a
//! warning and counted ([`BridgeStats`]), never kept. [`Robot::observe`] pairs the newest
//! colour image with the depth image nearest its stamp, and refuses to answer when the camera
//! or the joint states are older than [`BridgeOptions::stale_after`]; a motion in progress
//! is cancelled the moment either goes stale, or the stop flag is raised.

mod driver;
mod listener;

pub use driver::Ros2Robot;
use driver::*;
pub use listener::{BridgeStats, Endpoint, Listener, TopicCounts, intrinsics_of, joints_of};

use crate::robot::RobotError;
use crate::ros2::Ros;
use clap::ValueEnum;
use ros2_client::action::ActionClient;
use ros2_client::service::Client;
use ros2_client::{Node, ServiceMapping};
use saner_shared::ros::control_msgs::{
    FollowJointTrajectoryFeedback, FollowJointTrajectoryGoal, FollowJointTrajectoryResult,
};
use saner_shared::ros::std_srvs::{TriggerRequest, TriggerResponse};
use std::time::Duration;

/// The FollowJointTrajectory action as ros2-client types it.
pub type TrajectoryClient = ActionClient<
    Ros<FollowJointTrajectoryGoal>,
    Ros<FollowJointTrajectoryResult>,
    Ros<FollowJointTrajectoryFeedback>,
>;
type TriggerClient = Client<Ros<TriggerRequest>, Ros<TriggerResponse>>;

/// A service client that can wait for its server, whatever its message types.
trait ServiceWait {
    fn wait<'a>(&'a self, node: &'a Node) -> futures::future::LocalBoxFuture<'a, ()>;
}

impl<Req, Resp> ServiceWait for Client<Req, Resp>
where
    Req: ros2_client::Message + 'static,
    Resp: ros2_client::Message + 'static,
{
    fn wait<'a>(&'a self, node: &'a Node) -> futures::future::LocalBoxFuture<'a, ()> {
        Box::pin(self.wait_for_service(node))
    }
}

/// Colour and depth images kept for pairing by stamp.
const PAIRING_WINDOW: usize = 6;
/// `/tf` transforms kept per frame.
const TF_HISTORY: usize = 200;
/// How often a motion in progress looks at the stop flag and the observations' age.
const WATCH_EVERY: Duration = Duration::from_millis(20);
/// How long a service call or a cancel may take before the robot counts as unreachable.
const CALL_TIMEOUT: Duration = Duration::from_secs(5);
/// A joint is at its goal within this (m or rad, [`StretchJoints::to_array`] order): the
/// simulator's execution tolerance doubled, for the joint states' own delay.
const REACHED_TOLERANCE: [f64; 8] = [0.002, 0.02, 0.03, 0.1, 0.03, 0.02, 0.02, 0.02];

/// The name the driver takes for the telescoping arm (stretch.md §9.2): position mode takes
/// either, trajectory mode only `wrist_extension`, the simulation driver only `joint_arm`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ArmJointName {
    JointArm,
    WristExtension,
}

impl ArmJointName {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::JointArm => "joint_arm",
            Self::WristExtension => "wrist_extension",
        }
    }
}

/// How the bridge judges and commands the robot.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeOptions {
    /// An observation older than this (ms) is stale: the robot is not commanded, and a
    /// motion in progress is cancelled.
    pub stale_after_ms: u64,

    /// Colour and depth images pair when their stamps are at most this far apart (ms).
    pub pair_tolerance_ms: u64,

    /// The longest one motion may take (s); then it is cancelled.
    pub goal_timeout_s: f64,

    /// How long to wait at start for the topics and the driver's action (s).
    pub connect_timeout_s: f64,

    /// The arm's joint name in trajectory goals.
    pub arm_joint: ArmJointName,

    /// How services and actions are laid out on DDS: as rmw_fastrtps (Humble's default, the
    /// Stretch's) and saner sim serve do, or as rmw_cyclonedds_cpp does.
    pub service_layout: ServiceLayout,
}

/// The RMW whose request/reply layout the driver's services use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ServiceLayout {
    Fastrtps,
    Cyclonedds,
}

impl ServiceLayout {
    pub fn mapping(self) -> ServiceMapping {
        match self {
            Self::Fastrtps => ServiceMapping::Enhanced,
            Self::Cyclonedds => ServiceMapping::Cyclone,
        }
    }
}

impl Default for BridgeOptions {
    fn default() -> Self {
        Self {
            stale_after_ms: 500,
            pair_tolerance_ms: 20,
            goal_timeout_s: 30.0,
            connect_timeout_s: 20.0,
            arm_joint: ArmJointName::JointArm,
            service_layout: ServiceLayout::Fastrtps,
        }
    }
}

impl BridgeOptions {
    fn stale_after(&self) -> Duration {
        Duration::from_millis(self.stale_after_ms)
    }
    fn seconds(value: f64, what: &str) -> Result<Duration, RobotError> {
        Duration::try_from_secs_f64(value)
            .ok()
            .filter(|d| !d.is_zero())
            .ok_or_else(|| {
                RobotError::Driver(format!(
                    "{what} must be a positive number of seconds, not {value}"
                ))
            })
    }
}
