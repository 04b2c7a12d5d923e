//! Cloud frames to the page over the link, on loopback: the agent publishes a cloud frame on
//! its Zenoh session; the remote-api plugin hands it to the front, which forwards it over the
//! WebSocket to a client running the page's own code (saner-shared's codec, then
//! saner-web's `vertices`, what the page uploads to WebGL). Measured at 5,000 and 20,000
//! points:
//!
//! - `latency`: one frame from publish to vertices ready, nothing else in flight;
//! - `throughput`: 50 frames published back to back, until the last is ready (frames/s is
//!   50 divided by the time).
//!
//! The 20,000-point case is measured again through a front with TLS and a signed-in session
//! (`link over TLS`), in the same run, so the cost of encryption is the difference.
//!
//! Bytes per frame are printed. `cargo bench --profile dev --workspace --bench link`.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use futures::{SinkExt, StreamExt};
use saner_native::link::tls;
use saner_native::link::users::Users;
use saner_native::link::{Link, LinkConfig, SecureFront};
use saner_shared::wire::access::Role;
use saner_shared::wire::keys::Stream;
use saner_shared::wire::messages::{CloudFrame, CloudMeta, CloudSource};
use saner_shared::wire::remote_api::{ClientFrame, ClientMessage, Locality, ServerFrame, ServerMessage};
use saner_web::model::{ColourMode, vertices};
use std::hint::black_box;
use std::net::{Ipv4Addr, SocketAddr};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_tungstenite::WebSocketStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

fn frame(points: usize) -> CloudFrame {
    // A kitchen-sized box of points with colours and both streams' attention.
    let p: Vec<[f32; 3]> = (0..points)
        .map(|i| {
            let t = i as f32 * 0.618_034;
            [0.3 + (t % 1.0) * 1.5, -0.8 + (t * 7.0 % 1.6), (t * 13.0 % 1.2)]
        })
        .collect();
    let c: Vec<[u8; 3]> = (0..points)
        .map(|i| [(i * 7 % 256) as u8, (i * 13 % 256) as u8, 90])
        .collect();
    let w: Vec<f32> = (0..points).map(|i| ((i * 31) % 1000) as f32 / 1000.0).collect();
    CloudFrame::build(
        CloudMeta {
            source: CloudSource::Live,
            sequence: 0,
            stamp_ns: 0,
            sent_unix_ns: 0,
            frame_id: "base_link".into(),
            mrp: Some([1.0, 0.0, 0.8]),
            target: None,
            gripper: 0.0,
            completion: 0.0,
            thumbnail: None,
        },
        &p,
        &c,
        Some(&w),
        Some(&w),
    )
    .expect("a frame")
}

/// Receive until one frame's vertices are ready.
async fn ready<S>(ws: &mut WebSocketStream<S>) -> (Vec<f32>, Vec<u8>)
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    loop {
        let b = match ws.next().await {
            Some(Ok(Message::Binary(b))) => b,
            // The front's keep-alive pings (answered by tungstenite as it reads).
            Some(Ok(Message::Ping(_) | Message::Pong(_))) => continue,
            other => panic!("the link closed: {other:?}"),
        };
        if let Ok(ServerFrame {
            message: ServerMessage::Sample(s),
            ..
        }) = ServerFrame::decode(&b)
        {
            let f = CloudFrame::decode(&s.payload).expect("a cloud frame");
            return black_box(vertices(&f, ColourMode::ActionAttention));
        }
    }
}

async fn subscribe<S>(ws: &mut WebSocketStream<S>, link: &Link)
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    let subscribe = ClientFrame::acked(
        1,
        ClientMessage::DeclareSubscriber {
            id: 1,
            key: link.keys().stream(Stream::Cloud),
            origin: Locality::Any,
        },
    );
    ws.send(Message::Binary(subscribe.encode().into()))
        .await
        .expect("send");
    ws.next().await.expect("an ack").expect("ok");
    tokio::time::sleep(Duration::from_millis(300)).await;
}

