//! From RGB-D frames to the two ABIP streams' input clouds.
//!
//! ```text
//! frame --unproject + crop--> camera points --smooth noise?--> base frame --grid pool-->
//!       --dropout?--> frame cloud
//! context cloud --remove EE prism (current pose, or the context's own)--+
//! current cloud --remove EE prism at the current pose--------------------+--> MRP stream
//!                                                        --+ EE lattice first--> action stream
//! ```

use crate::camera::{CameraError, DepthRange, Intrinsics, RgbdImage, RigidTransform, try_for_each_in_range};
use crate::cloud::{CloudError, EndEffectorPrism, PointCloud, PointKind, checked_inverse, voxel_key};
use crate::geometry::Pose;
use crate::rng::Rng;
use crate::voxel::VoxelReservoir;

mod augmentation;
mod frame_draws;
mod voxel_index;
pub use augmentation::{Augmentation, ColourJitter, ColourMap, TargetShift};
use frame_draws::FrameDraws;
pub use voxel_index::{FrameVoxelCache, VoxelIndex};

/// Which frame of the episode a cloud comes from; each has its own voxel size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameRole {
    /// The first frame of the episode (the paper's context `c`).
    Context,
    /// The frame the policy acts on now.
    Current,
}

impl FrameRole {
    pub fn kind(self) -> PointKind {
        match self {
            Self::Context => PointKind::Context,
            Self::Current => PointKind::Current,
        }
    }
}

/// Where the end-effector box is cut from the context frame. The paper removes the points
/// "surrounding the known location of the end-effector", so the MRP cannot read the gripper's
/// own position, and does not say at which pose for the context, which it adds for
/// "combating occlusion".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PrismPose {
    /// One box at the current pose, cut from both frames (the default). Near a grasp the
    /// bottle or handle lies inside it, so the context then loses its view of the very object
    /// the gripper reaches for.
    #[default]
    Current,
    /// Each frame's box at that frame's own gripper pose: the context keeps the object the
    /// gripper now reaches for or holds. Measured in the simulator (RESULTS.md), it
    /// generalised better on its own and SANER's critics chose modules no better; so it is
    /// an option, not the default.
    EachFrame,
}

crate::named_choice::named_choice!(PrismPose, "prism pose", {
    Current => "current",
    EachFrame => "each-frame",
});

impl PrismPose {
    /// In words, for reports: where the box is cut.
    pub fn described(self) -> &'static str {
        match self {
            Self::Current => "the current pose",
            Self::EachFrame => "each frame's own pose",
        }
    }
}

/// The cloud pipeline's settings, defaulting to the paper's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloudPipeline {
    /// Depth crop: the paper's 1 m working area.
    pub depth_range: DepthRange,
    /// Grid pooling voxel for the current frame (the paper: 1 cm).
    pub current_voxel: f32,
    /// Grid pooling voxel for the context frame (the paper: 2.5 cm).
    pub context_voxel: f32,
    pub prism: EndEffectorPrism,
    /// Where the prism is cut from the context frame.
    pub prism_pose: PrismPose,
    pub augmentation: Augmentation,
}

impl Default for CloudPipeline {
    fn default() -> Self {
        Self {
            depth_range: DepthRange::default(),
            current_voxel: 0.01,
            context_voxel: 0.025,
            prism: EndEffectorPrism::default(),
            prism_pose: PrismPose::default(),
            augmentation: Augmentation::default(),
        }
    }
}

/// Why the pipeline could not make a cloud.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Camera(#[from] CameraError),
    #[error(transparent)]
    Cloud(#[from] CloudError),
    #[error("the camera pose contains a NaN or infinite value")]
    CameraPoseNotFinite,
    #[error("a voxel index of a {indexed}-pixel frame was used to pool a {given}-pixel one")]
    IndexOfAnotherFrame { indexed: usize, given: usize },
}

/// The intrinsics and the camera pose a frame is unprojected with, checked.
fn check_camera(k: &Intrinsics, base_from_camera: &Pose) -> Result<(), PipelineError> {
    k.validated()?;
    let q = base_from_camera.rotation.quaternion();
    let t = &base_from_camera.translation.vector;
    if t.iter().chain(q.coords.iter()).all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(PipelineError::CameraPoseNotFinite)
    }
}

