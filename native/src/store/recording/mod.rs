//! Recordings: what the robot saw and did, frame by frame, as a ROS 2 bag.
//!
//! A recording is a rosbag2 folder that `ros2 bag info/play`, rosbags, Foxglove and the
//! `mcap` tools read:
//!
//! ```text
//! NAME/
//!   metadata.yaml   rosbag2 metadata, version 5 as ROS 2 Humble writes it (storage mcap)
//!   NAME_0.mcap     MCAP, profile ros2, ros2msg schemas, CDR messages, zstd chunks, summary
//! ```
//!
//! Each frame is five messages on the real Stretch's topics (see [`topics`]), all with the
//! frame's header stamp and MCAP log/publish time:
//!
//! | topic | type | content |
//! |---|---|---|
//! | `/camera/color/image_raw` | `sensor_msgs/msg/Image` | rgb8, the sensor's landscape layout, frame `camera_color_optical_frame` |
//! | `/camera/aligned_depth_to_color/image_raw` | `sensor_msgs/msg/Image` | 16UC1 in millimetres, as the RealSense driver publishes it |
//! | `/camera/color/camera_info` | `sensor_msgs/msg/CameraInfo` | K of the sensor image, plumb_bob, D = 0, R = I, P = [K \| 0] |
//! | `/stretch/joint_states` | `sensor_msgs/msg/JointState` | the observation's joints by name, always with `joint_gripper_finger_left` |
//! | `/tf` | `tf2_msgs/msg/TFMessage` | `base_link <- camera_color_optical_frame` and `base_link <- link_grasp_center` |
//!
//! and keyframe marks go to `/saner/keyframe` (`std_msgs/msg/Header`, the marked frame's stamp,
//! `frame_id` `key_frame_<i>`).
//!
//! Units and layout: Saner's depth is u16 in 0.1 mm units and the recording's is millimetres,
//! so depth is rounded to the millimetre on the way in (see [`convert`]). Images of a
//! `RotatedClockwise` observation (the original system's portrait) are turned back
//! counter-clockwise to the sensor's layout before they are written, and every observation
//! read back is [`ImageOrientation::Sensor`](saner_shared::camera::ImageOrientation::Sensor).
//! An observation whose joints lack `joint_gripper_finger_left` gets it with the value of
//! `gripper`; reading takes `gripper` from that joint, so when both are given the joint wins.
//!
//! The reader also takes recordings other tools made on these topics (see [`read_recording`]
//! for how frames are assembled): TF chains over several messages and `/tf_static`, bgr8
//! colour, 32FC1 depth in metres, padded rows, and image_transport's compressed images
//! (`/camera/color/image_raw/compressed`, jpeg or png, and
//! `/camera/aligned_depth_to_color/image_raw/compressedDepth`, see [`compressed`]) when the
//! raw topic is not in the recording.
//!
//! A recording appears under its name only when complete ([`RecordingWriter`]), and reading
//! never writes anything.

pub mod compressed;
pub mod convert;
mod error;
mod metadata;
mod reader;
mod summary;
pub(crate) mod tf;
pub mod topics;
mod writer;

pub use error::RecordingError;
pub use metadata::bag_file_names;
pub use reader::{DEPTH_PAIRING_TOLERANCE_NS, RecordedFrame, Recording, read_recording};
pub use summary::{RecordingSummary, TopicSummary, summarize};
pub use writer::RecordingWriter;
