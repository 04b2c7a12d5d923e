//! The paper's four tasks, their settings, the simulator's ground truth and the rubric
//! scorer fed from it.
//!
//! Kept whole: the scored settings, the probes that vary one of their changes at a time and
//! the scorer that reads them share the kitchen's layout constants; split, each part would
//! restate the others' numbers.

use super::scene::{
    BOTTLE_RADIUS, Bottle, COUNTER_BACK, COUNTER_FRONT, COUNTER_TOP, Distractor, Kitchen, Oven, Sink,
};
use super::world::{SimError, id_of, joint_qpos};
use crate::robot::kinematics::{ArmJoints, StretchJoints};
use mujoco_rs::prelude::*;
use saner_shared::rng::Rng;
use saner_shared::rubric::{OvenMoment, OvenScorer, PickPlaceMoment, PickPlaceScorer};
use std::collections::HashSet;

/// A task of the paper, in the order it teaches them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Task {
    BottleToSink,
    BottleFromSink,
    OpenOven,
    CloseOven,
}

impl Task {
    pub const ALL: [Task; 4] = [
        Task::BottleToSink,
        Task::BottleFromSink,
        Task::OpenOven,
        Task::CloseOven,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Task::BottleToSink => "bottle-to-sink",
            Task::BottleFromSink => "bottle-from-sink",
            Task::OpenOven => "open-oven",
            Task::CloseOven => "close-oven",
        }
    }

    pub fn is_oven(self) -> bool {
        matches!(self, Task::OpenOven | Task::CloseOven)
    }
}

impl std::fmt::Display for Task {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Where the oven sits in the kitchen frame (its hinge line's centre) and where the bottle
/// stands on the counter when the task starts there.
const OVEN_HINGE: [f64; 3] = [0.50, -0.66, COUNTER_TOP + 0.03];
const BOTTLE_ON_COUNTER: [f64; 3] = [0.0, COUNTER_SPOT_Y, COUNTER_TOP];
/// How far out on the counter a bottle stands, in front of the sink (kitchen frame y).
pub const COUNTER_SPOT_Y: f64 = -0.535;
/// The grasp centre's x with the wrist straight: the robot is parked so that the object of
/// the task lies on this line, as a person parks it in front of the sink or the oven.
pub const ARM_LINE_X: f64 = -0.021;
/// How far the oven door opens.
pub const DOOR_RANGE: f64 = 1.0;

/// One evaluation or demonstration setting: a seed and a small description.
#[derive(Debug, Clone, PartialEq)]
pub struct Setting {
    pub task: Task,
    /// `demo-0`, `demo-1` (the two demonstrations' settings) or `ood-1` … (out of distribution).
    pub name: &'static str,
    pub description: &'static str,
    pub seed: u64,
    pub in_distribution: bool,
    /// A diagnostic setting ([`probes`]), never part of a score.
    pub probe: bool,
    kind: SettingKind,
}

#[derive(Debug, Clone, PartialEq)]
enum SettingKind {
    Bottle {
        shift: [f64; 3],
        board: bool,
        clutter: u8,
    },
    Oven {
        oven: OvenModel,
        shift: [f64; 3],
        clutter: u8,
    },
}

/// Which toaster oven a setting has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum OvenModel {
    Black,
    Steel,
    Red,
    /// The black oven's shape in the red oven's colours, for a probe.
    BlackPaintedRed,
}

impl Setting {
    /// The same setting for trial `trial`: trial 0 is the setting itself, later trials jitter
    /// the objects and the sensor with seeds of their own.
    pub fn trial(&self, trial: usize) -> Setting {
        Setting {
            seed: self.seed + 100 * trial as u64,
            ..self.clone()
        }
    }

