//! ABIP learns, and generalises through its Most Relevant Point.
//!
//! A small task with the structure of the paper's: a distinctive red object somewhere among
//! random clutter, and the demonstrated end-effector target a fixed offset from the object.
//! Only a policy whose MRP finds the object can get the position right wherever the object
//! is. After a short training (120 steps, under a minute on ndarray) the MRP must lie within
//! 2 cm of the object and the mean position error must be under 2 cm, both on scenes never
//! seen and on training scenes whose object was moved.

// Test helpers fail the test on any error; the lint is for library code.
#![allow(clippy::unwrap_used)]

use burn::prelude::*;
use saner_shared::cloud::{EndEffectorPrism, PointCloud, PointKind};
use saner_shared::geometry::Pose;
use saner_shared::model::batch::{CloudBatch, SamplingPlan};
use saner_shared::model::{AbipConfig, AbipInput, AbipTarget, AbipVariant, PolicyTrainer, TrainingBatch};
use saner_shared::rng::Rng;

/// Half the object's size: a 5 cm cube. The target hovers 8 cm behind and 6 cm above its
/// centre.
const HALF: [f32; 3] = [0.025, 0.025, 0.025];
const OFFSET: [f32; 3] = [-0.08, 0.0, 0.06];
const QUATERNION: [f32; 4] = [0.0, 0.0, 0.0, 1.0];

/// CI runs the model tests on ndarray (deprecated in burn 0.22, still supported).
#[allow(deprecated)]
fn device() -> Device {
    Device::ndarray()
}

/// A table top of grey clutter and small blue-green boxes, drawn from `clutter`, with the red
/// cube at `object` (its centre).
fn scene(object: [f32; 3], clutter: u64) -> PointCloud {
    let rng = &mut Rng::seed_from_u64(clutter);
    let mut cloud = PointCloud::new();
    for _ in 0..120 {
        let p = [
            rng.uniform_f32(-0.3, 0.3),
            rng.uniform_f32(-0.3, 0.3),
            rng.uniform_f32(0.0, 0.01),
        ];
        cloud.push(p, [120, 118, 110], PointKind::Current).unwrap();
    }
    // Clutter objects: small boxes of other colours, which the policy must learn to ignore.
    for _ in 0..4 {
        let centre = [rng.uniform_f32(-0.28, 0.28), rng.uniform_f32(-0.28, 0.28), 0.02];
        let color = [
            rng.uniform_f32(40.0, 120.0) as u8,
            rng.uniform_f32(80.0, 160.0) as u8,
            150,
        ];
        for _ in 0..20 {
            let p = std::array::from_fn(|a| centre[a] + rng.uniform_f32(-0.02, 0.02));
            cloud.push(p, color, PointKind::Current).unwrap();
        }
    }
    for _ in 0..60 {
        let p = std::array::from_fn(|a| object[a] + rng.uniform_f32(-HALF[a], HALF[a]));
        cloud.push(p, [220, 30, 30], PointKind::Current).unwrap();
    }
    cloud
}

fn object_at(x: f32, y: f32) -> [f32; 3] {
    [x, y, HALF[2]]
}

/// The gripper waits high above the table, as at the start of a reach.
fn gripper_pose() -> Pose {
    Pose::translation(0.0, 0.0, 0.4)
}

/// A batch of scenes: each an object position and a clutter seed.
fn batch(scenes: &[([f32; 3], u64)], rng: &mut Rng, device: &Device) -> TrainingBatch {
    let prism = EndEffectorPrism::default();
    let ee = gripper_pose();
    let objects: Vec<[f32; 3]> = scenes.iter().map(|s| s.0).collect();
    let mrp: Vec<PointCloud> = scenes.iter().map(|&(o, clutter)| scene(o, clutter)).collect();
    let action: Vec<PointCloud> = mrp.iter().map(|c| prism.replace(c, &ee, 0.0).unwrap()).collect();
    let plan = SamplingPlan::default();
    let seed = rng.next_u64();
    let n = objects.len();
    let rows = |f: &dyn Fn(&[f32; 3]) -> Vec<f32>, width: usize| {
        let values: Vec<f32> = objects.iter().flat_map(f).collect();
        Tensor::<2>::from_data(TensorData::new(values, [n, width]), device)
    };
    TrainingBatch {
        input: AbipInput {
            mrp: CloudBatch::new(&mrp.iter().collect::<Vec<_>>(), &plan, seed, device).unwrap(),
            action: CloudBatch::new(&action.iter().collect::<Vec<_>>(), &plan, seed ^ 1, device).unwrap(),
            gripper: Tensor::zeros([n, 1], device),
        },
        target: AbipTarget {
            position: rows(&|o| (0..3).map(|a| o[a] + OFFSET[a]).collect(), 3),
            quaternion: rows(&|_| QUATERNION.to_vec(), 4),
            gripper: rows(&|_| vec![0.5], 1),
            completion: rows(&|_| vec![0.5], 1),
        },
    }
}

