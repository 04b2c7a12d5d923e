//! Remote supervisors: the front with TLS and sign-in, on loopback, against the real embedded
//! remote-api plugin. Sessions come from the login form; each role's frames are checked by
//! what reaches the agent's own subscribers; limits hold under a flood.

use futures::{SinkExt, StreamExt};
use saner_native::link::tls::{self, TlsIdentity};
use saner_native::link::users::Users;
use saner_native::link::{FrontLimits, Link, LinkConfig, LinkError, SecureFront};
use saner_shared::wire::access::{LinkInfo, Role};
use saner_shared::wire::keys::{RequestKey, RobotKeys, Stream};
use saner_shared::wire::messages::{CloudFrame, CloudMeta, CloudSource, JsonMessage, Request, RequestBody};
use saner_shared::wire::remote_api::{
    ClientFrame, ClientMessage, Encoding, Locality, Qos, ServerFrame, ServerMessage, client_id,
};
use std::net::{Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_rustls::client::TlsStream;
use tokio_tungstenite::WebSocketStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

type Socket = WebSocketStream<TlsStream<TcpStream>>;

const PASSWORD: &str = "a long enough test secret";

/// One runtime for every test, never shut down (see tests/link.rs: the plugin's destructors
/// block).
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

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("access-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("a folder");
    dir
}

/// A front with TLS and one user per role: `viewer`, `labeler`, `operator`.
struct Front {
    link: Link,
    tls: TlsIdentity,
    users: PathBuf,
}

async fn start(name: &str, limits: FrontLimits) -> Front {
    let dir = scratch(name);
    std::fs::write(dir.join("index.html"), "<!doctype html><p>Saner</p>").expect("index");
    let users_path = dir.join("users.json");
    let mut users = Users::default();
    for role in Role::ALL {
        users.add(role.name(), role, PASSWORD, false).expect("a user");
    }
    users.save(&users_path).expect("saved");
    let tls = tls::load_or_generate(&dir, &["localhost".into(), "127.0.0.1".into()]).expect("a certificate");
    let mut config = LinkConfig::loopback("access-robot", dir.clone());
    config.http = SocketAddr::from((Ipv4Addr::LOCALHOST, 0));
    config.limits = limits;
    config.secure = Some(SecureFront {
        users: users_path.clone(),
        tls: tls.clone(),
    });
    Front {
        link: Link::start(&config).await.expect("the link starts"),
        tls,
        users: users_path,
    }
}

impl Front {
    fn keys(&self) -> &RobotKeys {
        self.link.keys()
    }

    /// A TLS connection that trusts exactly this front's certificate.
    async fn tls(&self) -> TlsStream<TcpStream> {
        let connector = tls::client_trusting_file(&self.tls.cert_path).expect("the printed certificate");
        let tcp = TcpStream::connect(self.link.http_addr()).await.expect("connects");
        let name = rustls_pki_types::ServerName::IpAddress(Ipv4Addr::LOCALHOST.into());
        connector
            .connect(name, tcp)
            .await
            .expect("the TLS handshake, with the printed certificate")
    }

    /// One HTTPS request; the whole response as text.
    async fn request(&self, method: &str, path: &str, headers: &str, body: &str) -> String {
        let mut s = self.tls().await;
        let host = self.link.http_addr();
        let request = format!(
            "{method} {path} HTTP/1.1\r\nHost: {host}\r\n{headers}Content-Length: {}\r\n\r\n{body}",
            body.len()
        );
        s.write_all(request.as_bytes()).await.expect("writes");
        let mut out = Vec::new();
        let _ = s.read_to_end(&mut out).await;
        String::from_utf8_lossy(&out).into_owned()
    }

    /// Sign in; the session cookie's value.
    async fn login(&self, name: &str) -> String {
        let response = self
            .request(
                "POST",
                "/login",
                "Content-Type: application/x-www-form-urlencoded\r\n",
                &format!("name={name}&password={}", PASSWORD.replace(' ', "+")),
            )
            .await;
        assert!(response.starts_with("HTTP/1.1 303"), "{response}");
        let cookie = response
            .lines()
            .find_map(|l| l.strip_prefix("Set-Cookie: __Host-saner_session="))
            .expect("a session cookie");
        cookie.split(';').next().expect("a value").to_owned()
    }

    async fn link_with(&self, cookie: Option<&str>) -> Result<Socket, tokio_tungstenite::tungstenite::Error> {
        let addr = self.link.http_addr();
        let mut request = format!("wss://{addr}/link")
            .into_client_request()
            .expect("a request");
        let headers = request.headers_mut();
        headers.insert("Origin", format!("https://{addr}").parse().expect("a header"));
        if let Some(c) = cookie {
            headers.insert(
                "Cookie",
                format!("__Host-saner_session={c}").parse().expect("a header"),
            );
        }
        tokio_tungstenite::client_async(request, self.tls().await)
            .await
            .map(|(ws, _)| ws)
    }

    async fn link_as(&self, role: Role) -> Socket {
        let cookie = self.login(role.name()).await;
        self.link_with(Some(&cookie))
            .await
            .expect("a signed-in page links")
    }
}

async fn send(ws: &mut Socket, frame: ClientFrame) {
    ws.send(Message::Binary(frame.encode().into()))
        .await
        .expect("send");
}

async fn next(ws: &mut Socket) -> ServerFrame {
    loop {
        let m = tokio::time::timeout(Duration::from_secs(10), ws.next())
            .await
            .expect("a frame within 10 s")
            .expect("the link is open")
            .expect("a good frame");
        if let Message::Binary(b) = m {
            return ServerFrame::decode(&b).expect("the codec reads the frame");
        }
    }
}

fn put(key: String) -> ClientMessage {
    put_payload(key, b"{}".to_vec())
}

fn put_payload(key: String, payload: Vec<u8>) -> ClientMessage {
    ClientMessage::Put {
        key,
        payload,
        encoding: Encoding::json(),
        attachment: None,
        timestamp: None,
        qos: Qos::default(),
    }
}

/// The answer to the acked frame `sequence`: `Ok` or the refusal's message.
async fn answer(ws: &mut Socket, sequence: u32) -> Result<(), String> {
    loop {
        let f = next(ws).await;
        if f.sequence != Some(sequence) {
            continue;
        }
        return match f.message {
            ServerMessage::Ok { .. } => Ok(()),
            ServerMessage::Error { message } => Err(message),
            other => panic!("unexpected {other:?}"),
        };
    }
}

/// Declare subscriber `id` on `key`, acked as `sequence`: `Ok` or the refusal.
async fn subscribe(ws: &mut Socket, sequence: u32, id: u32, key: String) -> Result<(), String> {
    send(
        ws,
        ClientFrame::acked(
            sequence,
            ClientMessage::DeclareSubscriber {
                id,
                key,
                origin: Locality::Any,
            },
        ),
    )
    .await;
    answer(ws, sequence).await
}

/// A ping, answered: the link is up and reads frames.
async fn ping(ws: &mut Socket) {
    send(ws, ClientFrame::new(ClientMessage::Ping)).await;
    loop {
        if let ServerMessage::PingAck { .. } = next(ws).await.message {
            return;
        }
    }
}

/// The first cloud a just-subscribed page receives: the agent publishes until one arrives, as
/// a new subscription reaches the agent's session a moment after its ack.
async fn first_cloud(link: &Link, ws: &mut Socket) -> saner_shared::wire::remote_api::Sample {
    for sequence in 0..50 {
        link.publish_cloud_async(Stream::Cloud, &cloud(sequence))
            .await
            .expect("published");
        if let Ok(sample) = tokio::time::timeout(Duration::from_millis(200), async {
            loop {
                if let ServerMessage::Sample(s) = next(ws).await.message {
                    return s;
                }
            }
        })
        .await
        {
            return sample;
        }
    }
    panic!("no cloud within 10 s of subscribing");
}

fn label_request(by: &str) -> Request {
    Request {
        id: 1,
        body: RequestBody::Label {
            name: "demo".into(),
            task: Some("open-oven".into()),
            mark: vec![],
            unmark: vec![],
            verdict: None,
            by: Some(by.into()),
        },
    }
}

fn cloud(sequence: u64) -> CloudFrame {
    let p: Vec<[f32; 3]> = (0..2_000).map(|i| [i as f32 * 1e-3, 0.0, 0.5]).collect();
    let c = vec![[9u8, 9, 9]; p.len()];
    CloudFrame::build(
        CloudMeta {
            source: CloudSource::Live,
            sequence,
            stamp_ns: sequence,
            sent_unix_ns: 0,
            frame_id: "base_link".into(),
            mrp: None,
            target: None,
            gripper: 0.0,
            completion: 0.0,
            thumbnail: None,
        },
        &p,
        &c,
        None,
        None,
    )
    .expect("a frame")
}

#[test]
fn without_a_session_only_the_login_answers() {
    runtime().block_on(without_a_session_only_the_login_answers_body());
}

async fn without_a_session_only_the_login_answers_body() {
    let front = start("login", FrontLimits::default()).await;
    let page = front.request("GET", "/", "", "").await;
    assert!(
        page.starts_with("HTTP/1.1 303") && page.contains("Location: /login"),
        "{page}"
    );
    for path in ["/pkg/saner_web.js", "/link-info", "/index.html.js"] {
        let r = front.request("GET", path, "", "").await;
        assert!(r.starts_with("HTTP/1.1 401"), "{path}: {r}");
    }
    let login = front.request("GET", "/login", "", "").await;
    assert!(
        login.starts_with("HTTP/1.1 200") && login.contains(r#"action="/login""#),
        "{login}"
    );
    match front.link_with(None).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => assert_eq!(r.status(), 401),
        other => panic!("expected a 401, got {:?}", other.map(|_| ())),
    }
    match front.link_with(Some("forged-token")).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => assert_eq!(r.status(), 401),
        other => panic!("expected a 401, got {:?}", other.map(|_| ())),
    }

    // A wrong password gets the form again; the right one a cookie the browser keeps to itself.
    let wrong = front
        .request("POST", "/login", "", "name=viewer&password=not+the+password")
        .await;
    assert!(
        wrong.starts_with("HTTP/1.1 401") && wrong.contains("wrong name or password"),
        "{wrong}"
    );
    assert!(!wrong.contains("Set-Cookie"));
    let posted_from_elsewhere = front
        .request(
            "POST",
            "/login",
            "Origin: https://elsewhere.example\r\n",
            &format!("name=viewer&password={}", PASSWORD.replace(' ', "+")),
        )
        .await;
    assert!(
        posted_from_elsewhere.starts_with("HTTP/1.1 403"),
        "{posted_from_elsewhere}"
    );
    let response = front
        .request(
            "POST",
            "/login",
            "",
            &format!("name=labeler&password={}", PASSWORD.replace(' ', "+")),
        )
        .await;
    let set_cookie = response
        .lines()
        .find(|l| l.starts_with("Set-Cookie: "))
        .expect("a cookie");
    for attribute in ["HttpOnly", "Secure", "SameSite=Strict"] {
        assert!(set_cookie.contains(attribute), "{set_cookie}");
    }
    let cookie = front.login("labeler").await;
    let with = format!("Cookie: __Host-saner_session={cookie}\r\n");
    let index = front.request("GET", "/", &with, "").await;
    assert!(
        index.starts_with("HTTP/1.1 200") && index.contains("<p>Saner</p>"),
        "{index}"
    );
    let info = front.request("GET", "/link-info", &with, "").await;
    let body = info.split("\r\n\r\n").nth(1).expect("a body");
    let info = LinkInfo::decode(body.as_bytes()).expect("link info");
    assert_eq!(
        (info.robot.as_str(), info.user.as_deref(), info.role),
        ("access-robot", Some("labeler"), Role::Labeler)
    );

    // Signing out ends the session.
    let out = front.request("POST", "/logout", &with, "").await;
    assert!(
        out.starts_with("HTTP/1.1 303") && out.contains("Max-Age=0"),
        "{out}"
    );
    let after = front.request("GET", "/link-info", &with, "").await;
    assert!(after.starts_with("HTTP/1.1 401"), "{after}");

    // Plain HTTP to the TLS port gets no page.
    let mut plain = TcpStream::connect(front.link.http_addr())
        .await
        .expect("connects");
    plain
        .write_all(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        .await
        .expect("writes");
    let mut out = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(10), plain.read_to_end(&mut out)).await;
    assert!(
        !String::from_utf8_lossy(&out).contains("Saner"),
        "no page over plain HTTP"
    );
    front.link.close().await;
}

