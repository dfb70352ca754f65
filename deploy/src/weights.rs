//! Loading the frozen backbone: a plain weights file (`lpnav-weights-v1`,
//! what PyTorch reads too) or a PPO checkpoint, refused with a clear error
//! when it was trained on another observation layout.
use lpnav_model::weights::{META_FORMAT, META_OBS_LAYOUT};
use lpnav_model::{backbone_layout_fingerprint, BackboneActorCritic, TensorFile};
use lpnav_sim::obs;
use std::path::{Path, PathBuf};
use tch::Device;

/// Why weights were refused.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    #[error("weights {source_name}: observation layout mismatch: {detail}\n  the runtime builds: {expected}\n  the weights expect: {found}")]
    LayoutMismatch { source_name: String, expected: String, found: String, detail: String },
    #[error("weights {path}: {reason}")]
    File { path: PathBuf, reason: String },
    #[error("weights {path}: {source}")]
    Model {
        path: PathBuf,
        #[source]
        source: lpnav_model::ModelError,
    },
}

/// The layout fingerprint the deploy runtime builds observations for.
pub fn runtime_layout() -> String {
    backbone_layout_fingerprint(&obs::backbone_actor().fingerprint(), &obs::backbone_critic().fingerprint())
}

/// Names the first term that differs between two layout fingerprints
/// (`name:v1:term=size,...|...`), so the error says what, not only that.
pub fn describe_mismatch(expected: &str, found: &str) -> String {
    let terms = |s: &str| -> Vec<String> {
        s.split('|').flat_map(|part| part.split(':').nth(2).unwrap_or("").split(',').map(str::to_string).collect::<Vec<_>>()).collect()
    };
    let (e, f) = (terms(expected), terms(found));
    for (i, (a, b)) in e.iter().zip(&f).enumerate() {
        if a != b {
            return format!("term {i} is `{b}` in the weights but `{a}` here");
        }
    }
    if e.len() != f.len() {
        return format!("the weights have {} terms, the runtime {}", f.len(), e.len());
    }
    "the layout names or versions differ".into()
}

/// Checks `found` against the runtime's layout.
pub fn check_layout(source_name: &str, found: &str) -> Result<(), WeightsError> {
    let expected = runtime_layout();
    if found != expected {
        return Err(WeightsError::LayoutMismatch {
            source_name: source_name.into(),
            detail: describe_mismatch(&expected, found),
            expected,
            found: found.into(),
        });
    }
    Ok(())
}

/// Loads the backbone from `path` (weights file or PPO checkpoint) on the
/// CPU; returns it with its version.
pub fn load_backbone(path: &Path) -> Result<(BackboneActorCritic, u64), WeightsError> {
    let model_err = |source| WeightsError::Model { path: path.into(), source };
    let file = TensorFile::read(path).map_err(model_err)?;
    let format = file.metadata.get(META_FORMAT).map(String::as_str).unwrap_or("");
    let file = if format == lpnav_ppo::CHECKPOINT_FORMAT {
        lpnav_ppo::policy_weights_from_checkpoint(path, "backbone")
            .map_err(|e| WeightsError::File { path: path.into(), reason: e.to_string() })?
    } else {
        file
    };
    let layout = file
        .metadata
        .get(META_OBS_LAYOUT)
        .ok_or_else(|| WeightsError::File { path: path.into(), reason: format!("no `{META_OBS_LAYOUT}` metadata") })?;
    check_layout(&path.display().to_string(), layout)?;
    let (net, info) = BackboneActorCritic::from_tensor_file(path, &file, Device::Cpu).map_err(model_err)?;
    Ok((net, info.version))
}
