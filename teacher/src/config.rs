//! Teacher parameters the paper leaves open, with the reasoning for each
//! default. `configs/teacher.toml` holds the same defaults as a file; a test
//! keeps the two in sync.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::TeacherError;

/// Which bearing the teacher's label follows (paper Fig. 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TeacherMode {
    /// Route shaping (eq. 5-6): the gate blends waypoint and key-goal bearings.
    #[default]
    Dynamic,
    /// alpha = 0: always the waypoint bearing (the route-template baseline).
    WaypointOnly,
    /// alpha = 1: always the key-goal bearing (no bypass supervision).
    KeyGoalOnly,
}

/// Occupancy grid rasterisation and inflation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridConfig {
    /// Cell size, m. 5 cm resolves the thinnest room walls (10 cm) and keeps
    /// a 20 m x 20 m room at 160k cells, which A-star plans in milliseconds.
    pub resolution: f32,
    /// Robot footprint radius, m. The G1's shoulders are about 0.45 m wide
    /// and swing a little while walking; 0.3 m covers the torso and arms.
    pub robot_radius: f32,
    /// Extra inflation beyond the footprint, m. Covers grid quantisation
    /// (up to half a cell diagonal) plus tracking error of the walking gait.
    pub safety_margin: f32,
    /// Extra cost per metre at the inflation boundary, relative to 1 in the
    /// open. 3 makes a path pay a short detour rather than scrape a wall,
    /// while narrow doorways (where every route is close) stay usable.
    pub clearance_cost_weight: f32,
    /// Distance beyond the inflation zone over which the clearance cost
    /// fades to zero, m. 0.5 m keeps preferred routes about 0.9 m from walls,
    /// which leaves the side raycasts a clear view and room to turn.
    pub clearance_cost_range: f32,
    /// Treat the layout's bounds as walls. Off: the bounds are only the
    /// region of interest, and rooms have explicit wall boxes.
    pub bounds_are_walls: bool,
}

impl Default for GridConfig {
    fn default() -> Self {
        Self {
            resolution: 0.05,
            robot_radius: 0.3,
            safety_margin: 0.1,
            clearance_cost_weight: 3.0,
            clearance_cost_range: 0.5,
            bounds_are_walls: false,
        }
    }
}

impl GridConfig {
    /// Obstacle inflation radius: robot radius plus margin.
    pub fn inflation_radius(&self) -> f32 {
        self.robot_radius + self.safety_margin
    }
}

/// Route extraction and following.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RouteConfig {
    /// Replace the 8-connected staircase with line-of-sight shortcuts. On:
    /// headings then follow straight segments instead of 45-degree zigzags,
    /// and the route length approximates the continuous geodesic.
    pub line_of_sight_shortcut: bool,
    /// Maximum spacing between consecutive waypoints, m. At 1 m/s, 0.5 m is
    /// half a second of walking: the waypoint bearing changes smoothly.
    pub waypoint_spacing: f32,
    /// Distance at which the active waypoint counts as reached, m. Slightly
    /// less than the spacing so waypoints are never skipped two at a time
    /// by radius alone, and larger than the gait's lateral sway.
    pub reach_radius: f32,
    /// Lateral deviation from the route that triggers a replan, m. 0.6 m is
    /// more than the gait sway and the gate's deliberate cut towards the key
    /// goal, but less than a typical gap between obstacles.
    pub corridor_width: f32,
    /// Search radius for a free cell when replanning from a position inside
    /// the inflation zone (the robot brushing a wall), m. Equal to the
    /// inflation radius: from anywhere outside an obstacle a free cell is
    /// that close.
    pub start_snap_radius: f32,
    /// Policy steps to wait after a failed replan before trying again, so an
    /// impossible situation costs one search per 0.2 s instead of per step.
    pub replan_retry_steps: u32,
    /// Distance the key goal may move before the route is replanned, m.
    pub goal_moved_tolerance: f32,
}

impl Default for RouteConfig {
    fn default() -> Self {
        Self {
            line_of_sight_shortcut: true,
            waypoint_spacing: 0.5,
            reach_radius: 0.4,
            corridor_width: 0.6,
            start_snap_radius: 0.4,
            replan_retry_steps: 10,
            goal_moved_tolerance: 0.25,
        }
    }
}

/// Route-shaping gate, eq. 5-6.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GateConfig {
    /// Raycast range that normalised value 1 stands for, m (paper: 4 m).
    pub d_max: f32,
    /// Forward clearance at which the gate is half open, m. At 1 m/s, 1.5 m
    /// is 1.5 s of walking: enough to turn the G1 before contact.
    pub d_turn: f32,
    /// Goal-side clearance below which the gate closes outright, m. The G1's
    /// shoulder half-width (about 0.25 m) plus inflation margin and sway.
    pub d_block: f32,
    /// Sigmoid sharpness, 1/m. 4 /m moves alpha from 0.12 to 0.88 over one
    /// metre of clearance: decisive, but not a switch that chatters.
    pub k_alpha: f32,
    /// EMA rate when alpha rises (release towards the key goal). Slow, about
    /// 0.2 s time constant at 50 Hz, so a flicker of open space does not
    /// swing the heading back into the obstacle.
    pub mu_up: f32,
    /// EMA rate when alpha falls (engage the bypass waypoint). Fast, one or
    /// two steps, so the teacher reacts at once when an obstacle appears.
    pub mu_down: f32,
}

