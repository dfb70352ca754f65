#!/usr/bin/env bash
# Same-run comparison of lpnav's PPO update (tch 0.27 on libtorch 2.15.0)
# with the same update written in PyTorch 2.15.0, on this machine.
#
#   scripts/bench_pytorch.sh                 install (once), then both benches
#   scripts/bench_pytorch.sh --install-only  just the venv
#   LPNAV_BENCH_REPS=n                       timed updates per row, both sides
#                                            (default 5, as the Rust bench)
#   LPNAV_BENCH_PASSES=n                     n passes of both benches (default 1),
#                                            alternating which goes first
#   LPNAV_BENCH_ORDER=python-first           run the PyTorch bench first
#   LPNAV_PY_LAYERS=stock|lpnav              PyTorch's layer form (default stock:
#                                            ELU out of place, concatenated inputs)
#   LPNAV_PY_OPTIM=torch|fused               PyTorch's Adam (default torch.optim.Adam)
#
# The Rust side is `cargo bench -p lpnav-ppo --bench ppo_update`; the Python
# side is ppo/benches/ppo_update.py (our own port of that bench and of
# ppo/src/ppo.rs + model/src, same shapes, losses and schedule). They run back
# to back in this one invocation, each interleaving its four rows round by
# round, and the script prints one markdown table with the ratio per row
# (stdout; both benches' own output goes to stderr and to
# .deps/pytorch-bench/last-*.txt).
#
# PyTorch lives in its own venv, .deps/pytorch-bench/venv (git-ignored,
# 5.3 GB installed, ~100 s here: torch pulls its CUDA 13 wheel set even on
# this CPU-only machine; the CPU kernels are the same libtorch_cpu.so that
# scripts/setup.sh unpacks for tch). It is never on the test path and does not
# touch .deps/libtorch (which tch is built against).
#
# Pinning: every wheel is pinned by version and sha256 (pip --require-hashes,
# --no-deps: the list below is the complete closure of torch==2.15.0 that pip
# resolved on 2026-12-16 for CPython 3.11 on manylinux x86_64, with the
# sha256s PyPI served). On another Python version some of the cp311 wheels
# (torch, triton, cuda-bindings, markupsafe) do not exist and pip refuses:
# use python3.11 (PYTHON=python3.11). The torch, cudart and cupti wheels that
# scripts/setup.sh already fetched into .deps/wheels (same sha256s) are reused
# through --find-links instead of downloading them again.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DEPS="$ROOT/.deps/pytorch-bench"
VENV="$DEPS/venv"
REQ="$DEPS/requirements.txt"
PY="${PYTHON:-python3}"
PYBENCH="$ROOT/ppo/benches/ppo_update.py"

log() { printf '[bench_pytorch] %s\n' "$*" >&2; }

