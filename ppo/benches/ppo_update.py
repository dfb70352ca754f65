"""PPO update throughput in PyTorch: the PyTorch side of
`scripts/bench_pytorch.sh`, a port of `ppo/benches/ppo_update.rs`.

The same update as lpnav's `Ppo::update` (ppo/src/ppo.rs) on the same
networks (model/src/mlp_policy.rs, model/src/backbone.rs, model/src/layers.rs),
written from that Rust code op for op where PyTorch offers the same op:

- batch 4096 = 16 steps x 128 envs x 2 chunks; 5 epochs x 4 shuffled
  mini-batches of 1024; clipped surrogate (eps 0.2), clipped value loss
  (rsl_rl form, coefficient 1), entropy bonus 0.01, per-mini-batch advantage
  standardisation, KL-adaptive learning rate (analytic Gaussian KL before the
  step, target 0.01, factor 1.5, clamp [1e-5, 1e-2]), Adam (0.9, 0.999, 1e-8),
  global grad-norm clip 1.0 with the step skipped on a non-finite norm, and
  the same per-mini-batch statistics read back to the host;
- the networks' own normalisers (clip((x - mean) / (sqrt(var) + 1e-2), +-10),
  statistics folded in from the batch before it is trained on), ELU after
  every hidden layer, the shared-weight ray CNN (8x8 -> 8 x 6x6 -> 16 x 4x4
  -> 256 -> 32 per group, ELU) for the backbone;
- synthetic data as the Rust bench: random observations (rays in [0, 1]),
  the network's own sampled actions, log-probs and values, randn rewards, the
  same dones pattern, no time-outs, values and GAE (gamma 0.99, lambda 0.95)
  recomputed by the critic after the normaliser update;
- flush-to-zero on before any tensor work, rows interleaved one update each
  per round, round 0 untimed, median (sort, element n/2) with min-max.

Where it differs (stock PyTorch in place of lpnav's own code; see
BENCHMARKS.md): by default ELU out of place and concatenated MLP inputs, as
PyTorch code is usually written, where lpnav computes ELU in place and the
first MLP layer per input part (LPNAV_PY_LAYERS=lpnav does the same here);
torch.optim.Adam (its default single-tensor CPU path) and
torch.nn.utils.clip_grad_norm_ instead of lpnav's fused clip + Adam + zero
pass (model/src/optim.rs; LPNAV_PY_OPTIM=fused runs torch.optim.Adam with
fused=True, PyTorch's own fused CPU kernel, for comparison);
optimizer.zero_grad() sets gradients to None (PyTorch's default) where
lpnav's step leaves them at zero; torch.randperm shuffles instead of lpnav's
SplitMix64 Fisher-Yates (another permutation, same cost class); the Adam
update walks parameters in module order, lpnav in name order. Weights are
initialised like tch's defaults, from PyTorch's generator (other draws).

Usage: `.deps/pytorch-bench/venv/bin/python ppo/benches/ppo_update.py`
(LPNAV_BENCH_REPS=n sets the timed updates per row, default 5;
LPNAV_PY_OPTIM=torch|fused picks the optimiser, default torch;
LPNAV_PY_LAYERS=stock|lpnav picks the layer form, default stock: see LAYERS
below). Prints a
markdown table and one tab-separated `ROW` line per row for the script.
"""

import math
import os
import sys
import time
import warnings

# torch warns at import when numpy is absent; the bench needs no numpy.
warnings.filterwarnings("ignore", message="Failed to initialize NumPy")
import torch  # noqa: E402
from torch import nn  # noqa: E402

STEPS = 16
ENVS_PER_CHUNK = 128
CHUNKS = 2
HALF_LN_TWO_PI = 0.9189385332046728

# PpoConfig::default() with the bench's overrides (steps_per_env 16, 5 epochs,
# 4 mini-batches, grad clip 1.0).
CLIP = 0.2
ENTROPY_COEF = 0.01
GAMMA = 0.99
LAM = 0.95
LEARNING_RATE = 1e-3
DESIRED_KL = 0.01
LR_FACTOR = 1.5
MIN_LR = 1e-5
MAX_LR = 1e-2
NUM_EPOCHS = 5
NUM_MINI_BATCHES = 4
VALUE_LOSS_COEF = 1.0
MAX_GRAD_NORM = 1.0
VALUE_BATCH_ROWS = 16384


