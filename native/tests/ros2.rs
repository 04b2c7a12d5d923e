//! The agent against `saner sim serve` over DDS on loopback, exactly as against a real
//! Stretch: a whole expert episode scored by the simulator's rubric, a stale camera that
//! stops the robot, a stop that cancels the motion in progress, and `saner robot --check`.
//!
//! Each test runs its own simulator process on its own DDS domain, so they run in parallel
//! without hearing each other. Stops and faults come when a second agent on the domain sees
//! the lift moving, not at a guessed moment.

use saner_native::robot::kinematics::StretchJoints;
use saner_native::robot::{Act, JointDriver, Robot, RobotError};
use saner_native::ros2::DdsConfig;
use saner_native::ros2::bridge::{BridgeOptions, Ros2Robot};
use saner_native::sim::episode::{self, EpisodeEnd, ExpertPolicy};
use saner_native::sim::render::CameraModel;
use saner_native::sim::task::{Task, setting};
use saner_native::sim::world::SimOptions;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Camera width of the simulators here: small, so that rendering at 15 Hz costs little.
const WIDTH: &str = "160";

struct Simulator(Child);

impl Drop for Simulator {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn serve(domain: u16, extra: &[&str]) -> Simulator {
    let domain = domain.to_string();
    let mut args = vec![
        "sim",
        "serve",
        "--task",
        "bottle-to-sink",
        "--setting",
        "demo-0",
        "--width",
        WIDTH,
        "--domain-id",
        &domain,
    ];
    args.extend_from_slice(extra);
    let child = Command::new(env!("CARGO_BIN_EXE_saner"))
        .args(&args)
        .env("RUST_LOG", "warn,rustdds=error")
        .stdout(Stdio::null())
        .spawn()
        .expect("saner sim serve starts");
    Simulator(child)
}

fn dds(domain: u16) -> DdsConfig {
    DdsConfig {
        domain_id: domain,
        ..DdsConfig::default()
    }
}

/// The agent, with a staleness limit that a loaded two-core machine does not trip by
/// accident (five simulators run beside it).
fn connect(domain: u16, stop: Arc<AtomicBool>) -> Ros2Robot {
    let urdf = saner_native::sim::load_urdf(None).expect("the URDF");
    let options = BridgeOptions {
        stale_after_ms: 1500,
        ..BridgeOptions::default()
    };
    Ros2Robot::connect(&dds(domain), &urdf, options, stop).expect("the agent finds the simulated robot")
}

/// A second agent on the domain that waits until the lift has moved `by` metres from where it
/// was at the start, then runs `then`: a stop or a fault in the middle of a motion, not at a
/// guessed moment.
fn when_lift_moves(
    domain: u16,
    by: f64,
    then: impl FnOnce(&Ros2Robot) + Send + 'static,
) -> std::thread::JoinHandle<()> {
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let handle = std::thread::spawn(move || {
        let watcher = connect(domain, Arc::new(AtomicBool::new(false)));
        let start = watcher.joints().arm.lift;
        ready_tx.send(()).expect("the test waits");
        let deadline = Instant::now() + Duration::from_secs(60);
        while (watcher.joints().arm.lift - start).abs() < by {
            assert!(Instant::now() < deadline, "the lift never moved {by} m");
            std::thread::sleep(Duration::from_millis(5));
        }
        then(&watcher);
    });
    ready_rx.recv().expect("the watcher connects");
    handle
}

/// The joints once the lift, sent 0.25 m down from `start`, has been halted on the way: it
/// went part of the way, and a second later it has not moved on.
fn halted_part_way(robot: &Ros2Robot, start: &StretchJoints) -> StretchJoints {
    // Settled: the lift moved under half a millimetre in 0.2 s (or ten seconds passed, and
    // the assertion below says it did not stop).
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut before = robot.joints();
    loop {
        std::thread::sleep(Duration::from_millis(200));
        let now = robot.joints();
        if (now.arm.lift - before.arm.lift).abs() < 5e-4 || Instant::now() > deadline {
            break;
        }
        before = now;
    }
    let halted = robot.joints();
    std::thread::sleep(Duration::from_millis(1000));
    let later = robot.joints();
    let travelled = start.arm.lift - halted.arm.lift;
    assert!(
        travelled > 0.005 && travelled < 0.24,
        "the lift went {travelled} m of 0.25"
    );
    assert!(
        (later.arm.lift - halted.arm.lift).abs() < 2e-3,
        "the lift kept moving after the halt: {} then {}",
        halted.arm.lift,
        later.arm.lift
    );
    later
}

#[test]
fn the_agent_runs_a_whole_expert_episode_over_dds_and_the_rubric_scores_it_one() {
    let domain = 61;
    let _sim = serve(domain, &["--speed", "3"]);
    let mut robot = connect(domain, Arc::new(AtomicBool::new(false)));

    // The expert plans from the setting's ground truth, as in `saner sim eval`: the same
    // kitchen built here, in process, settles exactly as the served one did.
    let urdf = saner_native::sim::load_urdf(None).expect("the URDF");
    let s = setting(Task::BottleToSink, "demo-0").expect("the setting");
    let options = SimOptions {
        camera: CameraModel::stretch_head().scaled(160),
        ..SimOptions::default()
    };
    let local = episode::simulate(&urdf, &s, options).expect("the kitchen");
    let mut expert = ExpertPolicy::for_sim(&local, Task::BottleToSink).expect("a plan");
    let keyframes = expert.keyframe_count();

    let started = Instant::now();
    let (steps, end) = episode::run_steps(&mut robot, keyframes, &mut expert).expect("the episode runs");
    assert_eq!(end, EpisodeEnd::Completed, "after {steps} steps");
    // The first keyframe is where the episode starts; each later one is a step.
    assert!(steps + 1 >= keyframes, "{steps} steps for {keyframes} keyframes");
    // What falls or rolls comes to rest (a second of simulated time, as `run_episode`
    // gives it), then the rubric.
    let (_, ended_at) = robot.sim_report().expect("the simulator reports its clock");
    let deadline = Instant::now() + Duration::from_secs(30);
    while robot.sim_report().is_none_or(|(_, t)| t < ended_at + 1.0) {
        assert!(Instant::now() < deadline, "the simulated clock stopped");
        std::thread::sleep(Duration::from_millis(50));
    }
    let score = robot.sim_score().expect("the simulator reports its rubric");
    assert_eq!(
        score,
        1.0,
        "the bottle is in the sink ({steps} steps, {:?})",
        started.elapsed()
    );
    let stats = robot.stats().all();
    for topic in [
        "/camera/color/image_raw",
        "/camera/aligned_depth_to_color/image_raw",
        "/stretch/joint_states",
    ] {
        let counts = stats.get(topic).cloned().unwrap_or_default();
        assert!(counts.received > 10, "{topic}: {counts:?}");
        assert_eq!(counts.dropped, 0, "{topic}: {counts:?}");
    }
    // A fresh start of the setting: the bottle is back on the counter, unscored.
    assert!(robot.sim_reset());
    assert_eq!(robot.sim_score(), Some(0.0));
}

#[test]
fn a_camera_that_stops_in_the_middle_of_a_motion_stops_the_robot() {
    let domain = 62;
    // Half real time, so that the motion is still under way when the camera stops.
    let _sim = serve(domain, &["--speed", "0.5"]);
    let mut robot = connect(domain, Arc::new(AtomicBool::new(false)));
    assert!(!robot.observe().expect("a fresh observation").rgb.is_empty());
    let start = robot.joints();
    let mut goal = start;
    goal.arm.lift -= 0.25;
    let fault = when_lift_moves(domain, 0.01, |watcher| {
        assert!(watcher.sim_camera(false), "the simulator turns its camera off");
    });
    match robot.move_joints(&goal) {
        Err(RobotError::Stale(reason)) => assert!(reason.contains("image"), "{reason}"),
        other => panic!("a camera gone stale must stop the motion, got {other:?}"),
    }
    fault.join().expect("the fault thread");
    // The simulator halted the lift part of the way, and it stays there.
    let later = halted_part_way(&robot, &start);

    // While the camera is off the robot is not commanded at all.
    match robot.observe() {
        Err(RobotError::Stale(_)) => {}
        other => panic!("no observation without a camera, got {other:?}"),
    }
    let mut small = later;
    small.arm.lift += 0.05;
    match robot.move_joints(&small) {
        Err(RobotError::Stale(reason)) => assert!(reason.contains("image"), "{reason}"),
        other => panic!("a stale camera must stop the robot, got {other:?}"),
    }
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        (robot.joints().arm.lift - later.arm.lift).abs() < 2e-3,
        "the lift moved"
    );

