//! The agent's side of ROS 2: a [`Robot`] whose observations come from the Stretch driver's
//! and the RealSense node's topics, and whose motions are FollowJointTrajectory goals.
//!
//! Incoming messages are checked as they arrive, on the bridge's own threads: an image whose
//! encoding Saner cannot read, or whose size does not match its data, is dropped with a
//! warning and counted ([`BridgeStats`]), never kept. [`Robot::observe`] pairs the newest
//! colour image with the depth image nearest its stamp, and refuses to answer when the camera
//! or the joint states are older than [`BridgeOptions::stale_after`]; a motion in progress
//! is cancelled the moment either goes stale, or the stop flag is raised.

use super::topics::{self, TopicSpec};
use super::{DdsArgs, Ros, Ros2Error, ros_name};
use crate::robot::kinematics::{IkOptions, StretchJoints, StretchKinematics};
use crate::robot::safety::{SafeCommand, SafetyLimits};
use crate::robot::urdf::Urdf;
use crate::robot::{JointDriver, Motion, Robot, RobotError};
use crate::store::recording::tf::{MAX_LIVE_FRAMES, TfBuffer, frame_name, pose_from_transform};
use crate::store::recording::topics::{BASE_FRAME, CAMERA_FRAME};
use clap::{Args, ValueEnum};
use futures::StreamExt;
use ros2_client::action::{ActionClient, ActionClientQosPolicies};
use ros2_client::action_msgs::GoalStatusEnum;
use ros2_client::service::Client;
use ros2_client::{ActionTypeName, Context, Node, ServiceMapping, ServiceTypeName};
use saner_shared::camera::{ImageOrientation, Intrinsics};
use saner_shared::demo::Observation;
use saner_shared::ros::builtin_interfaces::Duration as RosDuration;
use saner_shared::ros::control_msgs::{
    FollowJointTrajectoryFeedback, FollowJointTrajectoryGoal, FollowJointTrajectoryResult,
};
use saner_shared::ros::image::{depth_units, rgb_pixels};
use saner_shared::ros::sensor_msgs::{CameraInfo, Image, JointState};
use saner_shared::ros::std_srvs::{TriggerRequest, TriggerResponse};
use saner_shared::ros::tf2_msgs::TFMessage;
use saner_shared::ros::trajectory_msgs::{JointTrajectory, JointTrajectoryPoint};
use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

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
#[derive(Debug, Clone, Args)]
pub struct BridgeOptions {
    /// An observation older than this (ms) is stale: the robot is not commanded, and a
    /// motion in progress is cancelled.
    #[arg(long = "stale-after-ms", value_name = "MS", default_value_t = 500)]
    pub stale_after_ms: u64,

    /// Colour and depth images pair when their stamps are at most this far apart (ms).
    #[arg(long = "pair-tolerance-ms", value_name = "MS", default_value_t = 20)]
    pub pair_tolerance_ms: u64,

    /// The longest one motion may take (s); then it is cancelled.
    #[arg(long = "goal-timeout", value_name = "S", default_value_t = 30.0)]
    pub goal_timeout_s: f64,

    /// How long to wait at start for the topics and the driver's action (s).
    #[arg(long = "connect-timeout", value_name = "S", default_value_t = 20.0)]
    pub connect_timeout_s: f64,

    /// The arm's joint name in trajectory goals.
    #[arg(long, value_enum, default_value_t = ArmJointName::JointArm)]
    pub arm_joint: ArmJointName,

    /// How services and actions are laid out on DDS: as rmw_fastrtps (Humble's default, the
    /// Stretch's) and saner sim serve do, or as rmw_cyclonedds_cpp does.
    #[arg(long, value_enum, default_value_t = ServiceLayout::Fastrtps)]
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

/// Messages received and dropped on one topic.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TopicCounts {
    pub received: u64,
    pub dropped: u64,
    /// Why the latest drop happened.
    pub last_problem: Option<String>,
    /// When the first and the latest good message arrived.
    pub first: Option<Instant>,
    pub last: Option<Instant>,
}

impl TopicCounts {
    /// Good messages a second, between the first and the latest (so the time discovery
    /// took does not count); `None` below two messages.
    pub fn rate_hz(&self) -> Option<f64> {
        let span = self.last?.checked_duration_since(self.first?)?.as_secs_f64();
        (self.received >= 2 && span > 0.0).then(|| (self.received - 1) as f64 / span)
    }
}

/// What the bridge has received, per topic.
#[derive(Debug, Default)]
pub struct BridgeStats {
    topics: Mutex<BTreeMap<String, TopicCounts>>,
}