/// Connections that send nothing hold their place until the head time-out; one address may
/// hold only so many, and the next from it is closed at once while a freed place is reused.
#[test]
fn one_address_cannot_hold_more_than_its_share_of_connections() {
    runtime().block_on(async {
        let limits = FrontLimits {
            max_connections_per_address: 2,
            ..FrontLimits::default()
        };
        let front = start("per-address", limits).await;
        let addr = front.link.http_addr();
        // The front takes an address's place as it accepts, in the order connections arrive,
        // so the third is counted after the first two.
        let mut idle = Vec::new();
        for _ in 0..2 {
            idle.push(TcpStream::connect(addr).await.expect("connects"));
        }
        let mut third = TcpStream::connect(addr).await.expect("the kernel accepts");
        let mut byte = [0u8; 1];
        let closed = tokio::time::timeout(Duration::from_secs(3), third.read(&mut byte)).await;
        assert!(
            matches!(closed, Ok(Ok(0) | Err(_))),
            "a third idle connection from one address is closed at once: {closed:?}"
        );
        // Once the front has seen one idle connection close, its place serves a page.
        drop(idle.pop());
        let connector = tls::client_trusting_file(&front.tls.cert_path).expect("the printed certificate");
        let name = rustls_pki_types::ServerName::IpAddress(Ipv4Addr::LOCALHOST.into());
        let deadline = Instant::now() + Duration::from_secs(5);
        let mut stream = loop {
            let tcp = TcpStream::connect(addr).await.expect("connects");
            match connector.connect(name.clone(), tcp).await {
                Ok(s) => break s,
                Err(_) if Instant::now() < deadline => tokio::time::sleep(Duration::from_millis(50)).await,
                Err(e) => panic!("the freed place never took a connection: {e}"),
            }
        };
        stream
            .write_all(format!("GET /login HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes())
            .await
            .expect("writes");
        let mut page = Vec::new();
        let _ = stream.read_to_end(&mut page).await;
        let page = String::from_utf8_lossy(&page);
        assert!(
            page.starts_with("HTTP/1.1 200"),
            "a freed place serves a page: {page}"
        );
        front.link.close().await;
    });
}

#[test]
fn an_address_beyond_loopback_needs_a_login_and_users() {
    runtime().block_on(async {
        let dir = scratch("insecure");
        let mut config = LinkConfig::loopback("access-robot", dir.clone());
        config.http = SocketAddr::from((Ipv4Addr::UNSPECIFIED, 0));
        assert!(matches!(
            Link::start(&config).await,
            Err(LinkError::Insecure { .. })
        ));
        let tls = tls::load_or_generate(&dir, &["localhost".into()]).expect("a certificate");
        config.secure = Some(SecureFront {
            users: dir.join("users.json"),
            tls,
        });
        assert!(matches!(
            Link::start(&config).await,
            Err(LinkError::NoUsers { .. })
        ));
    });
}

#[test]
fn each_role_reaches_the_agent_with_what_the_policy_allows() {
    runtime().block_on(each_role_reaches_the_agent_with_what_the_policy_allows_body());
}

async fn each_role_reaches_the_agent_with_what_the_policy_allows_body() {
    let front = start("roles", FrontLimits::default()).await;
    let keys = front.keys().clone();
    let link = &front.link;
    let mut agent = std::collections::BTreeMap::new();
    let mut subscribers = Vec::new();
    for key in RequestKey::ALL {
        let (sub, rx) = link.subscribe(key, 64).await.expect("subscribes");
        subscribers.push(sub);
        agent.insert(key.suffix(), rx);
    }
    for role in Role::ALL {
        let mut ws = front.link_as(role).await;
        // Every role subscribes to the robot and receives; nothing outside it.
        assert_eq!(
            subscribe(&mut ws, 1, 1, keys.stream(Stream::Cloud)).await,
            Ok(()),
            "{role} subscribes"
        );
        assert!(
            subscribe(&mut ws, 2, 2, "saner/**".into()).await.is_err(),
            "{role} beyond its robot"
        );
        assert_eq!(first_cloud(link, &mut ws).await.key, keys.stream(Stream::Cloud));

        // Each request key, as a plain put and through a declared publisher.
        for (i, key) in RequestKey::ALL.into_iter().enumerate() {
            let allowed = role.may_publish(key);
            let sequence = 10 + i as u32;
            // A label request claims to be from someone else; the front signs it.
            let payload = match key {
                // The agent reads request bodies alike on both keys: a label on the browse key
                // is signed too.
                RequestKey::Label | RequestKey::Browse => label_request("forged").encode(),
                RequestKey::Stop | RequestKey::Run => b"{}".to_vec(),
            };
            send(
                &mut ws,
                ClientFrame::acked(sequence, put_payload(keys.request(key), payload.clone())),
            )
            .await;
            let declared = ClientFrame::acked(
                sequence + 100,
                ClientMessage::DeclarePublisher {
                    id: sequence,
                    key: keys.request(key),
                    encoding: Encoding::json(),
                    qos: Qos::default(),
                },
            );
            send(&mut ws, declared).await;
            let answered = answer(&mut ws, sequence + 100).await;
            assert_eq!(answered.is_ok(), allowed, "{role} declares {key:?}: {answered:?}");
            if let Err(why) = answered {
                assert!(why.contains(role.name()), "{why}");
            }
            send(
                &mut ws,
                ClientFrame::new(ClientMessage::PublisherPut {
                    publisher: sequence,
                    payload,
                    encoding: None,
                    attachment: None,
                    timestamp: None,
                }),
            )
            .await;
            let rx = agent.get_mut(key.suffix()).expect("a subscriber");
            let mut arrived = 0;
            while let Ok(Some(sample)) = tokio::time::timeout(
                Duration::from_millis(if allowed { 5_000 } else { 500 }),
                rx.recv(),
            )
            .await
            {
                if matches!(key, RequestKey::Label | RequestKey::Browse) {
                    let request = Request::decode(&sample.payload().to_bytes()).expect("a request");
                    let RequestBody::Label { by, .. } = request.body else {
                        panic!("a label request");
                    };
                    assert_eq!(by, Some(format!("{} via page", role.name())));
                }
                arrived += 1;
                if arrived == 2 {
                    break;
                }
            }
            assert_eq!(arrived, if allowed { 2 } else { 0 }, "{role} on {key:?}");
        }
        // The connection stayed up through every refusal.
        ping(&mut ws).await;
    }
    assert_eq!(
        client_id::DECLARE_PUBLISHER,
        ClientMessage::DeclarePublisher {
            id: 0,
            key: String::new(),
            encoding: Encoding::json(),
            qos: Qos::default()
        }
        .id()
    );
    front.link.close().await;
}

#[test]
fn a_flood_from_one_page_leaves_another_receiving_the_cloud_and_stops_through() {
    runtime().block_on(a_flood_body());
}

async fn a_flood_body() {
    // Leaked, as the runtime is: the publisher task holds the link beside the test.
    let front: &'static Front = Box::leak(Box::new(start("flood", FrontLimits::default()).await));
    let keys = front.keys().clone();
    let link = &front.link;
    let (_run_sub, mut runs) = link
        .subscribe(RequestKey::Run, 100_000)
        .await
        .expect("subscribes");
    let (_stop_sub, mut stops) = link.subscribe(RequestKey::Stop, 1_000).await.expect("subscribes");

    let mut watcher = front.link_as(Role::Viewer).await;
    assert_eq!(
        subscribe(&mut watcher, 1, 1, keys.stream(Stream::Cloud)).await,
        Ok(())
    );
    first_cloud(link, &mut watcher).await;
    let mut flooder = front.link_as(Role::Operator).await;

    // The agent publishes clouds at 30 Hz while the watcher counts what arrives.
    let publishing = Arc::new(std::sync::atomic::AtomicBool::new(true));
    let publisher = {
        let publishing = publishing.clone();
        tokio::spawn(async move {
            let mut sequence = 0;
            let mut tick = tokio::time::interval(Duration::from_millis(33));
            while publishing.load(std::sync::atomic::Ordering::Relaxed) {
                tick.tick().await;
                sequence += 1;
                let _ = link.publish_cloud_async(Stream::Cloud, &cloud(sequence)).await;
            }
            sequence
        })
    };
    let watching = tokio::spawn(async move {
        let mut arrivals = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(30);
        while Instant::now() < deadline {
            match tokio::time::timeout(Duration::from_secs(2), watcher.next()).await {
                Ok(Some(Ok(Message::Binary(b)))) => {
                    if let Ok(ServerFrame {
                        message: ServerMessage::Sample(_),
                        ..
                    }) = ServerFrame::decode(&b)
                    {
                        arrivals.push(Instant::now());
                    }
                }
                Ok(Some(Ok(Message::Close(_)))) | Ok(None) | Ok(Some(Err(_))) | Err(_) => break,
                Ok(Some(Ok(_))) => {}
            }
            if arrivals.len() >= 120 {
                break;
            }
        }
        arrivals
    });

    // 10,000 frames as fast as the socket takes them: commands, with a stop every 1,000th.
    let started = Instant::now();
    let flood = 10_000u32;
    for i in 0..flood {
        let key = if i % 1_000 == 999 {
            keys.request(RequestKey::Stop)
        } else {
            keys.request(RequestKey::Run)
        };
        flooder
            .feed(Message::Binary(ClientFrame::new(put(key)).encode().into()))
            .await
            .expect("the flooder's link stays up");
    }
    flooder.flush().await.expect("flushed");
    let flood_time = started.elapsed();

    // Every stop arrives; the commands only at the page's rate.
    let mut stopped = 0;
    while stopped < 10 {
        tokio::time::timeout(Duration::from_secs(10), stops.recv())
            .await
            .expect("every stop within 10 s")
            .expect("a stop");
        stopped += 1;
    }
    let arrivals = watching.await.expect("the watcher");
    publishing.store(false, std::sync::atomic::Ordering::Relaxed);
    let _ = publisher.await;
    // A window for late commands, so the upper bound below counts all that got through.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let mut commands = 0u64;
    while runs.try_recv().is_ok() {
        commands += 1;
    }
    let elapsed = started.elapsed().as_secs_f64();
    let rate = f64::from(FrontLimits::default().messages_per_second);
    assert!(
        (commands as f64) <= 2.0 * rate + rate * elapsed + 5.0,
        "{commands} commands in {elapsed:.1} s at {rate}/s"
    );
    assert!(commands >= 50, "the burst goes through: {commands}");
    assert!(
        link.stats().rate_limited() >= 9_000,
        "{}",
        link.stats().rate_limited()
    );

    // The watcher kept receiving clouds all along.
    assert!(arrivals.len() >= 60, "{} clouds arrived", arrivals.len());
    let longest_gap = arrivals.windows(2).map(|w| w[1] - w[0]).max().unwrap_or_default();
    assert!(
        longest_gap < Duration::from_secs(1),
        "a gap of {longest_gap:?} (the flood took {flood_time:?})"
    );
    eprintln!(
        "flood of {flood} frames in {flood_time:?}: {commands} commands and {stopped} stops reached the agent, {} refused over the rate; the watcher got {} clouds, longest gap {longest_gap:?}",
        link.stats().rate_limited(),
        arrivals.len()
    );

    // And the flooder's own link is still up once its rate allows a frame again.
    // The wait is what is tested: the bucket refills at the rate (not a synchronisation).
    tokio::time::sleep(Duration::from_millis(1_500)).await;
    ping(&mut flooder).await;
}

#[test]
fn silent_pages_removed_users_and_pages_over_the_limit_are_unlinked() {
    runtime().block_on(unlinked_body());
}

/// Whether the link closes within `within`, reading (and so answering pings) all along.
async fn closes_within(ws: &mut Socket, within: Duration) -> bool {
    tokio::time::timeout(within, async {
        loop {
            match ws.next().await {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => return,
                Some(Ok(_)) => {}
            }
        }
    })
    .await
    .is_ok()
}

async fn unlinked_body() {
    let limits = FrontLimits {
        idle_timeout: Duration::from_millis(1_500),
        max_links: 3,
        ..FrontLimits::default()
    };
    let front = start("unlinked", limits).await;
    let mut silent = front.link_as(Role::Viewer).await;
    let mut listening = front.link_as(Role::Labeler).await;
    let mut operator = front.link_as(Role::Operator).await;
    // A fourth page is over the limit.
    let cookie = front.login("viewer").await;
    assert_eq!(refused_with(front.link_with(Some(&cookie)).await), 503);

    // The pages that read answer the front's pings and stay; the silent one does not.
    let (listener_closed, operator_closed) = tokio::join!(
        closes_within(&mut listening, Duration::from_secs(3)),
        closes_within(&mut operator, Duration::from_secs(3))
    );
    assert!(
        !listener_closed && !operator_closed,
        "pages that answer pings stay linked"
    );
    assert!(
        closes_within(&mut silent, Duration::from_secs(2)).await,
        "a page silent for 1.5 s is unlinked"
    );

    // Removing a user ends their open page too, on an agent already running; others stay.
    let mut users = Users::load(&front.users).expect("users");
    users.remove("operator").expect("removed");
    users.save(&front.users).expect("saved");
    let (operator_closed, listener_closed) = tokio::join!(
        closes_within(&mut operator, Duration::from_secs(3)),
        closes_within(&mut listening, Duration::from_secs(3))
    );
    assert!(operator_closed, "the removed user's page is unlinked");
    assert!(!listener_closed, "other users stay");
    front.link.close().await;
}

/// The HTTP status a link was refused with.
fn refused_with(link: Result<Socket, tokio_tungstenite::tungstenite::Error>) -> u16 {
    match link {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => r.status().as_u16(),
        other => panic!("expected a refusal, got {:?}", other.map(|_| ())),
    }
}

#[test]
fn the_last_pages_are_kept_for_operators_and_one_user_cannot_take_them_all() {
    runtime().block_on(async {
        let limits = FrontLimits {
            max_links: 4,
            max_links_per_user: 2,
            ..FrontLimits::default()
        };
        let front = start("slots", limits).await;
        // One user may hold two pages, not a third.
        let _viewer = [
            front.link_as(Role::Viewer).await,
            front.link_as(Role::Viewer).await,
        ];
        assert_eq!(
            refused_with(front.link_with(Some(&front.login("viewer").await)).await),
            503
        );
        // Another non-operator takes the third page; the fourth is kept for an operator.
        let _labeler = front.link_as(Role::Labeler).await;
        assert_eq!(
            refused_with(front.link_with(Some(&front.login("labeler").await)).await),
            503
        );
        let mut operator = front.link_as(Role::Operator).await;
        ping(&mut operator).await;
        // Now every page is taken; one that closes gives its slot back.
        assert_eq!(
            refused_with(front.link_with(Some(&front.login("operator").await)).await),
            503
        );
        drop(operator);
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            match front.link_with(Some(&front.login("operator").await)).await {
                Ok(_) => break,
                Err(_) if Instant::now() < deadline => tokio::time::sleep(Duration::from_millis(100)).await,
                Err(e) => panic!("the slot came back: {e}"),
            }
        }
        front.link.close().await;
    });
}
