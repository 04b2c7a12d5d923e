//! Point clouds and the operations the ABIP streams need: grid pooling, the end-effector prism,
//! and augmentation.

mod augment;
mod grid_pool;
mod point_cloud;
mod prism;

pub use augment::{SmoothNoise, SmoothNoiseField, drop_points};
pub(crate) use grid_pool::{checked_inverse, voxel_key};
pub use grid_pool::{grid_pool, grid_pool_indices};
pub use point_cloud::{PointCloud, PointKind};
pub use prism::{EndEffectorPrism, LocalBox};

/// Why a cloud operation was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CloudError {
    #[error("the cloud is empty after {stage}; nothing in view lies in the working area")]
    Empty { stage: &'static str },
    #[error("point {index} has a NaN or infinite coordinate")]
    NotFinite { index: usize },
    #[error("the cloud's parts differ in length ({positions} positions, {colors} colours, {kinds} kinds)")]
    LengthMismatch {
        positions: usize,
        colors: usize,
        kinds: usize,
    },
    #[error("voxel size must be finite and positive, not {0}")]
    BadVoxel(f32),
    #[error(
        "point {index} lies more than {limit_m:.0} m from the origin at voxel {voxel} m; the grid cannot index it"
    )]
    OutOfGrid { index: usize, voxel: f32, limit_m: f32 },
    #[error("probability must be in [0, 1), not {0}")]
    BadProbability(f32),
    #[error("the pose or gripper value is not finite")]
    PoseNotFinite,
    #[error("the box is empty or inverted (min {min:?}, max {max:?})")]
    BadBox { min: [f32; 3], max: [f32; 3] },
}
