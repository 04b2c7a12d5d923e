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

use super::topics::{self, TopicSpec};
use super::{DdsArgs, Ros, ros_name, stamp_now, topic_publisher};
use crate::robot::kinematics::StretchJoints;
use crate::robot::{JointDriver, Robot};
use crate::robot::{Motion, RobotError};
use crate::sim::episode;
use crate::sim::task::{Setting, Task, setting};
use crate::sim::world::{SimKitchen, SimMotion, to_pose};
use crate::sim_cmd::SimArgs;
use crate::store::recording::convert::{frame_messages, transform};
use crate::store::recording::topics::{CAMERA_FRAME, END_EFFECTOR_FRAME};
use anyhow::{Context as _, bail};
use clap::Args;
use ros2_client::action::{ActionServerQosPolicies, AsyncActionServer, GoalEndStatus, GoalId};
use ros2_client::{ActionTypeName, Node, Publisher, ServiceMapping, ServiceTypeName};
use saner_shared::camera::ImageOrientation;
use saner_shared::ros::control_msgs::{
    FollowJointTrajectoryFeedback, FollowJointTrajectoryGoal, FollowJointTrajectoryResult,
};
use saner_shared::ros::sensor_msgs::{CameraInfo, Image, JointState};
use saner_shared::ros::std_msgs::Header;
use saner_shared::ros::std_srvs::{TriggerRequest, TriggerResponse};
use saner_shared::ros::tf2_msgs::TFMessage;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::oneshot;

#[derive(Debug, Args)]
pub struct SimServeArgs {
    /// The task whose kitchen is simulated (and scored).
    #[arg(long, value_enum, default_value_t = Task::BottleToSink)]
    pub task: Task,

    /// The task's setting (`saner sim list`).
    #[arg(long, default_value = "demo-0")]
    pub setting: String,

    /// Camera frames per second (colour, aligned depth, camera info). A 640 x 480 frame
    /// takes about 90 ms to ray cast on one core, so below about 320 pixels wide (--width)
    /// the rate holds on a small machine; a frame that is late is sent late, never skipped
    /// silently (the log says the rate reached).
    #[arg(long, default_value_t = 15.0)]
    pub camera_hz: f64,

    /// Joint states and TF per second.
    #[arg(long, default_value_t = 30.0)]
    pub joint_hz: f64,

    /// Simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,

    #[command(flatten)]
    pub sim: SimArgs,

    #[command(flatten)]
    pub dds: DdsArgs,
}

/// The driver's modes (stretch.md §9.3); goals run only in position mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    Position,
    Navigation,
    Trajectory,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Self::Position => "position",
            Self::Navigation => "navigation",
            Self::Trajectory => "trajectory",
        }
    }
}

/// What one trajectory point asks of each value of [`StretchJoints::to_array`]; `None` keeps
/// the joint where it is.
pub type PointTargets = [Option<f64>; 8];

