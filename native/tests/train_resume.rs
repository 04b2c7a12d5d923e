//! `saner train` survives SIGKILL: killed at random moments, the library always loads as one of
//! the generations it saved, never goes back, and the resumed run ends with the same learner
//! as one that ran straight through.

// Helpers here are test code too; clippy.toml only exempts #[test] functions themselves.
#![allow(clippy::unwrap_used)]

use burn::module::{Module, ModuleVisitor, Param};
use burn::prelude::*;
use saner_native::store::library;
use saner_shared::learn::{ContinualLearner, LearnerRef};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("saner-resume-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[allow(deprecated)]
fn device() -> Device {
    Device::ndarray().autodiff()
}

/// Two synthetic tasks of 24 timesteps (6 updates each), small networks, coarse clouds, a
/// generation every 2 updates.
fn train(library: &Path, resume: bool) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_saner"));
    command
        .args([
            "--log",
            "warn",
            "train",
            "--synthetic",
            "--network",
            "small",
            "--profile",
            "quick",
            "--steps-per-task",
            "24",
            "--current-voxel",
            "0.1",
            "--context-voxel",
            "0.15",
            "--save-every",
            "2",
            "--device",
            "ndarray",
            "--library",
        ])
        .arg(library)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    if resume {
        command.arg("--resume");
    }
    command
}

struct Values(Vec<f32>);

impl ModuleVisitor for Values {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.extend(param.val().into_data().iter::<f32>());
    }
}

fn values<M: Module>(module: &M) -> Vec<f32> {
    let mut v = Values(Vec::new());
    module.visit(&mut v);
    v.0
}

/// Everything that must survive: per module the four networks' weights, the flags, factors,
/// step counters and replay, and SANER's schedule.
fn fingerprint(learner: &dyn ContinualLearner) -> String {
    let LearnerRef::Saner(s) = learner.state() else {
        panic!("a SANER library")
    };
    let mut out = format!("{:?}\n", s.state);
    for m in &s.modules {
        out += &format!(
            "{:?} {:?} {} {} {} {:?} {} {} {} {:?} {}\n",
            m.frozen,
            m.factors,
            m.policy.steps,
            m.critic.steps,
            m.anchor.timestep,
            m.replay,
            m.policy.learning_rate,
            m.critic.learning_rate,
            m.created_at,
            m.source,
            m.active_timesteps
        );
        for weights in [
            values(&m.policy.model),
            values(&m.critic.model),
            values(&m.anchor.policy),
            values(&m.anchor.critic),
        ] {
            out += &format!("{:?}\n", weights.iter().map(|w| w.to_bits()).collect::<Vec<_>>());
        }
    }
    out
}

#[test]
fn a_run_killed_at_random_moments_resumes_to_the_same_library() {
    let dir = scratch("kill");
    let straight = dir.join("straight");
    let status = train(&straight, false).status().unwrap();
    assert!(status.success());
    let expected = library::load_library(&straight, &device()).unwrap();
    assert_eq!(expected.learner.timesteps(), 48);

    let killed = dir.join("killed");
    // A fixed sequence of delays (a small LCG), so a failure can be replayed; the moments the
    // kills land still differ run to run, which is the point.
    let mut lcg: u64 = 0x5eed;
    let mut delay = || {
        lcg = lcg
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        Duration::from_millis(500 + (lcg >> 33) % 4000)
    };
    let mut kills = 0;
    let mut seen = 0u64;
    let started = Instant::now();
    loop {
        assert!(
            started.elapsed() < Duration::from_secs(600),
            "ten kills and a finished run take under ten minutes"
        );
        let resume = library::holds_library(&killed);
        let mut child = train(&killed, resume).spawn().unwrap();
        // After ten kills the run is left to finish.
        let wait = if kills >= 10 {
            Duration::from_secs(600)
        } else {
            delay()
        };
        let deadline = Instant::now() + wait;
        let mut finished = None;
        while Instant::now() < deadline {
            if let Some(status) = child.try_wait().unwrap() {
                finished = Some(status);
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        if let Some(status) = finished {
            let mut err = String::new();
            std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
            assert!(status.success(), "the run failed: {err}");
            if kills >= 10 {
                break;
            }
            // It finished before the kill: start over, so that there are ten kills mid-run.
            std::fs::remove_dir_all(&killed).unwrap();
            seen = 0;
            continue;
        }
        child.kill().unwrap(); // SIGKILL on Unix
        child.wait().unwrap();
        kills += 1;
        if library::holds_library(&killed) {
            let loaded = library::load_library(&killed, &device())
                .unwrap_or_else(|e| panic!("after kill {kills}: the library does not load: {e:#}"));
            let t = loaded.learner.timesteps();
            let name = loaded
                .generation
                .file_name()
                .unwrap()
                .to_string_lossy()
                .into_owned();
            assert_eq!(name, format!("gen-{t:012}"), "the generation is the one it names");
            assert!(t.is_multiple_of(8) && t <= 48, "timestep {t} is not a saved one");
            assert!(
                t >= seen,
                "kill {kills}: the library went back from {seen} to {t}"
            );
            seen = t;
        }
    }
    let resumed = library::load_library(&killed, &device()).unwrap();
    assert_eq!(resumed.learner.timesteps(), 48);
    assert_eq!(
        fingerprint(resumed.learner.as_ref()),
        fingerprint(expected.learner.as_ref()),
        "the resumed run ends with the same learner as the straight one"
    );
    assert_eq!(resumed.run, expected.run);
    let partials: Vec<_> = std::fs::read_dir(&killed)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".partial"))
        .collect();
    assert!(
        partials.is_empty(),
        "a finished run leaves no partial generation: {partials:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
