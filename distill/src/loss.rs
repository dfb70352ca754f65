//! Masked behaviour-cloning loss: squared error on dpsi (and v_x for dead
//! reckoning) over the steps whose mask is 1, `sum / max(count, 1)`.
//!
//! Masked-out steps are removed with `where` *before* any arithmetic on
//! the error, so whatever they hold (padding zeros, stale labels, even
//! NaN) reaches neither the loss nor any gradient; multiplying by the mask
//! instead would turn a NaN label into a NaN loss (NaN * 0 = NaN).
//!
//! ```
//! use lpnav_distill::masked_bc_loss;
//! use tch::Tensor;
//!
//! let dpsi = Tensor::from_slice(&[0.1f32, 0.5, 9.0]).reshape([3, 1]);
//! let labels = Tensor::from_slice(&[0.0f32, 0.5, f32::NAN]).reshape([3, 1, 1]);
//! let mask = Tensor::from_slice(&[1.0f32, 1.0, 0.0]).reshape([3, 1]);
//! let (loss, stats) = masked_bc_loss(&dpsi, None, &labels, &mask, 1.0).unwrap();
//! assert!((loss.double_value(&[]) - 0.005).abs() < 1e-6); // (0.1^2 + 0) / 2
//! assert_eq!(stats.samples, 2);
//! ```
use crate::error::DistillError;
use tch::{Kind, Tensor};

/// Scalars of one loss evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossStats {
    /// dpsi MSE + vx_weight * v_x MSE.
    pub loss: f64,
    /// Mean squared dpsi error over masked steps, rad^2.
    pub dpsi_mse: f64,
    /// Mean squared v_x error, (m/s)^2 (dead reckoning only).
    pub vx_mse: Option<f64>,
    /// Steps with mask 1.
    pub samples: usize,
}

impl LossStats {
    pub fn dpsi_rmse(&self) -> f64 {
        self.dpsi_mse.sqrt()
    }
    pub fn vx_rmse(&self) -> Option<f64> {
        self.vx_mse.map(f64::sqrt)
    }
}

fn shape_error(what: &str, expected: String, found: &Tensor) -> DistillError {
    DistillError::Batch(format!("{what}: expected shape {expected}, found {:?}", found.size()))
}

