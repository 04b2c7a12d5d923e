//! The simulated driver's services and its trajectory action, each answered on its own task
//! while the simulation runs on the serving thread.

use super::*;
use crate::ros2::topics::{self};
use crate::ros2::{DdsConfig, Ros};
use crate::sim::world::SimMotion;
use ros2_client::action::{ActionServerQosPolicies, AsyncActionServer, GoalEndStatus, GoalId};
use ros2_client::{ActionTypeName, Node, ServiceMapping, ServiceTypeName};
use saner_shared::ros::control_msgs::{
    FollowJointTrajectoryFeedback, FollowJointTrajectoryGoal, FollowJointTrajectoryResult,
};
use saner_shared::ros::std_srvs::{TriggerRequest, TriggerResponse};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::oneshot;

/// Work for the physics thread, from the action and the services.
pub(super) enum Work {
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
pub(super) struct Running {
    pub(super) points: Vec<PointTargets>,
    pub(super) next: usize,
    pub(super) motion: Option<SimMotion>,
    pub(super) done: oneshot::Sender<(GoalEndStatus, FollowJointTrajectoryResult)>,
}

pub(super) fn result(code: i32, text: impl Into<String>) -> FollowJointTrajectoryResult {
    FollowJointTrajectoryResult {
        error_code: code,
        error_string: text.into(),
    }
}

pub(super) fn trigger(success: bool, message: impl Into<String>) -> TriggerResponse {
    TriggerResponse {
        success,
        message: message.into(),
    }
}

pub(super) type TriggerServer = ros2_client::service::Server<Ros<TriggerRequest>, Ros<TriggerResponse>>;

pub(super) fn serve_trigger(
    runtime: &tokio::runtime::Runtime,
    node: &mut Node,
    dds: &DdsConfig,
    namespace: &str,
    service: &str,
    make: fn(oneshot::Sender<TriggerResponse>) -> Work,
    work: mpsc::Sender<Work>,
) -> anyhow::Result<()> {
    let qos = topics::reliable_qos(10);
    let server: TriggerServer = node
        .create_server(
            ServiceMapping::Enhanced,
            &dds.name(namespace, service)?,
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

pub(super) type TrajectoryServer = AsyncActionServer<
    Ros<FollowJointTrajectoryGoal>,
    Ros<FollowJointTrajectoryResult>,
    Ros<FollowJointTrajectoryFeedback>,
>;

pub(super) fn serve_action(
    runtime: &tokio::runtime::Runtime,
    node: &mut Node,
    dds: &DdsConfig,
    work: mpsc::Sender<Work>,
) -> anyhow::Result<()> {
    let qos = topics::reliable_qos(10);
    let server = node
        .create_action_server(
            ServiceMapping::Enhanced,
            &dds.name(topics::TRAJECTORY_ACTION.0, topics::TRAJECTORY_ACTION.1)?,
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

pub(super) async fn serve_one_goal(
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
