//! Distributed PPO as users run it: `lpnav learner` and `lpnav actor` as
//! separate OS processes talking Zenoh on 127.0.0.1.
use lpnav_tests::{loopback_endpoint, small_config, ChildGuard};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

const DRIVER: &str = env!("CARGO_BIN_EXE_lpnav-driver");

fn learner(config: &Path, endpoint: &str, iterations: u64, resume: bool) -> ChildGuard {
    let mut cmd = Command::new(DRIVER);
    cmd.args(["learner", "--config"]).arg(config).args(["--listen", endpoint, "--iterations", &iterations.to_string()]);
    if resume {
        cmd.arg("--resume");
    }
    ChildGuard::spawn(cmd.stdout(Stdio::piped()).stderr(Stdio::piped()))
}

fn actor(config: &Path, endpoint: &str, id: &str) -> ChildGuard {
    let mut cmd = Command::new(DRIVER);
    cmd.args(["actor", "--config"]).arg(config).args(["--connect", endpoint, "--actor-id", id]);
    ChildGuard::spawn(cmd.stdout(Stdio::piped()).stderr(Stdio::piped()))
}

fn output(mut g: ChildGuard) -> (bool, String) {
    let child = g.0.take().expect("running child");
    let out = child.wait_with_output().expect("child output");
    (out.status.success(), format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)))
}

/// Rows of scalars.csv (indexable by column: 0 iteration, 6 policy loss, ...).
fn scalars(run_dir: &Path) -> Vec<lpnav_learner::curves::ScalarRow> {
    lpnav_learner::curves::read_rows(&run_dir.join("scalars.csv"))
}

#[test]
fn learner_and_actor_processes_train_and_stop_on_sigint() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config(dir.path(), "two-proc", "");
    let ep = loopback_endpoint();
    let mut l = learner(&cfg, &ep, 0, false);
    let mut a = actor(&cfg, &ep, "actor-a");
    let run = dir.path().join("runs/two-proc");
    // Train until at least 3 iterations are logged.
    let deadline = std::time::Instant::now() + Duration::from_secs(240);
    while scalars(&run).len() < 3 {
        assert!(std::time::Instant::now() < deadline, "no 3 PPO iterations within 240 s");
        assert!(l.0.as_mut().unwrap().try_wait().unwrap().is_none(), "learner died early");
        std::thread::sleep(Duration::from_millis(200));
    }
    l.signal(libc::SIGINT);
    a.signal(libc::SIGINT);
    let ls = l.wait_timeout(Duration::from_secs(10)).expect("learner ends within 10 s of SIGINT");
    let as_ = a.wait_timeout(Duration::from_secs(10)).expect("actor ends within 10 s of SIGINT");
    assert!(ls.success() && as_.success(), "clean exits: learner {ls}, actor {as_}");
    let rows = scalars(&run);
    assert!(rows.len() >= 3);
    for r in &rows {
        assert!(r[6].is_finite() && r[7].is_finite() && r[9].is_finite(), "losses finite: {r:?}");
    }
    // Versions rise one per iteration; a final checkpoint was written.
    let its: Vec<f64> = rows.iter().map(|r| r[0]).collect();
    assert!(its.windows(2).all(|w| w[1] == w[0] + 1.0), "{its:?}");
    assert!(std::fs::read_dir(run.join("checkpoints")).unwrap().count() >= 1);
    assert!(run.join("config.toml").is_file(), "resolved config written next to the outputs");
}

#[test]
fn killed_actor_is_replaced_and_the_learner_keeps_going() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config(dir.path(), "kill", "");
    let ep = loopback_endpoint();
    let l = learner(&cfg, &ep, 0, false);
    let run = dir.path().join("runs/kill");
    let wait_rows = |n: usize, what: &str| {
        let deadline = std::time::Instant::now() + Duration::from_secs(240);
        while scalars(&run).len() < n {
            assert!(std::time::Instant::now() < deadline, "{what}: fewer than {n} iterations");
            std::thread::sleep(Duration::from_millis(200));
        }
    };
    let a = actor(&cfg, &ep, "actor-x");
    wait_rows(2, "first actor");
    a.signal(libc::SIGKILL);
    drop(a);
    let before = scalars(&run).len();
    let b = actor(&cfg, &ep, "actor-x");
    wait_rows(before + 2, "restarted actor");
    l.signal(libc::SIGINT);
    b.signal(libc::SIGINT);
    let (ok, text) = output(l);
    assert!(ok, "{text}");
    assert!(text.contains("actor-x"), "{text}");
    drop(b);
}

