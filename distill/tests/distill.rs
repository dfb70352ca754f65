//! The distiller against real libtorch and, for the process, real Zenoh
//! sessions on 127.0.0.1 (each test builds its own topology on an
//! OS-chosen port).
use lpnav_bus::{free_loopback_endpoint, Bus, BusConfig};
use lpnav_distill::distiller::rollout;
use lpnav_distill::process::DistillRunDir;
use lpnav_distill::replay::{synthetic_chunk, SequenceReplay};
use lpnav_distill::{
    run_distiller, ChunkError, DistillConfig, DistillError, Distiller, DistillerProcessConfig, WindowBatch,
};
use lpnav_model::{NamedState, PlannerConfig, PlannerGru, PlannerVariant};
use lpnav_proto::messages::{DemoChunk, WeightsUpdate};
use lpnav_proto::F32Array;
use rand::SeedableRng;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tch::{Device, Kind, Tensor};

const DR: PlannerVariant = PlannerVariant::DeadReckoning;
const ODOM: PlannerVariant = PlannerVariant::Odometry;

fn obs_dim(variant: PlannerVariant) -> usize {
    PlannerConfig::new(variant).obs_dim()
}

/// Small batches so the whole file stays fast on 2 cores.
fn small_cfg() -> DistillConfig {
    DistillConfig {
        windows_per_batch: 8,
        burn_in: 4,
        window: 8,
        learning_rate: 3e-3,
        min_replay_steps: 64,
        replay_capacity: 20_000,
        ..DistillConfig::default()
    }
}

/// A chunk whose o_lp encodes where each step came from: column 0 = the
/// sender code, column 1 = the env, column 2 = the env's step counter
/// (`first_step + t`); episodes start every `episode` steps.
fn counter_chunk(variant: PlannerVariant, sender: f32, envs: usize, steps: usize, first_step: usize, episode: usize) -> DemoChunk {
    let d = obs_dim(variant);
    let l = lpnav_distill::replay::label_dim(variant);
    let (mut obs, mut labels, mut starts) = (vec![0f32; steps * envs * d], vec![0f32; steps * envs * l], vec![0f32; steps * envs]);
    for t in 0..steps {
        for e in 0..envs {
            let row = t * envs + e;
            obs[row * d] = sender;
            obs[row * d + 1] = e as f32;
            obs[row * d + 2] = (first_step + t) as f32;
            labels[row * l] = 0.01 * (first_step + t) as f32;
            starts[row] = if (first_step + t) % episode == 0 { 1.0 } else { 0.0 };
        }
    }
    let (t, n) = (steps as u32, envs as u32);
    DemoChunk {
        actor_id: "counter".into(),
        backbone_version: 0,
        planner_version: 0,
        num_envs: n,
        num_steps: t,
        obs: F32Array::new(vec![t, n, d as u32], obs),
        labels: F32Array::new(vec![t, n, l as u32], labels),
        masks: F32Array::new(vec![t, n], vec![1.0; steps * envs]),
        episode_starts: F32Array::new(vec![t, n], starts),
        student_drove: F32Array::new(vec![t, n], vec![0.0; steps * envs]),
    }
}

