//! Per-point input features, shared by the networks and by anything that must feed them the
//! same numbers (the browser's attention view reads them too).

use crate::cloud::PointCloud;

/// Values per point: colour (3) then kind (3).
pub const POINT_FEATURES: usize = 6;

/// Row-major `[points, POINT_FEATURES]`: colour scaled to `[0, 1]`, then the point's kind as
/// one-hot `(context, current, end effector)`. The paper does not say whether the context
/// points are marked; marking them costs three inputs and lets the network tell the episode's
/// start from now where the two clouds overlap.
pub fn point_features(cloud: &PointCloud) -> Vec<f32> {
    let mut out = Vec::with_capacity(cloud.len() * POINT_FEATURES);
    for (c, k) in cloud.colors().iter().zip(cloud.kinds()) {
        out.extend(c.iter().map(|&v| f32::from(v) / 255.0));
        let mut one_hot = [0.0; 3];
        one_hot[*k as usize] = 1.0;
        out.extend_from_slice(&one_hot);
    }
    out
}
