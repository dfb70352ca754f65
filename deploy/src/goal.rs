//! The staged goal: a body-frame target and a commanded speed, given once
//! on the command line or streamed over Zenoh (`lpnav/<source>/goal`), as on
//! the paper's hardware runs. A streamed goal must keep arriving: one older
//! than the timeout stops the robot.
use lpnav_nav::angles::rotate_body_to_world;
use lpnav_proto::messages::NavGoal;
use std::time::{Duration, Instant};

/// Where goals come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GoalSource {
    /// A fixed goal from the command line: never stale.
    Fixed { goal_body: [f32; 2], speed: f32 },
    /// Goals from the bus; each must be refreshed within the timeout.
    Bus,
}

/// The goal as the controller sees it this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GoalState {
    /// No goal received yet.
    None,
    /// The last bus goal is older than the timeout.
    Stale { age_s: f64 },
    /// A live goal in the odometry frame.
    Active { goal_world: [f32; 2], speed: f32 },
}

/// Turns goal inputs into a world-frame goal and watches its age.
#[derive(Debug, Clone)]
pub struct GoalTracker {
    source: GoalSource,
    timeout: Duration,
    goal_world: Option<[f32; 2]>,
    speed: f32,
    last_update: Option<Instant>,
    last_stamp_ns: u64,
    /// The body-frame goal and speed last placed (repeats are heartbeats).
    last_goal: Option<([f32; 2], f32)>,
    /// Bus goals dropped because they were older than one already applied.
    pub out_of_order: u64,
}

impl GoalTracker {
    pub fn new(source: GoalSource, timeout_s: f64) -> Self {
        Self {
            source,
            timeout: Duration::from_secs_f64(timeout_s.max(0.0)),
            goal_world: None,
            speed: 0.0,
            last_update: None,
            last_stamp_ns: 0,
            last_goal: None,
            out_of_order: 0,
        }
    }

    pub fn source(&self) -> GoalSource {
        self.source
    }

    /// Places a body-frame goal given at planar pose (x, y, yaw) into the world.
    fn place(&mut self, pose: [f32; 3], goal_body: [f32; 2], speed: f32) {
        let d = rotate_body_to_world(pose[2], goal_body);
        self.goal_world = Some([pose[0] + d[0], pose[1] + d[1]]);
        self.speed = speed.max(0.0);
    }

    /// Applies a goal message received now while the robot is at `pose`.
    /// Returns false for a message older than the last one applied.
    pub fn on_message(&mut self, goal: &NavGoal, pose: [f32; 3], now: Instant) -> bool {
        if goal.stamp_ns < self.last_stamp_ns {
            self.out_of_order += 1;
            return false;
        }
        self.last_stamp_ns = goal.stamp_ns;
        // A repeat of the current goal is a heartbeat: re-placing it at the
        // current pose would move a body-frame target along with the robot.
        let same = self.last_goal == Some((goal.goal_body, goal.speed));
        if !same {
            self.place(pose, goal.goal_body, goal.speed);
            self.last_goal = Some((goal.goal_body, goal.speed));
        }
        self.last_update = Some(now);
        true
    }

    /// The goal for this step (a fixed goal is placed on the first call).
    pub fn current(&mut self, pose: [f32; 3], now: Instant) -> GoalState {
        match self.source {
            GoalSource::Fixed { goal_body, speed } => {
                if self.goal_world.is_none() {
                    self.place(pose, goal_body, speed);
                }
            }
            GoalSource::Bus => match self.last_update {
                None => return GoalState::None,
                Some(t) => {
                    let age = now.saturating_duration_since(t);
                    if age > self.timeout {
                        return GoalState::Stale { age_s: age.as_secs_f64() };
                    }
                }
            },
        }
        match self.goal_world {
            Some(goal_world) => GoalState::Active { goal_world, speed: self.speed },
            None => GoalState::None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn body_goal_is_placed_in_the_world_at_the_pose_it_was_given() {
        let mut t = GoalTracker::new(GoalSource::Fixed { goal_body: [2.0, 0.0], speed: 0.8 }, 0.5);
        let now = Instant::now();
        // Facing +y at (1, 1): 2 m ahead is (1, 3).
        let GoalState::Active { goal_world, speed } = t.current([1.0, 1.0, std::f32::consts::FRAC_PI_2], now) else {
            panic!("fixed goal is active")
        };
        assert!((goal_world[0] - 1.0).abs() < 1e-5 && (goal_world[1] - 3.0).abs() < 1e-5, "{goal_world:?}");
        assert_eq!(speed, 0.8);
        // Moving does not move a goal already placed.
        let GoalState::Active { goal_world: g2, .. } = t.current([5.0, 5.0, 0.0], now + Duration::from_secs(60)) else {
            panic!("a fixed goal never goes stale")
        };
        assert_eq!(g2, goal_world);
    }

    #[test]
    fn bus_goal_goes_stale_after_the_timeout_and_revives() {
        let mut t = GoalTracker::new(GoalSource::Bus, 0.5);
        let t0 = Instant::now();
        assert_eq!(t.current([0.0; 3], t0), GoalState::None);
        let msg = NavGoal { goal_body: [3.0, 1.0], speed: 1.0, stamp_ns: 10 };
        assert!(t.on_message(&msg, [0.0; 3], t0));
        assert!(matches!(t.current([0.0; 3], t0 + Duration::from_millis(400)), GoalState::Active { .. }));
        let stale = t.current([0.0; 3], t0 + Duration::from_millis(600));
        assert!(matches!(stale, GoalState::Stale { age_s } if age_s > 0.5), "{stale:?}");
        // An older message is ignored; a newer one revives the goal.
        assert!(!t.on_message(&NavGoal { stamp_ns: 5, ..msg }, [0.0; 3], t0 + Duration::from_millis(700)));
        assert_eq!(t.out_of_order, 1);
        // The same goal again, sent from another pose, is a heartbeat: the
        // world goal stays where it was placed.
        assert!(t.on_message(&NavGoal { stamp_ns: 20, ..msg }, [2.0, 0.0, 0.0], t0 + Duration::from_millis(700)));
        let GoalState::Active { goal_world, .. } = t.current([2.0, 0.0, 0.0], t0 + Duration::from_millis(800)) else {
            panic!("revived")
        };
        assert_eq!(goal_world, [3.0, 1.0]);
        // A new goal is placed at the pose it arrives at.
        assert!(t.on_message(&NavGoal { goal_body: [1.0, 0.0], stamp_ns: 30, ..msg }, [2.0, 0.0, 0.0], t0 + Duration::from_millis(900)));
        let GoalState::Active { goal_world, .. } = t.current([2.0, 0.0, 0.0], t0 + Duration::from_millis(900)) else {
            panic!("active")
        };
        assert_eq!(goal_world, [3.0, 0.0]);
    }
}
