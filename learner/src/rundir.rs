//! The files of one run: `runs/<name>/` holds the resolved config,
//! `scalars.csv`, `curves.png` and `checkpoints/`.
use std::io::Write;
use std::path::{Path, PathBuf};

/// A run's output directory.
#[derive(Debug, Clone)]
pub struct RunDir {
    pub root: PathBuf,
}

impl RunDir {
    pub fn create(root: &Path) -> std::io::Result<Self> {
        std::fs::create_dir_all(root.join("checkpoints"))?;
        Ok(Self { root: root.to_path_buf() })
    }
    pub fn config(&self) -> PathBuf {
        self.root.join("config.toml")
    }
    pub fn scalars(&self) -> PathBuf {
        self.root.join("scalars.csv")
    }
    pub fn curves(&self) -> PathBuf {
        self.root.join("curves.png")
    }
    pub fn checkpoint(&self, iteration: u64) -> PathBuf {
        self.root.join("checkpoints").join(format!("ckpt-{iteration:06}.safetensors"))
    }
    /// The newest checkpoint, by iteration number in the file name.
    pub fn latest_checkpoint(&self) -> Option<(u64, PathBuf)> {
        std::fs::read_dir(self.root.join("checkpoints"))
            .ok()?
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                let it = name.strip_prefix("ckpt-")?.strip_suffix(".safetensors")?.parse().ok()?;
                Some((it, e.path()))
            })
            .max_by_key(|(it, _)| *it)
    }
    /// Writes `text` atomically (temp file + rename).
    pub fn write_atomic(path: &Path, text: &str) -> std::io::Result<()> {
        let tmp = path.with_extension("tmp");
        {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(text.as_bytes())?;
            f.sync_all()?;
        }
        std::fs::rename(tmp, path)
    }
}
