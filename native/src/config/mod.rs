//! The deployment's settings file, `saner.toml` (or `--config FILE`): what a robot's set-up
//! fixes once — its DDS domain, interfaces, namespace and remappings, the URDF, the IK
//! tolerances and safety bounds, the skill library, the compute device, the page's address
//! and users file.
//!
//! Every key stands for one command-line flag ([`KEYS`]) and applies to every command that
//! has that flag; a flag given on the command line wins over the file, and the file wins over
//! the defaults (`$ROS_DOMAIN_ID` and `$SANER_STRETCH_URDF` included, which are defaults).
//! The file is read and checked whole before any command runs: a syntax error, an unknown
//! section or key, a value of the wrong type or out of range is an error naming the key and
//! the file. Each value is checked by the same parser its flag uses, and the command line
//! then applies it through the flag itself ([`crate::cli`]), so what a key means cannot drift
//! from what its flag means (`saner <command> --help` says that).

use crate::device::DeviceChoice;
use crate::robot::safety::SafetyBounds;
use crate::ros2::names::{Remap, RosNames};
use clap::ValueEnum;
use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};

/// The file looked for in the current folder when no `--config` is given.
pub const DEFAULT_FILE: &str = "saner.toml";

/// Why a settings file was not used; nothing runs then.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{}: {source}", path.display())]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{}: not valid TOML: {message}", path.display())]
    Syntax { path: PathBuf, message: String },
    #[error("{}: unknown section [{section}]; the sections are {known}", path.display())]
    UnknownSection {
        path: PathBuf,
        section: String,
        known: String,
    },
    #[error("{}: `{key}` is outside every section; keys go under [{known}]", path.display())]
    OutsideSections {
        path: PathBuf,
        key: String,
        known: String,
    },
    #[error("{}: unknown key `{key}`; [{section}] holds {known}", path.display())]
    UnknownKey {
        path: PathBuf,
        key: String,
        section: String,
        known: String,
    },
    #[error("{}: `{key}` {problem}", path.display())]
    BadValue {
        path: PathBuf,
        key: String,
        problem: String,
    },
}

/// What values a key takes.
#[derive(Debug, Clone, Copy)]
enum Kind {
    /// An integer in a range.
    Integer { min: i64, max: i64 },
    /// A positive number (an integer is taken as one).
    PositiveNumber,
    /// One string, checked by the flag's own parser.
    Text(fn(&str) -> Result<(), String>),
    /// A list of strings, each checked by the flag's own parser (the flag is repeated); an
    /// empty list too, where `empty` is allowed.
    TextList {
        check: fn(&str) -> Result<(), String>,
        empty: bool,
    },
    /// A file that must exist; relative to the settings file's folder.
    File,
    /// A folder that must exist; relative to the settings file's folder.
    Folder,
    /// A file that may not exist yet (`saner users add` makes it); relative as above.
    NewFile,
    /// `[x, y, z]` in metres.
    Point,
    /// A table `{ joint = step, ... }` of some of [`SafetyBounds::STEP_NAMES`].
    Steps,
}

/// One key of the file and the flag it stands for.
#[derive(Debug)]
pub struct Key {
    pub section: &'static str,
    pub name: &'static str,
    /// The flag's long name, without the dashes.
    pub flag: &'static str,
    kind: Kind,
    /// The commands (as `saner sim serve` names them: `sim serve`) whose flag of this name
    /// the key does not set.
    except: &'static [&'static str],
}

/// Where the DDS keys do not reach: the simulated robot, so that a deployment's file never
/// puts a simulated Stretch on the real robot's domain and names.
const NOT_THE_SIMULATED_ROBOT: &[&str] = &["sim serve"];
/// `saner train --library` is the library a run writes, and a resumed run must stay on the
/// device it began on to stay exact.
const NOT_TRAINING: &[&str] = &["train", "train-policy"];

impl Key {
    /// Whether the key sets its flag on the command `path` (`sim serve`, `robot`).
    pub fn applies_to(&self, path: &str) -> bool {
        !self.except.contains(&path)
    }

    /// Safety keys combine with their flags to the stricter of the two instead of giving
    /// way to them: a flag may narrow the deployment's limits further, never widen them.
    pub fn combines_with_its_flag(&self) -> bool {
        self.section == "safety"
    }

    /// `section.name`, as errors and `saner config show` write it.
    pub fn dotted(&self) -> String {
        format!("{}.{}", self.section, self.name)
    }
}

