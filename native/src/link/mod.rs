//! The link to supervisors' pages: one Zenoh runtime with the remote-api plugin embedded, and
//! the agent's own HTTP front that serves the page and forwards its WebSocket to the plugin.
//!
//! ```text
//!  page (wasm) ──ws://HOST/link──▶ front (this module) ──ws://127.0.0.1:P──▶ remote-api plugin
//!                 GET / , /pkg/*   checks every frame                        │ same routing core
//!                                  with saner-shared's codec           agent's Zenoh session
//! ```
//!
//! The plugin's WebSocket binds loopback on a port of its own that only the front uses, so
//! the front is the one address a supervisor needs and the one place that sees every frame.
//! Zenoh's own listeners (for a second agent or a router elsewhere) are options; multicast
//! scouting is off unless asked for.

mod front;

pub use front::{FrontStats, STATIC_CONTENT_TYPES};

use saner_shared::wire::WireError;
use saner_shared::wire::keys::{RequestKey, RobotKeys, Stream};
use saner_shared::wire::messages::{CloudFrame, JsonMessage};
use std::net::{Ipv4Addr, SocketAddr, TcpListener as StdListener};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::internal::plugins::PluginsManager;
use zenoh::internal::runtime::RuntimeBuilder;

/// A request subscriber; dropping it undeclares it.
pub type RequestSubscriber = zenoh::pubsub::Subscriber<()>;

/// Why the link could not start or publish.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("Zenoh configuration {key}: {why}")]
    Config { key: String, why: String },
    #[error("starting Zenoh: {0}")]
    Zenoh(String),
    #[error("the page's HTTP address {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("the remote-api plugin did not open its WebSocket on {addr} within 10 s")]
    PluginNotListening { addr: SocketAddr },
    #[error(transparent)]
    Wire(#[from] WireError),
    #[error("publishing on {key}: {why}")]
    Publish { key: String, why: String },
}

/// Where the link listens and whom it joins.
#[derive(Debug, Clone)]
pub struct LinkConfig {
    /// The name in every key, `saner/<robot>/…`.
    pub robot: String,
    /// The page's address (HTTP and its WebSocket, `/link`).
    pub http: SocketAddr,
    /// Zenoh listeners, e.g. `tcp/127.0.0.1:7448`, for other agents or a router.
    pub zenoh_listen: Vec<String>,
    /// Zenoh peers or routers to connect to.
    pub zenoh_connect: Vec<String>,
    /// UDP multicast scouting (off: it sends on every interface).
    pub multicast_scouting: bool,
    /// The page's static files: `index.html` and the built `pkg/`.
    pub www: PathBuf,
    /// The largest frame a client may send (its requests are small; clouds only go out).
    pub max_client_frame: usize,
}

impl LinkConfig {
    pub fn loopback(robot: &str, www: PathBuf) -> Self {
        Self {
            robot: robot.to_owned(),
            http: SocketAddr::from((Ipv4Addr::LOCALHOST, 8080)),
            zenoh_listen: Vec::new(),
            zenoh_connect: Vec::new(),
            multicast_scouting: false,
            www,
            max_client_frame: 1 << 20,
        }
    }
}

/// A free loopback port, for the plugin's private WebSocket (the plugin cannot report the
/// port it got from 0, so one is chosen here and handed to it).
pub fn free_loopback_port() -> std::io::Result<u16> {
    let l = StdListener::bind((Ipv4Addr::LOCALHOST, 0))?;
    Ok(l.local_addr()?.port())
}

fn insert(config: &mut zenoh::Config, key: &str, json5: &str) -> Result<(), LinkError> {
    config.insert_json5(key, json5).map_err(|e| LinkError::Config {
        key: key.to_owned(),
        why: e.to_string(),
    })
}