#[test]
fn resume_continues_at_the_same_iteration() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config(dir.path(), "resume", "");
    let ep = loopback_endpoint();
    let l = learner(&cfg, &ep, 4, false);
    let a = actor(&cfg, &ep, "actor-r");
    let (ok, text) = output(l);
    assert!(ok, "{text}");
    a.signal(libc::SIGINT);
    drop(a);
    let run = dir.path().join("runs/resume");
    assert_eq!(scalars(&run).len(), 4);
    // Resume: the learner starts at iteration 4, not 0, and runs to 6.
    let ep = loopback_endpoint();
    let l = learner(&cfg, &ep, 6, true);
    let a = actor(&cfg, &ep, "actor-r");
    let (ok, text) = output(l);
    a.signal(libc::SIGINT);
    drop(a);
    assert!(ok, "{text}");
    assert!(text.contains("2 iterations (4..6)"), "{text}");
    let its: Vec<f64> = scalars(&run).iter().map(|r| r[0]).collect();
    assert_eq!(its, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
}

/// A curriculum that promotes on every finished episode: a short run
/// reaches its last level (2 of 3, 3 m/s).
const EAGER_CURRICULUM: &str = "[env.nav.command.curriculum]\nlevels_mps = [1.0, 2.0, 3.0]\npromote_threshold = 0.0\n\
                                min_episodes_per_level = 1\nema_horizon_episodes = 1\n";

/// Learner (`iterations`, resuming or not) and one actor on a fresh
/// loopback port; returns whether the learner succeeded, its output and the
/// actor's (after SIGINT).
fn learner_with_actor(cfg: &Path, iterations: u64, resume: bool) -> (bool, String, String) {
    let ep = loopback_endpoint();
    let l = learner(cfg, &ep, iterations, resume);
    let a = actor(cfg, &ep, "actor-c");
    let (ok, text) = output(l);
    a.signal(libc::SIGINT);
    let (_, actor_text) = output(a);
    (ok, text, actor_text)
}

/// The learner owns the velocity curriculum: its state goes into every
/// checkpoint, comes back on `--resume`, and reaches the actors.
#[test]
fn curriculum_state_survives_resume_and_reaches_the_actor() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config(dir.path(), "curriculum", EAGER_CURRICULUM);
    let (ok, text, actor_text) = learner_with_actor(&cfg, 6, false);
    assert!(ok, "{text}");
    assert!(text.contains("curriculum      level 2 of 3 (v_max 3 m/s)"), "{text}");
    assert!(actor_text.contains("curriculum v_max 3 m/s"), "{actor_text}");
    let run = dir.path().join("runs/curriculum");
    assert_eq!(scalars(&run).last().map(|r| r[16]), Some(3.0));

    // Resume with promotion out of reach (a perfect score): only the saved
    // state can put the run at the last level; a fresh curriculum would stay
    // at 1 m/s.
    let strict = EAGER_CURRICULUM.replace("promote_threshold = 0.0", "promote_threshold = 1.0");
    let cfg = small_config(dir.path(), "curriculum", &strict);
    let (ok, text, actor_text) = learner_with_actor(&cfg, 8, true);
    assert!(ok, "{text}");
    assert!(text.contains("2 iterations (6..8)"), "{text}");
    assert!(text.contains("curriculum      level 2 of 3 (v_max 3 m/s)"), "{text}");
    assert!(actor_text.contains("curriculum v_max 3 m/s"), "{actor_text}");
    assert!(!actor_text.contains("0 updates, 0 refused)"), "the actor never adopted the learner's curriculum: {actor_text}");
    let rows = scalars(&run);
    assert_eq!(rows.len(), 8);
    assert!(rows[6..].iter().all(|r| r[16] == 3.0), "resumed rows: {:?}", &rows[6..]);
}

/// A checkpoint whose curriculum state names a level the config lacks is
/// refused with an error naming the file, rather than silently reset.
#[test]
fn resume_refuses_a_curriculum_level_the_config_lacks() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config(dir.path(), "curriculum-bad", EAGER_CURRICULUM);
    let (ok, text, _) = learner_with_actor(&cfg, 4, false);
    assert!(ok, "{text}");
    assert!(text.contains("level 2 of 3"), "{text}");
    // Same run, one level only: the saved level 2 does not exist.
    let one_level = EAGER_CURRICULUM.replace("[1.0, 2.0, 3.0]", "[1.0]");
    let cfg = small_config(dir.path(), "curriculum-bad", &one_level);
    let (ok, text) = output(learner(&cfg, &loopback_endpoint(), 6, true));
    assert!(!ok, "{text}");
    assert!(text.contains("curriculum state in checkpoint") && text.contains("ckpt-"), "{text}");
}
