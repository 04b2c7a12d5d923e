//! What the page sees of the agent: the display cloud of a recording, thumbnails, the
//! modules, and the observer that publishes every step of an episode from what the policy
//! computed.

use super::*;
use crate::clock::unix_ns;
use crate::link::Link;
use crate::robot::episode::{EpisodeObserver, EpisodeStart, PolicyStep};
use crate::ros2::state::StatePublisher;
use crate::store::agent_view::{LiveCloud, advance, approach, live_cloud, uniform_subset};
use crate::store::episode_recorder::EpisodeRecorder;
use anyhow::bail;
use saner_shared::demo::{DemoAction, Observation};
use saner_shared::learn::{ContinualLearner, Method, ModuleScore};
use saner_shared::model::Decision;
use saner_shared::pipeline::{CloudPipeline, FrameRole};
use saner_shared::rng::Rng;
use saner_shared::wire::keys::Stream;
use saner_shared::wire::messages::{
    CloudFrame, CloudMeta, CloudSource, EpisodeStatus, ModuleStatus, ModulesStatus, Target, Thumbnail,
};
use std::sync::atomic::{AtomicU64, Ordering};

/// Points and their colours, for the page.
type DisplayCloud = (Vec<[f32; 3]>, Vec<[u8; 3]>);

/// The display cloud of one observation: the whole view to 3.5 m on a 1 cm grid, at most
/// `max_points` of it, in the base frame.
pub(super) fn display_cloud(
    observation: &Observation,
    max_points: usize,
    rng: &mut Rng,
) -> anyhow::Result<DisplayCloud> {
    let mut pipeline = CloudPipeline::default();
    pipeline.depth_range.max_m = 3.5;
    let (cloud, _) = pipeline.frame_cloud(
        &observation.image()?,
        &observation.intrinsics,
        &observation.base_from_camera,
        FrameRole::Current,
        rng,
    )?;
    Ok(uniform_subset(
        cloud.positions().to_vec(),
        cloud.colors().to_vec(),
        max_points,
        rng,
    ))
}

/// A `width`-pixel-wide colour thumbnail of an observation (nearest pixel).
pub(super) fn thumbnail(observation: &Observation, width: usize) -> Option<Thumbnail> {
    let (w, h) = (observation.width, observation.height);
    if w == 0 || h == 0 || w.checked_mul(h).and_then(|n| n.checked_mul(3)) != Some(observation.rgb.len()) {
        return None;
    }
    let tw = width.min(w);
    let th = (h * tw / w).max(1);
    let mut rgb = Vec::with_capacity(tw * th * 3);
    for y in 0..th {
        for x in 0..tw {
            let (sx, sy) = (x * w / tw, y * h / th);
            let i = (sy * w + sx) * 3;
            rgb.extend_from_slice(&observation.rgb[i..i + 3]);
        }
    }
    Some(Thumbnail {
        width: u16::try_from(tw).ok()?,
        height: u16::try_from(th).ok()?,
        rgb,
    })
}

pub(super) fn single_policy(buffer_frames: usize) -> ModuleStatus {
    ModuleStatus {
        index: 0,
        name: "policy".into(),
        score: None,
        uncertainty: None,
        lower: None,
        upper: None,
        active: true,
        frozen: false,
        buffer_frames,
    }
}

/// The modules as the page shows them.
pub(super) fn modules_status(
    learner: &dyn ContinualLearner,
    active: Option<usize>,
    scores: &[ModuleScore],
) -> ModulesStatus {
    let mut status = module_list(learner);
    mark_choice(
        &mut status,
        learner.method(),
        active.or(learner.active_module()),
        scores,
    );
    status
}

/// Every module of the learner, none of them chosen yet.
fn module_list(learner: &dyn ContinualLearner) -> ModulesStatus {
    let views = learner.modules();
    let modules = match (learner.method(), views.as_slice()) {
        // One network for every task: shown as one module that is always active.
        (Method::Clear | Method::Ewc, [one]) => vec![single_policy(one.replay.len())],
        _ => views
            .iter()
            .enumerate()
            .map(|(i, m)| ModuleStatus {
                index: i,
                name: format!("module-{i}"),
                score: None,
                uncertainty: None,
                lower: None,
                upper: None,
                active: false,
                frozen: m.frozen,
                buffer_frames: m.replay.len(),
            })
            .collect(),
    };
    ModulesStatus {
        method: learner.method().name().to_owned(),
        timesteps: learner.timesteps(),
        modules,
    }
}

