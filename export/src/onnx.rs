//! The backbone actor as an ONNX graph (opset [`OPSET`], IR version
//! [`IR_VERSION`]).
//!
//! ```text
//! input  obs      float [batch, 289]   the backbone actor observation (lpnav describe obs)
//! output actions  float [batch, 29]    the deterministic action (the Gaussian's mean), actuator order
//!
//! proprio = obs[:, :97]      -> Sub(mean) -> Div(sqrt(var) + eps) -> Clip(-clip, clip)   (normaliser folded in)
//! rays    = obs[:, 97:289]   -> Reshape [-1, 1, 8, 8] -> (Conv -> Elu)* -> Flatten -> Gemm -> Elu -> Reshape [-1, 96]
//! Concat(proprio, rays) -> (Gemm -> Elu) x 3 -> Gemm -> actions
//! ```
//!
//! The graph computes what `BackboneActorCritic::act_deterministic` does,
//! from the same f32 values: the normaliser's denominator is formed as
//! libtorch forms it (f32 square root of the f32-rounded variance, plus
//! epsilon), convolution and linear weights are copied unchanged (libtorch
//! and ONNX share the `[out, in, kh, kw]` and `[out, in]` layouts; `Gemm`
//! with `transB = 1` is `x W^T + b`), and ELU has ONNX's default alpha 1,
//! as libtorch's. The action is not clipped here: the robot side clips it to
//! [-1, 1] before scaling (`deploy.yaml`, `actions.JointPositionAction`).
use crate::onnx_proto::*;
use crate::ExportError;
use lpnav_model::normalizer::ObsNormalizer;
use lpnav_model::{BackboneActorCritic, NamedState, StateDict};
use prost::Message;

/// The ONNX operator set the graph uses (Slice, Clip and Reshape take their
/// parameters as inputs, as from opset 13).
pub const OPSET: i64 = 17;
/// ONNX IR version of the file (the one that goes with opset 17).
pub const IR_VERSION: i64 = 8;
/// Name of the graph's input.
pub const INPUT: &str = "obs";
/// Name of the graph's output.
pub const OUTPUT: &str = "actions";
/// Name of the symbolic batch dimension.
pub const BATCH: &str = "batch";

/// Builds a graph node by node, naming every intermediate value.
struct Graph {
    nodes: Vec<NodeProto>,
    initializers: Vec<TensorProto>,
}

fn ints(name: &str, values: &[i64]) -> AttributeProto {
    AttributeProto { name: name.into(), r#type: attribute_type::INTS, ints: values.to_vec(), ..Default::default() }
}

fn int(name: &str, value: i64) -> AttributeProto {
    AttributeProto { name: name.into(), r#type: attribute_type::INT, i: Some(value), ..Default::default() }
}

fn float(name: &str, value: f32) -> AttributeProto {
    AttributeProto { name: name.into(), r#type: attribute_type::FLOAT, f: Some(value), ..Default::default() }
}

fn value_info(name: &str, dims: &[Option<i64>], doc: &str) -> ValueInfoProto {
    use tensor_shape_proto::{dimension::Value, Dimension};
    let dim = dims
        .iter()
        .map(|d| Dimension {
            value: Some(match d {
                Some(n) => Value::DimValue(*n),
                None => Value::DimParam(BATCH.into()),
            }),
        })
        .collect();
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                elem_type: FLOAT,
                shape: Some(TensorShapeProto { dim }),
            })),
        }),
        doc_string: doc.into(),
    }
}

impl Graph {
    fn constant_f32(&mut self, name: &str, dims: &[usize], values: &[f32]) -> String {
        let raw_data = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.initializers.push(TensorProto {
            dims: dims.iter().map(|&d| d as i64).collect(),
            data_type: FLOAT,
            name: name.into(),
            raw_data,
        });
        name.into()
    }

    fn constant_i64(&mut self, name: &str, values: &[i64]) -> String {
        let raw_data = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.initializers.push(TensorProto {
            dims: vec![values.len() as i64],
            data_type: INT64,
            name: name.into(),
            raw_data,
        });
        name.into()
    }

