//! The command-line surface, shared by the `lpnav-telemetry` binary and the
//! main `lpnav` CLI (which flattens [`BusArgs`] and embeds the argument
//! structs as its `telemetry`, `record` and `replay` subcommands).
use crate::demo::{publish_demo, DemoOptions};
use crate::error::TelemetryError;
use crate::live::{serve, LiveOptions};
use crate::record::{record, Compression, RecordOptions};
use crate::replay::{replay, ReplayOptions};
use crate::watch::{watch, WatchOptions};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

pub use lpnav_bus::cli::BusArgs;

fn seconds(s: &str) -> Result<Duration, String> {
    let v: f64 = s.parse().map_err(|e| format!("`{s}` is not a number of seconds: {e}"))?;
    Duration::try_from_secs_f64(v).map_err(|e| format!("`{s}` is not a valid duration: {e}"))
}

#[derive(Debug, Clone, clap::Args)]
pub struct WatchArgs {
    /// Key expression to watch.
    #[arg(long, default_value_t = lpnav_proto::keys::telemetry_everywhere())]
    pub key: String,
    /// Print one JSON object per message (header + telemetry, or the body of
    /// episode stats, goals, hellos and curriculum updates as `message`;
    /// trajectory, demo and weights messages with their header only)
    /// instead of the view.
    #[arg(long)]
    pub json: bool,
    /// Stop after this many seconds.
    #[arg(long, value_name = "S", value_parser = seconds)]
    pub duration: Option<Duration>,
    /// Serve the streams to the Foxglove app (WebSocket, Foxglove's v1
    /// protocol, subprotocol foxglove.sdk.v1) instead of the terminal view; in the app:
    /// Open connection -> Foxglove WebSocket -> ws://HOST:PORT.
    #[arg(long)]
    pub foxglove: bool,
    /// Port of the Foxglove server (0: any free port, printed).
    #[arg(long, value_name = "P", default_value_t = crate::live::DEFAULT_PORT, requires = "foxglove")]
    pub port: u16,
    /// Interface of the Foxglove server. The protocol has no authentication:
    /// only widen this on a trusted network.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1", requires = "foxglove")]
    pub host: String,
    /// Obstacles to show in Foxglove (JSON or TOML LayoutSpec, e.g. the
    /// `layout.json` that `lpnav deploy --out` writes).
    #[arg(long, value_name = "FILE", requires = "foxglove")]
    pub layout: Option<PathBuf>,
}

#[derive(Debug, Clone, clap::Args)]
pub struct RecordArgs {
    /// Output MCAP file.
    pub out: PathBuf,
    /// Key expression to record.
    #[arg(long, default_value_t = lpnav_proto::keys::telemetry_everywhere())]
    pub key: String,
    /// Chunk compression.
    #[arg(long, value_enum, default_value_t = Compression::Zstd)]
    pub compression: Compression,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long, value_name = "S", value_parser = seconds)]
    pub duration: Option<Duration>,
    /// The scene's layout (JSON or TOML LayoutSpec, e.g. the `layout.json`
    /// that `lpnav deploy --out` writes): its obstacles go in once as a
    /// Foxglove scene.
    #[arg(long, value_name = "FILE")]
    pub layout: Option<PathBuf>,
}

/// Reads a layout file (JSON or TOML by extension) for the obstacle scene.
pub fn read_layout(path: &std::path::Path) -> Result<lpnav_proto::layout::LayoutSpec, TelemetryError> {
    let bad = |reason: String| TelemetryError::Layout { path: path.into(), reason };
    let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    match path.extension().and_then(|e| e.to_str()) {
        Some("json") => serde_json::from_str(&text).map_err(|e| bad(e.to_string())),
        Some("toml") => toml::from_str(&text).map_err(|e| bad(e.to_string())),
        _ => Err(bad("expected a .json or .toml file".into())),
    }
}

