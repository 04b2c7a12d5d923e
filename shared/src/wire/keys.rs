//! Every key expression the agent and the page use, in one place.
//!
//! All live under `saner/<robot>/`, one key per stream, so a page (or a Zenoh tool) can take
//! one stream or all with `saner/<robot>/**`. The attention of both streams and the MRP
//! travel inside the cloud frame, so they are drawn with the points they belong to.

use super::WireError;

/// The prefix of every key.
pub const ROOT: &str = "saner";

/// The streams the agent publishes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// The agent's heartbeat: version, robot, what it is doing ([`super::messages::AgentStatus`]).
    Status,
    /// The observation cloud with both streams' attention, the MRP and the predicted target
    /// ([`super::messages::CloudFrame`], binary).
    Cloud,
    /// The predicted action ([`super::messages::ActionMessage`]).
    Action,
    /// The skill modules ([`super::messages::ModulesStatus`]).
    Modules,
    /// Training progress ([`super::messages::TrainingProgress`]).
    Training,
    /// The current episode ([`super::messages::EpisodeStatus`]).
    Episode,
    /// The recordings the agent holds ([`super::messages::RecordingList`]).
    Recordings,
    /// One recording opened for labelling ([`super::messages::RecordingDetail`]).
    Recording,
    /// One frame of the opened recording ([`super::messages::CloudFrame`] with a thumbnail).
    RecordingFrame,
    /// The answer to each request ([`super::messages::Reply`]).
    Reply,
}

impl Stream {
    pub const ALL: [Stream; 10] = [
        Stream::Status,
        Stream::Cloud,
        Stream::Action,
        Stream::Modules,
        Stream::Training,
        Stream::Episode,
        Stream::Recordings,
        Stream::Recording,
        Stream::RecordingFrame,
        Stream::Reply,
    ];

    pub fn suffix(self) -> &'static str {
        match self {
            Stream::Status => "status",
            Stream::Cloud => "cloud",
            Stream::Action => "action",
            Stream::Modules => "modules",
            Stream::Training => "training",
            Stream::Episode => "episode",
            Stream::Recordings => "recordings",
            Stream::Recording => "recording",
            Stream::RecordingFrame => "recording/frame",
            Stream::Reply => "reply",
        }
    }
}

/// What the page sends the agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RequestKey {
    /// List and open recordings, fetch a frame: reading only ([`super::messages::Request`]).
    Browse,
    /// Change a recording's labels ([`super::messages::Request`]).
    Label,
    /// Stop the robot: always honoured, never rate-limited ([`super::messages::Command`]).
    Stop,
    /// Pause or resume the agent's episodes ([`super::messages::Command`]).
    Run,
}

impl RequestKey {
    pub const ALL: [RequestKey; 4] = [
        RequestKey::Browse,
        RequestKey::Label,
        RequestKey::Stop,
        RequestKey::Run,
    ];

    pub fn suffix(self) -> &'static str {
        match self {
            RequestKey::Browse => "request/browse",
            RequestKey::Label => "request/label",
            RequestKey::Stop => "cmd/stop",
            RequestKey::Run => "cmd/run",
        }
    }
}

/// A robot's name as it appears in keys: 1–64 of `a-z 0-9 - _`.
pub fn check_robot_name(name: &str) -> Result<(), WireError> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-' || b == b'_');
    if ok {
        Ok(())
    } else {
        Err(WireError::Invalid {
            what: "robot name",
            why: format!("{name:?}: use 1 to 64 of a-z, 0-9, '-' and '_'"),
        })
    }
}

/// The keys of one robot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RobotKeys {
    robot: String,
}

impl RobotKeys {
    pub fn new(robot: &str) -> Result<Self, WireError> {
        check_robot_name(robot)?;
        Ok(Self {
            robot: robot.to_owned(),
        })
    }

    pub fn robot(&self) -> &str {
        &self.robot
    }

    pub fn prefix(&self) -> String {
        format!("{ROOT}/{}", self.robot)
    }

    pub fn stream(&self, stream: Stream) -> String {
        format!("{ROOT}/{}/{}", self.robot, stream.suffix())
    }

    pub fn request(&self, key: RequestKey) -> String {
        format!("{ROOT}/{}/{}", self.robot, key.suffix())
    }

    /// Everything of this robot.
    pub fn all(&self) -> String {
        format!("{ROOT}/{}/**", self.robot)
    }

    /// Which stream or request a key names, if any.
    pub fn classify(&self, key: &str) -> Option<KeyKind> {
        let rest = key.strip_prefix(&self.prefix())?.strip_prefix('/')?;
        Stream::ALL
            .into_iter()
            .find(|s| s.suffix() == rest)
            .map(KeyKind::Stream)
            .or_else(|| {
                RequestKey::ALL
                    .into_iter()
                    .find(|r| r.suffix() == rest)
                    .map(KeyKind::Request)
            })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyKind {
    Stream(Stream),
    Request(RequestKey),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::remote_api::check_key_expr;

    #[test]
    fn every_key_is_valid_distinct_and_classified_back() {
        let keys = RobotKeys::new("stretch-1").expect("a good name");
        let mut seen = std::collections::BTreeSet::new();
        for s in Stream::ALL {
            let k = keys.stream(s);
            check_key_expr(&k).expect("valid");
            assert_eq!(keys.classify(&k), Some(KeyKind::Stream(s)));
            assert!(seen.insert(k));
        }
        for r in RequestKey::ALL {
            let k = keys.request(r);
            check_key_expr(&k).expect("valid");
            assert_eq!(keys.classify(&k), Some(KeyKind::Request(r)));
            assert!(seen.insert(k));
        }
        assert_eq!(keys.classify("saner/other/cloud"), None);
        assert_eq!(keys.classify("saner/stretch-1/cloudy"), None);
    }

    #[test]
    fn robot_names_are_checked() {
        for bad in ["", "Stretch", "a/b", "a*", &"x".repeat(65)] {
            assert!(RobotKeys::new(bad).is_err(), "{bad:?}");
        }
    }
}
