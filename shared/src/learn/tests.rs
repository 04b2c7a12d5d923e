//! The learners on a small synthetic stream of two conflicting tasks: the same kitchen, one
//! object different (the toaster oven is there or not), and actions 30 cm apart (reach the bottle,
//! reach the oven's handle), as the paper's bottle and oven tasks share one kitchen.
//! Kept whole: every learner's tests share that stream and its probes (policy positions,
//! critic errors); split, each part would repeat them.

use super::*;
use crate::camera::ImageOrientation;
use crate::model::batch::SamplingPlan;
use crate::model::test_device;
use crate::model::{Abip, AbipVariant};
use crate::synthetic::SyntheticKitchen;
use burn::prelude::*;

fn small_networks() -> Networks {
    // A tenth of the paper's widths: the behaviour under test does not depend on capacity,
    // and CI runs this on ndarray.
    Networks::small(AbipVariant::Full, 31)
}

/// Coarse voxels, a sparse end-effector lattice and 16 neighbours: about 150 points a frame.
fn settings() -> LearnerSettings {
    let mut plan = SamplingPlan::default();
    for layer in &mut plan.layers {
        layer.neighbours = 16;
    }
    LearnerSettings {
        pipeline: CloudPipeline {
            current_voxel: 0.1,
            context_voxel: 0.15,
            prism: crate::cloud::EndEffectorPrism {
                insertion_spacing: 0.04,
                ..crate::cloud::EndEffectorPrism::default()
            },
            ..CloudPipeline::default()
        },
        plan,
    }
}

/// Two demonstrations of each task; task A (reach the bottle, in the kitchen without its oven)
/// is demos 0 and 1 of the store, task B (reach the oven's handle) 2 and 3.
fn two_tasks() -> DemoStore {
    let o = ImageOrientation::RotatedClockwise;
    let mut store = DemoStore::new();
    for (seed, shift) in [(1, [0.0, 0.0]), (2, [-0.04, 0.03])] {
        store
            .add(
                SyntheticKitchen::with_bottle_shift(seed, shift)
                    .without_oven()
                    .reach_demonstration(o),
            )
            .unwrap();
    }
    for seed in [3, 4] {
        store
            .add(SyntheticKitchen::new(seed).handle_reach_demonstration(o))
            .unwrap();
    }
    store
}

fn train_for(
    learner: &mut dyn ContinualLearner,
    store: &DemoStore,
    demos: Vec<u32>,
    steps: usize,
    seed: u64,
) -> Vec<LearnEvent> {
    let mut stream = TaskStream::new(demos, seed);
    let mut rng = Rng::seed_from_u64(seed ^ 0xabc);
    let mut events = Vec::new();
    for _ in 0..steps {
        let batch = stream.next_batch(store, 4).unwrap();
        events.extend(learner.train(store, &batch, &mut rng).unwrap().events);
    }
    events
}

fn log_events(task: &str, events: &[LearnEvent]) {
    for e in events {
        match e {
            LearnEvent::Activated {
                timestep,
                module,
                scores,
            } => eprintln!(
                "{task} {timestep}: activate {module}: {}",
                scores
                    .iter()
                    .map(|s| format!("[v {:.2} u {:.2} a {:.2}]", s.score, s.uncertainty, s.activation))
                    .collect::<String>()
            ),
            other => eprintln!("{task} {other:?}"),
        }
    }
}

fn distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f32>().sqrt()
}

/// The positions `policy` outputs on every transition of `demos`, without augmentation.
fn policy_positions(policy: &Abip, store: &DemoStore, demos: &[u32]) -> Vec<[f32; 3]> {
    let device = test_device();
    let mut rng = Rng::seed_from_u64(99);
    store
        .all_frames(demos.iter().copied())
        .into_iter()
        .map(|f| {
            let t = store.transition(f).unwrap();
            act_with(
                &policy.valid(),
                &settings(),
                t.context,
                t.current,
                &mut rng,
                &device,
            )
            .unwrap()
            .action
            .position
        })
        .collect()
}

fn largest_move(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
    a.iter().zip(b).map(|(x, y)| distance(*x, *y)).fold(0.0, f32::max)
}

/// `config` as a file saved before `field` existed reads: saved, the field taken out, read.
fn read_without(config: SanerConfig, field: &str) -> SanerConfig {
    let mut saved = serde_json::to_value(config).unwrap();
    saved.as_object_mut().unwrap().remove(field);
    serde_json::from_value(saved).unwrap()
}

