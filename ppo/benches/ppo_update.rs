//! PPO update throughput: batch 4096 (16 steps x 256 envs, two chunks),
//! 5 epochs x 4 mini-batches, Adam, grad-norm clip 1.0, at 1 and 2 threads,
//! for the plain MLP of the baseline (300 -> (512, 256, 128) -> 29, critic
//! of the same shape) and for the backbone (289/371 inputs, CNN ray
//! encoders). Prints a markdown table beside the figures of
//! `shared/reference/baselines.md`.
//!
//! `cargo bench -p lpnav-ppo --bench ppo_update` (`LPNAV_BENCH_REPS=n` sets
//! the timed updates per row, default 5; `LPNAV_BENCH_ROWS=backbone|mlp` and
//! `LPNAV_BENCH_THREADS=n` keep only matching rows, e.g. under `perf`).
//! Rows are interleaved, one update each per round, so machine noise spreads
//! over all rows alike.
use lpnav_model::{ActorCritic, BackboneActorCritic, BackboneConfig, MlpActorCritic, MlpActorCriticConfig};
use lpnav_ppo::{ChunkRecorder, Ppo, PpoConfig, RolloutBatch, StepOutcome};
use lpnav_proto::messages::TrajectoryChunk;
use tch::{Device, Kind, Tensor};

const STEPS: usize = 16;
const ENVS_PER_CHUNK: usize = 128;
const CHUNKS: usize = 2;

/// Random observations (rays part in [0, 1] for the backbone) and the
/// network's own actions, recorded into chunks.
fn synthetic_chunks<M: ActorCritic>(net: &M, ray_span: Option<(usize, usize)>) -> Vec<TrajectoryChunk> {
    let d = net.dims();
    let n = ENVS_PER_CHUNK as i64;
    (0..CHUNKS)
        .map(|c| {
            let mut recorder = ChunkRecorder::new(&format!("bench-{c}"), 0, ENVS_PER_CHUNK, STEPS, d);
            for t in 0..STEPS {
                let mut obs = Tensor::randn([n, d.obs as i64], (Kind::Float, Device::Cpu));
                if let Some((start, len)) = ray_span {
                    let rays = Tensor::rand([n, len as i64], (Kind::Float, Device::Cpu));
                    obs = Tensor::cat(&[obs.narrow(1, 0, start as i64), rays], 1);
                }
                let extra = d.critic_obs as i64 - d.obs as i64;
                let critic = if extra > 0 {
                    Tensor::cat(&[obs.shallow_clone(), Tensor::randn([n, extra], (Kind::Float, Device::Cpu))], 1)
                } else {
                    Tensor::randn([n, d.critic_obs as i64], (Kind::Float, Device::Cpu))
                };
                let act = net.act(&obs, &critic);
                let rewards = lpnav_model::to_f32_vec(&Tensor::randn([n], (Kind::Float, Device::Cpu))).unwrap();
                let dones: Vec<f32> = (0..ENVS_PER_CHUNK).map(|e| ((t * 31 + e) % 50 == 0) as u8 as f32).collect();
                let zeros = vec![0.0; ENVS_PER_CHUNK];
                let outcome =
                    StepOutcome { rewards: &rewards, dones: &dones, timeouts: &zeros, timeout_critic_obs: &[] };
                let obs_v = lpnav_model::to_f32_vec(&obs).unwrap();
                let critic_v = lpnav_model::to_f32_vec(&critic).unwrap();
                recorder.record(&obs_v, &critic_v, &act, &outcome).unwrap();
            }
            let std = lpnav_model::to_f32_vec(&net.action_std()).unwrap();
            recorder.finish(&std, &vec![0.0; ENVS_PER_CHUNK * d.critic_obs]).unwrap()
        })
        .collect()
}

trait Row {
    fn update(&mut self) -> f64;
}

struct Bench<M: ActorCritic> {
    ppo: Ppo<M>,
    batch: RolloutBatch,
}

impl<M: ActorCritic> Row for Bench<M> {
    fn update(&mut self) -> f64 {
        let stats = self.ppo.update(&self.batch);
        assert!(stats.policy_loss.is_finite());
        stats.seconds
    }
}

/// One row of the table: a network at a thread count, with the baseline's figures.
struct Setting {
    label: &'static str,
    threads: usize,
    baseline_tch: &'static str,
    baseline_torch: &'static str,
    row: Box<dyn Row>,
}

