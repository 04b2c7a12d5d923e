//! What is shown of the agent's step, wherever it goes: the page's cloud (the points the
//! policy saw, with both streams' attention), and the same as ROS 2 messages for RViz2,
//! Foxglove and recorded episodes: the cloud as PointCloud2 in `base_link`, the MRP, the
//! predicted end-effector pose and the gripper opening as markers, the modules and the
//! episode as versioned JSON, and the action. No I/O: [`crate::ros2::state`] publishes these,
//! [`crate::store::episode_recorder`] writes them into a bag.

use crate::robot::{Action, action_pose};
use saner_shared::cloud::PointKind;
use saner_shared::model::Decision;
use saner_shared::rng::Rng;
use saner_shared::ros::builtin_interfaces::{Duration, Time};
use saner_shared::ros::geometry_msgs::{Point, Pose, Quaternion, Vector3};
use saner_shared::ros::sensor_msgs::{PointCloud2, PointField};
use saner_shared::ros::std_msgs::{ColorRGBA, Header, StringMessage};
use saner_shared::ros::visualization_msgs::{Marker, MarkerArray};
use saner_shared::wire::messages::{EpisodeStatus, ModulesStatus, spread_attention};

/// The topics of the agent's state, as Saner names them (a namespace and remappings move
/// them on a robot: [`crate::ros2::names`]).
pub const CLOUD_TOPIC: &str = "/saner/cloud";
pub const MARKERS_TOPIC: &str = "/saner/markers";
pub const STATUS_TOPIC: &str = "/saner/status";
/// Each action as versioned JSON (recorded episodes only).
pub const ACTION_TOPIC: &str = "/saner/action";

/// How far a point of the page's cloud takes the attention of its nearest attended point:
/// the streams attend over their reduced clouds (every few centimetres at the agent's voxel
/// sizes), and each point the page draws takes the weight of the reduced point nearest it.
const ATTENTION_REACH_M: f32 = 0.08;

/// What is shown of one decision: the cloud the policy's action stream saw, its current
/// view and the gripper's lattice (its context points, the scene as the episode began, are
/// left out: once something moves they would show it twice), at most `max_points` of it,
/// with both streams' attention spread over it.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveCloud {
    pub points: Vec<[f32; 3]>,
    pub colours: Vec<[u8; 3]>,
    /// `None` for a policy without an MRP stream.
    pub mrp_attention: Option<Vec<f32>>,
    pub action_attention: Vec<f32>,
}

impl LiveCloud {
    /// The ROS 2 view of this cloud with `decision`'s MRP and action.
    pub fn view<'a>(&'a self, decision: &'a Decision, stamp_ns: u64) -> StepView<'a> {
        StepView {
            stamp_ns,
            points: &self.points,
            colours: &self.colours,
            mrp_attention: self.mrp_attention.as_deref(),
            action_attention: &self.action_attention,
            mrp: decision.mrp,
            action: &decision.action,
        }
    }
}

pub fn live_cloud(decision: &Decision, max_points: usize, rng: &mut Rng) -> LiveCloud {
    let cloud = &decision.action_cloud;
    let (positions, colours): (Vec<[f32; 3]>, Vec<[u8; 3]>) = cloud
        .positions()
        .iter()
        .zip(cloud.colors())
        .zip(cloud.kinds())
        .filter(|(_, kind)| **kind != PointKind::Context)
        .map(|((p, c), _)| (*p, *c))
        .unzip();
    let (points, colours) = uniform_subset(positions, colours, max_points, rng);
    let mrp_attention = (!decision.mrp_attention.is_empty())
        .then(|| spread_attention(&points, &decision.mrp_attention, ATTENTION_REACH_M));
    let action_attention = spread_attention(&points, &decision.action_attention, ATTENTION_REACH_M);
    LiveCloud {
        points,
        colours,
        mrp_attention,
        action_attention,
    }
}

/// At most `max_points` of the points, drawn uniformly (a partial Fisher-Yates shuffle).
pub fn uniform_subset(
    mut positions: Vec<[f32; 3]>,
    mut colours: Vec<[u8; 3]>,
    max_points: usize,
    rng: &mut Rng,
) -> (Vec<[f32; 3]>, Vec<[u8; 3]>) {
    if positions.len() > max_points {
        for i in 0..max_points {
            let j = i + (rng.next_u64() % (positions.len() - i) as u64) as usize;
            positions.swap(i, j);
            colours.swap(i, j);
        }
        positions.truncate(max_points);
        colours.truncate(max_points);
    }
    (positions, colours)
}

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

