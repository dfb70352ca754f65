//! How `lpnav train` runs its processes: it starts the learner and K
//! actors, restarts an actor that dies (with backoff), stops the run with
//! the learner's final checkpoint when no actor can be restarted, gives the
//! learner time to write that checkpoint on Ctrl-C, and leaves no process
//! behind on any way out (a failed start, an error, a panic).
use anyhow::{bail, Context, Result};
use std::collections::BTreeMap;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How the supervisor restarts actors and stops processes (from `[run]`).
#[derive(Debug, Clone, PartialEq)]
pub struct Policy {
    /// Restarts of one actor in a row before it is given up.
    pub max_restarts: u32,
    /// Wait before the first restart, s; doubled for each further one in a row.
    pub backoff_s: f64,
    /// Longest wait between restarts, s.
    pub backoff_max_s: f64,
    /// An actor that ran this long before dying starts its count afresh, s.
    pub healthy_after_s: f64,
    /// How long a stop waits for the learner's final checkpoint, s.
    pub learner_stop_timeout_s: f64,
    /// How long a stop waits for each actor before killing it, s.
    pub actor_stop_timeout_s: f64,
}

/// Ctrl-C / SIGTERM presses, counted: the first stops the run, the second
/// stops waiting for the learner's checkpoint.
pub fn interrupts() -> Result<Arc<AtomicUsize>> {
    let n = Arc::new(AtomicUsize::new(0));
    let h = n.clone();
    ctrlc::set_handler(move || {
        h.fetch_add(1, Ordering::SeqCst);
    })
    .context("installing the Ctrl-C handler")?;
    Ok(n)
}

/// How a process ended, in words.
pub fn describe(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(0), _) => "exited normally".into(),
        (Some(c), _) => format!("exited with status {c}"),
        (None, Some(s)) => format!("was killed by signal {s} ({})", signal_name(s)),
        _ => format!("ended ({status})"),
    }
}

fn signal_name(s: i32) -> &'static str {
    match s {
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGINT => "SIGINT",
        libc::SIGABRT => "SIGABRT, e.g. a fatal MuJoCo error",
        libc::SIGSEGV => "SIGSEGV",
        _ => "signal",
    }
}

/// Child processes by name. Dropping the set kills (SIGKILL) and reaps
/// every one still running, so an early return leaves no orphan; each child
/// also gets SIGINT if this process dies first (`PR_SET_PDEATHSIG`), which
/// lets a learner write its final checkpoint.
pub struct Children {
    program: PathBuf,
    procs: BTreeMap<String, (Child, Instant)>,
}

impl Children {
    pub fn new(program: impl Into<PathBuf>) -> Self {
        Self {
            program: program.into(),
            procs: BTreeMap::new(),
        }
    }

    /// Starts `name` as the set's program with `args`.
    pub fn spawn(&mut self, name: &str, args: &[String]) -> Result<u32> {
        let program = self.program.clone();
        self.spawn_program(name, &program, args)
    }