def init_like_tch(module):
    """tch 0.27's defaults (nn::linear, nn::conv2d): weights Kaiming-uniform
    with the ReLU gain over fan-in (bound sqrt(6 / fan_in)); linear biases
    uniform +-1/sqrt(fan_in), convolution biases 0. (PyTorch's own default
    weight bound is 1/sqrt(fan_in).)"""
    for m in module.modules():
        if isinstance(m, (nn.Linear, nn.Conv2d)):
            nn.init.kaiming_uniform_(m.weight, mode="fan_in", nonlinearity="relu")
            if isinstance(m, nn.Conv2d):
                nn.init.zeros_(m.bias)
            else:
                bound = 1.0 / math.sqrt(m.weight.shape[1])
                nn.init.uniform_(m.bias, -bound, bound)
    return module


class ObsNormalizer:
    """model/src/normalizer.rs: running population mean/variance in f64,
    applied in f32 as clip((x - mean) / (sqrt(var) + eps))."""

    def __init__(self, dim, epsilon=1e-2, clip=10.0):
        self.epsilon, self.clip = epsilon, clip
        self.mean = torch.zeros(dim, dtype=torch.float64)
        self.var = torch.ones(dim, dtype=torch.float64)
        self.count = 0.0
        self._refresh()

    def _refresh(self):
        self.mean_tensor = self.mean.float()
        self.denominator_tensor = self.var.float().sqrt() + self.epsilon

    @torch.no_grad()
    def update(self, batch, block_rows=8192):
        for start in range(0, batch.shape[0], block_rows):
            block = batch[start:start + block_rows].double()
            block_mean = block.mean(0)
            block_var = (block - block_mean).square().mean(0)
            nb = float(block.shape[0])
            if self.count <= 0.0:
                self.mean, self.var, self.count = block_mean, block_var, nb
            else:  # Chan et al.'s exact merge
                na = self.count
                n = na + nb
                delta = block_mean - self.mean
                m2 = self.var * na + block_var * nb + delta * delta * na * nb / n
                self.mean = self.mean + delta * nb / n
                self.var = m2 / n
                self.count = n
        self._refresh()

    def normalize(self, x):
        return ((x - self.mean_tensor) / self.denominator_tensor).clamp(-self.clip, self.clip)


# LPNAV_PY_LAYERS=stock (default): ELU out of place and a concatenated MLP
# input, as PyTorch code is usually written (rsl_rl's nn.ELU()). =lpnav: the
# two layer-level choices lpnav makes (model/src/layers.rs), in PyTorch: ELU
# in place (its backward then reads the saved result instead of evaluating
# exp again) and the first MLP layer applied per input part, so no input
# gradient is computed for the data columns.
LAYERS = os.environ.get("LPNAV_PY_LAYERS", "stock")
if LAYERS not in ("stock", "lpnav"):
    sys.exit(f"LPNAV_PY_LAYERS={LAYERS}: expected stock or lpnav")


def elu(x):
    return nn.functional.elu(x, inplace=LAYERS == "lpnav")


class Mlp(nn.Module):
    """model/src/layers.rs `Mlp`: ELU after every layer."""

    def __init__(self, input_dim, hidden):
        super().__init__()
        dims = [input_dim, *hidden]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims, dims[1:]))
        self.output_dim = dims[-1]

    def forward(self, x):
        for layer in self.layers:
            x = elu(layer(x))
        return x

    def forward_concat(self, parts):
        """`forward(torch.cat(parts, 1))`; per part under LPNAV_PY_LAYERS=lpnav."""
        if LAYERS == "stock":
            return self.forward(torch.cat(parts, 1))
        first, offset, y = self.layers[0], 0, None
        for part in parts:
            columns = first.weight.narrow(1, offset, part.shape[1]).t()
            offset += part.shape[1]
            y = torch.addmm(first.bias, part, columns) if y is None else y.addmm_(part, columns)
        x = elu(y)
        for layer in self.layers[1:]:
            x = elu(layer(x))
        return x