fn created(events: &[LearnEvent]) -> usize {
    events
        .iter()
        .filter(|e| matches!(e, LearnEvent::Created { .. }))
        .count()
}

#[test]
fn saner_creates_a_module_at_the_switch_and_freezes_the_first_skill_while_clear_forgets() {
    let device = test_device().autodiff();
    device.seed(21);
    let store = two_tasks();
    let config = SanerConfig {
        // The paper's tasks are 10,000 timesteps, activations 150 apart, and the new module's
        // activation bonus (f_act, decaying by 0.99 a timestep) fades within the first few
        // percent of a task. These tasks are 400 and 320 timesteps: activations are 16 apart
        // and f_act decays by 0.97.
        activation_every: 16,
        activation_decay: 0.97,
        policy_learning_rate: 3e-3,
        critic_learning_rate: 2e-3,
        replay_ratio: 1,
        ..SanerConfig::default()
    };
    let mut saner = Saner::new(config, settings(), small_networks(), &device);
    let a = train_for(&mut saner, &store, vec![0, 1], 100, 1);
    log_events("A", &a);
    assert_eq!(created(&a), 0, "no module is created within the first task");
    assert_eq!(saner.module_count(), 1);
    assert!(a.iter().any(|e| matches!(e, LearnEvent::AnchorUpdated { .. })));
    // Each drift check reads every new frame of its step (the paper's batch of 4, each in
    // `critic_passes` clouds), not one frame: one noisy critic output must not decide.
    let checks: Vec<usize> = a
        .iter()
        .filter_map(|e| match e {
            LearnEvent::DriftChecked { frames, .. } => Some(*frames),
            _ => None,
        })
        .collect();
    assert!(!checks.is_empty() && checks.iter().all(|&f| f == 4), "{checks:?}");

    // The second task, step by step, to catch the first module as it is frozen.
    let mut stream = TaskStream::new(vec![2, 3], 2);
    let mut rng = Rng::seed_from_u64(2 ^ 0xabc);
    let mut b = Vec::new();
    let mut at_creation = None;
    for _ in 0..80 {
        let batch = stream.next_batch(&store, 4).unwrap();
        let report = saner.train(&store, &batch, &mut rng).unwrap();
        if created(&report.events) > 0 && at_creation.is_none() {
            at_creation = Some(policy_positions(&saner.modules[0].policy.model, &store, &[0, 1]));
        }
        b.extend(report.events);
    }
    log_events("B", &b);
    assert_eq!(
        created(&b),
        1,
        "drift in the second task creates one module, once"
    );
    let (when, source) = b
        .iter()
        .find_map(|e| match e {
            LearnEvent::Created { timestep, source, .. } => Some((*timestep, *source)),
            _ => None,
        })
        .unwrap();
    assert!(
        when >= 400,
        "created at timestep {when}, before the switch at 400"
    );
    assert_eq!(source, 0);
    assert!(saner.modules[0].frozen && !saner.modules[1].frozen);
    assert_eq!(saner.modules[1].source, Some(0));
    // What callers read, without naming SANER, says the same.
    let views = saner.modules();
    assert_eq!(views.len(), 2);
    assert!(views[0].frozen && !views[1].frozen);
    assert_eq!((views[0].source, views[1].source), (None, Some(0)));
    assert_eq!(views[1].created_at, saner.modules[1].created_at);
    assert_eq!(
        views[1].replay,
        saner.modules[1].replay.items().copied().collect::<Vec<_>>()
    );
    // Frozen: the first module's outputs on task A are exactly what they were when it was
    // frozen, after 80 more steps of task B; they are its anchor's.
    let frozen_at = at_creation.unwrap();
    let now = policy_positions(&saner.modules[0].policy.model, &store, &[0, 1]);
    assert!(largest_move(&frozen_at, &now) < 1e-6, "{frozen_at:?} -> {now:?}");
    let anchor = policy_positions(&saner.modules[0].anchor.policy, &store, &[0, 1]);
    assert!(largest_move(&anchor, &now) < 1e-6);
    // Task A's episodes run the frozen first skill: SANER picks on the first observation, as
    // at evaluation, by the critics' scores. The new module's critic knows what it learned:
    // it scores its policy higher on task B's observations than on task A's. (Which module
    // runs task B at this toy size depends on how far the first module's critic, active on
    // task B only briefly, has learned that its frozen policy fails there; the simulator's
    // runs report it per episode.)
    let scores_on = |demos: &[u32], saner: &mut Saner| -> Vec<Vec<ModuleScore>> {
        demos
            .iter()
            .map(|&d| {
                let t = store.transition(FrameRef { demo: d, step: 0 }).unwrap();
                let (m, scores) = saner
                    .begin_episode(t.context, &mut Rng::seed_from_u64(5))
                    .unwrap();
                eprintln!("demo {d} picks module {m}: {scores:?}");
                scores
            })
            .collect()
    };
    let on_a = scores_on(&[0, 1], &mut saner);
    let on_b = scores_on(&[2, 3], &mut saner);
    let chosen: Vec<usize> = on_a.iter().map(|s| Saner::episode_choice(s)).collect();
    assert_eq!(chosen, [0, 0], "task A's observations run module 0");
    let new_module_on =
        |scores: &[Vec<ModuleScore>]| scores.iter().map(|s| s[1].score).sum::<f32>() / scores.len() as f32;
    assert!(
        new_module_on(&on_b) > new_module_on(&on_a) + 0.2,
        "module 1's critic rates its policy {} on task B and {} on task A",
        new_module_on(&on_b),
        new_module_on(&on_a)
    );
    // The new module learned task B: it moved away from the frozen one.
    let learner = policy_positions(&saner.modules[1].policy.model, &store, &[0, 1]);
    let saner_new = largest_move(&now, &learner);
    assert!(saner_new > 0.02, "the new module moved only {saner_new} m");

    // CLEAR on the same stream: its one network is pulled towards task B.
    let mut clear = Clear::new(
        ClearConfig {
            learning_rate: 3e-3,
            replay_ratio: 1,
            ..ClearConfig::default()
        },
        settings(),
        small_networks(),
        &device,
    );
    train_for(&mut clear, &store, vec![0, 1], 100, 1);
    let clear_before = policy_positions(&clear.trainer.model, &store, &[0, 1]);
    train_for(&mut clear, &store, vec![2, 3], 80, 2);
    let clear_after = policy_positions(&clear.trainer.model, &store, &[0, 1]);
    let clear_drift = largest_move(&clear_before, &clear_after);
    eprintln!("CLEAR's task-A outputs moved by up to {clear_drift} m; SANER's frozen module by 0");
    assert!(
        clear_drift > 0.01,
        "CLEAR's task-A output moved only {clear_drift} m"
    );
}

