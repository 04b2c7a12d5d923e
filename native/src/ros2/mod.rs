//! The Stretch over ROS 2 (Humble): the agent's bridge to the stretch_ros2 driver
//! ([`bridge::Ros2Robot`]), the simulator serving the same topics, action and services
//! ([`sim_server`]), and the check of what a robot publishes ([`check`]).
//!
//! Everything speaks DDS through `ros2-client` (RustDDS; no ROS install): the messages are
//! saner-shared's `ros` structs, in Humble's field order, wrapped in [`Ros`] for ros2-client.
//! Names, types and QoS of every topic are in [`topics`], one table for all three sides;
//! each name goes through the namespace and remappings of [`names::RosNames`]. The agent's
//! own state (what the page shows) is published by [`state`].

pub mod bridge;
pub mod check;
pub mod names;
pub mod sim_server;
pub mod state;

/// ros2-client itself, for tests and benchmarks that stand up their own nodes.
pub use ros2_client;

use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{Context, Name, Node, NodeName, NodeOptions, QosProfile};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::net::IpAddr;

/// A saner-shared ROS message as ros2-client sends and receives it: the same CDR, since the
/// wrapper is transparent. (ros2-client's `Message` trait and the shared structs live in
/// different crates, so the trait cannot be implemented on the structs here.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Ros<T>(pub T);

impl<T: Serialize + DeserializeOwned> ros2_client::Message for Ros<T> {}

/// Why ROS 2 could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    #[error("DDS: {0}")]
    Dds(String),
    #[error("the ROS 2 name {name:?}: {message}")]
    Name { name: String, message: String },
}

impl Ros2Error {
    fn dds(e: impl std::fmt::Debug) -> Self {
        Self::Dds(format!("{e:?}"))
    }
}

/// Where DDS runs: the domain and the network interfaces.
#[derive(Debug, Clone, PartialEq)]
pub struct DdsConfig {
    /// The DDS domain: agent and robot must use the same one. Default: $ROS_DOMAIN_ID, else 0.
    pub domain_id: u16,

    /// The local addresses DDS announces and multicasts on (repeatable). Loopback only by
    /// default: the agent runs on the robot's own computer. Give the robot network's
    /// address of this machine to reach a robot elsewhere.
    pub interfaces: Vec<IpAddr>,

    /// The namespace and remappings every topic, service and action name goes through.
    pub names: names::RosNames,
}

/// Where ROS 2 takes its domain from.
pub const DOMAIN_VARIABLE: &str = "ROS_DOMAIN_ID";

/// `$ROS_DOMAIN_ID` when it holds a domain (0–232, what ROS 2 takes), else 0, as ROS 2
/// itself chooses.
pub fn default_domain() -> u16 {
    std::env::var(DOMAIN_VARIABLE)
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .filter(|d| *d <= 232)
        .unwrap_or(0)
}

impl Default for DdsConfig {
    fn default() -> Self {
        Self {
            domain_id: 0,
            interfaces: vec![IpAddr::from([127, 0, 0, 1])],
            names: names::RosNames::default(),
        }
    }
}

impl DdsConfig {
    /// A ROS 2 context on a participant restricted to the chosen interfaces. RustDDS then
    /// joins multicast and advertises locators only there (its unicast sockets still bind the
    /// wildcard address, but no peer is told of another address).
    pub fn context(&self) -> Result<Context, Ros2Error> {
        let participant = DomainParticipantBuilder::new(self.domain_id)
            .with_only_networks(self.interfaces.iter().copied())
            .build()
            .map_err(Ros2Error::dds)?;
        Context::from_domain_participant(participant).map_err(Ros2Error::dds)
    }

    /// A name of Saner's tables (`namespace` and `base`) as it is on this robot.
    pub fn name(&self, namespace: &str, base: &str) -> Result<Name, Ros2Error> {
        self.names.name(namespace, base)
    }

    /// `spec`'s topic name on this robot.
    pub fn topic_name(&self, spec: &topics::TopicSpec) -> Result<Name, Ros2Error> {
        self.names.name(spec.namespace, spec.base)
    }

    /// A node named `name` in the root namespace.
    pub fn node(&self, name: &str) -> Result<(Context, Node), Ros2Error> {
        let context = self.context()?;
        let node_name = NodeName::new("/", name).map_err(|e| Ros2Error::Name {
            name: name.to_owned(),
            message: format!("{e:?}"),
        })?;
        let node = context
            .new_node(node_name, NodeOptions::new().enable_rosout(false))
            .map_err(Ros2Error::dds)?;
        Ok((context, node))
    }
}

/// The topics, services and action of the stretch_ros2 driver and the RealSense node that the
/// agent uses (`../shared/reference/stretch.md` §9), with their QoS.
pub mod topics {
    use super::*;

