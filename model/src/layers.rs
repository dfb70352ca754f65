//! Building blocks shared by the networks: an ELU MLP trunk and the CNN
//! encoder applied to each 8x8 ToF group.
use crate::error::ModelError;
use serde::{Deserialize, Serialize};
use tch::{nn, nn::Module, Tensor};

/// A finite, strictly positive setting.
pub(crate) fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

/// ELU computed in place on a fresh layer output.
///
/// Why in place: libtorch's ELU backward then works from the saved result
/// (`grad * (out + 1)` where `out <= 0`) instead of re-evaluating `exp` on
/// the saved input, and no second activation buffer is allocated. ELU was
/// ~15% of a backbone PPO mini-batch on CPU (profiled: `expm1` forward,
/// `exp` again in the backward); in place takes the backward's `exp` out
/// (ray encoder forward+backward 16.9 -> 15.1 ms, batch 1024). The value
/// is the same; the gradient differs from the out-of-place one only by
/// rounding. Only for outputs nobody else holds: conv and linear do not
/// keep their output for their own backward, so autograd allows it.
pub fn elu_in_place(mut x: Tensor) -> Tensor {
    let _ = x.elu_();
    x
}

/// Shape of the raycast part of an observation: `groups` grids of
/// `rows x cols` cells, row-major, group after group (front, left, right).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RayGrid {
    pub groups: usize,
    pub rows: usize,
    pub cols: usize,
}

impl Default for RayGrid {
    fn default() -> Self {
        Self { groups: lpnav_proto::messages::RAY_GROUPS, rows: 8, cols: 8 }
    }
}

impl RayGrid {
    /// Values per group.
    pub fn cells(&self) -> usize {
        self.rows * self.cols
    }
    /// Values of all groups together.
    pub fn dim(&self) -> usize {
        self.groups * self.cells()
    }
}

/// The per-group CNN: `conv(1 -> c0, k, stride s0) -> ELU -> conv(c0 -> c1,
/// k, s1) -> ELU -> flatten -> linear -> feature_dim -> ELU`; by default
/// 8x8 -> 8 x 6x6 -> 16 x 4x4 -> 256 -> 32.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RayEncoderConfig {
    /// Output channels of each convolution.
    pub channels: Vec<usize>,
    /// Stride of each convolution (same length as `channels`). The
    /// default 1, 1 (8x8 -> 6x6 -> 4x4) lets every cell reach the output;
    /// a stride-2 second layer would either drop the last row and column
    /// of a 6x6 map or need padding, and libtorch's CPU backward of a
    /// strided convolution is a slow path (measured on this machine, batch
    /// 3072 images: 8x8 padded stride-2 layer 18.6 ms forward+backward,
    /// 6x6 stride-1 layer 6.8 ms).
    pub strides: Vec<usize>,
    /// Square kernel size of every convolution.
    pub kernel: usize,
    /// Zero padding of every convolution. 0 ("valid", PyTorch's default):
    /// zero padding would put fake "obstacle at 0 m" cells around the grid
    /// (0 = nearest return), and the smaller activations halve the cost.
    pub padding: usize,
    /// Width of the feature vector of one group (the paper's 32-D z^s).
    pub feature_dim: usize,
    /// Feed the CNN proximity `1 - rho` (0 = no return) instead of the
    /// normalised range `rho` (1 = no return). With proximity and no biases
    /// a group that sees nothing gives exactly zero features and its
    /// weights get no gradient; with `rho`, an empty view is a constant
    /// image of ones, and Adam moves every one of the encoder's ~9k weights
    /// by ~lr in the same direction each step, which shifts the features
    /// (and the action means) by hundreds of lr at once (measured: a KL of
    /// 0.01 per update at lr 1.5e-5 on the flat stage).
    pub proximity_input: bool,
    /// Biases in the convolutions and the projection.
    pub bias: bool,
}

impl Default for RayEncoderConfig {
    fn default() -> Self {
        Self {
            channels: vec![8, 16],
            strides: vec![1, 1],
            kernel: 3,
            padding: 0,
            feature_dim: 32,
            proximity_input: false,
            bias: true,
        }
    }
}