fn state_of(planner: &PlannerGru) -> lpnav_model::StateDict {
    planner.state_dict().expect("state dict")
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f64 {
    (a - b).abs().max().double_value(&[])
}

// ---------------------------------------------------------------------------
// Replay
// ---------------------------------------------------------------------------

#[test]
fn replay_continues_streams_across_chunks_and_separates_senders() {
    let d = obs_dim(DR);
    let mut replay = SequenceReplay::new(DR, d, 100_000);
    replay.push("actor-a", &counter_chunk(DR, 1.0, 3, 10, 0, 1000)).unwrap();
    replay.push("actor-b", &counter_chunk(DR, 2.0, 3, 7, 0, 1000)).unwrap();
    replay.push("actor-a", &counter_chunk(DR, 1.0, 3, 10, 10, 1000)).unwrap();
    assert_eq!(replay.len(), 27 * 3);
    assert_eq!(replay.num_streams(), 6, "one stream per (sender, env)");

    // Env 1 of actor-a: steps 0..20 in order, across the chunk boundary, and
    // nothing of actor-b in it.
    let a1 = replay.open_stream("actor-a", 1).unwrap();
    assert_eq!(a1.len(), 20);
    for (i, row) in a1.obs.chunks_exact(d).enumerate() {
        assert_eq!((row[0], row[1], row[2]), (1.0, 1.0, i as f32), "actor-a env 1, position {i}");
    }
    let b1 = replay.open_stream("actor-b", 1).unwrap();
    assert_eq!(b1.len(), 7);
    assert!(b1.obs.chunks_exact(d).all(|row| row[0] == 2.0 && row[1] == 1.0));

    // After a break the sender's next chunk starts new streams.
    replay.break_streams("actor-a");
    replay.push("actor-a", &counter_chunk(DR, 1.0, 3, 5, 100, 1000)).unwrap();
    assert_eq!(replay.num_streams(), 9);
    assert_eq!(replay.open_stream("actor-a", 1).unwrap().obs[2], 100.0);
    // A new env count is another set of envs: new streams too.
    replay.push("actor-b", &counter_chunk(DR, 2.0, 2, 4, 0, 1000)).unwrap();
    assert_eq!(replay.num_streams(), 11);
    assert_eq!(replay.open_stream("actor-b", 0).unwrap().len(), 4);
}

#[test]
fn sampled_windows_are_consecutive_steps_of_one_stream() {
    let d = obs_dim(ODOM);
    let mut replay = SequenceReplay::new(ODOM, d, 100_000);
    for c in 0..3 {
        replay.push("a", &counter_chunk(ODOM, 1.0, 2, 16, 16 * c, 20)).unwrap();
        replay.push("b", &counter_chunk(ODOM, 2.0, 3, 16, 16 * c, 20)).unwrap();
    }
    let (burn_in, window, windows) = (4usize, 8usize, 64usize);
    let t = burn_in + window;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut crossed_chunk = 0;
    for _ in 0..20 {
        let b = replay.sample(windows, burn_in, window, &mut rng);
        for w in 0..windows {
            let cell = |k: usize| k * windows + w;
            let real: Vec<usize> = (0..t).filter(|&k| b.obs[cell(k) * d] != 0.0).collect();
            assert!(!real.is_empty(), "every window holds at least one real step");
            // Real steps are one contiguous run...
            assert_eq!(real.last().unwrap() - real[0] + 1, real.len());
            let first = &b.obs[cell(real[0]) * d..cell(real[0]) * d + 3];
            for (i, &k) in real.iter().enumerate() {
                let row = &b.obs[cell(k) * d..cell(k) * d + 3];
                // ...of one (sender, env), with consecutive step counters.
                assert_eq!((row[0], row[1]), (first[0], first[1]));
                assert_eq!(row[2], first[2] + i as f32);
                // Loss only after burn-in; the first real step starts from zero state.
                assert_eq!(b.loss_mask[cell(k)], if k >= burn_in { 1.0 } else { 0.0 });
                let expected_start = if i == 0 || row[2] as usize % 20 == 0 { 1.0 } else { 0.0 };
                assert_eq!(b.episode_starts[cell(k)], expected_start, "window {w} step {k}");
            }
            if real.iter().any(|&k| b.obs[cell(k) * d + 2] == 15.0) && real.iter().any(|&k| b.obs[cell(k) * d + 2] == 16.0) {
                crossed_chunk += 1;
            }
            // Padding: no loss; leading padding resets the state.
            for k in (0..t).filter(|k| !real.contains(k)) {
                assert_eq!(b.loss_mask[cell(k)], 0.0);
                assert_eq!(b.episode_starts[cell(k)], if k < real[0] { 1.0 } else { 0.0 });
            }
        }
    }
    assert!(crossed_chunk > 0, "windows span chunk boundaries");
}

#[test]
fn every_stored_step_gets_loss_equally_often_and_capacity_drops_oldest() {
    let d = obs_dim(ODOM);
    let mut replay = SequenceReplay::new(ODOM, d, 40);
    replay.push("a", &counter_chunk(ODOM, 1.0, 1, 30, 0, 1000)).unwrap();
    replay.push("a", &counter_chunk(ODOM, 1.0, 1, 20, 30, 1000)).unwrap();
    // 50 steps into 40: the 10 oldest went.
    assert_eq!(replay.len(), 40);
    assert_eq!(replay.stats().steps_dropped, 10);
    let stream = replay.open_stream("a", 0).unwrap();
    assert_eq!(stream.obs[2], 10.0, "the oldest steps are dropped first");
    assert_eq!(stream.obs[39 * d + 2], 49.0);

    let (burn_in, window, windows) = (3usize, 5usize, 256usize);
    let mut coverage = [0u32; 50];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    for _ in 0..100 {
        let b = replay.sample(windows, burn_in, window, &mut rng);
        for cell in 0..b.loss_mask.len() {
            if b.loss_mask[cell] > 0.5 {
                coverage[b.obs[cell * d + 2] as usize] += 1;
            }
        }
    }
    let stored = &coverage[10..];
    let mean = stored.iter().sum::<u32>() as f64 / stored.len() as f64;
    for (i, &c) in stored.iter().enumerate() {
        assert!((c as f64 - mean).abs() < 0.2 * mean, "step {} trained {c} times, mean {mean}", i + 10);
    }
    assert!(coverage[..10].iter().all(|&c| c == 0), "dropped steps are never sampled");
}

// ---------------------------------------------------------------------------
// Chunk validation
// ---------------------------------------------------------------------------

#[test]
fn label_width_and_variant_mismatches_are_rejected_and_named() {
    let mut dr = Distiller::new(DR, &small_cfg()).unwrap();
    let mut odom = Distiller::new(ODOM, &small_cfg()).unwrap();
    // DR observations, but only dpsi* labels (a teacher without velocity_label).
    let mut no_vx = synthetic_chunk(ODOM, obs_dim(DR), 8, 2, 0);
    no_vx.obs = synthetic_chunk(DR, obs_dim(DR), 8, 2, 0).obs;
    let err = dr.add_demo("actor-7", &no_vx).unwrap_err();
    let text = err.to_string();
    assert!(matches!(&err, DistillError::Chunk { source: ChunkError::LabelWidth { expected: 2, found: 1, .. }, .. }), "{err}");
    assert!(text.contains("label width") && text.contains("actor-7") && text.contains("v_x"), "{text}");

    // A whole odometry chunk into the DR distiller, and the other way round.
    let err = dr.add_demo("actor-7", &synthetic_chunk(ODOM, obs_dim(ODOM), 8, 2, 0)).unwrap_err();
    assert!(err.to_string().contains("mismatched variant") && err.to_string().contains("odometry"), "{err}");
    let err = odom.add_demo("actor-8", &synthetic_chunk(DR, obs_dim(DR), 8, 2, 0)).unwrap_err();
    assert!(matches!(&err, DistillError::Chunk { source: ChunkError::VariantMismatch { .. }, .. }), "{err}");
    assert!(err.to_string().contains("dead-reckoning"), "{err}");

    // Wrong o_lp width alone, and a shape that does not match num_steps.
    let mut narrow = synthetic_chunk(DR, obs_dim(DR) - 10, 8, 2, 0);
    narrow.labels = synthetic_chunk(DR, obs_dim(DR), 8, 2, 0).labels;
    let err = dr.add_demo("a", &narrow).unwrap_err();
    assert!(err.to_string().contains("observation width 192"), "{err}");
    let mut short = synthetic_chunk(DR, obs_dim(DR), 8, 2, 0);
    short.num_steps = 9;
    assert!(dr.add_demo("a", &short).unwrap_err().to_string().contains("`obs` has shape"));

    assert_eq!(dr.replay().len(), 0, "nothing of a refused chunk is stored");
    assert_eq!(dr.replay().stats().chunks_rejected, 4);
    assert_eq!(dr.replay().stats().rejections.get("label_width"), Some(&1));
    assert_eq!(dr.replay().stats().rejections.get("variant_mismatch"), Some(&1));
    assert_eq!(dr.planner().normalizer().count(), 0.0, "refused chunks never reach the normaliser");
}

#[test]
fn nan_chunk_is_rejected_without_poisoning_the_replay() {
    let mut distiller = Distiller::new(DR, &small_cfg()).unwrap();
    let d = obs_dim(DR);
    distiller.add_demo("a", &synthetic_chunk(DR, d, 16, 2, 0)).unwrap();
    let (len, count) = (distiller.replay().len(), distiller.planner().normalizer().count());
    let mut bad = synthetic_chunk(DR, d, 16, 2, 1);
    bad.obs.data[(3 * 2 + 1) * d + 5] = f32::NAN; // step 3, env 1
    let err = distiller.add_demo("a", &bad).unwrap_err();
    assert!(
        matches!(&err, DistillError::Chunk { source: ChunkError::NonFinite { field: "obs", step: 3, env: 1, .. }, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("non-finite"), "{err}");
    let mut bad_label = synthetic_chunk(DR, d, 16, 2, 1);
    bad_label.labels.data[7] = f32::INFINITY;
    assert!(matches!(distiller.add_demo("a", &bad_label), Err(DistillError::Chunk { source: ChunkError::NonFinite { field: "labels", .. }, .. })));
    let mut bad_mask = synthetic_chunk(DR, d, 16, 2, 1);
    bad_mask.masks.data[0] = 0.5;
    assert!(distiller.add_demo("a", &bad_mask).unwrap_err().to_string().contains("must be 0 or 1"));

    assert_eq!(distiller.replay().len(), len);
    assert_eq!(distiller.planner().normalizer().count(), count);
    assert!(distiller.planner().normalizer().mean().iter().all(|m| m.is_finite()));
    distiller.add_demo("a", &synthetic_chunk(DR, d, 16, 2, 2)).unwrap();
    let stats = distiller.train_step().unwrap();
    assert!(stats.loss.is_finite() && stats.grad_norm.is_finite());
}

#[test]
fn normaliser_sees_only_labelled_steps() {
    let mut distiller = Distiller::new(ODOM, &small_cfg()).unwrap();
    let d = obs_dim(ODOM);
    let mut chunk = synthetic_chunk(ODOM, d, 10, 3, 0);
    for row in 0..30 {
        if row % 3 == 2 {
            chunk.masks.data[row] = 0.0;
            chunk.obs.data[row * d..(row + 1) * d].iter_mut().for_each(|x| *x = 1000.0);
        }
    }
    distiller.add_demo("a", &chunk).unwrap();
    let norm = distiller.planner().normalizer();
    assert_eq!(norm.count(), 20.0);
    // The plain part [eta, nu, xi] of the labelled rows, as the planner normalises it.
    assert!(norm.mean().iter().all(|m| m.abs() < 10.0), "padding leaked into the statistics: {:?}", norm.mean());
}

// ---------------------------------------------------------------------------
// Recurrence, NaN batches, learning
// ---------------------------------------------------------------------------

#[test]
fn gru_state_resets_at_episode_starts_within_a_window() {
    let distiller = Distiller::new(DR, &small_cfg()).unwrap();
    let d = obs_dim(DR) as i64;
    let (t, b, burn_in) = (14i64, 2i64, 4usize);
    tch::manual_seed(5);
    let obs = Tensor::rand([t, b, d], (Kind::Float, Device::Cpu));
    // Env 0 starts an episode inside the loss window (t = 9), env 1 inside the burn-in (t = 2).
    let mut starts = vec![0f32; (t * b) as usize];
    starts[0] = 1.0;
    starts[1] = 1.0;
    starts[(9 * b) as usize] = 1.0;
    starts[(2 * b + 1) as usize] = 1.0;
    let starts = Tensor::from_slice(&starts).reshape([t, b]);
    let labels = Tensor::zeros([t, b, 2], (Kind::Float, Device::Cpu));
    let mask = Tensor::ones([t, b], (Kind::Float, Device::Cpu));
    let batch = WindowBatch::from_tensors(obs.shallow_clone(), labels, mask, starts.shallow_clone(), burn_in);
    let (dpsi, vx) = tch::no_grad(|| distiller.forward_window(&batch)).unwrap();
    let vx = vx.expect("DR predicts v_x");

    for (env, start) in [(0i64, 9i64), (1, 2)] {
        let tail = obs.narrow(0, start, t - start).narrow(1, env, 1);
        let fresh_starts = Tensor::zeros([t - start, 1], (Kind::Float, Device::Cpu));
        let (fresh_dpsi, fresh_vx) = rollout(distiller.planner(), &tail, &fresh_starts);
        let got = dpsi.narrow(0, start, t - start).narrow(1, env, 1);
        assert!(max_abs_diff(&got, &fresh_dpsi) < 1e-6, "env {env}: output after the start differs from a fresh run");
        let got_vx = vx.narrow(0, start, t - start).narrow(1, env, 1);
        assert!(max_abs_diff(&got_vx, &fresh_vx.unwrap()) < 1e-6);
    }
    // Control: without the reset flag the same step sees the earlier memory.
    let no_reset = starts.copy();
    let _ = no_reset.get(9).get(0).fill_(0.0);
    let batch2 = WindowBatch::from_tensors(obs.shallow_clone(), batch.labels.shallow_clone(), batch.loss_mask.shallow_clone(), no_reset, burn_in);
    let (dpsi2, _) = tch::no_grad(|| distiller.forward_window(&batch2)).unwrap();
    assert!(max_abs_diff(&dpsi2.narrow(0, 9, 1).narrow(1, 0, 1), &dpsi.narrow(0, 9, 1).narrow(1, 0, 1)) > 1e-7);
    // Before the start both agree (causality).
    assert!(max_abs_diff(&dpsi2.narrow(0, 0, 9), &dpsi.narrow(0, 0, 9)) == 0.0);
}

#[test]
fn changing_padded_steps_changes_neither_loss_nor_gradients() {
    // Trailing padding (an env whose episode ended before the chunk did):
    // whatever obs and labels it holds, the loss and every parameter
    // gradient are the same.
    let mut a = Distiller::new(ODOM, &small_cfg()).unwrap();
    let d = obs_dim(ODOM) as i64;
    let (t, b) = (10i64, 3i64);
    tch::manual_seed(9);
    let obs = Tensor::rand([t, b, d], (Kind::Float, Device::Cpu));
    let labels = Tensor::rand([t, b, 1], (Kind::Float, Device::Cpu));
    let mut mask = vec![1f32; (t * b) as usize];
    for k in 6..t as usize {
        mask[k * b as usize + 1] = 0.0; // env 1 padded from step 6 on
    }
    let mask = Tensor::from_slice(&mask).reshape([t, b]);
    let starts = Tensor::zeros([t, b], (Kind::Float, Device::Cpu));
    let gradients = |distiller: &Distiller, obs: &Tensor, labels: &Tensor| {
        let batch = WindowBatch::from_tensors(obs.shallow_clone(), labels.shallow_clone(), mask.shallow_clone(), starts.shallow_clone(), 2);
        let (dpsi, _) = distiller.forward_window(&batch).unwrap();
        let (loss, _) = lpnav_distill::masked_bc_loss(&dpsi, None, &batch.labels, &batch.loss_mask, 1.0).unwrap();
        let vars = distiller.planner().var_store().variables();
        for (_, v) in vars.iter() {
            let mut g = v.grad();
            if g.defined() {
                let _ = g.zero_();
            }
        }
        loss.backward();
        let mut names: Vec<_> = vars.keys().cloned().collect();
        names.sort();
        let grads: Vec<Tensor> = names.iter().map(|n| vars[n].grad().copy()).collect();
        (loss.double_value(&[]), grads)
    };
    let (loss, grads) = gradients(&a, &obs, &labels);
    let pad = mask.eq(0.0);
    let obs2 = obs.where_self(&pad.unsqueeze(-1).logical_not(), &Tensor::full_like(&obs, 7.5));
    let labels2 = labels.where_self(&pad.unsqueeze(-1).logical_not(), &Tensor::full_like(&labels, -3.0));
    assert!(max_abs_diff(&obs, &obs2) > 1.0, "the padded steps really changed");
    let (loss2, grads2) = gradients(&a, &obs2, &labels2);
    assert_eq!(loss, loss2);
    for (g, g2) in grads.iter().zip(&grads2) {
        assert_eq!(max_abs_diff(g, g2), 0.0, "a gradient depends on padded steps");
    }
    // And the real steps do matter (the comparison above is not vacuous).
    let obs3 = &obs + 0.1;
    let (loss3, _) = gradients(&a, &obs3, &labels);
    assert_ne!(loss, loss3);
    let _ = a.train_step(); // empty replay: an error, never a panic
    assert!(matches!(a.train_step(), Err(DistillError::EmptyReplay)));
}

#[test]
fn nan_in_a_batch_skips_the_step_and_keeps_the_weights() {
    let mut distiller = Distiller::new(DR, &small_cfg()).unwrap();
    distiller.add_demo("a", &synthetic_chunk(DR, obs_dim(DR), 16, 4, 0)).unwrap();
    let before = state_of(distiller.planner());
    let good = distiller.sample_batch();

    let nan_obs = good.obs.copy();
    let _ = nan_obs.get(10).get(2).get(7).fill_(f64::NAN);
    let batch = WindowBatch::from_tensors(nan_obs, good.labels.copy(), good.loss_mask.copy(), good.episode_starts.copy(), good.burn_in);
    let err = distiller.train_on_batch(&batch).unwrap_err();
    assert!(matches!(err, DistillError::NonFinite { what: "batch observations", .. }), "{err}");
    assert!(err.to_string().contains("skipped"), "{err}");

    // A NaN label where the loss looks is refused; one at a masked step is harmless.
    let nan_labels = good.labels.copy();
    let _ = nan_labels.get(10).get(2).get(0).fill_(f64::NAN);
    let batch = WindowBatch::from_tensors(good.obs.copy(), nan_labels.copy(), good.loss_mask.copy(), good.episode_starts.copy(), good.burn_in);
    assert!(matches!(distiller.train_on_batch(&batch), Err(DistillError::NonFinite { what: "batch labels", .. })));
    assert_eq!(state_of(distiller.planner()), before, "weights changed by a skipped step");
    assert_eq!(distiller.version(), 0);

    let masked = good.loss_mask.copy();
    let _ = masked.get(10).get(2).fill_(0.0);
    let batch = WindowBatch::from_tensors(good.obs.copy(), nan_labels, masked, good.episode_starts.copy(), good.burn_in);
    let stats = distiller.train_on_batch(&batch).unwrap();
    assert!(stats.loss.is_finite());
    assert_eq!(distiller.version(), 1);
    assert_ne!(state_of(distiller.planner()), before);
}

#[test]
fn distils_a_synthetic_teacher_rule() {
    // dpsi* = clamp(atan2(sin beta, cos beta), +-pi/2) from xi, v_x = 0.5 + 0.25 nu_0.
    let cfg = DistillConfig { windows_per_batch: 16, burn_in: 4, window: 12, learning_rate: 3e-3, ..small_cfg() };
    let mut distiller = Distiller::new(DR, &cfg).unwrap();
    let d = obs_dim(DR);
    for i in 0..8 {
        distiller.add_demo(&format!("actor-{}", i % 2), &synthetic_chunk(DR, d, 64, 8, i)).unwrap();
    }
    // Held-out data from another generator seed.
    let mut held_out = SequenceReplay::new(DR, d, 100_000);
    held_out.push("eval", &synthetic_chunk(DR, d, 64, 8, 1000)).unwrap();
    let eval_batch = held_out.sample(64, 4, 12, &mut rand_chacha::ChaCha8Rng::seed_from_u64(1)).to_tensors(Device::Cpu);
    let initial = distiller.evaluate(&eval_batch).unwrap();

    let started = Instant::now();
    let summary = distiller.train(400, None).unwrap();
    let elapsed = started.elapsed().as_secs_f64();
    let last = distiller.evaluate(&eval_batch).unwrap();
    eprintln!(
        "synthetic rule: loss {:.4} -> {:.5} (held out {:.4} -> {:.5}), dpsi rmse {:.3} rad, vx rmse {:.3} m/s, {:.1} s, {:.0} samples/s",
        summary.first_loss,
        summary.last_loss,
        initial.loss,
        last.loss,
        last.dpsi_rmse(),
        last.vx_rmse().unwrap(),
        elapsed,
        summary.samples_per_s()
    );
    assert_eq!(summary.steps, 400);
    assert_eq!(summary.skipped, 0);
    assert!(last.loss < initial.loss / 20.0, "held-out loss fell only from {} to {}", initial.loss, last.loss);
    assert!(last.dpsi_rmse() < 0.15, "dpsi rmse {} rad", last.dpsi_rmse());
    assert!(last.vx_rmse().unwrap() < 0.1, "vx rmse {} m/s", last.vx_rmse().unwrap());
}

// ---------------------------------------------------------------------------
// Checkpoints
// ---------------------------------------------------------------------------

#[test]
fn checkpoint_round_trip_restores_outputs_and_training() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ckpt.safetensors");
    let d = obs_dim(DR);
    let chunks: Vec<DemoChunk> = (0..3).map(|i| synthetic_chunk(DR, d, 24, 4, i)).collect();
    let mut a = Distiller::new(DR, &small_cfg()).unwrap();
    for c in &chunks {
        a.add_demo("a", c).unwrap();
    }
    a.train(5, None).unwrap();
    a.save_checkpoint(&path).unwrap();

    // Same config (the sampler seed comes from it), different weights: one
    // step of its own before the load.
    let mut b = Distiller::new(DR, &small_cfg()).unwrap();
    // Refill without folding the data into the normaliser a second time.
    for c in &chunks {
        b.replay_mut().push("a", c).unwrap();
    }
    b.train_step().unwrap();
    let batch = a.sample_batch();
    assert!(max_abs_diff(&a.forward_window(&batch).unwrap().0, &b.forward_window(&batch).unwrap().0) > 0.0);
    b.load_checkpoint(&path).unwrap();
    assert_eq!(b.version(), 5);
    assert_eq!(state_of(b.planner()), state_of(a.planner()));
    assert_eq!(b.planner().normalizer().count(), a.planner().normalizer().count());
    let (out_a, vx_a) = tch::no_grad(|| a.forward_window(&batch)).unwrap();
    let (out_b, vx_b) = tch::no_grad(|| b.forward_window(&batch)).unwrap();
    assert_eq!(max_abs_diff(&out_a, &out_b), 0.0, "outputs differ after the round trip");
    assert_eq!(max_abs_diff(&vx_a.unwrap(), &vx_b.unwrap()), 0.0);
    // Optimiser moments and the sampler position came back too: the next
    // steps are the ones the original takes.
    for _ in 0..2 {
        let (sa, sb) = (a.train_step().unwrap(), b.train_step().unwrap());
        assert_eq!((sa.loss, sa.grad_norm, sa.step), (sb.loss, sb.grad_norm, sb.step));
    }
    assert_eq!(state_of(b.planner()), state_of(a.planner()));
    // The wire weights load into a fresh planner with the same outputs.
    let update = a.weights_update().unwrap();
    assert_eq!((update.policy.as_str(), update.version), ("planner-dr", 7));
    let mut actor = PlannerGru::new(PlannerConfig::new(DR), Device::Cpu).unwrap();
    assert_eq!(actor.load_weights_update(&update).unwrap(), 7);
    let obs = batch.obs.narrow(0, 0, 6);
    let starts = batch.episode_starts.narrow(0, 0, 6);
    assert!(max_abs_diff(&rollout(&actor, &obs, &starts).0, &rollout(a.planner(), &obs, &starts).0) < 1e-6);
}

#[test]
fn corrupt_or_foreign_checkpoints_give_clear_errors_and_change_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let mut distiller = Distiller::new(DR, &small_cfg()).unwrap();
    distiller.add_demo("a", &synthetic_chunk(DR, obs_dim(DR), 16, 2, 0)).unwrap();
    distiller.train(2, None).unwrap();
    let good = dir.path().join("good.safetensors");
    distiller.save_checkpoint(&good).unwrap();
    let before = state_of(distiller.planner());

    let garbage = dir.path().join("garbage.safetensors");
    std::fs::write(&garbage, b"definitely not a safetensors file").unwrap();
    let err = distiller.load_checkpoint(&garbage).unwrap_err().to_string();
    assert!(err.contains("garbage.safetensors") && err.contains("corrupt"), "{err}");

    let bytes = std::fs::read(&good).unwrap();
    let truncated = dir.path().join("truncated.safetensors");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let err = distiller.load_checkpoint(&truncated).unwrap_err().to_string();
    assert!(err.contains("truncated.safetensors"), "{err}");

    let weights = dir.path().join("weights.safetensors");
    distiller.save_weights(&weights).unwrap();
    let err = distiller.load_checkpoint(&weights).unwrap_err().to_string();
    assert!(err.contains("format") && err.contains("lpnav-weights-v1"), "{err}");

    let mut odom = Distiller::new(ODOM, &small_cfg()).unwrap();
    let err = odom.load_checkpoint(&good).unwrap_err().to_string();
    assert!(err.contains("mismatched variant"), "{err}");

    let err = distiller.load_checkpoint(&dir.path().join("missing.safetensors")).unwrap_err().to_string();
    assert!(err.contains("missing.safetensors"), "{err}");
    assert_eq!(state_of(distiller.planner()), before, "a failed load changed the planner");
    assert_eq!(distiller.version(), 2);
}

// ---------------------------------------------------------------------------
// The process on a real bus
// ---------------------------------------------------------------------------

#[test]
fn process_trains_broadcasts_and_survives_bad_input() {
    let run = "distill-proc";
    let endpoint = free_loopback_endpoint().unwrap();
    let hub = Bus::open(&BusConfig::loopback(run, &[endpoint.as_str()], &[]).with_sender("distiller-dr")).unwrap();
    let actor = Bus::open(&BusConfig::loopback(run, &[], &[endpoint.as_str()]).with_sender("actor-0")).unwrap();
    let keys = actor.keys().clone();
    let dir = tempfile::tempdir().unwrap();
    let cfg = DistillerProcessConfig {
        variant: DR,
        run_dir: dir.path().join("run"),
        distill: DistillConfig { broadcast_every: 5, checkpoint_every: 10, log_every: 5, min_replay_steps: 256, ..small_cfg() },
        ..Default::default()
    };
    let stop = Arc::new(AtomicBool::new(false));
    let process = {
        let (cfg, stop) = (cfg.clone(), Arc::clone(&stop));
        std::thread::spawn(move || {
            let report = run_distiller(&cfg, &hub, &stop);
            (report, hub)
        })
    };

    let weights_sub = actor.subscribe::<WeightsUpdate>(&keys.weights("planner-dr")).unwrap();
    let demos = actor.publisher::<DemoChunk>(&keys.demo("planner-dr", "actor-0")).unwrap();
    let bad_sender = actor.publisher_as::<DemoChunk>(&keys.demo("planner-dr", "actor-9"), "actor-9").unwrap();
    let junk = actor.raw_publisher(&keys.demo("planner-dr", "junk")).unwrap();
    assert!(demos.wait_for_subscribers(Duration::from_secs(10)).unwrap(), "the distiller never subscribed");
    assert!(junk.wait_for_subscribers(Duration::from_secs(10)).unwrap());
    let d = obs_dim(DR);
    // Good, malformed, wrong label width, good again: the process counts
    // the bad ones and keeps going.
    for i in 0..2 {
        demos.send(&synthetic_chunk(DR, d, 32, 4, i)).unwrap();
    }
    junk.send(b"not an envelope at all".to_vec()).unwrap();
    let mut no_vx = synthetic_chunk(ODOM, d, 32, 4, 0);
    no_vx.obs = synthetic_chunk(DR, d, 32, 4, 0).obs;
    bad_sender.send(&no_vx).unwrap();
    for i in 2..4 {
        demos.send(&synthetic_chunk(DR, d, 32, 4, i)).unwrap();
    }

    // Broadcasts arrive with increasing versions, and they load.
    let mut versions = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut last_update = None;
    while versions.len() < 3 && Instant::now() < deadline {
        if let Some(env) = weights_sub.recv_timeout(Duration::from_millis(200)).unwrap() {
            versions.push(env.message.version);
            last_update = Some(env.message);
        }
    }
    assert!(versions.len() >= 3, "only {versions:?} broadcast within 60 s");
    assert!(versions.windows(2).all(|w| w[1] > w[0]), "versions {versions:?} do not increase");
    assert!(versions.iter().all(|v| v % 5 == 0));
    let update = last_update.unwrap();
    let mut planner = PlannerGru::new(PlannerConfig::new(DR), Device::Cpu).unwrap();
    assert_eq!(planner.load_weights_update(&update).unwrap(), update.version);

    // A late joiner asks for the current weights.
    let late = Bus::open(&BusConfig::loopback(run, &[], &[endpoint.as_str()]).with_sender("late")).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    let fetched = loop {
        if let Some(env) = late.fetch_latest::<WeightsUpdate>(&keys.weights("planner-dr"), Duration::from_secs(2)).unwrap() {
            break env;
        }
        assert!(Instant::now() < deadline, "no latest weights served to a late joiner");
    };
    assert!(fetched.message.version >= *versions.last().unwrap());
    assert_eq!(fetched.message.policy, "planner-dr");

    // Everything sent has long been queued; let the loop drain it before stopping.
    std::thread::sleep(Duration::from_millis(300));
    stop.store(true, Ordering::SeqCst);
    let (report, hub) = process.join().expect("distiller thread");
    let report = report.expect("distiller ran");
    assert_eq!(report.chunks_accepted, 4, "{report:?}");
    assert_eq!(report.chunks_rejected, 1);
    assert_eq!(report.rejections.get("label_width"), Some(&1));
    assert_eq!(report.decode_errors, 1);
    assert_eq!(report.steps_received, 4 * 32 * 4);
    assert!(report.steps >= 15 && report.version == report.steps, "{report:?}");
    assert_eq!(report.last_broadcast_version, Some(report.version));
    assert!(report.senders.contains("actor-0") && report.senders.contains("actor-9"));

    // Run directory: resolved config, scalars, checkpoint, weights.
    let run_dir = DistillRunDir { root: cfg.run_dir.clone() };
    let resolved: DistillerProcessConfig = toml::from_str(&std::fs::read_to_string(run_dir.config()).unwrap()).unwrap();
    assert_eq!(resolved, cfg);
    let csv = std::fs::read_to_string(run_dir.scalars()).unwrap();
    assert!(csv.starts_with("step,loss,dpsi_rmse,vx_rmse,samples,steps_per_s"), "{csv}");
    let steps: Vec<u64> = lpnav_distill::read_distill_csv(&run_dir.scalars()).unwrap().iter().map(|r| r.step).collect();
    assert!(steps.len() >= 3 && steps.windows(2).all(|w| w[1] > w[0]), "{csv}");
    let (step, checkpoint) = run_dir.latest_checkpoint().expect("a checkpoint");
    assert_eq!(step, report.version);
    let mut restored = Distiller::new(DR, &cfg.distill).unwrap();
    restored.load_checkpoint(&checkpoint).unwrap();
    assert_eq!(restored.version(), report.version);
    let mut from_file = PlannerGru::new(PlannerConfig::new(DR), Device::Cpu).unwrap();
    let info = from_file.load_safetensors(&run_dir.weights("planner-dr")).unwrap();
    assert_eq!((info.policy.as_str(), info.version), ("planner-dr", report.version));
    hub.close().unwrap();
}
