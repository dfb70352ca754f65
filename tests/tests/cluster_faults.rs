//! Training on a real cluster: hosts are network namespaces (tests/src/cluster.rs),
//! the router is the real zenohd 1.10.2 with configs/zenoh/router.json5, and
//! every lpnav process is its client, as the README tells users to run them.
//! One test walks through the faults in turn on one cluster (start-up is the
//! slow part): training through the router with an observer and a robot
//! host, a slow lossy link on one actor, an actor's link down and up, the
//! router killed and back, the learner killed and resumed. Needs root.
use anyhow::{ensure, Context, Result};
use lpnav_tests::cluster::{
    number_after, observed_version, scalar_rows, wait_for, zenohd, Cluster, ImpairedBy, Proc,
};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const DRIVER: &str = env!("CARGO_BIN_EXE_lpnav-driver");
const RUN: &str = "cluster";
/// The learner's batch timeout in these runs, s.
const BATCH_TIMEOUT_S: f64 = 4.0;

/// The last `n` lines of a process log.
fn log_tail(log: &str, n: usize) -> String {
    let lines: Vec<&str> = log.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

fn s(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

/// The config of these runs: the smoke set-up made small and quick to give
/// up on a missing actor or weights.
fn config(dir: &Path) -> PathBuf {
    lpnav_tests::small_config(dir, RUN, "");
    // small_config turns telemetry off; the observer host needs it, and the
    // fault phases need short waits and a checkpoint every iteration.
    let path = dir.join("train.toml");
    let text = std::fs::read_to_string(&path).expect("config written");
    let text = text
        .replace(
            "telemetry_every = 0",
            "telemetry_every = 12\nweights_wait_s = 3.0\nweights_timeout_s = 60.0",
        )
        .replace("checkpoint_every = 2", "checkpoint_every = 1")
        .replace(
            "batch_timeout_s = 5.0",
            &format!("batch_timeout_s = {BATCH_TIMEOUT_S:.1}"),
        );
    std::fs::write(&path, text).expect("config rewritten");
    path
}

struct Run {
    cluster: Cluster,
    cfg: PathBuf,
    run_dir: PathBuf,
    router_ep: String,
    client_cfg: String,
}

impl Run {
    fn router(&self) -> Result<Proc> {
        let z = zenohd()?;
        let cfg = lpnav_tests::repo_root().join("configs/zenoh/router.json5");
        let p = self.cluster.spawn(
            "router",
            "zenohd",
            z,
            &s(&["-c", &cfg.display().to_string()]),
        )?;
        Ok(p)
    }

    fn client_args(&self) -> Vec<String> {
        s(&[
            "--client",
            "--connect",
            &self.router_ep,
            "--zenoh-config",
            &self.client_cfg,
        ])
    }

    fn learner(&self, resume: bool) -> Result<Proc> {
        let mut a = s(&["learner", "--config", &self.cfg.display().to_string()]);
        a.extend(self.client_args());
        if resume {
            a.push("--resume".into());
        }
        self.cluster.spawn("learner", "learner", DRIVER, &a)
    }

    fn actor(&self, host: &str, seed: u32) -> Result<Proc> {
        let mut a = s(&[
            "actor",
            "--config",
            &self.cfg.display().to_string(),
            "--actor-id",
            host,
            "--seed",
            &seed.to_string(),
        ]);
        a.extend(self.client_args());
        self.cluster.spawn(host, host, DRIVER, &a)
    }

    /// `lpnav telemetry` / `deploy` take the common bus flags.
    fn bus_args(&self) -> Vec<String> {
        s(&[
            "--mode",
            "client",
            "--connect",
            &self.router_ep,
            "--no-listen",
            "--zenoh-config",
            &self.client_cfg,
        ])
    }

    fn iterations(&self) -> usize {
        scalar_rows(&self.run_dir).len()
    }

    /// Waits until scalars.csv has `n` rows, checking `procs` stay alive.
    fn wait_iterations(&self, n: usize, timeout: Duration, procs: &mut [&mut Proc]) -> Result<()> {
        wait_for(&format!("{n} PPO iterations"), timeout, || {
            for p in procs.iter_mut() {
                p.check_running()?;
            }
            Ok((self.iterations() >= n).then_some(()))
        })
    }
}

/// Longest gap between consecutive iterations logged after `from_row`
/// (scalars.csv column 2 is the learner's wall time).
fn longest_gap_s(rows: &[lpnav_learner::curves::ScalarRow], from_row: usize) -> f64 {
    rows[from_row.saturating_sub(1).min(rows.len())..].windows(2).map(|w| w[1].wall_s - w[0].wall_s).fold(0.0, f64::max)
}

#[test]
fn training_survives_router_learner_and_link_faults() {
    if let Err(e) = faults() {
        panic!("{e:#}");
    }
}

fn faults() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let cfg = config(dir.path());
    // actor2 gets the user-space wire: netem where the kernel has it, else the wire.
    let cluster = Cluster::up(
        &["router", "learner", "actor1", "actor2", "observer", "robot"],
        &["actor2"],
    )
    .context("the cluster tests need root and iproute2 to create network namespaces")?;
    let run = Run {
        router_ep: cluster.router_endpoint("router")?,
        client_cfg: lpnav_tests::repo_root()
            .join("configs/zenoh/client.json5")
            .display()
            .to_string(),
        cfg,
        run_dir: dir.path().join("runs").join(RUN),
        cluster,
    };
    let report = |line: String| eprintln!("[cluster] {line}");

    // --- 1. Training through the router, both actors, observer and robot.
    let mut router = run.router()?;
    std::thread::sleep(Duration::from_millis(500));
    router.check_running()?;
    let mut learner = run.learner(false)?;
    let mut a1 = run.actor("actor1", 1)?;
    let mut a2 = run.actor("actor2", 2)?;
    let mut obs_args = s(&["telemetry", "--json"]);
    obs_args.extend(run.bus_args());
    let mut observer = run
        .cluster
        .spawn("observer", "observer", DRIVER, &obs_args)?;
    run.wait_iterations(
        1,
        Duration::from_secs(300),
        &mut [&mut router, &mut learner, &mut a1, &mut a2],
    )?;
    let ckpt = wait_for("a first checkpoint", Duration::from_secs(60), || {
        Ok(std::fs::read_dir(run.run_dir.join("checkpoints"))
            .ok()
            .and_then(|d| {
                d.filter_map(|e| e.ok())
                    .map(|e| e.path())
                    .find(|p| p.extension().is_some_and(|x| x == "safetensors"))
            }))
    })?;
    let mut robot_args = s(&[
        "deploy",
        "--weights",
        &ckpt.display().to_string(),
        "--goal",
        "3,0",
        "--speed",
        "0.5",
        "--duration",
        "8",
        "--source",
        "robot1",
    ]);
    robot_args.extend(run.bus_args());
    let mut robot = run.cluster.spawn("robot", "robot", DRIVER, &robot_args)?;
    run.wait_iterations(
        5,
        Duration::from_secs(400),
        &mut [&mut router, &mut learner, &mut a1, &mut a2, &mut observer],
    )?;
    let robot_status = robot.wait_timeout(Duration::from_secs(60))?;
    ensure!(
        robot_status.success(),
        "the robot's deploy failed ({robot_status}):\n{}",
        robot.output()
    );
    let (v1, n1) = observed_version(&observer, "actor1");
    let (v2, n2) = observed_version(&observer, "actor2");
    let (_, nr) = observed_version(&observer, "state");
    ensure!(
        n1 > 0 && n2 > 0,
        "the observer saw no telemetry from an actor host (actor1 {n1}, actor2 {n2} lines)"
    );
    ensure!(
        nr > 0,
        "the observer saw no telemetry from the robot host:\n{}",
        robot.output()
    );
    ensure!(
        v1.unwrap_or(0) >= 3 && v2.unwrap_or(0) >= 3,
        "weights versions did not rise on both actors: {v1:?} {v2:?}"
    );
    report(format!("through the router: {} iterations; observer saw actor1 up to v{v1:?} ({n1} lines), actor2 v{v2:?} ({n2}), robot {nr} lines", run.iterations()));

    // --- 2. A slow, lossy link on actor2: 20 ms delay, 1% loss.
    let by = run
        .cluster
        .impair("actor2", Duration::from_millis(20), 0.01)?;
    let before = run.iterations();
    let t = Instant::now();
    run.wait_iterations(
        before + 4,
        Duration::from_secs(300),
        &mut [&mut router, &mut learner, &mut a1, &mut a2],
    )?;
    let (v2_after, _) = observed_version(&observer, "actor2");
    ensure!(
        v2_after > v2,
        "actor2 stopped taking weights behind the lossy link: {v2:?} -> {v2_after:?}"
    );
    report(format!(
        "lossy link on actor2 ({by:?}, wire counts {:?}): 4 iterations in {:.1} s",
        run.cluster.wire_counts("actor2"),
        t.elapsed().as_secs_f64()
    ));
    if by == ImpairedBy::UserSpaceWire {
        let (carried, dropped) = run.cluster.wire_counts("actor2").unwrap_or_default();
        ensure!(
            dropped > 0 && carried > 100,
            "the wire carried {carried} and dropped {dropped} packets"
        );
    }
    run.cluster.impair("actor2", Duration::ZERO, 0.0)?;

    // --- 3. actor1's link down, then up: the learner goes on with actor2,
    // never waiting longer than its batch timeout (plus an update).
    let before = run.iterations();
    run.cluster.link("actor1", false)?;
    let down_at = Instant::now();
    run.wait_iterations(
        before + 3,
        Duration::from_secs(120),
        &mut [&mut router, &mut learner, &mut a2],
    )?;
    let rows = scalar_rows(&run.run_dir);
    let gap = longest_gap_s(&rows, before);
    run.cluster.link("actor1", true)?;
    let up_at = Instant::now();
    let (v1_down, _) = observed_version(&observer, "actor1");
    // Weights towards the dead link are droppable (held at most 2 s per
    // message, then dropped); the actor's session reconnects within its
    // retry period and takes the next broadcast, or asks the learner's
    // latest-value queryable when it waited `weights_refetch_s` for one.
    let rejoined = wait_for(
        "actor1 to take new weights after its link came back",
        Duration::from_secs(180),
        || {
            a1.check_running()?;
            let (v, _) = observed_version(&observer, "actor1");
            Ok((v > v1_down).then_some(v))
        },
    )
    .with_context(|| format!("actor1 was at v{v1_down:?}; its log ends:\n{}", log_tail(&a1.output(), 40)))?;
    report(format!(
        "actor1 link down {:.1} s: longest gap between iterations {gap:.1} s (batch timeout {BATCH_TIMEOUT_S} s); rejoined at v{rejoined:?} {:.1} s after the link came up",
        up_at.duration_since(down_at).as_secs_f64(),
        up_at.elapsed().as_secs_f64()
    ));
    ensure!(
        gap < BATCH_TIMEOUT_S + 15.0,
        "the learner stalled {gap:.1} s with an actor's link down"
    );

    // --- 4. The router dies and comes back 5 s later; nobody is restarted.
    let before = run.iterations();
    router.kill9();
    std::thread::sleep(Duration::from_secs(5));
    let mut router = run.router()?;
    let back = Instant::now();
    run.wait_iterations(
        before + 1,
        Duration::from_secs(120),
        &mut [&mut router, &mut learner, &mut a1, &mut a2],
    )?;
    let router_resume_s = back.elapsed().as_secs_f64();
    run.wait_iterations(
        before + 3,
        Duration::from_secs(120),
        &mut [&mut router, &mut learner, &mut a1, &mut a2],
    )?;
    let (v1r, _) = observed_version(&observer, "actor1");
    report(format!("router killed and restarted after 5 s: next iteration {router_resume_s:.1} s after it was back; actor1 now v{v1r:?}"));

    // --- 5. The learner dies and is started again with --resume.
    learner.kill9();
    let killed_at = scalar_rows(&run.run_dir)
        .last()
        .map(|r| r.iteration as u64)
        .unwrap_or(0);
    let mut learner = run.learner(true)?;
    let restarted = Instant::now();
    let new_v = wait_for(
        "actors to run the resumed learner's weights",
        Duration::from_secs(180),
        || {
            learner.check_running()?;
            let (v1, _) = observed_version(&observer, "actor1");
            let (v2, _) = observed_version(&observer, "actor2");
            Ok((v1.unwrap_or(0) > killed_at && v2.unwrap_or(0) > killed_at).then_some((v1, v2)))
        },
    )?;
    let learner_resume_s = restarted.elapsed().as_secs_f64();
    let before = run.iterations();
    run.wait_iterations(
        before + 2,
        Duration::from_secs(120),
        &mut [&mut router, &mut learner, &mut a1, &mut a2],
    )?;
    report(format!("learner killed at iteration {killed_at}, resumed: actors on its weights {new_v:?} after {learner_resume_s:.1} s"));

    // --- The end: everything stops cleanly and says what it saw.
    let learner_out = learner.interrupt(Duration::from_secs(30))?;
    let a1_out = a1.interrupt(Duration::from_secs(20))?;
    let a2_out = a2.interrupt(Duration::from_secs(20))?;
    observer.signal(libc::SIGINT);
    let _ = observer.wait_timeout(Duration::from_secs(10));
    let first = number_after(&learner_out, "iterations (").context(format!(
        "no summary from the resumed learner:\n{learner_out}"
    ))?;
    ensure!(
        first >= killed_at.saturating_sub(1) && first > 0,
        "the resumed learner started at {first}, not near {killed_at}:\n{learner_out}"
    );
    ensure!(
        number_after(&learner_out, "(sequence gaps), ") == Some(0),
        "the learner skipped undecodable chunks, or said nothing of them:\n{learner_out}"
    );
    let all_learner = std::fs::read_to_string(run.cluster.logs.join("learner.log"))?;
    ensure!(
        !all_learner.contains("skipped a batch"),
        "a learner refused a batch:\n{all_learner}"
    );
    for out in [&a1_out, &a2_out] {
        let v = number_after(out, "weights v").context(format!("no actor summary:\n{out}"))?;
        ensure!(
            v > killed_at,
            "an actor ended on weights v{v}, not the resumed learner's (> {killed_at}):\n{out}"
        );
        ensure!(
            out.contains(" 0 refused), curriculum"),
            "an actor refused weights:\n{out}"
        );
    }
    let rows = scalar_rows(&run.run_dir);
    ensure!(
        rows.iter().all(|r| r.policy_loss.is_finite() && r.value_loss.is_finite()),
        "non-finite losses in scalars.csv"
    );
    let lost = number_after(&learner_out, "chunks lost").unwrap_or(0);
    report(format!(
        "resumed learner's summary (chunks lost in its life: {lost}):\n{learner_out}"
    ));
    for line in all_learner
        .lines()
        .filter(|l| l.contains("lost in transit") || l.contains("  actor "))
    {
        report(line.to_string());
    }
    Ok(())
}
