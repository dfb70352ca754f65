//! The soundness of the safe layer against the real MuJoCo 4.0 library: a
//! `Data` knows its own `Model` (also one reborn at the same address), body
//! and contact indices are checked before MuJoCo sees them, and MuJoCo's
//! warnings and errors go through lpnav's handler (no `MUJOCO_LOG.TXT`, a
//! bounded stderr, a reported abort with its hooks instead of `exit(1)`).
use lpnav_mujoco::{Data, Model};
use std::process::Command;

const XML: &str = r#"<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="ball" pos="0 0 0.5">
      <freejoint/>
      <geom type="sphere" size="0.1" mass="1"/>
    </body>
  </worldbody>
</mujoco>"#;

/// One test at a time: the address-reuse test needs the allocator to itself
/// (test threads share malloc arenas).
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

fn model(dir: &std::path::Path) -> Model {
    Model::from_xml_string(XML, dir).expect("small model compiles")
}

fn panic_text(r: std::thread::Result<()>) -> String {
    let e = r.expect_err("must panic");
    e.downcast_ref::<String>()
        .cloned()
        .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_default()
}

#[test]
fn data_refuses_a_model_reborn_at_the_address_of_its_dropped_one() {
    let _serial = serial();
    // In a process of its own: the allocator reuses a freed block reliably
    // only when no other test allocated in its arena before.
    if std::env::var("LPNAV_MJ_CHILD").is_err() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (status, stderr) = child("data_refuses_a_model_reborn_at_the_address_of_its_dropped_one", dir.path());
        assert!(status.success(), "{status}: {stderr}");
        assert!(stderr.contains("child: refused the reborn model"), "{stderr}");
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let base = model(dir.path());
    let mut data = None;
    let mut reborn = None;
    // Allocators hand a freed block to the next allocation of its size:
    // drop a copy and make another until the address repeats.
    for _ in 0..50 {
        let first = base.try_clone().expect("copy");
        let (addr, id) = (first.as_ptr(), first.identity());
        let d = Data::new(&first);
        assert_eq!(d.model_identity(), id);
        drop(first);
        let second = base.try_clone().expect("copy");
        assert_ne!(second.identity(), id, "identities are never reused");
        if std::ptr::eq(second.as_ptr(), addr) {
            data = Some(d);
            reborn = Some(second);
            break;
        }
        // Free in this order so that the next round's copies meet the same blocks.
        drop(d);
        drop(second);
    }
    let (mut data, reborn) = (data.expect("the allocator reused the address"), reborn.expect("reborn model"));
    let text = panic_text(std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| data.step(&reborn))));
    assert!(text.contains("not made from"), "{text}");
    // Its own model still works.
    let mut own = Data::new(&reborn);
    own.step(&reborn);
    assert!(own.time() > 0.0);
    eprintln!("child: refused the reborn model: {text}");
}

#[test]
fn body_and_contact_indices_are_checked_before_mujoco_sees_them() {
    let _serial = serial();
    let dir = tempfile::tempdir().expect("tempdir");
    let m = model(dir.path());
    let mut d = Data::new(&m);
    for _ in 0..400 {
        d.step(&m);
    }
    assert_eq!(m.nbody(), 2);
    let v = d.body_velocity(&m, 1, false);
    assert!(v.iter().all(|x| x.is_finite()));
    let text = panic_text(std::panic::catch_unwind(|| {
        d.body_velocity(&m, 2, false);
    }));
    assert!(text.contains("body 2 out of range (2 bodies)"), "{text}");
    let text = panic_text(std::panic::catch_unwind(|| {
        d.body_velocity(&m, usize::MAX, true);
    }));
    assert!(text.contains("out of range"), "{text}");

    // The resting ball touches the floor; a contact kept past a reset is refused.
    let contact = d.contacts().next().expect("ball rests on the floor");
    assert!(d.contact_force(&m, &contact)[0] > 0.0, "normal force holds the ball");
    d.reset(&m);
    let d = std::panic::AssertUnwindSafe(d);
    let text = panic_text(std::panic::catch_unwind(move || {
        d.contact_force(&m, &contact);
    }));
    assert!(text.contains("contact 0 out of range (0 contacts now)"), "{text}");
}

