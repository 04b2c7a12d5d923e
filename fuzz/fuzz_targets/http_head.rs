//! The front's request-head reader: the first bytes any page, or anything else that reaches
//! the agent's port, sends.
#![no_main]

use libfuzzer_sys::fuzz_target;
use saner_native::link::parse_request_head;

saner_fuzz::limit_allocations!();

fuzz_target!(|data: &[u8]| {
    if let Ok(head) = parse_request_head(data) {
        // What the front reads of every head.
        let _ = (head.header("Host"), head.header("Origin"), head.path.len());
    }
});