    /// Starts `name` as `program` with `args` (replacing an ended one of that name).
    pub fn spawn_program(&mut self, name: &str, program: &Path, args: &[String]) -> Result<u32> {
        let mut cmd = Command::new(program);
        cmd.args(args);
        // SAFETY: prctl and signal are async-signal-safe; nothing else runs
        // between fork and exec.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGINT as libc::c_ulong);
                // Children are stopped with SIGINT. Started from a background
                // job of a non-interactive shell (`nohup lpnav train ... &`),
                // this process inherits SIGINT ignored and would pass that on:
                // a child would then sit out the stop timeout and be killed
                // (a CI run launched that way failed on it).
                libc::signal(libc::SIGINT, libc::SIG_DFL);
                Ok(())
            });
        }
        let child = cmd
            .spawn()
            .with_context(|| format!("starting {name} ({} {})", program.display(), args.join(" ")))?;
        let pid = child.id();
        if let Some((mut old, _)) = self.procs.insert(name.to_string(), (child, Instant::now())) {
            let _ = old.kill();
            let _ = old.wait();
        }
        Ok(pid)
    }

    /// The pid of `name` while it is known (running or not yet reaped).
    pub fn pid(&self, name: &str) -> Option<u32> {
        self.procs.get(name).map(|(c, _)| c.id())
    }

    /// Every child's pid, by name.
    pub fn pids(&self) -> Vec<(String, u32)> {
        self.procs.iter().map(|(n, (c, _))| (n.clone(), c.id())).collect()
    }

    /// Reaps `name` if it ended: its status and how long it ran. It is then
    /// forgotten (a restart spawns it anew).
    pub fn try_wait(&mut self, name: &str) -> Result<Option<(ExitStatus, Duration)>> {
        let Some((child, started)) = self.procs.get_mut(name) else {
            return Ok(None);
        };
        let ran = started.elapsed();
        match child.try_wait().with_context(|| format!("waiting for {name}"))? {
            Some(status) => {
                self.procs.remove(name);
                Ok(Some((status, ran)))
            }
            None => Ok(None),
        }
    }

    /// Sends SIGINT to `name` (it stops at its next check; a learner writes
    /// its final checkpoint).
    pub fn interrupt(&self, name: &str) {
        if let Some((c, _)) = self.procs.get(name) {
            // SAFETY: kill(2) on a pid we spawned and have not reaped.
            unsafe {
                libc::kill(c.id() as i32, libc::SIGINT);
            }
        }
    }

    /// Waits for `name` until `deadline` (or until `give_up` says so), then
    /// kills it. Returns its status, and whether it had to be killed.
    pub fn wait_until(&mut self, name: &str, deadline: Instant, give_up: &dyn Fn() -> bool) -> Result<Option<(ExitStatus, bool)>> {
        loop {
            if let Some((status, _)) = self.try_wait(name)? {
                return Ok(Some((status, false)));
            }
            let Some((child, _)) = self.procs.get_mut(name) else {
                return Ok(None);
            };
            if Instant::now() >= deadline || give_up() {
                let _ = child.kill();
                let status = child.wait().with_context(|| format!("reaping {name}"))?;
                self.procs.remove(name);
                return Ok(Some((status, true)));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        for (name, (child, _)) in self.procs.iter_mut() {
            if let Ok(None) = child.try_wait() {
                eprintln!("lpnav train: stopping {name} (pid {})", child.id());
                let _ = child.kill();
            }
            let _ = child.wait();
        }
    }
}

/// One actor slot of the run.
#[derive(Debug, Clone, Default)]
pub struct ActorRecord {
    /// Restarts done.
    pub restarts: u32,
    /// Deaths in a row (reset after a healthy run).
    pub failures_in_row: u32,
    /// Each death, in words.
    pub deaths: Vec<String>,
    /// No more restarts: the reason.
    pub given_up: Option<String>,
    next_start: Option<Instant>,
}

/// What a supervised run did.
#[derive(Debug, Clone, Default)]
pub struct Report {
    pub learner: Option<ExitStatus>,
    /// The learner had to be killed (it did not end within the stop timeout).
    pub learner_killed: bool,
    pub actors: BTreeMap<String, ActorRecord>,
    /// The run stopped because every actor was given up.
    pub all_actors_lost: bool,
}

impl Report {
    pub fn restarts(&self) -> u32 {
        self.actors.values().map(|a| a.restarts).sum()
    }
    /// One line per actor that died, restarts and deaths.
    pub fn render(&self) -> String {
        let mut s = format!("lpnav train: actor restarts {}", self.restarts());
        let per: Vec<String> = self
            .actors
            .iter()
            .filter(|(_, a)| a.restarts > 0)
            .map(|(n, a)| format!("{n} {}", a.restarts))
            .collect();
        if !per.is_empty() {
            s.push_str(&format!(" ({})", per.join(", ")));
        }
        s.push('\n');
        for (name, a) in &self.actors {
            if !a.deaths.is_empty() {
                s.push_str(&format!("  {name}: {}\n", a.deaths.join("; ")));
            }
            if let Some(why) = &a.given_up {
                s.push_str(&format!("  {name}: given up ({why})\n"));
            }
        }
        s
    }
}

/// Runs the started learner and actors until the learner ends, Ctrl-C, or
/// every actor is lost; `actor_args(i, restarts)` gives actor i's arguments.
/// Every child has ended when this returns.
pub fn supervise(
    procs: &mut Children,
    policy: &Policy,
    actors: usize,
    actor_args: &dyn Fn(usize, u32) -> Vec<String>,
    interrupts: &AtomicUsize,
) -> Result<Report> {
    let names: Vec<String> = (0..actors).map(|i| format!("actor-{i}")).collect();
    let mut report = Report {
        actors: names.iter().map(|n| (n.clone(), ActorRecord::default())).collect(),
        ..Default::default()
    };
    let mut stop_reason = None;
    loop {
        if let Some((status, _)) = procs.try_wait("learner")? {
            report.learner = Some(status);
            break;
        }
        if interrupts.load(Ordering::SeqCst) > 0 {
            stop_reason = Some("Ctrl-C");
            break;
        }
        let now = Instant::now();
        for (i, name) in names.iter().enumerate() {
            let rec = report.actors.get_mut(name).context("actor record")?;
            if let Some((status, ran)) = procs.try_wait(name)? {
                if interrupts.load(Ordering::SeqCst) > 0 {
                    // Ctrl-C reached the actor too (the terminal signals the
                    // whole group): a stop, not a death.
                    continue;
                }
                let death = format!("{} after {:.1} s", describe(status), ran.as_secs_f64());
                eprintln!("lpnav train: {name} {death}");
                rec.deaths.push(death.clone());
                if ran.as_secs_f64() >= policy.healthy_after_s {
                    rec.failures_in_row = 0;
                }
                rec.failures_in_row += 1;
                if rec.failures_in_row > policy.max_restarts {
                    let why = format!("died {} times in a row, the last time {death}", rec.failures_in_row);
                    eprintln!(
                        "lpnav train: {name} is not restarted again: {why} ([run] max_actor_restarts = {})",
                        policy.max_restarts
                    );
                    rec.given_up = Some(why);
                } else {
                    let wait = (policy.backoff_s * 2f64.powi(rec.failures_in_row as i32 - 1)).min(policy.backoff_max_s);
                    eprintln!(
                        "lpnav train: restarting {name} in {wait:.1} s (restart {} in a row of at most {})",
                        rec.failures_in_row, policy.max_restarts
                    );
                    rec.next_start = Some(now + Duration::from_secs_f64(wait));
                }
            }
            if rec.next_start.is_some_and(|t| now >= t) {
                rec.next_start = None;
                rec.restarts += 1;
                match procs.spawn(name, &actor_args(i, rec.restarts)) {
                    Ok(pid) => eprintln!("lpnav train: {name} restarted (pid {pid}, restart {})", rec.restarts),
                    Err(e) => {
                        let why = format!("could not be restarted: {e:#}");
                        eprintln!("lpnav train: {name} {why}");
                        rec.deaths.push(why.clone());
                        rec.given_up = Some(why);
                    }
                }
            }
        }
        if actors > 0 && report.actors.values().all(|a| a.given_up.is_some()) {
            report.all_actors_lost = true;
            stop_reason = Some("no actor is left");
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    // Stop: actors first (they hold no state), then the learner, which
    // checks its stop flag while it waits for chunks and after each update,
    // and writes its final checkpoint.
    for name in &names {
        procs.interrupt(name);
    }
    if let Some(reason) = stop_reason {
        eprintln!(
            "lpnav train: stopping ({reason}): the learner writes its final checkpoint (up to {:.0} s; Ctrl-C again to stop it now)",
            policy.learner_stop_timeout_s
        );
        procs.interrupt("learner");
    }
    let actor_deadline = Instant::now() + Duration::from_secs_f64(policy.actor_stop_timeout_s);
    for name in &names {
        if let Some((status, killed)) = procs.wait_until(name, actor_deadline, &|| false)? {
            if killed {
                eprintln!(
                    "lpnav train: {name} did not stop within {} s and was killed ({})",
                    policy.actor_stop_timeout_s,
                    describe(status)
                );
            }
        }
    }
    if report.learner.is_none() {
        let deadline = Instant::now() + Duration::from_secs_f64(policy.learner_stop_timeout_s);
        let presses = interrupts.load(Ordering::SeqCst);
        let again = || interrupts.load(Ordering::SeqCst) > presses.max(1);
        if let Some((status, killed)) = procs.wait_until("learner", deadline, &again)? {
            report.learner = Some(status);
            report.learner_killed = killed;
            if killed {
                eprintln!(
                    "lpnav train: the learner was killed before its final checkpoint ({})",
                    describe(status)
                );
            }
        }
    }
    Ok(report)
}

/// The error of a run that lost every actor: what died, and how.
pub fn all_lost_error(report: &Report, final_checkpoint: Option<&Path>) -> anyhow::Error {
    let died: Vec<String> = report
        .actors
        .iter()
        .map(|(n, a)| format!("{n} {}", a.given_up.as_deref().unwrap_or("stopped")))
        .collect();
    let ckpt = final_checkpoint.map_or("no final checkpoint was found".to_string(), |p| {
        format!("final checkpoint {}", p.display())
    });
    anyhow::anyhow!("training stopped: no actor could be restarted ({}); {ckpt}", died.join("; "))
}

/// Fails unless `status` is a clean exit of the learner.
pub fn check_learner(report: &Report) -> Result<()> {
    match report.learner {
        Some(s) if s.success() => Ok(()),
        Some(s) if report.learner_killed => bail!(
            "the learner was killed at the stop ({}): its final checkpoint may be missing",
            describe(s)
        ),
        Some(s) => bail!("the learner failed: it {}", describe(s)),
        None => bail!("the learner's end was not observed"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn alive(pid: u32) -> bool {
        // A reaped child's /proc entry is gone; a zombie would show state Z.
        std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| !s.contains(") Z "))
    }

    #[test]
    fn a_failed_start_stops_every_process_already_started() {
        let mut procs = Children::new("sleep");
        let learner = procs.spawn("learner", &["60".into()]).expect("sleep starts");
        let a0 = procs.spawn("actor-0", &["60".into()]).expect("sleep starts");
        assert!(alive(learner) && alive(a0));
        // What `lpnav train` does: `?` on the failed start drops the set.
        let start = |procs: &mut Children| -> Result<()> {
            procs.spawn_program("actor-1", Path::new("/nonexistent/lpnav"), &[])?;
            Ok(())
        };
        let e = start(&mut procs).unwrap_err();
        assert!(format!("{e:#}").contains("starting actor-1 (/nonexistent/lpnav"), "{e:#}");
        drop(procs);
        assert!(!alive(learner) && !alive(a0), "no orphans: learner {learner}, actor-0 {a0}");
    }

    #[test]
    fn a_dead_actor_is_restarted_with_backoff_then_given_up_and_the_run_stops() {
        // Real processes: `false` for actors that die at once, `sleep 60` for
        // a learner that stops on SIGINT.
        let mut procs = Children::new("false");
        procs.spawn_program("learner", Path::new("sleep"), &["60".into()]).expect("learner");
        procs.spawn("actor-0", &[]).expect("actor");
        let policy = Policy {
            max_restarts: 2,
            backoff_s: 0.2,
            backoff_max_s: 0.3,
            healthy_after_s: 60.0,
            learner_stop_timeout_s: 5.0,
            actor_stop_timeout_s: 1.0,
        };
        let started = Instant::now();
        let presses = AtomicUsize::new(0);
        let report = supervise(&mut procs, &policy, 1, &|_, _| vec![], &presses).expect("supervised");
        assert!(report.all_actors_lost);
        let a = &report.actors["actor-0"];
        assert_eq!(a.restarts, 2);
        assert_eq!(a.deaths.len(), 3);
        assert!(a.deaths[0].contains("exited with status 1"), "{:?}", a.deaths);
        assert!(a.given_up.as_deref().is_some_and(|w| w.contains("3 times in a row")));
        // Backoff 0.2 s then 0.3 s (capped) before the two restarts.
        assert!(started.elapsed() >= Duration::from_millis(500), "{:?}", started.elapsed());
        // The learner got SIGINT and ended: no process is left.
        assert_eq!(report.learner.and_then(|s| s.signal()), Some(libc::SIGINT));
        assert!(procs.pids().is_empty());
        let text = all_lost_error(&report, None).to_string();
        assert!(
            text.contains("no actor could be restarted") && text.contains("actor-0 died 3 times"),
            "{text}"
        );
        assert!(report.render().contains("actor restarts 2 (actor-0 2)"), "{}", report.render());
    }
}
