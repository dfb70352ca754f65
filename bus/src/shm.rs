//! Same-host zero-copy for large messages through Zenoh shared memory.
//!
//! Why: the learner broadcasts its weights (2.3 MiB for the backbone) to
//! every actor. Over TCP each subscriber session costs the publisher a full
//! copy through its link, the kernel and the receiver's reassembly: 64
//! actors on one machine meant ~150 MiB of copies per broadcast and a p99
//! of ~190 ms on 2 cores (BENCHMARKS.md). With the payload in a POSIX
//! shared-memory buffer, written once, every same-host link carries only a
//! small descriptor and each subscriber decodes straight from the mapped
//! buffer. Links to other machines (or to peers with shared memory off)
//! still get the bytes: Zenoh falls back per link, so the same publisher
//! serves both.
//!
//! Zenoh's own "transport optimisation" also moves large payloads into
//! shared memory, but per link (it copies the message once for each
//! subscriber session into a 16 MiB arena, which a 64-way 2.3 MiB fan-out
//! exhausts after seven); the explicit buffer here is shared by all links,
//! and lpnav's Zenoh configs turn the implicit one off.
//!
//! Creating the pool fails without `/dev/shm` or when the process may not
//! lock that much memory (Zenoh `mlock`s segments; `ulimit -l`); the first
//! failure is reported once on stderr.
//!
//! The pool is created on the first message of at least
//! [`SHM_THRESHOLD_BYTES`], sized for several messages of that size in
//! flight. When shared memory is unavailable (no `/dev/shm`, pool full
//! because slow subscribers still hold older buffers, a message larger than
//! the pool) the message goes out as ordinary bytes: never lost, never
//! blocked on memory.
use std::sync::Mutex;
use zenoh::bytes::ZBytes;
use zenoh::shm::{Defragment, GarbageCollect, PosixShmProviderBackend, ShmProvider, ShmProviderBuilder};
use zenoh::Wait;

/// Messages at least this large go through shared memory (smaller ones
/// cost more to allocate than to copy).
pub const SHM_THRESHOLD_BYTES: usize = 256 * 1024;

/// The pool holds this many messages of the first large size, so a new
/// broadcast finds room while subscribers still decode the last few.
const POOL_MESSAGES: usize = 8;
/// Smallest pool, so messages that grow a little still fit. Zenoh locks
/// the pool in RAM (`mlock`), so it is kept modest: one per publishing
/// process.
const MIN_POOL_BYTES: usize = 16 << 20;

enum PoolState {
    /// No large message sent yet.
    Untried,
    Ready(ShmProvider<PosixShmProviderBackend>),
    /// Creating the pool failed once (reported); plain bytes from now on.
    Unavailable,
}

/// One session's shared-memory pool for large outgoing messages.
pub(crate) struct LargeMessagePool {
    enabled: bool,
    state: Mutex<PoolState>,
}

impl LargeMessagePool {
    pub(crate) fn new(enabled: bool) -> Self {
        Self { enabled, state: Mutex::new(PoolState::Untried) }
    }

    pub(crate) fn enabled(&self) -> bool {
        self.enabled
    }

    /// `Some(true)` once a pool exists, `Some(false)` if creating it failed,
    /// `None` before the first large message.
    pub(crate) fn ready(&self) -> Option<bool> {
        match *self.state.lock().unwrap_or_else(|p| p.into_inner()) {
            PoolState::Untried => None,
            PoolState::Ready(_) => Some(true),
            PoolState::Unavailable => Some(false),
        }
    }

    /// `bytes` as a Zenoh payload: in a shared-memory buffer when large and
    /// possible, as they are otherwise.
    pub(crate) fn payload(&self, bytes: Vec<u8>) -> ZBytes {
        if !self.enabled || bytes.len() < SHM_THRESHOLD_BYTES {
            return bytes.into();
        }
        // A poisoned lock only means another sender panicked mid-send; the
        // provider itself is still sound.
        let mut state = self.state.lock().unwrap_or_else(|p| p.into_inner());
        if matches!(*state, PoolState::Untried) {
            let size = (bytes.len() * POOL_MESSAGES).max(MIN_POOL_BYTES);
            *state = match ShmProviderBuilder::default_backend(size).wait() {
                Ok(provider) => PoolState::Ready(provider),
                Err(e) => {
                    eprintln!(
                        "lpnav-bus: no shared-memory pool of {} MiB ({e}); large messages go as plain bytes \
                         (same-host subscribers still receive them, with one more copy each)",
                        size >> 20
                    );
                    PoolState::Unavailable
                }
            };
        }
        let PoolState::Ready(provider) = &*state else {
            return bytes.into();
        };
        // Reclaim buffers every subscriber has dropped, compact, then give up
        // rather than wait: a plain send is always possible.
        let allocated = provider.alloc(bytes.len()).with_policy::<Defragment<GarbageCollect>>().wait();
        // The buffer owns its chunk: copy without holding other senders up.
        drop(state);
        match allocated {
            Ok(mut buffer) => {
                buffer.copy_from_slice(&bytes);
                buffer.into()
            }
            Err(_) => bytes.into(),
        }
    }
}
