//! The simulated Stretch kitchen: MuJoCo physics with the robot from its URDF, the head
//! camera by ray casting, the paper's four tasks with their settings, a scripted expert, the
//! rubric, and the episode loop of the original live environment.

pub mod episode;
pub mod expert;
pub mod render;
pub mod scene;
pub mod task;
pub mod world;

use crate::robot::urdf::Urdf;
use std::path::PathBuf;

/// Environment variable naming the Stretch URDF; the scripts point it at the SE3 dex-wrist +
/// SG3 gripper model that `scripts/setup` unpacks.
pub const URDF_VARIABLE: &str = "SANER_STRETCH_URDF";

/// The URDF to load: the one given, else `$SANER_STRETCH_URDF`, else the set-up scripts'
/// folder in this checkout.
pub fn urdf_path(given: Option<&std::path::Path>) -> PathBuf {
    if let Some(path) = given {
        return path.to_owned();
    }
    if let Some(path) = std::env::var_os(URDF_VARIABLE) {
        return PathBuf::from(path);
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../.deps/python/stretch_urdf/SE3/stretch_description_SE3_eoa_wrist_dw3_tool_sg3.urdf")
}

/// Read the robot's URDF, with an error that says where it looked and how to get it.
pub fn load_urdf(given: Option<&std::path::Path>) -> anyhow::Result<Urdf> {
    let path = urdf_path(given);
    if !path.is_file() {
        anyhow::bail!(
            "no Stretch URDF at {}: run ./scripts/setup (it unpacks hello-robot-stretch-urdf), set {URDF_VARIABLE}, or pass --urdf",
            path.display()
        );
    }
    Ok(Urdf::from_file(&path)?)
}
