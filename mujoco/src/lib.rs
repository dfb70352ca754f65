//! lpnav's own binding of the MuJoCo 4.0.0 C API.
//!
//! [`ffi`] is the raw bindgen output for the 4.0.0 headers, checked in (with
//! bindgen's compile-time layout assertions) so builds need no libclang;
//! regenerate it with `cargo build -p lpnav-mujoco --features regen-bindings`.
//! On top sits a small safe layer: [`Model`] (XML and compiled `.mjb`
//! loading, with MuJoCo's own error text), [`Data`], stepping, rays, contacts
//! and name lookups, each owning its C object and freeing it on drop.
//!
//! ```no_run
//! use lpnav_mujoco::{Model, Data, ObjType};
//! let model = Model::from_xml("scene.xml")?;
//! model.save_mjb("scene.mjb")?; // actors load the compiled file: ~10x faster
//! let model = Model::from_mjb("scene.mjb")?;
//! let mut data = Data::new(&model);
//! data.reset_keyframe(&model, 0);
//! for _ in 0..100 { data.step(&model); }
//! let pelvis = model.id(ObjType::Body, "pelvis").unwrap();
//! println!("pelvis z = {}", data.xpos(pelvis)[2]);
//! # Ok::<(), lpnav_mujoco::MjError>(())
//! ```
//!
//! Errors and warnings of MuJoCo itself go through [`log`] (installed by
//! every `Model` constructor): see there for what happens on each.
//!
//! Thread safety: a [`Model`] is `Send + Sync` because MuJoCo only reads a
//! model during simulation (every C function takes `const mjModel*`), and the
//! safe layer hands out mutation only through `&mut Model`. A [`Data`] is
//! `Send` (it owns its buffers and has no thread affinity) but not `Sync`:
//! nearly every call writes to it, including ray casts that use its stack.

#[allow(non_camel_case_types, non_snake_case, non_upper_case_globals, dead_code, clippy::all)]
pub mod ffi {
    include!("ffi/bindings.rs");
}

mod data;
pub mod log;
mod model;

pub use data::{Contact, Data, RayHit};
pub use model::{Model, ObjType};

use std::ffi::CStr;

/// What went wrong in MuJoCo, with MuJoCo's own words where it gave any.
#[derive(Debug, thiserror::Error)]
pub enum MjError {
    #[error(
        "libmujoco reports version {found} but lpnav was built against the 4.0.0 headers ({expected}); \
         run `scripts/setup.sh` and rebuild, or point MUJOCO_DIR at MuJoCo 4.0.0"
    )]
    Version { found: i32, expected: i32 },
    #[error("could not load model {path}: {message}")]
    Load { path: String, message: String },
    #[error("could not save compiled model to {path}: {message}")]
    Save { path: String, message: String },
    #[error("path {0} contains a NUL byte")]
    BadPath(String),
}

/// Version number of the loaded library (4.0.0 = 4000000).
pub fn library_version() -> i32 {
    // SAFETY: mj_version reads a constant.
    unsafe { ffi::mj_version() }
}

/// The version string of the loaded library, e.g. "4.0.0".
pub fn library_version_string() -> String {
    // SAFETY: mj_versionString returns a static NUL-terminated string.
    unsafe { CStr::from_ptr(ffi::mj_versionString()) }.to_string_lossy().into_owned()
}

/// Checks that the library loaded at run time is the one the headers
/// describe. [`Model`] constructors call this, so a mismatched
/// `libmujoco.so` (an older install first on the loader path, say) fails
/// with instructions instead of corrupting memory. It also installs lpnav's
/// MuJoCo log handler ([`log`]): no `MUJOCO_LOG.TXT`, rate-limited warnings,
/// and a reported abort instead of MuJoCo's silent `exit(1)` on an error.
pub fn check_version() -> Result<(), MjError> {
    compare_versions(library_version(), ffi::mjVERSION_HEADER as i32)?;
    log::install();
    Ok(())
}

/// Number of geom groups MuJoCo knows (for ray group masks).
pub const NGROUP: usize = ffi::mjNGROUP as usize;

/// Installs a monotonic clock as MuJoCo's timer callback so that
/// [`Data::timers`] reports where step time goes. Process-wide; idempotent.
pub fn enable_timers() {
    extern "C" fn now() -> f64 {
        use std::sync::OnceLock;
        static START: OnceLock<std::time::Instant> = OnceLock::new();
        START.get_or_init(std::time::Instant::now).elapsed().as_secs_f64()
    }
    // SAFETY: a plain function pointer store; MuJoCo reads it on each timed
    // section. Racing stores all write the same value.
    unsafe { ffi::mjcb_time = Some(now) };
}

/// Pure version comparison behind [`check_version`], for tests.
pub fn compare_versions(found: i32, expected: i32) -> Result<(), MjError> {
    if found != expected {
        return Err(MjError::Version { found, expected });
    }
    Ok(())
}
