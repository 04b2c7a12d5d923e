//! `saner robot --check`: listen to the robot for a few seconds and say, in plain words,
//! which topics arrive, at what rate, which are missing or malformed, and whether the
//! driver's trajectory action and mode service are there.

use super::DdsConfig;
use super::bridge::{Endpoint, Listener, TopicCounts};
use super::names::RosNames;
use super::topics::{self, TopicSpec};
use std::collections::BTreeMap;
use std::time::Duration;

/// One line of the check.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckLine {
    pub what: String,
    pub kind: String,
    pub rate_hz: Option<f64>,
    pub verdict: Verdict,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    Ok,
    /// Arrives, but slower than a healthy robot publishes it.
    Slow {
        expected_hz: f64,
    },
    /// Arrives, but some or all of it could not be used.
    Malformed {
        dropped: u64,
        problem: String,
    },
    /// Published with another type than the driver's.
    WrongType {
        published: String,
    },
    /// Someone publishes it, but nothing arrived: QoS that do not match, or a network that
    /// does not carry the data.
    Silent,
    /// Nothing arrived; `required` says whether the agent can do without it.
    Missing {
        required: bool,
    },
}

/// The whole check: its lines, and whether the agent could run on this robot.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckReport {
    pub lines: Vec<CheckLine>,
    pub seconds: f64,
}

impl CheckReport {
    /// Whether everything the agent needs is there and usable.
    pub fn ready(&self) -> bool {
        self.lines.iter().all(|l| match &l.verdict {
            Verdict::Missing { required } => !required,
            Verdict::WrongType { .. } | Verdict::Silent => false,
            Verdict::Malformed { .. } => false,
            Verdict::Ok | Verdict::Slow { .. } => true,
        })
    }

    /// The report as a person reads it.
    pub fn render(&self) -> String {
        let mut out = format!("Listened for {:.1} s.\n\n", self.seconds);
        let width = self.lines.iter().map(|l| l.what.len()).max().unwrap_or(0);
        for line in &self.lines {
            let rate = line
                .rate_hz
                .map(|r| format!("{r:6.1} Hz"))
                .unwrap_or_else(|| "        ".into());
            let verdict = match &line.verdict {
                Verdict::Ok => "ok".to_owned(),
                Verdict::Slow { expected_hz } => format!("slow: a healthy robot sends {expected_hz:.0} Hz"),
                Verdict::Malformed { dropped, problem } => {
                    format!("{dropped} unusable, the last because {problem}")
                }
                Verdict::WrongType { published } => {
                    format!("published as {published}, not the driver's type")
                }
                Verdict::Silent => {
                    "published, but nothing arrived: QoS mismatch, or a network that drops it?".to_owned()
                }
                Verdict::Missing { required: true } => "MISSING: the agent cannot run without it".to_owned(),
                Verdict::Missing { required: false } => "not published (optional)".to_owned(),
            };
            out.push_str(&format!(
                "  {:<width$}  {:<24} {rate}  {verdict}\n",
                line.what, line.kind
            ));
        }
        out.push('\n');
        out.push_str(if self.ready() {
            "The agent can run on this robot (saner robot --ros2).\n"
        } else {
            "The agent cannot run on this robot yet: see the lines above.\n"
        });
        out
    }
}

