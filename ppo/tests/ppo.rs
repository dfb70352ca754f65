//! PPO pieces against hand-computed numbers, plus small real runs.
use lpnav_model::state::HostTensor;
use lpnav_model::{Act, ActorCritic, BackboneActorCritic, BackboneConfig, MlpActorCritic, MlpActorCriticConfig, NamedState};
use lpnav_ppo::{
    adapt_learning_rate, bootstrap_timeouts, clipped_surrogate_loss, compute_gae, value_loss, ChunkRecorder,
    KlReference, LrSchedule, Mirror, Ppo, PpoConfig, PpoError, RolloutBatch, StepOutcome,
};
use lpnav_proto::messages::TrajectoryChunk;
use lpnav_proto::{F32Array, WireMessage};
use tch::{Device, Kind, Tensor};

/// libtorch's generator is process-global and tests run on parallel
/// threads: tests whose results depend on the random stream hold this.
static GLOBAL_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    GLOBAL_RNG.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn setup(seed: i64) {
    lpnav_ppo::enable_flush_to_zero();
    lpnav_ppo::set_threads(1).unwrap();
    tch::manual_seed(seed);
}

fn close(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6)
}

fn values_of(t: &Tensor) -> Vec<f32> {
    lpnav_model::to_f32_vec(t).unwrap()
}

/// T = 3 steps, N = 2 envs, gamma = lambda = 0.5, row-major [t][n].
///
/// env 0: rewards 1, 2, 3; values 0.5, 1.0, 1.5; the episode times out
///        after t = 1 (done and time-out) in a state worth V = 4; V(s_3) = 2.
/// env 1: rewards 1, 1, 1; values 1, 1, 1; terminates after t = 0; V(s_3) = 3.
///
/// Time-out bootstrap: r[1][0] = 2 + 0.5 * 4 = 4.
/// env 0, backwards:
///   t=2: delta = 3 + 0.5 * 2 - 1.5 = 2.5;            A = 2.5
///   t=1: done, delta = 4 - 1 = 3;                    A = 3
///   t=0: delta = 1 + 0.5 * 1.0 - 0.5 = 1;            A = 1 + 0.25 * 3 = 1.75
/// env 1:
///   t=2: delta = 1 + 0.5 * 3 - 1 = 1.5;              A = 1.5
///   t=1: delta = 1 + 0.5 * 1 - 1 = 0.5;              A = 0.5 + 0.25 * 1.5 = 0.875
///   t=0: done, delta = 1 - 1 = 0;                    A = 0
/// Returns = A + V.
#[test]
fn gae_with_dones_and_timeouts_matches_the_hand_computation() {
    let mut rewards = vec![1.0, 1.0, 2.0, 1.0, 3.0, 1.0];
    let values = [0.5, 1.0, 1.0, 1.0, 1.5, 1.0];
    let dones = [0.0, 1.0, 1.0, 0.0, 0.0, 0.0];
    let timeouts = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
    bootstrap_timeouts(&mut rewards, &timeouts, &[4.0], 0.5);
    assert_eq!(rewards, [1.0, 1.0, 4.0, 1.0, 3.0, 1.0]);
    let (adv, ret) = compute_gae(&rewards, &values, &dones, &[2.0, 3.0], 2, 0.5, 0.5);
    assert!(close(&adv, &[1.75, 0.0, 3.0, 0.875, 2.5, 1.5]), "{adv:?}");
    assert!(close(&ret, &[2.25, 1.0, 4.0, 1.875, 4.0, 2.5]), "{ret:?}");
}

fn tiny_mlp(seed: i64) -> MlpActorCritic {
    setup(seed);
    let config = MlpActorCriticConfig {
        obs_layout: "bandit:v1".into(),
        obs_dim: 1,
        critic_obs_dim: 1,
        action_dim: 1,
        actor_hidden: vec![32, 32],
        critic_hidden: vec![32, 32],
        ..Default::default()
    };
    MlpActorCritic::new(config, Device::Cpu).unwrap()
}

/// A critic that answers `value` everywhere (zero last-layer weights).
fn constant_critic(net: &mut MlpActorCritic, value: f32) {
    let mut state = net.state_dict().unwrap();
    let width = state.get("critic.value.weight").unwrap().shape.clone();
    state.insert("critic.value.weight", HostTensor::f32(width.clone(), vec![0.0; width.iter().product()]));
    state.insert("critic.value.bias", HostTensor::f32(vec![1], vec![value]));
    net.load_state_dict(&state).unwrap();
}

