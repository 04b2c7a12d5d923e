//! `ros::decode` of the message types a recording is read from, on the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use saner_shared::ros::decode;
use saner_shared::ros::sensor_msgs::{CameraInfo, Image, JointState};
use saner_shared::ros::tf2_msgs::TFMessage;

saner_fuzz::limit_allocations!();

fuzz_target!(|data: &[u8]| {
    let _ = decode::<Image>(data);
    let _ = decode::<CameraInfo>(data);
    let _ = decode::<JointState>(data);
    let _ = decode::<TFMessage>(data);
});