#[test]
fn ewc_penalty_is_zero_before_the_minimum_and_grows_with_distance_after() {
    let device = test_device().autodiff();
    device.seed(8);
    let store = two_tasks();
    let config = EwcConfig {
        min_frames: 8,
        fisher_batches: 2,
        lambda: 1e3,
        ..EwcConfig::default()
    };
    let mut ewc = Ewc::new(config, settings(), small_networks(), &device);
    let no_task = train_for(&mut ewc, &store, vec![0, 1], 2, 1);
    assert!(no_task.is_empty());
    assert!(
        ewc.penalty(&ewc.trainer.model).is_none(),
        "no finished task, no penalty"
    );
    let events = ewc.end_task(&store, &mut Rng::seed_from_u64(3)).unwrap();
    assert!(matches!(
        events[..],
        [LearnEvent::TaskConsolidated { task: 0, .. }]
    ));
    assert_eq!(ewc.task_timesteps, 0);
    // Before min_frames of the new task: no penalty, even though there is a finished task.
    let mut rng = Rng::seed_from_u64(4);
    let mut stream = TaskStream::new(vec![2, 3], 9);
    let report = ewc
        .train(&store, &stream.next_batch(&store, 4).unwrap(), &mut rng)
        .unwrap();
    assert_eq!(report.policy.unwrap().penalty, 0.0);
    assert!(ewc.penalty(&ewc.trainer.model).is_none());
    let report = ewc
        .train(&store, &stream.next_batch(&store, 4).unwrap(), &mut rng)
        .unwrap();
    assert_eq!(
        report.policy.unwrap().penalty,
        0.0,
        "8 frames seen only after this step"
    );
    // From now on it applies, and it measures the distance from θ*.
    let at_optimum = {
        let mut m = ewc.trainer.model.clone();
        m = load_optimum(m, &ewc.tasks[0]);
        ewc.penalty(&m).unwrap().into_scalar::<f32>()
    };
    assert!(at_optimum.abs() < 1e-6, "penalty at θ* is {at_optimum}");
    let now = ewc.penalty(&ewc.trainer.model).unwrap().into_scalar::<f32>();
    assert!(now > 0.0);
    let report = ewc
        .train(&store, &stream.next_batch(&store, 4).unwrap(), &mut rng)
        .unwrap();
    assert!(report.policy.unwrap().penalty > 0.0);
    // Moving further from θ* along the same direction raises it quadratically.
    let far = scaled_from_optimum(ewc.trainer.model.clone(), &ewc.tasks[0], 3.0);
    let near = scaled_from_optimum(ewc.trainer.model.clone(), &ewc.tasks[0], 1.0);
    let (far, near) = (
        ewc.penalty(&far).unwrap().into_scalar::<f32>(),
        ewc.penalty(&near).unwrap().into_scalar::<f32>(),
    );
    assert!(near > 0.0);
    assert!(
        (far / near - 9.0).abs() < 0.05,
        "3x the distance gives {far} / {near}"
    );
}

