//! Live Foxglove: lpnav telemetry from Zenoh, served to the Foxglove app by
//! the `foxglove` crate's WebSocket server. Foxglove's v1 WebSocket protocol:
//! the 0.30 server negotiates it as subprotocol `foxglove.sdk.v1` (or
//! `foxglove.sdk.v1.1`) and refuses a client that offers only the older name
//! `foxglove.websocket.v1` (HTTP 400, measured with a Python client).
//!
//! Every Telemetry stream `<key>` becomes the channels the recorder writes
//! to MCAP ([`crate::record`]): `<key>/pose` (`foxglove.PoseInFrame`),
//! `<key>/tf` (`foxglove.FrameTransform`), `<key>/rays`
//! (`foxglove.PointCloud`) and `<key>/scene` (`foxglove.SceneUpdate`, the
//! goal on change and at least once a second), all protobuf with the SDK's
//! schemas, plus `/lpnav/obstacles` once a second when a layout is given.
//! A channel is advertised when its stream's first message arrives, so the
//! app lists robots, actors and replays as they appear. The log time of a
//! message is its receive time, the messages' own timestamps the sender's.
//!
//! The server binds 127.0.0.1 by default: the protocol has no
//! authentication, so exposing it on other interfaces is an explicit choice
//! (`--host`).
use crate::error::TelemetryError;
use crate::foxglove as fx;
use crate::rays::RayTable;
use crate::record::{GoalPacer, OBSTACLES_TOPIC};
use foxglove::messages::{FrameTransform, PointCloud, PoseInFrame, SceneUpdate};
use foxglove::{Channel, Context};
use lpnav_bus::{Bus, RawSample};
use lpnav_proto::envelope::{self, MessageKind};
use lpnav_proto::layout::BoxObstacle;
use lpnav_proto::messages::Telemetry;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Foxglove's default WebSocket port (what the app's "Open connection" offers).
pub const DEFAULT_PORT: u16 = 8765;

/// What to serve and where.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// Key expression to subscribe to.
    pub key_expr: String,
    /// Interface to listen on.
    pub host: String,
    /// TCP port (0: any free port, reported to `on_ready`).
    pub port: u16,
    /// Stop after this long (`None`: until stopped).
    pub duration: Option<Duration>,
    /// Ray geometry for the point clouds.
    pub rays: RayTable,
    /// Obstacles to show as a scene (empty: none).
    pub obstacles: Vec<BoxObstacle>,
}

impl Default for LiveOptions {
    fn default() -> Self {
        Self {
            key_expr: lpnav_proto::keys::telemetry_everywhere(),
            host: "127.0.0.1".into(),
            port: DEFAULT_PORT,
            duration: None,
            rays: RayTable::builtin(),
            obstacles: Vec::new(),
        }
    }
}

/// Counters of a live session.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LiveSummary {
    /// The port the server listened on.
    pub port: u16,
    /// Telemetry samples turned into Foxglove messages, per stream key.
    pub per_stream: BTreeMap<String, u64>,
    /// Samples that were not lpnav envelopes, or Telemetry whose body did not
    /// decode (skipped, logged once per kind of error).
    pub skipped: u64,
    /// Envelopes of other kinds (no Foxglove view; not served).
    pub other_kinds: u64,
    pub elapsed: Duration,
}

impl std::fmt::Display for LiveSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let total: u64 = self.per_stream.values().sum();
        writeln!(
            f,
            "served {total} telemetry messages from {} streams on port {} in {:.1} s ({} skipped, {} of other kinds)",
            self.per_stream.len(),
            self.port,
            self.elapsed.as_secs_f64(),
            self.skipped,
            self.other_kinds
        )?;
        for (key, n) in &self.per_stream {
            writeln!(f, "  {key}: {n}")?;
        }
        Ok(())
    }
}

struct StreamChannels {
    pose: Channel<PoseInFrame>,
    tf: Channel<FrameTransform>,
    rays: Channel<PointCloud>,
    scene: Channel<SceneUpdate>,
    goal: GoalPacer,
}

impl StreamChannels {
    fn new(ctx: &Arc<Context>, key: &str) -> Self {
        Self {
            pose: ctx.channel_builder(format!("{key}/pose")).build(),
            tf: ctx.channel_builder(format!("{key}/tf")).build(),
            rays: ctx.channel_builder(format!("{key}/rays")).build(),
            scene: ctx.channel_builder(format!("{key}/scene")).build(),
            goal: GoalPacer::default(),
        }
    }
}

