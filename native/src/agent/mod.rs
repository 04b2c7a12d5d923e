//! The agent with its supervisor page, on the simulator (`saner serve`) or a Stretch over
//! ROS 2 (`saner robot --ros2`). The simulated kitchen (or a library's
//! skills) runs episodes while the link publishes what the robot sees and attends to, the
//! modules, training and the episode; the page's label requests are stored beside the
//! recordings.

mod episodes;
mod publish;
mod requests;

use crate::device::DeviceChoice;
use crate::experiment::NetworkSize;
use crate::link::{Link, LinkConfig};
use crate::robot::kinematics::IkOptions;
use crate::sim::SimConfig;
use crate::sim::task::Task;
use anyhow::{Context, bail};
use episodes::*;
use publish::*;
use requests::*;
use saner_shared::wire::keys::Stream;
use saner_shared::wire::messages::AgentStatus;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Everything the agent runs with, whichever robot it drives.
#[derive(Debug, Clone)]
pub struct AgentConfig {
    /// The link to the supervisor page (its robot name is the agent's).
    pub link: LinkConfig,
    /// Where recordings are kept and labels written.
    pub demos: PathBuf,
    /// A skill library to act with; `None` trains a fresh SANER on the expert's
    /// demonstrations first (simulator only).
    pub library: Option<PathBuf>,
    /// The tasks a fresh SANER learns, in order.
    pub tasks: Vec<Task>,
    /// Updates per task when training live.
    pub train_steps: u64,
    pub network: NetworkSize,
    /// The most points one cloud frame on the page shows.
    pub points: usize,
    /// Episodes to run, 0 for until stopped.
    pub episodes: u64,
    /// Publish synthetic clouds of this many points instead of running episodes.
    pub cloud_test: Option<usize>,
    pub sim: SimConfig,
    /// When the real robot's IK calls a target unreachable.
    pub ik: IkOptions,
    pub device: DeviceChoice,
    pub seed: u64,
    /// Where to publish the agent's state on ROS 2 ([`crate::ros2::state`]); `None` for
    /// nowhere.
    pub ros2_state: Option<crate::ros2::DdsConfig>,
    /// Record every episode as a ROS 2 bag under this folder.
    pub record: Option<PathBuf>,
}

/// What the page's commands and the agent's loop share.
#[derive(Debug, Default)]
struct Control {
    paused: AtomicBool,
    /// Shared with the ROS 2 bridge, which cancels a motion in progress when it rises.
    stopped: Arc<AtomicBool>,
    quit: AtomicBool,
    activity: Mutex<String>,
}

impl Control {
    fn set_activity(&self, what: &str) {
        if let Ok(mut a) = self.activity.lock() {
            *a = what.to_owned();
        }
    }

    /// Wait while paused or stopped; false when the agent is quitting.
    fn hold(&self) -> bool {
        while (self.paused.load(Ordering::Relaxed) || self.stopped.load(Ordering::Relaxed))
            && !self.quit.load(Ordering::Relaxed)
        {
            std::thread::sleep(Duration::from_millis(50));
        }
        !self.quit.load(Ordering::Relaxed)
    }
}

/// Which robot the agent runs on.
#[derive(Debug, Clone)]
pub enum Backend {
    /// The simulated kitchen, in process.
    Simulator,
    /// A Stretch over ROS 2: the real driver, or `saner sim serve`.
    Ros2 {
        dds: crate::ros2::DdsConfig,
        bridge: crate::ros2::bridge::BridgeOptions,
    },
}

/// The agent on the given robot until stopped (or its episodes are done).
pub fn run(args: &AgentConfig, backend: &Backend) -> anyhow::Result<()> {
    if args.tasks.is_empty() {
        bail!("--tasks needs at least one task");
    }
    let max_points = saner_shared::wire::messages::MAX_CLOUD_POINTS;
    if args.points == 0 || args.points > max_points {
        bail!("--points must be from 1 to {max_points}");
    }
    if args.cloud_test.is_some_and(|n| n == 0 || n > max_points) {
        bail!("--cloud-test must be from 1 to {max_points} points");
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let www = &args.link.www;
    if !www.join("pkg").join("saner_web.js").exists() {
        tracing::warn!(
            "{} has no built page (pkg/saner_web.js): run scripts/build-web",
            www.display()
        );
    }
    let link = Arc::new(runtime.block_on(Link::start(&args.link))?);
    println!("Saner supervisor page: {}", link.page_url());
    let control = Arc::new(Control::default());
    {
        let control = control.clone();
        ctrlc::set_handler(move || {
            control.quit.store(true, Ordering::Relaxed);
            // The ROS 2 bridge cancels the motion in progress when this rises.
            control.stopped.store(true, Ordering::Relaxed);
        })
        .context("installing the Ctrl-C handler")?;
    }
    let browser = Arc::new(Browser {
        root: args.demos.clone(),
        points: args.points,
        open: Mutex::new(None),
    });
    let requests = runtime
        .block_on(subscribe_requests(&link, &control))
        .context("subscribing to the page's requests")?;
    let request_task = runtime.spawn(serve_requests(
        link.clone(),
        browser.clone(),
        control.clone(),
        requests,
    ));
    let robot_kind = match backend {
        Backend::Simulator => "simulator",
        Backend::Ros2 { .. } => "ros2",
    };
    let status_task = runtime.spawn({
        let (link, control) = (link.clone(), control.clone());
        let robot = args.link.robot.clone();
        async move {
            let mut tick = tokio::time::interval(Duration::from_secs(1));
            loop {
                tick.tick().await;
                let status = AgentStatus {
                    agent_version: env!("CARGO_PKG_VERSION").into(),
                    robot: robot.clone(),
                    robot_kind: robot_kind.into(),
                    activity: control.activity.lock().map(|a| a.clone()).unwrap_or_default(),
                    paused: control.paused.load(Ordering::Relaxed),
                    stopped: control.stopped.load(Ordering::Relaxed),
                    refused_frames: link.stats().refused(),
                };
                if let Err(e) = link.publish_async(Stream::Status, &status).await {
                    tracing::warn!("status: {e}");
                }
            }
        }
    });
    let result = match args.cloud_test {
        Some(points) => cloud_test(points, &link, &control),
        None => match backend {
            Backend::Simulator => agent_loop(args, &link, &control),
            Backend::Ros2 { dds, bridge } => ros2_loop(args, dds, bridge, &link, &control),
        },
    };
    if let Err(e) = &result {
        tracing::error!("{e:#}");
    }
    request_task.abort();
    status_task.abort();
    runtime.block_on(async {
        let _ = request_task.await;
        let _ = status_task.await;
    });
    drop(browser);
    match Arc::try_unwrap(link) {
        Ok(link) => runtime.block_on(link.close()),
        Err(_) => tracing::warn!("the link is still in use; not closing its session"),
    }
    // Not shut down: the remote-api plugin closes each page's Zenoh session in a destructor
    // with a blocking call, which aborts the process when a runtime shutdown drops it
    // (zenoh-plugin-remote-api 1.10.2). The process exits right after.
    std::mem::forget(runtime);
    result
}