impl BridgeStats {
    fn lock(&self) -> MutexGuard<'_, BTreeMap<String, TopicCounts>> {
        self.topics.lock().unwrap_or_else(|e| e.into_inner())
    }
    fn received(&self, topic: &TopicSpec) {
        let now = Instant::now();
        let mut topics = self.lock();
        let counts = topics.entry(topic.ros_name()).or_default();
        counts.received += 1;
        counts.first.get_or_insert(now);
        counts.last = Some(now);
    }
    fn dropped(&self, topic: &TopicSpec, problem: String) {
        let mut topics = self.lock();
        let counts = topics.entry(topic.ros_name()).or_default();
        counts.dropped += 1;
        // The first few of a run are logged; a camera sending garbage at 30 Hz would flood.
        if counts.dropped <= 5 || counts.dropped.is_power_of_two() {
            tracing::warn!(
                topic = %topic.ros_name(),
                dropped = counts.dropped,
                "dropped a message: {problem}"
            );
        }
        counts.last_problem = Some(problem);
    }

    /// The counts of `ros_name` (`/camera/color/image_raw`).
    pub fn topic(&self, ros_name: &str) -> TopicCounts {
        self.lock().get(ros_name).cloned().unwrap_or_default()
    }

    pub fn all(&self) -> BTreeMap<String, TopicCounts> {
        self.lock().clone()
    }
}

/// A writer or reader somewhere on the domain, by DDS topic and type names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint {
    pub topic: String,
    pub type_name: String,
    pub writer: bool,
}

/// A checked image, ready to become an observation.
#[derive(Debug, Clone)]
struct Frame<T> {
    stamp_ns: u64,
    received: Instant,
    frame_id: String,
    width: u32,
    height: u32,
    pixels: Vec<T>,
}

/// A joint state as read: when it arrived, the Stretch's joints, and every joint by name.
type JointReading = (Instant, StretchJoints, Vec<(String, f32)>);

#[derive(Debug, Default)]
struct Latest {
    colors: VecDeque<Frame<u8>>,
    depths: VecDeque<Frame<u16>>,
    info: Option<(Instant, Intrinsics, u32, u32)>,
    joints: Option<JointReading>,
    tf: TfBuffer,
}

#[derive(Debug, Default)]
struct Shared {
    latest: Mutex<Latest>,
    stats: BridgeStats,
}

impl Shared {
    fn latest(&self) -> MutexGuard<'_, Latest> {
        self.latest.lock().unwrap_or_else(|e| e.into_inner())
    }
}

fn stamp_ns(t: &saner_shared::ros::builtin_interfaces::Time) -> u64 {
    t.to_nanos().unwrap_or(0)
}

fn push_frame<T>(queue: &mut VecDeque<Frame<T>>, frame: Frame<T>) {
    if queue.len() >= PAIRING_WINDOW {
        queue.pop_front();
    }
    queue.push_back(frame);
}

/// A camera image, decoded by `decode` and queued by `queue` for pairing, or dropped and
/// counted under `spec`.
fn on_image<T>(
    shared: &Shared,
    spec: &TopicSpec,
    image: Image,
    decode: fn(&Image) -> Result<Vec<T>, saner_shared::ros::image::ImageError>,
    queue: fn(&mut Latest) -> &mut VecDeque<Frame<T>>,
) {
    match decode(&image) {
        Ok(pixels) => {
            shared.stats.received(spec);
            let frame = Frame {
                stamp_ns: stamp_ns(&image.header.stamp),
                received: Instant::now(),
                frame_id: image.header.frame_id,
                width: image.width,
                height: image.height,
                pixels,
            };
            push_frame(queue(&mut shared.latest()), frame);
        }
        Err(e) => shared.stats.dropped(spec, e.to_string()),
    }
}

fn on_color(shared: &Shared, image: Image) {
    on_image(shared, &topics::COLOR, image, rgb_pixels, |l| &mut l.colors);
}

fn on_depth(shared: &Shared, image: Image) {
    on_image(shared, &topics::DEPTH, image, depth_units, |l| &mut l.depths);
}

/// The pinhole model of a `CameraInfo`, or why it is not one.
pub fn intrinsics_of(info: &CameraInfo) -> Result<Intrinsics, String> {
    info.intrinsics().map_err(|e| format!("K: {e}"))
}

fn on_info(shared: &Shared, info: CameraInfo) {
    match intrinsics_of(&info) {
        Ok(k) => {
            shared.stats.received(&topics::COLOR_INFO);
            shared.latest().info = Some((Instant::now(), k, info.width, info.height));
        }
        Err(e) => shared.stats.dropped(&topics::COLOR_INFO, e),
    }
}

/// The Stretch's joints of a `JointState`, looked up by name, or why they are not there.
pub fn joints_of(state: &JointState) -> Result<(StretchJoints, Vec<(String, f32)>), String> {
    if state.name.len() != state.position.len() {
        return Err(format!(
            "{} names but {} positions",
            state.name.len(),
            state.position.len()
        ));
    }
    if let Some((name, value)) = state
        .name
        .iter()
        .zip(&state.position)
        .find(|(_, v)| !v.is_finite())
    {
        return Err(format!("{name} is {value}"));
    }
    let named: Vec<(String, f64)> = state
        .name
        .iter()
        .cloned()
        .zip(state.position.iter().copied())
        .collect();
    let joints = StretchJoints::from_named(&named).map_err(|e| e.to_string())?;
    Ok((joints, named.into_iter().map(|(n, v)| (n, v as f32)).collect()))
}

