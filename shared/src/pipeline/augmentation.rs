//! The training-time perturbations of a sample: what each moves or recolours, and the draws
//! that make one sample's.

use super::StreamClouds;
use crate::cloud::{PointKind, SmoothNoise};
use crate::rng::Rng;

/// Training-time perturbations of a frame's cloud. All are off by default, as at evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Augmentation {
    pub smooth_noise: Option<SmoothNoise>,
    /// Probability of dropping each pooled point.
    pub point_dropout: Option<f32>,
    /// Move a training sample's whole scene, and its demonstrated position with it, by a
    /// random offset drawn uniformly within these half-ranges (metres, base frame x y z).
    /// Applied to a sample's two stream clouds and its target together (see
    /// `model::PreparedFrames`), never to one frame alone.
    pub scene_shift: Option<[f32; 3]>,
    /// Move the scene near a training sample's demonstrated position, and the position with
    /// it, against the rest of the scene (see [`TargetShift`]). Applied after the scene shift.
    pub target_shift: Option<TargetShift>,
    /// Change a training sample's colours by one random map per colour channel (see
    /// [`ColourJitter`]). Applied to a sample's two stream clouds together.
    pub colour_jitter: Option<ColourJitter>,
    /// Cut the gripper's box and place its lattice at a training sample's current gripper
    /// pose moved by a random offset within these half-ranges (metres, base frame x y z),
    /// the demonstrated next pose left as it is.
    ///
    /// Why: a policy that fits its demonstrations' frames within two centimetres still fails
    /// their own settings in closed loop (RESULTS.md): its first step ends a few centimetres
    /// from the demonstrated keyframe, and from there, a gripper pose no demonstration shows,
    /// the next target misses the handle. The next keyframe is where the demonstrator went
    /// whatever small error the arm had on the way, so a moved gripper keeps its label: the
    /// samples teach reaching a keyframe from near the last one, not only from it. The box is
    /// wider than the gripper by more than these offsets, so the real gripper's points stay
    /// cut. The paper names no augmentation; this one is Saner's.
    pub gripper_shift: Option<[f32; 3]>,
}

/// Every scene point's colour in a training sample (both frames, both streams, not the
/// gripper's lattice) mapped per channel by `c' = clamp(g·c + o)`, with one gain `g` within
/// `1 ± gain` and one offset `o` within `± offset` (colour in `[0, 1]`) drawn for each channel
/// and sample.
///
/// Why: the toaster ovens the demonstrations show are black and steel grey, the unseen ones
/// red. A policy trained on them opens the black oven moved as far as the unseen ones stand,
/// and fails the same black oven painted red at the very place it was shown (RESULTS.md, "The
/// unseen ovens fail on their colour"): it reads the oven by its colour. Drawing each channel
/// apart turns grey into tints of every hue, red among them, so the colour no longer tells
/// one oven from another. One map for both frames keeps a sample's context and current frame
/// the same scene, as they are at evaluation. The paper names no augmentation; this one is
/// Saner's.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ColourJitter {
    pub gain: f32,
    pub offset: f32,
}

impl ColourJitter {
    /// Gains within `1 ± max` and offsets within `± max / 2`: at 0.8 a steel grey becomes the
    /// unseen oven's red (a red gain of 1.1, green and blue of 0.2) and black a dark red.
    pub fn up_to(max: f32) -> Self {
        Self {
            gain: max,
            offset: max / 2.0,
        }
    }

    /// How a results table names it.
    pub fn described(&self) -> String {
        format!(
            "colours jittered per channel (gain 1 ± {}, offset ± {})",
            self.gain, self.offset
        )
    }

    /// One sample's map.
    pub fn draw(&self, rng: &mut Rng) -> ColourMap {
        let gain = std::array::from_fn(|_| 1.0 + self.gain * rng.uniform_f32(-1.0, 1.0));
        let offset = std::array::from_fn(|_| self.offset * rng.uniform_f32(-1.0, 1.0));
        ColourMap { gain, offset }
    }
}

/// One sample's colour change: per channel a gain and an offset (colour in `[0, 1]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColourMap {
    pub gain: [f32; 3],
    pub offset: [f32; 3],
}

impl ColourMap {
    /// `color` mapped, each channel clamped to what a camera can report.
    pub fn apply(&self, color: [u8; 3]) -> [u8; 3] {
        std::array::from_fn(|c| {
            let v = self.gain[c] * (color[c] as f32 / 255.0) + self.offset[c];
            (v.clamp(0.0, 1.0) * 255.0).round() as u8
        })
    }
}

/// A training sample's scene within `radius` of its demonstrated position (a vertical column,
/// measured in x and y) moved with that position by a random offset within `half_range`
/// (metres, base frame x y z), the rest of the scene and the gripper's own points left where
/// they are.
///
/// Why: two demonstrations a few centimetres apart let a policy place its target by the
/// table, the sink's rim or the robot's own body as well as by the object, and a whole-scene
/// shift ([`Augmentation::scene_shift`]) keeps all of those together. The settings a policy
/// has never seen move the object against everything else, and this makes training samples
/// that do the same: the object the action is about (the bottle before the grasp, the sink
/// while the bottle is carried over it, the handle of an oven) moves, and the demonstrated
/// position moves with it. The table is flat, so a column of it moved sideways stays on the
/// table; moved up it is a small raised board, as two of the bottle's unseen settings have.
/// The paper says it avoids overfitting "through a mixture of augmentation and design" and
/// names no augmentation; this one is Saner's, measured in RESULTS.md.
///
/// A column with a hard edge cuts whatever crosses it: an oven's handle and the door around it
/// move alone, and the sink's basin is torn from its rim. With a `taper` the points beyond
/// `radius` move too, by a share of the offset that falls smoothly (a half cosine) to nothing
/// at `radius + taper`, so a surface that crosses the edge bends instead of breaking.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TargetShift {
    pub radius: f32,
    pub half_range: [f32; 3],
    /// The width of the band beyond `radius` over which the shift fades out; 0, a hard
    /// edge, in results written before it was a choice.
    #[serde(default)]
    pub taper: f32,
}

