//! The skill library on disk and the metrics command.

// Helpers here are test code too; clippy.toml only exempts #[test] functions themselves.
#![allow(clippy::unwrap_used)]

use burn::prelude::*;
use saner_native::store::{checkpoint, library};
use saner_shared::camera::ImageOrientation;
use saner_shared::learn::{
    Clear, ClearConfig, ContinualLearner, DemoStore, LearnerRef, LearnerSettings, Networks, Saner,
    SanerConfig, TaskStream,
};
use saner_shared::model::batch::SamplingPlan;
use saner_shared::model::{APointNetConfig, AbipConfig, AbipVariant, CriticConfig};
use saner_shared::pipeline::{CloudPipeline, ColourJitter, PrismPose, TargetShift};
use saner_shared::rng::Rng;
use saner_shared::synthetic::SyntheticKitchen;
use std::path::PathBuf;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("saner-learn-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[allow(deprecated)]
fn device() -> Device {
    Device::ndarray()
}

fn small() -> Networks {
    let encoder = APointNetConfig::new()
        .with_sa1(vec![8, 8, 8])
        .with_sa2(vec![8, 8, 16])
        .with_point_mlp(vec![16, 16, 16])
        .with_attention_hidden(8);
    Networks {
        policy: AbipConfig::new()
            .with_encoder(encoder.clone())
            .with_head_hidden(8),
        variant: AbipVariant::Full,
        critic: CriticConfig::new().with_encoder(encoder).with_hidden(8),
        seed: 4,
    }
}

fn settings() -> LearnerSettings {
    LearnerSettings {
        pipeline: CloudPipeline {
            current_voxel: 0.1,
            context_voxel: 0.15,
            ..CloudPipeline::default()
        },
        plan: SamplingPlan::default(),
    }
}

fn store() -> DemoStore {
    let mut store = DemoStore::new();
    for d in SyntheticKitchen::reach_demonstrations(3, 2, ImageOrientation::RotatedClockwise) {
        store.add(d).unwrap();
    }
    store
}

/// Every action the learner takes on the store's transitions, and its module choice.
fn actions(learner: &mut dyn ContinualLearner, store: &DemoStore) -> Vec<(usize, [f32; 3], [f32; 4], f32)> {
    store
        .all_frames(0..store.len() as u32)
        .into_iter()
        .map(|f| {
            let t = store.transition(f).unwrap();
            let (module, _) = learner
                .begin_episode(t.context, &mut Rng::seed_from_u64(1))
                .unwrap();
            let d = learner
                .act(t.context, t.current, &mut Rng::seed_from_u64(2))
                .unwrap();
            let a = d.decision.action;
            (module, a.position, a.quaternion, a.gripper)
        })
        .collect()
}

#[test]
fn a_saner_library_saves_and_loads_whole() {
    let device = device().autodiff();
    let store = store();
    let config = SanerConfig {
        activation_every: 4,
        replay_ratio: 1,
        ..SanerConfig::default()
    };
    let mut saner = Saner::new(config, settings(), small(), &device);
    let mut stream = TaskStream::new(vec![0, 1], 5);
    let mut rng = Rng::seed_from_u64(6);
    for _ in 0..3 {
        saner
            .train(&store, &stream.next_batch(&store, 4).unwrap(), &mut rng)
            .unwrap();
    }
    // A second, frozen module with its own factors, as after a drift.
    let mut second = saner.fresh_module();
    second.frozen = true;
    second.factors.upper_bound = 42.0;
    second.source = Some(0);
    // The state kept at a passed drift check (`CreationReset::LastPassedCheck`): the first
    // module's trained weights, so the file is not the fresh module's.
    second.last_passed = Some(saner_shared::learn::KeptState {
        policy: saner.modules[0].policy.model.clone(),
        critic: saner.modules[0].critic.model.clone(),
        timestep: 8,
    });
    saner.modules.push(second);

    let dir = scratch("saner").join("library");
    library::save(&saner, &dir).unwrap();
    assert!(
        library::save(&saner, &dir).is_err(),
        "a library is never written over"
    );
    let mut loaded = library::load(&dir, &device).unwrap();
    let LearnerRef::Saner(back) = loaded.state() else {
        panic!("loaded as another method")
    };
    assert_eq!(back.state, saner.state);
    assert_eq!(back.config, saner.config);
    assert_eq!(back.modules.len(), 2);
    for (a, b) in saner.modules.iter().zip(&back.modules) {
        assert_eq!(
            (a.frozen, a.factors, a.source, a.created_at),
            (b.frozen, b.factors, b.source, b.created_at)
        );
        assert_eq!(a.replay, b.replay);
        assert_eq!(a.policy.steps, b.policy.steps);
        let passed = |m: &saner_shared::learn::SanerModule| m.last_passed.as_ref().map(|p| p.timestep);
        assert_eq!(passed(a), passed(b));
    }
    assert_eq!(back.modules[0].last_passed.as_ref().map(|p| p.timestep), None);
    // The kept state's weights come back as they were saved.
    let weights_dir = scratch("saner-passed");
    let weights = |m: &saner_shared::learn::SanerModule, name: &str| {
        let path = weights_dir.join(name);
        let kept = m.last_passed.as_ref().unwrap();
        checkpoint::save_module(kept.policy.clone(), &path).unwrap();
        std::fs::read(&path).unwrap()
    };
    assert_eq!(
        weights(&saner.modules[1], "saved"),
        weights(&back.modules[1], "loaded")
    );
    assert_eq!(actions(&mut saner, &store), actions(loaded.as_mut(), &store));
    // It goes on training from where it was.
    let before = loaded.timesteps();
    loaded
        .train(&store, &stream.next_batch(&store, 4).unwrap(), &mut rng)
        .unwrap();
    assert_eq!(loaded.timesteps(), before + 4);

    // A manifest naming a module that is not there is refused, not a panic later, even when
    // its seal is rewritten to match.
    let generation = library::current_generation(&dir).unwrap();
    assert_eq!(
        generation,
        dir.join("gen-000000000012"),
        "one generation, named by its timesteps"
    );
    let manifest = generation.join("library.json");
    let original = std::fs::read(&manifest).unwrap();
    let mut value: serde_json::Value = serde_json::from_slice(&original).unwrap();
    value["saner"][1]["active"] = serde_json::json!(9);
    let edited = serde_json::to_vec(&value).unwrap();
    std::fs::write(&manifest, &edited).unwrap();
    let err = format!("{:#}", library::load(&dir, &device).err().unwrap());
    assert!(
        err.contains("is damaged") && err.contains("CRC-32"),
        "an unsealed edit: {err}"
    );
    std::fs::write(
        generation.join("library.json.crc32"),
        format!("{:08x}\n", crc32fast::hash(&edited)),
    )
    .unwrap();
    let err = format!("{:#}", library::load(&dir, &device).err().unwrap());
    assert!(
        err.contains("inconsistent") && err.contains("active module is 9 of 2"),
        "{err}"
    );

    // A damaged manifest is refused with the file named, and nothing else is touched.
    std::fs::write(&manifest, b"{\"format\": \"saner-skill-library\"").unwrap();
    let err = format!("{:#}", library::load(&dir, &device).err().unwrap());
    assert!(err.contains("library.json"), "{err}");
    assert!(generation.join("module-0/policy.bpk").exists());

    // A damaged weight file is caught by its seal, naming it, before it is parsed.
    std::fs::write(&manifest, &original).unwrap();
    std::fs::write(
        generation.join("library.json.crc32"),
        format!("{:08x}\n", crc32fast::hash(&original)),
    )
    .unwrap();
    let weights = generation.join("module-1/critic.bpk");
    let mut bytes = std::fs::read(&weights).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x04;
    std::fs::write(&weights, &bytes).unwrap();
    let err = format!("{:#}", library::load(&dir, &device).err().unwrap());
    assert!(err.contains("module-1/critic.bpk is damaged"), "{err}");
}

#[test]
fn a_clear_library_saves_and_loads_whole() {
    let device = device().autodiff();
    let store = store();
    // A pipeline off the default (the box cut at each frame's own pose, and the target's
    // column moved and the colours jittered in training), which the library must keep: the policy acts on the clouds
    // it learned from, and a learner resumed from it trains as it began.
    let mut each_frame = settings();
    each_frame.pipeline.prism_pose = PrismPose::EachFrame;
    let shift = TargetShift::up_to(0.06, 0.2);
    each_frame.pipeline.augmentation.target_shift = Some(shift);
    each_frame.pipeline.augmentation.colour_jitter = Some(ColourJitter::up_to(0.5));
    each_frame.pipeline.augmentation.gripper_shift = Some([0.02, 0.02, 0.01]);
    // And a running average of the weights, which acts and must come back as it was.
    let mut clear = Clear::new(
        ClearConfig {
            replay_ratio: 1,
            weight_average: Some(0.9),
            ..ClearConfig::default()
        },
        each_frame,
        small(),
        &device,
    );
    let mut stream = TaskStream::new(vec![0, 1], 5);
    let mut rng = Rng::seed_from_u64(6);
    for _ in 0..2 {
        clear
            .train(&store, &stream.next_batch(&store, 4).unwrap(), &mut rng)
            .unwrap();
    }
    let dir = scratch("clear").join("library");
    library::save(&clear, &dir).unwrap();
    let mut loaded = library::load(&dir, &device).unwrap();
    let LearnerRef::Clear(back) = loaded.state() else {
        panic!("loaded as another method")
    };
    assert_eq!((back.timesteps, &back.replay), (clear.timesteps, &clear.replay));
    assert_eq!(back.settings.pipeline.prism_pose, PrismPose::EachFrame);
    assert_eq!(
        back.settings.pipeline.augmentation,
        clear.settings.pipeline.augmentation
    );
    assert_eq!(back.settings.pipeline.augmentation.target_shift, Some(shift));
    assert_eq!(
        back.settings.pipeline.augmentation.colour_jitter,
        Some(ColourJitter::up_to(0.5))
    );
    assert_eq!(back.config.weight_average, Some(0.9));
    assert_eq!(
        back.trainer.average.as_ref().map(|a| a.updates),
        Some(clear.trainer.steps)
    );
    let acted = actions(&mut clear, &store);
    assert_eq!(acted, actions(loaded.as_mut(), &store));
    let average = clear.trainer.average.take();
    assert_ne!(
        actions(&mut clear, &store),
        acted,
        "the average acts, not the trained weights"
    );
    clear.trainer.average = average;

    // What a killed writer can leave: the first generation renamed into place but no pointer
    // yet, a partial generation and a partial pointer. Loading takes the complete generation;
    // the next save restores the pointer without writing the generation again, and sweeps
    // the leftovers away.
    let extras = library::GenerationExtras::default();
    std::fs::remove_file(dir.join(library::POINTER)).unwrap();
    std::fs::create_dir_all(dir.join(".gen-000000000099.partial/module-0")).unwrap();
    std::fs::write(dir.join(".CURRENT.12345.partial"), b"gen-0000").unwrap();
    let fallback = library::load_library(&dir, &device).unwrap();
    assert_eq!(fallback.generation, dir.join("gen-000000000008"));
    library::write_generation(&dir, &clear, &extras).unwrap();
    let names = |d: &std::path::Path| {
        let mut n: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        n.sort();
        n
    };
    assert_eq!(names(&dir), ["CURRENT", "gen-000000000008"]);
    // Two more generations: the newest and the one before are kept.
    for _ in 0..2 {
        clear
            .train(&store, &stream.next_batch(&store, 4).unwrap(), &mut rng)
            .unwrap();
        library::write_generation(&dir, &clear, &extras).unwrap();
    }
    assert_eq!(names(&dir), ["CURRENT", "gen-000000000012", "gen-000000000016"]);
    assert_eq!(
        std::fs::read_to_string(dir.join(library::POINTER)).unwrap(),
        "gen-000000000016\n"
    );
}

#[test]
fn metrics_recomputes_the_table_from_r_values() {
    let dir = scratch("metrics");
    let file = dir.join("scores.json");
    std::fs::write(
        &file,
        br#"{"format": "saner-sequential-results", "version": 1,
            "tasks": ["bottle-to-sink", "bottle-from-sink"],
            "methods": [{"name": "robot", "single": [1.0, 0.8],
                         "before": [null, 0.2], "after": [0.8, 0.6], "last": [0.4, 0.6]}]}"#,
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_saner"))
        .args(["metrics", "--from"])
        .arg(&file)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // R_final 0.4, ΔR 0.8, ZSFT ---, -F -0.4, -I -0.2.
    assert!(
        text.contains("| bottle-to-sink | 1.00 | 0.40 | 0.80 | --- | -0.40 | -0.20 |"),
        "{text}"
    );
    assert!(
        text.contains("| bottle-from-sink | 0.80 | 0.60 | 0.40 | 0.20 | 0.00 | -0.20 |"),
        "{text}"
    );
    std::fs::write(
        &file,
        b"{\"tasks\": [\"a\"], \"methods\": [{\"name\": \"x\", \"after\": [1, 2]}]}",
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_saner"))
        .args(["metrics", "--from"])
        .arg(&file)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("scores.json") && err.contains("2 values for 1 tasks"),
        "{err}"
    );
}
