//! Forward and inverse kinematics of the Stretch 3 arm and head camera, built from the robot's URDF.
//!
//! Kept whole: the flattened chains, forward kinematics and the IK share their types and are
//! read together; the tests are most of the rest.
//!
//! The policy speaks in grasp poses and the driver in joint positions; this module is the bridge, and the
//! URDF is the single source of the geometry so that the simulator, the safety layer and the real robot
//! agree. The chains are flattened once (fixed joints folded into the next moving joint) because IK runs
//! forward kinematics hundreds of times per robot command.

use super::urdf::{JointKind, Urdf, UrdfError};
use nalgebra::{
    Isometry3, Matrix5, Matrix6x5, Translation3, Unit, UnitQuaternion, Vector3, Vector5, Vector6,
};

/// The frame every pose here is expressed in; the ROS driver's TF tree has the same root.
pub const ROOT_FRAME: &str = "base_link";
/// The point between the fingertips that the policy aims at.
pub const GRASP_FRAME: &str = "link_grasp_center";
/// The frame the head camera's images and depth are published in.
pub const CAMERA_FRAME: &str = "camera_color_optical_frame";
/// The telescoping arm's four prismatic segments, root first; the driver moves each by a quarter of the
/// total extension, so the URDF needs all four to place the wrist.
pub const ARM_SEGMENTS: [&str; 4] = ["joint_arm_l3", "joint_arm_l2", "joint_arm_l1", "joint_arm_l0"];
/// Finger angle range (rad). The SE3 URDF gives its finger joints the limits 0..0, so this comes from the
/// Stretch 2 URDF, whose gripper has the same fingers; settings may override it.
pub const DEFAULT_GRIPPER_RANGE: (f64, f64) = (-0.6, 0.6);

/// Why the kinematics could not be built or a joint state could not be read.
#[derive(Debug, thiserror::Error)]
pub enum KinematicsError {
    /// The URDF lacks a frame or joint the chains need.
    #[error(transparent)]
    Urdf(#[from] UrdfError),
    /// A joint state lacks a value the robot command needs.
    #[error("no value for {name} in the joint state")]
    MissingJoint { name: String },
    /// The URDF is not a dex-wrist Stretch: a driven joint is not on the chain.
    #[error("the URDF chain {root} -> {tip} lacks the joint {joint}")]
    JointNotInChain {
        joint: String,
        root: &'static str,
        tip: &'static str,
    },
    /// The chain has a moving joint that no commanded value drives, so its pose would be unknown.
    #[error(
        "the URDF chain {root} -> {tip} has the moving joint {joint}, which the Stretch model does not drive"
    )]
    UnexpectedJoint {
        joint: String,
        root: &'static str,
        tip: &'static str,
    },
    /// A driven joint has no limits to clamp commands into.
    #[error("the URDF gives the joint {joint} no <limit lower upper>")]
    NoLimit { joint: String },
}

/// Why inverse kinematics found no joint configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    /// NaN or infinity in the target or start; refused rather than propagated into joint commands.
    #[error("the IK target or start configuration contains NaN or infinity")]
    NotFinite,
    /// Even the best configuration misses a tolerance; it is included for logs and fallbacks.
    #[error(
        "the grasp target is out of reach: the best configuration misses it by {position_error:.4} m and \
         {angle_error:.3} rad (best: {best:?})"
    )]
    Unreachable {
        position_error: f64,
        angle_error: f64,
        best: ArmJoints,
    },
}

/// The arm's five driven degrees of freedom: what IK solves for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmJoints {
    /// Lift height (m), `joint_lift`.
    pub lift: f64,
    /// Total telescoping extension (m), the driver's `wrist_extension`.
    pub arm: f64,
    /// `joint_wrist_yaw` (rad).
    pub wrist_yaw: f64,
    /// `joint_wrist_pitch` (rad).
    pub wrist_pitch: f64,
    /// `joint_wrist_roll` (rad).
    pub wrist_roll: f64,
}

impl ArmJoints {
    /// Order: lift, arm, wrist yaw, pitch, roll; the order IK's Jacobian columns use.
    pub fn to_array(&self) -> [f64; 5] {
        [
            self.lift,
            self.arm,
            self.wrist_yaw,
            self.wrist_pitch,
            self.wrist_roll,
        ]
    }

    /// Inverse of [`ArmJoints::to_array`].
    pub fn from_array([lift, arm, wrist_yaw, wrist_pitch, wrist_roll]: [f64; 5]) -> Self {
        Self {
            lift,
            arm,
            wrist_yaw,
            wrist_pitch,
            wrist_roll,
        }
    }
}

/// The eight values a robot command sets (the mobile base is commanded separately).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StretchJoints {
    /// Lift, telescoping arm and wrist.
    pub arm: ArmJoints,
    /// Finger angle (rad); the driver reports the same value for both fingers.
    pub gripper: f64,
    /// `joint_head_pan` (rad).
    pub head_pan: f64,
    /// `joint_head_tilt` (rad).
    pub head_tilt: f64,
}

impl StretchJoints {
    /// Names of the values of [`StretchJoints::to_array`], for error messages and logs.
    pub const NAMES: [&'static str; 8] = [
        "joint_lift",
        "wrist_extension",
        "joint_wrist_yaw",
        "joint_wrist_pitch",
        "joint_wrist_roll",
        "gripper finger angle",
        "joint_head_pan",
        "joint_head_tilt",
    ];