/// A colour with no transparency.
const fn opaque(r: f32, g: f32, b: f32) -> ColorRGBA {
    ColorRGBA { r, g, b, a: 1.0 }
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
    let green = opaque(0.1, 0.9, 0.4);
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
    let Some((tip, approach)) = approach(a) else {
        let delete = |id| Marker {
            action: Marker::DELETE,
            ..marker(view.stamp_ns, id, Marker::ARROW, ColorRGBA::default())
        };
        return MarkerArray {
            markers: vec![mrp, delete(TARGET_MARKER), delete(GRIPPER_MARKER)],
        };
    };
    let tail = tip - approach * ARROW_LENGTH_M;
    let red = opaque(0.9, 0.1, 0.1);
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
    let white = opaque(1.0, 1.0, 1.0);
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

/// The status JSON: `{"version", "modules", "episode"}`, the page's own two messages
/// (`modules` is `null` where no learner's modules are known: a recorded episode).
pub fn status_message(modules: Option<&ModulesStatus>, episode: &EpisodeStatus) -> StringMessage {
    let json = serde_json::json!({
        "version": STATUS_VERSION,
        "modules": modules,
        "episode": episode,
    });
    StringMessage {
        data: json.to_string(),
    }
}

/// Where an action puts the gripper and the way it approaches there (its z axis), in the
/// base frame; `None` for an action with no valid pose.
pub fn approach(action: &Action) -> Option<(nalgebra::Vector3<f64>, nalgebra::Vector3<f64>)> {
    let pose = action_pose(action).ok()?;
    Some((pose.translation.vector, pose.rotation * nalgebra::Vector3::z()))
}

/// The episode after step `step` decided `action`: its step count and completion (0 for a
/// non-finite estimate, which JSON cannot carry).
pub fn advance(episode: &mut EpisodeStatus, step: usize, action: &Action) {
    episode.step = step;
    episode.completion = if action.completion.is_finite() {
        action.completion
    } else {
        0.0
    };
}

/// An action as versioned JSON: `{"version", "module", "position", "quaternion", "gripper",
/// "completion"}` (a non-finite number becomes `null`).
pub fn action_message(action: &Action, module: Option<usize>) -> StringMessage {
    let json = serde_json::json!({
        "version": STATUS_VERSION,
        "module": module,
        "position": action.position,
        "quaternion": action.quaternion,
        "gripper": action.gripper,
        "completion": action.completion,
    });
    StringMessage {
        data: json.to_string(),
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
        let json: serde_json::Value =
            serde_json::from_str(&status_message(Some(&modules), &episode).data).unwrap();
        assert_eq!(json["version"], STATUS_VERSION);
        assert_eq!(json["modules"]["method"], "saner");
        assert_eq!(json["episode"]["step"], episode.step);
    }

    /// The Foxglove layout in the repository opens a recorded episode: it colours the cloud
    /// by a field the cloud has, and its panels name topics a recording carries.
    #[test]
    fn the_foxglove_layout_names_what_a_recorded_episode_holds() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../foxglove/saner-episode.json");
        let layout: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        let panels = layout["configById"].as_object().unwrap();
        let three_d = &panels["3D!saner"];
        assert_eq!(three_d["followTf"], "base_link");
        let cloud = &three_d["topics"][CLOUD_TOPIC];
        assert_eq!(cloud["colorMode"], "colormap");
        let field = cloud["colorField"].as_str().unwrap();
        assert!(
            CLOUD_FIELDS.contains(&field) && field.ends_with("attention"),
            "{field}"
        );
        assert_eq!(three_d["topics"][MARKERS_TOPIC]["visible"], true);
        assert_eq!(
            panels["RawMessages!status"]["topicPath"],
            format!("{STATUS_TOPIC}.data")
        );
        assert_eq!(
            panels["RawMessages!action"]["topicPath"],
            format!("{ACTION_TOPIC}.data")
        );
        assert_eq!(
            panels["Image!saner"]["imageMode"]["imageTopic"],
            crate::store::recording::topics::COLOR_IMAGE
        );
        // Every panel the layout places is configured.
        fn leaves(node: &serde_json::Value, out: &mut Vec<String>) {
            match node {
                serde_json::Value::String(id) => out.push(id.clone()),
                serde_json::Value::Object(split) => {
                    leaves(&split["first"], out);
                    leaves(&split["second"], out);
                }
                _ => panic!("a layout node is a panel id or a split: {node}"),
            }
        }
        let mut placed = Vec::new();
        leaves(&layout["layout"], &mut placed);
        assert!(placed.iter().all(|id| panels.contains_key(id)), "{placed:?}");
        assert_eq!(placed.len(), panels.len());
    }
}
