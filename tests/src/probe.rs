//! `lpnav-probe`: what the security tests run as an intruder or a
//! misbehaving member of a cluster. It joins the bus with a given Zenoh
//! config (a role's certificate, none, a foreign CA's) and
//!
//!   join                  says whether the session opened (exit 0) or why not (exit 2)
//!   put-weights V N       puts N well-formed backbone weights of version V on
//!                         `lpnav/<run>/weights/backbone`: weights every actor
//!                         would adopt if they reached it
//!   put-goal N            puts N goals on `lpnav/<run>/goal`
//!
//!   lpnav-probe --zenoh-config F --connect EP --run R [--train-config T] COMMAND ...
use anyhow::{bail, Context, Result};
use lpnav_bus::{Bus, BusConfig, Mode};
use lpnav_model::{BackboneActorCritic, NamedState};
use lpnav_proto::messages::{NavGoal, WeightsUpdate};
use std::time::Duration;

fn main() {
    match run() {
        Ok(()) => {}
        Err(e) => {
            eprintln!("lpnav-probe: {e:#}");
            std::process::exit(2);
        }
    }
}

fn run() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut config = None;
    let mut connect = None;
    let mut run_id = "default".to_string();
    let mut train = None;
    let mut rest = vec![];
    let mut it = args.into_iter();
    while let Some(a) = it.next() {
        let mut value = |name: &str| it.next().with_context(|| format!("{name} needs a value"));
        match a.as_str() {
            "--zenoh-config" => config = Some(value("--zenoh-config")?),
            "--connect" => connect = Some(value("--connect")?),
            "--run" => run_id = value("--run")?,
            "--train-config" => train = Some(value("--train-config")?),
            _ => rest.push(a),
        }
    }
    let connect = connect.context("--connect is required")?;
    let mut cfg = BusConfig::client_of(&run_id, &connect).with_sender("probe");
    if let Some(c) = &config {
        cfg = cfg.with_config_file(c);
    }
    cfg = cfg.with_mode(Mode::Client);
    let bus = Bus::open(&cfg).context("joining the bus")?;
    let command = rest.first().map(String::as_str).unwrap_or("join");
    let number = |i: usize, what: &str| -> Result<u64> {
        rest.get(i)
            .with_context(|| format!("{command} needs {what}"))?
            .parse()
            .with_context(|| format!("{what} must be a number"))
    };
    match command {
        "join" => println!("joined as {}", bus.zenoh_id()),
        "put-weights" => {
            let version = number(1, "a version")?;
            let count = number(2, "a count")?;
            // The actors' own model config, so nothing but the router stops them.
            let train = train.context("put-weights needs --train-config (the run's TOML)")?;
            let file = lpnav::train::TrainFile::load(std::path::Path::new(&train))?;
            let model = BackboneActorCritic::new(file.model.clone(), tch::Device::Cpu)?;
            let mut update: WeightsUpdate = model.to_policy_update("backbone", version)?;
            update.version = version;
            let publisher = bus.publisher::<WeightsUpdate>(&bus.keys().weights("backbone"))?;
            for _ in 0..count {
                publisher.send(&update)?;
                std::thread::sleep(Duration::from_millis(200));
            }
            println!("put {count} weights v{version}");
        }
        "put-goal" => {
            let count = number(1, "a count")?;
            let publisher = bus.publisher::<NavGoal>(&bus.keys().goal())?;
            for _ in 0..count {
                publisher.send(&NavGoal {
                    goal_body: [2.0, 0.0],
                    speed: 0.5,
                    stamp_ns: lpnav_proto::envelope::now_ns(),
                })?;
                std::thread::sleep(Duration::from_millis(100));
            }
            println!("put {count} goals");
        }
        other => bail!("unknown command `{other}`: join, put-weights, put-goal"),
    }
    // Give the last puts time to leave before the session closes.
    std::thread::sleep(Duration::from_millis(500));
    Ok(())
}
