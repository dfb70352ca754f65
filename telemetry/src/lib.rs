//! Watching, recording and replaying lpnav telemetry without the training
//! stack: this crate links only `lpnav-proto`, `lpnav-bus`, `mcap` and
//! `foxglove` (no
//! MuJoCo, no libtorch), so a laptop can follow a robot or a training run.
//!
//! - [`watch`]: live terminal view per stream (rate, latency, pose, commands
//!   before/after planner and filter, filter state, mode, 8x8 ray pictures)
//!   or JSON lines;
//! - [`record`]: MCAP with Foxglove channels ([`foxglove`]: the `foxglove`
//!   crate's protobuf schemas) beside a lossless raw channel of our
//!   envelopes, chunks flushed at least twice a second;
//! - [`live`]: the same Foxglove channels served live to the Foxglove app by
//!   the `foxglove` crate's WebSocket server;
//! - [`replay`]: read recordings back (also ones whose recorder was killed)
//!   and republish them at the recorded pace;
//! - [`demo`]: synthetic telemetry;
//! - [`cli`]: the argument structs and `run_*` entry points shared by the
//!   `lpnav-telemetry` binary and `lpnav telemetry|record|replay`.
//!
//! Record a few demo messages to memory and read them back:
//!
//! ```
//! use lpnav_bus::RawSample;
//! use lpnav_proto::{envelope, Header};
//! use lpnav_telemetry::{demo::demo_telemetry, record::{McapRecorder, RecordOptions}, rays::RayTable};
//! use lpnav_telemetry::replay::read_recording_bytes;
//! use std::io::Cursor;
//! use std::path::Path;
//!
//! let mut file = Cursor::new(Vec::new());
//! let mut recorder = McapRecorder::new(&mut file, Path::new("memory.mcap"), &RecordOptions::default()).unwrap();
//! for step in 0..3 {
//!     let header = Header::new("demo", "demo-0", step);
//!     let payload = envelope::encode(&header, &demo_telemetry(0, step, &RayTable::builtin())).unwrap();
//!     let sample = RawSample { key: "lpnav/demo/telemetry/demo-0".into(), payload, received_ns: header.timestamp_ns };
//!     recorder.write(&sample).unwrap();
//! }
//! let summary = recorder.finish().unwrap();
//! assert_eq!(summary.messages, 3);
//! let contents = read_recording_bytes(file.get_ref(), Path::new("memory.mcap")).unwrap();
//! assert_eq!(contents.raw.len(), 3);
//! assert_eq!(contents.per_topic["lpnav/demo/telemetry/demo-0/rays"], 3);
//! assert!(contents.complete && contents.stopped_early.is_none());
//! ```
pub mod cli;
pub mod demo;
pub mod error;
pub mod foxglove;
pub mod live;
pub mod rays;
pub mod record;
pub mod replay;
pub mod watch;

pub use error::TelemetryError;
pub use rays::RayTable;
