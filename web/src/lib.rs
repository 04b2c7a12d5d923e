//! The supervisor page's client, compiled to WebAssembly.
//!
//! It speaks Zenoh's remote-api protocol over the agent's `/link` WebSocket with the codec in
//! `saner-shared::wire`, keeps what it hears in a [`model::Model`], and draws it: the live
//! cloud in WebGL2, the skill modules, training progress, the episode, and the recordings for
//! labelling. The page's HTML (`www/index.html`) holds the layout; the only JavaScript is the
//! few lines there that load this module.

pub mod model;
#[cfg(target_arch = "wasm32")]
mod page;
#[cfg(target_arch = "wasm32")]
mod view;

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

/// Start the page: connect to the agent that served it, and keep reconnecting.
#[cfg(target_arch = "wasm32")]
#[wasm_bindgen]
pub fn start() -> Result<(), JsValue> {
    page::start()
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
