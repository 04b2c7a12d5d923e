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

use super::policy::{Admitted, Declarations, LinkPolicy};
use super::session::{self, Sessions, Signed};
use futures::{SinkExt, StreamExt};
use saner_shared::wire::access::{LinkInfo, Role};
use saner_shared::wire::keys::{RequestKey, RobotKeys};
use saner_shared::wire::messages::{JsonMessage, Request, RequestBody};
use saner_shared::wire::remote_api::{ClientFrame, ClientMessage, ServerFrame, ServerMessage};
use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::TcpListener;
use tokio_tungstenite::WebSocketStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::handshake::derive_accept_key;
use tokio_tungstenite::tungstenite::protocol::{Role as WsRole, WebSocketConfig};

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
                    Ok(Err(e)) => Err(format!("TLS handshake: {e}")),
                    Err(_) => Err("no TLS handshake within 10 s".into()),
                },
            };
            if let Err(e) = result {
                tracing::debug!(%peer, "page connection: {e}");
            }
        });
    }
}

/// A parsed request head.
#[derive(Debug, Default)]
struct Head {
    method: String,
    path: String,
    headers: Vec<(String, String)>,
}

impl Head {
    fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }

    fn has_token(&self, name: &str, token: &str) -> bool {
        self.header(name)
            .is_some_and(|v| v.split(',').any(|t| t.trim().eq_ignore_ascii_case(token)))
    }

    /// Whether a browser's `Origin`, if it sent one, is this agent (`Host`). Another site the
    /// supervisor has open must not act through the supervisor's browser.
    fn same_origin(&self) -> bool {
        let Some(origin) = self.header("Origin") else {
            return true;
        };
        let host = self.header("Host").unwrap_or_default();
        let origin_host = origin
            .strip_prefix("http://")
            .or_else(|| origin.strip_prefix("https://"))
            .unwrap_or_default();
        !origin_host.is_empty() && origin_host.eq_ignore_ascii_case(host)
    }

    /// Whether `Host` names loopback (`127.x.x.x`, `[::1]` or `localhost`, with a port).
    fn host_is_loopback(&self) -> bool {
        let host = self.header("Host").unwrap_or_default();
        let name = if let Some(rest) = host.strip_prefix('[') {
            rest.split(']').next().unwrap_or_default()
        } else {
            host.rsplit_once(':').map_or(host, |(h, _)| h)
        };
        name.eq_ignore_ascii_case("localhost") || name.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
    }
}

fn parse_head(bytes: &[u8]) -> Result<Head, String> {
    let text = std::str::from_utf8(bytes).map_err(|_| "request head is not UTF-8".to_owned())?;
    let mut lines = text.split("\r\n");
    let first = lines.next().unwrap_or_default();
    let mut parts = first.split(' ');
    let (Some(method), Some(target), Some(version)) = (parts.next(), parts.next(), parts.next()) else {
        return Err(format!("bad request line {first:?}"));
    };
    if !version.starts_with("HTTP/1.") {
        return Err(format!("unsupported version {version:?}"));
    }
    let path = target.split('?').next().unwrap_or("/").to_owned();
    let mut headers = Vec::new();
    for line in lines.filter(|l| !l.is_empty()) {
        let (name, value) = line
            .split_once(':')
            .ok_or_else(|| format!("bad header line {line:?}"))?;
        headers.push((name.trim().to_owned(), value.trim().to_owned()));
    }
    Ok(Head {
        method: method.to_owned(),
        path,
        headers,
    })
}

async fn read_head<S: AsyncRead + Unpin>(stream: &mut S) -> Result<(Head, Vec<u8>), String> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 2048];
    loop {
        let n = stream.read(&mut chunk).await.map_err(|e| e.to_string())?;
        if n == 0 {
            return Err("closed before the request head ended".into());
        }
        buf.extend_from_slice(&chunk[..n]);
        if let Some(end) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            let rest = buf.split_off(end + 4);
            return Ok((parse_head(&buf[..end])?, rest));
        }
        if buf.len() > MAX_REQUEST_HEAD {
            return Err("request head over 16 KiB".into());
        }
    }
}

