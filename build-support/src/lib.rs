//! Build-script helper shared by every crate that links MuJoCo or libtorch.
//!
//! Cargo does not pass one crate's link arguments on to its dependents, so a
//! crate whose binaries or tests load `libmujoco.so` / `libtorch_cpu.so` calls
//! [`emit_runpath`] from its own `build.rs`. The library directories come from
//! the `links` metadata of the binding crates (`DEP_MUJOCO_LIB_DIR` from
//! `lpnav-mujoco`, `DEP_TCH_LIBTORCH_LIB` from `torch-sys`), so the binaries
//! find their libraries without `LD_LIBRARY_PATH`.
//!
//! ```no_run
//! // build.rs of a crate that depends on lpnav-mujoco and torch-sys
//! fn main() {
//!     lpnav_build::emit_runpath();
//! }
//! ```

/// Prints `-Wl,-rpath,<dir>` for each native library directory that this
/// crate's direct dependencies announced, and links `libtorch_cuda` when the
/// build asked for CUDA (`LPNAV_CUDA=1`).
pub fn emit_runpath() {
    println!("cargo:rerun-if-env-changed=LPNAV_CUDA");
    for var in ["DEP_MUJOCO_LIB_DIR", "DEP_TCH_LIBTORCH_LIB"] {
        if let Ok(dir) = std::env::var(var) {
            if !dir.is_empty() {
                println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
            }
        }
    }
    // The linker's --as-needed drops libtorch_cuda.so because no symbol of it
    // is referenced directly; without it libtorch reports no CUDA device.
    if std::env::var("LPNAV_CUDA").as_deref() == Ok("1") && std::env::var("DEP_TCH_LIBTORCH_LIB").is_ok() {
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed");
        println!("cargo:rustc-link-arg=-ltorch_cuda");
        println!("cargo:rustc-link-arg=-Wl,--as-needed");
    }
}
