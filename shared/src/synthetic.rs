//! A synthetic kitchen seen by the Stretch's head camera, ray-cast analytically.
//!
//! It stands in for real frames where no robot and no simulator are at hand: the main job's
//! pipeline run, the benchmarks at the real frame size, and tests. The camera has the real
//! intrinsics and sideways mount, depth is quantised to 0.1 mm and dropped out at random like
//! the D435i's, and the scene is laid out in the robot's base frame (x forward, y left, z up;
//! the arm reaches toward -y) as a kitchen counter beside the robot: a sink, a bottle, a
//! toaster oven with a handle, a mug and a box, and the gripper itself.

use crate::camera::{DEPTH_UNITS_PER_METRE, ImageOrientation, STRETCH_HEAD_INTRINSICS, rotate_clockwise};
use crate::demo::{Demonstration, Keyframe, Observation};
use crate::geometry::{Pose, look_along, pose_from_translation_quaternion};
use crate::rng::Rng;
use nalgebra::{Point3, Vector3};

/// Sensor image size of the head camera (landscape).
pub const SENSOR_WIDTH: usize = 640;
pub const SENSOR_HEIGHT: usize = 480;

#[derive(Debug, Clone, Copy)]
enum Shape {
    /// The floor, `z = 0`.
    Floor,
    /// A box with half extents in its own frame.
    Box { pose: Pose, half: [f32; 3] },
    /// An upright cylinder standing on `base`.
    Cylinder {
        base: [f32; 3],
        radius: f32,
        height: f32,
    },
}

#[derive(Debug, Clone, Copy)]
struct Primitive {
    shape: Shape,
    color: [u8; 3],
}

/// The scene and the episode's two end-effector poses: where the gripper starts (context
/// frame) and where it is now, next to the bottle (current frame).
#[derive(Debug, Clone)]
pub struct SyntheticKitchen {
    primitives: Vec<Primitive>,
    /// The bottle's base centre, before the layout offset.
    bottle_base: [f32; 3],
    base_from_camera: Pose,
    /// Fraction of valid depth pixels read as zero, as a real sensor drops some.
    pub depth_dropout: f32,
    pub seed: u64,
}

/// Which moment of the episode to render.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Moment {
    /// The episode's first frame: gripper raised and back.
    Start,
    /// Now: gripper open just before the bottle.
    Now,
}

/// The grasp frame's x (approach) points along -y, away from the robot; z is up.
/// Quaternion of the rotation with columns x = (0,-1,0), y = (1,0,0), z = (0,0,1).
pub const APPROACH_QUATERNION: [f32; 4] = [
    0.0,
    0.0,
    -std::f32::consts::FRAC_1_SQRT_2,
    std::f32::consts::FRAC_1_SQRT_2,
];

/// Where the bottle stands when it is not moved: the centre of its base.
const BOTTLE_BASE: [f32; 3] = [0.12, -0.53, 0.9];

/// The gripper's resting pose at the start of an episode, raised and back.
const START_EE: [f32; 3] = [0.05, -0.30, 1.12];

/// The bottle's radius: 7 cm across.
const BOTTLE_RADIUS: f32 = 0.035;

const OVEN_CENTRE: [f32; 3] = [0.42, -0.62, 1.035];
const OVEN_COLOUR: [u8; 3] = [40, 40, 45];
const HANDLE_COLOUR: [u8; 3] = [200, 200, 205];

/// Where the gripper closes on the toaster oven's handle bar.
const HANDLE: [f32; 3] = [0.42, -0.44, 1.11];

/// The pre-grasp pose relative to the bottle's base: 13 cm in front of its axis, 10 cm up.
const PRE_GRASP_FROM_BOTTLE: [f32; 3] = [0.0, 0.13, 0.10];

/// The grasp relative to the bottle's base: on its axis, 10 cm up.
const GRASP_FROM_BOTTLE: [f32; 3] = [0.0, 0.0, 0.10];

fn approach_pose(t: [f32; 3]) -> Pose {
    pose_from_translation_quaternion(shifted(t), APPROACH_QUATERNION).unwrap_or_else(|_| Pose::identity())
}

