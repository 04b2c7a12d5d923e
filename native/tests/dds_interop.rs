//! Interop with an independent DDS implementation: Cyclone DDS 11.0.1 through its Python
//! binding (`tests/dds/cyclone_peer.py`, installed by scripts/setup), on loopback only
//! (`tests/dds/cyclonedds-loopback.xml`). The peer publishes a JointState and images as a
//! ROS 2 node on rmw_cyclonedds would, and the agent's bridge reads them with the right
//! values and drops the malformed ones; the agent publishes a PointCloud2 larger than one
//! DDS fragment and the peer receives it byte for byte.

use saner_native::ros2::bridge::Listener;
use saner_native::ros2::{DdsConfig, Ros, topics};
use saner_shared::ros::sensor_msgs::{PointCloud2, PointField};
use saner_shared::ros::std_msgs::Header;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

struct Peer(std::process::Child);

impl Drop for Peer {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn a_cyclone_dds_peer_and_the_bridge_understand_each_other() {
    let pythonpath = std::env::var("SANER_PYTHONPATH")
        .unwrap_or_else(|_| repo().join(".deps/pytools").display().to_string());
    assert!(
        Path::new(&pythonpath).join("cyclonedds").exists(),
        "the Python package cyclonedds is not in {pythonpath}: run scripts/setup"
    );
    let domain = 71;
    let work = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("dds-interop");
    std::fs::create_dir_all(&work).expect("a folder");
    let received = work.join("cloud.bin");
    let _ = std::fs::remove_file(&received);
    let config = repo().join("tests/dds/cyclonedds-loopback.xml");
    let mut peer = Peer(
        Command::new("python3")
            .arg(repo().join("tests/dds/cyclone_peer.py"))
            .args([domain.to_string(), received.display().to_string(), "60".into()])
            .env("PYTHONPATH", &pythonpath)
            .env("CYCLONEDDS_URI", format!("file://{}", config.display()))
            .stdout(Stdio::piped())
            .spawn()
            .expect("python3 runs the Cyclone peer"),
    );

    let dds = DdsConfig {
        domain_id: domain,
        ..DdsConfig::default()
    };
    let listener = Listener::start(&dds).expect("the bridge's subscriptions");
    let deadline = Instant::now() + Duration::from_secs(40);
    let color = topics::COLOR.ros_name();
    let depth = topics::DEPTH.ros_name();
    loop {
        let stats = listener.stats();
        let done = listener.joints().is_some()
            && listener.latest_color().is_some()
            && stats.topic(&color).dropped > 0
            && stats.topic(&depth).dropped > 0;
        if done {
            break;
        }
        if let Ok(Some(status)) = peer.0.try_wait() {
            panic!("the Cyclone peer exited early ({status})");
        }
        assert!(
            Instant::now() < deadline,
            "the bridge did not hear the Cyclone peer: {:?}",
            stats.all()
        );
        std::thread::sleep(Duration::from_millis(50));
    }

    let joints = listener.joints().expect("a joint state");
    assert_eq!(joints.arm.arm, 0.2, "wrist_extension");
    assert_eq!(joints.arm.lift, 0.6);
    assert_eq!((joints.head_pan, joints.head_tilt), (-1.5, -0.5));
    assert_eq!(
        (
            joints.arm.wrist_yaw,
            joints.arm.wrist_pitch,
            joints.arm.wrist_roll
        ),
        (0.1, -0.2, 0.3)
    );
    assert_eq!(joints.gripper, 0.25);
    let (width, height, rgb) = listener.latest_color().expect("the good image");
    assert_eq!((width, height), (4, 2));
    assert_eq!(rgb, (0..24).collect::<Vec<u8>>());
    let stats = listener.stats();
    let bad_color = stats.topic(&color);
    assert!(
        bad_color
            .last_problem
            .as_deref()
            .is_some_and(|p| p.contains("yuv422")),
        "{bad_color:?}"
    );
    let bad_depth = stats.topic(&depth);
    assert_eq!(bad_depth.received, 0, "{bad_depth:?}");
    assert!(
        bad_depth
            .last_problem
            .as_deref()
            .is_some_and(|p| p.contains("16 bytes") && p.contains("10 bytes")),
        "{bad_depth:?}"
    );

    // 20,000 points of 16 bytes: 320 kB, many DDS fragments.
    let (_context, mut node) = dds.node("saner_interop").expect("a node");
    let qos = topics::reliable_qos(10);
    let topic = node
        .create_topic(
            &saner_native::ros2::ros_name("/camera/depth/color", "points").expect("a name"),
            saner_native::ros2::ros2_client::MessageTypeName::new("sensor_msgs", "PointCloud2"),
            &qos,
        )
        .expect("a topic");
    let publisher = node
        .create_publisher::<Ros<PointCloud2>>(&topic, Some(qos))
        .expect("a publisher");
    let n = 20_000u32;
    let data: Vec<u8> = (0..n * 16)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    let field = |name: &str, offset| PointField {
        name: name.into(),
        offset,
        datatype: PointField::FLOAT32,
        count: 1,
    };
    let cloud = PointCloud2 {
        header: Header {
            stamp: saner_native::ros2::stamp_now(),
            frame_id: "camera_depth_optical_frame".into(),
        },
        height: 1,
        width: n,
        fields: vec![field("x", 0), field("y", 4), field("z", 8)],
        is_bigendian: false,
        point_step: 16,
        row_step: 16 * n,
        data: data.clone(),
        is_dense: true,
    };
    let deadline = Instant::now() + Duration::from_secs(30);
    while !received.exists() {
        publisher.publish(Ros(cloud.clone())).expect("publishing");
        assert!(
            Instant::now() < deadline,
            "the Cyclone peer did not receive the cloud"
        );
        if let Ok(Some(status)) = peer.0.try_wait() {
            assert!(
                received.exists(),
                "the Cyclone peer exited ({status}) without the cloud"
            );
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let got = std::fs::read(&received).expect("the cloud the peer wrote");
    assert_eq!(got.len(), data.len());
    assert!(got == data, "the cloud's bytes differ");
    let status = peer.0.wait().expect("the peer ends");
    assert!(status.success(), "{status}");
}
