//! Empirical observation normaliser: running mean and variance per
//! dimension, merged exactly across batches and actors, applied as
//! `clip((x - mean) / (sqrt(var) + eps))`.
//!
//! ```
//! use lpnav_model::normalizer::{NormalizerConfig, ObsNormalizer};
//! use tch::{Device, Tensor};
//!
//! let config = NormalizerConfig::default();
//! let mut a = ObsNormalizer::new(2, config, Device::Cpu);
//! a.update_from_rows(&[1.0, 10.0, 3.0, 30.0]).unwrap();
//! let mut b = ObsNormalizer::new(2, config, Device::Cpu);
//! b.update_from_rows(&[5.0, 50.0]).unwrap();
//! a.merge(&b).unwrap(); // same statistics as one update with all three rows
//! assert_eq!(a.count(), 3.0);
//! assert!((a.mean()[0] - 3.0).abs() < 1e-12 && (a.var()[1] - 800.0 / 3.0).abs() < 1e-9);
//! let x = Tensor::from_slice(&[3.0f32, 30.0]).reshape([1, 2]);
//! assert_eq!(a.normalize(&x).abs().sum(tch::Kind::Float).double_value(&[]), 0.0);
//! ```
use crate::error::ModelError;
use crate::state::{HostTensor, StateDict};
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

/// How normalised values are formed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NormalizerConfig {
    /// Added to the standard deviation: a dimension that never varied (a
    /// constant flag, a joint that did not move yet) maps to 0 instead of
    /// exploding. rsl_rl's empirical normalisation uses the same 1e-2.
    pub epsilon: f64,
    /// Normalised values are clipped to [-clip, clip] so a rare outlier
    /// (a fall, a first contact) cannot saturate the first layer.
    pub clip: f64,
}

impl Default for NormalizerConfig {
    fn default() -> Self {
        Self { epsilon: 1e-2, clip: 10.0 }
    }
}

/// Running per-dimension statistics (population variance), kept in f64 on
/// the host, plus the f32 tensors that apply them.
#[derive(Debug)]
pub struct ObsNormalizer {
    config: NormalizerConfig,
    mean: Vec<f64>,
    var: Vec<f64>,
    count: f64,
    device: Device,
    mean_tensor: Tensor,
    denominator_tensor: Tensor,
}

impl Clone for ObsNormalizer {
    fn clone(&self) -> Self {
        let mut copy = ObsNormalizer::new(self.dim(), self.config, self.device);
        copy.mean.clone_from(&self.mean);
        copy.var.clone_from(&self.var);
        copy.count = self.count;
        copy.refresh();
        copy
    }
}

