//! The robot's topics as they arrive: each message checked on the bridge's own threads,
//! the newest kept for [`super::Ros2Robot`] to pair and read.

use super::*;
use crate::robot::RobotError;
use crate::robot::kinematics::{StretchJoints, StretchKinematics};
use crate::ros2::topics::{self, TopicSpec};
use crate::ros2::{DdsConfig, Ros};
use crate::store::recording::tf::{MAX_LIVE_FRAMES, TfBuffer, frame_name, pose_from_transform};
use crate::store::recording::topics::{BASE_FRAME, CAMERA_FRAME};
use futures::StreamExt;
use ros2_client::{Context, Node};
use saner_shared::camera::{ImageOrientation, Intrinsics};
use saner_shared::demo::Observation;
use saner_shared::ros::image::{depth_units, rgb_pixels};
use saner_shared::ros::sensor_msgs::{CameraInfo, Image, JointState};
use saner_shared::ros::tf2_msgs::TFMessage;
use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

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
    pub(super) fn lock(&self) -> MutexGuard<'_, BTreeMap<String, TopicCounts>> {
        self.topics.lock().unwrap_or_else(|e| e.into_inner())
    }
    pub(super) fn received(&self, topic: &TopicSpec) {
        let now = Instant::now();
        let mut topics = self.lock();
        let counts = topics.entry(topic.ros_name()).or_default();
        counts.received += 1;
        counts.first.get_or_insert(now);
        counts.last = Some(now);
    }
    pub(super) fn dropped(&self, topic: &TopicSpec, problem: String) {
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
pub(super) struct Frame<T> {
    pub(super) stamp_ns: u64,
    pub(super) received: Instant,
    pub(super) frame_id: String,
    pub(super) width: u32,
    pub(super) height: u32,
    pub(super) pixels: Vec<T>,
}

/// A joint state as read: when it arrived, the Stretch's joints, and every joint by name.
pub(super) type JointReading = (Instant, StretchJoints, Vec<(String, f32)>);

#[derive(Debug, Default)]
pub(super) struct Latest {
    pub(super) colors: VecDeque<Frame<u8>>,
    pub(super) depths: VecDeque<Frame<u16>>,
    pub(super) info: Option<(Instant, Intrinsics, u32, u32)>,
    pub(super) joints: Option<JointReading>,
    pub(super) tf: TfBuffer,
}

#[derive(Debug, Default)]
pub(super) struct Shared {
    pub(super) latest: Mutex<Latest>,
    pub(super) stats: BridgeStats,
}

impl Shared {
    pub(super) fn latest(&self) -> MutexGuard<'_, Latest> {
        self.latest.lock().unwrap_or_else(|e| e.into_inner())
    }
}

pub(super) fn stamp_ns(t: &saner_shared::ros::builtin_interfaces::Time) -> u64 {
    t.to_nanos().unwrap_or(0)
}

pub(super) fn push_frame<T>(queue: &mut VecDeque<Frame<T>>, frame: Frame<T>) {
    if queue.len() >= PAIRING_WINDOW {
        queue.pop_front();
    }
    queue.push_back(frame);
}

/// A camera image, decoded by `decode` and queued by `queue` for pairing, or dropped and
/// counted under `spec`.
pub(super) fn on_image<T>(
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

pub(super) fn on_color(shared: &Shared, image: Image) {
    on_image(shared, &topics::COLOR, image, rgb_pixels, |l| &mut l.colors);
}

pub(super) fn on_depth(shared: &Shared, image: Image) {
    on_image(shared, &topics::DEPTH, image, depth_units, |l| &mut l.depths);
}

/// The pinhole model of a `CameraInfo`, or why it is not one.
pub fn intrinsics_of(info: &CameraInfo) -> Result<Intrinsics, String> {
    info.intrinsics().map_err(|e| format!("K: {e}"))
}

pub(super) fn on_info(shared: &Shared, info: CameraInfo) {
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

pub(super) fn on_joints(shared: &Shared, state: JointState) {
    match joints_of(&state) {
        Ok((joints, named)) => {
            shared.stats.received(&topics::JOINT_STATES);
            shared.latest().joints = Some((Instant::now(), joints, named));
        }
        Err(e) => shared.stats.dropped(&topics::JOINT_STATES, e),
    }
}

pub(super) fn on_tf(shared: &Shared, topic: &TopicSpec, message: TFMessage, fixed: bool) {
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
    pub(super) runtime: tokio::runtime::Runtime,
    // Kept alive: dropping the node or context ends the subscriptions.
    pub(super) context: Context,
    pub(super) node: Node,
    pub(super) shared: Arc<Shared>,
    pub(super) _stop_reading: futures::channel::oneshot::Sender<()>,
}

impl std::fmt::Debug for Listener {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Listener").finish_non_exhaustive()
    }
}

impl Listener {
    /// Join the domain as the node `saner_agent` and subscribe to every topic in
    /// [`topics::OBSERVED`].
    pub fn start(dds: &DdsConfig) -> Result<Self, RobotError> {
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
        let loops = subscribe_all(&mut node, dds, &shared)?;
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

/// A subscription's read loop, made on the thread that runs it (ros2-client's streams are
/// not `Send`, so they cannot move between a multi-threaded runtime's workers).
pub(super) type ReadLoop = Box<dyn FnOnce() -> futures::future::LocalBoxFuture<'static, ()> + Send>;

pub(super) fn subscribe_all(
    node: &mut Node,
    dds: &DdsConfig,
    shared: &Arc<Shared>,
) -> Result<Vec<ReadLoop>, RobotError> {
    fn read_loop<M, F>(
        node: &mut Node,
        dds: &DdsConfig,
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
                &dds.topic_name(&spec).map_err(from_ros2)?,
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
        read_loop::<Image, _>(node, dds, topics::COLOR, topics::sensor_qos(), shared, on_color)?,
        read_loop::<Image, _>(node, dds, topics::DEPTH, topics::sensor_qos(), shared, on_depth)?,
        read_loop::<CameraInfo, _>(
            node,
            dds,
            topics::COLOR_INFO,
            topics::sensor_qos(),
            shared,
            on_info,
        )?,
        // Only counted, for the check: the aligned depth image shares the colour image's K.
        read_loop::<CameraInfo, _>(
            node,
            dds,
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
            dds,
            topics::JOINT_STATES,
            topics::sensor_qos(),
            shared,
            on_joints,
        )?,
        read_loop::<TFMessage, _>(
            node,
            dds,
            topics::TF,
            topics::reliable_qos(100),
            shared,
            |s, m| on_tf(s, &topics::TF, m, false),
        )?,
        read_loop::<TFMessage, _>(
            node,
            dds,
            topics::TF_STATIC,
            topics::static_qos(100),
            shared,
            |s, m| on_tf(s, &topics::TF_STATIC, m, true),
        )?,
    ])
}
