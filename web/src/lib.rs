//! The supervisor page's client, compiled to WebAssembly.
//!
//! For now it exposes the shared cloud pipeline's settings so the page can show what the
//! agent uses; the live views arrive with the Zenoh link.

use saner_shared::pipeline::CloudPipeline;
use wasm_bindgen::prelude::*;

/// The crate version, so the page can check it matches the agent it talks to.
#[wasm_bindgen]
pub fn client_version() -> String {
    env!("CARGO_PKG_VERSION").to_owned()
}

/// The default pipeline settings as `[max depth m, current voxel m, context voxel m]`.
#[wasm_bindgen]
pub fn default_pipeline_settings() -> Vec<f32> {
    let p = CloudPipeline::default();
    vec![p.depth_range.max_m, p.current_voxel, p.context_voxel]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reports_the_paper_defaults() {
        assert_eq!(default_pipeline_settings(), vec![1.0, 0.01, 0.025]);
        assert!(!client_version().is_empty());
    }
}