    /// One topic: its ROS name, split as ros2-client wants it, and its message type.
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct TopicSpec {
        pub namespace: &'static str,
        pub base: &'static str,
        pub package: &'static str,
        pub type_name: &'static str,
        /// How a camera is published: best effort, latest only.
        pub sensor: bool,
        /// The agent cannot act without it.
        pub required: bool,
        /// The rate a healthy robot publishes at, Hz (0: whenever it changes).
        pub expected_hz: f64,
    }

    impl TopicSpec {
        /// The ROS name as Saner's table gives it, `/camera/color/image_raw` (before
        /// [`names::RosNames`] moves it).
        pub fn ros_name(&self) -> String {
            if self.namespace == "/" {
                format!("/{}", self.base)
            } else {
                format!("{}/{}", self.namespace, self.base)
            }
        }

        /// The DDS topic name, `rt/camera/color/image_raw`.
        pub fn dds_name(&self) -> String {
            format!("rt{}", self.ros_name())
        }

        /// The DDS type name, `sensor_msgs::msg::dds_::Image_`.
        pub fn dds_type(&self) -> String {
            format!("{}::msg::dds_::{}_", self.package, self.type_name)
        }

        pub fn qos(&self) -> QosProfile {
            if self.sensor {
                sensor_qos()
            } else if self.expected_hz == 0.0 {
                static_qos(100)
            } else {
                reliable_qos(10)
            }
        }
    }

    pub const COLOR: TopicSpec = TopicSpec {
        namespace: "/camera/color",
        base: "image_raw",
        package: "sensor_msgs",
        type_name: "Image",
        sensor: true,
        required: true,
        expected_hz: 15.0,
    };
    pub const DEPTH: TopicSpec = TopicSpec {
        namespace: "/camera/aligned_depth_to_color",
        base: "image_raw",
        package: "sensor_msgs",
        type_name: "Image",
        sensor: true,
        required: true,
        expected_hz: 15.0,
    };
    pub const COLOR_INFO: TopicSpec = TopicSpec {
        namespace: "/camera/color",
        base: "camera_info",
        package: "sensor_msgs",
        type_name: "CameraInfo",
        sensor: true,
        required: true,
        expected_hz: 15.0,
    };
    pub const DEPTH_INFO: TopicSpec = TopicSpec {
        namespace: "/camera/aligned_depth_to_color",
        base: "camera_info",
        package: "sensor_msgs",
        type_name: "CameraInfo",
        sensor: true,
        required: false,
        expected_hz: 15.0,
    };
    pub const JOINT_STATES: TopicSpec = TopicSpec {
        namespace: "/stretch",
        base: "joint_states",
        package: "sensor_msgs",
        type_name: "JointState",
        sensor: false,
        required: true,
        expected_hz: 30.0,
    };
    pub const TF: TopicSpec = TopicSpec {
        namespace: "/",
        base: "tf",
        package: "tf2_msgs",
        type_name: "TFMessage",
        sensor: false,
        required: false,
        expected_hz: 30.0,
    };
    pub const TF_STATIC: TopicSpec = TopicSpec {
        namespace: "/",
        base: "tf_static",
        package: "tf2_msgs",
        type_name: "TFMessage",
        sensor: false,
        required: false,
        expected_hz: 0.0,
    };

    /// Every topic the agent reads, in the order `saner robot --check` lists them.
    pub const OBSERVED: [TopicSpec; 7] = [COLOR, DEPTH, COLOR_INFO, DEPTH_INFO, JOINT_STATES, TF, TF_STATIC];

    /// The agent's state, as the page shows it: the cloud the policy saw with both streams'
    /// attention, in `base_link`.
    pub const AGENT_CLOUD: TopicSpec = TopicSpec {
        namespace: "/saner",
        base: "cloud",
        package: "sensor_msgs",
        type_name: "PointCloud2",
        sensor: false,
        required: false,
        expected_hz: 1.0,
    };
    /// The MRP, the predicted end-effector pose and the gripper opening.
    pub const AGENT_MARKERS: TopicSpec = TopicSpec {
        namespace: "/saner",
        base: "markers",
        package: "visualization_msgs",
        type_name: "MarkerArray",
        sensor: false,
        required: false,
        expected_hz: 1.0,
    };
    /// The modules and the episode, as versioned JSON.
    pub const AGENT_STATUS: TopicSpec = TopicSpec {
        namespace: "/saner",
        base: "status",
        package: "std_msgs",
        type_name: "String",
        sensor: false,
        required: false,
        expected_hz: 0.0,
    };
    pub const AGENT_STATE: [TopicSpec; 3] = [AGENT_CLOUD, AGENT_MARKERS, AGENT_STATUS];