    /// Order: lift, arm, wrist yaw, pitch, roll, gripper, head pan, head tilt (see [`StretchJoints::NAMES`]).
    pub fn to_array(&self) -> [f64; 8] {
        let [lift, arm, yaw, pitch, roll] = self.arm.to_array();
        [
            lift,
            arm,
            yaw,
            pitch,
            roll,
            self.gripper,
            self.head_pan,
            self.head_tilt,
        ]
    }

    /// Inverse of [`StretchJoints::to_array`].
    pub fn from_array([lift, arm, yaw, pitch, roll, gripper, head_pan, head_tilt]: [f64; 8]) -> Self {
        Self {
            arm: ArmJoints::from_array([lift, arm, yaw, pitch, roll]),
            gripper,
            head_pan,
            head_tilt,
        }
    }

    /// The joint names and order the Stretch ROS 2 driver publishes in `/stretch/joint_states`, so a
    /// simulated robot looks like the real one to every consumer.
    pub fn named(&self) -> Vec<(String, f64)> {
        let segment = self.arm.arm / 4.0;
        let mut out = vec![
            ("wrist_extension".to_owned(), self.arm.arm),
            ("joint_lift".to_owned(), self.arm.lift),
        ];
        out.extend(ARM_SEGMENTS.iter().map(|name| ((*name).to_owned(), segment)));
        out.extend([
            ("joint_head_pan".to_owned(), self.head_pan),
            ("joint_head_tilt".to_owned(), self.head_tilt),
            ("joint_wrist_yaw".to_owned(), self.arm.wrist_yaw),
            ("joint_wrist_pitch".to_owned(), self.arm.wrist_pitch),
            ("joint_wrist_roll".to_owned(), self.arm.wrist_roll),
            ("joint_gripper_finger_left".to_owned(), self.gripper),
            ("joint_gripper_finger_right".to_owned(), self.gripper),
        ]);
        out
    }

    /// Reads a joint state by name, never by index, because drivers differ in order and in which
    /// redundant names (`wrist_extension` or the four segments, either finger) they publish.
    pub fn from_named(state: &[(String, f64)]) -> Result<Self, KinematicsError> {
        let find = |name: &str| state.iter().find(|(n, _)| n == name).map(|&(_, v)| v);
        let need = |name: &str| {
            find(name).ok_or_else(|| KinematicsError::MissingJoint {
                name: name.to_owned(),
            })
        };
        let arm = match find("wrist_extension") {
            Some(arm) => arm,
            None => {
                let segments: Option<Vec<f64>> = ARM_SEGMENTS.iter().map(|n| find(n)).collect();
                segments
                    .map(|s| s.iter().sum())
                    .ok_or_else(|| KinematicsError::MissingJoint {
                        name: "wrist_extension (or all four of joint_arm_l0..l3)".to_owned(),
                    })?
            }
        };
        let gripper = find("joint_gripper_finger_left")
            .or_else(|| find("joint_gripper_finger_right"))
            .ok_or_else(|| KinematicsError::MissingJoint {
                name: "joint_gripper_finger_left (or joint_gripper_finger_right)".to_owned(),
            })?;
        Ok(Self {
            arm: ArmJoints {
                lift: need("joint_lift")?,
                arm,
                wrist_yaw: need("joint_wrist_yaw")?,
                wrist_pitch: need("joint_wrist_pitch")?,
                wrist_roll: need("joint_wrist_roll")?,
            },
            gripper,
            head_pan: need("joint_head_pan")?,
            head_tilt: need("joint_head_tilt")?,
        })
    }
}

/// The range of every commanded value, so that no command asks the hardware for the impossible.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Lower bound of each value.
    pub lower: StretchJoints,
    /// Upper bound of each value.
    pub upper: StretchJoints,
}

impl JointLimits {
    /// Limits from the URDF; the gripper's from [`DEFAULT_GRIPPER_RANGE`] because the SE3 URDF's are 0..0.
    pub fn from_urdf(urdf: &Urdf) -> Result<Self, KinematicsError> {
        let limit = |name: &str| -> Result<(f64, f64), KinematicsError> {
            urdf.joint(name)?.limit.ok_or_else(|| KinematicsError::NoLimit {
                joint: name.to_owned(),
            })
        };
        let (mut arm_lower, mut arm_upper) = (0.0, 0.0);
        for segment in ARM_SEGMENTS {
            let (lower, upper) = limit(segment)?;
            arm_lower += lower;
            arm_upper += upper;
        }
        let names = [
            "joint_lift",
            "",
            "joint_wrist_yaw",
            "joint_wrist_pitch",
            "joint_wrist_roll",
            "",
            "joint_head_pan",
            "joint_head_tilt",
        ];
        let mut lower = [0.0; 8];
        let mut upper = [0.0; 8];
        for (i, name) in names.iter().enumerate() {
            let (l, u) = match i {
                1 => (arm_lower, arm_upper),
                5 => DEFAULT_GRIPPER_RANGE,
                _ => limit(name)?,
            };
            lower[i] = l;
            upper[i] = u;
        }
        Ok(Self {
            lower: StretchJoints::from_array(lower),
            upper: StretchJoints::from_array(upper),
        })
    }

    /// The nearest configuration inside the limits (each value clamped on its own).
    pub fn clamp(&self, joints: &StretchJoints) -> StretchJoints {
        let (lower, upper) = (self.lower.to_array(), self.upper.to_array());
        let mut values = joints.to_array();
        for ((v, l), u) in values.iter_mut().zip(lower).zip(upper) {
            *v = v.clamp(l, u);
        }
        StretchJoints::from_array(values)
    }

