//! `saner serve`: the agent with its supervisor page, in the simulated kitchen.

use super::flags::{DdsFlags, SimFlags};
use crate::agent::{AgentConfig, Backend};
use crate::device::DeviceChoice;
use crate::experiment::NetworkSize;
use crate::link::LinkConfig;
use crate::sim::task::Task;
use clap::Args;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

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

    /// Record every episode as a ROS 2 bag (MCAP) under DIR, one folder each: the frames the
    /// policy saw, /saner/cloud, /saner/markers, /saner/status and /saner/action at every
    /// step, and labels.json with the task, every frame as a keyframe (pending) and the score.
    /// `saner demos list DIR` lists them; label one and train on it like a demonstration.
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,

    /// Also publish the agent's state on ROS 2, so RViz2, Foxglove and `ros2 bag record`
    /// see what the page shows: /saner/cloud (the policy's cloud with both streams'
    /// attention), /saner/markers (the MRP, the predicted end-effector pose, the gripper
    /// opening), /saner/status (modules and episode as JSON). `saner robot --ros2` always
    /// does.
    #[arg(long)]
    pub ros2_publish: bool,

    #[command(flatten)]
    pub dds: DdsFlags,

    #[command(flatten)]
    pub sim: SimFlags,

    #[arg(long, value_enum, default_value_t = DeviceChoice::Auto)]
    pub device: DeviceChoice,

    #[arg(long, default_value_t = 7)]
    pub seed: u64,
}

impl ServeArgs {
    /// The agent's settings; the sign-in's TLS identity is loaded (or made) here.
    pub fn config(&self) -> anyhow::Result<AgentConfig> {
        let www = self
            .www
            .clone()
            .or_else(|| std::env::var_os("SANER_WWW").map(PathBuf::from))
            .unwrap_or_else(|| PathBuf::from("www"));
        let mut link = LinkConfig::loopback(&self.robot, www);
        link.http = self.http;
        link.zenoh_listen = self.zenoh_listen.clone();
        link.zenoh_connect = self.zenoh_connect.clone();
        link.zenoh_listen_open = self.zenoh_listen_open;
        link.multicast_scouting = self.multicast_scouting;
        link.limits = self.access.limits();
        link.secure = self.access.secure_front(self.http)?;
        Ok(AgentConfig {
            link,
            demos: self.demos.clone(),
            library: self.library.clone(),
            tasks: self.tasks.clone(),
            train_steps: self.train_steps,
            network: self.network,
            points: self.points,
            episodes: self.episodes,
            cloud_test: self.cloud_test,
            sim: self.sim.config()?,
            ik: self.sim.ik.options(),
            device: self.device,
            seed: self.seed,
            record: self.record.clone(),
            ros2_state: if self.ros2_publish {
                Some(self.dds.config()?)
            } else {
                None
            },
        })
    }
}

pub fn run(args: &ServeArgs) -> anyhow::Result<()> {
    crate::agent::run(&args.config()?, &Backend::Simulator)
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
