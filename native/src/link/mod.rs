//! The link to supervisors' pages: one Zenoh runtime with the remote-api plugin embedded, and
//! the agent's own HTTP front that serves the page and forwards its WebSocket to the plugin.
//!
//! ```text
//!  page (wasm) ──ws://HOST/link──▶ front (this module) ──wss://127.0.0.1:P──▶ remote-api plugin
//!                 GET / , /pkg/*   checks every frame                        │ same routing core
//!                                  with saner-shared's codec           agent's Zenoh session
//! ```
//!
//! The plugin's WebSocket binds loopback on a port of its own that only the front uses, over
//! TLS with a certificate made at each start that only the front trusts: the plugin has no
//! sign-in of its own, and without TLS any web page open on the robot's computer could scan
//! loopback and reach it (browsers let pages open WebSockets anywhere; they refuse a
//! certificate they do not trust, with no prompt). So
//! the front is the one address a supervisor needs and the one place that sees every frame.
//! Zenoh's own listeners (for a second agent or a router elsewhere) are options; multicast
//! scouting is off unless asked for.

mod front;
pub mod policy;
pub mod session;
pub mod tls;
pub mod users;

pub use front::{
    FrontError, FrontLimits, FrontStats, Head as RequestHead, STATIC_CONTENT_TYPES,
    parse_head as parse_request_head,
};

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
    #[error("another process listens on the plugin's port {addr}: the front will not forward pages to it")]
    PluginPortTaken { addr: SocketAddr },
    #[error(
        "the page's address {addr} reaches other machines: it needs a login and TLS (add users with `saner users add`)"
    )]
    Insecure { addr: SocketAddr },
    #[error(
        "the Zenoh endpoint {endpoint} reaches other machines, and Zenoh's listeners have no sign-in or roles: listen on loopback, or give --zenoh-listen-open to accept that"
    )]
    OpenZenoh { endpoint: String },
    #[error("the users file {path} has no users: add one with `saner users add NAME --role operator`")]
    NoUsers { path: PathBuf },
    #[error(transparent)]
    Users(#[from] users::UsersError),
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
    /// Let `zenoh_listen` name addresses beyond loopback. Zenoh's own listeners have no
    /// sign-in or roles: whoever reaches them may publish commands.
    pub zenoh_listen_open: bool,
    /// UDP multicast scouting (off: it sends on every interface).
    pub multicast_scouting: bool,
    /// The page's static files: `index.html` and the built `pkg/`.
    pub www: PathBuf,
    pub limits: FrontLimits,
    /// Sign-in and TLS: required for any address but loopback.
    pub secure: Option<SecureFront>,
}

/// What a front that others can reach needs.
#[derive(Debug, Clone)]
pub struct SecureFront {
    /// The users file (`saner users add`).
    pub users: PathBuf,
    pub tls: tls::TlsIdentity,
}

impl LinkConfig {
    pub fn loopback(robot: &str, www: PathBuf) -> Self {
        Self {
            robot: robot.to_owned(),
            http: SocketAddr::from((Ipv4Addr::LOCALHOST, 8080)),
            zenoh_listen: Vec::new(),
            zenoh_connect: Vec::new(),
            zenoh_listen_open: false,
            multicast_scouting: false,
            www,
            limits: FrontLimits::default(),
            secure: None,
        }
    }
}

/// A free loopback port, for the plugin's private WebSocket (the plugin cannot report the
/// port it got from 0, so one is chosen here and handed to it).
pub fn free_loopback_port() -> std::io::Result<u16> {
    let l = StdListener::bind((Ipv4Addr::LOCALHOST, 0))?;
    Ok(l.local_addr()?.port())
}

/// The plugin's private TLS: a self-signed certificate for 127.0.0.1 made at each start, its
/// files in a folder only this user can read (the plugin takes paths), and a connector that
/// trusts that certificate and nothing else.
struct PluginTls {
    folder: PathBuf,
    cert: PathBuf,
    key: PathBuf,
    connector: tokio_rustls::TlsConnector,
}