    /// Whether every value lies within its limits widened by `tolerance` (m or rad); NaN never does.
    pub fn contains(&self, joints: &StretchJoints, tolerance: f64) -> bool {
        let (lower, upper) = (self.lower.to_array(), self.upper.to_array());
        joints
            .to_array()
            .iter()
            .zip(lower)
            .zip(upper)
            .all(|((&v, l), u)| v >= l - tolerance && v <= u + tolerance)
    }

    fn arm_bounds(&self) -> ([f64; 5], [f64; 5]) {
        (self.lower.arm.to_array(), self.upper.arm.to_array())
    }
}

/// One moving joint of a flattened chain.
#[derive(Debug, Clone)]
struct Step {
    /// `previous moving joint's child <- this joint's frame at zero`, the fixed joints between folded in.
    before: Isometry3<f64>,
    axis: Unit<Vector3<f64>>,
    prismatic: bool,
    /// Index into the chain's variables.
    variable: usize,
    /// Joint position = variable * scale: a quarter for each arm segment, 1 otherwise.
    scale: f64,
}

/// A kinematic chain with only its moving joints left.
#[derive(Debug, Clone)]
struct Chain {
    steps: Vec<Step>,
    /// `last moving joint's child <- tip`.
    tip: Isometry3<f64>,
}

impl Chain {
    /// `variables[i]` names the URDF joints driven by variable `i`, each with its scale.
    fn build(
        urdf: &Urdf,
        root: &'static str,
        tip: &'static str,
        variables: &[&[(&str, f64)]],
    ) -> Result<Self, KinematicsError> {
        let mut steps = Vec::new();
        let mut fixed = Isometry3::identity();
        let mut seen = vec![vec![false; 4]; variables.len()];
        for joint in urdf.chain(root, tip)? {
            if joint.kind == JointKind::Fixed {
                fixed *= joint.origin;
                continue;
            }
            let found = variables.iter().enumerate().find_map(|(variable, joints)| {
                joints
                    .iter()
                    .position(|(name, _)| *name == joint.name)
                    .map(|k| (variable, k))
            });
            let Some((variable, k)) = found else {
                return Err(KinematicsError::UnexpectedJoint {
                    joint: joint.name.clone(),
                    root,
                    tip,
                });
            };
            seen[variable][k] = true;
            steps.push(Step {
                before: fixed * joint.origin,
                axis: Unit::new_normalize(joint.axis),
                prismatic: joint.kind == JointKind::Prismatic,
                variable,
                scale: variables[variable][k].1,
            });
            fixed = Isometry3::identity();
        }
        for (variable, joints) in variables.iter().enumerate() {
            for (k, (name, _)) in joints.iter().enumerate() {
                if !seen[variable][k] {
                    return Err(KinematicsError::JointNotInChain {
                        joint: (*name).to_owned(),
                        root,
                        tip,
                    });
                }
            }
        }
        Ok(Self { steps, tip: fixed })
    }

    fn motion(step: &Step, q: f64) -> Isometry3<f64> {
        let q = q * step.scale;
        if step.prismatic {
            Isometry3::from_parts(
                Translation3::from(step.axis.into_inner() * q),
                UnitQuaternion::identity(),
            )
        } else {
            Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&step.axis, q),
            )
        }
    }

    /// `root <- tip`.
    fn pose(&self, variables: &[f64]) -> Isometry3<f64> {
        let mut pose = Isometry3::identity();
        for step in &self.steps {
            pose = pose * step.before * Self::motion(step, variables[step.variable]);
        }
        pose * self.tip
    }

    /// The tip pose and the geometric Jacobian (rows: linear velocity, angular velocity, both in the root
    /// frame), analytic because it is exact and cheaper than the 10 extra poses of central differences.
    fn pose_and_jacobian(&self, variables: &[f64; 5]) -> (Isometry3<f64>, Matrix6x5<f64>) {
        let tip = self.pose(variables);
        let mut jacobian = Matrix6x5::zeros();
        let mut frame = Isometry3::identity();
        for step in &self.steps {
            frame *= step.before;
            let axis = frame.rotation * step.axis.into_inner();
            let (linear, angular) = if step.prismatic {
                (axis * step.scale, Vector3::zeros())
            } else {
                (
                    axis.cross(&(tip.translation.vector - frame.translation.vector)) * step.scale,
                    axis * step.scale,
                )
            };
            let mut column = jacobian.column_mut(step.variable);
            let mut top = column.fixed_rows_mut::<3>(0);
            top += linear;
            let mut bottom = column.fixed_rows_mut::<3>(3);
            bottom += angular;
            frame *= Self::motion(step, variables[step.variable]);
        }
        (tip, jacobian)
    }
}

/// How hard IK tries and what it calls reached.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkOptions {
    /// Largest accepted distance of the grasp centre from the target (m).
    pub position_tolerance: f64,
    /// Largest accepted rotation between the achieved and the target orientation (rad). Loose by default:
    /// five joints cannot match every 6-D pose, and a grasp tolerates some tilt.
    pub angle_tolerance: f64,
    /// Metres per radian in the least-squares cost; below 1 so that position wins when both cannot be met.
    pub orientation_weight: f64,
    /// Iterations per start configuration.
    pub max_iterations: usize,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            position_tolerance: 0.01,
            angle_tolerance: 0.35,
            orientation_weight: 0.1,
            max_iterations: 100,
        }
    }
}

