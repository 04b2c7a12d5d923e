//! Observations, keyframe demonstrations, and the original system's demo-replay environment.
//!
//! A demonstration is a handful of keyframes (about 15 in the paper) that a person marked
//! while teleoperating the robot through a task. Training never runs the robot: the replay
//! environment draws a keyframe at random and asks for the next keyframe's end-effector pose
//! (home-robot's `StretchOfflineDemoEnv`).

use crate::camera::{CameraError, ImageOrientation, Intrinsics, RgbdImage};
use crate::geometry::{Pose, pose_to_translation_quaternion};
use crate::pipeline::{CloudPipeline, FrameRole, FrameVoxelCache, PipelineError, StreamClouds};
use crate::rng::Rng;

/// What the robot reports at one moment: the head camera's aligned RGB-D frame and its pose,
/// the joints, and the end effector.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Stored image size and layout (see [`ImageOrientation`]).
    pub width: usize,
    pub height: usize,
    pub orientation: ImageOrientation,
    /// Packed RGB, row-major.
    pub rgb: Vec<u8>,
    /// Depth along the optical axis in 0.1 mm units, 0 for no reading.
    pub depth: Vec<u16>,
    pub intrinsics: Intrinsics,
    /// `base_link <- camera_color_optical_frame`.
    pub base_from_camera: Pose,
    /// Joint positions by name, as the driver publishes them.
    pub joints: Vec<(String, f32)>,
    /// `base_link <- link_grasp_center`.
    pub base_from_ee: Pose,
    /// The gripper command value, in the action's range.
    pub gripper: f32,
}

impl Observation {
    /// The frame as an [`RgbdImage`], checking that the buffers fit the size.
    pub fn image(&self) -> Result<RgbdImage<'_>, CameraError> {
        RgbdImage::new(self.width, self.height, &self.rgb, &self.depth, self.orientation)
    }
}

/// One marked moment of a demonstration.
#[derive(Debug, Clone, PartialEq)]
pub struct Keyframe {
    /// Time since the start of the recording.
    pub stamp_ns: u64,
    pub observation: Observation,
}

/// A demonstration of one task: its keyframes in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstration {
    pub task: String,
    pub keyframes: Vec<Keyframe>,
}

/// The action a demonstration asks for: where the end effector goes next, the gripper, and
/// how much of the task will then be done.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoAction {
    pub position: [f32; 3],
    /// `(x, y, z, w)`.
    pub quaternion: [f32; 4],
    pub gripper: f32,
    /// In `[0, 1]`.
    pub completion: f32,
}

/// One training sample from the replay environment.
#[derive(Debug, Clone, Copy)]
pub struct Transition<'a> {
    /// Which demonstration, and which keyframe is current.
    pub demo: usize,
    pub step: usize,
    /// The episode's first keyframe (the paper's context `c`).
    pub context: &'a Observation,
    pub current: &'a Observation,
    pub target: DemoAction,
    /// The voxel indexes of the context and the current frame, where the transition comes
    /// from a store that keeps them beside its unchanging frames (`learn::DemoStore`):
    /// training then pools each frame from its index (`pipeline::VoxelIndex`).
    pub voxel_caches: Option<[&'a FrameVoxelCache; 2]>,
}

/// Why demonstrations cannot be replayed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DemoError {
    #[error("no demonstrations to replay")]
    NoDemonstrations,
    #[error("demonstration {index} ({task:?}) has {keyframes} keyframe(s); a transition needs at least 2")]
    TooShort {
        index: usize,
        task: String,
        keyframes: usize,
    },
}

/// The original system's offline demo environment, seeded: each sample is a uniformly random
/// demonstration and a uniformly random start `t` in `[0, N - 2]`; the context is keyframe 0,
/// the target keyframe `t + 1`'s end-effector pose and gripper, and the completion
/// `t / (N - 2)`. With only two keyframes the one transition ends the task, so its completion
/// is 1 (the original's formula divides by zero there).
#[derive(Debug, Clone)]
pub struct DemoReplay<'a> {
    demos: &'a [Demonstration],
    rng: Rng,
}

