//! The agent's state on ROS 2, so RViz2, Foxglove and `ros2 bag record` see what the page
//! sees: the cloud the policy saw with both streams' attention ([`topics::AGENT_CLOUD`]), the
//! MRP, the predicted end-effector pose and the gripper opening as markers
//! ([`topics::AGENT_MARKERS`]), and the modules and the episode as versioned JSON
//! ([`topics::AGENT_STATUS`]), each under the configured namespace and remappings.

use super::{DdsConfig, Ros, Ros2Error, TopicPublisher, topic_publisher, topic_publisher_with, topics};
use crate::robot::{Action, action_pose};
use ros2_client::{Context, Node};
use saner_shared::ros::builtin_interfaces::{Duration, Time};
use saner_shared::ros::geometry_msgs::{Point, Pose, Quaternion, Vector3};
use saner_shared::ros::sensor_msgs::{PointCloud2, PointField};
use saner_shared::ros::std_msgs::{ColorRGBA, Header, StringMessage};
use saner_shared::ros::visualization_msgs::{Marker, MarkerArray};
use saner_shared::wire::messages::{EpisodeStatus, ModulesStatus};

/// The frame every message of the agent's state is in.
pub const FRAME: &str = "base_link";
/// The markers' namespace (Marker's `ns`), which RViz lists them under.
pub const MARKER_NAMESPACE: &str = "saner";
/// Marker ids, one per thing drawn.
pub const MRP_MARKER: i32 = 0;
pub const TARGET_MARKER: i32 = 1;
pub const GRIPPER_MARKER: i32 = 2;
/// The version of the status JSON (the page's wire version: its parts are the page's
/// messages).
pub const STATUS_VERSION: u32 = saner_shared::wire::messages::VERSION;

/// One step as the page shows it: the points drawn, with their colours and each stream's
/// attention per point, the MRP and the action.
#[derive(Debug, Clone, Copy)]
pub struct StepView<'a> {
    pub stamp_ns: u64,
    pub points: &'a [[f32; 3]],
    pub colours: &'a [[u8; 3]],
    /// Per point; `None` for a policy without an MRP stream.
    pub mrp_attention: Option<&'a [f32]>,
    pub action_attention: &'a [f32],
    pub mrp: [f32; 3],
    pub action: &'a Action,
}

fn header(stamp_ns: u64) -> Header {
    Header {
        stamp: Time::from_nanos(stamp_ns).unwrap_or_default(),
        frame_id: FRAME.into(),
    }
}

/// The fields of [`cloud_message`], in order: x, y, z, rgb (PCL's packed colour: `0x00RRGGBB`
/// read as a float32, which RViz2 and Foxglove colour by) and the two attentions, each a
/// float32, 24 bytes a point.
pub const CLOUD_FIELDS: [&str; 6] = ["x", "y", "z", "rgb", "mrp_attention", "action_attention"];

