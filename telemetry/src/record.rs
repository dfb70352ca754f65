//! Recording lpnav messages to MCAP.
//!
//! Per stream (Zenoh key) the file gets:
//!
//! | topic | schema | encoding | content |
//! |---|---|---|---|
//! | `<key>` | `lpnav.<Kind>` (e.g. `lpnav.Telemetry`) | `lpnav-envelope` | the received envelope bytes, unchanged (lossless; what `replay` republishes) |
//! | `<key>/pose` | `foxglove.PoseInFrame` | `protobuf` | base pose in `world` |
//! | `<key>/tf` | `foxglove.FrameTransform` | `protobuf` | `world` to `<key>/base` |
//! | `<key>/rays` | `foxglove.PointCloud` | `protobuf` | ray returns as points in `<key>/base` |
//! | `<key>/scene` | `foxglove.SceneUpdate` | `protobuf` | the goal (on change, at most 1 s apart) |
//!
//! plus `/lpnav/obstacles` (`foxglove.SceneUpdate`) once, when the caller
//! passes obstacles. The Foxglove schemas are the `foxglove` crate's own
//! (protobuf `FileDescriptorSet`s, schema encoding `protobuf`), the same
//! messages the live server ([`crate::live`]) sends. Only Telemetry gets the
//! Foxglove channels; other kinds
//! are kept raw. Log time is the local receive time, publish time the
//! sender's header timestamp; the raw channel's sequence is the header seq.
//!
//! Durability: the writer buffers the open chunk in memory and writes it
//! whole (MCAP's no-seek mode), and [`McapRecorder`] ends the chunk at least
//! every [`RecordOptions::flush_every`] (default 0.5 s). A recorder killed
//! outright leaves a file without summary or footer whose complete chunks all
//! read back ([`crate::replay::read_recording`] reads such files).
use crate::error::TelemetryError;
use crate::foxglove;
use crate::rays::RayTable;
use lpnav_bus::{Bus, RawSample};
use lpnav_proto::envelope::{self, MessageKind};
use lpnav_proto::layout::BoxObstacle;
use lpnav_proto::messages::Telemetry;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Message encoding of the raw channels.
pub const RAW_MESSAGE_ENCODING: &str = "lpnav-envelope";
/// Schema encoding of the raw channels: the schema data is a description.
pub const RAW_SCHEMA_ENCODING: &str = "lpnav-envelope-doc";
/// Where the obstacle scene goes.
pub const OBSTACLES_TOPIC: &str = "/lpnav/obstacles";

/// The schema text of every raw channel.
pub const RAW_SCHEMA_TEXT: &str = "\
lpnav envelope (see lpnav-proto, module `envelope`): each message is the exact byte \
string published on Zenoh.\n\
bytes 0..4: magic \"LPNV\"; 4..6: schema version, u16 little-endian; 6: message kind tag \
(1 trajectory, 2 demo, 3 weights, 4 episode stats, 5 telemetry, 6 actor hello, 7 nav goal); \
7: reserved 0.\n\
then bincode 2 (serde, standard config: little-endian, varint integers) of the Header \
{run_id: String, sender_id: String, seq: u64, timestamp_ns: u64}, then bincode of the body \
of the named kind (lpnav_proto::messages). Varints: < 251 one byte; 251 + u16 LE; 252 + u32 LE; \
253 + u64 LE. Strings and byte strings: varint length then bytes. f32/f64: little-endian IEEE.";

/// Schema name of the raw channel for a kind: `lpnav.Telemetry`, ...
pub fn raw_schema_name(kind: MessageKind) -> String {
    format!("lpnav.{kind:?}")
}

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Compression {
    None,
    #[default]
    Zstd,
    Lz4,
}

impl Compression {
    fn to_mcap(self) -> Option<mcap::Compression> {
        match self {
            Compression::None => None,
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::Lz4 => Some(mcap::Compression::Lz4),
        }
    }
}

/// What and how to record.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// Key expression to subscribe to.
    pub key_expr: String,
    pub compression: Compression,
    /// Stop after this long (`None`: until stopped).
    pub duration: Option<Duration>,
    /// End the open chunk at least this often (bounds loss on a kill).
    pub flush_every: Duration,
    /// Ray geometry for the point clouds.
    pub rays: RayTable,
    /// Obstacles to write once as a scene (empty: none).
    pub obstacles: Vec<BoxObstacle>,
    /// Show a progress line on a terminal.
    pub progress: bool,
}

