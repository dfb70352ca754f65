//! Named host-side tensors: the one representation that networks export
//! and import, and that [`crate::weights`] turns into a
//! [`WeightsUpdate`](lpnav_proto::messages::WeightsUpdate) or a
//! safetensors file.
use crate::error::ModelError;
use std::collections::BTreeMap;
use tch::{nn, Device, Kind, Tensor};

/// Element data of a [`HostTensor`]. Network parameters are f32; the
/// normaliser's running statistics are f64 so that checkpoints resume them
/// exactly (an f32 sample count stops counting at 2^24 = 16.8M samples).
#[derive(Debug, Clone, PartialEq)]
pub enum HostData {
    F32(Vec<f32>),
    F64(Vec<f64>),
}

/// A dense row-major tensor in host memory.
#[derive(Debug, Clone, PartialEq)]
pub struct HostTensor {
    pub shape: Vec<usize>,
    pub data: HostData,
}

impl HostTensor {
    pub fn f32(shape: Vec<usize>, data: Vec<f32>) -> Self {
        Self { shape, data: HostData::F32(data) }
    }
    pub fn f64(shape: Vec<usize>, data: Vec<f64>) -> Self {
        Self { shape, data: HostData::F64(data) }
    }
    pub fn len(&self) -> usize {
        match &self.data {
            HostData::F32(v) => v.len(),
            HostData::F64(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Values as f32 (f64 statistics are rounded).
    pub fn to_f32_vec(&self) -> Vec<f32> {
        match &self.data {
            HostData::F32(v) => v.clone(),
            HostData::F64(v) => v.iter().map(|&x| x as f32).collect(),
        }
    }
    /// Values as f64 (exact for both kinds).
    pub fn to_f64_vec(&self) -> Vec<f64> {
        match &self.data {
            HostData::F32(v) => v.iter().map(|&x| f64::from(x)).collect(),
            HostData::F64(v) => v.clone(),
        }
    }
    /// Copies a libtorch tensor (any device) into host memory as f32.
    pub fn from_tensor(name: &str, tensor: &Tensor) -> Result<Self, ModelError> {
        let host = tensor.to_device(Device::Cpu).to_kind(Kind::Float).contiguous();
        let numel = host.numel();
        let mut data = vec![0f32; numel];
        host.f_copy_data(&mut data, numel).map_err(ModelError::torch(format!("reading tensor `{name}`")))?;
        let shape = host.size().iter().map(|&d| d as usize).collect();
        Ok(Self::f32(shape, data))
    }
    /// An f32 libtorch tensor with this shape and data.
    pub fn to_tensor(&self, device: Device) -> Tensor {
        let shape: Vec<i64> = self.shape.iter().map(|&d| d as i64).collect();
        Tensor::from_slice(&self.to_f32_vec()).reshape(shape).to_device(device)
    }
    fn first_non_finite(&self) -> Option<(usize, f64)> {
        match &self.data {
            HostData::F32(v) => v.iter().position(|x| !x.is_finite()).map(|i| (i, f64::from(v[i]))),
            HostData::F64(v) => v.iter().position(|x| !x.is_finite()).map(|i| (i, v[i])),
        }
    }
}

/// Tensors by name, sorted (so exports are deterministic).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StateDict {
    tensors: BTreeMap<String, HostTensor>,
}

impl StateDict {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn insert(&mut self, name: impl Into<String>, tensor: HostTensor) {
        self.tensors.insert(name.into(), tensor);
    }
    pub fn get(&self, name: &str) -> Option<&HostTensor> {
        self.tensors.get(name)
    }
    /// The tensor `name`, or an error naming it.
    pub fn require(&self, name: &str) -> Result<&HostTensor, ModelError> {
        self.get(name).ok_or_else(|| ModelError::MissingTensor { name: name.into() })
    }
    pub fn iter(&self) -> impl Iterator<Item = (&String, &HostTensor)> {
        self.tensors.iter()
    }
    pub fn len(&self) -> usize {
        self.tensors.len()
    }
    pub fn is_empty(&self) -> bool {
        self.tensors.is_empty()
    }
    /// Moves every tensor of `other` in under `prefix` (for checkpoints that
    /// hold a network and its optimiser).
    pub fn extend_prefixed(&mut self, prefix: &str, other: StateDict) {
        for (name, t) in other.tensors {
            self.tensors.insert(format!("{prefix}{name}"), t);
        }
    }
    /// The tensors whose names start with `prefix`, with the prefix removed.
    pub fn strip_prefix(&self, prefix: &str) -> StateDict {
        let tensors = self
            .tensors
            .iter()
            .filter_map(|(name, t)| name.strip_prefix(prefix).map(|rest| (rest.to_string(), t.clone())))
            .collect();
        StateDict { tensors }
    }
    /// Checks that `self` (what was received) has exactly the names and
    /// shapes of `expected` and only finite values; the error names the
    /// first offending tensor.
    pub fn check_matches(&self, expected: &StateDict) -> Result<(), ModelError> {
        for (name, want) in &expected.tensors {
            let got = self.require(name)?;
            if got.shape != want.shape {
                return Err(ModelError::TensorShape {
                    name: name.clone(),
                    expected: want.shape.clone(),
                    found: got.shape.clone(),
                });
            }
            let numel: usize = got.shape.iter().product();
            if got.len() != numel {
                return Err(ModelError::TensorData {
                    name: name.clone(),
                    reason: format!("shape {:?} needs {numel} values, {} present", got.shape, got.len()),
                });
            }
            if let Some((index, value)) = got.first_non_finite() {
                return Err(ModelError::NonFinite { name: name.clone(), index, value });
            }
        }
        if let Some(name) = self.tensors.keys().find(|n| !expected.tensors.contains_key(*n)) {
            return Err(ModelError::UnexpectedTensor { name: name.clone() });
        }
        Ok(())
    }
}

/// Every variable of a var store, by its `.`-separated path.
pub(crate) fn var_store_state(vs: &nn::VarStore, dict: &mut StateDict) -> Result<(), ModelError> {
    for (name, tensor) in vs.variables() {
        let host = HostTensor::from_tensor(&name, &tensor)?;
        dict.insert(name, host);
    }
    Ok(())
}

/// Overwrites every variable of `vs` from `dict` (already checked by
/// [`StateDict::check_matches`]).
pub(crate) fn load_var_store(vs: &nn::VarStore, dict: &StateDict) -> Result<(), ModelError> {
    let _guard = tch::no_grad_guard();
    for (name, mut var) in vs.variables() {
        let source = dict.require(&name)?.to_tensor(var.device());
        var.f_copy_(&source).map_err(ModelError::torch(format!("loading `{name}`")))?;
    }
    Ok(())
}

/// A network's whole state: the var store's parameters plus the statistics
/// of its named normalisers.
pub(crate) fn network_state(vs: &nn::VarStore, norms: &[(&str, &crate::normalizer::ObsNormalizer)]) -> Result<StateDict, ModelError> {
    let mut dict = StateDict::new();
    var_store_state(vs, &mut dict)?;
    for (prefix, norm) in norms {
        norm.write_state(prefix, &mut dict);
    }
    Ok(dict)
}

/// Loads [`network_state`] back, all or nothing: names and shapes are
/// checked against `expected` and every normaliser's statistics are parsed
/// before any parameter changes.
pub(crate) fn load_network_state(
    vs: &nn::VarStore,
    state: &StateDict,
    expected: &StateDict,
    norms: &mut [(&str, &mut crate::normalizer::ObsNormalizer)],
) -> Result<(), ModelError> {
    state.check_matches(expected)?;
    let mut parsed = Vec::with_capacity(norms.len());
    for (prefix, norm) in norms.iter() {
        let mut copy = (**norm).clone();
        copy.read_state(prefix, state)?;
        parsed.push(copy);
    }
    load_var_store(vs, state)?;
    for ((_, norm), copy) in norms.iter_mut().zip(parsed) {
        **norm = copy;
    }
    Ok(())
}
