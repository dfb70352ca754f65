//! `lpnav train` as users run it, real processes throughout: it restarts
//! actors killed with SIGKILL and training resumes; Ctrl-C ends with the
//! learner's final checkpoint; `--resume` after a hard kill never repeats
//! an iteration in scalars.csv; a run directory holds one run.
use lpnav_tests::{small_config, ChildGuard};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const DRIVER: &str = env!("CARGO_BIN_EXE_lpnav-driver");

/// `lpnav train` with stdout and stderr going to files in `dir` (read while it runs).
fn train(dir: &Path, cfg: &Path, extra: &[&str], tag: &str) -> (ChildGuard, PathBuf, PathBuf) {
    let (out, err) = (dir.join(format!("{tag}.out")), dir.join(format!("{tag}.err")));
    let mut cmd = Command::new(DRIVER);
    cmd.arg("train").arg("--config").arg(cfg).args(extra);
    cmd.stdout(Stdio::from(std::fs::File::create(&out).expect("stdout file")));
    cmd.stderr(Stdio::from(std::fs::File::create(&err).expect("stderr file")));
    (ChildGuard::spawn(&mut cmd), out, err)
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_default()
}

/// scalars.csv rows, as the learner writes them.
fn rows(run: &Path) -> Vec<lpnav_learner::curves::ScalarRow> {
    lpnav_tests::cluster::scalar_rows(run)
}

fn iterations(run: &Path) -> Vec<f64> {
    rows(run).iter().map(|r| r.iteration).collect()
}

fn wait_for(what: &str, secs: u64, g: &mut ChildGuard, log: &Path, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(secs);
    while !done() {
        if let Some(Ok(Some(s))) = g.0.as_mut().map(|c| c.try_wait()) {
            panic!("{what}: lpnav train ended early ({s}):\n{}", read(log));
        }
        assert!(Instant::now() < deadline, "{what}: not within {secs} s:\n{}", read(log));
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Child processes of `pid` whose command line holds `needle`.
fn children_with(pid: i32, needle: &str) -> Vec<i32> {
    let mut out = vec![];
    for e in std::fs::read_dir("/proc").expect("/proc").flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let stat = read(&e.path().join("stat"));
        // Field 4 (after the parenthesised name) is the parent pid.
        let ppid = stat
            .rsplit_once(") ")
            .and_then(|(_, rest)| rest.split(' ').nth(1))
            .and_then(|v| v.parse::<i32>().ok());
        let cmdline = read(&e.path().join("cmdline")).replace('\0', " ");
        if ppid == Some(pid) && cmdline.contains(needle) {
            out.push(p);
        }
    }
    out
}

fn kill(pid: i32, sig: i32) {
    // SAFETY: kill(2) on a process this test started (a child of its child).
    unsafe {
        libc::kill(pid, sig);
    }
}

fn latest_checkpoint(run: &Path) -> Option<u64> {
    std::fs::read_dir(run.join("checkpoints"))
        .ok()?
        .flatten()
        .filter_map(|e| {
            e.file_name()
                .to_string_lossy()
                .strip_prefix("ckpt-")?
                .strip_suffix(".safetensors")?
                .parse()
                .ok()
        })
        .max()
}

#[test]
fn both_actors_killed_with_sigkill_are_restarted_and_training_resumes_then_ctrl_c_checkpoints() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = small_config(dir.path(), "sup-kill", "");
    let run = dir.path().join("runs/sup-kill");
    let (mut g, out, err) = train(dir.path(), &cfg, &["--actors", "2"], "train");
    wait_for("2 iterations", 300, &mut g, &err, || rows(&run).len() >= 2);
    let actors = children_with(g.pid(), " actor ");
    assert_eq!(actors.len(), 2, "two actor processes: {actors:?}");
    for pid in &actors {
        kill(*pid, libc::SIGKILL);
    }
    let at_kill = rows(&run).len();
    wait_for("both actors restarted", 120, &mut g, &err, || {
        read(&err).matches("restarted (pid").count() >= 2
    });
    wait_for("training resumed", 300, &mut g, &err, || rows(&run).len() >= at_kill + 3);
    // The supervisor spawning an actor is not the learner seeing it back:
    // a restarted actor loads its model before it declares its token, and
    // one actor alone can fill batches meanwhile. Wait for the learner to
    // count both, then for a row written after that.
    wait_for("the learner saw both actors back", 300, &mut g, &err, || read(&err).matches("is back (").count() >= 2);
    let at_back = rows(&run).len();
    wait_for("a row after both came back", 300, &mut g, &err, || rows(&run).len() > at_back);
    let restarted = children_with(g.pid(), " actor ");
    assert_eq!(restarted.len(), 2, "two live actors again: {restarted:?}");
    assert!(restarted.iter().all(|p| !actors.contains(p)), "new processes");

    // Ctrl-C: the learner ends with its final checkpoint at the last row.
    g.signal(libc::SIGINT);
    let status = g.wait_timeout(Duration::from_secs(120)).expect("lpnav train ends after Ctrl-C");
    let (stdout, stderr) = (read(&out), read(&err));
    assert!(status.success(), "{status}\n{stdout}\n{stderr}");
    for id in ["actor-0", "actor-1"] {
        assert!(
            stderr.contains(&format!("{id} was killed by signal 9 (SIGKILL)")),
            "{id} reported dead: {stderr}"
        );
    }
    assert!(stdout.contains("actor restarts 2 (actor-0 1, actor-1 1)"), "{stdout}");
    // Each process closes its Zenoh session within the bus's bound: none
    // is left for the supervisor's stop timeout to kill.
    assert!(!stderr.contains("did not stop within"), "a process had to be killed at the stop: {stderr}");
    let its = iterations(&run);
    assert!(its.windows(2).all(|w| w[1] == w[0] + 1.0), "no repeats: {its:?}");
    let last = *its.last().expect("rows");
    assert_eq!(
        latest_checkpoint(&run),
        Some(last as u64),
        "final checkpoint at the last iteration\n{stdout}"
    );
    // The learner saw both leave and come back: counted in scalars.csv.
    let restarts = rows(&run).last().expect("row").actor_restarts;
    assert!(restarts >= 2.0, "actor_restarts column: {restarts}");
    assert!(stdout.contains("written by this run"), "{stdout}");
}

