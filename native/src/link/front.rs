//! The page's HTTP front: static files, and `/link`, the WebSocket that is forwarded to the
//! remote-api plugin frame by frame after saner-shared's codec has read it.
//!
//! A client frame the codec cannot read, of a kind the page never sends, or over the size
//! limit is refused: logged, counted, answered with an error frame when the client asked for
//! an answer, and never passed on. An oversize WebSocket message ends that client's
//! connection only (tungstenite cannot resynchronise after it); the agent and other clients go
//! on.

use futures::{SinkExt, StreamExt};
use saner_shared::wire::keys::{KeyKind, RobotKeys};
use saner_shared::wire::remote_api::{ClientFrame, ClientMessage, ServerFrame, ServerMessage};
use std::collections::HashSet;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio_tungstenite::WebSocketStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::handshake::derive_accept_key;
use tokio_tungstenite::tungstenite::protocol::{Role, WebSocketConfig};

const MAX_REQUEST_HEAD: usize = 16 * 1024;
/// Pages linked at once; more are answered 503.
const MAX_LINKS: u64 = 32;
/// Publishers and subscribers one page may hold (the page itself needs one subscriber).
const MAX_DECLARATIONS: usize = 64;
/// Frames queued for one page; a page that does not keep up loses clouds, never the agent's
/// memory.
const CLIENT_QUEUE: usize = 64;
const HEAD_TIMEOUT: Duration = Duration::from_secs(10);

/// What the front has seen, for the status message and tests.
#[derive(Debug, Default)]
pub struct FrontStats {
    pub connections: AtomicU64,
    pub open_links: AtomicU64,
    pub forwarded_frames: AtomicU64,
    pub refused_frames: AtomicU64,
    /// Frames for a page dropped because it did not keep up.
    pub dropped_frames: AtomicU64,
}

