//! `saner serve`: the agent with its supervisor page. The simulated kitchen (or a library's
//! skills) runs episodes while the link publishes what the robot sees and attends to, the
//! modules, training and the episode; the page's label requests are stored beside the
//! recordings.

use crate::demos_cmd::{LabelEdit, apply_label};
use crate::device::{DeviceChoice, select};
use crate::experiment::{Profile, ProfileName};
use crate::library_train::NetworkSize;
use crate::link::{Link, LinkConfig};
use crate::robot::Action;
use crate::sim::episode::{self, Policy};
use crate::sim::task::{Task, settings};
use crate::sim_cmd::SimArgs;
use crate::store::demonstrations::{self, DemoKind};
use crate::store::labels::{current_user, read_labels};
use crate::store::library;
use crate::store::recording::{Recording, read_recording, summarize};
use anyhow::{Context, bail};
use clap::Args;
use saner_shared::demo::{DemoAction, Observation};
use saner_shared::learn::{
    ContinualLearner, DemoStore, LearnerRef, ModuleScore, Networks, Saner, TaskStream,
};
use saner_shared::model::AbipVariant;
use saner_shared::pipeline::{CloudPipeline, FrameRole};
use saner_shared::rng::Rng;
use saner_shared::wire::keys::{RequestKey, Stream};
use saner_shared::wire::messages::{
    AgentStatus, CloudFrame, CloudMeta, CloudSource, Command, CommandAction, EpisodeStatus, JsonMessage,
    ModuleStatus, ModulesStatus, RecordingDetail, RecordingList, RecordingSummary, Reply, Request,
    RequestBody, Target, Thumbnail, TrainingProgress, spread_attention,
};
use std::collections::BTreeSet;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

#[derive(Debug, Args)]
pub struct ServeArgs {
    /// The robot's name in the link's keys (`saner/<robot>/…`): a-z, 0-9, '-', '_'.
    #[arg(long, default_value = "stretch")]
    pub robot: String,

    /// The page's address. Loopback by default, with no sign-in (a person at the robot's
    /// desk). Any other address reaches other machines and needs TLS and a sign-in: add users
    /// with `saner users add` first.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub http: SocketAddr,

    #[command(flatten)]
    pub access: AccessArgs,

    /// A Zenoh endpoint to listen on for other agents or a router, e.g. tcp/127.0.0.1:7448
    /// (repeatable; none by default).
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh_listen: Vec<String>,

    /// A Zenoh peer or router to connect to (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh_connect: Vec<String>,

    /// Let --zenoh-listen name an address beyond loopback. Zenoh's listeners have no
    /// sign-in or roles: anyone who reaches them may command the robot.
    #[arg(long)]
    pub zenoh_listen_open: bool,

    /// Find Zenoh peers by UDP multicast (it sends on every interface; off by default).
    #[arg(long)]
    pub multicast_scouting: bool,

    /// The page's files: index.html and pkg/, which scripts/build-web writes. Default:
    /// $SANER_WWW (the scripts set it to the clone's www/), else ./www.
    #[arg(long, value_name = "DIR")]
    pub www: Option<PathBuf>,

    /// The recordings the page lists for labelling. Without --library, the expert's
    /// demonstrations the agent learns from are written here too, unless already there.
    #[arg(long, default_value = "saner-demos")]
    pub demos: PathBuf,

    /// A skill library (`saner train --library`) to act with. Without one, the agent records
    /// the expert's demonstrations of --tasks and trains a fresh SANER on them first, live.
    #[arg(long, value_name = "DIR")]
    pub library: Option<PathBuf>,

    /// The tasks, in order: trained one after another (without --library), then the
    /// episodes cycle through them.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = Task::ALL)]
    pub tasks: Vec<Task>,

    /// Timesteps per task of the live training (4 per update).
    #[arg(long, default_value_t = 80)]
    pub train_steps: u64,

    /// Network widths of the live training: about a tenth of the paper's by default, so
    /// that it trains in seconds on a CPU.
    #[arg(long, value_enum, default_value_t = NetworkSize::Small)]
    pub network: NetworkSize,

    /// The most points of a cloud sent to the page.
    #[arg(long, default_value_t = 20_000)]
    pub points: usize,

    /// Episodes to run, then exit (0: until Ctrl-C).
    #[arg(long, default_value_t = 0)]
    pub episodes: u64,

    /// Instead of running the robot, publish a synthetic cloud of this many points 30 times
    /// a second (a slowly turning kitchen-sized block), to measure the page's frame rate and
    /// latency (scripts/bench-page).
    #[arg(long, value_name = "POINTS")]
    pub cloud_test: Option<usize>,

    #[command(flatten)]
    pub sim: SimArgs,

    #[arg(long, value_enum, default_value_t = DeviceChoice::Auto)]
    pub device: DeviceChoice,

    #[arg(long, default_value_t = 7)]
    pub seed: u64,
}

/// Who may reach the supervisor page, and how much a page may ask.
#[derive(Debug, Args)]
#[command(next_help_heading = "Supervisor access")]
pub struct AccessArgs {
    /// Require a sign-in, over TLS, on loopback too. Always on for any other --http address.
    #[arg(long)]
    pub login: bool,

