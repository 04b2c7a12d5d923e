//! The one gate every robot command passes before it reaches the driver or the simulator.
//!
//! A learned policy can emit anything, including NaN, values far beyond the joint limits and jumps that
//! would swing the arm across the room in one step. Instead of trusting each caller to check, every
//! command goes through [`SafetyLimits::command`], which clamps what can be clamped, shortens what is too
//! long, and refuses what would put the gripper into the robot's body or the floor.

use super::kinematics::{ArmJoints, JointLimits, StretchJoints, StretchKinematics};

/// How many evenly spaced points of the straight joint-space path (the goal included) are checked
/// against the workspace: with steps of at most 0.3 m and 1.2 rad the grasp centre moves at most about
/// 5 cm between two checks, less than the box's margins.
pub const PATH_CHECKS: usize = 10;

/// Why a command was refused; the robot must then not move.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SafetyError {
    /// NaN or infinity in the current state or the goal.
    #[error("the {state} joint state has {joint} = {value}, which is not a finite number")]
    NotFinite {
        state: &'static str,
        joint: &'static str,
        value: f64,
    },
    /// The grasp centre would leave the workspace on the way or at the goal.
    #[error(
        "refused: the grasp centre would reach ({x:.3}, {y:.3}, {z:.3}) m in base_link {percent:.0}% of the way \
         to the goal, outside the allowed workspace: {violation}",
        x = point[0],
        y = point[1],
        z = point[2],
        percent = fraction * 100.0
    )]
    OutsideWorkspace {
        /// The offending grasp-centre position (m, base_link).
        point: [f64; 3],
        /// Where along the move it happens: 1 is the goal.
        fraction: f64,
        /// Which bound is crossed and by how much, e.g. "z = 0.012 m is below 0.050 m".
        violation: String,
    },
    /// A deployment's bounds ([`SafetyBounds`]) would widen a limit, or are not numbers.
    #[error("{0}: settings may only narrow the safety limits, never widen them")]
    Wider(String),
}

/// An axis-aligned box in base_link that the grasp centre must stay inside.
///
/// The defaults come from forward kinematics over the joint limits of the SE3 URDF, where the grasp
/// centre spans x [-0.29, 0.25], y [-0.93, 0.12], z [-0.14, 1.36] m:
/// * x [-0.45, 0.45] contains the whole sideways reach (wrist yaw swings the 0.27 m gripper forward and
///   back); the box is no constraint there.
/// * y [-1.10, -0.20]: the arm extends toward -y and reaches -0.93. base_link sits between the drive
///   wheels at y = +-0.17, so -0.20 keeps 3 cm clear of the base's right side, and it excludes the
///   gripper folded back over the base and the mast (yaw near pi, y up to +0.12: the stow pose), and
///   the retracted arm's gripper swung over the base's rear (arm 0, yaw -pi/2: x -0.29, y -0.15).
/// * z [0.05, 1.40]: base_link is on the floor (wheel axles at 0.051 m, wheel radius 0.051 m), and a
///   downward-pointing gripper at lift 0 would put the grasp centre 0.14 m into it; 5 cm keeps the
///   fingertips off the floor. 1.40 is above the highest reach (1.36, lift 1.1 with the wrist pitched
///   up), since nothing up there needs protecting once y excludes the head.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Workspace {
    /// Lower corner (m, base_link).
    pub min: [f64; 3],
    /// Upper corner (m, base_link).
    pub max: [f64; 3],
}

impl Default for Workspace {
    fn default() -> Self {
        Self {
            min: [-0.45, -1.10, 0.05],
            max: [0.45, -0.20, 1.40],
        }
    }
}

impl Workspace {
    /// Whether `point` is inside the box, boundary included; NaN never is.
    pub fn contains(&self, point: &[f64; 3]) -> bool {
        (0..3).all(|i| point[i] >= self.min[i] && point[i] <= self.max[i])
    }