/// Marks the `acting` module and each module's critic score; a learner with one network for
/// every task keeps it always active, with no score.
fn mark_choice(status: &mut ModulesStatus, method: Method, acting: Option<usize>, scores: &[ModuleScore]) {
    if method != Method::Saner && status.modules.len() == 1 {
        return;
    }
    for m in &mut status.modules {
        let score = scores.iter().find(|s| s.module == m.index);
        m.active = acting == Some(m.index);
        m.score = score.map(|s| s.score);
        m.uncertainty = score.map(|s| s.uncertainty);
        m.lower = score.map(|s| s.score - s.uncertainty);
        m.upper = score.map(|s| s.score + s.uncertainty);
    }
}

/// The task whose frames fill most of a SANER module's replay: the agent's guess at the
/// skill the module holds.
pub(super) fn task_guess(
    learner: &dyn ContinualLearner,
    module: usize,
    demo_tasks: &[String],
) -> Option<String> {
    if learner.method() != Method::Saner {
        // One network for every task: no module to guess from.
        return None;
    }
    let mut counts = std::collections::BTreeMap::<&str, usize>::new();
    for f in &learner.modules().get(module)?.replay {
        if let Some(t) = demo_tasks.get(f.demo as usize) {
            *counts.entry(t.as_str()).or_default() += 1;
        }
    }
    counts
        .into_iter()
        .max_by_key(|(_, n)| *n)
        .map(|(t, _)| t.to_owned())
}

/// The page's frame of one decision: its [`LiveCloud`] coloured by both streams' attention,
/// with the MRP, the target and the action.
pub(super) fn live_frame(
    decision: &Decision,
    cloud: &LiveCloud,
    sequence: u64,
) -> anyhow::Result<CloudFrame> {
    let a: DemoAction = decision.action;
    let target = approach(&a).map(|(_, z)| Target {
        position: a.position,
        direction: [z.x as f32, z.y as f32, z.z as f32],
    });
    Ok(CloudFrame::build(
        CloudMeta {
            mrp: Some(decision.mrp),
            target,
            gripper: a.gripper,
            completion: a.completion,
            ..live_meta(sequence)
        },
        &cloud.points,
        &cloud.colours,
        cloud.mrp_attention.as_deref(),
        Some(&cloud.action_attention),
    )?)
}

/// What the page (and, when asked, ROS 2 and a recording) is shown of an episode as it runs,
/// as an observer of the episode loop: the module the policy chose, then at each step the
/// policy's own clouds, attention, MRP and action, and the episode's progress. Between steps
/// it holds the robot while the supervisor pauses, and ends the episode when the agent quits.
pub(super) struct LivePublisher<'a> {
    outlet: LiveOutlet<'a>,
    rng: Rng,
    method: Method,
    /// The learner's modules as the episode began (acting changes none of them), with the
    /// episode's choice marked once it is made.
    modules: ModulesStatus,
    /// The episode's recording, when `--record` asks for one: it is given the cloud the page
    /// got, computed once.
    recorder: Option<EpisodeRecorder>,
    /// Each module's task guess, by module index.
    task_guesses: Vec<Option<String>>,
    /// The episode as the page sees it, step by step.
    pub(super) episode: EpisodeStatus,
}

/// Where a live publisher sends and what it counts with.
pub(super) struct LiveOutlet<'a> {
    pub(super) link: &'a Link,
    pub(super) control: &'a Control,
    /// The live frames' sequence numbers, shared across episodes.
    pub(super) sequence: &'a AtomicU64,
    /// At most this many points in a published cloud.
    pub(super) points: usize,
    /// The agent's state on ROS 2 too, when asked.
    pub(super) ros: Option<&'a StatePublisher>,
}

