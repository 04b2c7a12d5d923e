//! The binary protocol of Zenoh's remote-api plugin, the subset Saner's page speaks.
//!
//! Kept whole: the remote-api protocol's codec, with its tests against the plugin's own byte
//! layout.
//!
//! `zenoh-plugin-remote-api` =1.10.2 (`src/interface/mod.rs`, `src/lib.rs`): every WebSocket
//! message is binary, one header byte (`id & 0x7f`, bit 7 set when a `u32` LE sequence id
//! follows and the plugin must answer it), then the body in zenoh-ext's serialisation. The
//! ids are the positions in the plugin's `InRemoteMessage` and `OutRemoteMessage` enums. The
//! protocol is internal to Zenoh and has changed before, so the agent pins the plugin and
//! `native/tests/link` checks this codec against the real plugin.
//!
//! The agent decodes every frame a client sends with [`ClientFrame::decode`] before the plugin
//! sees it: a frame this codec cannot read, or of a kind the page never sends, is refused
//! there.

use super::WireError;
use super::bytes::{Reader, Writer};

/// Client-to-plugin message ids (`InRemoteMessage`).
pub mod client_id {
    pub const DECLARE_PUBLISHER: u8 = 0;
    pub const UNDECLARE_PUBLISHER: u8 = 1;
    pub const DECLARE_SUBSCRIBER: u8 = 2;
    pub const UNDECLARE_SUBSCRIBER: u8 = 3;
    pub const PUT: u8 = 14;
    pub const DELETE: u8 = 15;
    pub const PUBLISHER_PUT: u8 = 16;
    pub const PING: u8 = 25;
    /// The last id the plugin knows (`UndeclareLinkEventsListener`).
    pub const LAST: u8 = 36;
}

/// Plugin-to-client message ids (`OutRemoteMessage`).
pub mod server_id {
    pub const PING_ACK: u8 = 0;
    pub const OK: u8 = 1;
    pub const ERROR: u8 = 2;
    pub const SAMPLE: u8 = 5;
    /// The last id the plugin sends (`LinkEventUpdate`).
    pub const LAST: u8 = 14;
}

const ACK_BIT: u8 = 0x80;

/// Zenoh's encoding: a registered id and an optional schema (`""` = none).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Encoding {
    pub id: u16,
    pub schema: String,
}

impl Encoding {
    /// `zenoh/bytes`, Zenoh's id 0: opaque bytes.
    pub const BYTES: u16 = 0;
    /// `application/json`, Zenoh's id 5 (`zenoh::bytes::Encoding::APPLICATION_JSON`).
    pub const JSON: u16 = 5;

    pub fn bytes() -> Self {
        Self::default()
    }

    pub fn json() -> Self {
        Self {
            id: Self::JSON,
            schema: String::new(),
        }
    }

    fn write(&self, w: &mut Writer) {
        w.u16(self.id);
        w.str(&self.schema);
    }

    fn read(r: &mut Reader<'_>) -> Result<Self, WireError> {
        Ok(Self {
            id: r.u16("encoding id")?,
            schema: r.str("encoding schema")?.to_owned(),
        })
    }
}

/// Where a subscriber takes samples from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Locality {
    SessionLocal,
    Remote,
    #[default]
    Any,
}

impl Locality {
    fn code(self) -> u8 {
        match self {
            Self::SessionLocal => 0,
            Self::Remote => 1,
            Self::Any => 2,
        }
    }

    fn from_code(code: u8) -> Result<Self, WireError> {
        match code {
            0 => Ok(Self::SessionLocal),
            1 => Ok(Self::Remote),
            2 => Ok(Self::Any),
            other => Err(WireError::Invalid {
                what: "locality",
                why: format!("{other} is not 0, 1 or 2"),
            }),
        }
    }
}

/// The plugin's packed QoS byte, `llrecppp`: priority (1 real-time … 7 background),
/// congestion control (1 = block), express, reliability (1 = reliable), locality.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos(pub u8);

impl Qos {
    pub fn new(priority: u8, block: bool, express: bool, reliable: bool, locality: Locality) -> Self {
        Self(
            (priority & 0b111)
                | (u8::from(block) << 3)
                | (u8::from(express) << 4)
                | (u8::from(reliable) << 5)
                | (locality.code() << 6),
        )
    }

    pub fn priority(self) -> u8 {
        self.0 & 0b111
    }

    pub fn reliable(self) -> bool {
        self.0 & (1 << 5) != 0
    }
}

impl Default for Qos {
    /// Data priority (5), drop when congested, reliable, any locality: the plugin's own
    /// defaults for a publisher.
    fn default() -> Self {
        Self::new(5, false, false, true, Locality::Any)
    }
}

