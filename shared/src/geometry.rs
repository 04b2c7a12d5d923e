//! Poses and frames.
//!
//! Every pose is a rigid transform `parent <- child` in metres: applied to a point in the child
//! frame it gives the point in the parent frame. Quaternions are `(x, y, z, w)`, the order ROS,
//! scipy and the original system's demos use.

use nalgebra::{Isometry3, Matrix3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};

/// A rigid transform `parent <- child`.
pub type Pose = Isometry3<f32>;

/// Why a pose could not be built from raw numbers.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    #[error("the pose contains a NaN or infinite value")]
    NotFinite,
    #[error("the quaternion has zero length")]
    ZeroQuaternion,
    #[error("the rotation block is not a rotation (orthonormality error {0:.2e})")]
    NotARotation(f32),
    #[error("the last row of the 4x4 matrix is not (0, 0, 0, 1)")]
    NotRigid,
}

/// A pose from a translation and an `(x, y, z, w)` quaternion, which is normalised.
pub fn pose_from_translation_quaternion(
    translation: [f32; 3],
    quaternion_xyzw: [f32; 4],
) -> Result<Pose, PoseError> {
    if translation.iter().chain(&quaternion_xyzw).any(|v| !v.is_finite()) {
        return Err(PoseError::NotFinite);
    }
    let [x, y, z, w] = quaternion_xyzw;
    let q = Quaternion::new(w, x, y, z);
    if q.norm() < 1e-6 {
        return Err(PoseError::ZeroQuaternion);
    }
    Ok(Isometry3::from_parts(
        Translation3::from(Vector3::from(translation)),
        UnitQuaternion::from_quaternion(q),
    ))
}

/// A pose from a row-major 4x4 homogeneous matrix, as the original system stores `camera_pose`.
///
/// The rotation block must be orthonormal to 1e-3 with a positive determinant; it is then
/// re-orthonormalised so that small storage rounding does not skew the cloud.
pub fn pose_from_matrix_row_major(m: &[[f64; 4]; 4]) -> Result<Pose, PoseError> {
    if m.iter().flatten().any(|v| !v.is_finite()) {
        return Err(PoseError::NotFinite);
    }
    let last = m[3];
    if last[0].abs() > 1e-6 || last[1].abs() > 1e-6 || last[2].abs() > 1e-6 || (last[3] - 1.0).abs() > 1e-6 {
        return Err(PoseError::NotRigid);
    }
    let r = Matrix3::new(
        m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
    );
    let orthonormality = (r.transpose() * r - Matrix3::identity()).abs().max();
    if orthonormality > 1e-3 || r.determinant() <= 0.0 {
        return Err(PoseError::NotARotation(orthonormality as f32));
    }
    let rotation = UnitQuaternion::from_matrix(&r);
    let pose64 = Isometry3::from_parts(Translation3::new(m[0][3], m[1][3], m[2][3]), rotation);
    Ok(pose64.cast::<f32>())
}

/// The translation and `(x, y, z, w)` quaternion of a pose.
pub fn pose_to_translation_quaternion(pose: &Pose) -> ([f32; 3], [f32; 4]) {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    ([t.x, t.y, t.z], [q.i, q.j, q.k, q.w])
}

/// Apply a pose to a point given as an array.
#[inline]
pub fn transform_point(pose: &Pose, p: [f32; 3]) -> [f32; 3] {
    let q = pose.transform_point(&Point3::from(p));
    [q.x, q.y, q.z]
}

/// A pose that looks along `forward` from `eye`, with the frame's `x` axis as close to `x_hint`
/// as the look direction allows. Used to aim cameras: an optical frame has `z` forward, and the
/// Stretch's sideways head camera has `x` pointing down.
pub fn look_along(eye: [f32; 3], forward: [f32; 3], x_hint: [f32; 3]) -> Option<Pose> {
    let z = Vector3::from(forward).try_normalize(1e-9)?;
    let hint = Vector3::from(x_hint);
    let x = (hint - z * hint.dot(&z)).try_normalize(1e-6)?;
    let y = z.cross(&x);
    let r = Matrix3::from_columns(&[x, y, z]);
    let rotation = UnitQuaternion::from_matrix(&r);
    Some(Isometry3::from_parts(
        Translation3::from(Vector3::from(eye)),
        rotation,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrix_round_trip_and_rejections() {
        let pose = pose_from_translation_quaternion([0.1, -0.2, 1.3], [0.1, 0.7, -0.2, 0.6]).unwrap();
        let h = pose.to_homogeneous().cast::<f64>();
        let mut m = [[0.0f64; 4]; 4];
        for (r, row) in m.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = h[(r, c)];
            }
        }
        let back = pose_from_matrix_row_major(&m).unwrap();
        let p = [0.3, 0.4, -0.5];
        let (a, b) = (transform_point(&pose, p), transform_point(&back, p));
        for i in 0..3 {
            assert!((a[i] - b[i]).abs() < 1e-5);
        }

        let mut scaled = m;
        scaled[0][0] *= 2.0;
        assert!(matches!(
            pose_from_matrix_row_major(&scaled),
            Err(PoseError::NotARotation(_))
        ));
        let mut nan = m;
        nan[1][3] = f64::NAN;
        assert_eq!(pose_from_matrix_row_major(&nan), Err(PoseError::NotFinite));
        let mut projective = m;
        projective[3][0] = 0.5;
        assert_eq!(pose_from_matrix_row_major(&projective), Err(PoseError::NotRigid));
        assert_eq!(
            pose_from_translation_quaternion([0.0; 3], [0.0; 4]),
            Err(PoseError::ZeroQuaternion)
        );
    }

    #[test]
    fn look_along_builds_a_right_handed_frame() {
        let pose = look_along([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]).unwrap();
        let r = pose.rotation.to_rotation_matrix();
        let (x, y, z) = (r.matrix().column(0), r.matrix().column(1), r.matrix().column(2));
        assert!((z - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-6);
        assert!((x - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-6);
        assert!((x.cross(&y) - z).norm() < 1e-6);
        assert!(look_along([0.0; 3], [0.0; 3], [1.0, 0.0, 0.0]).is_none());
    }
}