    /// The users who may sign in (`saner users add`). Default: $SANER_CONFIG_DIR/users.json,
    /// else $XDG_CONFIG_HOME/saner/users.json, else ~/.config/saner/users.json.
    #[arg(long, value_name = "FILE")]
    pub users: Option<PathBuf>,

    /// The TLS certificate chain, PEM (implies --login). Without it, a self-signed pair is
    /// generated on the first start beside the users file, and its SHA-256 fingerprint is
    /// printed at every start: compare it with what the browser shows.
    #[arg(long, value_name = "FILE", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,

    /// The TLS certificate's private key, PEM.
    #[arg(long, value_name = "FILE", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,

    /// Frames one page may send per second, twice as many in a burst; over it they are
    /// refused. An operator's stop is never counted.
    #[arg(long, default_value_t = 50)]
    pub max_messages_per_second: u32,

    /// Pages linked at once; more are refused until one closes. The last quarter is kept
    /// for operators, and one signed-in user may hold at most 8.
    #[arg(long, default_value_t = 32)]
    pub max_pages: u64,
}

impl AccessArgs {
    /// The front's TLS and sign-in, when `http` or the flags need them.
    pub fn secure_front(&self, http: SocketAddr) -> anyhow::Result<Option<crate::link::SecureFront>> {
        use crate::link::{tls, users};
        if !(self.login || self.tls_cert.is_some() || !http.ip().is_loopback()) {
            return Ok(None);
        }
        let users = users::users_path(self.users.as_deref());
        // Before any certificate is made: an agent nobody can sign in to does not start.
        if users::Users::load(&users)?.users.is_empty() {
            return Err(crate::link::LinkError::NoUsers { path: users }.into());
        }
        let tls = match (&self.tls_cert, &self.tls_key) {
            (Some(cert), Some(key)) => tls::load(cert, key)?,
            _ => {
                let dir = users
                    .parent()
                    .filter(|p| !p.as_os_str().is_empty())
                    .map_or_else(|| PathBuf::from("."), Path::to_owned);
                let mut names = vec!["localhost".to_owned(), "127.0.0.1".to_owned()];
                if !http.ip().is_unspecified() && !http.ip().is_loopback() {
                    names.push(http.ip().to_string());
                }
                if let Ok(host) = std::fs::read_to_string("/etc/hostname") {
                    let host = host.trim();
                    if !host.is_empty()
                        && host
                            .bytes()
                            .all(|b| b.is_ascii_alphanumeric() || b"-.".contains(&b))
                    {
                        names.push(host.to_owned());
                    }
                }
                let identity = tls::load_or_generate(&dir, &names)?;
                if identity.generated {
                    println!(
                        "Generated a self-signed TLS certificate for {} in {}",
                        names.join(", "),
                        identity.cert_path.display()
                    );
                }
                identity
            }
        };
        println!(
            "TLS certificate {} SHA-256 fingerprint: {}",
            tls.cert_path.display(),
            tls.fingerprint
        );
        Ok(Some(crate::link::SecureFront { users, tls }))
    }

