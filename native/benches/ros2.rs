//! Observation latency over DDS on loopback: a publisher node sends 640 x 480 colour (rgb8)
//! and aligned depth (16UC1) images with one stamp, as the RealSense node does; the agent's
//! bridge checks and decodes them, pairs them by stamp, and the pipeline turns the pair into
//! the policy's current cloud (crop, 1 cm grid pooling, in the base frame). Measured:
//!
//! - `latency`: publish to ready cloud for one frame, nothing else in flight;
//! - `sustained`: 30 frames published at 30 Hz, until the last is ready; frames/s is the
//!   number of frames the bridge turned into clouds divided by the time.
//!
//! `cargo bench --profile dev --workspace --bench ros2`.

use criterion::{Criterion, criterion_group, criterion_main};
use saner_native::robot::kinematics::{StretchJoints, StretchKinematics};
use saner_native::ros2::bridge::Listener;
use saner_native::ros2::{DdsConfig, Ros, TopicPublisher, stamp_now, topic_publisher, topics};
use saner_shared::camera::Intrinsics;
use saner_shared::pipeline::{CloudPipeline, FrameRole};
use saner_shared::rng::Rng;
use saner_shared::ros::builtin_interfaces::Time;
use saner_shared::ros::sensor_msgs::{CameraInfo, Image, JointState};
use saner_shared::ros::std_msgs::Header;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

const WIDTH: u32 = 640;
const HEIGHT: u32 = 480;
/// The bridge's default: older frames are not paired.
const MAX_AGE: Duration = Duration::from_millis(500);

struct Camera {
    color: TopicPublisher<Image>,
    depth: TopicPublisher<Image>,
    info: TopicPublisher<CameraInfo>,
    joints: TopicPublisher<JointState>,
    rgb: Vec<u8>,
    depth_mm: Vec<u8>,
}

impl Camera {
    fn publish(&self, stamp: Time) {
        let header = Header {
            stamp,
            frame_id: "camera_color_optical_frame".into(),
        };
        let image = |encoding: &str, step: u32, data: &[u8]| Image {
            header: header.clone(),
            height: HEIGHT,
            width: WIDTH,
            encoding: encoding.into(),
            is_bigendian: 0,
            step,
            data: data.to_vec(),
        };
        self.color
            .publish(Ros(image("rgb8", WIDTH * 3, &self.rgb)))
            .expect("colour");
        self.depth
            .publish(Ros(image("16UC1", WIDTH * 2, &self.depth_mm)))
            .expect("depth");
    }

    fn publish_state(&self, kinematics: &StretchKinematics) {
        let k = Intrinsics {
            fx: 604.0,
            fy: 604.0,
            cx: 320.0,
            cy: 240.0,
        };
        let info = CameraInfo {
            header: Header {
                stamp: stamp_now(),
                frame_id: "camera_color_optical_frame".into(),
            },
            height: HEIGHT,
            width: WIDTH,
            k: [
                f64::from(k.fx),
                0.0,
                f64::from(k.cx),
                0.0,
                f64::from(k.fy),
                f64::from(k.cy),
                0.0,
                0.0,
                1.0,
            ],
            ..CameraInfo::default()
        };
        self.info.publish(Ros(info)).expect("info");
        let joints = kinematics.limits().clamp(&StretchJoints::from_array([
            0.8, 0.2, 0.0, 0.0, 0.0, 0.0, -1.57, -0.55,
        ]));
        let named = joints.named();
        self.joints
            .publish(Ros(JointState {
                header: Header::default(),
                name: named.iter().map(|(n, _)| n.clone()).collect(),
                position: named.iter().map(|(_, v)| *v).collect(),
                ..JointState::default()
            }))
            .expect("joints");
    }
}

/// What the policy acts on: the observation's cloud, cropped and pooled, in the base frame.
fn current_cloud(pipeline: &CloudPipeline, observation: &saner_shared::demo::Observation, rng: &mut Rng) {
    let image = observation.image().expect("an image");
    let cloud = pipeline
        .frame_cloud(
            &image,
            &observation.intrinsics,
            &observation.base_from_camera,
            FrameRole::Current,
            rng,
        )
        .expect("a cloud");
    std::hint::black_box(cloud);
}

fn stamp_of(i: u64) -> Time {
    Time {
        sec: 1_000 + (i / 1000) as i32,
        nanosec: (i % 1000) as u32 * 1_000_000,
    }
}