/// A configuration that reaches the target within the tolerances.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    /// The configuration, inside the joint limits.
    pub joints: ArmJoints,
    /// Distance of the grasp centre from the target (m).
    pub position_error: f64,
    /// Rotation angle between the achieved and the target orientation (rad).
    pub angle_error: f64,
    /// Levenberg-Marquardt iterations over all start configurations tried.
    pub iterations: usize,
}

/// Forward and inverse kinematics of the Stretch arm and head, with the joint limits.
#[derive(Debug, Clone)]
pub struct StretchKinematics {
    arm: Chain,
    head: Chain,
    limits: JointLimits,
    /// Root-frame directions in which lift and extension move the grasp centre (per m).
    prismatic_axes: [Vector3<f64>; 2],
}

/// How many grid configurations IK refines after the start, and the grid's size: 8 x 5 x 8 wrist
/// angles keep neighbouring cells within about 0.8 rad, inside Levenberg-Marquardt's basin.
const GRID_SEEDS: usize = 6;
const GRID_YAW: usize = 8;
const GRID_PITCH: usize = 5;
const GRID_ROLL: usize = 8;

/// Weighted cost below which a solve counts as exact, so later restarts cannot improve it (1e-6 m).
const EXACT_COST: f64 = 1e-12;

impl StretchKinematics {
    /// Flattens the grasp and camera chains of a Stretch URDF with a dex wrist.
    pub fn from_urdf(urdf: &Urdf) -> Result<Self, KinematicsError> {
        let segments: Vec<(&str, f64)> = ARM_SEGMENTS.iter().map(|&name| (name, 0.25)).collect();
        let arm = Chain::build(
            urdf,
            ROOT_FRAME,
            GRASP_FRAME,
            &[
                &[("joint_lift", 1.0)],
                &segments,
                &[("joint_wrist_yaw", 1.0)],
                &[("joint_wrist_pitch", 1.0)],
                &[("joint_wrist_roll", 1.0)],
            ],
        )?;
        let head = Chain::build(
            urdf,
            ROOT_FRAME,
            CAMERA_FRAME,
            &[&[("joint_head_pan", 1.0)], &[("joint_head_tilt", 1.0)]],
        )?;
        let jacobian = arm.pose_and_jacobian(&[0.0; 5]).1;
        let prismatic_axes = [
            jacobian.fixed_view::<3, 1>(0, 0).into_owned(),
            jacobian.fixed_view::<3, 1>(0, 1).into_owned(),
        ];
        Ok(Self {
            arm,
            head,
            limits: JointLimits::from_urdf(urdf)?,
            prismatic_axes,
        })
    }

    /// The joint limits read with the chains.
    pub fn limits(&self) -> &JointLimits {
        &self.limits
    }

    /// `base_link <- link_grasp_center`.
    pub fn grasp_pose(&self, joints: &ArmJoints) -> Isometry3<f64> {
        self.arm.pose(&joints.to_array())
    }

    /// `base_link <- camera_color_optical_frame`, to put the head camera's point cloud in the robot frame.
    pub fn camera_pose(&self, head_pan: f64, head_tilt: f64) -> Isometry3<f64> {
        self.head.pose(&[head_pan, head_tilt])
    }

    /// The configuration whose grasp frame comes nearest `target` (`base_link <- link_grasp_center`).
    ///
    /// Damped least squares on [position; weight * rotation vector], projected onto the joint limits at
    /// every iterate, from `start` first (when the robot tracks a moving target that is nearly always
    /// enough) and then from the best cells of a coarse wrist grid, because the wrist has distinct local
    /// minima (a roll pinned at its limit, a near-vertical gripper where yaw and roll trade off); the
    /// lowest weighted error wins. An error is returned when even
    /// that one misses a tolerance, carrying the best attempt for diagnostics.
    pub fn solve(
        &self,
        target: &Isometry3<f64>,
        start: &ArmJoints,
        options: &IkOptions,
    ) -> Result<IkSolution, IkError> {
        let finite = target
            .translation
            .vector
            .iter()
            .chain(target.rotation.coords.iter())
            .all(|v| v.is_finite());
        if !finite || !start.to_array().iter().all(|v| v.is_finite()) {
            return Err(IkError::NotFinite);
        }
        let (lower, upper) = self.limits.arm_bounds();
        let start_q = clamp5(start.to_array(), &lower, &upper);
        let mut best = self.refine(target, start_q, &lower, &upper, options);
        let mut iterations = best.iterations;
        if best.cost >= EXACT_COST {
            for seed in self.wrist_grid_seeds(target, options.orientation_weight, &lower, &upper) {
                let candidate = self.refine(target, seed, &lower, &upper, options);
                iterations += candidate.iterations;
                if candidate.cost < best.cost {
                    best = candidate;
                }
                if best.cost < EXACT_COST {
                    break;
                }
            }
        }
        let mut q = best.q;
        q[4] = nearest_equivalent_roll(q[4], start_q[4], lower[4], upper[4]);
        let joints = ArmJoints::from_array(q);
        let (position_error, angle_error) = pose_errors(target, &self.arm.pose(&q));
        if position_error > options.position_tolerance
            || angle_error > options.angle_tolerance
            || !position_error.is_finite()
        {
            return Err(IkError::Unreachable {
                position_error,
                angle_error,
                best: joints,
            });
        }
        Ok(IkSolution {
            joints,
            position_error,
            angle_error,
            iterations,
        })
    }

