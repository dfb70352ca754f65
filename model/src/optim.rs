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
//!     (&w * &w).sum(Kind::Float).backward();
//!     let grad_norm = adam.clip_step_and_zero(1.0, 0.05);
//!     assert!(grad_norm.is_finite());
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
        let grads = self.grads();
        let total = grad_norm(&grads);
        let coef = clip_coefficient(total, max_norm);
        if coef < 1.0 {
            for mut g in grads.into_iter().flatten() {
                let _ = g.g_mul_scalar_(coef);
            }
        }
        total
    }

    /// One Adam step with learning rate `lr`. Parameters without a gradient
    /// are left alone.
    pub fn step(&mut self, lr: f64) {
        let _guard = tch::no_grad_guard();
        let grads = self.grads();
        self.step_with(&grads, lr, 1.0, false);
    }

    /// The whole optimiser step of a training loop in one call: clips the
    /// gradients to global norm `max_norm`, takes one Adam step with `lr`
    /// and leaves every gradient at zero for the next backward pass. When
    /// the norm is not finite the step is skipped (the gradients are still
    /// zeroed, so the bad batch leaves no trace). Returns the norm before
    /// clipping.
    ///
    /// The result equals `clip_grad_norm` + `step` + `zero_grad` up to f32
    /// rounding, but on CPU it reads each parameter's four arrays once
    /// instead of a dozen times: the clip coefficient is folded into the
    /// update and the zeroing into the same pass. Why it matters: for the
    /// PPO networks (~0.6 M parameters, 2.5 MB per array, bigger than L2)
    /// those separate element-wise passes cost as much as a tenth of a
    /// mini-batch step on one core (BENCHMARKS.md, PPO update).
    pub fn clip_step_and_zero(&mut self, max_norm: f64, lr: f64) -> f64 {
        let _guard = tch::no_grad_guard();
        let grads = self.grads();
        let total = grad_norm(&grads);
        if total.is_finite() {
            self.step_with(&grads, lr, clip_coefficient(total, max_norm), true);
        } else {
            for mut g in grads.into_iter().flatten() {
                let _ = g.zero_();
            }
        }
        total
    }

    /// Each parameter's gradient, `None` where it has none.
    fn grads(&self) -> Vec<Option<Tensor>> {
        self.params.iter().map(|(_, p)| Some(p.grad()).filter(Tensor::defined)).collect()
    }

    /// Adam on `grad_scale * grad`, zeroing the gradients afterwards when
    /// `zero_grads`.
    fn step_with(&mut self, grads: &[Option<Tensor>], lr: f64, grad_scale: f64, zero_grads: bool) {
        self.steps += 1;
        let AdamConfig { beta1, beta2, eps } = self.config;
        let t = self.steps as i32;
        let constants = AdamStepConstants {
            grad_scale,
            beta1,
            beta2,
            bias_correction2_sqrt: (1.0 - beta2.powi(t)).sqrt(),
            step_size: lr / (1.0 - beta1.powi(t)),
            eps,
        };
        let mut fused: Vec<FusedSlices<'_>> = Vec::new();
        for ((((_, p), m), v), g) in self.params.iter().zip(&self.exp_avg).zip(&self.exp_avg_sq).zip(grads) {
            let Some(g) = g else { continue };
            // SAFETY: the four tensors are distinct live allocations (the
            // parameter, its gradient and two moment buffers this optimiser
            // created), each checked to be a contiguous f32 CPU tensor; the
            // handles outlive the slices (they are borrowed from `self` and
            // `grads` for this call) and no other code touches them while
            // the step runs (autograd is off, the graph that wrote the
            // gradient has been consumed by backward).
            match unsafe { FusedSlices::new(p, g, m, v) } {
                Some(slices) => fused.push(slices),
                None => constants.apply_with_tensor_ops(p, g, m, v, zero_grads),
            }
        }
        fused_adam(fused, &constants, zero_grads);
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

/// Global L2 norm of the defined gradients, as `clip_grad_norm_` computes
/// it: per-tensor norms, then the norm of those.
fn grad_norm(grads: &[Option<Tensor>]) -> f64 {
    let norms: Vec<Tensor> = grads.iter().flatten().map(|g| g.norm()).collect();
    if norms.is_empty() {
        return 0.0;
    }
    Tensor::stack(&norms, 0).norm().double_value(&[])
}

/// The factor that brings a gradient of norm `total` to at most `max_norm`
/// (1 when it already is, or when the norm is not finite).
fn clip_coefficient(total: f64, max_norm: f64) -> f64 {
    let coef = max_norm / (total + 1e-6);
    if total.is_finite() && coef < 1.0 {
        coef
    } else {
        1.0
    }
}

/// The scalars of one Adam step.
struct AdamStepConstants {
    grad_scale: f64,
    beta1: f64,
    beta2: f64,
    bias_correction2_sqrt: f64,
    step_size: f64,
    eps: f64,
}

impl AdamStepConstants {
    /// The step with libtorch ops, for tensors the fused loop cannot take
    /// (CUDA, non-contiguous, not f32). The same ops as PyTorch's
    /// single-tensor Adam.
    fn apply_with_tensor_ops(&self, p: &Tensor, g: &Tensor, m: &Tensor, v: &Tensor, zero_grads: bool) {
        let (mut p, mut g, mut m, mut v) = (p.shallow_clone(), g.shallow_clone(), m.shallow_clone(), v.shallow_clone());
        if self.grad_scale != 1.0 {
            let _ = g.g_mul_scalar_(self.grad_scale);
        }
        let _ = m.lerp_(&g, 1.0 - self.beta1);
        let _ = v.g_mul_scalar_(self.beta2).addcmul_(&(&g * (1.0 - self.beta2)), &g);
        let mut denom = v.sqrt();
        let _ = denom.g_div_scalar_(self.bias_correction2_sqrt).g_add_scalar_(self.eps);
        let _ = p.addcdiv_(&(&m * -self.step_size), &denom);
        if zero_grads {
            let _ = g.zero_();
        }
    }
}

/// One parameter's four arrays as host slices.
struct FusedSlices<'a> {
    param: &'a mut [f32],
    grad: &'a mut [f32],
    exp_avg: &'a mut [f32],
    exp_avg_sq: &'a mut [f32],
}