/// What each stage of [`CloudPipeline::frame_cloud`] kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FrameReport {
    pub pixels: usize,
    pub with_depth: usize,
    pub in_range: usize,
    pub pooled: usize,
    pub after_dropout: usize,
}

/// The two streams' inputs for one step.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamClouds {
    /// Context and current points, end-effector prism removed.
    pub mrp: PointCloud,
    /// The end-effector lattice, then the MRP stream's points.
    pub action: PointCloud,
    /// Points the prism removed.
    pub removed: usize,
}

impl CloudPipeline {
    /// The grid pooling voxel of a frame in `role`, metres.
    pub fn voxel(&self, role: FrameRole) -> f32 {
        match role {
            FrameRole::Context => self.context_voxel,
            FrameRole::Current => self.current_voxel,
        }
    }

    /// One frame to a cropped, pooled (and, if set, augmented) cloud in the base frame.
    pub fn frame_cloud(
        &self,
        image: &RgbdImage<'_>,
        k: &Intrinsics,
        base_from_camera: &Pose,
        role: FrameRole,
        rng: &mut Rng,
    ) -> Result<(PointCloud, FrameReport), PipelineError> {
        check_camera(k, base_from_camera)?;
        let FrameDraws {
            noise,
            pool: mut pool_rng,
            dropout: dropout_rng,
        } = self.frame_draws(image, rng);
        let mut report = FrameReport {
            pixels: image.pixel_count(),
            with_depth: image.depth().iter().filter(|&&d| d != 0).count(),
            ..FrameReport::default()
        };
        let voxel = self.voxel(role);
        let inverse = checked_inverse(voxel)?;
        let transform = RigidTransform::new(base_from_camera);
        // Unproject, perturb, transform and pool in one pass, so the full-resolution cloud is
        // never stored: only one point per voxel is. The result equals unproject, then
        // to_base_frame, then grid_pool, draw for draw.
        let mut reservoir = VoxelReservoir::with_capacity(16 * 1024);
        let mut kept: Vec<([f32; 3], u32)> = Vec::with_capacity(16 * 1024);
        try_for_each_in_range(image, k, self.depth_range, |pixel, mut p| {
            if let Some(field) = &noise {
                let o = field.offset(pixel);
                p = [p[0] + o[0], p[1] + o[1], p[2] + o[2]];
            }
            let p = transform.apply(p);
            let key = voxel_key(&p, inverse, voxel, report.in_range)?;
            report.in_range += 1;
            match reservoir.offer(key, pixel as u32, &mut pool_rng) {
                Some(slot) if slot == kept.len() => kept.push((p, pixel as u32)),
                Some(slot) => kept[slot] = (p, pixel as u32),
                None => {}
            }
            Ok::<(), CloudError>(())
        })?;
        if report.in_range == 0 {
            return Err(CloudError::Empty {
                stage: "the depth crop",
            }
            .into());
        }
        let rgb = image.rgb();
        let colors = kept
            .iter()
            .map(|&(_, pixel)| {
                let i = pixel as usize * 3;
                [rgb[i], rgb[i + 1], rgb[i + 2]]
            })
            .collect();
        let positions = kept.into_iter().map(|(p, _)| p).collect();
        let cloud = PointCloud::of_kind(positions, colors, role.kind())?;
        self.drop_pooled(cloud, report, dropout_rng)
    }

