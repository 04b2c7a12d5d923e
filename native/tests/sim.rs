//! The simulated kitchen end to end: real MuJoCo physics, the Stretch URDF, ray-cast frames,
//! the expert and the rubric.
#![allow(clippy::unwrap_used)]

use saner_native::robot::urdf::Urdf;
use saner_native::robot::{Action, Robot};
use saner_native::sim::episode::{self, EpisodeEnd, ExpertPolicy, Policy, PolicyStep};
use saner_native::sim::render::CameraModel;
use saner_native::sim::scene::{COUNTER_TOP, Distractor, DistractorShape};
use saner_native::sim::task::{Setting, Task, probes, setting, settings};
use saner_native::sim::world::{SimKitchen, SimOptions};
use saner_shared::camera::{DepthRange, ImageOrientation, to_base_frame, unproject};
use saner_shared::demo::Observation;

fn urdf() -> Urdf {
    saner_native::sim::load_urdf(None).unwrap()
}

/// Frames small enough to keep the episodes quick; what is scored is the physics.
fn small_frames(seed: u64) -> SimOptions {
    SimOptions {
        camera: CameraModel::stretch_head().scaled(160),
        seed,
        ..SimOptions::default()
    }
}

fn expert_score(urdf: &Urdf, s: &Setting) -> episode::EpisodeReport {
    let mut sim = episode::simulate(urdf, s, small_frames(s.seed)).unwrap();
    let mut expert = ExpertPolicy::for_sim(&sim, s.task).unwrap();
    let n = expert.keyframe_count();
    episode::run_episode(&mut sim, s, n, &mut expert).unwrap()
}