/// `model` with every parameter moved to θ* + s (θ - θ*).
fn scaled_from_optimum(model: Abip, task: &EwcTask, s: f32) -> Abip {
    struct Scale<'a> {
        task: &'a EwcTask,
        s: f32,
    }
    impl burn::module::ModuleMapper for Scale<'_> {
        fn map_float<const D: usize>(
            &mut self,
            param: burn::module::Param<Tensor<D>>,
        ) -> burn::module::Param<Tensor<D>> {
            let id = param.id;
            let Some(o) = self.task.optimum.iter().find(|p| p.id == id) else {
                return param;
            };
            let s = self.s;
            let o = o.value.clone();
            param.map(move |t| {
                let shape = t.shape();
                let theta = o.clone().reshape(shape);
                (theta.clone() + (t - theta) * s).detach().require_grad()
            })
        }
    }
    model.map(&mut Scale { task, s })
}

fn load_optimum(model: Abip, task: &EwcTask) -> Abip {
    scaled_from_optimum(model, task, 0.0)
}

#[test]
fn clear_replays_its_reservoir_and_the_stream_draws_every_transition() {
    let device = test_device().autodiff();
    device.seed(3);
    let store = two_tasks();
    let mut stream = TaskStream::new(vec![0, 1], 4);
    let mut seen = std::collections::HashSet::new();
    for _ in 0..50 {
        for f in stream.next_batch(&store, 4).unwrap() {
            assert!(f.demo <= 1 && f.step <= 1, "{f:?}");
            seen.insert(f);
        }
    }
    assert_eq!(seen.len(), 4, "two demonstrations of two transitions each");
    let mut clear = Clear::new(
        ClearConfig {
            replay_frames: 6,
            ..ClearConfig::default()
        },
        settings(),
        small_networks(),
        &device,
    );
    let mut rng = Rng::seed_from_u64(1);
    let r = clear
        .train(&store, &stream.next_batch(&store, 4).unwrap(), &mut rng)
        .unwrap();
    assert_eq!((r.timesteps, clear.replay.len()), (4, 4));
    clear
        .train(&store, &stream.next_batch(&store, 4).unwrap(), &mut rng)
        .unwrap();
    assert_eq!((clear.replay.len(), clear.replay.offered()), (6, 8));
    assert!(matches!(
        clear.train(&store, &[], &mut rng),
        Err(LearnError::NoFrames)
    ));
    let bad = [FrameRef { demo: 9, step: 0 }];
    assert!(matches!(
        clear.train(&store, &bad, &mut rng),
        Err(LearnError::Stream(StreamError::UnknownFrame { demo: 9, .. }))
    ));
}

/// Training activates the module with the highest `v + k_act (1 + f_act) |u|`, so a module
/// just created (f_act 100) gets trained; an episode runs the module whose critic expects the
/// best result, however new another one is.
#[test]
fn an_episode_runs_the_best_scored_module_not_the_newest() {
    let score = |module: usize, v: f32, u: f32, f_act: f32| ModuleScore {
        module,
        score: v,
        uncertainty: u,
        activation: v + (1.0 + f_act) * u,
        factors: UncertaintyFactors {
            activation: f_act,
            upper_bound: 0.0,
        },
    };
    let scores = [score(0, 2.1, 0.2, 0.0), score(1, 1.4, 0.4, 60.0)];
    assert_eq!(
        Saner::activation_choice(&scores),
        1,
        "training tries the new module"
    );
    assert_eq!(
        Saner::episode_choice(&scores),
        0,
        "an episode runs the module expected to do best"
    );
}