fn offset(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    std::array::from_fn(|i| a[i] + b[i])
}

/// Shifts every fixed object of the scene off the round numbers it is laid out in. A surface
/// exactly on a voxel border (a counter top at 0.900 m with 1 cm voxels) splits its points
/// between two voxel layers by rounding alone and doubles its pooled points, which no real
/// kitchen does; the pooled cloud then shrinks by a fifth under the slightest noise.
const LAYOUT_OFFSET: [f32; 3] = [0.0031, -0.0047, 0.0063];

fn shifted(p: [f32; 3]) -> [f32; 3] {
    std::array::from_fn(|a| p[a] + LAYOUT_OFFSET[a])
}

fn boxed(center: [f32; 3], half: [f32; 3], color: [u8; 3]) -> Primitive {
    let [x, y, z] = shifted(center);
    Primitive {
        shape: Shape::Box {
            pose: Pose::translation(x, y, z),
            half,
        },
        color,
    }
}

/// The gripper in a frame: its pose and its opening (the action's gripper value).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperState {
    pub base_from_ee: Pose,
    pub opening: f32,
}

/// How far the bottle may be moved from its usual place along x and y, in metres, keeping it
/// on the counter, clear of the toaster oven and the sink.
pub const BOTTLE_SHIFT_X: (f32, f32) = (-0.07, 0.04);
pub const BOTTLE_SHIFT_Y: (f32, f32) = (-0.06, 0.06);

impl SyntheticKitchen {
    /// The default kitchen; `seed` drives depth dropout and colour noise.
    pub fn new(seed: u64) -> Self {
        Self::with_bottle_shift(seed, [0.0, 0.0])
    }

    /// The kitchen with the bottle moved by `shift` (x, y) on the counter, clamped to
    /// [`BOTTLE_SHIFT_X`] and [`BOTTLE_SHIFT_Y`].
    pub fn with_bottle_shift(seed: u64, shift: [f32; 2]) -> Self {
        let shift = [
            shift[0].clamp(BOTTLE_SHIFT_X.0, BOTTLE_SHIFT_X.1),
            shift[1].clamp(BOTTLE_SHIFT_Y.0, BOTTLE_SHIFT_Y.1),
        ];
        let bottle_base = [
            BOTTLE_BASE[0] + shift[0],
            BOTTLE_BASE[1] + shift[1],
            BOTTLE_BASE[2],
        ];
        let counter = [182, 170, 150];
        let steel = [150, 155, 160];
        let mut primitives = vec![
            Primitive {
                shape: Shape::Floor,
                color: [120, 110, 100],
            },
            // Counter, 0.9 m high and 0.6 m deep, from y = -0.35 to -0.95, with a sink gap
            // between x = -0.4 and 0.
            boxed([-0.725, -0.65, 0.45], [0.325, 0.3, 0.45], counter),
            boxed([0.575, -0.65, 0.45], [0.575, 0.3, 0.45], counter),
            // Sink basin 0.2 m deep: bottom and four walls.
            boxed([-0.2, -0.65, 0.69], [0.2, 0.3, 0.01], steel),
            boxed([-0.2, -0.36, 0.8], [0.2, 0.01, 0.1], steel),
            boxed([-0.2, -0.94, 0.8], [0.2, 0.01, 0.1], steel),
            boxed([-0.39, -0.65, 0.8], [0.01, 0.3, 0.1], steel),
            boxed([-0.01, -0.65, 0.8], [0.01, 0.3, 0.1], steel),
            // Back wall.
            boxed([0.0, -1.0, 1.3], [2.0, 0.05, 1.3], [225, 225, 215]),
            // Toaster oven on the counter, door facing the robot, with a handle.
            boxed(OVEN_CENTRE, [0.22, 0.18, 0.135], OVEN_COLOUR),
            boxed([0.42, -0.435, 1.11], [0.15, 0.006, 0.008], HANDLE_COLOUR),
        ];
        // Bottle: a partly filled 0.5 l bottle, 7 cm across and 22 cm tall, on the counter in
        // front of the gripper.
        primitives.push(Primitive {
            shape: Shape::Cylinder {
                base: shifted(bottle_base),
                radius: BOTTLE_RADIUS,
                height: 0.22,
            },
            color: [40, 160, 70],
        });
        // Distractors: a mug and a box.
        primitives.push(Primitive {
            shape: Shape::Cylinder {
                base: shifted([0.05, -0.82, 0.9]),
                radius: 0.04,
                height: 0.1,
            },
            color: [190, 40, 40],
        });
        primitives.push(boxed([-0.5, -0.55, 0.96], [0.06, 0.04, 0.06], [40, 70, 190]));
        // Head camera: about 1.3 m up, panned to the arm side and tilted down, as the original
        // system looked at its workspace (pan -pi/2, tilt -0.8: optical axis (0, -0.70, -0.72)).
        // Sideways mount: the sensor's x axis points down.
        let base_from_camera = look_along([0.02, -0.05, 1.30], [0.0, -0.70, -0.72], [0.0, 0.0, -1.0])
            .unwrap_or_else(Pose::identity);
        Self {
            primitives,
            bottle_base,
            base_from_camera,
            depth_dropout: 0.02,
            seed,
        }
    }

