//! Finds MuJoCo 4.0.0 (installed by scripts/setup.sh under .deps/), checks the
//! headers' version, links libmujoco and announces its directory to
//! dependents as DEP_MUJOCO_LIB_DIR (see lpnav-build).
use std::path::{Path, PathBuf};

const WANT_VERSION: u32 = 4_000_000; // mjVERSION_HEADER of 4.0.0
const FIX: &str = "run `scripts/setup.sh` from the repo root (it installs MuJoCo 4.0.0 into .deps/), \
or point MUJOCO_DIR at a directory holding include/mujoco/mujoco.h and lib/libmujoco.so of MuJoCo 4.0.0";

fn fail(msg: String) -> ! {
    // A panic in a build script prints the message verbatim; keep it on one
    // screen so the fix is the first thing a user reads.
    eprintln!("error: {msg}\n  fix: {FIX}");
    panic!("lpnav-mujoco: {msg}; fix: {FIX}");
}

fn header_version(header: &Path) -> Option<u32> {
    let text = std::fs::read_to_string(header).ok()?;
    text.lines()
        .find_map(|l| l.trim().strip_prefix("#define mjVERSION_HEADER"))
        .and_then(|v| v.trim().parse().ok())
}

fn main() {
    println!("cargo:rerun-if-env-changed=MUJOCO_DIR");
    let dir = match std::env::var("MUJOCO_DIR") {
        Ok(d) if !d.is_empty() => PathBuf::from(d),
        _ => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.deps/mujoco-4.0.0"),
    };
    let header = dir.join("include/mujoco/mujoco.h");
    let lib_dir = dir.join("lib");
    println!("cargo:rerun-if-changed={}", header.display());
    if !header.is_file() {
        fail(format!("MuJoCo headers not found: {} does not exist", header.display()));
    }
    match header_version(&header) {
        Some(WANT_VERSION) => {}
        Some(v) => fail(format!(
            "MuJoCo at {} is version {}.{}.{} but lpnav is bound to 4.0.0",
            dir.display(),
            v / 1_000_000,
            (v / 1000) % 1000,
            v % 1000
        )),
        None => fail(format!("{} has no readable mjVERSION_HEADER", header.display())),
    }
    if !lib_dir.join("libmujoco.so").exists() {
        fail(format!("libmujoco.so not found in {}", lib_dir.display()));
    }
    let lib_dir = lib_dir.canonicalize().unwrap_or(lib_dir);
    println!("cargo:rustc-link-search=native={}", lib_dir.display());
    println!("cargo:rustc-link-lib=dylib=mujoco");
    println!("cargo:lib_dir={}", lib_dir.display());
    println!("cargo:include_dir={}", dir.join("include").display());
    // Our own tests and examples need the RUNPATH too.
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib_dir.display());

    #[cfg(feature = "regen-bindings")]
    regen(&dir);
}

#[cfg(feature = "regen-bindings")]
fn regen(dir: &Path) {
    let out = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("src/ffi/bindings.rs");
    let bindings = bindgen::Builder::default()
        .header(concat!(env!("CARGO_MANIFEST_DIR"), "/wrapper.h"))
        .clang_arg(format!("-I{}", dir.join("include").display()))
        .allowlist_function("mj_.*|mju_.*|mjv_defaultOption|mjs_.*")
        .allowlist_type("mj.*")
        .allowlist_var("mj.*")
        .default_enum_style(bindgen::EnumVariation::Consts)
        .derive_default(true)
        .layout_tests(true)
        .generate()
        .expect("bindgen failed on mujoco.h");
    bindings.write_to_file(&out).expect("write bindings.rs");
}