/// The one training routine draws batches of four from where a task stands until its length,
/// shows every update to its caller, and ends the task early when the caller says so; the
/// learner a configuration names is the one built.
#[test]
fn train_task_draws_to_the_task_length_and_stops_when_told() {
    let device = test_device().autodiff();
    let store = two_tasks();
    let config = LearnerConfig::Clear(ClearConfig::default());
    assert_eq!(config.method(), Method::Clear);
    let mut learner = config.build(settings(), small_networks(), &device);
    assert_eq!(learner.method(), Method::Clear);
    let mut stream = TaskStream::for_task(vec![0, 1], 5, 0);
    let mut rng = task_rng(5, 0);
    let mut seen = Vec::new();
    let drawn = train_task(learner.as_mut(), &store, &mut stream, &mut rng, 4, 14, |p| {
        seen.push((p.drawn, p.learner.timesteps()));
        Ok::<_, LearnError>(std::ops::ControlFlow::Continue(()))
    })
    .unwrap();
    assert_eq!(drawn, 16, "a resumed task goes on from 4 to past its 14");
    assert_eq!(seen, [(8, 4), (12, 8), (16, 12)]);
    let drawn = train_task(learner.as_mut(), &store, &mut stream, &mut rng, 0, 100, |p| {
        Ok::<_, LearnError>(if p.drawn >= 8 {
            std::ops::ControlFlow::Break(())
        } else {
            std::ops::ControlFlow::Continue(())
        })
    })
    .unwrap();
    assert_eq!(drawn, 8, "the caller ended the task after two updates");
    assert_eq!(learner.timesteps(), 20);
    let LearnerRef::Clear(clear) = learner.state() else {
        panic!("a CLEAR configuration built {:?}", learner.method());
    };
    let views = learner.modules();
    assert_eq!(views.len(), 1);
    assert!(!views[0].frozen && views[0].source.is_none());
    assert_eq!(views[0].replay, clear.replay.items().copied().collect::<Vec<_>>());
    assert!(!views[0].replay.is_empty());
}

#[test]
fn a_stores_transitions_pool_each_frame_from_its_own_index_built_once() {
    let store = two_tasks();
    let pipeline = settings().pipeline;
    assert!(store.demonstrations()[1].keyframes.len() >= 3);
    let mut rng = Rng::seed_from_u64(1);
    let first = store.transition(FrameRef { demo: 1, step: 0 }).unwrap();
    let [context, current] = first
        .voxel_caches
        .expect("a stored transition has its frames' indexes");
    // At the first keyframe the context is the current frame: one cache, two poolings.
    assert!(std::ptr::eq(context, current));
    pipeline
        .transition_clouds(&first, &first.current.base_from_ee, &mut rng)
        .unwrap();
    assert_eq!(context.len(), 2);
    let later = store.transition(FrameRef { demo: 1, step: 1 }).unwrap();
    let [later_context, later_current] = later.voxel_caches.unwrap();
    pipeline
        .transition_clouds(&later, &later.current.base_from_ee, &mut rng)
        .unwrap();
    assert!(std::ptr::eq(later_context, context));
    assert_eq!((context.len(), later_current.len()), (2, 1));
    // Another demonstration's frames have caches of their own; bare demonstrations none.
    let other = store.transition(FrameRef { demo: 0, step: 1 }).unwrap();
    assert!(!std::ptr::eq(other.voxel_caches.unwrap()[0], context));
    assert!(
        crate::demo::transition(store.demonstrations(), 1, 1)
            .unwrap()
            .voxel_caches
            .is_none()
    );
}

