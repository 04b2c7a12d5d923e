//! The agent's episodes: on the simulator (training a fresh SANER live first, or with a
//! library), on a Stretch over ROS 2, or the page's cloud test.

use super::*;
use crate::device::select;
use crate::experiment::{Profile, ProfileName};
use crate::link::Link;
use crate::robot::episode::{LearnerPolicy, StepError, run_watched_steps};
use crate::ros2::state::StatePublisher;
use crate::sim::episode::{self};
use crate::sim::task::settings;
use crate::store::demonstrations::{self};
use crate::store::episode_recorder::EpisodeRecorder;
use crate::store::library;
use anyhow::{Context, bail};
use saner_shared::learn::{self as learn, ContinualLearner, DemoStore, LearnerConfig, TaskStream};
use saner_shared::model::AbipVariant;
use saner_shared::rng::Rng;
use saner_shared::wire::keys::Stream;
use saner_shared::wire::messages::{CloudFrame, CloudMeta, EpisodeStatus, TrainingProgress};
use std::ops::ControlFlow;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The episode's recorder, when `--record` asks for one: a new recording under it named by
/// `parts`.
fn recorder(
    args: &AgentConfig,
    parts: &[&str],
    task: Option<&str>,
    status: &EpisodeStatus,
    seed: u64,
) -> anyhow::Result<Option<EpisodeRecorder>> {
    args.record
        .as_deref()
        .map(|root| EpisodeRecorder::start(root, parts, task, status.clone(), args.points, seed))
        .transpose()
}

/// What every episode's publisher shares: the live frames' sequence and, when the
/// configuration asks for it, the agent's state on ROS 2.
struct LiveOutputs {
    sequence: AtomicU64,
    ros: Option<StatePublisher>,
}

impl LiveOutputs {
    fn start(args: &AgentConfig) -> anyhow::Result<Self> {
        let ros = args
            .ros2_state
            .as_ref()
            .map(|dds| StatePublisher::start(dds).context("publishing the agent's state on ROS 2"))
            .transpose()?;
        Ok(Self {
            sequence: AtomicU64::new(0),
            ros,
        })
    }

    fn outlet<'a>(&'a self, args: &AgentConfig, link: &'a Link, control: &'a Control) -> LiveOutlet<'a> {
        LiveOutlet {
            link,
            control,
            sequence: &self.sequence,
            points: args.points,
            ros: self.ros.as_ref(),
        }
    }
}

/// Mixed into the seed of a publisher's draws (which points of the cloud it shows), so
/// they are not the policy's own.
const PUBLISHER_SEED: u64 = 0x0b5e_7e2d;

/// The page's episode status before the first step; `n` is the keyframe count of the
/// stopping rule.
pub(super) fn starting_episode(episode: u64, setting: String, n: usize) -> EpisodeStatus {
    EpisodeStatus {
        episode,
        task_guess: None,
        setting: Some(setting),
        module: 0,
        step: 0,
        max_steps: 2 * n + 1,
        completion: 0.0,
        score: None,
        end: None,
    }
}

/// A skill library to act with: its learner, its demonstrations' tasks, and the keyframe
/// count of the episodes' stopping rule.
pub(super) fn load_skills(
    dir: &Path,
    device: &burn::prelude::Device,
    control: &Control,
) -> anyhow::Result<(Box<dyn ContinualLearner>, Vec<String>, usize)> {
    control.set_activity("loading the skill library");
    let loaded = library::load_library(dir, device).with_context(|| format!("loading {}", dir.display()))?;
    let tasks = loaded.demonstrations.iter().map(|d| d.task.clone()).collect();
    let keyframes = loaded.demonstrations.first().map_or(10, |d| d.keyframes);
    Ok((loaded.learner, tasks, keyframes))
}