    /// The kitchen for this setting; the seed jitters every placement by a few millimetres,
    /// as no two real resets are the same.
    pub fn kitchen(&self) -> Kitchen {
        let mut rng = Rng::seed_from_u64(self.seed);
        let mut jitter = |scale: f64| (rng.next_f64() * 2.0 - 1.0) * scale;
        let j = [jitter(0.004), jitter(0.004)];
        match &self.kind {
            SettingKind::Bottle {
                shift,
                board,
                clutter,
            } => {
                let in_sink = self.task == Task::BottleFromSink;
                let sink = Sink::STANDARD;
                let (base, offset_x) = if in_sink {
                    let b = [
                        sink.centre[0] + shift[0] + j[0],
                        sink.centre[1] + shift[1] + j[1],
                        sink.floor_z(),
                    ];
                    (b, ARM_LINE_X - sink.centre[0])
                } else {
                    let b = [
                        BOTTLE_ON_COUNTER[0] + shift[0] + j[0],
                        BOTTLE_ON_COUNTER[1] + shift[1] + j[1],
                        COUNTER_TOP,
                    ];
                    (b, ARM_LINE_X - BOTTLE_ON_COUNTER[0])
                };
                let mut distractors = Vec::new();
                let mut base = base;
                if *board {
                    distractors.push(Distractor::board([base[0], base[1], base[2]]));
                    base[2] += 0.03;
                }
                // Clutter stands on the counter beside the bottle, not on its board.
                let around = |dx: f64, dy: f64| [base[0] + dx, base[1] + dy, COUNTER_TOP];
                let clutter_items = [
                    Distractor::mug(around(0.16, 0.0)),
                    Distractor::can(around(-0.15, 0.02)),
                    Distractor::cereal_box([base[0] - 0.05, -0.98, COUNTER_TOP]),
                ];
                // In the sink the clutter stands on the counter beside the basin.
                let clutter_items = if in_sink {
                    [
                        Distractor::mug([sink.centre[0] + 0.30, -0.60, COUNTER_TOP]),
                        Distractor::can([sink.centre[0] - 0.29, -0.62, COUNTER_TOP]),
                        Distractor::sponge([sink.centre[0] + 0.12, -0.55, COUNTER_TOP]),
                    ]
                } else {
                    clutter_items
                };
                distractors.extend(clutter_items.into_iter().take(*clutter as usize));
                Kitchen {
                    offset: [offset_x, 0.0],
                    sink,
                    oven: Oven::black(OVEN_HINGE),
                    bottle: Some(Bottle {
                        base,
                        rgba: [0.25, 0.55, 0.90, 1.0],
                    }),
                    distractors,
                }
            }
            SettingKind::Oven { oven, shift, clutter } => {
                let hinge = [
                    OVEN_HINGE[0] + shift[0] + j[0],
                    OVEN_HINGE[1] + shift[1] + j[1],
                    OVEN_HINGE[2] + shift[2],
                ];
                let mut oven = match oven {
                    OvenModel::Black => Oven::black(hinge),
                    OvenModel::Steel => Oven::steel(hinge),
                    OvenModel::Red => Oven::red(hinge),
                    OvenModel::BlackPaintedRed => {
                        let red = Oven::red(hinge);
                        Oven {
                            name: "black toaster oven painted red",
                            body_rgba: red.body_rgba,
                            door_rgba: red.door_rgba,
                            ..Oven::black(hinge)
                        }
                    }
                };
                oven.door_range = DOOR_RANGE;
                oven.door_angle = if self.task == Task::CloseOven {
                    DOOR_RANGE
                } else {
                    0.0
                };
                let mut distractors = Vec::new();
                if shift[2] > 0.0 {
                    // A raised oven stands on a board of that thickness.
                    let mut board = Distractor::board([hinge[0], hinge[1] - 0.15, COUNTER_TOP]);
                    board.shape = super::scene::DistractorShape::Box([
                        oven.size[0] + 0.04,
                        oven.size[1] + 0.04,
                        shift[2],
                    ]);
                    board.mass = 50.0;
                    distractors.push(board);
                }
                let w = oven.size[0] / 2.0;
                let clutter_items = [
                    Distractor::mug([hinge[0] + w + 0.10, -0.55, COUNTER_TOP]),
                    Distractor::cereal_box([hinge[0] - w - 0.15, -0.75, COUNTER_TOP]),
                    Distractor::sponge([hinge[0] - w - 0.05, -0.50, COUNTER_TOP]),
                ];
                distractors.extend(clutter_items.into_iter().take(*clutter as usize));
                Kitchen {
                    offset: [ARM_LINE_X - OVEN_HINGE[0], 0.0],
                    sink: Sink::STANDARD,
                    oven,
                    bottle: None,
                    distractors,
                }
            }
        }
    }

