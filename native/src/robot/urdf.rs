//! A URDF reader: links (inertia, collision shapes, colour) and joints (origin, axis, limits).
//!
//! Only what the simulator and the kinematics use is read. The Stretch URDFs from
//! `hello-robot-stretch-urdf` write floats in scientific notation and give fixed joints an
//! all-zero axis; both are accepted.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Why a URDF could not be read.
#[derive(Debug, thiserror::Error)]
pub enum UrdfError {
    #[error("cannot read the URDF {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("the URDF is not well-formed XML: {0}")]
    Xml(#[from] roxmltree::Error),
    #[error("the root element is <{0}>, not <robot>")]
    NotARobot(String),
    #[error("{element}: attribute {attribute} is missing")]
    MissingAttribute {
        element: String,
        attribute: &'static str,
    },
    #[error("{element}: attribute {attribute}=\"{value}\" is not {expected}")]
    BadValue {
        element: String,
        attribute: &'static str,
        value: String,
        expected: &'static str,
    },
    #[error("joint {joint} names the link {link}, which the URDF does not define")]
    UnknownLink { joint: String, link: String },
    #[error("the URDF has no link {0}")]
    NoSuchLink(String),
    #[error("the URDF has no joint {0}")]
    NoSuchJoint(String),
    #[error("link {0} has two parent joints; a URDF must be a tree")]
    NotATree(String),
}

/// A joint's type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    Fixed,
    Revolute,
    Continuous,
    Prismatic,
}

#[derive(Debug, Clone)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    pub parent: String,
    pub child: String,
    /// `parent <- joint frame` at zero joint position.
    pub origin: Isometry3<f64>,
    /// Unit axis in the joint frame (zero for fixed joints).
    pub axis: Vector3<f64>,
    /// `(lower, upper)` in rad or m, when the URDF gives one.
    pub limit: Option<(f64, f64)>,
}

impl Joint {
    /// `parent <- child` at joint position `q` (rad or m).
    pub fn transform(&self, q: f64) -> Isometry3<f64> {
        match self.kind {
            JointKind::Fixed => self.origin,
            JointKind::Revolute | JointKind::Continuous => {
                self.origin * UnitQuaternion::from_scaled_axis(self.axis * q)
            }
            JointKind::Prismatic => self.origin * Translation3::from(self.axis * q),
        }
    }
}

/// A collision shape in the link frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// A mesh file (absolute path) and its scale.
    Mesh {
        path: PathBuf,
        scale: [f64; 3],
    },
    /// Full side lengths.
    Box {
        size: [f64; 3],
    },
    Cylinder {
        radius: f64,
        length: f64,
    },
    Sphere {
        radius: f64,
    },
}

#[derive(Debug, Clone)]
pub struct Collision {
    /// `link <- shape`.
    pub origin: Isometry3<f64>,
    pub shape: Shape,
}

#[derive(Debug, Clone)]
pub struct Inertial {
    /// `link <- centre of mass frame`.
    pub origin: Isometry3<f64>,
    pub mass: f64,
    /// `ixx, iyy, izz, ixy, ixz, iyz` in the centre-of-mass frame.
    pub inertia: [f64; 6],
}

#[derive(Debug, Clone)]
pub struct Link {
    pub name: String,
    pub inertial: Option<Inertial>,
    pub collisions: Vec<Collision>,
    /// The first visual's material colour, RGBA in `[0, 1]`.
    pub rgba: Option<[f64; 4]>,
}

/// A parsed URDF.
#[derive(Debug, Clone)]
pub struct Urdf {
    pub name: String,
    pub links: Vec<Link>,
    pub joints: Vec<Joint>,
    parent_joint: HashMap<String, usize>,
}

impl Urdf {
    /// Reads a URDF file; mesh paths are resolved against its folder.
    pub fn from_file(path: &Path) -> Result<Self, UrdfError> {
        let text = std::fs::read_to_string(path).map_err(|source| UrdfError::Read {
            path: path.to_owned(),
            source,
        })?;
        let folder = path.parent().unwrap_or(Path::new("."));
        Self::parse(&text, folder)
    }