    pub fn limits(&self) -> crate::link::FrontLimits {
        crate::link::FrontLimits {
            messages_per_second: self.max_messages_per_second,
            max_links: self.max_pages,
            ..crate::link::FrontLimits::default()
        }
    }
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

/// Wall-clock nanoseconds since 1970 (0 for a clock before it).
pub(crate) fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// Points and their colours, for the page.
type DisplayCloud = (Vec<[f32; 3]>, Vec<[u8; 3]>);

/// The display cloud of one observation: the whole view to 3.5 m on a 1 cm grid, at most
/// `max_points` of it, in the base frame.
fn display_cloud(
    observation: &Observation,
    max_points: usize,
    rng: &mut Rng,
) -> anyhow::Result<DisplayCloud> {
    let mut pipeline = CloudPipeline::default();
    pipeline.depth_range.max_m = 3.5;
    let (cloud, _) = pipeline.frame_cloud(
        &observation.image()?,
        &observation.intrinsics,
        &observation.base_from_camera,
        FrameRole::Current,
        rng,
    )?;
    let mut positions = cloud.positions().to_vec();
    let mut colours = cloud.colors().to_vec();
    // A partial Fisher-Yates shuffle keeps a uniform subset.
    if positions.len() > max_points {
        for i in 0..max_points {
            let j = i + (rng.next_u64() % (positions.len() - i) as u64) as usize;
            positions.swap(i, j);
            colours.swap(i, j);
        }
        positions.truncate(max_points);
        colours.truncate(max_points);
    }
    Ok((positions, colours))
}

/// A `width`-pixel-wide colour thumbnail of an observation (nearest pixel).
fn thumbnail(observation: &Observation, width: usize) -> Option<Thumbnail> {
    let (w, h) = (observation.width, observation.height);
    if w == 0 || h == 0 || w.checked_mul(h).and_then(|n| n.checked_mul(3)) != Some(observation.rgb.len()) {
        return None;
    }
    let tw = width.min(w);
    let th = (h * tw / w).max(1);
    let mut rgb = Vec::with_capacity(tw * th * 3);
    for y in 0..th {
        for x in 0..tw {
            let (sx, sy) = (x * w / tw, y * h / th);
            let i = (sy * w + sx) * 3;
            rgb.extend_from_slice(&observation.rgb[i..i + 3]);
        }
    }
    Some(Thumbnail {
        width: u16::try_from(tw).ok()?,
        height: u16::try_from(th).ok()?,
        rgb,
    })
}

fn single_policy(buffer_frames: usize) -> ModuleStatus {
    ModuleStatus {
        index: 0,
        name: "policy".into(),
        score: None,
        uncertainty: None,
        lower: None,
        upper: None,
        active: true,
        frozen: false,
        buffer_frames,
    }
}

/// The modules as the page shows them.
fn modules_status(
    learner: &dyn ContinualLearner,
    active: Option<usize>,
    scores: &[ModuleScore],
) -> ModulesStatus {
    let score_of = |i: usize| scores.iter().find(|s| s.module == i);
    let modules = match learner.state() {
        LearnerRef::Saner(s) => s
            .modules
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let sc = score_of(i);
                ModuleStatus {
                    index: i,
                    name: format!("module-{i}"),
                    score: sc.map(|s| s.score),
                    uncertainty: sc.map(|s| s.uncertainty),
                    lower: sc.map(|s| s.score - s.uncertainty),
                    upper: sc.map(|s| s.score + s.uncertainty),
                    active: active.or(s.state.active) == Some(i),
                    frozen: m.frozen,
                    buffer_frames: m.replay.len(),
                }
            })
            .collect(),
        // One network for every task: shown as one module that is always active.
        LearnerRef::Clear(c) => vec![single_policy(c.replay.len())],
        LearnerRef::Ewc(_) => vec![single_policy(0)],
    };
    ModulesStatus {
        method: learner.method().name().to_owned(),
        timesteps: learner.timesteps(),
        modules,
    }
}

/// The task whose frames fill most of a SANER module's replay: the agent's guess at the
/// skill the module holds.
fn task_guess(learner: &dyn ContinualLearner, module: usize, demo_tasks: &[String]) -> Option<String> {
    let LearnerRef::Saner(s) = learner.state() else {
        // One network for every task: no module to guess from.
        return None;
    };
    let mut counts = std::collections::BTreeMap::<&str, usize>::new();
    for f in s.modules.get(module)?.replay.items() {
        if let Some(t) = demo_tasks.get(f.demo as usize) {
            *counts.entry(t.as_str()).or_default() += 1;
        }
    }
    counts
        .into_iter()
        .max_by_key(|(_, n)| *n)
        .map(|(t, _)| t.to_owned())
}

/// The learner acting in an episode, publishing every step.
struct PublishingPolicy<'a> {
    learner: &'a mut dyn ContinualLearner,
    link: &'a Link,
    control: &'a Control,
    rng: Rng,
    module: Option<usize>,
    scores: Vec<ModuleScore>,
    episode: EpisodeStatus,
    points: usize,
    sequence: &'a AtomicU64,
    demo_tasks: &'a [String],
}

impl Policy for PublishingPolicy<'_> {
    fn act(&mut self, context: &Observation, current: &Observation) -> anyhow::Result<Action> {
        if !self.control.hold() {
            bail!("the agent is shutting down");
        }
        if self.module.is_none() {
            let (module, scores) = self.learner.begin_episode(context, &mut self.rng)?;
            self.module = Some(module);
            self.scores = scores;
            self.episode.module = module;
            self.episode.task_guess = task_guess(&*self.learner, module, self.demo_tasks);
            let status = modules_status(&*self.learner, Some(module), &self.scores);
            self.link.publish(Stream::Modules, &status)?;
        }
        let decision = self.learner.act(context, current, &mut self.rng)?;
        let d = &decision.decision;
        let (points, colours) = display_cloud(current, self.points, &mut self.rng)?;
        let radius = 0.03;
        let mrp_attention =
            (!d.mrp_attention.is_empty()).then(|| spread_attention(&points, &d.mrp_attention, radius));
        let action_attention = spread_attention(&points, &d.action_attention, radius);
        let a: DemoAction = d.action;
        let target = crate::robot::action_pose(&a).ok().map(|pose| {
            // The gripper approaches along its z axis.
            let z = pose.rotation * nalgebra::Vector3::z();
            Target {
                position: a.position,
                direction: [z.x as f32, z.y as f32, z.z as f32],
            }
        });
        let sequence = self.sequence.fetch_add(1, Ordering::Relaxed);
        let frame = CloudFrame::build(
            CloudMeta {
                source: CloudSource::Live,
                sequence,
                stamp_ns: unix_ns(),
                sent_unix_ns: unix_ns(),
                frame_id: "base_link".into(),
                mrp: Some(d.mrp),
                target,
                gripper: a.gripper,
                completion: a.completion,
                thumbnail: None,
            },
            &points,
            &colours,
            mrp_attention.as_deref(),
            Some(&action_attention),
        )?;
        self.link.publish_cloud(Stream::Cloud, &frame)?;
        let finite = a
            .position
            .iter()
            .chain(&a.quaternion)
            .chain([&a.gripper, &a.completion])
            .all(|v| v.is_finite());
        // JSON has no NaN: a non-finite action is not published (the robot refuses it anyway).
        if finite {
            self.link.publish(
                Stream::Action,
                &saner_shared::wire::messages::ActionMessage {
                    sequence,
                    module: decision.module,
                    position: a.position,
                    quaternion: a.quaternion,
                    gripper: a.gripper,
                    completion: a.completion,
                },
            )?;
        }
        self.episode.step += 1;
        self.episode.completion = if a.completion.is_finite() {
            a.completion
        } else {
            0.0
        };
        self.link.publish(Stream::Episode, &self.episode)?;
        Ok(a)
    }
}

