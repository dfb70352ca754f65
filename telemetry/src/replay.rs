//! Reading recordings back and republishing them.
//!
//! [`read_recording`] streams the file from the start without using its
//! summary, so it also reads a file whose recorder was killed: it returns
//! every message of the complete chunks and says where reading stopped.
//! [`replay`] republishes the raw channels (the original envelope bytes, on
//! the original keys) at the recorded pace, scaled by `speed`. The bytes are
//! the originals, headers included, so a watcher shows the recording's
//! sequence numbers, and "latency" there is the age of the recording.
use crate::error::TelemetryError;
use crate::record::RAW_MESSAGE_ENCODING;
use lpnav_bus::{Bus, RawPublisher};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// One message of a raw lpnav channel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordedMessage {
    /// The channel topic: the Zenoh key it was received on.
    pub topic: String,
    pub schema: String,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    /// The envelope bytes as received.
    pub data: Vec<u8>,
}

/// What a recording holds.
#[derive(Debug, Clone, Default)]
pub struct RecordingContents {
    /// Raw lpnav messages, in file order.
    pub raw: Vec<RecordedMessage>,
    /// Message count per topic of every channel (raw and Foxglove).
    pub per_topic: BTreeMap<String, u64>,
    /// Schema name per topic.
    pub schemas: BTreeMap<String, String>,
    /// The file ends with its footer and end magic (the recorder finished).
    /// A killed recorder's file lacks them; its complete chunks still read.
    pub complete: bool,
    /// Where and why reading stopped before the end of the data (a record
    /// cut in the middle); `None` when every record read.
    pub stopped_early: Option<String>,
}

/// Reads every message of `path`, tolerating a truncated end.
pub fn read_recording(path: &Path) -> Result<RecordingContents, TelemetryError> {
    let bytes = std::fs::read(path).map_err(|source| TelemetryError::Io { action: "reading", path: path.into(), source })?;
    read_recording_bytes(&bytes, path)
}

/// [`read_recording`] on bytes already in memory (`path` names them in errors).
pub fn read_recording_bytes(bytes: &[u8], path: &Path) -> Result<RecordingContents, TelemetryError> {
    // Without the end magic check a file cut short still streams up to the cut.
    let stream = mcap::MessageStream::new_with_options(bytes, mcap::read::Options::IgnoreEndMagic.into())
        .map_err(|source| TelemetryError::Mcap { action: "opening the recording", path: path.into(), source })?;
    let mut contents = RecordingContents { complete: mcap::read::footer(bytes).is_ok(), ..Default::default() };
    for item in stream {
        match item {
            Ok(message) => {
                let channel = &message.channel;
                *contents.per_topic.entry(channel.topic.clone()).or_insert(0) += 1;
                let schema = channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
                contents.schemas.entry(channel.topic.clone()).or_insert_with(|| schema.clone());
                if channel.message_encoding == RAW_MESSAGE_ENCODING {
                    contents.raw.push(RecordedMessage {
                        topic: channel.topic.clone(),
                        schema,
                        sequence: message.sequence,
                        log_time: message.log_time,
                        publish_time: message.publish_time,
                        data: message.data.into_owned(),
                    });
                }
            }
            Err(e) => {
                contents.stopped_early = Some(e.to_string());
                break;
            }
        }
    }
    Ok(contents)
}

/// How to replay.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// 1.0 = recorded pace, 2.0 = twice as fast; infinity = as fast as possible.
    pub speed: f64,
    /// Before the first message, wait up to this long for a subscriber on
    /// any replayed key (so a viewer started just before sees the start).
    pub wait_for_subscriber: Duration,
    pub progress: bool,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        Self { speed: 1.0, wait_for_subscriber: Duration::from_secs(2), progress: false }
    }
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReplaySummary {
    pub path: PathBuf,
    pub messages: u64,
    pub per_topic: BTreeMap<String, u64>,
    /// Recorded span (first to last log time).
    pub recorded_span: Duration,
    pub elapsed: Duration,
    /// The recording had its footer (see [`RecordingContents::complete`]).
    pub complete: bool,
    pub stopped_early: Option<String>,
}

impl std::fmt::Display for ReplaySummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "replayed {} messages on {} keys in {:.1} s (recorded over {:.1} s) from {}",
            self.messages,
            self.per_topic.len(),
            self.elapsed.as_secs_f64(),
            self.recorded_span.as_secs_f64(),
            self.path.display()
        )?;
        if !self.complete {
            writeln!(f, "  the file has no footer (its recorder was killed?): replayed every complete chunk")?;
        }
        if let Some(why) = &self.stopped_early {
            writeln!(f, "  reading stopped at a damaged record: {why}")?;
        }
        Ok(())
    }
}

/// Republishes the raw channels of `path` on their keys at the recorded
/// pace (by log time), until done or `stop` is set.
pub fn replay(bus: &Bus, path: &Path, options: &ReplayOptions, stop: &AtomicBool) -> Result<ReplaySummary, TelemetryError> {
    if options.speed.is_nan() || options.speed <= 0.0 {
        return Err(TelemetryError::InvalidOption { option: "--speed", reason: format!("{} is not > 0", options.speed) });
    }
    let contents = read_recording(path)?;
    if contents.raw.is_empty() {
        return Err(TelemetryError::NothingToReplay { path: path.into(), encoding: RAW_MESSAGE_ENCODING });
    }
    let mut messages = contents.raw;
    // Recorders write in arrival order, but merged files need not be.
    messages.sort_by_key(|m| m.log_time);
    let mut publishers: HashMap<String, RawPublisher> = HashMap::new();
    for m in &messages {
        if !publishers.contains_key(&m.topic) {
            publishers.insert(m.topic.clone(), bus.raw_publisher(&m.topic)?);
        }
    }
    let wait_until = Instant::now() + options.wait_for_subscriber;
    'wait: while Instant::now() < wait_until && !stop.load(Ordering::Relaxed) {
        for p in publishers.values() {
            if p.has_subscribers()? {
                break 'wait;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }

    let first = messages[0].log_time;
    let last = messages[messages.len() - 1].log_time;
    let progress = options.progress.then(|| {
        let bar = indicatif::ProgressBar::new(messages.len() as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template("replaying {bar:30} {pos}/{len} messages [{elapsed}<{eta}]")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    });
    let started = Instant::now();
    let mut summary = ReplaySummary {
        path: path.into(),
        recorded_span: Duration::from_nanos(last - first),
        complete: contents.complete,
        stopped_early: contents.stopped_early,
        ..Default::default()
    };
    for m in messages {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        if options.speed.is_finite() {
            let due = started + Duration::from_secs_f64((m.log_time - first) as f64 / 1e9 / options.speed);
            // Sleep in slices so Ctrl-C stays responsive during long gaps.
            while let Some(left) = due.checked_duration_since(Instant::now()) {
                if stop.load(Ordering::Relaxed) {
                    break;
                }
                std::thread::sleep(left.min(Duration::from_millis(100)));
            }
        }
        if let Some(p) = publishers.get(&m.topic) {
            p.send(m.data)?;
        }
        summary.messages += 1;
        *summary.per_topic.entry(m.topic).or_insert(0) += 1;
        if let Some(bar) = &progress {
            bar.inc(1);
        }
    }
    if let Some(bar) = progress {
        bar.finish_and_clear();
    }
    summary.elapsed = started.elapsed();
    Ok(summary)
}