    /// Parses URDF text; relative mesh paths are resolved against `folder`.
    pub fn parse(text: &str, folder: &Path) -> Result<Self, UrdfError> {
        let document = roxmltree::Document::parse(text)?;
        let root = document.root_element();
        if root.tag_name().name() != "robot" {
            return Err(UrdfError::NotARobot(root.tag_name().name().to_owned()));
        }
        let name = root.attribute("name").unwrap_or("robot").to_owned();
        let mut links = Vec::new();
        let mut joints = Vec::new();
        for node in root.children().filter(|n| n.is_element()) {
            match node.tag_name().name() {
                "link" => links.push(parse_link(node, folder)?),
                "joint" => joints.push(parse_joint(node)?),
                _ => {}
            }
        }
        let known: std::collections::HashSet<&str> = links.iter().map(|l| l.name.as_str()).collect();
        let mut parent_joint = HashMap::new();
        for (index, joint) in joints.iter().enumerate() {
            for link in [&joint.parent, &joint.child] {
                if !known.contains(link.as_str()) {
                    return Err(UrdfError::UnknownLink {
                        joint: joint.name.clone(),
                        link: link.clone(),
                    });
                }
            }
            if parent_joint.insert(joint.child.clone(), index).is_some() {
                return Err(UrdfError::NotATree(joint.child.clone()));
            }
        }
        Ok(Self {
            name,
            links,
            joints,
            parent_joint,
        })
    }

    pub fn link(&self, name: &str) -> Result<&Link, UrdfError> {
        self.links
            .iter()
            .find(|l| l.name == name)
            .ok_or_else(|| UrdfError::NoSuchLink(name.to_owned()))
    }

    pub fn joint(&self, name: &str) -> Result<&Joint, UrdfError> {
        self.joints
            .iter()
            .find(|j| j.name == name)
            .ok_or_else(|| UrdfError::NoSuchJoint(name.to_owned()))
    }

    /// The joint whose child is `link`, if any (none for the root).
    pub fn parent_joint(&self, link: &str) -> Option<&Joint> {
        self.parent_joint.get(link).map(|&i| &self.joints[i])
    }

    /// The joints from `root` down to `tip`, in order.
    pub fn chain(&self, root: &str, tip: &str) -> Result<Vec<&Joint>, UrdfError> {
        self.link(root)?;
        self.link(tip)?;
        let mut chain = Vec::new();
        let mut link = tip;
        while link != root {
            let joint = self
                .parent_joint(link)
                .ok_or_else(|| UrdfError::NoSuchLink(format!("{root} (an ancestor of {tip})")))?;
            chain.push(joint);
            link = &joint.parent;
        }
        chain.reverse();
        Ok(chain)
    }

    /// The joints whose parent is `link`.
    pub fn children(&self, link: &str) -> impl Iterator<Item = &Joint> {
        self.joints.iter().filter(move |j| j.parent == link)
    }
}

fn element_name(node: roxmltree::Node<'_, '_>) -> String {
    match node.attribute("name") {
        Some(name) => format!("<{} name=\"{name}\">", node.tag_name().name()),
        None => format!("<{}>", node.tag_name().name()),
    }
}

fn required<'a>(node: roxmltree::Node<'a, '_>, attribute: &'static str) -> Result<&'a str, UrdfError> {
    node.attribute(attribute)
        .ok_or_else(|| UrdfError::MissingAttribute {
            element: element_name(node),
            attribute,
        })
}

fn numbers<const N: usize>(
    node: roxmltree::Node<'_, '_>,
    attribute: &'static str,
    default: [f64; N],
) -> Result<[f64; N], UrdfError> {
    let Some(text) = node.attribute(attribute) else {
        return Ok(default);
    };
    let bad = || UrdfError::BadValue {
        element: element_name(node),
        attribute,
        value: text.to_owned(),
        expected: "a list of finite numbers of the right length",
    };
    let mut out = [0.0; N];
    let mut parts = text.split_whitespace();
    for slot in &mut out {
        let value: f64 = parts.next().ok_or_else(bad)?.parse().map_err(|_| bad())?;
        if !value.is_finite() {
            return Err(bad());
        }
        *slot = value;
    }
    if parts.next().is_some() {
        return Err(bad());
    }
    Ok(out)
}

fn number(node: roxmltree::Node<'_, '_>, attribute: &'static str) -> Result<f64, UrdfError> {
    let [value] = numbers(node, attribute, [f64::NAN])?;
    if value.is_nan() {
        return Err(UrdfError::MissingAttribute {
            element: element_name(node),
            attribute,
        });
    }
    Ok(value)
}

fn child<'a, 'i>(node: roxmltree::Node<'a, 'i>, tag: &str) -> Option<roxmltree::Node<'a, 'i>> {
    node.children().find(|n| n.has_tag_name(tag))
}