impl<'a> DemoReplay<'a> {
    pub fn new(demos: &'a [Demonstration], seed: u64) -> Result<Self, DemoError> {
        if demos.is_empty() {
            return Err(DemoError::NoDemonstrations);
        }
        if let Some((index, d)) = demos.iter().enumerate().find(|(_, d)| d.keyframes.len() < 2) {
            return Err(DemoError::TooShort {
                index,
                task: d.task.clone(),
                keyframes: d.keyframes.len(),
            });
        }
        Ok(Self {
            demos,
            rng: Rng::seed_from_u64(seed),
        })
    }

    pub fn sample(&mut self) -> Transition<'a> {
        let (demo, step) = self.sample_index();
        transition(self.demos, demo, step).unwrap_or_else(|| unreachable!("checked in new"))
    }

    /// The demonstration and start keyframe of the next sample, drawn as [`Self::sample`]
    /// draws them, for a caller that looks the transition up in a store of the same
    /// demonstrations.
    pub fn sample_index(&mut self) -> (usize, usize) {
        let demo = self.rng.below(self.demos.len() as u64) as usize;
        let last_start = self.demos[demo].keyframes.len() - 2;
        let step = self.rng.below(last_start as u64 + 1) as usize;
        (demo, step)
    }
}

/// The transition from keyframe `step` of demonstration `demo`, as the replay environment
/// poses it; `None` when there is no such demonstration or no keyframe after `step`.
pub fn transition(demos: &[Demonstration], demo: usize, step: usize) -> Option<Transition<'_>> {
    let keyframes = &demos.get(demo)?.keyframes;
    let next = &keyframes.get(step + 1)?.observation;
    let last_start = keyframes.len() - 2;
    let (position, quaternion) = pose_to_translation_quaternion(&next.base_from_ee);
    let completion = if last_start == 0 {
        1.0
    } else {
        step as f32 / last_start as f32
    };
    Some(Transition {
        demo,
        step,
        context: &keyframes[0].observation,
        current: &keyframes[step].observation,
        target: DemoAction {
            position,
            quaternion,
            gripper: next.gripper,
            completion,
        },
        voxel_caches: None,
    })
}

/// Every transition of every demonstration, in order: what an evaluation on the
/// demonstrations themselves scores.
pub fn all_transitions(demos: &[Demonstration]) -> impl Iterator<Item = Transition<'_>> {
    demos.iter().enumerate().flat_map(move |(d, demo)| {
        (0..demo.keyframes.len().saturating_sub(1)).filter_map(move |t| transition(demos, d, t))
    })
}

impl CloudPipeline {
    /// Both streams' clouds for acting on `current` in the episode that began at `context`.
    pub fn observation_clouds(
        &self,
        context: &Observation,
        current: &Observation,
        rng: &mut Rng,
    ) -> Result<StreamClouds, PipelineError> {
        self.clouds_of(context, None, current, None, &current.base_from_ee, rng)
    }

    /// The clouds of a training sample: [`Self::observation_clouds`] of `t`'s two frames with
    /// the current gripper pose taken as `base_from_ee` instead of the frame's (the gripper
    /// shift of training), each frame pooled from its voxel index where `t` has them.
    pub fn transition_clouds(
        &self,
        t: &Transition<'_>,
        base_from_ee: &Pose,
        rng: &mut Rng,
    ) -> Result<StreamClouds, PipelineError> {
        let [context_cache, current_cache] = match t.voxel_caches {
            Some([context, current]) => [Some(context), Some(current)],
            None => [None, None],
        };
        self.clouds_of(
            t.context,
            context_cache,
            t.current,
            current_cache,
            base_from_ee,
            rng,
        )
    }

