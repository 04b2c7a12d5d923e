//! What the page sees of the agent: the display cloud, thumbnails, the modules, and the
//! policy that publishes every step it takes.

use super::*;
use crate::clock::unix_ns;
use crate::link::Link;
use crate::robot::Action;
use crate::robot::episode::Policy;
use anyhow::bail;
use saner_shared::demo::{DemoAction, Observation};
use saner_shared::learn::{ContinualLearner, Method, ModuleScore};
use saner_shared::pipeline::{CloudPipeline, FrameRole};
use saner_shared::rng::Rng;
use saner_shared::wire::keys::Stream;
use saner_shared::wire::messages::{
    CloudFrame, CloudMeta, CloudSource, EpisodeStatus, ModuleStatus, ModulesStatus, Target, Thumbnail,
    spread_attention,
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
    let mut positions = cloud.positions().to_vec();
    let mut colours = cloud.colors().to_vec();
    // A partial Fisher-Yates shuffle keeps a uniform subset.
    if positions.len() > max_points {
        for i in 0..max_points {
            let j = i + (rng.next_u64() % (positions.len() - i) as u64) as usize;
            positions.swap(i, j);
            colours.swap(i, j);
        }
        positions.truncate(max_points);
        colours.truncate(max_points);
    }
    Ok((positions, colours))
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
    let score_of = |i: usize| scores.iter().find(|s| s.module == i);
    let views = learner.modules();
    let acting = active.or(learner.active_module());
    let modules = match (learner.method(), views.as_slice()) {
        // One network for every task: shown as one module that is always active.
        (Method::Clear | Method::Ewc, [one]) => vec![single_policy(one.replay.len())],
        _ => views
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let sc = score_of(i);
                ModuleStatus {
                    index: i,
                    name: format!("module-{i}"),
                    score: sc.map(|s| s.score),
                    uncertainty: sc.map(|s| s.uncertainty),
                    lower: sc.map(|s| s.score - s.uncertainty),
                    upper: sc.map(|s| s.score + s.uncertainty),
                    active: acting == Some(i),
                    frozen: m.frozen,
                    buffer_frames: m.replay.len(),
                }
            })
            .collect(),
    };
    ModulesStatus {
        method: learner.method().name().to_owned(),
        timesteps: learner.timesteps(),
        modules,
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

/// The learner acting in an episode, publishing every step.
pub(super) struct PublishingPolicy<'a> {
    pub(super) learner: &'a mut dyn ContinualLearner,
    pub(super) link: &'a Link,
    pub(super) control: &'a Control,
    pub(super) rng: Rng,
    pub(super) module: Option<usize>,
    pub(super) scores: Vec<ModuleScore>,
    pub(super) episode: EpisodeStatus,
    pub(super) points: usize,
    pub(super) sequence: &'a AtomicU64,
    pub(super) demo_tasks: &'a [String],
}

impl Policy for PublishingPolicy<'_> {
    /// The learner's module for the episode, chosen on its first observation and shown.
    fn begin(&mut self, context: &Observation) -> anyhow::Result<()> {
        let (module, scores) = self.learner.begin_episode(context, &mut self.rng)?;
        self.module = Some(module);
        self.scores = scores;
        self.episode.module = module;
        self.episode.task_guess = task_guess(&*self.learner, module, self.demo_tasks);
        let status = modules_status(&*self.learner, Some(module), &self.scores);
        self.link.publish(Stream::Modules, &status)?;
        Ok(())
    }

    fn act(&mut self, context: &Observation, current: &Observation) -> anyhow::Result<Action> {
        if !self.control.hold() {
            bail!("the agent is shutting down");
        }
        if self.module.is_none() {
            bail!("the episode was not begun: no module is chosen");
        }
        let decision = self.learner.act(context, current, &mut self.rng)?;
        let d = &decision.decision;
        let (points, colours) = display_cloud(current, self.points, &mut self.rng)?;
        let radius = 0.03;
        let mrp_attention =
            (!d.mrp_attention.is_empty()).then(|| spread_attention(&points, &d.mrp_attention, radius));
        let action_attention = spread_attention(&points, &d.action_attention, radius);
        let a: DemoAction = d.action;
        let target = crate::robot::action_pose(&a).ok().map(|pose| {
            // The gripper approaches along its z axis.
            let z = pose.rotation * nalgebra::Vector3::z();
            Target {
                position: a.position,
                direction: [z.x as f32, z.y as f32, z.z as f32],
            }
        });
        let sequence = self.sequence.fetch_add(1, Ordering::Relaxed);
        let frame = CloudFrame::build(
            CloudMeta {
                mrp: Some(d.mrp),
                target,
                gripper: a.gripper,
                completion: a.completion,
                ..live_meta(sequence)
            },
            &points,
            &colours,
            mrp_attention.as_deref(),
            Some(&action_attention),
        )?;
        self.link.publish_cloud(Stream::Cloud, &frame)?;
        let finite = a
            .position
            .iter()
            .chain(&a.quaternion)
            .chain([&a.gripper, &a.completion])
            .all(|v| v.is_finite());
        // JSON has no NaN: a non-finite action is not published (the robot refuses it anyway).
        if finite {
            self.link.publish(
                Stream::Action,
                &saner_shared::wire::messages::ActionMessage {
                    sequence,
                    module: decision.module,
                    position: a.position,
                    quaternion: a.quaternion,
                    gripper: a.gripper,
                    completion: a.completion,
                },
            )?;
        }
        self.episode.step += 1;
        self.episode.completion = if a.completion.is_finite() {
            a.completion
        } else {
            0.0
        };
        self.link.publish(Stream::Episode, &self.episode)?;
        Ok(a)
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