impl PluginTls {
    fn create() -> Result<Self, LinkError> {
        use std::os::unix::fs::DirBuilderExt;
        let fail = |e: String| LinkError::Zenoh(format!("the plugin's private certificate: {e}"));
        let key = rcgen::KeyPair::generate().map_err(|e| fail(e.to_string()))?;
        let cert = rcgen::CertificateParams::new(vec![Ipv4Addr::LOCALHOST.to_string()])
            .and_then(|p| p.self_signed(&key))
            .map_err(|e| fail(e.to_string()))?;
        let mut nonce = [0u8; 8];
        ring::rand::SecureRandom::fill(&ring::rand::SystemRandom::new(), &mut nonce)
            .map_err(|_| fail("no random source".into()))?;
        let folder = std::env::temp_dir().join(format!(
            "saner-plugin-{}-{}",
            std::process::id(),
            session::base64url(&nonce)
        ));
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(&folder)
            .map_err(|e| fail(format!("{}: {e}", folder.display())))?;
        let (cert_path, key_path) = (folder.join("cert.pem"), folder.join("key.pem"));
        crate::store::write_private_atomically(&key_path, key.serialize_pem().as_bytes())
            .and_then(|()| crate::store::write_private_atomically(&cert_path, cert.pem().as_bytes()))
            .map_err(|e| fail(e.to_string()))?;
        let connector =
            tls::client_trusting(std::slice::from_ref(cert.der())).map_err(|e| fail(e.to_string()))?;
        Ok(Self {
            folder,
            cert: cert_path,
            key: key_path,
            connector,
        })
    }

    fn remove_files(&self) {
        if let Err(e) = std::fs::remove_dir_all(&self.folder) {
            tracing::warn!("removing {}: {e}", self.folder.display());
        }
    }
}

/// A WebSocket to the plugin, over TLS to the certificate only the front trusts.
pub(crate) async fn connect_plugin(
    addr: SocketAddr,
    connector: &tokio_rustls::TlsConnector,
) -> Result<tokio_tungstenite::WebSocketStream<tokio_rustls::client::TlsStream<tokio::net::TcpStream>>, String>
{
    let tcp = tokio::net::TcpStream::connect(addr)
        .await
        .map_err(|e| e.to_string())?;
    let tls = connector
        .connect(rustls_pki_types::ServerName::IpAddress(addr.ip().into()), tcp)
        .await
        .map_err(|e| e.to_string())?;
    tokio_tungstenite::client_async(format!("wss://{addr}"), tls)
        .await
        .map(|(ws, _)| ws)
        .map_err(|e| e.to_string())
}

