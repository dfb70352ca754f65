//! Weights I/O: every network exports and imports a [`StateDict`]
//! (parameters plus normaliser statistics); this module turns it into a
//! wire [`WeightsUpdate`] or a safetensors file that PyTorch loads with
//! `safetensors.torch.load_file`.
//!
//! Loading is all-or-nothing and strict: the observation-layout
//! fingerprint must match, every tensor must be present with the expected
//! shape, no extra tensor may appear, and every value must be finite;
//! errors name the tensor or file. Files are written atomically (temporary
//! file in the same directory, fsync, rename), so a reader never sees half
//! a file and a crash mid-write leaves the previous file intact.
//!
//! Tensor names are the var-store paths (`actor.mlp.0.weight`, ...) and
//! `<normaliser>.mean|var|count`. Parameters are f32; normaliser statistics
//! are f64 in files (exact resume) and f32 on the wire (inference only).
use crate::error::ModelError;
use crate::state::{HostData, HostTensor, StateDict};
use lpnav_proto::messages::{NamedTensor, WeightsUpdate};
use lpnav_proto::{F32Array, WireMessage};
use safetensors::tensor::{Dtype, View};
use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};

/// File metadata keys.
pub const META_FORMAT: &str = "lpnav.format";
pub const META_OBS_LAYOUT: &str = "lpnav.obs_layout";
pub const META_POLICY: &str = "lpnav.policy";
pub const META_VERSION: &str = "lpnav.version";
pub const META_CONFIG: &str = "lpnav.config";
/// Value of [`META_FORMAT`] in weights files.
pub const WEIGHTS_FORMAT: &str = "lpnav-weights-v1";

/// A network whose weights can be exported and imported by name.
pub trait NamedState {
    /// Fingerprint of the observation layout the network expects.
    fn obs_layout(&self) -> &str;
    /// The network's config as JSON (stored in files so a tool can rebuild
    /// the network from the file alone).
    fn config_json(&self) -> String;
    /// Every parameter and normaliser statistic, by name.
    fn state_dict(&self) -> Result<StateDict, ModelError>;
    /// Replaces every parameter and statistic; `state` must match
    /// [`state_dict`](Self::state_dict) in names and shapes exactly, and
    /// nothing changes when it does not.
    fn load_state_dict(&mut self, state: &StateDict) -> Result<(), ModelError>;

    /// The weights as a wire message, stamped with `policy` and `version`.
    fn to_weights_update(&self, policy: &str, version: u64) -> Result<WeightsUpdate, ModelError> {
        Ok(weights_update_of(&self.state_dict()?, policy, version, self.obs_layout(), |_| true))
    }

    /// Whether tensor `name` is needed to act, as opposed to only to train
    /// (an actor-critic's critic and its normaliser). Every tensor unless a
    /// network says otherwise.
    fn is_policy_tensor(&self, name: &str) -> bool {
        let _ = name;
        true
    }

    /// [`to_weights_update`](Self::to_weights_update) with only the
    /// [policy tensors](Self::is_policy_tensor): what actors, the robot and
    /// evaluation need. The learner broadcasts this (half the bytes of the
    /// backbone's full weights) because it recomputes every value with its
    /// own critic anyway.
    fn to_policy_update(&self, policy: &str, version: u64) -> Result<WeightsUpdate, ModelError> {
        Ok(weights_update_of(&self.state_dict()?, policy, version, self.obs_layout(), |name| self.is_policy_tensor(name)))
    }

    /// Loads a wire update (checksum, finiteness, layout, names and shapes
    /// checked); returns its version. Takes a full update or a policy-only
    /// one (see [`load_weights_update_part`](Self::load_weights_update_part)).
    fn load_weights_update(&mut self, update: &WeightsUpdate) -> Result<u64, ModelError> {
        self.load_weights_update_part(update).map(|(version, _)| version)
    }

    /// [`load_weights_update`](Self::load_weights_update), also saying which
    /// part the update carried. An update without any non-policy tensor is
    /// policy-only: it replaces every policy tensor (all must be present)
    /// and leaves the rest as they were. Anything else must be complete.
    fn load_weights_update_part(&mut self, update: &WeightsUpdate) -> Result<(u64, WeightsPart), ModelError> {
        update.validate()?;
        check_layout(self.obs_layout(), &update.obs_layout)?;
        let mut dict = StateDict::new();
        for t in &update.tensors {
            let shape = t.value.shape.iter().map(|&d| d as usize).collect();
            dict.insert(t.name.clone(), HostTensor::f32(shape, t.value.data.clone()));
        }
        // Only an update of policy tensors alone can be partial; only then is
        // the network's current state needed (for the tensors it keeps).
        let mut part = WeightsPart::Full;
        if dict.iter().all(|(name, _)| self.is_policy_tensor(name)) {
            for (name, tensor) in self.state_dict()?.iter().filter(|(name, _)| !self.is_policy_tensor(name)) {
                dict.insert(name.clone(), tensor.clone());
                part = WeightsPart::Policy;
            }
        }
        self.load_state_dict(&dict)?;
        Ok((update.version, part))
    }

