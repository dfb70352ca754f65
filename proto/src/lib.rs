//! lpnav's wire protocol.
//!
//! Everything that crosses a process boundary — trajectories to the PPO
//! learner, demonstrations to the distiller, weights back to actors, episode
//! statistics, the actors' hello, deployment telemetry and goals — is one of
//! the message types in [`messages`], wrapped in the versioned [`envelope`] and
//! published on a key built by [`keys`]. The crate depends on neither MuJoCo
//! nor libtorch, so the telemetry tools and non-training peers link only this.
//!
//! ```
//! use lpnav_proto::{envelope, keys::Keys, messages::NavGoal, Header};
//!
//! let keys = Keys::new("g1").unwrap();
//! let goal = NavGoal { goal_body: [3.0, 0.5], speed: 1.0, stamp_ns: 0 };
//! let bytes = envelope::encode(&Header::new("demo-run", "cli", 7), &goal).unwrap();
//! let back = envelope::decode::<NavGoal>(&bytes).unwrap();
//! assert_eq!(back.message, goal);
//! assert_eq!(keys.goal(), "lpnav/g1/goal");
//! assert_eq!(keys.traj("actor-0"), "lpnav/g1/traj/actor-0");
//! ```
pub mod array;
pub mod envelope;
pub mod error;
pub mod keys;
pub mod layout;
pub mod messages;

pub use array::F32Array;
pub use envelope::{Envelope, Header, MessageKind, WireMessage, MAGIC, MAX_MESSAGE_BYTES, SCHEMA_VERSION};
pub use error::{DecodeError, EncodeError, KeyError, ValidationError};