/// The recordings under the demos folder, by name (their path below it).
fn recordings(root: &Path) -> anyhow::Result<Vec<(String, PathBuf)>> {
    if !root.exists() {
        return Ok(Vec::new());
    }
    Ok(demonstrations::find(root)?
        .into_iter()
        .filter(|(_, k)| *k == DemoKind::Recording)
        .filter_map(|(p, _)| {
            let name = p.strip_prefix(root).ok()?.to_string_lossy().into_owned();
            Some((name, p))
        })
        .collect())
}

fn recording_list(root: &Path) -> anyhow::Result<RecordingList> {
    let mut list = Vec::new();
    let mut tasks: BTreeSet<String> = Task::ALL.iter().map(|t| t.to_string()).collect();
    for (name, path) in recordings(root)? {
        let summary = summarize(&path)?;
        let labels = read_labels(&path)?;
        if let Some(t) = labels.as_ref().and_then(|l| l.task.clone()) {
            tasks.insert(t);
        }
        list.push(RecordingSummary {
            name,
            task: labels.as_ref().and_then(|l| l.task.clone()),
            frames: summary.frame_count as usize,
            keyframes: labels
                .as_ref()
                .filter(|l| !l.keyframes.is_empty())
                .map_or(summary.keyframe_marks.len(), |l| l.keyframes.len()),
            verdict: labels.map(|l| l.verdict).unwrap_or_default(),
        });
    }
    Ok(RecordingList {
        recordings: list,
        tasks: tasks.into_iter().collect(),
    })
}

/// The page's requests against the recordings.
struct Browser {
    root: PathBuf,
    points: usize,
    open: Mutex<Option<(String, Recording)>>,
}

impl Browser {
    fn path_of(&self, name: &str) -> anyhow::Result<PathBuf> {
        recordings(&self.root)?
            .into_iter()
            .find(|(n, _)| n == name)
            .map(|(_, p)| p)
            .with_context(|| format!("no recording named {name:?} in {}", self.root.display()))
    }

    fn detail(&self, name: &str) -> anyhow::Result<RecordingDetail> {
        let path = self.path_of(name)?;
        let recording = read_recording(&path)?;
        let labels = read_labels(&path)?;
        let detail = RecordingDetail {
            name: name.to_owned(),
            frame_stamps: recording.frames.iter().map(|f| f.stamp_ns).collect(),
            task: labels.as_ref().and_then(|l| l.task.clone()),
            keyframes: labels
                .as_ref()
                .filter(|l| !l.keyframes.is_empty())
                .map_or_else(|| recording.keyframe_marks.clone(), |l| l.keyframes.clone()),
            verdict: labels.as_ref().map(|l| l.verdict).unwrap_or_default(),
            history: labels.map(|l| l.history).unwrap_or_default(),
        };
        if let Ok(mut open) = self.open.lock() {
            *open = Some((name.to_owned(), recording));
        }
        Ok(detail)
    }

    fn frame(&self, name: &str, index: u32, rng: &mut Rng) -> anyhow::Result<CloudFrame> {
        let needs_read = self
            .open
            .lock()
            .map(|o| o.as_ref().map(|(n, _)| n.as_str()) != Some(name))
            .unwrap_or(true);
        if needs_read {
            self.detail(name)?;
        }
        let open = self
            .open
            .lock()
            .map_err(|_| anyhow::anyhow!("the recording cache is poisoned"))?;
        let (_, recording) = open.as_ref().context("no recording open")?;
        let frames = recording.frames.len();
        let frame = recording
            .frames
            .get(index as usize)
            .with_context(|| format!("{name} has {frames} frames; there is no frame {index}"))?;
        let (points, colours) = display_cloud(&frame.observation, self.points, rng)?;
        Ok(CloudFrame::build(
            CloudMeta {
                source: CloudSource::Recording {
                    name: name.to_owned(),
                    index,
                    frames: frames as u32,
                },
                sequence: u64::from(index),
                stamp_ns: frame.stamp_ns,
                sent_unix_ns: unix_ns(),
                frame_id: "base_link".into(),
                mrp: None,
                target: None,
                gripper: frame.observation.gripper,
                completion: 0.0,
                thumbnail: thumbnail(&frame.observation, 160),
            },
            &points,
            &colours,
            None,
            None,
        )?)
    }