impl<'a> FusedSlices<'a> {
    /// `None` unless all four are contiguous f32 CPU tensors of one length.
    ///
    /// # Safety
    /// The four tensors must be distinct allocations that nothing else reads
    /// or writes while the slices live.
    unsafe fn new(p: &'a Tensor, g: &'a Tensor, m: &'a Tensor, v: &'a Tensor) -> Option<Self> {
        let n = p.numel();
        let host_f32 = |t: &Tensor| {
            t.device() == tch::Device::Cpu && t.kind() == tch::Kind::Float && t.is_contiguous() && t.numel() == n
        };
        if ![p, g, m, v].into_iter().all(host_f32) {
            return None;
        }
        // SAFETY: the caller's contract plus the checks above.
        let slice = |t: &Tensor| unsafe { std::slice::from_raw_parts_mut(t.data_ptr() as *mut f32, n) };
        Some(Self { param: slice(p), grad: slice(g), exp_avg: slice(m), exp_avg_sq: slice(v) })
    }

    fn len(&self) -> usize {
        self.param.len()
    }

    /// Splits off the first `at` elements of every array.
    fn split_at(self, at: usize) -> (Self, Self) {
        let (p0, p1) = self.param.split_at_mut(at);
        let (g0, g1) = self.grad.split_at_mut(at);
        let (m0, m1) = self.exp_avg.split_at_mut(at);
        let (v0, v1) = self.exp_avg_sq.split_at_mut(at);
        (
            Self { param: p0, grad: g0, exp_avg: m0, exp_avg_sq: v0 },
            Self { param: p1, grad: g1, exp_avg: m1, exp_avg_sq: v1 },
        )
    }
}

/// Below this many elements per thread, starting a thread costs more than
/// it saves.
const MIN_ELEMENTS_PER_THREAD: usize = 1 << 16;

/// Runs the fused update over all slices, on as many threads as libtorch's
/// intra-op pool has (the learner's configured `torch_threads`), each
/// taking an equal share of the elements, the calling thread one of them.
/// Elements are independent, so the result does not depend on the split.
fn fused_adam(slices: Vec<FusedSlices<'_>>, constants: &AdamStepConstants, zero_grads: bool) {
    let total: usize = slices.iter().map(FusedSlices::len).sum();
    let threads = (tch::get_num_threads().max(1) as usize).min(total / MIN_ELEMENTS_PER_THREAD).max(1);
    let run = |part: Vec<FusedSlices<'_>>| part.into_iter().for_each(|s| adam_kernel(s, constants, zero_grads));
    if threads == 1 {
        run(slices);
        return;
    }
    // Consecutive shares of `share` elements, splitting a parameter where a
    // share ends.
    let share = total.div_ceil(threads);
    let mut work: Vec<Vec<FusedSlices<'_>>> = vec![Vec::new()];
    let mut room = share;
    for mut s in slices {
        while s.len() > 0 {
            if room == 0 {
                work.push(Vec::new());
                room = share;
            }
            let take = s.len().min(room);
            let (head, tail) = s.split_at(take);
            room -= head.len();
            work.last_mut().expect("one share at least").push(head);
            s = tail;
        }
    }
    let mine = work.pop().unwrap_or_default();
    std::thread::scope(|scope| {
        for part in work {
            scope.spawn(move || run(part));
        }
        run(mine);
    });
}

/// Picks the widest vector unit this CPU has; the loop body is the same.
fn adam_kernel(s: FusedSlices<'_>, c: &AdamStepConstants, zero_grads: bool) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has the features the function is compiled for.
        unsafe { adam_kernel_avx2(s, c, zero_grads) };
        return;
    }
    adam_kernel_portable(s, c, zero_grads);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn adam_kernel_avx2(s: FusedSlices<'_>, c: &AdamStepConstants, zero_grads: bool) {
    adam_kernel_portable(s, c, zero_grads);
}

/// PyTorch's Adam formulas element by element in f32 (its CPU op math):
/// `lerp` as `a + w (b - a)` (its form for weights below one half),
/// `v = beta2 v + (1 - beta2) g^2`, `p -= step_size m / (sqrt(v) / bc2 + eps)`.
#[inline(always)]
fn adam_kernel_portable(s: FusedSlices<'_>, c: &AdamStepConstants, zero_grads: bool) {
    let scale = c.grad_scale as f32;
    let w1 = (1.0 - c.beta1) as f32;
    let beta2 = c.beta2 as f32;
    let w2 = (1.0 - c.beta2) as f32;
    let bc2 = c.bias_correction2_sqrt as f32;
    let eps = c.eps as f32;
    let step_size = c.step_size as f32;
    let FusedSlices { param, grad, exp_avg, exp_avg_sq } = s;
    for (((p, g), m), v) in param.iter_mut().zip(grad.iter_mut()).zip(exp_avg.iter_mut()).zip(exp_avg_sq.iter_mut()) {
        let gs = *g * scale;
        *m += w1 * (gs - *m);
        *v = beta2 * *v + w2 * gs * gs;
        *p -= step_size * *m / (v.sqrt() / bc2 + eps);
        if zero_grads {
            *g = 0.0;
        }
    }
}
