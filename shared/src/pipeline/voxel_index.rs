//! A stored frame's pixels grouped by the voxel their point falls in, built once, so that
//! training pools each demonstration frame from its voxels instead of from every pixel.
//!
//! Why: a learner trains on a task's two demonstrations, about 20 keyframes, and pools every
//! sample's two frames afresh (CLEAR's update pools 56 frames, SANER's as many): in the main
//! job's update the one-pass pooling of every pixel was a sixth of the time (BENCHMARKS.md),
//! for frames whose pixels never change. With the voxels of a frame known, a draw is one
//! random member per voxel: a few thousand picks instead of some 70,000 pixel offers.
//!
//! What it changes: the one-pass pooling perturbs every pixel's point with the smooth depth
//! noise and then pools, so the noise can move a point into the next voxel; here the voxels
//! are those of the clean points and the noise moves the chosen point. The noise is at most a
//! few millimetres (`SmoothNoise`'s 2 mm deviation) against voxels of 1 to 6 cm, and each
//! voxel's point is still drawn uniformly from its pixels, so the clouds are those of the same
//! augmentation up to which pixels sit in the voxels' borders. Without noise the two give
//! clouds of the same voxels (the test `an_indexed_frame_pools_the_voxels_the_one_pass_pooling_pools`).

use super::{CloudPipeline, FrameReport, FrameRole, PipelineError};
use crate::camera::{Intrinsics, RgbdImage, RigidTransform, try_for_each_in_range, unproject_pixel};
use crate::cloud::{CloudError, PointCloud, checked_inverse, voxel_key};
use crate::demo::Observation;
use crate::geometry::Pose;
use crate::rng::Rng;
use crate::voxel::VoxelTable;
use std::sync::{Arc, Mutex};

impl CloudPipeline {
    /// [`Self::frame_cloud`] of a stored frame, pooled from its voxel index in `cache` (built
    /// there on first use; see [`VoxelIndex`]) where the frame has one, else in one pass.
    pub fn stored_frame_cloud(
        &self,
        frame: &Observation,
        cache: Option<&FrameVoxelCache>,
        role: FrameRole,
        rng: &mut Rng,
    ) -> Result<(PointCloud, FrameReport), PipelineError> {
        let image = frame.image()?;
        match cache {
            Some(cache) => cache.index(self, frame, role)?.pool(
                self,
                &image,
                &frame.intrinsics,
                &frame.base_from_camera,
                role,
                rng,
            ),
            None => self.frame_cloud(&image, &frame.intrinsics, &frame.base_from_camera, role, rng),
        }
    }
}

/// One frame's in-range pixels, grouped by the voxel of their point in the base frame.
#[derive(Debug, Clone, PartialEq)]
pub struct VoxelIndex {
    /// Voxel `v`'s pixels are `pixels[starts[v]..starts[v + 1]]`. Voxels come in the order of
    /// their first pixel in the stored image, the order the one-pass pooling keeps them in,
    /// and each voxel's pixels in image order.
    starts: Vec<u32>,
    pixels: Vec<u32>,
    /// The frame's pixels, and those with a depth reading (for the frame's report).
    image_pixels: usize,
    with_depth: usize,
}

impl VoxelIndex {
    /// The voxels of `image`'s in-range pixels at `voxel` metres, in the base frame that
    /// `base_from_camera` gives, with the crop of `pipeline`.
    pub fn build(
        pipeline: &CloudPipeline,
        image: &RgbdImage<'_>,
        k: &Intrinsics,
        base_from_camera: &Pose,
        voxel: f32,
    ) -> Result<Self, PipelineError> {
        super::check_camera(k, base_from_camera)?;
        let inverse = checked_inverse(voxel)?;
        let transform = RigidTransform::new(base_from_camera);
        let mut table = VoxelTable::with_capacity(16 * 1024);
        let mut counts: Vec<u32> = Vec::with_capacity(16 * 1024);
        // Each in-range pixel and its voxel's slot, in image order.
        let mut members: Vec<(u32, u32)> = Vec::with_capacity(64 * 1024);
        let mut last: Option<(u64, u32)> = None;
        try_for_each_in_range(image, k, pipeline.depth_range, |pixel, p| {
            let key = voxel_key(&transform.apply(p), inverse, voxel, members.len())?;
            let slot = match last {
                // Neighbouring pixels mostly share a voxel: skip the table probe.
                Some((last_key, slot)) if last_key == key => slot,
                _ => {
                    let (slot, inserted) = table.get_or_insert(key, counts.len() as u32);
                    if inserted {
                        counts.push(0);
                    }
                    last = Some((key, slot));
                    slot
                }
            };
            counts[slot as usize] += 1;
            members.push((pixel as u32, slot));
            Ok::<(), CloudError>(())
        })?;
        if members.is_empty() {
            return Err(CloudError::Empty {
                stage: "the depth crop",
            }
            .into());
        }
        let mut starts = Vec::with_capacity(counts.len() + 1);
        let mut total = 0u32;
        starts.push(0);
        for &c in &counts {
            total += c;
            starts.push(total);
        }
        // A counting sort by slot; image order is kept within a voxel.
        let mut fill: Vec<u32> = starts[..counts.len()].to_vec();
        let mut pixels = vec![0u32; members.len()];
        for (pixel, slot) in members {
            let at = &mut fill[slot as usize];
            pixels[*at as usize] = pixel;
            *at += 1;
        }
        Ok(Self {
            starts,
            pixels,
            image_pixels: image.pixel_count(),
            with_depth: image.depth().iter().filter(|&&d| d != 0).count(),
        })
    }

