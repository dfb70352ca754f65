#!/usr/bin/env bash
# Makes the certificates of a secured lpnav cluster (configs/zenoh/secure/):
# a certificate authority and one key + certificate per role, with openssl.
#
#   scripts/cluster-certs.sh [--out DIR] [--router-name NAME]... [--router-ip IP]...
#
# DIR (default certs/cluster, git-ignored) receives
#   ca.pem ca.key                 the CA: every process trusts only it
#   router.pem router.key         the router's certificate; clients check that
#                                 the address they --connect to is one of its
#                                 names (--router-name, --router-ip; localhost
#                                 and 127.0.0.1 always)
#   learner.pem learner.key       one client certificate per role; the common
#   actor.pem actor.key           name (lpnav-<role>) is what the router's
#   robot.pem robot.key           access control matches on
#   operator.pem operator.key
#   observer.pem observer.key
#
# Keys are ECDSA P-256, certificates valid for 825 days. Every actor host uses
# the actor pair. Keep ca.key off the cluster: it signs new members. An
# existing CA in DIR is reused, so adding a router name re-signs the leaf
# certificates without invalidating the others' trust.
set -euo pipefail

die() { printf 'cluster-certs.sh: %s\n' "$*" >&2; exit 1; }
command -v openssl >/dev/null || die "openssl is not installed"

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="$ROOT/certs/cluster"
names=(localhost)
ips=(127.0.0.1)
while [ $# -gt 0 ]; do
  case "$1" in
    --out) [ $# -ge 2 ] || die "--out needs a directory"; OUT="$2"; shift 2 ;;
    --router-name) [ $# -ge 2 ] || die "--router-name needs a value"; names+=("$2"); shift 2 ;;
    --router-ip) [ $# -ge 2 ] || die "--router-ip needs a value"; ips+=("$2"); shift 2 ;;
    *) die "unknown argument \`$1\` (see the header of this script)" ;;
  esac
done
mkdir -p "$OUT"
cd "$OUT"
umask 077
DAYS=825

run() {
  local out
  out=$("$@" 2>&1) || die "\`$*\` failed: $out"
}

if [ ! -f ca.key ] || [ ! -f ca.pem ]; then
  run openssl req -x509 -new -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout ca.key -out ca.pem -days "$DAYS" -subj "/O=lpnav/CN=lpnav cluster CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign"
fi

# leaf <file stem> <common name> <extendedKeyUsage> <subjectAltName>
leaf() {
  local stem="$1" cn="$2" eku="$3" san="$4" ext
  ext=$(mktemp)
  {
    echo "basicConstraints=critical,CA:FALSE"
    echo "keyUsage=critical,digitalSignature,keyEncipherment"
    echo "extendedKeyUsage=$eku"
    echo "subjectAltName=$san"
  } >"$ext"
  run openssl req -new -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout "$stem.key" -out "$stem.csr" -subj "/O=lpnav/CN=$cn"
  run openssl x509 -req -in "$stem.csr" -CA ca.pem -CAkey ca.key -CAcreateserial \
    -out "$stem.pem" -days "$DAYS" -extfile "$ext"
  rm -f "$stem.csr" "$ext"
}

router_san=""
for n in "${names[@]}"; do router_san+="DNS:$n,"; done
for i in "${ips[@]}"; do router_san+="IP:$i,"; done
leaf router lpnav-router serverAuth "${router_san%,}"
for role in learner actor robot operator observer; do
  leaf "$role" "lpnav-$role" clientAuth "DNS:lpnav-$role"
done
chmod 644 ./*.pem
printf 'cluster-certs.sh: CA and certificates for router, learner, actor, robot, operator, observer in %s (router names: %s)\n' \
  "$OUT" "${names[*]} ${ips[*]}" >&2
