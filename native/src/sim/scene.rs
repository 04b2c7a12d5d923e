//! The simulated kitchen in one place: every size, mass and colour, and the MJCF model built
//! from it and the robot's URDF.
//!
//! Kept whole: every size, mass and colour sits beside the MJCF that uses it.
//!
//! Frames: the world is the robot's `base_link` (the base never moves, as in the paper), so
//! every pose the simulator reports is already in the frame the policy and the IK use. The
//! arm reaches toward -y (the robot's right) and the lift raises it along +z. The robot is
//! parked in front of whatever a task needs; a setting moves the kitchen along the counter
//! (x) instead of moving the robot, which is the same thing seen from the base.
//!
//! Sizes are those of real objects: a 0.90 m kitchen counter; a 500 ml water bottle (6.5 cm
//! across, 21 cm tall, half full: 0.27 kg with its centre of mass 6.5 cm above the bottom); a
//! bar-sink basin 40 x 28 cm, 12 cm deep; toaster ovens about 42-50 cm wide with a 19-22 cm
//! bottom-hinged door.

use crate::robot::urdf::{JointKind, Shape, Urdf};
use nalgebra::{Isometry3, UnitQuaternion};
use std::fmt::Write as _;

/// Height of the counter top above the floor.
pub const COUNTER_TOP: f64 = 0.90;
/// The counter's front edge (nearest the robot) and back edge, in y.
pub const COUNTER_FRONT: f64 = -0.42;
pub const COUNTER_BACK: f64 = -1.10;
/// The counter's extent along x in the kitchen's own frame.
pub const COUNTER_X: (f64, f64) = (-1.0, 1.3);
const COUNTER_THICKNESS: f64 = 0.04;

/// Collision bits: robot geoms touch the kitchen but not each other (the SG3 fingers cross
/// when closed on nothing, and the telescoping arm's boxes overlap by design).
const ROBOT_CONTYPE: u32 = 1;
const ROBOT_CONAFFINITY: u32 = 0;
const KITCHEN_CONTYPE: u32 = 3;
const KITCHEN_CONAFFINITY: u32 = 3;

/// Geom groups: what the head camera sees. The robot's head, mast and base are around the
/// camera, not in its view, and a ray starting inside the camera's own box would hit it.
pub const GROUP_KITCHEN: usize = 0;
pub const GROUP_ROBOT_HIDDEN: usize = 1;
pub const GROUP_ROBOT_VISIBLE: usize = 2;

/// Links whose "collision" mesh in the Stretch URDF is the full visual mesh of a marker or a
/// small board (ArUco tags, the IMU, the microphone array): detail the simulation does not
/// need, at tens of thousands of triangles each.
const SKIPPED_LINK_PREFIXES: [&str; 3] = ["link_aruco", "base_imu", "respeaker"];

/// Links the head camera can see: the telescoping arm, the wrist and the gripper. The lift
/// carriage and the arm's root segment (l4) sit right below the camera, and the URDF's
/// collision boxes for them are the carriage's bounding boxes, cable chain and all: drawn,
/// they would fill half of every frame with a box the real camera sees only at its edge.
const VISIBLE_LINK_PREFIXES: [&str; 6] = [
    "link_arm_l0",
    "link_arm_l1",
    "link_arm_l2",
    "link_arm_l3",
    "link_wrist",
    "link_gripper",
];

/// The sink basin.
#[derive(Debug, Clone, PartialEq)]
pub struct Sink {
    /// Centre of the basin opening, (x, y) in the kitchen frame.
    pub centre: [f64; 2],
    /// Inner size (x, y).
    pub inner: [f64; 2],
    pub depth: f64,
}

impl Sink {
    pub const STANDARD: Sink = Sink {
        centre: [0.0, -0.80],
        inner: [0.40, 0.28],
        depth: 0.10,
    };

    pub fn floor_z(&self) -> f64 {
        COUNTER_TOP - self.depth
    }
}

/// A toaster oven on the counter, its door facing the robot and hinged at the bottom.
#[derive(Debug, Clone, PartialEq)]
pub struct Oven {
    pub name: &'static str,
    /// Centre of the front face's bottom edge (the hinge line), kitchen frame.
    pub front_bottom: [f64; 3],
    /// Outer width (x), depth (y), height (z) of the body.
    pub size: [f64; 3],
    pub door_height: f64,
    pub body_rgba: [f64; 4],
    pub door_rgba: [f64; 4],
    /// How far the door opens, rad; 0 is closed.
    pub door_range: f64,
    /// The door's angle at the start of an episode.
    pub door_angle: f64,
}

