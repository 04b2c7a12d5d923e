//! `/link`: the WebSocket between a page and the remote-api plugin, every client frame read,
//! admitted by the role policy and rate-limited before it is passed on.

use super::*;
use crate::link::policy::{Admitted, Declarations, LinkPolicy};
use crate::link::session::Signed;
use futures::{SinkExt, StreamExt};
use saner_shared::wire::access::Role;
use saner_shared::wire::keys::RequestKey;
use saner_shared::wire::messages::{JsonMessage, Request, RequestBody};
use saner_shared::wire::remote_api::{ClientFrame, ClientMessage, ServerFrame, ServerMessage};
use std::net::SocketAddr;
use std::sync::atomic::Ordering;
use std::time::Instant;
use tokio::io::{AsyncRead, AsyncWrite, AsyncWriteExt};
use tokio_tungstenite::WebSocketStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::handshake::derive_accept_key;
use tokio_tungstenite::tungstenite::protocol::{Role as WsRole, WebSocketConfig};

#[allow(clippy::too_many_arguments)]
pub(super) async fn link<S>(
    mut stream: S,
    peer: SocketAddr,
    head: Head,
    rest: Vec<u8>,
    config: &FrontConfig,
    stats: &FrontStats,
    signed: Signed,
    token: Option<String>,
) -> Result<(), FrontError>
where
    S: AsyncRead + AsyncWrite + Unpin,
{
    let key = head.header("Sec-WebSocket-Key").map(str::to_owned);
    let upgrade = head.has_token("Connection", "upgrade") && head.has_token("Upgrade", "websocket");
    let (Some(key), true) = (key, upgrade) else {
        return Response::text("426 Upgrade Required", "/link is a WebSocket")
            .send(&mut stream)
            .await
            .map_err(FrontError::from);
    };
    if !head.same_origin() {
        tracing::warn!(%peer, origin = head.header("Origin"), host = head.header("Host"), "refused a link from another origin");
        return Response::text("403 Forbidden", "the page's origin is not this agent")
            .send(&mut stream)
            .await
            .map_err(FrontError::from);
    }
    if head.header("Sec-WebSocket-Version") != Some("13") || !rest.is_empty() {
        return Response::text("400 Bad Request", "WebSocket version 13 only")
            .send(&mut stream)
            .await
            .map_err(FrontError::from);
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
                .map_err(FrontError::from);
        }
    };
    let accept = derive_accept_key(key.as_bytes());
    let response = format!(
        "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: {accept}\r\n\r\n"
    );
    stream
        .write_all(response.as_bytes())
        .await
        .map_err(FrontError::from)?;
    let client_config = WebSocketConfig::default()
        .max_message_size(Some(config.limits.max_client_frame))
        .max_frame_size(Some(config.limits.max_client_frame));
    let client = WebSocketStream::from_raw_socket(stream, WsRole::Server, Some(client_config)).await;
    let plugin = crate::link::connect_plugin(config.plugin, &config.plugin_tls)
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
pub(super) struct LinkSlot<'a> {
    pub(super) stats: &'a FrontStats,
    pub(super) user: Option<String>,
}

impl<'a> LinkSlot<'a> {
    /// Take a slot, or say why not: all taken, those left kept for operators, or the user's
    /// own share used up.
    pub(super) fn take(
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
pub(super) fn refusal(frame: &[u8], why: &str) -> Option<Vec<u8>> {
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
pub(super) struct RateLimit {
    pub(super) rate: f64,
    pub(super) tokens: f64,
    pub(super) last: Instant,
}

impl RateLimit {
    pub(super) fn new(per_second: u32) -> Self {
        let rate = f64::from(per_second.max(1));
        Self {
            rate,
            tokens: 2.0 * rate,
            last: Instant::now(),
        }
    }

    pub(super) fn take(&mut self) -> bool {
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
pub(super) fn stamp_label(mut frame: ClientFrame, user: &str) -> Result<Vec<u8>, FrontError> {
    let payload = match &mut frame.message {
        ClientMessage::Put { payload, .. } | ClientMessage::PublisherPut { payload, .. } => payload,
        _ => return Ok(frame.encode()),
    };
    let mut request = Request::decode(payload)?;
    if let RequestBody::Label { by, .. } = &mut request.body {
        *by = Some(format!("{user} via page"));
    }
    *payload = request.encode();
    Ok(frame.encode())
}

#[allow(clippy::too_many_arguments)]
pub(super) async fn pump<C, P>(
    client: WebSocketStream<C>,
    plugin: WebSocketStream<P>,
    peer: SocketAddr,
    stats: &FrontStats,
    policy: &LinkPolicy,
    limits: &FrontLimits,
    signer: Option<&str>,
    still_signed: impl Fn() -> bool,
) -> Result<(), FrontError>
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
