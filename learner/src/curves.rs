//! `scalars.csv` rows and the `curves.png` panel drawn from them.
use lpnav_plot::LinePlot;
use std::io::Write;
use std::path::Path;

/// Columns of `scalars.csv`, in order.
pub const COLUMNS: [&str; 16] = [
    "iteration",
    "env_steps",
    "wall_s",
    "env_steps_per_s",
    "mean_reward",
    "mean_episode_length",
    "policy_loss",
    "value_loss",
    "entropy",
    "approx_kl",
    "clip_fraction",
    "explained_variance",
    "learning_rate",
    "mean_policy_lag",
    "dropped_chunks",
    "track_goal_velocity",
];

/// Appends rows to the CSV, writing the header for a new file.
pub struct ScalarLog {
    file: std::fs::File,
    pub rows: Vec<[f64; 16]>,
}

impl ScalarLog {
    pub fn open(path: &Path, resume: bool) -> std::io::Result<Self> {
        let mut rows = vec![];
        if resume {
            if let Ok(text) = std::fs::read_to_string(path) {
                for line in text.lines().skip(1) {
                    let vals: Vec<f64> = line.split(',').filter_map(|v| v.parse().ok()).collect();
                    if let Ok(row) = <[f64; 16]>::try_from(vals) {
                        rows.push(row);
                    }
                }
            }
        }
        let fresh = !resume || !path.exists();
        let mut file = std::fs::OpenOptions::new().create(true).append(resume).write(true).truncate(!resume).open(path)?;
        if fresh {
            writeln!(file, "{}", COLUMNS.join(","))?;
        }
        Ok(Self { file, rows })
    }

    pub fn push(&mut self, row: [f64; 16]) -> std::io::Result<()> {
        let text: Vec<String> = row.iter().map(|v| format!("{v}")).collect();
        writeln!(self.file, "{}", text.join(","))?;
        self.file.flush()?;
        self.rows.push(row);
        Ok(())
    }

    /// Reward, episode length and tracking curves against iteration.
    pub fn save_png(&self, path: &Path) -> Result<(), lpnav_plot::PlotError> {
        let series = |col: usize| self.rows.iter().filter(|r| r[col].is_finite()).map(|r| [r[0], r[col]]).collect::<Vec<_>>();
        LinePlot::new("lpnav training")
            .x_label("iteration")
            .series("mean reward", series(4))
            .series("episode length / 100", series(5).into_iter().map(|[x, y]| [x, y / 100.0]).collect::<Vec<_>>())
            .series("goal-velocity tracking (sum per episode)", series(15))
            .save_png(path, 900, 500)
    }
}
