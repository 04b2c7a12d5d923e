//! The agent's state on ROS 2, so RViz2, Foxglove and `ros2 bag record` see what the page
//! sees: the cloud the policy saw with both streams' attention ([`topics::AGENT_CLOUD`]), the
//! MRP, the predicted end-effector pose and the gripper opening as markers
//! ([`topics::AGENT_MARKERS`]), and the modules and the episode as versioned JSON
//! ([`topics::AGENT_STATUS`]), each under the configured namespace and remappings. The
//! messages are built in [`crate::store::agent_view`], which recorded episodes share.

use super::{DdsConfig, Ros, Ros2Error, TopicPublisher, topic_publisher, topic_publisher_with, topics};
use crate::store::agent_view::{StepView, cloud_message, markers_message, status_message};
use ros2_client::{Context, Node};
use saner_shared::ros::sensor_msgs::PointCloud2;
use saner_shared::ros::std_msgs::StringMessage;
use saner_shared::ros::visualization_msgs::MarkerArray;
use saner_shared::wire::messages::{EpisodeStatus, ModulesStatus};

/// The node that publishes the agent's state.
pub struct StatePublisher {
    // Kept alive with the publishers: dropping them leaves the domain.
    _context: Context,
    _node: Node,
    cloud: TopicPublisher<PointCloud2>,
    markers: TopicPublisher<MarkerArray>,
    status: TopicPublisher<StringMessage>,
}

impl std::fmt::Debug for StatePublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StatePublisher").finish_non_exhaustive()
    }
}

impl StatePublisher {
    /// Join `dds`'s domain as the node `saner_state`.
    pub fn start(dds: &DdsConfig) -> Result<Self, Ros2Error> {
        let (context, mut node) = dds.node("saner_state")?;
        let cloud = topic_publisher(&mut node, dds, &topics::AGENT_CLOUD)?;
        let markers = topic_publisher(&mut node, dds, &topics::AGENT_MARKERS)?;
        // Latched: a viewer that joins between episodes still gets where the agent stands.
        let status = topic_publisher_with(&mut node, dds, &topics::AGENT_STATUS, topics::static_qos(1))?;
        Ok(Self {
            _context: context,
            _node: node,
            cloud,
            markers,
            status,
        })
    }

    /// Publish a step's cloud and markers.
    pub fn publish_step(&self, view: &StepView) -> Result<(), Ros2Error> {
        self.cloud
            .publish(Ros(cloud_message(view)))
            .map_err(Ros2Error::dds)?;
        self.markers
            .publish(Ros(markers_message(view)))
            .map_err(Ros2Error::dds)
    }

    /// Publish the modules and the episode as they stand.
    pub fn publish_status(&self, modules: &ModulesStatus, episode: &EpisodeStatus) -> Result<(), Ros2Error> {
        self.status
            .publish(Ros(status_message(Some(modules), episode)))
            .map_err(Ros2Error::dds)
    }
}