fn on_joints(shared: &Shared, state: JointState) {
    match joints_of(&state) {
        Ok((joints, named)) => {
            shared.stats.received(&topics::JOINT_STATES);
            shared.latest().joints = Some((Instant::now(), joints, named));
        }
        Err(e) => shared.stats.dropped(&topics::JOINT_STATES, e),
    }
}

fn on_tf(shared: &Shared, topic: &TopicSpec, message: TFMessage, fixed: bool) {
    let mut bad = None;
    {
        let mut latest = shared.latest();
        for t in &message.transforms {
            match pose_from_transform(&t.transform) {
                Ok(pose) => {
                    let kept = if fixed {
                        latest
                            .tf
                            .insert_static_live(&t.header.frame_id, &t.child_frame_id, pose)
                    } else {
                        latest.tf.insert_live(
                            stamp_ns(&t.header.stamp),
                            &t.header.frame_id,
                            &t.child_frame_id,
                            pose,
                            TF_HISTORY,
                        )
                    };
                    if !kept {
                        bad = Some(format!(
                            "more than {MAX_LIVE_FRAMES} frames: {} ignored",
                            t.child_frame_id
                        ));
                    }
                }
                Err(e) => bad = Some(format!("{} <- {}: {e}", t.header.frame_id, t.child_frame_id)),
            }
        }
    }
    match bad {
        Some(problem) => shared.stats.dropped(topic, problem),
        None => shared.stats.received(topic),
    }
}

/// The robot's topics, subscribed and checked as they arrive, on threads of their own.
pub struct Listener {
    runtime: tokio::runtime::Runtime,
    // Kept alive: dropping the node or context ends the subscriptions.
    context: Context,
    node: Node,
    shared: Arc<Shared>,
    _stop_reading: futures::channel::oneshot::Sender<()>,
}

impl std::fmt::Debug for Listener {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Listener").finish_non_exhaustive()
    }
}

impl Listener {
    /// Join the domain as the node `saner_agent` and subscribe to every topic in
    /// [`topics::OBSERVED`].
    pub fn start(dds: &DdsArgs) -> Result<Self, RobotError> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("saner-ros2")
            .enable_all()
            .build()
            .map_err(|e| driver_error("starting the bridge's threads", e))?;
        let (context, mut node) = dds.node("saner_agent").map_err(from_ros2)?;
        let spinner = node
            .spinner()
            .map_err(|e| driver_error("the node's spinner", e))?;
        runtime.spawn(async move {
            if let Err(e) = spinner.spin().await {
                tracing::error!("the ROS 2 node stopped spinning: {e:?}");
            }
        });
        let shared = Arc::new(Shared::default());
        let loops = subscribe_all(&mut node, &shared)?;
        let (stop_reading, stopped) = futures::channel::oneshot::channel::<()>();
        std::thread::Builder::new()
            .name("saner-ros2-read".into())
            .spawn(move || {
                let reading = futures::future::join_all(loops.into_iter().map(|make| make()));
                // Ends when the listener is dropped (its sender with it).
                futures::executor::block_on(futures::future::select(reading, stopped));
            })
            .map_err(|e| driver_error("starting the reader thread", e))?;
        Ok(Self {
            runtime,
            context,
            node,
            shared,
            _stop_reading: stop_reading,
        })
    }

    pub fn stats(&self) -> &BridgeStats {
        &self.shared.stats
    }

    /// The newest observation: the newest colour image with a depth image within
    /// `pair_tolerance_ms`, both at most `max_age` old, the camera info, the joints, and the camera's pose (TF when the
    /// robot publishes it, the URDF's chain through the head joints otherwise); with the
    /// colour image's stamp (ns).
    pub fn observe(
        &self,
        kinematics: &StretchKinematics,
        pair_tolerance_ms: u64,
        max_age: Duration,
    ) -> Result<(Observation, u64), RobotError> {
        let tolerance = Duration::from_millis(pair_tolerance_ms).as_nanos() as u64;
        let latest = self.shared.latest();
        let (_, joints, named) = latest
            .joints
            .clone()
            .ok_or_else(|| RobotError::Observation("no joint state yet".into()))?;
        let (_, intrinsics, info_w, info_h) = latest
            .info
            .ok_or_else(|| RobotError::Observation(format!("no {} yet", topics::COLOR_INFO.ros_name())))?;
        // The newest colour image that has a depth image within the tolerance.
        // Frames older than `max_age` are not paired: an old pair must not pass for now.
        let (color, depth) = latest
            .colors
            .iter()
            .rev()
            .filter(|c| c.received.elapsed() <= max_age)
            .find_map(|c| {
                latest
                    .depths
                    .iter()
                    .filter(|d| d.received.elapsed() <= max_age)
                    .filter(|d| d.stamp_ns.abs_diff(c.stamp_ns) <= tolerance)
                    .min_by_key(|d| d.stamp_ns.abs_diff(c.stamp_ns))
                    .map(|d| (c, d))
            })
            .ok_or_else(|| {
                RobotError::Observation(format!(
                    "no colour and depth images within {} ms of each other",
                    pair_tolerance_ms
                ))
            })?;
        if (depth.width, depth.height) != (color.width, color.height) {
            return Err(RobotError::Observation(format!(
                "the depth image is {} x {}, the colour image {} x {}: is align_depth enabled?",
                depth.width, depth.height, color.width, color.height
            )));
        }
        if (info_w, info_h) != (0, 0) && (info_w, info_h) != (color.width, color.height) {
            return Err(RobotError::Observation(format!(
                "the camera info describes a {info_w} x {info_h} image, the colour image is {} x {}",
                color.width, color.height
            )));
        }
        let camera_frame = match frame_name(&color.frame_id) {
            "" => CAMERA_FRAME,
            name => name,
        };
        // TF when the robot publishes it (a calibrated head); the URDF's chain otherwise.
        let base_from_camera = latest
            .tf
            .resolve(BASE_FRAME, camera_frame, color.stamp_ns)
            .unwrap_or_else(|_| kinematics.camera_pose(joints.head_pan, joints.head_tilt));
        let base_from_ee = kinematics.grasp_pose(&joints.arm);
        let observation = Observation {
            width: color.width as usize,
            height: color.height as usize,
            orientation: ImageOrientation::Sensor,
            rgb: color.pixels.clone(),
            depth: depth.pixels.clone(),
            intrinsics,
            base_from_camera: base_from_camera.cast::<f32>(),
            joints: named,
            base_from_ee: base_from_ee.cast::<f32>(),
            gripper: joints.gripper as f32,
        };
        Ok((observation, color.stamp_ns))
    }

    /// The newest colour image that passed the checks: width, height, packed RGB.
    pub fn latest_color(&self) -> Option<(u32, u32, Vec<u8>)> {
        self.shared
            .latest()
            .colors
            .back()
            .map(|c| (c.width, c.height, c.pixels.clone()))
    }

    /// The newest joint state, as the bridge read it.
    pub fn joints(&self) -> Option<StretchJoints> {
        self.shared.latest().joints.as_ref().map(|(_, joints, _)| *joints)
    }

    /// The writers and readers DDS discovery has seen in other participants.
    pub fn remote_endpoints(&self) -> Vec<Endpoint> {
        use ros2_client::dds::rustdds::RTPSEntity;
        let participant = self.context.domain_participant();
        let own = participant.guid().prefix;
        let mut out: Vec<Endpoint> = participant
            .discovered_writers()
            .into_iter()
            .filter(|w| w.publication_topic_data.key.prefix != own)
            .map(|w| Endpoint {
                topic: w.publication_topic_data.topic_name,
                type_name: w.publication_topic_data.type_name,
                writer: true,
            })
            .collect();
        out.extend(
            participant
                .discovered_readers()
                .into_iter()
                .filter(|r| r.subscription_topic_data.key().prefix != own)
                .map(|r| Endpoint {
                    topic: r.subscription_topic_data.topic_name().clone(),
                    type_name: r.subscription_topic_data.type_name().clone(),
                    writer: false,
                }),
        );
        out
    }
}