class RayEncoder(nn.Module):
    """model/src/layers.rs `RayEncoder` with its default config: one CNN over
    every 8x8 group (shared weights), conv 1->8 k3, conv 8->16 k3 (stride 1,
    no padding), ELU each, flatten, linear 256 -> 32, ELU."""

    def __init__(self, groups=3, rows=8, cols=8, channels=(8, 16), kernel=3, feature_dim=32):
        super().__init__()
        self.groups, self.rows, self.cols = groups, rows, cols
        convs, c_in = [], 1
        for c_out in channels:
            convs.append(nn.Conv2d(c_in, c_out, kernel, stride=1, padding=0))
            c_in = c_out
            rows, cols = rows - kernel + 1, cols - kernel + 1
        self.convs = nn.ModuleList(convs)
        self.project = nn.Linear(rows * cols * c_in, feature_dim)
        self.output_dim = groups * feature_dim

    def forward(self, rays):
        batch = rays.shape[0]
        x = rays.reshape(batch * self.groups, 1, self.rows, self.cols)
        for conv in self.convs:
            x = elu(conv(x))
        features = elu(self.project(x.flatten(1, -1)))
        return features.reshape(batch, self.output_dim)


class ActorCritic(nn.Module):
    """model/src/policy.rs `ActorCritic`: Gaussian policy with a learned,
    state-independent log-std, written once over action_mean / value."""

    def evaluate(self, obs, critic_obs, actions):
        mean = self.action_mean(obs)
        log_std = self.log_std
        log_prob = gaussian_log_prob(actions, mean, log_std)
        entropy = gaussian_entropy(log_std, mean.shape[0])
        value = self.value(critic_obs)
        return log_prob, entropy, value, mean, log_std.exp()

    @torch.no_grad()
    def act(self, obs, critic_obs):
        mean = self.action_mean(obs)
        log_std = self.log_std
        action = mean + torch.randn_like(mean) * log_std.exp()
        return action, gaussian_log_prob(action, mean, log_std), mean, self.value(critic_obs)


class MlpActorCritic(ActorCritic):
    """model/src/mlp_policy.rs: 300 -> (512, 256, 128) -> 29, critic alike."""

    def __init__(self, obs_dim=300, critic_obs_dim=300, action_dim=29, hidden=(512, 256, 128), init_std=1.0):
        super().__init__()
        self.obs_dim, self.critic_obs_dim, self.action_dim = obs_dim, critic_obs_dim, action_dim
        self.actor_mlp = Mlp(obs_dim, hidden)
        self.actor_mean = nn.Linear(self.actor_mlp.output_dim, action_dim)
        self.log_std = nn.Parameter(torch.full((action_dim,), math.log(init_std)))
        self.critic_mlp = Mlp(critic_obs_dim, hidden)
        self.critic_value = nn.Linear(self.critic_mlp.output_dim, 1)
        self.actor_norm = ObsNormalizer(obs_dim)
        self.critic_norm = ObsNormalizer(critic_obs_dim)

    def action_mean(self, obs):
        return self.actor_mean(self.actor_mlp(self.actor_norm.normalize(obs)))

    def value(self, critic_obs):
        return self.critic_value(self.critic_mlp(self.critic_norm.normalize(critic_obs))).squeeze(-1)

    def update_normalizers(self, obs, critic_obs):
        self.actor_norm.update(obs)
        self.critic_norm.update(critic_obs)


class BackboneActorCritic(ActorCritic):
    """model/src/backbone.rs: actor obs 289 = proprio 97 | rays 3x8x8, critic
    obs 371 = that | privileged 82; rays through each side's own encoder,
    the rest normalised, then (512, 256, 128) ELU."""

    def __init__(self, proprio=97, groups=3, privileged=82, action_dim=29, hidden=(512, 256, 128), init_std=1.0):
        super().__init__()
        self.proprio, self.ray_dim, self.privileged = proprio, groups * 64, privileged
        self.obs_dim = proprio + self.ray_dim
        self.critic_obs_dim = self.obs_dim + privileged
        self.action_dim = action_dim
        self.actor_encoder = RayEncoder(groups)
        self.actor_mlp = Mlp(proprio + self.actor_encoder.output_dim, hidden)
        self.actor_mean = nn.Linear(self.actor_mlp.output_dim, action_dim)
        self.log_std = nn.Parameter(torch.full((action_dim,), math.log(init_std)))
        self.critic_encoder = RayEncoder(groups)
        self.critic_mlp = Mlp(proprio + privileged + self.critic_encoder.output_dim, hidden)
        self.critic_value = nn.Linear(self.critic_mlp.output_dim, 1)
        self.actor_norm = ObsNormalizer(proprio)
        self.critic_norm = ObsNormalizer(proprio + privileged)

    def critic_plain_part(self, critic_obs):
        return torch.cat([critic_obs.narrow(1, 0, self.proprio),
                          critic_obs.narrow(1, self.obs_dim, self.privileged)], 1)

    def action_mean(self, obs):
        proprio = self.actor_norm.normalize(obs.narrow(1, 0, self.proprio))
        rays = self.actor_encoder(obs.narrow(1, self.proprio, self.ray_dim))
        return self.actor_mean(self.actor_mlp.forward_concat([proprio, rays]))

    def value(self, critic_obs):
        plain = self.critic_norm.normalize(self.critic_plain_part(critic_obs))
        rays = self.critic_encoder(critic_obs.narrow(1, self.proprio, self.ray_dim))
        return self.critic_value(self.critic_mlp.forward_concat([plain, rays])).squeeze(-1)

    def update_normalizers(self, obs, critic_obs):
        self.actor_norm.update(obs.narrow(1, 0, self.proprio))
        self.critic_norm.update(self.critic_plain_part(critic_obs))