    /// Where the robot starts: arm retracted above the counter's edge, gripper open and
    /// straight, head turned to the arm side and tilted down at the counter.
    pub fn start_joints(&self) -> StretchJoints {
        // Low enough that the wrist does not fill the head camera's view (it passes a few
        // centimetres under the lens at full lift), high enough that the fingers clear the
        // counter's edge; turned for the handle in the oven tasks, where the fingers stand
        // vertically and need more room below.
        let (lift, roll) = if self.task.is_oven() {
            (0.95, super::expert::HANDLE_ROLL)
        } else {
            (0.85, 0.0)
        };
        StretchJoints {
            arm: ArmJoints {
                lift,
                arm: 0.0,
                wrist_yaw: 0.0,
                wrist_pitch: 0.0,
                wrist_roll: roll,
            },
            gripper: super::expert::GRIPPER_OPEN,
            head_pan: -std::f64::consts::FRAC_PI_2,
            head_tilt: -0.55,
        }
    }

    /// What the rubric needs to know about the task in this setting.
    pub fn state(&self) -> TaskState {
        match self.task {
            Task::BottleToSink => TaskState::PickPlace {
                target: PlaceTarget::InSink,
            },
            Task::BottleFromSink => TaskState::PickPlace {
                target: PlaceTarget::OnCounter,
            },
            Task::OpenOven => TaskState::Oven {
                start: 0.0,
                goal: DOOR_RANGE,
            },
            Task::CloseOven => TaskState::Oven {
                start: DOOR_RANGE,
                goal: 0.0,
            },
        }
    }
}

/// A bottle setting: the bottle moved by `shift` from its demonstrated place, on a cutting
/// board or not, with the first `clutter` distractors around it.
fn bottle(shift: [f64; 3], board: bool, clutter: u8) -> SettingKind {
    SettingKind::Bottle {
        shift,
        board,
        clutter,
    }
}

/// An oven setting: this oven, moved by `shift`, with the first `clutter` distractors.
fn oven(oven: OvenModel, shift: [f64; 3], clutter: u8) -> SettingKind {
    SettingKind::Oven { oven, shift, clutter }
}

/// Every setting of `task`: the two demonstrations' and the out-of-distribution ones of the
/// paper's Figure 1 (objects displaced in all three dimensions, clutter, an unseen oven).
pub fn settings(task: Task) -> Vec<Setting> {
    let base = match task {
        Task::BottleToSink => 1000u64,
        Task::BottleFromSink => 2000,
        Task::OpenOven => 3000,
        Task::CloseOven => 4000,
    };
    let s = |name, description, seed, in_distribution, kind| Setting {
        task,
        name,
        description,
        seed: base + seed,
        in_distribution,
        probe: false,
        kind,
    };
    match task {
        Task::BottleToSink => vec![
            s(
                "demo-0",
                "bottle on the counter in front of the sink",
                0,
                true,
                bottle([0.0, 0.0, 0.0], false, 0),
            ),
            s(
                "demo-1",
                "bottle 3 cm to the left and 2 cm farther",
                1,
                true,
                bottle([0.03, -0.02, 0.0], false, 0),
            ),
            s(
                "ood-1",
                "bottle 5 cm right, 3 cm nearer, raised 3 cm on a cutting board",
                2,
                false,
                bottle([-0.05, 0.03, 0.0], true, 0),
            ),
            s(
                "ood-2",
                "bottle 6 cm left and 4 cm farther, a mug and a can beside it",
                3,
                false,
                bottle([0.06, -0.04, 0.0], false, 2),
            ),
            s(
                "ood-3",
                "bottle 4 cm right on a cutting board, mug, can and cereal box around",
                4,
                false,
                bottle([-0.04, -0.02, 0.0], true, 3),
            ),
        ],
        Task::BottleFromSink => vec![
            s(
                "demo-0",
                "bottle standing in the middle of the sink",
                0,
                true,
                bottle([0.0, 0.0, 0.0], false, 0),
            ),
            s(
                "demo-1",
                "bottle 3 cm left and 2 cm nearer in the sink",
                1,
                true,
                bottle([0.03, 0.02, 0.0], false, 0),
            ),
            s(
                "ood-1",
                "bottle 7 cm right and 5 cm farther in the sink",
                2,
                false,
                bottle([-0.07, -0.05, 0.0], false, 0),
            ),
            s(
                "ood-2",
                "bottle 6 cm left and 4 cm nearer, a mug and a can beside the sink",
                3,
                false,
                bottle([0.06, 0.04, 0.0], false, 2),
            ),
            s(
                "ood-3",
                "bottle near the sink's near wall, clutter on the counter",
                4,
                false,
                bottle([-0.03, 0.06, 0.0], false, 3),
            ),
        ],
        Task::OpenOven | Task::CloseOven => vec![
            s(
                "demo-0",
                "the black toaster oven",
                0,
                true,
                oven(OvenModel::Black, [0.0, 0.0, 0.0], 0),
            ),
            s(
                "demo-1",
                "the steel toaster oven, 2 cm farther back",
                1,
                true,
                oven(OvenModel::Steel, [0.0, -0.02, 0.0], 0),
            ),
            s(
                "ood-1",
                "unseen red oven, 5 cm left and 3 cm farther back",
                2,
                false,
                oven(OvenModel::Red, [0.05, -0.03, 0.0], 0),
            ),
            s(
                "ood-2",
                "unseen red oven raised 3 cm on a board, 4 cm right",
                3,
                false,
                oven(OvenModel::Red, [-0.04, -0.02, 0.03], 0),
            ),
            s(
                "ood-3",
                "unseen red oven 4 cm farther back among clutter",
                4,
                false,
                oven(OvenModel::Red, [0.02, -0.04, 0.0], 3),
            ),
        ],
    }
}

/// Diagnostic settings of `task`: each changes one thing of an unseen setting from a
/// demonstration's, so an evaluation on them says which change a policy fails on (where the
/// object is, what is under or beside it, what colour it is). None is in any score: an
/// experiment evaluates on [`settings`] alone; `saner sim eval --setting probes` runs them.
pub fn probes(task: Task) -> Vec<Setting> {
    let base = 5000 + 1000 * Task::ALL.iter().position(|&t| t == task).unwrap_or(0) as u64;
    let s = |name, description, seed, kind| Setting {
        task,
        name,
        description,
        seed: base + seed,
        in_distribution: false,
        probe: true,
        kind,
    };
    match task {
        Task::BottleToSink => vec![
            s(
                "probe-moved-1",
                "bottle where ood-1 has it, on the bare counter",
                0,
                bottle([-0.05, 0.03, 0.0], false, 0),
            ),
            s(
                "probe-moved-2",
                "bottle where ood-2 has it, nothing beside it",
                1,
                bottle([0.06, -0.04, 0.0], false, 0),
            ),
            s(
                "probe-board",
                "bottle where demo-0 has it, raised on a cutting board",
                2,
                bottle([0.0, 0.0, 0.0], true, 0),
            ),
            s(
                "probe-clutter",
                "bottle where demo-0 has it, mug, can and cereal box around",
                3,
                bottle([0.0, 0.0, 0.0], false, 3),
            ),
        ],
        Task::BottleFromSink => vec![s(
            "probe-clutter",
            "bottle where demo-0 has it, clutter on the counter",
            0,
            bottle([0.0, 0.0, 0.0], false, 3),
        )],
        Task::OpenOven | Task::CloseOven => vec![
            s(
                "probe-red-here",
                "the unseen red oven where demo-1 has the steel one",
                0,
                oven(OvenModel::Red, [0.0, -0.02, 0.0], 0),
            ),
            s(
                "probe-painted",
                "the black oven in the red one's colours, where demo-0 has it",
                1,
                oven(OvenModel::BlackPaintedRed, [0.0, 0.0, 0.0], 0),
            ),
            s(
                "probe-moved-1",
                "the black oven where ood-1 has the red one",
                2,
                oven(OvenModel::Black, [0.05, -0.03, 0.0], 0),
            ),
            s(
                "probe-moved-2",
                "the black oven where ood-2 has the red one, raised on its board",
                3,
                oven(OvenModel::Black, [-0.04, -0.02, 0.03], 0),
            ),
            s(
                "probe-moved-3",
                "the black oven where ood-3 has the red one, among its clutter",
                4,
                oven(OvenModel::Black, [0.02, -0.04, 0.0], 3),
            ),
        ],
    }
}

/// Look a setting (or a probe) up by task and name.
pub fn setting(task: Task, name: &str) -> Option<Setting> {
    settings(task)
        .into_iter()
        .chain(probes(task))
        .find(|s| s.name == name)
}

/// What the task asks for, as the scorer checks it.
#[derive(Debug, Clone, PartialEq)]
pub enum TaskState {
    PickPlace { target: PlaceTarget },
    Oven { start: f64, goal: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlaceTarget {
    InSink,
    OnCounter,
}

/// Names and indices of what the scorer looks at.
#[derive(Debug, Clone)]
pub struct StateIds {
    bottle_body: Option<usize>,
    bottle_geoms: HashSet<usize>,
    door_geoms: HashSet<usize>,
    handle_geom: usize,
    handle_body: usize,
    counter_geoms: HashSet<usize>,
    left_finger_geoms: HashSet<usize>,
    right_finger_geoms: HashSet<usize>,
    gripper_geoms: HashSet<usize>,
    robot_geoms: HashSet<usize>,
    grasp_body: usize,
    pub(crate) door_qpos: usize,
    pub(crate) finger_right_qpos: usize,
}

impl StateIds {
    pub(crate) fn new(m: &MjModel) -> Result<Self, SimError> {
        let geom_name = |g: usize| m.id_to_name(MjtObjBase::mjOBJ_GEOM, g).unwrap_or("");
        let body_name = |b: usize| m.id_to_name(MjtObjBase::mjOBJ_BODY, b).unwrap_or("");
        let base = id_of(m, MjtObjBase::mjOBJ_BODY, "body", "base_link")?;
        let rootid = m.body_rootid();
        let bodyid = m.geom_bodyid();
        let ngeom = bodyid.len();
        let of_body = |prefix: &str| -> HashSet<usize> {
            (0..ngeom)
                .filter(|&g| body_name(bodyid[g] as usize).starts_with(prefix))
                .collect()
        };
        let robot_geoms: HashSet<usize> = (0..ngeom)
            .filter(|&g| rootid[bodyid[g] as usize] as usize == base)
            .collect();
        let named = |prefix: &str| -> HashSet<usize> {
            (0..ngeom).filter(|&g| geom_name(g).starts_with(prefix)).collect()
        };
        let bottle_body = m.name_to_id(MjtObjBase::mjOBJ_BODY, "bottle");
        let mut left = of_body("link_gripper_finger_left");
        left.extend(of_body("link_gripper_fingertip_left"));
        let mut right = of_body("link_gripper_finger_right");
        right.extend(of_body("link_gripper_fingertip_right"));
        let mut gripper = of_body("link_gripper");
        gripper.extend(of_body("link_wrist"));
        Ok(Self {
            bottle_body,
            bottle_geoms: named("bottle"),
            door_geoms: (0..ngeom)
                .filter(|&g| geom_name(g).starts_with("oven_") && geom_name(g) != "oven_body")
                .collect(),
            handle_geom: id_of(m, MjtObjBase::mjOBJ_GEOM, "geom", "oven_handle")?,
            handle_body: id_of(m, MjtObjBase::mjOBJ_BODY, "body", "oven_handle")?,
            counter_geoms: named("counter_"),
            left_finger_geoms: left,
            right_finger_geoms: right,
            gripper_geoms: gripper,
            robot_geoms,
            grasp_body: id_of(m, MjtObjBase::mjOBJ_BODY, "body", "link_grasp_center")?,
            door_qpos: joint_qpos(m, "oven_door")?,
            finger_right_qpos: joint_qpos(m, "joint_gripper_finger_right")?,
        })
    }
}

/// The simulator's ground truth, for the scripted expert and the scorer.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    /// The bottle's bottom centre and its up axis, base frame.
    pub bottle_base: Option<[f64; 3]>,
    pub bottle_up: Option<[f64; 3]>,
    pub door_angle: f64,
    /// The handle bar's axis centre, base frame.
    pub handle: [f64; 3],
    pub grasp_centre: [f64; 3],
    pub contacts: Contacts,
}

/// Which touches are happening.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Contacts {
    pub left_finger_bottle: bool,
    pub right_finger_bottle: bool,
    pub robot_bottle: bool,
    pub left_finger_handle: bool,
    pub right_finger_handle: bool,
    pub robot_door: bool,
    pub gripper_counter: bool,
}

impl Truth {
    pub(crate) fn read(data: &super::world::Data, ids: &StateIds) -> Self {
        let xpos = data.xpos();
        let xmat = data.xmat();
        let (bottle_base, bottle_up) = match ids.bottle_body {
            Some(b) => (Some(xpos[b]), Some([xmat[b][2], xmat[b][5], xmat[b][8]])),
            None => (None, None),
        };
        let mut c = Contacts::default();
        for contact in data.contact() {
            if contact.dist > 0.001 {
                continue;
            }
            let [g1, g2] = [contact.geom[0] as usize, contact.geom[1] as usize];
            for (a, b) in [(g1, g2), (g2, g1)] {
                let robot = ids.robot_geoms.contains(&a);
                if !robot {
                    continue;
                }
                let left = ids.left_finger_geoms.contains(&a);
                let right = ids.right_finger_geoms.contains(&a);
                if ids.bottle_geoms.contains(&b) {
                    c.robot_bottle = true;
                    c.left_finger_bottle |= left;
                    c.right_finger_bottle |= right;
                }
                if b == ids.handle_geom {
                    c.left_finger_handle |= left;
                    c.right_finger_handle |= right;
                }
                if ids.door_geoms.contains(&b) {
                    c.robot_door = true;
                }
                if ids.counter_geoms.contains(&b) && ids.gripper_geoms.contains(&a) {
                    c.gripper_counter = true;
                }
            }
        }
        Truth {
            bottle_base,
            bottle_up,
            door_angle: data.qpos()[ids.door_qpos],
            handle: xpos[ids.handle_body],
            grasp_centre: xpos[ids.grasp_body],
            contacts: c,
        }
    }
}

/// Watches an episode and keeps the rubric's best score.
#[derive(Debug, Clone)]
pub struct TaskMonitor {
    state: TaskState,
    kitchen_sink: ([f64; 2], [f64; 2], f64),
    start_bottom: f64,
    pick: PickPlaceScorer,
    oven: OvenScorer,
}

/// How far the hand must be from the object to count as disengaged.
const CLEARANCE: f64 = 0.03;

impl TaskMonitor {
    pub(crate) fn new(
        state: TaskState,
        kitchen: &Kitchen,
        data: &super::world::Data,
        ids: &StateIds,
    ) -> Self {
        let truth = Truth::read(data, ids);
        let start_bottom = truth.bottle_base.map(|b| b[2]).unwrap_or(0.0);
        let [x, y, floor] = kitchen.sink_floor_centre();
        let kitchen_sink = ([x, y], kitchen.sink.inner, floor);
        Self {
            state,
            kitchen_sink,
            start_bottom,
            pick: PickPlaceScorer::new(),
            oven: OvenScorer::new(),
        }
    }