/// `dpsi_pred [T, B]`, `vx_pred [T, B]` (dead reckoning), `labels [T, B, L]`
/// (column 0 = dpsi*, column 1 = v_x), `mask [T, B]` (1 = step counts).
/// Returns the scalar loss (differentiable) and its statistics.
pub fn masked_bc_loss(
    dpsi_pred: &Tensor,
    vx_pred: Option<&Tensor>,
    labels: &Tensor,
    mask: &Tensor,
    vx_weight: f64,
) -> Result<(Tensor, LossStats), DistillError> {
    let size = dpsi_pred.size();
    if size.len() != 2 {
        return Err(shape_error("dpsi prediction", "[T, B]".into(), dpsi_pred));
    }
    let (t, b) = (size[0], size[1]);
    if mask.size() != [t, b] {
        return Err(shape_error("mask", format!("[{t}, {b}]"), mask));
    }
    let need = if vx_pred.is_some() { 2 } else { 1 };
    let label_size = labels.size();
    if label_size.len() != 3 || label_size[0] != t || label_size[1] != b || label_size[2] < need {
        return Err(shape_error("labels", format!("[{t}, {b}, >= {need}]"), labels));
    }
    if let Some(vx) = vx_pred {
        if vx.size() != [t, b] {
            return Err(shape_error("v_x prediction", format!("[{t}, {b}]"), vx));
        }
    }
    let keep = mask.gt(0.5);
    let count = keep.sum(Kind::Float);
    let denominator = count.clamp_min(1.0);
    let masked_mse = |pred: &Tensor, column: i64| {
        let target = labels.select(2, column).to_kind(pred.kind());
        let error = (pred - target).where_self(&keep, &pred.zeros_like().detach());
        error.square().sum(Kind::Float) / &denominator
    };
    let dpsi_mse = masked_mse(dpsi_pred, 0);
    let vx_mse = vx_pred.map(|vx| masked_mse(vx, 1));
    let loss = match &vx_mse {
        Some(v) => &dpsi_mse + v * vx_weight,
        None => dpsi_mse.shallow_clone(),
    };
    let stats = tch::no_grad(|| LossStats {
        loss: loss.double_value(&[]),
        dpsi_mse: dpsi_mse.double_value(&[]),
        vx_mse: vx_mse.as_ref().map(|v| v.double_value(&[])),
        samples: count.double_value(&[]) as usize,
    });
    Ok((loss, stats))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Tensor};

    fn leaf(values: &[f32], shape: &[i64]) -> Tensor {
        Tensor::from_slice(values).reshape(shape).set_requires_grad(true)
    }

    /// Loss and gradients of a small DR case where `pad_value` sits in every
    /// masked-out position of the labels.
    fn run(pad_label: f32, pad_pred: f32) -> (f64, Vec<f32>, Vec<f32>) {
        let mask = [1.0f32, 0.0, 1.0, 1.0, 0.0, 0.0];
        let dpsi_vals: Vec<f32> = [0.3, 0.0, -0.2, 0.1, 0.0, 0.0]
            .iter()
            .zip(mask)
            .map(|(&v, m)| if m > 0.5 { v } else { pad_pred })
            .collect();
        let dpsi = leaf(&dpsi_vals, &[3, 2]);
        let vx = leaf(&[1.0, pad_pred, 0.5, 0.7, pad_pred, pad_pred], &[3, 2]);
        let mut labels = vec![0.1f32, 0.9, 0.0, 0.6, 0.0, 0.5, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0];
        for (cell, &m) in mask.iter().enumerate() {
            if m < 0.5 {
                labels[cell * 2] = pad_label;
                labels[cell * 2 + 1] = pad_label;
            }
        }
        let labels = Tensor::from_slice(&labels).reshape([3, 2, 2]);
        let mask = Tensor::from_slice(&mask).reshape([3, 2]);
        let (loss, stats) = masked_bc_loss(&dpsi, Some(&vx), &labels, &mask, 0.5).unwrap();
        loss.backward();
        assert_eq!(stats.samples, 3);
        let grad = |t: &Tensor| Vec::<f32>::try_from(t.grad().reshape([-1])).unwrap();
        (loss.double_value(&[]), grad(&dpsi), grad(&vx))
    }

    #[test]
    fn padded_steps_change_neither_loss_nor_gradient() {
        let (loss, g_dpsi, g_vx) = run(0.0, 0.0);
        // Hand computation: dpsi errors 0.2, -0.2, 0.1 -> 0.09 / 3;
        // v_x errors 0.1, 0.0, 0.2 -> 0.05 / 3, weighted 0.5.
        assert!((loss - (0.09 / 3.0 + 0.5 * 0.05 / 3.0)).abs() < 1e-6, "{loss}");
        for (pad_label, pad_pred) in [(123.0, -7.0), (f32::NAN, 1e30), (f32::INFINITY, f32::NAN)] {
            let (l2, gd2, gv2) = run(pad_label, pad_pred);
            assert_eq!(l2, loss, "padding {pad_label}/{pad_pred} changed the loss");
            assert_eq!(gd2, g_dpsi, "padding changed the dpsi gradient");
            assert_eq!(gv2, g_vx, "padding changed the v_x gradient");
        }
        // Padded cells get exactly zero gradient.
        for i in [1, 4, 5] {
            assert_eq!(g_dpsi[i], 0.0);
            assert_eq!(g_vx[i], 0.0);
        }
    }

    #[test]
    fn all_padding_gives_zero_loss_and_zero_gradient() {
        let dpsi = Tensor::randn([4, 3], (tch::Kind::Float, Device::Cpu)).set_requires_grad(true);
        let labels = Tensor::full([4, 3, 1], f64::NAN, (tch::Kind::Float, Device::Cpu));
        let mask = Tensor::zeros([4, 3], (tch::Kind::Float, Device::Cpu));
        let (loss, stats) = masked_bc_loss(&dpsi, None, &labels, &mask, 1.0).unwrap();
        loss.backward();
        assert_eq!(loss.double_value(&[]), 0.0);
        assert_eq!(stats.samples, 0);
        assert_eq!(stats.vx_mse, None);
        let g = dpsi.grad();
        assert!(bool::try_from(g.isfinite().all()).unwrap());
        assert_eq!(g.abs().sum(tch::Kind::Float).double_value(&[]), 0.0);
    }

    #[test]
    fn shapes_are_checked() {
        let dpsi = Tensor::zeros([4, 3], (tch::Kind::Float, Device::Cpu));
        let labels = Tensor::zeros([4, 3, 1], (tch::Kind::Float, Device::Cpu));
        let mask = Tensor::ones([4, 3], (tch::Kind::Float, Device::Cpu));
        // A v_x head needs a second label column.
        let err = masked_bc_loss(&dpsi, Some(&dpsi), &labels, &mask, 1.0).unwrap_err();
        assert!(err.to_string().contains("labels"), "{err}");
        let err = masked_bc_loss(&dpsi, None, &labels, &mask.narrow(0, 0, 2), 1.0).unwrap_err();
        assert!(err.to_string().contains("mask"), "{err}");
    }
}