pub(super) fn agent_loop(args: &AgentConfig, link: &Link, control: &Control) -> anyhow::Result<()> {
    let urdf = crate::sim::load_urdf(args.sim.urdf.as_deref())?;
    let selected = select(args.device)?;
    let device = selected.device.clone().autodiff();
    // The live agent trains while a supervisor watches the page: it keeps the coarse 6 cm /
    // 12 cm clouds the quick profile had before the main job moved to 3 cm, so an update
    // stays near 0.2 s on two cores and the page keeps up.
    let profile = Profile {
        current_voxel: 0.06,
        context_voxel: 0.12,
        ..Profile::named(ProfileName::Quick)
    };
    let (mut learner, demo_tasks, keyframes): (Box<dyn ContinualLearner>, Vec<String>, usize) =
        match &args.library {
            Some(dir) => load_skills(dir, &device, control)?,
            None => train_live(args, link, control, &urdf, &profile, &device)?,
        };
    let live = LiveOutputs::start(args)?;
    let mut episode = 0u64;
    loop {
        if control.quit.load(Ordering::Relaxed) || (args.episodes > 0 && episode >= args.episodes) {
            break;
        }
        let task = args.tasks[(episode as usize) % args.tasks.len()];
        let in_distribution: Vec<_> = settings(task).into_iter().filter(|s| s.in_distribution).collect();
        let setting = in_distribution[(episode as usize / args.tasks.len()) % in_distribution.len()]
            .trial(episode as usize);
        control.set_activity(&format!("episode {episode}: {task} in {}", setting.name));
        let mut world = episode::simulate(&urdf, &setting, args.sim.options(setting.seed)?)?;
        let n = keyframes.max(2);
        let starting = starting_episode(episode, format!("{task} {}", setting.name), n);
        let recorder = recorder(
            args,
            &[task.name(), setting.name],
            Some(task.name()),
            &starting,
            setting.seed,
        )?;
        let mut publisher = LivePublisher::new(
            live.outlet(args, link, control),
            &*learner,
            &demo_tasks,
            starting,
            Rng::seed_from_u64(args.seed ^ setting.seed ^ PUBLISHER_SEED),
            recorder,
        );
        let mut policy = LearnerPolicy::new(&mut *learner, Rng::seed_from_u64(args.seed ^ setting.seed));
        let report =
            episode::run_watched_episode(&mut world, &setting, keyframes, &mut policy, &mut publisher);
        let mut status = publisher.episode.clone();
        match report {
            Ok(r) => {
                status.score = Some(r.score);
                status.end = Some(
                    serde_json::to_value(r.end)?
                        .as_str()
                        .unwrap_or("ended")
                        .to_owned(),
                );
                tracing::info!(episode, %task, setting = setting.name, score = r.score, end = ?r.end, "episode");
            }
            Err(e) if control.quit.load(Ordering::Relaxed) => {
                tracing::info!("episode {episode} ended by Ctrl-C: {e}");
                status.end = Some("stopped".into());
            }
            Err(e) => {
                status.end = Some(format!("error: {e}"));
                publisher.finish_recording(&status)?;
                return Err(anyhow::Error::new(e).context(format!("episode {episode}")));
            }
        }
        publisher.ended(status)?;
        episode += 1;
    }
    control.set_activity("finished");
    Ok(())
}