fn config() -> PpoConfig {
    PpoConfig { steps_per_env: STEPS, num_epochs: 5, num_mini_batches: 4, max_grad_norm: 1.0, ..Default::default() }
}

fn mlp_row() -> Box<dyn Row> {
    tch::manual_seed(0);
    let net = MlpActorCritic::new(MlpActorCriticConfig::default(), Device::Cpu).unwrap();
    let chunks = synthetic_chunks(&net, None);
    let mut ppo = Ppo::new(net, config()).unwrap();
    let batch = ppo.prepare_batch(&chunks).unwrap();
    Box::new(Bench { ppo, batch })
}

fn backbone_row() -> Box<dyn Row> {
    tch::manual_seed(0);
    let net = BackboneActorCritic::new(BackboneConfig::default(), Device::Cpu).unwrap();
    let c = net.config().clone();
    let chunks = synthetic_chunks(&net, Some((c.proprio_dim, c.rays.dim())));
    let mut ppo = Ppo::new(net, config()).unwrap();
    let batch = ppo.prepare_batch(&chunks).unwrap();
    Box::new(Bench { ppo, batch })
}

fn main() {
    // The first thing a learner does; see its doc for why.
    lpnav_ppo::enable_flush_to_zero();
    let reps: usize = std::env::var("LPNAV_BENCH_REPS").ok().and_then(|v| v.parse().ok()).unwrap_or(5).max(1);
    let batch = STEPS * ENVS_PER_CHUNK * CHUNKS;
    let epochs = config().num_epochs;

    lpnav_ppo::set_threads(1).unwrap();
    let mlp = "MLP 300->(512,256,128)->29";
    let backbone = "backbone 289/371, CNN rays";
    let rows = [
        Setting { label: mlp, threads: 1, baseline_tch: "22.9k", baseline_torch: "21.9k", row: mlp_row() },
        Setting { label: mlp, threads: 2, baseline_tch: "37k-44k", baseline_torch: "34k-37k", row: mlp_row() },
        Setting { label: backbone, threads: 1, baseline_tch: "-", baseline_torch: "-", row: backbone_row() },
        Setting { label: backbone, threads: 2, baseline_tch: "-", baseline_torch: "-", row: backbone_row() },
    ];
    // LPNAV_BENCH_ROWS=backbone (or mlp) keeps the rows whose label starts
    // with it and LPNAV_BENCH_THREADS=n those at n threads, e.g. to profile
    // one setting.
    let label_filter = std::env::var("LPNAV_BENCH_ROWS").unwrap_or_default().to_lowercase();
    let threads_filter: Option<usize> = std::env::var("LPNAV_BENCH_THREADS").ok().and_then(|v| v.parse().ok());
    let mut rows: Vec<Setting> = rows
        .into_iter()
        .filter(|s| s.label.to_lowercase().starts_with(&label_filter))
        .filter(|s| threads_filter.is_none_or(|n| n == s.threads))
        .collect();
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); rows.len()];
    for round in 0..=reps {
        for (i, setting) in rows.iter_mut().enumerate() {
            lpnav_ppo::set_threads(setting.threads).unwrap();
            let seconds = setting.row.update();
            if round > 0 {
                times[i].push(seconds); // round 0 warms up allocators and thread pools
            }
        }
    }

    println!("PPO update, batch {batch}, {epochs} epochs x 4 mini-batches, Adam, grad clip 1.0, f32 CPU, {reps} timed updates per row");
    println!("(samples/s = batch x epochs / update wall time; median, with min-max over the timed updates)\n");
    println!("| network | threads | lpnav tch samples/s | update ms | baseline tch | baseline PyTorch |");
    println!("|---|---|---|---|---|---|");
    for (setting, t) in rows.iter().zip(&mut times) {
        let Setting { label, threads, baseline_tch, baseline_torch, .. } = setting;
        t.sort_by(f64::total_cmp);
        let rate = |s: f64| (batch * epochs) as f64 / s;
        let median = t[t.len() / 2];
        println!(
            "| {label} | {threads} | {:.1}k ({:.1}k-{:.1}k) | {:.0} | {baseline_tch} | {baseline_torch} |",
            rate(median) / 1e3,
            rate(t[t.len() - 1]) / 1e3,
            rate(t[0]) / 1e3,
            median * 1e3
        );
    }
}