#[test]
fn resume_after_a_hard_kill_drops_the_rows_past_the_checkpoint() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = small_config(dir.path(), "sup-resume", "");
    let run = dir.path().join("runs/sup-resume");
    // small_config checkpoints every 2 iterations: kill the learner when the
    // last row is odd, one row past a checkpoint.
    let (mut g, _, err) = train(dir.path(), &cfg, &[], "first");
    wait_for("an odd iteration past a checkpoint", 300, &mut g, &err, || {
        let its = iterations(&run);
        its.len() >= 3 && its.last().is_some_and(|&i| i as u64 % 2 == 1)
    });
    let learner = children_with(g.pid(), " learner ");
    assert_eq!(learner.len(), 1);
    kill(learner[0], libc::SIGKILL);
    let status = g
        .wait_timeout(Duration::from_secs(60))
        .expect("lpnav train ends when its learner dies");
    assert!(!status.success());
    assert!(
        read(&err).contains("the learner failed: it was killed by signal 9"),
        "{}",
        read(&err)
    );
    let before = iterations(&run);
    let ckpt = latest_checkpoint(&run).expect("a checkpoint");
    let past = before.iter().filter(|&&i| i > ckpt as f64).count();
    assert!(past >= 1, "rows past checkpoint {ckpt}: {before:?}");

    let target = (*before.last().expect("rows") as u64 + 2).to_string();
    let (mut g, out, err) = train(dir.path(), &cfg, &["--resume", "--iterations", &target], "resumed");
    let status = g.wait_timeout(Duration::from_secs(300)).expect("the resumed run ends");
    assert!(status.success(), "{status}\n{}\n{}", read(&out), read(&err));
    assert!(
        read(&err).contains(&format!("dropped {past} scalars.csv rows past the checkpoint's iteration {ckpt}")),
        "{}",
        read(&err)
    );
    let its = iterations(&run);
    assert!(its.windows(2).all(|w| w[1] == w[0] + 1.0), "iterations never repeat: {its:?}");
    assert_eq!(its.last().copied(), Some(target.parse::<f64>().expect("number")));
}