/// A request's body of `Content-Length` bytes, of which `rest` came with the head.
async fn read_body<S: AsyncRead + Unpin>(
    stream: &mut S,
    head: &Head,
    mut rest: Vec<u8>,
) -> Result<Vec<u8>, String> {
    let length: usize = head
        .header("Content-Length")
        .and_then(|l| l.parse().ok())
        .ok_or("a POST needs a Content-Length")?;
    if length > MAX_REQUEST_BODY {
        return Err(format!(
            "a body of {length} bytes: the limit is {MAX_REQUEST_BODY}"
        ));
    }
    let mut chunk = [0u8; 1024];
    while rest.len() < length {
        let n = stream.read(&mut chunk).await.map_err(|e| e.to_string())?;
        if n == 0 {
            return Err("closed before the body ended".into());
        }
        rest.extend_from_slice(&chunk[..n]);
    }
    rest.truncate(length);
    Ok(rest)
}

/// One HTTP answer; the connection closes after it.
struct Response<'a> {
    status: &'a str,
    content_type: &'a str,
    body: &'a [u8],
    headers: Vec<(&'static str, String)>,
}

impl<'a> Response<'a> {
    fn new(status: &'a str, content_type: &'a str, body: &'a [u8]) -> Self {
        Self {
            status,
            content_type,
            body,
            headers: Vec::new(),
        }
    }

    fn text(status: &'a str, body: &'a str) -> Self {
        Self::new(status, "text/plain; charset=utf-8", body.as_bytes())
    }

    fn with(mut self, name: &'static str, value: String) -> Self {
        self.headers.push((name, value));
        self
    }