impl RayEncoderConfig {
    /// The backbone's encoder: proximity input, no biases (see the fields).
    pub fn inert_when_empty() -> Self {
        Self { proximity_input: true, bias: false, ..Self::default() }
    }
}

/// One CNN applied to every ray group with the same weights.
///
/// Why shared weights: the three groups are the same sensor model (an 8x8,
/// 45-degree ToF zone grid) looking in different directions, so the local
/// features worth extracting (near returns, edges, gaps) are the same;
/// sharing gives each filter three times the data, a third of the
/// parameters, and one batched convolution over `3B` images instead of
/// three small ones. Which group a feature came from is not lost: the
/// features are concatenated in fixed front/left/right order, so the
/// following layer has separate weights per group. The paper's planner uses
/// a shared encoder `E_rho` too.
#[derive(Debug)]
pub struct RayEncoder {
    convs: Vec<nn::Conv2D>,
    project: nn::Linear,
    grid: RayGrid,
    feature_dim: usize,
    proximity_input: bool,
}

impl RayEncoder {
    pub fn new(path: nn::Path, grid: RayGrid, config: &RayEncoderConfig) -> Result<Self, ModelError> {
        if config.channels.is_empty() || config.channels.len() != config.strides.len() {
            return Err(ModelError::Config(format!(
                "ray encoder needs one stride per convolution: channels {:?}, strides {:?}",
                config.channels, config.strides
            )));
        }
        if grid.groups == 0 || grid.cells() == 0 || config.feature_dim == 0 || config.kernel == 0 {
            return Err(ModelError::Config(format!("empty ray encoder: grid {grid:?}, config {config:?}")));
        }
        let (mut rows, mut cols, mut in_channels) = (grid.rows, grid.cols, 1usize);
        let mut convs = Vec::new();
        for (i, (&out_channels, &stride)) in config.channels.iter().zip(&config.strides).enumerate() {
            let out_size =
                |n: usize| (n + 2 * config.padding).checked_sub(config.kernel).map(|d| d / stride.max(1) + 1);
            let (Some(r), Some(c), true) = (out_size(rows), out_size(cols), stride > 0 && out_channels > 0) else {
                return Err(ModelError::Config(format!(
                    "ray encoder layer {i}: kernel {} with padding {} and stride {stride} does not fit {rows}x{cols}",
                    config.kernel, config.padding
                )));
            };
            // The last window must reach the last real row/column, or those
            // cells (the grid's edge) never influence the features.
            let reaches_edge = |n: usize, out: usize| (out - 1) * stride + config.kernel >= n + config.padding;
            if !reaches_edge(rows, r) || !reaches_edge(cols, c) {
                return Err(ModelError::Config(format!(
                    "ray encoder layer {i}: stride {stride} with kernel {} and padding {} skips the last row or \
                     column of its {rows}x{cols} input",
                    config.kernel, config.padding
                )));
            }
            let conv_config = nn::ConvConfig {
                stride: stride as i64,
                padding: config.padding as i64,
                bias: config.bias,
                ..Default::default()
            };
            let conv = nn::conv2d(
                &path / format!("conv{i}"),
                in_channels as i64,
                out_channels as i64,
                config.kernel as i64,
                conv_config,
            );
            convs.push(conv);
            (rows, cols, in_channels) = (r, c, out_channels);
        }
        let flat = (rows * cols * in_channels) as i64;
        let project_config = nn::LinearConfig { bias: config.bias, ..Default::default() };
        let project = nn::linear(&path / "project", flat, config.feature_dim as i64, project_config);
        Ok(Self { convs, project, grid, feature_dim: config.feature_dim, proximity_input: config.proximity_input })
    }

    /// Width of the output: `groups * feature_dim`.
    pub fn output_dim(&self) -> usize {
        self.grid.groups * self.feature_dim
    }