/// The running link: the Zenoh session the agent publishes on, and the front.
pub struct Link {
    session: zenoh::Session,
    keys: RobotKeys,
    http: SocketAddr,
    plugin: SocketAddr,
    stats: Arc<FrontStats>,
    front: tokio::task::JoinHandle<()>,
}

impl std::fmt::Debug for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link")
            .field("robot", &self.keys.robot())
            .field("http", &self.http)
            .field("plugin", &self.plugin)
            .finish()
    }
}

impl Link {
    /// Start Zenoh with the plugin, wait for the plugin's WebSocket, then open the front.
    /// Must run inside a multi-threaded tokio runtime (the plugin runs on it).
    pub async fn start(config: &LinkConfig) -> Result<Self, LinkError> {
        let keys = RobotKeys::new(&config.robot)?;
        let plugin_port =
            free_loopback_port().map_err(|e| LinkError::Zenoh(format!("no free loopback port: {e}")))?;
        let plugin = SocketAddr::from((Ipv4Addr::LOCALHOST, plugin_port));
        let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());

        let mut zc = zenoh::Config::default();
        insert(&mut zc, "mode", r#""peer""#)?;
        insert(&mut zc, "listen/endpoints", &json(&config.zenoh_listen))?;
        insert(&mut zc, "connect/endpoints", &json(&config.zenoh_connect))?;
        insert(
            &mut zc,
            "scouting/multicast/enabled",
            if config.multicast_scouting {
                "true"
            } else {
                "false"
            },
        )?;
        // Gossip scouting goes through the configured peers only; with none it stays inside.
        insert(
            &mut zc,
            "plugins/remote_api",
            &format!(r#"{{ websocket_port: "{plugin}" }}"#),
        )?;
        zc.plugins_loading
            .set_enabled(true)
            .map_err(|e| LinkError::Config {
                key: "plugins_loading/enabled".into(),
                why: format!("{e:?}"),
            })?;

        let mut plugins = PluginsManager::static_plugins_only();
        plugins.declare_static_plugin::<zenoh_plugin_remote_api::RemoteApiPlugin, &str>("remote_api", true);
        let mut runtime = RuntimeBuilder::new(zc)
            .plugins_manager(plugins)
            .build()
            .await
            .map_err(|e| LinkError::Zenoh(e.to_string()))?;
        runtime
            .start()
            .await
            .map_err(|e| LinkError::Zenoh(e.to_string()))?;
        let session = zenoh::session::init(runtime.into())
            .await
            .map_err(|e| LinkError::Zenoh(e.to_string()))?;

        // The plugin binds in a task of its own and only logs a failure. A whole handshake
        // (not a bare TCP connect, which it logs as an error) tells it is serving.
        let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
        while tokio_tungstenite::connect_async(format!("ws://{plugin}"))
            .await
            .is_err()
        {
            if tokio::time::Instant::now() > deadline {
                return Err(LinkError::PluginNotListening { addr: plugin });
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }

        let listener = tokio::net::TcpListener::bind(config.http)
            .await
            .map_err(|source| LinkError::Bind {
                addr: config.http,
                source,
            })?;
        let http = listener.local_addr().map_err(|source| LinkError::Bind {
            addr: config.http,
            source,
        })?;
        let stats = Arc::new(FrontStats::default());
        let front = tokio::spawn(front::serve(
            listener,
            front::FrontConfig {
                plugin,
                www: config.www.clone(),
                max_client_frame: config.max_client_frame,
                keys: keys.clone(),
            },
            stats.clone(),
        ));
        tracing::info!(%http, %plugin, robot = keys.robot(), "link up");
        Ok(Self {
            session,
            keys,
            http,
            plugin,
            stats,
            front,
        })
    }

    /// The page's address, as bound (the port is real when 0 was asked for).
    pub fn http_addr(&self) -> SocketAddr {
        self.http
    }

    /// The plugin's private WebSocket (tests connect to it to compare with the front).
    pub fn plugin_addr(&self) -> SocketAddr {
        self.plugin
    }

    pub fn keys(&self) -> &RobotKeys {
        &self.keys
    }

    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    pub fn stats(&self) -> &FrontStats {
        &self.stats
    }

    /// Publish raw bytes on `key`, blocking the calling thread until Zenoh has them: for
    /// threads outside the async runtime (the robot's loop, `spawn_blocking`).
    pub fn put(&self, key: &str, payload: Vec<u8>, json: bool) -> Result<(), LinkError> {
        let encoding = if json {
            Encoding::APPLICATION_JSON
        } else {
            Encoding::ZENOH_BYTES
        };
        self.session
            .put(key, payload)
            .encoding(encoding)
            .wait()
            .map_err(|e| LinkError::Publish {
                key: key.to_owned(),
                why: e.to_string(),
            })
    }

    /// [`Self::put`] for async code: a blocking put inside a runtime worker nests tokio's
    /// `block_in_place` within Zenoh's and can panic the worker.
    pub async fn put_async(&self, key: &str, payload: Vec<u8>, json: bool) -> Result<(), LinkError> {
        let encoding = if json {
            Encoding::APPLICATION_JSON
        } else {
            Encoding::ZENOH_BYTES
        };
        self.session
            .put(key, payload)
            .encoding(encoding)
            .await
            .map_err(|e| LinkError::Publish {
                key: key.to_owned(),
                why: e.to_string(),
            })
    }

    pub async fn publish_cloud_async(&self, stream: Stream, frame: &CloudFrame) -> Result<(), LinkError> {
        self.put_async(&self.keys.stream(stream), frame.encode(), false)
            .await
    }

    pub async fn publish_async<T: JsonMessage>(&self, stream: Stream, message: &T) -> Result<(), LinkError> {
        self.put_async(&self.keys.stream(stream), message.encode(), true)
            .await
    }

    pub fn publish_cloud(&self, stream: Stream, frame: &CloudFrame) -> Result<(), LinkError> {
        self.put(&self.keys.stream(stream), frame.encode(), false)
    }

    pub fn publish<T: JsonMessage>(&self, stream: Stream, message: &T) -> Result<(), LinkError> {
        self.put(&self.keys.stream(stream), message.encode(), true)
    }

    /// A subscriber on one request key whose samples go to `on_sample`, called on Zenoh's
    /// own thread: it must not block (set a flag, or `try_send` into a queue).
    pub async fn subscribe_with(
        &self,
        key: RequestKey,
        on_sample: impl Fn(zenoh::sample::Sample) + Send + Sync + 'static,
    ) -> Result<RequestSubscriber, LinkError> {
        self.session
            .declare_subscriber(self.keys.request(key))
            .callback(on_sample)
            .await
            .map_err(|e| LinkError::Zenoh(e.to_string()))
    }

    /// A subscriber on one request key with a queue of `capacity` samples. When the queue is
    /// full a sample is dropped with a warning rather than blocking Zenoh's delivery, which
    /// runs on the same runtime as the front and the plugin: a blocked delivery there would
    /// stall every page.
    pub async fn subscribe(
        &self,
        key: RequestKey,
        capacity: usize,
    ) -> Result<
        (
            RequestSubscriber,
            tokio::sync::mpsc::Receiver<zenoh::sample::Sample>,
        ),
        LinkError,
    > {
        let (tx, rx) = tokio::sync::mpsc::channel(capacity.max(1));
        let name = self.keys.request(key);
        let subscriber = self
            .subscribe_with(key, move |sample| {
                if tx.try_send(sample).is_err() {
                    tracing::warn!(key = name.as_str(), "dropped a request: the queue is full");
                }
            })
            .await?;
        Ok((subscriber, rx))
    }

    /// Stop the front and close the session.
    pub async fn close(self) {
        self.front.abort();
        if let Err(e) = self.session.close().await {
            tracing::warn!("closing the Zenoh session: {e}");
        }
    }
}
