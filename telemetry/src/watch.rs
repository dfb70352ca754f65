//! Live view of telemetry: a refreshing terminal page per stream, or one
//! JSON object per message for piping.
use crate::error::TelemetryError;
use lpnav_bus::{Bus, RawSample};
use lpnav_proto::envelope::{self, Header, MessageKind};
use lpnav_proto::messages::{Command, Telemetry, RAY_GROUPS, RAY_ZONES};
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::fmt::Write as _;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Window over which the per-stream rate is measured.
const RATE_WINDOW_NS: u64 = 2_000_000_000;

#[derive(Debug, Clone)]
pub struct WatchOptions {
    pub key_expr: String,
    /// One JSON object per message instead of the terminal view.
    pub json: bool,
    /// Terminal redraw period.
    pub refresh: Duration,
    /// Stop after this long (`None`: until stopped).
    pub duration: Option<Duration>,
}

impl Default for WatchOptions {
    fn default() -> Self {
        Self {
            key_expr: lpnav_proto::keys::telemetry_everywhere(),
            json: false,
            refresh: Duration::from_millis(250),
            duration: None,
        }
    }
}

/// What one key has delivered so far.
#[derive(Debug, Clone)]
pub struct StreamView {
    pub key: String,
    pub kind: MessageKind,
    pub messages: u64,
    /// Sequence numbers skipped by the sender (lost messages); saturates,
    /// since a header's seq is whatever the sender wrote.
    pub missing: u64,
    /// Times the stream's sequence number went back or repeated, or its
    /// sender id changed (a restarted or second sender): counted, and the
    /// count starts over from the new number.
    pub restarts: u64,
    pub last_header: Header,
    /// Receive time minus header timestamp of the last message, ms.
    pub latency_ms: f64,
    pub last_telemetry: Option<Box<Telemetry>>,
    recent_ns: VecDeque<u64>,
}

impl StreamView {
    fn new(key: &str, kind: MessageKind, header: Header) -> Self {
        Self {
            key: key.into(),
            kind,
            messages: 0,
            missing: 0,
            restarts: 0,
            last_header: header,
            latency_ms: 0.0,
            last_telemetry: None,
            recent_ns: VecDeque::new(),
        }
    }

    /// Messages per second over the last two seconds (as of `now_ns`).
    pub fn rate_hz(&self, now_ns: u64) -> f64 {
        let recent = self.recent_ns.iter().filter(|&&t| now_ns.saturating_sub(t) <= RATE_WINDOW_NS).count();
        recent as f64 / (RATE_WINDOW_NS as f64 / 1e9)
    }

    fn update(&mut self, kind: MessageKind, header: Header, received_ns: u64) {
        if self.messages > 0 {
            let last = self.last_header.seq;
            if header.sender_id == self.last_header.sender_id && header.seq > last {
                // At least 1 apart; a hostile jump to u64::MAX and another
                // gap would overflow a plain sum.
                self.missing = self.missing.saturating_add(header.seq - last - 1);
            } else {
                self.restarts += 1;
            }
        }
        self.kind = kind;
        self.messages += 1;
        self.latency_ms = received_ns.saturating_sub(header.timestamp_ns) as f64 / 1e6;
        self.last_header = header;
        self.recent_ns.push_back(received_ns);
        while self.recent_ns.front().is_some_and(|&t| received_ns.saturating_sub(t) > RATE_WINDOW_NS) {
            self.recent_ns.pop_front();
        }
    }
}

/// All streams seen, plus totals.
#[derive(Debug, Default)]
pub struct WatchState {
    pub streams: BTreeMap<String, StreamView>,
    pub messages: u64,
    pub undecodable: u64,
    logged: BTreeSet<&'static str>,
}

impl WatchState {
    /// Takes one sample; returns the decoded Telemetry (if it was one) and header.
    pub fn ingest(&mut self, sample: &RawSample) -> Option<(MessageKind, Header, Option<Box<Telemetry>>)> {
        let (kind, header, _) = match envelope::peek(&sample.payload) {
            Ok(p) => p,
            Err(e) => {
                self.undecodable += 1;
                let class = lpnav_bus::decode_error_class(&e);
                if self.logged.insert(class) {
                    eprintln!("lpnav-telemetry: skipping a non-lpnav sample on `{}`: {e} (further `{class}` only counted)", sample.key);
                }
                return None;
            }
        };
        let telemetry = if kind == MessageKind::Telemetry {
            match envelope::decode::<Telemetry>(&sample.payload) {
                Ok(env) => Some(Box::new(env.message)),
                Err(e) => {
                    self.undecodable += 1;
                    let class = lpnav_bus::decode_error_class(&e);
                    if self.logged.insert(class) {
                        eprintln!("lpnav-telemetry: telemetry body on `{}` did not decode: {e}", sample.key);
                    }
                    None
                }
            }
        } else {
            None
        };
        self.messages += 1;
        let view = self
            .streams
            .entry(sample.key.clone())
            .or_insert_with(|| StreamView::new(&sample.key, kind, header.clone()));
        view.update(kind, header.clone(), sample.received_ns);
        if telemetry.is_some() {
            view.last_telemetry.clone_from(&telemetry);
        }
        Some((kind, header, telemetry))
    }
}