impl<'a> LivePublisher<'a> {
    /// A publisher for the next episode of `learner`, whose demonstrations are of `demo_tasks`.
    pub(super) fn new(
        outlet: LiveOutlet<'a>,
        learner: &dyn ContinualLearner,
        demo_tasks: &[String],
        episode: EpisodeStatus,
        rng: Rng,
        recorder: Option<EpisodeRecorder>,
    ) -> Self {
        let modules = module_list(learner);
        let task_guesses = (0..modules.modules.len())
            .map(|i| task_guess(learner, i, demo_tasks))
            .collect();
        Self {
            outlet,
            rng,
            method: learner.method(),
            modules,
            recorder,
            task_guesses,
            episode,
        }
    }
}

impl EpisodeObserver for LivePublisher<'_> {
    fn began(&mut self, context: &Observation, start: &EpisodeStart) -> anyhow::Result<()> {
        let module = start.module.unwrap_or(0);
        self.episode.module = module;
        self.episode.task_guess = self.task_guesses.get(module).cloned().flatten();
        mark_choice(&mut self.modules, self.method, Some(module), &start.scores);
        self.outlet.link.publish(Stream::Modules, &self.modules)?;
        self.publish_ros_status();
        if let Some(recorder) = &mut self.recorder {
            recorder.began(context, start)?;
        }
        Ok(())
    }

    fn stepped(&mut self, step: usize, current: &Observation, decided: &PolicyStep) -> anyhow::Result<()> {
        if !self.outlet.control.hold() {
            bail!("the agent is shutting down");
        }
        let sequence = self.outlet.sequence.fetch_add(1, Ordering::Relaxed);
        let (a, module, cloud) = match decided {
            PolicyStep::Learned { decision, module } => {
                let cloud = live_cloud(decision, self.outlet.points, &mut self.rng);
                let frame = live_frame(decision, &cloud, sequence)?;
                self.outlet.link.publish_cloud(Stream::Cloud, &frame)?;
                if let Some(ros) = self.outlet.ros
                    && let Err(e) = ros.publish_step(&cloud.view(decision, frame.stamp_ns))
                {
                    tracing::warn!("the agent's state on ROS 2: {e}");
                }
                (
                    decision.action,
                    module.unwrap_or(self.episode.module),
                    Some(cloud),
                )
            }
            // Nothing behind the action to draw: the page keeps its last cloud.
            PolicyStep::Planned(action) => (*action, self.episode.module, None),
        };
        let finite = a
            .position
            .iter()
            .chain(&a.quaternion)
            .chain([&a.gripper, &a.completion])
            .all(|v| v.is_finite());
        // JSON has no NaN: a non-finite action is not published (the robot refuses it anyway).
        if finite {
            self.outlet.link.publish(
                Stream::Action,
                &saner_shared::wire::messages::ActionMessage {
                    sequence,
                    module,
                    position: a.position,
                    quaternion: a.quaternion,
                    gripper: a.gripper,
                    completion: a.completion,
                },
            )?;
        }
        advance(&mut self.episode, step, &a);
        self.outlet.link.publish(Stream::Episode, &self.episode)?;
        self.publish_ros_status();
        if let Some(recorder) = &mut self.recorder {
            recorder.record_step(step, current, decided, cloud.as_ref())?;
        }
        Ok(())
    }
}

impl LivePublisher<'_> {
    /// The episode as it ended (its score and why), to the page, ROS 2 and its recording.
    pub(super) fn ended(&mut self, status: EpisodeStatus) -> anyhow::Result<()> {
        self.finish_recording(&status)?;
        self.episode = status;
        self.outlet.link.publish(Stream::Episode, &self.episode)?;
        self.publish_ros_status();
        Ok(())
    }

    /// End the episode's recording, if it has one, with the score and end of `status`.
    pub(super) fn finish_recording(&mut self, status: &EpisodeStatus) -> anyhow::Result<()> {
        if let Some(recorder) = self.recorder.take() {
            let dir = recorder.finish(status.score, status.end.as_deref().unwrap_or("ended"))?;
            tracing::info!(recording = %dir.display(), "episode recorded");
        }
        Ok(())
    }

    /// End the recording of an episode the robot cut short before it could be scored
    /// (`why`): what was recorded is kept, a recording with no frame is given up.
    pub(super) fn end_recording_early(&mut self, why: &str) -> anyhow::Result<()> {
        match self.recorder.take() {
            Some(recorder) if recorder.frames_written() == 0 => recorder.abandon(),
            Some(recorder) => {
                let dir = recorder.finish(None, why)?;
                tracing::info!(recording = %dir.display(), "episode recorded");
                Ok(())
            }
            None => Ok(()),
        }
    }

    /// A lost ROS 2 message is logged, not an end of the episode: the page is the
    /// supervisor's, ROS 2 only a view of it.
    fn publish_ros_status(&self) {
        if let Some(ros) = self.outlet.ros
            && let Err(e) = ros.publish_status(&self.modules, &self.episode)
        {
            tracing::warn!("the agent's state on ROS 2: {e}");
        }
    }
}

