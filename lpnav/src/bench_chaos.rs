//! `lpnav bench chaos`: training through a real zenohd router while things
//! die. One learner and two actor processes, every one a client of the
//! router (as on a cluster, here on loopback); every `--kill-every` seconds an
//! actor is killed (SIGKILL, the two in turn) and started again, and half-way
//! the router is killed and started again. At the end: iterations done, the
//! longest stall between two iterations, chunks lost in transit (the
//! learner's count of sequence gaps), and whether every checkpoint written
//! loads into a fresh PPO learner (the `--resume` path).
use crate::train::TrainFile;
use anyhow::{bail, Context, Result};
use lpnav_model::BackboneActorCritic;
use lpnav_ppo::Ppo;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Settings of one chaos run.
pub struct ChaosOptions {
    pub config: PathBuf,
    /// Wall seconds of the run.
    pub duration_s: f64,
    /// Seconds between actor kills.
    pub kill_every_s: f64,
    /// The zenohd binary (scripts/setup.sh puts one in .deps/zenohd/bin).
    pub zenohd: PathBuf,
}

/// What a chaos run measured.
#[derive(Debug, Clone, Default)]
pub struct ChaosReport {
    pub wall_s: f64,
    pub iterations: usize,
    pub actor_kills: usize,
    pub router_restarts: usize,
    pub longest_stall_s: f64,
    /// Seconds from the router's restart to the next PPO iteration.
    pub router_recovery_s: Option<f64>,
    pub chunks_lost: Option<u64>,
    pub checkpoints: usize,
    pub checkpoints_loaded: usize,
    /// Checkpoints that did not load, with the reason.
    pub bad_checkpoints: Vec<String>,
}

/// A child process that is killed (SIGKILL) and reaped when dropped, so
/// that a run ending early on an error leaves no actor or router behind.
struct KillOnDrop(Child);

impl std::ops::Deref for KillOnDrop {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.0
    }
}

impl std::ops::DerefMut for KillOnDrop {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.0
    }
}

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        kill9(&mut self.0);
    }
}

fn start(cmd: &mut Command, log: &Path) -> Result<KillOnDrop> {
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .with_context(|| format!("opening {}", log.display()))?;
    cmd.stdin(Stdio::null())
        .stdout(file.try_clone()?)
        .stderr(file)
        .spawn()
        .map(KillOnDrop)
        .with_context(|| format!("starting {cmd:?}"))
}

fn kill9(child: &mut Child) {
    let _ = child.kill();
    let _ = child.wait();
}

fn sigint(child: &Child) {
    // SAFETY: kill(2) on a child we spawned and have not reaped.
    unsafe {
        libc::kill(child.id() as i32, libc::SIGINT);
    }
}

/// Waits up to `timeout` for `child` to exit; kills it after that.
fn reap(child: &mut Child, timeout: Duration) {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    kill9(child);
}

/// The wall-time column of the learner's scalars.csv.
fn wall_times(run_dir: &Path) -> Vec<f64> {
    lpnav_learner::curves::read_rows(&run_dir.join("scalars.csv"))
        .iter()
        .map(|r| r.wall_s)
        .collect()
}

