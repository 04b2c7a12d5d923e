//! What the two ways of pooling a frame (one pass over its pixels, a draw from its voxel
//! index) share: the generators of their draws and the point dropout after pooling.

use super::{CloudPipeline, FrameReport, PipelineError};
use crate::camera::RgbdImage;
use crate::cloud::{CloudError, PointCloud, SmoothNoiseField, drop_points};
use crate::rng::Rng;

/// What [`CloudPipeline::frame_draws`] gives a frame's pooling.
pub(super) struct FrameDraws {
    pub(super) noise: Option<SmoothNoiseField>,
    pub(super) pool: Rng,
    pub(super) dropout: Rng,
}

impl CloudPipeline {
    /// The generators of a frame's draws, one stream per augmentation so that switching one
    /// does not change the others' draws, and the smooth noise's field drawn from its own.
    pub(super) fn frame_draws(&self, image: &RgbdImage<'_>, rng: &mut Rng) -> FrameDraws {
        let mut noise_rng = rng.fork(1);
        let pool = rng.fork(2);
        let dropout = rng.fork(3);
        FrameDraws {
            noise: self
                .augmentation
                .smooth_noise
                .map(|n| n.field(image.width(), image.height(), &mut noise_rng)),
            pool,
            dropout,
        }
    }

    /// A pooled frame cloud after the point dropout, and its report's last two counts.
    pub(super) fn drop_pooled(
        &self,
        mut cloud: PointCloud,
        mut report: FrameReport,
        mut dropout_rng: Rng,
    ) -> Result<(PointCloud, FrameReport), PipelineError> {
        report.pooled = cloud.len();
        if let Some(p) = self.augmentation.point_dropout {
            cloud = drop_points(&cloud, p, &mut dropout_rng)?;
            if cloud.is_empty() {
                return Err(CloudError::Empty {
                    stage: "point dropout",
                }
                .into());
            }
        }
        report.after_dropout = cloud.len();
        Ok((cloud, report))
    }
}