impl ObsNormalizer {
    /// Identity statistics (mean 0, variance 1, count 0) for `dim` values.
    pub fn new(dim: usize, config: NormalizerConfig, device: Device) -> Self {
        let mut n = Self {
            config,
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 0.0,
            device,
            mean_tensor: Tensor::zeros([dim as i64], (Kind::Float, device)),
            denominator_tensor: Tensor::ones([dim as i64], (Kind::Float, device)),
        };
        n.refresh();
        n
    }
    pub fn dim(&self) -> usize {
        self.mean.len()
    }
    pub fn config(&self) -> NormalizerConfig {
        self.config
    }
    /// Samples seen so far.
    pub fn count(&self) -> f64 {
        self.count
    }
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }
    /// Population variance per dimension.
    pub fn var(&self) -> &[f64] {
        &self.var
    }

    /// Adds a batch of rows `[B, dim]` (row-major slice).
    pub fn update_from_rows(&mut self, rows: &[f32]) -> Result<(), ModelError> {
        let dim = self.dim();
        if dim == 0 || !rows.chunks_exact(dim).remainder().is_empty() {
            return Err(ModelError::InputShape {
                what: "normaliser rows",
                expected: format!("a multiple of {dim} values"),
                found: format!("{} values", rows.len()),
            });
        }
        let batch = Tensor::from_slice(rows).reshape([(rows.len() / dim) as i64, dim as i64]);
        self.update(&batch)
    }

    /// Adds a batch `[B, dim]` (any float kind, any device).
    pub fn update(&mut self, batch: &Tensor) -> Result<(), ModelError> {
        let size = batch.size();
        if size.len() != 2 || size[1] != self.dim() as i64 {
            return Err(ModelError::InputShape {
                what: "normaliser batch",
                expected: format!("[B, {}]", self.dim()),
                found: format!("{size:?}"),
            });
        }
        // Blocks of rows, each merged exactly: a learner batch of 200k rows
        // would otherwise need a 600 MB f64 copy.
        const BLOCK_ROWS: i64 = 8192;
        let _guard = tch::no_grad_guard();
        let mut start = 0;
        while start < size[0] {
            let rows = BLOCK_ROWS.min(size[0] - start);
            let block = batch.narrow(0, start, rows).to_device(Device::Cpu).to_kind(Kind::Double);
            let block_mean = block.mean_dim(0, false, Kind::Double);
            let block_var = (&block - &block_mean).square().mean_dim(0, false, Kind::Double);
            self.absorb(&BatchStats {
                count: rows as f64,
                mean: tensor_to_f64(&block_mean)?,
                var: tensor_to_f64(&block_var)?,
            });
            start += rows;
        }
        Ok(())
    }

    /// Combines `other`'s statistics into `self` with Chan et al.'s exact
    /// parallel formula: the result equals the statistics of both data sets
    /// concatenated (up to rounding), whatever their sizes.
    pub fn merge(&mut self, other: &ObsNormalizer) -> Result<(), ModelError> {
        if other.dim() != self.dim() {
            return Err(ModelError::InputShape {
                what: "normaliser merge",
                expected: format!("{} dimensions", self.dim()),
                found: format!("{} dimensions", other.dim()),
            });
        }
        self.absorb(&BatchStats { count: other.count, mean: other.mean.clone(), var: other.var.clone() });
        Ok(())
    }

    fn absorb(&mut self, other: &BatchStats) {
        if other.count <= 0.0 {
            return;
        }
        if self.count <= 0.0 {
            self.mean.clone_from(&other.mean);
            self.var.clone_from(&other.var);
            self.count = other.count;
        } else {
            let (na, nb) = (self.count, other.count);
            let n = na + nb;
            for i in 0..self.dim() {
                let delta = other.mean[i] - self.mean[i];
                let m2 = self.var[i] * na + other.var[i] * nb + delta * delta * na * nb / n;
                self.mean[i] += delta * nb / n;
                self.var[i] = m2 / n;
            }
            self.count = n;
        }
        self.refresh();
    }

    /// Normalises `x` `[.., dim]`; no gradient flows into the statistics.
    pub fn normalize(&self, x: &Tensor) -> Tensor {
        ((x - &self.mean_tensor) / &self.denominator_tensor).clamp(-self.config.clip, self.config.clip)
    }

    /// The f32 tensors are formed from f32-rounded statistics, so that a
    /// copy that travelled as f32 (a `WeightsUpdate`) normalises bit for bit
    /// like the f64 original.
    fn refresh(&mut self) {
        let mean: Vec<f32> = self.mean.iter().map(|&m| m as f32).collect();
        let var: Vec<f32> = self.var.iter().map(|&v| v as f32).collect();
        self.mean_tensor = Tensor::from_slice(&mean).to_device(self.device);
        self.denominator_tensor = Tensor::from_slice(&var).to_device(self.device).sqrt() + self.config.epsilon;
    }

    /// Writes `<prefix>.mean`, `<prefix>.var` `[dim]` and `<prefix>.count` `[1]` (f64).
    pub fn write_state(&self, prefix: &str, dict: &mut StateDict) {
        dict.insert(format!("{prefix}.mean"), HostTensor::f64(vec![self.dim()], self.mean.clone()));
        dict.insert(format!("{prefix}.var"), HostTensor::f64(vec![self.dim()], self.var.clone()));
        dict.insert(format!("{prefix}.count"), HostTensor::f64(vec![1], vec![self.count]));
    }

    /// Reads what [`write_state`](Self::write_state) wrote (shapes already checked).
    pub fn read_state(&mut self, prefix: &str, dict: &StateDict) -> Result<(), ModelError> {
        let mean = dict.require(&format!("{prefix}.mean"))?.to_f64_vec();
        let var = dict.require(&format!("{prefix}.var"))?.to_f64_vec();
        let count_name = format!("{prefix}.count");
        let count = dict.require(&count_name)?.to_f64_vec();
        let (Some(&count), true, true) = (count.first(), mean.len() == self.dim(), var.len() == self.dim()) else {
            return Err(ModelError::TensorData { name: prefix.into(), reason: "statistics of the wrong size".into() });
        };
        if count < 0.0 || var.iter().any(|&v| v < 0.0) {
            return Err(ModelError::TensorData { name: prefix.into(), reason: "negative count or variance".into() });
        }
        self.mean = mean;
        self.var = var;
        self.count = count;
        self.refresh();
        Ok(())
    }
}

struct BatchStats {
    count: f64,
    mean: Vec<f64>,
    var: Vec<f64>,
}

fn tensor_to_f64(t: &Tensor) -> Result<Vec<f64>, ModelError> {
    let t = t.to_kind(Kind::Double).contiguous();
    let n = t.numel();
    let mut out = vec![0f64; n];
    t.f_copy_data(&mut out, n).map_err(ModelError::torch("reading normaliser statistics"))?;
    Ok(out)
}
