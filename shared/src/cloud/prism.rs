use super::{CloudError, PointCloud, PointKind};
use crate::geometry::Pose;
use nalgebra::{Point3, Vector3};

/// An axis-aligned box in a local frame, in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalBox {
    pub min: [f32; 3],
    pub max: [f32; 3],
}

impl LocalBox {
    fn validated(&self) -> Result<&Self, CloudError> {
        let ok = self.min.iter().chain(&self.max).all(|v| v.is_finite())
            && (0..3).all(|a| self.min[a] < self.max[a]);
        if ok {
            Ok(self)
        } else {
            Err(CloudError::BadBox {
                min: self.min,
                max: self.max,
            })
        }
    }

    #[inline]
    fn contains(&self, p: &Vector3<f32>) -> bool {
        (0..3).all(|a| p[a] >= self.min[a] && p[a] <= self.max[a])
    }
}

/// The rectangular prisms the two ABIP streams put around the end effector.
///
/// Both boxes live in the `link_grasp_center` frame of the Stretch 3 URDF (SE3, dex wrist 3,
/// gripper SG3), whose axes are: `x` out of the gripper along the fingers (the approach
/// direction), `y` across the fingers (the opening direction), `z` through the gripper's
/// thickness. The paper gives no sizes, so they come from that URDF:
///
/// * The grasp centre sits 0.23 m along the approach axis from the gripper body's mount
///   (`joint_grasp_center`), and the fingers are 0.178 m from hinge to tip
///   (`joint_gripper_fingertip_left`). The removal box spans from 0.25 m behind the grasp
///   centre (past the wrist roll joint, so no wrist points remain either) to 0.04 m in front
///   of it; 0.08 m to each side, a little more than the open fingertips reach; and 0.05 m
///   through the thickness, the finger pads' width with a margin for depth noise.
/// * The inserted box marks where the fingers are: 0.12 m behind the grasp centre to 0.02 m in
///   front, 0.04 m to each side, 0.02 m through the thickness, as a lattice of 2 cm spacing
///   (120 points). 2 cm gives every inserted point several neighbours inside A-PointNet's
///   first radius (0.05 m), so the box survives as a shape rather than as isolated points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EndEffectorPrism {
    pub removal: LocalBox,
    pub insertion: LocalBox,
    pub insertion_spacing: f32,
}

impl Default for EndEffectorPrism {
    fn default() -> Self {
        Self {
            removal: LocalBox {
                min: [-0.25, -0.08, -0.05],
                max: [0.04, 0.08, 0.05],
            },
            insertion: LocalBox {
                min: [-0.12, -0.04, -0.02],
                max: [0.02, 0.04, 0.02],
            },
            insertion_spacing: 0.02,
        }
    }
}

/// The gripper command's range (the action's gripper value), used to colour inserted points.
const GRIPPER_RANGE: (f32, f32) = (-0.2, 0.2);

impl EndEffectorPrism {
    /// Remove every point inside the removal box at `base_from_ee` (the MRP stream's input).
    /// Returns how many points went.
    pub fn remove(&self, cloud: &mut PointCloud, base_from_ee: &Pose) -> Result<usize, CloudError> {
        self.removal.validated()?;
        check_pose(base_from_ee)?;
        let ee_from_base = base_from_ee.inverse();
        Ok(cloud.retain_positions(|p| {
            let local = ee_from_base.transform_point(&Point3::from(*p)).coords;
            !self.removal.contains(&local)
        }))
    }