#[test]
fn the_expert_scores_one_on_every_setting_of_every_task() {
    let urdf = urdf();
    let mut failures = Vec::new();
    for task in Task::ALL {
        // The probes too: a probe a policy fails must be one the task can be done in.
        for s in settings(task).into_iter().chain(probes(task)) {
            let report = expert_score(&urdf, &s);
            if report.score != 1.0 || report.end != EpisodeEnd::Completed {
                failures.push(format!("{task} {}: {:?}", s.name, report));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "the expert fell short:\n{}",
        failures.join("\n")
    );
}

/// Plays back a recorded demonstration's actions in order, as a learner that imitates it
/// perfectly would ask for them: the next keyframe's pose and the gripper as it was read there.
struct Replay {
    actions: Vec<Action>,
    next: usize,
}

impl Policy for Replay {
    fn act(&mut self, _: &Observation, current: &Observation) -> anyhow::Result<PolicyStep> {
        let action = self
            .actions
            .get(self.next)
            .copied()
            .unwrap_or_else(|| episode::hold_still(current, 1.0));
        self.next += 1;
        Ok(action.into())
    }
}

/// The ceiling of every learned policy: a demonstration's own actions, replayed. The gripper
/// target is the reading recorded at the next keyframe, which with rigid fingers is the angle
/// where the pads meet the object, i.e. no squeeze: the replay then never held the bottle
/// (0.2) and never opened the oven (0). The compliant fingers keep the squeeze.
#[test]
fn a_demonstrations_recorded_actions_replayed_complete_every_task() {
    let urdf = urdf();
    let mut failures = Vec::new();
    for task in Task::ALL {
        let s = setting(task, "demo-0").unwrap();
        let demo = episode::record_demonstration(&urdf, &s, small_frames(s.seed)).unwrap();
        let actions: Vec<Action> = saner_shared::demo::all_transitions(std::slice::from_ref(&demo))
            .map(|t| t.target)
            .collect();
        let closed = actions.iter().map(|a| a.gripper).fold(f32::INFINITY, f32::min);
        let n = demo.keyframes.len();
        let mut sim = episode::simulate(&urdf, &s, small_frames(s.seed)).unwrap();
        let report = episode::run_episode(&mut sim, &s, n, &mut Replay { actions, next: 0 }).unwrap();
        if report.score != 1.0 {
            failures.push(format!("{task}: {report:?} (closed at {closed})"));
        }
    }
    assert!(
        failures.is_empty(),
        "replays fell short:\n{}",
        failures.join("\n")
    );
}

/// Asks for the pose the gripper is in, forever.
struct StandStill;

impl Policy for StandStill {
    fn act(&mut self, _: &Observation, current: &Observation) -> anyhow::Result<PolicyStep> {
        Ok(episode::hold_still(current, 0.0).into())
    }
}

#[test]
fn a_policy_that_never_moves_scores_zero_and_stops_after_2n_steps() {
    let urdf = urdf();
    for task in [Task::BottleToSink, Task::OpenOven] {
        let s = setting(task, "demo-0").unwrap();
        let mut sim = episode::simulate(&urdf, &s, small_frames(1)).unwrap();
        let report = episode::run_episode(&mut sim, &s, 10, &mut StandStill).unwrap();
        assert_eq!(report.score, 0.0, "{task}");
        assert_eq!(report.end, EpisodeEnd::StepLimit);
        assert_eq!(report.steps, 21);
    }
}

/// The expert up to the lift, then the gripper opens where it is, off the sink.
struct GraspAndDrop {
    expert: ExpertPolicy,
    step: usize,
}

impl Policy for GraspAndDrop {
    fn act(&mut self, context: &Observation, current: &Observation) -> anyhow::Result<PolicyStep> {
        self.step += 1;
        let mut action = *self.expert.act(context, current)?.action();
        if self.step == 5 {
            // In place of the carry: let go above the counter.
            action = Action {
                gripper: 0.3,
                ..episode::hold_still(current, 1.0)
            };
        }
        Ok(action.into())
    }
}

#[test]
fn grasping_raising_and_dropping_the_bottle_off_target_is_the_raise_tier() {
    let urdf = urdf();
    let s = setting(Task::BottleToSink, "demo-0").unwrap();
    let mut sim = episode::simulate(&urdf, &s, small_frames(2)).unwrap();
    let expert = ExpertPolicy::for_sim(&sim, s.task).unwrap();
    let report = episode::run_episode(&mut sim, &s, 10, &mut GraspAndDrop { expert, step: 0 }).unwrap();
    assert_eq!(report.score, 0.6, "{report:?}");
}

#[test]
fn the_same_seed_gives_the_same_bytes_and_scores_and_another_seed_another_cloud() {
    let urdf = urdf();
    let s = setting(Task::BottleFromSink, "ood-2").unwrap();
    let options = |seed| SimOptions {
        camera: CameraModel {
            depth_dropout: 0.2,
            ..CameraModel::stretch_head().scaled(320)
        },
        seed,
        ..SimOptions::default()
    };
    let observe = |seed: u64| {
        let mut sim = episode::simulate(&urdf, &s, options(seed)).unwrap();
        sim.observe().unwrap()
    };
    let a = observe(5);
    let b = observe(5);
    assert!(a.rgb == b.rgb && a.depth == b.depth, "same seed, same frame");
    let c = observe(6);
    assert_ne!(a.depth, c.depth, "another seed drops other depth pixels");
    let other_trial = {
        let t = s.trial(1);
        let mut sim = episode::simulate(&urdf, &t, options(5)).unwrap();
        sim.observe().unwrap()
    };
    assert_ne!(
        a.depth, other_trial.depth,
        "another trial's seed jitters the scene"
    );

    let first = expert_score(&urdf, &s);
    let second = expert_score(&urdf, &s);
    assert_eq!(first, second, "the same episode twice");
}

#[test]
fn rendered_depth_of_a_known_box_unprojects_onto_its_surface() {
    let urdf = urdf();
    let s = setting(Task::BottleToSink, "demo-0").unwrap();
    let mut kitchen = s.kitchen();
    kitchen.bottle = None;
    // A 16 x 10 x 10 cm box in the camera's view, its top 10 cm above the counter.
    let size = [0.16, 0.10, 0.10];
    let base = [0.0, -0.58, COUNTER_TOP];
    kitchen.distractors = vec![Distractor {
        name: "test box",
        shape: DistractorShape::Box(size),
        base,
        rgba: [0.9, 0.1, 0.1, 1.0],
        mass: 5.0,
    }];
    for orientation in [ImageOrientation::Sensor, ImageOrientation::RotatedClockwise] {
        let options = SimOptions {
            orientation,
            ..SimOptions::default()
        };
        let mut sim = SimKitchen::new(&urdf, kitchen.clone(), &s.start_joints(), None, options).unwrap();
        let observation = sim.observe().unwrap();
        let image = observation.image().unwrap();
        let mut cloud = unproject(
            &image,
            &observation.intrinsics,
            DepthRange {
                min_m: 0.1,
                max_m: 3.0,
            },
        );
        to_base_frame(&mut cloud.camera_points, &observation.base_from_camera);
        let centre = kitchen.to_base(base);
        let top = COUNTER_TOP + size[2];
        let inside_top = |p: &[f32; 3]| {
            (f64::from(p[0]) - centre[0]).abs() < size[0] / 2.0 - 0.01
                && (f64::from(p[1]) - centre[1]).abs() < size[1] / 2.0 - 0.01
                && f64::from(p[2]) > top - 0.02
        };
        let on_top: Vec<f64> = cloud
            .camera_points
            .iter()
            .filter(|p| inside_top(p))
            .map(|p| f64::from(p[2]) - top)
            .collect();
        assert!(
            on_top.len() > 500,
            "{orientation:?}: the box top is in view ({} points)",
            on_top.len()
        );
        let worst = on_top.iter().fold(0.0f64, |w, e| w.max(e.abs()));
        eprintln!(
            "{orientation:?}: {} points on the box top, worst distance {worst:.6} m",
            on_top.len()
        );
        assert!(
            worst < 0.002,
            "{orientation:?}: worst distance from the box's top face {worst} m"
        );
    }
}

#[test]
fn the_tiled_renderer_draws_what_mj_multiray_draws() {
    let urdf = urdf();
    for (task, name) in [(Task::BottleToSink, "ood-3"), (Task::CloseOven, "ood-2")] {
        let s = setting(task, name).unwrap();
        let mut sim = episode::simulate(&urdf, &s, SimOptions::default()).unwrap();
        let fast = sim.render();
        let reference = sim.render_reference();
        // The culling only skips geoms a ray cannot meet, and the intersections are MuJoCo's:
        // the frames are the same to the last bit.
        assert!(
            fast == reference,
            "{task} {name}: the tiled frame differs from mj_multiRay's"
        );
    }
}