/// The targets of every point of a goal, as the driver's position mode reads joint names
/// (stretch.md §9.2), or the result code and text it answers a bad goal with.
pub fn goal_targets(goal: &FollowJointTrajectoryGoal) -> Result<Vec<PointTargets>, (i32, String)> {
    let invalid_joints = |s: String| (FollowJointTrajectoryResult::INVALID_JOINTS, s);
    let invalid_goal = |s: String| (FollowJointTrajectoryResult::INVALID_GOAL, s);
    let trajectory = &goal.trajectory;
    if trajectory.points.is_empty() {
        return Err(invalid_goal("the trajectory has no points".into()));
    }
    if !goal.multi_dof_trajectory.joint_names.is_empty() {
        return Err(invalid_joints(
            "the simulated base does not move (multi_dof_trajectory)".into(),
        ));
    }
    let names = &trajectory.joint_names;
    if names.is_empty() {
        return Err(invalid_joints("the trajectory names no joints".into()));
    }
    let has = |n: &str| names.iter().any(|x| x == n);
    if has("joint_arm") && has("wrist_extension") {
        return Err(invalid_joints("joint_arm and wrist_extension together".into()));
    }
    let segments = ["joint_arm_l0", "joint_arm_l1", "joint_arm_l2", "joint_arm_l3"];
    let segment_count = segments.iter().filter(|s| has(s)).count();
    if segment_count != 0 && segment_count != 4 {
        return Err(invalid_joints(
            "the arm's segments must be given all four or none".into(),
        ));
    }
    if segment_count == 4 && (has("joint_arm") || has("wrist_extension")) {
        return Err(invalid_joints(
            "the arm given both by segments and as a whole".into(),
        ));
    }
    let fingers = [
        "joint_gripper_finger_left",
        "joint_gripper_finger_right",
        "gripper_aperture",
    ];
    if fingers.iter().filter(|f| has(f)).count() > 1 {
        return Err(invalid_joints("more than one gripper joint".into()));
    }
    let mut seen = std::collections::HashSet::new();
    for name in names {
        if !seen.insert(name) {
            return Err(invalid_joints(format!("{name} given twice")));
        }
    }
    let mut points = Vec::with_capacity(trajectory.points.len());
    for (p, point) in trajectory.points.iter().enumerate() {
        if point.positions.len() != names.len() {
            return Err(invalid_goal(format!(
                "point {p} has {} positions for {} joints",
                point.positions.len(),
                names.len()
            )));
        }
        let mut targets: PointTargets = [None; 8];
        let mut arm_sum = 0.0;
        for (name, &value) in names.iter().zip(&point.positions) {
            if !value.is_finite() {
                return Err(invalid_goal(format!("point {p}: {name} is {value}")));
            }
            let slot = match name.as_str() {
                "joint_lift" => 0,
                "joint_arm" | "wrist_extension" => 1,
                n if segments.contains(&n) => {
                    arm_sum += value;
                    continue;
                }
                "joint_wrist_yaw" => 2,
                "joint_wrist_pitch" => 3,
                "joint_wrist_roll" => 4,
                "joint_gripper_finger_left" | "joint_gripper_finger_right" => 5,
                "gripper_aperture" => {
                    return Err(invalid_joints(
                        "gripper_aperture is not simulated: give the finger angle".into(),
                    ));
                }
                "joint_head_pan" => 6,
                "joint_head_tilt" => 7,
                "translate_mobile_base" | "rotate_mobile_base" => {
                    return Err(invalid_joints(format!(
                        "{name}: the simulated base does not move"
                    )));
                }
                other => return Err(invalid_joints(format!("no command group for joint {other}"))),
            };
            targets[slot] = Some(value);
        }
        if segment_count == 4 {
            targets[1] = Some(arm_sum);
        }
        points.push(targets);
    }
    Ok(points)
}

/// Work for the physics thread, from the action and the services.
enum Work {
    Goal {
        points: Vec<PointTargets>,
        done: oneshot::Sender<(GoalEndStatus, FollowJointTrajectoryResult)>,
    },
    Cancel,
    Stop(oneshot::Sender<TriggerResponse>),
    Mode(Mode, oneshot::Sender<TriggerResponse>),
    Episode(oneshot::Sender<TriggerResponse>),
    Camera(bool, oneshot::Sender<TriggerResponse>),
    Reset(oneshot::Sender<TriggerResponse>),
}

/// The goal being executed, point after point.
struct Running {
    points: Vec<PointTargets>,
    next: usize,
    motion: Option<SimMotion>,
    done: oneshot::Sender<(GoalEndStatus, FollowJointTrajectoryResult)>,
}

fn result(code: i32, text: impl Into<String>) -> FollowJointTrajectoryResult {
    FollowJointTrajectoryResult {
        error_code: code,
        error_string: text.into(),
    }
}

fn trigger(success: bool, message: impl Into<String>) -> TriggerResponse {
    TriggerResponse {
        success,
        message: message.into(),
    }
}

struct Publishers {
    color: Publisher<Ros<Image>>,
    depth: Publisher<Ros<Image>>,
    color_info: Publisher<Ros<CameraInfo>>,
    depth_info: Publisher<Ros<CameraInfo>>,
    joints: Publisher<Ros<JointState>>,
    tf: Publisher<Ros<TFMessage>>,
}

fn publisher<M: serde::Serialize>(node: &mut Node, spec: &TopicSpec) -> anyhow::Result<Publisher<Ros<M>>> {
    topic_publisher(node, spec).with_context(|| format!("publishing {}", spec.ros_name()))
}

/// Serve the simulated robot until Ctrl-C (or `quit` is raised).
pub fn run(args: &SimServeArgs) -> anyhow::Result<()> {
    let quit = Arc::new(AtomicBool::new(false));
    {
        let quit = quit.clone();
        ctrlc::set_handler(move || quit.store(true, Ordering::Relaxed))
            .context("installing the Ctrl-C handler")?;
    }
    serve(args, &quit)
}