/// Runs the chaos scenario and reports what happened.
pub fn run_chaos(opts: &ChaosOptions, scratch: &Path) -> Result<ChaosReport> {
    if !opts.zenohd.is_file() {
        bail!(
            "{} is missing: run scripts/setup.sh (it installs zenohd 1.10.2) or pass --zenohd",
            opts.zenohd.display()
        );
    }
    let mut file = TrainFile::load(&opts.config)?;
    file.run.name = "chaos".into();
    // Short waits so that a killed actor costs one batch timeout, not the default 30 s.
    file.learner.batch_timeout_s = file.learner.batch_timeout_s.min(5.0);
    file.learner.progress = false;
    // Train until the chaos run ends, whatever the config's own budget.
    file.learner.iterations = 0;
    file.actor.weights_wait_s = file.actor.weights_wait_s.min(3.0);
    let config = scratch.join("chaos.toml");
    std::fs::write(&config, file.to_toml()?).context("writing the chaos config")?;
    let run_dir = scratch.join("run");
    let exe = std::env::current_exe().context("locating the lpnav binary")?;
    let port = lpnav_bus::free_loopback_endpoint()?;
    let port = port.rsplit(':').next().unwrap_or("7447").to_string();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let root = std::env::current_dir()?;
    let router_cfg = root.join("configs/zenoh/router.json5");
    let client_cfg = root.join("configs/zenoh/client.json5");
    let router = |log: &Path| -> Result<KillOnDrop> {
        start(
            Command::new(&opts.zenohd)
                .arg("-c")
                .arg(&router_cfg)
                .arg("--cfg")
                .arg(format!("listen/endpoints:[\"{endpoint}\"]")),
            log,
        )
    };
    let client = |role: &[String]| -> Command {
        let mut c = Command::new(&exe);
        c.args(role)
            .arg("--client")
            .arg("--connect")
            .arg(&endpoint)
            .arg("--zenoh-config")
            .arg(&client_cfg);
        c
    };
    let actor_args = |i: usize| -> Vec<String> {
        vec![
            "actor".to_string(),
            "--config".to_string(),
            config.display().to_string(),
            "--actor-id".to_string(),
            format!("actor-{i}"),
            "--seed".to_string(),
            i.to_string(),
        ]
    };
    let logs = scratch.join("logs");
    std::fs::create_dir_all(&logs)?;
    let mut report = ChaosReport::default();
    let mut zenohd = router(&logs.join("zenohd.log"))?;
    std::thread::sleep(Duration::from_millis(500));
    let learner_args: Vec<String> = vec![
        "learner".to_string(),
        "--config".to_string(),
        config.display().to_string(),
        "--run-dir".to_string(),
        run_dir.display().to_string(),
    ];
    let mut learner = start(&mut client(&learner_args), &logs.join("learner.log"))?;
    let mut actors: Vec<KillOnDrop> = (0..2)
        .map(|i| {
            start(
                &mut client(&actor_args(i)),
                &logs.join(format!("actor-{i}.log")),
            )
        })
        .collect::<Result<_>>()?;
    // The clock starts at the first iteration: start-up is not chaos.
    let wait_first = Instant::now();
    while wall_times(&run_dir).is_empty() {
        if wait_first.elapsed() > Duration::from_secs(600) {
            bail!(
                "no first iteration within 600 s; logs in {}",
                logs.display()
            );
        }
        if let Some(s) = learner.try_wait()? {
            bail!(
                "the learner exited ({s}) before its first iteration; see {}",
                logs.join("learner.log").display()
            );
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let started = Instant::now();
    let mut next_kill = opts.kill_every_s;
    let mut router_restarted_at: Option<(Instant, usize)> = None;
    let half = opts.duration_s / 2.0;
    while started.elapsed().as_secs_f64() < opts.duration_s {
        let t = started.elapsed().as_secs_f64();
        if let Some(s) = learner.try_wait()? {
            bail!(
                "the learner died ({s}); see {}",
                logs.join("learner.log").display()
            );
        }
        if t >= next_kill {
            let i = report.actor_kills % actors.len();
            kill9(&mut actors[i]);
            actors[i] = start(
                &mut client(&actor_args(i)),
                &logs.join(format!("actor-{i}.log")),
            )?;
            report.actor_kills += 1;
            next_kill += opts.kill_every_s;
        }
        if report.router_restarts == 0 && t >= half {
            kill9(&mut zenohd);
            zenohd = router(&logs.join("zenohd.log"))?;
            report.router_restarts += 1;
            router_restarted_at = Some((Instant::now(), wall_times(&run_dir).len()));
        }
        if let (Some((at, rows)), None) = (router_restarted_at, report.router_recovery_s) {
            if wall_times(&run_dir).len() > rows {
                report.router_recovery_s = Some(at.elapsed().as_secs_f64());
            }
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    report.wall_s = started.elapsed().as_secs_f64();
    sigint(&learner);
    reap(&mut learner, Duration::from_secs(60));
    for a in &mut actors {
        sigint(a);
        reap(a, Duration::from_secs(10));
    }
    kill9(&mut zenohd);
    let learner_log = std::fs::read_to_string(logs.join("learner.log")).unwrap_or_default();
    report.chunks_lost = learner_log
        .rsplit("chunks lost")
        .next()
        .filter(|_| learner_log.contains("chunks lost"))
        .and_then(|t| {
            t.trim_start()
                .chars()
                .take_while(char::is_ascii_digit)
                .collect::<String>()
                .parse()
                .ok()
        });
    let times = wall_times(&run_dir);
    report.iterations = times.len();
    report.longest_stall_s = times.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
    // Every checkpoint through the --resume path: a fresh learner loads it.
    let mut checkpoints: Vec<PathBuf> = std::fs::read_dir(run_dir.join("checkpoints"))
        .map(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
                .collect()
        })
        .unwrap_or_default();
    checkpoints.sort();
    report.checkpoints = checkpoints.len();
    for path in &checkpoints {
        let loaded = BackboneActorCritic::new(file.model.clone(), tch::Device::Cpu)
            .map_err(anyhow::Error::from)
            .and_then(|m| Ppo::new(m, file.ppo.clone()).map_err(anyhow::Error::from))
            .and_then(|mut p| {
                p.load_checkpoint(path)
                    .map(|_| ())
                    .map_err(anyhow::Error::from)
            });
        match loaded {
            Ok(()) => report.checkpoints_loaded += 1,
            Err(e) => report
                .bad_checkpoints
                .push(format!("{}: {e}", path.display())),
        }
    }
    Ok(report)
}

/// The report as the table `lpnav bench chaos` prints.
pub fn format_report(r: &ChaosReport) -> String {
    let mut s = String::new();
    s.push_str("| measure | value |\n|---|---|\n");
    s.push_str(&format!(
        "| wall time after the first iteration | {:.0} s |\n",
        r.wall_s
    ));
    s.push_str(&format!("| PPO iterations done | {} |\n", r.iterations));
    s.push_str(&format!(
        "| actors killed (SIGKILL) and restarted | {} |\n",
        r.actor_kills
    ));
    s.push_str(&format!(
        "| router restarts (SIGKILL, started again at once) | {} |\n",
        r.router_restarts
    ));
    s.push_str(&format!(
        "| longest learner stall between iterations | {:.1} s |\n",
        r.longest_stall_s
    ));
    match r.router_recovery_s {
        Some(v) => s.push_str(&format!(
            "| router restart to next iteration | {v:.1} s |\n"
        )),
        None => s.push_str("| router restart to next iteration | no iteration after it |\n"),
    }
    match r.chunks_lost {
        Some(n) => s.push_str(&format!("| trajectory chunks lost in transit | {n} |\n")),
        None => s.push_str("| trajectory chunks lost in transit | not reported by the learner |\n"),
    }
    s.push_str(&format!(
        "| checkpoints written / loaded | {} / {} |\n",
        r.checkpoints, r.checkpoints_loaded
    ));
    for b in &r.bad_checkpoints {
        s.push_str(&format!("\ncheckpoint that does not load: {b}\n"));
    }
    s
}
