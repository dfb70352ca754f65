//! The staged goal: a body-frame target and a commanded speed, given once
//! on the command line or streamed over Zenoh (`lpnav/<source>/goal`), as on
//! the paper's hardware runs. A streamed goal must keep arriving: one older
//! than the timeout stops the robot. Speeds above the backbone's trained
//! maximum are clamped to it (said once), and a goal stamped further in the
//! future than the accepted clock skew is refused: its stamp would otherwise
//! make every later goal look out of order.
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

/// What a goal may ask for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalLimits {
    /// Commanded speeds above this are clamped to it, m/s.
    pub max_speed_mps: f32,
    /// Goals stamped more than this ahead of the robot's wall clock are refused, s.
    pub max_clock_skew_s: f64,
}

/// Why a bus goal was not applied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GoalRefusal {
    /// Older than a goal already applied.
    OutOfOrder,
    /// Stamped `ahead_s` seconds ahead of this clock, beyond `max_clock_skew_s`.
    FromTheFuture { ahead_s: f64, max_s: f64 },
    /// A NaN or infinite goal position.
    NonFinite,
}

impl std::fmt::Display for GoalRefusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GoalRefusal::OutOfOrder => write!(f, "stamped before the goal already applied"),
            GoalRefusal::FromTheFuture { ahead_s, max_s } => write!(
                f,
                "stamped {ahead_s:.3} s ahead of this robot's clock (max_goal_clock_skew_s = {max_s}): is the sender's clock wrong?"
            ),
            GoalRefusal::NonFinite => write!(f, "goal position is not finite"),
        }
    }
}

/// Turns goal inputs into a world-frame goal and watches its age.
#[derive(Debug, Clone)]
pub struct GoalTracker {
    source: GoalSource,
    timeout: Duration,
    limits: GoalLimits,
    /// The speed clamp has been reported.
    clamp_reported: bool,
    goal_world: Option<[f32; 2]>,
    speed: f32,
    last_update: Option<Instant>,
    last_stamp_ns: u64,
    /// The body-frame goal and speed last placed (repeats are heartbeats).
    last_goal: Option<([f32; 2], f32)>,
    /// Bus goals dropped because they were older than one already applied.
    pub out_of_order: u64,
    /// Bus goals refused for a stamp beyond the accepted clock skew.
    pub from_the_future: u64,
    /// Bus goals refused for a non-finite position.
    pub non_finite: u64,
    /// Goals whose speed was clamped to `max_speed_mps`.
    pub speed_clamped: u64,
    /// Goals placed in the odometry frame (repeats excluded).
    pub placed: u64,
    /// When a placement was last said on stderr (at most one a second).
    last_announced: Option<Instant>,
}

impl GoalTracker {
    pub fn new(source: GoalSource, timeout_s: f64, limits: GoalLimits) -> Self {
        Self {
            source,
            timeout: Duration::from_secs_f64(if timeout_s.is_finite() { timeout_s.max(0.0) } else { 0.0 }),
            limits,
            clamp_reported: false,
            goal_world: None,
            speed: 0.0,
            last_update: None,
            last_stamp_ns: 0,
            last_goal: None,
            out_of_order: 0,
            from_the_future: 0,
            non_finite: 0,
            speed_clamped: 0,
            placed: 0,
            last_announced: None,
        }
    }

    pub fn source(&self) -> GoalSource {
        self.source
    }

    /// Places a body-frame goal given at planar pose (x, y, yaw) into the
    /// world, and says where: a body-frame goal means "from where the robot
    /// stood when it arrived", which the operator cannot otherwise see.
    fn place(&mut self, pose: [f32; 3], goal_body: [f32; 2], speed: f32, now: Instant) {
        let d = rotate_body_to_world(pose[2], goal_body);
        let world = [pose[0] + d[0], pose[1] + d[1]];
        self.goal_world = Some(world);
        self.placed += 1;
        if self.last_announced.is_none_or(|t| now.saturating_duration_since(t) >= Duration::from_secs(1)) {
            self.last_announced = Some(now);
            eprintln!("{}", placement_line(goal_body, world, pose, self.placed));
        }
        let speed = speed.max(0.0);
        let max = self.limits.max_speed_mps;
        self.speed = if speed > max {
            self.speed_clamped += 1;
            if !self.clamp_reported {
                self.clamp_reported = true;
                eprintln!(
                    "lpnav deploy: goal speed {speed} m/s clamped to {max} m/s, the fastest the backbone was trained to \
                     (max_goal_speed_mps; said once, counted after)"
                );
            }
            max
        } else {
            speed
        };
    }

