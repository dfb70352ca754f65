//! Round trips for every message kind and one test per decode error class.
use lpnav_proto::envelope::{self, decode, decode_any, encode, peek, AnyMessage};
use lpnav_proto::keys::{self, Keys};
use lpnav_proto::messages::*;
use lpnav_proto::{DecodeError, F32Array, Header, KeyError, MessageKind, ValidationError, WireMessage, SCHEMA_VERSION};
use proptest::prelude::*;

fn arr(shape: &[u32], seed: f32) -> F32Array {
    let n: usize = shape.iter().map(|&d| d as usize).product();
    F32Array::new(shape.to_vec(), (0..n).map(|i| seed + i as f32 * 0.5).collect())
}

fn trajectory(t: u32, n: u32, o: u32, c: u32, a: u32, seed: f32) -> TrajectoryChunk {
    let mut dones = F32Array::zeros(&[t, n]);
    let mut timeouts = F32Array::zeros(&[t, n]);
    if t * n > 1 {
        dones.data[0] = 1.0;
        dones.data[1] = 1.0;
        timeouts.data[1] = 1.0;
    }
    let k = timeouts.data.iter().filter(|&&v| v != 0.0).count() as u32;
    TrajectoryChunk {
        actor_id: "actor-1".into(),
        policy_version: 42,
        learner_epoch: 9,
        num_envs: n,
        num_steps: t,
        critic_shared_prefix: 0,
        obs: arr(&[t, n, o], seed),
        critic_obs: arr(&[t, n, c], seed + 1.0),
        actions: arr(&[t, n, a], -seed),
        log_probs: arr(&[t, n], -1.0),
        action_mean: arr(&[t, n, a], 0.1),
        action_std: arr(&[a], 1.0),
        values: arr(&[t, n], 2.0),
        rewards: arr(&[t, n], 0.3),
        dones,
        timeouts,
        timeout_critic_obs: arr(&[k, c], 9.0),
        last_critic_obs: arr(&[n, c], 7.0),
    }
}

fn telemetry(seed: f32) -> Telemetry {
    Telemetry {
        time_s: seed as f64 * 0.02,
        step: 17,
        base_pos: [seed, 2.0, 0.78],
        base_quat: [1.0, 0.0, 0.0, 0.0],
        base_lin_vel: [1.0, 0.1, 0.0],
        base_ang_vel: [0.0, 0.0, 0.3],
        yaw: 0.25,
        cmd_goal: Command { dpsi: 0.5, speed: 1.0 },
        cmd_planner: Command { dpsi: 0.7, speed: 1.0 },
        cmd_filtered: Command { dpsi: 0.6, speed: 0.8 },
        filter: FilterState { braking: true, yaw_damped: false, speed_cap: 0.8, front_clearance: 1.2 },
        rays: (0..192).map(|i| (i % 7) as f32 / 7.0).collect(),
        goal_body: [3.0, -1.0],
        goal_world: [5.0, 1.0],
        contact_brush: false,
        hard_collision: false,
        foot_contacts: [true, false],
        backbone_version: 3,
        planner_version: 2,
        loop_compute_us: 850.0,
        loop_period_us: 20010.0,
        mode: "walk".into(),
    }
}

fn header() -> Header {
    Header::new("run-a", "actor-1", 5)
}

