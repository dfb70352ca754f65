//! `deploy.yaml`: what unitree_rl_mjlab's deploy reads next to
//! `policy.onnx`, with lpnav's values.
//!
//! Keys as in unitree_rl_mjlab's `params/deploy.yaml` (mjlab's exporter):
//! `joint_ids_map`, `step_dt`, `stiffness`, `damping`, `default_joint_pos`,
//! `actions.JointPositionAction` (`scale`, `offset`, `clip`, `joint_names`,
//! `joint_ids`) and `observations.<term>` (`params`, `clip`, `scale`,
//! `history_length`), all in Unitree's motor order (identity
//! `joint_ids_map`: the menagerie G1's actuator order is the motor order,
//! checked). lpnav adds what a reader needs to run this policy without
//! guessing: `joint_names`, `sim_dt` and `decimation`, each observation
//! term's `size` and meaning, and a `policy` block (file, input and output
//! names and shapes, opset, layout fingerprint, weights version).
//!
//! Observation scales are 1: the normaliser is inside the ONNX graph, so
//! the terms go in raw, in the units `lpnav describe obs` gives. The action
//! maps to a PD target as in training: `offset + scale * clip(action, -1,
//! 1)` (`lpnav_sim::robot::G1::targets`).
use crate::onnx;
use crate::ExportError;
use lpnav_model::{BackboneActorCritic, NamedState};
use lpnav_sim::env::EnvConfig;
use lpnav_sim::obs;
use std::fmt::Write;

/// The G1's per-joint tables as the simulator trains with them.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotTables {
    /// Actuated joints in actuator (= Unitree motor) order.
    pub joint_names: Vec<String>,
    pub stiffness: Vec<f64>,
    pub damping: Vec<f64>,
    pub default_joint_pos: Vec<f64>,
    pub action_scale: Vec<f64>,
}

impl RobotTables {
    /// Loads the training model and configures the G1 with `env.robot`
    /// (the PD gains and action scales depend on the model's armature and
    /// effort limits), refusing a joint order that is not Unitree's.
    pub fn from_sim(env: &EnvConfig) -> Result<Self, ExportError> {
        let robot_err = |e: String| ExportError::Robot(e);
        let mut model = lpnav_sim::scene::load_training_model(env.obstacle_pool, &lpnav_sim::scene::default_cache_dir())
            .map_err(|e| robot_err(e.to_string()))?;
        let g1 = lpnav_sim::robot::G1::configure(&mut model, &env.robot).map_err(|e| robot_err(e.to_string()))?;
        lpnav_deploy::unitree::check_motor_order(&g1.joint_names)
            .map_err(|e| robot_err(format!("joint order is not Unitree's motor order: {e}")))?;
        Ok(Self {
            joint_names: g1.joint_names,
            stiffness: g1.kp,
            damping: g1.kd,
            default_joint_pos: g1.q0,
            action_scale: g1.action_scale,
        })
    }
}

/// One observation term.
#[derive(Debug, Clone, PartialEq)]
pub struct ObsTermEntry {
    pub name: String,
    pub size: usize,
    pub doc: String,
    /// Term parameters (`period` of the gait clock).
    pub params: Vec<(String, f64)>,
}

/// Everything `deploy.yaml` says.
#[derive(Debug, Clone, PartialEq)]
pub struct DeployYaml {
    pub robot: RobotTables,
    pub step_dt: f64,
    pub sim_dt: f64,
    pub decimation: u32,
    pub observations: Vec<ObsTermEntry>,
    pub obs_layout: String,
    pub obs_dim: usize,
    pub action_dim: usize,
    pub source: String,
    pub version: u64,
}

impl DeployYaml {
    pub fn new(
        net: &BackboneActorCritic,
        robot: &RobotTables,
        env: &EnvConfig,
        source: &str,
        version: u64,
    ) -> Result<Self, ExportError> {
        let layout = obs::backbone_actor();
        let config = net.config();
        if layout.dim() != config.obs_dim() || robot.joint_names.len() != config.action_dim {
            return Err(ExportError::Network(format!(
                "the network takes {} observations and gives {} actions; the G1 runtime builds {} and drives {} joints",
                config.obs_dim(),
                config.action_dim,
                layout.dim(),
                robot.joint_names.len()
            )));
        }
        let observations = layout
            .terms
            .iter()
            .map(|t| ObsTermEntry {
                name: t.name.into(),
                size: t.size,
                doc: t.doc.into(),
                // The f32 setting's own shortest decimal (0.8, not 0.800000011920929).
                params: if t.name == "gait_phase" {
                    vec![("period".into(), env.gait_period_s.to_string().parse().unwrap_or(f64::from(env.gait_period_s)))]
                } else {
                    vec![]
                },
            })
            .collect();
        Ok(Self {
            robot: robot.clone(),
            // In f64 from its parts: the f32 policy_dt would print as 0.0199999995.
            step_dt: env.physics_dt * f64::from(env.decimation),
            sim_dt: env.physics_dt,
            decimation: env.decimation,
            observations,
            obs_layout: net.obs_layout().into(),
            obs_dim: config.obs_dim(),
            action_dim: config.action_dim,
            source: source.into(),
            version,
        })
    }