/// One JSON line for a message: the header, and the Telemetry or another
/// small kind's body (`message`, from [`small_body_json`]) when given.
pub fn json_line(
    key: &str,
    kind: MessageKind,
    header: &Header,
    telemetry: Option<&Telemetry>,
    message: Option<serde_json::Value>,
    received_ns: u64,
) -> String {
    let latency_ms = received_ns.saturating_sub(header.timestamp_ns) as f64 / 1e6;
    let mut value = serde_json::json!({
        "key": key,
        "kind": kind.name(),
        "received_ns": received_ns,
        "latency_ms": latency_ms,
        "header": header,
    });
    if let Some(obj) = value.as_object_mut() {
        if let Some(t) = telemetry {
            obj.insert("telemetry".into(), serde_json::to_value(t).unwrap_or(serde_json::Value::Null));
        }
        if let Some(m) = message {
            obj.insert("message".into(), m);
        }
    }
    value.to_string()
}

/// The body of a small message kind as JSON (episode stats, actor hellos,
/// goals, curriculum updates), for `--json` subscribers such as a script
/// tallying how episodes end. Telemetry has its own field; the bulk kinds
/// (trajectory and demo chunks, weights: megabytes of floats) carry their
/// header only. None also for a body that does not decode (already counted
/// by [`WatchState::ingest`]'s peek, or left to the typed consumers).
pub fn small_body_json(kind: MessageKind, payload: &[u8]) -> Option<serde_json::Value> {
    use lpnav_proto::envelope::AnyMessage;
    if !matches!(kind, MessageKind::EpisodeStats | MessageKind::ActorHello | MessageKind::NavGoal | MessageKind::Curriculum) {
        return None;
    }
    let value = match envelope::decode_any(payload).ok()?.message {
        AnyMessage::EpisodeStats(m) => serde_json::to_value(m),
        AnyMessage::ActorHello(m) => serde_json::to_value(m),
        AnyMessage::NavGoal(m) => serde_json::to_value(m),
        AnyMessage::Curriculum(m) => serde_json::to_value(m),
        _ => return None,
    };
    value.ok()
}

/// Shade for a normalised return: near is dark, no return is blank.
fn shade(rho: f32) -> char {
    match rho {
        r if !r.is_finite() || r >= 0.999 => ' ',
        r if r < 0.15 => '█',
        r if r < 0.35 => '▓',
        r if r < 0.6 => '▒',
        r if r < 0.85 => '░',
        _ => '·',
    }
}

/// The three 8x8 groups side by side, two characters per zone.
pub fn ray_picture(rays: &[f32]) -> Vec<String> {
    let mut lines = vec![format!(" {:<19}{:<19}{:<19}", "front", "left", "right").trim_end().to_string()];
    for row in 0..8 {
        let mut line = String::new();
        for group in 0..RAY_GROUPS {
            line.push('|');
            for col in 0..8 {
                let rho = rays.get(group * RAY_ZONES + row * 8 + col).copied().unwrap_or(1.0);
                let c = shade(rho);
                line.push(c);
                line.push(c);
            }
            line.push_str("| ");
        }
        lines.push(line);
    }
    lines
}

fn cmd(c: &Command) -> String {
    format!("dpsi {:+.2} v {:.2}", c.dpsi, c.speed)
}

fn yes(b: bool) -> &'static str {
    if b {
        "yes"
    } else {
        "no"
    }
}