    /// How many voxels the frame's points fill.
    pub fn voxels(&self) -> usize {
        self.starts.len() - 1
    }

    /// How many of the frame's pixels are in range.
    pub fn in_range(&self) -> usize {
        self.pixels.len()
    }

    /// The pixels of voxel `v`, in image order.
    pub fn members(&self, v: usize) -> &[u32] {
        &self.pixels[self.starts[v] as usize..self.starts[v + 1] as usize]
    }

    /// The frame's cloud pooled to one uniformly drawn pixel per voxel, with `pipeline`'s
    /// augmentation: the smooth noise on each chosen point (in the camera frame, as the
    /// one-pass pooling adds it), then the point dropout. The generator's streams are those of
    /// [`CloudPipeline::frame_cloud`].
    pub fn pool(
        &self,
        pipeline: &CloudPipeline,
        image: &RgbdImage<'_>,
        k: &Intrinsics,
        base_from_camera: &Pose,
        role: FrameRole,
        rng: &mut Rng,
    ) -> Result<(PointCloud, FrameReport), PipelineError> {
        if image.pixel_count() != self.image_pixels {
            return Err(PipelineError::IndexOfAnotherFrame {
                indexed: self.image_pixels,
                given: image.pixel_count(),
            });
        }
        let super::FrameDraws {
            noise,
            pool: mut pool_rng,
            dropout: dropout_rng,
        } = pipeline.frame_draws(image, rng);
        let transform = RigidTransform::new(base_from_camera);
        let rgb = image.rgb();
        let mut positions = Vec::with_capacity(self.voxels());
        let mut colors = Vec::with_capacity(self.voxels());
        for v in 0..self.voxels() {
            let members = self.members(v);
            let pixel = members[pool_rng.below(members.len() as u64) as usize] as usize;
            let mut p = unproject_pixel(image, k, pixel).ok_or(PipelineError::IndexOfAnotherFrame {
                indexed: self.image_pixels,
                given: image.pixel_count(),
            })?;
            if let Some(field) = &noise {
                let o = field.offset(pixel);
                p = [p[0] + o[0], p[1] + o[1], p[2] + o[2]];
            }
            positions.push(transform.apply(p));
            colors.push([rgb[pixel * 3], rgb[pixel * 3 + 1], rgb[pixel * 3 + 2]]);
        }
        let cloud = PointCloud::of_kind(positions, colors, role.kind())?;
        let report = FrameReport {
            pixels: self.image_pixels,
            with_depth: self.with_depth,
            in_range: self.in_range(),
            ..FrameReport::default()
        };
        pipeline.drop_pooled(cloud, report, dropout_rng)
    }
}

/// The voxel indexes of one stored frame, one per pooling it has been asked for (a
/// demonstration's first keyframe is pooled as the context at one voxel size and as a current
/// frame at another). Only a store whose frames never change may keep one beside a frame:
/// the index is of the pixels as they were when it was built.
#[derive(Debug, Default)]
pub struct FrameVoxelCache {
    built: Mutex<Vec<(IndexKey, Arc<VoxelIndex>)>>,
}

/// What an index depends on beyond the frame itself.
#[derive(Debug, Clone, Copy, PartialEq)]
struct IndexKey {
    voxel: f32,
    depth_range: crate::camera::DepthRange,
}

