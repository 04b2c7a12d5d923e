//! The role policy the front applies to every frame a page sends, before it reaches the
//! remote-api plugin.
//!
//! | message                       | viewer | labeler              | operator               |
//! |-------------------------------|--------|----------------------|------------------------|
//! | subscribe under `saner/<robot>/` | yes | yes                  | yes                    |
//! | publish / put `request/browse`, `request/label` | no | yes    | yes                    |
//! | publish / put `cmd/*`         | no     | no                   | yes (stop: never rate-limited) |
//! | publish / put anything else   | no     | no                   | no                     |
//! | undeclare, ping               | yes    | yes                  | yes                    |
//!
//! The check is pure: it reads the page's declarations and says what the frame is; the front
//! applies the declaration only once the frame has passed the rate limit too.

use saner_shared::wire::access::Role;
use saner_shared::wire::keys::{KeyKind, RequestKey, RobotKeys};
use saner_shared::wire::remote_api::ClientMessage;
use std::collections::{HashMap, HashSet};

/// Publishers and subscribers one page may hold (the page itself needs one subscriber).
pub const MAX_DECLARATIONS: usize = 64;

/// What a page has declared on its link.
#[derive(Debug, Default)]
pub struct Declarations {
    /// Publisher id → the request key it was accepted on.
    publishers: HashMap<u32, RequestKey>,
    subscribers: HashSet<u32>,
}

impl Declarations {
    fn len(&self) -> usize {
        self.publishers.len() + self.subscribers.len()
    }

    /// The request key a message publishes on, if it publishes on one: its own key, or the
    /// key its publisher was declared on.
    pub fn request_key(&self, message: &ClientMessage, keys: &RobotKeys) -> Option<RequestKey> {
        match message {
            ClientMessage::Put { key, .. } => match keys.classify(key) {
                Some(KeyKind::Request(r)) => Some(r),
                _ => None,
            },
            ClientMessage::PublisherPut { publisher, .. } => self.publishers.get(publisher).copied(),
            _ => None,
        }
    }

    /// Record what an admitted frame declared or undeclared.
    pub fn apply(&mut self, message: &ClientMessage, keys: &RobotKeys) {
        match message {
            ClientMessage::DeclarePublisher { id, key, .. } => {
                if let Some(KeyKind::Request(r)) = keys.classify(key) {
                    self.publishers.insert(*id, r);
                }
            }
            ClientMessage::DeclareSubscriber { id, .. } => {
                self.subscribers.insert(*id);
            }
            ClientMessage::UndeclarePublisher { id } => {
                self.publishers.remove(id);
            }
            ClientMessage::UndeclareSubscriber { id } => {
                self.subscribers.remove(id);
            }
            ClientMessage::Put { .. } | ClientMessage::PublisherPut { .. } | ClientMessage::Ping => {}
        }
    }
}

/// A frame the policy lets through.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admitted {
    /// Counted against the page's message rate.
    Counted,
    /// A stop from an operator: never rate-limited.
    Stop,
}

/// The policy of one page's link: its role on one robot.
#[derive(Debug, Clone)]
pub struct LinkPolicy {
    pub keys: RobotKeys,
    pub role: Role,
}

