//! The files of one run: `runs/<name>/` holds the resolved config,
//! `scalars.csv`, `curves.png` and `checkpoints/`.
//!
//! A directory holds one run. A fresh run (no `--resume`) into a directory
//! that holds another run's checkpoints or scalars is refused
//! ([`RunDir::create_fresh`], what `lpnav learner` does), or goes to a new
//! dated directory beside it ([`RunDir::create_fresh_or_dated`], what
//! `lpnav train` does, as rsl_rl dates every run); a resumed run first drops
//! the `scalars.csv` rows written after its checkpoint
//! ([`RunDir::truncate_scalars_after`]), so iterations never repeat.
use std::path::{Path, PathBuf};

/// Why a run directory cannot take a fresh run.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    #[error(
        "run directory {dir} holds another run ({what}); a fresh run would mix its files with it. \
         Continue that run with --resume, give another --run-dir (or --name), or move the directory away"
    )]
    Occupied { dir: String, what: String },
    #[error("run directory {path}: {source}")]
    Io { path: String, source: std::io::Error },
}

/// A run's output directory.
#[derive(Debug, Clone)]
pub struct RunDir {
    pub root: PathBuf,
}

impl RunDir {
    /// Creates (or opens) the directory, whatever it holds: for `--resume`
    /// and for tools that read a run.
    pub fn create(root: &Path) -> std::io::Result<Self> {
        std::fs::create_dir_all(root.join("checkpoints"))?;
        Ok(Self { root: root.to_path_buf() })
    }

    /// What of another run the directory holds (checkpoints, scalars rows),
    /// or None when it is new or empty of runs (a resolved `config.toml`
    /// alone is no run: it is rewritten at every start).
    pub fn occupant(root: &Path) -> Option<String> {
        let dir = RunDir { root: root.to_path_buf() };
        let mut what = vec![];
        let checkpoints = dir.checkpoints();
        if let (Some((first, _)), Some((last, _))) = (checkpoints.first(), checkpoints.last()) {
            what.push(format!("{} checkpoints, ckpt-{first:06} to ckpt-{last:06}", checkpoints.len()));
        }
        let rows = std::fs::read_to_string(dir.scalars()).map(|t| t.lines().skip(1).filter(|l| !l.trim().is_empty()).count()).unwrap_or(0);
        if rows > 0 {
            what.push(format!("scalars.csv with {rows} rows"));
        }
        (!what.is_empty()).then(|| what.join(", "))
    }

    /// Creates the directory for a fresh run; refuses one that holds another run.
    pub fn create_fresh(root: &Path) -> Result<Self, RunDirError> {
        if let Some(what) = Self::occupant(root) {
            return Err(RunDirError::Occupied { dir: root.display().to_string(), what });
        }
        Self::create(root).map_err(|source| RunDirError::Io { path: root.display().to_string(), source })
    }