/// One check above the band does not create a module where the setting asks for two in a
/// row; a check inside the band between two above it starts the count again; a check below
/// the band moves the anchor and ends the streak. With one check (the paper's rule read
/// literally) the first check above the band creates.
#[test]
fn a_module_is_created_only_after_the_checks_in_a_row_the_setting_asks_for() {
    use super::saner::{DriftDecision, drift_decision};
    let (lower, upper) = (1.0, 1.5);
    let run = |anchor_scores: &[f32], checks: usize| -> Vec<(DriftDecision, usize)> {
        let mut streak = 0;
        anchor_scores
            .iter()
            .map(|&v_anchor| {
                let (decision, this) = drift_decision(v_anchor, lower, upper, streak, checks);
                streak = if decision == DriftDecision::Create {
                    0
                } else {
                    this
                };
                (decision, this)
            })
            .collect()
    };
    use DriftDecision::{Create, Keep, MoveAnchor};
    let checks = [1.6, 1.2, 1.7, 1.8, 1.9, 0.5, 1.6];
    assert_eq!(
        run(&checks, 2),
        vec![
            (Keep, 1),
            (Keep, 0),
            (Keep, 1),
            (Create, 2),
            (Keep, 1),
            (MoveAnchor, 0),
            (Keep, 1)
        ]
    );
    assert_eq!(
        run(&checks, 1),
        vec![
            (Create, 1),
            (Keep, 0),
            (Create, 1),
            (Create, 1),
            (Create, 1),
            (MoveAnchor, 0),
            (Create, 1)
        ]
    );
    assert_eq!(SanerConfig::default().drift_checks_to_create, 1);
    // A library saved before the setting existed made its modules on one check.
    let loaded = read_without(
        SanerConfig {
            drift_checks_to_create: 2,
            ..SanerConfig::default()
        },
        "drift_checks_to_create",
    );
    assert_eq!(loaded.drift_checks_to_create, 1);
}

