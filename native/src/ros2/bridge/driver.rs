//! The driver's side: FollowJointTrajectory goals, mode switches, cancels and the stop, and
//! the [`crate::robot::Robot`] the agent acts through.

use super::*;
use crate::robot::kinematics::{IkOptions, StretchJoints, StretchKinematics};
use crate::robot::safety::{SafeCommand, SafetyBounds, SafetyError};
use crate::robot::urdf::Urdf;
use crate::robot::{Arm, JointDriver, Motion, Robot, RobotError};
use crate::ros2::topics::{self};
use crate::ros2::{DdsConfig, Ros, Ros2Error};
use ros2_client::action::ActionClientQosPolicies;
use ros2_client::action_msgs::GoalStatusEnum;
use ros2_client::{ActionTypeName, Node, ServiceTypeName};
use saner_shared::demo::Observation;
use saner_shared::ros::builtin_interfaces::Duration as RosDuration;
use saner_shared::ros::control_msgs::{FollowJointTrajectoryGoal, FollowJointTrajectoryResult};
use saner_shared::ros::std_srvs::{TriggerRequest, TriggerResponse};
use saner_shared::ros::trajectory_msgs::{JointTrajectory, JointTrajectoryPoint};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The Stretch as a ROS 2 robot.
pub struct Ros2Robot {
    pub(super) listener: Listener,
    pub(super) action: TrajectoryClient,
    pub(super) stop_the_robot: TriggerClient,
    pub(super) sim_episode: TriggerClient,
    pub(super) sim_reset: TriggerClient,
    /// The simulator's fault injection: the camera off, on.
    pub(super) sim_camera: [TriggerClient; 2],
    pub(super) arm: Arm,
    pub(super) options: BridgeOptions,
    pub(super) stop: Arc<AtomicBool>,
}

impl std::fmt::Debug for Ros2Robot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros2Robot")
            .field("options", &self.options)
            .finish_non_exhaustive()
    }
}

pub(super) fn driver_error(what: &str, e: impl std::fmt::Debug) -> RobotError {
    RobotError::Driver(format!("{what}: {e:?}"))
}

pub(super) fn from_ros2(e: Ros2Error) -> RobotError {
    RobotError::Driver(e.to_string())
}

impl Ros2Robot {
    /// Join the DDS domain, subscribe to the robot's topics, find its trajectory action and
    /// switch it to position mode. Fails, saying what is missing, when the robot does not
    /// show itself within the connect time-out.
    pub fn connect(
        dds: &DdsConfig,
        urdf: &Urdf,
        options: BridgeOptions,
        stop: Arc<AtomicBool>,
    ) -> Result<Self, RobotError> {
        let connect_timeout = BridgeOptions::seconds(options.connect_timeout_s, "--connect-timeout")?;
        BridgeOptions::seconds(options.goal_timeout_s, "--goal-timeout")?;
        let kinematics = StretchKinematics::from_urdf(urdf).map_err(|e| RobotError::Driver(e.to_string()))?;
        let mut listener = Listener::start(dds)?;
        let node = &mut listener.node;
        let qos = topics::reliable_qos(10);
        let mapping = options.service_layout.mapping();
        let action: TrajectoryClient = node
            .create_action_client(
                mapping,
                &dds.name(topics::TRAJECTORY_ACTION.0, topics::TRAJECTORY_ACTION.1)
                    .map_err(from_ros2)?,
                &ActionTypeName::new("control_msgs", "FollowJointTrajectory"),
                ActionClientQosPolicies {
                    goal_service: qos.clone(),
                    result_service: qos.clone(),
                    cancel_service: qos.clone(),
                    feedback_subscription: topics::reliable_qos(1),
                    status_subscription: topics::static_qos(1),
                },
            )
            .map_err(|e| driver_error("the trajectory action client", e))?;
        let trigger = |node: &mut Node, namespace: &str, base: &str| -> Result<TriggerClient, RobotError> {
            let qos = topics::reliable_qos(10);
            node.create_client(
                mapping,
                &dds.name(namespace, base).map_err(from_ros2)?,
                &ServiceTypeName::new("std_srvs", "Trigger"),
                qos.clone(),
                qos,
            )
            .map_err(|e| driver_error(base, e))
        };
        let position_mode = trigger(node, "/", topics::POSITION_MODE)?;
        let stop_the_robot = trigger(node, "/", topics::STOP_THE_ROBOT)?;
        let sim_episode = trigger(node, topics::SIM_NAMESPACE, topics::SIM_EPISODE)?;
        let sim_reset = trigger(node, topics::SIM_NAMESPACE, topics::SIM_RESET)?;
        let sim_camera_off = trigger(node, topics::SIM_NAMESPACE, topics::SIM_CAMERA_OFF)?;
        let sim_camera_on = trigger(node, topics::SIM_NAMESPACE, topics::SIM_CAMERA_ON)?;
        let robot = Self {
            listener,
            action,
            stop_the_robot,
            sim_episode,
            sim_reset,
            sim_camera: [sim_camera_off, sim_camera_on],
            arm: Arm::new(kinematics, IkOptions::default()),
            options,
            stop,
        };
        robot.wait_for_robot(connect_timeout, &position_mode)?;
        Ok(robot)
    }