    /// Handle one request; what it publishes goes through `link`.
    fn handle(&self, link: &Link, request: &Request, rng: &mut Rng) -> anyhow::Result<()> {
        match &request.body {
            RequestBody::ListRecordings => link.publish(Stream::Recordings, &recording_list(&self.root)?)?,
            RequestBody::OpenRecording { name } => link.publish(Stream::Recording, &self.detail(name)?)?,
            RequestBody::Frame { name, index } => {
                link.publish_cloud(Stream::RecordingFrame, &self.frame(name, *index, rng)?)?
            }
            RequestBody::Label {
                name,
                task,
                mark,
                unmark,
                verdict,
                by,
            } => {
                let path = self.path_of(name)?;
                let edit = LabelEdit {
                    task: task.clone(),
                    mark: mark.clone(),
                    unmark: unmark.clone(),
                    verdict: *verdict,
                };
                let by = by
                    .clone()
                    .unwrap_or_else(|| format!("{} via page", current_user()));
                apply_label(&path, &edit, &by)?;
                tracing::info!(recording = name.as_str(), by = by.as_str(), "labels stored");
                link.publish(Stream::Recording, &self.detail(name)?)?;
                link.publish(Stream::Recordings, &recording_list(&self.root)?)?;
            }
        }
        Ok(())
    }
}

/// The request subscriptions, declared before the robot moves: an agent the page cannot stop
/// must not start.
struct Requests {
    _subscribers: Vec<crate::link::RequestSubscriber>,
    browse: tokio::sync::mpsc::Receiver<zenoh::sample::Sample>,
    label: tokio::sync::mpsc::Receiver<zenoh::sample::Sample>,
    run: tokio::sync::mpsc::Receiver<zenoh::sample::Sample>,
    stops: tokio::sync::mpsc::Receiver<zenoh::sample::Sample>,
}

async fn subscribe_requests(link: &Link, control: &Arc<Control>) -> anyhow::Result<Requests> {
    let (browse_sub, browse) = link.subscribe(RequestKey::Browse, 16).await?;
    let (label_sub, label) = link.subscribe(RequestKey::Label, 16).await?;
    let (run_sub, run) = link.subscribe(RequestKey::Run, 16).await?;
    let (stop_tx, stops) = tokio::sync::mpsc::channel(16);
    let stop_control = control.clone();
    // A stop takes effect in Zenoh's delivery itself, whatever its body says (the page may be
    // older or newer) and however busy the request loop is; only its reply waits.
    let stop_sub = link
        .subscribe_with(RequestKey::Stop, move |sample| {
            stop_control.stopped.store(true, Ordering::Relaxed);
            let _ = stop_tx.try_send(sample);
        })
        .await?;
    Ok(Requests {
        _subscribers: vec![browse_sub, label_sub, run_sub, stop_sub],
        browse,
        label,
        run,
        stops,
    })
}

/// Answer the page's requests and commands until the runtime ends.
async fn serve_requests(
    link: Arc<Link>,
    browser: Arc<Browser>,
    control: Arc<Control>,
    mut requests: Requests,
) {
    let mut rng = Rng::seed_from_u64(0x5e12e);
    loop {
        tokio::select! {
            Some(s) = requests.stops.recv() => {
                tracing::warn!("stop requested from the page");
                if let Ok(c) = Command::decode(&s.payload().to_bytes()) {
                    reply(&link, c.id, None).await;
                }
            }
            Some(s) = requests.browse.recv() => {
                handle_request(&link, &browser, &s.payload().to_bytes(), &mut rng).await;
            }
            Some(s) = requests.label.recv() => {
                handle_request(&link, &browser, &s.payload().to_bytes(), &mut rng).await;
            }
            Some(s) = requests.run.recv() => {
                match Command::decode(&s.payload().to_bytes()) {
                    Ok(c) => {
                        match c.action {
                            CommandAction::Stop => control.stopped.store(true, Ordering::Relaxed),
                            CommandAction::Pause => control.paused.store(true, Ordering::Relaxed),
                            CommandAction::Resume => {
                                control.paused.store(false, Ordering::Relaxed);
                                control.stopped.store(false, Ordering::Relaxed);
                            }
                        }
                        tracing::info!(?c.action, "command from the page");
                        reply(&link, c.id, None).await;
                    }
                    Err(e) => tracing::warn!("refused a command: {e}"),
                }
            }
            else => break,
        }
    }
}

/// Answer request `id` on the reply key.
async fn reply(link: &Link, id: u64, error: Option<String>) {
    if let Err(e) = link.publish_async(Stream::Reply, &Reply { id, error }).await {
        tracing::warn!("replying to request {id}: {e}");
    }
}

