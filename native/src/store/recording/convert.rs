//! Between Saner's [`Observation`] and the ROS messages of one frame.
//!
//! * Images are written in the sensor's landscape layout, as the RealSense driver publishes
//!   them. An observation stored `RotatedClockwise` (the original system's upright portrait)
//!   is turned back counter-clockwise first, so a recording never depends on how Saner keeps
//!   images in memory; K always refers to the sensor image.
//! * Depth: Saner keeps u16 in 0.1 mm units, the driver publishes 16UC1 in millimetres. Writing
//!   divides by 10 with rounding (0 stays 0, "no reading"); reading multiplies by 10. A
//!   millimetre value beyond what 0.1 mm units can hold (more than 6554 mm) reads as 0, no
//!   reading; 6554 mm itself saturates at 65535.

use saner_shared::camera::ImageOrientation;
use saner_shared::demo::Observation;
use saner_shared::geometry::{Pose, pose_to_translation_quaternion};
use saner_shared::ros::builtin_interfaces::Time;
use saner_shared::ros::geometry_msgs::{Quaternion, Transform, TransformStamped, Vector3};
use saner_shared::ros::sensor_msgs::{CameraInfo, Image, JointState, RegionOfInterest};
use saner_shared::ros::std_msgs::Header;
use saner_shared::ros::tf2_msgs::TFMessage;

use crate::store::recording::topics::{BASE_FRAME, CAMERA_FRAME, END_EFFECTOR_FRAME, GRIPPER_JOINT};

/// Rotate a row-major image with `channels` values per pixel 90 degrees counter-clockwise:
/// the inverse of [`saner_shared::camera::rotate_clockwise`]. The result is `height` wide and
/// `width` tall. `None` if `data` does not hold `width x height x channels` values.
pub fn rotate_counterclockwise<T: Copy>(
    data: &[T],
    width: usize,
    height: usize,
    channels: usize,
) -> Option<Vec<T>> {
    let len = width.checked_mul(height)?.checked_mul(channels)?;
    if data.len() != len {
        return None;
    }
    let mut out = Vec::with_capacity(len);
    // Output row r is input column (width - 1 - r), read from the top row down.
    for r in 0..width {
        let col = width - 1 - r;
        for row in 0..height {
            let src = (row * width + col) * channels;
            out.extend_from_slice(data.get(src..src + channels)?);
        }
    }
    Some(out)
}

pub(crate) use saner_shared::ros::image::units_to_mm;

/// The five messages of one frame, all stamped `stamp`.
#[derive(Debug)]
pub(crate) struct FrameMessages {
    pub camera_info: CameraInfo,
    pub tf: TFMessage,
    pub joint_states: JointState,
    pub depth: Image,
    pub color: Image,
}

fn to_u32(v: usize, what: &str) -> Result<u32, String> {
    u32::try_from(v).map_err(|_| format!("{what} {v} does not fit a ROS image (u32)"))
}

fn check_pose(pose: &Pose, what: &str) -> Result<(), String> {
    let (t, q) = pose_to_translation_quaternion(pose);
    if t.iter().chain(&q).all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(format!("{what} has a NaN or infinite value"))
    }
}

/// `base_link <- child` at `stamp`, as `/tf` carries it.
pub(crate) fn transform(stamp: Time, child: &str, pose: &Pose) -> TransformStamped {
    let (t, q) = pose_to_translation_quaternion(pose);
    TransformStamped {
        header: Header {
            stamp,
            frame_id: BASE_FRAME.to_owned(),
        },
        child_frame_id: child.to_owned(),
        transform: Transform {
            translation: Vector3 {
                x: f64::from(t[0]),
                y: f64::from(t[1]),
                z: f64::from(t[2]),
            },
            rotation: Quaternion {
                x: f64::from(q[0]),
                y: f64::from(q[1]),
                z: f64::from(q[2]),
                w: f64::from(q[3]),
            },
        },
    }
}