    /// Use these IK tolerances instead of the defaults.
    pub fn with_ik(mut self, ik: IkOptions) -> Self {
        self.arm = self.arm.with_ik(ik);
        self
    }

    /// Use a deployment's narrower workspace and steps; wider ones are refused.
    pub fn with_safety(mut self, bounds: &SafetyBounds) -> Result<Self, SafetyError> {
        self.arm = self.arm.with_safety(bounds)?;
        Ok(self)
    }

    pub(super) fn wait_for_robot(
        &self,
        timeout: Duration,
        position_mode: &TriggerClient,
    ) -> Result<(), RobotError> {
        let deadline = Instant::now() + timeout;
        let node = &self.listener.node;
        let action = &self.action;
        // ros2-client's wait resolves on a match event, and one that comes while the wait is
        // not listening is missed; a fresh wait looks at the matches made so far. So each
        // wait is retried until the deadline.
        let services = async {
            for (name, client) in [
                ("send_goal", action.goal_client() as &dyn ServiceWait),
                ("get_result", action.result_client()),
                ("cancel_goal", action.cancel_client()),
                (topics::POSITION_MODE, position_mode),
            ] {
                loop {
                    if tokio::time::timeout(Duration::from_millis(500), client.wait(node))
                        .await
                        .is_ok()
                    {
                        break;
                    }
                    if Instant::now() >= deadline {
                        return Err(name);
                    }
                }
            }
            Ok(())
        };
        let found = self.listener.runtime.block_on(services).is_ok();
        if !found {
            return Err(RobotError::Driver(format!(
                "no FollowJointTrajectory action at {}/{} and {} service within {:.0} s: is the driver running (ros2 launch stretch_core stretch_driver.launch.py, or saner sim serve), on ROS_DOMAIN_ID {}, reachable through --dds-interface (loopback by default)? saner robot --check lists what it sees",
                topics::TRAJECTORY_ACTION.0,
                topics::TRAJECTORY_ACTION.1,
                topics::POSITION_MODE,
                timeout.as_secs_f64(),
                self.listener.node.domain_id(),
            )));
        }
        loop {
            match self.listener.observe(
                self.arm.kinematics(),
                self.options.pair_tolerance_ms,
                self.options.stale_after(),
            ) {
                Ok(_) => break,
                Err(e) if Instant::now() >= deadline => {
                    return Err(RobotError::Driver(format!(
                        "the robot's topics did not give an observation within {:.0} s: {e}",
                        timeout.as_secs_f64()
                    )));
                }
                Err(_) => std::thread::sleep(Duration::from_millis(50)),
            }
        }
        let response = self
            .listener
            .runtime
            .block_on(async {
                tokio::time::timeout(
                    CALL_TIMEOUT,
                    position_mode.async_call_service(Ros(TriggerRequest::default())),
                )
                .await
            })
            .map_err(|_| {
                RobotError::Driver(format!(
                    "{} did not answer: if the robot runs rmw_cyclonedds_cpp, pass --service-layout cyclonedds",
                    topics::POSITION_MODE
                ))
            })?
            .map_err(|e| driver_error(topics::POSITION_MODE, e))?;
        if !response.0.success {
            return Err(RobotError::Driver(format!(
                "the driver refused position mode: {}",
                response.0.message
            )));
        }
        Ok(())
    }