    /// Applies a goal message received now while the robot is at `pose`;
    /// `wall_now_ns` is this machine's wall clock (ns since the Unix epoch),
    /// the clock the sender stamps goals with.
    pub fn on_message(&mut self, goal: &NavGoal, pose: [f32; 3], now: Instant, wall_now_ns: u64) -> Result<(), GoalRefusal> {
        let ahead_s = goal.stamp_ns.saturating_sub(wall_now_ns) as f64 * 1e-9;
        if ahead_s > self.limits.max_clock_skew_s {
            self.from_the_future += 1;
            return Err(GoalRefusal::FromTheFuture { ahead_s, max_s: self.limits.max_clock_skew_s });
        }
        if !goal.goal_body.iter().all(|v| v.is_finite()) {
            self.non_finite += 1;
            return Err(GoalRefusal::NonFinite);
        }
        if goal.stamp_ns < self.last_stamp_ns {
            self.out_of_order += 1;
            return Err(GoalRefusal::OutOfOrder);
        }
        self.last_stamp_ns = goal.stamp_ns;
        // A repeat of the current goal is a heartbeat: re-placing it at the
        // current pose would move a body-frame target along with the robot.
        let same = self.last_goal == Some((goal.goal_body, goal.speed));
        if !same {
            self.place(pose, goal.goal_body, goal.speed, now);
            self.last_goal = Some((goal.goal_body, goal.speed));
        }
        self.last_update = Some(now);
        Ok(())
    }