/// An HLC timestamp: NTP64 time and the 16-byte id of the clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timestamp {
    pub ntp64: u64,
    pub id: [u8; 16],
}

fn write_timestamp(w: &mut Writer, t: &Option<Timestamp>) {
    match t {
        Some(t) => {
            w.bool(true);
            w.u64(t.ntp64);
            w.bytes(&t.id);
        }
        None => w.bool(false),
    }
}

fn read_timestamp(r: &mut Reader<'_>) -> Result<Option<Timestamp>, WireError> {
    if !r.bool("timestamp present")? {
        return Ok(None);
    }
    let ntp64 = r.u64("timestamp time")?;
    let id = r.bytes("timestamp id")?;
    let id: [u8; 16] = id.try_into().map_err(|_| WireError::Invalid {
        what: "timestamp id",
        why: format!("{} bytes, not 16", id.len()),
    })?;
    Ok(Some(Timestamp { ntp64, id }))
}

fn write_opt_bytes(w: &mut Writer, v: &Option<Vec<u8>>) {
    match v {
        Some(b) => {
            w.bool(true);
            w.bytes(b);
        }
        None => w.bool(false),
    }
}

fn read_opt_bytes(r: &mut Reader<'_>, what: &'static str) -> Result<Option<Vec<u8>>, WireError> {
    Ok(if r.bool(what)? {
        Some(r.bytes(what)?.to_vec())
    } else {
        None
    })
}

/// A key expression as the page may use it: non-empty, ASCII without spaces or Zenoh's
/// reserved `#`, `?`, `$`, and no empty chunk. Zenoh checks more when it canonises; this
/// catches what would be a client's mistake before the plugin sees it.
pub fn check_key_expr(key: &str) -> Result<(), WireError> {
    let bad = |why: &str| {
        Err(WireError::Invalid {
            what: "key expression",
            why: format!("{key:?}: {why}"),
        })
    };
    if key.is_empty() || key.len() > 1024 {
        return bad("empty or over 1,024 bytes");
    }
    if key.starts_with('/') || key.ends_with('/') || key.contains("//") {
        return bad("an empty chunk");
    }
    if key
        .bytes()
        .any(|b| !b.is_ascii_graphic() || matches!(b, b'#' | b'?' | b'$'))
    {
        return bad("a character Zenoh reserves, a space or non-ASCII");
    }
    Ok(())
}

/// What a client (the page) sends.
#[derive(Debug, Clone, PartialEq)]
pub enum ClientMessage {
    DeclarePublisher {
        id: u32,
        key: String,
        encoding: Encoding,
        qos: Qos,
    },
    UndeclarePublisher {
        id: u32,
    },
    DeclareSubscriber {
        id: u32,
        key: String,
        origin: Locality,
    },
    UndeclareSubscriber {
        id: u32,
    },
    Put {
        key: String,
        payload: Vec<u8>,
        encoding: Encoding,
        attachment: Option<Vec<u8>>,
        timestamp: Option<Timestamp>,
        qos: Qos,
    },
    PublisherPut {
        publisher: u32,
        payload: Vec<u8>,
        encoding: Option<Encoding>,
        attachment: Option<Vec<u8>>,
        timestamp: Option<Timestamp>,
    },
    Ping,
}

impl ClientMessage {
    pub fn id(&self) -> u8 {
        use client_id::*;
        match self {
            Self::DeclarePublisher { .. } => DECLARE_PUBLISHER,
            Self::UndeclarePublisher { .. } => UNDECLARE_PUBLISHER,
            Self::DeclareSubscriber { .. } => DECLARE_SUBSCRIBER,
            Self::UndeclareSubscriber { .. } => UNDECLARE_SUBSCRIBER,
            Self::Put { .. } => PUT,
            Self::PublisherPut { .. } => PUBLISHER_PUT,
            Self::Ping => PING,
        }
    }

    /// The name the plugin gives the kind, for logs.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::DeclarePublisher { .. } => "DeclarePublisher",
            Self::UndeclarePublisher { .. } => "UndeclarePublisher",
            Self::DeclareSubscriber { .. } => "DeclareSubscriber",
            Self::UndeclareSubscriber { .. } => "UndeclareSubscriber",
            Self::Put { .. } => "Put",
            Self::PublisherPut { .. } => "PublisherPut",
            Self::Ping => "Ping",
        }
    }
}

/// One client frame: the message and, when the client wants an answer, its sequence id.
#[derive(Debug, Clone, PartialEq)]
pub struct ClientFrame {
    pub sequence: Option<u32>,
    pub message: ClientMessage,
}

