//! The [`Distiller`]: a planner, its Adam optimiser and a sequence replay;
//! one call per optimiser step, checkpoints, weight export.
//!
//! One step: draw `windows_per_batch` windows of `burn_in + window` steps
//! (the draw depends only on the seed, a draw counter and the replay, so a
//! resumed run samples what an uninterrupted one would), run the burn-in
//! steps without gradient to warm the GRU state from zero, run the window
//! with gradient from that (detached) state, take the masked BC loss,
//! clip the gradient norm and step Adam. A non-finite batch, loss or
//! gradient norm skips the step with an error and leaves the weights,
//! the optimiser state and the version as they were.
//!
//! Normaliser: `add_demo` folds the observations of every labelled step
//! into the planner's own [`ObsNormalizer`](lpnav_model::ObsNormalizer),
//! which the planner applies inside its forward pass and which travels
//! with the broadcast weights and checkpoints, so actors, the evaluator and
//! the deploy runtime normalise exactly as training did. Unlabelled steps
//! are left out: they are often padding (zeros) that would drag the
//! statistics away from what the planner sees at run time.
//!
//! ```
//! use lpnav_distill::{replay::synthetic_chunk, DistillConfig, Distiller};
//! use lpnav_model::PlannerVariant;
//!
//! let cfg = DistillConfig { windows_per_batch: 4, burn_in: 4, window: 8, ..DistillConfig::default() };
//! let mut distiller = Distiller::new(PlannerVariant::DeadReckoning, &cfg).unwrap();
//! let d = distiller.planner().obs_dim();
//! let added = distiller.add_demo("actor-0", &synthetic_chunk(PlannerVariant::DeadReckoning, d, 16, 2, 0)).unwrap();
//! assert_eq!(added, 32);
//! let stats = distiller.train_step().unwrap();
//! assert!(stats.loss.is_finite() && stats.vx_rmse.is_some());
//! assert_eq!(distiller.version(), 1);
//! assert_eq!(distiller.weights_update().unwrap().policy, "planner-dr");
//! ```
use crate::config::DistillConfig;
use crate::error::DistillError;
use crate::loss::{masked_bc_loss, LossStats};
use crate::replay::{policy_name, variant_name, SequenceReplay, WindowBatch};
use indicatif::ProgressBar;
use lpnav_model::optim::{Adam, AdamConfig};
use lpnav_model::{NamedState, PlannerConfig, PlannerGru, PlannerVariant, StateDict, TensorFile};
use lpnav_proto::messages::{DemoChunk, WeightsUpdate};
use rand::SeedableRng;
use std::path::Path;
use std::time::Instant;
use tch::{Device, Tensor};

/// Value of the format metadata in distiller checkpoints.
pub const CHECKPOINT_FORMAT: &str = "lpnav-distill-checkpoint-v1";
const META_VARIANT: &str = "distill.variant";
const META_STEP: &str = "distill.step";
const META_DRAWS: &str = "distill.draws";
const META_DISTILL_CONFIG: &str = "distill.config";
const PLANNER_PREFIX: &str = "planner.";
const OPTIMIZER_PREFIX: &str = "optimizer.";

/// What one optimiser step did.
#[derive(Debug, Clone, PartialEq)]
pub struct BcStats {
    /// Version after the step (steps taken so far).
    pub step: u64,
    /// Masked BC loss of the batch (before the step).
    pub loss: f64,
    /// Root mean squared dpsi error over labelled steps, rad.
    pub dpsi_rmse: f64,
    /// Root mean squared v_x error, m/s (dead reckoning only).
    pub vx_rmse: Option<f64>,
    /// Steps that carried loss.
    pub samples: usize,
    /// Gradient norm before clipping.
    pub grad_norm: f64,
    pub learning_rate: f64,
    /// Wall time of the step (sampling included), s.
    pub seconds: f64,
}

/// What [`Distiller::train`] did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BcSummary {
    /// Steps taken.
    pub steps: u64,
    /// Steps skipped for non-finite values.
    pub skipped: u64,
    /// Mean loss of the first (up to) 10 steps.
    pub first_loss: f64,
    /// Mean loss of the last (up to) 10 steps.
    pub last_loss: f64,
    pub last: Option<BcStats>,
    /// Labelled samples trained on.
    pub samples: u64,
    pub wall_s: f64,
}

