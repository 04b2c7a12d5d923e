use crate::cloud::PointCloud;
use crate::features::{POINT_FEATURES, point_features};
use burn::prelude::*;

/// A cloud as the networks read it.
///
/// # Shapes
/// - `positions`: `[points, 3]`, metres in the base frame
/// - `features`: `[points, POINT_FEATURES]`, see [`point_features`]
#[derive(Debug, Clone)]
pub struct CloudTensors {
    pub positions: Tensor<2>,
    pub features: Tensor<2>,
}

impl CloudTensors {
    pub fn new(cloud: &PointCloud, device: &Device) -> Self {
        let n = cloud.len();
        let positions: Vec<f32> = cloud.positions().iter().flatten().copied().collect();
        let positions = Tensor::<2>::from_data(TensorData::new(positions, [n, 3]), device);
        let features = Tensor::<2>::from_data(
            TensorData::new(point_features(cloud), [n, POINT_FEATURES]),
            device,
        );
        Self { positions, features }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::PointKind;

    #[test]
    fn tensors_carry_positions_and_features() {
        let device = Device::flex();
        let cloud = PointCloud::from_parts(
            vec![[0.1, 0.2, 0.3], [-1.0, 0.0, 2.0]],
            vec![[255, 0, 51], [0, 0, 0]],
            vec![PointKind::Current, PointKind::EndEffector],
        )
        .unwrap();
        let t = CloudTensors::new(&cloud, &device);
        assert_eq!(t.positions.dims(), [2, 3]);
        assert_eq!(t.features.dims(), [2, POINT_FEATURES]);
        let pos: Vec<f32> = t.positions.into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(pos, vec![0.1, 0.2, 0.3, -1.0, 0.0, 2.0]);
        let feats: Vec<f32> = t.features.into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(&feats[..6], &[1.0, 0.0, 0.2, 0.0, 1.0, 0.0]);
        assert_eq!(&feats[6..], &[0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
    }
}