    /// The same kitchen without its toaster oven (body and handle): everything else in place.
    pub fn without_oven(mut self) -> Self {
        self.primitives
            .retain(|p| p.color != OVEN_COLOUR && p.color != HANDLE_COLOUR);
        self
    }

    /// A reach to grasp the toaster oven's horizontal handle, as three keyframes: the start,
    /// half open in front of the handle with the wrist rolled a quarter turn, and closed hard
    /// on it. Its name is `handle_reach`. It begins where the bottle reach begins and differs
    /// from it in every part of the action (30 cm to the side, rolled, another grip), so the
    /// two conflict on similar scenes.
    pub fn handle_reach_demonstration(&self, orientation: ImageOrientation) -> Demonstration {
        let rolled = |t: [f32; 3]| {
            let roll = Pose::from_parts(
                nalgebra::Translation3::identity(),
                nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -std::f32::consts::FRAC_PI_2),
            );
            approach_pose(t) * roll
        };
        let states = [
            self.gripper_at(Moment::Start),
            GripperState {
                base_from_ee: rolled(offset(HANDLE, [0.0, 0.13, 0.0])),
                opening: 0.05,
            },
            GripperState {
                base_from_ee: rolled(HANDLE),
                opening: -0.18,
            },
        ];
        self.demonstration("handle_reach", &states, orientation)
    }

    fn demonstration(
        &self,
        task: &str,
        states: &[GripperState],
        orientation: ImageOrientation,
    ) -> Demonstration {
        Demonstration {
            task: task.to_owned(),
            keyframes: states
                .iter()
                .enumerate()
                .map(|(i, state)| Keyframe {
                    // Two seconds between keyframes, as a teleoperator might mark them.
                    stamp_ns: i as u64 * 2_000_000_000,
                    observation: self.render_with(state, i as u64, orientation),
                })
                .collect(),
        }
    }

    /// The bottle's base centre in the base frame.
    pub fn bottle_base(&self) -> [f32; 3] {
        shifted(self.bottle_base)
    }

    /// The gripper at a moment of the episode: raised and closed at the start, open before the
    /// bottle now.
    pub fn gripper_at(&self, moment: Moment) -> GripperState {
        match moment {
            Moment::Start => GripperState {
                base_from_ee: approach_pose(START_EE),
                opening: 0.0,
            },
            Moment::Now => GripperState {
                base_from_ee: approach_pose(offset(self.bottle_base, PRE_GRASP_FROM_BOTTLE)),
                opening: 0.15,
            },
        }
    }

    /// The end-effector pose at a moment of the episode.
    pub fn base_from_ee(&self, moment: Moment) -> Pose {
        self.gripper_at(moment).base_from_ee
    }

    fn gripper_primitives(gripper: &GripperState) -> [Primitive; 3] {
        let ee = gripper.base_from_ee;
        // The fingers' inner faces sit 4.5 cm from the centre when fully open (0.15) and
        // touch when closed (about -0.1).
        let spread = 0.009 + 0.036 * ((gripper.opening + 0.1) / 0.25).clamp(0.0, 1.0);
        let part = |center: [f32; 3], half: [f32; 3], color| Primitive {
            shape: Shape::Box {
                pose: ee * Pose::translation(center[0], center[1], center[2]),
                half,
            },
            color,
        };
        [
            // Two fingers and the body behind them, in the grasp frame.
            part([-0.06, spread, 0.0], [0.06, 0.008, 0.012], [30, 30, 30]),
            part([-0.06, -spread, 0.0], [0.06, 0.008, 0.012], [30, 30, 30]),
            part([-0.17, 0.0, 0.0], [0.05, 0.055, 0.025], [60, 60, 65]),
        ]
    }

    /// A reach to grasp the bottle wherever it stands, as three keyframes: the start, open in
    /// front of the bottle, and closed around it. Its name is `bottle_reach`.
    pub fn reach_demonstration(&self, orientation: ImageOrientation) -> Demonstration {
        let grasp = GripperState {
            base_from_ee: approach_pose(offset(self.bottle_base, GRASP_FROM_BOTTLE)),
            opening: -0.1,
        };
        let states = [
            self.gripper_at(Moment::Start),
            self.gripper_at(Moment::Now),
            grasp,
        ];
        self.demonstration("bottle_reach", &states, orientation)
    }

    /// `count` reach demonstrations, each with the bottle somewhere else on the counter.
    pub fn reach_demonstrations(
        seed: u64,
        count: usize,
        orientation: ImageOrientation,
    ) -> Vec<Demonstration> {
        let mut rng = Rng::seed_from_u64(seed);
        (0..count)
            .map(|_| {
                let shift = [
                    rng.uniform_f32(BOTTLE_SHIFT_X.0, BOTTLE_SHIFT_X.1),
                    rng.uniform_f32(BOTTLE_SHIFT_Y.0, BOTTLE_SHIFT_Y.1),
                ];
                Self::with_bottle_shift(rng.next_u64(), shift).reach_demonstration(orientation)
            })
            .collect()
    }

    /// Render the head camera at `moment`, stored in `orientation`.
    /// The scene has no joints to report, so the observation's joint list is empty.
    pub fn render(&self, moment: Moment, orientation: ImageOrientation) -> Observation {
        self.render_with(&self.gripper_at(moment), moment as u64, orientation)
    }

    /// Render the head camera with the gripper in `gripper`; `frame` picks the frame's noise.
    pub fn render_with(
        &self,
        gripper: &GripperState,
        frame: u64,
        orientation: ImageOrientation,
    ) -> Observation {
        let k = STRETCH_HEAD_INTRINSICS;
        let mut rng = Rng::seed_from_u64(self.seed ^ frame.wrapping_mul(0x9E37_79B9));
        let mut scene = self.primitives.clone();
        scene.extend(Self::gripper_primitives(gripper));
        let r = self.base_from_camera.rotation.to_rotation_matrix();
        let eye = self.base_from_camera.translation.vector;
        let mut rgb = vec![0u8; SENSOR_WIDTH * SENSOR_HEIGHT * 3];
        let mut depth = vec![0u16; SENSOR_WIDTH * SENSOR_HEIGHT];
        for v in 0..SENSOR_HEIGHT {
            for u in 0..SENSOR_WIDTH {
                // Unnormalised ray with optical z = 1, so the hit parameter is the z-depth.
                let local = Vector3::new((u as f32 - k.cx) / k.fx, (v as f32 - k.cy) / k.fy, 1.0);
                let dir = r * local;
                let Some((t, normal, color)) = nearest_hit(&scene, &eye, &dir) else {
                    continue;
                };
                let i = v * SENSOR_WIDTH + u;
                let shade = 0.55 + 0.45 * normal.dot(&dir.normalize()).abs();
                let jitter = rng.uniform_f32(-4.0, 4.0);
                for a in 0..3 {
                    rgb[i * 3 + a] = (f32::from(color[a]) * shade + jitter).clamp(0.0, 255.0) as u8;
                }
                let units = (t * DEPTH_UNITS_PER_METRE).round();
                if units < f32::from(u16::MAX) && !rng.bernoulli(self.depth_dropout) {
                    depth[i] = units as u16;
                }
            }
        }
        let (width, height, rgb, depth) = match orientation {
            ImageOrientation::Sensor => (SENSOR_WIDTH, SENSOR_HEIGHT, rgb, depth),
            ImageOrientation::RotatedClockwise => (
                SENSOR_HEIGHT,
                SENSOR_WIDTH,
                rotate_clockwise(&rgb, SENSOR_WIDTH, SENSOR_HEIGHT, 3),
                rotate_clockwise(&depth, SENSOR_WIDTH, SENSOR_HEIGHT, 1),
            ),
        };
        Observation {
            width,
            height,
            rgb,
            depth,
            orientation,
            intrinsics: k,
            base_from_camera: self.base_from_camera,
            joints: Vec::new(),
            base_from_ee: gripper.base_from_ee,
            gripper: gripper.opening,
        }
    }
}

