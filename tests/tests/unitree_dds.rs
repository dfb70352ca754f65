//! `lpnav deploy --robot unitree` against a G1 stand-in written with
//! Unitree's own Python SDK (scripts/g1_standin.py: unitree_sdk2py over
//! CycloneDDS, the menagerie G1 mesh model stepped in MuJoCo at 500 Hz from
//! each LowCmd's PD targets, every command's CRC checked with the SDK's CRC
//! utility). Both run in a network namespace of the test's own (DDS
//! discovers by multicast on its loopback), with the campaign's deploy
//! backbone. Needs root and `LPNAV_PYTHON=1 scripts/setup.sh`.
use anyhow::{ensure, Context, Result};
use lpnav_tests::cluster::{Cluster, Proc};
use std::path::PathBuf;
use std::time::Duration;

const DRIVER: &str = env!("CARGO_BIN_EXE_lpnav-driver");

/// One bench at a time: a stand-in stepping MuJoCo at 500 Hz in Python is
/// most of a core, and three at once on a 2-core machine slow each robot's
/// clock below what the tests measure.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn standin_python() -> Result<PathBuf> {
    let python = lpnav_tests::repo_root().join(".deps/unitree-venv/bin/python");
    ensure!(python.is_file(), "{} is missing: run LPNAV_PYTHON=1 scripts/setup.sh", python.display());
    Ok(python)
}