fn one_env_chunk(actor: &str, version: u64, rewards: [f32; 3], dones: [f32; 3], timeouts: [f32; 3]) -> TrajectoryChunk {
    let k = timeouts.iter().filter(|&&t| t != 0.0).count() as u32;
    let col = |v: [f32; 3]| F32Array::new(vec![3, 1], v.to_vec());
    TrajectoryChunk {
        actor_id: actor.into(),
        policy_version: version,
        learner_epoch: 0,
        num_envs: 1,
        num_steps: 3,
        critic_shared_prefix: 0,
        obs: F32Array::new(vec![3, 1, 1], vec![0.1, 0.2, 0.3]),
        critic_obs: F32Array::new(vec![3, 1, 1], vec![0.1, 0.2, 0.3]),
        actions: F32Array::new(vec![3, 1, 1], vec![0.0, 0.5, -0.5]),
        log_probs: col([-1.0, -1.1, -1.2]),
        action_mean: F32Array::new(vec![3, 1, 1], vec![0.0; 3]),
        action_std: F32Array::new(vec![1], vec![1.0]),
        values: col([9.0, 9.0, 9.0]),
        rewards: col(rewards),
        dones: col(dones),
        timeouts: col(timeouts),
        timeout_critic_obs: F32Array::new(vec![k, 1], vec![7.0; k as usize]),
        last_critic_obs: F32Array::new(vec![1, 1], vec![0.0]),
    }
}

/// Two one-env chunks through `from_chunks` with a critic fixed at V = 0.5
/// (gamma = lambda = 0.5), so the learner's values, not the chunks' 9.0,
/// must be used:
///
/// chunk A (env 0): rewards 1, 2, 3; time-out after t = 1 -> r = 2 + 0.25 = 2.25
///   t=2: delta = 3 + 0.25 - 0.5 = 2.75           A = 2.75
///   t=1: done, delta = 2.25 - 0.5 = 1.75         A = 1.75
///   t=0: delta = 1 + 0.25 - 0.5 = 0.75           A = 0.75 + 0.25 * 1.75 = 1.1875
/// chunk B (env 1): rewards 1, 1, 1; terminated after t = 0
///   t=2: delta = 0.75                            A = 0.75
///   t=1: delta = 0.75                            A = 0.75 + 0.25 * 0.75 = 0.9375
///   t=0: done, delta = 0.5                       A = 0.5
/// Concatenated on the env axis, flattened (t, n).
#[test]
fn batch_from_chunks_uses_the_learners_critic_and_concatenates_envs() {
    let mut net = tiny_mlp(0);
    constant_critic(&mut net, 0.5);
    let config = PpoConfig { gamma: 0.5, lam: 0.5, steps_per_env: 3, ..Default::default() };
    let chunks = [
        one_env_chunk("a", 7, [1.0, 2.0, 3.0], [0.0, 1.0, 0.0], [0.0, 1.0, 0.0]),
        one_env_chunk("b", 9, [1.0, 1.0, 1.0], [1.0, 0.0, 0.0], [0.0; 3]),
    ];
    let batch = RolloutBatch::from_chunks(&chunks, &net, &config, 10).unwrap();
    assert_eq!((batch.num_steps, batch.num_envs, batch.len()), (3, 2, 6));
    assert!(close(&values_of(&batch.advantages), &[1.1875, 0.5, 1.75, 0.9375, 2.75, 0.75]));
    assert!(close(&values_of(&batch.values), &[0.5; 6]));
    let returns: Vec<f32> = [1.1875, 0.5, 1.75, 0.9375, 2.75, 0.75].iter().map(|a| a + 0.5).collect();
    assert!(close(&values_of(&batch.returns), &returns));
    assert!(close(&values_of(&batch.old_log_probs), &[-1.0, -1.0, -1.1, -1.1, -1.2, -1.2]));
    assert!(close(&values_of(&batch.actions), &[0.0, 0.0, 0.5, 0.5, -0.5, -0.5]));
    assert_eq!(batch.policy_lag, vec![3, 1, 3, 1, 3, 1]);
    assert_eq!(batch.old_stds.size(), [6, 1]);

    // Without time-out bootstrapping the time-out step keeps its reward of 2.
    let plain = PpoConfig { bootstrap_timeouts: false, ..config.clone() };
    let batch = RolloutBatch::from_chunks(&chunks, &net, &plain, 10).unwrap();
    assert!((values_of(&batch.advantages)[2] - 1.5).abs() < 1e-6);

    // Chunks that do not fit are refused with the actor named.
    let long = PpoConfig { steps_per_env: 24, ..config.clone() };
    let err = RolloutBatch::from_chunks(&chunks, &net, &long, 10).unwrap_err();
    assert!(matches!(&err, PpoError::ChunkMismatch { actor_id, .. } if actor_id == "a"), "{err}");
    let mut broken = chunks[1].clone();
    broken.rewards.data[0] = f32::NAN;
    let err = RolloutBatch::from_chunks(&[chunks[0].clone(), broken], &net, &config, 10).unwrap_err();
    assert!(matches!(&err, PpoError::InvalidChunk { actor_id, .. } if actor_id == "b"), "{err}");
    assert!(matches!(RolloutBatch::from_chunks(&[], &net, &config, 0), Err(PpoError::NoChunks)));
}