/// How far the handle bar stands off the door, and how far below the door's top edge it is.
pub const HANDLE_STANDOFF: f64 = 0.035;
pub const HANDLE_BELOW_TOP: f64 = 0.02;
pub const HANDLE_RADIUS: f64 = 0.008;
const DOOR_THICKNESS: f64 = 0.015;
const DOOR_MASS: f64 = 0.45;
const DOOR_COM_BEHIND_HINGE: f64 = 0.008;

impl Oven {
    /// The first training oven: a black 42 cm toaster oven.
    pub fn black(front_bottom: [f64; 3]) -> Self {
        Oven {
            name: "black toaster oven",
            front_bottom,
            size: [0.42, 0.32, 0.25],
            door_height: 0.19,
            body_rgba: [0.12, 0.12, 0.13, 1.0],
            door_rgba: [0.25, 0.22, 0.20, 1.0],
            door_range: 1.3,
            door_angle: 0.0,
        }
    }

    /// The second training oven: a brushed-steel 46 cm one.
    pub fn steel(front_bottom: [f64; 3]) -> Self {
        Oven {
            name: "steel toaster oven",
            size: [0.46, 0.34, 0.26],
            door_height: 0.20,
            body_rgba: [0.62, 0.63, 0.65, 1.0],
            door_rgba: [0.30, 0.30, 0.32, 1.0],
            ..Oven::black(front_bottom)
        }
    }

    /// The unseen oven of the out-of-distribution settings: red, 50 cm, a taller door.
    pub fn red(front_bottom: [f64; 3]) -> Self {
        Oven {
            name: "red toaster oven (unseen)",
            size: [0.50, 0.36, 0.28],
            door_height: 0.22,
            body_rgba: [0.70, 0.10, 0.08, 1.0],
            door_rgba: [0.20, 0.12, 0.12, 1.0],
            ..Oven::black(front_bottom)
        }
    }

    /// Where the handle bar's axis is with the door at `angle`, in the kitchen frame.
    pub fn handle_at(&self, angle: f64) -> [f64; 3] {
        let (along, up) = (
            DOOR_THICKNESS + HANDLE_STANDOFF,
            self.door_height - HANDLE_BELOW_TOP,
        );
        // The door opens toward the robot (+y) and down: its top edge turns about the hinge.
        let y = along * angle.cos() + up * angle.sin();
        let z = -along * angle.sin() + up * angle.cos();
        let [x, y0, z0] = self.front_bottom;
        [x, y0 + y, z0 + z]
    }
}

/// The bottle.
#[derive(Debug, Clone, PartialEq)]
pub struct Bottle {
    /// Centre of its bottom, kitchen frame.
    pub base: [f64; 3],
    pub rgba: [f64; 4],
}

pub const BOTTLE_RADIUS: f64 = 0.0325;
pub const BOTTLE_HEIGHT: f64 = 0.21;
const BOTTLE_MASS: f64 = 0.27;
const BOTTLE_COM_HEIGHT: f64 = 0.065;