impl Default for GateConfig {
    fn default() -> Self {
        Self { d_max: 4.0, d_turn: 1.5, d_block: 0.6, k_alpha: 4.0, mu_up: 0.1, mu_down: 0.5 }
    }
}

/// The complete teacher configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TeacherConfig {
    /// Which bearing the label follows.
    pub mode: TeacherMode,
    /// Send the label as the backbone's heading command during collection.
    /// On by default: the paper's route shaping steers the rollout itself;
    /// off, the backbone gets the raw key-goal bearing and the label only
    /// annotates.
    pub teacher_forcing: bool,
    /// Also emit the measured forward body velocity as a label (the dead-
    /// reckoning student's velocity head). Off: odometry students have no
    /// velocity head.
    pub velocity_label: bool,
    pub grid: GridConfig,
    pub route: RouteConfig,
    pub gate: GateConfig,
}

impl Default for TeacherConfig {
    fn default() -> Self {
        Self {
            mode: TeacherMode::Dynamic,
            teacher_forcing: true,
            velocity_label: false,
            grid: GridConfig::default(),
            route: RouteConfig::default(),
            gate: GateConfig::default(),
        }
    }
}

impl TeacherConfig {
    /// Parses a TOML config; missing fields take their defaults.
    pub fn from_toml_str(text: &str, origin: &Path) -> Result<Self, TeacherError> {
        let cfg: TeacherConfig =
            toml::from_str(text).map_err(|source| TeacherError::ParseConfig { path: origin.to_path_buf(), source })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads and validates a TOML config file.
    pub fn load(path: &Path) -> Result<Self, TeacherError> {
        let text = std::fs::read_to_string(path).map_err(|source| TeacherError::ReadConfig { path: path.to_path_buf(), source })?;
        Self::from_toml_str(&text, path)
    }

    /// Rejects values that would make the teacher meaningless or divide by zero.
    pub fn validate(&self) -> Result<(), TeacherError> {
        let positive = |field: &'static str, value: f32| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(TeacherError::InvalidConfig { field, value, reason: "must be positive and finite" })
            }
        };
        let non_negative = |field: &'static str, value: f32| {
            if value.is_finite() && value >= 0.0 {
                Ok(())
            } else {
                Err(TeacherError::InvalidConfig { field, value, reason: "must be non-negative and finite" })
            }
        };
        let rate = |field: &'static str, value: f32| {
            if value > 0.0 && value <= 1.0 {
                Ok(())
            } else {
                Err(TeacherError::InvalidConfig { field, value, reason: "EMA rate must be in (0, 1]" })
            }
        };
        positive("grid.resolution", self.grid.resolution)?;
        non_negative("grid.robot_radius", self.grid.robot_radius)?;
        non_negative("grid.safety_margin", self.grid.safety_margin)?;
        non_negative("grid.clearance_cost_weight", self.grid.clearance_cost_weight)?;
        positive("grid.clearance_cost_range", self.grid.clearance_cost_range)?;
        positive("route.waypoint_spacing", self.route.waypoint_spacing)?;
        positive("route.reach_radius", self.route.reach_radius)?;
        positive("route.corridor_width", self.route.corridor_width)?;
        non_negative("route.start_snap_radius", self.route.start_snap_radius)?;
        non_negative("route.goal_moved_tolerance", self.route.goal_moved_tolerance)?;
        positive("gate.d_max", self.gate.d_max)?;
        non_negative("gate.d_turn", self.gate.d_turn)?;
        non_negative("gate.d_block", self.gate.d_block)?;
        positive("gate.k_alpha", self.gate.k_alpha)?;
        rate("gate.mu_up", self.gate.mu_up)?;
        rate("gate.mu_down", self.gate.mu_down)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_toml_gives_defaults() {
        let cfg = TeacherConfig::from_toml_str("", Path::new("<test>")).expect("empty config is valid");
        assert_eq!(cfg, TeacherConfig::default());
    }

    #[test]
    fn partial_toml_overrides_only_named_fields() {
        let cfg = TeacherConfig::from_toml_str("mode = \"waypoint_only\"\n[gate]\nmu_up = 0.2\n", Path::new("<test>")).expect("valid");
        assert_eq!(cfg.mode, TeacherMode::WaypointOnly);
        assert_eq!(cfg.gate.mu_up, 0.2);
        assert_eq!(cfg.gate.mu_down, GateConfig::default().mu_down);
    }

    #[test]
    fn unknown_fields_and_bad_values_are_rejected() {
        let err = TeacherConfig::from_toml_str("[gate]\nmu_upp = 0.2\n", Path::new("cfg.toml")).expect_err("typo");
        assert!(err.to_string().contains("cfg.toml"), "{err}");
        let err = TeacherConfig::from_toml_str("[gate]\nmu_up = 0.0\n", Path::new("cfg.toml")).expect_err("zero rate");
        assert!(err.to_string().contains("gate.mu_up"), "{err}");
        let err = TeacherConfig::from_toml_str("[grid]\nresolution = -1.0\n", Path::new("cfg.toml")).expect_err("negative");
        assert!(matches!(err, TeacherError::InvalidConfig { field: "grid.resolution", .. }));
    }

    #[test]
    fn shipped_config_file_matches_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/teacher.toml");
        let cfg = TeacherConfig::load(&path).expect("configs/teacher.toml parses");
        assert_eq!(cfg, TeacherConfig::default(), "configs/teacher.toml drifted from TeacherConfig::default()");
    }
}