/// A live cloud frame's description, stamped now in `base_link`, with no MRP, target or
/// thumbnail yet.
pub(super) fn live_meta(sequence: u64) -> CloudMeta {
    CloudMeta {
        source: CloudSource::Live,
        sequence,
        stamp_ns: unix_ns(),
        sent_unix_ns: unix_ns(),
        frame_id: "base_link".into(),
        mrp: None,
        target: None,
        gripper: 0.0,
        completion: 0.0,
        thumbnail: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use saner_shared::camera::ImageOrientation;
    use saner_shared::cloud::PointKind;
    use saner_shared::model::batch::SamplingPlan;
    use saner_shared::model::{AbipConfig, AbipVariant, act};
    use saner_shared::synthetic::{Moment, SyntheticKitchen};

    /// An untrained ABIP's decision on a synthetic kitchen whose gripper has moved.
    fn decision() -> Decision {
        let device = crate::device::ndarray();
        let kitchen = SyntheticKitchen::new(4);
        let context = kitchen.render(Moment::Start, ImageOrientation::RotatedClockwise);
        let current = kitchen.render(Moment::Now, ImageOrientation::RotatedClockwise);
        let pipeline = CloudPipeline {
            current_voxel: 0.03,
            context_voxel: 0.05,
            ..CloudPipeline::default()
        };
        let policy = AbipConfig::new().init(AbipVariant::Full, &device);
        act(
            &policy,
            &pipeline,
            &SamplingPlan::default(),
            &context,
            &current,
            &mut Rng::seed_from_u64(1),
            &device,
        )
        .unwrap()
    }

    #[test]
    fn a_live_frame_is_the_policys_own_view_with_its_attention_mrp_and_action() {
        let d = decision();
        let cloud = &d.action_cloud;
        let shown: Vec<([f32; 3], [u8; 3])> = (0..cloud.len())
            .filter(|&i| cloud.kinds()[i] != PointKind::Context)
            .map(|i| (cloud.positions()[i], cloud.colors()[i]))
            .collect();
        assert!(
            shown.len() < cloud.len(),
            "the context frame's points are left out"
        );
        let frame = live_frame(&d, &live_cloud(&d, usize::MAX, &mut Rng::seed_from_u64(2)), 9).unwrap();
        assert_eq!(frame.len(), shown.len());
        for i in 0..frame.len() {
            let p = frame.position(i);
            // Quantised to 16 bits in the frame's box: well under a millimetre here.
            let same = shown
                .iter()
                .any(|(q, c)| *c == frame.colours[i] && (0..3).all(|a| (p[a] - q[a]).abs() < 1e-3));
            assert!(same, "point {i} at {p:?} is not one the policy saw");
        }
        assert_eq!(frame.mrp, Some(d.mrp));
        assert_eq!(frame.target.map(|t| t.position), Some(d.action.position));
        assert_eq!(
            (frame.gripper, frame.completion),
            (d.action.gripper, d.action.completion)
        );
        assert_eq!(frame.sequence, 9);
        for (weights, attended) in [
            (&frame.mrp_attention, &d.mrp_attention),
            (&frame.action_attention, &d.action_attention),
        ] {
            assert_eq!(weights.len(), frame.len());
            assert!(
                weights.contains(&255),
                "the largest weight shown is scaled to 255"
            );
            assert!(!attended.is_empty());
        }
        let most = d.action_attention.iter().map(|(_, w)| *w).fold(0.0, f32::max);
        assert!(frame.action_attention_max > 0.0 && frame.action_attention_max <= most);

        let capped = live_frame(&d, &live_cloud(&d, 50, &mut Rng::seed_from_u64(2)), 10).unwrap();
        assert_eq!(capped.len(), 50, "at most --points points");
    }
}