impl TargetShift {
    /// The column this radius, moved by up to `max` in x and y and half of it in z: objects
    /// in the unseen settings move across the counter by several centimetres and are raised
    /// by less (a board under the bottle).
    pub fn up_to(max: f32, radius: f32) -> Self {
        Self {
            radius,
            half_range: [max, max, max / 2.0],
            taper: 0.0,
        }
    }

    /// The same shift fading out over `taper` beyond its radius.
    pub fn with_taper(self, taper: f32) -> Self {
        Self { taper, ..self }
    }

    /// The share of the offset a point moves by, given its squared horizontal distance from
    /// the target: all of it within the radius, none beyond the taper, and a half cosine
    /// between, so the moved surface has no kink at either edge. The radius is tested on the
    /// squared distance, as before the taper, so a hard-edged shift moves exactly the points
    /// it always moved.
    pub fn share_at(&self, squared_distance: f32) -> f32 {
        if squared_distance <= self.radius * self.radius {
            return 1.0;
        }
        let distance = squared_distance.sqrt();
        if self.taper > 0.0 && distance < self.radius + self.taper {
            let t = (distance - self.radius) / self.taper;
            0.5 * (1.0 + (std::f32::consts::PI * t).cos())
        } else {
            0.0
        }
    }

    /// The horizontal distance beyond which nothing moves.
    pub fn reach(&self) -> f32 {
        self.radius + self.taper.max(0.0)
    }

    /// How a results table names it.
    pub fn described(&self) -> String {
        let taper = if self.taper > 0.0 {
            format!(", fading out over {} m beyond", self.taper)
        } else {
            String::new()
        };
        format!(
            "the scene within {} m of each sample's target moved with it by up to {} m{taper}",
            self.radius,
            self.half_range[0].max(self.half_range[1])
        )
    }
}

impl StreamClouds {
    /// Both streams' clouds moved by `offset`.
    pub fn translate(&mut self, offset: [f32; 3]) {
        self.mrp.translate(offset);
        self.action.translate(offset);
    }

    /// Both streams' points near `centre` (in x and y) moved by `offset`, each by the share
    /// `shift` gives its distance ([`TargetShift::share_at`]), but for the end-effector
    /// lattice, which stays with the gripper.
    pub fn translate_column(&mut self, centre: [f32; 2], shift: &TargetShift, offset: [f32; 3]) {
        let share = |squared: f32| shift.share_at(squared);
        for cloud in [&mut self.mrp, &mut self.action] {
            cloud.translate_column(centre, shift.reach(), share, offset, PointKind::EndEffector);
        }
    }

    /// Both streams' colours mapped by `map`, but for the end-effector lattice, whose colour
    /// is the pipeline's own and not the camera's.
    pub fn recolour(&mut self, map: &ColourMap) {
        self.mrp.recolour(|c| map.apply(c), PointKind::EndEffector);
        self.action.recolour(|c| map.apply(c), PointKind::EndEffector);
    }
}

impl Augmentation {
    /// The training default: the original system's smooth noise and 10 % point dropout. The
    /// paper states no dropout rate; 10 % removes no structure at 1 cm pooling yet keeps a
    /// policy from leaning on any single point.
    pub fn training() -> Self {
        Self {
            smooth_noise: Some(SmoothNoise::default()),
            point_dropout: Some(0.1),
            scene_shift: None,
            target_shift: None,
            colour_jitter: None,
            gripper_shift: None,
        }
    }

    /// The gripper shift's offset for one sample, or `None` when it is off.
    pub fn draw_gripper_shift(&self, rng: &mut Rng) -> Option<[f32; 3]> {
        self.gripper_shift.map(|half| draw_within(half, rng))
    }

    /// The colour jitter's map for one sample, or `None` when it is off.
    pub fn draw_colour_map(&self, rng: &mut Rng) -> Option<ColourMap> {
        self.colour_jitter.map(|jitter| jitter.draw(rng))
    }

    /// The target shift and its offset for one sample, or `None` when it is off.
    pub fn draw_target_shift(&self, rng: &mut Rng) -> Option<(TargetShift, [f32; 3])> {
        self.target_shift
            .map(|shift| (shift, draw_within(shift.half_range, rng)))
    }

    /// The scene shift's offset for one sample, or `None` when it is off.
    pub fn draw_scene_shift(&self, rng: &mut Rng) -> Option<[f32; 3]> {
        self.scene_shift.map(|half| draw_within(half, rng))
    }
}

/// An offset drawn uniformly within `half` on each axis (0 where a half-range is not positive,
/// drawing nothing for it).
fn draw_within(half: [f32; 3], rng: &mut Rng) -> [f32; 3] {
    std::array::from_fn(|a| {
        if half[a] > 0.0 {
            rng.uniform_f32(-half[a], half[a])
        } else {
            0.0
        }
    })
}