    /// The driver's trajectory action.
    pub const TRAJECTORY_ACTION: (&str, &str) = ("/stretch_controller", "follow_joint_trajectory");
    /// The driver's mode switches and stop (`std_srvs/Trigger`).
    pub const POSITION_MODE: &str = "switch_to_position_mode";
    pub const NAVIGATION_MODE: &str = "switch_to_navigation_mode";
    pub const TRAJECTORY_MODE: &str = "switch_to_trajectory_mode";
    pub const STOP_THE_ROBOT: &str = "stop_the_robot";
    /// The simulator's own services (`std_srvs/Trigger`), under `/saner/sim`: the episode's
    /// rubric score as JSON, and a fresh start of the same setting.
    pub const SIM_NAMESPACE: &str = "/saner/sim";
    pub const SIM_EPISODE: &str = "episode";
    pub const SIM_RESET: &str = "reset";
    /// Fault injection: the simulated camera stops, or starts again, publishing.
    pub const SIM_CAMERA_OFF: &str = "camera_off";
    pub const SIM_CAMERA_ON: &str = "camera_on";

    /// Every name Saner reads or writes, as its tables give them: what `--remap` may name.
    pub fn known_names() -> Vec<String> {
        let mut names: Vec<String> = OBSERVED
            .iter()
            .chain(&AGENT_STATE)
            .map(TopicSpec::ros_name)
            .collect();
        names.push(format!("{}/{}", TRAJECTORY_ACTION.0, TRAJECTORY_ACTION.1));
        for service in [POSITION_MODE, NAVIGATION_MODE, TRAJECTORY_MODE, STOP_THE_ROBOT] {
            names.push(format!("/{service}"));
        }
        for service in [SIM_EPISODE, SIM_RESET, SIM_CAMERA_OFF, SIM_CAMERA_ON] {
            names.push(format!("{SIM_NAMESPACE}/{service}"));
        }
        names
    }

    /// The QoS of a camera stream: best effort, the latest sample only. A best-effort reader
    /// matches both best-effort and reliable writers.
    pub fn sensor_qos() -> QosProfile {
        QosProfile::publisher_default()
            .reliability_best_effort()
            .durability(Durability::Volatile)
            .history(History::KeepLast { depth: 1 })
    }

    /// Reliable, volatile, the last `depth` samples: state, commands, services.
    pub fn reliable_qos(depth: usize) -> QosProfile {
        QosProfile::publisher_default()
            .reliability_reliable(WhenFull::DEFAULT)
            .durability(Durability::Volatile)
            .history(History::KeepLast { depth })
    }

    /// Reliable and transient-local, so a late reader gets the latest `depth` samples:
    /// `/tf_static` (several broadcasters each latch a tree) and an action's status.
    pub fn static_qos(depth: usize) -> QosProfile {
        QosProfile::publisher_default()
            .reliability_reliable(WhenFull::DEFAULT)
            .durability(Durability::TransientLocal)
            .history(History::KeepLast { depth })
    }
}

/// A publisher of a saner-shared message on one of [`topics`].
pub type TopicPublisher<T> = ros2_client::Publisher<Ros<T>>;

/// Publish `T` on `spec`'s topic, as `dds` names it, with its QoS.
pub fn topic_publisher<T: Serialize>(
    node: &mut Node,
    dds: &DdsConfig,
    spec: &topics::TopicSpec,
) -> Result<TopicPublisher<T>, Ros2Error> {
    topic_publisher_with(node, dds, spec, spec.qos())
}

/// [`topic_publisher`] with another QoS.
pub fn topic_publisher_with<T: Serialize>(
    node: &mut Node,
    dds: &DdsConfig,
    spec: &topics::TopicSpec,
    qos: QosProfile,
) -> Result<TopicPublisher<T>, Ros2Error> {
    let topic = node
        .create_topic(
            &dds.topic_name(spec)?,
            ros2_client::MessageTypeName::new(spec.package, spec.type_name),
            &qos,
        )
        .map_err(Ros2Error::dds)?;
    node.create_publisher(&topic, Some(qos)).map_err(Ros2Error::dds)
}

/// A ROS name from a namespace and a base name, with the error naming both.
pub fn ros_name(namespace: &str, base: &str) -> Result<Name, Ros2Error> {
    Name::new(namespace, base).map_err(|e| Ros2Error::Name {
        name: format!("{}/{base}", namespace.trim_end_matches('/')),
        message: format!("{e:?}"),
    })
}

/// Now as a ROS stamp (wall clock; stamps before 1970 or after 2038 are zero).
pub fn stamp_now() -> saner_shared::ros::builtin_interfaces::Time {
    saner_shared::ros::builtin_interfaces::Time::from_nanos(crate::clock::unix_ns()).unwrap_or_default()
}