    /// Both streams' clouds of two frames, each pooled from its voxel index where it has one.
    fn clouds_of(
        &self,
        context: &Observation,
        context_cache: Option<&FrameVoxelCache>,
        current: &Observation,
        current_cache: Option<&FrameVoxelCache>,
        base_from_ee: &Pose,
        rng: &mut Rng,
    ) -> Result<StreamClouds, PipelineError> {
        let (context_cloud, _) = self.stored_frame_cloud(context, context_cache, FrameRole::Context, rng)?;
        let (current_cloud, _) = self.stored_frame_cloud(current, current_cache, FrameRole::Current, rng)?;
        Ok(self.stream_clouds(
            &context_cloud,
            &context.base_from_ee,
            &current_cloud,
            base_from_ee,
            current.gripper,
        )?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{Moment, SyntheticKitchen};

    /// A demonstration whose keyframe `i` has its end effector at x = i / 10 and gripper i.
    fn demo(task: &str, keyframes: usize) -> Demonstration {
        let kitchen = SyntheticKitchen::new(1);
        let frame = kitchen.render(Moment::Start, ImageOrientation::RotatedClockwise);
        let observation = |i: usize| Observation {
            joints: vec![("joint_lift".to_owned(), 0.5 + i as f32 * 0.01)],
            base_from_ee: Pose::translation(i as f32 / 10.0, -0.4, 1.0),
            gripper: i as f32,
            ..frame.clone()
        };
        Demonstration {
            task: task.to_owned(),
            keyframes: (0..keyframes)
                .map(|i| Keyframe {
                    stamp_ns: i as u64 * 1_000_000_000,
                    observation: observation(i),
                })
                .collect(),
        }
    }

    #[test]
    fn replay_draws_every_start_with_the_next_keyframe_as_target() {
        let demos = [demo("bottle_to_sink", 5), demo("bottle_to_sink", 3)];
        let mut replay = DemoReplay::new(&demos, 7).unwrap();
        let mut seen = std::collections::HashSet::new();
        for _ in 0..400 {
            let t = replay.sample();
            let n = demos[t.demo].keyframes.len();
            assert!(t.step <= n - 2);
            assert!(std::ptr::eq(t.context, &demos[t.demo].keyframes[0].observation));
            assert!(std::ptr::eq(
                t.current,
                &demos[t.demo].keyframes[t.step].observation
            ));
            assert!((t.target.position[0] - (t.step + 1) as f32 / 10.0).abs() < 1e-6);
            assert_eq!(t.target.gripper, (t.step + 1) as f32);
            assert!((t.target.completion - t.step as f32 / (n - 2) as f32).abs() < 1e-6);
            seen.insert((t.demo, t.step));
        }
        // Every (demo, start) pair comes up: 4 starts in the first, 2 in the second.
        assert_eq!(seen.len(), 6);
        let a: Vec<(usize, usize)> = {
            let mut r = DemoReplay::new(&demos, 3).unwrap();
            (0..20).map(|_| r.sample()).map(|t| (t.demo, t.step)).collect()
        };
        let b: Vec<(usize, usize)> = {
            let mut r = DemoReplay::new(&demos, 3).unwrap();
            (0..20).map(|_| r.sample()).map(|t| (t.demo, t.step)).collect()
        };
        assert_eq!(a, b, "seeded");
    }

    #[test]
    fn two_keyframes_complete_the_task_and_short_demos_are_refused() {
        let demos = [demo("open_oven", 2)];
        let t = DemoReplay::new(&demos, 1).unwrap().sample();
        assert_eq!((t.step, t.target.completion), (0, 1.0));
        assert_eq!(DemoReplay::new(&[], 1).unwrap_err(), DemoError::NoDemonstrations);
        let short = [demo("close_oven", 1)];
        assert!(matches!(
            DemoReplay::new(&short, 1),
            Err(DemoError::TooShort {
                index: 0,
                keyframes: 1,
                ..
            })
        ));
    }

    #[test]
    fn an_observation_becomes_both_streams_clouds() {
        let demos = [demo("bottle_to_sink", 3)];
        let t = DemoReplay::new(&demos, 2).unwrap().sample();
        let streams = CloudPipeline::default()
            .observation_clouds(t.context, t.current, &mut Rng::seed_from_u64(1))
            .unwrap();
        assert!(streams.mrp.len() > 1000);
        assert_eq!(streams.action.len(), streams.mrp.len() + 120);
        let mut broken = t.current.clone();
        broken.depth.pop();
        assert!(matches!(
            CloudPipeline::default().observation_clouds(t.context, &broken, &mut Rng::seed_from_u64(1)),
            Err(PipelineError::Camera(CameraError::DepthSizeMismatch { .. }))
        ));
    }
}