/// The whole terminal page (no escape codes).
pub fn render(state: &WatchState, key_expr: &str, elapsed: Duration, now_ns: u64) -> String {
    let mut page = String::new();
    let _ = writeln!(
        page,
        "lpnav telemetry on `{key_expr}`: {} streams, {} messages, {:.1} s   (Ctrl-C to quit)",
        state.streams.len(),
        state.messages,
        elapsed.as_secs_f64()
    );
    if state.streams.is_empty() {
        let _ = writeln!(page, "\n  waiting for messages...");
    }
    for view in state.streams.values() {
        let h = &view.last_header;
        let _ = writeln!(
            page,
            "\n{}  [{}]  {:.1} Hz  latency {:.1} ms  seq {} ({} missing)  from {}",
            view.key,
            view.kind.name(),
            view.rate_hz(now_ns),
            view.latency_ms,
            h.seq,
            view.missing,
            h.sender_id
        );
        let Some(t) = &view.last_telemetry else { continue };
        let _ = writeln!(
            page,
            "  mode {:<22} step {}  t {:.2} s  loop {:.2}/{:.1} ms  backbone v{} planner v{}",
            t.mode,
            t.step,
            t.time_s,
            t.loop_compute_us / 1000.0,
            t.loop_period_us / 1000.0,
            t.backbone_version,
            t.planner_version
        );
        let _ = writeln!(
            page,
            "  pose x {:+.2} y {:+.2} z {:.2} m  yaw {:+.1} deg  v {:+.2} m/s  goal body ({:+.2}, {:+.2}) m",
            t.base_pos[0],
            t.base_pos[1],
            t.base_pos[2],
            t.yaw.to_degrees(),
            t.base_lin_vel[0],
            t.goal_body[0],
            t.goal_body[1]
        );
        let _ = writeln!(
            page,
            "  cmd goal {} -> planner {} -> filtered {}",
            cmd(&t.cmd_goal),
            cmd(&t.cmd_planner),
            cmd(&t.cmd_filtered)
        );
        let _ = writeln!(
            page,
            "  filter braking {} yaw-damped {} cap {:.2} m/s front {:.2} m  contact {} hard {} feet {}{}",
            yes(t.filter.braking),
            yes(t.filter.yaw_damped),
            t.filter.speed_cap,
            t.filter.front_clearance,
            yes(t.contact_brush),
            yes(t.hard_collision),
            if t.foot_contacts[0] { 'L' } else { '-' },
            if t.foot_contacts[1] { 'R' } else { '-' }
        );
        for line in ray_picture(&t.rays) {
            let _ = writeln!(page, "  {line}");
        }
    }
    page
}

/// What a watch saw.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WatchSummary {
    pub messages: u64,
    pub per_stream: BTreeMap<String, u64>,
    pub undecodable: u64,
    pub elapsed: Duration,
}

impl std::fmt::Display for WatchSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let secs = self.elapsed.as_secs_f64().max(1e-9);
        writeln!(
            f,
            "watched {} messages ({:.1}/s) from {} streams in {:.1} s ({} undecodable skipped)",
            self.messages,
            self.messages as f64 / secs,
            self.per_stream.len(),
            secs,
            self.undecodable
        )?;
        for (key, n) in &self.per_stream {
            writeln!(f, "  {key}: {n} ({:.1}/s)", *n as f64 / secs)?;
        }
        Ok(())
    }
}