fn write_header(w: &mut Writer, id: u8, sequence: Option<u32>) {
    match sequence {
        Some(s) => {
            w.u8(id | ACK_BIT);
            w.u32(s);
        }
        None => w.u8(id),
    }
}

impl ClientFrame {
    pub fn new(message: ClientMessage) -> Self {
        Self {
            sequence: None,
            message,
        }
    }

    pub fn acked(sequence: u32, message: ClientMessage) -> Self {
        Self {
            sequence: Some(sequence),
            message,
        }
    }

    pub fn encode(&self) -> Vec<u8> {
        let mut w = Writer::new();
        write_header(&mut w, self.message.id(), self.sequence);
        match &self.message {
            ClientMessage::DeclarePublisher {
                id,
                key,
                encoding,
                qos,
            } => {
                w.u32(*id);
                w.str(key);
                encoding.write(&mut w);
                w.u8(qos.0);
            }
            ClientMessage::UndeclarePublisher { id } | ClientMessage::UndeclareSubscriber { id } => {
                w.u32(*id)
            }
            ClientMessage::DeclareSubscriber { id, key, origin } => {
                w.u32(*id);
                w.str(key);
                w.u8(origin.code());
            }
            ClientMessage::Put {
                key,
                payload,
                encoding,
                attachment,
                timestamp,
                qos,
            } => {
                w.str(key);
                w.bytes(payload);
                encoding.write(&mut w);
                write_opt_bytes(&mut w, attachment);
                write_timestamp(&mut w, timestamp);
                w.u8(qos.0);
            }
            ClientMessage::PublisherPut {
                publisher,
                payload,
                encoding,
                attachment,
                timestamp,
            } => {
                w.u32(*publisher);
                w.bytes(payload);
                match encoding {
                    Some(e) => {
                        w.bool(true);
                        e.write(&mut w);
                    }
                    None => w.bool(false),
                }
                write_opt_bytes(&mut w, attachment);
                write_timestamp(&mut w, timestamp);
            }
            ClientMessage::Ping => {}
        }
        w.finish()
    }

    /// Read a client frame. Kinds the page never sends (queries, liveliness, deletes, …) are
    /// `Unsupported`, a malformed body is `Truncated` or `Invalid`.
    pub fn decode(frame: &[u8]) -> Result<Self, WireError> {
        let mut r = Reader::new(frame);
        let (id, sequence) = read_header(&mut r)?;
        if id > client_id::LAST {
            return Err(WireError::UnknownKind { id });
        }
        let message = match id {
            client_id::DECLARE_PUBLISHER => {
                let id = r.u32("publisher id")?;
                let key = r.str("key expression")?.to_owned();
                check_key_expr(&key)?;
                let encoding = Encoding::read(&mut r)?;
                let qos = Qos(r.u8("qos")?);
                Locality::from_code(qos.0 >> 6)?;
                ClientMessage::DeclarePublisher {
                    id,
                    key,
                    encoding,
                    qos,
                }
            }
            client_id::UNDECLARE_PUBLISHER => ClientMessage::UndeclarePublisher {
                id: r.u32("publisher id")?,
            },
            client_id::DECLARE_SUBSCRIBER => {
                let id = r.u32("subscriber id")?;
                let key = r.str("key expression")?.to_owned();
                check_key_expr(&key)?;
                let origin = Locality::from_code(r.u8("allowed origin")?)?;
                ClientMessage::DeclareSubscriber { id, key, origin }
            }
            client_id::UNDECLARE_SUBSCRIBER => ClientMessage::UndeclareSubscriber {
                id: r.u32("subscriber id")?,
            },
            client_id::PUT => {
                let key = r.str("key expression")?.to_owned();
                check_key_expr(&key)?;
                let payload = r.bytes("payload")?.to_vec();
                let encoding = Encoding::read(&mut r)?;
                let attachment = read_opt_bytes(&mut r, "attachment")?;
                let timestamp = read_timestamp(&mut r)?;
                let qos = Qos(r.u8("qos")?);
                Locality::from_code(qos.0 >> 6)?;
                ClientMessage::Put {
                    key,
                    payload,
                    encoding,
                    attachment,
                    timestamp,
                    qos,
                }
            }
            client_id::PUBLISHER_PUT => {
                let publisher = r.u32("publisher id")?;
                let payload = r.bytes("payload")?.to_vec();
                let encoding = if r.bool("encoding present")? {
                    Some(Encoding::read(&mut r)?)
                } else {
                    None
                };
                let attachment = read_opt_bytes(&mut r, "attachment")?;
                let timestamp = read_timestamp(&mut r)?;
                ClientMessage::PublisherPut {
                    publisher,
                    payload,
                    encoding,
                    attachment,
                    timestamp,
                }
            }
            client_id::PING => ClientMessage::Ping,
            id => return Err(WireError::Unsupported { id }),
        };
        r.end("client frame")?;
        Ok(Self { sequence, message })
    }
}

