//! The link against the real embedded remote-api plugin, on loopback: saner-shared's codec
//! (the one the page runs) talks to the agent's front, which forwards to zenoh-plugin-remote-api
//! =1.10.2. A protocol change in a plugin bump fails here, not in the browser.

use futures::{SinkExt, StreamExt};
use saner_native::link::{Link, LinkConfig};
use saner_shared::wire::keys::{RequestKey, Stream};
use saner_shared::wire::messages::{CloudFrame, CloudMeta, CloudSource, JsonMessage, Reply};
use saner_shared::wire::remote_api::{
    ClientFrame, ClientMessage, Encoding, Locality, Qos, ServerFrame, ServerMessage, client_id,
};
use std::net::{Ipv4Addr, SocketAddr};
use std::time::Duration;
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};

type Socket = WebSocketStream<MaybeTlsStream<TcpStream>>;

/// One runtime for every test, never shut down: the plugin's per-connection task closes its
/// Zenoh session in a destructor with a blocking call, which aborts the process when it runs
/// during a runtime's shutdown (zenoh-plugin-remote-api 1.10.2).
fn runtime() -> &'static tokio::runtime::Runtime {
    static RUNTIME: std::sync::OnceLock<tokio::runtime::Runtime> = std::sync::OnceLock::new();
    RUNTIME.get_or_init(|| {
        tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .expect("a runtime")
    })
}

async fn start_link() -> Link {
    let www = std::env::temp_dir().join(format!("saner-link-www-{}", std::process::id()));
    std::fs::create_dir_all(&www).expect("www");
    std::fs::write(www.join("index.html"), "<!doctype html><p>Saner</p>").expect("index");
    let mut config = LinkConfig::loopback("test-robot", www);
    config.http = SocketAddr::from((Ipv4Addr::LOCALHOST, 0));
    config.limits.max_client_frame = 64 * 1024;
    // These tests send hundreds of bad frames on purpose: the rate is tested in access.rs.
    config.limits.messages_per_second = 100_000;
    Link::start(&config).await.expect("the link starts")
}

async fn connect(link: &Link) -> Socket {
    let (ws, _) = tokio_tungstenite::connect_async(format!("ws://{}/link", link.http_addr()))
        .await
        .expect("the front upgrades /link");
    ws
}

async fn send(ws: &mut Socket, frame: ClientFrame) {
    ws.send(Message::Binary(frame.encode().into()))
        .await
        .expect("send");
}

/// The next frame the plugin sends, decoded.
async fn next(ws: &mut Socket) -> ServerFrame {
    loop {
        let m = tokio::time::timeout(Duration::from_secs(10), ws.next())
            .await
            .expect("a frame within 10 s")
            .expect("the link is open")
            .expect("a good frame");
        if let Message::Binary(b) = m {
            return ServerFrame::decode(&b).expect("the codec reads the plugin's frame");
        }
    }
}

/// The next sample, skipping other frames.
async fn next_sample(ws: &mut Socket) -> saner_shared::wire::remote_api::Sample {
    loop {
        if let ServerMessage::Sample(s) = next(ws).await.message {
            return s;
        }
    }
}

async fn subscribe(ws: &mut Socket, id: u32, key: &str) {
    send(
        ws,
        ClientFrame::acked(
            100 + id,
            ClientMessage::DeclareSubscriber {
                id,
                key: key.into(),
                origin: Locality::Any,
            },
        ),
    )
    .await;
    let ack = next(ws).await;
    assert_eq!(ack.sequence, Some(100 + id));
    assert_eq!(
        ack.message,
        ServerMessage::Ok {
            content_id: client_id::DECLARE_SUBSCRIBER
        }
    );
    // Declarations propagate through the routing core before samples do.
    tokio::time::sleep(Duration::from_millis(200)).await;
}