    /// The YAML text (block style, flow lists; every string that YAML could
    /// read as something else is quoted).
    pub fn to_yaml(&self) -> String {
        let r = &self.robot;
        let mut y = String::new();
        let _ = writeln!(y, "# Written by lpnav export from {} (version {}).", quote(&self.source), self.version);
        let _ = writeln!(y, "# PD target = default_joint_pos + scale * clip(action, -1, 1), joints in Unitree motor order.");
        let _ = writeln!(y, "joint_names: {}", list(r.joint_names.iter().map(|n| quote(n))));
        let _ = writeln!(y, "joint_ids_map: {}", list((0..r.joint_names.len()).map(|i| i.to_string())));
        let _ = writeln!(y, "step_dt: {}", num(self.step_dt));
        let _ = writeln!(y, "sim_dt: {}", num(self.sim_dt));
        let _ = writeln!(y, "decimation: {}", self.decimation);
        let _ = writeln!(y, "stiffness: {}", nums(&r.stiffness));
        let _ = writeln!(y, "damping: {}", nums(&r.damping));
        let _ = writeln!(y, "default_joint_pos: {}", nums(&r.default_joint_pos));
        y.push_str("actions:\n  JointPositionAction:\n");
        let _ = writeln!(y, "    clip: {{\".*\": [-1.0, 1.0]}}");
        let _ = writeln!(y, "    joint_names: [\".*\"]");
        let _ = writeln!(y, "    scale: {}", nums(&r.action_scale));
        let _ = writeln!(y, "    offset: {}", nums(&r.default_joint_pos));
        let _ = writeln!(y, "    joint_ids: null");
        y.push_str("observations:\n");
        for t in &self.observations {
            let _ = writeln!(y, "  {}:", t.name);
            let params: Vec<String> = t.params.iter().map(|(k, v)| format!("{k}: {}", num(*v))).collect();
            let _ = writeln!(y, "    params: {{{}}}", params.join(", "));
            let _ = writeln!(y, "    clip: null");
            let _ = writeln!(y, "    scale: {}", nums(&vec![1.0; t.size]));
            let _ = writeln!(y, "    history_length: 1");
            let _ = writeln!(y, "    size: {}", t.size);
            let _ = writeln!(y, "    doc: {}", quote(&t.doc));
        }
        y.push_str("policy:\n");
        let _ = writeln!(y, "  file: {}", crate::POLICY_FILE);
        let _ = writeln!(y, "  input: {}", onnx::INPUT);
        let _ = writeln!(y, "  input_shape: [{}, {}]", quote(onnx::BATCH), self.obs_dim);
        let _ = writeln!(y, "  output: {}", onnx::OUTPUT);
        let _ = writeln!(y, "  output_shape: [{}, {}]", quote(onnx::BATCH), self.action_dim);
        let _ = writeln!(y, "  opset: {}", onnx::OPSET);
        let _ = writeln!(y, "  deterministic: true");
        let _ = writeln!(y, "  normalizer_folded_in: true");
        let _ = writeln!(y, "  obs_layout: {}", quote(&self.obs_layout));
        let _ = writeln!(y, "  weights_version: {}", self.version);
        y
    }
}

/// A float YAML 1.1 readers (PyYAML) take as a float: Rust's shortest
/// round-trip form, with a `.0` where an exponent has no point (`1e-7`
/// would be a string to YAML 1.1).
fn num(v: f64) -> String {
    let s = format!("{v:?}");
    match s.find('e') {
        Some(i) if !s[..i].contains('.') => format!("{}.0{}", &s[..i], &s[i..]),
        _ => s,
    }
}

fn nums(values: &[f64]) -> String {
    list(values.iter().map(|&v| num(v)))
}

fn list(items: impl Iterator<Item = String>) -> String {
    format!("[{}]", items.collect::<Vec<_>>().join(", "))
}

/// A double-quoted YAML string.
fn quote(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            c if c.is_control() => {
                let _ = write!(out, "\\x{:02x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_stay_floats_for_yaml_1_1() {
        assert_eq!(num(0.0), "0.0");
        assert_eq!(num(-0.2), "-0.2");
        assert_eq!(num(1e-7), "1.0e-7");
        assert_eq!(num(40.5), "40.5");
        assert_eq!(quote("a\"b\\c"), "\"a\\\"b\\\\c\"");
    }
}
