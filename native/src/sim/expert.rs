//! The scripted expert: solves every setting from the simulator's ground truth and marks
//! keyframes the way the paper's demonstrators did, "roughly chosen such that linear
//! interpolation would result in successful completion of the task" (appendix): approach,
//! grasp, lift, carry, place, release, retract; for the oven: reach the handle, grasp, pull
//! or push along the door's arc, release.

use super::scene::{Kitchen, Oven};
use super::task::{ARM_LINE_X, DOOR_RANGE, Task, Truth};
use crate::robot::kinematics::{ArmJoints, StretchKinematics};
use crate::robot::{Action, action_at};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

/// The gripper command (finger angle, rad) when open around a bottle or a handle: about 11 cm
/// between the pads, room for a 6.5 cm bottle approached at an angle.
pub const GRIPPER_OPEN: f64 = 0.30;
/// Open around the oven's handle bar: less, so that the lower finger stays off the counter
/// when the door is open and its handle low.
pub const GRIPPER_OPEN_HANDLE: f64 = 0.20;
/// Closed: below where the pads meet the object, so the servo squeezes (the original system's
/// closed value).
pub const GRIPPER_CLOSED: f64 = -0.20;
/// Wrist roll for a handle grasp: the fingers close vertically around the horizontal bar.
pub const HANDLE_ROLL: f64 = -std::f64::consts::FRAC_PI_2;

/// Where the grasp centre holds the bottle, above its bottom: low on a counter bottle (its
/// weight is low), near the top of a bottle in the sink (the basin's rim is in the way below).
const GRASP_HEIGHT_COUNTER: f64 = 0.12;
const GRASP_HEIGHT_SINK: f64 = 0.15;
/// The most the wrist pitches its nose up toward an open door's handle, rad (the joint's
/// limit is 0.56).
const HANDLE_MAX_PITCH: f64 = 0.5;
/// Nose-down wrist pitch for reaching into the sink, rad.
const SINK_PITCH: f64 = -0.2;
/// Approach and retreat distances.
const APPROACH: f64 = 0.12;

/// One keyframe target: the grasp-centre pose and the gripper.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyframeTarget {
    pub pose: Isometry3<f64>,
    pub gripper: f64,
    pub label: &'static str,
}

/// A plan: the keyframes after the start.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpertPlan {
    pub task: Task,
    pub targets: Vec<KeyframeTarget>,
}

impl ExpertPlan {
    /// Keyframes in a demonstration of this plan: the start and every target.
    pub fn keyframe_count(&self) -> usize {
        self.targets.len() + 1
    }

    /// The action for step `step` (going to target `step`), with the completion fraction the
    /// demo replay teaches: `step / (N - 2)`, N the keyframe count.
    pub fn action(&self, step: usize) -> Option<Action> {
        let target = self.targets.get(step)?;
        let n = self.keyframe_count();
        let completion = step as f64 / (n.saturating_sub(2).max(1)) as f64;
        Some(action_at(&target.pose, target.gripper, completion))
    }
}

/// Why the expert could not plan.
#[derive(Debug, thiserror::Error)]
pub enum ExpertError {
    #[error("the {0} task needs a bottle in the scene")]
    NoBottle(Task),
}

/// The grasp centre cannot come nearer the base than about y = -0.415 (the arm fully in);
/// retreats stop short of that.
fn nearest(y: f64) -> f64 {
    y.min(-0.44)
}

fn pose(rotation: UnitQuaternion<f64>, p: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rotation)
}

/// The gripper's orientation with wrist yaw, pitch and roll as given (the prismatic
/// joints do not turn it, so any lift and extension give the same).
fn orientation(kinematics: &StretchKinematics, yaw: f64, pitch: f64, roll: f64) -> UnitQuaternion<f64> {
    let joints = ArmJoints {
        lift: 0.5,
        arm: 0.2,
        wrist_yaw: yaw,
        wrist_pitch: pitch,
        wrist_roll: roll,
    };
    kinematics.grasp_pose(&joints).rotation
}