fn cloud(points: usize, sequence: u64) -> CloudFrame {
    let p: Vec<[f32; 3]> = (0..points)
        .map(|i| {
            let t = i as f32 / points as f32;
            [t * 2.0, (t * 40.0).sin(), 0.5 + t]
        })
        .collect();
    let c: Vec<[u8; 3]> = (0..points)
        .map(|i| [(i % 256) as u8, (i / 256 % 256) as u8, 7])
        .collect();
    let w: Vec<f32> = (0..points).map(|i| (i % 97) as f32).collect();
    CloudFrame::build(
        CloudMeta {
            source: CloudSource::Live,
            sequence,
            stamp_ns: sequence,
            sent_unix_ns: 0,
            frame_id: "base_link".into(),
            mrp: Some([1.0, 0.0, 0.8]),
            target: None,
            gripper: 0.0,
            completion: 0.5,
            thumbnail: None,
        },
        &p,
        &c,
        Some(&w),
        Some(&w),
    )
    .expect("a frame")
}

#[test]
fn the_codec_speaks_to_the_real_plugin_both_ways() {
    runtime().block_on(the_codec_speaks_to_the_real_plugin_both_ways_body());
}

async fn the_codec_speaks_to_the_real_plugin_both_ways_body() {
    let link = start_link().await;
    let keys = link.keys().clone();
    let mut ws = connect(&link).await;

    send(&mut ws, ClientFrame::new(ClientMessage::Ping)).await;
    match next(&mut ws).await.message {
        ServerMessage::PingAck { session } => assert_eq!(session.len(), 36, "a UUID: {session}"),
        other => panic!("expected PingAck, got {other:?}"),
    }

    // Agent → page: a 20,000-point cloud (about 200 KB) arrives whole through the codec.
    subscribe(&mut ws, 1, &keys.all()).await;
    let frame = cloud(20_000, 1);
    let bytes = frame.encode();
    assert!(bytes.len() > 190_000, "{} bytes", bytes.len());
    let publisher = link.publish_cloud_async(Stream::Cloud, &frame).await;
    publisher.expect("published");
    let s = next_sample(&mut ws).await;
    assert_eq!(s.subscriber, 1);
    assert_eq!(s.key, keys.stream(Stream::Cloud));
    assert!(s.put);
    assert_eq!(s.encoding.id, Encoding::BYTES);
    assert_eq!(CloudFrame::decode(&s.payload).expect("decodes"), frame);

    // A JSON message keeps its encoding.
    link.publish_async(Stream::Reply, &Reply { id: 5, error: None })
        .await
        .expect("published");
    let s = next_sample(&mut ws).await;
    assert_eq!(s.encoding.id, Encoding::JSON);
    assert_eq!(
        Reply::decode(&s.payload).expect("decodes"),
        Reply { id: 5, error: None }
    );

    // Page → agent: a declared publisher's put, and a plain put, reach an agent subscriber.
    let (_label_sub, mut label) = link.subscribe(RequestKey::Label, 8).await.expect("subscribes");
    let (_browse_sub, mut browse) = link.subscribe(RequestKey::Browse, 8).await.expect("subscribes");
    send(
        &mut ws,
        ClientFrame::acked(
            7,
            ClientMessage::DeclarePublisher {
                id: 3,
                key: keys.request(RequestKey::Label),
                encoding: Encoding::json(),
                qos: Qos::default(),
            },
        ),
    )
    .await;
    let ack = next(&mut ws).await;
    assert_eq!(
        (ack.sequence, ack.message),
        (
            Some(7),
            ServerMessage::Ok {
                content_id: client_id::DECLARE_PUBLISHER
            }
        )
    );
    tokio::time::sleep(Duration::from_millis(200)).await;
    send(
        &mut ws,
        ClientFrame::new(ClientMessage::PublisherPut {
            publisher: 3,
            payload: b"{\"hello\":1}".to_vec(),
            encoding: None,
            attachment: Some(b"from-the-page".to_vec()),
            timestamp: None,
        }),
    )
    .await;
    let got = tokio::time::timeout(Duration::from_secs(10), label.recv())
        .await
        .expect("within 10 s")
        .expect("a sample");
    assert_eq!(got.payload().to_bytes().as_ref(), b"{\"hello\":1}");
    assert_eq!(
        got.attachment().map(|a| a.to_bytes().to_vec()),
        Some(b"from-the-page".to_vec())
    );
    send(
        &mut ws,
        ClientFrame::new(ClientMessage::Put {
            key: keys.request(RequestKey::Browse),
            payload: vec![42; 1000],
            encoding: Encoding::json(),
            attachment: None,
            timestamp: None,
            qos: Qos::default(),
        }),
    )
    .await;
    let got = tokio::time::timeout(Duration::from_secs(10), browse.recv())
        .await
        .expect("within 10 s")
        .expect("a sample");
    assert_eq!(got.payload().to_bytes().as_ref(), &[42u8; 1000][..]);
    assert_eq!(got.encoding(), &zenoh::bytes::Encoding::APPLICATION_JSON);

    // Reconnect: a new socket subscribes again and receives, without restarting anything.
    ws.close(None).await.expect("closes");
    drop(ws);
    let mut again = connect(&link).await;
    subscribe(&mut again, 9, &keys.stream(Stream::Cloud)).await;
    let frame = cloud(5_000, 2);
    link.publish_cloud_async(Stream::Cloud, &frame)
        .await
        .expect("published");
    let s = next_sample(&mut again).await;
    assert_eq!(s.subscriber, 9);
    assert_eq!(CloudFrame::decode(&s.payload).expect("decodes").sequence, 2);
    assert_eq!(link.stats().refused(), 0);
    link.close().await;
}

