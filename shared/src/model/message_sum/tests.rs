use super::*;
use crate::cloud::{PointCloud, PointKind};
use crate::model::batch::{CloudBatch, SamplingPlan};
use crate::model::set_abstraction::{SetAbstraction, SetAbstractionConfig, SetAbstractionIndices};
use crate::model::{reseed_weights, test_device};
use crate::rng::Rng;
use crate::sampling::Neighbourhoods;

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

/// `||a - b|| / ||b||`.
fn relative(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    let diff: f32 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
    let norm: f32 = b.iter().map(|y| y * y).sum();
    (diff / norm.max(1e-30)).sqrt()
}

/// Two clouds of different sizes, so the batch pads points and centres, with dense and
/// sparse regions, so neighbourhoods range from one hit to full.
fn clouds() -> Vec<PointCloud> {
    let mut rng = Rng::seed_from_u64(11);
    [700, 420]
        .into_iter()
        .map(|n| {
            let mut cloud = PointCloud::new();
            for i in 0..n {
                let p = if i % 3 == 0 {
                    [
                        rng.uniform_f32(-0.6, 0.6),
                        rng.uniform_f32(-0.6, 0.6),
                        rng.uniform_f32(0.0, 0.4),
                    ]
                } else {
                    [
                        rng.uniform_f32(-0.1, 0.1),
                        rng.uniform_f32(-0.1, 0.1),
                        rng.uniform_f32(0.0, 0.05),
                    ]
                };
                let color = [rng.below(256) as u8, rng.below(256) as u8, 90];
                cloud.push(p, color, PointKind::Current).unwrap();
            }
            cloud
        })
        .collect()
}

fn layer(width: usize, device: &Device) -> SetAbstraction {
    reseed_weights(
        SetAbstractionConfig::new(crate::features::POINT_FEATURES, vec![width, width, 2 * width])
            .init(device),
        5,
    )
}

/// The batch's SA1 inputs and indices, with the radius query's padding in use.
fn sa1_inputs(device: &Device) -> (Tensor<3>, Tensor<3>, SetAbstractionIndices) {
    let clouds = clouds();
    let refs: Vec<&PointCloud> = clouds.iter().collect();
    let batch = CloudBatch::new(&refs, &SamplingPlan::default(), 3, device).unwrap();
    let hits = batch.indices.sa1.plan.hits();
    assert!(
        hits.iter().any(|&h| (1.0..32.0).contains(&h)) && hits.contains(&32.0),
        "the clouds should give both full and sparse neighbourhoods"
    );
    (batch.positions, batch.features, batch.indices.sa1)
}

#[test]
fn the_fused_kernel_is_chosen_on_both_cpu_backends() {
    #[allow(deprecated)]
    for device in [Device::flex(), Device::ndarray(), Device::flex().autodiff()] {
        assert_eq!(MessageSumPath::choose(&device, 32, 32), MessageSumPath::Fused);
        assert_eq!(MessageSumPath::choose(&device, 24, 24), MessageSumPath::Composed);
    }
}