mkdir -p "$DEPS"
cat >"$REQ" <<'REQ'
cuda-bindings==13.5.1 --hash=sha256:004b615a69fd07eca12f3dcf8a934bbbbd77bb76c5c3b2c3b938b87e13c88676
cuda-pathfinder==1.9.1 --hash=sha256:b743c132f90ad2d1e71d43fd28f31ebcde518f943e50fd44aca62b2a80d5230d
cuda-toolkit==13.2.2 --hash=sha256:d12edc1aad1356236a2ee10c0d794b1aff5d3e79bfeca54867c3bb8e5afd87b0
filelock==4.6.1 --hash=sha256:0f1ee9110f1af1516e3261b747b6b0e37329f441130399837c305e1d1344a091
fsspec==2026.9.0 --hash=sha256:8dd6e646e99ea382bd85f97a45e6b526a442d79423a7dc673f1e2756d05fcb5f
jinja2==3.1.6 --hash=sha256:85ece4451f492d0c13c5dd7c13a64681a86afae63a5f347908daf103ce6d2f67
markupsafe==3.0.4 --hash=sha256:6da83a088f8ef93b2d483a8232a4dbf4d69d3d8496b568a03c56becac43e1808
mpmath==1.3.0 --hash=sha256:a0b2b9fe80bbcd81a6647ff13108738cfb482d481d826cc0e02f5b35e5c88d2c
networkx==3.6.1 --hash=sha256:d47fbf302e7d9cbbb9e2555a0d267983d2aa476bac30e90dfbe5669bd57f3762
nvidia-cublas==13.4.1.3 --hash=sha256:a5917cb642cfb07f4a0231ee16aec7e2e0357d8cb8b1b78a0c9c68dba3e6afc7
nvidia-cuda-cccl==13.3.5.0.6 --hash=sha256:d5230098fa2df5021e1a00c0c4eee41797671a91119d31e892463e5ccf3ee326
nvidia-cuda-cupti==13.2.86 --hash=sha256:8fa29f15dd8336181f961764d9d95236fc6b931dd0c8fcf8cd70aab0c310b586
nvidia-cuda-nvrtc==13.2.86 --hash=sha256:8111c5130e967b78222ea2124145f8efe9ce201b752b2579a2513100a53be1c5
nvidia-cuda-runtime==13.2.86 --hash=sha256:3498247680dfddce31bad102af7e3e26fc795342a3cac64722bb0fa95e7f60f0
nvidia-cudnn-cu13==9.26.0.51 --hash=sha256:9c976d539786698c71d6bcdbe2053b7485fae062ff7e1215d2f2ff67b1a2149a
nvidia-cufft==12.2.0.57 --hash=sha256:34da27fadf3979b0b042c43823f0530be8408b86df31ee0108e1ca0b621d4ef6
nvidia-cufile==1.17.1.22 --hash=sha256:87feaf8c3ad20d3d03a01933181801ff6892bace5c8f0b1e4b48f319d3e62d36
nvidia-cusolver==12.2.0.11 --hash=sha256:fab5778f6769947389a1a6abc07e635576825a08c0ffc68c3ae7f1392c794b42
nvidia-cusparse==12.7.10.12 --hash=sha256:25907c75e4db1581685f06f61cc6cdecc04611765516a52373e0a18ebd69fa00
nvidia-cusparselt-cu13==0.8.1 --hash=sha256:786ce87568c303fadb5afcc7102d454cd3040d75f6f8626f5db460d1871f4dd0
nvidia-nccl-cu13==2.30.7 --hash=sha256:cefa7fdb9710efd0f39c5f1be1d61ff6fc9a996c451265bd7fbdcf9455ed4b50
nvidia-nvjitlink==13.5.79 --hash=sha256:a5921ccc7a3b110952e60bfac6b4886d296f526d51c07beeef7e51113651dcf0
nvidia-nvshmem-cu13==3.7.2 --hash=sha256:b9a4f843c62b5dded8ad33fd6d220e007dcd39f06cee549292f5ba14ce4c235c
nvidia-nvtx==13.2.86 --hash=sha256:968ce72baee2a01791c7d3254000eac81f24677b0b91c62d21b449a1f309c245
setuptools==84.2.1 --hash=sha256:ca140b45d5325a9478f880e351484f62fef15f336462e449ca0c03c873d589c2
sympy==1.14.0 --hash=sha256:e091cc3e99d2141a0ba2847328f5479b05d94a6635cb96148ccb3f34671bd8f5
torch==2.15.0 --hash=sha256:48c2d861134c0b5697c7602cb5ffa68f62a2989fdcd1717e593356f67996ca1e
triton==3.9.0 --hash=sha256:1622118a038b0c6e16fa4a0305da62c8b3c15904ee1cc4d4e65846a25969e41e
typing-extensions==4.16.0 --hash=sha256:481caa481374e813c1b176ada14e97f1f67a4539ce9cfeb3f350d78d6370c2e8
REQ

# --- the venv (idempotent: the stamp is the sha256 of the list above) --------
want=$(sha256sum "$REQ" | cut -d' ' -f1)
if [ -f "$VENV/.lpnav-stamp" ] && [ "$(cat "$VENV/.lpnav-stamp")" = "$want" ]; then
  log "pytorch 2.15.0 venv: cached ($VENV)"
else
  command -v "$PY" >/dev/null || { log "$PY not found (python 3.11 with venv and pip is needed)"; exit 1; }
  log "installing torch==2.15.0 and its wheel set into $VENV (5.3 GB on disk)"
  started=$(date +%s)
  rm -rf "$VENV"
  "$PY" -m venv "$VENV"
  find_links=()
  [ -d "$ROOT/.deps/wheels" ] && find_links=(--find-links "$ROOT/.deps/wheels")
  # --no-cache-dir: pip's own cache would keep a second copy of every wheel.
  "$VENV/bin/pip" install -q --no-cache-dir --no-deps --require-hashes --only-binary=:all: \
    "${find_links[@]}" -r "$REQ"
  "$VENV/bin/python" -c 'import torch, sys; sys.exit(torch.__version__.split("+")[0] != "2.15.0")' \
    || { log "the venv's torch is not 2.15.0"; exit 1; }
  echo "$want" >"$VENV/.lpnav-stamp"
  log "installed in $(( $(date +%s) - started )) s, $(du -sh "$VENV" | cut -f1) on disk"
fi
[ "${1:-}" = "--install-only" ] && exit 0

# --- both benches, back to back ----------------------------------------------
cd "$ROOT"
reps="${LPNAV_BENCH_REPS:-5}"
passes="${LPNAV_BENCH_PASSES:-1}"
export LPNAV_BENCH_REPS="$reps"
# The table pairs all four rows of both sides: no row filters here.
unset LPNAV_BENCH_ROWS LPNAV_BENCH_THREADS
log "building the Rust bench (untimed; may wait on the cargo lock)"
cargo bench -p lpnav-ppo --bench ppo_update --no-run >&2