fn ip(text: &str) -> Result<(), String> {
    text.parse::<IpAddr>()
        .map(drop)
        .map_err(|e| format!("{text:?}: {e}"))
}

fn socket(text: &str) -> Result<(), String> {
    text.parse::<SocketAddr>()
        .map(drop)
        .map_err(|e| format!("{text:?}: {e} (an address and port, e.g. \"127.0.0.1:8080\")"))
}

fn namespace(text: &str) -> Result<(), String> {
    RosNames::new(text, Vec::new(), &crate::ros2::topics::known_names())
        .map(drop)
        .map_err(|e| e.to_string())
}

fn remap(text: &str) -> Result<(), String> {
    text.parse::<Remap>().map(drop).map_err(|e| e.to_string())
}

fn device(text: &str) -> Result<(), String> {
    DeviceChoice::from_str(text, false).map(drop).map_err(|_| {
        let names: Vec<String> = DeviceChoice::value_variants()
            .iter()
            .filter_map(|v| v.to_possible_value().map(|p| p.get_name().to_owned()))
            .collect();
        format!("{text:?} is not a device; one of {}", names.join(", "))
    })
}

/// Every key the file may hold, by section.
pub const KEYS: &[Key] = &[
    Key {
        section: "ros2",
        name: "domain_id",
        flag: "domain-id",
        kind: Kind::Integer { min: 0, max: 232 },
        except: NOT_THE_SIMULATED_ROBOT,
    },
    Key {
        section: "ros2",
        name: "interfaces",
        flag: "dds-interface",
        kind: Kind::TextList {
            check: ip,
            empty: false,
        },
        except: NOT_THE_SIMULATED_ROBOT,
    },
    Key {
        section: "ros2",
        name: "namespace",
        flag: "namespace",
        kind: Kind::Text(namespace),
        except: NOT_THE_SIMULATED_ROBOT,
    },
    Key {
        section: "ros2",
        name: "remap",
        flag: "remap",
        kind: Kind::TextList {
            check: remap,
            empty: true,
        },
        except: NOT_THE_SIMULATED_ROBOT,
    },
    Key {
        section: "robot",
        name: "urdf",
        flag: "urdf",
        kind: Kind::File,
        except: &[],
    },
    Key {
        section: "robot",
        name: "ik_position_tolerance",
        flag: "ik-position-tolerance",
        kind: Kind::PositiveNumber,
        except: &[],
    },
    Key {
        section: "robot",
        name: "ik_angle_tolerance",
        flag: "ik-angle-tolerance",
        kind: Kind::PositiveNumber,
        except: &[],
    },
    Key {
        section: "safety",
        name: "workspace_min",
        flag: "workspace-min",
        kind: Kind::Point,
        except: &[],
    },
    Key {
        section: "safety",
        name: "workspace_max",
        flag: "workspace-max",
        kind: Kind::Point,
        except: &[],
    },
    Key {
        section: "safety",
        name: "max_step",
        flag: "max-step",
        kind: Kind::Steps,
        except: &[],
    },
    Key {
        section: "agent",
        name: "library",
        flag: "library",
        kind: Kind::Folder,
        except: &["train"],
    },
    Key {
        section: "agent",
        name: "device",
        flag: "device",
        kind: Kind::Text(device),
        except: NOT_TRAINING,
    },
    Key {
        section: "agent",
        name: "http",
        flag: "http",
        kind: Kind::Text(socket),
        except: &[],
    },
    Key {
        section: "agent",
        name: "users",
        flag: "users",
        kind: Kind::NewFile,
        except: &[],
    },
];

/// One key's value, as its flag's arguments (the flag is given once per value).
#[derive(Debug, Clone, PartialEq)]
pub struct Setting {
    pub key: &'static Key,
    pub values: Vec<String>,
}

impl PartialEq for Key {
    fn eq(&self, other: &Self) -> bool {
        self.section == other.section && self.name == other.name
    }
}

/// A settings file, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigFile {
    pub path: PathBuf,
    /// In [`KEYS`]' order.
    pub settings: Vec<Setting>,
}

impl ConfigFile {
    pub fn get(&self, key: &Key) -> Option<&Setting> {
        self.settings.iter().find(|s| s.key == key)
    }
}

/// Reads and checks `path`.
pub fn load(path: &Path) -> Result<ConfigFile, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_owned(),
        source,
    })?;
    parse(path, &text)
}