/// The verdicts for what arrived (`counts`, by Saner's name of each topic) and what
/// discovery saw in other participants (`remote`) over `seconds`; each name as `names` puts
/// it on this robot.
pub fn assess(
    expected: &[TopicSpec],
    names: &RosNames,
    counts: &BTreeMap<String, TopicCounts>,
    remote: &[Endpoint],
    seconds: f64,
) -> CheckReport {
    let mut lines = Vec::new();
    for spec in expected {
        let c = counts.get(&spec.ros_name()).cloned().unwrap_or_default();
        let rate = c.rate_hz();
        let on_robot = names.resolve(&spec.ros_name());
        let dds_topic = format!("rt{on_robot}");
        let writers: Vec<&Endpoint> = remote
            .iter()
            .filter(|e| e.writer && e.topic == dds_topic)
            .collect();
        let wrong_type = writers.iter().find(|w| w.type_name != spec.dds_type());
        let verdict = match (wrong_type, c.received, c.dropped) {
            (Some(w), _, _) => Verdict::WrongType {
                published: w.type_name.clone(),
            },
            (None, 0, 0) if !writers.is_empty() => Verdict::Silent,
            (None, 0, 0) => Verdict::Missing {
                required: spec.required,
            },
            (None, received, dropped) if dropped > 0 && (received == 0 || dropped * 10 > received) => {
                Verdict::Malformed {
                    dropped,
                    problem: c.last_problem.clone().unwrap_or_default(),
                }
            }
            // A latched topic has no rate to meet.
            _ if spec.expected_hz > 0.0 && rate.is_some_and(|r| r < spec.expected_hz * 0.8) => {
                Verdict::Slow {
                    expected_hz: spec.expected_hz,
                }
            }
            _ => Verdict::Ok,
        };
        lines.push(CheckLine {
            what: on_robot,
            kind: format!("{}/{}", spec.package, spec.type_name),
            rate_hz: rate,
            verdict,
        });
    }
    // A server reads its requests: a reader of the request topic in another participant.
    let action = names.resolve(&format!(
        "{}/{}",
        topics::TRAJECTORY_ACTION.0,
        topics::TRAJECTORY_ACTION.1
    ));
    let position_mode = names.resolve(&format!("/{}", topics::POSITION_MODE));
    for (what, kind, request_topic) in [
        (
            action.clone(),
            "FollowJointTrajectory",
            format!("rq{action}/_action/send_goalRequest"),
        ),
        (
            position_mode.clone(),
            "std_srvs/Trigger",
            format!("rq{position_mode}Request"),
        ),
    ] {
        let served = remote.iter().any(|e| !e.writer && e.topic == request_topic);
        lines.push(CheckLine {
            what,
            kind: kind.to_owned(),
            rate_hz: None,
            verdict: if served {
                Verdict::Ok
            } else {
                Verdict::Missing { required: true }
            },
        });
    }
    CheckReport { lines, seconds }
}