async fn handle_request(link: &Arc<Link>, browser: &Arc<Browser>, payload: &[u8], rng: &mut Rng) {
    let request = match Request::decode(payload) {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!("refused a request from the page: {e}");
            return;
        }
    };
    let (link2, browser2, mut rng2) = (link.clone(), browser.clone(), rng.fork(request.id));
    let r2 = request.clone();
    let result = tokio::task::spawn_blocking(move || browser2.handle(&link2, &r2, &mut rng2)).await;
    let error = match result {
        Ok(Ok(())) => None,
        Ok(Err(e)) => Some(format!("{e:#}")),
        Err(e) => Some(format!("the request's task failed: {e}")),
    };
    if let Some(e) = &error {
        tracing::warn!(id = request.id, "request refused: {e}");
    }
    reply(link, request.id, error).await;
}

/// Which robot the agent runs on.
#[derive(Debug, Clone)]
pub enum Backend {
    /// The simulated kitchen, in process.
    Simulator,
    /// A Stretch over ROS 2: the real driver, or `saner sim serve`.
    Ros2 {
        dds: crate::ros2::DdsArgs,
        bridge: crate::ros2::bridge::BridgeOptions,
    },
}

pub fn run(args: &ServeArgs) -> anyhow::Result<()> {
    run_on(args, &Backend::Simulator)
}