    /// The MRP and action streams' clouds from the context and current clouds, the
    /// end-effector pose (`link_grasp_center` in the base frame) in each of their frames, and
    /// the current gripper state. The context loses the prism at the pose
    /// [`CloudPipeline::prism_pose`] names, the current frame at the current pose.
    pub fn stream_clouds(
        &self,
        context: &PointCloud,
        context_base_from_ee: &Pose,
        current: &PointCloud,
        base_from_ee: &Pose,
        gripper: f32,
    ) -> Result<StreamClouds, CloudError> {
        // Context first, as the original system concatenated its channels.
        let mut mrp = PointCloud::with_capacity(context.len() + current.len());
        mrp.extend_from(context);
        let removed = match self.prism_pose {
            PrismPose::Current => {
                mrp.extend_from(current);
                self.prism.remove(&mut mrp, base_from_ee)?
            }
            PrismPose::EachFrame => {
                let mut removed = self.prism.remove(&mut mrp, context_base_from_ee)?;
                let mut current = current.clone();
                removed += self.prism.remove(&mut current, base_from_ee)?;
                mrp.extend_from(&current);
                removed
            }
        };
        if mrp.is_empty() {
            return Err(CloudError::Empty {
                stage: "end-effector removal",
            });
        }
        let mut action = self.prism.lattice(base_from_ee, gripper)?;
        action.extend_from(&mrp);
        Ok(StreamClouds { mrp, action, removed })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::ImageOrientation;
    use crate::cloud::SmoothNoise;

    fn flat_wall(depth_units: u16) -> (Vec<u8>, Vec<u16>) {
        (vec![100u8; 40 * 30 * 3], vec![depth_units; 40 * 30])
    }

    #[test]
    fn a_wall_beyond_the_crop_is_a_clear_error() {
        let k = Intrinsics::new(40.0, 40.0, 20.0, 15.0).unwrap();
        let (rgb, depth) = flat_wall(15_000);
        let image = RgbdImage::new(40, 30, &rgb, &depth, ImageOrientation::Sensor).unwrap();
        let err = CloudPipeline::default()
            .frame_cloud(
                &image,
                &k,
                &Pose::identity(),
                FrameRole::Current,
                &mut Rng::seed_from_u64(0),
            )
            .unwrap_err();
        assert_eq!(
            err,
            PipelineError::Cloud(CloudError::Empty {
                stage: "the depth crop"
            })
        );
        assert!(err.to_string().contains("working area"));
    }

    #[test]
    fn report_counts_each_stage_and_context_pools_coarser() {
        let k = Intrinsics::new(40.0, 40.0, 20.0, 15.0).unwrap();
        let (rgb, mut depth) = flat_wall(5_000);
        depth[..40].fill(0);
        depth[40..80].fill(20_000);
        let image = RgbdImage::new(40, 30, &rgb, &depth, ImageOrientation::Sensor).unwrap();
        let pipeline = CloudPipeline::default();
        let run = |role| {
            pipeline
                .frame_cloud(&image, &k, &Pose::identity(), role, &mut Rng::seed_from_u64(1))
                .unwrap()
        };
        let (current, report) = run(FrameRole::Current);
        assert_eq!(report.pixels, 1200);
        assert_eq!(report.with_depth, 1160);
        assert_eq!(report.in_range, 1120);
        assert_eq!(report.pooled, current.len());
        assert_eq!(report.after_dropout, current.len());
        assert!(current.kinds().iter().all(|k| *k == PointKind::Current));
        let (context, _) = run(FrameRole::Context);
        assert!(context.len() < current.len());
        assert!(context.kinds().iter().all(|k| *k == PointKind::Context));
    }

    #[test]
    fn augmentation_changes_points_but_not_the_pooling_stream() {
        let k = Intrinsics::new(40.0, 40.0, 20.0, 15.0).unwrap();
        let (rgb, depth) = flat_wall(5_000);
        let image = RgbdImage::new(40, 30, &rgb, &depth, ImageOrientation::Sensor).unwrap();
        let plain = CloudPipeline::default();
        let noisy = CloudPipeline {
            augmentation: Augmentation {
                smooth_noise: Some(SmoothNoise {
                    sigma_max: 0.002,
                    factor_range: (4.0, 5.0),
                }),
                point_dropout: Some(0.5),
                scene_shift: None,
                target_shift: None,
                colour_jitter: None,
                gripper_shift: None,
            },
            ..plain
        };
        let run = |p: &CloudPipeline, seed| {
            p.frame_cloud(
                &image,
                &k,
                &Pose::identity(),
                FrameRole::Current,
                &mut Rng::seed_from_u64(seed),
            )
            .unwrap()
        };
        let (a, _) = run(&plain, 3);
        let (b, report) = run(&noisy, 3);
        assert_eq!(run(&noisy, 3).0, b, "same seed, same cloud");
        assert!(report.after_dropout < report.pooled);
        assert_ne!(a.positions(), b.positions());
        // Noise of a few millimetres keeps every point near the 0.5 m wall.
        assert!(b.positions().iter().all(|p| (p[2] - 0.5).abs() < 0.02));
    }

    /// The fused pass must equal the stages run one by one: unproject, transform, pool.
    #[test]
    fn fused_pass_equals_the_separate_stages() {
        use crate::camera::{to_base_frame, unproject};
        use crate::cloud::grid_pool;
        let k = Intrinsics::new(40.0, 41.0, 19.5, 15.2).unwrap();
        let mut rng = Rng::seed_from_u64(9);
        let depth: Vec<u16> = (0..40 * 30).map(|_| 2_000 + rng.below(12_000) as u16).collect();
        let rgb: Vec<u8> = (0..40 * 30 * 3).map(|_| rng.below(256) as u8).collect();
        let image = RgbdImage::new(40, 30, &rgb, &depth, ImageOrientation::Sensor).unwrap();
        let pose = crate::geometry::pose_from_translation_quaternion([0.1, -0.2, 1.3], [0.3, -0.5, 0.1, 0.8])
            .unwrap();
        let pipeline = CloudPipeline::default();
        let (fused, report) = pipeline
            .frame_cloud(&image, &k, &pose, FrameRole::Current, &mut Rng::seed_from_u64(4))
            .unwrap();

        let mut seed = Rng::seed_from_u64(4);
        let mut pool_rng = {
            seed.fork(1);
            seed.fork(2)
        };
        let mut pixels = unproject(&image, &k, pipeline.depth_range);
        assert_eq!(report.in_range, pixels.camera_points.len());
        to_base_frame(&mut pixels.camera_points, &pose);
        let all = PointCloud::of_kind(pixels.camera_points, pixels.colors, PointKind::Current).unwrap();
        let staged = grid_pool(&all, pipeline.current_voxel, &mut pool_rng).unwrap();
        assert_eq!(fused, staged);
    }

    #[test]
    fn streams_remove_and_insert_around_the_end_effector() {
        let pipeline = CloudPipeline::default();
        let context = PointCloud::of_kind(vec![[1.0, 0.0, 0.0]], vec![[0; 3]], PointKind::Context).unwrap();
        let current = PointCloud::of_kind(
            vec![[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]],
            vec![[0; 3]; 2],
            PointKind::Current,
        )
        .unwrap();
        let streams = pipeline
            .stream_clouds(&context, &Pose::identity(), &current, &Pose::identity(), 0.0)
            .unwrap();
        assert_eq!(streams.removed, 1);
        assert_eq!(streams.mrp.positions(), &[[1.0, 0.0, 0.0], [0.5, 0.0, 0.0]]);
        assert_eq!(streams.action.count_by_kind(), [1, 1, 120]);
        assert_eq!(streams.action.kinds()[0], PointKind::EndEffector);

        // A context frame taken with the gripper 1 m away, and a point of it at the current
        // gripper (the object it now reaches for).
        let context = PointCloud::of_kind(
            vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
            vec![[0; 3]; 2],
            PointKind::Context,
        )
        .unwrap();
        let streams_with = |pipeline: CloudPipeline| {
            pipeline
                .stream_clouds(
                    &context,
                    &Pose::translation(1.0, 0.0, 0.0),
                    &current,
                    &Pose::identity(),
                    0.0,
                )
                .unwrap()
        };
        // By default both frames lose the box at the current pose: the context's point at
        // the gripper goes, the one where the gripper was stays.
        let streams = streams_with(pipeline);
        assert_eq!(streams.removed, 2);
        assert_eq!(streams.mrp.positions(), &[[1.0, 0.0, 0.0], [0.5, 0.0, 0.0]]);
        // At each frame's own pose the context keeps its view at the current gripper and
        // loses the point where its own gripper was.
        let streams = streams_with(CloudPipeline {
            prism_pose: PrismPose::EachFrame,
            ..pipeline
        });
        assert_eq!(streams.removed, 2);
        assert_eq!(streams.mrp.positions(), &[[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]]);
        assert_eq!(streams.mrp.kinds()[0], PointKind::Context);
        assert_eq!("each-frame".parse(), Ok(PrismPose::EachFrame));
        assert_eq!(PrismPose::EachFrame.name(), "each-frame");
        assert!(
            "own"
                .parse::<PrismPose>()
                .unwrap_err()
                .contains("current, each-frame")
        );

        let only_gripper = PointCloud::of_kind(vec![[0.0; 3]], vec![[0; 3]], PointKind::Current).unwrap();
        assert_eq!(
            pipeline.stream_clouds(
                &PointCloud::new(),
                &Pose::identity(),
                &only_gripper,
                &Pose::identity(),
                0.0
            ),
            Err(CloudError::Empty {
                stage: "end-effector removal"
            })
        );
    }
}