/// The Stretch as a ROS 2 robot.
pub struct Ros2Robot {
    listener: Listener,
    action: TrajectoryClient,
    stop_the_robot: TriggerClient,
    sim_episode: TriggerClient,
    sim_reset: TriggerClient,
    /// The simulator's fault injection: the camera off, on.
    sim_camera: [TriggerClient; 2],
    kinematics: StretchKinematics,
    safety: SafetyLimits,
    ik: IkOptions,
    options: BridgeOptions,
    stop: Arc<AtomicBool>,
}

impl std::fmt::Debug for Ros2Robot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros2Robot")
            .field("options", &self.options)
            .finish_non_exhaustive()
    }
}

fn driver_error(what: &str, e: impl std::fmt::Debug) -> RobotError {
    RobotError::Driver(format!("{what}: {e:?}"))
}

fn from_ros2(e: Ros2Error) -> RobotError {
    RobotError::Driver(e.to_string())
}

impl Ros2Robot {
    /// Join the DDS domain, subscribe to the robot's topics, find its trajectory action and
    /// switch it to position mode. Fails, saying what is missing, when the robot does not
    /// show itself within the connect time-out.
    pub fn connect(
        dds: &DdsArgs,
        urdf: &Urdf,
        options: BridgeOptions,
        stop: Arc<AtomicBool>,
    ) -> Result<Self, RobotError> {
        let connect_timeout = BridgeOptions::seconds(options.connect_timeout_s, "--connect-timeout")?;
        BridgeOptions::seconds(options.goal_timeout_s, "--goal-timeout")?;
        let kinematics = StretchKinematics::from_urdf(urdf).map_err(|e| RobotError::Driver(e.to_string()))?;
        let safety = SafetyLimits::default_for(&kinematics);
        let mut listener = Listener::start(dds)?;
        let node = &mut listener.node;
        let qos = topics::reliable_qos(10);
        let mapping = options.service_layout.mapping();
        let action: TrajectoryClient = node
            .create_action_client(
                mapping,
                &ros_name(topics::TRAJECTORY_ACTION.0, topics::TRAJECTORY_ACTION.1).map_err(from_ros2)?,
                &ActionTypeName::new("control_msgs", "FollowJointTrajectory"),
                ActionClientQosPolicies {
                    goal_service: qos.clone(),
                    result_service: qos.clone(),
                    cancel_service: qos.clone(),
                    feedback_subscription: topics::reliable_qos(1),
                    status_subscription: topics::static_qos(1),
                },
            )
            .map_err(|e| driver_error("the trajectory action client", e))?;
        let trigger = |node: &mut Node, namespace: &str, base: &str| -> Result<TriggerClient, RobotError> {
            let qos = topics::reliable_qos(10);
            node.create_client(
                mapping,
                &ros_name(namespace, base).map_err(from_ros2)?,
                &ServiceTypeName::new("std_srvs", "Trigger"),
                qos.clone(),
                qos,
            )
            .map_err(|e| driver_error(base, e))
        };
        let position_mode = trigger(node, "/", topics::POSITION_MODE)?;
        let stop_the_robot = trigger(node, "/", topics::STOP_THE_ROBOT)?;
        let sim_episode = trigger(node, topics::SIM_NAMESPACE, topics::SIM_EPISODE)?;
        let sim_reset = trigger(node, topics::SIM_NAMESPACE, topics::SIM_RESET)?;
        let sim_camera_off = trigger(node, topics::SIM_NAMESPACE, topics::SIM_CAMERA_OFF)?;
        let sim_camera_on = trigger(node, topics::SIM_NAMESPACE, topics::SIM_CAMERA_ON)?;
        let robot = Self {
            listener,
            action,
            stop_the_robot,
            sim_episode,
            sim_reset,
            sim_camera: [sim_camera_off, sim_camera_on],
            kinematics,
            safety,
            ik: IkOptions::default(),
            options,
            stop,
        };
        robot.wait_for_robot(connect_timeout, &position_mode)?;
        Ok(robot)
    }