    /// The best few wrist configurations of a coarse grid, each with the lift and extension that best
    /// place it: the local searches' starts when `start` leads nowhere. The two prismatic joints come
    /// before the wrist and move it along fixed directions, so for given wrist angles the position is
    /// linear in them and their best values are a 2x2 least-squares solve.
    fn wrist_grid_seeds(
        &self,
        target: &Isometry3<f64>,
        weight: f64,
        lower: &[f64; 5],
        upper: &[f64; 5],
    ) -> [[f64; 5]; GRID_SEEDS] {
        let [lift_axis, arm_axis] = self.prismatic_axes;
        let normal = nalgebra::Matrix2::new(
            lift_axis.dot(&lift_axis),
            lift_axis.dot(&arm_axis),
            lift_axis.dot(&arm_axis),
            arm_axis.dot(&arm_axis),
        );
        let inverse = normal.try_inverse().unwrap_or_else(nalgebra::Matrix2::zeros);
        let mut best = [(f64::INFINITY, [0.0; 5]); GRID_SEEDS];
        let at =
            |j: usize, k: usize, n: usize| lower[j] + (upper[j] - lower[j]) * (k as f64 + 0.5) / n as f64;
        for yaw in 0..GRID_YAW {
            for pitch in 0..GRID_PITCH {
                for roll in 0..GRID_ROLL {
                    let mut q = [
                        0.0,
                        0.0,
                        at(2, yaw, GRID_YAW),
                        at(3, pitch, GRID_PITCH),
                        at(4, roll, GRID_ROLL),
                    ];
                    let pose = self.arm.pose(&q);
                    let offset = target.translation.vector - pose.translation.vector;
                    let amounts =
                        inverse * nalgebra::Vector2::new(lift_axis.dot(&offset), arm_axis.dot(&offset));
                    q[0] = amounts.x.clamp(lower[0], upper[0]);
                    q[1] = amounts.y.clamp(lower[1], upper[1]);
                    let miss = offset - lift_axis * q[0] - arm_axis * q[1];
                    let angle = target.rotation.angle_to(&pose.rotation);
                    let cost = miss.norm_squared() + (weight * angle).powi(2);
                    if let Some(slot) = best.iter().position(|(c, _)| cost < *c) {
                        best[slot..].rotate_right(1);
                        best[slot] = (cost, q);
                    }
                }
            }
        }
        best.map(|(_, q)| q)
    }

    /// Levenberg-Marquardt from one start; joints pinned at a limit by the gradient are held fixed for
    /// the step so that clamping does not stall the descent.
    fn refine(
        &self,
        target: &Isometry3<f64>,
        mut q: [f64; 5],
        lower: &[f64; 5],
        upper: &[f64; 5],
        options: &IkOptions,
    ) -> Candidate {
        let weight = options.orientation_weight;
        let (pose, mut jacobian) = self.arm.pose_and_jacobian(&q);
        let mut residual = weighted_residual(target, &pose, weight);
        let mut cost = residual.norm_squared();
        let mut lambda = 1e-3;
        let mut iterations = 0;
        'outer: while iterations < options.max_iterations && cost >= EXACT_COST {
            iterations += 1;
            // The residual's rotation part is log(target * current^-1); its derivative is the angular
            // velocity mapped through the inverse right Jacobian of SO(3), which matters for large errors.
            let rotation =
                Vector3::new(residual[3], residual[4], residual[5]) / weight.max(f64::MIN_POSITIVE);
            let angular = inverse_right_jacobian(&rotation) * jacobian.fixed_rows::<3>(3) * weight;
            jacobian.fixed_rows_mut::<3>(3).copy_from(&angular);
            let mut gradient: Vector5<f64> = jacobian.transpose() * residual;
            for j in 0..5 {
                let pinned =
                    (q[j] <= lower[j] && gradient[j] < 0.0) || (q[j] >= upper[j] && gradient[j] > 0.0);
                if pinned {
                    jacobian.column_mut(j).fill(0.0);
                    gradient[j] = 0.0;
                }
            }
            let normal: Matrix5<f64> = jacobian.transpose() * jacobian;
            loop {
                let mut damped = normal;
                for j in 0..5 {
                    damped[(j, j)] += lambda * normal[(j, j)] + 1e-9;
                }
                let Some(cholesky) = damped.cholesky() else {
                    break 'outer;
                };
                let step = cholesky.solve(&gradient);
                let mut trial = q;
                for j in 0..5 {
                    trial[j] = (q[j] + step[j]).clamp(lower[j], upper[j]);
                }
                let trial_pose = self.arm.pose(&trial);
                let trial_residual = weighted_residual(target, &trial_pose, weight);
                let trial_cost = trial_residual.norm_squared();
                if trial_cost < cost {
                    let improvement = cost - trial_cost;
                    q = trial;
                    residual = trial_residual;
                    cost = trial_cost;
                    lambda = (lambda * 0.3).max(1e-9);
                    if improvement < 1e-6 * cost || step.norm() < 1e-12 {
                        break 'outer;
                    }
                    break;
                }
                lambda *= 4.0;
                if lambda > 1e6 {
                    break 'outer;
                }
            }
            jacobian = self.arm.pose_and_jacobian(&q).1;
        }
        Candidate { q, cost, iterations }
    }
}

/// The result of one Levenberg-Marquardt run.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    q: [f64; 5],
    cost: f64,
    iterations: usize,
}