    /// The lattice of end-effector points at `base_from_ee`, of kind
    /// [`PointKind::EndEffector`]. Their colour carries the gripper state in red (0 closed to
    /// 255 open, over the gripper command's range) on a fixed green and blue, as the original
    /// prototype fed `[gripper, 1.0, 0.5]` as the inserted points' features.
    pub fn lattice(&self, base_from_ee: &Pose, gripper: f32) -> Result<PointCloud, CloudError> {
        self.insertion.validated()?;
        check_pose(base_from_ee)?;
        if !gripper.is_finite() {
            return Err(CloudError::PoseNotFinite);
        }
        let spacing = self.insertion_spacing;
        if !(spacing.is_finite() && spacing > 0.0) {
            return Err(CloudError::BadVoxel(spacing));
        }
        let steps: [usize; 3] = std::array::from_fn(|a| {
            ((self.insertion.max[a] - self.insertion.min[a]) / spacing + 1e-4).floor() as usize + 1
        });
        let open = ((gripper - GRIPPER_RANGE.0) / (GRIPPER_RANGE.1 - GRIPPER_RANGE.0)).clamp(0.0, 1.0);
        let color = [(open * 255.0).round() as u8, 255, 128];
        let mut out = PointCloud::with_capacity(steps.iter().product());
        for i in 0..steps[0] {
            for j in 0..steps[1] {
                for k in 0..steps[2] {
                    let local = Point3::new(
                        self.insertion.min[0] + i as f32 * spacing,
                        self.insertion.min[1] + j as f32 * spacing,
                        self.insertion.min[2] + k as f32 * spacing,
                    );
                    let p = base_from_ee.transform_point(&local);
                    out.push([p.x, p.y, p.z], color, PointKind::EndEffector)?;
                }
            }
        }
        Ok(out)
    }

    /// The action stream's input: `cloud` with the removal box emptied and the end-effector
    /// lattice put first. First, because A-PointNet takes each centre's neighbours in list
    /// order, so leading points are never crowded out of a neighbourhood.
    pub fn replace(
        &self,
        cloud: &PointCloud,
        base_from_ee: &Pose,
        gripper: f32,
    ) -> Result<PointCloud, CloudError> {
        let mut rest = cloud.clone();
        self.remove(&mut rest, base_from_ee)?;
        let mut out = self.lattice(base_from_ee, gripper)?;
        out.extend_from(&rest);
        Ok(out)
    }
}

