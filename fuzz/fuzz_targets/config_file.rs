//! `saner.toml`: written by a person, read before any command runs.
#![no_main]

use libfuzzer_sys::fuzz_target;
use saner_native::config::{KEYS, parse};
use std::path::Path;

saner_fuzz::limit_allocations!();

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(file) = parse(Path::new("/nonexistent/saner.toml"), text) {
        // An accepted file holds known keys only, each once, in the keys' order.
        let order: Vec<usize> = file
            .settings
            .iter()
            .map(|s| KEYS.iter().position(|k| k == s.key).expect("a known key"))
            .collect();
        assert!(order.windows(2).all(|w| w[0] < w[1]), "{order:?}");
    }
});
