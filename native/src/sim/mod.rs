//! The simulated Stretch kitchen: MuJoCo physics with the robot from its URDF, the head
//! camera by ray casting, the paper's four tasks with their settings, a scripted expert, the
//! rubric, and the episode loop of the original live environment.

pub mod episode;
pub mod expert;
pub mod render;
pub mod scene;
pub mod task;
pub mod world;

use crate::robot::kinematics::IkOptions;
use crate::robot::safety::SafetyBounds;
pub use crate::robot::urdf::{URDF_VARIABLE, load_urdf, urdf_path};
use render::CameraModel;
use std::path::PathBuf;
use world::SimOptions;

/// What every simulator run is set up with, whichever command starts it: the robot model, the
/// camera, and when the IK calls a target unreachable. [`SimConfig::options`] checks it.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// The robot's URDF; `None` is [`urdf_path`]'s default.
    pub urdf: Option<PathBuf>,
    /// Probability that a depth pixel reads nothing, as a real D435i loses about a third.
    pub depth_dropout: f32,
    /// Image width in pixels; the height follows and the field of view stays the D435i's.
    pub width: usize,
    /// When a target counts as unreachable.
    pub ik: IkOptions,
    /// A deployment's narrower workspace and steps, for the simulated robot and the real one.
    pub safety: SafetyBounds,
}

impl SimConfig {
    /// The world's options for an episode seeded `seed`; an error names the flag that set a
    /// value out of range.
    pub fn options(&self, seed: u64) -> anyhow::Result<SimOptions> {
        if !(0.0..1.0).contains(&self.depth_dropout) {
            anyhow::bail!("--depth-dropout must be in [0, 1), not {}", self.depth_dropout);
        }
        if !(32..=1280).contains(&self.width) {
            anyhow::bail!("--width must be between 32 and 1280 pixels, not {}", self.width);
        }
        for (name, value) in [
            ("--ik-position-tolerance", self.ik.position_tolerance),
            ("--ik-angle-tolerance", self.ik.angle_tolerance),
        ] {
            if !(value.is_finite() && value > 0.0) {
                anyhow::bail!("{name} must be a positive number, not {value}");
            }
        }
        self.safety
            .check()
            .map_err(|e| anyhow::anyhow!("--workspace-min / --workspace-max / --max-step: {e}"))?;
        let mut camera = CameraModel::stretch_head().scaled(self.width);
        camera.depth_dropout = self.depth_dropout;
        Ok(SimOptions {
            camera,
            seed,
            ik: self.ik,
            safety: self.safety,
            ..SimOptions::default()
        })
    }
}