/// Whether a Zenoh endpoint (`tcp/127.0.0.1:7448`, `udp/[::1]:7448#iface=lo`) listens on
/// loopback only.
fn endpoint_is_loopback(endpoint: &str) -> bool {
    let address = endpoint
        .split_once('/')
        .map_or(endpoint, |(_, a)| a)
        .split(['#', '?'])
        .next()
        .unwrap_or_default();
    let host = match address.strip_prefix('[') {
        Some(rest) => rest.split(']').next().unwrap_or_default(),
        None => address.rsplit_once(':').map_or(address, |(h, _)| h),
    };
    host.eq_ignore_ascii_case("localhost")
        || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// Whether the TCP socket listening on `addr` (IPv4) is one of this process's: its inode in
/// `/proc/net/tcp` against the sockets in `/proc/self/fd`. `None` where there is no `/proc`.
fn listener_is_ours(addr: SocketAddr) -> Option<bool> {
    let SocketAddr::V4(v4) = addr else {
        return None;
    };
    // /proc/net/tcp writes the address as the little-endian u32 in hex, then the port.
    let local = format!("{:08X}:{:04X}", u32::from_le_bytes(v4.ip().octets()), v4.port());
    let table = std::fs::read_to_string("/proc/net/tcp").ok()?;
    const LISTEN: &str = "0A";
    let inodes: Vec<String> = table
        .lines()
        .skip(1)
        .filter_map(|line| {
            let fields: Vec<&str> = line.split_whitespace().collect();
            (fields.get(1) == Some(&local.as_str()) && fields.get(3) == Some(&LISTEN))
                .then(|| fields.get(9).map(|s| format!("socket:[{s}]")))
                .flatten()
        })
        .collect();
    if inodes.is_empty() {
        return Some(false);
    }
    let fds = std::fs::read_dir("/proc/self/fd").ok()?;
    Some(fds.flatten().any(|fd| {
        std::fs::read_link(fd.path())
            .is_ok_and(|target| inodes.iter().any(|i| target.as_os_str() == i.as_str()))
    }))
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
    secure: bool,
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
        if !config.zenoh_listen_open
            && let Some(open) = config.zenoh_listen.iter().find(|e| !endpoint_is_loopback(e))
        {
            return Err(LinkError::OpenZenoh {
                endpoint: open.clone(),
            });
        }
        let sessions = match &config.secure {
            None if !config.http.ip().is_loopback() => {
                return Err(LinkError::Insecure { addr: config.http });
            }
            None => None,
            Some(secure) => {
                let sessions = session::Sessions::open(secure.users.clone())?;
                if sessions.user_count() == 0 {
                    return Err(LinkError::NoUsers {
                        path: secure.users.clone(),
                    });
                }
                Some(Arc::new(sessions))
            }
        };
        let plugin_port =
            free_loopback_port().map_err(|e| LinkError::Zenoh(format!("no free loopback port: {e}")))?;
        let plugin = SocketAddr::from((Ipv4Addr::LOCALHOST, plugin_port));
        let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
        let plugin_tls = PluginTls::create()?;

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
            &format!(
                r#"{{ websocket_port: "{plugin}", secure_websocket: {{ certificate_path: {}, private_key_path: {} }} }}"#,
                serde_json::to_string(&plugin_tls.cert.to_string_lossy()).unwrap_or_default(),
                serde_json::to_string(&plugin_tls.key.to_string_lossy()).unwrap_or_default(),
            ),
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
        while connect_plugin(plugin, &plugin_tls.connector).await.is_err() {
            if tokio::time::Instant::now() > deadline {
                return Err(LinkError::PluginNotListening { addr: plugin });
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        // The plugin read its certificate and key when it started: the key need not stay on
        // disk.
        plugin_tls.remove_files();
        // The port was free when chosen, but another process could have taken it before the
        // plugin bound it: the front would then hand every page to that process.
        match listener_is_ours(plugin) {
            Some(true) => {}
            Some(false) => return Err(LinkError::PluginPortTaken { addr: plugin }),
            None => tracing::debug!("cannot tell who owns {plugin} (no /proc): trusting it"),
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
                plugin_tls: plugin_tls.connector.clone(),
                www: config.www.clone(),
                keys: keys.clone(),
                limits: config.limits,
                sessions,
                tls: config
                    .secure
                    .as_ref()
                    .map(|s| tokio_rustls::TlsAcceptor::from(s.tls.config.clone())),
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
            secure: config.secure.is_some(),
        })
    }

    /// The page's URL: `https://` when the front speaks TLS.
    pub fn page_url(&self) -> String {
        let scheme = if self.secure { "https" } else { "http" };
        format!("{scheme}://{}/", self.http)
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

#[cfg(test)]
mod tests {
    #[test]
    fn zenoh_endpoints_beyond_loopback_are_told_apart() {
        for ok in [
            "tcp/127.0.0.1:7448",
            "tcp/[::1]:7448",
            "udp/localhost:1#iface=lo",
            "tcp/127.0.0.5:1",
        ] {
            assert!(super::endpoint_is_loopback(ok), "{ok}");
        }
        for open in [
            "tcp/0.0.0.0:7448",
            "tcp/[::]:7448",
            "tcp/192.168.1.2:7448",
            "tcp/robot.local:7448",
            "tcp/",
        ] {
            assert!(!super::endpoint_is_loopback(open), "{open}");
        }
    }
}