    pub(super) fn call_sim(&self, client: &TriggerClient, wait: Duration) -> Option<TriggerResponse> {
        let node = &self.listener.node;
        self.listener.runtime.block_on(async {
            tokio::time::timeout(wait, client.wait_for_service(node))
                .await
                .ok()?;
            match tokio::time::timeout(
                CALL_TIMEOUT,
                client.async_call_service(Ros(TriggerRequest::default())),
            )
            .await
            {
                Ok(Ok(Ros(response))) => Some(response),
                Ok(Err(e)) => {
                    tracing::warn!("the simulator's service: {e:?}");
                    None
                }
                Err(_) => None,
            }
        })
    }

    /// The rubric's score of the episode so far, when the robot is `saner sim serve` (a real
    /// robot has no rubric: `None`).
    pub fn sim_score(&self) -> Option<f32> {
        self.sim_report().map(|(score, _)| score)
    }

    /// The simulator's rubric score so far and the simulated seconds since its start (or
    /// reset); `None` on a real robot.
    pub fn sim_report(&self) -> Option<(f32, f64)> {
        let response = self.call_sim(&self.sim_episode, Duration::from_secs(1))?;
        let report: serde_json::Value = serde_json::from_str(&response.message).ok()?;
        let score = report.get("score")?.as_f64()? as f32;
        Some((score, report.get("sim_seconds")?.as_f64()?))
    }