/// Checks `text`, read from `path` (relative paths in it are taken from `path`'s folder).
pub fn parse(path: &Path, text: &str) -> Result<ConfigFile, ConfigError> {
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| ConfigError::Syntax {
        path: path.to_owned(),
        message: e.to_string().trim_end().to_owned(),
    })?;
    let mut sections: Vec<&str> = KEYS.iter().map(|k| k.section).collect();
    sections.dedup();
    // Absolute, so that a path the file names means the same to a command that changes folder
    // and reads the same in `saner config show`.
    let base = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let base = std::path::absolute(base).unwrap_or_else(|_| base.to_owned());
    let base = base.as_path();
    let mut found: Vec<(&'static Key, &toml::Value)> = Vec::new();
    for (section, body) in &table {
        if !sections.contains(&section.as_str()) && !body.is_table() {
            return Err(ConfigError::OutsideSections {
                path: path.to_owned(),
                key: section.clone(),
                known: sections.join(", "),
            });
        }
        if !sections.contains(&section.as_str()) {
            return Err(ConfigError::UnknownSection {
                path: path.to_owned(),
                section: section.clone(),
                known: sections.join(", "),
            });
        }
        let toml::Value::Table(body) = body else {
            return Err(ConfigError::BadValue {
                path: path.to_owned(),
                key: section.clone(),
                problem: format!("must be a section ([{section}]), found {}", describe(body)),
            });
        };
        for (name, value) in body {
            let Some(key) = KEYS.iter().find(|k| k.section == section && k.name == name) else {
                let known: Vec<&str> = KEYS
                    .iter()
                    .filter(|k| k.section == section)
                    .map(|k| k.name)
                    .collect();
                return Err(ConfigError::UnknownKey {
                    path: path.to_owned(),
                    key: format!("{section}.{name}"),
                    section: section.clone(),
                    known: known.join(", "),
                });
            };
            found.push((key, value));
        }
    }
    found.sort_by_key(|(key, _)| KEYS.iter().position(|k| k == *key));
    let mut settings = Vec::new();
    for (key, value) in found {
        let values = values(key, value, base).map_err(|problem| ConfigError::BadValue {
            path: path.to_owned(),
            key: key.dotted(),
            problem,
        })?;
        settings.push(Setting { key, values });
    }
    let file = ConfigFile {
        path: path.to_owned(),
        settings,
    };
    check_together(&file)?;
    Ok(file)
}

/// The checks that need two keys: the namespace with the remappings, and the safety bounds.
fn check_together(file: &ConfigFile) -> Result<(), ConfigError> {
    let bad = |key: &str, problem: String| ConfigError::BadValue {
        path: file.path.clone(),
        key: key.to_owned(),
        problem,
    };
    let of = |name: &str| KEYS.iter().find(|k| k.name == name).and_then(|k| file.get(k));
    if let Some(remaps) = of("remap") {
        let rules: Vec<Remap> = remaps.values.iter().filter_map(|r| r.parse().ok()).collect();
        let namespace = of("namespace")
            .and_then(|n| n.values.first())
            .map_or("/", String::as_str);
        RosNames::new(namespace, rules, &crate::ros2::topics::known_names())
            .map_err(|e| bad("ros2.remap", e.to_string()))?;
    }
    let mut bounds = SafetyBounds::default();
    let point = |s: &Setting| -> [f64; 3] {
        let v: Vec<f64> = s.values[0].split(',').filter_map(|c| c.parse().ok()).collect();
        std::array::from_fn(|i| v.get(i).copied().unwrap_or(f64::NAN))
    };
    if let Some(min) = of("workspace_min") {
        bounds.workspace.min = point(min);
    }
    if let Some(max) = of("workspace_max") {
        bounds.workspace.max = point(max);
    }
    // The box first, alone, so that its fault is named by its keys.
    SafetyBounds {
        max_step: SafetyBounds::default().max_step,
        ..bounds
    }
    .check()
    .map_err(|e| bad("safety.workspace_min / safety.workspace_max", e.to_string()))?;
    if let Some(steps) = of("max_step") {
        bounds
            .with_steps(steps.values.iter().filter_map(|s| s.parse().ok()))
            .map_err(|e| bad("safety.max_step", e.to_string()))?;
    }
    Ok(())
}