    /// Euclidean distance from `point` to the box (0 inside), to tell moves that leave it from moves that
    /// come back to it.
    pub fn distance(&self, point: &[f64; 3]) -> f64 {
        (0..3)
            .map(|i| (self.min[i] - point[i]).max(point[i] - self.max[i]).max(0.0))
            .map(|d| d * d)
            .sum::<f64>()
            .sqrt()
    }

    /// The first bound `point` crosses, in words.
    fn violation(&self, point: &[f64; 3]) -> String {
        for (i, axis) in ["x", "y", "z"].iter().enumerate() {
            if point[i] < self.min[i] {
                return format!("{axis} = {:.3} m is below {:.3} m", point[i], self.min[i]);
            }
            if point[i] > self.max[i] {
                return format!("{axis} = {:.3} m is above {:.3} m", point[i], self.max[i]);
            }
        }
        "inside".to_owned()
    }
}

/// What a deployment may narrow (`[safety]` in saner.toml, `--workspace-min`, `--workspace-max`,
/// `--max-step`): the box the grasp centre stays in and the largest change per command.
///
/// Only narrowing is accepted ([`Self::check`]): a box reaching beyond the default
/// [`Workspace`] or a step above [`SafetyLimits::default_max_step`] is refused, because the
/// defaults are what the URDF's reach and the driver's speeds were checked against; a kitchen
/// that needs less room (a counter beside the robot) is the case this is for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyBounds {
    pub workspace: Workspace,
    pub max_step: StretchJoints,
}

impl Default for SafetyBounds {
    fn default() -> Self {
        Self {
            workspace: Workspace::default(),
            max_step: SafetyLimits::default_max_step(),
        }
    }
}

/// One joint's largest step per command, as `--max-step JOINT=STEP` writes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepLimit {
    /// Index into [`SafetyBounds::STEP_NAMES`] (and [`StretchJoints::to_array`]).
    pub joint: usize,
    /// m or rad.
    pub step: f64,
}

impl std::str::FromStr for StepLimit {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let names = SafetyBounds::STEP_NAMES.join(", ");
        let (joint, step) = text
            .split_once('=')
            .ok_or_else(|| format!("{text:?} is not JOINT=STEP (JOINT one of {names})"))?;
        let joint = SafetyBounds::STEP_NAMES
            .iter()
            .position(|n| *n == joint)
            .ok_or_else(|| format!("no joint {joint:?}; the joints are {names}"))?;
        let step = step
            .parse::<f64>()
            .ok()
            .filter(|s| s.is_finite() && *s > 0.0)
            .ok_or_else(|| format!("{step:?} is not a positive number"))?;
        Ok(Self { joint, step })
    }
}

impl SafetyBounds {
    /// The joints' names in `--max-step` and `safety.max_step`, in [`StretchJoints::to_array`]'s
    /// order.
    pub const STEP_NAMES: [&'static str; 8] = [
        "lift",
        "arm",
        "wrist_yaw",
        "wrist_pitch",
        "wrist_roll",
        "gripper",
        "head_pan",
        "head_tilt",
    ];

    /// These bounds with some joints' steps replaced, checked.
    pub fn with_steps(mut self, limits: impl IntoIterator<Item = StepLimit>) -> Result<Self, SafetyError> {
        let mut steps = self.max_step.to_array();
        for limit in limits {
            steps[limit.joint] = limit.step;
        }
        self.max_step = StretchJoints::from_array(steps);
        self.check()?;
        Ok(self)
    }