/// A step's cloud as a `sensor_msgs/PointCloud2`, little-endian, one row. A policy without
/// an MRP stream has zero MRP attention; a point the view lacks a weight for, zero too.
pub fn cloud_message(view: &StepView) -> PointCloud2 {
    let fields = CLOUD_FIELDS
        .iter()
        .enumerate()
        .map(|(i, name)| PointField {
            name: (*name).into(),
            offset: 4 * i as u32,
            datatype: PointField::FLOAT32,
            count: 1,
        })
        .collect();
    let point_step = 4 * CLOUD_FIELDS.len();
    let n = view.points.len();
    let mut data = Vec::with_capacity(n * point_step);
    for (i, p) in view.points.iter().enumerate() {
        let [r, g, b] = view.colours.get(i).copied().unwrap_or([0; 3]);
        let rgb = f32::from_bits(u32::from_be_bytes([0, r, g, b]));
        let mrp = view.mrp_attention.and_then(|a| a.get(i)).copied().unwrap_or(0.0);
        let action = view.action_attention.get(i).copied().unwrap_or(0.0);
        for v in [p[0], p[1], p[2], rgb, mrp, action] {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    PointCloud2 {
        header: header(view.stamp_ns),
        height: 1,
        width: n as u32,
        fields,
        is_bigendian: false,
        point_step: point_step as u32,
        row_step: (n * point_step) as u32,
        data,
        is_dense: view.points.iter().all(|p| p.iter().all(|v| v.is_finite())),
    }
}

fn point(p: [f32; 3]) -> Point {
    Point {
        x: f64::from(p[0]),
        y: f64::from(p[1]),
        z: f64::from(p[2]),
    }
}

fn marker(stamp_ns: u64, id: i32, kind: i32, color: ColorRGBA) -> Marker {
    Marker {
        header: header(stamp_ns),
        ns: MARKER_NAMESPACE.into(),
        id,
        kind,
        action: Marker::ADD,
        color,
        // Zero: kept until replaced, as the page keeps its last frame.
        lifetime: Duration::default(),
        ..Marker::default()
    }
}

/// How long the predicted pose's arrow is, m: it ends at the target, along the gripper's
/// approach (its z axis).
const ARROW_LENGTH_M: f64 = 0.15;

/// A step's markers: the MRP as a green sphere, the predicted end-effector pose as a red
/// arrow along the gripper's approach ending at the target, and the gripper opening as text
/// above the target. An action without a valid pose deletes the arrow and the text rather
/// than leave the last ones standing.
pub fn markers_message(view: &StepView) -> MarkerArray {
    let green = ColorRGBA {
        r: 0.1,
        g: 0.9,
        b: 0.4,
        a: 1.0,
    };
    let mut mrp = marker(view.stamp_ns, MRP_MARKER, Marker::SPHERE, green);
    mrp.pose = Pose {
        position: point(view.mrp),
        orientation: Quaternion::default(),
    };
    mrp.scale = Vector3 {
        x: 0.04,
        y: 0.04,
        z: 0.04,
    };
    let a = view.action;
    let Ok(target) = action_pose(a) else {
        let delete = |id| Marker {
            action: Marker::DELETE,
            ..marker(view.stamp_ns, id, Marker::ARROW, ColorRGBA::default())
        };
        return MarkerArray {
            markers: vec![mrp, delete(TARGET_MARKER), delete(GRIPPER_MARKER)],
        };
    };
    let tip = target.translation.vector;
    let approach = target.rotation * nalgebra::Vector3::z();
    let tail = tip - approach * ARROW_LENGTH_M;
    let red = ColorRGBA {
        r: 0.9,
        g: 0.1,
        b: 0.1,
        a: 1.0,
    };
    let mut arrow = marker(view.stamp_ns, TARGET_MARKER, Marker::ARROW, red);
    // With two points an arrow runs from the first to the second: scale is the shaft's
    // diameter, the head's diameter and the head's length.
    arrow.points = vec![
        Point {
            x: tail.x,
            y: tail.y,
            z: tail.z,
        },
        Point {
            x: tip.x,
            y: tip.y,
            z: tip.z,
        },
    ];
    arrow.scale = Vector3 {
        x: 0.01,
        y: 0.02,
        z: 0.03,
    };
    let white = ColorRGBA {
        r: 1.0,
        g: 1.0,
        b: 1.0,
        a: 1.0,
    };
    let mut text = marker(view.stamp_ns, GRIPPER_MARKER, Marker::TEXT_VIEW_FACING, white);
    text.pose = Pose {
        position: Point {
            x: tip.x,
            y: tip.y,
            z: tip.z + 0.08,
        },
        orientation: Quaternion::default(),
    };
    // A text marker's height is scale.z.
    text.scale.z = 0.04;
    text.text = format!("gripper {:.2} rad", a.gripper);
    MarkerArray {
        markers: vec![mrp, arrow, text],
    }
}

/// The status JSON: `{"version", "modules", "episode"}`, the page's own two messages.
pub fn status_message(modules: &ModulesStatus, episode: &EpisodeStatus) -> StringMessage {
    let json = serde_json::json!({
        "version": STATUS_VERSION,
        "modules": modules,
        "episode": episode,
    });
    StringMessage {
        data: json.to_string(),
    }
}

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
            .publish(Ros(status_message(modules, episode)))
            .map_err(Ros2Error::dds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn action() -> Action {
        Action {
            position: [0.1, -0.5, 0.8],
            // Gripper z along base -z: pointing down.
            quaternion: [1.0, 0.0, 0.0, 0.0],
            gripper: 0.25,
            completion: 0.5,
        }
    }

    #[test]
    fn the_cloud_carries_positions_packed_colours_and_both_attentions() {
        let points = [[1.0, 2.0, 3.0], [-0.5, 0.25, 0.125]];
        let colours = [[255, 128, 1], [0, 0, 0]];
        let a = action();
        let view = StepView {
            stamp_ns: 1_500_000_000,
            points: &points,
            colours: &colours,
            mrp_attention: Some(&[0.75, 0.0]),
            action_attention: &[0.0, 1.0],
            mrp: [0.0; 3],
            action: &a,
        };
        let cloud = cloud_message(&view);
        assert_eq!(
            (cloud.width, cloud.height, cloud.point_step, cloud.row_step),
            (2, 1, 24, 48)
        );
        assert_eq!(cloud.header.frame_id, "base_link");
        assert_eq!(
            (cloud.header.stamp.sec, cloud.header.stamp.nanosec),
            (1, 500_000_000)
        );
        let names: Vec<&str> = cloud.fields.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, CLOUD_FIELDS);
        assert!(
            cloud
                .fields
                .iter()
                .all(|f| f.datatype == PointField::FLOAT32 && f.count == 1)
        );
        let value = |point: usize, field: usize| {
            let at = point * 24 + field * 4;
            f32::from_le_bytes(cloud.data[at..at + 4].try_into().unwrap())
        };
        assert_eq!([value(0, 0), value(0, 1), value(0, 2)], [1.0, 2.0, 3.0]);
        assert_eq!(value(0, 3).to_bits(), 0x00FF_8001, "0x00RRGGBB");
        assert_eq!((value(0, 4), value(0, 5)), (0.75, 0.0));
        assert_eq!((value(1, 4), value(1, 5)), (0.0, 1.0));
        // No MRP stream: its field is zero.
        let single = cloud_message(&StepView {
            mrp_attention: None,
            ..view
        });
        assert_eq!(single.data[16..20], 0f32.to_le_bytes());
    }

    #[test]
    fn the_markers_are_the_mrp_an_arrow_ending_at_the_target_and_the_gripper() {
        let a = action();
        let view = StepView {
            stamp_ns: 0,
            points: &[],
            colours: &[],
            mrp_attention: None,
            action_attention: &[],
            mrp: [0.3, -0.4, 0.9],
            action: &a,
        };
        let markers = markers_message(&view).markers;
        let ids: Vec<(i32, i32)> = markers.iter().map(|m| (m.id, m.kind)).collect();
        assert_eq!(
            ids,
            [
                (MRP_MARKER, Marker::SPHERE),
                (TARGET_MARKER, Marker::ARROW),
                (GRIPPER_MARKER, Marker::TEXT_VIEW_FACING)
            ]
        );
        let p = markers[0].pose.position;
        assert!((p.x - 0.3).abs() < 1e-6 && (p.y + 0.4).abs() < 1e-6 && (p.z - 0.9).abs() < 1e-6);
        let [tail, tip] = [markers[1].points[0], markers[1].points[1]];
        assert!((tip.x - 0.1).abs() < 1e-6 && (tip.y + 0.5).abs() < 1e-6 && (tip.z - 0.8).abs() < 1e-6);
        // Rotated half a turn about x, the gripper's z points down: the arrow comes from above.
        assert!((tail.z - tip.z - ARROW_LENGTH_M).abs() < 1e-6, "{tail:?} {tip:?}");
        assert_eq!(markers[2].text, "gripper 0.25 rad");

        let bad = Action {
            quaternion: [f32::NAN; 4],
            ..a
        };
        let markers = markers_message(&StepView { action: &bad, ..view }).markers;
        assert_eq!(markers.len(), 3);
        assert!(markers[1..].iter().all(|m| m.action == Marker::DELETE));
    }

    #[test]
    fn the_status_is_versioned_json_of_the_pages_messages() {
        let modules = ModulesStatus {
            method: "saner".into(),
            timesteps: 12,
            modules: Vec::new(),
        };
        let episode = EpisodeStatus {
            episode: 3,
            task_guess: Some("open-oven".into()),
            setting: None,
            module: 1,
            step: 4,
            max_steps: 21,
            completion: 0.5,
            score: None,
            end: None,
        };
        let json: serde_json::Value = serde_json::from_str(&status_message(&modules, &episode).data).unwrap();
        assert_eq!(json["version"], STATUS_VERSION);
        assert_eq!(json["modules"]["method"], "saner");
        assert_eq!(json["episode"]["step"], episode.step);
    }
}
