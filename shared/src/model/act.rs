//! Acting: one observation (and its episode's context) in, one action out.

use super::abip::{Abip, AbipInput};
use super::batch::{CloudBatch, SamplingPlan};
use super::training::BatchError;
use crate::cloud::PointCloud;
use crate::demo::{DemoAction, Observation};
use crate::pipeline::CloudPipeline;
use crate::rng::Rng;
use burn::prelude::*;

/// What the policy decided for one observation, with what it looked at, for the robot and for
/// the supervisor's page.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    pub action: DemoAction,
    /// The Most Relevant Point, base frame.
    pub mrp: [f32; 3],
    /// Each stream's reduced cloud (base frame) and attention over it, which sums to one.
    /// Empty for the MRP stream of the single-stream variants.
    pub mrp_attention: Vec<([f32; 3], f32)>,
    pub action_attention: Vec<([f32; 3], f32)>,
    /// The clouds the streams saw.
    pub mrp_cloud: PointCloud,
    pub action_cloud: PointCloud,
}

fn rows<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, BatchError> {
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| BatchError::Readback(format!("{e:?}")))
}

/// Run `policy` (an inference copy: `model.valid()`) on `current`, the episode having begun
/// at `context`.
pub fn act(
    policy: &Abip,
    pipeline: &CloudPipeline,
    plan: &SamplingPlan,
    context: &Observation,
    current: &Observation,
    rng: &mut Rng,
    device: &Device,
) -> Result<Decision, BatchError> {
    let streams = pipeline.observation_clouds(context, current, rng)?;
    let seed = rng.next_u64();
    let input = AbipInput {
        mrp: CloudBatch::new(&[&streams.mrp], plan, seed, device)?,
        action: CloudBatch::new(&[&streams.action], plan, seed ^ 1, device)?,
        gripper: Tensor::from_data(TensorData::new(vec![current.gripper], [1, 1]), device),
    };
    let out = policy.forward(&input);
    let v = rows(out.action())?;
    let mrp_values = rows(out.mrp.clone())?;
    let mrp = [mrp_values[0], mrp_values[1], mrp_values[2]];
    let attended = |positions: Tensor<3>, attention: Tensor<2>, shift: [f32; 3]| {
        let p = rows(positions)?;
        let a = rows(attention)?;
        Ok::<_, BatchError>(
            p.chunks(3)
                .zip(a)
                .map(|(p, a)| ([p[0] + shift[0], p[1] + shift[1], p[2] + shift[2]], a))
                .collect::<Vec<_>>(),
        )
    };
    let mrp_attention = out
        .mrp_stream
        .as_ref()
        .map(|m| attended(m.positions.clone(), m.attention.clone(), [0.0; 3]))
        .transpose()?
        .unwrap_or_default();
    // The action stream runs in coordinates centred on the MRP; report it in the base frame.
    let shift = if out.mrp_stream.is_some() { mrp } else { [0.0; 3] };
    let action_attention = attended(
        out.action_stream.positions.clone(),
        out.action_stream.attention.clone(),
        shift,
    )?;
    Ok(Decision {
        action: DemoAction {
            position: [v[0], v[1], v[2]],
            quaternion: [v[3], v[4], v[5], v[6]],
            gripper: v[7],
            completion: v[8],
        },
        mrp,
        mrp_attention,
        action_attention,
        mrp_cloud: streams.mrp,
        action_cloud: streams.action,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::ImageOrientation;
    use crate::model::test_device;
    use crate::model::{AbipConfig, AbipVariant};
    use crate::synthetic::{Moment, SyntheticKitchen};

    #[test]
    fn one_observation_gives_an_action_the_mrp_and_both_attentions() {
        let device = test_device();
        device.seed(7);
        let kitchen = SyntheticKitchen::new(4);
        let context = kitchen.render(Moment::Start, ImageOrientation::RotatedClockwise);
        let current = kitchen.render(Moment::Now, ImageOrientation::RotatedClockwise);
        let pipeline = CloudPipeline {
            current_voxel: 0.03,
            context_voxel: 0.05,
            ..CloudPipeline::default()
        };
        let policy = AbipConfig::new().init(AbipVariant::Full, &device);
        let decide = |seed| {
            act(
                &policy,
                &pipeline,
                &SamplingPlan::default(),
                &context,
                &current,
                &mut Rng::seed_from_u64(seed),
                &device,
            )
            .unwrap()
        };
        let d = decide(1);
        let norm: f32 = d.action.quaternion.iter().map(|v| v * v).sum();
        assert!((norm - 1.0).abs() < 1e-4);
        for attention in [&d.mrp_attention, &d.action_attention] {
            let total: f32 = attention.iter().map(|(_, a)| a).sum();
            assert!((total - 1.0).abs() < 1e-3, "{total}");
        }
        // The MRP is the attention-weighted mean of the MRP stream's points, in the base
        // frame, and the action stream's points are reported back in the base frame too.
        let weighted: [f32; 3] = std::array::from_fn(|a| d.mrp_attention.iter().map(|(p, w)| p[a] * w).sum());
        assert!(
            (0..3).all(|a| (weighted[a] - d.mrp[a]).abs() < 1e-4),
            "{weighted:?} vs {:?}",
            d.mrp
        );
        let (lo, hi) = d.action_cloud.bounds().unwrap();
        assert!(
            d.action_attention
                .iter()
                .all(|(p, _)| (0..3).all(|a| p[a] >= lo[a] - 1e-4 && p[a] <= hi[a] + 1e-4))
        );
        assert_eq!(decide(1), d, "same seed, same decision");
    }
}