    async fn send<S: AsyncWrite + Unpin>(self, stream: &mut S) -> std::io::Result<()> {
        // `same-origin`, not `no-referrer`: under no-referrer Chromium posts the login form
        // with `Origin: null`, which the origin check must refuse.
        let mut head = format!(
            "HTTP/1.1 {}\r\nContent-Type: {}\r\nContent-Length: {}\r\nCache-Control: no-cache\r\nX-Content-Type-Options: nosniff\r\nX-Frame-Options: DENY\r\nReferrer-Policy: same-origin\r\nConnection: close\r\n",
            self.status,
            self.content_type,
            self.body.len()
        );
        for (name, value) in &self.headers {
            head.push_str(&format!("{name}: {value}\r\n"));
        }
        head.push_str("\r\n");
        stream.write_all(head.as_bytes()).await?;
        stream.write_all(self.body).await?;
        stream.shutdown().await
    }
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn login_page(robot: &str, message: &str) -> String {
    LOGIN_PAGE
        .replace("{{robot}}", &html_escape(robot))
        .replace("{{message}}", &html_escape(message))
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
) -> Result<(), String>
where
    S: AsyncRead + AsyncWrite + Unpin,
{
    let (head, rest) = match tokio::time::timeout(HEAD_TIMEOUT, read_head(&mut stream)).await {
        Ok(Ok(h)) => h,
        Ok(Err(e)) => {
            let _ = Response::text("400 Bad Request", &e).send(&mut stream).await;
            return Err(e);
        }
        Err(_) => return Err("no request head within 10 s".into()),
    };
    let io = |e: std::io::Error| e.to_string();
    if config.sessions.is_none() && !head.host_is_loopback() {
        tracing::warn!(%peer, host = head.header("Host"), "refused a request for another host name");
        return Response::text(
            "421 Misdirected Request",
            "this agent answers to its loopback address only (127.0.0.1 or localhost)",
        )
        .send(&mut stream)
        .await
        .map_err(io);
    }
    match (head.method.as_str(), head.path.as_str()) {
        ("GET", "/login") => {
            let page = login_page(config.keys.robot(), "");
            return Response::new("200 OK", "text/html; charset=utf-8", page.as_bytes())
                .send(&mut stream)
                .await
                .map_err(io);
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
                .map_err(io);
        }
        ("GET", _) => {}
        _ => {
            return Response::text(
                "405 Method Not Allowed",
                "only GET, and POST to /login and /logout",
            )
            .send(&mut stream)
            .await
            .map_err(io);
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
        return response.send(&mut stream).await.map_err(io);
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
            .map_err(io);
    }
    match static_file(&config.www, &head.path).await {
        Ok((content_type, body)) => Response::new("200 OK", content_type, &body)
            .send(&mut stream)
            .await
            .map_err(io),
        Err(status) => {
            let body = if status.starts_with("404") && head.path.starts_with("/pkg/") {
                "the page's WebAssembly is not built: run scripts/build-web"
            } else {
                status
            };
            Response::text(status, body).send(&mut stream).await.map_err(io)
        }
    }
}

/// `POST /login`: a session cookie and the page, or the login page again with why not.
async fn login<S>(
    mut stream: S,
    peer: SocketAddr,
    head: Head,
    rest: Vec<u8>,
    config: &FrontConfig,
) -> Result<(), String>
where
    S: AsyncRead + AsyncWrite + Unpin,
{
    let io = |e: std::io::Error| e.to_string();
    let Some(sessions) = &config.sessions else {
        return Response::text("303 See Other", "this agent needs no login")
            .with("Location", "/".into())
            .send(&mut stream)
            .await
            .map_err(io);
    };
    if !head.same_origin() {
        tracing::warn!(%peer, "refused a login posted from another origin");
        return Response::text("403 Forbidden", "the form's origin is not this agent")
            .send(&mut stream)
            .await
            .map_err(io);
    }
    let body = match tokio::time::timeout(HEAD_TIMEOUT, read_body(&mut stream, &head, rest)).await {
        Ok(Ok(b)) => b,
        Ok(Err(e)) => {
            return Response::text("400 Bad Request", &e)
                .send(&mut stream)
                .await
                .map_err(io);
        }
        Err(_) => return Err("no login body within 10 s".into()),
    };
    let fields = session::form_fields(&body).unwrap_or_default();
    let (name, password) = (
        fields.get("name").map(String::as_str).unwrap_or_default(),
        fields.get("password").map(String::as_str).unwrap_or_default(),
    );
    match sessions.login(peer.ip(), name, password).await {
        Ok((token, signed)) => {
            tracing::info!(%peer, user = signed.user, role = %signed.role, "signed in");
            Response::text("303 See Other", "signed in")
                .with("Location", "/".into())
                .with("Set-Cookie", session::set_cookie(&token))
                .send(&mut stream)
                .await
                .map_err(io)
        }
        Err(e) => {
            // Not the name: a password typed into the name field must not reach the log.
            tracing::warn!(%peer, "login refused: {e}");
            let status = match e {
                session::LoginError::Throttled(_) => "429 Too Many Requests",
                _ => "401 Unauthorized",
            };
            let page = login_page(config.keys.robot(), &e.to_string());
            Response::new(status, "text/html; charset=utf-8", page.as_bytes())
                .send(&mut stream)
                .await
                .map_err(io)
        }
    }
}

/// The file a path names under `www`, refusing anything that could leave it.
async fn static_file(www: &Path, path: &str) -> Result<(&'static str, Vec<u8>), &'static str> {
    let relative = if path == "/" {
        "index.html"
    } else {
        path.strip_prefix('/').unwrap_or(path)
    };
    let safe = !relative.is_empty()
        && relative.split('/').all(|c| {
            !c.is_empty()
                && !c.starts_with('.')
                && c.bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b"._-".contains(&b))
        });
    if !safe {
        return Err("404 Not Found");
    }
    let extension = relative.rsplit_once('.').map(|(_, e)| e).unwrap_or_default();
    let content_type = STATIC_CONTENT_TYPES
        .iter()
        .find(|(e, _)| *e == extension)
        .map(|(_, t)| *t)
        .ok_or("404 Not Found")?;
    match tokio::fs::read(www.join(relative)).await {
        Ok(body) => Ok((content_type, body)),
        Err(_) => Err("404 Not Found"),
    }
}

#[allow(clippy::too_many_arguments)]
async fn link<S>(
    mut stream: S,
    peer: SocketAddr,
    head: Head,
    rest: Vec<u8>,
    config: &FrontConfig,
    stats: &FrontStats,
    signed: Signed,
    token: Option<String>,
) -> Result<(), String>
where
    S: AsyncRead + AsyncWrite + Unpin,
{
    let io = |e: std::io::Error| e.to_string();
    let key = head.header("Sec-WebSocket-Key").map(str::to_owned);
    let upgrade = head.has_token("Connection", "upgrade") && head.has_token("Upgrade", "websocket");
    let (Some(key), true) = (key, upgrade) else {
        return Response::text("426 Upgrade Required", "/link is a WebSocket")
            .send(&mut stream)
            .await
            .map_err(io);
    };
    if !head.same_origin() {
        tracing::warn!(%peer, origin = head.header("Origin"), host = head.header("Host"), "refused a link from another origin");
        return Response::text("403 Forbidden", "the page's origin is not this agent")
            .send(&mut stream)
            .await
            .map_err(io);
    }
    if head.header("Sec-WebSocket-Version") != Some("13") || !rest.is_empty() {
        return Response::text("400 Bad Request", "WebSocket version 13 only")
            .send(&mut stream)
            .await
            .map_err(io);
    }
    // The slot is taken before any await, so pages upgrading at once cannot pass the limit
    // together; it is given back when this function returns, however it returns.
    let user = token.is_some().then_some(signed.user.as_str());
    let _slot = match LinkSlot::take(stats, &config.limits, signed.role, user) {
        Ok(slot) => slot,
        Err(why) => {
            tracing::warn!(%peer, "refused a link: {why}");
            return Response::text("503 Service Unavailable", why)
                .send(&mut stream)
                .await
                .map_err(io);
        }
    };
    let accept = derive_accept_key(key.as_bytes());
    let response = format!(
        "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: {accept}\r\n\r\n"
    );
    stream.write_all(response.as_bytes()).await.map_err(io)?;
    let client_config = WebSocketConfig::default()
        .max_message_size(Some(config.limits.max_client_frame))
        .max_frame_size(Some(config.limits.max_client_frame));
    let client = WebSocketStream::from_raw_socket(stream, WsRole::Server, Some(client_config)).await;
    let plugin = super::connect_plugin(config.plugin, &config.plugin_tls)
        .await
        .map_err(|e| format!("the plugin's WebSocket: {e}"))?;
    let user = signed.user.clone();
    tracing::info!(%peer, user, role = %signed.role, "page linked");
    let policy = LinkPolicy {
        keys: config.keys.clone(),
        role: signed.role,
    };
    // A session that ends (logged out, user removed or changed) ends its links too.
    let still_signed = || match (&config.sessions, &token) {
        (Some(sessions), Some(token)) => sessions.check(token).is_some_and(|s| s == signed),
        _ => true,
    };
    let signer = token.is_some().then(|| signed.user.clone());
    let result = pump(
        client,
        plugin,
        peer,
        stats,
        &policy,
        &config.limits,
        signer.as_deref(),
        still_signed,
    )
    .await;
    tracing::info!(%peer, user, "page unlinked");
    result
}

/// One of the front's link slots, held while a page is linked.
struct LinkSlot<'a> {
    stats: &'a FrontStats,
    user: Option<String>,
}

impl<'a> LinkSlot<'a> {
    /// Take a slot, or say why not: all taken, those left kept for operators, or the user's
    /// own share used up.
    fn take(
        stats: &'a FrontStats,
        limits: &FrontLimits,
        role: Role,
        user: Option<&str>,
    ) -> Result<Self, &'static str> {
        let max = if role == Role::Operator {
            limits.max_links
        } else {
            limits.max_links - limits.max_links / 4
        };
        let before = stats.open_links.fetch_add(1, Ordering::AcqRel);
        if before >= max {
            stats.open_links.fetch_sub(1, Ordering::AcqRel);
            return Err(if before >= limits.max_links {
                "too many pages linked"
            } else {
                "the pages left are kept for operators"
            });
        }
        let mut slot = Self { stats, user: None };
        if let Some(user) = user {
            let Ok(mut per_user) = stats.links_per_user.lock() else {
                return Err("too many pages linked");
            };
            let n = per_user.entry(user.to_owned()).or_default();
            if *n >= limits.max_links_per_user {
                return Err("this user has as many pages linked as one may");
            }
            *n += 1;
            slot.user = Some(user.to_owned());
        }
        Ok(slot)
    }
}

