//! The paper's scoring rubric (appendix "Evaluation criteria"), from what is measurable in a
//! moment of an episode.
//!
//! A scorer sees a stream of [`PickPlaceMoment`]s or [`OvenMoment`]s and keeps the best tier
//! reached, because "scores are reported according to the best behavior observed during the
//! run": a bottle grasped, raised and dropped in the wrong place, then fumbled on a re-grasp,
//! still earns the 0.6 of the first attempt. The simulator fills the moments from its state;
//! on the real robot a person does the same by eye.

/// The rubric's tiers, as the paper lists them.
pub const TIERS: [f32; 5] = [0.2, 0.4, 0.6, 0.8, 1.0];

/// One moment of a pick-and-place task (bottle to sink, bottle from sink).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PickPlaceMoment {
    /// Both fingers touch the object.
    pub both_fingers_touch: bool,
    /// How far the object's lowest point is above where it started, m.
    pub raised_by: f64,
    /// The object rests in the intended place (in the sink, or on the counter out of it).
    pub at_target: bool,
    /// The gripper is away from the object: not touching it and clear by a margin.
    pub hand_clear: bool,
}

/// How high counts as "raised": a bottle a few millimetres off the counter is still sliding.
pub const RAISE_HEIGHT: f64 = 0.03;
/// The first sign of lifting, for the "partial raise" tier.
pub const LIFT_START: f64 = 0.005;

/// Scores bottle to sink and bottle from sink:
/// 0.2 partial grasp (both fingers touch, contact lost before raising);
/// 0.4 full grasp, partial raise (contact lost during the raise);
/// 0.6 successful raise, then an inaccurate placement or an early release;
/// 0.8 successful placement with the gripper open, but not disengaged;
/// 1.0 placed and disengaged (full retraction not required).
///
/// Special cases from the paper: an object that ends up in the intended place after only a
/// partial grasp (pushed in) still counts as placed, and one placed with release and knocked
/// afterwards still counts (the best moment is kept). An object that reaches the target
/// without ever having been grasped (swept off the counter by the arm) is not placed: the
/// paper's exception names a partial grasp first, and without one a policy that flails
/// would score as one that picks.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PickPlaceScorer {
    best: f32,
    grasped: bool,
    raised_in_grasp: bool,
}

impl PickPlaceScorer {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn observe(&mut self, m: &PickPlaceMoment) {
        let mut tier = 0.0f32;
        if m.both_fingers_touch {
            self.grasped = true;
            tier = 0.2;
            if m.raised_by > LIFT_START {
                tier = 0.4;
            }
            if m.raised_by > RAISE_HEIGHT {
                self.raised_in_grasp = true;
            }
        }
        if self.raised_in_grasp {
            tier = tier.max(0.6);
        }
        // Placement needs the gripper open: no finger holds the object any more.
        if m.at_target && !m.both_fingers_touch && self.grasped {
            tier = tier.max(if m.hand_clear { 1.0 } else { 0.8 });
        }
        self.best = self.best.max(tier);
    }

    pub fn score(&self) -> f32 {
        self.best
    }
}

/// One moment of an oven task (open oven, close oven).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OvenMoment {
    /// Both fingers touch the handle (the demonstrated grasp).
    pub both_fingers_touch_handle: bool,
    /// Any part of the robot touches the door or its handle.
    pub robot_touches_door: bool,
    /// How much of the demanded door motion is done, 0 at the start state, 1 at the goal.
    pub progress: f64,
    /// The gripper touches the counter (the open door pins it against the table).
    pub gripper_touches_counter: bool,
    /// The gripper is off the handle and the door by a margin.
    pub hand_clear: bool,
}

/// "Full door state change": within a tenth of the full motion of the goal.
pub const FULL_MOTION: f64 = 0.9;
/// "Half pull (about 1/2 open)".
pub const HALF_MOTION: f64 = 0.4;
/// Motion smaller than this is the door settling, not the robot moving it.
pub const NO_MOTION: f64 = 0.03;

/// Scores open oven and close oven:
/// 0.2 partial grasp, no door motion; 0.4 partial door movement (under a quarter);
/// 0.6 half pull; 0.8 full door state change, unsuccessful release; 1.0 full disengagement.
///
/// Special cases from the paper: opening or closing without the demonstrated grasp counts
/// (progress is scored whatever touched the door), and releasing the handle while the
/// gripper's lower finger touches the table counts as a full opening, because the door
/// cannot be opened appreciably further from there.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OvenScorer {
    best: f32,
    full: bool,
    held_against_table: bool,
}

impl OvenScorer {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn observe(&mut self, m: &OvenMoment) {
        let mut tier = 0.0f32;
        if m.both_fingers_touch_handle {
            tier = 0.2;
        }
        if m.progress > NO_MOTION {
            tier = tier.max(0.4);
        }
        if m.progress >= HALF_MOTION {
            tier = tier.max(0.6);
            if m.both_fingers_touch_handle && m.gripper_touches_counter {
                self.held_against_table = true;
            }
        }
        if m.progress >= FULL_MOTION {
            self.full = true;
        }
        let released = !m.robot_touches_door;
        if self.held_against_table && released {
            self.full = true;
        }
        if self.full {
            tier = tier.max(if released && m.hand_clear { 1.0 } else { 0.8 });
        }
        self.best = self.best.max(tier);
    }