#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// MCAP file written by `record`.
    pub input: PathBuf,
    /// Playback speed: 1 = as recorded, 2 = twice as fast, inf = no pauses.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
}

#[derive(Debug, Clone, clap::Args)]
pub struct DemoArgs {
    /// Source segment of the keys (lpnav/SOURCE/telemetry/demo-N).
    #[arg(long, default_value = "demo")]
    pub source: String,
    /// Number of streams.
    #[arg(long, default_value_t = 1)]
    pub streams: usize,
    /// Messages per second per stream.
    #[arg(long, default_value_t = 50.0)]
    pub rate: f64,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long, value_name = "S", value_parser = seconds)]
    pub duration: Option<Duration>,
}

/// A flag set by Ctrl-C (SIGINT) or SIGTERM, so long commands end cleanly
/// (a recording gets its summary and footer).
pub fn stop_on_signals() -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    let spawned = std::thread::Builder::new().name("lpnav-signals".into()).spawn(move || {
        let runtime = match tokio::runtime::Builder::new_current_thread().enable_io().build() {
            Ok(rt) => rt,
            Err(e) => {
                eprintln!("lpnav-telemetry: cannot watch for Ctrl-C ({e}); stop with --duration");
                return;
            }
        };
        runtime.block_on(async {
            let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(s) => Some(s),
                Err(e) => {
                    eprintln!("lpnav-telemetry: cannot watch for SIGTERM: {e}");
                    None
                }
            };
            let terminated = async {
                match term.as_mut() {
                    Some(s) => {
                        s.recv().await;
                    }
                    None => std::future::pending::<()>().await,
                }
            };
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = terminated => {}
            }
        });
        flag.store(true, Ordering::Relaxed);
    });
    if let Err(e) = spawned {
        eprintln!("lpnav-telemetry: cannot start the signal thread ({e}); stop with --duration");
    }
    stop
}

/// `watch --foxglove`: the Foxglove WebSocket server until Ctrl-C or the
/// duration, then a summary.
pub fn run_foxglove(bus_args: &BusArgs, args: &WatchArgs) -> Result<(), TelemetryError> {
    let bus = bus_args.open("telemetry", "telemetry-foxglove")?;
    let stop = stop_on_signals();
    let options = LiveOptions {
        key_expr: args.key.clone(),
        host: args.host.clone(),
        port: args.port,
        duration: args.duration,
        obstacles: match &args.layout {
            Some(path) => read_layout(path)?.obstacles,
            None => Vec::new(),
        },
        ..Default::default()
    };
    let summary = serve(&bus, &options, &stop, |port| {
        // One line on stdout that scripts (and tests) can wait for.
        println!("lpnav-telemetry: Foxglove WebSocket server on ws://{}:{port} serving `{}` (Ctrl-C to stop)", args.host, args.key);
        let _ = std::io::stdout().flush();
    })?;
    print!("{summary}");
    bus.close()?;
    Ok(())
}

/// `watch`: the live view (or JSON lines), then a summary; with
/// `--foxglove`, [`run_foxglove`].
pub fn run_watch(bus_args: &BusArgs, args: &WatchArgs) -> Result<(), TelemetryError> {
    if args.foxglove {
        return run_foxglove(bus_args, args);
    }
    let bus = bus_args.open("telemetry", "telemetry-watch")?;
    let stop = stop_on_signals();
    let options = WatchOptions { key_expr: args.key.clone(), json: args.json, duration: args.duration, ..Default::default() };
    let stdout = std::io::stdout();
    let fancy = !args.json && stdout.is_terminal();
    let mut out = stdout.lock();
    if fancy {
        // Alternate screen, cursor hidden; restored before the summary.
        out.write_all(b"\x1b[?1049h\x1b[?25l").map_err(TelemetryError::Output)?;
    }
    let result = watch(&bus, &options, &stop, &mut out);
    if fancy {
        out.write_all(b"\x1b[?25h\x1b[?1049l").map_err(TelemetryError::Output)?;
        out.flush().map_err(TelemetryError::Output)?;
    }
    drop(out);
    let summary = result?;
    // JSON goes to stdout for piping: keep the summary out of it.
    if args.json {
        eprint!("{summary}");
    } else {
        print!("{summary}");
    }
    bus.close()?;
    Ok(())
}

