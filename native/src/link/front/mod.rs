//! The page's HTTP front: static files, the login, and `/link`, the WebSocket that is
//! forwarded to the remote-api plugin frame by frame after saner-shared's codec has read it
//! and the role policy ([`super::policy`]) has admitted it.
//!
//! A client frame the codec cannot read, of a kind the page never sends, outside the page's
//! role, or over its message rate is refused: logged, counted, answered with an error frame,
//! and never passed on; the link stays up. An oversize WebSocket message ends that client's
//! connection only (tungstenite cannot resynchronise after it); the agent and other clients go
//! on.
//!
//! With a login ([`super::session`]) every path but `/login` needs a session cookie, and the
//! front speaks TLS. Without one (loopback only) every page is an operator, and the `Host` must
//! name loopback, so a web site that rebinds its DNS name to 127.0.0.1 cannot drive the robot.

mod http;
mod pump;
mod sign_in;
mod static_files;
#[cfg(test)]
mod tests;

use http::*;
pub use http::{Head, parse_head};
use pump::*;
use sign_in::*;
use static_files::*;

use super::session::{self, Sessions, Signed};
use saner_shared::wire::access::{LinkInfo, Role};
use saner_shared::wire::keys::RobotKeys;
use saner_shared::wire::messages::JsonMessage;
use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::net::TcpListener;