/// [`run`] with the caller's quit flag.
pub fn serve(args: &SimServeArgs, quit: &AtomicBool) -> anyhow::Result<()> {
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
        color: publisher(&mut node, &topics::COLOR)?,
        depth: publisher(&mut node, &topics::DEPTH)?,
        color_info: publisher(&mut node, &topics::COLOR_INFO)?,
        depth_info: publisher(&mut node, &topics::DEPTH_INFO)?,
        joints: publisher(&mut node, &topics::JOINT_STATES)?,
        tf: publisher(&mut node, &topics::TF)?,
    };
    let (work_tx, work_rx) = mpsc::channel::<Work>();
    serve_action(&runtime, &mut node, work_tx.clone())?;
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
        serve_trigger(&runtime, &mut node, namespace, service, make, work_tx.clone())?;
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

type TriggerServer = ros2_client::service::Server<Ros<TriggerRequest>, Ros<TriggerResponse>>;

fn serve_trigger(
    runtime: &tokio::runtime::Runtime,
    node: &mut Node,
    namespace: &str,
    service: &str,
    make: fn(oneshot::Sender<TriggerResponse>) -> Work,
    work: mpsc::Sender<Work>,
) -> anyhow::Result<()> {
    let qos = topics::reliable_qos(10);
    let server: TriggerServer = node
        .create_server(
            ServiceMapping::Enhanced,
            &ros_name(namespace, service)?,
            &ServiceTypeName::new("std_srvs", "Trigger"),
            qos.clone(),
            qos,
        )
        .map_err(|e| anyhow::anyhow!("the service {service}: {e:?}"))?;
    let service = service.to_owned();
    runtime.spawn(async move {
        loop {
            let (id, _request) = match server.async_receive_request().await {
                Ok(request) => request,
                Err(e) => {
                    tracing::warn!("{service}: a request that is not a Trigger: {e:?}");
                    continue;
                }
            };
            let (tx, rx) = oneshot::channel();
            let answer = if work.send(make(tx)).is_ok() {
                rx.await
                    .unwrap_or_else(|_| trigger(false, "the simulation stopped"))
            } else {
                trigger(false, "the simulation stopped")
            };
            if let Err(e) = server.async_send_response(id, Ros(answer)).await {
                tracing::warn!("{service}: answering: {e:?}");
            }
        }
    });
    Ok(())
}

type TrajectoryServer = AsyncActionServer<
    Ros<FollowJointTrajectoryGoal>,
    Ros<FollowJointTrajectoryResult>,
    Ros<FollowJointTrajectoryFeedback>,
>;

fn serve_action(
    runtime: &tokio::runtime::Runtime,
    node: &mut Node,
    work: mpsc::Sender<Work>,
) -> anyhow::Result<()> {
    let qos = topics::reliable_qos(10);
    let server = node
        .create_action_server(
            ServiceMapping::Enhanced,
            &ros_name(topics::TRAJECTORY_ACTION.0, topics::TRAJECTORY_ACTION.1)?,
            &ActionTypeName::new("control_msgs", "FollowJointTrajectory"),
            ActionServerQosPolicies {
                goal_service: qos.clone(),
                result_service: qos.clone(),
                cancel_service: qos,
                feedback_publisher: topics::reliable_qos(1),
                status_publisher: topics::static_qos(1),
            },
        )
        .map_err(|e| anyhow::anyhow!("the trajectory action: {e:?}"))?;
    let server = Arc::new(AsyncActionServer::new(server) as TrajectoryServer);
    // The goal being executed, for the cancel task to match requests against.
    let current: Arc<Mutex<Option<GoalId>>> = Arc::default();
    runtime.spawn({
        let (server, current, work) = (server.clone(), current.clone(), work.clone());
        async move {
            loop {
                if let Err(e) = serve_one_goal(&server, &current, &work).await {
                    tracing::warn!("the trajectory action: {e}");
                }
            }
        }
    });
    // Cancels are answered whenever they come, against the goal running at that moment.
    runtime.spawn(async move {
        loop {
            let cancel = match server.receive_cancel_request().await {
                Ok(cancel) => cancel,
                Err(e) => {
                    tracing::warn!("a cancel request that could not be read: {e:?}");
                    continue;
                }
            };
            let running = *current.lock().unwrap_or_else(|e| e.into_inner());
            let mine = running.filter(|goal| cancel.contains_goal(goal));
            if mine.is_some() && work.send(Work::Cancel).is_err() {
                break;
            }
            if let Err(e) = server.respond_to_cancel_requests(&cancel, mine.into_iter()).await {
                tracing::warn!("answering a cancel: {e:?}");
            }
        }
    });
    Ok(())
}