#[test]
fn malformed_frames_do_not_stop_the_agent_or_other_clients() {
    runtime().block_on(malformed_frames_do_not_stop_the_agent_or_other_clients_body());
}

async fn malformed_frames_do_not_stop_the_agent_or_other_clients_body() {
    let link = start_link().await;
    let keys = link.keys().clone();
    let mut watcher = connect(&link).await;
    subscribe(&mut watcher, 1, &keys.stream(Stream::Cloud)).await;

    let mut bad = connect(&link).await;
    let forwarded_before = link.stats().forwarded();
    let mut refused = 0;
    // First the refusals that asked for an answer, while the page's queue is empty (a flood
    // that fills it loses its answers, by design).
    bad.send(Message::Binary(vec![18 | 0x80, 9, 0, 0, 0].into()))
        .await
        .expect("send");
    refused += 1;
    // Well-formed but outside what a page may do: publish on a stream the agent owns, or on
    // another robot's requests; subscribe outside saner/.
    let outside = [
        ClientMessage::Put {
            key: keys.stream(Stream::Status),
            payload: b"{}".to_vec(),
            encoding: Encoding::json(),
            attachment: None,
            timestamp: None,
            qos: Qos::default(),
        },
        ClientMessage::DeclarePublisher {
            id: 8,
            key: "saner/other-robot/cmd/run".into(),
            encoding: Encoding::json(),
            qos: Qos::default(),
        },
        ClientMessage::DeclareSubscriber {
            id: 9,
            key: "**".into(),
            origin: Locality::Any,
        },
    ];
    for (i, m) in outside.into_iter().enumerate() {
        send(&mut bad, ClientFrame::acked(500 + i as u32, m)).await;
        refused += 1;
    }
    // Random bytes, every cut of a good frame, a kind the page never sends, a text frame:
    // refused, and the connection stays up.
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    for _ in 0..200 {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        let len = (seed % 64) as usize + 1;
        let bytes: Vec<u8> = (0..len).map(|i| (seed >> (i % 8 * 8)) as u8 ^ i as u8).collect();
        if ClientFrame::decode(&bytes).is_err() {
            refused += 1;
        }
        bad.send(Message::Binary(bytes.into())).await.expect("send");
    }
    let good = ClientFrame::acked(
        77,
        ClientMessage::DeclareSubscriber {
            id: 4,
            key: keys.all(),
            origin: Locality::Any,
        },
    )
    .encode();
    for cut in 1..good.len() {
        bad.send(Message::Binary(good[..cut].to_vec().into()))
            .await
            .expect("send");
        refused += 1;
    }
    bad.send(Message::Text("{\"hello\":1}".into()))
        .await
        .expect("send");
    refused += 1;
    // The same connection still works, and a refused request that asked for an answer got one.
    bad.send(Message::Binary(
        ClientFrame::new(ClientMessage::Ping).encode().into(),
    ))
    .await
    .expect("send");
    let mut answered = std::collections::BTreeSet::new();
    loop {
        let frame = next(&mut bad).await;
        match frame.message {
            ServerMessage::Error { message } => {
                assert!(message.contains("refused by the Saner agent"), "{message}");
                answered.insert(frame.sequence);
            }
            ServerMessage::PingAck { .. } => break,
            other => panic!("unexpected {other:?}"),
        }
    }
    for sequence in [9, 500, 501, 502] {
        assert!(
            answered.contains(&Some(sequence)),
            "the acked request {sequence} is answered with an error: {answered:?}"
        );
    }
    assert_eq!(link.stats().refused(), refused);
    assert_eq!(
        link.stats().forwarded(),
        forwarded_before + 1,
        "only the Ping went through"
    );

    // An oversize frame (over the 64 KiB limit this test sets) ends that client only.
    let _ = bad.send(Message::Binary(vec![16u8; 100 * 1024].into())).await;
    let closed = tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            match bad.next().await {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => return,
                Some(Ok(_)) => {}
            }
        }
    })
    .await;
    assert!(closed.is_ok(), "the oversize client is disconnected");

    // The watcher never noticed: it keeps receiving clouds.
    for sequence in 10..13 {
        let frame = cloud(20_000, sequence);
        link.publish_cloud_async(Stream::Cloud, &frame)
            .await
            .expect("published");
        let s = next_sample(&mut watcher).await;
        assert_eq!(
            CloudFrame::decode(&s.payload).expect("decodes").sequence,
            sequence
        );
    }
    link.close().await;
}