    /// Use these IK tolerances instead of the defaults.
    pub fn with_ik(mut self, ik: IkOptions) -> Self {
        self.ik = ik;
        self
    }

    fn wait_for_robot(&self, timeout: Duration, position_mode: &TriggerClient) -> Result<(), RobotError> {
        let deadline = Instant::now() + timeout;
        let node = &self.listener.node;
        let action = &self.action;
        // ros2-client's wait resolves on a match event, and one that comes while the wait is
        // not listening is missed; a fresh wait looks at the matches made so far. So each
        // wait is retried until the deadline.
        let services = async {
            for (name, client) in [
                ("send_goal", action.goal_client() as &dyn ServiceWait),
                ("get_result", action.result_client()),
                ("cancel_goal", action.cancel_client()),
                (topics::POSITION_MODE, position_mode),
            ] {
                loop {
                    if tokio::time::timeout(Duration::from_millis(500), client.wait(node))
                        .await
                        .is_ok()
                    {
                        break;
                    }
                    if Instant::now() >= deadline {
                        return Err(name);
                    }
                }
            }
            Ok(())
        };
        let found = self.listener.runtime.block_on(services).is_ok();
        if !found {
            return Err(RobotError::Driver(format!(
                "no FollowJointTrajectory action at {}/{} and {} service within {:.0} s: is the driver running (ros2 launch stretch_core stretch_driver.launch.py, or saner sim serve), on ROS_DOMAIN_ID {}, reachable through --dds-interface (loopback by default)? saner robot --check lists what it sees",
                topics::TRAJECTORY_ACTION.0,
                topics::TRAJECTORY_ACTION.1,
                topics::POSITION_MODE,
                timeout.as_secs_f64(),
                self.listener.node.domain_id(),
            )));
        }
        loop {
            match self.listener.observe(
                &self.kinematics,
                self.options.pair_tolerance_ms,
                self.options.stale_after(),
            ) {
                Ok(_) => break,
                Err(e) if Instant::now() >= deadline => {
                    return Err(RobotError::Driver(format!(
                        "the robot's topics did not give an observation within {:.0} s: {e}",
                        timeout.as_secs_f64()
                    )));
                }
                Err(_) => std::thread::sleep(Duration::from_millis(50)),
            }
        }
        let response = self
            .listener
            .runtime
            .block_on(async {
                tokio::time::timeout(
                    CALL_TIMEOUT,
                    position_mode.async_call_service(Ros(TriggerRequest::default())),
                )
                .await
            })
            .map_err(|_| {
                RobotError::Driver(format!(
                    "{} did not answer: if the robot runs rmw_cyclonedds_cpp, pass --service-layout cyclonedds",
                    topics::POSITION_MODE
                ))
            })?
            .map_err(|e| driver_error(topics::POSITION_MODE, e))?;
        if !response.0.success {
            return Err(RobotError::Driver(format!(
                "the driver refused position mode: {}",
                response.0.message
            )));
        }
        Ok(())
    }