fn check_pose(pose: &Pose) -> Result<(), CloudError> {
    let q = pose.rotation.quaternion();
    let finite = pose
        .translation
        .vector
        .iter()
        .chain(q.coords.iter())
        .all(|v| v.is_finite());
    if finite {
        Ok(())
    } else {
        Err(CloudError::PoseNotFinite)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::pose_from_translation_quaternion;
    use proptest::prelude::*;

    fn unit_quaternion() -> impl Strategy<Value = [f32; 4]> {
        prop::array::uniform4(-1.0f32..1.0)
            .prop_filter("non-degenerate", |q| q.iter().map(|v| v * v).sum::<f32>() > 0.05)
    }

    /// Points at known local coordinates around a rotated end effector: those inside the
    /// removal box must go, all others stay, whatever the pose.
    #[test]
    fn removal_on_a_hand_built_cloud() {
        let ee =
            pose_from_translation_quaternion([0.3, -0.6, 0.8], [0.0, 0.0, 0.3826834, 0.9238795]).unwrap();
        let prism = EndEffectorPrism::default();
        let local_inside = [[0.0, 0.0, 0.0], [-0.2, 0.07, 0.04], [0.03, -0.07, -0.04]];
        let local_outside = [
            [0.06, 0.0, 0.0],
            [0.0, 0.1, 0.0],
            [0.0, 0.0, 0.07],
            [-0.3, 0.0, 0.0],
        ];
        let mut cloud = PointCloud::new();
        for p in local_inside.iter().chain(&local_outside) {
            let w = ee.transform_point(&Point3::from(*p));
            cloud
                .push([w.x, w.y, w.z], [9, 9, 9], PointKind::Current)
                .unwrap();
        }
        let removed = prism.remove(&mut cloud, &ee).unwrap();
        assert_eq!(removed, 3);
        assert_eq!(cloud.len(), 4);
        for (kept, local) in cloud.positions().iter().zip(&local_outside) {
            let w = ee.transform_point(&Point3::from(*local));
            assert!((Vector3::from(*kept) - w.coords).norm() < 1e-6);
        }
    }

    proptest! {
        #[test]
        fn removal_matches_the_local_box_on_any_pose(
            t in prop::array::uniform3(-1.0f32..1.0),
            q in unit_quaternion(),
            points in prop::collection::vec(prop::array::uniform3(-0.4f32..0.4), 1..200),
        ) {
            let ee = pose_from_translation_quaternion(t, q).unwrap();
            let prism = EndEffectorPrism::default();
            let mut cloud = PointCloud::new();
            for p in &points {
                let w = ee.transform_point(&Point3::from(*p));
                cloud.push([w.x, w.y, w.z], [0; 3], PointKind::Current).unwrap();
            }
            // Stay clear of the faces, where rounding decides.
            let margin = |p: &[f32; 3]| (0..3).all(|a| {
                (p[a] - prism.removal.min[a]).abs() > 1e-4 && (p[a] - prism.removal.max[a]).abs() > 1e-4
            });
            prop_assume!(points.iter().all(margin));
            let expected_kept = points.iter().filter(|p| !prism.removal.contains(&Vector3::from(**p))).count();
            let removed = prism.remove(&mut cloud, &ee).unwrap();
            prop_assert_eq!(cloud.len(), expected_kept);
            prop_assert_eq!(removed, points.len() - expected_kept);
        }

        #[test]
        fn inserted_lattice_follows_the_pose(
            t in prop::array::uniform3(-1.0f32..1.0),
            q in unit_quaternion(),
            gripper in -0.2f32..0.2,
        ) {
            let ee = pose_from_translation_quaternion(t, q).unwrap();
            let prism = EndEffectorPrism::default();
            let lattice = prism.lattice(&ee, gripper).unwrap();
            prop_assert_eq!(lattice.len(), 8 * 5 * 3);
            let inverse = ee.inverse();
            for p in lattice.positions() {
                let local = inverse.transform_point(&Point3::from(*p)).coords;
                for a in 0..3 {
                    prop_assert!(local[a] >= prism.insertion.min[a] - 1e-5);
                    prop_assert!(local[a] <= prism.insertion.max[a] + 1e-5);
                }
            }
            // The lattice's centroid is the box centre carried by the pose, so position and
            // orientation are both applied.
            let n = lattice.len() as f32;
            let centroid = lattice.positions().iter().fold(Vector3::zeros(), |acc, p| acc + Vector3::from(*p)) / n;
            let centre_local = Point3::from(std::array::from_fn::<f32, 3, _>(|a| 0.5 * (prism.insertion.min[a] + prism.insertion.max[a])));
            prop_assert!((centroid - ee.transform_point(&centre_local).coords).norm() < 1e-4);
            prop_assert!(lattice.kinds().iter().all(|k| *k == PointKind::EndEffector));
        }
    }

    #[test]
    fn replace_removes_then_puts_the_lattice_first() {
        let ee = pose_from_translation_quaternion([0.0, 0.0, 0.5], [0.5, 0.5, 0.5, 0.5]).unwrap();
        let prism = EndEffectorPrism::default();
        let mut cloud = PointCloud::new();
        cloud
            .push([0.0, 0.0, 0.5], [1, 2, 3], PointKind::Current)
            .unwrap();
        cloud
            .push([1.0, 1.0, 1.0], [4, 5, 6], PointKind::Context)
            .unwrap();
        let action = prism.replace(&cloud, &ee, 0.2).unwrap();
        assert_eq!(action.len(), 120 + 1);
        assert!(action.kinds()[..120].iter().all(|k| *k == PointKind::EndEffector));
        assert_eq!(action.colors()[0], [255, 255, 128]);
        assert_eq!(action.positions()[120], [1.0, 1.0, 1.0]);
        assert_eq!(action.kinds()[120], PointKind::Context);
    }

    #[test]
    fn refuses_bad_boxes_and_values() {
        let ee = Pose::identity();
        let mut prism = EndEffectorPrism::default();
        assert!(prism.lattice(&ee, f32::NAN).is_err());
        prism.removal.max[0] = prism.removal.min[0];
        assert!(matches!(
            prism.remove(&mut PointCloud::new(), &ee),
            Err(CloudError::BadBox { .. })
        ));
    }
}
