#!/usr/bin/env bash
# Entry point of the bftslam image: one role per compose service, configured by environment
# variables (docker-compose.yml documents them), so that the compose file stays declarative.
#
#   router | genesis | node ID | simulator | recorder | dashboard | watch | health ROLE
#   anything else runs `bftslam ARGS...` (e.g. `ledger verify /data/ledger.sqlite ...`)
set -euo pipefail

# Defaults mirror `bftslam swarm` (bftslam/swarm.py), except SPEED and DURATION: a compose
# swarm runs until it is stopped (12 containers on a small machine: 10x, not 20x).
: "${SWARM:=swarm}" "${ROBOTS:=8}" "${BYZANTINE:=2}" "${ATTACK:=constant:9}"
: "${MODE:=secured}" "${SPEED:=10}" "${SEED:=1}" "${SCENARIO:=demo}" "${DURATION:=forever}"
: "${PGO_INTERVAL:=}" "${PROXIMITY_FILTER:=on}" "${SIGNER_LIMIT:=}"
: "${ROUTER:=tcp/router:7447}"
SHARED=/shared
# Zenoh identities: the genesis service writes one client config per identity (its user and
# password) and the router's access control into $SHARED/zenoh (bftslam access; docs/security.md).
ACCESS=$SHARED/zenoh
zenoh() { echo --zenoh-config "$ACCESS/$1.json5" --connect "$ROUTER"; }

die() { echo "bftslam-entrypoint: error: $*" >&2; exit 2; }
int() { [[ "$2" =~ ^[0-9]+$ ]] || die "$1 must be a whole number, got '$2'"; }

byzantine_ids() {  # the last BYZANTINE robot ids, as `bftslam swarm` picks them
    local first=$((ROBOTS - BYZANTINE))
    seq -s, "$first" $((ROBOTS - 1))
}

genesis() {
    int ROBOTS "$ROBOTS"
    int BYZANTINE "$BYZANTINE"
    ((BYZANTINE < ROBOTS)) || die "BYZANTINE must be below the robot count ($ROBOTS), got $BYZANTINE"
    # Check MODE, ATTACK and SPEED here, once, with one clear line, before eight nodes fail.
    python3 - "$MODE" "$ATTACK" "$SPEED" "$DURATION" <<'PY' || exit 2
import sys
from node.attacks import AttackError, parse_attack
from node.runtime import MODES
mode, attack, speed, duration = sys.argv[1:]
def fail(msg):
    print(f"bftslam-entrypoint: error: {msg}", file=sys.stderr)
    sys.exit(2)
if mode not in MODES:
    fail(f"MODE must be one of {', '.join(MODES)}, got {mode!r}")
try:
    parse_attack(attack)
except AttackError as exc:
    fail(f"ATTACK: {exc}")
for name, value in (("SPEED", speed), ("DURATION", duration)):
    if name == "DURATION" and value == "forever":
        continue
    try:
        if float(value) <= 0:
            raise ValueError
    except ValueError:
        fail(f"{name} must be a positive number{' or forever' if name == 'DURATION' else ''}, got {value!r}")
PY
    local args=(--robots "$ROBOTS" --keys-dir "$SHARED/keys" --swarm "$SWARM" --out "$SHARED/genesis.json")
    if [[ -n "$SIGNER_LIMIT" ]]; then args+=(--signer-limit "$SIGNER_LIMIT"); fi
    # Dev keys and genesis time 0 make the genesis deterministic: rewriting it on every start
    # keeps the nodes' volumes valid, and a changed SIGNER_LIMIT is reported by the nodes.
    bftslam genesis "${args[@]}"
    # Credentials are kept across restarts (a running router and its clients share them).
    bftslam access --swarm "$SWARM" --robots "$ROBOTS" --out "$ACCESS" --keep \
        --listen tcp/0.0.0.0:7447 --connect "$ROUTER"
    local ids="" attack=null
    if ((BYZANTINE > 0)); then
        ids=$(byzantine_ids)
        attack="\"$ATTACK\""
    fi
    # Run metadata the simulator publishes (recorder, dashboard and `evaluate` read it).
    printf '{"byzantine": [%s], "attack": %s, "mode": "%s"}\n' "$ids" "$attack" "$MODE" \
        >"$SHARED/run.json"
    echo "genesis: $ROBOTS robots, Byzantine [${ids}] ${attack//\"/}, mode $MODE"
}

