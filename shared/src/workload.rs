//! Synthetic workloads of a chosen size, for timing the learning core: criterion's benchmarks
//! and `saner bench` build their inputs here, so both time the same thing.
//!
//! A batch holds different kitchens (one seed each), each cloud cut to its own size, so the
//! batch pads points, centres and neighbourhoods as a real training batch does, and the clouds
//! keep the pipeline's order (end-effector lattice, context, current) as A-PointNet receives
//! them.

use crate::camera::ImageOrientation;
use crate::cloud::PointCloud;
use crate::demo::DemoAction;
use crate::learn::{DemoStore, LearnerSettings, StreamError};
use crate::model::batch::SamplingPlan;
use crate::model::{BatchError, PreparedFrames, TrainingBatch};
use crate::pipeline::{Augmentation, CloudPipeline, FrameRole, PipelineError, StreamClouds};
use crate::rng::Rng;
use crate::synthetic::{Moment, SyntheticKitchen};
use burn::prelude::*;

/// Why a workload could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorkloadError {
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    #[error(transparent)]
    Batch(#[from] BatchError),
    #[error(transparent)]
    Stream(#[from] StreamError),
    #[error("the synthetic kitchen has no {0} points in view even at 2 mm voxels")]
    TooLarge(usize),
    #[error("a workload needs at least one point and one sample")]
    Empty,
}

/// Each sample is this much smaller than the one before it, so that a batch pads.
const SHRINK_PER_SAMPLE: f64 = 0.04;

/// The points of sample `index` for a workload of `points`.
pub fn sample_points(points: usize, index: usize) -> usize {
    ((points as f64 * (1.0 - SHRINK_PER_SAMPLE * index as f64)).round() as usize).max(1)
}

/// The voxel sizes at which the kitchen's current frame pools to about `current` points and
/// its context frame to about `context` (each the coarsest voxel, to 1 %, that keeps at least
/// that many), so a workload can be cut to exact sizes or used as it pools.
pub fn voxels_for(current: usize, context: usize) -> Result<(f32, f32), WorkloadError> {
    Ok((
        voxel_for(Moment::Now, FrameRole::Current, current)?,
        voxel_for(Moment::Start, FrameRole::Context, context)?,
    ))
}

fn voxel_for(moment: Moment, role: FrameRole, want: usize) -> Result<f32, WorkloadError> {
    let kitchen = SyntheticKitchen::new(7);
    let observation = kitchen.render(moment, ImageOrientation::RotatedClockwise);
    let image = observation.image().map_err(PipelineError::from)?;
    let count = |voxel: f32| -> Result<usize, WorkloadError> {
        let pipeline = CloudPipeline {
            current_voxel: voxel,
            context_voxel: voxel,
            ..CloudPipeline::default()
        };
        let (cloud, _) = pipeline.frame_cloud(
            &image,
            &observation.intrinsics,
            &observation.base_from_camera,
            role,
            &mut Rng::seed_from_u64(1),
        )?;
        Ok(cloud.len())
    };
    let (mut fine, mut coarse) = (0.002f32, 0.3f32);
    if count(fine)? < want {
        return Err(WorkloadError::TooLarge(want));
    }
    // Fewer points the coarser the voxel: keep `fine` at or above the count wanted.
    while coarse / fine > 1.01 {
        let middle = (fine * coarse).sqrt();
        if count(middle)? >= want {
            fine = middle;
        } else {
            coarse = middle;
        }
    }
    Ok(fine)
}

/// `count` kitchens' stream clouds (seeds `seed`, `seed + 1`, ...), sample i cut to
/// [`sample_points`] of `current` current-frame and of `context` context points (the action
/// stream keeps its end-effector lattice whole).
pub fn kitchen_streams(
    current: usize,
    context: usize,
    count: usize,
    seed: u64,
) -> Result<Vec<StreamClouds>, WorkloadError> {
    if current == 0 || count == 0 {
        return Err(WorkloadError::Empty);
    }
    let (current_voxel, context_voxel) = voxels_for(current, context)?;
    let pipeline = CloudPipeline {
        current_voxel,
        context_voxel,
        ..CloudPipeline::default()
    };
    let mut rng = Rng::seed_from_u64(seed);
    (0..count)
        .map(|i| {
            let kitchen = SyntheticKitchen::new(seed + i as u64);
            let o = ImageOrientation::RotatedClockwise;
            let streams = pipeline.observation_clouds(
                &kitchen.render(Moment::Start, o),
                &kitchen.render(Moment::Now, o),
                &mut rng,
            )?;
            let (cur, ctx) = (sample_points(current, i), sample_points(context, i));
            Ok(StreamClouds {
                mrp: cut(&streams.mrp, ctx, cur, &mut rng),
                action: cut(&streams.action, ctx, cur, &mut rng),
                removed: streams.removed,
            })
        })
        .collect()
}

/// `cloud` with its end-effector points kept, and `context` of its context and `current` of
/// its current points drawn at random, each kind in its order.
fn cut(cloud: &PointCloud, context: usize, current: usize, rng: &mut Rng) -> PointCloud {
    let [ctx, cur, ee] = cloud.count_by_kind();
    // The pipeline's order: lattice (action stream only), then context, then current.
    let range = |start: usize, len: usize| (start as u32..(start + len) as u32).collect::<Vec<_>>();
    let mut out = cloud.select(&range(0, ee));
    out.extend_from(&subsample(&cloud.select(&range(ee, ctx)), context, rng));
    out.extend_from(&subsample(&cloud.select(&range(ee + ctx, cur)), current, rng));
    out
}

/// `n` of `cloud`'s points, in order, chosen at random.
fn subsample(cloud: &PointCloud, n: usize, rng: &mut Rng) -> PointCloud {
    let mut order: Vec<u32> = (0..cloud.len() as u32).collect();
    let n = n.min(order.len());
    for i in 0..n {
        let j = i + rng.below((order.len() - i) as u64) as usize;
        order.swap(i, j);
    }
    let mut kept = order[..n].to_vec();
    kept.sort_unstable();
    cloud.select(&kept)
}

/// The streams with a demonstrated action each (a grasp of the bottle), ready to be sampled.
pub fn prepared_frames(streams: Vec<StreamClouds>) -> PreparedFrames {
    let n = streams.len();
    let target = DemoAction {
        position: [0.1, -0.5, 1.0],
        quaternion: [0.0, 0.0, 0.0, 1.0],
        gripper: -0.1,
        completion: 0.5,
    };
    PreparedFrames::from_parts(streams, vec![0.0; n], vec![target; n])
}

/// One training step's batch of `frames`: both streams sampled (FPS and radius queries) and
/// padded, on `device`. This is the part of a step that runs on the host.
pub fn training_batch(
    frames: &PreparedFrames,
    plan: &SamplingPlan,
    seed: u64,
    device: &Device,
) -> Result<TrainingBatch, WorkloadError> {
    Ok(frames.batch(0..frames.len(), plan, seed, device)?)
}

/// Synthetic demonstrations for timing learners: `demos` reaches to the bottle (3 keyframes
/// each), and the learners' settings with voxels that pool each current frame to about
/// `current` points (context about an eighth of it) with the training augmentation.
pub fn learner_workload(
    current: usize,
    demos: usize,
) -> Result<(DemoStore, Vec<u32>, LearnerSettings), WorkloadError> {
    let (current_voxel, context_voxel) = voxels_for(current, current.div_ceil(8))?;
    let mut store = DemoStore::new();
    let mut ids = Vec::new();
    for demo in SyntheticKitchen::reach_demonstrations(3, demos.max(1), ImageOrientation::RotatedClockwise) {
        ids.push(store.add(demo)?);
    }
    let settings = LearnerSettings {
        pipeline: CloudPipeline {
            current_voxel,
            context_voxel,
            augmentation: Augmentation::training(),
            ..CloudPipeline::default()
        },
        plan: SamplingPlan::default(),
    };
    Ok((store, ids, settings))
}