/// The messages that record `obs` at `stamp`, or why `obs` cannot be recorded.
pub(crate) fn frame_messages(stamp: Time, obs: &Observation) -> Result<FrameMessages, String> {
    obs.image().map_err(|e| e.to_string())?;
    let k = obs.intrinsics.validated().map_err(|e| e.to_string())?;
    check_pose(&obs.base_from_camera, "base_from_camera")?;
    check_pose(&obs.base_from_ee, "base_from_ee")?;

    let (width, height, rgb, depth) = match obs.orientation {
        ImageOrientation::Sensor => (obs.width, obs.height, obs.rgb.clone(), obs.depth.clone()),
        ImageOrientation::RotatedClockwise => {
            let rgb = rotate_counterclockwise(&obs.rgb, obs.width, obs.height, 3);
            let depth = rotate_counterclockwise(&obs.depth, obs.width, obs.height, 1);
            let (Some(rgb), Some(depth)) = (rgb, depth) else {
                return Err("the image buffers do not fit its size".to_owned());
            };
            // The stored portrait is the sensor image turned clockwise: its width is the
            // sensor's height.
            (obs.height, obs.width, rgb, depth)
        }
    };
    let w = to_u32(width, "width")?;
    let h = to_u32(height, "height")?;
    let rgb_step = to_u32(width.saturating_mul(3), "row length")?;
    let depth_step = to_u32(width.saturating_mul(2), "row length")?;
    let header = Header {
        stamp,
        frame_id: CAMERA_FRAME.to_owned(),
    };

    let (fx, fy, cx, cy) = (f64::from(k.fx), f64::from(k.fy), f64::from(k.cx), f64::from(k.cy));
    let camera_info = CameraInfo {
        header: header.clone(),
        height: h,
        width: w,
        distortion_model: "plumb_bob".to_owned(),
        d: vec![0.0; 5],
        k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest::default(),
    };

    let tf = TFMessage {
        transforms: vec![
            transform(stamp, CAMERA_FRAME, &obs.base_from_camera),
            transform(stamp, END_EFFECTOR_FRAME, &obs.base_from_ee),
        ],
    };

    let mut name: Vec<String> = obs.joints.iter().map(|(n, _)| n.clone()).collect();
    let mut position: Vec<f64> = obs.joints.iter().map(|(_, p)| f64::from(*p)).collect();
    if !obs.joints.iter().any(|(n, _)| n == GRIPPER_JOINT) {
        name.push(GRIPPER_JOINT.to_owned());
        position.push(f64::from(obs.gripper));
    }
    let joint_states = JointState {
        header: Header {
            stamp,
            frame_id: String::new(),
        },
        name,
        position,
        velocity: Vec::new(),
        effort: Vec::new(),
    };

    let depth = Image {
        header: header.clone(),
        height: h,
        width: w,
        encoding: "16UC1".to_owned(),
        is_bigendian: 0,
        step: depth_step,
        data: depth.iter().flat_map(|&d| units_to_mm(d).to_le_bytes()).collect(),
    };
    let color = Image {
        header,
        height: h,
        width: w,
        encoding: "rgb8".to_owned(),
        is_bigendian: 0,
        step: rgb_step,
        data: rgb,
    };
    Ok(FrameMessages {
        camera_info,
        tf,
        joint_states,
        depth,
        color,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use saner_shared::camera::rotate_clockwise;

    #[test]
    fn counter_clockwise_undoes_clockwise() {
        let a: Vec<u32> = (0..4 * 3 * 2).collect();
        let turned = rotate_clockwise(&a, 4, 3, 2);
        assert_eq!(rotate_counterclockwise(&turned, 3, 4, 2).unwrap(), a);
        // [[1, 2, 3], [4, 5, 6]] turned counter-clockwise is [[3, 6], [2, 5], [1, 4]].
        assert_eq!(
            rotate_counterclockwise(&[1, 2, 3, 4, 5, 6], 3, 2, 1).unwrap(),
            [3, 6, 2, 5, 1, 4]
        );
        assert_eq!(rotate_counterclockwise(&[1, 2, 3], 2, 2, 1), None);
        assert_eq!(rotate_counterclockwise::<u8>(&[], usize::MAX, 2, 1), None);
    }
}