    /// Writes a safetensors file (atomically) with the layout, policy,
    /// version and config in its metadata.
    fn save_safetensors(&self, path: &Path, policy: &str, version: u64) -> Result<(), ModelError> {
        let mut file = TensorFile { tensors: self.state_dict()?, metadata: BTreeMap::new() };
        file.metadata.insert(META_FORMAT.into(), WEIGHTS_FORMAT.into());
        file.metadata.insert(META_OBS_LAYOUT.into(), self.obs_layout().into());
        file.metadata.insert(META_POLICY.into(), policy.into());
        file.metadata.insert(META_VERSION.into(), version.to_string());
        file.metadata.insert(META_CONFIG.into(), self.config_json());
        file.write_atomic(path)
    }

    /// Loads a file written by [`save_safetensors`](Self::save_safetensors).
    fn load_safetensors(&mut self, path: &Path) -> Result<WeightsFileInfo, ModelError> {
        let file = TensorFile::read(path)?;
        self.load_tensor_file(path, &file)
    }

    /// Loads weights from an already-read file (`path` names it in errors).
    fn load_tensor_file(&mut self, path: &Path, file: &TensorFile) -> Result<WeightsFileInfo, ModelError> {
        let info = WeightsFileInfo::from_file(path, file)?;
        check_layout(self.obs_layout(), &info.obs_layout)?;
        self.load_state_dict(&file.tensors)
            .map_err(|e| ModelError::InFile { path: path.into(), source: Box::new(e) })?;
        Ok(info)
    }
}

/// The tensors of `state` that `keep` names, as a wire message (checksum
/// over exactly those).
fn weights_update_of(
    state: &StateDict,
    policy: &str,
    version: u64,
    obs_layout: &str,
    keep: impl Fn(&str) -> bool,
) -> WeightsUpdate {
    let tensors = state
        .iter()
        .filter(|(name, _)| keep(name))
        .map(|(name, t)| NamedTensor {
            name: name.clone(),
            value: F32Array::new(t.shape.iter().map(|&d| d as u32).collect(), t.to_f32_vec()),
        })
        .collect();
    WeightsUpdate::new(policy, version, obs_layout, tensors)
}

/// Which tensors a loaded [`WeightsUpdate`] carried.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightsPart {
    /// Every tensor of the network.
    Full,
    /// Only the [policy tensors](NamedState::is_policy_tensor); the critic
    /// kept what it had.
    Policy,
}

fn check_layout(expected: &str, found: &str) -> Result<(), ModelError> {
    if expected != found {
        return Err(ModelError::LayoutMismatch { expected: expected.into(), found: found.into() });
    }
    Ok(())
}

/// What a weights file says about itself.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WeightsFileInfo {
    pub policy: String,
    pub version: u64,
    pub obs_layout: String,
    pub config_json: String,
}

impl WeightsFileInfo {
    pub fn from_file(path: &Path, file: &TensorFile) -> Result<Self, ModelError> {
        let format = file.require_meta(path, META_FORMAT)?;
        if format != WEIGHTS_FORMAT {
            return Err(ModelError::File {
                path: path.into(),
                reason: format!("format `{format}`, expected `{WEIGHTS_FORMAT}`"),
            });
        }
        let version = file.require_meta(path, META_VERSION)?;
        let version = version.parse().map_err(|_| ModelError::File {
            path: path.into(),
            reason: format!("version `{version}` is not an integer"),
        })?;
        Ok(Self {
            policy: file.require_meta(path, META_POLICY)?.into(),
            version,
            obs_layout: file.require_meta(path, META_OBS_LAYOUT)?.into(),
            config_json: file.require_meta(path, META_CONFIG)?.into(),
        })
    }
}

/// Named f32/f64 tensors plus string metadata, as one safetensors file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TensorFile {
    pub tensors: StateDict,
    pub metadata: BTreeMap<String, String>,
}

struct ByteView {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl View for &ByteView {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

impl TensorFile {
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(String::as_str)
    }

    /// Metadata `key`, or an error naming the file and key.
    pub fn require_meta(&self, path: &Path, key: &str) -> Result<&str, ModelError> {
        self.meta(key).ok_or_else(|| ModelError::File { path: path.into(), reason: format!("no `{key}` in metadata") })
    }