impl FrontStats {
    pub fn refused(&self) -> u64 {
        self.refused_frames.load(Ordering::Relaxed)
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

pub(super) struct FrontConfig {
    pub plugin: SocketAddr,
    pub www: PathBuf,
    pub max_client_frame: usize,
    pub keys: RobotKeys,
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

pub(super) async fn serve(listener: TcpListener, config: FrontConfig, stats: Arc<FrontStats>) {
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
        let config = config.clone();
        let stats = stats.clone();
        tokio::spawn(async move {
            if let Err(e) = connection(stream, peer, &config, &stats).await {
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

async fn read_head(stream: &mut TcpStream) -> Result<(Head, Vec<u8>), String> {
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

async fn respond(
    stream: &mut TcpStream,
    status: &str,
    content_type: &str,
    body: &[u8],
) -> std::io::Result<()> {
    let head = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\nCache-Control: no-cache\r\nX-Content-Type-Options: nosniff\r\nConnection: close\r\n\r\n",
        body.len()
    );
    stream.write_all(head.as_bytes()).await?;
    stream.write_all(body).await?;
    stream.shutdown().await
}

async fn connection(
    mut stream: TcpStream,
    peer: SocketAddr,
    config: &FrontConfig,
    stats: &FrontStats,
) -> Result<(), String> {
    let (head, rest) = match tokio::time::timeout(HEAD_TIMEOUT, read_head(&mut stream)).await {
        Ok(Ok(h)) => h,
        Ok(Err(e)) => {
            let _ = respond(&mut stream, "400 Bad Request", "text/plain", e.as_bytes()).await;
            return Err(e);
        }
        Err(_) => return Err("no request head within 10 s".into()),
    };
    if head.method != "GET" {
        let _ = respond(&mut stream, "405 Method Not Allowed", "text/plain", b"only GET").await;
        return Ok(());
    }
    if head.path == "/link" {
        return link(stream, peer, head, rest, config, stats).await;
    }
    if head.path == "/link-info" {
        let body =
            serde_json::json!({ "robot": config.keys.robot(), "agent_version": env!("CARGO_PKG_VERSION") });
        let _ = respond(
            &mut stream,
            "200 OK",
            "application/json",
            body.to_string().as_bytes(),
        )
        .await;
        return Ok(());
    }
    match static_file(&config.www, &head.path).await {
        Ok((content_type, body)) => respond(&mut stream, "200 OK", content_type, &body)
            .await
            .map_err(|e| e.to_string()),
        Err(status) => {
            let body = if status.starts_with("404") && head.path.starts_with("/pkg/") {
                "the page's WebAssembly is not built: run scripts/build-web".to_owned()
            } else {
                status.to_owned()
            };
            respond(&mut stream, status, "text/plain; charset=utf-8", body.as_bytes())
                .await
                .map_err(|e| e.to_string())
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

async fn link(
    mut stream: TcpStream,
    peer: SocketAddr,
    head: Head,
    rest: Vec<u8>,
    config: &FrontConfig,
    stats: &FrontStats,
) -> Result<(), String> {
    let key = head.header("Sec-WebSocket-Key").map(str::to_owned);
    let upgrade = head.has_token("Connection", "upgrade") && head.has_token("Upgrade", "websocket");
    let (Some(key), true) = (key, upgrade) else {
        let _ = respond(
            &mut stream,
            "426 Upgrade Required",
            "text/plain",
            b"/link is a WebSocket",
        )
        .await;
        return Ok(());
    };
    // A browser always sends its page's origin: refuse a page from elsewhere (another site the
    // supervisor has open must not drive the robot through this loopback address).
    if let Some(origin) = head.header("Origin") {
        let host = head.header("Host").unwrap_or_default();
        let origin_host = origin
            .strip_prefix("http://")
            .or_else(|| origin.strip_prefix("https://"))
            .unwrap_or_default();
        if origin_host.is_empty() || !origin_host.eq_ignore_ascii_case(host) {
            tracing::warn!(%peer, origin, host, "refused a link from another origin");
            let _ = respond(
                &mut stream,
                "403 Forbidden",
                "text/plain",
                b"the page's origin is not this agent",
            )
            .await;
            return Ok(());
        }
    }
    if stats.open() >= MAX_LINKS {
        let _ = respond(
            &mut stream,
            "503 Service Unavailable",
            "text/plain",
            b"too many pages linked",
        )
        .await;
        return Ok(());
    }
    if head.header("Sec-WebSocket-Version") != Some("13") || !rest.is_empty() {
        let _ = respond(
            &mut stream,
            "400 Bad Request",
            "text/plain",
            b"WebSocket version 13 only",
        )
        .await;
        return Ok(());
    }
    let accept = derive_accept_key(key.as_bytes());
    let response = format!(
        "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: {accept}\r\n\r\n"
    );
    stream
        .write_all(response.as_bytes())
        .await
        .map_err(|e| e.to_string())?;
    let client_config = WebSocketConfig::default()
        .max_message_size(Some(config.max_client_frame))
        .max_frame_size(Some(config.max_client_frame));
    let client = WebSocketStream::from_raw_socket(stream, Role::Server, Some(client_config)).await;
    let (plugin, _) = tokio_tungstenite::connect_async(format!("ws://{}", config.plugin))
        .await
        .map_err(|e| format!("the plugin's WebSocket: {e}"))?;
    stats.open_links.fetch_add(1, Ordering::Relaxed);
    tracing::info!(%peer, "page linked");
    let result = pump(client, plugin, peer, stats, &config.keys).await;
    stats.open_links.fetch_sub(1, Ordering::Relaxed);
    tracing::info!(%peer, "page unlinked");
    result
}

/// The error frame the plugin itself would send, for a refused request that wants an answer.
fn refusal(frame: &[u8], why: &str) -> Option<Vec<u8>> {
    let sequence = (frame.first()? & 0x80 != 0)
        .then(|| {
            frame
                .get(1..5)
                .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
        })
        .flatten()?;
    ServerFrame {
        sequence: Some(sequence),
        message: ServerMessage::Error {
            message: format!("refused by the Saner agent: {why}"),
        },
    }
    .encode()
    .ok()
}

/// Whether a page may send `message`: it may publish only on this robot's request keys,
/// subscribe only under `saner/`, and hold at most [`MAX_DECLARATIONS`].
fn allowed(
    message: &ClientMessage,
    keys: &RobotKeys,
    declared: &mut HashSet<(bool, u32)>,
) -> Result<(), String> {
    let publishable = |key: &str| match keys.classify(key) {
        Some(KeyKind::Request(_)) => Ok(()),
        _ => Err(format!(
            "a page may only publish on {}'s request keys, not {key}",
            keys.robot()
        )),
    };
    let mut declare = |publisher: bool, id: u32| {
        if declared.len() >= MAX_DECLARATIONS && !declared.contains(&(publisher, id)) {
            return Err(format!("more than {MAX_DECLARATIONS} publishers and subscribers"));
        }
        declared.insert((publisher, id));
        Ok(())
    };
    match message {
        ClientMessage::DeclarePublisher { id, key, .. } => {
            publishable(key)?;
            declare(true, *id)?;
        }
        ClientMessage::DeclareSubscriber { id, key, .. } => {
            if !key.starts_with("saner/") {
                return Err(format!("a page may only subscribe under saner/, not {key}"));
            }
            declare(false, *id)?;
        }
        ClientMessage::UndeclarePublisher { id } => {
            declared.remove(&(true, *id));
        }
        ClientMessage::UndeclareSubscriber { id } => {
            declared.remove(&(false, *id));
        }
        ClientMessage::Put { key, .. } => publishable(key)?,
        // The plugin refuses a publisher id it did not accept, and every accepted one passed
        // the key check above.
        ClientMessage::PublisherPut { .. } | ClientMessage::Ping => {}
    }
    Ok(())
}

async fn pump<C, P>(
    client: WebSocketStream<C>,
    plugin: WebSocketStream<P>,
    peer: SocketAddr,
    stats: &FrontStats,
    keys: &RobotKeys,
) -> Result<(), String>
where
    C: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
    P: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    let (mut client_tx, mut client_rx) = client.split();
    let (mut plugin_tx, mut plugin_rx) = plugin.split();
    // Refusals and the plugin's frames both go to the client, through one queue.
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
        let mut refusals_logged = 0u32;
        let mut declared = HashSet::new();
        while let Some(m) = client_rx.next().await {
            let m = match m {
                Ok(m) => m,
                Err(e) => {
                    tracing::warn!(%peer, "page link closed: {e}");
                    break;
                }
            };
            let bytes = match m {
                Message::Binary(b) => b,
                Message::Text(_) => {
                    stats.refused_frames.fetch_add(1, Ordering::Relaxed);
                    if refusals_logged < 20 {
                        refusals_logged += 1;
                        tracing::warn!(%peer, "refused a text frame: the link speaks binary frames only");
                    }
                    continue;
                }
                Message::Close(_) => break,
                _ => continue,
            };
            let checked = ClientFrame::decode(&bytes)
                .map_err(|e| e.to_string())
                .and_then(|frame| allowed(&frame.message, keys, &mut declared).map(|()| frame));
            match checked {
                Ok(frame) => {
                    tracing::trace!(%peer, kind = frame.message.kind(), "forwarded");
                    stats.forwarded_frames.fetch_add(1, Ordering::Relaxed);
                    if plugin_tx.send(Message::Binary(bytes)).await.is_err() {
                        break;
                    }
                }
                Err(e) => {
                    stats.refused_frames.fetch_add(1, Ordering::Relaxed);
                    // A client sending garbage in a loop must not flood the log.
                    if refusals_logged < 20 {
                        refusals_logged += 1;
                        tracing::warn!(%peer, "refused a frame of {} bytes: {e}", bytes.len());
                    }
                    if let Some(reply) = refusal(&bytes, &e) {
                        let _ = to_client.try_send(Message::Binary(reply.into()));
                    }
                }
            }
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
    fn a_refusal_answers_only_requests_that_asked() {
        assert!(refusal(&[0x82, 1, 0, 0, 0, 9], "x").is_some());
        assert!(refusal(&[0x02, 1, 0, 0, 0], "x").is_none());
        assert!(refusal(&[0x82, 1], "x").is_none());
        let f =
            ServerFrame::decode(&refusal(&[0x90, 7, 0, 0, 0], "bad").expect("an answer")).expect("decodes");
        assert_eq!(f.sequence, Some(7));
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
