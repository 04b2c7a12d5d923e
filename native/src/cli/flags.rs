//! Flag groups that several commands flatten, each turned into its subsystem's settings.

use crate::robot::kinematics::{IkOptions, StretchJoints};
use crate::robot::safety::{SafetyBounds, StepLimit};
use crate::ros2::DdsConfig;
use crate::ros2::bridge::{ArmJointName, BridgeOptions, ServiceLayout};
use crate::ros2::names::{Remap, RosNames};
use crate::ros2::topics;
use crate::sim::SimConfig;
use anyhow::Context;
use clap::Args;
use saner_shared::pipeline::{ColourJitter, TargetShift};
use std::net::IpAddr;
use std::path::PathBuf;

/// The training augmentation that moves the object an action is about against the rest of the
/// scene (`saner_shared::pipeline::TargetShift`).
#[derive(Debug, Clone, Default, Args)]
pub struct TargetShiftFlags {
    /// Train with the scene near each sample's demonstrated position (a vertical column of
    /// --target-shift-radius around it) moved, with the position, by a random offset of up to
    /// this much in x and y (metres) and half of it in z, against the rest of the scene and
    /// the gripper: the object an action is about moves as it does in settings the policy has
    /// never seen, which two demonstrations a few centimetres apart barely show (RESULTS.md
    /// measures it). 0 turns it off. Default: off, or what the run resumed or the profile
    /// sets.
    #[arg(long, value_name = "M")]
    pub target_shift: Option<f32>,

    /// The radius of the column --target-shift moves, in metres. Default: 0.15, or the radius
    /// already set.
    #[arg(long, value_name = "M")]
    pub target_shift_radius: Option<f32>,

    /// A band beyond the column's radius, in metres, over which --target-shift fades out
    /// (a half cosine from the whole offset to none), so a surface crossing the column's
    /// edge, an oven door around its handle or a sink's basin, bends instead of being cut.
    /// Default: 0 (a hard edge), or the taper already set.
    #[arg(long, value_name = "M")]
    pub target_shift_taper: Option<f32>,
}

/// The radius of the column moved when nothing else sets one: a bottle and the table under
/// it, or the sink's basin, but not the whole counter.
pub const DEFAULT_TARGET_SHIFT_RADIUS: f32 = 0.15;

impl TargetShiftFlags {
    /// The shift these flags give on top of `default` (what a profile or a resumed run has).
    pub fn resolve(&self, default: Option<TargetShift>) -> anyhow::Result<Option<TargetShift>> {
        if let Some(max) = self.target_shift
            && !(max.is_finite() && (0.0..=0.5).contains(&max))
        {
            anyhow::bail!("--target-shift must be between 0 and 0.5 m, not {max}");
        }
        if let Some(radius) = self.target_shift_radius
            && !(radius.is_finite() && radius > 0.0)
        {
            anyhow::bail!("--target-shift-radius must be a positive length in metres, not {radius}");
        }
        if let Some(taper) = self.target_shift_taper
            && !(taper.is_finite() && taper >= 0.0)
        {
            anyhow::bail!("--target-shift-taper must be 0 or a positive length in metres, not {taper}");
        }
        let radius = self
            .target_shift_radius
            .or(default.map(|d| d.radius))
            .unwrap_or(DEFAULT_TARGET_SHIFT_RADIUS);
        let taper = self
            .target_shift_taper
            .or(default.map(|d| d.taper))
            .unwrap_or(0.0);
        Ok(match self.target_shift {
            Some(max) if max > 0.0 => Some(TargetShift::up_to(max, radius).with_taper(taper)),
            Some(_) => None,
            None => default.map(|d| TargetShift { radius, taper, ..d }),
        })
    }
}

