//! Adam with global gradient-norm clipping, written over a var store's
//! tensors so that its state (first and second moments, step count) can be
//! checkpointed and restored exactly: tch's `nn::Optimizer` keeps Adam's
//! moments inside libtorch's C++ optimiser with no accessor, so a resumed
//! run would restart them from zero and diverge from an uninterrupted one.
//!
//! The update is PyTorch's `torch.optim.Adam` (no weight decay, no
//! amsgrad): `m = lerp(m, g, 1 - b1)`, `v = lerp(v, g^2, 1 - b2)`,
//! `p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)`.
//!
//! ```
//! use lpnav_model::optim::{Adam, AdamConfig};
//! use tch::{nn, Device, Kind, Tensor};
//!
//! let vs = nn::VarStore::new(Device::Cpu);
//! let w = vs.root().var("w", &[1], nn::Init::Const(3.0));
//! let mut adam = Adam::new(&vs, AdamConfig::default());
//! for _ in 0..200 {
//!     adam.zero_grad();
//!     (&w * &w).sum(Kind::Float).backward();
//!     adam.clip_grad_norm(1.0);
//!     adam.step(0.05);
//! }
//! assert!(w.double_value(&[0]).abs() < 0.1);
//! ```
use crate::error::ModelError;
use crate::state::{HostTensor, StateDict};
use serde::{Deserialize, Serialize};
use tch::{nn, Tensor};

/// Adam's constants (PyTorch defaults).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdamConfig {
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self { beta1: 0.9, beta2: 0.999, eps: 1e-8 }
    }
}

/// Adam over the trainable variables of one var store, by name.
#[derive(Debug)]
pub struct Adam {
    config: AdamConfig,
    /// Sorted by name, so the update order (and the summation order of the
    /// gradient norm) never depends on a hash map.
    params: Vec<(String, Tensor)>,
    exp_avg: Vec<Tensor>,
    exp_avg_sq: Vec<Tensor>,
    steps: u64,
}

impl Adam {
    pub fn new(vs: &nn::VarStore, config: AdamConfig) -> Self {
        let mut params: Vec<(String, Tensor)> = vs.variables().into_iter().filter(|(_, t)| t.requires_grad()).collect();
        params.sort_by(|a, b| a.0.cmp(&b.0));
        let zeros = |params: &[(String, Tensor)]| params.iter().map(|(_, p)| tch::no_grad(|| p.zeros_like())).collect();
        Self { config, exp_avg: zeros(&params), exp_avg_sq: zeros(&params), params, steps: 0 }
    }

    pub fn config(&self) -> AdamConfig {
        self.config
    }
    /// Optimiser steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }
    /// Parameter names in update order.
    pub fn param_names(&self) -> impl Iterator<Item = &str> {
        self.params.iter().map(|(n, _)| n.as_str())
    }

    /// Zeroes every parameter's gradient.
    pub fn zero_grad(&mut self) {
        for (_, p) in &mut self.params {
            p.zero_grad();
        }
    }

    /// Scales gradients so their global L2 norm is at most `max_norm`
    /// (PyTorch's `clip_grad_norm_`, coefficient `max / (norm + 1e-6)`);
    /// returns the norm before clipping. Non-finite norms are returned
    /// untouched so the caller can skip the step.
    pub fn clip_grad_norm(&self, max_norm: f64) -> f64 {
        let _guard = tch::no_grad_guard();
        let norms: Vec<Tensor> =
            self.params.iter().map(|(_, p)| p.grad()).filter(Tensor::defined).map(|g| g.norm()).collect();
        if norms.is_empty() {
            return 0.0;
        }
        let total = Tensor::stack(&norms, 0).norm().double_value(&[]);
        let coef = max_norm / (total + 1e-6);
        if total.is_finite() && coef < 1.0 {
            for (_, p) in &self.params {
                let mut g = p.grad();
                if g.defined() {
                    let _ = g.g_mul_scalar_(coef);
                }
            }
        }
        total
    }

    /// One Adam step with learning rate `lr`. Parameters without a gradient
    /// are left alone.
    pub fn step(&mut self, lr: f64) {
        let _guard = tch::no_grad_guard();
        self.steps += 1;
        let AdamConfig { beta1, beta2, eps } = self.config;
        let t = self.steps as i32;
        let bias_correction1 = 1.0 - beta1.powi(t);
        let bias_correction2_sqrt = (1.0 - beta2.powi(t)).sqrt();
        let step_size = lr / bias_correction1;
        for (((_, p), m), v) in self.params.iter_mut().zip(&mut self.exp_avg).zip(&mut self.exp_avg_sq) {
            let g = p.grad();
            if !g.defined() {
                continue;
            }
            // In-place where possible: one temporary per line, not three.
            let _ = m.lerp_(&g, 1.0 - beta1);
            let _ = v.lerp_(&g.square(), 1.0 - beta2);
            let mut denom = v.sqrt();
            let _ = denom.g_div_scalar_(bias_correction2_sqrt).g_add_scalar_(eps);
            let mut update = &*m / &denom;
            let _ = update.g_mul_scalar_(step_size);
            let _ = p.g_sub_(&update);
        }
    }

    /// Moments as `exp_avg.<param>`, `exp_avg_sq.<param>` and the step count
    /// as `step` (f64 `[1]`).
    pub fn state_dict(&self) -> Result<StateDict, ModelError> {
        let mut dict = StateDict::new();
        for (((name, _), m), v) in self.params.iter().zip(&self.exp_avg).zip(&self.exp_avg_sq) {
            dict.insert(format!("exp_avg.{name}"), HostTensor::from_tensor(name, m)?);
            dict.insert(format!("exp_avg_sq.{name}"), HostTensor::from_tensor(name, v)?);
        }
        dict.insert("step", HostTensor::f64(vec![1], vec![self.steps as f64]));
        Ok(dict)
    }

    /// Restores what [`state_dict`](Self::state_dict) wrote; names and
    /// shapes must match exactly, nothing changes otherwise.
    pub fn load_state_dict(&mut self, state: &StateDict) -> Result<(), ModelError> {
        state.check_matches(&self.state_dict()?)?;
        let steps = state.require("step")?.to_f64_vec()[0];
        if steps < 0.0 || steps.fract() != 0.0 {
            return Err(ModelError::TensorData { name: "step".into(), reason: format!("{steps} is not a step count") });
        }
        let _guard = tch::no_grad_guard();
        for (((name, _), m), v) in self.params.iter().zip(&mut self.exp_avg).zip(&mut self.exp_avg_sq) {
            let device = m.device();
            m.f_copy_(&state.require(&format!("exp_avg.{name}"))?.to_tensor(device))
                .map_err(ModelError::torch(format!("restoring exp_avg.{name}")))?;
            v.f_copy_(&state.require(&format!("exp_avg_sq.{name}"))?.to_tensor(device))
                .map_err(ModelError::torch(format!("restoring exp_avg_sq.{name}")))?;
        }
        self.steps = steps as u64;
        Ok(())
    }
}