/// Drift on a frozen module copies it under the paper's rule as it reads, and with
/// `FrozenDrift::Reselect` creates nothing: the creation is refused with its reason, the
/// frozen module's policy stays as it was, and the activation on the same step picks again.
/// The bounds are set so that every check finds drift (an upper bound far below any score,
/// a lower bound far below it), so the rule alone decides.
#[test]
fn drift_on_a_frozen_module_copies_it_only_under_the_rule_that_says_so() {
    let store = two_tasks();
    let run = |frozen_drift: FrozenDrift| {
        let config = SanerConfig {
            activation_every: 4,
            lower_bound_scale: 1e6,
            upper_bound_scale: -1e6,
            frozen_drift,
            ..SanerConfig::default()
        };
        let device = test_device().autodiff();
        device.seed(23);
        let mut saner = Saner::new(config, settings(), small_networks(), &device);
        // Step 1 makes and activates module 0; step 2's check copies it (it is not frozen)
        // and freezes it.
        let first = train_for(&mut saner, &store, vec![0, 1], 2, 5);
        assert_eq!(created(&first), 1, "{first:?}");
        assert!(saner.modules[0].frozen && !saner.modules[1].frozen);
        // The frozen module is the active one when the next check comes, as it is when it
        // wins an activation on a later task.
        saner.state.active = Some(0);
        let frozen_policy = policy_positions(&saner.modules[0].policy.model, &store, &[2]);
        let events = train_for(&mut saner, &store, vec![2, 3], 1, 6);
        let checked = events
            .iter()
            .any(|e| matches!(e, LearnEvent::DriftChecked { module: 0, .. }));
        assert!(checked, "the step checks the frozen module: {events:?}");
        let after = policy_positions(&saner.modules[0].policy.model, &store, &[2]);
        assert!(
            largest_move(&frozen_policy, &after) < 1e-6,
            "a frozen policy never moves"
        );
        (saner.modules.len(), events)
    };
    let (modules, events) = run(FrozenDrift::Create);
    assert_eq!(
        modules, 3,
        "the paper's rule copies the frozen module: {events:?}"
    );
    assert!(events.iter().any(|e| matches!(
        e,
        LearnEvent::Created {
            source: 0,
            module: 2,
            ..
        }
    )));

    let (modules, events) = run(FrozenDrift::Reselect);
    assert_eq!(modules, 2, "no copy of a frozen module: {events:?}");
    assert_eq!(created(&events), 0);
    assert!(events.iter().any(|e| matches!(
        e,
        LearnEvent::CreationRefused {
            module: 0,
            reason: CreationRefusal::FrozenModule,
            ..
        }
    )));
    assert!(
        events.iter().any(|e| matches!(e, LearnEvent::Activated { .. })),
        "the activation picks again on the same step: {events:?}"
    );

    // Settings and events written before the rule existed read as the paper's rule and as the
    // only refusal there was.
    let loaded = read_without(
        SanerConfig {
            frozen_drift: FrozenDrift::Reselect,
            ..SanerConfig::default()
        },
        "frozen_drift",
    );
    assert_eq!(loaded.frozen_drift, FrozenDrift::Create);
    let older: LearnEvent =
        serde_json::from_str(r#"{"event":"creation_refused","timestep":8,"module":3}"#).unwrap();
    assert_eq!(
        older,
        LearnEvent::CreationRefused {
            timestep: 8,
            module: 3,
            reason: CreationRefusal::EnsembleFull
        }
    );
    assert_eq!("reselect".parse::<FrozenDrift>(), Ok(FrozenDrift::Reselect));
    assert!(
        "copy"
            .parse::<FrozenDrift>()
            .unwrap_err()
            .contains("create, reselect")
    );
}

/// How far `module`'s critic is from the truth on `demos`' frames: the mean over the frames
/// of |predicted score − the target score of the module's own policy|, both on the same
/// clouds.
fn critic_error(module: &SanerModule, store: &DemoStore, demos: &[u32]) -> f32 {
    let device = test_device().autodiff();
    let frames = store.all_frames(demos.iter().copied());
    let transitions = store.transitions(&frames).unwrap();
    let mut rng = Rng::seed_from_u64(41);
    let prepared = crate::model::PreparedFrames::new(&transitions, &settings().pipeline, &mut rng).unwrap();
    let batch = prepared
        .batch(0..prepared.len(), &settings().plan, 43, &device)
        .unwrap()
        .inner();
    let prediction = module.policy.model.valid().forward(&batch.input);
    let target = crate::model::target_score(&prediction, &batch.target);
    let score = module
        .critic
        .model
        .valid()
        .forward(&batch.input.action, batch.input.gripper.clone())
        .score;
    (score - target).abs().mean().into_scalar()
}

/// With `InactiveCritics::Learn` a frozen module's critic, while another module trains on a
/// new task, learns what its own policy scores on that task's frames; under the paper's rule
/// (`Idle`) it does not change at all. The frozen policy moves under neither.
#[test]
fn an_inactive_critic_learns_the_new_tasks_frames_only_under_the_rule_that_says_so() {
    let store = two_tasks();
    let run = |inactive_critics: InactiveCritics| {
        let device = test_device().autodiff();
        device.seed(29);
        let config = SanerConfig {
            critic_learning_rate: 1e-3,
            activation_every: 1_000_000,
            inactive_critics,
            ..SanerConfig::default()
        };
        let mut saner = Saner::new(config, settings(), small_networks(), &device);
        train_for(&mut saner, &store, vec![0, 1], 12, 5);
        // The next step's check finds drift whatever the scores (as in the frozen-drift test
        // above): module 0 is frozen and its copy, module 1, trains task B from then on.
        saner.config.lower_bound_scale = 1e6;
        saner.config.upper_bound_scale = -1e6;
        saner.state.next_activation = saner.state.timesteps;
        let switch = train_for(&mut saner, &store, vec![2, 3], 1, 6);
        assert_eq!(created(&switch), 1, "{switch:?}");
        assert!(saner.modules[0].frozen);
        assert_eq!(saner.state.active, Some(1));
        saner.config.lower_bound_scale = SanerConfig::default().lower_bound_scale;
        saner.config.upper_bound_scale = SanerConfig::default().upper_bound_scale;
        saner.state.next_activation = u64::MAX;

        let before = critic_error(&saner.modules[0], &store, &[2, 3]);
        let policy = policy_positions(&saner.modules[0].policy.model, &store, &[2]);
        train_for(&mut saner, &store, vec![2, 3], 20, 7);
        assert_eq!(saner.state.active, Some(1), "task B trained module 1 throughout");
        let after = critic_error(&saner.modules[0], &store, &[2, 3]);
        let moved = largest_move(
            &policy,
            &policy_positions(&saner.modules[0].policy.model, &store, &[2]),
        );
        assert!(moved < 1e-6, "a frozen policy never moves ({moved})");
        (before, after)
    };
    let (before, after) = run(InactiveCritics::Idle);
    assert!(
        (after - before).abs() < 1e-6,
        "under the paper's rule an inactive critic does not train: {before} -> {after}"
    );
    let (before, after) = run(InactiveCritics::Learn);
    eprintln!("frozen critic's error on task B: {before} -> {after}");
    assert!(
        after < 0.5 * before,
        "an inactive critic learns its own policy's score on the new task: {before} -> {after}"
    );

    // Settings written before the rule existed read as the paper's.
    let loaded = read_without(
        SanerConfig {
            inactive_critics: InactiveCritics::Learn,
            ..SanerConfig::default()
        },
        "inactive_critics",
    );
    assert_eq!(loaded.inactive_critics, InactiveCritics::Idle);
    assert_eq!("learn".parse::<InactiveCritics>(), Ok(InactiveCritics::Learn));
    assert!(
        "all"
            .parse::<InactiveCritics>()
            .unwrap_err()
            .contains("idle, learn")
    );
}

/// A creation puts its source back to its anchor under the paper's rule, and under
/// `CreationReset::LastPassedCheck` to its state at its last drift check that found no drift.
/// The bounds first keep every check passing and the anchor where the module was made (a
/// lower bound far below any score, an upper bound far above it), so the anchor is the
/// untrained module and the checks' states are later ones; then an upper bound far below any
/// score makes the next check find drift.
#[test]
fn a_creation_freezes_its_source_at_its_last_passed_check_only_under_the_rule_that_says_so() {
    let store = two_tasks();
    let run = |creation_reset: CreationReset| {
        let config = SanerConfig {
            activation_every: 4,
            lower_bound_scale: 1e6,
            upper_bound_scale: 1e6,
            creation_reset,
            ..SanerConfig::default()
        };
        let device = test_device().autodiff();
        device.seed(29);
        let mut saner = Saner::new(config, settings(), small_networks(), &device);
        let mut stream = TaskStream::new(vec![0, 1], 7);
        let mut rng = Rng::seed_from_u64(8);
        // The policy's outputs as each step begins: a check at a step's start reads the state
        // the step before left.
        let mut passed = None;
        for _ in 0..4 {
            let before = saner
                .modules
                .first()
                .map(|m| policy_positions(&m.policy.model, &store, &[0, 1]));
            let batch = stream.next_batch(&store, 4).unwrap();
            let report = saner.train(&store, &batch, &mut rng).unwrap();
            for e in &report.events {
                if let LearnEvent::DriftChecked {
                    timestep,
                    drift_streak: 0,
                    ..
                } = e
                {
                    passed = Some((*timestep, before.clone().unwrap()));
                }
            }
        }
        assert!(!saner.modules[0].frozen);
        saner.config.upper_bound_scale = -1e6;
        let batch = stream.next_batch(&store, 4).unwrap();
        let report = saner.train(&store, &batch, &mut rng).unwrap();
        let frozen_state = report.events.iter().find_map(|e| match e {
            LearnEvent::Created {
                source: 0,
                frozen_state,
                ..
            } => Some(*frozen_state),
            _ => None,
        });
        assert!(saner.modules[0].frozen, "{:?}", report.events);
        let frozen = policy_positions(&saner.modules[0].policy.model, &store, &[0, 1]);
        let anchor = policy_positions(&saner.modules[0].anchor.policy, &store, &[0, 1]);
        let (passed_at, passed) = passed.unwrap();
        (frozen, anchor, passed_at, passed, frozen_state.unwrap())
    };
    let (frozen, anchor, _, passed, frozen_state) = run(CreationReset::Anchor);
    assert_eq!(
        frozen_state,
        Some(0),
        "the anchor never moved from the module's making"
    );
    assert!(
        largest_move(&frozen, &anchor) < 1e-6,
        "{frozen:?} against {anchor:?}"
    );
    assert!(
        largest_move(&passed, &anchor) > 1e-4,
        "the last passed check's state is a trained one, not the anchor's"
    );

    let (frozen, anchor, passed_at, passed, frozen_state) = run(CreationReset::LastPassedCheck);
    assert_eq!(frozen_state, Some(passed_at));
    assert!(passed_at >= 8, "the last of several passed checks: {passed_at}");
    assert!(
        largest_move(&frozen, &passed) < 1e-6,
        "{frozen:?} against {passed:?}"
    );
    assert!(largest_move(&frozen, &anchor) > 1e-4);

    let loaded = read_without(
        SanerConfig {
            creation_reset: CreationReset::LastPassedCheck,
            ..SanerConfig::default()
        },
        "creation_reset",
    );
    assert_eq!(loaded.creation_reset, CreationReset::Anchor);
    let older: LearnEvent = serde_json::from_str(
        r#"{"event":"created","timestep":8,"source":0,"module":1,"score":1.0,"anchor_score":2.0}"#,
    )
    .unwrap();
    assert!(matches!(
        older,
        LearnEvent::Created {
            frozen_state: None,
            ..
        }
    ));
    assert_eq!(
        "last-passed-check".parse::<CreationReset>(),
        Ok(CreationReset::LastPassedCheck)
    );
}
