#!/usr/bin/env bash
# A cluster of "hosts" on this machine: one Linux network namespace per host,
# each joined by a link to a bridge in a switch namespace of its own. The
# addresses (10.77.0.0/24) exist only inside these namespaces: the root
# namespace gets no interface, route or address, so nothing started in the
# cluster can reach anything outside it, and nothing outside can reach in.
#
#   scripts/cluster.sh up [--id ID] [--wire HOST]... [HOST...]
#       creates the hosts (default: router learner actor1 actor2 observer
#       robot; the i-th host gets 10.77.0.<i>) and prints "HOST NAMESPACE IP"
#       per host. A host named with --wire gets a TAP link instead of a veth
#       pair: a user-space forwarder (the Rust test harness) carries its
#       packets and can delay and drop them where the kernel lacks tc netem.
#   scripts/cluster.sh down [--id ID]      kills what runs in the hosts, removes them
#   scripts/cluster.sh status [--id ID]    hosts, addresses, link state, processes
#   scripts/cluster.sh exec [--id ID] HOST CMD...
#                                          runs CMD on HOST (ip netns exec)
#   scripts/cluster.sh clean-stale         removes every cluster whose owner
#                                          process is gone (ids PID.N of the
#                                          test harness)
#
# Every namespace is named lpnc-<ID>-<HOST> (ID defaults to "sh"); `up`
# first removes clusters left by a killed test run (their ID names a pid that
# no longer runs) and any earlier cluster of the same ID. Needs root and
# iproute2.
#
# Running lpnav on the cluster, e.g. (zenohd from scripts/setup.sh):
#   scripts/cluster.sh up
#   scripts/cluster.sh exec router .deps/zenohd/bin/zenohd -c configs/zenoh/router.json5 &
#   scripts/cluster.sh exec learner target/debug/lpnav learner --config configs/train/smoke.toml \
#       --client --connect tcp/10.77.0.1:7447 --zenoh-config configs/zenoh/client.json5 &
#   scripts/cluster.sh exec actor1 target/debug/lpnav actor --config configs/train/smoke.toml \
#       --client --connect tcp/10.77.0.1:7447 --zenoh-config configs/zenoh/client.json5 --actor-id actor1 --seed 1 &
#   scripts/cluster.sh down
set -euo pipefail

PREFIX="lpnc"
SUBNET="10.77.0"
DEFAULT_HOSTS=(router learner actor1 actor2 observer robot)

die() { printf 'cluster.sh: %s\n' "$*" >&2; exit 1; }

# Runs a command, naming it and its output when it fails.
run() {
  local out
  if ! out=$("$@" 2>&1); then
    die "\`$*\` failed: ${out:-no output} (the cluster needs root, iproute2 and a kernel with network namespaces, veth, bridge and tun)"
  fi
}

need_tools() {
  [ "$(id -u)" = 0 ] || die "must run as root to create network namespaces (uid is $(id -u))"
  command -v ip >/dev/null || die "\`ip\` (iproute2) is not installed"
}

namespaces() { ip netns list 2>/dev/null | awk '{print $1}' | grep "^$PREFIX-" || true; }

# Kills whatever runs in a namespace, then removes it.
remove_ns() {
  local ns="$1" pids
  pids=$(ip netns pids "$ns" 2>/dev/null || true)
  if [ -n "$pids" ]; then
    # shellcheck disable=SC2086
    kill -9 $pids 2>/dev/null || true
    for _ in $(seq 50); do
      [ -z "$(ip netns pids "$ns" 2>/dev/null || true)" ] && break
      sleep 0.1
    done
  fi
  ip netns del "$ns" 2>/dev/null || true
}

remove_cluster() {
  local id="$1" ns
  for ns in $(namespaces); do
    case "$ns" in "$PREFIX-$id-"*) remove_ns "$ns" ;; esac
  done
}

# Clusters of harness ids (PID.N) whose pid is gone.
clean_stale() {
  local ns id pid
  for ns in $(namespaces); do
    id="${ns#"$PREFIX"-}"; id="${id%%-*}"
    case "$id" in
      *.*) pid="${id%%.*}"
        if ! [ -d "/proc/$pid" ]; then
          printf 'cluster.sh: removing %s, left by process %s which is gone\n' "$ns" "$pid" >&2
          remove_ns "$ns"
        fi ;;
    esac
  done
}