    /// `rays [B, groups*rows*cols]` -> features `[B, groups*feature_dim]`.
    pub fn forward(&self, rays: &Tensor) -> Tensor {
        if self.proximity_input {
            // 1 - rho in one fresh buffer (neg allocates, the add is in place).
            let mut proximity = rays.neg();
            let _ = proximity.g_add_scalar_(1.0);
            self.forward_images(&proximity)
        } else {
            self.forward_images(rays)
        }
    }

    /// Whether [`forward`](Self::forward) turns ranges into proximities first.
    pub fn takes_proximity(&self) -> bool {
        self.proximity_input
    }

    /// The CNN on inputs already prepared (no proximity transform), e.g.
    /// centred by the backbone's ray normaliser.
    pub fn forward_images(&self, images: &Tensor) -> Tensor {
        let batch = images.size()[0];
        let mut x = images.reshape([batch * self.grid.groups as i64, 1, self.grid.rows as i64, self.grid.cols as i64]);
        for conv in &self.convs {
            x = elu_in_place(conv.forward(&x));
        }
        let features = elu_in_place(self.project.forward(&x.flatten(1, -1)));
        features.reshape([batch, self.output_dim() as i64])
    }
}

/// Fully connected trunk with ELU after every layer.
#[derive(Debug)]
pub struct Mlp {
    layers: Vec<nn::Linear>,
    output_dim: usize,
}

impl Mlp {
    /// Layers named `<path>.0`, `<path>.1`, ... as PyTorch's `nn.Sequential`
    /// of linears would be if only the linears were counted.
    pub fn new(path: nn::Path, input_dim: usize, hidden: &[usize]) -> Result<Self, ModelError> {
        if input_dim == 0 || hidden.contains(&0) {
            return Err(ModelError::Config(format!("MLP {input_dim} -> {hidden:?} has an empty layer")));
        }
        let mut layers = Vec::with_capacity(hidden.len());
        let mut width = input_dim;
        for (i, &h) in hidden.iter().enumerate() {
            layers.push(nn::linear(&path / i.to_string(), width as i64, h as i64, Default::default()));
            width = h;
        }
        Ok(Self { layers, output_dim: width })
    }
    pub fn output_dim(&self) -> usize {
        self.output_dim
    }
    pub fn forward(&self, x: &Tensor) -> Tensor {
        match self.layers.first() {
            Some(first) => self.forward_rest(elu_in_place(first.forward(x))),
            None => x.shallow_clone(),
        }
    }

    /// The same as `forward(&Tensor::cat(parts, 1))`, without building the
    /// concatenation: the first layer is applied as one matrix product per
    /// part against that part's columns of its weight, summed.
    ///
    /// Why: when some parts are data (the normalised proprioception) and
    /// others come out of a trained encoder, the backward through a
    /// concatenation computes the input gradient for every column and then
    /// throws the data columns' part away; per-part products give autograd
    /// nothing to compute for a part that needs no gradient. For the
    /// backbone that is 97 of the actor's 193 and 179 of the critic's 275
    /// input columns. The weight, its name and its shape are unchanged.
    pub fn forward_concat(&self, parts: &[Tensor]) -> Tensor {
        let (Some(first), Some((head, rest))) = (self.layers.first(), parts.split_first()) else {
            return Tensor::cat(parts, 1);
        };
        let mut offset = 0;
        let mut columns_for = |part: &Tensor| {
            let width = part.size()[1];
            let columns = first.ws.narrow(1, offset, width).tr();
            offset += width;
            columns
        };
        let mut y = match &first.bs {
            Some(bias) => bias.addmm(head, &columns_for(head)),
            None => head.matmul(&columns_for(head)),
        };
        for part in rest {
            let _ = y.addmm_(part, &columns_for(part));
        }
        let width = first.ws.size()[1];
        assert_eq!(offset, width, "MLP input parts are {offset} columns wide, its first layer takes {width}");
        self.forward_rest(elu_in_place(y))
    }

    fn forward_rest(&self, mut x: Tensor) -> Tensor {
        for layer in &self.layers[1..] {
            x = elu_in_place(layer.forward(&x));
        }
        x
    }
}