/// Distance from `p` to the cube centred at `centre`; zero inside it.
fn distance_to_cube(p: [f32; 3], centre: [f32; 3]) -> f32 {
    (0..3)
        .map(|a| ((p[a] - centre[a]).abs() - HALF[a]).max(0.0).powi(2))
        .sum::<f32>()
        .sqrt()
}

fn rows3(t: Tensor<2>) -> Vec<[f32; 3]> {
    let v = t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap();
    v.chunks(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// Worst MRP-to-object distance, and mean and worst position error, over `scenes`.
fn evaluate(
    trainer: &PolicyTrainer,
    scenes: &[([f32; 3], u64)],
    rng: &mut Rng,
    device: &Device,
) -> (f32, f32, f32) {
    let policy = trainer.model.valid();
    let inference = device.clone().without_autodiff();
    let objects: Vec<[f32; 3]> = scenes.iter().map(|s| s.0).collect();
    let batch = batch(scenes, rng, &inference);
    let out = policy.forward(&batch.input);
    let mrp = rows3(out.mrp);
    let position = rows3(out.position);
    let worst_mrp = objects
        .iter()
        .zip(&mrp)
        .map(|(o, m)| distance_to_cube(*m, *o))
        .fold(0.0f32, f32::max);
    let errors: Vec<f32> = objects
        .iter()
        .zip(&position)
        .map(|(o, p)| {
            (0..3)
                .map(|a| (p[a] - o[a] - OFFSET[a]).powi(2))
                .sum::<f32>()
                .sqrt()
        })
        .collect();
    let mean = errors.iter().sum::<f32>() / errors.len() as f32;
    (worst_mrp, mean, errors.iter().copied().fold(0.0f32, f32::max))
}

#[test]
fn the_mrp_finds_the_object_and_the_position_follows_it() {
    let device = device().autodiff();
    device.seed(5);
    let mut rng = Rng::seed_from_u64(5);
    let anywhere = |rng: &mut Rng| object_at(rng.uniform_f32(-0.2, 0.2), rng.uniform_f32(-0.2, 0.2));
    let training: Vec<([f32; 3], u64)> = (0..64).map(|i| (anywhere(&mut rng), 1000 + i)).collect();
    let mut trainer = PolicyTrainer::single_task(AbipConfig::new().init(AbipVariant::Full, &device));
    // A short test needs a faster schedule than the paper's 3e-4 over thousands of steps:
    // 4e-3, then a tenth of it for the last third, to settle.
    trainer.learning_rate = 4e-3;
    let untrained = evaluate(&trainer, &training[..4], &mut rng, &device);
    let steps = 120;
    for step in 0..steps {
        if step == 80 {
            trainer.learning_rate /= 10.0;
        }
        // Fresh sampling (FPS starts, neighbours) every time a scene comes round, as training
        // on real frames resamples each one.
        let scenes = &training[(step * 4) % training.len()..][..4];
        let losses = trainer.step(&batch(scenes, &mut rng, &device));
        assert!(losses.total.is_finite(), "step {step}: {losses:?}");
    }
    // Scenes never seen: new clutter, new object positions.
    let unseen: Vec<([f32; 3], u64)> = (0..4).map(|i| (anywhere(&mut rng), 2000 + i)).collect();
    // Training scenes with only the object moved, 8 cm along a diagonal: the target moved
    // with it, and only the MRP can tell.
    let shifted: Vec<([f32; 3], u64)> = training[..4]
        .iter()
        .map(|&(o, clutter)| {
            let s = |v: f32| if v > 0.0 { -0.057 } else { 0.057 };
            (object_at(o[0] + s(o[0]), o[1] + s(o[1])), clutter)
        })
        .collect();
    let (mrp_unseen, error_unseen, worst_unseen) = evaluate(&trainer, &unseen, &mut rng, &device);
    let (mrp_shifted, error_shifted, worst_shifted) = evaluate(&trainer, &shifted, &mut rng, &device);
    let report = format!(
        "untrained: MRP {:.3} m from the object, position error {:.3} m; after {steps} steps, unseen / \
         shifted scenes: MRP at most {mrp_unseen:.3} / {mrp_shifted:.3} m from the object, position \
         error {error_unseen:.3} / {error_shifted:.3} m on average, {worst_unseen:.3} / {worst_shifted:.3} m at worst",
        untrained.0, untrained.1
    );
    eprintln!("{report}");
    assert!(untrained.1 > 0.05, "{report}");
    assert!(mrp_unseen < 0.02 && mrp_shifted < 0.02, "{report}");
    assert!(error_unseen < 0.02 && error_shifted < 0.02, "{report}");
}