/// The training augmentation that recolours each sample's scene
/// (`saner_shared::pipeline::ColourJitter`).
#[derive(Debug, Clone, Default, Args)]
pub struct ColourJitterFlags {
    /// Train with each sample's scene colours changed by one random gain (within 1 ± this) and
    /// offset (within ± half of it, colours in 0..1) per colour channel, the gripper's own
    /// points left as they are, so that a policy trained on a black and a steel oven cannot
    /// tell an oven by its colour alone (RESULTS.md measures it on the unseen red one). 0
    /// turns it off. Default: off, or what the profile sets.
    #[arg(long, value_name = "S")]
    pub colour_jitter: Option<f32>,
}

impl ColourJitterFlags {
    /// The jitter these flags give on top of `default` (what a profile has).
    pub fn resolve(&self, default: Option<ColourJitter>) -> anyhow::Result<Option<ColourJitter>> {
        augmentation_level(
            self.colour_jitter,
            default,
            "--colour-jitter",
            "",
            1.0,
            ColourJitter::up_to,
        )
    }
}

/// The training augmentation that moves each sample's current gripper pose
/// (`saner_shared::pipeline::Augmentation::gripper_shift`).
#[derive(Debug, Clone, Default, Args)]
pub struct GripperShiftFlags {
    /// Train with each sample's current gripper pose (where its box is cut and its lattice
    /// placed) moved by a random offset of up to this much on each axis (metres), the
    /// demonstrated next pose left as it is: a policy learns to reach a keyframe from near the
    /// last one, as its own steps leave it in closed loop (RESULTS.md measures it). At most
    /// 0.03, which the gripper's box still covers. 0 turns it off. Default: off, or what the
    /// profile sets.
    #[arg(long, value_name = "M")]
    pub gripper_shift: Option<f32>,
}

impl GripperShiftFlags {
    /// The half-ranges these flags give on top of `default` (what a profile has).
    pub fn resolve(&self, default: Option<[f32; 3]>) -> anyhow::Result<Option<[f32; 3]>> {
        augmentation_level(self.gripper_shift, default, "--gripper-shift", " m", 0.03, |m| {
            [m; 3]
        })
    }
}

/// An augmentation flag's rule: unset keeps `default`, 0 turns it off, a level in `(0, max]`
/// sets it through `make`, anything else is refused naming `flag`.
fn augmentation_level<T>(
    level: Option<f32>,
    default: Option<T>,
    flag: &str,
    unit: &str,
    max: f32,
    make: impl Fn(f32) -> T,
) -> anyhow::Result<Option<T>> {
    match level {
        None => Ok(default),
        Some(v) if !(v.is_finite() && (0.0..=max).contains(&v)) => {
            anyhow::bail!("{flag} must be between 0 and {max}{unit}, not {v}")
        }
        Some(v) if v > 0.0 => Ok(Some(make(v))),
        Some(_) => Ok(None),
    }
}

/// Options every simulator command shares.
#[derive(Debug, Clone, Args)]
pub struct SimFlags {
    /// The robot's URDF (a calibrated one of your own, say). Default: $SANER_STRETCH_URDF,
    /// which the scripts point at the Stretch 3 SE3 dex wrist + SG3 gripper model.
    #[arg(long, value_name = "FILE")]
    pub urdf: Option<PathBuf>,

    /// Probability that a depth pixel reads nothing, as a real D435i loses about a third.
    #[arg(long, default_value_t = 0.0)]
    pub depth_dropout: f32,

    /// Render at this image width (the height follows; the field of view stays that of the
    /// 640 x 480 D435i).
    #[arg(long, default_value_t = 640)]
    pub width: usize,

    #[command(flatten)]
    pub ik: IkFlags,

    #[command(flatten)]
    pub safety: SafetyFlags,
}

/// A deployment's narrower safety limits, on the simulator and the real robot alike. Given
/// more than once (or in the settings file too), they combine to the strictest: the smallest
/// box and the smallest step of each joint.
#[derive(Debug, Clone, Args)]
pub struct SafetyFlags {
    /// The lower corner of the box the grasp centre must stay in, "x,y,z" m in base_link.
    /// Only a box inside the default one is taken. Default: -0.45,-1.10,0.05.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_point, allow_hyphen_values = true)]
    pub workspace_min: Vec<[f64; 3]>,