/// Whether this process may start one under `chrt --rr 10` (asked once).
fn realtime_granted() -> bool {
    static GRANTED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *GRANTED.get_or_init(|| {
        let granted = std::process::Command::new("chrt")
            .args(["--rr", "10", "true"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if !granted {
            eprintln!("unitree_dds: chrt --rr is refused here; the stand-in runs at normal priority");
        }
        granted
    })
}

/// One robot host: a namespace whose loopback carries multicast, the ray
/// geometry file and a deploy config on DDS domain 1.
struct Bench {
    cluster: Cluster,
    dir: tempfile::TempDir,
}

impl Bench {
    fn up() -> Result<Bench> {
        let cluster = Cluster::up(&["g1"], &[])?;
        for args in [&["ip", "link", "set", "lo", "multicast", "on"][..], &["ip", "route", "add", "224.0.0.0/4", "dev", "lo"]] {
            cluster.exec("g1", args)?;
        }
        let dir = tempfile::tempdir()?;
        let rays = std::process::Command::new(DRIVER).args(["describe", "rays"]).output()?;
        ensure!(rays.status.success(), "lpnav describe rays: {}", String::from_utf8_lossy(&rays.stderr));
        std::fs::write(dir.path().join("rays.json"), &rays.stdout)?;
        std::fs::write(dir.path().join("deploy.toml"), "[unitree]\ndomain_id = 1\n")?;
        Ok(Bench { cluster, dir })
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    fn standin(&self, label: &str, extra: &[&str]) -> Result<Proc> {
        let root = lpnav_tests::repo_root();
        let mut args: Vec<String> = vec![
            root.join("scripts/g1_standin.py").display().to_string(),
            "--domain".into(),
            "1".into(),
            "--scene".into(),
            root.join(".deps/assets/unitree_g1/scene.xml").display().to_string(),
            "--rays".into(),
            self.path("rays.json").display().to_string(),
            "--report".into(),
            self.path(&format!("{label}.json")).display().to_string(),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        // The G1's LowState comes from its motor boards at a hard 500 Hz;
        // a Python stand-in at normal priority next to the deploy, the
        // recorder and their Zenoh runtimes on 2 cores paused up to 35 ms
        // between states (the deploy's silence limit is 40 ms). Round-robin
        // real-time priority, where the kernel grants it, keeps its clock.
        let python = standin_python()?;
        if realtime_granted() {
            let mut chrt = vec!["--rr".to_string(), "10".into(), python.display().to_string()];
            chrt.extend(args);
            self.cluster.spawn("g1", label, "chrt", &chrt)
        } else {
            self.cluster.spawn("g1", label, python, &args)
        }
    }

    fn deploy(&self, label: &str, extra: &[&str]) -> Result<Proc> {
        let mut args: Vec<String> = ["deploy", "--robot", "unitree", "--goal", "0,0", "--source", "g1"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        args.extend(["--config".into(), self.path("deploy.toml").display().to_string()]);
        args.extend(["--weights".into(), lpnav_tests::deploy_backbone()?.display().to_string()]);
        args.extend(extra.iter().map(|s| s.to_string()));
        self.cluster.spawn("g1", label, DRIVER, &args)
    }

    fn report(&self, label: &str) -> Result<serde_json::Value> {
        let path = self.path(&format!("{label}.json"));
        let text = std::fs::read_to_string(&path).with_context(|| format!("the stand-in wrote no {}", path.display()))?;
        Ok(serde_json::from_str(&text)?)
    }
}

fn num(report: &serde_json::Value, key: &str) -> f64 {
    report[key].as_f64().unwrap_or(f64::NAN)
}

fn finish(proc: &mut Proc, within: Duration) -> Result<(bool, String)> {
    let status = proc.wait_timeout(within)?;
    Ok((status.success(), proc.output()))
}

#[test]
fn deploy_holds_the_standin_g1_upright_over_dds_with_valid_crcs_and_telemetry_on_the_usual_keys() -> Result<()> {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let bench = Bench::up()?;
    let mut standin = bench.standin("standin", &["--duration", "16"])?;
    let mcap = bench.path("g1.mcap");
    let mut record =
        bench.cluster.spawn("g1", "record", DRIVER, &["record".into(), mcap.display().to_string(), "--duration".into(), "13".into()])?;
    std::thread::sleep(Duration::from_secs(1));
    // 10 s of wall time: the stand-in's robot clock runs slower than the wall
    // on a loaded machine, and the test wants 5 s of robot time commanded
    // after the 2 s stand-up.
    let mut deploy = bench.deploy("deploy", &["--duration", "10"])?;
    let (ok, deploy_log) = finish(&mut deploy, Duration::from_secs(60))?;
    ensure!(ok, "lpnav deploy --robot unitree failed:\n{deploy_log}");
    let (_, standin_log) = finish(&mut standin, Duration::from_secs(30))?;
    let (record_ok, record_log) = finish(&mut record, Duration::from_secs(30))?;
    let r = bench.report("standin")?;
    let logs = format!("{deploy_log}\n{standin_log}\n{record_log}");
    // 10 s at 50 Hz, every command's CRC good by the SDK's own check.
    ensure!(num(&r, "commands") >= 480.0, "{r}\n{logs}");
    ensure!(num(&r, "bad_crc") == 0.0, "commands with a bad CRC: {r}");
    ensure!(r["mode_machine_echoed"] == serde_json::json!([15]), "LowCmd must echo the robot's mode_machine: {r}");
    // Upright on the deploy's commands alone (the gantry let go at the
    // first): the stand-up from the stand's straight legs, then the backbone.
    ensure!(deploy_log.contains("standing up for 2 s") && deploy_log.contains("stood up; the backbone takes over"), "{deploy_log}");
    ensure!(num(&r, "commanded_seconds") >= 7.0, "5 s of robot time under the policy after the stand-up: {r}\n{logs}");
    ensure!(num(&r, "pelvis_height_min_commanded") > 0.6, "the G1 sagged or fell under the policy: {r}\n{logs}");
    // The stand-in saw the loop answer its states (reserve[0] carries the tick).
    ensure!(num(&r, "latency_samples") >= 380.0 && num(&r, "latency_ms_median") < 50.0, "{r}");
    ensure!(deploy_log.contains("0 bad CRC") && deploy_log.contains("LowState received -> LowCmd written"), "{deploy_log}");
    ensure!(num(&r, "damping_commands") >= 1.0, "the end of the run must leave the G1 in damping: {r}");

    // Telemetry on the same keys as from the sim robot: `lpnav record` unchanged.
    ensure!(record_ok, "lpnav record: {record_log}");
    let contents = lpnav_telemetry::replay::read_recording(&mcap)?;
    let key = "lpnav/g1/telemetry/state";
    let n = contents.raw.iter().filter(|m| m.topic == key).count();
    ensure!(n >= 200, "{n} telemetry messages on {key} in {}: {logs}", mcap.display());
    ensure!(contents.per_topic.get(&format!("{key}/pose")).copied() == Some(n as u64), "{:?}", contents.per_topic);
    eprintln!("stand-in: {r}");
    Ok(())
}

#[test]
fn a_standin_that_goes_silent_is_answered_with_damping_within_100_ms() -> Result<()> {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let bench = Bench::up()?;
    // Every 50th state corrupted on the way: dropped by the deploy, which runs on.
    let mut standin =
        bench.standin("standin", &["--duration", "7", "--stop-publishing-after", "4", "--bad-state-crc-every", "50"])?;
    std::thread::sleep(Duration::from_secs(1));
    let mut deploy = bench.deploy("deploy", &["--duration", "30"])?;
    let (ok, deploy_log) = finish(&mut deploy, Duration::from_secs(60))?;
    let (_, standin_log) = finish(&mut standin, Duration::from_secs(30))?;
    let r = bench.report("standin")?;
    ensure!(!ok, "the deploy must stop when the robot goes silent:\n{deploy_log}");
    ensure!(deploy_log.contains("nothing on rt/lowstate"), "the error names the topic:\n{deploy_log}");
    let ms = num(&r, "first_damping_after_stop_ms");
    ensure!(ms <= 100.0, "damping {ms} ms after the last LowState: {r}\n{deploy_log}\n{standin_log}");
    ensure!(num(&r, "bad_crc") == 0.0, "{r}");
    let dropped = deploy_log
        .lines()
        .find_map(|l| l.split("LowStates (").nth(1)?.split(' ').next()?.parse::<u64>().ok())
        .with_context(|| format!("the link summary counts bad-CRC states:\n{deploy_log}"))?;
    // Each corrupted state sent while the deploy listened is counted: none
    // may be overwritten unread in the reader's history.
    let corrupted = num(&r, "states_with_bad_crc_commanded");
    ensure!(
        corrupted >= 10.0 && dropped as f64 >= corrupted && num(&r, "commanded_seconds") >= 2.0,
        "{dropped} bad-CRC states dropped of {corrupted} sent while commanded: {r}\n{deploy_log}"
    );
    eprintln!("stand-in: {r}");
    Ok(())
}

#[test]
fn a_robot_that_is_not_a_29_dof_g1_is_refused_by_name_and_never_commanded() -> Result<()> {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let bench = Bench::up()?;
    for (label, mode, motors, says) in
        [("g1_23dof", "10", "23", "mode_machine 10: a 23-DoF G1"), ("unknown", "99", "29", "mode_machine 99, not a 29-DoF G1 variant")]
    {
        let mut standin = bench.standin(label, &["--duration", "5", "--mode-machine", mode, "--motors", motors])?;
        std::thread::sleep(Duration::from_millis(500));
        let mut deploy = bench.deploy(&format!("deploy-{label}"), &["--duration", "3"])?;
        let (ok, deploy_log) = finish(&mut deploy, Duration::from_secs(60))?;
        let _ = finish(&mut standin, Duration::from_secs(30))?;
        let r = bench.report(label)?;
        ensure!(!ok && deploy_log.contains(says), "{label}: the refusal must say `{says}`:\n{deploy_log}");
        ensure!(num(&r, "commands") == 0.0, "{label}: a refused robot got commands: {r}");
    }
    Ok(())
}