/// The composed path (the GPUs' path) computes what the fused kernel computes, forward and
/// backward, with either way of reading rows. Random inputs keep both norms well conditioned,
/// so f32 rounding stays far below the tolerance (where they are not, the kernel's f64
/// statistics are the more accurate: see `tests/exactness.rs`).
#[test]
fn the_composed_path_matches_the_fused_kernel() {
    let device = test_device().autodiff();
    let mut rng = Rng::seed_from_u64(4);
    let (_, _, indices) = sa1_inputs(&device);
    let plan = indices.plan.clone();
    let random = |rows: usize, cols: usize, rng: &mut Rng| {
        let v: Vec<f32> = (0..rows * cols).map(|_| rng.uniform_f32(-1.0, 1.0)).collect();
        Tensor::<2>::from_data(TensorData::new(v, [rows, cols]), &device).require_grad()
    };
    let a = random(plan.input_rows(), 32, &mut rng);
    let bc = random(plan.centre_rows(), 32, &mut rng);
    let w = random(32, 32, &mut rng);
    let probe = random(plan.centre_rows(), 32, &mut rng).detach();
    let run = |rows: Option<RowGather>| {
        let y = match rows {
            None => message_sum(a.clone(), bc.clone(), w.clone(), &plan),
            Some(rows) => composed_with(a.clone(), bc.clone(), w.clone(), &plan, rows),
        };
        let grads = (y.clone() * probe.clone()).sum().backward();
        [
            values(y),
            values(a.grad(&grads).unwrap()),
            values(bc.grad(&grads).unwrap()),
            values(w.grad(&grads).unwrap()),
        ]
    };
    let fused = run(None);
    for rows in [RowGather::Select, RowGather::Gather] {
        let composed = run(Some(rows));
        for (what, (f, c)) in ["output", "point terms", "centre terms", "weight"]
            .iter()
            .zip(fused.iter().zip(&composed))
        {
            assert!(relative(f, c) < 2e-5, "{rows:?}, {what}: {}", relative(f, c));
        }
    }
}

/// The paper sums over the neighbours found within the radius: centres with k hits, which the
/// radius query pads to 32 with copies of the first, get the same features as the same k
/// points given with no padding at all; counting the copies, as before, changes them.
#[test]
fn a_neighbourhood_of_k_hits_sums_those_k_points_only() {
    let device = test_device().autodiff();
    let model = layer(32, &device);
    let mut rng = Rng::seed_from_u64(8);
    let points = 40;
    let positions: Vec<f32> = (0..points * 3).map(|_| rng.uniform_f32(-0.05, 0.05)).collect();
    let features: Vec<f32> = (0..points * 6).map(|_| rng.uniform_f32(0.0, 1.0)).collect();
    let positions = Tensor::<3>::from_data(TensorData::new(positions, [1, points, 3]), &device);
    let features = Tensor::<3>::from_data(TensorData::new(features, [1, points, 6]), &device);
    let rows: [[u32; 5]; 3] = [[0, 3, 7, 9, 12], [1, 4, 20, 21, 30], [2, 5, 6, 8, 39]];
    let neighbourhoods = |k: usize, hits: u32| Neighbourhoods {
        k,
        indices: rows
            .iter()
            .flat_map(|r| r.iter().copied().chain(std::iter::repeat_n(r[0], k - r.len())))
            .collect(),
        hits: vec![hits; 3],
    };
    let indices = |n: &Neighbourhoods| {
        let plan = NeighbourhoodPlan::new(&[n], points, 3).unwrap();
        SetAbstractionIndices {
            centres: Tensor::<1, Int>::from_data(TensorData::new(vec![0i64, 1, 2], [3]), &device),
            centre_mask: Tensor::ones([1, 3, 1], &device),
            hits: Tensor::from_data(TensorData::new(plan.hits(), [3, 1]), &device),
            plan: Arc::new(plan),
            centres_per_sample: 3,
            neighbours_per_centre: n.k,
        }
    };
    let run = |n: &Neighbourhoods, reference: bool| {
        let i = indices(n);
        let (_, y) = if reference {
            model.forward_reference(positions.clone(), features.clone(), &i)
        } else {
            model.forward(positions.clone(), features.clone(), &i)
        };
        values(y)
    };
    let unpadded = neighbourhoods(5, 5);
    let padded = neighbourhoods(32, 5);
    let exact = run(&unpadded, true);
    for (what, y) in [
        ("padded", run(&padded, false)),
        ("unpadded", run(&unpadded, false)),
        ("padded, plain", run(&padded, true)),
    ] {
        assert!(relative(&y, &exact) < 1e-5, "{what}: {}", relative(&y, &exact));
    }
    let copies_counted = run(&neighbourhoods(32, 32), false);
    assert!(
        relative(&copies_counted, &exact) > 0.1,
        "the padding's copies made no difference"
    );
}