    /// The upper corner of that box. Default: 0.45,-0.20,1.40.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_point, allow_hyphen_values = true)]
    pub workspace_max: Vec<[f64; 3]>,

    /// The largest change of one joint in one command (repeatable), e.g. `lift=0.1`: m for
    /// lift and arm, rad for the rest. At most the defaults: lift 0.3, arm 0.3, wrist_yaw,
    /// wrist_pitch, wrist_roll and gripper 1.2, head_pan and head_tilt 1.0.
    #[arg(long = "max-step", value_name = "JOINT=STEP")]
    pub max_step: Vec<StepLimit>,
}

fn parse_point(text: &str) -> Result<[f64; 3], String> {
    let coordinates: Vec<f64> = text
        .split(',')
        .map(|c| c.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect::<Option<_>>()
        .ok_or_else(|| format!("{text:?} is not three numbers x,y,z"))?;
    <[f64; 3]>::try_from(coordinates).map_err(|_| format!("{text:?} is not three numbers x,y,z"))
}

impl SafetyFlags {
    /// The bounds these flags give, the strictest of each given more than once. Each value
    /// given must itself be inside the defaults: one that is not is refused even where a
    /// stricter one hides it, since it is a mistake.
    pub fn bounds(&self) -> anyhow::Result<SafetyBounds> {
        let defaults = SafetyBounds::default();
        for (flag, corners, lower) in [
            ("workspace-min", &self.workspace_min, true),
            ("workspace-max", &self.workspace_max, false),
        ] {
            for corner in corners {
                let mut one = defaults;
                *(if lower {
                    &mut one.workspace.min
                } else {
                    &mut one.workspace.max
                }) = *corner;
                one.check()
                    .with_context(|| format!("--{flag} {},{},{}", corner[0], corner[1], corner[2]))?;
            }
        }
        for limit in &self.max_step {
            let name = SafetyBounds::STEP_NAMES[limit.joint];
            defaults
                .with_steps([*limit])
                .with_context(|| format!("--max-step {name}={}", limit.step))?;
        }
        let mut bounds = defaults;
        let strictest = |corners: &[[f64; 3]], pick: fn(f64, f64) -> f64| {
            corners
                .iter()
                .copied()
                .reduce(|a, b| std::array::from_fn(|i| pick(a[i], b[i])))
        };
        if let Some(min) = strictest(&self.workspace_min, f64::max) {
            bounds.workspace.min = min;
        }
        if let Some(max) = strictest(&self.workspace_max, f64::min) {
            bounds.workspace.max = max;
        }
        let mut steps: [Option<f64>; 8] = [None; 8];
        for limit in &self.max_step {
            let step = &mut steps[limit.joint];
            *step = Some(step.map_or(limit.step, |s| s.min(limit.step)));
        }
        let default_steps = defaults.max_step.to_array();
        bounds.max_step =
            StretchJoints::from_array(std::array::from_fn(|j| steps[j].unwrap_or(default_steps[j])));
        Ok(bounds)
    }
}

/// When the IK calls a target unreachable, on the simulator and the real robot alike.
#[derive(Debug, Clone, Args)]
pub struct IkFlags {
    /// A target the IK misses by more than this (m) is unreachable: the episode ends and the
    /// robot does not move. With the base still the arm has 5 degrees of freedom, so most
    /// 6-D targets are met only in a least-squares sense.
    #[arg(long, default_value_t = 0.01)]
    pub ik_position_tolerance: f64,

    /// The same for the orientation, rad.
    #[arg(long, default_value_t = 0.35)]
    pub ik_angle_tolerance: f64,
}

impl IkFlags {
    pub fn options(&self) -> IkOptions {
        IkOptions {
            position_tolerance: self.ik_position_tolerance,
            angle_tolerance: self.ik_angle_tolerance,
            ..IkOptions::default()
        }
    }
}

impl SimFlags {
    pub fn config(&self) -> anyhow::Result<SimConfig> {
        Ok(SimConfig {
            urdf: self.urdf.clone(),
            depth_dropout: self.depth_dropout,
            width: self.width,
            ik: self.ik.options(),
            safety: self.safety.bounds()?,
        })
    }
}

/// Where DDS runs: the domain and the network interfaces .
#[derive(Debug, Clone, Args)]
pub struct DdsFlags {
    /// The DDS domain (0-232): agent and robot must use the same one. Default:
    /// $ROS_DOMAIN_ID, else 0.
    #[arg(long, default_value_t = crate::ros2::default_domain(), value_parser = clap::value_parser!(u16).range(0..=232))]
    pub domain_id: u16,

    /// The local addresses DDS announces and multicasts on (repeatable). Loopback only by
    /// default: the agent runs on the robot's own computer. Give the robot network's
    /// address of this machine to reach a robot elsewhere.
    #[arg(long = "dds-interface", value_name = "IP", default_values_t = [IpAddr::from([127, 0, 0, 1])])]
    pub interfaces: Vec<IpAddr>,

    /// Put every ROS 2 name Saner reads or writes under this namespace, as for a robot
    /// launched under one (`/kitchen`: `/kitchen/camera/color/image_raw`,
    /// `/kitchen/saner/cloud`). Default: the root, the Stretch's own names.
    #[arg(long = "namespace", value_name = "NS", default_value = "/")]
    pub namespace: String,

    /// Remap a name, ROS-style, e.g. `/camera/color/image_raw:=/my/camera` (repeatable).
    /// FROM is a name as the Stretch and Saner use it (an unknown one is refused, listing
    /// them); an absolute TO is used as it is, a relative one goes under --namespace.
    #[arg(long = "remap", value_name = "FROM:=TO")]
    pub remaps: Vec<Remap>,
}

impl DdsFlags {
    pub fn config(&self) -> anyhow::Result<DdsConfig> {
        let names = RosNames::new(&self.namespace, self.remaps.clone(), &topics::known_names())
            .context("--namespace / --remap")?;
        Ok(DdsConfig {
            domain_id: self.domain_id,
            interfaces: self.interfaces.clone(),
            names,
        })
    }
}

/// How the bridge judges and commands the robot.
#[derive(Debug, Clone, Args)]
pub struct BridgeFlags {
    /// An observation older than this (ms) is stale: the robot is not commanded, and a
    /// motion in progress is cancelled.
    #[arg(long = "stale-after-ms", value_name = "MS", default_value_t = 500)]
    pub stale_after_ms: u64,

    /// Colour and depth images pair when their stamps are at most this far apart (ms).
    #[arg(long = "pair-tolerance-ms", value_name = "MS", default_value_t = 20)]
    pub pair_tolerance_ms: u64,

    /// The longest one motion may take (s); then it is cancelled.
    #[arg(long = "goal-timeout", value_name = "S", default_value_t = 30.0)]
    pub goal_timeout_s: f64,

    /// How long to wait at start for the topics and the driver's action (s).
    #[arg(long = "connect-timeout", value_name = "S", default_value_t = 20.0)]
    pub connect_timeout_s: f64,

    /// The arm's joint name in trajectory goals.
    #[arg(long, value_enum, default_value_t = ArmJointName::JointArm)]
    pub arm_joint: ArmJointName,

    /// How services and actions are laid out on DDS: as rmw_fastrtps (Humble's default, the
    /// Stretch's) and saner sim serve do, or as rmw_cyclonedds_cpp does.
    #[arg(long, value_enum, default_value_t = ServiceLayout::Fastrtps)]
    pub service_layout: ServiceLayout,
}

impl BridgeFlags {
    pub fn options(&self) -> BridgeOptions {
        BridgeOptions {
            stale_after_ms: self.stale_after_ms,
            pair_tolerance_ms: self.pair_tolerance_ms,
            goal_timeout_s: self.goal_timeout_s,
            connect_timeout_s: self.connect_timeout_s,
            arm_joint: self.arm_joint,
            service_layout: self.service_layout,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flags(target_shift: Option<f32>, target_shift_radius: Option<f32>) -> TargetShiftFlags {
        TargetShiftFlags {
            target_shift,
            target_shift_radius,
            target_shift_taper: None,
        }
    }

    /// Unset flags keep what the profile or the resumed run has; a size sets one with the
    /// radius given, kept or the default; 0 turns it off; a bad value is refused.
    #[test]
    fn colour_jitter_flags_override_a_default_only_where_given() {
        let flags = |colour_jitter| ColourJitterFlags { colour_jitter };
        let set = ColourJitter::up_to(0.5);
        assert_eq!(flags(None).resolve(Some(set)).unwrap(), Some(set));
        assert_eq!(flags(None).resolve(None).unwrap(), None);
        assert_eq!(
            flags(Some(0.0)).resolve(Some(set)).unwrap(),
            None,
            "0 turns it off"
        );
        assert_eq!(
            flags(Some(0.8)).resolve(None).unwrap(),
            Some(ColourJitter {
                gain: 0.8,
                offset: 0.4
            })
        );
        for bad in [-0.1, 1.5, f32::NAN] {
            let err = flags(Some(bad)).resolve(None).unwrap_err().to_string();
            assert!(err.contains("--colour-jitter"), "{err}");
        }
    }

    #[test]
    fn gripper_shift_flags_override_a_default_only_where_given() {
        let flags = |gripper_shift| GripperShiftFlags { gripper_shift };
        let set = Some([0.01; 3]);
        assert_eq!(flags(None).resolve(set).unwrap(), set);
        assert_eq!(flags(Some(0.0)).resolve(set).unwrap(), None, "0 turns it off");
        assert_eq!(flags(Some(0.02)).resolve(None).unwrap(), Some([0.02; 3]));
        for bad in [-0.01, 0.05, f32::INFINITY] {
            let err = flags(Some(bad)).resolve(None).unwrap_err().to_string();
            assert!(err.contains("--gripper-shift"), "{err}");
        }
    }

    #[test]
    fn target_shift_flags_override_a_default_only_where_given() {
        let set = TargetShift::up_to(0.06, 0.3);
        assert_eq!(flags(None, None).resolve(None).unwrap(), None);
        assert_eq!(flags(None, None).resolve(Some(set)).unwrap(), Some(set));
        assert_eq!(
            flags(Some(0.04), None).resolve(None).unwrap(),
            Some(TargetShift {
                radius: DEFAULT_TARGET_SHIFT_RADIUS,
                half_range: [0.04, 0.04, 0.02],
                taper: 0.0,
            })
        );
        assert_eq!(
            flags(Some(0.04), None).resolve(Some(set)).unwrap(),
            Some(TargetShift::up_to(0.04, 0.3))
        );
        assert_eq!(
            flags(None, Some(0.1)).resolve(Some(set)).unwrap(),
            Some(TargetShift::up_to(0.06, 0.1))
        );
        assert_eq!(flags(Some(0.0), None).resolve(Some(set)).unwrap(), None);
        let tapered = |taper| TargetShiftFlags {
            target_shift_taper: Some(taper),
            ..flags(Some(0.04), None)
        };
        assert_eq!(
            tapered(0.1).resolve(None).unwrap(),
            Some(TargetShift::up_to(0.04, DEFAULT_TARGET_SHIFT_RADIUS).with_taper(0.1))
        );
        let set_tapered = set.with_taper(0.1);
        assert_eq!(
            flags(None, Some(0.2)).resolve(Some(set_tapered)).unwrap(),
            Some(TargetShift::up_to(0.06, 0.2).with_taper(0.1)),
            "a taper already set is kept"
        );
        for (bad, flag) in [
            (flags(Some(0.9), None), "--target-shift must be"),
            (flags(Some(f32::NAN), None), "--target-shift must be"),
            (flags(Some(0.05), Some(0.0)), "--target-shift-radius must be"),
            (tapered(-0.1), "--target-shift-taper must be"),
            (tapered(f32::NAN), "--target-shift-taper must be"),
        ] {
            let err = bad.resolve(None).unwrap_err().to_string();
            assert!(err.contains(flag), "{err}");
        }
    }
}