run_rust() {
  log "pass $1: the tch bench, $reps timed updates per row"
  cargo bench -p lpnav-ppo --bench ppo_update | tee "$DEPS/last-rust-$1.txt" >&2
}
run_python() {
  log "pass $1: the PyTorch bench, $reps timed updates per row"
  "$VENV/bin/python" "$PYBENCH" | tee "$DEPS/last-pytorch-$1.txt" >&2
}
rm -f "$DEPS"/last-rust-*.txt "$DEPS"/last-pytorch-*.txt
first="${LPNAV_BENCH_ORDER:-rust-first}"
load_before=$(cut -d' ' -f1-3 /proc/loadavg)
orders=()
for pass in $(seq 1 "$passes"); do
  # Passes alternate which side goes first (ABBA), so a load that drifts
  # during the run does not favour one side.
  if { [ "$first" = "python-first" ] && [ $((pass % 2)) = 1 ]; } \
     || { [ "$first" != "python-first" ] && [ $((pass % 2)) = 0 ]; }; then
    run_python "$pass"; run_rust "$pass"; orders+=("PyTorch,tch")
  else
    run_rust "$pass"; run_python "$pass"; orders+=("tch,PyTorch")
  fi
done
load_after=$(cut -d' ' -f1-3 /proc/loadavg)
torch_version=$("$VENV/bin/python" -c 'import importlib.metadata as m; print(m.version("torch"))')

# Rust rows: "| <label> | <threads> | 30.1k (27.5k-30.9k) | 680 | ... |";
# Python rows: "ROW<TAB>label<TAB>threads<TAB>median<TAB>min<TAB>max<TAB>ms".
# With several passes a side's figure is the median of its pass medians and
# the range spans every timed update of every pass.
"$VENV/bin/python" - "$DEPS" "$passes" "$reps" "$load_before" "$load_after" "${orders[*]}" "$torch_version" <<'PY'
import re, statistics, sys
deps, passes, reps, load_before, load_after, orders, torch_version = sys.argv[1:]
passes = int(passes)

def read_rust(path):
    rows = {}
    for line in open(path):
        m = re.match(r"\| (.+?) \| (\d+) \| ([\d.]+)k \(([\d.]+)k-([\d.]+)k\) \| (\d+) \|", line)
        if m:
            rows[(m[1], int(m[2]))] = (float(m[3]) * 1e3, float(m[4]) * 1e3, float(m[5]) * 1e3)
    return rows

def read_python(path):
    rows = {}
    for line in open(path):
        if line.startswith("ROW\t"):
            _, label, threads, med, lo, hi, _ms = line.rstrip("\n").split("\t")
            rows[(label, int(threads))] = (float(med), float(lo), float(hi))
    return rows

rust = [read_rust(f"{deps}/last-rust-{p}.txt") for p in range(1, passes + 1)]
py = [read_python(f"{deps}/last-pytorch-{p}.txt") for p in range(1, passes + 1)]
for r, q in zip(rust, py):
    if not r or set(r) != set(q):
        sys.exit(f"rows differ: tch {sorted(r)} vs PyTorch {sorted(q)}")

def combine(side, key):
    meds = [p[key][0] for p in side]
    return statistics.median(meds), min(p[key][1] for p in side), max(p[key][2] for p in side)

k = lambda v: f"{v / 1e3:.1f}k"
print(f"PPO update, batch 4096, 5 epochs x 4 mini-batches, Adam, grad clip 1.0, f32 CPU; "
      f"{reps} timed updates per row per side, {passes} pass(es) (order per pass: {orders}); "
      f"load {load_before} before, {load_after} after; PyTorch {torch_version}")
print("(samples/s = batch x epochs / update wall time; median, with min-max over the timed updates)\n")
extra = " per-pass ratios |" if passes > 1 else ""
print(f"| network | threads | lpnav tch samples/s | PyTorch samples/s | ratio (tch / PyTorch) |{extra}")
print("|---|---|---|---|---|" + ("---|" if passes > 1 else ""))
for key in rust[0]:  # the Rust bench's row order
    (rm, rlo, rhi), (pm, plo, phi) = combine(rust, key), combine(py, key)
    cells = f"| {key[0]} | {key[1]} | {k(rm)} ({k(rlo)}-{k(rhi)}) | {k(pm)} ({k(plo)}-{k(phi)}) | {rm / pm:.2f}x |"
    if passes > 1:
        cells += " " + ", ".join(f"{r[key][0] / q[key][0]:.2f}" for r, q in zip(rust, py)) + " |"
    print(cells)
PY
