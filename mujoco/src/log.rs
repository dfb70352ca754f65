//! MuJoCo's errors and warnings, reported through Rust.
//!
//! What MuJoCo 4.0 does by itself: every message goes to one process-wide
//! log handler (`mju_setLogHandler`; the legacy `mju_user_error` /
//! `mju_user_warning` pointers are consulted only by the default handler).
//! The default handler appends each warning and error to `MUJOCO_LOG.TXT` in
//! the working directory, without limit, prints it, and after an error calls
//! `exit(1)`: no unwinding, no destructors, no final checkpoint. `mju_error`
//! is documented not to return, and its callers rely on that (an allocation
//! that failed would be used as if it had succeeded), so a handler that
//! returns from an error is not an option.
//!
//! The two ways out are a `longjmp` past the MuJoCo frames (what MuJoCo's
//! Python bindings do: a `setjmp` in C++ around every call and a
//! thread-local handler that jumps back and throws), or ending the process.
//! A `longjmp` across Rust frames is undefined behaviour, so the first needs
//! a C shim around every MuJoCo call, and leaves the `mjData` (its stack and
//! arena bookkeeping) in a state that only a reset repairs. We choose the
//! second, and document it: the safe layer checks every input MuJoCo would
//! raise an error on (body, geom, contact and keyframe indices, buffer
//! sizes, a `Data` paired with its own `Model`), so an error that still
//! reaches MuJoCo's handler is out-of-memory or an internal inconsistency,
//! after which no state of the process can be trusted. [`install`] puts in a
//! handler that
//!
//! - on an **error**: records the message ([`last_error`]), prints it to
//!   stderr naming MuJoCo and what happens next, runs the hooks registered
//!   with [`on_fatal_error`] (e.g. a robot's safe-stop, a line in a log), and
//!   aborts the process (SIGABRT, which a supervisor reports as a crash and
//!   `lpnav train` restarts);
//! - on a **warning** (and info/debug): counts it ([`warning_count`]) and
//!   prints it to stderr, at most [`WARNING_BURST`] lines per
//!   [`WARNING_WINDOW`], then one line saying how many were left out. Nothing
//!   is written to `MUJOCO_LOG.TXT`.
//!
//! [`crate::check_version`] (and so every `Model` constructor) installs it.
use crate::ffi;
use std::io::Write;
use std::sync::atomic::{AtomicI32, AtomicU64, Ordering};
use std::sync::{Mutex, Once};
use std::time::{Duration, Instant};

/// Warning lines printed per [`WARNING_WINDOW`] before the rest are counted only.
pub const WARNING_BURST: u32 = 10;
/// The window of the warning rate limit.
pub const WARNING_WINDOW: Duration = Duration::from_secs(60);

static INSTALL: Once = Once::new();
static WARNINGS: AtomicU64 = AtomicU64::new(0);
/// MuJoCo's enabled info topics (bit `topic - 1`), read at [`install`].
static TOPICS: AtomicI32 = AtomicI32::new(0);
static LAST_ERROR: Mutex<Option<String>> = Mutex::new(None);

type FatalHook = Box<dyn Fn(&str) + Send + Sync>;
static FATAL_HOOKS: Mutex<Vec<FatalHook>> = Mutex::new(Vec::new());

struct Limiter {
    window_start: Option<Instant>,
    printed: u32,
    suppressed: u64,
}
static LIMITER: Mutex<Limiter> = Mutex::new(Limiter {
    window_start: None,
    printed: 0,
    suppressed: 0,
});

/// Installs lpnav's MuJoCo log handler, process-wide; idempotent.
pub fn install() {
    INSTALL.call_once(|| {
        // SAFETY: plain stores of process-wide settings, before or between
        // MuJoCo calls; the handler is thread-safe and never calls mju_error.
        unsafe {
            let mut cfg = ffi::mju_getLogConfig();
            TOPICS.store(cfg.topics, Ordering::Relaxed);
            // Also off for MuJoCo's default handler, should anything restore it.
            cfg.logto_file = false;
            ffi::mju_setLogConfig(cfg);
            ffi::mju_setLogHandler(Some(handler));
        }
    });
}

/// MuJoCo warnings (and info messages of enabled topics) seen by this
/// process since [`install`].
pub fn warning_count() -> u64 {
    WARNINGS.load(Ordering::Relaxed)
}