/// `saner serve` on the given robot.
pub fn run_on(args: &ServeArgs, backend: &Backend) -> anyhow::Result<()> {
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
    let www = args
        .www
        .clone()
        .or_else(|| std::env::var_os("SANER_WWW").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from("www"));
    let mut config = LinkConfig::loopback(&args.robot, www.clone());
    config.http = args.http;
    config.zenoh_listen = args.zenoh_listen.clone();
    config.zenoh_connect = args.zenoh_connect.clone();
    config.zenoh_listen_open = args.zenoh_listen_open;
    config.multicast_scouting = args.multicast_scouting;
    config.limits = args.access.limits();
    config.secure = args.access.secure_front(args.http)?;
    if !www.join("pkg").join("saner_web.js").exists() {
        tracing::warn!(
            "{} has no built page (pkg/saner_web.js): run scripts/build-web",
            www.display()
        );
    }
    let link = Arc::new(runtime.block_on(Link::start(&config))?);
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
        let robot = args.robot.clone();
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

/// The page's episode status before the first step; `n` is the keyframe count of the
/// stopping rule.
fn starting_episode(episode: u64, setting: String, n: usize) -> EpisodeStatus {
    EpisodeStatus {
        episode,
        task_guess: None,
        setting: Some(setting),
        module: 0,
        step: 0,
        max_steps: 2 * n + 1,
        completion: 0.0,
        score: None,
        end: None,
    }
}

/// A skill library to act with: its learner, its demonstrations' tasks, and the keyframe
/// count of the episodes' stopping rule.
fn load_skills(
    dir: &Path,
    device: &burn::prelude::Device,
    control: &Control,
) -> anyhow::Result<(Box<dyn ContinualLearner>, Vec<String>, usize)> {
    control.set_activity("loading the skill library");
    let loaded = library::load_library(dir, device).with_context(|| format!("loading {}", dir.display()))?;
    let tasks = loaded.demonstrations.iter().map(|d| d.task.clone()).collect();
    let keyframes = loaded.demonstrations.first().map_or(10, |d| d.keyframes);
    Ok((loaded.learner, tasks, keyframes))
}

fn agent_loop(args: &ServeArgs, link: &Link, control: &Control) -> anyhow::Result<()> {
    let urdf = crate::sim::load_urdf(args.sim.urdf.as_deref())?;
    let selected = select(args.device)?;
    let device = selected.device.clone().autodiff();
    // The live agent trains while a supervisor watches the page: it keeps the coarse 6 cm /
    // 12 cm clouds the quick profile had before the main job moved to 3 cm, so an update
    // stays near 0.2 s on two cores and the page keeps up.
    let profile = Profile {
        current_voxel: 0.06,
        context_voxel: 0.12,
        ..Profile::named(ProfileName::Quick)
    };
    let (mut learner, demo_tasks, keyframes): (Box<dyn ContinualLearner>, Vec<String>, usize) =
        match &args.library {
            Some(dir) => load_skills(dir, &device, control)?,
            None => train_live(args, link, control, &urdf, &profile, &device)?,
        };
    let sequence = AtomicU64::new(0);
    let mut episode = 0u64;
    loop {
        if control.quit.load(Ordering::Relaxed) || (args.episodes > 0 && episode >= args.episodes) {
            break;
        }
        let task = args.tasks[(episode as usize) % args.tasks.len()];
        let in_distribution: Vec<_> = settings(task).into_iter().filter(|s| s.in_distribution).collect();
        let setting = in_distribution[(episode as usize / args.tasks.len()) % in_distribution.len()]
            .trial(episode as usize);
        control.set_activity(&format!("episode {episode}: {task} in {}", setting.name));
        let mut world = episode::simulate(&urdf, &setting, args.sim.options(setting.seed)?)?;
        let n = keyframes.max(2);
        let mut policy = PublishingPolicy {
            learner: &mut *learner,
            link,
            control,
            rng: Rng::seed_from_u64(args.seed ^ setting.seed),
            module: None,
            scores: Vec::new(),
            episode: starting_episode(episode, format!("{task} {}", setting.name), n),
            points: args.points,
            sequence: &sequence,
            demo_tasks: &demo_tasks,
        };
        let report = episode::run_episode(&mut world, &setting, keyframes, &mut policy);
        let mut status = policy.episode.clone();
        match report {
            Ok(r) => {
                status.score = Some(r.score);
                status.end = Some(
                    serde_json::to_value(r.end)?
                        .as_str()
                        .unwrap_or("ended")
                        .to_owned(),
                );
                tracing::info!(episode, %task, setting = setting.name, score = r.score, end = ?r.end, "episode");
            }
            Err(e) if control.quit.load(Ordering::Relaxed) => {
                tracing::info!("episode {episode} ended by Ctrl-C: {e}");
                status.end = Some("stopped".into());
            }
            Err(e) => return Err(anyhow::Error::new(e).context(format!("episode {episode}"))),
        }
        link.publish(Stream::Episode, &status)?;
        episode += 1;
    }
    control.set_activity("finished");
    Ok(())
}

/// Episodes on a Stretch over ROS 2, with a skill library: each begins where the robot
/// stands (a person sets the scene; `saner sim serve` is reset to its setting) and ends by
/// the same rule as in the simulator.
fn ros2_loop(
    args: &ServeArgs,
    dds: &crate::ros2::DdsArgs,
    bridge: &crate::ros2::bridge::BridgeOptions,
    link: &Link,
    control: &Control,
) -> anyhow::Result<()> {
    let Some(dir) = &args.library else {
        bail!(
            "on a real robot the agent acts with a trained skill library: pass --library DIR (saner train writes one)"
        );
    };
    let urdf = crate::sim::load_urdf(args.sim.urdf.as_deref())?;
    let selected = select(args.device)?;
    let device = selected.device.clone().autodiff();
    let (mut learner, demo_tasks, keyframes) = load_skills(dir, &device, control)?;
    control.set_activity("connecting to the robot over ROS 2");
    let mut robot =
        crate::ros2::bridge::Ros2Robot::connect(dds, &urdf, bridge.clone(), control.stopped.clone())?
            .with_ik(args.sim.options(args.seed)?.ik);
    let sequence = AtomicU64::new(0);
    let mut episode = 0u64;
    while !(control.quit.load(Ordering::Relaxed) || (args.episodes > 0 && episode >= args.episodes)) {
        if episode > 0 && robot.sim_reset() {
            tracing::info!("the simulator was reset for episode {episode}");
        }
        control.set_activity(&format!("episode {episode} on the robot"));
        let n = keyframes.max(2);
        let mut policy = PublishingPolicy {
            learner: &mut *learner,
            link,
            control,
            rng: Rng::seed_from_u64(args.seed ^ episode),
            module: None,
            scores: Vec::new(),
            episode: starting_episode(episode, "live".into(), n),
            points: args.points,
            sequence: &sequence,
            demo_tasks: &demo_tasks,
        };
        let outcome = episode::run_steps(&mut robot, keyframes, &mut policy);
        let mut status = policy.episode.clone();
        if let Err(episode::EpisodeError::Robot(
            e @ (crate::robot::RobotError::Stale(_) | crate::robot::RobotError::Observation(_)),
        )) = &outcome
        {
            // No camera, no episode: wait for the robot instead of using the episodes up.
            tracing::warn!("episode {episode} waits for the robot: {e}");
            control.set_activity(&format!("waiting for the robot: {e}"));
            for _ in 0..10 {
                if control.quit.load(Ordering::Relaxed) {
                    break;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            continue;
        }
        match outcome {
            Ok((steps, end)) => {
                status.score = robot.sim_score();
                status.end = Some(serde_json::to_value(end)?.as_str().unwrap_or("ended").to_owned());
                tracing::info!(episode, steps, end = ?end, score = ?status.score, "episode");
            }
            Err(e) if control.quit.load(Ordering::Relaxed) => {
                tracing::info!("episode {episode} ended by Ctrl-C: {e}");
                status.end = Some("stopped".into());
            }
            Err(episode::EpisodeError::Robot(crate::robot::RobotError::Stopped(reason))) => {
                tracing::info!("episode {episode} stopped: {reason}");
                status.end = Some("stopped".into());
            }
            // A failed motion ends the episode, not the agent.
            Err(e) => {
                tracing::warn!("episode {episode}: {e}");
                status.end = Some(format!("error: {e}"));
            }
        }
        link.publish(Stream::Episode, &status)?;
        episode += 1;
    }
    control.set_activity("finished");
    Ok(())
}

/// Record the expert's demonstrations of each task (writing them as recordings for the page
/// when the demos folder lacks them) and train a fresh SANER on them in order, publishing
/// every update.
fn train_live(
    args: &ServeArgs,
    link: &Link,
    control: &Control,
    urdf: &crate::robot::urdf::Urdf,
    profile: &Profile,
    device: &burn::prelude::Device,
) -> anyhow::Result<(Box<dyn ContinualLearner>, Vec<String>, usize)> {
    let mut store = DemoStore::new();
    let mut demo_tasks = Vec::new();
    let mut per_task = Vec::new();
    let mut keyframes = 2;
    for &task in &args.tasks {
        let mut ids = Vec::new();
        for s in settings(task).into_iter().filter(|s| s.in_distribution) {
            control.set_activity(&format!("recording the expert: {task} in {}", s.name));
            let demo = episode::record_demonstration(urdf, &s, args.sim.options(s.seed)?)
                .with_context(|| format!("recording {task} in {}", s.name))?;
            let dir = args.demos.join(format!("{task}-{}", s.name));
            if !dir.exists() {
                std::fs::create_dir_all(&args.demos)
                    .with_context(|| format!("creating {}", args.demos.display()))?;
                demonstrations::write_recorded(
                    &dir,
                    &demo,
                    saner_shared::labels::Verdict::Accepted,
                    "recorded by the scripted expert",
                )?;
            }
            keyframes = keyframes.max(demo.keyframes.len());
            ids.push(store.add(demo)?);
            demo_tasks.push(task.to_string());
        }
        per_task.push(ids);
    }
    link.publish(Stream::Recordings, &recording_list(&args.demos)?)?;
    let networks = match args.network {
        NetworkSize::Paper => Networks::paper(AbipVariant::Full, args.seed),
        NetworkSize::Small => Networks::small(AbipVariant::Full, args.seed),
    };
    let mut learner: Box<dyn ContinualLearner> = Box::new(Saner::new(
        profile.saner_config(),
        profile.learner_settings(),
        networks,
        device,
    ));
    let mut rng = Rng::seed_from_u64(args.seed);
    let started = Instant::now();
    for (index, (ids, &task)) in per_task.iter().zip(&args.tasks).enumerate() {
        let mut stream = TaskStream::new(ids.clone(), args.seed ^ ((index as u64) << 20));
        let mut done = 0;
        while done < args.train_steps {
            if !control.hold() {
                bail!("stopped while training");
            }
            control.set_activity(&format!("training {task}: {done}/{} timesteps", args.train_steps));
            let frames = stream.next_batch(&store, 4)?;
            let report = learner.train(&store, &frames, &mut rng)?;
            done += frames.len() as u64;
            link.publish(
                Stream::Training,
                &TrainingProgress {
                    timesteps: report.timesteps,
                    task_index: index,
                    tasks: args.tasks.len(),
                    task: Some(task.to_string()),
                    module: report.module,
                    // A diverged loss is shown as missing rather than breaking the message.
                    policy_loss: report.policy.map(|p| p.total).filter(|l| l.is_finite()),
                    critic_loss: report.critic.map(|c| c.total).filter(|l| l.is_finite()),
                },
            )?;
            link.publish(
                Stream::Modules,
                &modules_status(&*learner, Some(report.module), &[]),
            )?;
        }
    }
    tracing::info!(
        seconds = started.elapsed().as_secs_f64(),
        modules = learner.module_count(),
        "live training done"
    );
    Ok((learner, demo_tasks, keyframes))
}

/// `--cloud-test`: synthetic clouds at 30 Hz until Ctrl-C.
fn cloud_test(points: usize, link: &Link, control: &Control) -> anyhow::Result<()> {
    control.set_activity(&format!("cloud test: {points} points at 30 Hz"));
    let period = Duration::from_secs_f64(1.0 / 30.0);
    let mut next = Instant::now();
    let mut sequence = 0u64;
    while !control.quit.load(Ordering::Relaxed) {
        let angle = sequence as f32 * 0.02;
        let (sa, ca) = angle.sin_cos();
        let mut positions = Vec::with_capacity(points);
        let mut colours = Vec::with_capacity(points);
        let mut weights = Vec::with_capacity(points);
        for i in 0..points {
            let t = i as f32 * 0.618_034;
            let (x, y, z) = ((t % 1.0) - 0.5, (t * 7.0 % 1.0) - 0.5, t * 13.0 % 1.0);
            positions.push([1.0 + x * ca - y * sa, x * sa + y * ca, z]);
            colours.push([
                (x * 255.0 + 128.0) as u8,
                (y * 255.0 + 128.0) as u8,
                (z * 255.0) as u8,
            ]);
            weights.push(z);
        }
        let frame = CloudFrame::build(
            CloudMeta {
                source: CloudSource::Live,
                sequence,
                stamp_ns: unix_ns(),
                sent_unix_ns: unix_ns(),
                frame_id: "base_link".into(),
                mrp: Some([1.0, 0.0, 0.5]),
                target: None,
                gripper: 0.0,
                completion: 0.0,
                thumbnail: None,
            },
            &positions,
            &colours,
            Some(&weights),
            Some(&weights),
        )?;
        link.publish_cloud(Stream::Cloud, &frame)?;
        sequence += 1;
        next += period;
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        } else {
            next = Instant::now();
        }
    }
    Ok(())
}