fn roundtrip<M: lpnav_proto::WireMessage + PartialEq + std::fmt::Debug + Clone>(m: &M) {
    let h = header();
    let bytes = encode(&h, m).expect("encode");
    let back = decode::<M>(&bytes).expect("decode");
    assert_eq!(&back.message, m);
    assert_eq!(back.header, h);
    let (kind, h2, _) = peek(&bytes).unwrap();
    assert_eq!(kind, M::KIND);
    assert_eq!(h2, h);
    decode_any(&bytes).expect("decode_any");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn trajectory_roundtrips(t in 1u32..6, n in 1u32..5, o in 1u32..9, c in 1u32..9, a in 1u32..4, seed in -100f32..100.0) {
        roundtrip(&trajectory(t, n, o, c, a, seed));
    }

    /// A chunk that sends the critic's shared prefix once gives back the
    /// same whole critic rows as one that sends everything.
    #[test]
    fn shared_critic_prefix_rebuilds_whole_rows(t in 1u32..5, n in 1u32..4, o in 1u32..7, extra in 0u32..5, p in 0u32..7, seed in -10f32..10.0) {
        let p = p.min(o);
        let c = o + extra;
        let mut full = trajectory(t, n, o, c, 2, seed);
        let rows = (t * n) as usize;
        let (ou, cu, pu) = (o as usize, c as usize, p as usize);
        for r in 0..rows {
            for j in 0..pu {
                full.critic_obs.data[r * cu + j] = full.obs.data[r * ou + j];
            }
        }
        let mut shared = full.clone();
        shared.critic_shared_prefix = p;
        shared.critic_obs = F32Array::new(
            vec![t, n, c - p],
            (0..rows).flat_map(|r| full.critic_obs.data[r * cu + pu..(r + 1) * cu].to_vec()).collect(),
        );
        roundtrip(&shared);
        prop_assert_eq!(shared.dims(), full.dims());
        prop_assert_eq!(&shared.critic_rows()[..], &full.critic_obs.data[..]);
    }

    #[test]
    fn demo_roundtrips(t in 1u32..6, n in 1u32..5, d in 1u32..12, l in 1u32..3, seed in -10f32..10.0) {
        roundtrip(&DemoChunk {
            actor_id: "a".into(), backbone_version: 1, planner_version: 0, num_envs: n, num_steps: t,
            obs: arr(&[t, n, d], seed), labels: arr(&[t, n, l], seed), masks: arr(&[t, n], 1.0),
            episode_starts: F32Array::zeros(&[t, n]), student_drove: F32Array::zeros(&[t, n]),
        });
    }

    #[test]
    fn weights_roundtrip(sizes in proptest::collection::vec(1u32..50, 1..5), version in any::<u64>(), seed in -5f32..5.0) {
        let tensors = sizes.iter().enumerate().map(|(i, &s)| NamedTensor { name: format!("layer{i}.weight"), value: arr(&[s, 2], seed) }).collect();
        roundtrip(&WeightsUpdate::new("backbone", version, "obs-v1", tensors));
    }

    #[test]
    fn stats_roundtrip(lens in proptest::collection::vec(1u32..1000, 0..8), steps in any::<u64>()) {
        roundtrip(&EpisodeStats {
            actor_id: "a".into(), policy_version: 3, env_steps: steps,
            episodes: lens.iter().map(|&l| EpisodeSummary { length_steps: l, total_reward: l as f32 * 0.1, end: EpisodeEnd::TimeOut, family: lpnav_proto::layout::LayoutFamily::Flat,
                reward_terms: vec![("track_goal_velocity".into(), 1.5)], tracking_score: 0.25 }).collect(),
            curriculum: vec![("v_max".into(), 1.5)],
        });
    }

    #[test]
    fn telemetry_roundtrips(seed in -50f32..50.0) {
        roundtrip(&telemetry(seed));
    }

    #[test]
    fn hello_and_goal_roundtrip(pid in any::<u32>(), x in -10f32..10.0, y in -10f32..10.0, v in 0f32..3.0) {
        roundtrip(&ActorHello { actor_id: "a".into(), host: "h".into(), pid, num_envs: 8, obs_layout: "x".into(), config_toml: "a = 1".into() });
        roundtrip(&NavGoal { goal_body: [x, y], speed: v, stamp_ns: 9 });
    }

    #[test]
    fn curriculum_roundtrips(level in 0u32..8, v in 0.1f32..5.0, n in any::<u64>(), score in 0f32..1.0) {
        roundtrip(&CurriculumUpdate { learner_epoch: 3, learner_version: n / 2, level, v_max_mps: v, episodes_at_level: n, score_average: score });
    }

    /// Arbitrary bytes never panic the decoder.
    #[test]
    fn garbage_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let _ = decode_any(&bytes);
        let mut framed = b"LPNV".to_vec();
        framed.extend_from_slice(&SCHEMA_VERSION.to_le_bytes());
        framed.extend_from_slice(&bytes);
        let _ = decode_any(&framed);
    }
}