    fn node(&mut self, op: &str, name: &str, inputs: &[&str], attribute: Vec<AttributeProto>) -> String {
        let output = name.to_string();
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![output.clone()],
            name: name.into(),
            op_type: op.into(),
            attribute,
            ..Default::default()
        });
        output
    }

    /// A weight from the state dict, with its shape checked.
    fn weight(&mut self, state: &StateDict, name: &str, shape: &[usize]) -> Result<String, ExportError> {
        let tensor = state.get(name).ok_or_else(|| ExportError::Network(format!("no tensor `{name}`")))?;
        if tensor.shape != shape {
            return Err(ExportError::Network(format!("`{name}` has shape {:?}, the graph needs {shape:?}", tensor.shape)));
        }
        Ok(self.constant_f32(name, shape, &tensor.to_f32_vec()))
    }

    /// A bias, when the layer has one (the backbone's ray encoder may be
    /// built without biases).
    fn bias(&mut self, state: &StateDict, name: &str, size: usize) -> Result<Option<String>, ExportError> {
        match state.get(name) {
            Some(_) => self.weight(state, name, &[size]).map(Some),
            None => Ok(None),
        }
    }

    /// `Gemm(x, W[, b], transB = 1)` with the linear layer `prefix`.
    fn linear(&mut self, state: &StateDict, x: &str, prefix: &str, out: usize, inp: usize) -> Result<String, ExportError> {
        let w = self.weight(state, &format!("{prefix}.weight"), &[out, inp])?;
        let mut inputs = vec![x.to_string(), w];
        inputs.extend(self.bias(state, &format!("{prefix}.bias"), out)?);
        let inputs: Vec<&str> = inputs.iter().map(String::as_str).collect();
        Ok(self.node("Gemm", &format!("{prefix}.gemm"), &inputs, vec![int("transB", 1)]))
    }

    /// `clip((x - mean) / (sqrt(var) + eps))` exactly as
    /// `ObsNormalizer::normalize` forms it, constants named after `state`.
    fn normalise(&mut self, x: &str, norm: &ObsNormalizer, state: &str, name: &str) -> String {
        let dim = norm.dim();
        let eps = norm.config().epsilon as f32;
        let mean: Vec<f32> = norm.mean().iter().map(|&m| m as f32).collect();
        let denominator: Vec<f32> = norm.var().iter().map(|&v| (v as f32).sqrt() + eps).collect();
        let mean = self.constant_f32(&format!("{state}.mean_f32"), &[dim], &mean);
        let denominator = self.constant_f32(&format!("{state}.denominator"), &[dim], &denominator);
        let clip = norm.config().clip as f32;
        let lo = self.constant_f32(&format!("{state}.clip_min"), &[], &[-clip]);
        let hi = self.constant_f32(&format!("{state}.clip_max"), &[], &[clip]);
        let centred = self.node("Sub", &format!("{name}.centred"), &[x, &mean], vec![]);
        let scaled = self.node("Div", &format!("{name}.scaled"), &[&centred, &denominator], vec![]);
        self.node("Clip", &format!("{name}.normalised"), &[&scaled, &lo, &hi], vec![])
    }

    fn elu(&mut self, x: &str) -> String {
        self.node("Elu", &format!("{x}.elu"), &[x], vec![float("alpha", 1.0)])
    }
}

