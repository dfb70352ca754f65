//! `scalars.csv` rows and the `curves.png` panel drawn from them.
use lpnav_plot::LinePlot;
use std::io::Write;
use std::path::Path;

/// Columns of `scalars.csv`, in order.
pub const COLUMNS: [&str; N_COLUMNS] = [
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
    "curriculum_v_max",
];
pub const N_COLUMNS: usize = 17;

/// Appends rows to the CSV, writing the header for a new file.
pub struct ScalarLog {
    file: std::fs::File,
    pub rows: Vec<[f64; N_COLUMNS]>,
}

/// The complete rows of a `scalars.csv` (none if it cannot be read; rows of
/// another width, e.g. from an older version, are skipped).
pub fn read_rows(path: &Path) -> Vec<[f64; N_COLUMNS]> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    text.lines()
        .skip(1)
        .filter_map(|line| {
            let vals: Vec<f64> = line.split(',').filter_map(|v| v.parse().ok()).collect();
            <[f64; N_COLUMNS]>::try_from(vals).ok()
        })
        .collect()
}

impl ScalarLog {
    pub fn open(path: &Path, resume: bool) -> std::io::Result<Self> {
        let rows = if resume { read_rows(path) } else { vec![] };
        let fresh = !resume || !path.exists();
        let mut file = std::fs::OpenOptions::new().create(true).append(resume).write(true).truncate(!resume).open(path)?;
        if fresh {
            writeln!(file, "{}", COLUMNS.join(","))?;
        }
        Ok(Self { file, rows })
    }

    pub fn push(&mut self, row: [f64; N_COLUMNS]) -> std::io::Result<()> {
        let text: Vec<String> = row.iter().map(|v| format!("{v}")).collect();
        writeln!(self.file, "{}", text.join(","))?;
        self.file.flush()?;
        self.rows.push(row);
        Ok(())
    }

    /// One panel per curve (reward, episode length, goal-velocity tracking,
    /// env-steps/s, curriculum speed cap), stacked, against iteration.
    pub fn save_png(&self, path: &Path) -> Result<(), lpnav_plot::PlotError> {
        let series = |col: usize| self.rows.iter().filter(|r| r[col].is_finite()).map(|r| [r[0], r[col]]).collect::<Vec<_>>();
        let panels = [
            ("mean episode reward", 4usize),
            ("mean episode length (policy steps)", 5),
            ("track_goal_velocity per episode", 15),
            ("env steps / s", 3),
            ("velocity curriculum: commanded-speed cap (m/s)", 16),
        ];
        let (w, h) = (900u32, 260u32);
        let mut stacked = lpnav_plot::Canvas::new(w, h * panels.len() as u32, lpnav_plot::Rgba::WHITE);
        for (k, (title, col)) in panels.into_iter().enumerate() {
            let panel = LinePlot::new(title).x_label("PPO iteration").series(title, series(col)).render(w, h);
            for (i, c) in panel.pixels().enumerate() {
                let (x, y) = (i as u32 % w, i as u32 / w);
                stacked.put_pixel(x as i64, (y + k as u32 * h) as i64, c);
            }
        }
        stacked.save_png(path)
    }
}
