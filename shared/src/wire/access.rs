//! Who may do what on the page's link: the roles a supervisor signs in with, and what the
//! agent tells the page about the link it serves.
//!
//! The agent's front enforces the roles on every remote-api frame; the page uses the same
//! table only to grey out what its role cannot do.

use super::keys::RequestKey;
use super::messages::JsonMessage;
use serde::{Deserialize, Serialize};

/// A supervisor's role, from least to most trusted; each may do what the one before it may.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// Watches: subscribes to the robot's streams, publishes nothing.
    Viewer,
    /// Also browses recordings and changes their labels.
    Labeler,
    /// Also commands the robot: stop, pause, resume.
    Operator,
}

impl Role {
    pub const ALL: [Role; 3] = [Role::Viewer, Role::Labeler, Role::Operator];

    pub fn name(self) -> &'static str {
        match self {
            Role::Viewer => "viewer",
            Role::Labeler => "labeler",
            Role::Operator => "operator",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.name() == s)
    }

    /// Whether this role may publish on one of the robot's request keys. Browsing is a
    /// request too: what it opens is published on keys every page shares, so a viewer must
    /// not change what a labeller sees.
    pub fn may_publish(self, key: RequestKey) -> bool {
        match key {
            RequestKey::Browse | RequestKey::Label => self >= Role::Labeler,
            RequestKey::Stop | RequestKey::Run => self == Role::Operator,
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// `GET /link-info`: the robot this agent serves and who the page is signed in as.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkInfo {
    pub robot: String,
    pub agent_version: String,
    /// The signed-in user; `None` when the agent needs no login (loopback, at the robot).
    pub user: Option<String>,
    pub role: Role,
}

impl JsonMessage for LinkInfo {
    const WHAT: &'static str = "link info";
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_role_may_do_what_the_one_before_it_may() {
        for key in RequestKey::ALL {
            assert!(!Role::Viewer.may_publish(key), "{key:?}");
            if Role::Labeler.may_publish(key) {
                assert!(Role::Operator.may_publish(key));
            }
            assert!(Role::Operator.may_publish(key));
        }
        assert!(Role::Labeler.may_publish(RequestKey::Label));
        assert!(!Role::Labeler.may_publish(RequestKey::Stop));
        for r in Role::ALL {
            assert_eq!(Role::parse(r.name()), Some(r));
        }
        assert_eq!(Role::parse("admin"), None);
    }

    #[test]
    fn link_info_round_trips() {
        let info = LinkInfo {
            robot: "stretch".into(),
            agent_version: "0.1.0".into(),
            user: Some("ada".into()),
            role: Role::Labeler,
        };
        let back = LinkInfo::decode(&info.encode()).expect("decodes");
        assert_eq!(back, info);
        assert!(String::from_utf8_lossy(&info.encode()).contains(r#""role":"labeler""#));
    }
}