/// A URDF `<origin xyz rpy>`: extrinsic roll about x, then pitch about y, then yaw about z.
fn origin(node: roxmltree::Node<'_, '_>) -> Result<Isometry3<f64>, UrdfError> {
    let Some(origin) = child(node, "origin") else {
        return Ok(Isometry3::identity());
    };
    let [x, y, z] = numbers(origin, "xyz", [0.0; 3])?;
    let [roll, pitch, yaw] = numbers(origin, "rpy", [0.0; 3])?;
    Ok(Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    ))
}

fn parse_link(node: roxmltree::Node<'_, '_>, folder: &Path) -> Result<Link, UrdfError> {
    let name = required(node, "name")?.to_owned();
    let inertial = match child(node, "inertial") {
        Some(inertial) => {
            let mass = child(inertial, "mass")
                .map(|m| number(m, "value"))
                .transpose()?
                .unwrap_or(0.0);
            let inertia = match child(inertial, "inertia") {
                Some(i) => [
                    number(i, "ixx")?,
                    number(i, "iyy")?,
                    number(i, "izz")?,
                    numbers(i, "ixy", [0.0])?[0],
                    numbers(i, "ixz", [0.0])?[0],
                    numbers(i, "iyz", [0.0])?[0],
                ],
                None => [0.0; 6],
            };
            Some(Inertial {
                origin: origin(inertial)?,
                mass,
                inertia,
            })
        }
        None => None,
    };
    let mut collisions = Vec::new();
    for collision in node.children().filter(|n| n.has_tag_name("collision")) {
        let Some(geometry) = child(collision, "geometry").and_then(|g| g.children().find(|n| n.is_element()))
        else {
            continue;
        };
        let shape = match geometry.tag_name().name() {
            "mesh" => {
                let file = required(geometry, "filename")?;
                let file = file.strip_prefix("file://").unwrap_or(file);
                let path = Path::new(file);
                let path = if path.is_absolute() {
                    path.to_owned()
                } else {
                    folder.join(path)
                };
                Shape::Mesh {
                    path,
                    scale: numbers(geometry, "scale", [1.0; 3])?,
                }
            }
            "box" => Shape::Box {
                size: numbers(geometry, "size", [f64::NAN; 3])?,
            },
            "cylinder" => Shape::Cylinder {
                radius: number(geometry, "radius")?,
                length: number(geometry, "length")?,
            },
            "sphere" => Shape::Sphere {
                radius: number(geometry, "radius")?,
            },
            _ => continue,
        };
        collisions.push(Collision {
            origin: origin(collision)?,
            shape,
        });
    }
    let rgba = node
        .children()
        .filter(|n| n.has_tag_name("visual"))
        .find_map(|v| child(v, "material").and_then(|m| child(m, "color")))
        .map(|c| numbers(c, "rgba", [0.8, 0.8, 0.8, 1.0]))
        .transpose()?;
    Ok(Link {
        name,
        inertial,
        collisions,
        rgba,
    })
}

fn parse_joint(node: roxmltree::Node<'_, '_>) -> Result<Joint, UrdfError> {
    let name = required(node, "name")?.to_owned();
    let kind_text = required(node, "type")?;
    let kind = match kind_text {
        "fixed" => JointKind::Fixed,
        "revolute" => JointKind::Revolute,
        "continuous" => JointKind::Continuous,
        "prismatic" => JointKind::Prismatic,
        _ => {
            return Err(UrdfError::BadValue {
                element: element_name(node),
                attribute: "type",
                value: kind_text.to_owned(),
                expected: "fixed, revolute, continuous or prismatic",
            });
        }
    };
    let link_of = |tag: &'static str| -> Result<String, UrdfError> {
        let element = child(node, tag).ok_or_else(|| UrdfError::MissingAttribute {
            element: element_name(node),
            attribute: tag,
        })?;
        Ok(required(element, "link")?.to_owned())
    };
    let axis = match (kind, child(node, "axis")) {
        (JointKind::Fixed, _) => Vector3::zeros(),
        (_, Some(axis)) => Vector3::from(numbers(axis, "xyz", [1.0, 0.0, 0.0])?),
        (_, None) => Vector3::x(),
    };
    let axis = if kind == JointKind::Fixed {
        axis
    } else {
        axis.try_normalize(1e-9).ok_or_else(|| UrdfError::BadValue {
            element: element_name(node),
            attribute: "axis",
            value: format!("{} {} {}", axis.x, axis.y, axis.z),
            expected: "a non-zero vector",
        })?
    };
    let limit = match (kind, child(node, "limit")) {
        (JointKind::Revolute | JointKind::Prismatic, Some(limit)) => Some((
            numbers(limit, "lower", [0.0])?[0],
            numbers(limit, "upper", [0.0])?[0],
        )),
        _ => None,
    };
    Ok(Joint {
        name,
        kind,
        parent: link_of("parent")?,
        child: link_of("child")?,
        origin: origin(node)?,
        axis,
        limit,
    })
}

