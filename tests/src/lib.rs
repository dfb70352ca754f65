//! Integration tests for lpnav live in `tests/tests/`: each drives real
//! processes, real Zenoh sessions on 127.0.0.1, the real MuJoCo and libtorch.
//! This library holds the small helpers they share.
pub mod cluster;

use std::path::PathBuf;

/// The repository root (where `Cargo.toml` of the workspace lives).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The campaign's deploy backbone: the newest checkpoint in
/// `results/g1_backbone/deploy/` (the newest that held the stand on the
/// mesh model, see its README; the training checkpoint beside it is for
/// `--resume` and need not transfer yet).
pub fn deploy_backbone() -> anyhow::Result<PathBuf> {
    use anyhow::Context;
    let dir = repo_root().join("results/g1_backbone/deploy");
    let mut found: Vec<PathBuf> = std::fs::read_dir(&dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .collect();
    found.sort();
    found.pop().with_context(|| format!("no checkpoint in {}", dir.display()))
}

/// `cargo` as the test harness was started with.
pub fn cargo() -> std::process::Command {
    std::process::Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
}

/// A child process that is killed if the test panics before it ends.
pub struct ChildGuard(pub Option<std::process::Child>);

impl ChildGuard {
    pub fn spawn(cmd: &mut std::process::Command) -> Self {
        Self(Some(cmd.spawn().expect("spawn child")))
    }
    pub fn pid(&self) -> i32 {
        self.0.as_ref().map_or(0, |c| c.id() as i32)
    }
    /// Sends `signal` (e.g. `libc::SIGINT`).
    pub fn signal(&self, signal: i32) {
        // SAFETY: kill(2) on our own child.
        unsafe {
            libc_kill(self.pid(), signal);
        }
    }
    /// Waits up to `timeout` for the process to exit.
    pub fn wait_timeout(&mut self, timeout: std::time::Duration) -> Option<std::process::ExitStatus> {
        let deadline = std::time::Instant::now() + timeout;
        let child = self.0.as_mut()?;
        loop {
            if let Ok(Some(status)) = child.try_wait() {
                self.0 = None;
                return Some(status);
            }
            if std::time::Instant::now() > deadline {
                return None;
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

extern "C" {
    #[link_name = "kill"]
    fn libc_kill(pid: i32, sig: i32) -> i32;
}

/// A free TCP port on 127.0.0.1, as a Zenoh endpoint.
pub fn loopback_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind loopback");
    format!("tcp/127.0.0.1:{}", l.local_addr().expect("addr").port())
}

/// Writes a small, fast training config for tests into `dir`. One libtorch
/// thread per learner: a test binary runs several learners at once, and a
/// 2-thread update slowed 5x when another process held a core.
pub fn small_config(dir: &std::path::Path, name: &str, extra: &str) -> std::path::PathBuf {
    let path = dir.join("train.toml");
    let text = format!(
        "[run]\nname = \"{name}\"\nruns_dir = \"{}\"\n\n[actor]\nnum_envs = 4\nsteps_per_chunk = 24\ntelemetry_every = 0\n\n\
         [learner]\nprogress = false\ncheckpoint_every = 2\nbatch_timeout_s = 5.0\ntorch_threads = 1\n\n[ppo]\nnum_mini_batches = 2\n\n{extra}",
        dir.join("runs").display()
    );
    std::fs::write(&path, text).expect("write config");
    path
}