    pub(crate) fn observe(&mut self, data: &super::world::Data, ids: &StateIds) {
        let truth = Truth::read(data, ids);
        let c = truth.contacts;
        match &self.state {
            TaskState::PickPlace { target } => {
                let (Some(base), Some(up)) = (truth.bottle_base, truth.bottle_up) else {
                    return;
                };
                // The lowest point of a tilted cylinder's bottom rim.
                let tilt_sin = (1.0 - up[2] * up[2]).max(0.0).sqrt();
                let bottom = base[2] - BOTTLE_RADIUS * tilt_sin;
                let (centre, inner, floor) = self.kitchen_sink;
                let in_sink_footprint = (base[0] - centre[0]).abs() < inner[0] / 2.0
                    && (base[1] - centre[1]).abs() < inner[1] / 2.0;
                let at_target = match target {
                    PlaceTarget::InSink => {
                        in_sink_footprint && base[2] < COUNTER_TOP && base[2] >= floor - 0.01
                    }
                    PlaceTarget::OnCounter => {
                        let margin = BOTTLE_RADIUS + 0.01;
                        let clear_of_sink = (base[0] - centre[0]).abs() > inner[0] / 2.0 + margin
                            || (base[1] - centre[1]).abs() > inner[1] / 2.0 + margin;
                        clear_of_sink
                            && up[2] > 0.85
                            && (base[2] - COUNTER_TOP).abs() < 0.045
                            && base[1] < COUNTER_FRONT - BOTTLE_RADIUS
                            && base[1] > COUNTER_BACK
                    }
                };
                let g = truth.grasp_centre;
                let axis_distance = {
                    // Distance from the grasp centre to the bottle's axis segment.
                    let d = [g[0] - base[0], g[1] - base[1], g[2] - base[2]];
                    let along =
                        (d[0] * up[0] + d[1] * up[1] + d[2] * up[2]).clamp(0.0, super::scene::BOTTLE_HEIGHT);
                    let p = [d[0] - along * up[0], d[1] - along * up[1], d[2] - along * up[2]];
                    (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()
                };
                self.pick.observe(&PickPlaceMoment {
                    both_fingers_touch: c.left_finger_bottle && c.right_finger_bottle,
                    raised_by: bottom - self.start_bottom,
                    at_target,
                    hand_clear: !c.robot_bottle && axis_distance > BOTTLE_RADIUS + CLEARANCE,
                });
            }
            TaskState::Oven { start, goal } => {
                let progress = (truth.door_angle - start) / (goal - start);
                let h = truth.handle;
                let g = truth.grasp_centre;
                // Distance to the bar's axis, which runs along x.
                let off_bar = ((g[1] - h[1]).powi(2) + (g[2] - h[2]).powi(2)).sqrt();
                self.oven.observe(&OvenMoment {
                    both_fingers_touch_handle: c.left_finger_handle && c.right_finger_handle,
                    robot_touches_door: c.robot_door,
                    progress,
                    gripper_touches_counter: c.gripper_counter,
                    hand_clear: !c.robot_door && off_bar > 0.04,
                });
            }
        }
    }

    pub fn score(&self) -> f32 {
        match self.state {
            TaskState::PickPlace { .. } => self.pick.score(),
            TaskState::Oven { .. } => self.oven.score(),
        }
    }
}
