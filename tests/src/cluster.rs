//! A cluster of hosts on this machine for the fault and security tests:
//! one Linux network namespace per host, joined to a bridge in a switch
//! namespace of its own (built by `scripts/cluster.sh`, the same script users
//! run), with addresses in 10.77.0.0/24 that exist only inside those
//! namespaces. Processes run in a host with `ip netns exec`.
//!
//! [`Cluster`] removes its namespaces (and kills whatever still runs in them)
//! when it is dropped, also when the test panics; a cluster left by a test
//! process that was killed is removed by the next `up` (its id names the dead
//! pid). Creating namespaces needs root: without it [`Cluster::up`] fails with
//! the reason.
//!
//! Link faults: [`Cluster::link`] takes a host's interface down and up;
//! [`Cluster::impair`] adds delay and loss to a host's link, with `tc netem`
//! where the kernel has it and otherwise with a user-space wire: the host's
//! link is then a pair of TAP devices whose packets this process carries,
//! delaying each by the delay and dropping each with the loss probability
//! (what netem does to egress, here applied to both directions).
use anyhow::{bail, Context, Result};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::Read;
use std::os::fd::{AsRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

/// The router's port on its host (configs/zenoh/router.json5).
pub const ROUTER_PORT: u16 = 7447;

/// `scripts/cluster.sh`.
pub fn cluster_script() -> PathBuf {
    crate::repo_root().join("scripts/cluster.sh")
}

/// The zenohd that `scripts/setup.sh` installs.
pub fn zenohd() -> Result<PathBuf> {
    let path = crate::repo_root().join(".deps/zenohd/bin/zenohd");
    if !path.is_file() {
        bail!(
            "{} is missing: run scripts/setup.sh (it installs zenohd 1.10.2)",
            path.display()
        );
    }
    Ok(path)
}

/// One host of a cluster.
#[derive(Debug, Clone)]
pub struct Host {
    pub name: String,
    /// Its network namespace.
    pub ns: String,
    /// Its address on the cluster network.
    pub ip: String,
}

/// Delay and loss a [`Wire`] applies, shared with its threads.
#[derive(Default)]
struct Impairment {
    delay_us: AtomicU64,
    /// Loss probability in parts per million.
    loss_ppm: AtomicU32,
    /// Packets carried and dropped (both directions).
    carried: AtomicU64,
    dropped: AtomicU64,
}

/// A host link made of two TAP devices (one in the host, one on the switch's
/// bridge) whose frames threads of this process carry across.
struct Wire {
    impairment: Arc<Impairment>,
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Drop for Wire {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

const TUNSETIFF: libc::c_ulong = 0x4004_54ca;
const IFF_TAP: libc::c_short = 0x0002;
const IFF_NO_PI: libc::c_short = 0x1000;

/// Opens the persistent TAP `dev` of namespace `ns` (a thread enters the
/// namespace for the open; the descriptor works from anywhere after).
fn open_tap(ns: &str, dev: &str) -> Result<OwnedFd> {
    let ns_path = PathBuf::from("/run/netns").join(ns);
    let dev = dev.to_string();
    std::thread::spawn(move || -> Result<OwnedFd> {
        let ns_file =
            File::open(&ns_path).with_context(|| format!("opening {}", ns_path.display()))?;
        // SAFETY: setns on this thread only, with a namespace fd we own.
        if unsafe { libc::setns(ns_file.as_raw_fd(), libc::CLONE_NEWNET) } != 0 {
            bail!(
                "entering {}: {}",
                ns_path.display(),
                std::io::Error::last_os_error()
            );
        }
        let tun = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open("/dev/net/tun")
            .context("opening /dev/net/tun")?;
        let mut ifr = [0u8; 40];
        ifr[..dev.len()].copy_from_slice(dev.as_bytes());
        ifr[16..18].copy_from_slice(&(IFF_TAP | IFF_NO_PI).to_ne_bytes());
        // SAFETY: TUNSETIFF reads and writes a 40-byte struct ifreq we own.
        if unsafe { libc::ioctl(tun.as_raw_fd(), TUNSETIFF, ifr.as_mut_ptr()) } != 0 {
            bail!(
                "attaching to TAP {dev}: {}",
                std::io::Error::last_os_error()
            );
        }
        Ok(OwnedFd::from(tun))
    })
    .join()
    .map_err(|_| anyhow::anyhow!("the TAP-opening thread panicked"))?
}

/// Waits up to 100 ms for `fd` to be readable.
fn readable(fd: i32) -> bool {
    let mut p = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one pollfd we own.
    unsafe { libc::poll(&mut p, 1, 100) > 0 && (p.revents & libc::POLLIN) != 0 }
}

impl Wire {
    fn start(host_ns: &str, switch_ns: &str, switch_dev: &str) -> Result<Wire> {
        let a = Arc::new(open_tap(host_ns, "eth0")?);
        let b = Arc::new(open_tap(switch_ns, switch_dev)?);
        let impairment = Arc::new(Impairment::default());
        let stop = Arc::new(AtomicBool::new(false));
        let mut threads = vec![];
        for (seed, (from, to)) in [(a.clone(), b.clone()), (b, a)].into_iter().enumerate() {
            let (tx, rx) = mpsc::channel::<(Instant, Vec<u8>)>();
            let (imp, stop_r, stop_w) = (impairment.clone(), stop.clone(), stop.clone());
            // Reader: takes frames off one side, drops some, stamps the rest
            // with their departure time. A constant delay keeps the order.
            threads.push(std::thread::spawn(move || {
                let mut rng = 0x9e37_79b9_7f4a_7c15u64 ^ (seed as u64 + 1);
                let mut buf = vec![0u8; 65536];
                while !stop_r.load(Ordering::Relaxed) {
                    if !readable(from.as_raw_fd()) {
                        continue;
                    }
                    // SAFETY: read into a buffer we own, of its length.
                    let n =
                        unsafe { libc::read(from.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()) };
                    if n <= 0 {
                        continue;
                    }
                    rng ^= rng << 13;
                    rng ^= rng >> 7;
                    rng ^= rng << 17;
                    if (rng % 1_000_000) < imp.loss_ppm.load(Ordering::Relaxed) as u64 {
                        imp.dropped.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    let due = Instant::now()
                        + Duration::from_micros(imp.delay_us.load(Ordering::Relaxed));
                    if tx.send((due, buf[..n as usize].to_vec())).is_err() {
                        break;
                    }
                }
            }));
            let imp = impairment.clone();
            threads.push(std::thread::spawn(move || {
                while !stop_w.load(Ordering::Relaxed) {
                    let Ok((due, frame)) = rx.recv_timeout(Duration::from_millis(100)) else {
                        continue;
                    };
                    let wait = due.saturating_duration_since(Instant::now());
                    if !wait.is_zero() {
                        std::thread::sleep(wait);
                    }
                    // SAFETY: write of a frame we own. A full TAP queue drops
                    // the frame, as a full NIC queue would.
                    unsafe { libc::write(to.as_raw_fd(), frame.as_ptr().cast(), frame.len()) };
                    imp.carried.fetch_add(1, Ordering::Relaxed);
                }
            }));
        }
        Ok(Wire {
            impairment,
            stop,
            threads,
        })
    }
}

static CLUSTERS: AtomicU32 = AtomicU32::new(0);

/// A running cluster; dropping it removes every namespace it made.
pub struct Cluster {
    pub id: String,
    hosts: BTreeMap<String, Host>,
    wires: BTreeMap<String, Wire>,
    /// Where process logs go.
    pub logs: PathBuf,
    _logs_dir: tempfile::TempDir,
}

/// How [`Cluster::impair`] impaired a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImpairedBy {
    Netem,
    UserSpaceWire,
}

impl Cluster {
    /// Creates the hosts (the first is 10.77.0.1, the next .2, ...). Hosts
    /// in `wired` get a TAP link carried by this process, so that
    /// [`Cluster::impair`] works on kernels without netem.
    pub fn up(hosts: &[&str], wired: &[&str]) -> Result<Cluster> {
        let id = format!(
            "{}.{}",
            std::process::id(),
            CLUSTERS.fetch_add(1, Ordering::SeqCst)
        );
        let mut cmd = Command::new(cluster_script());
        cmd.args(["up", "--id", &id]);
        for w in wired {
            cmd.args(["--wire", w]);
        }
        cmd.args(hosts);
        let out = cmd
            .output()
            .with_context(|| format!("running {}", cluster_script().display()))?;
        let logs_dir = tempfile::tempdir().context("creating a log directory")?;
        // Built before checking the status, so a half-made cluster is removed.
        let mut cluster = Cluster {
            id: id.clone(),
            hosts: BTreeMap::new(),
            wires: BTreeMap::new(),
            logs: logs_dir.path().to_path_buf(),
            _logs_dir: logs_dir,
        };
        if !out.status.success() {
            bail!(
                "could not create the cluster's network namespaces ({}): {}",
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            );
        }
        for line in String::from_utf8_lossy(&out.stdout).lines() {
            let f: Vec<&str> = line.split_whitespace().collect();
            if let [name, ns, ip] = f[..] {
                cluster.hosts.insert(
                    name.into(),
                    Host {
                        name: name.into(),
                        ns: ns.into(),
                        ip: ip.into(),
                    },
                );
            }
        }
        for h in hosts {
            if !cluster.hosts.contains_key(*h) {
                bail!(
                    "cluster.sh up did not report host `{h}`: {}",
                    String::from_utf8_lossy(&out.stdout)
                );
            }
        }
        let switch = format!("lpnc-{id}-sw");
        for w in wired {
            let ns = cluster.host(w)?.ns.clone();
            let wire = Wire::start(&ns, &switch, &format!("v-{w}"))
                .with_context(|| format!("starting the wire of host {w}"))?;
            cluster.wires.insert(w.to_string(), wire);
        }
        Ok(cluster)
    }

    pub fn host(&self, name: &str) -> Result<&Host> {
        self.hosts
            .get(name)
            .with_context(|| format!("no host `{name}` in cluster {}", self.id))
    }

    /// `tcp/<router ip>:7447`.
    pub fn router_endpoint(&self, router_host: &str) -> Result<String> {
        Ok(format!("tcp/{}:{ROUTER_PORT}", self.host(router_host)?.ip))
    }

    /// A command that runs `program` on `host`.
    pub fn command(&self, host: &str, program: impl AsRef<std::ffi::OsStr>) -> Result<Command> {
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", self.host(host)?.ns.as_str()])
            .arg(program);
        Ok(cmd)
    }

    /// Runs `args` on `host` to completion; fails with its output when it fails.
    pub fn exec(&self, host: &str, args: &[&str]) -> Result<String> {
        let (program, rest) = args.split_first().context("no command")?;
        let out = self
            .command(host, program)?
            .args(rest)
            .output()
            .with_context(|| format!("running {args:?} on {host}"))?;
        if !out.status.success() {
            bail!(
                "{args:?} on {host} failed ({}): {}",
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            );
        }
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    }

    /// Starts `program args` on `host`, its stdout and stderr in
    /// `<logs>/<label>.log` (appended, so a restarted process adds to it).
    pub fn spawn(
        &self,
        host: &str,
        label: &str,
        program: impl AsRef<std::ffi::OsStr>,
        args: &[String],
    ) -> Result<Proc> {
        self.spawn_in(host, label, program, args, &crate::repo_root(), &[])
    }

    /// [`spawn`](Self::spawn) in the working directory `cwd` with extra
    /// environment variables.
    pub fn spawn_in(
        &self,
        host: &str,
        label: &str,
        program: impl AsRef<std::ffi::OsStr>,
        args: &[String],
        cwd: &Path,
        env: &[(&str, &str)],
    ) -> Result<Proc> {
        let log = self.logs.join(format!("{label}.log"));
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log)
            .with_context(|| format!("opening {}", log.display()))?;
        let start = file.metadata().map(|m| m.len()).unwrap_or(0);
        let mut cmd = self.command(host, program)?;
        cmd.args(args)
            .envs(env.iter().copied())
            .current_dir(cwd)
            .stdin(Stdio::null())
            .stdout(file.try_clone()?)
            .stderr(file);
        let child = cmd
            .spawn()
            .with_context(|| format!("starting {label} on {host}"))?;
        Ok(Proc {
            label: label.into(),
            child: Some(child),
            log,
            start,
        })
    }

    /// Takes `host`'s link down (`up = false`) or up, as `ip link set` does.
    pub fn link(&self, host: &str, up: bool) -> Result<()> {
        self.exec(
            host,
            &["ip", "link", "set", "eth0", if up { "up" } else { "down" }],
        )
        .map(|_| ())
    }

    /// Delays every packet of `host`'s link by `delay` and drops `loss` of
    /// them (0.01 = 1%): `tc netem` when the kernel has it, else the
    /// user-space wire (the host must be one of `up`'s `wired`).
    pub fn impair(&self, host: &str, delay: Duration, loss: f64) -> Result<ImpairedBy> {
        let delay_arg = format!("{}us", delay.as_micros());
        let loss_arg = format!("{}%", loss * 100.0);
        let netem = self.exec(
            host,
            &[
                "tc",
                "qdisc",
                "replace",
                "dev",
                "eth0",
                "root",
                "netem",
                "delay",
                delay_arg.as_str(),
                "loss",
                loss_arg.as_str(),
            ],
        );
        match (netem, self.wires.get(host)) {
            (Ok(_), _) => Ok(ImpairedBy::Netem),
            (Err(_), Some(wire)) => {
                wire.impairment
                    .delay_us
                    .store(delay.as_micros() as u64, Ordering::SeqCst);
                wire.impairment
                    .loss_ppm
                    .store((loss * 1e6).round() as u32, Ordering::SeqCst);
                Ok(ImpairedBy::UserSpaceWire)
            }
            (Err(e), None) => Err(e.context(format!(
                "this kernel has no tc netem and host {host} has no user-space wire"
            ))),
        }
    }

    /// Packets the user-space wire of `host` carried and dropped so far.
    pub fn wire_counts(&self, host: &str) -> Option<(u64, u64)> {
        self.wires.get(host).map(|w| {
            (
                w.impairment.carried.load(Ordering::Relaxed),
                w.impairment.dropped.load(Ordering::Relaxed),
            )
        })
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        // The script kills what still runs in the hosts, then removes them.
        let _ = Command::new(cluster_script())
            .args(["down", "--id", &self.id])
            .stdout(Stdio::null())
            .status();
        self.wires.clear();
    }
}

/// A process on a host; killed (SIGKILL) when dropped.
pub struct Proc {
    pub label: String,
    child: Option<Child>,
    pub log: PathBuf,
    /// Where this process's output starts in the log.
    start: u64,
}

impl Proc {
    pub fn pid(&self) -> i32 {
        self.child.as_ref().map_or(0, |c| c.id() as i32)
    }

    pub fn signal(&self, signal: i32) {
        if self.child.is_some() {
            // SAFETY: kill(2) on a child we spawned and have not reaped.
            unsafe {
                libc::kill(self.pid(), signal);
            }
        }
    }

    /// SIGKILL, then reaps it.
    pub fn kill9(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Whether it still runs (an exit is reaped and reported in the error).
    pub fn check_running(&mut self) -> Result<()> {
        if let Some(c) = self.child.as_mut() {
            if let Some(status) = c.try_wait()? {
                self.child = None;
                bail!("{} exited early ({status}):\n{}", self.label, self.output());
            }
            return Ok(());
        }
        bail!("{} is not running", self.label)
    }

    /// Waits up to `timeout` for it to exit.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Result<std::process::ExitStatus> {
        let deadline = Instant::now() + timeout;
        let child = self
            .child
            .as_mut()
            .with_context(|| format!("{} already reaped", self.label))?;
        loop {
            if let Some(status) = child.try_wait()? {
                self.child = None;
                return Ok(status);
            }
            if Instant::now() > deadline {
                bail!(
                    "{} still running after {timeout:?}:\n{}",
                    self.label,
                    self.output()
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// SIGINT, then waits for a clean exit; returns its output.
    pub fn interrupt(&mut self, timeout: Duration) -> Result<String> {
        self.signal(libc::SIGINT);
        let status = self.wait_timeout(timeout)?;
        let out = self.output();
        if !status.success() {
            bail!("{} failed after SIGINT ({status}):\n{out}", self.label);
        }
        Ok(out)
    }

    /// What this process wrote so far.
    pub fn output(&self) -> String {
        let mut text = String::new();
        if let Ok(mut f) = File::open(&self.log) {
            use std::io::Seek;
            let _ = f.seek(std::io::SeekFrom::Start(self.start));
            let _ = f.read_to_string(&mut text);
        }
        text
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill9();
    }
}

/// The complete rows of a run's scalars.csv (read with the learner's own
/// serde rows; a field is reached by name, or by column index).
pub fn scalar_rows(run_dir: &Path) -> Vec<lpnav_learner::curves::ScalarRow> {
    lpnav_learner::curves::read_rows(&run_dir.join("scalars.csv"))
}

/// Polls `check` every 200 ms until it gives `Some`, for at most `timeout`;
/// the error names `what`.
pub fn wait_for<T>(
    what: &str,
    timeout: Duration,
    mut check: impl FnMut() -> Result<Option<T>>,
) -> Result<T> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(v) = check()? {
            return Ok(v);
        }
        if Instant::now() > deadline {
            bail!("timed out after {timeout:?} waiting for {what}");
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// The newest `backbone_version` in the telemetry lines `lpnav telemetry
/// --json` printed for `stream` (an actor id, or a robot's stream such as
/// `state`), and how many lines it printed for it.
pub fn observed_version(observer: &Proc, stream: &str) -> (Option<u64>, usize) {
    let key = format!("/telemetry/{stream}\"");
    let mut newest = None;
    let mut lines = 0;
    for line in observer.output().lines().filter(|l| l.contains(&key)) {
        lines += 1;
        if let Some(v) = line
            .split("\"backbone_version\":")
            .nth(1)
            .and_then(leading_number)
        {
            newest = Some(newest.map_or(v, |n: u64| n.max(v)));
        }
    }
    (newest, lines)
}

fn leading_number(text: &str) -> Option<u64> {
    text.trim_start()
        .chars()
        .take_while(char::is_ascii_digit)
        .collect::<String>()
        .parse()
        .ok()
}

/// The number right after the last `marker` in `text`.
pub fn number_after(text: &str, marker: &str) -> Option<u64> {
    let at = text.rfind(marker)?;
    leading_number(&text[at + marker.len()..])
}