/// `value` as the flag's arguments, or what is wrong with it.
fn values(key: &Key, value: &toml::Value, base: &Path) -> Result<Vec<String>, String> {
    let found = |expected: &str| format!("must be {expected}, found {}", describe(value));
    let number = |v: &toml::Value| match v {
        toml::Value::Float(x) => Some(*x),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    };
    let path_of = |v: &toml::Value, what: &str| -> Result<PathBuf, String> {
        let text = v.as_str().filter(|t| !t.is_empty()).ok_or_else(|| found(what))?;
        Ok(base.join(text))
    };
    match key.kind {
        Kind::Integer { min, max } => match value.as_integer() {
            Some(i) if (min..=max).contains(&i) => Ok(vec![i.to_string()]),
            Some(i) => Err(format!("must be between {min} and {max}, not {i}")),
            None => Err(found(&format!("an integer from {min} to {max}"))),
        },
        Kind::PositiveNumber => match number(value) {
            Some(x) if x.is_finite() && x > 0.0 => Ok(vec![x.to_string()]),
            Some(x) => Err(format!("must be a positive number, not {x}")),
            None => Err(found("a positive number")),
        },
        Kind::Text(check) => {
            let text = value.as_str().ok_or_else(|| found("a string"))?;
            check(text)?;
            Ok(vec![text.to_owned()])
        }
        Kind::TextList { check, empty } => {
            let items = value.as_array().ok_or_else(|| found("a list of strings"))?;
            if items.is_empty() && !empty {
                return Err("must list at least one".to_owned());
            }
            items
                .iter()
                .map(|item| {
                    let text = item.as_str().ok_or_else(|| found("a list of strings"))?;
                    check(text)?;
                    Ok(text.to_owned())
                })
                .collect()
        }
        Kind::File | Kind::Folder | Kind::NewFile => {
            let what = if matches!(key.kind, Kind::Folder) {
                "a folder's path"
            } else {
                "a file's path"
            };
            let path = path_of(value, what)?;
            let missing = match key.kind {
                Kind::File => !path.is_file(),
                Kind::Folder => !path.is_dir(),
                _ => path.is_dir(),
            };
            if missing {
                let kind = if matches!(key.kind, Kind::Folder) {
                    "folder"
                } else {
                    "file"
                };
                return Err(format!("names {}, which is not a {kind}", path.display()));
            }
            let text = path
                .to_str()
                .ok_or_else(|| format!("names {}, which is not UTF-8", path.display()))?;
            Ok(vec![text.to_owned()])
        }
        Kind::Point => {
            let coordinates: Option<Vec<f64>> = value
                .as_array()
                .map(|a| a.iter().map(number).collect())
                .unwrap_or(None);
            match coordinates {
                Some(c) if c.len() == 3 && c.iter().all(|x| x.is_finite()) => {
                    Ok(vec![format!("{},{},{}", c[0], c[1], c[2])])
                }
                _ => Err(found("[x, y, z] in metres")),
            }
        }
        Kind::Steps => {
            let table = value.as_table().ok_or_else(|| {
                found(&format!(
                    "a table of steps by joint ({})",
                    SafetyBounds::STEP_NAMES.join(", ")
                ))
            })?;
            table
                .iter()
                .map(|(joint, step)| {
                    if !SafetyBounds::STEP_NAMES.contains(&joint.as_str()) {
                        return Err(format!(
                            "has no joint {joint:?}; the joints are {}",
                            SafetyBounds::STEP_NAMES.join(", ")
                        ));
                    }
                    match number(step) {
                        Some(x) if x.is_finite() && x > 0.0 => Ok(format!("{joint}={x}")),
                        _ => Err(format!(
                            "{joint} must be a positive number, found {}",
                            describe(step)
                        )),
                    }
                })
                .collect()
        }
    }
}

/// A value's type and, for short ones, the value, for errors.
fn describe(value: &toml::Value) -> String {
    match value {
        toml::Value::String(s) if s.len() <= 40 => format!("the string {s:?}"),
        toml::Value::Integer(i) => format!("the integer {i}"),
        toml::Value::Float(x) => format!("the number {x}"),
        toml::Value::Boolean(b) => format!("the boolean {b}"),
        toml::Value::String(_) => "a long string".to_owned(),
        toml::Value::Array(_) => "a list".to_owned(),
        toml::Value::Table(_) => "a table".to_owned(),
        toml::Value::Datetime(_) => "a date".to_owned(),
    }
}

#[cfg(test)]
mod tests;