/// Why the front ended a connection or refused a request. It is logged, never sent: a page
/// gets a status line or a close frame.
#[derive(Debug, thiserror::Error)]
pub enum FrontError {
    #[error("the connection: {0}")]
    Io(#[from] std::io::Error),
    #[error("a malformed request: {0}")]
    Request(String),
    #[error("the WebSocket: {0}")]
    WebSocket(#[from] tokio_tungstenite::tungstenite::Error),
    #[error("a page's frame: {0}")]
    Frame(#[from] saner_shared::wire::WireError),
    /// Everything else the front reports in words: a refusal, a timeout, a closed peer.
    #[error("{0}")]
    Ended(String),
}

impl From<String> for FrontError {
    fn from(why: String) -> Self {
        Self::Ended(why)
    }
}

impl From<&str> for FrontError {
    fn from(why: &str) -> Self {
        Self::Ended(why.to_owned())
    }
}

const MAX_REQUEST_HEAD: usize = 16 * 1024;
/// The login form is two short fields.
const MAX_REQUEST_BODY: usize = 4 * 1024;
/// Frames queued for one page; a page that does not keep up loses clouds, never the agent's
/// memory.
const CLIENT_QUEUE: usize = 64;
/// Refusals may fill the page's queue only this far, so a refused flood never crowds out the
/// agent's own frames.
const REFUSAL_QUEUE: usize = CLIENT_QUEUE / 2;
/// The TLS handshake and the request head must both arrive within this.
const HEAD_TIMEOUT: Duration = Duration::from_secs(10);
/// Refusals logged per link; later ones are only counted (and summed up when it closes).
const REFUSALS_LOGGED: u32 = 20;

const LOGIN_PAGE: &str = include_str!("login.html");

/// What the front has seen, for the status message and tests.
#[derive(Debug, Default)]
pub struct FrontStats {
    pub connections: AtomicU64,
    pub open_links: AtomicU64,
    pub forwarded_frames: AtomicU64,
    pub refused_frames: AtomicU64,
    /// Of the refused frames, those over a page's message rate.
    pub rate_limited_frames: AtomicU64,
    /// Frames for a page dropped because it did not keep up.
    pub dropped_frames: AtomicU64,
    /// Connections closed at once because too many were open.
    pub turned_away: AtomicU64,
    /// Links open per signed-in user.
    links_per_user: std::sync::Mutex<std::collections::HashMap<String, u64>>,
}

impl FrontStats {
    pub fn refused(&self) -> u64 {
        self.refused_frames.load(Ordering::Relaxed)
    }

    pub fn rate_limited(&self) -> u64 {
        self.rate_limited_frames.load(Ordering::Relaxed)
    }

    pub fn forwarded(&self) -> u64 {
        self.forwarded_frames.load(Ordering::Relaxed)
    }

    pub fn open(&self) -> u64 {
        self.open_links.load(Ordering::Relaxed)
    }

    pub fn dropped(&self) -> u64 {
        self.dropped_frames.load(Ordering::Relaxed)
    }
}

/// How much one page, and all of them, may ask of the front.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrontLimits {
    /// The largest WebSocket message a page may send (its requests are small; clouds only go
    /// out).
    pub max_client_frame: usize,
    /// Pages linked at once; more are answered 503. A quarter of them is kept for operators,
    /// so viewers filling the rest cannot keep the Stop button away.
    pub max_links: u64,
    /// Pages one signed-in user may link at once.
    pub max_links_per_user: u64,
    /// TCP connections at once (links, page loads, TLS handshakes); more are closed at once.
    pub max_connections: usize,
    /// TCP connections at once from one address; more from it are closed at once, so one
    /// machine opening sockets cannot take every connection from the others.
    pub max_connections_per_address: usize,
    /// Frames a page may send per second, on average; twice as many in a burst. Stops from
    /// an operator are not counted.
    pub messages_per_second: u32,
    /// A page that sends nothing, not even the pong to the front's ping, for this long is
    /// unlinked. The front pings every third of it.
    pub idle_timeout: Duration,
}

impl Default for FrontLimits {
    fn default() -> Self {
        Self {
            max_client_frame: 1 << 20,
            max_links: 32,
            max_links_per_user: 8,
            max_connections: 256,
            max_connections_per_address: 32,
            messages_per_second: 50,
            idle_timeout: Duration::from_secs(45),
        }
    }
}

pub(super) struct FrontConfig {
    pub plugin: SocketAddr,
    pub plugin_tls: tokio_rustls::TlsConnector,
    pub www: PathBuf,
    pub keys: RobotKeys,
    pub limits: FrontLimits,
    /// The sign-in: `None` on loopback without a login, where every page is an operator.
    pub sessions: Option<Arc<Sessions>>,
    pub tls: Option<tokio_rustls::TlsAcceptor>,
}

/// File extensions served, with their types (`application/wasm` lets the browser compile
/// while it downloads).
pub const STATIC_CONTENT_TYPES: [(&str, &str); 7] = [
    ("html", "text/html; charset=utf-8"),
    ("js", "text/javascript; charset=utf-8"),
    ("wasm", "application/wasm"),
    ("css", "text/css; charset=utf-8"),
    ("png", "image/png"),
    ("svg", "image/svg+xml"),
    ("json", "application/json"),
];

/// Open connections per peer address.
type OpenByAddress = Arc<std::sync::Mutex<std::collections::HashMap<IpAddr, usize>>>;

/// Open connections per peer address, each held by an [`AddressSlot`].
#[derive(Debug, Clone, Default)]
struct ConnectionsByAddress {
    open: OpenByAddress,
}

impl ConnectionsByAddress {
    /// A slot for one more connection from `peer`, or `None` when it already holds `limit`.
    fn take(&self, peer: IpAddr, limit: usize) -> Option<AddressSlot> {
        let mut open = self.open.lock().ok()?;
        let n = open.entry(peer).or_insert(0);
        if *n >= limit {
            return None;
        }
        *n += 1;
        Some(AddressSlot {
            open: self.open.clone(),
            peer,
        })
    }

    #[cfg(test)]
    fn count(&self, peer: IpAddr) -> usize {
        self.open.lock().map_or(0, |o| o.get(&peer).copied().unwrap_or(0))
    }
}

/// One connection's place in [`ConnectionsByAddress`], given back when dropped; an address
/// with none left is forgotten, so the map holds only addresses with open connections.
#[derive(Debug)]
struct AddressSlot {
    open: OpenByAddress,
    peer: IpAddr,
}

impl Drop for AddressSlot {
    fn drop(&mut self) {
        if let Ok(mut open) = self.open.lock()
            && let Some(n) = open.get_mut(&self.peer)
        {
            *n = n.saturating_sub(1);
            if *n == 0 {
                open.remove(&self.peer);
            }
        }
    }
}

pub(super) async fn serve(listener: TcpListener, config: FrontConfig, stats: Arc<FrontStats>) {
    let connections = Arc::new(tokio::sync::Semaphore::new(config.limits.max_connections));
    let by_address = ConnectionsByAddress::default();
    let config = Arc::new(config);
    loop {
        let (stream, peer) = match listener.accept().await {
            Ok(c) => c,
            Err(e) => {
                // Out of file descriptors and the like: wait rather than spin.
                tracing::warn!("accepting a page connection: {e}");
                tokio::time::sleep(Duration::from_millis(100)).await;
                continue;
            }
        };
        stats.connections.fetch_add(1, Ordering::Relaxed);
        let Ok(permit) = connections.clone().try_acquire_owned() else {
            let n = stats.turned_away.fetch_add(1, Ordering::Relaxed);
            if n.is_power_of_two() {
                tracing::warn!(%peer, "turned a connection away: {} open", config.limits.max_connections);
            }
            drop(stream);
            continue;
        };
        let Some(slot) = by_address.take(peer.ip(), config.limits.max_connections_per_address) else {
            let n = stats.turned_away.fetch_add(1, Ordering::Relaxed);
            if n.is_power_of_two() {
                tracing::warn!(
                    %peer,
                    "turned a connection away: {} open from its address",
                    config.limits.max_connections_per_address
                );
            }
            drop(stream);
            continue;
        };
        let config = config.clone();
        let stats = stats.clone();
        tokio::spawn(async move {
            let _permit = permit;
            let _slot = slot;
            let result = match &config.tls {
                None => connection(stream, peer, &config, &stats).await,
                Some(acceptor) => match tokio::time::timeout(HEAD_TIMEOUT, acceptor.accept(stream)).await {
                    Ok(Ok(tls)) => connection(tls, peer, &config, &stats).await,
                    Ok(Err(e)) => Err(format!("TLS handshake: {e}").into()),
                    Err(_) => Err("no TLS handshake within 10 s".into()),
                },
            };
            if let Err(e) = result {
                tracing::debug!(%peer, "page connection: {e}");
            }
        });
    }
}

/// Who is asking: the session's user, or an operator where no login is needed.
fn who(head: &Head, config: &FrontConfig) -> Option<(Signed, Option<String>)> {
    match &config.sessions {
        None => Some((
            Signed {
                user: String::new(),
                role: Role::Operator,
            },
            None,
        )),
        Some(sessions) => {
            let token = session::session_cookie(head.header("Cookie"))?;
            sessions.check(token).map(|s| (s, Some(token.to_owned())))
        }
    }
}

async fn connection<S>(
    mut stream: S,
    peer: SocketAddr,
    config: &FrontConfig,
    stats: &FrontStats,
) -> Result<(), FrontError>
where
    S: AsyncRead + AsyncWrite + Unpin,
{
    let (head, rest) = match tokio::time::timeout(HEAD_TIMEOUT, read_head(&mut stream)).await {
        Ok(Ok(h)) => h,
        Ok(Err(e)) => {
            let _ = Response::text("400 Bad Request", &e.to_string())
                .send(&mut stream)
                .await;
            return Err(e);
        }
        Err(_) => return Err("no request head within 10 s".into()),
    };
    if config.sessions.is_none() && !head.host_is_loopback() {
        tracing::warn!(%peer, host = head.header("Host"), "refused a request for another host name");
        return Response::text(
            "421 Misdirected Request",
            "this agent answers to its loopback address only (127.0.0.1 or localhost)",
        )
        .send(&mut stream)
        .await
        .map_err(FrontError::from);
    }
    match (head.method.as_str(), head.path.as_str()) {
        ("GET", "/login") => {
            let page = login_page(config.keys.robot(), "");
            return Response::new("200 OK", "text/html; charset=utf-8", page.as_bytes())
                .send(&mut stream)
                .await
                .map_err(FrontError::from);
        }
        ("POST", "/login") => return login(stream, peer, head, rest, config).await,
        ("POST", "/logout") => {
            if let Some(sessions) = &config.sessions
                && let Some(token) = session::session_cookie(head.header("Cookie"))
                && head.same_origin()
            {
                sessions.logout(token);
            }
            return Response::text("303 See Other", "signed out")
                .with("Location", "/login".into())
                .with("Set-Cookie", session::clear_cookie())
                .send(&mut stream)
                .await
                .map_err(FrontError::from);
        }
        ("GET", _) => {}
        _ => {
            return Response::text(
                "405 Method Not Allowed",
                "only GET, and POST to /login and /logout",
            )
            .send(&mut stream)
            .await
            .map_err(FrontError::from);
        }
    }
    let Some((signed, token)) = who(&head, config) else {
        // The page itself goes to the login; what it loads, and the link, are refused.
        let page = head.path == "/" || head.path.ends_with(".html");
        let response = if page {
            Response::text("303 See Other", "sign in first").with("Location", "/login".into())
        } else {
            Response::text("401 Unauthorized", "sign in first: /login")
        };
        if head.path == "/link" {
            tracing::warn!(%peer, "refused a link without a session");
        }
        return response.send(&mut stream).await.map_err(FrontError::from);
    };
    if head.path == "/link" {
        return link(stream, peer, head, rest, config, stats, signed, token).await;
    }
    if head.path == "/link-info" {
        let info = LinkInfo {
            robot: config.keys.robot().to_owned(),
            agent_version: env!("CARGO_PKG_VERSION").into(),
            user: token.is_some().then(|| signed.user.clone()),
            role: signed.role,
        };
        return Response::new("200 OK", "application/json", &info.encode())
            .send(&mut stream)
            .await
            .map_err(FrontError::from);
    }
    match static_file(&config.www, &head.path).await {
        Ok((content_type, body)) => Response::new("200 OK", content_type, &body)
            .send(&mut stream)
            .await
            .map_err(FrontError::from),
        Err(status) => {
            let body = if status.starts_with("404") && head.path.starts_with("/pkg/") {
                "the page's WebAssembly is not built: run scripts/build-web"
            } else {
                status
            };
            Response::text(status, body)
                .send(&mut stream)
                .await
                .map_err(FrontError::from)
        }
    }
}
