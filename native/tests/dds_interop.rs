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

/// `saner serve --ros2-publish` under a namespace, one remapped name: an independent
/// Cyclone DDS reader gets the agent's cloud with both attentions, its markers and its
/// status, on the names the namespace and the remapping give them, and reads them with
/// values that agree with each other.
#[test]
fn a_cyclone_dds_reader_sees_the_agents_state_under_its_namespace_and_remapping() {
    let pythonpath = std::env::var("SANER_PYTHONPATH")
        .unwrap_or_else(|_| repo().join(".deps/pytools").display().to_string());
    let domain = 72;
    let work = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("dds-state");
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(&work).expect("a folder");
    let received = work.join("state.json");
    let config = repo().join("tests/dds/cyclonedds-loopback.xml");
    let mut watcher = Peer(
        Command::new("python3")
            .arg(repo().join("tests/dds/cyclone_state_watcher.py"))
            .args([&domain.to_string(), &received.display().to_string(), "240"])
            .args([
                "/kitchen/saner/cloud",
                "/kitchen/saner/markers",
                "/kitchen/agent_status",
            ])
            .env("PYTHONPATH", &pythonpath)
            .env("CYCLONEDDS_URI", format!("file://{}", config.display()))
            .stdout(Stdio::piped())
            .spawn()
            .expect("python3 runs the Cyclone reader"),
    );
    // The agent's episodes can be over in a second, before Python has imported Cyclone; it
    // starts once the reader's (volatile) readers exist. The pipe stays open until the reader
    // ends, so that its last line does not meet a closed pipe.
    let mut watcher_lines = std::io::BufReader::new(watcher.0.stdout.take().expect("the reader's stdout"));
    let mut line = String::new();
    while line.trim() != "READY" {
        line.clear();
        let read = std::io::BufRead::read_line(&mut watcher_lines, &mut line).expect("the reader's output");
        assert!(read > 0, "the Cyclone reader ended before its readers were up");
    }
    // An untrained policy's episode can end at its first step (an unreachable target) some
    // 40 ms after it began, and discovery between the agent's and Cyclone's participants takes
    // longer than that: enough episodes that clouds and markers are still being published
    // when the endpoints have matched.
    const EPISODES: usize = 30;
    let port = saner_native::link::free_loopback_port().expect("a port");
    let points = 500;
    let mut agent = Peer(
        Command::new(env!("CARGO_BIN_EXE_saner"))
            .args(["serve", "--robot", "dds-state", "--tasks", "bottle-to-sink"])
            .args(["--train-steps", "8", "--width", "160", "--device", "ndarray"])
            .args([
                "--points",
                &points.to_string(),
                "--episodes",
                &EPISODES.to_string(),
                "--ros2-publish",
            ])
            .args(["--domain-id", &domain.to_string(), "--namespace", "kitchen"])
            .args(["--remap", "/saner/status:=agent_status"])
            .arg("--record")
            .arg(work.join("episodes"))
            .arg("--http")
            .arg(format!("127.0.0.1:{port}"))
            .arg("--demos")
            .arg(work.join("demos"))
            .arg("--www")
            .arg(work.join("no-page"))
            .stdout(Stdio::null())
            .spawn()
            .expect("saner serve starts"),
    );
    let status = watcher.0.wait().expect("the reader ends");
    let mut said = String::new();
    let _ = std::io::Read::read_to_string(&mut watcher_lines, &mut said);
    assert!(
        status.success(),
        "the Cyclone reader got no state ({status}): {said}"
    );
    let state: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&received).expect("what the reader wrote")).expect("JSON");

    let cloud = &state["cloud"];
    assert_eq!(cloud["frame"], "base_link");
    let names: Vec<&str> = cloud["fields"]
        .as_array()
        .expect("fields")
        .iter()
        .map(|f| {
            assert_eq!(
                (f["datatype"].as_u64(), f["count"].as_u64()),
                (Some(7), Some(1)),
                "{f}"
            );
            f["name"].as_str().expect("a name")
        })
        .collect();
    assert_eq!(names, ["x", "y", "z", "rgb", "mrp_attention", "action_attention"]);
    let width = cloud["width"].as_u64().expect("a width");
    assert!(width > 0 && width <= points, "{width} points");
    assert_eq!(cloud["bytes"].as_u64(), Some(width * 24));
    let cloud_points = cloud["points"].as_array().expect("points");
    let coordinate = |p: &serde_json::Value, axis: &str| p[axis].as_f64().expect("a coordinate");
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in cloud_points {
        for (a, axis) in ["x", "y", "z"].iter().enumerate() {
            let v = coordinate(p, axis);
            assert!(v.is_finite() && v.abs() < 5.0, "{p}");
            lo[a] = lo[a].min(v);
            hi[a] = hi[a].max(v);
        }
    }
    for field in ["mrp_attention", "action_attention"] {
        let weights: Vec<f64> = cloud_points
            .iter()
            .map(|p| p[field].as_f64().expect("a weight"))
            .collect();
        assert!(weights.iter().all(|w| (0.0..=1.0).contains(w)), "{field}");
        assert!(weights.iter().any(|w| *w > 0.0), "{field} is all zero");
    }
    assert!(
        cloud_points.iter().any(|p| p["rgb"].as_u64() != Some(0)),
        "the colours are all black"
    );

    let markers = state["markers"].as_array().expect("markers");
    let kinds: Vec<(i64, i64)> = markers
        .iter()
        .map(|m| (m["id"].as_i64().expect("id"), m["type"].as_i64().expect("type")))
        .collect();
    assert_eq!(kinds[0], (0, 2), "the MRP's sphere first: {kinds:?}");
    assert!(
        markers
            .iter()
            .all(|m| m["ns"] == "saner" && m["frame"] == "base_link")
    );
    // The MRP is an attention-weighted mean of points the policy saw: inside their box.
    let mrp = &markers[0]["position"];
    for a in 0..3 {
        let v = mrp[a].as_f64().expect("a coordinate");
        assert!(
            v >= lo[a] - 0.1 && v <= hi[a] + 0.1,
            "MRP {mrp} outside {lo:?}..{hi:?}"
        );
    }
    if markers[1]["action"] == 0 {
        assert_eq!(kinds[1..], [(1, 0), (2, 9)]);
        assert_eq!(markers[1]["points"].as_array().map(Vec::len), Some(2));
        assert!(
            markers[2]["text"]
                .as_str()
                .unwrap_or_default()
                .starts_with("gripper ")
        );
    }

    let status: serde_json::Value =
        serde_json::from_str(state["status"].as_str().expect("the status text")).expect("the status JSON");
    assert_eq!(status["version"], 1);
    assert_eq!(status["modules"]["method"], "SANER");
    let module = status["episode"]["module"]
        .as_u64()
        .expect("the episode's module");
    let active: Vec<u64> = status["modules"]["modules"]
        .as_array()
        .expect("modules")
        .iter()
        .filter(|m| m["active"] == true)
        .map(|m| m["index"].as_u64().expect("an index"))
        .collect();
    assert_eq!(active, [module], "the active module is the episode's");

    // `--record`: every episode, each a recording with the agent's topics in it.
    let deadline = Instant::now() + Duration::from_secs(120);
    while agent.0.try_wait().expect("the agent's status").is_none() {
        assert!(
            Instant::now() < deadline,
            "the agent did not finish its {EPISODES} episodes"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let mut recordings: Vec<PathBuf> = std::fs::read_dir(work.join("episodes"))
        .expect("the episodes folder")
        .map(|e| e.expect("an entry").path())
        .collect();
    recordings.sort();
    assert_eq!(recordings.len(), EPISODES, "{recordings:?}");
    for dir in &recordings {
        let summary = saner_native::store::recording::summarize(dir).expect("a whole recording");
        let count = |topic: &str| {
            summary
                .topics
                .iter()
                .find(|t| t.name == topic)
                .map_or(0, |t| t.message_count)
        };
        assert!(summary.frame_count >= 1, "{}", dir.display());
        for topic in ["/saner/cloud", "/saner/markers", "/saner/action"] {
            assert_eq!(
                count(topic),
                summary.frame_count.max(1),
                "{topic} in {}",
                dir.display()
            );
        }
        assert_eq!(count("/saner/status"), summary.frame_count + 2);
    }
}