    /// Start the simulated setting afresh; false on a real robot.
    pub fn sim_reset(&self) -> bool {
        let before = crate::ros2::stamp_now().to_nanos().unwrap_or(0);
        let Some(answer) = self.call_sim(&self.sim_reset, Duration::from_secs(1)) else {
            return false;
        };
        if !answer.success {
            tracing::error!("the simulator could not reset: {}", answer.message);
            return false;
        }
        // Frames from before the reset show the old scene: wait for one stamped after the
        // call (an image in flight may arrive after the reply).
        let after = Instant::now();
        let deadline = after + Duration::from_secs(5);
        while Instant::now() < deadline {
            let latest = self.listener.shared.latest();
            let fresh_color = latest.colors.back().is_some_and(|c| c.stamp_ns > before);
            let fresh_depth = latest.depths.back().is_some_and(|d| d.stamp_ns > before);
            let fresh_joints = latest.joints.as_ref().is_some_and(|(at, _, _)| *at > after);
            drop(latest);
            if fresh_color && fresh_depth && fresh_joints {
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        tracing::warn!("no camera frame from after the reset within 5 s");
        true
    }

    /// The simulator's fault injection: turn its camera off (`false`) or on; false on a
    /// real robot.
    pub fn sim_camera(&self, on: bool) -> bool {
        self.call_sim(&self.sim_camera[usize::from(on)], Duration::from_secs(1))
            .is_some_and(|r| r.success)
    }

    /// What has arrived on each topic, and what was dropped.
    pub fn stats(&self) -> &BridgeStats {
        &self.listener.shared.stats
    }

    pub(super) fn stale(&self, what: &str, received: Instant) -> Option<String> {
        let age = received.elapsed();
        (age > self.options.stale_after()).then(|| {
            format!(
                "the newest {what} is {} ms old (more than {} ms)",
                age.as_millis(),
                self.options.stale_after_ms
            )
        })
    }

    /// Why the robot may not move now, if it may not.
    pub(super) fn hold_reason(&self) -> Option<RobotError> {
        if self.stop.load(Ordering::Relaxed) {
            return Some(RobotError::Stopped("the stop flag is raised".into()));
        }
        self.stale_reason()
    }

    /// Why the observations are too old to act on, if they are.
    pub(super) fn stale_reason(&self) -> Option<RobotError> {
        let latest = self.listener.shared.latest();
        let joints = match &latest.joints {
            Some((at, _, _)) => self.stale(topics::JOINT_STATES.base, *at),
            None => Some("no joint state yet".into()),
        };
        let color = match latest.colors.back() {
            Some(frame) => self.stale("colour image", frame.received),
            None => Some("no colour image yet".into()),
        };
        let depth = match latest.depths.back() {
            Some(frame) => self.stale("depth image", frame.received),
            None => Some("no depth image yet".into()),
        };
        color.or(depth).or(joints).map(RobotError::Stale)
    }

    pub(super) fn goal_message(&self, goal: &StretchJoints) -> FollowJointTrajectoryGoal {
        let names = [
            "joint_lift",
            self.options.arm_joint.as_str(),
            "joint_wrist_yaw",
            "joint_wrist_pitch",
            "joint_wrist_roll",
            "joint_gripper_finger_left",
            "joint_head_pan",
            "joint_head_tilt",
        ];
        FollowJointTrajectoryGoal {
            trajectory: JointTrajectory {
                // A zero stamp: "start now", the only stamp trajectory mode accepts.
                joint_names: names.iter().map(|n| (*n).to_owned()).collect(),
                points: vec![JointTrajectoryPoint {
                    positions: goal.to_array().to_vec(),
                    time_from_start: RosDuration { sec: 0, nanosec: 0 },
                    ..JointTrajectoryPoint::default()
                }],
                ..JointTrajectory::default()
            },
            ..FollowJointTrajectoryGoal::default()
        }
    }

    /// Cancel `goal_id`; when the driver does not confirm it, stop the robot outright.
    pub(super) fn cancel(&self, goal_id: ros2_client::action::GoalId) {
        let cancelled = self.listener.runtime.block_on(async {
            tokio::time::timeout(
                CALL_TIMEOUT,
                self.action
                    .async_cancel_goal(goal_id, ros2_client::builtin_interfaces::Time::ZERO),
            )
            .await
        });
        let failure = match cancelled {
            Ok(Ok(response)) => {
                tracing::info!("goal cancelled ({:?})", response.return_code);
                return;
            }
            Ok(Err(e)) => format!("cancelling the goal failed: {e:?}"),
            Err(_) => format!("the driver did not answer the cancel within {CALL_TIMEOUT:?}"),
        };
        tracing::error!("{failure}; calling /{}", topics::STOP_THE_ROBOT);
        let stopped = self.listener.runtime.block_on(async {
            tokio::time::timeout(
                CALL_TIMEOUT,
                self.stop_the_robot
                    .async_call_service(Ros(TriggerRequest::default())),
            )
            .await
        });
        match stopped {
            Ok(Ok(Ros(r))) if r.success => tracing::warn!("the robot was stopped: {}", r.message),
            other => tracing::error!(
                "/{} failed too ({other:?}): the robot may still be moving; use its runstop",
                topics::STOP_THE_ROBOT
            ),
        }
    }
}

impl JointDriver for Ros2Robot {
    fn joints(&self) -> StretchJoints {
        // `connect` waited for a joint state, so there is one; its age is checked before any
        // command (`hold_reason`).
        self.listener
            .shared
            .latest()
            .joints
            .as_ref()
            .map(|(_, joints, _)| *joints)
            .unwrap_or_else(|| {
                self.arm
                    .kinematics()
                    .limits()
                    .clamp(&StretchJoints::from_array([0.0; 8]))
            })
    }

    fn drive(&mut self, command: &SafeCommand) -> Result<Motion, RobotError> {
        if let Some(reason) = self.hold_reason() {
            return Err(reason);
        }
        let goal_timeout = BridgeOptions::seconds(self.options.goal_timeout_s, "--goal-timeout")?;
        let goal = *command.goal();
        let message = self.goal_message(&goal);
        let started = Instant::now();
        // The goal's id is known before the driver answers, so a goal whose answer is lost
        // can still be cancelled.
        let (request, goal_id) = self
            .action
            .send_goal(Ros(message))
            .map_err(|e| driver_error("sending the trajectory goal", e))?;
        let answer = self.listener.runtime.block_on(async {
            tokio::time::timeout(
                CALL_TIMEOUT,
                self.action.goal_client().async_receive_response(request),
            )
            .await
        });
        let response = match answer {
            Ok(Ok(response)) => response,
            Ok(Err(e)) => {
                self.cancel(goal_id);
                return Err(driver_error("the driver's answer to the trajectory goal", e));
            }
            Err(_) => {
                self.cancel(goal_id);
                return Err(RobotError::Driver(
                    "the driver did not answer the trajectory goal".into(),
                ));
            }
        };
        if !response.accepted {
            return Err(RobotError::Driver(
                "the driver rejected the trajectory goal".into(),
            ));
        }
        // The result future runs while this thread watches the stop flag and the ages.
        enum End {
            Result(GoalStatusEnum, FollowJointTrajectoryResult),
            Failed(String),
            Hold(RobotError),
            TimedOut,
        }
        let end = self.listener.runtime.block_on(async {
            let result = self.action.async_request_result(goal_id);
            futures::pin_mut!(result);
            let mut tick = tokio::time::interval(WATCH_EVERY);
            loop {
                tokio::select! {
                    // The result first: its first poll sends the request for it, which the
                    // driver needs before it can answer.
                    biased;
                    r = &mut result => break match r {
                        Ok((status, Ros(result))) => End::Result(status, result),
                        Err(e) => End::Failed(format!("{e:?}")),
                    },
                    _ = tick.tick() => {
                        if let Some(reason) = self.hold_reason() {
                            break End::Hold(reason);
                        }
                        if started.elapsed() > goal_timeout {
                            break End::TimedOut;
                        }
                    }
                }
            }
        });
        let timed_out = |this: &Self| Motion {
            reached: this.wait_until_reached(&goal, Duration::ZERO),
            timed_out: true,
            seconds: started.elapsed().as_secs_f64(),
            limited: false,
        };
        match end {
            End::Result(status, result) => match result.error_code {
                FollowJointTrajectoryResult::SUCCESSFUL if status == GoalStatusEnum::Succeeded => {
                    // The goal's end is reported before the joint state that shows it may arrive.
                    let reached = self.wait_until_reached(&goal, Duration::from_millis(300));
                    Ok(Motion {
                        reached,
                        timed_out: false,
                        seconds: started.elapsed().as_secs_f64(),
                        limited: false,
                    })
                }
                // The joints did not get there in time: as a time-out in the simulator, the
                // episode goes on from wherever the arm is.
                FollowJointTrajectoryResult::PATH_TOLERANCE_VIOLATED
                | FollowJointTrajectoryResult::GOAL_TOLERANCE_VIOLATED => {
                    tracing::warn!("the driver: {}", result.error_string);
                    Ok(timed_out(self))
                }
                FollowJointTrajectoryResult::SUCCESSFUL => {
                    Err(RobotError::Driver(format!("the goal ended {status:?}")))
                }
                code => Err(RobotError::Driver(format!(
                    "the driver ended the goal with error {code}: {}",
                    result.error_string
                ))),
            },
            End::Failed(e) => {
                // Whatever happened to the answer, the goal may still be running.
                self.cancel(goal_id);
                Err(RobotError::Driver(format!("waiting for the goal's result: {e}")))
            }
            End::Hold(reason) => {
                tracing::warn!("cancelling the motion: {reason}");
                self.cancel(goal_id);
                Err(reason)
            }
            End::TimedOut => {
                tracing::warn!("the motion took longer than {goal_timeout:?}: cancelling it");
                self.cancel(goal_id);
                Ok(timed_out(self))
            }
        }
    }
}

impl Ros2Robot {
    pub(super) fn wait_until_reached(&self, goal: &StretchJoints, within: Duration) -> bool {
        let deadline = Instant::now() + within;
        let goal = goal.to_array();
        loop {
            let now = self.joints().to_array();
            if (0..8).all(|k| (now[k] - goal[k]).abs() <= REACHED_TOLERANCE[k]) {
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Robot for Ros2Robot {
    fn observe(&mut self) -> Result<Observation, RobotError> {
        if let Some(stale) = self.stale_reason() {
            return Err(stale);
        }
        self.listener
            .observe(
                self.arm.kinematics(),
                self.options.pair_tolerance_ms,
                self.options.stale_after(),
            )
            .map(|(observation, _)| observation)
    }

    fn arm(&self) -> &Arm {
        &self.arm
    }
}