    /// Creates the directory for a fresh run; when `root` holds another run,
    /// a new directory `<root>-<UTC date>-<time>` beside it instead. Returns
    /// the directory and, when it moved, what `root` held.
    pub fn create_fresh_or_dated(root: &Path) -> Result<(Self, Option<String>), RunDirError> {
        let Some(what) = Self::occupant(root) else {
            return Ok((Self::create_fresh(root)?, None));
        };
        let stamp = utc_stamp(std::time::SystemTime::now());
        let name = root.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "run".into());
        for k in 0..1000 {
            let suffix = if k == 0 { String::new() } else { format!("-{k}") };
            let candidate = root.with_file_name(format!("{name}-{stamp}{suffix}"));
            if !candidate.exists() {
                return Ok((Self::create_fresh(&candidate)?, Some(what)));
            }
        }
        Err(RunDirError::Occupied { dir: root.display().to_string(), what: format!("{what}; and 1000 dated directories beside it exist") })
    }

    /// Drops the `scalars.csv` rows whose iteration is above `iteration` (a
    /// run resumed from that checkpoint would repeat them); returns how many.
    /// The file is rewritten atomically; a missing file is left missing.
    pub fn truncate_scalars_after(&self, iteration: u64) -> std::io::Result<usize> {
        let path = self.scalars();
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
            Err(e) => return Err(e),
        };
        // Raw records (any columns): the header, and rows whose first field
        // is an iteration not past the checkpoint; a row whose first field
        // does not parse is kept as it was.
        let mut reader = csv::ReaderBuilder::new().has_headers(false).flexible(true).from_reader(text.as_bytes());
        let mut writer = csv::WriterBuilder::new().flexible(true).from_writer(Vec::with_capacity(text.len()));
        let mut dropped = 0;
        for (i, record) in reader.records().enumerate() {
            let record = record.map_err(std::io::Error::other)?;
            let past = i > 0
                && record.get(0).and_then(|v| v.trim().parse::<f64>().ok()).is_some_and(|it| it > iteration as f64);
            if past {
                dropped += 1;
            } else {
                writer.write_record(&record).map_err(std::io::Error::other)?;
            }
        }
        if dropped > 0 {
            let kept = writer.into_inner().map_err(|e| std::io::Error::other(e.to_string()))?;
            lpnav_model::weights::write_atomic(&path, &kept).map_err(std::io::Error::other)?;
        }
        Ok(dropped)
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
        self.checkpoints().pop()
    }

    /// Every checkpoint, by iteration.
    pub fn checkpoints(&self) -> Vec<(u64, PathBuf)> {
        let Ok(entries) = std::fs::read_dir(self.root.join("checkpoints")) else { return vec![] };
        let mut all: Vec<(u64, PathBuf)> = entries
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                let it = name.strip_prefix("ckpt-")?.strip_suffix(".safetensors")?.parse().ok()?;
                Some((it, e.path()))
            })
            .collect();
        all.sort();
        all
    }
}

/// `YYYYMMDD-HHMMSS` in UTC.
fn utc_stamp(t: std::time::SystemTime) -> String {
    let secs = t.duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}{month:02}{day:02}-{:02}{:02}{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_stamps_are_calendar_dates() {
        let at = |s: u64| utc_stamp(std::time::UNIX_EPOCH + std::time::Duration::from_secs(s));
        assert_eq!(at(0), "19700101-000000");
        assert_eq!(at(951_782_400), "20000229-000000", "leap day");
        assert_eq!(at(1_797_500_125), "20261217-093525");
    }

    #[test]
    fn a_directory_holding_a_run_is_refused_or_dated_and_resume_truncates() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().join("smoke");
        // New, and a config alone: free.
        let dir = RunDir::create_fresh(&root).expect("new directory");
        std::fs::write(dir.config(), "x = 1\n").unwrap();
        assert!(RunDir::occupant(&root).is_none());
        // Another run's rows and checkpoints: refused, naming them.
        std::fs::write(dir.scalars(), "iteration,a\n1,0.5\n2,0.5\n3,0.5\n4,0.5\n").unwrap();
        std::fs::write(dir.checkpoint(2), b"ckpt").unwrap();
        std::fs::write(dir.checkpoint(200), b"ckpt").unwrap();
        let e = RunDir::create_fresh(&root).unwrap_err().to_string();
        assert!(e.contains("holds another run") && e.contains("ckpt-000002 to ckpt-000200") && e.contains("4 rows"), "{e}");
        assert!(e.contains("--resume"), "{e}");
        // Or a dated directory beside it, twice without collisions.
        let (moved, why) = RunDir::create_fresh_or_dated(&root).unwrap();
        assert_ne!(moved.root, root);
        assert!(moved.root.file_name().unwrap().to_string_lossy().starts_with("smoke-20"), "{}", moved.root.display());
        assert!(why.unwrap().contains("2 checkpoints"));
        std::fs::write(moved.checkpoint(1), b"ckpt").unwrap();
        let (again, _) = RunDir::create_fresh_or_dated(&root).unwrap();
        assert!(again.root != moved.root && again.root != root);
        // Resuming from ckpt 2 drops rows 3 and 4.
        assert_eq!(dir.truncate_scalars_after(2).unwrap(), 2);
        assert_eq!(std::fs::read_to_string(dir.scalars()).unwrap(), "iteration,a\n1,0.5\n2,0.5\n");
        assert_eq!(dir.truncate_scalars_after(2).unwrap(), 0);
        assert_eq!(moved.truncate_scalars_after(0).unwrap(), 0, "no scalars.csv yet");
    }
}