    /// Refuses bounds that widen a default limit, an empty box, and a step that is not a
    /// positive number, naming the value.
    pub fn check(&self) -> Result<(), SafetyError> {
        let widest = Workspace::default();
        for (i, axis) in ["x", "y", "z"].iter().enumerate() {
            let (min, max) = (self.workspace.min[i], self.workspace.max[i]);
            if !(min.is_finite() && max.is_finite()) || min >= max {
                return Err(SafetyError::Wider(format!(
                    "the workspace's {axis} range [{min}, {max}] m is not a range of numbers"
                )));
            }
            if min < widest.min[i] || max > widest.max[i] {
                return Err(SafetyError::Wider(format!(
                    "the workspace's {axis} range [{min}, {max}] m reaches outside the default [{}, {}] m",
                    widest.min[i], widest.max[i]
                )));
            }
        }
        let default_step = SafetyLimits::default_max_step().to_array();
        for ((step, default), joint) in self
            .max_step
            .to_array()
            .into_iter()
            .zip(default_step)
            .zip(StretchJoints::NAMES)
        {
            if !(step.is_finite() && step > 0.0) {
                return Err(SafetyError::Wider(format!(
                    "the largest step of {joint} is {step}, not a positive number"
                )));
            }
            if step > default {
                return Err(SafetyError::Wider(format!(
                    "the largest step of {joint}, {step}, is above the default {default}"
                )));
            }
        }
        Ok(())
    }
}

/// Everything [`SafetyLimits::command`] enforces.
///
/// Its fields are private and it is made only from a robot's kinematics ([`Self::default_for`],
/// [`Self::narrowed`]), so no caller can hand a robot looser limits than its URDF's and the
/// defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyLimits {
    /// Each commanded value's range; goals are clamped into it.
    joints: JointLimits,
    /// Where the grasp centre may go.
    workspace: Workspace,
    /// Largest change of each value in one command (m or rad, non-negative), so that one bad action
    /// cannot fling the arm: a longer move is shortened, keeping its direction in joint space.
    max_step: StretchJoints,
}

/// A command that passed the checks.
///
/// Its fields are private so that only [`SafetyLimits::command`] can make one: a driver that
/// takes a `SafeCommand` cannot be handed a goal that skipped the checks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafeCommand {
    goal: StretchJoints,
    clamped: bool,
    step_limited: bool,
}

impl SafeCommand {
    /// What to send to the robot: inside the joint limits, within one step of the current
    /// state, and with the grasp centre inside the workspace.
    pub fn goal(&self) -> &StretchJoints {
        &self.goal
    }

    /// Whether the requested goal lay outside the joint limits and was clamped.
    pub fn clamped(&self) -> bool {
        self.clamped
    }

    /// Whether the move was shortened to respect the maximum step.
    pub fn step_limited(&self) -> bool {
        self.step_limited
    }
}

impl SafetyLimits {
    /// The largest steps the policy may take per command: 0.3 m of lift or extension and 1.2 rad of wrist
    /// or gripper are about one second of the driver's default speeds; the head, which only aims the
    /// camera, 1.0 rad.
    pub fn default_max_step() -> StretchJoints {
        StretchJoints {
            arm: ArmJoints {
                lift: 0.3,
                arm: 0.3,
                wrist_yaw: 1.2,
                wrist_pitch: 1.2,
                wrist_roll: 1.2,
            },
            gripper: 1.2,
            head_pan: 1.0,
            head_tilt: 1.0,
        }
    }

    /// Each commanded value's range.
    pub fn joints(&self) -> &JointLimits {
        &self.joints
    }

    /// Where the grasp centre may go.
    pub fn workspace(&self) -> &Workspace {
        &self.workspace
    }

    /// Largest change of each value in one command.
    pub fn max_step(&self) -> &StretchJoints {
        &self.max_step
    }

    /// The URDF's joint limits with the default workspace and steps.
    pub fn default_for(kinematics: &StretchKinematics) -> Self {
        Self {
            joints: *kinematics.limits(),
            workspace: Workspace::default(),
            max_step: Self::default_max_step(),
        }
    }

    /// The URDF's joint limits with a deployment's narrower workspace and steps; bounds that
    /// would widen any limit are refused ([`SafetyBounds::check`]).
    pub fn narrowed(kinematics: &StretchKinematics, bounds: &SafetyBounds) -> Result<Self, SafetyError> {
        bounds.check()?;
        Ok(Self {
            joints: *kinematics.limits(),
            workspace: bounds.workspace,
            max_step: bounds.max_step,
        })
    }