fn goal_bytes() -> Vec<u8> {
    encode(&header(), &NavGoal { goal_body: [1.0, 2.0], speed: 1.0, stamp_ns: 1 }).unwrap()
}

#[test]
fn truncated_message() {
    let b = goal_bytes();
    for cut in [0, 3, 6, 10, b.len() - 1] {
        let err = decode::<NavGoal>(&b[..cut]).unwrap_err();
        assert!(matches!(err, DecodeError::Truncated { .. }), "cut {cut}: {err}");
        assert!(err.to_string().contains("truncated"));
    }
}

#[test]
fn oversized_message() {
    let big = vec![0u8; lpnav_proto::MAX_MESSAGE_BYTES + 1];
    let err = decode_any(&big).unwrap_err();
    assert!(matches!(err, DecodeError::Oversized { .. }), "{err}");
}

#[test]
fn wrong_magic() {
    let mut b = goal_bytes();
    b[0] = b'X';
    let err = decode::<NavGoal>(&b).unwrap_err();
    assert!(matches!(err, DecodeError::BadMagic { .. }));
    assert!(err.to_string().contains("not an lpnav message"));
}

#[test]
fn wrong_version() {
    let mut b = goal_bytes();
    b[4..6].copy_from_slice(&(SCHEMA_VERSION + 1).to_le_bytes());
    let err = decode::<NavGoal>(&b).unwrap_err();
    match &err {
        DecodeError::VersionMismatch { peer, ours } => assert_eq!((*peer, *ours), (SCHEMA_VERSION + 1, SCHEMA_VERSION)),
        other => panic!("{other}"),
    }
    assert!(err.to_string().contains("schema version"));
}

#[test]
fn unknown_kind() {
    let mut b = goal_bytes();
    b[6] = 200;
    assert!(matches!(decode_any(&b).unwrap_err(), DecodeError::UnknownKind(200)));
}

#[test]
fn wrong_kind() {
    let err = decode::<Telemetry>(&goal_bytes()).unwrap_err();
    assert!(matches!(err, DecodeError::WrongKind { expected: MessageKind::Telemetry, found: MessageKind::NavGoal }), "{err}");
}

#[test]
fn malformed_body() {
    // A Telemetry prefix on a NavGoal body: the body does not parse.
    let mut b = goal_bytes();
    b[6] = MessageKind::Telemetry as u8;
    let err = decode_any(&b).unwrap_err();
    assert!(matches!(err, DecodeError::Malformed { .. } | DecodeError::Truncated { .. }), "{err}");
}

#[test]
fn trailing_bytes() {
    let mut b = goal_bytes();
    b.extend_from_slice(&[1, 2, 3]);
    let err = decode::<NavGoal>(&b).unwrap_err();
    assert!(matches!(err, DecodeError::TrailingBytes { extra: 3, .. }), "{err}");
}