fn read_header(r: &mut Reader<'_>) -> Result<(u8, Option<u32>), WireError> {
    let header = r.u8("header")?;
    let sequence = if header & ACK_BIT != 0 {
        Some(r.u32("sequence id")?)
    } else {
        None
    };
    Ok((header & !ACK_BIT, sequence))
}

/// A sample the plugin delivers to a subscriber.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub subscriber: u32,
    pub key: String,
    pub payload: Vec<u8>,
    /// False for a delete.
    pub put: bool,
    pub encoding: Encoding,
    pub attachment: Option<Vec<u8>>,
    pub timestamp: Option<Timestamp>,
    pub qos: Qos,
}

/// What the plugin sends a client.
#[derive(Debug, Clone, PartialEq)]
pub enum ServerMessage {
    PingAck {
        session: String,
    },
    /// The request with this frame's sequence id worked; `content_id` is its kind.
    Ok {
        content_id: u8,
    },
    Error {
        message: String,
    },
    Sample(Sample),
    /// A kind the page never asks for.
    Other {
        id: u8,
    },
}

#[derive(Debug, Clone, PartialEq)]
pub struct ServerFrame {
    pub sequence: Option<u32>,
    pub message: ServerMessage,
}

impl ServerFrame {
    /// Encode (the agent's own refusals, and tests).
    pub fn encode(&self) -> Result<Vec<u8>, WireError> {
        let mut w = Writer::new();
        let id = match &self.message {
            ServerMessage::PingAck { .. } => server_id::PING_ACK,
            ServerMessage::Ok { .. } => server_id::OK,
            ServerMessage::Error { .. } => server_id::ERROR,
            ServerMessage::Sample(_) => server_id::SAMPLE,
            ServerMessage::Other { id } => return Err(WireError::Unsupported { id: *id }),
        };
        write_header(&mut w, id, self.sequence);
        match &self.message {
            ServerMessage::PingAck { session } => w.str(session),
            ServerMessage::Ok { content_id } => w.u8(*content_id),
            ServerMessage::Error { message } => w.str(message),
            ServerMessage::Sample(s) => {
                w.u32(s.subscriber);
                w.str(&s.key);
                w.bytes(&s.payload);
                w.u8(u8::from(!s.put));
                s.encoding.write(&mut w);
                write_opt_bytes(&mut w, &s.attachment);
                write_timestamp(&mut w, &s.timestamp);
                w.u8(s.qos.0);
            }
            ServerMessage::Other { .. } => {}
        }
        Ok(w.finish())
    }

