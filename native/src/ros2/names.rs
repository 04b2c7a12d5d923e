//! Where Saner's ROS 2 names go: every topic, service and action it reads or writes, under a
//! namespace, with ROS-style remapping (`FROM:=TO`), as a ROS 2 user sets them for a robot
//! launched under a namespace or a camera on other topics.
//!
//! A name is first looked up in the remappings by the name [`super::topics`] gives it (the
//! Stretch's own, `/camera/color/image_raw`); a remapped name that starts with `/` is used as
//! it is, any other (remapped or not) goes under the namespace.

use super::Ros2Error;
use std::fmt;
use std::str::FromStr;

/// One `FROM:=TO` rule.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Remap {
    /// A name as Saner's tables give it: absolute.
    pub from: String,
    /// Absolute, or relative to the namespace.
    pub to: String,
}

/// A name or remapping that is not a ROS 2 name, or a rule for a name Saner never uses.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    #[error("{what} {name:?} is not a ROS 2 name: {problem}")]
    Invalid {
        what: &'static str,
        name: String,
        problem: &'static str,
    },
    #[error("a remapping is FROM:=TO, not {0:?}")]
    NotARule(String),
    #[error("Saner reads and writes no name {from:?}, so it cannot be remapped; the names are: {known}")]
    Unknown { from: String, known: String },
    #[error("{0} is remapped twice")]
    Twice(String),
}

/// Checks a ROS 2 name: segments of letters, digits and `_` (never two together) that do not
/// start with a digit, joined by single `/`, optionally with a leading `/`, no trailing one.
fn check(what: &'static str, name: &str, absolute: bool) -> Result<(), NameError> {
    let invalid = |problem| NameError::Invalid {
        what,
        name: name.to_owned(),
        problem,
    };
    if absolute && !name.starts_with('/') {
        return Err(invalid("it must start with /"));
    }
    let body = name.strip_prefix('/').unwrap_or(name);
    if body.is_empty() {
        return Err(invalid("it is empty"));
    }
    for segment in body.split('/') {
        let mut chars = segment.chars();
        match chars.next() {
            None => return Err(invalid("it has an empty segment (// or a trailing /)")),
            Some(c) if c.is_ascii_digit() => return Err(invalid("a segment starts with a digit")),
            Some(_) => {}
        }
        if !segment.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(invalid("only letters, digits, _ and / may appear"));
        }
        if segment.contains("__") {
            return Err(invalid("_ may not repeat (ROS 2 reserves __)"));
        }
    }
    Ok(())
}

impl FromStr for Remap {
    type Err = NameError;

    fn from_str(rule: &str) -> Result<Self, Self::Err> {
        let (from, to) = rule
            .split_once(":=")
            .ok_or_else(|| NameError::NotARule(rule.to_owned()))?;
        check("the remapped name", from, true)?;
        check("the new name", to, false)?;
        Ok(Self {
            from: from.to_owned(),
            to: to.to_owned(),
        })
    }
}

impl fmt::Display for Remap {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:={}", self.from, self.to)
    }
}

/// The namespace and the remappings every ROS 2 name goes through.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RosNames {
    /// `/`, or `/a/b` with no trailing `/`.
    namespace: String,
    remaps: Vec<Remap>,
}

impl Default for RosNames {
    fn default() -> Self {
        Self {
            namespace: "/".into(),
            remaps: Vec::new(),
        }
    }
}

impl RosNames {
    /// `namespace` (`/` for none; a relative one is taken from the root) and `remaps`, each
    /// of which must name one of `known`, at most once.
    pub fn new(namespace: &str, remaps: Vec<Remap>, known: &[String]) -> Result<Self, NameError> {
        let namespace = if namespace == "/" {
            "/".to_owned()
        } else {
            let absolute = if namespace.starts_with('/') {
                namespace.to_owned()
            } else {
                format!("/{namespace}")
            };
            check("the namespace", &absolute, true)?;
            absolute
        };
        for (i, r) in remaps.iter().enumerate() {
            if !known.contains(&r.from) {
                return Err(NameError::Unknown {
                    from: r.from.clone(),
                    known: known.join(", "),
                });
            }
            if remaps[..i].iter().any(|earlier| earlier.from == r.from) {
                return Err(NameError::Twice(r.from.clone()));
            }
        }
        Ok(Self { namespace, remaps })
    }

    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    pub fn remaps(&self) -> &[Remap] {
        &self.remaps
    }

