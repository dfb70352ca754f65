//! A bad MuJoCo install fails the build with a message that says what to run.
use lpnav_tests::{cargo, repo_root};

fn check_mujoco_with(dir: &std::path::Path) -> (bool, String) {
    let target = tempfile::tempdir().unwrap();
    let out = cargo()
        .current_dir(repo_root())
        .args(["check", "-q", "--offline", "-p", "lpnav-mujoco", "--target-dir"])
        .arg(target.path())
        .env("MUJOCO_DIR", dir)
        .output()
        .expect("run cargo");
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn missing_and_wrong_version_mujoco_say_what_to_run() {
    let fake = tempfile::tempdir().unwrap();
    let (ok, err) = check_mujoco_with(&fake.path().join("nowhere"));
    assert!(!ok);
    assert!(err.contains("MuJoCo headers not found") && err.contains("scripts/setup.sh"), "{err}");

    // Headers of another version.
    let inc = fake.path().join("old/include/mujoco");
    std::fs::create_dir_all(&inc).unwrap();
    std::fs::write(inc.join("mujoco.h"), "#define mjVERSION_HEADER 3001007\n").unwrap();
    let (ok, err) = check_mujoco_with(&fake.path().join("old"));
    assert!(!ok);
    assert!(err.contains("version 3.1.7") && err.contains("4.0.0") && err.contains("scripts/setup.sh"), "{err}");

    // Right headers, no library.
    std::fs::write(inc.join("mujoco.h"), "#define mjVERSION_HEADER 4000000\n").unwrap();
    let (ok, err) = check_mujoco_with(&fake.path().join("old"));
    assert!(!ok);
    assert!(err.contains("libmujoco.so not found") && err.contains("scripts/setup.sh"), "{err}");
}