#[test]
fn a_run_directory_holds_one_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = small_config(dir.path(), "sup-dir", "");
    let run = dir.path().join("runs/sup-dir");
    let (mut g, out, err) = train(dir.path(), &cfg, &["--iterations", "2"], "first");
    let status = g.wait_timeout(Duration::from_secs(300)).expect("first run ends");
    assert!(status.success(), "{}\n{}", read(&out), read(&err));
    let first_rows = read(&run.join("scalars.csv"));
    assert_eq!(iterations(&run), vec![1.0, 2.0]);

    // A second fresh `lpnav train` of the same name takes a dated directory.
    let (mut g, out, err) = train(dir.path(), &cfg, &["--iterations", "2"], "second");
    let status = g.wait_timeout(Duration::from_secs(300)).expect("second run ends");
    let stdout = read(&out);
    assert!(status.success(), "{stdout}\n{}", read(&err));
    assert!(
        stdout.contains("holds another run (1 checkpoints, ckpt-000002 to ckpt-000002, scalars.csv with 2 rows)"),
        "{stdout}"
    );
    let dated: Vec<PathBuf> = std::fs::read_dir(dir.path().join("runs"))
        .expect("runs")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("sup-dir-20")))
        .collect();
    assert_eq!(dated.len(), 1, "{dated:?}");
    assert_eq!(iterations(&dated[0]), vec![1.0, 2.0]);
    assert_eq!(read(&run.join("scalars.csv")), first_rows, "the first run's files are untouched");
    // The summary names the file this run wrote, in its own directory.
    let ckpt = dated[0].join("checkpoints/ckpt-000002.safetensors");
    assert!(
        stdout.contains(&format!("checkpoint      {} (written by this run)", ckpt.display())),
        "{stdout}"
    );

    // A standalone learner without --resume refuses the occupied directory.
    let o = Command::new(DRIVER)
        .args(["learner", "--config"])
        .arg(&cfg)
        .arg("--run-dir")
        .arg(&run)
        .args(["--iterations", "1"])
        .output()
        .expect("learner runs");
    let text = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        text.contains("holds another run") && text.contains("ckpt-000002") && text.contains("--resume"),
        "{text}"
    );
    assert_eq!(read(&run.join("scalars.csv")), first_rows, "refused before writing anything");
}

#[test]
fn symmetry_augmentation_trains_end_to_end_with_the_g1_mirror_tables() {
    let dir = tempfile::tempdir().expect("tempdir");
    // The line lands in small_config's [ppo] table.
    let cfg = small_config(dir.path(), "sup-mirror", "symmetry_augmentation = true\n");
    let run = dir.path().join("runs/sup-mirror");
    let (mut g, out, err) = train(dir.path(), &cfg, &["--iterations", "3"], "mirror");
    let status = g.wait_timeout(Duration::from_secs(300)).expect("the run ends");
    let (stdout, stderr) = (read(&out), read(&err));
    assert!(status.success(), "{stdout}\n{stderr}");
    assert!(stderr.contains("symmetry augmentation on"), "{stderr}");
    let rows = rows(&run);
    assert_eq!(rows.len(), 3, "{stdout}");
    // 4 envs x 24 steps, trained with their mirror images: twice the
    // mini-batch samples, the same fresh-sample count in the log.
    assert!(rows.iter().all(|r| r.env_steps > 0.0 && r.policy_loss.is_finite() && r.value_loss.is_finite()), "{stdout}");
    let resolved = read(&run.join("config.toml"));
    assert!(resolved.contains("symmetry_augmentation = true"), "the resolved config records it: {resolved}");
}