    /// The file as safetensors bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>, safetensors::SafeTensorError> {
        let views: Vec<(String, ByteView)> = self
            .tensors
            .iter()
            .map(|(name, t)| {
                let (dtype, bytes) = match &t.data {
                    HostData::F32(v) => (Dtype::F32, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
                    HostData::F64(v) => (Dtype::F64, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
                };
                (name.clone(), ByteView { dtype, shape: t.shape.clone(), bytes })
            })
            .collect();
        let metadata: HashMap<String, String> = self.metadata.clone().into_iter().collect();
        let mut bytes = safetensors::serialize(views.iter().map(|(n, v)| (n.as_str(), v)), Some(metadata))?;
        canonical_header(&mut bytes);
        Ok(bytes)
    }

    /// Parses safetensors bytes; `path` names the source in errors.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self, ModelError> {
        let corrupt = |source| ModelError::Safetensors { path: path.into(), source };
        let (_, header) = safetensors::SafeTensors::read_metadata(bytes).map_err(corrupt)?;
        let metadata = header.metadata().clone().unwrap_or_default().into_iter().collect();
        let parsed = safetensors::SafeTensors::deserialize(bytes).map_err(corrupt)?;
        let mut tensors = StateDict::new();
        for (name, view) in parsed.tensors() {
            let data = view.data();
            let host = match view.dtype() {
                Dtype::F32 => HostTensor::f32(
                    view.shape().to_vec(),
                    data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
                ),
                Dtype::F64 => HostTensor::f64(
                    view.shape().to_vec(),
                    data.chunks_exact(8)
                        .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
                        .collect(),
                ),
                other => {
                    return Err(ModelError::File {
                        path: path.into(),
                        reason: format!("tensor `{name}` has dtype {other:?}; only F32 and F64 are read"),
                    })
                }
            };
            tensors.insert(name, host);
        }
        Ok(Self { tensors, metadata })
    }

    /// Reads and parses a safetensors file.
    pub fn read(path: &Path) -> Result<Self, ModelError> {
        let bytes = std::fs::read(path).map_err(|source| ModelError::Io { path: path.into(), source })?;
        Self::from_bytes(path, &bytes)
    }

    /// Writes the file atomically: a temporary sibling is written and
    /// fsynced, then renamed over `path`.
    pub fn write_atomic(&self, path: &Path) -> Result<(), ModelError> {
        let bytes = self.to_bytes().map_err(|source| ModelError::Safetensors { path: path.into(), source })?;
        write_atomic(path, &bytes)
    }
}

/// Rewrites a safetensors header with its JSON keys sorted, in place.
///
/// The crate takes the metadata as a `HashMap` and writes it in that map's
/// random order, so the same weights saved twice differed in their bytes
/// (two identical distillations hashed differently). The sorted header
/// has the same length (same keys and values, compact JSON, the crate's
/// space padding kept), so the tensor data does not move. Bytes that do
/// not parse as such a header are left as they are.
fn canonical_header(bytes: &mut [u8]) {
    let Some(len) = bytes.get(..8).and_then(|b| <[u8; 8]>::try_from(b).ok()).map(u64::from_le_bytes) else { return };
    let Some(end) = usize::try_from(len).ok().and_then(|n| n.checked_add(8)).filter(|&e| e <= bytes.len()) else { return };
    let Ok(text) = std::str::from_utf8(&bytes[8..end]) else { return };
    let Ok(value) = serde_json::from_str::<serde_json::Value>(text.trim_end()) else { return };
    let Ok(sorted) = serde_json::to_string(&value) else { return };
    if sorted.len() <= end - 8 {
        let header = &mut bytes[8..end];
        header[..sorted.len()].copy_from_slice(sorted.as_bytes());
        header[sorted.len()..].fill(b' ');
    }
}

/// Writes `bytes` to `path` via a fsynced temporary sibling and a rename:
/// a reader sees the old file or the new one, never half of one. The one
/// atomic writer of the workspace (checkpoints, configs, exports, scalars).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ModelError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ModelError::Io { path, source }
    };
    let file_name =
        path.file_name().ok_or_else(|| ModelError::File { path: path.into(), reason: "not a file path".into() })?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    // Unique per process and per call, so threads writing one path at once
    // never rename each other's temp file away.
    static WRITES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = WRITES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = dir.join(format!(".{}.tmp-{}-{n}", file_name.to_string_lossy(), std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
        f.write_all(bytes).map_err(io(&tmp))?;
        f.sync_all().map_err(io(&tmp))?;
        std::fs::rename(&tmp, path).map_err(io(path))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result?;
    // Persist the rename itself; a directory that cannot be opened for
    // syncing (some filesystems) still holds the file.
    if let Ok(d) = std::fs::File::open(&dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{HostTensor, StateDict, TensorFile};

    #[test]
    fn the_same_weights_give_the_same_bytes_and_read_back() {
        let file = || {
            let mut tensors = StateDict::new();
            tensors.insert("a.weight", HostTensor::f32(vec![2, 2], vec![1.0, 2.0, 3.0, 4.0]));
            tensors.insert("a.count", HostTensor::f64(vec![1], vec![7.0]));
            // Many keys: a HashMap's random order then almost surely differs between two maps.
            let metadata = (0..16).map(|i| (format!("lpnav.key{i}"), format!("value \"{i}\""))).collect();
            TensorFile { tensors, metadata }
        };
        let first = file().to_bytes().unwrap();
        for _ in 0..4 {
            assert_eq!(file().to_bytes().unwrap(), first, "byte-identical files for identical contents");
        }
        let back = TensorFile::from_bytes(std::path::Path::new("mem"), &first).unwrap();
        assert_eq!(back.meta("lpnav.key3"), Some("value \"3\""));
        assert_eq!(back.tensors.len(), 2);
    }
}
