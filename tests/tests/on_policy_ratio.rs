//! A chunk recorded the way an actor records it, re-evaluated by the
//! learner with the same weights, has PPO ratio 1 everywhere: what makes
//! the clip fraction and KL of a lag-0 update meaningful.
use lpnav_model::{ActorCritic, BackboneActorCritic, BackboneConfig, NamedState, PolicyDims};
use lpnav_ppo::{ChunkRecorder, Ppo, PpoConfig, StepOutcome};
use lpnav_sim::env::{EnvConfig, VecEnv};
use tch::{Device, Tensor};

#[test]
fn recorded_chunk_has_unit_ratio_under_the_same_weights() {
    tch::manual_seed(0);
    let base = lpnav_sim::scene::load_training_model(16, &std::env::temp_dir().join("lpnav-test-cache")).unwrap();
    let mut envs = VecEnv::new(&base, &EnvConfig::default(), 4).unwrap();
    let (n, od, cd) = (envs.len(), envs.obs_dim, envs.critic_dim);
    let cfg = BackboneConfig {
        obs_layout: lpnav_model::backbone_layout_fingerprint(
            &lpnav_sim::obs::backbone_actor().fingerprint(),
            &lpnav_sim::obs::backbone_critic().fingerprint(),
        ),
        ..Default::default()
    };
    let mut learner = BackboneActorCritic::new(cfg.clone(), Device::Cpu).unwrap();
    // Warm the normaliser on real observations first, as after some training.
    let o = Tensor::from_slice(&envs.obs).reshape([n as i64, od as i64]);
    let c = Tensor::from_slice(&envs.critic_obs).reshape([n as i64, cd as i64]);
    learner.update_normalizers(&o, &c).unwrap();
    let mut actor = BackboneActorCritic::new(cfg, Device::Cpu).unwrap();
    actor.load_weights_update(&learner.to_weights_update("backbone", 1).unwrap()).unwrap();
    let mut rec = ChunkRecorder::new("a", 1, n, 24, PolicyDims { obs: od, critic_obs: cd, action: 29 });
    for _ in 0..24 {
        let (obs, critic) = (envs.obs.clone(), envs.critic_obs.clone());
        let act = actor.act(
            &Tensor::from_slice(&obs).reshape([n as i64, od as i64]),
            &Tensor::from_slice(&critic).reshape([n as i64, cd as i64]),
        );
        envs.step(&lpnav_model::to_f32_vec(&act.action).unwrap()).unwrap();
        let f = |v: &[bool]| v.iter().map(|&b| b as u8 as f32).collect::<Vec<_>>();
        let timeout_critic: Vec<f32> = (0..n).filter(|&i| envs.timeouts[i]).flat_map(|i| envs.envs[i].terminal_critic_obs.clone()).collect();
        let (d, t) = (f(&envs.dones), f(&envs.timeouts));
        rec.record(&obs, &critic, &act, &StepOutcome { rewards: &envs.rewards, dones: &d, timeouts: &t, timeout_critic_obs: &timeout_critic }).unwrap();
    }
    let chunk = rec.finish(&lpnav_model::to_f32_vec(&actor.action_std()).unwrap(), &envs.critic_obs).unwrap();
    let mut ppo = Ppo::new(learner, PpoConfig { update_normalizers: false, ..Default::default() }).unwrap();
    let batch = ppo.prepare_batch(&[chunk]).unwrap();
    let eval = ppo.model().evaluate(&batch.obs, &batch.critic_obs, &batch.actions);
    let diff = (&eval.log_prob - &batch.old_log_probs).abs().max().double_value(&[]);
    assert!(diff < 1e-3, "ratio != 1 at lag 0: max |log ratio| = {diff}");
    // The update's own diagnostics say the same: no KL before the first step,
    // then one reading per epoch, explained by dimension and by part.
    let stats = ppo.update(&batch);
    assert!(stats.kl_before_update.abs() < 1e-6, "KL before any step = {}", stats.kl_before_update);
    assert_eq!(stats.kl_after_epoch.len(), ppo.config().num_epochs);
    assert!(stats.kl_after_epoch.iter().all(|k| k.is_finite() && *k >= -1e-9), "{:?}", stats.kl_after_epoch);
    assert!(*stats.kl_after_epoch.last().unwrap() > stats.kl_before_update, "the update moved the policy");
    assert!(stats.kl_top_dim < 29 && (0.0..=1.0).contains(&stats.kl_top_dim_share), "{stats:?}");
    assert!((0.0..=1.0 + 1e-9).contains(&stats.kl_mean_share), "{stats:?}");
    assert!(stats.advantage_std > 0.0 && stats.return_std > 0.0 && stats.value_std.is_finite(), "{stats:?}");
}
