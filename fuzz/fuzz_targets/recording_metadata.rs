//! The `metadata.yaml` reader of recordings (the file list a recording is opened by).
#![no_main]

use libfuzzer_sys::fuzz_target;
use saner_native::store::recording::bag_file_names;

saner_fuzz::limit_allocations!();

fuzz_target!(|data: &[u8]| {
    // The reader reads the file as UTF-8 text (`read_to_string`) before parsing.
    if let Ok(yaml) = std::str::from_utf8(data) {
        let _ = bag_file_names(yaml);
    }
});