/// ratio, advantage -> max(-A r, -A clip(r, 0.8, 1.2)):
///   0.5, +1 -> max(-0.5, -0.8) = -0.5     1.0, -1 -> 1.0
///   1.5, +1 -> max(-1.5, -1.2) = -1.2     1.1, -1 -> 1.1
///   0.5, -1 -> max( 0.5,  0.8) =  0.8     1.5, -1 -> max(1.5, 1.2) = 1.5
/// mean = 2.7 / 6 = 0.45
#[test]
fn clipped_surrogate_matches_hand_values() {
    let ratio = Tensor::from_slice(&[0.5f32, 1.0, 1.5, 1.1, 0.5, 1.5]);
    let adv = Tensor::from_slice(&[1.0f32, -1.0, 1.0, -1.0, -1.0, -1.0]);
    let loss = clipped_surrogate_loss(&ratio, &adv, 0.2).double_value(&[]);
    assert!((loss - 0.45).abs() < 1e-6, "{loss}");
    // The clipped branch carries no gradient where it is active.
    let r = Tensor::from_slice(&[1.5f32]).set_requires_grad(true);
    clipped_surrogate_loss(&r, &Tensor::from_slice(&[1.0f32]), 0.2).backward();
    assert_eq!(r.grad().double_value(&[0]), 0.0);
}

/// new 1.0, 0.0, 2.0; old 0.5 each; returns 1.0, 1.0, 0.0; clip 0.2:
///   clipped values 0.7, 0.3, 0.7; plain errors 0, 1, 4; clipped errors 0.09, 0.49, 0.49
///   max 0.09, 1, 4 -> mean 5.09 / 3; unclipped mean 5 / 3.
#[test]
fn value_clipping_matches_hand_values() {
    let new = Tensor::from_slice(&[1.0f32, 0.0, 2.0]);
    let old = Tensor::from_slice(&[0.5f32; 3]);
    let ret = Tensor::from_slice(&[1.0f32, 1.0, 0.0]);
    let clipped = value_loss(&new, &old, &ret, Some(0.2)).double_value(&[]);
    assert!((clipped - 5.09 / 3.0).abs() < 1e-6, "{clipped}");
    let plain = value_loss(&new, &old, &ret, None).double_value(&[]);
    assert!((plain - 5.0 / 3.0).abs() < 1e-6, "{plain}");
}

#[test]
fn kl_adaptive_schedule_follows_the_rsl_rl_rule() {
    let c = PpoConfig::default();
    assert_eq!(adapt_learning_rate(1e-3, 0.03, &c), 1e-3 / 1.5, "KL > 2 x 0.01");
    assert_eq!(adapt_learning_rate(1e-3, 0.004, &c), 1e-3 * 1.5, "KL < 0.01 / 2");
    assert_eq!(adapt_learning_rate(1e-3, 0.01, &c), 1e-3, "inside the band");
    assert_eq!(adapt_learning_rate(1e-3, 0.02, &c), 1e-3, "exactly 2 x target stays");
    assert_eq!(adapt_learning_rate(1e-3, 0.0, &c), 1e-3, "zero KL (no change yet) stays");
    assert_eq!(adapt_learning_rate(1.2e-5, 1.0, &c), 1e-5, "clamped below");
    assert_eq!(adapt_learning_rate(9e-3, 1e-6, &c), 1e-2, "clamped above");
    assert_eq!(adapt_learning_rate(1e-3, f64::NAN, &c), 1e-3);
    let fixed = PpoConfig { schedule: LrSchedule::Fixed, ..c };
    assert_eq!(adapt_learning_rate(1e-3, 1.0, &fixed), 1e-3);
}