    /// Where `name` (absolute, as Saner's tables give it) is on this robot.
    pub fn resolve(&self, name: &str) -> String {
        let under_namespace = |relative: &str| {
            let relative = relative.trim_start_matches('/');
            if self.namespace == "/" {
                format!("/{relative}")
            } else {
                format!("{}/{relative}", self.namespace)
            }
        };
        match self.remaps.iter().find(|r| r.from == name) {
            Some(r) if r.to.starts_with('/') => r.to.clone(),
            Some(r) => under_namespace(&r.to),
            None => under_namespace(name),
        }
    }

    /// [`Self::resolve`] of `namespace/base`, split as ros2-client wants it.
    pub fn name(&self, namespace: &str, base: &str) -> Result<ros2_client::Name, Ros2Error> {
        let joined = if namespace == "/" {
            format!("/{base}")
        } else {
            format!("{}/{base}", namespace.trim_end_matches('/'))
        };
        let resolved = self.resolve(&joined);
        let (namespace, base) = match resolved.rsplit_once('/') {
            Some(("", base)) => ("/", base),
            Some((namespace, base)) => (namespace, base),
            None => ("/", resolved.as_str()),
        };
        super::ros_name(namespace, base)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn known() -> Vec<String> {
        ["/camera/color/image_raw", "/tf", "/saner/status"]
            .map(String::from)
            .to_vec()
    }

    #[test]
    fn names_go_under_the_namespace_unless_remapped_to_an_absolute_name() {
        let rules = vec![
            "/camera/color/image_raw:=/my/camera".parse().unwrap(),
            "/saner/status:=agent_status".parse().unwrap(),
        ];
        let names = RosNames::new("kitchen", rules, &known()).unwrap();
        assert_eq!(names.namespace(), "/kitchen");
        assert_eq!(names.resolve("/camera/color/image_raw"), "/my/camera");
        assert_eq!(names.resolve("/saner/status"), "/kitchen/agent_status");
        assert_eq!(names.resolve("/tf"), "/kitchen/tf");
        assert_eq!(RosNames::default().resolve("/tf"), "/tf");
        let split = names.name("/saner", "status").unwrap();
        assert_eq!(split.to_string(), "/kitchen/agent_status");
        let root = RosNames::default().name("/", "tf").unwrap();
        assert_eq!(root.to_string(), "/tf");
    }

    #[test]
    fn bad_rules_and_names_are_refused_naming_what_is_wrong() {
        let refused = |rule: &str| rule.parse::<Remap>().unwrap_err().to_string();
        assert!(refused("/camera/color/image_raw=/x").contains("FROM:=TO"));
        assert!(refused("camera:=/x").contains("must start with /"));
        assert!(refused("/camera//color:=/x").contains("empty segment"));
        assert!(refused("/camera:=/x/").contains("empty segment"));
        assert!(refused("/camera:=/1x").contains("starts with a digit"));
        assert!(refused("/camera:=/my-camera").contains("only letters"));
        assert!(refused("/camera:=/my__camera").contains("may not repeat"));
        let unknown = RosNames::new("/", vec!["/camera/colour:=/x".parse().unwrap()], &known()).unwrap_err();
        assert!(
            unknown.to_string().contains("/camera/color/image_raw"),
            "{unknown}"
        );
        let twice = RosNames::new(
            "/",
            vec!["/tf:=/a".parse().unwrap(), "/tf:=/b".parse().unwrap()],
            &known(),
        )
        .unwrap_err();
        assert_eq!(twice, NameError::Twice("/tf".into()));
        assert!(RosNames::new("/robot 1", vec![], &known()).is_err());
    }
}