/// The message of the MuJoCo error that is ending the process, if any (for
/// hooks registered with [`on_fatal_error`]).
pub fn last_error() -> Option<String> {
    LAST_ERROR.lock().unwrap_or_else(|p| p.into_inner()).clone()
}

/// Registers a hook that runs, with the error text, after a MuJoCo error and
/// before the process aborts. It runs on the thread that called MuJoCo,
/// inside that call: it must not call MuJoCo, and should be short (write a
/// line, command a robot's damping).
pub fn on_fatal_error(hook: impl Fn(&str) + Send + Sync + 'static) {
    FATAL_HOOKS.lock().unwrap_or_else(|p| p.into_inner()).push(Box::new(hook));
}

/// "func: subject", or the subject alone.
fn text_of(msg: &ffi::mjLogMessage) -> String {
    // SAFETY: reinterpreting the fixed c_char array as bytes.
    let bytes: &[u8] = unsafe { std::slice::from_raw_parts(msg.subject.as_ptr().cast(), msg.subject.len()) };
    let subject = std::ffi::CStr::from_bytes_until_nul(bytes)
        .map(|c| c.to_string_lossy().into_owned())
        .unwrap_or_else(|_| String::from_utf8_lossy(bytes).into_owned());
    if msg.func.is_null() {
        subject
    } else {
        // SAFETY: MuJoCo passes __func__, a static NUL-terminated string.
        let func = unsafe { std::ffi::CStr::from_ptr(msg.func) }.to_string_lossy();
        format!("{func}: {subject}")
    }
}

unsafe extern "C" fn handler(msg: *const ffi::mjLogMessage) {
    // SAFETY: MuJoCo passes a valid message for the duration of the call.
    let Some(msg) = (unsafe { msg.as_ref() }) else { return };
    let level = msg.level as u32;
    if level == ffi::mjtLogLevel_mjLOG_ERROR {
        fatal(&text_of(msg))
    }
    if level == ffi::mjtLogLevel_mjLOG_WARNING {
        return warning(&text_of(msg), true);
    }
    // Info and debug messages pass only on an enabled topic (topic 0 always),
    // as MuJoCo's default handler filters them (MUJOCO_LOG_TOPICS).
    let topic = msg.topic;
    if topic == 0 || (topic > 0 && topic <= 31 && TOPICS.load(Ordering::Relaxed) & (1 << (topic - 1)) != 0) {
        warning(&text_of(msg), false);
    }
}

fn fatal(text: &str) -> ! {
    *LAST_ERROR.lock().unwrap_or_else(|p| p.into_inner()) = Some(text.to_string());
    let _ = writeln!(
        std::io::stderr(),
        "lpnav-mujoco: fatal MuJoCo error: {text}\n  MuJoCo cannot continue after an error (its error handler must not return), so this process aborts now"
    );
    let hooks = FATAL_HOOKS.lock().unwrap_or_else(|p| p.into_inner());
    for hook in hooks.iter() {
        // A panicking hook must not unwind into MuJoCo's C frames.
        let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| hook(text)));
    }
    std::process::abort()
}

fn warning(text: &str, is_warning: bool) {
    WARNINGS.fetch_add(1, Ordering::Relaxed);
    let mut l = LIMITER.lock().unwrap_or_else(|p| p.into_inner());
    let now = Instant::now();
    let mut note = String::new();
    if l.window_start.is_none_or(|t| now.duration_since(t) >= WARNING_WINDOW) {
        if l.suppressed > 0 {
            note = format!(
                " ({} more MuJoCo messages were left out in the last {} s)",
                l.suppressed,
                WARNING_WINDOW.as_secs()
            );
        }
        *l = Limiter {
            window_start: Some(now),
            printed: 0,
            suppressed: 0,
        };
    }
    if l.printed >= WARNING_BURST {
        l.suppressed += 1;
        return;
    }
    l.printed += 1;
    let kind = if is_warning { "warning" } else { "message" };
    let tail = if l.printed == WARNING_BURST {
        format!(
            "; further MuJoCo messages are counted, not printed, for {} s",
            WARNING_WINDOW.as_secs()
        )
    } else {
        String::new()
    };
    let _ = writeln!(std::io::stderr(), "lpnav-mujoco: MuJoCo {kind}: {text}{note}{tail}");
}