/// An object that is in the way or in view but not part of the task.
#[derive(Debug, Clone, PartialEq)]
pub struct Distractor {
    pub name: &'static str,
    pub shape: DistractorShape,
    /// Centre of its bottom, kitchen frame.
    pub base: [f64; 3],
    pub rgba: [f64; 4],
    pub mass: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub enum DistractorShape {
    /// Full sizes.
    Box([f64; 3]),
    Cylinder {
        radius: f64,
        height: f64,
    },
}

impl Distractor {
    pub fn mug(base: [f64; 3]) -> Self {
        let shape = DistractorShape::Cylinder {
            radius: 0.041,
            height: 0.095,
        };
        Distractor {
            name: "mug",
            shape,
            base,
            rgba: [0.93, 0.90, 0.82, 1.0],
            mass: 0.30,
        }
    }
    pub fn cereal_box(base: [f64; 3]) -> Self {
        let shape = DistractorShape::Box([0.19, 0.07, 0.28]);
        Distractor {
            name: "cereal box",
            shape,
            base,
            rgba: [0.95, 0.70, 0.10, 1.0],
            mass: 0.40,
        }
    }
    pub fn sponge(base: [f64; 3]) -> Self {
        let shape = DistractorShape::Box([0.11, 0.07, 0.03]);
        Distractor {
            name: "sponge",
            shape,
            base,
            rgba: [0.30, 0.75, 0.25, 1.0],
            mass: 0.02,
        }
    }
    pub fn can(base: [f64; 3]) -> Self {
        let shape = DistractorShape::Cylinder {
            radius: 0.033,
            height: 0.122,
        };
        Distractor {
            name: "soda can",
            shape,
            base,
            rgba: [0.80, 0.05, 0.10, 1.0],
            mass: 0.35,
        }
    }
    /// A cutting board: lifts whatever stands on it by its thickness.
    pub fn board(base: [f64; 3]) -> Self {
        let shape = DistractorShape::Box([0.25, 0.18, 0.03]);
        Distractor {
            name: "cutting board",
            shape,
            base,
            rgba: [0.72, 0.52, 0.30, 1.0],
            mass: 0.6,
        }
    }
}

/// Everything in the kitchen for one setting.
#[derive(Debug, Clone, PartialEq)]
pub struct Kitchen {
    /// Where the kitchen frame sits in the base frame: a shift along the counter (x) and
    /// toward or away from the robot (y).
    pub offset: [f64; 2],
    pub sink: Sink,
    pub oven: Oven,
    pub bottle: Option<Bottle>,
    pub distractors: Vec<Distractor>,
}

impl Kitchen {
    /// A point in the kitchen frame, in the base frame.
    pub fn to_base(&self, p: [f64; 3]) -> [f64; 3] {
        [p[0] + self.offset[0], p[1] + self.offset[1], p[2]]
    }