/// `record`: MCAP until Ctrl-C or the duration, then a summary.
pub fn run_record(bus_args: &BusArgs, args: &RecordArgs) -> Result<(), TelemetryError> {
    let bus = bus_args.open("telemetry", "telemetry-record")?;
    let stop = stop_on_signals();
    let options = RecordOptions {
        key_expr: args.key.clone(),
        compression: args.compression,
        duration: args.duration,
        progress: std::io::stderr().is_terminal(),
        obstacles: match &args.layout {
            Some(path) => read_layout(path)?.obstacles,
            None => Vec::new(),
        },
        ..Default::default()
    };
    eprintln!("lpnav-telemetry: recording `{}` to {} (Ctrl-C to stop)", args.key, args.out.display());
    let summary = record(&bus, &args.out, &options, &stop)?;
    print!("{summary}");
    bus.close()?;
    Ok(())
}

/// `replay`: republish a recording's raw channels at the recorded pace.
pub fn run_replay(bus_args: &BusArgs, args: &ReplayArgs) -> Result<(), TelemetryError> {
    let bus = bus_args.open("telemetry", "telemetry-replay")?;
    let stop = stop_on_signals();
    let options = ReplayOptions { speed: args.speed, progress: std::io::stderr().is_terminal(), ..Default::default() };
    let summary = replay(&bus, &args.input, &options, &stop)?;
    print!("{summary}");
    bus.close()?;
    Ok(())
}

/// `publish-demo`: synthetic telemetry until Ctrl-C or the duration.
pub fn run_publish_demo(bus_args: &BusArgs, args: &DemoArgs) -> Result<(), TelemetryError> {
    let bus = bus_args.open(&args.source, "telemetry-demo")?;
    let stop = stop_on_signals();
    let options =
        DemoOptions { source: args.source.clone(), streams: args.streams, rate_hz: args.rate, duration: args.duration };
    eprintln!(
        "lpnav-telemetry: publishing {} demo stream(s) at {} Hz on lpnav/{}/telemetry/demo-* (Ctrl-C to stop)",
        options.streams.max(1),
        options.rate_hz,
        options.source
    );
    let started = std::time::Instant::now();
    let sent = publish_demo(&bus, &options, &stop)?;
    let secs = started.elapsed().as_secs_f64().max(1e-9);
    println!("published {sent} messages ({:.1}/s) in {secs:.1} s", sent as f64 / secs);
    bus.close()?;
    Ok(())
}

/// The `lpnav-telemetry` binary's arguments.
#[derive(Debug, clap::Parser)]
#[command(name = "lpnav-telemetry", version, about = "Watch, record and replay lpnav telemetry over Zenoh")]
pub struct Cli {
    #[command(flatten)]
    pub bus: BusArgs,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Live view of telemetry streams (or JSON lines with --json, or the
    /// Foxglove app with --foxglove).
    Watch(WatchArgs),
    /// Record to MCAP (Foxglove channels + lossless raw envelopes).
    Record(RecordArgs),
    /// Republish a recording at the recorded pace.
    Replay(ReplayArgs),
    /// Publish synthetic 50 Hz telemetry (to try the tools without a robot).
    PublishDemo(DemoArgs),
}

impl Cli {
    pub fn run(&self) -> Result<(), TelemetryError> {
        match &self.command {
            Command::Watch(a) => run_watch(&self.bus, a),
            Command::Record(a) => run_record(&self.bus, a),
            Command::Replay(a) => run_replay(&self.bus, a),
            Command::PublishDemo(a) => run_publish_demo(&self.bus, a),
        }
    }
}