    pub fn score(&self) -> f32 {
        self.best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pick(both: bool, raised_by: f64) -> PickPlaceMoment {
        PickPlaceMoment {
            both_fingers_touch: both,
            raised_by,
            ..Default::default()
        }
    }

    #[test]
    fn pick_place_tiers_follow_the_paper() {
        let mut s = PickPlaceScorer::new();
        s.observe(&PickPlaceMoment::default());
        assert_eq!(s.score(), 0.0, "nothing happened");
        s.observe(&pick(true, 0.0));
        assert_eq!(s.score(), 0.2, "partial grasp");
        s.observe(&pick(true, 0.01));
        assert_eq!(s.score(), 0.4, "partial raise");
        s.observe(&pick(true, 0.08));
        assert_eq!(s.score(), 0.6, "raised");
        s.observe(&PickPlaceMoment {
            at_target: true,
            ..Default::default()
        });
        assert_eq!(s.score(), 0.8, "placed, not disengaged");
        s.observe(&PickPlaceMoment {
            at_target: true,
            hand_clear: true,
            ..Default::default()
        });
        assert_eq!(s.score(), 1.0, "placed and disengaged");
        // A later fumble does not lower the best behaviour.
        s.observe(&PickPlaceMoment::default());
        assert_eq!(s.score(), 1.0);
    }

    #[test]
    fn a_raise_then_a_drop_elsewhere_is_point_six_and_holding_at_target_is_not_placed() {
        let mut s = PickPlaceScorer::new();
        s.observe(&pick(true, 0.1));
        s.observe(&PickPlaceMoment {
            at_target: true,
            both_fingers_touch: true,
            raised_by: 0.1,
            ..Default::default()
        });
        assert_eq!(s.score(), 0.6, "still held: the gripper has not opened");
        s.observe(&PickPlaceMoment {
            hand_clear: true,
            ..Default::default()
        });
        assert_eq!(s.score(), 0.6);
    }

    #[test]
    fn pushed_into_place_after_a_partial_grasp_counts_as_placed() {
        let mut s = PickPlaceScorer::new();
        s.observe(&pick(true, 0.0));
        s.observe(&PickPlaceMoment {
            at_target: true,
            ..Default::default()
        });
        assert_eq!(s.score(), 0.8);
    }

    #[test]
    fn an_object_swept_into_place_without_a_grasp_is_not_placed() {
        let mut s = PickPlaceScorer::new();
        s.observe(&PickPlaceMoment {
            at_target: true,
            hand_clear: true,
            ..Default::default()
        });
        assert_eq!(s.score(), 0.0, "never grasped, only knocked in");
        s.observe(&pick(true, 0.0));
        s.observe(&PickPlaceMoment {
            at_target: true,
            hand_clear: true,
            ..Default::default()
        });
        assert_eq!(s.score(), 1.0, "grasped, then in place and released");
    }

    #[test]
    fn oven_tiers_follow_the_paper() {
        let mut s = OvenScorer::new();
        let at = |progress: f64, grasp: bool| OvenMoment {
            both_fingers_touch_handle: grasp,
            robot_touches_door: grasp,
            progress,
            ..Default::default()
        };
        s.observe(&at(0.0, true));
        assert_eq!(s.score(), 0.2);
        s.observe(&at(0.2, true));
        assert_eq!(s.score(), 0.4);
        s.observe(&at(0.5, true));
        assert_eq!(s.score(), 0.6);
        s.observe(&at(0.95, true));
        assert_eq!(s.score(), 0.8, "full change, still holding");
        s.observe(&OvenMoment {
            progress: 0.95,
            hand_clear: true,
            ..Default::default()
        });
        assert_eq!(s.score(), 1.0);
    }

    #[test]
    fn releasing_with_the_gripper_on_the_table_counts_as_open() {
        let mut s = OvenScorer::new();
        s.observe(&OvenMoment {
            both_fingers_touch_handle: true,
            robot_touches_door: true,
            progress: 0.7,
            gripper_touches_counter: true,
            ..Default::default()
        });
        assert_eq!(s.score(), 0.6);
        s.observe(&OvenMoment {
            progress: 0.7,
            hand_clear: true,
            ..Default::default()
        });
        assert_eq!(s.score(), 1.0);
        // Without the table the same release is a half pull.
        let mut t = OvenScorer::new();
        t.observe(&OvenMoment {
            both_fingers_touch_handle: true,
            robot_touches_door: true,
            progress: 0.7,
            ..Default::default()
        });
        t.observe(&OvenMoment {
            progress: 0.7,
            hand_clear: true,
            ..Default::default()
        });
        assert_eq!(t.score(), 0.6);
    }
}