def gaussian_log_prob(actions, mean, log_std):
    z = (actions - mean) * (-log_std).exp()
    return (z.square() * -0.5 - log_std - HALF_LN_TWO_PI).sum(-1)


def gaussian_entropy(log_std, batch):
    return (log_std + (0.5 + HALF_LN_TWO_PI)).sum().expand(batch)


def gaussian_kl(old_mean, old_std, new_mean, new_std):
    log_ratio = (new_std / old_std).log()
    spread = (old_std.square() + (old_mean - new_mean).square()) / (new_std.square() * 2.0)
    return (log_ratio + spread - 0.5).sum(-1)


def adapt_learning_rate(lr, kl):
    if not math.isfinite(kl):
        return lr
    if kl > 2.0 * DESIRED_KL:
        return max(lr / LR_FACTOR, MIN_LR)
    if DESIRED_KL / 2.0 > kl > 0.0:
        return min(lr * LR_FACTOR, MAX_LR)
    return lr


def synthetic_chunks(net, ray_span):
    """The Rust bench's `synthetic_chunks`: per chunk, [T, N, .] arrays."""
    n = ENVS_PER_CHUNK
    chunks = []
    for _ in range(CHUNKS):
        c = {k: [] for k in ("obs", "critic_obs", "actions", "log_probs", "means", "values", "rewards", "dones")}
        for t in range(STEPS):
            obs = torch.randn(n, net.obs_dim)
            if ray_span is not None:
                start, length = ray_span
                obs = torch.cat([obs.narrow(1, 0, start), torch.rand(n, length)], 1)
            extra = net.critic_obs_dim - net.obs_dim
            critic = torch.cat([obs, torch.randn(n, extra)], 1) if extra > 0 else torch.randn(n, net.critic_obs_dim)
            action, log_prob, mean, value = net.act(obs, critic)
            rewards = torch.randn(n)
            dones = torch.tensor([float((t * 31 + e) % 50 == 0) for e in range(n)])
            for key, v in zip(c, (obs, critic, action, log_prob, mean, value, rewards, dones)):
                c[key].append(v)
        chunk = {k: torch.stack(v) for k, v in c.items()}
        chunk["std"] = net.log_std.detach().exp().clone()
        chunk["last_critic_obs"] = torch.zeros(n, net.critic_obs_dim)
        chunks.append(chunk)
    return chunks


@torch.no_grad()
def critic_values(net, critic_obs):
    return torch.cat([net.value(part) for part in critic_obs.split(VALUE_BATCH_ROWS)])