impl Clone for FrameVoxelCache {
    fn clone(&self) -> Self {
        Self {
            built: Mutex::new(self.lock().clone()),
        }
    }
}

impl FrameVoxelCache {
    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<(IndexKey, Arc<VoxelIndex>)>> {
        // A panic while the list was held cannot leave it half-written (a push is whole), so
        // a poisoned lock's list is still good.
        self.built.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// The index of `frame` for `role` in `pipeline`, built on first use.
    pub fn index(
        &self,
        pipeline: &CloudPipeline,
        frame: &Observation,
        role: FrameRole,
    ) -> Result<Arc<VoxelIndex>, PipelineError> {
        let key = IndexKey {
            voxel: pipeline.voxel(role),
            depth_range: pipeline.depth_range,
        };
        if let Some((_, index)) = self.lock().iter().find(|(k, _)| *k == key) {
            return Ok(index.clone());
        }
        // Built outside the lock: the frames of a batch are pooled in parallel. Two threads
        // that both miss build the same index, and the first one stored is kept.
        let built = Arc::new(VoxelIndex::build(
            pipeline,
            &frame.image()?,
            &frame.intrinsics,
            &frame.base_from_camera,
            key.voxel,
        )?);
        let mut list = self.lock();
        if let Some((_, index)) = list.iter().find(|(k, _)| *k == key) {
            return Ok(index.clone());
        }
        list.push((key, built.clone()));
        Ok(built)
    }

    /// How many indexes are kept.
    pub fn len(&self) -> usize {
        self.lock().len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::ImageOrientation;
    use crate::cloud::SmoothNoise;
    use crate::synthetic::{Moment, SyntheticKitchen};

    fn frame() -> Observation {
        SyntheticKitchen::new(1).render(Moment::Start, ImageOrientation::RotatedClockwise)
    }

    fn plain(voxel: f32) -> CloudPipeline {
        CloudPipeline {
            current_voxel: voxel,
            ..CloudPipeline::default()
        }
    }

    fn keys(cloud: &PointCloud, voxel: f32) -> Vec<u64> {
        let inverse = 1.0 / voxel;
        cloud
            .positions()
            .iter()
            .enumerate()
            .map(|(i, p)| voxel_key(p, inverse, voxel, i).unwrap())
            .collect()
    }

    fn index_of(pipeline: &CloudPipeline, f: &Observation) -> VoxelIndex {
        VoxelIndex::build(
            pipeline,
            &f.image().unwrap(),
            &f.intrinsics,
            &f.base_from_camera,
            pipeline.current_voxel,
        )
        .unwrap()
    }

    fn pool(
        pipeline: &CloudPipeline,
        index: &VoxelIndex,
        f: &Observation,
        seed: u64,
    ) -> (PointCloud, FrameReport) {
        index
            .pool(
                pipeline,
                &f.image().unwrap(),
                &f.intrinsics,
                &f.base_from_camera,
                FrameRole::Current,
                &mut Rng::seed_from_u64(seed),
            )
            .unwrap()
    }

    /// The clean base-frame point of a stored pixel.
    fn point_of(f: &Observation, pixel: u32) -> [f32; 3] {
        let p = unproject_pixel(&f.image().unwrap(), &f.intrinsics, pixel as usize).unwrap();
        RigidTransform::new(&f.base_from_camera).apply(p)
    }

    #[test]
    fn an_indexed_frame_pools_the_voxels_the_one_pass_pooling_pools() {
        let f = frame();
        let image = f.image().unwrap();
        for voxel in [0.01, 0.03] {
            let pipeline = plain(voxel);
            let index = index_of(&pipeline, &f);
            let (one_pass, one_pass_report) = pipeline
                .frame_cloud(
                    &image,
                    &f.intrinsics,
                    &f.base_from_camera,
                    FrameRole::Current,
                    &mut Rng::seed_from_u64(5),
                )
                .unwrap();
            let (indexed, report) = pool(&pipeline, &index, &f, 5);
            assert_eq!(report, one_pass_report, "at {voxel} m");
            // The same voxels in the same order, one point each.
            assert_eq!(keys(&indexed, voxel), keys(&one_pass, voxel), "at {voxel} m");
            // Every pixel of a voxel has its point in that voxel, and each drawn point is one
            // of its voxel's pixels', bit for bit.
            let inverse = 1.0 / voxel;
            for (v, (p, key)) in indexed.positions().iter().zip(keys(&indexed, voxel)).enumerate() {
                let members = index.members(v);
                assert!(
                    members
                        .iter()
                        .all(|&m| voxel_key(&point_of(&f, m), inverse, voxel, 0).unwrap() == key)
                );
                assert!(members.iter().any(|&m| point_of(&f, m) == *p));
            }
            assert_eq!(index.in_range(), one_pass_report.in_range);
        }
    }

    #[test]
    fn an_indexed_frame_draws_each_voxels_pixels_uniformly() {
        let f = frame();
        let pipeline = plain(0.03);
        let index = index_of(&pipeline, &f);
        let v = (0..index.voxels())
            .max_by_key(|&v| index.members(v).len())
            .unwrap();
        let members: Vec<[f32; 3]> = index.members(v).iter().map(|&m| point_of(&f, m)).collect();
        assert!(
            members.len() >= 20,
            "the fullest voxel has {} pixels",
            members.len()
        );
        let draws = 40 * members.len();
        let mut counts = vec![0usize; members.len()];
        for seed in 0..draws as u64 {
            let (cloud, _) = pool(&pipeline, &index, &f, seed);
            let p = cloud.positions()[v];
            counts[members.iter().position(|m| *m == p).unwrap()] += 1;
        }
        // 40 expected each: a uniform draw puts every pixel well inside this band.
        assert!(counts.iter().all(|&c| (10..=90).contains(&c)), "{counts:?}");
    }

    #[test]
    fn an_indexed_frame_adds_the_smooth_noise_to_the_drawn_points_and_drops_points() {
        let f = frame();
        let clean = plain(0.03);
        let noisy = CloudPipeline {
            augmentation: crate::pipeline::Augmentation {
                smooth_noise: Some(SmoothNoise {
                    sigma_max: 0.002,
                    factor_range: (12.0, 20.0),
                }),
                point_dropout: Some(0.25),
                ..Default::default()
            },
            ..clean
        };
        let index = index_of(&clean, &f);
        let (without, _) = pool(&clean, &index, &f, 9);
        let (with, report) = pool(&noisy, &index, &f, 9);
        assert_eq!(report.pooled, without.len());
        // A quarter dropped, give or take.
        let kept = with.len() as f32 / without.len() as f32;
        assert!((0.7..0.8).contains(&kept), "kept {kept}");
        // Each kept point is its voxel's clean pick moved by the noise: millimetres, not 0.
        // The dropout keeps the order, so each kept point is matched to the nearest
        // clean point among the next ones.
        let mut moved = 0;
        let mut j = 0;
        for p in with.positions() {
            let d = |q: &[f32; 3]| (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f32>().sqrt();
            while d(&without.positions()[j]) > 0.01 {
                j += 1;
            }
            moved += usize::from(d(&without.positions()[j]) > 0.0);
            j += 1;
        }
        assert!(moved > with.len() / 2, "{moved} of {} moved", with.len());
    }

    #[test]
    fn a_frame_is_indexed_once_per_pooling_and_not_used_for_another() {
        let f = frame();
        let cache = FrameVoxelCache::default();
        let pipeline = CloudPipeline {
            current_voxel: 0.03,
            context_voxel: 0.06,
            ..CloudPipeline::default()
        };
        let current = cache.index(&pipeline, &f, FrameRole::Current).unwrap();
        let context = cache.index(&pipeline, &f, FrameRole::Context).unwrap();
        assert!(Arc::ptr_eq(
            &current,
            &cache.index(&pipeline, &f, FrameRole::Current).unwrap()
        ));
        assert!(current.voxels() > context.voxels());
        assert_eq!(cache.len(), 2);
        let finer = CloudPipeline {
            current_voxel: 0.02,
            ..pipeline
        };
        cache.index(&finer, &f, FrameRole::Current).unwrap();
        assert_eq!(cache.len(), 3);

        // Another frame, smaller: its pixels are not the ones indexed.
        let (width, height) = (f.width / 2, f.height / 2);
        let small = Observation {
            width,
            height,
            rgb: f.rgb[..width * height * 3].to_vec(),
            depth: f.depth[..width * height].to_vec(),
            ..f.clone()
        };
        let err = current
            .pool(
                &pipeline,
                &small.image().unwrap(),
                &small.intrinsics,
                &small.base_from_camera,
                FrameRole::Current,
                &mut Rng::seed_from_u64(1),
            )
            .unwrap_err();
        assert!(matches!(err, PipelineError::IndexOfAnotherFrame { .. }), "{err}");
    }
}