#[test]
fn the_front_serves_the_page_and_only_upgrades_link() {
    runtime().block_on(the_front_serves_the_page_and_only_upgrades_link_body());
}

async fn the_front_serves_the_page_and_only_upgrades_link_body() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let link = start_link().await;
    let get = |path: &'static str| {
        let addr = link.http_addr();
        async move {
            let mut s = TcpStream::connect(addr).await.expect("connects");
            s.write_all(format!("GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n").as_bytes())
                .await
                .expect("writes");
            let mut out = String::new();
            s.read_to_string(&mut out).await.expect("reads");
            out
        }
    };
    let index = get("/").await;
    assert!(index.starts_with("HTTP/1.1 200"), "{index}");
    assert!(index.contains("text/html") && index.contains("<p>Saner</p>"));
    assert!(get("/link").await.starts_with("HTTP/1.1 426"));
    assert!(get("/../Cargo.toml").await.starts_with("HTTP/1.1 404"));
    let missing = get("/pkg/saner_web.js").await;
    assert!(missing.contains("scripts/build-web"), "{missing}");
    // The plugin's private port speaks TLS with a certificate only the front trusts: a plain
    // WebSocket (what a web page would try after scanning loopback) gets nowhere.
    assert!(
        tokio_tungstenite::connect_async(format!("ws://{}", link.plugin_addr()))
            .await
            .is_err()
    );
    let info = get("/link-info").await;
    assert!(info.contains("\"robot\":\"test-robot\""), "{info}");
    assert!(
        info.contains("\"role\":\"operator\""),
        "no login: an operator: {info}"
    );
    // A site whose DNS name was rebound to 127.0.0.1 sends its own name as the Host.
    let mut s = TcpStream::connect(link.http_addr()).await.expect("connects");
    s.write_all(b"GET /link-info HTTP/1.1\r\nHost: evil.example:8080\r\n\r\n")
        .await
        .expect("writes");
    let mut rebound = String::new();
    s.read_to_string(&mut rebound).await.expect("reads");
    assert!(rebound.starts_with("HTTP/1.1 421"), "{rebound}");
    link.close().await;
}

#[test]
fn a_page_from_another_origin_is_refused() {
    runtime().block_on(a_page_from_another_origin_is_refused_body());
}

async fn a_page_from_another_origin_is_refused_body() {
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let link = start_link().await;
    let url = format!("ws://{}/link", link.http_addr());
    let mut foreign = url.clone().into_client_request().expect("a request");
    foreign
        .headers_mut()
        .insert("Origin", "http://elsewhere.example".parse().expect("a header"));
    match tokio_tungstenite::connect_async(foreign).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => assert_eq!(r.status(), 403),
        other => panic!("expected a 403, got {:?}", other.map(|_| ())),
    }
    let mut own = url.into_client_request().expect("a request");
    own.headers_mut().insert(
        "Origin",
        format!("http://{}", link.http_addr()).parse().expect("a header"),
    );
    tokio_tungstenite::connect_async(own)
        .await
        .expect("the page's own origin links");
    link.close().await;
}