    // The camera back: the robot obeys again.
    assert!(robot.sim_camera(true));
    let deadline = Instant::now() + Duration::from_secs(20);
    while robot.observe().is_err() {
        assert!(Instant::now() < deadline, "the camera did not come back");
        std::thread::sleep(Duration::from_millis(100));
    }
    let motion = robot.move_joints(&small).expect("a motion with the camera back");
    assert!(motion.reached, "{motion:?}");
}

#[test]
fn a_stop_cancels_the_motion_in_progress() {
    let domain = 63;
    let _sim = serve(domain, &["--speed", "0.5"]);
    let stop = Arc::new(AtomicBool::new(false));
    let mut robot = connect(domain, stop.clone());
    let start = robot.joints();
    let mut goal = start;
    goal.arm.lift -= 0.25;
    let raiser = {
        let stop = stop.clone();
        when_lift_moves(domain, 0.01, move |_| stop.store(true, Ordering::Relaxed))
    };
    let outcome = robot.move_joints(&goal);
    raiser.join().expect("the stop thread");
    match outcome {
        Err(RobotError::Stopped(_)) => {}
        other => panic!("the stop must cancel the motion, got {other:?}"),
    }
    // The simulator halted the arm where it was: part of the way, and no longer moving.
    let later = halted_part_way(&robot, &start);
    // While the stop is raised nothing is commanded; once lowered the robot obeys again.
    let mut small = later;
    small.arm.lift += 0.02;
    assert!(matches!(robot.move_joints(&small), Err(RobotError::Stopped(_))));
    stop.store(false, Ordering::Relaxed);
    let motion = robot.move_joints(&small).expect("a motion after the stop");
    assert!(motion.reached, "{motion:?}");
}