/// `J_r^-1(phi)` of SO(3): how the rotation vector `phi` of `E` changes when `E` is multiplied on the
/// right by a small rotation.
fn inverse_right_jacobian(phi: &Vector3<f64>) -> nalgebra::Matrix3<f64> {
    let theta = phi.norm();
    let skew = phi.cross_matrix();
    let coefficient = if theta < 1e-6 {
        1.0 / 12.0
    } else {
        1.0 / (theta * theta) - (1.0 + theta.cos()) / (2.0 * theta * theta.sin())
    };
    nalgebra::Matrix3::identity() + skew * 0.5 + skew * skew * coefficient
}

fn clamp5(mut q: [f64; 5], lower: &[f64; 5], upper: &[f64; 5]) -> [f64; 5] {
    for j in 0..5 {
        q[j] = q[j].clamp(lower[j], upper[j]);
    }
    q
}

/// Target minus achieved: position (m) and `weight` times the rotation vector taking the achieved
/// orientation to the target's (rad, root frame), the same frame as the Jacobian's angular rows.
fn weighted_residual(target: &Isometry3<f64>, pose: &Isometry3<f64>, weight: f64) -> Vector6<f64> {
    let position = target.translation.vector - pose.translation.vector;
    let rotation = (target.rotation * pose.rotation.inverse()).scaled_axis() * weight;
    Vector6::new(
        position.x, position.y, position.z, rotation.x, rotation.y, rotation.z,
    )
}

/// Distance (m) and rotation angle (rad) between two poses.
fn pose_errors(target: &Isometry3<f64>, pose: &Isometry3<f64>) -> (f64, f64) {
    let position = (target.translation.vector - pose.translation.vector).norm();
    (position, target.rotation.angle_to(&pose.rotation))
}

/// Among `roll`, `roll + 2 pi` and `roll - 2 pi` inside the limits, the one nearest `reference`, so that
/// the wrist does not spin a full turn for nothing (the original system chose rolls this way).
fn nearest_equivalent_roll(roll: f64, reference: f64, lower: f64, upper: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    [roll, roll + tau, roll - tau]
        .into_iter()
        .filter(|r| *r >= lower && *r <= upper)
        .min_by(|a, b| (a - reference).abs().total_cmp(&(b - reference).abs()))
        .unwrap_or(roll)
}

/// The rotation as ROS writes it (`x, y, z, w`).
pub fn quaternion_xyzw(pose: &Isometry3<f64>) -> [f64; 4] {
    let q = pose.rotation;
    [q.i, q.j, q.k, q.w]
}

#[cfg(test)]
#[allow(clippy::approx_constant)] // The URDF writes the roll limit as 3.14, not pi.
mod tests {
    use super::*;
    use std::path::PathBuf;

    pub(crate) fn urdf_path() -> PathBuf {
        std::env::var_os("SANER_STRETCH_URDF").map(PathBuf::from).unwrap_or_else(|| {
            PathBuf::from(
                "/work/main/.deps/python/stretch_urdf/SE3/stretch_description_SE3_eoa_wrist_dw3_tool_sg3.urdf",
            )
        })
    }

    fn kinematics() -> StretchKinematics {
        StretchKinematics::from_urdf(&Urdf::from_file(&urdf_path()).unwrap()).unwrap()
    }

    fn arm(lift: f64, arm: f64, yaw: f64, pitch: f64, roll: f64) -> ArmJoints {
        ArmJoints {
            lift,
            arm,
            wrist_yaw: yaw,
            wrist_pitch: pitch,
            wrist_roll: roll,
        }
    }

    #[test]
    fn forward_kinematics_matches_the_reference_values() {
        let k = kinematics();
        let p = k.grasp_pose(&arm(0.6, 0.4, 0.0, 0.0, 0.0)).translation.vector;
        assert!((p - Vector3::new(-0.021, -0.815, 0.710)).norm() < 1.5e-3, "{p}");
        let camera = k.camera_pose(0.0, 0.0);
        let c = camera.translation.vector;
        assert!((c - Vector3::new(0.0454, -0.0029, 1.3222)).norm() < 1e-3, "{c}");
        let z = camera.rotation * Vector3::z();
        let x = camera.rotation * Vector3::x();
        assert!((z - Vector3::x()).norm() < 1e-3, "optical z {z}");
        assert!((x + Vector3::z()).norm() < 1e-3, "optical x {x}");
        // The reference frame check: every joint's transform agrees with a direct walk of the URDF.
        let urdf = Urdf::from_file(&urdf_path()).unwrap();
        let q = arm(0.3, 0.2, 0.7, -0.4, 1.1);
        let mut direct = Isometry3::identity();
        for joint in urdf.chain(ROOT_FRAME, GRASP_FRAME).unwrap() {
            let value = match joint.name.as_str() {
                "joint_lift" => q.lift,
                "joint_wrist_yaw" => q.wrist_yaw,
                "joint_wrist_pitch" => q.wrist_pitch,
                "joint_wrist_roll" => q.wrist_roll,
                name if ARM_SEGMENTS.contains(&name) => q.arm / 4.0,
                _ => 0.0,
            };
            direct *= joint.transform(value);
        }
        let flat = k.grasp_pose(&q);
        assert!((direct.translation.vector - flat.translation.vector).norm() < 1e-12);
        assert!(direct.rotation.angle_to(&flat.rotation) < 1e-12);
    }

