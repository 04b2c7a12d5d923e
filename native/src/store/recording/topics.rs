//! The topics and frames of a recording: the real Stretch driver's and RealSense driver's
//! names (stretch_ros2 `humble`, `stretch_realsense.launch.py`), plus Saner's keyframe marks.

/// `sensor_msgs/msg/Image`, rgb8, the sensor's landscape layout.
pub const COLOR_IMAGE: &str = "/camera/color/image_raw";
/// `sensor_msgs/msg/Image`, 16UC1 in millimetres, aligned to the colour image.
pub const DEPTH_IMAGE: &str = "/camera/aligned_depth_to_color/image_raw";
/// `sensor_msgs/msg/CompressedImage`: image_transport's jpeg or png of the colour image
/// (read, never written).
pub const COLOR_COMPRESSED: &str = "/camera/color/image_raw/compressed";
/// `sensor_msgs/msg/CompressedImage`: compressed_depth_image_transport's PNG of the depth
/// image (read, never written).
pub const DEPTH_COMPRESSED: &str = "/camera/aligned_depth_to_color/image_raw/compressedDepth";
/// `sensor_msgs/msg/CameraInfo` of the colour image.
pub const CAMERA_INFO: &str = "/camera/color/camera_info";
/// `sensor_msgs/msg/JointState` from the Stretch driver.
pub const JOINT_STATES: &str = "/stretch/joint_states";
/// `tf2_msgs/msg/TFMessage`.
pub const TF: &str = "/tf";
/// `tf2_msgs/msg/TFMessage` valid at all times (read, never written).
pub const TF_STATIC: &str = "/tf_static";
/// `std_msgs/msg/Header`: `stamp` is a marked frame's stamp, `frame_id` is `key_frame_<i>`.
pub const KEYFRAME: &str = "/saner/keyframe";

/// The robot's base frame, the root every pose is given in.
pub const BASE_FRAME: &str = "base_link";
/// The head camera's colour optical frame (the colour and aligned depth images' frame).
pub const CAMERA_FRAME: &str = "camera_color_optical_frame";
/// The end effector's frame.
pub const END_EFFECTOR_FRAME: &str = "link_grasp_center";
/// The joint whose position is `Observation::gripper`.
pub const GRIPPER_JOINT: &str = "joint_gripper_finger_left";