/// Environment variable naming the Stretch URDF; the scripts point it at the SE3 dex-wrist +
/// SG3 gripper model that `scripts/setup` unpacks.
pub const URDF_VARIABLE: &str = "SANER_STRETCH_URDF";

/// The URDF to load: the one given, else `$SANER_STRETCH_URDF`, else the set-up scripts'
/// folder in this checkout.
pub fn urdf_path(given: Option<&std::path::Path>) -> PathBuf {
    if let Some(path) = given {
        return path.to_owned();
    }
    if let Some(path) = std::env::var_os(URDF_VARIABLE) {
        return PathBuf::from(path);
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../.deps/python/stretch_urdf/SE3/stretch_description_SE3_eoa_wrist_dw3_tool_sg3.urdf")
}

/// Read the robot's URDF, with an error that says where it looked and how to get it.
pub fn load_urdf(given: Option<&std::path::Path>) -> anyhow::Result<Urdf> {
    let path = urdf_path(given);
    if !path.is_file() {
        anyhow::bail!(
            "no Stretch URDF at {}: run ./scripts/setup (it unpacks hello-robot-stretch-urdf), set {URDF_VARIABLE}, or pass --urdf",
            path.display()
        );
    }
    Ok(Urdf::from_file(&path)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_LINKS: &str = r#"<robot name="t">
        <link name="a"><visual><material name="m"><color rgba="1 0 0 1"/></material></visual></link>
        <link name="b"><collision><origin xyz="0 0 0.1"/><geometry><box size="0.1 0.2 0.3"/></geometry></collision></link>
        <joint name="j" type="prismatic"><parent link="a"/><child link="b"/>
          <origin xyz="1 0 0" rpy="0 0 1.5707963267948966"/><axis xyz="0 0 2"/><limit lower="0" upper="0.5E0"/></joint>
      </robot>"#;

    #[test]
    fn reads_links_joints_and_transforms() {
        let urdf = Urdf::parse(TWO_LINKS, Path::new("/m")).unwrap();
        let joint = urdf.joint("j").unwrap();
        assert_eq!(joint.kind, JointKind::Prismatic);
        assert_eq!(joint.limit, Some((0.0, 0.5)));
        assert!(
            (joint.axis - Vector3::z()).norm() < 1e-12,
            "the axis is normalised"
        );
        let p = joint.transform(0.25) * nalgebra::Point3::new(1.0, 0.0, 0.0);
        // Yaw by 90 degrees turns x into y; then the joint's offset and its travel along z.
        assert!((p.coords - Vector3::new(1.0, 1.0, 0.25)).norm() < 1e-9, "{p}");
        assert_eq!(urdf.link("a").unwrap().rgba, Some([1.0, 0.0, 0.0, 1.0]));
        assert_eq!(
            urdf.link("b").unwrap().collisions[0].shape,
            Shape::Box {
                size: [0.1, 0.2, 0.3]
            }
        );
        assert_eq!(urdf.chain("a", "b").unwrap().len(), 1);
    }

    #[test]
    fn bad_input_gets_a_clear_error() {
        let unknown = TWO_LINKS.replace(r#"<child link="b"/>"#, r#"<child link="c"/>"#);
        assert!(matches!(
            Urdf::parse(&unknown, Path::new(".")),
            Err(UrdfError::UnknownLink { .. })
        ));
        let nan = TWO_LINKS.replace(r#"xyz="1 0 0""#, r#"xyz="1 nan 0""#);
        let error = Urdf::parse(&nan, Path::new(".")).unwrap_err().to_string();
        assert!(error.contains("xyz") && error.contains("finite"), "{error}");
        assert!(matches!(
            Urdf::parse("<robot>", Path::new(".")),
            Err(UrdfError::Xml(_))
        ));
        assert!(matches!(
            Urdf::parse("<mujoco/>", Path::new(".")),
            Err(UrdfError::NotARobot(_))
        ));
    }
}