@torch.no_grad()
def prepare_batch(net, chunks):
    """`Ppo::prepare_batch`: normalisers, then values and GAE by the critic."""
    for ch in chunks:
        net.update_normalizers(ch["obs"].reshape(-1, net.obs_dim), ch["critic_obs"].reshape(-1, net.critic_obs_dim))
    cat = lambda key: torch.cat([ch[key] for ch in chunks], 1)  # env axis
    b = {}
    for key, width in (("obs", net.obs_dim), ("critic_obs", net.critic_obs_dim),
                       ("actions", net.action_dim), ("means", net.action_dim)):
        b[key] = cat(key).reshape(-1, width).contiguous()
    b["old_log_probs"] = cat("log_probs").reshape(-1).contiguous()
    b["old_stds"] = torch.cat([ch["std"].expand(STEPS, ENVS_PER_CHUNK, -1) for ch in chunks], 1).reshape(
        -1, net.action_dim).contiguous()
    rewards, dones = cat("rewards"), cat("dones")  # [T, N]
    values = critic_values(net, b["critic_obs"]).reshape(STEPS, -1)
    last_values = critic_values(net, torch.cat([ch["last_critic_obs"] for ch in chunks], 0))
    advantages = torch.zeros_like(rewards)
    next_adv, next_value = torch.zeros_like(last_values), last_values
    for t in reversed(range(STEPS)):
        not_done = 1.0 - dones[t]
        delta = rewards[t] + GAMMA * next_value * not_done - values[t]
        next_adv = delta + GAMMA * LAM * not_done * next_adv
        advantages[t] = next_adv
        next_value = values[t]
    b["values"] = values.reshape(-1).contiguous()
    b["advantages"] = advantages.reshape(-1).contiguous()
    b["returns"] = (advantages + values).reshape(-1).contiguous()
    return b


class TorchOptim:
    """Stock PyTorch: torch.optim.Adam (its default single-tensor CPU path,
    or with fused=True its fused CPU kernel), zero_grad() setting gradients
    to None, clip_grad_norm_."""

    def __init__(self, params, fused):
        self.params = params
        self.adam = torch.optim.Adam(params, lr=LEARNING_RATE, betas=(0.9, 0.999), eps=1e-8, fused=fused)

    def zero_grad(self):
        self.adam.zero_grad()

    def clip_grad_norm(self, max_norm):
        return torch.nn.utils.clip_grad_norm_(self.params, max_norm).item()

    def step(self, lr):
        for group in self.adam.param_groups:
            group["lr"] = lr
        self.adam.step()