impl BcSummary {
    pub fn samples_per_s(&self) -> f64 {
        self.samples as f64 / self.wall_s.max(1e-9)
    }
    pub fn steps_per_s(&self) -> f64 {
        self.steps as f64 / self.wall_s.max(1e-9)
    }
}

/// `cpu`, `cuda`, `cuda:N` -> `None` (cpu) / `Some(N)`; `Err` on anything else.
pub(crate) fn device_spec(name: &str) -> Result<Option<usize>, ()> {
    match name {
        "cpu" => Ok(None),
        "cuda" => Ok(Some(0)),
        n => n.strip_prefix("cuda:").and_then(|i| i.parse().ok()).map(Some).ok_or(()),
    }
}

fn resolve_device(name: &str) -> Result<Device, DistillError> {
    match device_spec(name) {
        Ok(None) => Ok(Device::Cpu),
        Ok(Some(i)) if tch::Cuda::is_available() && (i as i64) < tch::Cuda::device_count() => Ok(Device::Cuda(i)),
        _ => Err(DistillError::Device(name.into())),
    }
}

/// SplitMix64 finaliser: decorrelates the per-step sampler seeds.
fn mix(seed: u64, draw: u64) -> u64 {
    let mut z = seed ^ draw.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn all_finite(t: &Tensor) -> bool {
    tch::no_grad(|| bool::try_from(t.isfinite().all()).unwrap_or(false))
}

/// Masked recurrent behaviour cloning of one planner variant.
#[derive(Debug)]
pub struct Distiller {
    cfg: DistillConfig,
    planner: PlannerGru,
    adam: Adam,
    replay: SequenceReplay,
    device: Device,
    /// Optimiser steps taken: the broadcast version.
    step: u64,
    /// Batches drawn (taken or skipped): seeds the sampler.
    draws: u64,
}

impl Distiller {
    /// The paper's planner for `variant` ([`PlannerConfig::new`]).
    pub fn new(variant: PlannerVariant, cfg: &DistillConfig) -> Result<Self, DistillError> {
        Self::with_planner_config(PlannerConfig::new(variant), cfg)
    }

    /// Any planner config (e.g. with the observation-layout fingerprint
    /// the actors' env reports, so a mismatched runtime refuses the weights).
    pub fn with_planner_config(planner: PlannerConfig, cfg: &DistillConfig) -> Result<Self, DistillError> {
        cfg.validate()?;
        if cfg.torch_threads > 0 {
            lpnav_model::runtime::set_threads(cfg.torch_threads)?;
        }
        // Adam's second moments and ELU tails produce denormals that x86
        // handles in microcode; they carry nothing, flush them.
        lpnav_model::runtime::enable_flush_to_zero();
        let device = resolve_device(&cfg.device)?;
        tch::manual_seed(cfg.seed as i64);
        let variant = planner.variant;
        let planner = PlannerGru::new(planner, device)?;
        let adam = Adam::new(planner.var_store(), AdamConfig::default());
        let replay = SequenceReplay::new(variant, planner.obs_dim(), cfg.replay_capacity);
        Ok(Self { cfg: cfg.clone(), planner, adam, replay, device, step: 0, draws: 0 })
    }

    pub fn config(&self) -> &DistillConfig {
        &self.cfg
    }
    pub fn variant(&self) -> PlannerVariant {
        self.planner.config().variant
    }
    /// `planner-dr` or `planner-odom`.
    pub fn policy(&self) -> &'static str {
        policy_name(self.variant())
    }
    pub fn device(&self) -> Device {
        self.device
    }
    pub fn planner(&self) -> &PlannerGru {
        &self.planner
    }
    pub fn replay(&self) -> &SequenceReplay {
        &self.replay
    }
    /// Direct replay access: adds data without touching the normaliser
    /// (e.g. refilling the replay after a resume from a checkpoint whose
    /// statistics already include that data).
    pub fn replay_mut(&mut self) -> &mut SequenceReplay {
        &mut self.replay
    }
    /// Optimiser steps taken; stamped on the broadcast weights.
    pub fn version(&self) -> u64 {
        self.step
    }

    /// Stores a chunk from `sender` (continuing its streams) and folds the
    /// observations of its labelled steps into the normaliser. A refused
    /// chunk changes nothing. Returns the steps stored.
    pub fn add_demo(&mut self, sender: &str, chunk: &DemoChunk) -> Result<usize, DistillError> {
        let added = self
            .replay
            .push(sender, chunk)
            .map_err(|source| DistillError::Chunk { sender: sender.to_string(), source })?;
        let d = self.planner.obs_dim();
        let rows: Vec<f32> = chunk
            .obs
            .data
            .chunks_exact(d)
            .zip(&chunk.masks.data)
            .filter(|(_, &m)| m > 0.5)
            .flat_map(|(row, _)| row.iter().copied())
            .collect();
        if !rows.is_empty() {
            let obs = Tensor::from_slice(&rows).reshape([(rows.len() / d) as i64, d as i64]);
            self.planner.update_normalizer(&obs)?;
        }
        Ok(added)
    }

    /// The batch the next [`train_step`](Self::train_step) would draw.
    pub fn sample_batch(&self) -> WindowBatch {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(mix(self.cfg.seed, self.draws));
        self.replay
            .sample(self.cfg.windows_per_batch, self.cfg.burn_in, self.cfg.window, &mut rng)
            .to_tensors(self.device)
    }

    /// Planner outputs over a batch: the burn-in steps run without
    /// gradient from a zero state, the rest with gradient from the
    /// detached warmed state; `dpsi [T, B]` and `v_x [T, B]` (DR).
    pub fn forward_window(&self, batch: &WindowBatch) -> Result<(Tensor, Option<Tensor>), DistillError> {
        let size = batch.obs.size();
        let d = self.planner.obs_dim() as i64;
        if size.len() != 3 || size[2] != d || batch.episode_starts.size() != size[..2] {
            return Err(DistillError::Batch(format!(
                "obs {:?} / episode_starts {:?}: expected [T, B, {d}] / [T, B]",
                size,
                batch.episode_starts.size()
            )));
        }
        let (t, b) = (size[0], size[1]);
        let burn = (batch.burn_in as i64).min(t);
        let h0 = self.planner.initial_state(b as usize);
        if burn == 0 {
            let out = self.planner.forward_sequence(&batch.obs, &batch.episode_starts, &h0);
            return Ok((out.dpsi, out.vx));
        }
        let warm = tch::no_grad(|| {
            self.planner.forward_sequence(&batch.obs.narrow(0, 0, burn), &batch.episode_starts.narrow(0, 0, burn), &h0)
        });
        if burn == t {
            return Ok((warm.dpsi, warm.vx));
        }
        let rest = self.planner.forward_sequence(
            &batch.obs.narrow(0, burn, t - burn),
            &batch.episode_starts.narrow(0, burn, t - burn),
            &warm.last_hidden.detach(),
        );
        let dpsi = Tensor::cat(&[warm.dpsi.detach(), rest.dpsi], 0);
        let vx = match (warm.vx, rest.vx) {
            (Some(a), Some(b)) => Some(Tensor::cat(&[a.detach(), b], 0)),
            _ => None,
        };
        Ok((dpsi, vx))
    }

    /// Masked loss of a batch without training on it.
    pub fn evaluate(&self, batch: &WindowBatch) -> Result<LossStats, DistillError> {
        tch::no_grad(|| {
            let (dpsi, vx) = self.forward_window(batch)?;
            masked_bc_loss(&dpsi, vx.as_ref(), &batch.labels, &batch.loss_mask, self.cfg.vx_loss_weight).map(|(_, s)| s)
        })
    }

    /// One Adam step on one sampled batch.
    pub fn train_step(&mut self) -> Result<BcStats, DistillError> {
        if self.replay.is_empty() {
            return Err(DistillError::EmptyReplay);
        }
        let started = Instant::now();
        let batch = self.sample_batch();
        self.draws += 1;
        let mut stats = self.train_on_batch(&batch)?;
        stats.seconds = started.elapsed().as_secs_f64();
        Ok(stats)
    }

    /// One Adam step on `batch`. Non-finite inputs (where they can reach
    /// the loss), loss or gradient norm: an error, and nothing changes.
    pub fn train_on_batch(&mut self, batch: &WindowBatch) -> Result<BcStats, DistillError> {
        let started = Instant::now();
        let step = self.step;
        // Every observation passes through the GRU (padding included), so
        // all must be finite; labels only where they carry loss.
        if !all_finite(&batch.obs) {
            return Err(DistillError::NonFinite { step, what: "batch observations", detail: "NaN or inf in obs".into() });
        }
        let relevant = tch::no_grad(|| batch.labels.isfinite().logical_or(&batch.loss_mask.le(0.5).unsqueeze(-1)).all());
        if !bool::try_from(relevant).unwrap_or(false) {
            return Err(DistillError::NonFinite { step, what: "batch labels", detail: "NaN or inf at a labelled step".into() });
        }
        let (dpsi, vx) = self.forward_window(batch)?;
        let (loss, ls) = masked_bc_loss(&dpsi, vx.as_ref(), &batch.labels, &batch.loss_mask, self.cfg.vx_loss_weight)?;
        if !ls.loss.is_finite() {
            return Err(DistillError::NonFinite { step, what: "loss", detail: format!("{}", ls.loss) });
        }
        self.adam.zero_grad();
        loss.backward();
        let grad_norm = self.adam.clip_step_and_zero(self.cfg.max_grad_norm, self.cfg.learning_rate);
        if !grad_norm.is_finite() {
            return Err(DistillError::NonFinite { step, what: "gradient norm", detail: format!("{grad_norm}") });
        }
        self.step += 1;
        Ok(BcStats {
            step: self.step,
            loss: ls.loss,
            dpsi_rmse: ls.dpsi_rmse(),
            vx_rmse: ls.vx_rmse(),
            samples: ls.samples,
            grad_norm,
            learning_rate: self.cfg.learning_rate,
            seconds: started.elapsed().as_secs_f64(),
        })
    }

    /// `steps` optimiser steps (offline use). Non-finite steps are skipped
    /// and counted; ten in a row end training with the last error.
    pub fn train(&mut self, steps: u64, progress: Option<&ProgressBar>) -> Result<BcSummary, DistillError> {
        let started = Instant::now();
        let mut summary = BcSummary::default();
        let mut losses = Vec::with_capacity(steps as usize);
        let mut in_a_row = 0;
        for _ in 0..steps {
            match self.train_step() {
                Ok(s) => {
                    in_a_row = 0;
                    summary.steps += 1;
                    summary.samples += s.samples as u64;
                    losses.push(s.loss);
                    if let Some(bar) = progress {
                        bar.inc(1);
                        bar.set_message(format!(
                            "loss {:.4}  dpsi rmse {:.3} rad{}",
                            s.loss,
                            s.dpsi_rmse,
                            s.vx_rmse.map(|v| format!("  vx rmse {v:.3} m/s")).unwrap_or_default()
                        ));
                    }
                    summary.last = Some(s);
                }
                Err(e @ DistillError::NonFinite { .. }) => {
                    summary.skipped += 1;
                    in_a_row += 1;
                    eprintln!("distill: {e}");
                    if in_a_row >= 10 {
                        return Err(e);
                    }
                }
                Err(e) => return Err(e),
            }
        }
        let mean = |v: &[f64]| if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 };
        summary.first_loss = mean(&losses[..losses.len().min(10)]);
        summary.last_loss = mean(&losses[losses.len().saturating_sub(10)..]);
        summary.wall_s = started.elapsed().as_secs_f64();
        Ok(summary)
    }

    /// The planner weights (with normaliser) as a wire message, stamped
    /// with the variant's policy name and the current version.
    pub fn weights_update(&self) -> Result<WeightsUpdate, DistillError> {
        Ok(self.planner.to_weights_update(self.policy(), self.step)?)
    }

    /// Inference weights as a safetensors file (what actors, `lpnav eval`
    /// and the deploy runtime load), written atomically.
    pub fn save_weights(&self, path: &Path) -> Result<(), DistillError> {
        Ok(self.planner.save_safetensors(path, self.policy(), self.step)?)
    }

    /// Planner weights, normaliser statistics (f64), Adam moments, step and
    /// draw counters in one safetensors file, written atomically (the
    /// replay is not saved: it refills from the actors).
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), DistillError> {
        let mut tensors = StateDict::new();
        tensors.extend_prefixed(PLANNER_PREFIX, self.planner.state_dict()?);
        tensors.extend_prefixed(OPTIMIZER_PREFIX, self.adam.state_dict()?);
        let mut file = TensorFile { tensors, metadata: Default::default() };
        let meta = [
            (lpnav_model::weights::META_FORMAT, CHECKPOINT_FORMAT.to_string()),
            (lpnav_model::weights::META_OBS_LAYOUT, self.planner.obs_layout().to_string()),
            (lpnav_model::weights::META_CONFIG, self.planner.config_json()),
            (lpnav_model::weights::META_POLICY, self.policy().to_string()),
            (lpnav_model::weights::META_VERSION, self.step.to_string()),
            (META_VARIANT, variant_name(self.variant()).to_string()),
            (META_STEP, self.step.to_string()),
            (META_DRAWS, self.draws.to_string()),
            (META_DISTILL_CONFIG, self.cfg.to_toml().unwrap_or_default()),
        ];
        for (key, value) in meta {
            file.metadata.insert(key.into(), value);
        }
        Ok(file.write_atomic(path)?)
    }

    /// Restores a checkpoint of the same variant and layout: all or
    /// nothing (every part is checked before anything changes). The
    /// distill config stays the one this distiller was built with.
    pub fn load_checkpoint(&mut self, path: &Path) -> Result<(), DistillError> {
        let file = TensorFile::read(path)?;
        let bad = |reason: String| DistillError::Checkpoint { path: path.into(), reason };
        let format = file.require_meta(path, lpnav_model::weights::META_FORMAT)?;
        if format != CHECKPOINT_FORMAT {
            return Err(bad(format!("format `{format}`, expected `{CHECKPOINT_FORMAT}` (a weights file or a PPO checkpoint?)")));
        }
        let variant = file.require_meta(path, META_VARIANT)?;
        if variant != variant_name(self.variant()) {
            return Err(bad(format!(
                "mismatched variant: checkpoint of the {variant} planner, this distiller trains the {} planner",
                variant_name(self.variant())
            )));
        }
        let layout = file.require_meta(path, lpnav_model::weights::META_OBS_LAYOUT)?;
        if layout != self.planner.obs_layout() {
            return Err(lpnav_model::ModelError::LayoutMismatch {
                expected: self.planner.obs_layout().into(),
                found: layout.into(),
            }
            .into());
        }
        let counter = |key: &str| -> Result<u64, DistillError> {
            let text = file.require_meta(path, key)?;
            text.parse().map_err(|_| bad(format!("`{key}` = `{text}` is not a step count")))
        };
        let (step, draws) = (counter(META_STEP)?, counter(META_DRAWS)?);
        let planner_state = file.tensors.strip_prefix(PLANNER_PREFIX);
        let optimizer_state = file.tensors.strip_prefix(OPTIMIZER_PREFIX);
        let in_file = |e: lpnav_model::ModelError| lpnav_model::ModelError::InFile { path: path.into(), source: Box::new(e) };
        optimizer_state.check_matches(&self.adam.state_dict()?).map_err(in_file)?;
        self.planner.load_state_dict(&planner_state).map_err(in_file)?;
        self.adam.load_state_dict(&optimizer_state).map_err(in_file)?;
        self.step = step;
        self.draws = draws;
        Ok(())
    }
}

/// The planner's dpsi (and v_x) on `obs [T, N, D]` from a zero state,
/// without gradient (tests, evaluation of a trained planner).
pub fn rollout(planner: &PlannerGru, obs: &Tensor, episode_starts: &Tensor) -> (Tensor, Option<Tensor>) {
    tch::no_grad(|| {
        let n = obs.size()[1] as usize;
        let out = planner.forward_sequence(obs, episode_starts, &planner.initial_state(n));
        (out.dpsi, out.vx)
    })
}