    #[test]
    fn grasp_frame_and_reach_match_the_documented_geometry() {
        let k = kinematics();
        let zero = k.grasp_pose(&arm(0.0, 0.0, 0.0, 0.0, 0.0));
        println!("all-zero grasp centre {:?}", zero.translation.vector.as_slice());
        println!("  grasp x axis {:?}", (zero.rotation * Vector3::x()).as_slice());
        println!("  grasp y axis {:?}", (zero.rotation * Vector3::y()).as_slice());
        println!("  grasp z axis {:?}", (zero.rotation * Vector3::z()).as_slice());
        let l = k.limits();
        println!(
            "limits lower {:?}\n       upper {:?}",
            l.lower.to_array(),
            l.upper.to_array()
        );
        let (lower, upper) = l.arm_bounds();
        let mut min = [f64::INFINITY; 3];
        let mut max = [f64::NEG_INFINITY; 3];
        let n = 12;
        for a in 0..=n {
            for b in 0..=n {
                for c in 0..=n {
                    for d in 0..=n {
                        let f = |i: usize, t: usize| lower[i] + (upper[i] - lower[i]) * t as f64 / n as f64;
                        let p = k
                            .grasp_pose(&arm(f(0, a), f(1, b), f(2, c), f(3, d), 0.0))
                            .translation
                            .vector;
                        for i in 0..3 {
                            min[i] = min[i].min(p[i]);
                            max[i] = max[i].max(p[i]);
                        }
                    }
                }
            }
        }
        println!("grasp centre box over the limits: min {min:?} max {max:?}");
        // The numbers the default safety workspace is justified with.
        let expected = ([-0.29, -0.93, -0.14], [0.25, 0.12, 1.36]);
        for i in 0..3 {
            assert!((min[i] - expected.0[i]).abs() < 0.01 && (max[i] - expected.1[i]).abs() < 0.01);
        }
        for (yaw, pitch) in [
            (0.0, 0.0),
            (1.57, 0.0),
            (3.14, 0.0),
            (-1.57, 0.0),
            (0.0, -1.57),
            (0.0, 0.56),
        ] {
            let p = k.grasp_pose(&arm(0.0, 0.0, yaw, pitch, 0.0)).translation.vector;
            println!("lift 0 arm 0 yaw {yaw} pitch {pitch}: {:?}", p.as_slice());
        }
        // At all-zero joints the gripper points along the arm's extension (-y) with its z axis up.
        assert!((zero.rotation * Vector3::x() + Vector3::y()).norm() < 1e-3);
        assert!((zero.rotation * Vector3::z() - Vector3::z()).norm() < 1e-3);
    }

    #[test]
    fn ik_round_trips_over_a_grid() {
        let k = kinematics();
        let (lower, upper) = k.limits().arm_bounds();
        let fractions = [0.03, 0.35, 0.65, 0.97];
        let mid = ArmJoints::from_array(std::array::from_fn(|i| 0.5 * (lower[i] + upper[i])));
        let options = IkOptions::default();
        let (mut worst_position, mut worst_angle, mut count, mut total_iterations) = (0.0f64, 0.0f64, 0, 0);
        let started = std::time::Instant::now();
        let mut failures = Vec::new();
        let mut tracking = 0.0;
        for a in fractions {
            for b in fractions {
                for c in fractions {
                    for d in fractions {
                        for e in [0.1, 0.5, 0.9] {
                            let f = |i: usize, t: f64| lower[i] + (upper[i] - lower[i]) * t;
                            let q = arm(f(0, a), f(1, b), f(2, c), f(3, d), f(4, e));
                            let target = k.grasp_pose(&q);
                            let solution = match k.solve(&target, &mid, &options) {
                                Ok(s) => s,
                                Err(e) => {
                                    failures.push(format!("{q:?}: {e}"));
                                    continue;
                                }
                            };
                            let (position, angle) = pose_errors(&target, &k.grasp_pose(&solution.joints));
                            if !(position < 1e-3 && angle < 0.01) {
                                failures.push(format!("{q:?} -> {solution:?}"));
                            }
                            assert!(k.limits().contains(
                                &StretchJoints {
                                    arm: solution.joints,
                                    gripper: 0.0,
                                    head_pan: 0.0,
                                    head_tilt: 0.0
                                },
                                0.0
                            ));
                            // Tracking: the start a few centimetres and degrees from the answer.
                            let near = ArmJoints::from_array(std::array::from_fn(|i| {
                                (q.to_array()[i] + 0.05).clamp(lower[i], upper[i])
                            }));
                            let tracking_started = std::time::Instant::now();
                            let tracked = k.solve(&target, &near, &options);
                            tracking += tracking_started.elapsed().as_secs_f64();
                            let tracked = tracked.unwrap_or_else(|e| panic!("{q:?} from {near:?}: {e}"));
                            let (p2, a2) = pose_errors(&target, &k.grasp_pose(&tracked.joints));
                            assert!(p2 < 1e-3 && a2 < 0.01, "{q:?} from {near:?} -> {tracked:?}");
                            worst_position = worst_position.max(position);
                            worst_angle = worst_angle.max(angle);
                            total_iterations += solution.iterations;
                            count += 1;
                        }
                    }
                }
            }
        }
        assert!(
            failures.is_empty(),
            "{} of {count} failed:\n{}",
            failures.len(),
            failures.join("\n")
        );
        let per_solve = (started.elapsed().as_secs_f64() - tracking) / count as f64;
        println!(
            "IK tracking from a nearby start: {:.1} us per solve",
            tracking / count as f64 * 1e6
        );
        println!(
            "IK grid: {count} poses, worst {worst_position:.2e} m, {worst_angle:.2e} rad, {:.1} iterations and \
             {:.1} us per solve",
            total_iterations as f64 / count as f64,
            per_solve * 1e6
        );
    }