impl Default for RecordOptions {
    fn default() -> Self {
        Self {
            key_expr: lpnav_proto::keys::telemetry_everywhere(),
            compression: Compression::Zstd,
            duration: None,
            flush_every: Duration::from_millis(500),
            rays: RayTable::builtin(),
            obstacles: Vec::new(),
            progress: false,
        }
    }
}

/// Counters of a recording.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecordSummary {
    pub path: PathBuf,
    /// Envelopes written to raw channels.
    pub messages: u64,
    /// Envelopes per stream key.
    pub per_stream: BTreeMap<String, u64>,
    /// Foxglove messages written alongside.
    pub derived_messages: u64,
    /// Samples that were not lpnav envelopes (not recorded).
    pub undecodable: u64,
    /// Telemetry kept raw but without Foxglove channels (body did not decode).
    pub telemetry_body_errors: u64,
    pub chunks_flushed: u64,
    pub elapsed: Duration,
}

impl std::fmt::Display for RecordSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let secs = self.elapsed.as_secs_f64().max(1e-9);
        writeln!(
            f,
            "recorded {} messages ({:.1}/s) from {} streams in {:.1} s to {} (+{} Foxglove messages, {} undecodable skipped)",
            self.messages,
            self.messages as f64 / secs,
            self.per_stream.len(),
            secs,
            self.path.display(),
            self.derived_messages,
            self.undecodable
        )?;
        for (key, n) in &self.per_stream {
            writeln!(f, "  {key}: {n}")?;
        }
        Ok(())
    }
}

struct TelemetryChannels {
    pose: u16,
    tf: u16,
    rays: u16,
    scene: u16,
    goal: GoalPacer,
}

/// Sends the goal scene when the goal moved, and at least once a second so a
/// viewer that joins late (or seeks) still finds it.
#[derive(Debug, Default)]
pub(crate) struct GoalPacer {
    last_goal: Option<[f32; 2]>,
    last_goal_ns: u64,
}

impl GoalPacer {
    /// Whether the goal scene is due at `now_ns`; if so, counts it as sent.
    pub(crate) fn due(&mut self, goal: [f32; 2], now_ns: u64) -> bool {
        let due = self.last_goal != Some(goal) || now_ns.saturating_sub(self.last_goal_ns) >= 1_000_000_000;
        if due {
            self.last_goal = Some(goal);
            self.last_goal_ns = now_ns;
        }
        due
    }
}

struct StreamChannels {
    raw: u16,
    telemetry: Option<TelemetryChannels>,
}

/// An MCAP file being written; feed it samples, then [`finish`](Self::finish).
pub struct McapRecorder<W: Write + Seek> {
    writer: mcap::Writer<W>,
    path: PathBuf,
    rays: RayTable,
    obstacles: Vec<BoxObstacle>,
    obstacles_written: bool,
    schemas: HashMap<String, u16>,
    streams: HashMap<String, StreamChannels>,
    flush_every: Duration,
    last_flush: Instant,
    logged_errors: BTreeSet<&'static str>,
    summary: RecordSummary,
    started: Instant,
}

impl McapRecorder<BufWriter<File>> {
    /// Creates (truncates) `path`.
    pub fn create(path: &Path, options: &RecordOptions) -> Result<Self, TelemetryError> {
        let file = File::create(path)
            .map_err(|source| TelemetryError::Io { action: "creating", path: path.into(), source })?;
        Self::new(BufWriter::new(file), path, options)
    }
}

impl<W: Write + Seek> McapRecorder<W> {
    /// Writes the MCAP header to `out`; `path` names it in errors.
    pub fn new(out: W, path: &Path, options: &RecordOptions) -> Result<Self, TelemetryError> {
        let writer = mcap::WriteOptions::new()
            .compression(options.compression.to_mcap())
            .profile("")
            .library(concat!("lpnav-telemetry/", env!("CARGO_PKG_VERSION")))
            // Buffer each chunk and write it whole: the file never holds a
            // half-written chunk with unpatched lengths.
            .disable_seeking(true)
            .chunk_size(Some(1 << 20))
            .create(out)
            .map_err(|source| TelemetryError::Mcap { action: "starting the file", path: path.into(), source })?;
        Ok(Self {
            writer,
            path: path.into(),
            rays: options.rays.clone(),
            obstacles: options.obstacles.clone(),
            obstacles_written: false,
            schemas: HashMap::new(),
            streams: HashMap::new(),
            flush_every: options.flush_every,
            last_flush: Instant::now(),
            logged_errors: BTreeSet::new(),
            summary: RecordSummary { path: path.into(), ..Default::default() },
            started: Instant::now(),
        })
    }