    fn call_sim(&self, client: &TriggerClient, wait: Duration) -> Option<TriggerResponse> {
        let node = &self.listener.node;
        self.listener.runtime.block_on(async {
            tokio::time::timeout(wait, client.wait_for_service(node))
                .await
                .ok()?;
            match tokio::time::timeout(
                CALL_TIMEOUT,
                client.async_call_service(Ros(TriggerRequest::default())),
            )
            .await
            {
                Ok(Ok(Ros(response))) => Some(response),
                Ok(Err(e)) => {
                    tracing::warn!("the simulator's service: {e:?}");
                    None
                }
                Err(_) => None,
            }
        })
    }

    /// The rubric's score of the episode so far, when the robot is `saner sim serve` (a real
    /// robot has no rubric: `None`).
    pub fn sim_score(&self) -> Option<f32> {
        self.sim_report().map(|(score, _)| score)
    }

    /// The simulator's rubric score so far and the simulated seconds since its start (or
    /// reset); `None` on a real robot.
    pub fn sim_report(&self) -> Option<(f32, f64)> {
        let response = self.call_sim(&self.sim_episode, Duration::from_secs(1))?;
        let report: serde_json::Value = serde_json::from_str(&response.message).ok()?;
        let score = report.get("score")?.as_f64()? as f32;
        Some((score, report.get("sim_seconds")?.as_f64()?))
    }