    pub fn decode(frame: &[u8]) -> Result<Self, WireError> {
        let mut r = Reader::new(frame);
        let (id, sequence) = read_header(&mut r)?;
        let message = match id {
            server_id::PING_ACK => ServerMessage::PingAck {
                session: r.str("session id")?.to_owned(),
            },
            server_id::OK => ServerMessage::Ok {
                content_id: r.u8("content id")?,
            },
            server_id::ERROR => ServerMessage::Error {
                message: r.str("error")?.to_owned(),
            },
            server_id::SAMPLE => {
                let subscriber = r.u32("subscriber id")?;
                let key = r.str("key expression")?.to_owned();
                let payload = r.bytes("payload")?.to_vec();
                let put = match r.u8("sample kind")? {
                    0 => true,
                    1 => false,
                    other => {
                        return Err(WireError::Invalid {
                            what: "sample kind",
                            why: format!("{other} is neither put (0) nor delete (1)"),
                        });
                    }
                };
                let encoding = Encoding::read(&mut r)?;
                let attachment = read_opt_bytes(&mut r, "attachment")?;
                let timestamp = read_timestamp(&mut r)?;
                let qos = Qos(r.u8("qos")?);
                ServerMessage::Sample(Sample {
                    subscriber,
                    key,
                    payload,
                    put,
                    encoding,
                    attachment,
                    timestamp,
                    qos,
                })
            }
            id if id <= server_id::LAST => {
                return Ok(Self {
                    sequence,
                    message: ServerMessage::Other { id },
                });
            }
            id => return Err(WireError::UnknownKind { id }),
        };
        r.end("server frame")?;
        Ok(Self { sequence, message })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The frames the plugin was seen to accept and send, by hand (the verified exchange in
    /// `shared/reference/zenoh-browser.md`, Appendix 1).
    #[test]
    fn matches_the_hand_encoded_frames_the_plugin_accepted() {
        assert_eq!(ClientFrame::new(ClientMessage::Ping).encode(), vec![25]);
        let sub = ClientFrame::acked(
            7,
            ClientMessage::DeclareSubscriber {
                id: 1,
                key: "robot/**".into(),
                origin: Locality::Any,
            },
        );
        let mut want = vec![0x82, 7, 0, 0, 0, 1, 0, 0, 0, 8];
        want.extend_from_slice(b"robot/**");
        want.push(2);
        assert_eq!(sub.encode(), want);
        let ack = ServerFrame::decode(&[129, 7, 0, 0, 0, 2]).expect("decodes");
        assert_eq!(ack.sequence, Some(7));
        assert_eq!(ack.message, ServerMessage::Ok { content_id: 2 });
        let put = ClientFrame::new(ClientMessage::PublisherPut {
            publisher: 1,
            payload: b"hello-from-browser".to_vec(),
            encoding: None,
            attachment: None,
            timestamp: None,
        });
        let mut want = vec![16, 1, 0, 0, 0, 18];
        want.extend_from_slice(b"hello-from-browser");
        want.extend_from_slice(&[0, 0, 0]);
        assert_eq!(put.encode(), want);
    }

    #[test]
    fn every_client_message_round_trips() {
        let ts = Some(Timestamp {
            ntp64: 0x0102_0304_0506_0708,
            id: [9; 16],
        });
        let messages = vec![
            ClientMessage::Ping,
            ClientMessage::DeclarePublisher {
                id: 3,
                key: "saner/stretch/request/label".into(),
                encoding: Encoding::json(),
                qos: Qos::default(),
            },
            ClientMessage::UndeclarePublisher { id: 3 },
            ClientMessage::DeclareSubscriber {
                id: 4,
                key: "saner/stretch/**".into(),
                origin: Locality::Remote,
            },
            ClientMessage::UndeclareSubscriber { id: 4 },
            ClientMessage::Put {
                key: "saner/stretch/cmd/stop".into(),
                payload: vec![1, 2, 3],
                encoding: Encoding {
                    id: 7,
                    schema: "x".into(),
                },
                attachment: Some(vec![4]),
                timestamp: ts,
                qos: Qos::new(1, true, true, true, Locality::Any),
            },
            ClientMessage::PublisherPut {
                publisher: 3,
                payload: vec![0; 300],
                encoding: Some(Encoding::bytes()),
                attachment: None,
                timestamp: ts,
            },
        ];
        for (i, m) in messages.into_iter().enumerate() {
            let frame = ClientFrame {
                sequence: (i % 2 == 0).then_some(i as u32 * 1000),
                message: m,
            };
            assert_eq!(ClientFrame::decode(&frame.encode()).expect("decodes"), frame);
        }
    }

    #[test]
    fn samples_round_trip_and_damage_is_an_error() {
        let frame = ServerFrame {
            sequence: None,
            message: ServerMessage::Sample(Sample {
                subscriber: 2,
                key: "saner/stretch/cloud".into(),
                payload: (0..=255).collect(),
                put: true,
                encoding: Encoding::bytes(),
                attachment: None,
                timestamp: Some(Timestamp {
                    ntp64: 5,
                    id: [1; 16],
                }),
                qos: Qos::default(),
            }),
        };
        let bytes = frame.encode().expect("encodes");
        assert_eq!(ServerFrame::decode(&bytes).expect("decodes"), frame);
        for cut in 0..bytes.len() {
            assert!(ServerFrame::decode(&bytes[..cut]).is_err(), "cut at {cut}");
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(ServerFrame::decode(&longer).is_err());
    }

    #[test]
    fn kinds_the_page_never_sends_are_refused_by_name() {
        // Get (18) with a plausible body, and an id past the plugin's last.
        assert!(matches!(
            ClientFrame::decode(&[18, 0, 0, 0, 0]),
            Err(WireError::Unsupported { id: 18 })
        ));
        assert!(matches!(
            ClientFrame::decode(&[0x7f]),
            Err(WireError::UnknownKind { id: 0x7f })
        ));
        assert!(ClientFrame::decode(&[]).is_err());
    }

    #[test]
    fn bad_key_expressions_are_refused() {
        for key in ["", "/a", "a/", "a//b", "a b", "a?b", "a#b", "a$b", "é"] {
            assert!(check_key_expr(key).is_err(), "{key:?}");
        }
        check_key_expr("saner/stretch/**").expect("fine");
    }
}