/// The wrist yaw that brings a horizontal gripper's grasp centre to `x` with the base still:
/// the grasp centre swings about the yaw axis, so off the arm's line the gripper must turn.
fn yaw_for_x(kinematics: &StretchKinematics, x: f64) -> f64 {
    let at = |yaw: f64| {
        kinematics
            .grasp_pose(&ArmJoints {
                lift: 0.5,
                arm: 0.2,
                wrist_yaw: yaw,
                wrist_pitch: 0.0,
                wrist_roll: 0.0,
            })
            .translation
            .x
    };
    // Bisection on the monotonic part of the swing (|yaw| < 1 rad).
    let (mut lo, mut hi) = (-1.0, 1.0);
    let increasing = at(hi) > at(lo);
    for _ in 0..50 {
        let mid = (lo + hi) / 2.0;
        if (at(mid) < x) == increasing {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (lo + hi) / 2.0
}

/// Plan the task from the ground truth at the start of an episode.
pub fn plan(
    task: Task,
    kitchen: &Kitchen,
    truth: &Truth,
    kinematics: &StretchKinematics,
) -> Result<ExpertPlan, ExpertError> {
    let targets = match task {
        Task::BottleToSink | Task::BottleFromSink => {
            let base = truth.bottle_base.ok_or(ExpertError::NoBottle(task))?;
            let sink = &kitchen.sink;
            let sink_centre = kitchen.sink_floor_centre();
            // Over the sink the gripper tips its nose down (SINK_PITCH) so that its body, which
            // trails 20 cm behind the grasp centre, stays above the counter's front edge.
            let (grasp_height, lift_by, place, place_bottom, grasp_pitch, place_pitch) =
                if task == Task::BottleToSink {
                    // Over the basin's middle, let go a few centimetres above its floor.
                    let place = [sink_centre[0], sink_centre[1]];
                    (
                        GRASP_HEIGHT_COUNTER,
                        0.15,
                        place,
                        sink.floor_z() + 0.07,
                        0.0,
                        SINK_PITCH,
                    )
                } else {
                    // Back on the counter between its front edge and the basin.
                    let spot = kitchen.to_base([sink.centre[0], super::task::COUNTER_SPOT_Y, 0.0]);
                    (
                        GRASP_HEIGHT_SINK,
                        0.20,
                        [spot[0], spot[1]],
                        super::scene::COUNTER_TOP + 0.01,
                        SINK_PITCH,
                        0.0,
                    )
                };
            let grasp = [base[0], base[1], base[2] + grasp_height];
            let rotation = orientation(kinematics, yaw_for_x(kinematics, grasp[0]), grasp_pitch, 0.0);
            let carry_z = grasp[2] + lift_by;
            let place_rotation = orientation(kinematics, yaw_for_x(kinematics, place[0]), place_pitch, 0.0);
            let place_z = place_bottom + grasp_height;
            let open = GRIPPER_OPEN;
            let closed = GRIPPER_CLOSED;
            let t = |rotation, p, gripper, label| KeyframeTarget {
                pose: pose(rotation, p),
                gripper,
                label,
            };
            vec![
                t(
                    rotation,
                    [grasp[0], nearest(grasp[1] + APPROACH), grasp[2]],
                    open,
                    "approach",
                ),
                t(rotation, grasp, open, "at the bottle"),
                t(rotation, grasp, closed, "grasp"),
                t(rotation, [grasp[0], grasp[1], carry_z], closed, "lift"),
                t(place_rotation, [place[0], place[1], carry_z], closed, "carry"),
                t(place_rotation, [place[0], place[1], place_z], closed, "place"),
                t(place_rotation, [place[0], place[1], place_z], open, "release"),
                t(
                    place_rotation,
                    [place[0], place[1], place_z + 0.14],
                    open,
                    "clear the bottle",
                ),
                t(
                    place_rotation,
                    [place[0], nearest(place[1] + 0.25), place_z + 0.14],
                    open,
                    "retract",
                ),
            ]
        }
        Task::OpenOven | Task::CloseOven => {
            let oven: &Oven = &kitchen.oven;
            // The handle faces down once the door is open, so the gripper tilts its nose up
            // toward it as far as the wrist allows (the bar turns in the fingers for the rest).
            let tilt =
                |angle: f64| orientation(kinematics, 0.0, (angle * 0.6).min(HANDLE_MAX_PITCH), HANDLE_ROLL);
            let handle = |angle: f64| {
                let h = kitchen.to_base(oven.handle_at(angle));
                [ARM_LINE_X, h[1], h[2]]
            };
            let (from, to) = if task == Task::OpenOven {
                (0.0, DOOR_RANGE * 0.97)
            } else {
                (truth.door_angle, 0.0)
            };
            let open = GRIPPER_OPEN_HANDLE;
            let closed = GRIPPER_CLOSED;
            let on_arc = |fraction: f64, gripper, label| {
                let angle = from + (to - from) * fraction;
                KeyframeTarget {
                    pose: pose(tilt(angle), handle(angle)),
                    gripper,
                    label,
                }
            };
            let away = |fraction: f64, label| {
                let angle = from + (to - from) * fraction;
                let h = handle(angle);
                KeyframeTarget {
                    pose: pose(tilt(angle), [h[0], nearest(h[1] + APPROACH), h[2] + 0.03]),
                    gripper: open,
                    label,
                }
            };
            vec![
                away(0.0, "approach the handle"),
                on_arc(0.0, open, "at the handle"),
                on_arc(0.0, closed, "grasp the handle"),
                on_arc(0.25, closed, "a quarter"),
                on_arc(0.5, closed, "half"),
                on_arc(0.75, closed, "three quarters"),
                on_arc(1.0, closed, "all the way"),
                on_arc(1.0, open, "release"),
                away(1.0, "retract"),
            ]
        }
    };
    Ok(ExpertPlan { task, targets })
}
