//! `saner sim serve`: the MuJoCo kitchen as a ROS 2 robot, in real time.
//!
//! It publishes what the stretch_ros2 driver and the RealSense node publish (the colour and
//! aligned depth images with their camera info, `/stretch/joint_states`, `/tf`), and serves
//! what the driver serves: the FollowJointTrajectory action in position mode, the mode
//! switches and `/stop_the_robot`. Services of its own, under `/saner/sim`: `episode` (the
//! task's rubric score so far, as JSON in the Trigger's message) and `reset` (the same
//! setting afresh) let an agent score an episode the way `saner sim eval` does;
//! `camera_off` and `camera_on` inject a fault, a camera that stops publishing while the
//! joints go on, as a RealSense that drops off USB does.
//!
//! The physics runs on this thread against the wall clock (`--speed` times real time); the
//! action and the services run on an async runtime and hand their work to it over a channel.

mod goals;
mod services;

pub use goals::goal_targets;
use goals::*;
use services::*;

use crate::robot::kinematics::StretchJoints;
use crate::robot::{JointDriver, Robot};
use crate::robot::{Motion, RobotError};
use crate::ros2::topics::{self, TopicSpec};
use crate::ros2::{DdsConfig, Ros, stamp_now, topic_publisher};
use crate::sim::SimConfig;
use crate::sim::episode;
use crate::sim::task::{Setting, Task, setting};
use crate::sim::world::{SimKitchen, to_pose};
use crate::store::recording::convert::{frame_messages, transform};
use crate::store::recording::topics::{CAMERA_FRAME, END_EFFECTOR_FRAME};
use anyhow::{Context as _, bail};
use ros2_client::action::GoalEndStatus;
use ros2_client::{Node, Publisher};
use saner_shared::camera::ImageOrientation;
use saner_shared::ros::control_msgs::FollowJointTrajectoryResult;
use saner_shared::ros::sensor_msgs::{CameraInfo, Image, JointState};
use saner_shared::ros::std_msgs::Header;
use saner_shared::ros::tf2_msgs::TFMessage;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

#[derive(Debug, Clone)]
pub struct SimServerConfig {
    /// The task whose kitchen is simulated (and scored).
    pub task: Task,

    /// The task's setting (`saner sim list`).
    pub setting: String,

    /// Camera frames per second (colour, aligned depth, camera info). A 640 x 480 frame
    /// takes about 90 ms to ray cast on one core, so below about 320 pixels wide (--width)
    /// the rate holds on a small machine; a frame that is late is sent late, never skipped
    /// silently (the log says the rate reached).
    pub camera_hz: f64,

    /// Joint states and TF per second.
    pub joint_hz: f64,

    /// Simulated seconds per wall-clock second.
    pub speed: f64,
    pub sim: SimConfig,
    pub dds: DdsConfig,
}

struct Publishers {
    color: Publisher<Ros<Image>>,
    depth: Publisher<Ros<Image>>,
    color_info: Publisher<Ros<CameraInfo>>,
    depth_info: Publisher<Ros<CameraInfo>>,
    joints: Publisher<Ros<JointState>>,
    tf: Publisher<Ros<TFMessage>>,
}

fn publisher<M: serde::Serialize>(
    node: &mut Node,
    dds: &DdsConfig,
    spec: &TopicSpec,
) -> anyhow::Result<Publisher<Ros<M>>> {
    topic_publisher(node, dds, spec).with_context(|| format!("publishing {}", spec.ros_name()))
}

/// Serve the simulated robot until Ctrl-C (or `quit` is raised).
pub fn run(args: &SimServerConfig) -> anyhow::Result<()> {
    let quit = Arc::new(AtomicBool::new(false));
    {
        let quit = quit.clone();
        ctrlc::set_handler(move || quit.store(true, Ordering::Relaxed))
            .context("installing the Ctrl-C handler")?;
    }
    serve(args, &quit)
}

