//! What one evaluated episode leaves behind, and the names of the paper's
//! conditions. This module is the contract between the evaluator (which
//! fills records) and the reports (which only read them).
use lpnav_nav::metrics::EpisodeResult;
use lpnav_proto::layout::LayoutSpec;
use serde::{Deserialize, Serialize};

/// The two official navigation tasks (paper III-A).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// Approach a straight wall across the route and bypass it.
    OpenWall,
    /// Room boundaries, a central wall and free-standing boxes.
    Indoor,
}

impl Task {
    pub const ALL: [Task; 2] = [Task::OpenWall, Task::Indoor];
    /// Display name used in the tables ("Open wall", "Indoor").
    pub fn display(self) -> &'static str {
        match self {
            Task::OpenWall => "Open wall",
            Task::Indoor => "Indoor",
        }
    }
    /// Machine key, the same as the serde name ("open_wall", "indoor"): used
    /// in file names and the CSV, where spaces are a nuisance.
    pub fn key(self) -> &'static str {
        match self {
            Task::OpenWall => "open_wall",
            Task::Indoor => "indoor",
        }
    }
}

/// Which velocity signal the planner uses (paper II-C).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlannerMode {
    /// Dead reckoning: joint velocities in, v_x head integrates the goal.
    Dr,
    /// Odometry: the goal offset comes from odometry; no velocity head.
    Odom,
}

impl PlannerMode {
    pub fn display(self) -> &'static str {
        match self {
            PlannerMode::Dr => "DR",
            PlannerMode::Odom => "Odom",
        }
    }
}

/// Which bearing the teacher's label (and, under teacher forcing, the
/// rollout command) follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LabelControl {
    /// Dynamic route shaping (eq. 5-6).
    Dynamic,
    /// Always the active waypoint's bearing.
    WaypointOnly,
    /// Always the key goal's bearing.
    KeyGoalOnly,
}

/// The rows of the paper's Table III (Full is also the Table II method row).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Variant {
    /// Dynamic route shaping, teacher forcing on, safety filter on.
    Full,
    /// Labels and rollout follow the waypoint bearing only.
    WaypointOnly,
    /// Labels and rollout follow the key-goal bearing only.
    KeyGoalOnly,
    /// Dynamic labels, but the rollout command is the key-goal bearing.
    NoTeacherForcing,
    /// The Full checkpoint evaluated with the safety filter disabled.
    NoSafetyFilter,
}

impl Variant {
    /// Table III row order.
    pub const ALL: [Variant; 5] = [
        Variant::Full,
        Variant::WaypointOnly,
        Variant::KeyGoalOnly,
        Variant::NoTeacherForcing,
        Variant::NoSafetyFilter,
    ];

    pub fn display(self) -> &'static str {
        match self {
            Variant::Full => "Full",
            Variant::WaypointOnly => "Waypoint-only control",
            Variant::KeyGoalOnly => "Key-goal-only control",
            Variant::NoTeacherForcing => "No teacher forcing",
            Variant::NoSafetyFilter => "No safety filter",
        }
    }
    /// The label control the variant's demos were collected with.
    pub fn label_control(self) -> LabelControl {
        match self {
            Variant::WaypointOnly => LabelControl::WaypointOnly,
            Variant::KeyGoalOnly => LabelControl::KeyGoalOnly,
            _ => LabelControl::Dynamic,
        }
    }
    /// Whether the teacher's target drove the backbone during collection.
    pub fn teacher_forcing(self) -> bool {
        self != Variant::NoTeacherForcing
    }
    /// Whether the safety filter runs at evaluation.
    pub fn safety_filter(self) -> bool {
        self != Variant::NoSafetyFilter
    }
    /// The planner-present reference whose completion the PP-NoPP gap
    /// subtracts from: the same teacher driving, same safety setting.
    pub fn pp_reference(self) -> Condition {
        Condition::Teacher { control: self.label_control(), safety_filter: self.safety_filter() }
    }
}

/// Who steers the frozen backbone in an evaluation episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Condition {
    /// R1 backbone-only: heading straight at the key goal, safety filter on.
    R1,
    /// The teacher drives (planner present, PP). `Dynamic` with the filter
    /// on is T1, the on-time calibration stream.
    Teacher { control: LabelControl, safety_filter: bool },
    /// The distilled planner drives (planner-free, NoPP).
    Planner { mode: PlannerMode, variant: Variant },
}

impl Condition {
    /// T1: the calibration reference of the on-time budget.
    pub const T1: Condition = Condition::Teacher { control: LabelControl::Dynamic, safety_filter: true };

    /// A stable, human-readable name ("R1 Backbone-only", "T1 Teacher (PP)",
    /// "Ours (DR) NoPP", "DR Waypoint-only control NoPP", ...), used in the
    /// CSV and figure legends.
    pub fn display(self) -> String {
        match self {
            Condition::R1 => "R1 Backbone-only".into(),
            Condition::T1 => "T1 Teacher (PP)".into(),
            Condition::Teacher { control, safety_filter } => {
                let c = match control {
                    LabelControl::Dynamic => "dynamic",
                    LabelControl::WaypointOnly => "waypoint-only",
                    LabelControl::KeyGoalOnly => "key-goal-only",
                };
                format!("Teacher {c} (PP){}", if safety_filter { "" } else { " no filter" })
            }
            Condition::Planner { mode, variant: Variant::Full } => format!("Ours ({}) NoPP", mode.display()),
            Condition::Planner { mode, variant } => format!("{} {} NoPP", mode.display(), variant.display()),
        }
    }

    /// A compact machine key ("r1", "teacher/dynamic/filter",
    /// "planner/dr/no_safety_filter"): one token per field, so a CSV reader
    /// can split it without parsing display names.
    pub fn key(self) -> String {
        fn control(c: LabelControl) -> &'static str {
            match c {
                LabelControl::Dynamic => "dynamic",
                LabelControl::WaypointOnly => "waypoint_only",
                LabelControl::KeyGoalOnly => "key_goal_only",
            }
        }
        fn variant(v: Variant) -> &'static str {
            match v {
                Variant::Full => "full",
                Variant::WaypointOnly => "waypoint_only",
                Variant::KeyGoalOnly => "key_goal_only",
                Variant::NoTeacherForcing => "no_teacher_forcing",
                Variant::NoSafetyFilter => "no_safety_filter",
            }
        }
        match self {
            Condition::R1 => "r1".into(),
            Condition::Teacher { control: c, safety_filter } => {
                format!("teacher/{}/{}", control(c), if safety_filter { "filter" } else { "no_filter" })
            }
            Condition::Planner { mode, variant: v } => {
                format!("planner/{}/{}", if mode == PlannerMode::Dr { "dr" } else { "odom" }, variant(v))
            }
        }
    }
}

/// One evaluated episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    pub task: Task,
    pub condition: Condition,
    /// Evaluation seed (0, 1, 2): the layouts and the planner's training seed.
    pub seed: u64,
    /// Episode index within (task, condition, seed); the same index is the
    /// same layout for every condition.
    pub episode: u32,
    /// Which body ran it: "proxy" or "g1".
    pub body: String,
    /// The scene (obstacles, spawn, goal) for trajectory figures.
    pub layout: LayoutSpec,
    /// The metrics of section III-B.
    pub result: EpisodeResult,
    /// Base positions, world frame, decimated to about 10 Hz.
    pub path: Vec<[f32; 2]>,
}