    /// The goal for this step (a fixed goal is placed on the first call).
    pub fn current(&mut self, pose: [f32; 3], now: Instant) -> GoalState {
        match self.source {
            GoalSource::Fixed { goal_body, speed } => {
                if self.goal_world.is_none() {
                    self.place(pose, goal_body, speed, now);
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

/// The stderr line of a goal placement; [`parse_placement_line`] reads it back.
fn placement_line(goal_body: [f32; 2], world: [f32; 2], pose: [f32; 3], placed: u64) -> String {
    format!(
        "lpnav deploy: goal {placed} (body [{:.3}, {:.3}]) placed at odom [{:.4}, {:.4}] from pose [{:.4}, {:.4}, {:.4} rad]",
        goal_body[0], goal_body[1], world[0], world[1], pose[0], pose[1], pose[2]
    )
}

/// A goal placement as `lpnav deploy` reports it on stderr.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    pub goal_body: [f32; 2],
    pub world: [f32; 2],
    /// The planar pose (x, y, yaw) the goal was placed from.
    pub pose: [f32; 3],
}

/// Reads a placement line of `lpnav deploy`'s stderr (None for any other line).
pub fn parse_placement_line(line: &str) -> Option<Placement> {
    let rest = line.strip_prefix("lpnav deploy: goal ")?;
    let numbers = |s: &str| -> Option<Vec<f32>> {
        s.split(',').map(|v| v.trim().trim_end_matches(" rad").parse().ok()).collect()
    };
    let between = |s: &'static str| -> Option<Vec<f32>> {
        let after = rest.split(s).nth(1)?;
        numbers(after.split(']').next()?)
    };
    let (b, w, p) = (between("(body [")?, between("placed at odom [")?, between("from pose [")?);
    match (b.as_slice(), w.as_slice(), p.as_slice()) {
        (&[b0, b1], &[w0, w1], &[p0, p1, p2]) => Some(Placement { goal_body: [b0, b1], world: [w0, w1], pose: [p0, p1, p2] }),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: GoalLimits = GoalLimits { max_speed_mps: 3.0, max_clock_skew_s: 1.0 };
    /// A wall clock well past every stamp the tests use.
    const WALL: u64 = 1_000_000_000_000;

    #[test]
    fn body_goal_is_placed_in_the_world_at_the_pose_it_was_given() {
        let mut t = GoalTracker::new(GoalSource::Fixed { goal_body: [2.0, 0.0], speed: 0.8 }, 0.5, LIMITS);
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
        let mut t = GoalTracker::new(GoalSource::Bus, 0.5, LIMITS);
        let t0 = Instant::now();
        assert_eq!(t.current([0.0; 3], t0), GoalState::None);
        let msg = NavGoal { goal_body: [3.0, 1.0], speed: 1.0, stamp_ns: 10 };
        assert!(t.on_message(&msg, [0.0; 3], t0, WALL).is_ok());
        assert!(matches!(t.current([0.0; 3], t0 + Duration::from_millis(400)), GoalState::Active { .. }));
        let stale = t.current([0.0; 3], t0 + Duration::from_millis(600));
        assert!(matches!(stale, GoalState::Stale { age_s } if age_s > 0.5), "{stale:?}");
        // An older message is ignored; a newer one revives the goal.
        assert_eq!(t.on_message(&NavGoal { stamp_ns: 5, ..msg }, [0.0; 3], t0 + Duration::from_millis(700), WALL), Err(GoalRefusal::OutOfOrder));
        assert_eq!(t.out_of_order, 1);
        // The same goal again, sent from another pose, is a heartbeat: the
        // world goal stays where it was placed.
        assert!(t.on_message(&NavGoal { stamp_ns: 20, ..msg }, [2.0, 0.0, 0.0], t0 + Duration::from_millis(700), WALL).is_ok());
        let GoalState::Active { goal_world, .. } = t.current([2.0, 0.0, 0.0], t0 + Duration::from_millis(800)) else {
            panic!("revived")
        };
        assert_eq!(goal_world, [3.0, 1.0]);
        // A new goal is placed at the pose it arrives at.
        assert!(t.on_message(&NavGoal { goal_body: [1.0, 0.0], stamp_ns: 30, ..msg }, [2.0, 0.0, 0.0], t0 + Duration::from_millis(900), WALL).is_ok());
        let GoalState::Active { goal_world, .. } = t.current([2.0, 0.0, 0.0], t0 + Duration::from_millis(900)) else {
            panic!("active")
        };
        assert_eq!(goal_world, [3.0, 0.0]);
    }

    #[test]
    fn goal_speed_is_clamped_to_the_trained_maximum() {
        let mut fixed = GoalTracker::new(GoalSource::Fixed { goal_body: [5.0, 0.0], speed: 30.0 }, 0.5, LIMITS);
        let GoalState::Active { speed, .. } = fixed.current([0.0; 3], Instant::now()) else { panic!("active") };
        assert_eq!(speed, 3.0, "lpnav deploy --speed 30");
        assert_eq!(fixed.speed_clamped, 1);
        let mut bus = GoalTracker::new(GoalSource::Bus, 0.5, LIMITS);
        let t0 = Instant::now();
        bus.on_message(&NavGoal { goal_body: [5.0, 0.0], speed: 3.6, stamp_ns: 1 }, [0.0; 3], t0, WALL).expect("applied");
        let GoalState::Active { speed, .. } = bus.current([0.0; 3], t0) else { panic!("active") };
        assert_eq!(speed, 3.0, "a peer asking for the open-field cap");
        bus.on_message(&NavGoal { goal_body: [4.0, 0.0], speed: 0.8, stamp_ns: 2 }, [0.0; 3], t0, WALL).expect("applied");
        let GoalState::Active { speed, .. } = bus.current([0.0; 3], t0) else { panic!("active") };
        assert_eq!(speed, 0.8, "slower goals pass unchanged");
    }

    #[test]
    fn a_goal_from_the_future_is_refused_and_does_not_lock_out_later_goals() {
        let mut t = GoalTracker::new(GoalSource::Bus, 0.5, LIMITS);
        let t0 = Instant::now();
        let wall = WALL;
        // A sender whose clock runs an hour ahead.
        let future = NavGoal { goal_body: [9.0, 0.0], speed: 1.0, stamp_ns: wall + 3_600_000_000_000 };
        let e = t.on_message(&future, [0.0; 3], t0, wall).unwrap_err();
        assert!(matches!(e, GoalRefusal::FromTheFuture { ahead_s, .. } if (ahead_s - 3600.0).abs() < 1e-6), "{e:?}");
        assert!(e.to_string().contains("max_goal_clock_skew_s"), "{e}");
        assert_eq!(t.from_the_future, 1);
        assert_eq!(t.current([0.0; 3], t0), GoalState::None, "not applied");
        // An honest goal stamped now is taken.
        let now_goal = NavGoal { goal_body: [2.0, 0.0], speed: 1.0, stamp_ns: wall };
        assert!(t.on_message(&now_goal, [0.0; 3], t0, wall).is_ok());
        let GoalState::Active { goal_world, .. } = t.current([0.0; 3], t0) else { panic!("the honest goal is active") };
        assert_eq!(goal_world, [2.0, 0.0]);
        // Within the skew is accepted (a clock 0.5 s ahead).
        let ahead = NavGoal { goal_body: [3.0, 0.0], stamp_ns: wall + 500_000_000, ..now_goal };
        assert!(t.on_message(&ahead, [0.0; 3], t0, wall).is_ok());
        // A NaN position is refused, named, counted.
        let nan = NavGoal { goal_body: [f32::NAN, 0.0], stamp_ns: wall + 600_000_000, ..now_goal };
        assert_eq!(t.on_message(&nan, [0.0; 3], t0, wall), Err(GoalRefusal::NonFinite));
        assert_eq!(t.non_finite, 1);
    }

    #[test]
    fn a_placement_line_reads_back_and_placements_are_counted() {
        let line = placement_line([6.0, 0.5], [5.9744, -0.5002], [0.01, -0.02, -0.1658], 1);
        let p = parse_placement_line(&line).unwrap_or_else(|| panic!("parses: {line}"));
        assert_eq!(p, Placement { goal_body: [6.0, 0.5], world: [5.9744, -0.5002], pose: [0.01, -0.02, -0.1658] });
        assert_eq!(parse_placement_line("lpnav deploy: goal speed 4 m/s clamped"), None);
        let mut t = GoalTracker::new(GoalSource::Bus, 0.5, LIMITS);
        let t0 = Instant::now();
        for (i, body) in [[1.0, 0.0], [1.0, 0.0], [2.0, 0.0]].into_iter().enumerate() {
            let msg = NavGoal { goal_body: body, speed: 0.5, stamp_ns: i as u64 };
            t.on_message(&msg, [0.0; 3], t0, WALL).expect("applied");
        }
        assert_eq!(t.placed, 2, "a repeat is a heartbeat, not a placement");
    }
}