    /// Turns a requested goal into one the robot may execute, or refuses it.
    ///
    /// 1. NaN or infinity in `current` or `goal` is refused.
    /// 2. The goal is clamped into the joint limits.
    /// 3. The move starts from `current` clamped into the limits (a reading a hair beyond a limit must not
    ///    make the command leave them too); if any value would change by more than its maximum step, the
    ///    whole change is scaled down by one factor, so the arm still heads where the policy pointed.
    /// 4. The grasp centre at [`PATH_CHECKS`] evenly spaced points of the straight joint-space path, the
    ///    goal last, is checked against the workspace. The goal must be inside. An intermediate point
    ///    outside is refused only if it is farther from the box than the start is: when the robot starts
    ///    outside (stowed, say), moves that bring the gripper toward the box stay possible, while from
    ///    inside nothing may leave it.
    ///
    /// Only the robot module calls it ([`super::Arm`]), so every [`SafeCommand`] a driver is
    /// handed was checked against the limits of that robot's own kinematics.
    pub(super) fn command(
        &self,
        kinematics: &StretchKinematics,
        current: &StretchJoints,
        goal: &StretchJoints,
    ) -> Result<SafeCommand, SafetyError> {
        for (state, joints) in [("current", current), ("goal", goal)] {
            for (&value, joint) in joints.to_array().iter().zip(StretchJoints::NAMES) {
                if !value.is_finite() {
                    return Err(SafetyError::NotFinite { state, joint, value });
                }
            }
        }
        let clamped_goal = self.joints.clamp(goal);
        let clamped = clamped_goal != *goal;
        let start = self.joints.clamp(current).to_array();
        let target = clamped_goal.to_array();
        let max_step = self.max_step.to_array();
        let mut scale: f64 = 1.0;
        for j in 0..8 {
            let change = (target[j] - start[j]).abs();
            if change > max_step[j] {
                scale = scale.min(max_step[j].max(0.0) / change);
            }
        }
        let step_limited = scale < 1.0;
        let along = |fraction: f64| -> [f64; 8] {
            std::array::from_fn(|j| start[j] + fraction * (target[j] - start[j]))
        };
        let result = self.joints.clamp(&StretchJoints::from_array(along(scale)));

        let grasp = |joints: &StretchJoints| -> [f64; 3] {
            let p = kinematics.grasp_pose(&joints.arm).translation.vector;
            [p.x, p.y, p.z]
        };
        let refuse = |point: [f64; 3], fraction: f64| SafetyError::OutsideWorkspace {
            point,
            fraction,
            violation: self.workspace.violation(&point),
        };
        let goal_point = grasp(&result);
        if !self.workspace.contains(&goal_point) {
            return Err(refuse(goal_point, 1.0));
        }
        let start_distance = self.workspace.distance(&grasp(&StretchJoints::from_array(start)));
        for k in 1..PATH_CHECKS {
            let fraction = k as f64 / PATH_CHECKS as f64;
            let point = grasp(&StretchJoints::from_array(along(scale * fraction)));
            if !self.workspace.contains(&point) && self.workspace.distance(&point) > start_distance + 1e-9 {
                return Err(refuse(point, fraction));
            }
        }
        Ok(SafeCommand {
            goal: result,
            clamped,
            step_limited,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::urdf::Urdf;
    use super::*;
    use std::path::PathBuf;

    fn kinematics() -> StretchKinematics {
        let path = std::env::var_os("SANER_STRETCH_URDF").map(PathBuf::from).unwrap_or_else(|| {
            PathBuf::from(
                "/work/main/.deps/python/stretch_urdf/SE3/stretch_description_SE3_eoa_wrist_dw3_tool_sg3.urdf",
            )
        });
        StretchKinematics::from_urdf(&Urdf::from_file(&path).unwrap()).unwrap()
    }

    /// splitmix64: deterministic, no dependency.
    struct Rng(u64);

    impl Rng {
        fn next_f64(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64
        }

        fn between(&mut self, low: f64, high: f64) -> f64 {
            low + (high - low) * self.next_f64()
        }
    }

    fn grasp(k: &StretchKinematics, joints: &StretchJoints) -> [f64; 3] {
        let p = k.grasp_pose(&joints.arm).translation.vector;
        [p.x, p.y, p.z]
    }

    fn inside_current(k: &StretchKinematics, safety: &SafetyLimits, rng: &mut Rng) -> StretchJoints {
        let (lower, upper) = (safety.joints.lower.to_array(), safety.joints.upper.to_array());
        loop {
            let current = StretchJoints::from_array(std::array::from_fn(|j| rng.between(lower[j], upper[j])));
            if safety.workspace.contains(&grasp(k, &current)) {
                return current;
            }
        }
    }

    #[test]
    fn random_goals_never_leave_the_limits() {
        let k = kinematics();
        let safety = SafetyLimits::default_for(&k);
        let (lower, upper) = (safety.joints.lower.to_array(), safety.joints.upper.to_array());
        let max_step = safety.max_step.to_array();
        let mut rng = Rng(7);
        let (mut accepted, mut clamped, mut limited, mut refused) = (0, 0, 0, 0);
        for trial in 0..10_000 {
            // Half the currents anywhere in the limits (often outside the box), half inside the box.
            let current = if trial % 2 == 0 {
                StretchJoints::from_array(std::array::from_fn(|j| rng.between(lower[j], upper[j])))
            } else {
                inside_current(&k, &safety, &mut rng)
            };
            let goal = StretchJoints::from_array(std::array::from_fn(|j| {
                let range = upper[j] - lower[j];
                match trial % 3 {
                    0 => rng.between(lower[j] - 3.0 * range, upper[j] + 3.0 * range),
                    1 => current.to_array()[j] + rng.between(-0.5, 0.5) * range,
                    _ => rng.between(-1e6, 1e6),
                }
            }));
            match safety.command(&k, &current, &goal) {
                Ok(command) => {
                    accepted += 1;
                    clamped += usize::from(command.clamped);
                    limited += usize::from(command.step_limited);
                    assert!(safety.joints.contains(&command.goal, 0.0), "{command:?}");
                    for (j, (&new, &old)) in command
                        .goal
                        .to_array()
                        .iter()
                        .zip(&current.to_array())
                        .enumerate()
                    {
                        assert!(
                            (new - old).abs() <= max_step[j] + 1e-9,
                            "{} moved {old} -> {new}",
                            StretchJoints::NAMES[j]
                        );
                    }
                    let point = grasp(&k, &command.goal);
                    assert!(safety.workspace.contains(&point), "{point:?}");
                    if safety.workspace.contains(&grasp(&k, &current)) {
                        for f in 0..=20 {
                            let f = f as f64 / 20.0;
                            let (a, b) = (current.to_array(), command.goal.to_array());
                            let mid =
                                StretchJoints::from_array(std::array::from_fn(|j| a[j] + f * (b[j] - a[j])));
                            // Between checks the path may bulge a little; never far.
                            assert!(safety.workspace.distance(&grasp(&k, &mid)) < 0.02);
                        }
                    }
                }
                Err(SafetyError::OutsideWorkspace { point, fraction, .. }) => {
                    refused += 1;
                    assert!(!safety.workspace.contains(&point) && fraction > 0.0 && fraction <= 1.0);
                }
                Err(other) => panic!("{other}"),
            }
        }
        println!(
            "safety: {accepted} accepted ({clamped} clamped, {limited} step-limited), {refused} refused"
        );
        assert!(accepted > 2000 && refused > 500 && clamped > 1000 && limited > 1000);
    }

    #[test]
    fn non_finite_values_are_refused_with_the_joint_named() {
        let k = kinematics();
        let safety = SafetyLimits::default_for(&k);
        let current = inside_current(&k, &safety, &mut Rng(1));
        for j in 0..8 {
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                let mut values = current.to_array();
                values[j] = bad;
                let error = safety
                    .command(&k, &current, &StretchJoints::from_array(values))
                    .unwrap_err();
                assert!(matches!(error, SafetyError::NotFinite { state: "goal", .. }));
                assert!(error.to_string().contains(StretchJoints::NAMES[j]), "{error}");
                assert!(
                    safety
                        .command(&k, &StretchJoints::from_array(values), &current)
                        .is_err()
                );
            }
        }
    }

    #[test]
    fn long_moves_are_shortened_along_their_direction() {
        let k = kinematics();
        let safety = SafetyLimits::default_for(&k);
        let current = StretchJoints {
            arm: ArmJoints {
                lift: 0.5,
                arm: 0.2,
                wrist_yaw: 0.0,
                wrist_pitch: 0.0,
                wrist_roll: 0.0,
            },
            gripper: 0.0,
            head_pan: 0.0,
            head_tilt: 0.0,
        };
        let mut goal = current;
        goal.arm.lift = 0.8; // within its step on its own
        goal.head_pan = -2.0; // twice the head's step
        let command = safety.command(&k, &current, &goal).unwrap();
        assert!(command.step_limited && !command.clamped);
        assert!((command.goal.head_pan + 1.0).abs() < 1e-12 && (command.goal.arm.lift - 0.65).abs() < 1e-12);
        // A small move inside the limits passes untouched.
        let mut small = current;
        small.arm.arm = 0.25;
        assert_eq!(
            safety.command(&k, &current, &small).unwrap(),
            SafeCommand {
                goal: small,
                clamped: false,
                step_limited: false
            }
        );
        // Into the floor: the wrist pitched down at a low lift.
        let mut low = current;
        low.arm.lift = 0.1;
        let mut floor = low;
        floor.arm.wrist_pitch = -1.2;
        let error = safety.command(&k, &low, &floor).unwrap_err();
        assert!(error.to_string().contains("z = "), "{error}");
    }

    #[test]
    fn a_stowed_robot_may_move_back_into_the_workspace() {
        let k = kinematics();
        let safety = SafetyLimits::default_for(&k);
        // Stow: gripper folded back over the base, grasp centre at y > 0.
        let stowed = StretchJoints {
            arm: ArmJoints {
                lift: 0.4,
                arm: 0.0,
                wrist_yaw: 3.4,
                wrist_pitch: -0.5,
                wrist_roll: 0.0,
            },
            gripper: 0.0,
            head_pan: 0.0,
            head_tilt: 0.0,
        };
        assert!(!safety.workspace.contains(&grasp(&k, &stowed)));
        let mut out = stowed;
        out.arm.arm = 0.3;
        out.arm.wrist_yaw = 2.2;
        let command = safety.command(&k, &stowed, &out).unwrap();
        assert!(safety.workspace.contains(&grasp(&k, &command.goal)));
        // Staying outside (just turning the gripper further back) is refused.
        let mut back = stowed;
        back.arm.wrist_yaw = 3.9;
        assert!(matches!(
            safety.command(&k, &stowed, &back),
            Err(SafetyError::OutsideWorkspace { .. })
        ));
    }

    #[test]
    fn the_default_box_contains_the_useful_reach() {
        let k = kinematics();
        let safety = SafetyLimits::default_for(&k);
        // Reaching straight out at every lift and extension beyond the body: the arm's main use.
        for lift in [0.1, 0.5, 1.1] {
            for arm in [0.1, 0.3, 0.52] {
                let joints = ArmJoints {
                    lift,
                    arm,
                    wrist_yaw: 0.0,
                    wrist_pitch: 0.0,
                    wrist_roll: 0.0,
                };
                let p = k.grasp_pose(&joints).translation.vector;
                assert!(safety.workspace.contains(&[p.x, p.y, p.z]), "{joints:?}: {p}");
            }
        }
        assert_eq!(
            safety.workspace.distance(&[0.0, 0.0, 0.0]),
            (0.2f64 * 0.2 + 0.05 * 0.05).sqrt()
        );
    }
}