#[test]
fn config_defaults_are_the_papers_and_typos_are_refused() {
    let c: PpoConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(c, PpoConfig::default());
    assert_eq!((c.clip_param, c.entropy_coef, c.gamma, c.lam), (0.2, 0.01, 0.99, 0.95));
    assert_eq!(
        (c.learning_rate, c.desired_kl, c.num_epochs, c.num_mini_batches, c.steps_per_env),
        (1e-3, 0.01, 5, 4, 24)
    );
    assert_eq!((c.value_loss_coef, c.max_grad_norm, c.use_clipped_value_loss), (1.0, 1.0, true));
    assert!(serde_json::from_str::<PpoConfig>(r#"{"clip_parm": 0.1}"#).is_err());
    assert!(PpoConfig { num_mini_batches: 0, ..Default::default() }.validate().is_err());
}

/// One bandit iteration: the target a ~ U(-1, 1) is the observation, the
/// reward -(action - a)^2, every step a one-step episode.
fn bandit_chunk(net: &MlpActorCritic, version: u64, envs: usize, steps: usize) -> (TrajectoryChunk, f64) {
    let mut recorder = ChunkRecorder::new("bandit", version, envs, steps, net.dims());
    let mut total = 0.0;
    for _ in 0..steps {
        let target = Tensor::rand([envs as i64, 1], (Kind::Float, Device::Cpu)) * 2.0 - 1.0;
        let act = net.act(&target, &target);
        let reward = -(&act.action - &target).square().squeeze_dim(1);
        let rewards = values_of(&reward);
        total += rewards.iter().map(|&r| f64::from(r)).sum::<f64>();
        let obs = values_of(&target);
        let ones = vec![1.0; envs];
        let outcome =
            StepOutcome { rewards: &rewards, dones: &ones, timeouts: &vec![0.0; envs], timeout_critic_obs: &[] };
        recorder.record(&obs, &obs, &act, &outcome).unwrap();
    }
    let std = values_of(&net.action_std());
    (recorder.finish(&std, &vec![0.0; envs]).unwrap(), total / (envs * steps) as f64)
}

#[test]
fn ppo_learns_a_bandit() {
    let _serial = serial();
    let net = tiny_mlp(0);
    let config = PpoConfig { steps_per_env: 8, ..Default::default() };
    let mut ppo = Ppo::new(net, config).unwrap();
    let mut mean_rewards = Vec::new();
    for _ in 0..40 {
        let (chunk, mean_reward) = bandit_chunk(ppo.model(), ppo.version(), 64, 8);
        mean_rewards.push(mean_reward);
        let (stats, _) = ppo.train_on_chunks(&[chunk]).unwrap();
        assert!(stats.policy_loss.is_finite() && stats.value_loss.is_finite() && stats.approx_kl >= 0.0);
        assert_eq!(stats.mini_batch_steps, 20);
        assert_eq!(stats.skipped_steps, 0);
    }
    eprintln!("bandit mean rewards: {mean_rewards:.3?}");
    let first: f64 = mean_rewards[..5].iter().sum::<f64>() / 5.0;
    let last: f64 = mean_rewards[35..].iter().sum::<f64>() / 5.0;
    // Start: std 1 noise and an untrained mean, E[r] ~ -(1 + 1/3).
    assert!(first < -0.9, "first {first}");
    assert!(last > first + 0.8 && last > -0.3, "mean reward {first:.3} -> {last:.3}: {mean_rewards:?}");
    assert_eq!(ppo.version(), 40);
}

#[test]
fn a_kl_stop_ends_the_update_once_its_own_kl_passes_the_bound() {
    let _serial = serial();
    let run = |kl_stop_factor: f64, learning_rate: f64| {
        let config = PpoConfig {
            steps_per_env: 8,
            kl_stop_factor,
            learning_rate,
            schedule: LrSchedule::Fixed,
            ..Default::default()
        };
        let mut ppo = Ppo::new(tiny_mlp(3), config).unwrap();
        let (chunk, _) = bandit_chunk(ppo.model(), 0, 64, 8);
        ppo.train_on_chunks(&[chunk]).unwrap().0
    };
    let full = run(0.0, 2e-3);
    assert_eq!((full.mini_batch_steps, full.stopped_early), (20, false), "off: every epoch runs");
    assert!(full.kl_update > 1.5 * 0.01, "this rate overshoots a 1.5x bound when nothing stops it: {}", full.kl_update);
    let stopped = run(1.5, 2e-3);
    assert!(stopped.stopped_early && stopped.mini_batch_steps < 20, "{} steps", stopped.mini_batch_steps);
    assert!(stopped.mini_batch_steps >= 1, "the first step (KL 0 from the start) always runs");
    assert!(stopped.kl_update < full.kl_update, "stopping bounds the update: {} vs {}", stopped.kl_update, full.kl_update);
    // A small rate never reaches the bound: the stop changes nothing.
    let (calm, calm_stop) = (run(0.0, 1e-5), run(1.5, 1e-5));
    assert_eq!((calm_stop.mini_batch_steps, calm_stop.stopped_early), (20, false));
    assert_eq!(calm.policy_loss, calm_stop.policy_loss, "identical updates");
    let bad = PpoConfig { kl_stop_factor: 1.5, kl_reference: KlReference::Behaviour, ..Default::default() };
    assert!(bad.validate().unwrap_err().to_string().contains("kl_stop_factor"));
    assert!(PpoConfig { kl_stop_factor: f64::NAN, ..Default::default() }.validate().is_err());
}

fn small_backbone(seed: i64) -> BackboneActorCritic {
    setup(seed);
    let config = BackboneConfig {
        obs_layout: "backbone:test".into(),
        actor_hidden: vec![64, 32],
        critic_hidden: vec![64, 32],
        ..Default::default()
    };
    BackboneActorCritic::new(config, Device::Cpu).unwrap()
}

/// A synthetic chunk for the backbone shapes with some dones and time-outs.
fn backbone_chunk(net: &BackboneActorCritic, actor: &str, envs: usize, steps: usize, seed: i64) -> TrajectoryChunk {
    backbone_chunks(net, actor, envs, steps, seed, &[0]).remove(0)
}

/// The same synthetic rollout recorded once per entry of `prefixes`, each
/// recorder sending that many leading critic columns (equal to the
/// observation's) only once. One rollout for all: other tests draw from
/// libtorch's global generator concurrently.
fn backbone_chunks(net: &BackboneActorCritic, actor: &str, envs: usize, steps: usize, seed: i64, prefixes: &[usize]) -> Vec<TrajectoryChunk> {
    tch::manual_seed(seed);
    let d = net.dims();
    let mut recorders: Vec<ChunkRecorder> = prefixes
        .iter()
        .map(|&p| ChunkRecorder::new(actor, 0, envs, steps, d).with_critic_shared_prefix(p).unwrap())
        .collect();
    for t in 0..steps {
        let obs = Tensor::rand([envs as i64, d.obs as i64], (Kind::Float, Device::Cpu));
        let critic =
            Tensor::cat(&[obs.shallow_clone(), Tensor::randn([envs as i64, 82], (Kind::Float, Device::Cpu))], 1);
        let act = net.act(&obs, &critic);
        let rewards = values_of(&Tensor::randn([envs as i64], (Kind::Float, Device::Cpu)));
        let dones: Vec<f32> = (0..envs).map(|n| ((t + n) % 7 == 6) as u8 as f32).collect();
        let timeouts: Vec<f32> = (0..envs).map(|n| (dones[n] == 1.0 && n % 2 == 0) as u8 as f32).collect();
        let k = timeouts.iter().filter(|&&x| x != 0.0).count();
        let timeout_obs = vec![0.25; k * d.critic_obs];
        let outcome =
            StepOutcome { rewards: &rewards, dones: &dones, timeouts: &timeouts, timeout_critic_obs: &timeout_obs };
        for r in &mut recorders {
            r.record(&values_of(&obs), &values_of(&critic), &act, &outcome).unwrap();
        }
    }
    let std = values_of(&net.action_std());
    recorders.into_iter().map(|r| r.finish(&std, &vec![0.5; envs * d.critic_obs]).unwrap()).collect()
}

#[test]
fn a_shared_critic_prefix_trains_exactly_like_whole_critic_rows() {
    let _serial = serial();
    let data_net = small_backbone(5);
    let obs_dim = data_net.dims().obs;
    let mut both = backbone_chunks(&data_net, "a", 4, 24, 1, &[0, obs_dim]);
    let shared = [both.pop().unwrap()];
    let whole = [both.pop().unwrap()];
    assert_eq!(shared[0].critic_obs.shape, vec![24, 4, 82], "only the privileged columns travel");
    assert!(shared[0].obs.data == whole[0].obs.data, "same observations");
    let rows = shared[0].critic_rows();
    if let Some(i) = rows.iter().zip(&whole[0].critic_obs.data).position(|(a, b)| a != b) {
        panic!("critic rows differ first at {i} (row {}, column {}): {} vs {}", i / 371, i % 371, rows[i], whole[0].critic_obs.data[i]);
    }
    let train = |chunks: &[TrajectoryChunk]| {
        let mut ppo = Ppo::new(small_backbone(0), PpoConfig::default()).unwrap();
        let stats = ppo.train_on_chunks(chunks).unwrap().0;
        (all_weights(&ppo), stats.value_loss)
    };
    let (a, b) = (train(&whole), train(&shared));
    assert!(a.0 == b.0, "same data, same weights");
    assert_eq!(a.1, b.1);
}

#[test]
fn a_recorder_refuses_critic_rows_that_do_not_start_with_the_observation() {
    // Draws from libtorch's global generator: serial, like every test here.
    let _serial = serial();
    let net = small_backbone(1);
    let d = net.dims();
    assert!(ChunkRecorder::new("a", 0, 2, 1, d).with_critic_shared_prefix(d.obs + 1).is_err());
    let mut recorder = ChunkRecorder::new("a", 0, 2, 1, d).with_critic_shared_prefix(d.obs).unwrap();
    let obs = Tensor::rand([2, d.obs as i64], (Kind::Float, Device::Cpu));
    let critic = Tensor::rand([2, d.critic_obs as i64], (Kind::Float, Device::Cpu));
    let act = net.act(&obs, &critic);
    let zeros = vec![0.0; 2];
    let outcome = StepOutcome { rewards: &zeros, dones: &zeros, timeouts: &zeros, timeout_critic_obs: &[] };
    let err = recorder.record(&values_of(&obs), &values_of(&critic), &act, &outcome).unwrap_err().to_string();
    assert!(err.contains("env 0") && err.contains("differ"), "{err}");
}

#[test]
fn chunks_without_behaviour_values_train_exactly_like_chunks_with_them() {
    // Policy-only actors do not run a critic: the learner recomputes every
    // value, so the recorded ones must not matter.
    let _serial = serial();
    let net = small_backbone(3);
    let d = net.dims();
    let (envs, steps) = (3, 24);
    let mut with = ChunkRecorder::new("a", 0, envs, steps, d);
    let mut without = ChunkRecorder::new("a", 0, envs, steps, d);
    for t in 0..steps {
        let obs = Tensor::rand([envs as i64, d.obs as i64], (Kind::Float, Device::Cpu));
        let critic = Tensor::rand([envs as i64, d.critic_obs as i64], (Kind::Float, Device::Cpu));
        let act = net.act(&obs, &critic);
        let policy_only = Act {
            action: act.action.shallow_clone(),
            log_prob: act.log_prob.shallow_clone(),
            mean: act.mean.shallow_clone(),
            value: None,
        };
        let rewards = values_of(&Tensor::randn([envs as i64], (Kind::Float, Device::Cpu)));
        let dones: Vec<f32> = (0..envs).map(|n| ((t + n) % 5 == 4) as u8 as f32).collect();
        let zeros = vec![0.0; envs];
        let outcome = StepOutcome { rewards: &rewards, dones: &dones, timeouts: &zeros, timeout_critic_obs: &[] };
        with.record(&values_of(&obs), &values_of(&critic), &act, &outcome).unwrap();
        without.record(&values_of(&obs), &values_of(&critic), &policy_only, &outcome).unwrap();
    }
    let std = values_of(&net.action_std());
    let last = vec![0.5; envs * d.critic_obs];
    let (with, without) = (with.finish(&std, &last).unwrap(), without.finish(&std, &last).unwrap());
    assert_eq!(with.values.shape, vec![steps as u32, envs as u32]);
    assert_eq!(without.values.shape, vec![0], "no values recorded");
    without.validate().expect("a chunk without values is valid");
    let decoded = lpnav_proto::envelope::decode::<TrajectoryChunk>(
        &lpnav_proto::envelope::encode(&lpnav_proto::Header::new("r", "a", 0), &without).unwrap(),
    )
    .unwrap();
    assert_eq!(decoded.message, without, "survives the wire");
    let train = |chunk: &TrajectoryChunk| {
        let mut ppo = Ppo::new(small_backbone(0), PpoConfig::default()).unwrap();
        ppo.train_on_chunks(std::slice::from_ref(chunk)).unwrap();
        all_weights(&ppo)
    };
    assert!(train(&with) == train(&without), "same data, same weights");

    // One chunk is all with values or all without.
    let mut mixed = ChunkRecorder::new("a", 0, envs, 2, d);
    let obs = Tensor::rand([envs as i64, d.obs as i64], (Kind::Float, Device::Cpu));
    let critic = Tensor::rand([envs as i64, d.critic_obs as i64], (Kind::Float, Device::Cpu));
    let zeros = vec![0.0; envs];
    let outcome = StepOutcome { rewards: &zeros, dones: &zeros, timeouts: &zeros, timeout_critic_obs: &[] };
    mixed.record(&values_of(&obs), &values_of(&critic), &net.act_policy(&obs), &outcome).unwrap();
    let err = mixed.record(&values_of(&obs), &values_of(&critic), &net.act(&obs, &critic), &outcome).unwrap_err();
    assert!(err.to_string().contains("critic values given"), "{err}");
}

fn all_weights(ppo: &Ppo<BackboneActorCritic>) -> lpnav_model::StateDict {
    let mut state = ppo.model().state_dict().unwrap();
    state.extend_prefixed("optimizer.", ppo.optimizer().state_dict().unwrap());
    state
}

#[test]
fn updates_are_deterministic_for_a_seed_and_data() {
    let _serial = serial();
    let data_net = small_backbone(5);
    let chunks = [backbone_chunk(&data_net, "a", 4, 24, 1), backbone_chunk(&data_net, "b", 6, 24, 2)];
    let run = || {
        let mut ppo = Ppo::new(small_backbone(0), PpoConfig::default()).unwrap();
        let mut stats = Vec::new();
        for _ in 0..2 {
            stats.push(ppo.train_on_chunks(&chunks).unwrap().0);
        }
        (all_weights(&ppo), stats)
    };
    let (weights_a, stats_a) = run();
    let (weights_b, stats_b) = run();
    assert!(weights_a == weights_b, "same seed and data must give bit-identical weights");
    assert_eq!(stats_a[1].policy_loss, stats_b[1].policy_loss);
    assert_eq!(stats_a[1].learning_rate, stats_b[1].learning_rate);
    // And the update did change the weights.
    let untouched = small_backbone(0).state_dict().unwrap();
    assert!(untouched != ppo_model_state(&weights_a));
}

fn ppo_model_state(all: &lpnav_model::StateDict) -> lpnav_model::StateDict {
    let mut model = lpnav_model::StateDict::new();
    for (name, t) in all.iter().filter(|(n, _)| !n.starts_with("optimizer.")) {
        model.insert(name.clone(), t.clone());
    }
    model
}

#[test]
fn resuming_from_a_checkpoint_equals_running_on() {
    let _serial = serial();
    let data_net = small_backbone(5);
    let first = [backbone_chunk(&data_net, "a", 8, 24, 1)];
    let second = [backbone_chunk(&data_net, "a", 8, 24, 2)];
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ppo.safetensors");

    let mut uninterrupted = Ppo::new(small_backbone(0), PpoConfig::default()).unwrap();
    uninterrupted.train_on_chunks(&first).unwrap();
    uninterrupted.save_checkpoint(&path).unwrap();
    uninterrupted.train_on_chunks(&second).unwrap();

    let mut resumed = Ppo::new(small_backbone(99), PpoConfig::default()).unwrap();
    resumed.load_checkpoint(&path).unwrap();
    assert_eq!(resumed.version(), 1);
    assert_eq!(resumed.optimizer().steps(), 20);
    resumed.train_on_chunks(&second).unwrap();

    assert_eq!(resumed.learning_rate(), uninterrupted.learning_rate());
    assert!(all_weights(&resumed) == all_weights(&uninterrupted), "resume must continue bit for bit");

    // A checkpoint of another network shape is refused and changes nothing.
    setup(0);
    let wide = BackboneConfig { obs_layout: "backbone:test".into(), ..Default::default() };
    let mut other = Ppo::new(BackboneActorCritic::new(wide, Device::Cpu).unwrap(), PpoConfig::default()).unwrap();
    let before = all_weights(&other);
    let err = other.load_checkpoint(&path).unwrap_err();
    assert!(err.to_string().contains("ppo.safetensors"), "{err}");
    assert!(before == all_weights(&other));
    assert_eq!(other.version(), 0);
}

#[test]
fn policy_lag_and_weights_broadcast_follow_the_version() {
    let _serial = serial();
    let net = small_backbone(0);
    let mut ppo = Ppo::new(net, PpoConfig::default()).unwrap();
    let stale = backbone_chunk(ppo.model(), "a", 2, 24, 1);
    ppo.train_on_chunks(std::slice::from_ref(&stale)).unwrap();
    ppo.train_on_chunks(std::slice::from_ref(&stale)).unwrap();
    let (stats, batch) = ppo.train_on_chunks(std::slice::from_ref(&stale)).unwrap();
    assert!(batch.policy_lag.iter().all(|&lag| lag == 2), "chunk of version 0 trained at version 2");
    assert_eq!(stats.version, 3);
    let update = ppo.model().to_weights_update("backbone", ppo.version()).unwrap();
    assert_eq!(update.version, 3);
    assert!(stats.samples_per_second > 0.0 && stats.explained_variance.is_finite());
}

/// A mirror for any dims: neighbours swap with a sign flip, an odd last
/// value maps onto itself.
fn pair_swap(n: usize) -> (Vec<usize>, Vec<f32>) {
    let source = (0..n).map(|i| if i % 2 == 0 { if i + 1 < n { i + 1 } else { i } } else { i - 1 }).collect();
    let sign = (0..n).map(|i| if i % 2 == 0 && i + 1 == n { 1.0 } else { -1.0 }).collect();
    (source, sign)
}

#[test]
fn mirror_tables_are_checked_and_an_augmented_batch_holds_each_sample_and_its_exact_mirror() {
    let _serial = serial();
    let net = small_backbone(21);
    let d = net.dims();
    let (o, c, a) = (pair_swap(d.obs), pair_swap(d.critic_obs), pair_swap(d.action));
    let table = |t: &(Vec<usize>, Vec<f32>)| (t.0.clone(), t.1.clone());
    let mirror = |o: &(Vec<usize>, Vec<f32>), c: &(Vec<usize>, Vec<f32>), a: &(Vec<usize>, Vec<f32>)| {
        Mirror::new((&o.0, &o.1), (&c.0, &c.1), (&a.0, &a.1), d)
    };
    // Refusals name the table and the value.
    let short = (o.0[..d.obs - 1].to_vec(), o.1[..d.obs - 1].to_vec());
    let err = mirror(&short, &c, &a).unwrap_err().to_string();
    assert!(err.contains("of the observations") && err.contains(&format!("for {} values", d.obs)), "{err}");
    let mut not_inverse = table(&a);
    not_inverse.0[0] = 2;
    let err = mirror(&o, &c, &not_inverse).unwrap_err().to_string();
    assert!(err.contains("of the actions: value 0 (source 2"), "{err}");
    let mut scaled = table(&c);
    scaled.1[3] = 0.5;
    assert!(mirror(&o, &scaled, &a).unwrap_err().to_string().contains("of the critic observations: value 2 (source 3, sign -1)"));

    // Augmentation asked for without tables: refused before training.
    let config = PpoConfig { steps_per_env: 6, symmetry_augmentation: true, ..Default::default() };
    let mut ppo = Ppo::new(net, config).unwrap();
    assert!(ppo.check_ready().unwrap_err().to_string().contains("no mirror tables"));
    ppo.set_mirror(mirror(&o, &c, &a).unwrap()).unwrap();
    ppo.check_ready().unwrap();

    let chunk = backbone_chunk(ppo.model(), "a", 5, 6, 22);
    let batch = ppo.prepare_batch(&[chunk]).unwrap();
    let m = ppo.mirror().unwrap();
    let twice = m.augment(&batch);
    assert_eq!((twice.len(), twice.num_envs, twice.policy_lag.len()), (2 * batch.len(), 10, 2 * batch.len()));
    let n = batch.len() as i64;
    let second = |t: &Tensor| values_of(&t.narrow(0, n, n));
    assert!(close(&second(&twice.obs), &values_of(&m.mirror_obs(&batch.obs))));
    assert!(close(&second(&twice.actions), &values_of(&m.mirror_actions(&batch.actions))));
    assert!(close(&second(&twice.advantages), &values_of(&batch.advantages)));
    // The repeated behaviour log-probability is exact: the mirrored action
    // under the mirrored behaviour Gaussian.
    let log_std = twice.old_stds.narrow(0, n, n).log();
    let mirrored_log_prob =
        lpnav_model::policy::gaussian_log_prob(&twice.actions.narrow(0, n, n), &twice.old_means.narrow(0, n, n), &log_std);
    let (got, want) = (values_of(&mirrored_log_prob), values_of(&batch.old_log_probs));
    assert!(got.iter().zip(&want).all(|(g, w)| (g - w).abs() < 1e-4), "{got:?} vs {want:?}");
    // And the update runs on both halves: statistics over the fresh samples.
    let stats = ppo.update(&batch);
    assert_eq!(stats.batch_size, batch.len());
    assert!(stats.policy_loss.is_finite() && stats.mini_batch_steps == 20);
}

/// A bandit whose reward is left-right symmetric (obs x -> -x, action a ->
/// -a: the best action is 0.6 sign(x)), sampled only on the right
/// (x in 0.3..1). Trained on the mirror images too, the policy learns the
/// left half it never visits; without them it answers the left like the
/// right.
#[test]
fn symmetry_augmentation_learns_the_mirror_half_of_a_task_from_one_half() {
    let _serial = serial();
    let train = |augment: bool| -> f32 {
        let net = tiny_mlp(5);
        let config = PpoConfig { steps_per_env: 8, symmetry_augmentation: augment, ..Default::default() };
        let mut ppo = Ppo::new(net, config).unwrap();
        let flip = (vec![0usize], vec![-1.0f32]);
        ppo.set_mirror(Mirror::new((&flip.0, &flip.1), (&flip.0, &flip.1), (&flip.0, &flip.1), ppo.model().dims()).unwrap())
            .unwrap();
        for _ in 0..60 {
            let (envs, steps) = (64usize, 8usize);
            let mut recorder = ChunkRecorder::new("half", ppo.version(), envs, steps, ppo.model().dims());
            for _ in 0..steps {
                let x = Tensor::rand([envs as i64, 1], (Kind::Float, Device::Cpu)) * 0.7 + 0.3;
                let act = ppo.model().act(&x, &x);
                let rewards = values_of(&-(&act.action - 0.6).square().squeeze_dim(1));
                let ones = vec![1.0; envs];
                let outcome =
                    StepOutcome { rewards: &rewards, dones: &ones, timeouts: &vec![0.0; envs], timeout_critic_obs: &[] };
                recorder.record(&values_of(&x), &values_of(&x), &act, &outcome).unwrap();
            }
            let std = values_of(&ppo.model().action_std());
            let chunk = recorder.finish(&std, &vec![0.0; envs]).unwrap();
            ppo.train_on_chunks(&[chunk]).unwrap();
        }
        let left = Tensor::from_slice(&[-0.8f32, -0.6, -0.4]).reshape([3, 1]);
        let mean = values_of(&tch::no_grad(|| ppo.model().action_mean(&left)));
        mean.iter().map(|m| (m + 0.6).abs()).fold(0.0, f32::max)
    };
    let (with, without) = (train(true), train(false));
    eprintln!("largest error on the unseen left half: {with:.3} augmented, {without:.3} not");
    assert!(with < 0.2, "augmented: the left half's action is off by {with}");
    assert!(without > 0.5, "without the mirror images the left half is not learned: off by {without}");
}

/// On-policy batches take the update's starting point from the actors'
/// own behaviour means (no forward pass of the whole batch): the update
/// is the one the forward pass gives, to float rounding.
#[test]
fn an_on_policy_batch_starts_its_kl_from_the_behaviour_means_and_trains_the_same() {
    let _serial = serial();
    let config = PpoConfig { update_normalizers: false, ..Default::default() };
    // One network and one rollout for both runs: other tests draw from
    // libtorch's global generator meanwhile.
    let start = small_backbone(3);
    let weights = start.state_dict().unwrap();
    let chunk = backbone_chunk(&start, "a", 8, 24, 4);
    let run = |shortcut: bool| {
        let mut net = small_backbone(3);
        net.load_state_dict(&weights).unwrap();
        let mut ppo = Ppo::new(net, config.clone()).unwrap();
        let mut batch = ppo.prepare_batch(std::slice::from_ref(&chunk)).unwrap();
        assert!(batch.behaviour_is_current, "lag 0, no normaliser folded: the behaviour is the current policy");
        batch.behaviour_is_current = shortcut;
        let stats = ppo.update(&batch);
        (ppo.model().state_dict().unwrap(), stats)
    };
    let ((fast, fast_stats), (full, full_stats)) = (run(true), run(false));
    let mut largest = 0.0f32;
    for (name, t) in full.iter() {
        let (a, b) = (t.to_f32_vec(), fast.get(name).expect("same names").to_f32_vec());
        largest = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(largest, f32::max);
    }
    assert!(largest < 1e-5, "weights differ by {largest}");
    assert!((fast_stats.kl_update - full_stats.kl_update).abs() < 1e-6, "{} vs {}", fast_stats.kl_update, full_stats.kl_update);
    assert_eq!(fast_stats.mini_batch_steps, full_stats.mini_batch_steps);

    // Not when the samples lag or the normalisers moved since they were taken.
    let mut ppo = Ppo::new(small_backbone(3), config.clone()).unwrap();
    let old = backbone_chunk(ppo.model(), "a", 8, 24, 4);
    let batch = ppo.prepare_batch(std::slice::from_ref(&old)).unwrap();
    ppo.update(&batch);
    assert!(!ppo.prepare_batch(&[old]).unwrap().behaviour_is_current, "lag 1");
    let mut folding = Ppo::new(small_backbone(3), PpoConfig::default()).unwrap();
    let chunk = backbone_chunk(folding.model(), "a", 8, 24, 4);
    assert!(!folding.prepare_batch(&[chunk]).unwrap().behaviour_is_current, "normalisers folded before the update");
}