/// The ONNX model of `net`'s deterministic actor; `doc` goes into the
/// model's doc string, `metadata` into its metadata properties.
pub fn backbone_model(net: &BackboneActorCritic, doc: &str, metadata: &[(String, String)]) -> Result<ModelProto, ExportError> {
    let config = net.config();
    let state = net.state_dict().map_err(|e| ExportError::Network(e.to_string()))?;
    let (p, r) = (config.proprio_dim, config.rays.dim());
    let grid = config.rays;
    let enc = &config.encoder;
    let mut g = Graph { nodes: Vec::new(), initializers: Vec::new() };

    // Proprioception, normalised exactly as ObsNormalizer::normalize does.
    let axis1 = g.constant_i64("axis1", &[1]);
    let (p_start, p_end) = (g.constant_i64("proprio.start", &[0]), g.constant_i64("proprio.end", &[p as i64]));
    let proprio = g.node("Slice", "proprio", &[INPUT, &p_start, &p_end, &axis1], vec![]);
    let proprio_n = g.normalise(&proprio, net.actor_normalizer(), "actor_obs_norm", "proprio");

    // Rays: every group through the shared CNN as one batch of images.
    let (r_start, r_end) = (g.constant_i64("rays.start", &[p as i64]), g.constant_i64("rays.end", &[(p + r) as i64]));
    let mut rays = g.node("Slice", "rays", &[INPUT, &r_start, &r_end, &axis1], vec![]);
    // An encoder configured for proximity input sees 1 - rho (read from the
    // config JSON the weights carry, so older configs without the field work),
    // or, behind a ray normaliser, the negated normalised rho (as
    // BackboneActorCritic::encode_rays forms it).
    let proximity = proximity_input(net);
    if let Some(norm) = net.ray_normalizer() {
        rays = g.normalise(&rays, norm, "actor_ray_norm", "rays");
        if proximity {
            rays = g.node("Neg", "rays.proximity", &[&rays], vec![]);
        }
    } else if proximity {
        let one = g.constant_f32("rays.one", &[], &[1.0]);
        rays = g.node("Sub", "rays.proximity", &[&one, &rays], vec![]);
    }
    let image_shape = g.constant_i64("rays.image_shape", &[-1, 1, grid.rows as i64, grid.cols as i64]);
    let mut x = g.node("Reshape", "rays.images", &[&rays, &image_shape], vec![]);
    let (mut rows, mut cols, mut channels) = (grid.rows, grid.cols, 1usize);
    let (k, pad) = (enc.kernel, enc.padding);
    for (i, (&out_c, &stride)) in enc.channels.iter().zip(&enc.strides).enumerate() {
        let prefix = format!("actor.encoder.conv{i}");
        let w = g.weight(&state, &format!("{prefix}.weight"), &[out_c, channels, k, k])?;
        let b = g.bias(&state, &format!("{prefix}.bias"), out_c)?;
        let attrs = vec![
            ints("kernel_shape", &[k as i64, k as i64]),
            ints("strides", &[stride as i64, stride as i64]),
            ints("pads", &[pad as i64; 4]),
            ints("dilations", &[1, 1]),
            int("group", 1),
        ];
        let mut inputs = vec![x.as_str(), w.as_str()];
        inputs.extend(b.as_deref());
        let conv = g.node("Conv", &format!("{prefix}.conv"), &inputs, attrs);
        x = g.elu(&conv);
        rows = (rows + 2 * pad - k) / stride + 1;
        cols = (cols + 2 * pad - k) / stride + 1;
        channels = out_c;
    }
    let flat = g.node("Flatten", "rays.flat", &[&x], vec![int("axis", 1)]);
    let projected = g.linear(&state, &flat, "actor.encoder.project", enc.feature_dim, rows * cols * channels)?;
    let features = g.elu(&projected);
    let features_dim = grid.groups * enc.feature_dim;
    let features_shape = g.constant_i64("rays.features_shape", &[-1, features_dim as i64]);
    let ray_features = g.node("Reshape", "rays.features", &[&features, &features_shape], vec![]);

    // The MLP on [normalised proprio | ray features], then the mean head.
    let mut h = g.node("Concat", "mlp.input", &[&proprio_n, &ray_features], vec![int("axis", 1)]);
    let mut width = p + features_dim;
    for (i, &hidden) in config.actor_hidden.iter().enumerate() {
        let y = g.linear(&state, &h, &format!("actor.mlp.{i}"), hidden, width)?;
        h = g.elu(&y);
        width = hidden;
    }
    let mean_out = g.linear(&state, &h, "actor.mean", config.action_dim, width)?;
    // The last node's output is the graph output.
    g.node("Identity", OUTPUT, &[&mean_out], vec![]);

    let graph = GraphProto {
        node: g.nodes,
        name: "lpnav_backbone_actor".into(),
        initializer: g.initializers,
        doc_string: "lpnav backbone actor: deterministic action (mean) with the observation normaliser folded in".into(),
        input: vec![value_info(INPUT, &[None, Some(config.obs_dim() as i64)], "backbone actor observation (lpnav describe obs)")],
        output: vec![value_info(OUTPUT, &[None, Some(config.action_dim as i64)], "mean action, actuator order, before clipping")],
    };
    Ok(ModelProto {
        ir_version: IR_VERSION,
        opset_import: vec![OperatorSetIdProto { domain: String::new(), version: OPSET }],
        producer_name: "lpnav-export".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        domain: "lpnav".into(),
        model_version: 1,
        doc_string: doc.into(),
        graph: Some(graph),
        metadata_props: metadata.iter().map(|(k, v)| StringStringEntryProto { key: k.clone(), value: v.clone() }).collect(),
    })
}

/// Whether the actor's ray encoder takes proximity `1 - rho` (field
/// `encoder.proximity_input` of the network's config; absent: no).
fn proximity_input(net: &BackboneActorCritic) -> bool {
    serde_json::from_str::<serde_json::Value>(&net.config_json())
        .ok()
        .and_then(|v| v["encoder"]["proximity_input"].as_bool())
        .unwrap_or(false)
}

/// The serialized model.
pub fn to_bytes(model: &ModelProto) -> Vec<u8> {
    model.encode_to_vec()
}