fn nearest_hit(
    scene: &[Primitive],
    eye: &Vector3<f32>,
    dir: &Vector3<f32>,
) -> Option<(f32, Vector3<f32>, [u8; 3])> {
    let mut best: Option<(f32, Vector3<f32>, [u8; 3])> = None;
    for p in scene {
        if let Some((t, n)) = intersect(&p.shape, eye, dir)
            && t > 1e-4
            && best.is_none_or(|b| t < b.0)
        {
            best = Some((t, n, p.color));
        }
    }
    best
}

fn intersect(shape: &Shape, eye: &Vector3<f32>, dir: &Vector3<f32>) -> Option<(f32, Vector3<f32>)> {
    match *shape {
        Shape::Floor => (dir.z < 0.0).then(|| (-eye.z / dir.z, Vector3::z())),
        Shape::Box { pose, half } => {
            let inv = pose.inverse();
            let o = inv.transform_point(&Point3::from(*eye)).coords;
            let d = inv.rotation * dir;
            let (mut t_near, mut t_far) = (f32::NEG_INFINITY, f32::INFINITY);
            let mut axis = 0;
            for a in 0..3 {
                if d[a].abs() < 1e-12 {
                    if o[a].abs() > half[a] {
                        return None;
                    }
                    continue;
                }
                let t1 = (-half[a] - o[a]) / d[a];
                let t2 = (half[a] - o[a]) / d[a];
                let (lo, hi) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
                if lo > t_near {
                    t_near = lo;
                    axis = a;
                }
                t_far = t_far.min(hi);
            }
            if t_near > t_far || t_far < 0.0 {
                return None;
            }
            let mut n = Vector3::zeros();
            n[axis] = 1.0;
            Some((t_near, pose.rotation * n))
        }
        Shape::Cylinder { base, radius, height } => {
            let (ox, oy) = (eye.x - base[0], eye.y - base[1]);
            let a = dir.x * dir.x + dir.y * dir.y;
            let mut best: Option<(f32, Vector3<f32>)> = None;
            if a > 1e-12 {
                let b = 2.0 * (ox * dir.x + oy * dir.y);
                let c = ox * ox + oy * oy - radius * radius;
                let disc = b * b - 4.0 * a * c;
                if disc >= 0.0 {
                    let t = (-b - disc.sqrt()) / (2.0 * a);
                    let z = eye.z + t * dir.z;
                    if t > 0.0 && z >= base[2] && z <= base[2] + height {
                        let n = Vector3::new(ox + t * dir.x, oy + t * dir.y, 0.0) / radius;
                        best = Some((t, n));
                    }
                }
            }
            if dir.z.abs() > 1e-12 {
                let t = (base[2] + height - eye.z) / dir.z;
                let (x, y) = (ox + t * dir.x, oy + t * dir.y);
                if t > 0.0 && x * x + y * y <= radius * radius && best.is_none_or(|b| t < b.0) {
                    best = Some((t, Vector3::z()));
                }
            }
            best
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_a_kitchen_mostly_within_reach() {
        let kitchen = SyntheticKitchen::new(1);
        let frame = kitchen.render(Moment::Now, ImageOrientation::Sensor);
        let valid = frame.depth.iter().filter(|&&d| d > 0).count();
        let near = frame.depth.iter().filter(|&&d| d > 0 && d <= 10_000).count();
        assert!(valid > frame.depth.len() * 9 / 10, "valid {valid}");
        assert!(near > frame.depth.len() / 3, "within 1 m {near}");
        let again = kitchen.render(Moment::Now, ImageOrientation::Sensor);
        assert_eq!(frame.depth, again.depth, "rendering is deterministic");
    }

    /// No surface sits on a voxel border: small noise must not change how many voxels the
    /// current frame occupies by more than a few per cent.
    #[test]
    fn pooling_is_stable_under_small_noise() {
        use crate::cloud::SmoothNoise;
        use crate::pipeline::{Augmentation, CloudPipeline, FrameRole};
        let f = SyntheticKitchen::new(11).render(Moment::Now, ImageOrientation::RotatedClockwise);
        let image = f.image().unwrap();
        let pooled = |sigma_max: f32| {
            let pipeline = CloudPipeline {
                augmentation: Augmentation {
                    smooth_noise: Some(SmoothNoise {
                        sigma_max,
                        factor_range: (12.0, 20.0),
                    }),
                    point_dropout: None,
                    scene_shift: None,
                    target_shift: None,
                    colour_jitter: None,
                    gripper_shift: None,
                },
                ..CloudPipeline::default()
            };
            let (_, report) = pipeline
                .frame_cloud(
                    &image,
                    &f.intrinsics,
                    &f.base_from_camera,
                    FrameRole::Current,
                    &mut Rng::seed_from_u64(11),
                )
                .unwrap();
            report.pooled as f32
        };
        let (plain, noisy) = (pooled(0.0), pooled(0.0005));
        assert!(
            (noisy / plain - 1.0).abs() < 0.05,
            "{plain} voxels plain, {noisy} with 0.5 mm noise"
        );
    }

    #[test]
    fn reach_demonstrations_follow_the_bottle() {
        let demos = SyntheticKitchen::reach_demonstrations(4, 2, ImageOrientation::Sensor);
        assert_eq!(demos.len(), 2);
        let grasp = |d: &Demonstration| d.keyframes[2].observation.base_from_ee.translation.vector;
        let start = |d: &Demonstration| d.keyframes[0].observation.base_from_ee.translation.vector;
        assert_eq!(
            start(&demos[0]),
            start(&demos[1]),
            "every episode starts in the same pose"
        );
        assert!(
            (grasp(&demos[0]) - grasp(&demos[1])).norm() > 0.005,
            "the bottle moved"
        );
        for demo in &demos {
            assert_eq!(demo.keyframes.len(), 3);
            let opening: Vec<f32> = demo.keyframes.iter().map(|k| k.observation.gripper).collect();
            assert_eq!(opening, [0.0, 0.15, -0.1]);
        }
        // The grasp is on the bottle's axis: 10 cm above its base.
        let kitchen = SyntheticKitchen::with_bottle_shift(9, [0.03, -0.02]);
        let demo = kitchen.reach_demonstration(ImageOrientation::Sensor);
        let b = kitchen.bottle_base();
        let g = demo.keyframes[2].observation.base_from_ee.translation.vector;
        assert!((g.x - b[0]).abs() < 1e-6 && (g.y - b[1]).abs() < 1e-6 && (g.z - b[2] - 0.1).abs() < 1e-6);
        // Shifts beyond the counter's free space are clamped.
        let far = SyntheticKitchen::with_bottle_shift(9, [1.0, -1.0]).bottle_base();
        let default = SyntheticKitchen::new(9).bottle_base();
        assert!((far[0] - default[0] - BOTTLE_SHIFT_X.1).abs() < 1e-6);
        assert!((far[1] - default[1] - BOTTLE_SHIFT_Y.0).abs() < 1e-6);
    }

    #[test]
    fn portrait_is_the_rotated_sensor_image() {
        let kitchen = SyntheticKitchen::new(2);
        let sensor = kitchen.render(Moment::Start, ImageOrientation::Sensor);
        let portrait = kitchen.render(Moment::Start, ImageOrientation::RotatedClockwise);
        assert_eq!((portrait.width, portrait.height), (480, 640));
        assert_eq!(portrait.depth, rotate_clockwise(&sensor.depth, 640, 480, 1));
    }
}