node() {
    [[ $# -ge 1 ]] || die "usage: node ID"
    local id=$1
    int "robot id" "$id"
    local args=(node --id "$id" --genesis "$SHARED/genesis.json" --key "$SHARED/keys/robot-$id.json"
        --data /data --mode "$MODE" --seed "$SEED")
    # shellcheck disable=SC2207
    args+=($(zenoh "robot$id"))
    # GNC solves are ~50x dearer than plain LM: the launcher's default interval.
    local pgo=$PGO_INTERVAL
    if [[ -z "$pgo" ]]; then if [[ "$MODE" == gnc ]]; then pgo=600; else pgo=60; fi; fi
    args+=(--pgo-interval "$pgo")
    if ((BYZANTINE > 0 && id >= ROBOTS - BYZANTINE)); then args+=(--attack "$ATTACK"); fi
    if [[ "$PROXIMITY_FILTER" == off ]]; then args+=(--no-proximity-filter); fi
    exec bftslam "${args[@]}"
}

simulator() {
    local args=(simulate --swarm "$SWARM" --genesis "$SHARED/genesis.json"
        --key "$SHARED/keys/simulator.json" --scenario "$SCENARIO" --seed "$SEED" --robots "$ROBOTS"
        --speed "$SPEED" --wait-for-nodes 300 --run-info "$SHARED/run.json")
    # shellcheck disable=SC2207
    args+=($(zenoh simulator))
    if [[ "$DURATION" == forever ]]; then args+=(--forever); else args+=(--duration "$DURATION"); fi
    exec bftslam "${args[@]}"
}

recorder() {
    # One file per start, so that restarting the recorder never overwrites a recording;
    # latest.mcap names the current one.
    local file
    file=run-$(date -u +%Y%m%dT%H%M%SZ).mcap
    ln -sfn "$file" /records/latest.mcap
    # shellcheck disable=SC2046
    exec bftslam record --swarm "$SWARM" --out "/records/$file" $(zenoh recorder)
}

dashboard() {
    # shellcheck disable=SC2046
    exec bftslam dashboard --swarm "$SWARM" --host 0.0.0.0 --port 8000 $(zenoh dashboard)
}

# Health checks read /proc/net/tcp{,6} (no extra packages): ports are in hex there, state
# 0A is LISTEN and 01 ESTABLISHED.
tcp_state() {  # tcp_state FIELD PORT STATE: a socket whose local (2) or remote (3) port is PORT
    local hex
    hex=$(printf '%04X' "$2")
    awk -v f="$1" -v p=":$hex\$" -v s="$3" 'FNR > 1 && $f ~ p && $4 == s { found = 1 } END { exit !found }' \
        /proc/net/tcp /proc/net/tcp6 2>/dev/null
}

health() {
    local port=${ROUTER##*:}  # the router's port, as the clients dial it
    case "${1:-}" in
        router) tcp_state 2 7447 0A ;;
        client) tcp_state 3 "$port" 01 ;;
        node) tcp_state 3 "$port" 01 && test -s /data/ledger.sqlite ;;
        recorder) tcp_state 3 "$port" 01 && test -e /records/latest.mcap ;;
        dashboard)
            python3 -c 'import urllib.request; urllib.request.urlopen("http://127.0.0.1:8000/healthz", timeout=3)' ;;
        *) die "usage: health router|client|node|recorder|dashboard" ;;
    esac
}

role=${1:-help}
if [[ $# -gt 0 ]]; then shift; fi
case "$role" in
    router) exec bftslam router --config "$ACCESS/router.json5" "$@" ;;
    genesis) genesis ;;
    node) node "$@" ;;
    simulator) simulator ;;
    recorder) recorder ;;
    dashboard) dashboard ;;
    watch) exec python3 /usr/local/lib/bftslam/swarm_watch.py "$@" ;;
    health) health "$@" ;;
    help | -h | --help)
        sed -n '2,6p' "$0"
        exec bftslam --help ;;
    *) exec bftslam "$role" "$@" ;;
esac