up() {
  local id="$1"; shift
  local -a wire=() hosts=()
  while [ $# -gt 0 ]; do
    case "$1" in
      --wire) [ $# -ge 2 ] || die "--wire needs a host name"; wire+=("$2"); shift 2 ;;
      *) hosts+=("$1"); shift ;;
    esac
  done
  [ ${#hosts[@]} -gt 0 ] || hosts=("${DEFAULT_HOSTS[@]}")
  [ ${#hosts[@]} -le 250 ] || die "at most 250 hosts"
  clean_stale
  remove_cluster "$id"
  local sw="$PREFIX-$id-sw" i=0 h ns ip wired w
  run ip netns add "$sw"
  run ip -n "$sw" link set lo up
  run ip -n "$sw" link add br0 type bridge
  run ip -n "$sw" link set br0 up
  for h in "${hosts[@]}"; do
    [[ "$h" =~ ^[a-z0-9]{1,12}$ ]] || die "host name \`$h\`: 1-12 lower-case letters or digits"
    [ "$h" != sw ] || die "host name \`sw\` is the switch's"
    i=$((i + 1))
    ns="$PREFIX-$id-$h"; ip="$SUBNET.$i"
    run ip netns add "$ns"
    run ip -n "$ns" link set lo up
    wired=0
    for w in "${wire[@]+"${wire[@]}"}"; do [ "$w" = "$h" ] && wired=1; done
    if [ $wired = 1 ]; then
      # Two persistent TAPs, one per side; the forwarder attaches to both.
      run ip -n "$ns" tuntap add dev eth0 mode tap
      run ip -n "$sw" tuntap add dev "v-$h" mode tap
    else
      run ip -n "$sw" link add "v-$h" type veth peer name eth0 netns "$ns"
    fi
    run ip -n "$sw" link set "v-$h" master br0
    run ip -n "$sw" link set "v-$h" up
    run ip -n "$ns" addr add "$ip/24" dev eth0
    run ip -n "$ns" link set eth0 up
    printf '%s %s %s\n' "$h" "$ns" "$ip"
  done
}

status() {
  local id="$1" ns found=0
  for ns in $(namespaces); do
    case "$ns" in "$PREFIX-$id-"*) ;; *) continue ;; esac
    found=1
    [ "$ns" = "$PREFIX-$id-sw" ] && { printf '%s (switch)\n' "$ns"; continue; }
    local procs="" p
    for p in $(ip netns pids "$ns" 2>/dev/null); do
      procs+="$(tr '\0' ' ' </proc/"$p"/cmdline 2>/dev/null | cut -c1-60)(pid $p); "
    done
    printf '%s  %s  processes: %s\n' "$ns" \
      "$(ip -n "$ns" -br addr show dev eth0 2>/dev/null | awk '{print $2, $3}')" "${procs:-none}"
  done
  [ $found = 1 ] || echo "no cluster \`$id\` is up"
}

cmd="${1:-}"; [ -n "$cmd" ] || die "usage: cluster.sh up|down|status|exec|clean-stale [--id ID] ..."
shift
id="sh"
if [ "${1:-}" = "--id" ]; then
  [ $# -ge 2 ] || die "--id needs a value"
  id="$2"; shift 2
fi
[[ "$id" =~ ^[a-z0-9.]{1,24}$ ]] || die "cluster id \`$id\`: 1-24 lower-case letters, digits or dots"
case "$cmd" in
  up) need_tools; up "$id" "$@" ;;
  down) need_tools; remove_cluster "$id" ;;
  status) status "$id" ;;
  exec)
    [ $# -ge 2 ] || die "usage: cluster.sh exec [--id ID] HOST CMD..."
    h="$1"; shift
    ip netns list | awk '{print $1}' | grep -qx "$PREFIX-$id-$h" || die "no host \`$h\` in cluster \`$id\` (scripts/cluster.sh status)"
    exec ip netns exec "$PREFIX-$id-$h" "$@" ;;
  clean-stale) need_tools; clean_stale ;;
  *) die "unknown command \`$cmd\`: up, down, status, exec or clean-stale" ;;
esac