#[test]
fn nan_in_a_batch_is_refused_on_both_sides() {
    let mut t = trajectory(2, 2, 3, 4, 2, 0.0);
    t.rewards.data[3] = f32::NAN;
    let err = encode(&header(), &t).unwrap_err().to_string();
    assert!(err.contains("rewards") && err.contains("index 3"), "{err}");
    // A peer that skipped validation: the decoder still catches it.
    let good = encode(&header(), &trajectory(2, 2, 3, 4, 2, 0.0)).unwrap();
    let needle: Vec<u8> = 0.3f32.to_le_bytes().to_vec();
    let mut bad = good.clone();
    let pos = bad.windows(4).rposition(|w| w == needle.as_slice()).unwrap();
    bad[pos..pos + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    match decode::<TrajectoryChunk>(&bad).unwrap_err() {
        DecodeError::Invalid { source: ValidationError::NonFinite { .. }, .. } => {}
        other => panic!("{other}"),
    }
}

#[test]
fn shape_mismatch_is_named() {
    let mut t = trajectory(2, 2, 3, 4, 2, 0.0);
    t.obs.data.pop();
    let err = encode(&header(), &t).unwrap_err().to_string();
    assert!(err.contains("`obs`"), "{err}");
}

#[test]
fn weights_checksum_is_checked() {
    let w = WeightsUpdate::new("backbone", 1, "x", vec![NamedTensor { name: "w".into(), value: arr(&[4], 1.0) }]);
    let mut bytes = encode(&header(), &w).unwrap();
    let needle = 2.5f32.to_le_bytes();
    let pos = bytes.windows(4).position(|x| x == needle).unwrap();
    bytes[pos..pos + 4].copy_from_slice(&3.5f32.to_le_bytes());
    match decode::<WeightsUpdate>(&bytes).unwrap_err() {
        DecodeError::Invalid { source: ValidationError::Checksum { .. }, .. } => {}
        other => panic!("{other}"),
    }
}

#[test]
fn a_shared_critic_prefix_wider_than_the_observation_is_refused() {
    let mut chunk = trajectory(2, 2, 3, 5, 1, 0.5);
    chunk.critic_shared_prefix = 4;
    let err = encode(&header(), &chunk).unwrap_err().to_string();
    assert!(err.contains("critic_shared_prefix"), "{err}");
}

#[test]
fn telemetry_needs_192_rays() {
    let mut t = telemetry(0.0);
    t.rays.truncate(64);
    assert!(encode(&header(), &t).unwrap_err().to_string().contains("rays"));
}

#[test]
fn keys_are_built_in_one_place() {
    let k = Keys::new("run-7").unwrap();
    assert_eq!(k.traj("actor-0"), "lpnav/run-7/traj/actor-0");
    assert_eq!(k.traj_all(), "lpnav/run-7/traj/*");
    assert_eq!(k.weights("backbone"), "lpnav/run-7/weights/backbone");
    assert_eq!(k.curriculum("backbone"), "lpnav/run-7/curriculum/backbone");
    assert_eq!(k.telemetry("actor-0.env3"), "lpnav/run-7/telemetry/actor-0.env3");
    assert_eq!(k.telemetry_all(), "lpnav/run-7/telemetry/**");
    assert_eq!(k.alive(keys::AliveRole::PpoActor, "a", "z1"), "lpnav/run-7/alive/ppo-actor/a/z1");
    assert_eq!(k.alive(keys::AliveRole::DemoCollector, "c", "z2"), "lpnav/run-7/alive/demo-collector/c/z2");
    assert_eq!(k.alive_all(keys::AliveRole::PpoActor), "lpnav/run-7/alive/ppo-actor/*/*");
    let holder = keys::AliveHolder::from_key("lpnav/run-7/alive/ppo-actor/a/z1").expect("a token key");
    assert_eq!((holder.id.as_str(), holder.session.as_str()), ("a", "z1"));
    assert_eq!(keys::AliveHolder::from_key("lpnav/run-7/traj/actor-0"), None, "not a token");
    assert_eq!(keys::telemetry_everywhere(), "lpnav/*/telemetry/**");
    assert_eq!(keys::leaf("lpnav/run-7/traj/actor-0"), "actor-0");
    assert!(matches!(Keys::new(""), Err(KeyError::Empty { .. })));
    assert!(matches!(Keys::new("a/b"), Err(KeyError::BadChar { ch: '/', .. })));
    assert!(matches!(keys::segment("actor", "x*"), Err(KeyError::BadChar { ch: '*', .. })));
}

#[test]
fn any_message_dispatches_by_kind() {
    let b = encode(&header(), &telemetry(1.0)).unwrap();
    match decode_any(&b).unwrap().message {
        AnyMessage::Telemetry(t) => assert_eq!(t.step, 17),
        other => panic!("{other:?}"),
    }
    assert_eq!(MessageKind::from_tag(MessageKind::Weights as u8), Some(MessageKind::Weights));
    assert_eq!(envelope::MessageKind::ALL.len(), 8);
    // Every tag maps back to its kind, and names are unique (MCAP channels).
    for kind in envelope::MessageKind::ALL {
        assert_eq!(MessageKind::from_tag(kind as u8), Some(kind));
    }
    let names: std::collections::BTreeSet<_> = envelope::MessageKind::ALL.iter().map(|k| k.name()).collect();
    assert_eq!(names.len(), 8);
    let c = CurriculumUpdate { learner_epoch: 3, learner_version: 4, level: 2, v_max_mps: 3.0, episodes_at_level: 10, score_average: 0.4 };
    match decode_any(&encode(&header(), &c).unwrap()).unwrap().message {
        AnyMessage::Curriculum(back) => assert_eq!(back, c),
        other => panic!("{other:?}"),
    }
}

/// Found by `cargo fuzz run envelope`: an EpisodeStats whose reward term was
/// NaN decoded, and NaN != NaN broke the re-encode round trip.
#[test]
fn fuzz_regression_nan_in_episode_stats() {
    let body = [4u8, 8, 0, 3, 0, 0, 0, 0, 251, 44, 251, 2, 0, 0, 63, 0, 0, 2, 0, 248, 255, 219, 255, 0, 0, 29, 29, 0];
    let mut bytes = b"LPNV".to_vec();
    bytes.extend_from_slice(&SCHEMA_VERSION.to_le_bytes());
    bytes.extend_from_slice(&body);
    if let Ok(env) = decode_any(&bytes) {
        // Whatever decodes must compare equal to itself (no NaN slipped through).
        assert_eq!(env.message, env.message.clone());
    }
    let mut stats = EpisodeStats { actor_id: "a".into(), policy_version: 0, env_steps: 0, episodes: vec![], curriculum: vec![("v".into(), f32::NAN)] };
    assert!(encode(&header(), &stats).unwrap_err().to_string().contains("curriculum"));
    stats.curriculum.clear();
    stats.episodes.push(EpisodeSummary { length_steps: 1, total_reward: 0.0, end: EpisodeEnd::Fall, reward_terms: vec![("x".into(), f32::INFINITY)], tracking_score: 0.5, family: lpnav_proto::layout::LayoutFamily::Flat });
    assert!(encode(&header(), &stats).unwrap_err().to_string().contains("reward_terms"));
    stats.episodes[0].reward_terms.clear();
    stats.episodes[0].tracking_score = f32::NAN;
    assert!(encode(&header(), &stats).unwrap_err().to_string().contains("tracking_score"));
    let mut c = CurriculumUpdate { learner_epoch: 3, learner_version: 1, level: 0, v_max_mps: 1.0, episodes_at_level: 3, score_average: f32::INFINITY };
    assert!(encode(&header(), &c).unwrap_err().to_string().contains("score_average"));
    c.score_average = 0.5;
    c.v_max_mps = 0.0;
    assert!(encode(&header(), &c).unwrap_err().to_string().contains("v_max_mps"));
    let mut t = telemetry(0.0);
    t.base_pos[1] = f32::NAN;
    assert!(encode(&header(), &t).unwrap_err().to_string().contains("base_pos"));
}

/// Found by `cargo fuzz run envelope`: a shape whose product overflows usize.
#[test]
fn fuzz_regression_shape_product_overflow() {
    let a = F32Array::new(vec![u32::MAX, u32::MAX, u32::MAX], vec![]);
    assert_eq!(a.numel(), usize::MAX);
    assert!(matches!(a.check("obs"), Err(ValidationError::ShapeMismatch { field: "obs", .. })));
}

/// A crafted chunk whose sent critic width plus the shared prefix wraps a
/// u32: `validate` used to subtract the prefix from the wrapped width and
/// panic (overflow checks are on in the dev profile the README's commands
/// run). Now each shape is checked against its data first.
#[test]
fn a_critic_width_that_wraps_is_an_error_not_a_panic() {
    let mut chunk = trajectory(1, 1, 5, 5, 1, 0.5);
    chunk.critic_shared_prefix = 5;
    // No data for a width of u32::MAX - 2: the shape check names it.
    chunk.critic_obs = F32Array::new(vec![1, 1, u32::MAX - 2], vec![]);
    let err = chunk.validate().unwrap_err();
    assert!(matches!(err, ValidationError::ShapeMismatch { field: "critic_obs", .. }), "{err}");
    // Zero steps: every array is empty and matches its shape, so only the
    // width sum itself can overflow.
    let mut empty = trajectory(0, 1, 5, 5, 1, 0.5);
    empty.critic_shared_prefix = 5;
    empty.critic_obs = F32Array::new(vec![0, 1, u32::MAX], vec![]);
    let err = empty.validate().unwrap_err().to_string();
    assert!(err.contains("critic_obs") && err.contains("overflow"), "{err}");
    // Whole rows of an unvalidated chunk never read out of bounds.
    assert!(empty.critic_rows().is_empty());
}

/// The learner epoch travels on chunks, weights and curriculum updates and
/// ranks latest-value replies as (epoch, version).
#[test]
fn learner_epochs_travel_and_rank_replies() {
    let w = WeightsUpdate::new("backbone", 3, "layout", vec![]).with_epoch(77);
    let back = decode::<WeightsUpdate>(&encode(&header(), &w).unwrap()).unwrap().message;
    assert_eq!((back.learner_epoch, back.freshness()), (77, Some((77, 3))));
    let chunk = trajectory(2, 2, 3, 5, 1, 0.5);
    assert_eq!(decode::<TrajectoryChunk>(&encode(&header(), &chunk).unwrap()).unwrap().message.learner_epoch, 9);
    let newer_learner = WeightsUpdate::new("backbone", 1, "layout", vec![]).with_epoch(78);
    assert!(newer_learner.freshness() > w.freshness(), "a later epoch outranks any version of an earlier one");
    assert_eq!(NavGoal { goal_body: [0.0; 2], speed: 0.0, stamp_ns: 0 }.freshness(), None);
}

/// Weights carry which chunk of each actor the learner took; a sender
/// cannot make followers decode an unbounded receipt list.
#[test]
fn chunk_receipts_travel_on_weights_and_are_bounded() {
    let receipts = vec![ChunkReceipt { actor_id: "a0".into(), seq: 41 }, ChunkReceipt { actor_id: "a1".into(), seq: 7 }];
    let w = WeightsUpdate::new("backbone", 3, "layout", vec![]).with_chunks_taken(receipts);
    let back = decode::<WeightsUpdate>(&encode(&header(), &w).unwrap()).unwrap().message;
    assert_eq!((back.chunk_taken("a0"), back.chunk_taken("a1"), back.chunk_taken("a2")), (Some(41), Some(7), None));
    let flood = (0..=MAX_CHUNK_RECEIPTS as u64).map(|i| ChunkReceipt { actor_id: format!("a{i}"), seq: i }).collect();
    let err = encode(&header(), &WeightsUpdate::new("backbone", 3, "layout", vec![]).with_chunks_taken(flood)).unwrap_err();
    assert!(err.to_string().contains("chunks_taken"), "{err}");
}

/// Found by `cargo fuzz run chunk_shapes`: whole critic rows of an
/// unvalidated chunk reserved memory for the width its shape claimed.
#[test]
fn fuzz_regression_critic_rows_sized_by_the_data_present() {
    let mut chunk = trajectory(1, 2, 3, 3, 1, 0.5);
    chunk.critic_shared_prefix = 2;
    chunk.critic_obs = F32Array::new(vec![1, 2, u32::MAX], vec![0.0; 6]);
    assert!(chunk.validate().is_err());
    // Two rows of obs, but the claimed tail width fits none of the 6 values.
    assert_eq!(chunk.critic_rows().len(), 0);
}

#[test]
fn encode_any_is_the_inverse_of_decode_any() {
    let goal = NavGoal { goal_body: [1.5, -2.0], speed: 0.7, stamp_ns: 42 };
    let bytes = encode(&header(), &goal).unwrap();
    let any = decode_any(&bytes).unwrap();
    assert_eq!(envelope::encode_any(&any.header, &any.message).unwrap(), bytes);
    // An invalid message is refused by name, as `encode` refuses it.
    let bad = AnyMessage::NavGoal(NavGoal { speed: f32::NAN, ..goal });
    assert!(envelope::encode_any(&header(), &bad).is_err());
}
