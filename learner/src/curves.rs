//! `scalars.csv` rows and the `curves.png` panel drawn from them.
//!
//! One [`ScalarRow`] per PPO iteration, written and read by the `csv` crate
//! with serde: the header is the row's field names, so a new column is one
//! line in [`scalar_row!`]'s list (and its value where the learner fills the
//! row). A file written before a column existed still loads, with NaN in it.
use lpnav_plot::LinePlot;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Defines [`ScalarRow`] (all `f64`, NaN when unknown), [`COLUMNS`] and
/// [`N_COLUMNS`] from one list of fields, in file order.
macro_rules! scalar_row {
    ($($(#[doc = $doc:expr])* $name:ident,)+) => {
        /// One line of `scalars.csv`.
        #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
        pub struct ScalarRow {
            $($(#[doc = $doc])* #[serde(default = "unknown")] pub $name: f64,)+
        }

        /// Columns of `scalars.csv`, in order (the fields of [`ScalarRow`]).
        pub const COLUMNS: [&str; N_COLUMNS] = [$(stringify!($name),)+];

        /// How many fields [`ScalarRow`] has.
        pub const N_COLUMNS: usize = [$(stringify!($name),)+].len();

        impl ScalarRow {
            /// The values in [`COLUMNS`] order.
            pub fn values(&self) -> [f64; N_COLUMNS] {
                [$(self.$name,)+]
            }

            /// The value of the column named `name`.
            pub fn get(&self, name: &str) -> Option<&f64> {
                match name {
                    $(stringify!($name) => Some(&self.$name),)+
                    _ => None,
                }
            }
        }

        impl Default for ScalarRow {
            fn default() -> Self {
                Self { $($name: f64::NAN,)+ }
            }
        }
    };
}

/// A column a file does not have (written by an older version).
fn unknown() -> f64 {
    f64::NAN
}

scalar_row! {
    /// PPO iterations done (the policy version).
    iteration,
    env_steps,
    wall_s,
    env_steps_per_s,
    mean_reward,
    mean_episode_length,
    policy_loss,
    value_loss,
    entropy,
    approx_kl,
    clip_fraction,
    explained_variance,
    learning_rate,
    mean_policy_lag,
    dropped_chunks,
    track_goal_velocity,
    curriculum_v_max,
    actor_restarts,
    /// Gaussian KL of the first mini-batch before any step (~0 on-policy).
    kl_before_update,
    /// Gaussian KL after the first and the last epoch.
    kl_after_first_epoch,
    kl_after_last_epoch,
    /// Mean KL the adaptive schedule saw over the update's mini-batches.
    kl_schedule,
    /// KL from the policy at the update's start to its end (the update alone).
    kl_update,
    /// Action dimension with the largest share of the final KL, and its share.
    kl_top_dim,
    kl_top_dim_share,
    /// Share of the final KL from moved means (the rest: changed stds).
    kl_mean_share,
    /// Raw GAE advantages, the critic's values and the value targets.
    advantage_mean,
    advantage_std,
    value_mean,
    value_std,
    return_std,
    /// Global gradient norm before clipping, mean over the update's steps.
    grad_norm,
    /// CPU seconds of the learner so far (user + system; a resumed run
    /// continues the count of the rows before it), for curves against CPU
    /// time.
    learner_cpu_s,
    /// Mean and largest learning rate of the update's Adam steps (the
    /// adaptive schedule moves it every mini-batch; `learning_rate` is
    /// where it ended).
    learning_rate_step_mean,
    learning_rate_step_max,
    /// Adam steps the update ran: epochs x mini-batches, fewer when the KL
    /// stop (`[ppo] kl_stop_factor`) ended it early.
    mini_batch_steps,
    /// Episodes the actors finished during the iteration, and the shares of
    /// them that ended in a fall, a hard collision or at the goal (the rest
    /// timed out): with a teacher-driven share of obstacle layouts, episode
    /// length alone mixes walks cut short by the goal with falls.
    episodes_finished,
    fall_share,
    collision_share,
    goal_share,
    /// The same for the episodes on obstacle layouts alone (any family but
    /// flat: the paper's stage 2 share of an `[[env.mix]]`).
    obstacle_episodes_finished,
    obstacle_fall_share,
    obstacle_collision_share,
    obstacle_goal_share,
    /// Mean length (policy steps) and fall share of the episodes on flat
    /// ground alone: issue 13's stage (a) (>= 18 s of a 20 s episode) read
    /// without the obstacle share's collisions and goal arrivals.
    flat_mean_episode_length,
    flat_fall_share,
}

impl std::ops::Index<usize> for ScalarRow {
    type Output = f64;
    /// The value of column `i` of [`COLUMNS`] (panics past the last, as an
    /// array would).
    fn index(&self, i: usize) -> &f64 {
        self.get(COLUMNS[i]).unwrap_or_else(|| unreachable!("COLUMNS holds only ScalarRow's fields"))
    }
}

/// The header of a `scalars.csv`, if it has one.
fn header_of(path: &Path) -> Option<Vec<String>> {
    let mut reader = csv::Reader::from_path(path).ok()?;
    Some(reader.headers().ok()?.iter().map(str::to_string).collect())
}

/// The complete rows of a `scalars.csv` (none if it cannot be read; a row
/// that does not parse is skipped; columns the file lacks are NaN).
pub fn read_rows(path: &Path) -> Vec<ScalarRow> {
    let Ok(mut reader) = csv::Reader::from_path(path) else { return Vec::new() };
    reader.deserialize().filter_map(Result::ok).collect()
}

/// Appends rows to the CSV, writing the header for a new (or empty) file.
pub struct ScalarLog {
    writer: csv::Writer<std::fs::File>,
    pub rows: Vec<ScalarRow>,
}

impl ScalarLog {
    pub fn open(path: &Path, resume: bool) -> std::io::Result<Self> {
        let rows = if resume { read_rows(path) } else { vec![] };
        if resume && header_of(path).is_some_and(|h| h.iter().map(String::as_str).ne(COLUMNS)) {
            // Written by a build with other columns: rows appended under
            // that header would not read back. Rewrite it in today's
            // columns first (columns it lacked read as NaN).
            let mut w = csv::WriterBuilder::new().has_headers(false).from_writer(Vec::new());
            w.write_record(COLUMNS)?;
            for row in &rows {
                w.serialize(row)?;
            }
            let bytes = w.into_inner().map_err(|e| std::io::Error::other(e.to_string()))?;
            lpnav_model::weights::write_atomic(path, &bytes).map_err(|e| std::io::Error::other(e.to_string()))?;
        }
        let append = resume && path.metadata().is_ok_and(|m| m.len() > 0);
        let file = std::fs::OpenOptions::new().create(true).append(append).write(true).truncate(!append).open(path)?;
        let mut writer = csv::WriterBuilder::new().has_headers(false).from_writer(file);
        if !append {
            // The header now, not with the first row: a run stopped before
            // its first iteration still leaves a readable file.
            writer.write_record(COLUMNS)?;
            writer.flush()?;
        }
        Ok(Self { writer, rows })
    }

    pub fn push(&mut self, row: ScalarRow) -> std::io::Result<()> {
        self.writer.serialize(row)?;
        self.writer.flush()?;
        self.rows.push(row);
        Ok(())
    }

    /// One panel per curve (reward, episode length, goal-velocity tracking,
    /// env-steps/s, curriculum speed cap), stacked, against iteration.
    pub fn save_png(&self, path: &Path) -> Result<(), lpnav_plot::PlotError> {
        type Column = fn(&ScalarRow) -> f64;
        let series = |x: Column, y: Column| {
            self.rows.iter().filter(|r| x(r).is_finite() && y(r).is_finite()).map(|r| [x(r), y(r)]).collect::<Vec<_>>()
        };
        let iteration: Column = |r| r.iteration;
        // The episode length also against samples and learner CPU hours:
        // what a run costs, comparable across batch sizes and machines.
        let panels: [(&str, &str, Column, Column); 10] = [
            ("mean episode reward", "PPO iteration", iteration, |r| r.mean_reward),
            ("mean episode length (policy steps)", "PPO iteration", iteration, |r| r.mean_episode_length),
            ("mean episode length (policy steps)", "samples (millions)", |r| r.env_steps / 1e6, |r| r.mean_episode_length),
            ("mean episode length (policy steps)", "learner CPU hours", |r| r.learner_cpu_s / 3600.0, |r| r.mean_episode_length),
            ("track_goal_velocity per episode", "PPO iteration", iteration, |r| r.track_goal_velocity),
            ("env steps / s", "PPO iteration", iteration, |r| r.env_steps_per_s),
            ("velocity curriculum: commanded-speed cap (m/s)", "PPO iteration", iteration, |r| r.curriculum_v_max),
            ("flat-ground mean episode length (policy steps)", "PPO iteration", iteration, |r| r.flat_mean_episode_length),
            ("share of episodes ending in a fall", "PPO iteration", iteration, |r| r.fall_share),
            ("share of obstacle-layout episodes ending in a fall", "PPO iteration", iteration, |r| r.obstacle_fall_share),
        ];
        let (w, h) = (900u32, 260u32);
        let mut stacked = lpnav_plot::Canvas::new(w, h * panels.len() as u32, lpnav_plot::Rgba::WHITE);
        for (k, (title, x_label, x, y)) in panels.into_iter().enumerate() {
            let panel = LinePlot::new(title).x_label(x_label).series(title, series(x, y)).render(w, h);
            for (i, c) in panel.pixels().enumerate() {
                let (px, py) = (i as u32 % w, i as u32 / w);
                stacked.put_pixel(px as i64, (py + k as u32 * h) as i64, c);
            }
        }
        stacked.save_png(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(iteration: f64) -> ScalarRow {
        ScalarRow { iteration, env_steps: 384.0 * iteration, policy_loss: -0.01, mean_reward: 1.5, ..Default::default() }
    }

    #[test]
    fn the_header_is_the_row_struct_and_rows_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("scalars.csv");
        let mut log = ScalarLog::open(&path, false).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap().trim_end(), COLUMNS.join(","), "header before any row");
        log.push(row(1.0)).unwrap();
        log.push(row(2.0)).unwrap();
        drop(log);
        // Resume appends after the rows already there, without a second header.
        let mut resumed = ScalarLog::open(&path, true).unwrap();
        assert_eq!(resumed.rows.len(), 2);
        resumed.push(row(3.0)).unwrap();
        let back = read_rows(&path);
        assert_eq!(back.len(), 3);
        // NaN (no episode finished yet) survives; compare through the bits.
        for (got, want) in back.iter().zip([row(1.0), row(2.0), row(3.0)]) {
            assert_eq!(got.values().map(f64::to_bits), want.values().map(f64::to_bits));
        }
        assert_eq!(back[2][1], 3.0 * 384.0, "indexing follows COLUMNS");
        assert_eq!(back[2].get("policy_loss"), Some(&-0.01));
    }

    #[test]
    fn a_file_from_before_a_column_loads_with_nan_there() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("scalars.csv");
        let old: Vec<&str> = COLUMNS.iter().copied().filter(|c| *c != "actor_restarts").collect();
        let values: Vec<String> = (0..old.len()).map(|i| format!("{i}")).collect();
        let mut w = csv::WriterBuilder::new().flexible(true).from_path(&path).unwrap();
        w.write_record(&old).unwrap();
        w.write_record(&values).unwrap();
        w.write_record(["not", "a", "row"]).unwrap();
        w.flush().unwrap();
        let rows = read_rows(&path);
        assert_eq!(rows.len(), 1, "the malformed row is skipped");
        assert!(rows[0].actor_restarts.is_nan());
        assert_eq!(rows[0].curriculum_v_max, 16.0);
    }

    #[test]
    fn resuming_a_file_from_before_a_column_rewrites_it_so_new_rows_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("scalars.csv");
        let old: Vec<&str> = COLUMNS.iter().copied().filter(|c| !c.starts_with("learning_rate_step")).collect();
        let mut w = csv::WriterBuilder::new().from_path(&path).unwrap();
        w.write_record(&old).unwrap();
        for i in 1..=2 {
            w.write_record(old.iter().map(|c| if *c == "iteration" { format!("{i}") } else { "0.5".into() })).unwrap();
        }
        w.flush().unwrap();
        let mut log = ScalarLog::open(&path, true).unwrap();
        assert_eq!(log.rows.len(), 2);
        log.push(ScalarRow { learning_rate_step_max: 3e-4, ..row(3.0) }).unwrap();
        let back = read_rows(&path);
        assert_eq!(back.iter().map(|r| r.iteration).collect::<Vec<_>>(), [1.0, 2.0, 3.0], "no row lost");
        assert!(back[0].learning_rate_step_max.is_nan() && back[0].mean_reward == 0.5);
        assert_eq!(back[2].learning_rate_step_max, 3e-4);
    }
}
