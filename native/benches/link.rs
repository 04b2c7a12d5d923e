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
//! Bytes per frame are printed. `cargo bench --profile dev --workspace --bench link`.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use futures::{SinkExt, StreamExt};
use saner_native::link::{Link, LinkConfig};
use saner_shared::wire::keys::Stream;
use saner_shared::wire::messages::{CloudFrame, CloudMeta, CloudSource};
use saner_shared::wire::remote_api::{ClientFrame, ClientMessage, Locality, ServerFrame, ServerMessage};
use saner_web::model::{ColourMode, vertices};
use std::hint::black_box;
use std::net::{Ipv4Addr, SocketAddr};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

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

fn bench(c: &mut Criterion) {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("a runtime");
    let www = std::env::temp_dir().join("saner-bench-www");
    std::fs::create_dir_all(&www).expect("www");
    let mut config = LinkConfig::loopback("bench", www);
    config.http = SocketAddr::from((Ipv4Addr::LOCALHOST, 0));
    let link = runtime.block_on(Link::start(&config)).expect("the link starts");
    let (mut ws, _) = runtime
        .block_on(tokio_tungstenite::connect_async(format!(
            "ws://{}/link",
            link.http_addr()
        )))
        .expect("connects");
    let subscribe = ClientFrame::acked(
        1,
        ClientMessage::DeclareSubscriber {
            id: 1,
            key: link.keys().stream(Stream::Cloud),
            origin: Locality::Any,
        },
    );
    runtime.block_on(async {
        ws.send(Message::Binary(subscribe.encode().into()))
            .await
            .expect("send");
        ws.next().await.expect("an ack").expect("ok");
        tokio::time::sleep(Duration::from_millis(300)).await;
    });
    // Receive until one frame's vertices are ready.
    let ready = |ws: &mut tokio_tungstenite::WebSocketStream<_>| {
        runtime.block_on(async {
            loop {
                let Some(Ok(Message::Binary(b))) = ws.next().await else {
                    panic!("the link closed")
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
        })
    };
    let mut group = c.benchmark_group("link");
    for points in [5_000, 20_000] {
        let f = frame(points);
        let bytes = f.encode().len();
        println!(
            "link: {points} points = {bytes} bytes per cloud frame ({:.1} per point)",
            bytes as f64 / points as f64
        );
        group.throughput(Throughput::Elements(1));
        group.bench_function(format!("latency {points} points"), |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    let start = Instant::now();
                    link.publish_cloud(Stream::Cloud, &f).expect("published");
                    ready(&mut ws);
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
                        ready(&mut ws);
                    }
                    total += start.elapsed();
                }
                total
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(Duration::from_secs(8));
    targets = bench
}
criterion_main!(benches);