    #[test]
    fn ik_reports_unreachable_targets() {
        let k = kinematics();
        let start = arm(0.5, 0.2, 0.0, 0.0, 0.0);
        let options = IkOptions::default();
        let reachable = k.grasp_pose(&start);
        for offset in [
            Vector3::new(3.0, 0.0, 0.0),
            Vector3::new(0.0, -3.0, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
        ] {
            let target = Isometry3::from_parts(
                Translation3::from(reachable.translation.vector + offset),
                reachable.rotation,
            );
            let started = std::time::Instant::now();
            match k.solve(&target, &start, &options) {
                Err(IkError::Unreachable {
                    position_error,
                    angle_error,
                    best,
                }) => {
                    println!(
                        "unreachable {offset:?}: {position_error:.3} m {angle_error:.3} rad in {:?}",
                        started.elapsed()
                    );
                    assert!(position_error > 0.2 && angle_error.is_finite());
                    let all = StretchJoints {
                        arm: best,
                        gripper: 0.0,
                        head_pan: 0.0,
                        head_tilt: 0.0,
                    };
                    assert!(k.limits().contains(&all, 0.0));
                }
                other => panic!("{offset:?}: {other:?}"),
            }
        }
        let mut nan = reachable;
        nan.translation.vector.x = f64::NAN;
        assert_eq!(k.solve(&nan, &start, &options), Err(IkError::NotFinite));
        let mut inf = reachable;
        inf.translation.vector.z = f64::INFINITY;
        assert_eq!(k.solve(&inf, &start, &options), Err(IkError::NotFinite));
    }

    #[test]
    fn ik_keeps_the_roll_nearest_the_start() {
        assert!(
            (nearest_equivalent_roll(3.1, -3.1, -3.14, 3.14) - 3.1).abs() < 1e-12,
            "no equivalent in range"
        );
        assert!(
            (nearest_equivalent_roll(3.0, -3.0, -4.0, 4.0) - (3.0 - std::f64::consts::TAU)).abs() < 1e-12
        );
        assert!((nearest_equivalent_roll(-3.0, -2.0, -4.0, 4.0) + 3.0).abs() < 1e-12);
    }

    #[test]
    fn joint_states_round_trip_by_name() {
        let joints = StretchJoints {
            arm: arm(0.5, 0.32, 0.1, -0.2, 0.3),
            gripper: 0.25,
            head_pan: -1.0,
            head_tilt: -0.5,
        };
        let named = joints.named();
        let names: Vec<&str> = named.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            [
                "wrist_extension",
                "joint_lift",
                "joint_arm_l3",
                "joint_arm_l2",
                "joint_arm_l1",
                "joint_arm_l0",
                "joint_head_pan",
                "joint_head_tilt",
                "joint_wrist_yaw",
                "joint_wrist_pitch",
                "joint_wrist_roll",
                "joint_gripper_finger_left",
                "joint_gripper_finger_right"
            ]
        );
        assert_eq!(StretchJoints::from_named(&named).unwrap(), joints);
        // Segments instead of wrist_extension, the right finger instead of the left, any order.
        let mut partial: Vec<(String, f64)> = named
            .iter()
            .filter(|(n, _)| n != "wrist_extension" && n != "joint_gripper_finger_left")
            .cloned()
            .collect();
        partial.reverse();
        let read = StretchJoints::from_named(&partial).unwrap();
        assert!((read.arm.arm - 0.32).abs() < 1e-12 && read.gripper == 0.25);
        let without_lift: Vec<(String, f64)> =
            named.iter().filter(|(n, _)| n != "joint_lift").cloned().collect();
        let error = StretchJoints::from_named(&without_lift).unwrap_err().to_string();
        assert!(error.contains("joint_lift"), "{error}");
        let without_arm: Vec<(String, f64)> = named
            .iter()
            .filter(|(n, _)| n != "wrist_extension" && n != "joint_arm_l2")
            .cloned()
            .collect();
        let error = StretchJoints::from_named(&without_arm).unwrap_err().to_string();
        assert!(error.contains("wrist_extension"), "{error}");
    }

    #[test]
    fn limits_come_from_the_urdf_and_clamp() {
        let k = kinematics();
        let l = k.limits();
        assert_eq!(
            l.lower.to_array(),
            [0.0, 0.0, -1.75, -1.57, -3.14, -0.6, -3.9, -1.53]
        );
        assert!((l.upper.arm.arm - 0.52).abs() < 1e-12);
        assert_eq!(l.upper.to_array()[2..], [4.0, 0.56, 3.14, 0.6, 1.5, 0.79]);
        let wild = StretchJoints::from_array([5.0, -1.0, 9.0, -9.0, 0.0, 2.0, -7.0, 0.0]);
        let clamped = l.clamp(&wild);
        assert!(l.contains(&clamped, 0.0) && !l.contains(&wild, 0.01));
        assert_eq!(clamped.arm.lift, 1.1);
        assert!(!l.contains(&StretchJoints::from_array([f64::NAN; 8]), 1.0));
        assert_eq!(quaternion_xyzw(&Isometry3::identity()), [0.0, 0.0, 0.0, 1.0]);
    }
}