    fn mcap_err(&self, action: &'static str) -> impl FnOnce(mcap::McapError) -> TelemetryError + '_ {
        move |source| TelemetryError::Mcap { action, path: self.path.clone(), source }
    }

    fn schema_id(&mut self, name: &str, encoding: &str, data: &[u8]) -> Result<u16, TelemetryError> {
        if let Some(&id) = self.schemas.get(name) {
            return Ok(id);
        }
        let id = self
            .writer
            .add_schema(name, encoding, data)
            .map_err(|source| TelemetryError::Mcap { action: "adding a schema", path: self.path.clone(), source })?;
        self.schemas.insert(name.to_string(), id);
        Ok(id)
    }

    fn add_channel(&mut self, schema_id: u16, topic: &str, encoding: &str) -> Result<u16, TelemetryError> {
        self.writer
            .add_channel(schema_id, topic, encoding, &BTreeMap::new())
            .map_err(|source| TelemetryError::Mcap { action: "adding a channel", path: self.path.clone(), source })
    }

    /// A protobuf channel with the SDK's schema of `T`.
    fn foxglove_channel<T: ::foxglove::Encode>(&mut self, topic: &str) -> Result<u16, TelemetryError> {
        let schema = foxglove::schema_of::<T>();
        let schema_id = self.schema_id(&schema.name, &schema.encoding, &schema.data)?;
        self.add_channel(schema_id, topic, foxglove::MESSAGE_ENCODING)
    }

    fn stream(&mut self, key: &str, kind: MessageKind) -> Result<&mut StreamChannels, TelemetryError> {
        use ::foxglove::messages::{FrameTransform, PointCloud, PoseInFrame, SceneUpdate};
        if !self.streams.contains_key(key) {
            let schema_id = self.schema_id(&raw_schema_name(kind), RAW_SCHEMA_ENCODING, RAW_SCHEMA_TEXT.as_bytes())?;
            let raw = self.add_channel(schema_id, key, RAW_MESSAGE_ENCODING)?;
            let telemetry = if kind == MessageKind::Telemetry {
                Some(TelemetryChannels {
                    pose: self.foxglove_channel::<PoseInFrame>(&format!("{key}/pose"))?,
                    tf: self.foxglove_channel::<FrameTransform>(&format!("{key}/tf"))?,
                    rays: self.foxglove_channel::<PointCloud>(&format!("{key}/rays"))?,
                    scene: self.foxglove_channel::<SceneUpdate>(&format!("{key}/scene"))?,
                    goal: GoalPacer::default(),
                })
            } else {
                None
            };
            self.streams.insert(key.to_string(), StreamChannels { raw, telemetry });
        }
        self.streams.get_mut(key).ok_or_else(|| TelemetryError::InvalidOption {
            option: "stream",
            reason: format!("channels for `{key}` vanished"),
        })
    }

    fn put(&mut self, channel_id: u16, sequence: u32, log_time: u64, publish_time: u64, data: &[u8]) -> Result<(), TelemetryError> {
        let header = mcap::records::MessageHeader { channel_id, sequence, log_time, publish_time };
        self.writer.write_to_known_channel(&header, data).map_err(self.mcap_err("writing a message"))
    }

    fn put_foxglove<T: ::foxglove::Encode>(&mut self, channel_id: u16, log_time: u64, publish_time: u64, msg: &T) -> Result<(), TelemetryError> {
        self.summary.derived_messages += 1;
        let seq = self.summary.derived_messages as u32;
        self.put(channel_id, seq, log_time, publish_time, &foxglove::encode(msg))
    }

    fn log_once(&mut self, class: &'static str, text: String) {
        if self.logged_errors.insert(class) {
            eprintln!("lpnav-telemetry record: {text} (further `{class}` cases are only counted)");
        }
    }

    /// Records one sample (skipping, counting and once-logging non-envelopes),
    /// then ends the chunk if the flush interval has passed.
    pub fn write(&mut self, sample: &RawSample) -> Result<(), TelemetryError> {
        let (kind, header, _) = match envelope::peek(&sample.payload) {
            Ok(peeked) => peeked,
            Err(e) => {
                self.summary.undecodable += 1;
                let class = lpnav_bus::decode_error_class(&e);
                self.log_once(class, format!("skipping a non-lpnav sample on `{}`: {e}", sample.key));
                return self.flush_if_due();
            }
        };
        if !self.obstacles_written && !self.obstacles.is_empty() {
            self.obstacles_written = true;
            let scene = foxglove::obstacle_scene(&self.obstacles, sample.received_ns);
            let id = self.foxglove_channel::<::foxglove::messages::SceneUpdate>(OBSTACLES_TOPIC)?;
            self.put_foxglove(id, sample.received_ns, sample.received_ns, &scene)?;
        }
        let (log_time, publish_time) = (sample.received_ns, header.timestamp_ns);
        let raw_id = self.stream(&sample.key, kind)?.raw;
        self.put(raw_id, header.seq as u32, log_time, publish_time, &sample.payload)?;
        self.summary.messages += 1;
        *self.summary.per_stream.entry(sample.key.clone()).or_insert(0) += 1;

        if kind == MessageKind::Telemetry {
            match envelope::decode::<Telemetry>(&sample.payload) {
                Ok(env) => self.write_foxglove(&sample.key, &env.message, log_time, publish_time)?,
                Err(e) => {
                    self.summary.telemetry_body_errors += 1;
                    self.log_once("telemetry_body", format!("telemetry on `{}` kept raw only: {e}", sample.key));
                }
            }
        }
        self.flush_if_due()
    }

    fn write_foxglove(&mut self, key: &str, t: &Telemetry, log_time: u64, stamp: u64) -> Result<(), TelemetryError> {
        let (pose, tf, rays, scene, goal_due) = {
            let Some(ch) = self.stream(key, MessageKind::Telemetry)?.telemetry.as_mut() else {
                return Ok(());
            };
            let due = ch.goal.due(t.goal_world, log_time);
            (ch.pose, ch.tf, ch.rays, ch.scene, due)
        };
        let derived = foxglove::derive(t, stamp, key, &self.rays, goal_due);
        self.put_foxglove(pose, log_time, stamp, &derived.pose)?;
        self.put_foxglove(tf, log_time, stamp, &derived.tf)?;
        self.put_foxglove(rays, log_time, stamp, &derived.rays)?;
        if let Some(scene_msg) = &derived.scene {
            self.put_foxglove(scene, log_time, stamp, scene_msg)?;
        }
        Ok(())
    }

    /// Ends the open chunk and pushes it to the OS if the interval passed.
    pub fn flush_if_due(&mut self) -> Result<(), TelemetryError> {
        if self.last_flush.elapsed() >= self.flush_every {
            self.flush()?;
        }
        Ok(())
    }

    /// Ends the open chunk and pushes everything written so far to the OS.
    pub fn flush(&mut self) -> Result<(), TelemetryError> {
        self.writer.flush().map_err(self.mcap_err("flushing a chunk"))?;
        self.summary.chunks_flushed += 1;
        self.last_flush = Instant::now();
        Ok(())
    }

    pub fn summary(&self) -> &RecordSummary {
        &self.summary
    }

    /// Writes the summary section and footer; the file is then complete.
    pub fn finish(mut self) -> Result<RecordSummary, TelemetryError> {
        self.writer.finish().map_err(self.mcap_err("finishing the file"))?;
        let path = self.path.clone();
        let mut summary = std::mem::take(&mut self.summary);
        summary.elapsed = self.started.elapsed();
        let mut out = self.writer.into_inner();
        out.flush().map_err(|source| TelemetryError::Io { action: "flushing", path, source })?;
        Ok(summary)
    }
}

/// Subscribes to `options.key_expr` and records to `out` until `stop` is set
/// or `options.duration` has passed; returns the summary of a complete file.
pub fn record(bus: &Bus, out: &Path, options: &RecordOptions, stop: &AtomicBool) -> Result<RecordSummary, TelemetryError> {
    let subscriber = bus.raw_subscriber(&options.key_expr)?;
    let mut recorder = McapRecorder::create(out, options)?;
    let progress = options.progress.then(|| {
        let bar = indicatif::ProgressBar::new_spinner();
        bar.set_style(
            indicatif::ProgressStyle::with_template("{spinner} recording {msg} [{elapsed}]")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
        );
        bar
    });
    let started = Instant::now();
    let poll = Duration::from_millis(50);
    while !stop.load(Ordering::Relaxed) {
        if options.duration.is_some_and(|d| started.elapsed() >= d) {
            break;
        }
        match subscriber.recv_timeout(poll)? {
            Some(sample) => recorder.write(&sample)?,
            // Idle: still end the chunk on time.
            None => recorder.flush_if_due()?,
        }
        if let Some(bar) = &progress {
            let s = recorder.summary();
            bar.set_message(format!("{} messages from {} streams to {}", s.messages, s.per_stream.len(), out.display()));
            bar.tick();
        }
    }
    // Take what already arrived before closing the file.
    while let Some(sample) = subscriber.try_recv()? {
        recorder.write(&sample)?;
    }
    if let Some(bar) = progress {
        bar.finish_and_clear();
    }
    let mut summary = recorder.finish()?;
    summary.elapsed = started.elapsed();
    Ok(summary)
}
