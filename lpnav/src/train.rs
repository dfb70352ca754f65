//! `lpnav train`, `lpnav learner`, `lpnav actor`: distributed PPO of the
//! locomotion backbone.
//!
//! One TOML file configures a run (`configs/train/*.toml`); every section
//! has serde defaults that match the paper. `lpnav train` resolves it,
//! writes it to `runs/<name>/config.toml`, and starts one learner and K
//! actor processes of this same binary on the default local Zenoh peer
//! network (loopback only, nothing to start; the hub port 7448 is shared
//! with every other default lpnav process, so `lpnav telemetry` sees the
//! actors). `lpnav learner` / `lpnav actor` are
//! the same processes for multi-machine runs.
use anyhow::{Context, Result};
use lpnav_actor::{run_actor, ActorConfig};
use lpnav_bus::{Bus, BusConfig, LOCAL_HUB_ENDPOINT};
use lpnav_learner::{run_learner, LearnerConfig, RunDir};
use lpnav_model::{backbone_layout_fingerprint, BackboneConfig};
use lpnav_ppo::PpoConfig;
use lpnav_sim::env::EnvConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The `[run]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunSection {
    /// Run id: names `runs/<name>/` and the Zenoh key space `lpnav/<name>/...`.
    pub name: String,
    /// Actor processes `lpnav train` starts on this machine.
    pub actors: usize,
    /// Parent directory of run directories.
    pub runs_dir: PathBuf,
    /// Restarts of one actor in a row before `lpnav train` gives it up
    /// (when every actor is given up the run stops with a final checkpoint).
    /// 5: a crash that repeats five times with backoff is not transient.
    pub max_actor_restarts: u32,
    /// Wait before restarting a dead actor, s, doubled for each further
    /// restart in a row up to `restart_backoff_max_s`. 1 s: a crashed
    /// actor's port and shared memory are free again by then.
    pub restart_backoff_s: f64,
    /// Longest wait between restarts of one actor, s.
    pub restart_backoff_max_s: f64,
    /// An actor that ran this long before dying counts as healthy: its
    /// restarts in a row start again from zero, s.
    pub actor_healthy_after_s: f64,
    /// How long a stop (Ctrl-C, the run's end, no actor left) waits for the
    /// learner's final checkpoint before killing it, s. 300: a flat_g1
    /// update plus checkpoint takes tens of seconds on a loaded 2-core host,
    /// and a second Ctrl-C stops the wait at once.
    pub learner_stop_timeout_s: f64,
}

impl Default for RunSection {
    fn default() -> Self {
        Self {
            name: "smoke".into(),
            actors: 1,
            runs_dir: "runs".into(),
            max_actor_restarts: 5,
            restart_backoff_s: 1.0,
            restart_backoff_max_s: 30.0,
            actor_healthy_after_s: 60.0,
            learner_stop_timeout_s: 300.0,
        }
    }
}

impl RunSection {
    /// The supervisor's waits become `Duration`s, which panic on NaN and
    /// negative seconds: each is checked here and named.
    pub fn validate(&self) -> Result<()> {
        let day = f64::from(lpnav_actor::MAX_TIMEOUT_S);
        for (field, seconds, zero_allowed) in [
            ("restart_backoff_s", self.restart_backoff_s, true),
            ("restart_backoff_max_s", self.restart_backoff_max_s, true),
            ("actor_healthy_after_s", self.actor_healthy_after_s, true),
            ("learner_stop_timeout_s", self.learner_stop_timeout_s, false),
        ] {
            let least_ok = if zero_allowed { seconds >= 0.0 } else { seconds > 0.0 };
            anyhow::ensure!(
                seconds.is_finite() && least_ok && seconds <= day,
                "`[run] {field}` = {seconds} s: must be a finite number of seconds, {} and at most {day} (a day)",
                if zero_allowed { "0 or more" } else { "above 0" }
            );
        }
        anyhow::ensure!(
            self.restart_backoff_max_s >= self.restart_backoff_s,
            "`[run] restart_backoff_max_s` = {} s is below `restart_backoff_s` = {} s",
            self.restart_backoff_max_s,
            self.restart_backoff_s
        );
        Ok(())
    }
}

/// A whole training config file.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainFile {
    pub run: RunSection,
    pub env: EnvConfig,
    pub actor: ActorConfig,
    pub model: BackboneConfig,
    pub ppo: PpoConfig,
    pub learner: LearnerConfig,
}

impl TrainFile {
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading config {}", path.display()))?;
        let mut f: TrainFile = toml::from_str(&text).with_context(|| format!("config {} is invalid", path.display()))?;
        f.resolve();
        f.validate().with_context(|| format!("config {} is invalid", path.display()))?;
        Ok(f)
    }
    /// Refuses settings no process of the run can use; the error names the
    /// section and field.
    pub fn validate(&self) -> Result<()> {
        lpnav_proto::keys::segment("run id", &self.run.name).context("`[run] name`")?;
        anyhow::ensure!(self.run.actors <= 1024, "`[run] actors` = {}: at most 1024 actor processes", self.run.actors);
        self.run.validate()?;
        self.env.randomization.validate("env.randomization").map_err(anyhow::Error::msg)?;
        self.env.validate_mix().map_err(anyhow::Error::msg)?;
        self.actor.validate()?;
        self.learner.validate()?;
        self.ppo.validate().context("`[ppo]`")?;
        Ok(())
    }
    /// Fills what follows from other fields: the observation-layout fingerprint.
    pub fn resolve(&mut self) {
        self.model.obs_layout = backbone_layout_fingerprint(
            &lpnav_sim::obs::backbone_actor().fingerprint(),
            &lpnav_sim::obs::backbone_critic().fingerprint(),
        );
        self.ppo.steps_per_env = self.actor.steps_per_chunk;
    }
    pub fn to_toml(&self) -> Result<String> {
        Ok(toml::to_string_pretty(self)?)
    }
}

/// Network options shared by `lpnav learner` and `lpnav actor`.
#[derive(clap::Args, Clone)]
pub struct NetArgs {
    /// Zenoh endpoint to listen on (learner), e.g. tcp/0.0.0.0:7450.
    /// Default: the single-machine hub topology of configs/zenoh/local.json5.
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to (a learner or a zenohd router).
    /// Default: the local hub tcp/127.0.0.1:7448.
    #[arg(long)]
    connect: Vec<String>,
    /// Connect as a Zenoh client of a router rather than as a peer.
    #[arg(long)]
    client: bool,
    /// A zenoh json5 config file (overrides the endpoint flags' defaults).
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
}

impl NetArgs {
    fn bus(&self, run: &str) -> BusConfig {
        let mut cfg = if self.client {
            BusConfig::client_of(run, self.connect.first().map(String::as_str).unwrap_or("tcp/127.0.0.1:7447"))
        } else {
            // Flags given replace that side of the default topology only.
            let mut cfg = BusConfig::local(run);
            if !self.listen.is_empty() {
                cfg = cfg.with_listen(self.listen.iter().map(String::as_str));
            }
            if !self.connect.is_empty() {
                cfg = cfg.with_connect(self.connect.iter().map(String::as_str));
            }
            cfg
        };
        if let Some(p) = &self.zenoh_config {
            cfg = cfg.with_config_file(p.clone());
        }
        cfg
    }
}

#[derive(clap::Args)]
pub struct TrainArgs {
    /// Training config (TOML).
    #[arg(long, default_value = "configs/train/smoke.toml")]
    config: PathBuf,
    /// Run name (overrides `[run] name`).
    #[arg(long)]
    name: Option<String>,
    /// Actor processes (overrides `[run] actors`).
    #[arg(long)]
    actors: Option<usize>,
    /// Iterations (overrides `[learner] iterations`).
    #[arg(long)]
    iterations: Option<u64>,
    /// Continue from the run's newest checkpoint, at the same iteration.
    #[arg(long)]
    resume: bool,
}

#[derive(clap::Args)]
pub struct LearnerArgs {
    #[arg(long)]
    config: PathBuf,
    /// Run directory (default: `<runs_dir>/<name>`).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    #[arg(long)]
    resume: bool,
    #[arg(long)]
    iterations: Option<u64>,
    /// `cpu` or `cuda` (overrides `[learner] device`).
    #[arg(long)]
    device: Option<String>,
    #[command(flatten)]
    net: NetArgs,
}

#[derive(clap::Args)]
pub struct ActorArgs {
    #[arg(long)]
    config: PathBuf,
    /// This actor's id (letters, digits, '-', '_', '.').
    #[arg(long, default_value = "actor-0")]
    actor_id: String,
    /// Env seed offset, so actors roll out different episodes.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    net: NetArgs,
}

fn stop_flag() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst)).context("installing the Ctrl-C handler")?;
    Ok(stop)
}

pub fn learner(args: LearnerArgs) -> Result<()> {
    let mut file = TrainFile::load(&args.config)?;
    if let Some(n) = args.iterations {
        file.learner.iterations = n;
    }
    if let Some(d) = &args.device {
        file.learner.device = d.clone();
    }
    file.learner.progress = file.learner.progress && std::io::IsTerminal::is_terminal(&std::io::stderr());
    let root = args.run_dir.clone().unwrap_or_else(|| file.run.runs_dir.join(&file.run.name));
    // A fresh run never writes into another run's directory.
    let dir = if args.resume {
        RunDir::create(&root).with_context(|| format!("opening the run directory {}", root.display()))?
    } else {
        RunDir::create_fresh(&root)?
    };
    std::fs::write(dir.config(), file.to_toml()?).context("writing the resolved config")?;
    let stop = stop_flag()?;
    let bus = Bus::open(&args.net.bus(&file.run.name).with_sender("learner")).context("opening the Zenoh session")?;
    eprintln!("learner: run `{}`, {}, writing {}", file.run.name, bus.config().describe(), dir.root.display());
    let curriculum = &file.env.nav.command.curriculum;
    let mirror = if file.ppo.symmetry_augmentation {
        let tables = lpnav_sim::symmetry::ObsMirror::of_env(&file.env).map_err(|e| anyhow::anyhow!("[ppo] symmetry_augmentation: {e}"))?;
        let dims = lpnav_model::PolicyDims { obs: tables.actor.len(), critic_obs: tables.critic.len(), action: tables.action.len() };
        fn table(t: &lpnav_sim::symmetry::SignedPermutation) -> (&[usize], &[f32]) {
            (t.source.as_slice(), t.sign.as_slice())
        }
        eprintln!("learner: symmetry augmentation on: every sample is trained on with its left-right mirror image");
        Some(lpnav_ppo::Mirror::new(table(&tables.actor), table(&tables.critic), table(&tables.action), dims)?)
    } else {
        None
    };
    let s = run_learner(&bus, &dir, &file.learner, &file.ppo, &file.model, curriculum, mirror, args.resume, &stop)?;
    println!("lpnav learner: {} iterations ({}..{}) in {:.1} s", s.iterations, s.first_iteration, s.first_iteration + s.iterations, s.wall_s);
    println!("  env steps       {} ({:.0}/s), episodes {}", s.env_steps, s.env_steps as f64 / s.wall_s.max(1e-9), s.episodes);
    let names = |set: &std::collections::BTreeSet<String>| if set.is_empty() { "none".to_string() } else { set.iter().cloned().collect::<Vec<_>>().join(", ") };
    println!("  actors seen     {}; live at the end: {}; restarts seen {}", names(&s.actors_seen), names(&s.actors_live), s.actor_restarts);
    for (id, a) in &s.by_actor {
        println!(
            "  actor {id:<10} {} chunks, {} env steps ({:.0}/s), mean policy lag {:.2}, {} dropped for lag",
            a.chunks,
            a.samples,
            a.samples as f64 / s.wall_s.max(1e-9),
            a.mean_lag(),
            a.dropped_chunks
        );
    }
    println!(
        "  chunks lost     {} in transit (sequence gaps), {} undecodable skipped",
        s.traj_stream.missing,
        s.traj_stream.total_decode_errors()
    );
    let levels = &curriculum.levels_mps;
    println!(
        "  curriculum      level {} of {} (v_max {} m/s), {} episodes at it, tracking score {:.3}",
        s.curriculum.level,
        levels.len(),
        levels.get(s.curriculum.level).copied().unwrap_or(f32::NAN),
        s.curriculum.episodes_at_level,
        s.curriculum.score_average
    );
    if let Some(u) = &s.last_stats {
        println!(
            "  last update     policy {:.4} value {:.4} entropy {:.3} kl {:.4} clip {:.3} ev {:.3} lr {:.2e} ({:.0} samples/s)",
            u.policy_loss, u.value_loss, u.entropy, u.approx_kl, u.clip_fraction, u.explained_variance, u.learning_rate, u.samples_per_second
        );
    }
    println!("  policy lag (learner version - behaviour version), per sample:\n{}", s.lag.render());
    match &s.final_checkpoint {
        Some(p) => println!("  checkpoint      {} (written by this run)", p.display()),
        None => println!("  checkpoint      none written by this run"),
    }
    println!("  scalars         {}\n  curves          {}", dir.scalars().display(), dir.curves().display());
    close_bus(bus, "learner");
    Ok(())
}

/// Closes the session within the bus's bound. Dropping it instead blocks in
/// Zenoh's own close for up to 10 s while peers are connected: a learner
/// that had finished then held `lpnav train` for 10 s, and an actor was
/// killed by the supervisor's stop timeout.
fn close_bus(bus: Bus, who: &str) {
    if let Err(e) = bus.close() {
        eprintln!("{who}: {e}");
    }
}

pub fn actor(args: ActorArgs) -> Result<()> {
    let mut file = TrainFile::load(&args.config)?;
    file.env.seed = file.env.seed.wrapping_add(args.seed.wrapping_mul(7919));
    let stop = stop_flag()?;
    let bus = Bus::open(&args.net.bus(&file.run.name).with_sender(&args.actor_id)).context("opening the Zenoh session")?;
    let s = run_actor(&bus, &args.actor_id, &file.env, &file.actor, &file.model, &stop)?;
    eprintln!(
        "actor {}: {} chunks, {} env steps, {} episodes, weights v{} ({} updates, {} by query, {} refused), curriculum v_max {} m/s ({} updates, {} refused)",
        args.actor_id,
        s.chunks,
        s.env_steps,
        s.episodes,
        s.weights_version,
        s.weights_updates,
        s.weights_refetched,
        s.rejected_weights,
        s.curriculum_v_max,
        s.curriculum_updates,
        s.rejected_curriculum
    );
    close_bus(bus, &format!("actor {}", args.actor_id));
    Ok(())
}

pub fn train(args: TrainArgs) -> Result<()> {
    let mut file = TrainFile::load(&args.config)?;
    if let Some(n) = &args.name {
        file.run.name = n.clone();
    }
    if let Some(k) = args.actors {
        file.run.actors = k;
    }
    if let Some(i) = args.iterations {
        file.learner.iterations = i;
    }
    if file.learner.torch_threads == 0 {
        file.learner.torch_threads = lpnav_learner::auto_learner_threads(
            lpnav_learner::machine_cores(),
            file.run.actors,
            file.actor.wait_for_weights,
        );
    }
    let root = file.run.runs_dir.join(&file.run.name);
    let dir = if args.resume {
        RunDir::create(&root).with_context(|| format!("opening the run directory {}", root.display()))?
    } else {
        let (dir, moved) = RunDir::create_fresh_or_dated(&root)?;
        if let Some(what) = moved {
            println!("lpnav train: {} holds another run ({what}); this run writes to {} (--resume continues that one)", root.display(), dir.root.display());
        }
        dir
    };
    let resolved = dir.config();
    std::fs::write(&resolved, file.to_toml()?).context("writing the resolved config")?;
    let presses = crate::supervise::interrupts()?;
    println!(
        "lpnav train: run `{}`: 1 learner + {} actor processes x {} envs on the local hub {} (local Zenoh peers, no router)",
        file.run.name, file.run.actors, file.actor.num_envs, LOCAL_HUB_ENDPOINT
    );
    let cfg = resolved.display().to_string();
    let mut learner_args = vec!["learner".into(), "--config".into(), cfg.clone(), "--run-dir".into(), dir.root.display().to_string()];
    if args.resume {
        learner_args.push("--resume".into());
    }
    let actor_args = |i: usize, restarts: u32| -> Vec<String> {
        vec![
            "actor".into(),
            "--config".into(),
            cfg.clone(),
            "--actor-id".into(),
            format!("actor-{i}"),
            "--seed".into(),
            // A restarted actor rolls out other episodes than its first life.
            (i as u64 + 1000 * restarts as u64).to_string(),
        ]
    };
    // Dropping `procs` stops every child: a failed start of actor k (or any
    // error below) leaves neither the learner nor actors 0..k-1 running.
    let mut procs = crate::supervise::Children::new(std::env::current_exe().context("locating the lpnav binary")?);
    procs.spawn("learner", &learner_args)?;
    for i in 0..file.run.actors {
        procs
            .spawn(&format!("actor-{i}"), &actor_args(i, 0))
            .with_context(|| format!("the learner and the {i} actors already started were stopped"))?;
    }
    let policy = crate::supervise::Policy {
        max_restarts: file.run.max_actor_restarts,
        backoff_s: file.run.restart_backoff_s,
        backoff_max_s: file.run.restart_backoff_max_s,
        healthy_after_s: file.run.actor_healthy_after_s,
        learner_stop_timeout_s: file.run.learner_stop_timeout_s,
        actor_stop_timeout_s: 5.0,
    };
    let report = crate::supervise::supervise(&mut procs, &policy, file.run.actors, &actor_args, &presses)?;
    print!("{}", report.render());
    if report.all_actors_lost {
        return Err(crate::supervise::all_lost_error(&report, dir.latest_checkpoint().map(|(_, p)| p).as_deref()));
    }
    crate::supervise::check_learner(&report)
}