    /// The centre of the sink basin's floor, in the base frame.
    pub fn sink_floor_centre(&self) -> [f64; 3] {
        let sink = &self.sink;
        self.to_base([sink.centre[0], sink.centre[1], sink.floor_z()])
    }
}

fn fmt3(v: [f64; 3]) -> String {
    format!("{} {} {}", v[0], v[1], v[2])
}

fn fmt4(v: [f64; 4]) -> String {
    format!("{} {} {} {}", v[0], v[1], v[2], v[3])
}

fn quat_wxyz(q: &UnitQuaternion<f64>) -> String {
    format!("{} {} {} {}", q.w, q.i, q.j, q.k)
}

fn pose_attributes(pose: &Isometry3<f64>) -> String {
    format!(
        "pos=\"{}\" quat=\"{}\"",
        fmt3(pose.translation.vector.into()),
        quat_wxyz(&pose.rotation)
    )
}

/// Per-actuator settings: position servos stiff enough to hold a half-full bottle still, with
/// gravity compensation doing what Stretch's motor controllers do for the lift and arm.
struct Servo {
    kp: f64,
    kv: f64,
    force: f64,
}

const LIFT: Servo = Servo {
    kp: 4000.0,
    kv: 400.0,
    force: 400.0,
};
const ARM: Servo = Servo {
    kp: 4000.0,
    kv: 400.0,
    force: 400.0,
};
const WRIST: Servo = Servo {
    kp: 60.0,
    kv: 4.0,
    force: 20.0,
};
/// The gripper's motor: stiff, as the SG3's Dynamixel is, and at most 6 N m, a few newtons at
/// the finger pads when closed on a bottle (enough to hold it by friction).
const GRIPPER: Servo = Servo {
    kp: 300.0,
    kv: 3.0,
    force: 6.0,
};
/// Stiffness of the fingers between the motor and the pads, N m/rad. The SG3's fingers are
/// compliant: squeezing an object, the motor turns on past where the pads stop, and the driver
/// reports the motor's angle as `joint_gripper_finger_left`. Rigid fingers stop the reading
/// at the contact angle instead, and a learned policy, which asks for the gripper reading of
/// its demonstrations' next keyframe (as the original system did), then asks for no squeeze
/// at all: with rigid fingers the scripted expert itself, replayed with its recorded closed
/// reading, only ever reached a partial grasp (0.2) on the bottle tasks and 0 on opening the
/// oven (`saner sim eval --policy expert`, 2026-12-20). With the motor stiff and the fingers
/// soft, asking for the recorded reading keeps kp / (kp + k) of the demonstrated squeeze (5/6
/// here; the reading on a bottle is about 0.04 rad, on the oven's handle -0.09). A softer pair
/// (kp 100, k 20) let the oven's handle push the open fingers back far enough that the motion's
/// "stopped" rule ended the approach 2 cm short.
pub const FINGER_STIFFNESS: f64 = 60.0;
const HEAD: Servo = Servo {
    kp: 40.0,
    kv: 2.0,
    force: 10.0,
};

/// The SG3 gripper's usable finger range in the simulation, rad. The SE3 URDF gives the
/// finger joints 0..0 (the real limit lives in the driver); Stretch 2's URDF has +-0.6, and
/// below about -0.25 the SG3 fingertips pass through each other.
pub const FINGER_RANGE: (f64, f64) = (-0.25, 0.6);

/// The MJCF model of the robot (from its URDF) in the kitchen.
pub fn mjcf(urdf: &Urdf, kitchen: &Kitchen) -> Result<String, crate::robot::urdf::UrdfError> {
    let mut assets = String::new();
    let mut bodies = String::new();
    robot_body(
        urdf,
        "base_link",
        &Isometry3::identity(),
        &mut assets,
        &mut bodies,
        2,
    )?;
    let kitchen_xml = kitchen_bodies(kitchen);
    let servo = |name: &str, target: &str, s: &Servo, range: (f64, f64)| {
        format!(
            "    <position name=\"{name}\" {target} kp=\"{}\" kv=\"{}\" ctrlrange=\"{} {}\" forcerange=\"-{f} {f}\"/>\n",
            s.kp,
            s.kv,
            range.0,
            range.1,
            f = s.force
        )
    };
    let limit = |joint: &str| urdf.joint(joint).ok().and_then(|j| j.limit).unwrap_or((0.0, 0.0));
    let lift = limit("joint_lift");
    let arm_segment = limit("joint_arm_l0");
    let mut actuators = String::new();
    actuators += &servo("lift", "joint=\"joint_lift\"", &LIFT, lift);
    actuators += &servo(
        "arm",
        "tendon=\"arm_extension\"",
        &ARM,
        (0.0, 4.0 * arm_segment.1),
    );
    for (name, joint) in [
        ("wrist_yaw", "joint_wrist_yaw"),
        ("wrist_pitch", "joint_wrist_pitch"),
        ("wrist_roll", "joint_wrist_roll"),
    ] {
        actuators += &servo(name, &format!("joint=\"{joint}\""), &WRIST, limit(joint));
    }
    actuators += &servo("gripper", "joint=\"joint_gripper_motor\"", &GRIPPER, FINGER_RANGE);
    actuators += &servo(
        "head_pan",
        "joint=\"joint_head_pan\"",
        &HEAD,
        limit("joint_head_pan"),
    );
    actuators += &servo(
        "head_tilt",
        "joint=\"joint_head_tilt\"",
        &HEAD,
        limit("joint_head_tilt"),
    );

    let (motor_lo, motor_hi) = FINGER_RANGE;
    Ok(format!(
        r#"<mujoco model="saner stretch kitchen">
  <compiler angle="radian" inertiafromgeom="auto" boundmass="0.001" boundinertia="1e-6" balanceinertia="true" fusestatic="false"/>
  <option timestep="0.002" cone="elliptic" impratio="10" integrator="implicitfast" iterations="60"/>
  <size memory="64M"/>
  <default>
    <geom solref="0.004 1" solimp="0.95 0.99 0.001" friction="1 0.01 0.001"/>
    <joint armature="0.01" damping="1"/>
  </default>
  <asset>
{assets}  </asset>
  <worldbody>
    <light pos="0 -0.6 2.5" dir="0 0 -1"/>
{bodies}{kitchen_xml}    <!-- The gripper's motor, coupled to the fingers only through the finger_compliance
         tendon's spring: its angle is the driver's reading; its reaction on the wrist is
         left out. -->
    <body name="gripper_motor">
      <inertial pos="0 0 0" mass="0.001" diaginertia="1e-6 1e-6 1e-6"/>
      <joint name="joint_gripper_motor" type="hinge" axis="0 0 1" range="{motor_lo} {motor_hi}" limited="true" damping="0.5"/>
    </body>
  </worldbody>
  <tendon>
    <fixed name="finger_compliance" stiffness="{FINGER_STIFFNESS}" springlength="0" damping="0.2">
      <joint joint="joint_gripper_finger_left" coef="1"/><joint joint="joint_gripper_motor" coef="-1"/>
    </fixed>
    <fixed name="arm_extension">
      <joint joint="joint_arm_l0" coef="1"/><joint joint="joint_arm_l1" coef="1"/>
      <joint joint="joint_arm_l2" coef="1"/><joint joint="joint_arm_l3" coef="1"/>
    </fixed>
  </tendon>
  <equality>
    <joint joint1="joint_arm_l1" joint2="joint_arm_l0" polycoef="0 1 0 0 0" solref="0.004 1"/>
    <joint joint1="joint_arm_l2" joint2="joint_arm_l0" polycoef="0 1 0 0 0" solref="0.004 1"/>
    <joint joint1="joint_arm_l3" joint2="joint_arm_l0" polycoef="0 1 0 0 0" solref="0.004 1"/>
    <joint joint1="joint_gripper_finger_right" joint2="joint_gripper_finger_left" polycoef="0 1 0 0 0" solref="0.004 1"/>
  </equality>
  <actuator>
{actuators}  </actuator>
</mujoco>
"#
    ))
}

fn robot_body(
    urdf: &Urdf,
    link_name: &str,
    pose: &Isometry3<f64>,
    assets: &mut String,
    out: &mut String,
    depth: usize,
) -> Result<(), crate::robot::urdf::UrdfError> {
    let indent = "  ".repeat(depth);
    let link = urdf.link(link_name)?;
    let _ = writeln!(
        out,
        "{indent}<body name=\"{link_name}\" {} gravcomp=\"1\">",
        pose_attributes(pose)
    );
    if let Some(joint) = urdf.parent_joint(link_name) {
        let axis = fmt3(joint.axis.into());
        let range = if joint.name.starts_with("joint_gripper_finger") {
            Some(FINGER_RANGE)
        } else {
            joint.limit
        };
        let range = range
            .map(|(lo, hi)| format!(" range=\"{lo} {hi}\" limited=\"true\""))
            .unwrap_or_default();
        let kind = match joint.kind {
            JointKind::Revolute => Some("hinge"),
            JointKind::Prismatic => Some("slide"),
            // The wheels: the base stays still in every task, so they are welded.
            JointKind::Continuous | JointKind::Fixed => None,
        };
        if let Some(kind) = kind {
            let _ = writeln!(
                out,
                "{indent}  <joint name=\"{}\" type=\"{kind}\" axis=\"{axis}\"{range}/>",
                joint.name
            );
        }
    }
    if let Some(inertial) = &link.inertial
        && inertial.mass > 0.0
    {
        // MJCF takes a full inertia only in the body's axes, so the URDF's tensor (given in
        // the rotated inertial frame) is turned into them: I_body = R I R^T.
        let [ixx, iyy, izz, ixy, ixz, iyz] = inertial.inertia;
        let local = nalgebra::Matrix3::new(ixx, ixy, ixz, ixy, iyy, iyz, ixz, iyz, izz);
        let r = inertial.origin.rotation.to_rotation_matrix();
        let i = r.matrix() * local * r.matrix().transpose();
        // Some links of the Stretch URDF (the ArUco tags) have tensors with a negative
        // eigenvalue, which MuJoCo refuses: clamp the principal moments to be positive.
        let eigen = i.symmetric_eigen();
        let moments = eigen.eigenvalues.map(|v| v.max(1e-7));
        let i =
            eigen.eigenvectors * nalgebra::Matrix3::from_diagonal(&moments) * eigen.eigenvectors.transpose();
        let _ = writeln!(
            out,
            "{indent}  <inertial pos=\"{}\" mass=\"{}\" fullinertia=\"{} {} {} {} {} {}\"/>",
            fmt3(inertial.origin.translation.vector.into()),
            inertial.mass,
            i[(0, 0)],
            i[(1, 1)],
            i[(2, 2)],
            i[(0, 1)],
            i[(0, 2)],
            i[(1, 2)]
        );
    }
    let skipped = SKIPPED_LINK_PREFIXES.iter().any(|p| link_name.starts_with(p));
    let visible = VISIBLE_LINK_PREFIXES.iter().any(|p| link_name.starts_with(p));
    let group = if visible {
        GROUP_ROBOT_VISIBLE
    } else {
        GROUP_ROBOT_HIDDEN
    };
    let rgba = link.rgba.unwrap_or([0.79, 0.82, 0.93, 1.0]);
    let fingertip = link_name.starts_with("link_gripper_fingertip");
    // Rubber pads grip better than the painted links.
    let friction = if fingertip {
        " friction=\"1.5 0.02 0.001\""
    } else {
        ""
    };
    for (index, collision) in link.collisions.iter().enumerate().filter(|_| !skipped) {
        let placement = pose_attributes(&collision.origin);
        let common = format!(
            "{placement} rgba=\"{}\" group=\"{group}\" contype=\"{ROBOT_CONTYPE}\" conaffinity=\"{ROBOT_CONAFFINITY}\"{friction}",
            fmt4(rgba)
        );
        let geom = match &collision.shape {
            Shape::Mesh { path, scale } => {
                let mesh = format!("{link_name}_{index}");
                let _ = writeln!(
                    assets,
                    "    <mesh name=\"{mesh}\" file=\"{}\" scale=\"{}\"/>",
                    path.display(),
                    fmt3(*scale)
                );
                format!("<geom name=\"{mesh}\" type=\"mesh\" mesh=\"{mesh}\" {common}/>")
            }
            Shape::Box { size } => format!(
                "<geom name=\"{link_name}_{index}\" type=\"box\" size=\"{}\" {common}/>",
                fmt3([size[0] / 2.0, size[1] / 2.0, size[2] / 2.0])
            ),
            Shape::Cylinder { radius, length } => format!(
                "<geom name=\"{link_name}_{index}\" type=\"cylinder\" size=\"{radius} {}\" {common}/>",
                length / 2.0
            ),
            Shape::Sphere { radius } => {
                format!("<geom name=\"{link_name}_{index}\" type=\"sphere\" size=\"{radius}\" {common}/>")
            }
        };
        let _ = writeln!(out, "{indent}  {geom}");
    }
    for joint in urdf.children(link_name) {
        robot_body(urdf, &joint.child, &joint.origin, assets, out, depth + 1)?;
    }
    let _ = writeln!(out, "{indent}</body>");
    Ok(())
}

fn static_box(out: &mut String, name: &str, centre: [f64; 3], half: [f64; 3], rgba: [f64; 4]) {
    let _ = writeln!(
        out,
        "    <geom name=\"{name}\" type=\"box\" pos=\"{}\" size=\"{}\" rgba=\"{}\" group=\"{GROUP_KITCHEN}\" contype=\"{KITCHEN_CONTYPE}\" conaffinity=\"{KITCHEN_CONAFFINITY}\"/>",
        fmt3(centre),
        fmt3(half),
        fmt4(rgba)
    );
}

const COUNTER_RGBA: [f64; 4] = [0.85, 0.83, 0.78, 1.0];
const CABINET_RGBA: [f64; 4] = [0.45, 0.33, 0.22, 1.0];
const STEEL_RGBA: [f64; 4] = [0.70, 0.72, 0.75, 1.0];

fn kitchen_bodies(kitchen: &Kitchen) -> String {
    let mut out = String::new();
    let at = |p: [f64; 3]| kitchen.to_base(p);
    let _ = writeln!(
        out,
        "    <geom name=\"floor\" type=\"plane\" size=\"4 4 0.1\" rgba=\"0.55 0.55 0.52 1\" group=\"{GROUP_KITCHEN}\" contype=\"{KITCHEN_CONTYPE}\" conaffinity=\"{KITCHEN_CONAFFINITY}\"/>"
    );
    // The counter top, as four slabs around the sink's cut-out.
    let sink = &kitchen.sink;
    let (sx0, sx1) = (
        sink.centre[0] - sink.inner[0] / 2.0,
        sink.centre[0] + sink.inner[0] / 2.0,
    );
    let (sy0, sy1) = (
        sink.centre[1] - sink.inner[1] / 2.0,
        sink.centre[1] + sink.inner[1] / 2.0,
    );
    let z = COUNTER_TOP - COUNTER_THICKNESS / 2.0;
    let h = COUNTER_THICKNESS / 2.0;
    let (x0, x1) = COUNTER_X;
    let (front, back) = (COUNTER_FRONT, COUNTER_BACK);
    let slab = |out: &mut String, name: &str, xa: f64, xb: f64, ya: f64, yb: f64| {
        static_box(
            out,
            name,
            at([(xa + xb) / 2.0, (ya + yb) / 2.0, z]),
            [(xb - xa) / 2.0, (yb - ya).abs() / 2.0, h],
            COUNTER_RGBA,
        );
    };
    slab(&mut out, "counter_left", x0, sx0, front, back);
    slab(&mut out, "counter_right", sx1, x1, front, back);
    slab(&mut out, "counter_front", sx0, sx1, front, sy1);
    slab(&mut out, "counter_back", sx0, sx1, sy0, back);
    // The cabinet under the counter and the wall behind it.
    let cabinet_top = sink.floor_z() - 0.02;
    static_box(
        &mut out,
        "cabinet",
        at([(x0 + x1) / 2.0, (front + back) / 2.0 - 0.02, cabinet_top / 2.0]),
        [
            (x1 - x0) / 2.0,
            (front - back).abs() / 2.0 - 0.02,
            cabinet_top / 2.0,
        ],
        CABINET_RGBA,
    );
    static_box(
        &mut out,
        "wall",
        at([(x0 + x1) / 2.0, back - 0.01, 0.8]),
        [(x1 - x0) / 2.0, 0.01, 0.8],
        COUNTER_RGBA,
    );
    // The basin: a floor and four walls below the cut-out.
    let wall = 0.01;
    let floor = sink.floor_z();
    let mid = (COUNTER_TOP + floor) / 2.0;
    let [cx, cy] = sink.centre;
    let [ix, iy] = sink.inner;
    static_box(
        &mut out,
        "sink_floor",
        at([cx, cy, floor - wall / 2.0]),
        [ix / 2.0, iy / 2.0, wall / 2.0],
        STEEL_RGBA,
    );
    let half_depth = sink.depth / 2.0;
    static_box(
        &mut out,
        "sink_wall_near",
        at([cx, cy + iy / 2.0 + wall / 2.0, mid]),
        [ix / 2.0 + wall, wall / 2.0, half_depth],
        STEEL_RGBA,
    );
    static_box(
        &mut out,
        "sink_wall_far",
        at([cx, cy - iy / 2.0 - wall / 2.0, mid]),
        [ix / 2.0 + wall, wall / 2.0, half_depth],
        STEEL_RGBA,
    );
    static_box(
        &mut out,
        "sink_wall_left",
        at([cx - ix / 2.0 - wall / 2.0, cy, mid]),
        [wall / 2.0, iy / 2.0, half_depth],
        STEEL_RGBA,
    );
    static_box(
        &mut out,
        "sink_wall_right",
        at([cx + ix / 2.0 + wall / 2.0, cy, mid]),
        [wall / 2.0, iy / 2.0, half_depth],
        STEEL_RGBA,
    );

    oven_bodies(&mut out, kitchen);

    if let Some(bottle) = &kitchen.bottle {
        let base = at(bottle.base);
        let _ = writeln!(out, "    <body name=\"bottle\" pos=\"{}\">", fmt3(base));
        let _ = writeln!(out, "      <freejoint name=\"bottle\"/>");
        // Water fills the lower half, so the centre of mass sits low; the inertia is that of
        // a solid cylinder of the same mass, close enough for a slow pick and place.
        let ixx = BOTTLE_MASS * (3.0 * BOTTLE_RADIUS.powi(2) + BOTTLE_HEIGHT.powi(2)) / 12.0;
        let izz = BOTTLE_MASS * BOTTLE_RADIUS.powi(2) / 2.0;
        let _ = writeln!(
            out,
            "      <inertial pos=\"0 0 {BOTTLE_COM_HEIGHT}\" mass=\"{BOTTLE_MASS}\" diaginertia=\"{ixx} {ixx} {izz}\"/>"
        );
        let body_height = BOTTLE_HEIGHT - 0.025;
        let _ = writeln!(
            out,
            "      <geom name=\"bottle\" type=\"cylinder\" pos=\"0 0 {}\" size=\"{BOTTLE_RADIUS} {}\" rgba=\"{}\" condim=\"4\" group=\"{GROUP_KITCHEN}\" contype=\"{KITCHEN_CONTYPE}\" conaffinity=\"{KITCHEN_CONAFFINITY}\"/>",
            body_height / 2.0,
            body_height / 2.0,
            fmt4(bottle.rgba)
        );
        let _ = writeln!(
            out,
            "      <geom name=\"bottle_cap\" type=\"cylinder\" pos=\"0 0 {}\" size=\"0.014 0.0125\" rgba=\"0.95 0.95 0.95 1\" condim=\"4\" group=\"{GROUP_KITCHEN}\" contype=\"{KITCHEN_CONTYPE}\" conaffinity=\"{KITCHEN_CONAFFINITY}\"/>",
            body_height + 0.0125
        );
        let _ = writeln!(out, "    </body>");
    }
    for (index, distractor) in kitchen.distractors.iter().enumerate() {
        let (geom, half_height) = match distractor.shape {
            DistractorShape::Box([x, y, z]) => (
                format!("type=\"box\" size=\"{} {} {}\"", x / 2.0, y / 2.0, z / 2.0),
                z / 2.0,
            ),
            DistractorShape::Cylinder { radius, height } => (
                format!("type=\"cylinder\" size=\"{radius} {}\"", height / 2.0),
                height / 2.0,
            ),
        };
        let base = at(distractor.base);
        let _ = writeln!(
            out,
            "    <body name=\"distractor_{index}\" pos=\"{}\">\n      <freejoint/>\n      <geom name=\"distractor_{index}\" {geom} pos=\"0 0 {half_height}\" mass=\"{}\" rgba=\"{}\" condim=\"4\" group=\"{GROUP_KITCHEN}\" contype=\"{KITCHEN_CONTYPE}\" conaffinity=\"{KITCHEN_CONAFFINITY}\"/>\n    </body>",
            fmt3(base),
            distractor.mass,
            fmt4(distractor.rgba)
        );
    }
    out
}

fn oven_bodies(out: &mut String, kitchen: &Kitchen) {
    let oven = &kitchen.oven;
    let [w, d, h] = oven.size;
    let hinge = kitchen.to_base(oven.front_bottom);
    // The body sits on the counter; the door's hinge is 2 cm above it, on small feet.
    let feet = hinge[2] - COUNTER_TOP;
    static_box(
        out,
        "oven_body",
        [hinge[0], hinge[1] - d / 2.0, hinge[2] - feet + h / 2.0],
        [w / 2.0, d / 2.0, h / 2.0],
        oven.body_rgba,
    );
    let door_width = w - 0.04;
    let door_half = [door_width / 2.0, DOOR_THICKNESS / 2.0, oven.door_height / 2.0];
    let handle_z = oven.door_height - HANDLE_BELOW_TOP;
    let handle_y = DOOR_THICKNESS + HANDLE_STANDOFF;
    let bar_half_length = door_width * 0.32;
    let kitchen_bits = format!(
        "group=\"{GROUP_KITCHEN}\" contype=\"{KITCHEN_CONTYPE}\" conaffinity=\"{KITCHEN_CONAFFINITY}\""
    );
    // The door turns about -x so that a positive angle brings its top edge toward the robot.
    // The hinge sits a little in front of the door's centre of mass, so a closed door rests
    // against its stop; friction in the hinge (a toaster door's detent and spring) holds it
    // wherever it is left up to about 35 degrees, beyond which its weight opens it onto its
    // stop. The handle bar turns freely on its standoffs: the gripper keeps its
    // orientation while the door swings, as a loosely held handle rolls in the fingers.
    let _ = write!(
        out,
        r#"    <body name="oven_door" pos="{hinge}">
      <joint name="oven_door" type="hinge" axis="-1 0 0" range="0 {range}" limited="true" damping="0.4" frictionloss="0.3" solimpfriction="0.99 0.999 0.0001" armature="0.005"/>
      <inertial pos="0 {com_y} {dz}" mass="{DOOR_MASS}" diaginertia="0.004 0.005 0.002"/>
      <geom name="oven_door" type="box" pos="0 {dy} {dz}" size="{door_half}" rgba="{door_rgba}" {kitchen_bits}/>
      <geom name="oven_standoff_left" type="box" pos="{sx} {sy} {handle_z}" size="0.006 {sh} 0.006" rgba="0.8 0.8 0.82 1" {kitchen_bits}/>
      <geom name="oven_standoff_right" type="box" pos="-{sx} {sy} {handle_z}" size="0.006 {sh} 0.006" rgba="0.8 0.8 0.82 1" {kitchen_bits}/>
      <body name="oven_handle" pos="0 {handle_y} {handle_z}">
        <joint name="oven_handle" type="hinge" axis="1 0 0" damping="0.002"/>
        <inertial pos="0 0 0" mass="0.05" diaginertia="0.0003 0.00001 0.0003"/>
        <geom name="oven_handle" type="cylinder" size="{HANDLE_RADIUS} {bar_half_length}" quat="0.7071068 0 0.7071068 0" rgba="0.85 0.85 0.88 1" {kitchen_bits}/>
      </body>
    </body>
"#,
        hinge = fmt3(hinge),
        range = oven.door_range,
        com_y = -DOOR_COM_BEHIND_HINGE,
        dy = DOOR_THICKNESS / 2.0,
        dz = oven.door_height / 2.0,
        door_half = fmt3(door_half),
        door_rgba = fmt4(oven.door_rgba),
        sx = bar_half_length - 0.01,
        sy = DOOR_THICKNESS + HANDLE_STANDOFF / 2.0,
        sh = HANDLE_STANDOFF / 2.0,
    );
}
