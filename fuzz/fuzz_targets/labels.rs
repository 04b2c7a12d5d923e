//! `Labels::from_json`; what it accepts must write back with `to_json` and read back equal.
#![no_main]

use libfuzzer_sys::fuzz_target;
use saner_shared::labels::Labels;

saner_fuzz::limit_allocations!();

fuzz_target!(|data: &[u8]| {
    let Ok(labels) = Labels::from_json(data) else {
        return;
    };
    let json = match labels.to_json() {
        Ok(json) => json,
        Err(e) => panic!("accepted labels do not write back: {e}\n{labels:?}"),
    };
    match Labels::from_json(&json) {
        Ok(back) => assert_eq!(back, labels, "labels read back differ"),
        Err(e) => panic!(
            "written labels do not read back: {e}\n{}",
            String::from_utf8_lossy(&json)
        ),
    }
});