impl Drop for LinkSlot<'_> {
    fn drop(&mut self) {
        self.stats.open_links.fetch_sub(1, Ordering::AcqRel);
        if let Some(user) = &self.user
            && let Ok(mut per_user) = self.stats.links_per_user.lock()
            && let Some(n) = per_user.get_mut(user)
        {
            *n = n.saturating_sub(1);
            if *n == 0 {
                per_user.remove(user);
            }
        }
    }
}

/// An error frame for a refused frame: with its sequence when it asked for an answer, so the
/// page's pending request fails, and without one otherwise (the page shows it as a problem).
fn refusal(frame: &[u8], why: &str) -> Option<Vec<u8>> {
    let sequence = (frame.first().is_some_and(|b| b & 0x80 != 0))
        .then(|| {
            frame
                .get(1..5)
                .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
        })
        .flatten();
    ServerFrame {
        sequence,
        message: ServerMessage::Error {
            message: format!("refused by the Saner agent: {why}"),
        },
    }
    .encode()
    .ok()
}

/// A token bucket: `rate` a second, up to twice that at once.
#[derive(Debug)]
struct RateLimit {
    rate: f64,
    tokens: f64,
    last: Instant,
}

impl RateLimit {
    fn new(per_second: u32) -> Self {
        let rate = f64::from(per_second.max(1));
        Self {
            rate,
            tokens: 2.0 * rate,
            last: Instant::now(),
        }
    }

