//! `saner robot --check`: listen to the robot for a few seconds and say, in plain words,
//! which topics arrive, at what rate, which are missing or malformed, and whether the
//! driver's trajectory action and mode service are there.

use super::DdsArgs;
use super::bridge::{Listener, TopicCounts};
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
            Verdict::WrongType { .. } => false,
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

/// The verdicts for what arrived (`counts`, by ROS name) and what discovery saw
/// (`discovered`: DDS name and type) over `seconds`.
pub fn assess(
    expected: &[TopicSpec],
    counts: &BTreeMap<String, TopicCounts>,
    discovered: &[(String, String)],
    seconds: f64,
) -> CheckReport {
    let mut lines = Vec::new();
    for spec in expected {
        let c = counts.get(&spec.ros_name()).cloned().unwrap_or_default();
        let rate = (c.received > 0).then(|| c.received as f64 / seconds.max(1e-9));
        let published_as = discovered
            .iter()
            .find(|(name, _)| *name == spec.dds_name())
            .map(|(_, t)| t.clone());
        let verdict = match (&published_as, c.received, c.dropped) {
            (Some(t), _, _) if *t != spec.dds_type() => Verdict::WrongType { published: t.clone() },
            (_, 0, 0) => Verdict::Missing {
                required: spec.required,
            },
            (_, received, dropped) if dropped > 0 && (received == 0 || dropped * 10 > received) => {
                Verdict::Malformed {
                    dropped,
                    problem: c.last_problem.clone().unwrap_or_default(),
                }
            }
            // A transform tree that changes only with the joints, or a latched topic, has
            // no rate to meet.
            _ if spec.expected_hz > 0.0 && rate.is_some_and(|r| r < spec.expected_hz * 0.8) => {
                Verdict::Slow {
                    expected_hz: spec.expected_hz,
                }
            }
            _ => Verdict::Ok,
        };
        lines.push(CheckLine {
            what: spec.ros_name(),
            kind: format!("{}/{}", spec.package, spec.type_name),
            rate_hz: rate,
            verdict,
        });
    }
    let action = format!("{}/{}", topics::TRAJECTORY_ACTION.0, topics::TRAJECTORY_ACTION.1);
    for (what, kind, dds_name) in [
        (
            action.clone(),
            "FollowJointTrajectory",
            format!("rq{action}/_action/send_goalRequest"),
        ),
        (
            format!("/{}", topics::POSITION_MODE),
            "std_srvs/Trigger",
            format!("rq/{}Request", topics::POSITION_MODE),
        ),
    ] {
        let found = discovered.iter().any(|(name, _)| *name == dds_name);
        lines.push(CheckLine {
            what,
            kind: kind.to_owned(),
            rate_hz: None,
            verdict: if found {
                Verdict::Ok
            } else {
                Verdict::Missing { required: true }
            },
        });
    }
    CheckReport { lines, seconds }
}

/// Listen for `seconds` and assess what arrived.
pub fn check(dds: &DdsArgs, seconds: f64) -> anyhow::Result<CheckReport> {
    let listen = Duration::try_from_secs_f64(seconds)
        .ok()
        .filter(|d| !d.is_zero())
        .ok_or_else(|| anyhow::anyhow!("--seconds must be a positive number, not {seconds}"))?;
    let listener = Listener::start(dds)?;
    std::thread::sleep(listen);
    Ok(assess(
        &topics::OBSERVED,
        &listener.stats().all(),
        &listener.discovered_topics(),
        seconds,
    ))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn each_topic_gets_the_verdict_its_traffic_earns() {
        let mut counts = BTreeMap::new();
        let count = |received, dropped, problem: Option<&str>| TopicCounts {
            received,
            dropped,
            last_problem: problem.map(str::to_owned),
        };
        counts.insert(topics::COLOR.ros_name(), count(30, 0, None));
        counts.insert(topics::DEPTH.ros_name(), count(10, 0, None));
        counts.insert(
            topics::COLOR_INFO.ros_name(),
            count(0, 5, Some("K: bad focal length")),
        );
        counts.insert(topics::TF.ros_name(), count(60, 0, None));
        let discovered = vec![
            (
                topics::JOINT_STATES.dds_name(),
                "std_msgs::msg::dds_::String_".to_owned(),
            ),
            (
                "rq/stretch_controller/follow_joint_trajectory/_action/send_goalRequest".to_owned(),
                "x".to_owned(),
            ),
        ];
        let report = assess(&topics::OBSERVED, &counts, &discovered, 2.0);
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
        assert!(!report.ready());
        let text = report.render();
        assert!(text.contains("MISSING"), "{text}");
        assert!(text.contains("cannot run"), "{text}");
    }
}
