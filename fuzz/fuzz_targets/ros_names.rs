//! `--remap` rules and `--namespace`: typed by a person, read before anything joins DDS.
#![no_main]

use libfuzzer_sys::fuzz_target;
use saner_native::ros2::names::{Remap, RosNames};
use saner_native::ros2::topics::known_names;

saner_fuzz::limit_allocations!();

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let (namespace, rules) = text.split_once('\n').unwrap_or(("/", text));
    let remaps: Result<Vec<Remap>, _> = rules.lines().map(str::parse).collect();
    if let Ok(remaps) = remaps
        && let Ok(names) = RosNames::new(namespace, remaps, &known_names())
    {
        for name in known_names() {
            // Every name resolves to one ros2-client accepts.
            let (ns, base) = name.rsplit_once('/').unwrap_or(("/", &name));
            let ns = if ns.is_empty() { "/" } else { ns };
            assert!(names.name(ns, base).is_ok(), "{name} under {namespace:?}");
        }
    }
});
