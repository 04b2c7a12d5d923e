//! Index work for PointNet++'s set abstraction, on the host over plain slices: furthest point
//! sampling picks the centres, the radius query picks each centre's neighbours. The network
//! then gathers with these indices, so none of this is in the autodiff graph.

mod fps;
mod plan;
mod radius;

pub use fps::{FpsStart, furthest_point_sampling, furthest_point_sampling_reference, sample_count};
pub use plan::{NeighbourhoodPlan, PlanError};
pub use radius::{Neighbourhoods, radius_query};

/// Why a sampling request was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SamplingError {
    #[error("cannot sample from an empty cloud")]
    Empty,
    #[error("asked for {requested} samples from {available} points")]
    TooMany { requested: usize, available: usize },
    #[error("point {index} has a NaN or infinite coordinate")]
    NotFinite { index: usize },
    #[error("start index {index} is outside the cloud of {len} points")]
    BadStart { index: u32, len: usize },
    #[error("ratio must be in (0, 1], not {0}")]
    BadRatio(f32),
    #[error("radius must be finite and positive, not {0}")]
    BadRadius(f32),
    #[error("the neighbour count must be positive")]
    ZeroNeighbours,
    #[error("point {index} is too far from the origin for a grid of {cell} m cells")]
    OutOfGrid { index: usize, cell: f32 },
    #[error("centre {index} has no point within {radius} m")]
    IsolatedCentre { index: usize, radius: f32 },
    #[error(transparent)]
    Plan(#[from] PlanError),
}

fn check_finite(points: &[[f32; 3]]) -> Result<(), SamplingError> {
    match points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        Some(index) => Err(SamplingError::NotFinite { index }),
        None => Ok(()),
    }
}