fn bench(c: &mut Criterion) {
    let urdf = saner_native::sim::load_urdf(None).expect("the URDF");
    let kinematics = StretchKinematics::from_urdf(&urdf).expect("kinematics");
    let dds = DdsConfig {
        domain_id: 91,
        ..DdsConfig::default()
    };
    let listener = Listener::start(&dds).expect("the bridge");
    let (_context, mut node) = dds.node("bench_camera").expect("a node");
    // A kitchen-like depth: a counter at 0.9 to 1.4 m with a gradient, and colours.
    let depth_mm: Vec<u8> = (0..WIDTH * HEIGHT)
        .flat_map(|i| (900 + (i % WIDTH) as u16 + (i / WIDTH) as u16 / 2).to_le_bytes())
        .collect();
    let rgb: Vec<u8> = (0..WIDTH * HEIGHT * 3).map(|i| (i % 251) as u8).collect();
    let camera = Camera {
        color: topic_publisher(&mut node, &dds, &topics::COLOR).expect("colour"),
        depth: topic_publisher(&mut node, &dds, &topics::DEPTH).expect("depth"),
        info: topic_publisher(&mut node, &dds, &topics::COLOR_INFO).expect("info"),
        joints: topic_publisher(&mut node, &dds, &topics::JOINT_STATES).expect("joints"),
        rgb,
        depth_mm,
    };
    let pipeline = CloudPipeline::default();
    let mut rng = Rng::seed_from_u64(1);
    let mut next = 0u64;
    // Discovery and the first frames.
    let warm = Instant::now() + Duration::from_secs(20);
    loop {
        camera.publish_state(&kinematics);
        camera.publish(stamp_of(next));
        next += 1;
        std::thread::sleep(Duration::from_millis(50));
        if listener.observe(&kinematics, 20, MAX_AGE).is_ok() {
            break;
        }
        assert!(
            Instant::now() < warm,
            "the bridge never saw the camera: {:?}",
            listener.stats().all()
        );
    }
    let mut ready = |wanted: u64, deadline: Instant| -> bool {
        let stamp = stamp_of(wanted).to_nanos().expect("a stamp");
        loop {
            if let Ok((observation, got)) = listener.observe(&kinematics, 20, MAX_AGE)
                && got >= stamp
            {
                current_cloud(&pipeline, &observation, &mut rng);
                return true;
            }
            if Instant::now() > deadline {
                return false;
            }
            std::thread::yield_now();
        }
    };
    let mut lost = 0u64;
    let mut group = c.benchmark_group("ros2_observation_640x480");
    group.sample_size(20);
    group.measurement_time(Duration::from_secs(10));
    group.bench_function("latency", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                camera.publish_state(&kinematics);
                let i = next;
                next += 1;
                let start = Instant::now();
                camera.publish(stamp_of(i));
                // A frame lost on the way (best effort) is counted and not timed.
                if !ready(i, start + Duration::from_millis(500)) {
                    lost += 1;
                    continue;
                }
                total += start.elapsed();
            }
            total
        })
    });
    group.finish();
    println!("ros2_observation_640x480/latency: {lost} frames lost on the way (not timed)");

    // Sustained: a camera at 30 Hz for 3 s while the agent, as its loop does, takes the
    // newest pair each time and makes its cloud; count the distinct frames that became clouds.
    for round in 0..3 {
        let first = next;
        let frames = 90u64;
        next += frames;
        let publishing = AtomicBool::new(true);
        let (made, seconds) = std::thread::scope(|scope| {
            let camera = &camera;
            let kinematics = &kinematics;
            let publishing = &publishing;
            scope.spawn(move || {
                let start = Instant::now();
                for f in 0..frames {
                    camera.publish_state(kinematics);
                    camera.publish(stamp_of(first + f));
                    let due = start + Duration::from_micros(33_333 * (f + 1));
                    if let Some(wait) = due.checked_duration_since(Instant::now()) {
                        std::thread::sleep(wait);
                    }
                }
                publishing.store(false, Ordering::Relaxed);
            });
            let start = Instant::now();
            let mut last = stamp_of(first).to_nanos().expect("a stamp").saturating_sub(1);
            let mut made = 0u32;
            while publishing.load(Ordering::Relaxed) {
                match listener.observe(kinematics, 20, MAX_AGE) {
                    Ok((observation, stamp)) if stamp > last => {
                        last = stamp;
                        current_cloud(&pipeline, &observation, &mut rng);
                        made += 1;
                    }
                    _ => std::thread::sleep(Duration::from_millis(1)),
                }
            }
            (made, start.elapsed().as_secs_f64())
        });
        println!(
            "ros2_observation_640x480/sustained round {round}: {made} of {frames} frames (30 Hz) became clouds in {seconds:.2} s = {:.1} frames/s; dropped as malformed so far {}",
            f64::from(made) / seconds,
            listener.stats().all().values().map(|c| c.dropped).sum::<u64>()
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