/// Subscribes to `options.key_expr` and shows what arrives on `out` until
/// `stop` is set (or the duration passes).
pub fn watch(bus: &Bus, options: &WatchOptions, stop: &AtomicBool, out: &mut dyn Write) -> Result<WatchSummary, TelemetryError> {
    let subscriber = bus.raw_subscriber(&options.key_expr)?;
    let mut state = WatchState::default();
    let started = Instant::now();
    let mut last_draw: Option<Instant> = None;
    while !stop.load(Ordering::Relaxed) && options.duration.is_none_or(|d| started.elapsed() < d) {
        if let Some(sample) = subscriber.recv_timeout(Duration::from_millis(50))? {
            if let Some((kind, header, telemetry)) = state.ingest(&sample) {
                if options.json {
                    let body = small_body_json(kind, &sample.payload);
                    let line = json_line(&sample.key, kind, &header, telemetry.as_deref(), body, sample.received_ns);
                    match writeln!(out, "{line}") {
                        Ok(()) => {}
                        // The reader went away (`| head`): a normal end.
                        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => break,
                        Err(e) => return Err(TelemetryError::Output(e)),
                    }
                }
            }
        }
        if !options.json && last_draw.is_none_or(|t| t.elapsed() >= options.refresh) {
            last_draw = Some(Instant::now());
            let page = render(&state, &options.key_expr, started.elapsed(), envelope::now_ns());
            // Home, draw each line clearing its tail, clear the rest: no flicker.
            let mut frame = String::from("\x1b[H");
            for line in page.lines() {
                frame.push_str(line);
                frame.push_str("\x1b[K\n");
            }
            frame.push_str("\x1b[J");
            out.write_all(frame.as_bytes()).map_err(TelemetryError::Output)?;
            out.flush().map_err(TelemetryError::Output)?;
        }
    }
    if options.json {
        match out.flush() {
            Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => return Err(TelemetryError::Output(e)),
            _ => {}
        }
    }
    Ok(WatchSummary {
        messages: state.messages,
        per_stream: state.streams.iter().map(|(k, v)| (k.clone(), v.messages)).collect(),
        undecodable: state.undecodable,
        elapsed: started.elapsed(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demo::demo_telemetry;
    use crate::rays::RayTable;

    fn sample(key: &str, seq: u64, t: &Telemetry) -> RawSample {
        let header = Header::new("demo", "s0", seq);
        let received_ns = header.timestamp_ns + 1_500_000;
        RawSample { key: key.into(), payload: envelope::encode(&header, t).unwrap(), received_ns }
    }

    #[test]
    fn state_tracks_streams_gaps_and_renders() {
        let rays = RayTable::builtin();
        let mut state = WatchState::default();
        for seq in [0, 1, 2, 5] {
            state.ingest(&sample("lpnav/demo/telemetry/a", seq, &demo_telemetry(0, seq, &rays)));
        }
        state.ingest(&sample("lpnav/demo/telemetry/b", 0, &demo_telemetry(1, 0, &rays)));
        state.ingest(&RawSample { key: "lpnav/x/telemetry/c".into(), payload: b"junk".to_vec(), received_ns: 0 });
        assert_eq!(state.messages, 5);
        assert_eq!(state.undecodable, 1);
        let a = &state.streams["lpnav/demo/telemetry/a"];
        assert_eq!(a.missing, 2);
        assert!((a.latency_ms - 1.5).abs() < 1e-6);
        let page = render(&state, "lpnav/*/telemetry/**", Duration::from_secs(1), a.last_header.timestamp_ns);
        assert!(page.contains("lpnav/demo/telemetry/a"), "{page}");
        assert!(page.contains("cmd goal dpsi"), "{page}");
        assert!(page.contains("front"), "{page}");
        assert!(page.chars().any(|c| "█▓▒░·".contains(c)), "ray picture has shades: {page}");
    }

    /// A sender's seq jumping to u64::MAX and on again used to overflow
    /// the missing count and panic `lpnav telemetry`.
    #[test]
    fn hostile_sequence_numbers_saturate_and_restarts_are_counted() {
        let rays = RayTable::builtin();
        let mut state = WatchState::default();
        for seq in [0, u64::MAX - 1, 4, u64::MAX, u64::MAX, 1] {
            state.ingest(&sample("lpnav/demo/telemetry/a", seq, &demo_telemetry(0, 0, &rays)));
        }
        let a = &state.streams["lpnav/demo/telemetry/a"];
        assert_eq!(a.messages, 6);
        assert_eq!(a.missing, u64::MAX);
        assert_eq!(a.restarts, 3, "back to 4, the repeated u64::MAX, back to 1");
    }

    #[test]
    fn json_line_carries_header_and_body() {
        let t = demo_telemetry(0, 3, &RayTable::builtin());
        let header = Header::new("demo", "s0", 3);
        let line = json_line("k", MessageKind::Telemetry, &header, Some(&t), None, header.timestamp_ns);
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        assert_eq!(v["header"]["seq"], 3);
        assert_eq!(v["kind"], "telemetry");
        assert_eq!(v["telemetry"]["step"], 3);
        assert_eq!(v["telemetry"]["rays"].as_array().map(|a| a.len()), Some(192));
    }

    #[test]
    fn small_kinds_carry_their_body_and_bulk_kinds_do_not() {
        use lpnav_proto::messages::NavGoal;
        let header = Header::new("demo", "op", 1);
        let goal = NavGoal { goal_body: [6.0, 0.5], speed: 0.8, stamp_ns: 5 };
        let bytes = envelope::encode(&header, &goal).unwrap();
        let v = small_body_json(MessageKind::NavGoal, &bytes).expect("a goal's body");
        assert_eq!(v["goal_body"][0], 6.0);
        assert_eq!(v["speed"].as_f64().map(|s| (s - 0.8).abs() < 1e-6), Some(true));
        assert!(small_body_json(MessageKind::Weights, &bytes).is_none(), "bulk kinds: header only");
        let line = json_line("lpnav/demo/goal", MessageKind::NavGoal, &header, None, Some(v), header.timestamp_ns);
        let parsed: serde_json::Value = serde_json::from_str(&line).unwrap();
        assert_eq!(parsed["message"]["goal_body"][1], 0.5);
        assert!(small_body_json(MessageKind::NavGoal, &bytes[..bytes.len() - 1]).is_none(), "a truncated body is skipped");
    }

    #[test]
    fn ray_picture_is_eight_rows_of_three_groups() {
        let mut rays = vec![1.0; 192];
        rays[0] = 0.05;
        let pic = ray_picture(&rays);
        assert_eq!(pic.len(), 9);
        assert!(pic[1].starts_with("|██"));
        assert_eq!(pic[1].chars().count(), 3 * 19);
    }
}