async fn serve_one_goal(
    server: &TrajectoryServer,
    current: &Mutex<Option<GoalId>>,
    work: &mpsc::Sender<Work>,
) -> Result<(), String> {
    let handle = server
        .receive_new_goal()
        .await
        .map_err(|e| format!("receiving a goal: {e:?}"))?;
    let Some(Ros(goal)) = server.get_new_goal(handle.clone()) else {
        return Err("a goal vanished before it was read".into());
    };
    let accepted = server
        .accept_goal(handle)
        .await
        .map_err(|e| format!("accepting: {e:?}"))?;
    let executing = server
        .start_executing_goal(accepted)
        .await
        .map_err(|e| format!("starting: {e:?}"))?;
    // From here on the goal always ends with a result.
    let (status, outcome) = match goal_targets(&goal) {
        Err((code, text)) => {
            tracing::warn!("refusing a trajectory goal: {text}");
            (GoalEndStatus::Aborted, result(code, text))
        }
        Ok(points) => {
            let (done, finished) = oneshot::channel();
            *current.lock().unwrap_or_else(|e| e.into_inner()) = Some(executing.goal_id());
            let stopped = (GoalEndStatus::Aborted, result(-100, "the simulation stopped"));
            let end = if work.send(Work::Goal { points, done }).is_ok() {
                finished.await.unwrap_or(stopped)
            } else {
                stopped
            };
            *current.lock().unwrap_or_else(|e| e.into_inner()) = None;
            end
        }
    };
    // A client that never asks for the result must not hold the action forever.
    tokio::time::timeout(
        Duration::from_secs(10),
        server.send_result_response(executing, status, Ros(outcome)),
    )
    .await
    .map_err(|_| "no client asked for the result within 10 s".to_owned())?
    .map_err(|e| format!("sending the result: {e:?}"))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use saner_shared::ros::trajectory_msgs::{JointTrajectory, JointTrajectoryPoint};

    fn goal(names: &[&str], points: &[&[f64]]) -> FollowJointTrajectoryGoal {
        FollowJointTrajectoryGoal {
            trajectory: JointTrajectory {
                joint_names: names.iter().map(|n| (*n).to_owned()).collect(),
                points: points
                    .iter()
                    .map(|p| JointTrajectoryPoint {
                        positions: p.to_vec(),
                        ..JointTrajectoryPoint::default()
                    })
                    .collect(),
                ..JointTrajectory::default()
            },
            ..FollowJointTrajectoryGoal::default()
        }
    }

    #[test]
    fn joint_names_are_read_as_the_position_mode_driver_reads_them() {
        let t = goal_targets(&goal(
            &["joint_lift", "joint_arm", "joint_gripper_finger_right"],
            &[&[0.5, 0.2, 0.1]],
        ))
        .unwrap();
        assert_eq!(
            t,
            vec![[Some(0.5), Some(0.2), None, None, None, Some(0.1), None, None]]
        );
        let segments = goal(
            &[
                "joint_arm_l0",
                "joint_arm_l1",
                "joint_arm_l2",
                "joint_arm_l3",
                "joint_head_tilt",
            ],
            &[&[0.1, 0.1, 0.1, 0.05, -0.5], &[0.0, 0.0, 0.0, 0.0, 0.0]],
        );
        let t = goal_targets(&segments).unwrap();
        assert_eq!(t.len(), 2);
        assert!((t[0][1].unwrap() - 0.35).abs() < 1e-12);
        assert_eq!(t[0][7], Some(-0.5));
    }

    #[test]
    fn bad_goals_get_the_drivers_error_codes() {
        let joints = FollowJointTrajectoryResult::INVALID_JOINTS;
        let invalid = FollowJointTrajectoryResult::INVALID_GOAL;
        for (g, code) in [
            (goal(&["joint_arm", "wrist_extension"], &[&[0.1, 0.1]]), joints),
            (goal(&["joint_arm_l0", "joint_arm_l1"], &[&[0.1, 0.1]]), joints),
            (
                goal(&["joint_gripper_finger_left", "gripper_aperture"], &[&[0.1, 0.1]]),
                joints,
            ),
            (goal(&["joint_lift", "joint_lift"], &[&[0.1, 0.1]]), joints),
            (goal(&["translate_mobile_base"], &[&[0.1]]), joints),
            (goal(&["joint_elbow"], &[&[0.1]]), joints),
            (goal(&["joint_lift"], &[]), invalid),
            (goal(&["joint_lift"], &[&[0.1, 0.2]]), invalid),
            (goal(&["joint_lift"], &[&[f64::NAN]]), invalid),
        ] {
            let (c, text) = goal_targets(&g).unwrap_err();
            assert_eq!(c, code, "{text}");
        }
    }
}