impl LinkPolicy {
    /// Whether the page may send `message`, and if so whether it is a stop.
    pub fn check(&self, message: &ClientMessage, declared: &Declarations) -> Result<Admitted, String> {
        let role = self.role;
        let publishable = |key: &str| -> Result<RequestKey, String> {
            let Some(KeyKind::Request(request)) = self.keys.classify(key) else {
                return Err(format!(
                    "a page may only publish on {}'s request keys, not {key}",
                    self.keys.robot()
                ));
            };
            if role.may_publish(request) {
                Ok(request)
            } else {
                Err(format!("a {role} may not publish on {key}"))
            }
        };
        let admitted = |request: RequestKey| {
            if request == RequestKey::Stop {
                Admitted::Stop
            } else {
                Admitted::Counted
            }
        };
        let room = |already: bool| {
            if already || declared.len() < MAX_DECLARATIONS {
                Ok(())
            } else {
                Err(format!("more than {MAX_DECLARATIONS} publishers and subscribers"))
            }
        };
        match message {
            ClientMessage::DeclarePublisher { id, key, .. } => {
                publishable(key)?;
                // The plugin keeps the first declaration of an id and refuses the second; were
                // the front to take the second, it would judge the id's puts by a key they do
                // not go to (a command passed off as a stop, a label as a browse).
                if declared.publishers.contains_key(id) {
                    return Err(format!("publisher {id} is already declared on this link"));
                }
                room(false)?;
                Ok(Admitted::Counted)
            }
            ClientMessage::DeclareSubscriber { id, key, .. } => {
                // A key expression that starts with the robot's literal prefix matches only
                // keys under it: Zenoh's wildcards never span the chunks before them.
                let prefix = format!("{}/", self.keys.prefix());
                if !key.starts_with(&prefix) {
                    return Err(format!("a page may only subscribe under {prefix}, not {key}"));
                }
                room(declared.subscribers.contains(id))?;
                Ok(Admitted::Counted)
            }
            ClientMessage::Put { key, .. } => publishable(key).map(admitted),
            ClientMessage::PublisherPut { publisher: id, .. } => match declared.publishers.get(id) {
                // Accepted on a key this role could publish on then; roles do not change
                // while a link is up (a changed user ends the link).
                Some(&request) if role.may_publish(request) => Ok(admitted(request)),
                Some(_) => Err(format!("a {role} may not publish on publisher {id}'s key")),
                None => Err(format!("publisher {id} was not declared on this link")),
            },
            ClientMessage::UndeclarePublisher { .. }
            | ClientMessage::UndeclareSubscriber { .. }
            | ClientMessage::Ping => Ok(Admitted::Counted),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use saner_shared::wire::keys::Stream;
    use saner_shared::wire::remote_api::{Encoding, Locality, Qos};

    fn put(key: &str) -> ClientMessage {
        ClientMessage::Put {
            key: key.into(),
            payload: b"{}".to_vec(),
            encoding: Encoding::json(),
            attachment: None,
            timestamp: None,
            qos: Qos::default(),
        }
    }

    fn declare_publisher(id: u32, key: &str) -> ClientMessage {
        ClientMessage::DeclarePublisher {
            id,
            key: key.into(),
            encoding: Encoding::json(),
            qos: Qos::default(),
        }
    }

    fn publisher_put(publisher: u32) -> ClientMessage {
        ClientMessage::PublisherPut {
            publisher,
            payload: vec![],
            encoding: None,
            attachment: None,
            timestamp: None,
        }
    }

    fn subscribe(id: u32, key: &str) -> ClientMessage {
        ClientMessage::DeclareSubscriber {
            id,
            key: key.into(),
            origin: Locality::Any,
        }
    }

    /// The table in the module's docs, written out key by key: what each role may publish.
    fn expected_publish(role: Role, key: &str) -> Option<Admitted> {
        use Admitted::*;
        use Role::*;
        match (role, key) {
            (Labeler | Operator, "saner/r1/request/browse" | "saner/r1/request/label") => Some(Counted),
            (Operator, "saner/r1/cmd/run") => Some(Counted),
            (Operator, "saner/r1/cmd/stop") => Some(Stop),
            _ => None,
        }
    }

    #[test]
    fn every_message_kind_from_every_role_follows_the_table() {
        let keys = RobotKeys::new("r1").expect("name");
        let mut publish_keys: Vec<String> = RequestKey::ALL.iter().map(|&r| keys.request(r)).collect();
        publish_keys.extend(Stream::ALL.iter().map(|&s| keys.stream(s)));
        publish_keys.extend([
            "saner/r2/cmd/stop".to_owned(),
            "saner/r1/cmd/*".into(),
            "saner/r1/**".into(),
            "saner/r1/cmd/stop/more".into(),
            "@/admin".into(),
        ]);
        for role in Role::ALL {
            let policy = LinkPolicy {
                keys: keys.clone(),
                role,
            };
            for key in &publish_keys {
                let expected = expected_publish(role, key);
                let empty = Declarations::default();
                assert_eq!(policy.check(&put(key), &empty).ok(), expected, "{role} put {key}");
                let declare = declare_publisher(3, key);
                assert_eq!(
                    policy.check(&declare, &empty).is_ok(),
                    expected.is_some(),
                    "{role} declares a publisher on {key}"
                );
                // A publisher's puts are judged by the key it was declared on.
                let mut declared = Declarations::default();
                declared.apply(&declare, &keys);
                let publisher_put = publisher_put(3);
                if expected.is_some() {
                    assert_eq!(
                        policy.check(&publisher_put, &declared).ok(),
                        expected,
                        "{role} {key}"
                    );
                }
                assert!(
                    policy.check(&publisher_put, &empty).is_err(),
                    "an undeclared publisher is refused"
                );
            }
            for (key, ok) in [
                ("saner/r1/**", true),
                ("saner/r1/cloud", true),
                ("saner/r1/recording/*", true),
                ("saner/**", false),
                ("saner/r2/**", false),
                ("saner/r1", false),
                ("saner/r10/**", false),
                ("**", false),
                ("@/**", false),
            ] {
                assert_eq!(
                    policy.check(&subscribe(1, key), &Declarations::default()).is_ok(),
                    ok,
                    "{role} subscribes to {key}"
                );
            }
            for m in [
                ClientMessage::Ping,
                ClientMessage::UndeclarePublisher { id: 9 },
                ClientMessage::UndeclareSubscriber { id: 9 },
            ] {
                assert_eq!(policy.check(&m, &Declarations::default()), Ok(Admitted::Counted));
            }
        }
    }

    #[test]
    fn a_refusal_names_the_role_and_the_key() {
        let keys = RobotKeys::new("r1").expect("name");
        let viewer = LinkPolicy {
            keys,
            role: Role::Viewer,
        };
        let e = viewer
            .check(&put("saner/r1/request/label"), &Declarations::default())
            .expect_err("refused");
        assert!(
            e.contains("viewer") && e.contains("saner/r1/request/label"),
            "{e}"
        );
    }

    #[test]
    fn a_publisher_id_cannot_be_declared_again_on_another_key() {
        let keys = RobotKeys::new("r1").expect("name");
        let policy = LinkPolicy {
            keys: keys.clone(),
            role: Role::Operator,
        };
        let mut declared = Declarations::default();
        let run = declare_publisher(3, "saner/r1/cmd/run");
        policy.check(&run, &declared).expect("first");
        declared.apply(&run, &keys);
        assert!(
            policy
                .check(&declare_publisher(3, "saner/r1/cmd/stop"), &declared)
                .is_err()
        );
        let publisher_put = publisher_put(3);
        assert_eq!(
            policy.check(&publisher_put, &declared),
            Ok(Admitted::Counted),
            "still a command"
        );
        declared.apply(&ClientMessage::UndeclarePublisher { id: 3 }, &keys);
        assert!(
            policy
                .check(&declare_publisher(3, "saner/r1/cmd/stop"), &declared)
                .is_ok()
        );
    }

    #[test]
    fn declarations_are_bounded_and_undeclaring_makes_room() {
        let keys = RobotKeys::new("r1").expect("name");
        let policy = LinkPolicy {
            keys: keys.clone(),
            role: Role::Viewer,
        };
        let mut declared = Declarations::default();
        for id in 0..MAX_DECLARATIONS as u32 {
            let m = subscribe(id, "saner/r1/**");
            policy.check(&m, &declared).expect("room");
            declared.apply(&m, &keys);
        }
        assert!(policy.check(&subscribe(999, "saner/r1/**"), &declared).is_err());
        // Re-declaring an id already held takes no more room.
        assert!(policy.check(&subscribe(5, "saner/r1/**"), &declared).is_ok());
        declared.apply(&ClientMessage::UndeclareSubscriber { id: 5 }, &keys);
        assert!(policy.check(&subscribe(999, "saner/r1/**"), &declared).is_ok());
    }
}