/// A zero or non-finite ray direction is an error inside MuJoCo (the
/// process would abort); the safe layer refuses it first, naming the call.
#[test]
fn ray_directions_mujoco_would_reject_are_refused_before_it_sees_them() {
    let _serial = serial();
    let dir = tempfile::tempdir().expect("tempdir");
    let m = model(dir.path());
    let mut d = Data::new(&m);
    d.step(&m);
    let down = d.ray(&m, [0.0, 0.0, 1.0], [0.0, 0.0, -1.0], None, true, -1);
    assert!(down.is_some(), "a ray straight down meets the floor");
    for bad in [[0.0; 3], [f64::NAN, 0.0, -1.0], [1e-20, 0.0, 0.0]] {
        let text = panic_text(std::panic::catch_unwind(|| {
            d.ray(&m, [0.0, 0.0, 1.0], bad, None, true, -1);
        }));
        assert!(text.contains("ray: direction") && text.contains("not a usable ray direction"), "{text}");
    }
    let mut d = std::panic::AssertUnwindSafe(d);
    let text = panic_text(std::panic::catch_unwind(move || {
        let (mut dist, mut geom) = ([0.0; 2], [0i32; 2]);
        d.multi_ray(&m, [0.0, 0.0, 1.0], &[0.0, 0.0, -1.0, 0.0, 0.0, 0.0], None, true, -1, 4.0, &mut dist, &mut geom);
    }));
    assert!(text.contains("multi_ray: direction"), "{text}");
    assert_eq!(lpnav_mujoco::log::last_error(), None, "MuJoCo itself raised nothing");
}

/// Runs this test binary's test `name` again as a child process with
/// `LPNAV_MJ_CHILD` set, in `cwd`; returns (status, stderr).
fn child(name: &str, cwd: &std::path::Path) -> (std::process::ExitStatus, String) {
    let out = Command::new(std::env::current_exe().expect("test binary"))
        .args([name, "--exact", "--nocapture", "--test-threads=1"])
        .env("LPNAV_MJ_CHILD", cwd)
        .current_dir(cwd)
        .output()
        .expect("run the child");
    (out.status, String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn warnings_are_counted_rate_limited_and_never_written_to_mujoco_log() {
    let _serial = serial();
    if let Ok(dir) = std::env::var("LPNAV_MJ_CHILD") {
        let m = model(dir.as_ref());
        let mut d = Data::new(&m);
        for i in 0..5000 {
            let msg = std::ffi::CString::new(format!("lpnav test warning {i}")).expect("c string");
            // SAFETY: a plain format string without conversions.
            unsafe { lpnav_mujoco::ffi::mju_warning(msg.as_ptr()) };
        }
        d.step(&m);
        eprintln!("child: warnings counted {}", lpnav_mujoco::log::warning_count());
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let (status, stderr) = child("warnings_are_counted_rate_limited_and_never_written_to_mujoco_log", dir.path());
    assert!(status.success(), "{status}: {stderr}");
    assert!(stderr.contains("child: warnings counted 5000\n"), "{stderr}");
    assert!(
        !stderr.contains("compile time"),
        "info topics stay filtered as MuJoCo filters them: {stderr}"
    );
    let printed = stderr.lines().filter(|l| l.starts_with("lpnav-mujoco: MuJoCo")).count();
    assert_eq!(printed, lpnav_mujoco::log::WARNING_BURST as usize, "{stderr}");
    assert!(
        stderr.contains("lpnav test warning 0") && !stderr.contains("lpnav test warning 4999"),
        "{stderr}"
    );
    assert!(stderr.contains("counted, not printed"), "{stderr}");
    assert!(!dir.path().join("MUJOCO_LOG.TXT").exists(), "MuJoCo wrote its log file");
}

#[test]
fn a_mujoco_error_is_reported_runs_the_hooks_and_aborts_instead_of_exit_1() {
    let _serial = serial();
    if let Ok(dir) = std::env::var("LPNAV_MJ_CHILD") {
        let m = model(dir.as_ref());
        let hook_file = std::path::PathBuf::from(&dir).join("hook.txt");
        lpnav_mujoco::log::on_fatal_error(move |text| {
            let _ = std::fs::write(
                &hook_file,
                format!("hook saw: {text}; last_error {:?}", lpnav_mujoco::log::last_error()),
            );
        });
        // What the engine does on a fatal condition (an allocation failed,
        // say): mju_error, which must not return.
        let msg = std::ffi::CString::new("lpnav test error").expect("c string");
        // SAFETY: a plain format string without conversions.
        unsafe { lpnav_mujoco::ffi::mju_error(msg.as_ptr()) };
        drop(m);
        eprintln!("child: mju_error returned");
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let (status, stderr) = child("a_mujoco_error_is_reported_runs_the_hooks_and_aborts_instead_of_exit_1", dir.path());
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(status.signal(), Some(libc_sigabrt()), "aborted, not exit(1): {status}: {stderr}");
    assert!(!stderr.contains("mju_error returned"), "{stderr}");
    assert!(stderr.contains("lpnav-mujoco: fatal MuJoCo error: lpnav test error"), "{stderr}");
    assert!(stderr.contains("aborts now"), "{stderr}");
    let hook = std::fs::read_to_string(dir.path().join("hook.txt")).expect("the hook ran");
    assert!(
        hook.contains("hook saw: lpnav test error") && hook.contains("Some(\"lpnav test error\")"),
        "{hook}"
    );
    assert!(!dir.path().join("MUJOCO_LOG.TXT").exists(), "MuJoCo wrote its log file");
}

fn libc_sigabrt() -> i32 {
    6
}