/// [`run`] with the caller's quit flag.
pub fn serve(args: &SimServerConfig, quit: &AtomicBool) -> anyhow::Result<()> {
    for (name, value) in [
        ("--camera-hz", args.camera_hz),
        ("--joint-hz", args.joint_hz),
        ("--speed", args.speed),
    ] {
        if !(value.is_finite() && value > 0.0 && value <= 1000.0) {
            bail!("{name} must be a positive number up to 1000, not {value}");
        }
    }
    let chosen = setting(args.task, &args.setting).with_context(|| {
        format!(
            "{} has no setting {:?} (saner sim list shows them)",
            args.task, args.setting
        )
    })?;
    let urdf = crate::sim::load_urdf(args.sim.urdf.as_deref())?;
    let mut options = args.sim.options(chosen.seed)?;
    // As the RealSense driver publishes: the sensor's landscape image.
    options.orientation = ImageOrientation::Sensor;
    let build = |s: &Setting| episode::simulate(&urdf, s, options.clone());
    let mut sim = build(&chosen)?;

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("saner-sim-ros2")
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let (_context, mut node) = args.dds.node("stretch_driver")?;
    let spinner = node
        .spinner()
        .map_err(|e| anyhow::anyhow!("the node's spinner: {e:?}"))?;
    runtime.spawn(async move {
        if let Err(e) = spinner.spin().await {
            tracing::error!("the ROS 2 node stopped spinning: {e:?}");
        }
    });
    let publishers = Publishers {
        color: publisher(&mut node, &args.dds, &topics::COLOR)?,
        depth: publisher(&mut node, &args.dds, &topics::DEPTH)?,
        color_info: publisher(&mut node, &args.dds, &topics::COLOR_INFO)?,
        depth_info: publisher(&mut node, &args.dds, &topics::DEPTH_INFO)?,
        joints: publisher(&mut node, &args.dds, &topics::JOINT_STATES)?,
        tf: publisher(&mut node, &args.dds, &topics::TF)?,
    };
    let (work_tx, work_rx) = mpsc::channel::<Work>();
    serve_action(&runtime, &mut node, &args.dds, work_tx.clone())?;
    for (namespace, service, make) in [
        (
            "/",
            topics::POSITION_MODE,
            (|tx| Work::Mode(Mode::Position, tx)) as fn(_) -> Work,
        ),
        ("/", topics::NAVIGATION_MODE, |tx| {
            Work::Mode(Mode::Navigation, tx)
        }),
        ("/", topics::TRAJECTORY_MODE, |tx| {
            Work::Mode(Mode::Trajectory, tx)
        }),
        ("/", topics::STOP_THE_ROBOT, Work::Stop),
        (topics::SIM_NAMESPACE, topics::SIM_EPISODE, Work::Episode),
        (topics::SIM_NAMESPACE, topics::SIM_RESET, Work::Reset),
        (topics::SIM_NAMESPACE, topics::SIM_CAMERA_OFF, |tx| {
            Work::Camera(false, tx)
        }),
        (topics::SIM_NAMESPACE, topics::SIM_CAMERA_ON, |tx| {
            Work::Camera(true, tx)
        }),
    ] {
        serve_trigger(
            &runtime,
            &mut node,
            &args.dds,
            namespace,
            service,
            make,
            work_tx.clone(),
        )?;
    }
    drop(work_tx);
    println!(
        "saner sim serve: {} {} on DDS domain {} ({}), camera {} x {} at {} Hz, joint states at {} Hz, {}x real time",
        args.task,
        chosen.name,
        args.dds.domain_id,
        args.dds
            .interfaces
            .iter()
            .map(|i| i.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        options.camera.width,
        options.camera.height,
        args.camera_hz,
        args.joint_hz,
        args.speed
    );

    let dt = sim.timestep();
    let started = Instant::now();
    let mut sim_started = sim.time();
    // The physics' own clock: steps taken since `clock`, which a reset restarts.
    let mut clock = started;
    let mut stepped = 0u64;
    let camera_every = Duration::from_secs_f64(1.0 / args.camera_hz);
    let joints_every = Duration::from_secs_f64(1.0 / args.joint_hz);
    let mut next_camera = started;
    let mut next_joints = started;
    let mut mode = Mode::Position;
    let mut running: Option<Running> = None;
    let mut frames = 0u64;
    let mut camera_forced_off = false;
    let mut last_report = started;
    while !quit.load(Ordering::Relaxed) {
        // Work from the action and the services.
        loop {
            let work = match work_rx.try_recv() {
                Ok(work) => work,
                Err(mpsc::TryRecvError::Empty) => break,
                Err(mpsc::TryRecvError::Disconnected) => bail!("the ROS 2 services stopped"),
            };
            match work {
                Work::Goal { points, done } => {
                    // The action serves one goal at a time, so none is running here.
                    if mode != Mode::Position {
                        let _ = done.send((
                            GoalEndStatus::Aborted,
                            result(
                                FollowJointTrajectoryResult::INVALID_GOAL,
                                format!("Cannot execute goals while in mode={}", mode.name()),
                            ),
                        ));
                    } else {
                        running = Some(Running {
                            points,
                            next: 0,
                            motion: None,
                            done,
                        });
                    }
                }
                Work::Cancel => {
                    if let Some(goal) = running.take() {
                        sim.halt();
                        let _ = goal.done.send((GoalEndStatus::Canceled, result(0, "cancelled")));
                    }
                }
                Work::Stop(reply) => {
                    sim.halt();
                    if let Some(goal) = running.take() {
                        let _ = goal
                            .done
                            .send((GoalEndStatus::Aborted, result(-1, "stopped by /stop_the_robot")));
                    }
                    let _ = reply.send(trigger(true, "stopped"));
                }
                Work::Camera(on, reply) => {
                    camera_forced_off = !on;
                    tracing::warn!("fault injection: the camera is {}", if on { "on" } else { "off" });
                    let _ = reply.send(trigger(true, if on { "camera on" } else { "camera off" }));
                }
                Work::Mode(new, reply) => {
                    mode = new;
                    let _ = reply.send(trigger(true, format!("switched to {} mode", new.name())));
                }
                Work::Episode(reply) => {
                    let report = serde_json::json!({
                        "task": args.task.name(),
                        "setting": chosen.name,
                        "score": sim.score(),
                        "sim_seconds": sim.time() - sim_started,
                    });
                    let _ = reply.send(trigger(true, report.to_string()));
                }
                Work::Reset(reply) => {
                    if let Some(goal) = running.take() {
                        let _ = goal
                            .done
                            .send((GoalEndStatus::Aborted, result(-1, "the simulation was reset")));
                    }
                    let answer = match build(&chosen) {
                        Ok(fresh) => {
                            sim = fresh;
                            sim_started = sim.time();
                            clock = Instant::now();
                            stepped = 0;
                            trigger(true, format!("{} {} afresh", args.task, chosen.name))
                        }
                        Err(e) => trigger(false, e.to_string()),
                    };
                    let _ = reply.send(answer);
                }
            }
        }

        // The physics, caught up with the wall clock.
        let wanted = (clock.elapsed().as_secs_f64() * args.speed / dt) as u64;
        // At most 2,000 steps (4 s simulated) at once, so the topics keep flowing when the
        // machine cannot keep up.
        let mut steps = wanted.saturating_sub(stepped).min(2_000) as usize;
        let sim_before = sim.time();
        while steps > 0 {
            let Some(goal) = running.as_mut() else {
                sim.step(steps);
                break;
            };
            if goal.motion.is_none() {
                match goal.points.get(goal.next) {
                    Some(targets) => {
                        let mut values = sim.joints().to_array();
                        for (value, target) in values.iter_mut().zip(targets) {
                            if let Some(t) = target {
                                *value = *t;
                            }
                        }
                        // As the driver does with fail_out_of_range_goal off: into the limits.
                        let goal_joints = sim
                            .arm()
                            .kinematics()
                            .limits()
                            .clamp(&StretchJoints::from_array(values));
                        goal.motion = Some(sim.begin_motion(&goal_joints));
                        goal.next += 1;
                    }
                    None => {
                        if let Some(goal) = running.take() {
                            let _ = goal.done.send((GoalEndStatus::Succeeded, result(0, "")));
                        }
                        continue;
                    }
                }
            }
            let before = sim.time();
            let ended = goal
                .motion
                .as_mut()
                .and_then(|motion| sim.advance_motion(motion, steps));
            let used = (((sim.time() - before) / dt).round() as usize).max(1);
            steps = steps.saturating_sub(used);
            match ended {
                None => {}
                Some(Ok(Motion { timed_out: false, .. })) => goal.motion = None,
                Some(Ok(Motion { timed_out: true, .. })) => {
                    // The controls still point at the unreached waypoint: hold here instead.
                    sim.halt();
                    if let Some(goal) = running.take() {
                        let _ = goal.done.send((
                            GoalEndStatus::Aborted,
                            result(
                                FollowJointTrajectoryResult::PATH_TOLERANCE_VIOLATED,
                                "the joints did not reach the point in time",
                            ),
                        ));
                    }
                }
                Some(Err(e)) => {
                    sim.halt();
                    let text = match e {
                        RobotError::Driver(text) => text,
                        other => other.to_string(),
                    };
                    if let Some(goal) = running.take() {
                        let _ = goal.done.send((GoalEndStatus::Aborted, result(-100, text)));
                    }
                }
            }
        }

        stepped += ((sim.time() - sim_before) / dt).round() as u64;
        if wanted > stepped + 2_000 {
            // Too far behind to catch up: the simulation runs slower than asked.
            stepped = wanted;
        }

        let now = Instant::now();
        if now >= next_joints {
            next_joints = (next_joints + joints_every).max(now);
            publish_state(&sim, &publishers);
        }
        if !camera_forced_off && now >= next_camera {
            next_camera = (next_camera + camera_every).max(now);
            publish_camera(&mut sim, &publishers)?;
            frames += 1;
        }
        if last_report.elapsed() >= Duration::from_secs(10) {
            tracing::info!(
                "{:.1} camera frames/s, simulated time {:.1} s",
                frames as f64 / last_report.elapsed().as_secs_f64(),
                sim.time() - sim_started
            );
            frames = 0;
            last_report = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    // The process ends right after; the runtime's tasks hold DDS entities that need no
    // orderly close.
    runtime.shutdown_background();
    Ok(())
}

fn publish_state(sim: &SimKitchen, publishers: &Publishers) {
    let stamp = stamp_now();
    let joints = sim.joints();
    let named = joints.named();
    let state = JointState {
        header: Header {
            stamp,
            frame_id: String::new(),
        },
        name: named.iter().map(|(n, _)| n.clone()).collect(),
        position: named.iter().map(|(_, v)| *v).collect(),
        velocity: Vec::new(),
        effort: Vec::new(),
    };
    if let Err(e) = publishers.joints.publish(Ros(state)) {
        tracing::warn!("publishing the joint states: {e:?}");
    }
    let tf = TFMessage {
        transforms: vec![
            transform(stamp, CAMERA_FRAME, &sim.camera_pose_in_base()),
            transform(stamp, END_EFFECTOR_FRAME, &to_pose(&sim.grasp_pose())),
        ],
    };
    if let Err(e) = publishers.tf.publish(Ros(tf)) {
        tracing::warn!("publishing /tf: {e:?}");
    }
}

fn publish_camera(sim: &mut SimKitchen, publishers: &Publishers) -> anyhow::Result<()> {
    let observation = sim.observe()?;
    let messages =
        frame_messages(stamp_now(), &observation).map_err(|e| anyhow::anyhow!("the camera frame: {e}"))?;
    let sent = [
        publishers
            .color
            .publish(Ros(messages.color))
            .map_err(|e| format!("{e:?}")),
        publishers
            .depth
            .publish(Ros(messages.depth))
            .map_err(|e| format!("{e:?}")),
        publishers
            .color_info
            .publish(Ros(messages.camera_info.clone()))
            .map_err(|e| format!("{e:?}")),
        publishers
            .depth_info
            .publish(Ros(messages.camera_info))
            .map_err(|e| format!("{e:?}")),
    ];
    for e in sent.into_iter().filter_map(Result::err) {
        tracing::warn!("publishing a camera frame: {e}");
    }
    Ok(())
}