    /// Start the simulated setting afresh; false on a real robot.
    pub fn sim_reset(&self) -> bool {
        let before = super::stamp_now().to_nanos().unwrap_or(0);
        let Some(answer) = self.call_sim(&self.sim_reset, Duration::from_secs(1)) else {
            return false;
        };
        if !answer.success {
            tracing::error!("the simulator could not reset: {}", answer.message);
            return false;
        }
        // Frames from before the reset show the old scene: wait for one stamped after the
        // call (an image in flight may arrive after the reply).
        let after = Instant::now();
        let deadline = after + Duration::from_secs(5);
        while Instant::now() < deadline {
            let latest = self.listener.shared.latest();
            let fresh_color = latest.colors.back().is_some_and(|c| c.stamp_ns > before);
            let fresh_depth = latest.depths.back().is_some_and(|d| d.stamp_ns > before);
            let fresh_joints = latest.joints.as_ref().is_some_and(|(at, _, _)| *at > after);
            drop(latest);
            if fresh_color && fresh_depth && fresh_joints {
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        tracing::warn!("no camera frame from after the reset within 5 s");
        true
    }

    /// The simulator's fault injection: turn its camera off (`false`) or on; false on a
    /// real robot.
    pub fn sim_camera(&self, on: bool) -> bool {
        self.call_sim(&self.sim_camera[usize::from(on)], Duration::from_secs(1))
            .is_some_and(|r| r.success)
    }

    /// What has arrived on each topic, and what was dropped.
    pub fn stats(&self) -> &BridgeStats {
        &self.listener.shared.stats
    }

    fn stale(&self, what: &str, received: Instant) -> Option<String> {
        let age = received.elapsed();
        (age > self.options.stale_after()).then(|| {
            format!(
                "the newest {what} is {} ms old (more than {} ms)",
                age.as_millis(),
                self.options.stale_after_ms
            )
        })
    }

    /// Why the robot may not move now, if it may not.
    fn hold_reason(&self) -> Option<RobotError> {
        if self.stop.load(Ordering::Relaxed) {
            return Some(RobotError::Stopped("the stop flag is raised".into()));
        }
        self.stale_reason()
    }

    /// Why the observations are too old to act on, if they are.
    fn stale_reason(&self) -> Option<RobotError> {
        let latest = self.listener.shared.latest();
        let joints = match &latest.joints {
            Some((at, _, _)) => self.stale(topics::JOINT_STATES.base, *at),
            None => Some("no joint state yet".into()),
        };
        let color = match latest.colors.back() {
            Some(frame) => self.stale("colour image", frame.received),
            None => Some("no colour image yet".into()),
        };
        let depth = match latest.depths.back() {
            Some(frame) => self.stale("depth image", frame.received),
            None => Some("no depth image yet".into()),
        };
        color.or(depth).or(joints).map(RobotError::Stale)
    }

    fn goal_message(&self, goal: &StretchJoints) -> FollowJointTrajectoryGoal {
        let names = [
            "joint_lift",
            self.options.arm_joint.as_str(),
            "joint_wrist_yaw",
            "joint_wrist_pitch",
            "joint_wrist_roll",
            "joint_gripper_finger_left",
            "joint_head_pan",
            "joint_head_tilt",
        ];
        FollowJointTrajectoryGoal {
            trajectory: JointTrajectory {
                // A zero stamp: "start now", the only stamp trajectory mode accepts.
                joint_names: names.iter().map(|n| (*n).to_owned()).collect(),
                points: vec![JointTrajectoryPoint {
                    positions: goal.to_array().to_vec(),
                    time_from_start: RosDuration { sec: 0, nanosec: 0 },
                    ..JointTrajectoryPoint::default()
                }],
                ..JointTrajectory::default()
            },
            ..FollowJointTrajectoryGoal::default()
        }
    }

    /// Cancel `goal_id`; when the driver does not confirm it, stop the robot outright.
    fn cancel(&self, goal_id: ros2_client::action::GoalId) {
        let cancelled = self.listener.runtime.block_on(async {
            tokio::time::timeout(
                CALL_TIMEOUT,
                self.action
                    .async_cancel_goal(goal_id, ros2_client::builtin_interfaces::Time::ZERO),
            )
            .await
        });
        let failure = match cancelled {
            Ok(Ok(response)) => {
                tracing::info!("goal cancelled ({:?})", response.return_code);
                return;
            }
            Ok(Err(e)) => format!("cancelling the goal failed: {e:?}"),
            Err(_) => format!("the driver did not answer the cancel within {CALL_TIMEOUT:?}"),
        };
        tracing::error!("{failure}; calling /{}", topics::STOP_THE_ROBOT);
        let stopped = self.listener.runtime.block_on(async {
            tokio::time::timeout(
                CALL_TIMEOUT,
                self.stop_the_robot
                    .async_call_service(Ros(TriggerRequest::default())),
            )
            .await
        });
        match stopped {
            Ok(Ok(Ros(r))) if r.success => tracing::warn!("the robot was stopped: {}", r.message),
            other => tracing::error!(
                "/{} failed too ({other:?}): the robot may still be moving; use its runstop",
                topics::STOP_THE_ROBOT
            ),
        }
    }
}

/// A subscription's read loop, made on the thread that runs it (ros2-client's streams are
/// not `Send`, so they cannot move between a multi-threaded runtime's workers).
type ReadLoop = Box<dyn FnOnce() -> futures::future::LocalBoxFuture<'static, ()> + Send>;

fn subscribe_all(node: &mut Node, shared: &Arc<Shared>) -> Result<Vec<ReadLoop>, RobotError> {
    fn read_loop<M, F>(
        node: &mut Node,
        spec: TopicSpec,
        qos: ros2_client::QosProfile,
        shared: &Arc<Shared>,
        handle: F,
    ) -> Result<ReadLoop, RobotError>
    where
        M: serde::Serialize + serde::de::DeserializeOwned + Send + 'static,
        F: Fn(&Shared, M) + Send + 'static,
    {
        let topic = node
            .create_topic(
                &spec.name().map_err(from_ros2)?,
                ros2_client::MessageTypeName::new(spec.package, spec.type_name),
                &qos,
            )
            .map_err(|e| driver_error(&format!("the topic {}", spec.ros_name()), e))?;
        let subscription = node
            .create_subscription::<Ros<M>>(&topic, Some(qos))
            .map_err(|e| driver_error(&format!("subscribing to {}", spec.ros_name()), e))?;
        let shared = shared.clone();
        Ok(Box::new(move || {
            Box::pin(async move {
                let stream = subscription.async_stream();
                futures::pin_mut!(stream);
                while let Some(item) = stream.next().await {
                    match item {
                        Ok((Ros(message), _info)) => handle(&shared, message),
                        // A sample that does not deserialise as the type (wrong layout, cut short).
                        Err(e) => shared
                            .stats
                            .dropped(&spec, format!("not a valid {}: {e:?}", spec.type_name)),
                    }
                }
            })
        }))
    }
    Ok(vec![
        read_loop::<Image, _>(node, topics::COLOR, topics::sensor_qos(), shared, on_color)?,
        read_loop::<Image, _>(node, topics::DEPTH, topics::sensor_qos(), shared, on_depth)?,
        read_loop::<CameraInfo, _>(node, topics::COLOR_INFO, topics::sensor_qos(), shared, on_info)?,
        // Only counted, for the check: the aligned depth image shares the colour image's K.
        read_loop::<CameraInfo, _>(
            node,
            topics::DEPTH_INFO,
            topics::sensor_qos(),
            shared,
            |s, info| match intrinsics_of(&info) {
                Ok(_) => s.stats.received(&topics::DEPTH_INFO),
                Err(e) => s.stats.dropped(&topics::DEPTH_INFO, e),
            },
        )?,
        // Best effort matches the driver's reliable writer too, and a late state is useless.
        read_loop::<JointState, _>(
            node,
            topics::JOINT_STATES,
            topics::sensor_qos(),
            shared,
            on_joints,
        )?,
        read_loop::<TFMessage, _>(node, topics::TF, topics::reliable_qos(100), shared, |s, m| {
            on_tf(s, &topics::TF, m, false)
        })?,
        read_loop::<TFMessage, _>(
            node,
            topics::TF_STATIC,
            topics::static_qos(100),
            shared,
            |s, m| on_tf(s, &topics::TF_STATIC, m, true),
        )?,
    ])
}

impl JointDriver for Ros2Robot {
    fn joints(&self) -> StretchJoints {
        // `connect` waited for a joint state, so there is one; its age is checked before any
        // command (`hold_reason`).
        self.listener
            .shared
            .latest()
            .joints
            .as_ref()
            .map(|(_, joints, _)| *joints)
            .unwrap_or_else(|| {
                self.kinematics
                    .limits()
                    .clamp(&StretchJoints::from_array([0.0; 8]))
            })
    }

    fn drive(&mut self, command: &SafeCommand) -> Result<Motion, RobotError> {
        if let Some(reason) = self.hold_reason() {
            return Err(reason);
        }
        let goal_timeout = BridgeOptions::seconds(self.options.goal_timeout_s, "--goal-timeout")?;
        let goal = *command.goal();
        let message = self.goal_message(&goal);
        let started = Instant::now();
        // The goal's id is known before the driver answers, so a goal whose answer is lost
        // can still be cancelled.
        let (request, goal_id) = self
            .action
            .send_goal(Ros(message))
            .map_err(|e| driver_error("sending the trajectory goal", e))?;
        let answer = self.listener.runtime.block_on(async {
            tokio::time::timeout(
                CALL_TIMEOUT,
                self.action.goal_client().async_receive_response(request),
            )
            .await
        });
        let response = match answer {
            Ok(Ok(response)) => response,
            Ok(Err(e)) => {
                self.cancel(goal_id);
                return Err(driver_error("the driver's answer to the trajectory goal", e));
            }
            Err(_) => {
                self.cancel(goal_id);
                return Err(RobotError::Driver(
                    "the driver did not answer the trajectory goal".into(),
                ));
            }
        };
        if !response.accepted {
            return Err(RobotError::Driver(
                "the driver rejected the trajectory goal".into(),
            ));
        }
        // The result future runs while this thread watches the stop flag and the ages.
        enum End {
            Result(GoalStatusEnum, FollowJointTrajectoryResult),
            Failed(String),
            Hold(RobotError),
            TimedOut,
        }
        let end = self.listener.runtime.block_on(async {
            let result = self.action.async_request_result(goal_id);
            futures::pin_mut!(result);
            let mut tick = tokio::time::interval(WATCH_EVERY);
            loop {
                tokio::select! {
                    // The result first: its first poll sends the request for it, which the
                    // driver needs before it can answer.
                    biased;
                    r = &mut result => break match r {
                        Ok((status, Ros(result))) => End::Result(status, result),
                        Err(e) => End::Failed(format!("{e:?}")),
                    },
                    _ = tick.tick() => {
                        if let Some(reason) = self.hold_reason() {
                            break End::Hold(reason);
                        }
                        if started.elapsed() > goal_timeout {
                            break End::TimedOut;
                        }
                    }
                }
            }
        });
        let timed_out = |this: &Self| Motion {
            reached: this.wait_until_reached(&goal, Duration::ZERO),
            timed_out: true,
            seconds: started.elapsed().as_secs_f64(),
            limited: false,
        };
        match end {
            End::Result(status, result) => match result.error_code {
                FollowJointTrajectoryResult::SUCCESSFUL if status == GoalStatusEnum::Succeeded => {
                    // The goal's end is reported before the joint state that shows it may arrive.
                    let reached = self.wait_until_reached(&goal, Duration::from_millis(300));
                    Ok(Motion {
                        reached,
                        timed_out: false,
                        seconds: started.elapsed().as_secs_f64(),
                        limited: false,
                    })
                }
                // The joints did not get there in time: as a time-out in the simulator, the
                // episode goes on from wherever the arm is.
                FollowJointTrajectoryResult::PATH_TOLERANCE_VIOLATED
                | FollowJointTrajectoryResult::GOAL_TOLERANCE_VIOLATED => {
                    tracing::warn!("the driver: {}", result.error_string);
                    Ok(timed_out(self))
                }
                FollowJointTrajectoryResult::SUCCESSFUL => {
                    Err(RobotError::Driver(format!("the goal ended {status:?}")))
                }
                code => Err(RobotError::Driver(format!(
                    "the driver ended the goal with error {code}: {}",
                    result.error_string
                ))),
            },
            End::Failed(e) => {
                // Whatever happened to the answer, the goal may still be running.
                self.cancel(goal_id);
                Err(RobotError::Driver(format!("waiting for the goal's result: {e}")))
            }
            End::Hold(reason) => {
                tracing::warn!("cancelling the motion: {reason}");
                self.cancel(goal_id);
                Err(reason)
            }
            End::TimedOut => {
                tracing::warn!("the motion took longer than {goal_timeout:?}: cancelling it");
                self.cancel(goal_id);
                Ok(timed_out(self))
            }
        }
    }
}

impl Ros2Robot {
    fn wait_until_reached(&self, goal: &StretchJoints, within: Duration) -> bool {
        let deadline = Instant::now() + within;
        let goal = goal.to_array();
        loop {
            let now = self.joints().to_array();
            if (0..8).all(|k| (now[k] - goal[k]).abs() <= REACHED_TOLERANCE[k]) {
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Robot for Ros2Robot {
    fn observe(&mut self) -> Result<Observation, RobotError> {
        if let Some(stale) = self.stale_reason() {
            return Err(stale);
        }
        self.listener
            .observe(
                &self.kinematics,
                self.options.pair_tolerance_ms,
                self.options.stale_after(),
            )
            .map(|(observation, _)| observation)
    }

    fn kinematics(&self) -> &StretchKinematics {
        &self.kinematics
    }

    fn safety(&self) -> &SafetyLimits {
        &self.safety
    }

    fn ik_options(&self) -> &IkOptions {
        &self.ik
    }
}
