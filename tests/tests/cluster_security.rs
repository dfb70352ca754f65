//! The secured cluster profile (configs/zenoh/secure/) on the namespace
//! cluster: zenohd with mutual TLS and default-deny access control,
//! certificates from scripts/cluster-certs.sh, every lpnav process with its
//! role's certificate. An intruder host tries to join without a certificate,
//! with a certificate of another CA, to put weights with an actor's
//! certificate and to put a goal with an observer's. Needs root.
use anyhow::{ensure, Context, Result};
use lpnav_tests::cluster::{
    number_after, observed_version, scalar_rows, wait_for, zenohd, Cluster, Proc,
};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

const DRIVER: &str = env!("CARGO_BIN_EXE_lpnav-driver");
const PROBE: &str = env!("CARGO_BIN_EXE_lpnav-probe");
const RUN: &str = "secure";
/// A version no learner of this test reaches: an actor running it took the intruder's weights.
const ROGUE_VERSION: u64 = 1_000_000;

fn s(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

fn secure_config(role: &str) -> String {
    lpnav_tests::repo_root()
        .join(format!("configs/zenoh/secure/{role}.json5"))
        .display()
        .to_string()
}

/// Router log lines of access-control refusals (Zenoh logs a decision once
/// per key and then caches it, so this counts refused keys, not messages) of `what` (e.g. `Put (ingress)`) on keys containing `key`.
fn refusals(router: &Proc, what: &str, key: &str) -> usize {
    router
        .output()
        .lines()
        .filter(|l| l.contains("unauthorized to") && l.contains(what) && l.contains(key))
        .count()
}

fn certs(dir: &Path, out: &str, router_ip: &str) -> Result<()> {
    let status = Command::new(lpnav_tests::repo_root().join("scripts/cluster-certs.sh"))
        .args([
            "--out",
            &dir.join(out).display().to_string(),
            "--router-ip",
            router_ip,
        ])
        .status()
        .context("running scripts/cluster-certs.sh")?;
    ensure!(
        status.success(),
        "scripts/cluster-certs.sh failed ({status})"
    );
    Ok(())
}

#[test]
fn secured_cluster_refuses_intruders_and_wrong_roles() {
    if let Err(e) = secured() {
        panic!("{e:#}");
    }
}

fn secured() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let work = dir.path().to_path_buf();
    let cluster = Cluster::up(
        &[
            "router", "learner", "actor1", "actor2", "observer", "robot", "intruder",
        ],
        &[],
    )
    .context("the cluster tests need root and iproute2 to create network namespaces")?;
    let router_ip = cluster.host("router")?.ip.clone();
    let tls_ep = format!("tls/{router_ip}:7447");
    // The shipped configs name certs/cluster/ relative to the working directory.
    certs(&work, "certs/cluster", &router_ip)?;
    certs(&work, "foreign", &router_ip)?;
    let cfg = lpnav_tests::small_config(&work, RUN, "");
    let text = std::fs::read_to_string(&cfg)?.replace(
        "telemetry_every = 0",
        "telemetry_every = 12\nweights_wait_s = 3.0",
    );
    std::fs::write(&cfg, text)?;
    let cfg_s = cfg.display().to_string();
    let run_dir = work.join("runs").join(RUN);
    let report = |line: String| eprintln!("[security] {line}");
    let spawn = |host: &str, label: &str, program: &str, args: Vec<String>| -> Result<Proc> {
        cluster.spawn_in(host, label, program, &args, &work, &[])
    };
    let role_args = |role: &str| s(&["--zenoh-config", &secure_config(role), "--connect", &tls_ep]);

    // Access-control decisions are logged at trace level: the refusals counted below.
    let router_cfg = secure_config("router");
    let mut router = cluster.spawn_in(
        "router",
        "zenohd",
        zenohd()?,
        &s(&["-c", &router_cfg]),
        &work,
        &[(
            "RUST_LOG",
            "warn,zenoh::net::routing::interceptor::access_control=trace",
        )],
    )?;
    std::thread::sleep(Duration::from_secs(1));
    router.check_running()?;

    let mut learner_args = s(&["learner", "--config", &cfg_s, "--client"]);
    learner_args.extend(role_args("learner"));
    let mut learner = spawn("learner", "learner", DRIVER, learner_args)?;
    let actor = |host: &str, seed: &str| -> Result<Proc> {
        let mut a = s(&[
            "actor",
            "--config",
            &cfg_s,
            "--client",
            "--actor-id",
            host,
            "--seed",
            seed,
        ]);
        a.extend(role_args("actor"));
        spawn(host, host, DRIVER, a)
    };
    let mut a1 = actor("actor1", "1")?;
    let mut a2 = actor("actor2", "2")?;
    let mut obs_args = s(&["telemetry", "--json", "--mode", "client", "--no-listen"]);
    obs_args.extend(role_args("observer"));
    let observer = spawn("observer", "observer", DRIVER, obs_args)?;
    wait_for(
        "3 PPO iterations on the secured cluster",
        Duration::from_secs(400),
        || {
            for p in [&mut router, &mut learner, &mut a1, &mut a2] {
                p.check_running()?;
            }
            Ok((scalar_rows(&run_dir).len() >= 3).then_some(()))
        },
    )?;
    let (v1, n1) = observed_version(&observer, "actor1");
    ensure!(
        n1 > 0,
        "the observer saw no actor telemetry through the secured router"
    );
    report(format!(
        "secured training: 3 iterations, observer saw actor1 at v{v1:?}"
    ));

    // 1. No certificate, or one from another CA: no session.
    let probe = |label: &str, args: Vec<String>| -> Result<(bool, String)> {
        let mut p = cluster.spawn_in("intruder", label, PROBE, &args, &work, &[])?;
        let status = p.wait_timeout(Duration::from_secs(60))?;
        Ok((status.success(), p.output()))
    };
    let plain = s(&[
        "--zenoh-config",
        &lpnav_tests::repo_root()
            .join("configs/zenoh/client.json5")
            .display()
            .to_string(),
        "--connect",
        &format!("tcp/{router_ip}:7447"),
        "join",
    ]);
    let no_cert = work.join("no-cert.json5");
    std::fs::write(&no_cert, "{ mode: \"client\", connect: { timeout_ms: 5000, exit_on_failure: true }, scouting: { multicast: { enabled: false } }, transport: { link: { tls: { root_ca_certificate: \"certs/cluster/ca.pem\" } } } }")?;
    let foreign = work.join("foreign.json5");
    std::fs::write(
        &foreign,
        std::fs::read_to_string(secure_config("actor"))?
            .replace("certs/cluster/actor", "foreign/actor"),
    )?;
    let mut join_refusals = 0;
    for (label, args) in [
        ("plain-tcp", plain),
        (
            "tls-no-cert",
            s(&[
                "--zenoh-config",
                &no_cert.display().to_string(),
                "--connect",
                &tls_ep,
                "join",
            ]),
        ),
        (
            "foreign-ca",
            s(&[
                "--zenoh-config",
                &foreign.display().to_string(),
                "--connect",
                &tls_ep,
                "join",
            ]),
        ),
    ] {
        let (joined, out) = probe(label, args)?;
        ensure!(
            !joined,
            "{label}: the intruder joined the secured cluster:\n{out}"
        );
        join_refusals += 1;
        report(format!(
            "{label}: refused ({})",
            out.lines().last().unwrap_or("").trim()
        ));
    }

    // 2. An actor's certificate putting weights: dropped at the router.
    let mut rogue = s(&["--run", RUN, "--train-config", &cfg_s]);
    rogue.extend(role_args("actor"));
    rogue.extend(s(&["put-weights", &ROGUE_VERSION.to_string(), "10"]));
    let (ok, out) = probe("rogue-weights", rogue)?;
    ensure!(
        ok,
        "the rogue actor could not even join with its certificate:\n{out}"
    );
    let before = scalar_rows(&run_dir).len();
    wait_for(
        "2 more iterations after the rogue put",
        Duration::from_secs(300),
        || {
            for p in [&mut learner, &mut a1, &mut a2] {
                p.check_running()?;
            }
            Ok((scalar_rows(&run_dir).len() >= before + 2).then_some(()))
        },
    )?;
    let weight_refusals = refusals(
        &router,
        "Put (ingress)",
        &format!("lpnav/{RUN}/weights/backbone"),
    );
    ensure!(
        weight_refusals > 0,
        "the router logged no refused weights put:\n{}",
        router.output()
    );

    // 3. An observer's certificate putting a goal: dropped; an operator's reaches the robot.
    let ckpt = std::fs::read_dir(run_dir.join("checkpoints"))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .context("no checkpoint to deploy")?;
    let mut robot_args = s(&[
        "deploy",
        "--weights",
        &ckpt.display().to_string(),
        "--duration",
        "25",
        "--source",
        "robot1",
        "--mode",
        "client",
        "--no-listen",
    ]);
    robot_args.extend(role_args("robot"));
    let mut robot = spawn("robot", "robot", DRIVER, robot_args)?;
    wait_for("the robot to take goals", Duration::from_secs(60), || {
        robot.check_running()?;
        Ok(robot.output().contains("taking goals").then_some(()))
    })?;
    let mut bad_goal = s(&["--run", "robot1"]);
    bad_goal.extend(role_args("observer"));
    bad_goal.extend(s(&["put-goal", "20"]));
    let (ok, out) = probe("observer-goal", bad_goal)?;
    ensure!(
        ok,
        "the observer could not join with its certificate:\n{out}"
    );
    let mut op_args = s(&[
        "goal",
        "--goal",
        "2,0",
        "--speed",
        "0.5",
        "--source",
        "robot1",
        "--duration",
        "2",
        "--mode",
        "client",
        "--no-listen",
    ]);
    op_args.extend(role_args("operator"));
    let mut operator = spawn("observer", "operator", DRIVER, op_args)?;
    let op_status = operator.wait_timeout(Duration::from_secs(60))?;
    ensure!(
        op_status.success(),
        "the operator's goal stream failed:\n{}",
        operator.output()
    );
    let sent = number_after(&operator.output(), "sent ").context("no count from lpnav goal")?;
    let robot_status = robot.wait_timeout(Duration::from_secs(60))?;
    let robot_out = robot.output();
    ensure!(robot_status.success(), "the robot failed:\n{robot_out}");
    let received = number_after(&robot_out, "goals received ")
        .context(format!("no goal count from the robot:\n{robot_out}"))?;
    ensure!(received > 0 && received <= sent, "the robot received {received} goals, the operator sent {sent} (the observer's 20 must not arrive)");
    let goal_refusals = refusals(&router, "Put (ingress)", "lpnav/robot1/goal");
    ensure!(goal_refusals > 0, "the router logged no refused goal put");

    // The actors never ran the intruder's weights.
    let learner_out = learner.interrupt(Duration::from_secs(30))?;
    let last = scalar_rows(&run_dir)
        .last()
        .map(|r| r[0] as u64)
        .unwrap_or(0);
    for a in [&mut a1, &mut a2] {
        let out = a.interrupt(Duration::from_secs(20))?;
        let v = number_after(&out, "weights v").context(format!("no actor summary:\n{out}"))?;
        ensure!(
            v <= last,
            "an actor ran weights v{v}, the learner only reached v{last}:\n{out}"
        );
    }
    let (seen, _) = observed_version(&observer, "actor1");
    ensure!(
        seen.unwrap_or(0) < ROGUE_VERSION,
        "actor1 telemetry shows the intruder's version {seen:?}"
    );
    report(format!(
        "rejected attempts: joins {join_refusals} of 3; rogue weights 10 sent, 0 ran on an actor (router refusal log lines {weight_refusals}); observer goals 20 sent, 0 reached the robot (router refusal log lines {goal_refusals}); the robot got {received} of the operator's {sent} goals"
    ));
    report(format!("learner:\n{learner_out}"));
    Ok(())
}