    fn take(&mut self) -> bool {
        let now = Instant::now();
        self.tokens =
            (self.tokens + now.duration_since(self.last).as_secs_f64() * self.rate).min(2.0 * self.rate);
        self.last = now;
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// A label request with its `by` set to the signed-in user, so the labels' history says who
/// made each change whatever the page claims.
fn stamp_label(mut frame: ClientFrame, user: &str) -> Result<Vec<u8>, String> {
    let payload = match &mut frame.message {
        ClientMessage::Put { payload, .. } | ClientMessage::PublisherPut { payload, .. } => payload,
        _ => return Ok(frame.encode()),
    };
    let mut request = Request::decode(payload).map_err(|e| e.to_string())?;
    if let RequestBody::Label { by, .. } = &mut request.body {
        *by = Some(format!("{user} via page"));
    }
    *payload = request.encode();
    Ok(frame.encode())
}

#[allow(clippy::too_many_arguments)]
async fn pump<C, P>(
    client: WebSocketStream<C>,
    plugin: WebSocketStream<P>,
    peer: SocketAddr,
    stats: &FrontStats,
    policy: &LinkPolicy,
    limits: &FrontLimits,
    signer: Option<&str>,
    still_signed: impl Fn() -> bool,
) -> Result<(), String>
where
    C: AsyncRead + AsyncWrite + Unpin,
    P: AsyncRead + AsyncWrite + Unpin,
{
    let (mut client_tx, mut client_rx) = client.split();
    let (mut plugin_tx, mut plugin_rx) = plugin.split();
    // Refusals, pings and the plugin's frames all go to the client, through one queue.
    let (to_client, mut to_client_rx) = tokio::sync::mpsc::channel::<Message>(CLIENT_QUEUE);
    let down = {
        let to_client = to_client.clone();
        async move {
            // The plugin's socket is always drained (it queues without bound behind it); a
            // page that does not keep up loses frames instead.
            while let Some(m) = plugin_rx.next().await {
                match m {
                    Ok(m @ Message::Binary(_)) => match to_client.try_send(m) {
                        Ok(()) => {}
                        Err(tokio::sync::mpsc::error::TrySendError::Full(_)) => {
                            stats.dropped_frames.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(tokio::sync::mpsc::error::TrySendError::Closed(_)) => break,
                    },
                    Ok(Message::Close(_)) | Err(_) => break,
                    Ok(_) => {}
                }
            }
        }
    };
    let writer = async move {
        while let Some(m) = to_client_rx.recv().await {
            if client_tx.send(m).await.is_err() {
                break;
            }
        }
        let _ = client_tx.close().await;
    };
    let up = async move {
        let mut refused = 0u32;
        let mut refuse = |bytes: &[u8], why: &str| {
            refused = refused.saturating_add(1);
            stats.refused_frames.fetch_add(1, Ordering::Relaxed);
            // A client sending garbage in a loop must not flood the log.
            if refused <= REFUSALS_LOGGED {
                tracing::warn!(%peer, role = %policy.role, "refused a frame of {} bytes: {why}", bytes.len());
            }
            if CLIENT_QUEUE - to_client.capacity() < REFUSAL_QUEUE
                && let Some(reply) = refusal(bytes, why)
            {
                let _ = to_client.try_send(Message::Binary(reply.into()));
            }
        };
        let mut declared = Declarations::default();
        let mut rate = RateLimit::new(limits.messages_per_second);
        let mut last_heard = Instant::now();
        let mut ping = tokio::time::interval(limits.idle_timeout / 3);
        ping.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        ping.tick().await;
        loop {
            let m = tokio::select! {
                m = client_rx.next() => m,
                _ = ping.tick() => {
                    if last_heard.elapsed() >= limits.idle_timeout {
                        tracing::info!(%peer, "unlinked a page silent for {:?}", limits.idle_timeout);
                        break;
                    }
                    if !still_signed() {
                        tracing::info!(%peer, "unlinked a page whose session ended");
                        break;
                    }
                    let _ = to_client.try_send(Message::Ping(Vec::new().into()));
                    continue;
                }
            };
            let m = match m {
                Some(Ok(m)) => m,
                Some(Err(e)) => {
                    tracing::warn!(%peer, "page link closed: {e}");
                    break;
                }
                None => break,
            };
            last_heard = Instant::now();
            let bytes = match m {
                Message::Binary(b) => b,
                Message::Text(_) => {
                    refuse(&[], "the link speaks binary frames only");
                    continue;
                }
                Message::Close(_) => break,
                _ => continue,
            };
            // Every frame costs a token, refused ones too, so garbage is no cheaper to send
            // than requests; only an operator's stop goes through whatever the rate.
            let frame = ClientFrame::decode(&bytes);
            let checked = frame
                .as_ref()
                .map_err(ToString::to_string)
                .and_then(|f| policy.check(&f.message, &declared));
            if checked != Ok(Admitted::Stop) && !rate.take() {
                stats.rate_limited_frames.fetch_add(1, Ordering::Relaxed);
                refuse(
                    &bytes,
                    &format!("over {} messages a second", limits.messages_per_second),
                );
                continue;
            }
            let frame = match (frame, checked) {
                (Ok(frame), Ok(_)) => frame,
                (_, Err(e)) => {
                    refuse(&bytes, &e);
                    continue;
                }
                (Err(e), Ok(_)) => {
                    refuse(&bytes, &e.to_string());
                    continue;
                }
            };
            // A user removed or changed since the last ping publishes nothing more.
            let publishes = matches!(
                frame.message,
                ClientMessage::Put { .. }
                    | ClientMessage::PublisherPut { .. }
                    | ClientMessage::DeclarePublisher { .. }
            );
            if publishes && !still_signed() {
                tracing::info!(%peer, "unlinked a page whose session ended");
                break;
            }
            // The agent reads the same request bodies on both keys, so both are signed.
            let labelling = matches!(
                declared.request_key(&frame.message, &policy.keys),
                Some(RequestKey::Label | RequestKey::Browse)
            );
            declared.apply(&frame.message, &policy.keys);
            tracing::trace!(%peer, kind = frame.message.kind(), "forwarded");
            let bytes = match signer {
                Some(user) if labelling => match stamp_label(frame, user) {
                    Ok(stamped) => stamped.into(),
                    Err(e) => {
                        refuse(&bytes, &format!("not a label request: {e}"));
                        continue;
                    }
                },
                _ => bytes,
            };
            stats.forwarded_frames.fetch_add(1, Ordering::Relaxed);
            if plugin_tx.send(Message::Binary(bytes)).await.is_err() {
                break;
            }
        }
        if refused > REFUSALS_LOGGED {
            tracing::warn!(%peer, "refused {refused} frames on this link in all");
        }
        let _ = plugin_tx.close().await;
    };
    tokio::pin!(down, writer, up);
    // The link ends when either side goes (or the page stops reading); dropping the other
    // halves closes both sockets.
    tokio::select! {
        _ = &mut down => {}
        _ = &mut up => {}
        _ = &mut writer => {}
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_heads_parse_and_odd_ones_are_refused() {
        let h = parse_head(b"GET /pkg/a.js?x=1 HTTP/1.1\r\nHost: h\r\nConnection: keep-alive, Upgrade")
            .expect("parses");
        assert_eq!(h.path, "/pkg/a.js");
        assert!(h.has_token("connection", "upgrade"));
        assert!(parse_head(b"GET /\r\n").is_err());
        assert!(parse_head(b"GET / SPDY/3").is_err());
        assert!(parse_head(b"GET / HTTP/1.1\r\nno colon").is_err());
    }

    #[test]
    fn a_refusal_carries_the_sequence_of_requests_that_asked() {
        let sequence = |frame: &[u8]| {
            ServerFrame::decode(&refusal(frame, "bad").expect("an answer"))
                .expect("decodes")
                .sequence
        };
        assert_eq!(sequence(&[0x90, 7, 0, 0, 0]), Some(7));
        assert_eq!(sequence(&[0x02, 1, 0, 0, 0]), None);
        assert_eq!(sequence(&[0x82, 1]), None);
        assert_eq!(sequence(&[]), None);
        let f = ServerFrame::decode(&refusal(&[0x82, 1, 0, 0, 0, 9], "why").expect("an answer"))
            .expect("decodes");
        assert_eq!(
            f.message,
            ServerMessage::Error {
                message: "refused by the Saner agent: why".into()
            }
        );
    }

    #[test]
    fn label_requests_are_signed_with_the_session_user() {
        use saner_shared::wire::remote_api::{Encoding, Qos};
        let request = Request {
            id: 4,
            body: RequestBody::Label {
                name: "demo-1".into(),
                task: Some("open-oven".into()),
                mark: vec![],
                unmark: vec![],
                verdict: None,
                by: Some("somebody else".into()),
            },
        };
        let frame = ClientFrame::new(ClientMessage::Put {
            key: "saner/r/request/label".into(),
            payload: request.encode(),
            encoding: Encoding::json(),
            attachment: None,
            timestamp: None,
            qos: Qos::default(),
        });
        let stamped = ClientFrame::decode(&stamp_label(frame, "ada").expect("stamped")).expect("decodes");
        let ClientMessage::Put { payload, .. } = stamped.message else {
            panic!("still a put");
        };
        match Request::decode(&payload).expect("a request").body {
            RequestBody::Label { by, task, .. } => {
                assert_eq!(by.as_deref(), Some("ada via page"));
                assert_eq!(task.as_deref(), Some("open-oven"));
            }
            other => panic!("{other:?}"),
        }
        let junk = ClientFrame::new(ClientMessage::Put {
            key: "saner/r/request/label".into(),
            payload: b"not json".to_vec(),
            encoding: Encoding::json(),
            attachment: None,
            timestamp: None,
            qos: Qos::default(),
        });
        assert!(stamp_label(junk, "ada").is_err());
    }

    #[test]
    fn host_names_other_than_loopback_are_told_apart() {
        let host = |h: &str| Head {
            headers: vec![("Host".into(), h.into())],
            ..Head::default()
        };
        for ok in [
            "127.0.0.1:8080",
            "127.0.0.2",
            "localhost:80",
            "LOCALHOST",
            "[::1]:8080",
        ] {
            assert!(host(ok).host_is_loopback(), "{ok}");
        }
        for bad in [
            "evil.example:8080",
            "192.168.1.5:8080",
            "[fe80::1]:80",
            "",
            "127.0.0.1.evil.example",
        ] {
            assert!(!host(bad).host_is_loopback(), "{bad}");
        }
    }

    #[test]
    fn one_address_holds_a_bounded_number_of_connections() {
        let open = ConnectionsByAddress::default();
        let a: IpAddr = "127.0.0.1".parse().expect("ip");
        let b: IpAddr = "127.0.0.2".parse().expect("ip");
        let mut held: Vec<AddressSlot> = (0..3).map(|_| open.take(a, 3).expect("under the cap")).collect();
        assert!(
            open.take(a, 3).is_none(),
            "a fourth from the same address is refused"
        );
        let other = open.take(b, 3).expect("another address has its own count");
        held.pop();
        let again = open.take(a, 3).expect("a closed connection frees its place");
        drop(held);
        drop(again);
        drop(other);
        assert_eq!(open.count(a), 0);
        assert!(
            open.open.lock().expect("lock").is_empty(),
            "addresses with nothing open are forgotten"
        );
    }

    #[test]
    fn the_rate_limit_allows_a_burst_then_the_rate() {
        let mut rate = RateLimit::new(10);
        let burst = (0..100).filter(|_| rate.take()).count();
        assert_eq!(burst, 20, "twice the rate at once");
        std::thread::sleep(Duration::from_millis(250));
        let refilled = (0..100).filter(|_| rate.take()).count();
        assert!(
            (2..20).contains(&refilled),
            "{refilled} after a quarter second at 10/s"
        );
    }

    #[tokio::test]
    async fn static_paths_cannot_leave_the_folder() {
        let dir = std::env::temp_dir().join(format!("saner-www-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("pkg")).expect("dir");
        std::fs::write(dir.join("index.html"), "<p>hi").expect("write");
        std::fs::write(dir.join("pkg/a.wasm"), [0, 97, 115, 109]).expect("write");
        assert_eq!(
            static_file(&dir, "/").await.expect("index").0,
            "text/html; charset=utf-8"
        );
        assert_eq!(
            static_file(&dir, "/pkg/a.wasm").await.expect("wasm").0,
            "application/wasm"
        );
        for bad in [
            "/../etc/passwd",
            "/pkg/../index.html",
            "/.git/config",
            "//index.html",
            "/index.html.bak",
            "/pkg/",
        ] {
            assert!(static_file(&dir, bad).await.is_err(), "{bad}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