/// Turns samples into Foxglove messages on a context's channels.
struct Bridge {
    ctx: Arc<Context>,
    rays: RayTable,
    streams: HashMap<String, StreamChannels>,
    obstacles: Option<(Channel<SceneUpdate>, SceneUpdate)>,
    last_obstacles: Option<Instant>,
    logged_errors: BTreeSet<String>,
    summary: LiveSummary,
}

impl Bridge {
    fn log_once(&mut self, class: String, text: String) {
        if self.logged_errors.insert(class.clone()) {
            eprintln!("lpnav-telemetry foxglove: {text} (further `{class}` cases are only counted)");
        }
    }

    fn write(&mut self, sample: &RawSample) {
        let kind = match envelope::peek(&sample.payload) {
            Ok((kind, _, _)) => kind,
            Err(e) => {
                self.summary.skipped += 1;
                let class = lpnav_bus::decode_error_class(&e).to_string();
                self.log_once(class, format!("skipping a non-lpnav sample on `{}`: {e}", sample.key));
                return;
            }
        };
        if kind != MessageKind::Telemetry {
            self.summary.other_kinds += 1;
            return;
        }
        let t = match envelope::decode::<Telemetry>(&sample.payload) {
            Ok(env) => env,
            Err(e) => {
                self.summary.skipped += 1;
                self.log_once("telemetry_body".into(), format!("telemetry on `{}` skipped: {e}", sample.key));
                return;
            }
        };
        let (log_time, stamp) = (sample.received_ns, t.header.timestamp_ns);
        let ctx = Arc::clone(&self.ctx);
        let channels = self.streams.entry(sample.key.clone()).or_insert_with(|| StreamChannels::new(&ctx, &sample.key));
        let goal_due = channels.goal.due(t.message.goal_world, log_time);
        let derived = fx::derive(&t.message, stamp, &sample.key, &self.rays, goal_due);
        channels.pose.log_with_time(&derived.pose, log_time);
        channels.tf.log_with_time(&derived.tf, log_time);
        channels.rays.log_with_time(&derived.rays, log_time);
        if let Some(scene) = &derived.scene {
            channels.scene.log_with_time(scene, log_time);
        }
        *self.summary.per_stream.entry(sample.key.clone()).or_insert(0) += 1;
    }

    /// The obstacle scene once a second, so a client that connects late sees it.
    fn obstacles_if_due(&mut self) {
        let Some((channel, scene)) = &self.obstacles else { return };
        if self.last_obstacles.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
            channel.log(scene);
            self.last_obstacles = Some(Instant::now());
        }
    }
}

/// Serves `options.key_expr` to Foxglove clients until `stop` is set or
/// `options.duration` has passed. `on_ready` gets the bound port once the
/// server accepts connections.
pub fn serve(
    bus: &Bus,
    options: &LiveOptions,
    stop: &AtomicBool,
    on_ready: impl FnOnce(u16),
) -> Result<LiveSummary, TelemetryError> {
    let address = format!("{}:{}", options.host, options.port);
    let subscriber = bus.raw_subscriber(&options.key_expr)?;
    // Its own context: several servers (tests, two views) never share channels.
    let ctx = Context::new();
    let server = ctx
        .websocket_server()
        .name(format!("lpnav {}", options.key_expr))
        .bind(options.host.clone(), options.port)
        .start_blocking()
        .map_err(|e| TelemetryError::Foxglove { address: address.clone(), reason: e.to_string() })?;
    let port = server.port();
    let obstacles = (!options.obstacles.is_empty()).then(|| {
        let channel = ctx.channel_builder(OBSTACLES_TOPIC).build::<SceneUpdate>();
        (channel, fx::obstacle_scene(&options.obstacles, now_ns()))
    });
    let mut bridge = Bridge {
        ctx: Arc::clone(&ctx),
        rays: options.rays.clone(),
        streams: HashMap::new(),
        obstacles,
        last_obstacles: None,
        logged_errors: BTreeSet::new(),
        summary: LiveSummary { port, ..Default::default() },
    };
    on_ready(port);
    let started = Instant::now();
    let poll = Duration::from_millis(50);
    let result: Result<(), TelemetryError> = loop {
        if stop.load(Ordering::Relaxed) || options.duration.is_some_and(|d| started.elapsed() >= d) {
            break Ok(());
        }
        bridge.obstacles_if_due();
        match subscriber.recv_timeout(poll) {
            Ok(Some(sample)) => bridge.write(&sample),
            Ok(None) => {}
            Err(e) => break Err(e.into()),
        }
    };
    server.stop().wait_blocking();
    result?;
    let mut summary = bridge.summary;
    summary.elapsed = started.elapsed();
    Ok(summary)
}

fn now_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}