class Ppo:
    def __init__(self, net):
        self.net = net
        params = list(net.parameters())
        kind = os.environ.get("LPNAV_PY_OPTIM", "torch")
        if kind not in ("torch", "fused"):
            sys.exit(f"LPNAV_PY_OPTIM={kind}: expected torch or fused")
        self.optimizer = TorchOptim(params, fused=kind == "fused")
        self.learning_rate = LEARNING_RATE
        self.generator = torch.Generator().manual_seed(0)

    def update(self, b):
        """`Ppo::update`; returns (seconds, the per-step means of `UpdateStats`)."""
        started = time.perf_counter()
        net = self.net
        batch_size = b["obs"].shape[0]
        var_returns = b["returns"].var(unbiased=False).item()
        var_residual = (b["returns"] - b["values"]).var(unbiased=False).item()
        explained_variance = 1.0 - var_residual / var_returns if var_returns != 0.0 else math.nan
        mini_batch = max(-(-batch_size // NUM_MINI_BATCHES), 1)
        sums = dict(steps=0, skipped=0, policy_loss=0.0, value_loss=0.0, entropy=0.0, approx_kl=0.0,
                    gaussian_kl=0.0, clip_fraction=0.0, grad_norm=0.0)
        for _epoch in range(NUM_EPOCHS):
            order = torch.randperm(batch_size, generator=self.generator)
            for index in order.split(mini_batch):
                pick = lambda t: t.index_select(0, index)
                log_prob, entropy, value, mean, std = net.evaluate(pick(b["obs"]), pick(b["critic_obs"]),
                                                                   pick(b["actions"]))
                with torch.no_grad():
                    kl = gaussian_kl(pick(b["means"]), pick(b["old_stds"]), mean, std).mean().item()
                self.learning_rate = adapt_learning_rate(self.learning_rate, kl)

                advantages = pick(b["advantages"])
                if index.numel() > 1:
                    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
                log_ratio = log_prob - pick(b["old_log_probs"])
                ratio = log_ratio.exp()
                policy_loss = torch.maximum(-advantages * ratio, -advantages * ratio.clamp(1.0 - CLIP, 1.0 + CLIP)).mean()
                old_values, returns = pick(b["values"]), pick(b["returns"])
                plain = (value - returns).square()
                clipped_values = old_values + (value - old_values).clamp(-CLIP, CLIP)
                value_loss = torch.maximum(plain, (clipped_values - returns).square()).mean()
                entropy = entropy.mean()
                loss = policy_loss + value_loss * VALUE_LOSS_COEF - entropy * ENTROPY_COEF

                self.optimizer.zero_grad()
                loss.backward()
                grad_norm = self.optimizer.clip_grad_norm(MAX_GRAD_NORM)
                if math.isfinite(grad_norm):
                    self.optimizer.step(self.learning_rate)
                else:
                    sums["skipped"] += 1

                with torch.no_grad():
                    sums["steps"] += 1
                    sums["policy_loss"] += policy_loss.item()
                    sums["value_loss"] += value_loss.item()
                    sums["entropy"] += entropy.item()
                    sums["approx_kl"] += ((ratio - 1.0) - log_ratio).mean().item()
                    sums["gaussian_kl"] += kl
                    sums["clip_fraction"] += (ratio - 1.0).abs().gt(CLIP).float().mean().item()
                    sums["grad_norm"] += grad_norm
        seconds = time.perf_counter() - started
        steps = max(sums["steps"], 1)
        stats = {k: v / steps for k, v in sums.items() if k not in ("steps", "skipped")}
        stats.update(steps=sums["steps"], skipped=sums["skipped"], learning_rate=self.learning_rate,
                     explained_variance=explained_variance)
        return seconds, stats


def mlp_row():
    torch.manual_seed(0)
    net = init_like_tch(MlpActorCritic())
    ppo = Ppo(net)
    return ppo, prepare_batch(net, synthetic_chunks(net, None))


def backbone_row():
    torch.manual_seed(0)
    net = init_like_tch(BackboneActorCritic())
    ppo = Ppo(net)
    return ppo, prepare_batch(net, synthetic_chunks(net, (net.proprio, net.ray_dim)))


def main():
    # The Rust bench's lpnav_ppo::enable_flush_to_zero(): FTZ/DAZ on this
    # thread before any tensor work, inherited by the OpenMP threads.
    if not torch.set_flush_denormal(True):
        sys.exit("flush-to-zero is not supported here")
    reps = max(int(os.environ.get("LPNAV_BENCH_REPS", "5") or 5), 1)
    batch = STEPS * ENVS_PER_CHUNK * CHUNKS

    torch.set_num_threads(1)
    mlp = "MLP 300->(512,256,128)->29"
    backbone = "backbone 289/371, CNN rays"
    rows = [(mlp, 1, mlp_row()), (mlp, 2, mlp_row()), (backbone, 1, backbone_row()), (backbone, 2, backbone_row())]
    times = [[] for _ in rows]
    for rnd in range(reps + 1):
        for i, (_, threads, (ppo, b)) in enumerate(rows):
            torch.set_num_threads(threads)
            assert torch.get_num_threads() == threads
            seconds, stats = ppo.update(b)
            assert math.isfinite(stats["policy_loss"]) and stats["steps"] == NUM_EPOCHS * NUM_MINI_BATCHES
            if rnd > 0:
                times[i].append(seconds)  # round 0 warms up allocators and thread pools

    print(f"PyTorch {torch.__version__} (optimiser: {os.environ.get('LPNAV_PY_OPTIM', 'torch')}, layers: {LAYERS}) PPO update, batch {batch}, {NUM_EPOCHS} epochs x {NUM_MINI_BATCHES} "
          f"mini-batches, Adam, grad clip 1.0, f32 CPU, {reps} timed updates per row")
    print("(samples/s = batch x epochs / update wall time; median, with min-max over the timed updates)\n")
    print("| network | threads | PyTorch samples/s | update ms |")
    print("|---|---|---|---|")
    machine = []
    for (label, threads, _), t in zip(rows, times):
        t.sort()
        rate = lambda s: batch * NUM_EPOCHS / s
        median = t[len(t) // 2]
        print(f"| {label} | {threads} | {rate(median) / 1e3:.1f}k ({rate(t[-1]) / 1e3:.1f}k-{rate(t[0]) / 1e3:.1f}k) "
              f"| {median * 1e3:.0f} |")
        machine.append(f"ROW\t{label}\t{threads}\t{rate(median):.1f}\t{rate(t[-1]):.1f}\t{rate(t[0]):.1f}\t{median * 1e3:.2f}")
    print()
    print("\n".join(machine))


if __name__ == "__main__":
    main()