/// Listen for `seconds` and assess what arrived. The listener is handed back still joined:
/// RustDDS logs errors as a loopback-only participant leaves its multicast groups, which a
/// command that exits right after need not show.
pub fn check(dds: &DdsConfig, seconds: f64) -> anyhow::Result<(CheckReport, Listener)> {
    let listen = Duration::try_from_secs_f64(seconds)
        .ok()
        .filter(|d| !d.is_zero())
        .ok_or_else(|| anyhow::anyhow!("--seconds must be a positive number, not {seconds}"))?;
    let listener = Listener::start(dds)?;
    std::thread::sleep(listen);
    let report = assess(
        &topics::OBSERVED,
        &dds.names,
        &listener.stats().all(),
        &listener.remote_endpoints(),
        seconds,
    );
    Ok((report, listener))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn each_topic_gets_the_verdict_its_traffic_earns() {
        let t0 = std::time::Instant::now();
        let count = |received, dropped, problem: Option<&str>, span_ms: u64| TopicCounts {
            received,
            dropped,
            last_problem: problem.map(str::to_owned),
            first: (received > 0).then_some(t0),
            last: (received > 0).then(|| t0 + Duration::from_millis(span_ms)),
        };
        let mut counts = BTreeMap::new();
        // 31 frames over 2 s is 15 Hz, however long discovery took before the first.
        counts.insert(topics::COLOR.ros_name(), count(31, 0, None, 2000));
        counts.insert(topics::DEPTH.ros_name(), count(11, 0, None, 2000));
        counts.insert(
            topics::COLOR_INFO.ros_name(),
            count(0, 5, Some("K: bad focal length"), 0),
        );
        counts.insert(topics::TF.ros_name(), count(61, 0, None, 2000));
        let endpoint = |topic: String, type_name: &str, writer| Endpoint {
            topic,
            type_name: type_name.to_owned(),
            writer,
        };
        let remote = vec![
            endpoint(
                topics::JOINT_STATES.dds_name(),
                "std_msgs::msg::dds_::String_",
                true,
            ),
            endpoint(
                topics::DEPTH_INFO.dds_name(),
                &topics::DEPTH_INFO.dds_type(),
                true,
            ),
            endpoint(
                "rq/stretch_controller/follow_joint_trajectory/_action/send_goalRequest".to_owned(),
                "x",
                false,
            ),
            // Another client of the service is not a server.
            endpoint("rq/switch_to_position_modeRequest".to_owned(), "x", true),
        ];
        let report = assess(&topics::OBSERVED, &RosNames::default(), &counts, &remote, 3.0);
        let verdict = |what: &str| {
            report
                .lines
                .iter()
                .find(|l| l.what == what)
                .map(|l| l.verdict.clone())
                .unwrap()
        };
        assert_eq!(verdict("/camera/color/image_raw"), Verdict::Ok);
        assert_eq!(
            verdict("/camera/aligned_depth_to_color/image_raw"),
            Verdict::Slow { expected_hz: 15.0 }
        );
        assert!(matches!(
            verdict("/camera/color/camera_info"),
            Verdict::Malformed { dropped: 5, .. }
        ));
        assert_eq!(
            verdict("/camera/aligned_depth_to_color/camera_info"),
            Verdict::Silent
        );
        assert!(matches!(
            verdict("/stretch/joint_states"),
            Verdict::WrongType { .. }
        ));
        assert_eq!(verdict("/tf_static"), Verdict::Missing { required: false });
        assert_eq!(
            verdict("/stretch_controller/follow_joint_trajectory"),
            Verdict::Ok
        );
        assert_eq!(
            verdict("/switch_to_position_mode"),
            Verdict::Missing { required: true }
        );
        let color = report
            .lines
            .iter()
            .find(|l| l.what == "/camera/color/image_raw")
            .unwrap();
        assert!((color.rate_hz.unwrap() - 15.0).abs() < 1e-9);
        assert!(!report.ready());
        let text = report.render();
        assert!(text.contains("MISSING"), "{text}");
        assert!(text.contains("cannot run"), "{text}");
    }

    #[test]
    fn under_a_namespace_the_check_looks_for_and_names_the_robots_own_names() {
        let names = RosNames::new(
            "/kitchen",
            vec!["/camera/color/image_raw:=/my/camera".parse().unwrap()],
            &topics::known_names(),
        )
        .unwrap();
        let endpoint = |topic: &str, type_name: &str, writer| Endpoint {
            topic: topic.to_owned(),
            type_name: type_name.to_owned(),
            writer,
        };
        let remote = vec![
            endpoint(
                "rt/kitchen/stretch/joint_states",
                "std_msgs::msg::dds_::String_",
                true,
            ),
            endpoint("rt/my/camera", &topics::COLOR.dds_type(), true),
            endpoint("rq/kitchen/switch_to_position_modeRequest", "x", false),
        ];
        let report = assess(&topics::OBSERVED, &names, &BTreeMap::new(), &remote, 3.0);
        let verdict = |what: &str| {
            report
                .lines
                .iter()
                .find(|l| l.what == what)
                .map(|l| l.verdict.clone())
                .unwrap_or_else(|| panic!("no line for {what}"))
        };
        assert!(matches!(
            verdict("/kitchen/stretch/joint_states"),
            Verdict::WrongType { .. }
        ));
        assert_eq!(
            verdict("/my/camera"),
            Verdict::Silent,
            "a writer there, nothing received"
        );
        assert_eq!(verdict("/kitchen/switch_to_position_mode"), Verdict::Ok);
        assert_eq!(
            verdict("/kitchen/stretch_controller/follow_joint_trajectory"),
            Verdict::Missing { required: true }
        );
    }
}