#[test]
fn the_check_lists_the_simulated_robots_topics_and_a_missing_robot() {
    let domain = 64;
    let bin = env!("CARGO_BIN_EXE_saner");
    // Nobody on the domain: every required topic is missing, and the exit status says so.
    let empty = Command::new(bin)
        .args(["robot", "--check", "--seconds", "1", "--domain-id", "65"])
        .output()
        .expect("saner robot --check runs");
    let text = String::from_utf8_lossy(&empty.stdout);
    assert_eq!(empty.status.code(), Some(1), "{text}");
    assert!(text.contains("MISSING"), "{text}");

    let _sim = serve(domain, &[]);
    // The simulator takes a moment to start; the check is run until it sees it.
    let deadline = Instant::now() + Duration::from_secs(40);
    loop {
        let out = Command::new(bin)
            .args([
                "robot",
                "--check",
                "--seconds",
                "3",
                "--domain-id",
                &domain.to_string(),
            ])
            .output()
            .expect("saner robot --check runs");
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        if out.status.success() {
            for line in [
                "/camera/color/image_raw",
                "/stretch/joint_states",
                "/stretch_controller/follow_joint_trajectory",
            ] {
                let row = text.lines().find(|l| l.contains(line)).unwrap_or_default();
                assert!(row.contains("ok") || row.contains("slow"), "{line}: {text}");
            }
            assert!(text.contains("/tf_static") && text.contains("optional"), "{text}");
            assert!(text.contains("The agent can run"), "{text}");
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the check never saw the simulator:\n{text}"
        );
    }
}

#[test]
fn saner_robot_runs_an_episode_with_a_skill_library_against_the_simulator() {
    let domain = 66;
    let bin = env!("CARGO_BIN_EXE_saner");
    let work = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("ros2-robot-cli");
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(&work).expect("a folder");
    let library = work.join("library");
    // A tiny library: two synthetic tasks, small networks. What it does on the robot is
    // meaningless; that it acts there through the command line is the point.
    let trained = Command::new(bin)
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
            "8",
            "--current-voxel",
            "0.1",
            "--context-voxel",
            "0.15",
            "--device",
            "ndarray",
            "--library",
        ])
        .arg(&library)
        .output()
        .expect("saner train runs");
    assert!(
        trained.status.success(),
        "{}",
        String::from_utf8_lossy(&trained.stderr)
    );

    let _sim = serve(domain, &["--speed", "4"]);
    let port = saner_native::link::free_loopback_port().expect("a port");
    let out = Command::new(bin)
        .args([
            "--log",
            "info,rustdds=error",
            "robot",
            "--ros2",
            "--episodes",
            "1",
            "--device",
            "ndarray",
        ])
        .args([
            "--domain-id",
            &domain.to_string(),
            "--http",
            &format!("127.0.0.1:{port}"),
        ])
        .arg("--library")
        .arg(&library)
        .arg("--demos")
        .arg(work.join("demos"))
        .output()
        .expect("saner robot runs");
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    // The episode ran on the robot and ended by the episode rule, scored by the simulator.
    let line = log
        .lines()
        .find(|l| l.contains(" episode ") && l.contains("end="))
        .unwrap_or_default();
    assert!(line.contains("steps="), "{log}");
    assert!(line.contains("score=Some("), "{log}");
}