fn measure<S>(
    c: &mut Criterion,
    runtime: &tokio::runtime::Runtime,
    name: &str,
    link: &Link,
    ws: &mut WebSocketStream<S>,
    sizes: &[usize],
) where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    let mut group = c.benchmark_group(name);
    for &points in sizes {
        let f = frame(points);
        let bytes = f.encode().len();
        println!(
            "{name}: {points} points = {bytes} bytes per cloud frame ({:.1} per point)",
            bytes as f64 / points as f64
        );
        group.throughput(Throughput::Elements(1));
        group.bench_function(format!("latency {points} points"), |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    let start = Instant::now();
                    link.publish_cloud(Stream::Cloud, &f).expect("published");
                    runtime.block_on(ready(ws));
                    total += start.elapsed();
                }
                total
            })
        });
        group.throughput(Throughput::Elements(50));
        group.bench_function(format!("throughput {points} points, 50 frames"), |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    let start = Instant::now();
                    for _ in 0..50 {
                        link.publish_cloud(Stream::Cloud, &f).expect("published");
                    }
                    for _ in 0..50 {
                        runtime.block_on(ready(ws));
                    }
                    total += start.elapsed();
                }
                total
            })
        });
    }
    group.finish();
}

/// A signed-in page over TLS: the login form's cookie, then `/link` with it.
async fn tls_page(
    link: &Link,
    cert: &std::path::Path,
) -> WebSocketStream<tokio_rustls::client::TlsStream<TcpStream>> {
    let connector = tls::client_trusting_file(cert).expect("the certificate");
    let connect = || async {
        let tcp = TcpStream::connect(link.http_addr()).await.expect("connects");
        connector
            .connect(
                rustls_pki_types::ServerName::IpAddress(Ipv4Addr::LOCALHOST.into()),
                tcp,
            )
            .await
            .expect("TLS")
    };
    let mut s = connect().await;
    let body = "name=bench&password=a+long+bench+password";
    let host = link.http_addr();
    s.write_all(
        format!(
            "POST /login HTTP/1.1\r\nHost: {host}\r\nContent-Length: {}\r\n\r\n{body}",
            body.len()
        )
        .as_bytes(),
    )
    .await
    .expect("writes");
    let mut response = Vec::new();
    let _ = s.read_to_end(&mut response).await;
    let response = String::from_utf8_lossy(&response);
    let cookie = response
        .lines()
        .find_map(|l| l.strip_prefix("Set-Cookie: "))
        .and_then(|c| c.split(';').next())
        .expect("a session cookie")
        .to_owned();
    let mut request = format!("wss://{host}/link")
        .into_client_request()
        .expect("a request");
    request
        .headers_mut()
        .insert("Cookie", cookie.parse().expect("a header"));
    tokio_tungstenite::client_async(request, connect().await)
        .await
        .expect("links")
        .0
}

fn bench(c: &mut Criterion) {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("a runtime");
    let www = std::env::temp_dir().join("saner-bench-www");
    std::fs::create_dir_all(&www).expect("www");
    let mut config = LinkConfig::loopback("bench", www.clone());
    config.http = SocketAddr::from((Ipv4Addr::LOCALHOST, 0));
    let link = runtime.block_on(Link::start(&config)).expect("the link starts");
    let (mut ws, _) = runtime
        .block_on(tokio_tungstenite::connect_async(format!(
            "ws://{}/link",
            link.http_addr()
        )))
        .expect("connects");
    runtime.block_on(subscribe(&mut ws, &link));
    measure(c, &runtime, "link", &link, &mut ws, &[5_000, 20_000]);

    // The same through a front with TLS and a signed-in session, measured in the same run.
    let access = www.join("access");
    let _ = std::fs::remove_dir_all(&access);
    let users_path = access.join("users.json");
    let mut users = Users::default();
    users
        .add("bench", Role::Viewer, "a long bench password", false)
        .expect("a user");
    users.save(&users_path).expect("saved");
    let tls = tls::load_or_generate(&access, &["127.0.0.1".into()]).expect("a certificate");
    let cert = tls.cert_path.clone();
    let mut secure = LinkConfig::loopback("bench-tls", www);
    secure.http = SocketAddr::from((Ipv4Addr::LOCALHOST, 0));
    secure.secure = Some(SecureFront {
        users: users_path,
        tls,
    });
    let secure_link = runtime
        .block_on(Link::start(&secure))
        .expect("the TLS link starts");
    let mut tls_ws = runtime.block_on(tls_page(&secure_link, &cert));
    runtime.block_on(subscribe(&mut tls_ws, &secure_link));
    measure(c, &runtime, "link over TLS", &secure_link, &mut tls_ws, &[20_000]);
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(Duration::from_secs(8));
    targets = bench
}
criterion_main!(benches);