/// Episodes on a Stretch over ROS 2, with a skill library: each begins where the robot
/// stands (a person sets the scene; `saner sim serve` is reset to its setting) and ends by
/// the same rule as in the simulator.
pub(super) fn ros2_loop(
    args: &AgentConfig,
    dds: &crate::ros2::DdsConfig,
    bridge: &crate::ros2::bridge::BridgeOptions,
    link: &Link,
    control: &Control,
) -> anyhow::Result<()> {
    let Some(dir) = &args.library else {
        bail!(
            "on a real robot the agent acts with a trained skill library: pass --library DIR (saner train writes one)"
        );
    };
    let urdf = crate::sim::load_urdf(args.sim.urdf.as_deref())?;
    let selected = select(args.device)?;
    let device = selected.device.clone().autodiff();
    let (mut learner, demo_tasks, keyframes) = load_skills(dir, &device, control)?;
    // Before connecting, which can wait the whole connect timeout for a robot.
    args.sim.safety.check()?;
    control.set_activity("connecting to the robot over ROS 2");
    let mut robot =
        crate::ros2::bridge::Ros2Robot::connect(dds, &urdf, bridge.clone(), control.stopped.clone())?
            .with_ik(args.ik)
            .with_safety(&args.sim.safety)?;
    let live = LiveOutputs::start(args)?;
    let mut episode = 0u64;
    while !(control.quit.load(Ordering::Relaxed) || (args.episodes > 0 && episode >= args.episodes)) {
        if episode > 0 && robot.sim_reset() {
            tracing::info!("the simulator was reset for episode {episode}");
        }
        control.set_activity(&format!("episode {episode} on the robot"));
        let n = keyframes.max(2);
        let starting = starting_episode(episode, "live".into(), n);
        let recorder = recorder(args, &["live"], None, &starting, args.seed ^ episode)?;
        let mut publisher = LivePublisher::new(
            live.outlet(args, link, control),
            &*learner,
            &demo_tasks,
            starting,
            Rng::seed_from_u64(args.seed ^ episode ^ PUBLISHER_SEED),
            recorder,
        );
        let mut policy = LearnerPolicy::new(&mut *learner, Rng::seed_from_u64(args.seed ^ episode));
        let outcome = run_watched_steps(&mut robot, keyframes, &mut policy, &mut publisher);
        let mut status = publisher.episode.clone();
        if let Err(StepError::Robot(
            e @ (crate::robot::RobotError::Stale(_) | crate::robot::RobotError::Observation(_)),
        )) = &outcome
        {
            // No camera, no episode: wait for the robot instead of using the episodes up.
            tracing::warn!("episode {episode} waits for the robot: {e}");
            publisher.end_recording_early(&format!("waiting for the robot: {e}"))?;
            control.set_activity(&format!("waiting for the robot: {e}"));
            for _ in 0..10 {
                if control.quit.load(Ordering::Relaxed) {
                    break;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            continue;
        }
        match outcome {
            Ok((steps, end)) => {
                status.score = robot.sim_score();
                status.end = Some(serde_json::to_value(end)?.as_str().unwrap_or("ended").to_owned());
                tracing::info!(episode, steps, end = ?end, score = ?status.score, "episode");
            }
            Err(e) if control.quit.load(Ordering::Relaxed) => {
                tracing::info!("episode {episode} ended by Ctrl-C: {e}");
                status.end = Some("stopped".into());
            }
            Err(StepError::Robot(crate::robot::RobotError::Stopped(reason))) => {
                tracing::info!("episode {episode} stopped: {reason}");
                status.end = Some("stopped".into());
            }
            // A failed motion ends the episode, not the agent.
            Err(e) => {
                tracing::warn!("episode {episode}: {e}");
                status.end = Some(format!("error: {e}"));
            }
        }
        publisher.ended(status)?;
        episode += 1;
    }
    control.set_activity("finished");
    Ok(())
}

/// Record the expert's demonstrations of each task (writing them as recordings for the page
/// when the demos folder lacks them) and train a fresh SANER on them in order, publishing
/// every update.
pub(super) fn train_live(
    args: &AgentConfig,
    link: &Link,
    control: &Control,
    urdf: &crate::robot::urdf::Urdf,
    profile: &Profile,
    device: &burn::prelude::Device,
) -> anyhow::Result<(Box<dyn ContinualLearner>, Vec<String>, usize)> {
    let mut store = DemoStore::new();
    let mut demo_tasks = Vec::new();
    let mut per_task = Vec::new();
    let mut keyframes = 2;
    for &task in &args.tasks {
        let mut ids = Vec::new();
        for s in settings(task).into_iter().filter(|s| s.in_distribution) {
            control.set_activity(&format!("recording the expert: {task} in {}", s.name));
            let demo = episode::record_demonstration(urdf, &s, args.sim.options(s.seed)?)
                .with_context(|| format!("recording {task} in {}", s.name))?;
            let dir = args.demos.join(format!("{task}-{}", s.name));
            if !dir.exists() {
                std::fs::create_dir_all(&args.demos)
                    .with_context(|| format!("creating {}", args.demos.display()))?;
                demonstrations::write_recorded(
                    &dir,
                    &demo,
                    saner_shared::labels::Verdict::Accepted,
                    "recorded by the scripted expert",
                )?;
            }
            keyframes = keyframes.max(demo.keyframes.len());
            ids.push(store.add(demo)?);
            demo_tasks.push(task.to_string());
        }
        per_task.push(ids);
    }
    link.publish(Stream::Recordings, &recording_list(&args.demos)?)?;
    let networks = args.network.networks(AbipVariant::Full, args.seed);
    let mut learner =
        LearnerConfig::Saner(profile.saner_config()).build(profile.learner_settings(), networks, device);
    let mut rng = Rng::seed_from_u64(args.seed);
    let started = Instant::now();
    for (index, (ids, &task)) in per_task.iter().zip(&args.tasks).enumerate() {
        let mut stream = TaskStream::for_task(ids.clone(), args.seed, index);
        if !control.hold() {
            bail!("stopped while training");
        }
        control.set_activity(&format!("training {task}: 0/{} timesteps", args.train_steps));
        learn::train_task(
            learner.as_mut(),
            &store,
            &mut stream,
            &mut rng,
            0,
            args.train_steps,
            |p| {
                let report = p.report;
                link.publish(
                    Stream::Training,
                    &TrainingProgress {
                        timesteps: report.timesteps,
                        task_index: index,
                        tasks: args.tasks.len(),
                        task: Some(task.to_string()),
                        module: report.module,
                        // A diverged loss is shown as missing rather than breaking the message.
                        policy_loss: report.policy.map(|p| p.total).filter(|l| l.is_finite()),
                        critic_loss: report.critic.map(|c| c.total).filter(|l| l.is_finite()),
                    },
                )?;
                link.publish(
                    Stream::Modules,
                    &modules_status(p.learner, Some(report.module), &[]),
                )?;
                if !control.hold() {
                    bail!("stopped while training");
                }
                control.set_activity(&format!(
                    "training {task}: {}/{} timesteps",
                    p.drawn, args.train_steps
                ));
                anyhow::Ok(ControlFlow::Continue(()))
            },
        )?;
    }
    tracing::info!(
        seconds = started.elapsed().as_secs_f64(),
        modules = learner.module_count(),
        "live training done"
    );
    Ok((learner, demo_tasks, keyframes))
}

/// `--cloud-test`: synthetic clouds at 30 Hz until Ctrl-C.
pub(super) fn cloud_test(points: usize, link: &Link, control: &Control) -> anyhow::Result<()> {
    control.set_activity(&format!("cloud test: {points} points at 30 Hz"));
    let period = Duration::from_secs_f64(1.0 / 30.0);
    let mut next = Instant::now();
    let mut sequence = 0u64;
    while !control.quit.load(Ordering::Relaxed) {
        let angle = sequence as f32 * 0.02;
        let (sa, ca) = angle.sin_cos();
        let mut positions = Vec::with_capacity(points);
        let mut colours = Vec::with_capacity(points);
        let mut weights = Vec::with_capacity(points);
        for i in 0..points {
            let t = i as f32 * 0.618_034;
            let (x, y, z) = ((t % 1.0) - 0.5, (t * 7.0 % 1.0) - 0.5, t * 13.0 % 1.0);
            positions.push([1.0 + x * ca - y * sa, x * sa + y * ca, z]);
            colours.push([
                (x * 255.0 + 128.0) as u8,
                (y * 255.0 + 128.0) as u8,
                (z * 255.0) as u8,
            ]);
            weights.push(z);
        }
        let frame = CloudFrame::build(
            CloudMeta {
                mrp: Some([1.0, 0.0, 0.5]),
                ..live_meta(sequence)
            },
            &positions,
            &colours,
            Some(&weights),
            Some(&weights),
        )?;
        link.publish_cloud(Stream::Cloud, &frame)?;
        sequence += 1;
        next += period;
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        } else {
            next = Instant::now();
        }
    }
    Ok(())
}
