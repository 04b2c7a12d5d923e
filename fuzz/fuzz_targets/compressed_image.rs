//! A real robot's compressed images (jpeg, png, compressedDepth), as a bag carries them.
#![no_main]

use libfuzzer_sys::fuzz_target;
use saner_native::store::recording::compressed::{decode_color, decode_depth};
use saner_shared::ros::sensor_msgs::CompressedImage;

saner_fuzz::limit_allocations!();

fuzz_target!(|data: &[u8]| {
    // The first byte picks the format, the rest is the image.
    let Some((&pick, image)) = data.split_first() else { return };
    let format = ["jpeg", "png", "rgb8; jpeg compressed bgr8", "16UC1; compressedDepth png", "32FC1; compressedDepth png"]
        [usize::from(pick) % 5];
    let message = CompressedImage {
        format: format.into(),
        data: image.to_vec(),
        ..CompressedImage::default()
    };
    let decoded = if format.contains("compressedDepth") {
        decode_depth(&message)
    } else {
        decode_color(&message)
    };
    if let Ok(raw) = decoded {
        // A decoded image always holds exactly its pixels.
        assert_eq!(raw.data.len(), raw.step as usize * raw.height as usize);
    }
});
