#!/usr/bin/env bash
# The issue-29 soak (docs/reliability.md, "A 1 km walk"): `unrealnet serve`
# (docs/soak/soak-walk-1km.toml, a temporary state.dir) and `unrealnet
# loadtest --connect` against it: 4 robots x 10 Hz, each walking out and back
# along its own 250 m leg at 1.6 m/s (Spot's top speed) for DURATION_S, the
# planner at 10 Hz per robot and a cost-map stream open. Every 10 s the
# server's RSS, the tiles it holds (unrealnet_tiles_in_memory), its tile
# counters and the bytes under state.dir/tiles go to <OUT_JSON without
# .json>-tiles.csv.
#
#   docs/soak/run-walk-1km.sh [DURATION_S] [OUT_JSON]
#     DURATION_S  default 640 (1024 m a robot)
#     OUT_JSON    default docs/soak/soak-<UTC date>-walk-1km.json
#   env: BIN (default target/release/unrealnet), WALK_M_S (1.6), WALK_LEG_M
#   (250), CLOUD (default the 0.25-scaled
#   Ouster frame), PORT_BASE (default 17500: Zenoh +47, gRPC +51, HTTP +80)
#
# Run from the repository root; needs curl.
set -euo pipefail
# as the deploy files (crates/unrealnet-service/src/malloc.rs); MALLOC_ARENA_MAX=
# (empty) runs glibc's default arenas, for the comparison in docs/reliability.md
export MALLOC_ARENA_MAX="${MALLOC_ARENA_MAX-2}"
[[ -z "$MALLOC_ARENA_MAX" ]] && unset MALLOC_ARENA_MAX
command -v curl >/dev/null || { echo "needs curl" >&2; exit 1; }
duration="${1:-640}"
out="${2:-docs/soak/soak-$(date -u +%F)-walk-1km.json}"
bin="${BIN:-target/release/unrealnet}"
cloud="${CLOUD:-../shared/data/real/ouster_os1_128_seq/frame0.bin@0.25}"
base="${PORT_BASE:-17500}"
zport=$((base + 47)) gport=$((base + 51)) hport=$((base + 80))
stem="${out%.json}"
config="docs/soak/soak-walk-1km.toml"
[[ -x "$bin" ]] || { echo "no $bin: cargo build --release --bin unrealnet" >&2; exit 1; }
mkdir -p "$(dirname "$out")"

state="$(mktemp -d)"
server_pid="" sampler_pid=""
cleanup() {
  [[ -n "$sampler_pid" ]] && kill "$sampler_pid" 2>/dev/null || true
  if [[ -n "$server_pid" ]]; then
    kill -INT "$server_pid" 2>/dev/null || true
    wait "$server_pid" 2>/dev/null || true
  fi
  rm -rf "$state"
}
trap cleanup EXIT

echo "== $(date -u +%FT%TZ) serve ($config; state $state)" >&2
UNREALNET_STATE_DIR="$state" \
UNREALNET_ZENOH_LISTEN="tcp/127.0.0.1:$zport" \
UNREALNET_GRPC_ADDR="127.0.0.1:$gport" \
UNREALNET_HTTP_ADDR="127.0.0.1:$hport" \
NO_COLOR=1 \
  "$bin" serve --config "$config" 2> "$stem-serve.log" &
server_pid=$!
for _ in $(seq 120); do
  if curl -sf "http://127.0.0.1:$hport/readyz" >/dev/null; then break; fi
  kill -0 "$server_pid" 2>/dev/null || { tail -20 "$stem-serve.log" >&2; exit 1; }
  sleep 0.5
done
curl -sf "http://127.0.0.1:$hport/readyz" >/dev/null \
  || { echo "the server did not get ready" >&2; tail -20 "$stem-serve.log" >&2; exit 1; }

metric() { # the sum of a metric's samples in $1 (the /metrics text)
  awk -v m="$2" '$1 == m || index($1, m "{") == 1 { s += $NF } END { printf "%d", s }' <<< "$1"
}
(
  set +e +o pipefail # a sample that fails is a blank, never the sampler's end
  echo "t_s,rss_mib,tiles_in_memory,tiles_spilled,tiles_loaded,tiles_forgotten,tiles_dropped,tile_files,tiles_mib,scans_fused"
  t0=$(date +%s)
  while :; do
    m="$(curl -sf "http://127.0.0.1:$hport/metrics" || true)"
    rss=$(awk '/^VmRSS/ { printf "%.1f", $2 / 1024 }' "/proc/$server_pid/status" 2>/dev/null || echo "")
    files=$(find "$state/tiles" -name '*.unrealnet-tile' 2>/dev/null | wc -l)
    mib=$(du -sm "$state/tiles" 2>/dev/null | cut -f1 || echo 0)
    echo "$(( $(date +%s) - t0 )),$rss,$(metric "$m" unrealnet_tiles_in_memory),$(metric "$m" unrealnet_tiles_spilled_total),$(metric "$m" unrealnet_tiles_loaded_total),$(metric "$m" unrealnet_tiles_forgotten_total),$(metric "$m" unrealnet_tiles_dropped_total),$files,${mib:-0},$(metric "$m" unrealnet_scans_fused_total)"
    sleep 10
  done
) > "$stem-tiles.csv" &
sampler_pid=$!

echo "== $(date -u +%FT%TZ) loadtest for $duration s -> $out" >&2
NO_COLOR=1 "$bin" loadtest --connect "tcp/127.0.0.1:$zport" --grpc "127.0.0.1:$gport" \
  --http "127.0.0.1:$hport" --server-pid "$server_pid" \
  --robots 4 --hz 10 --planner-hz 10 --duration "$duration" \
  --walk-m-s "${WALK_M_S:-1.6}" --walk-leg-m "${WALK_LEG_M:-250}" --stream \
  --cloud "$cloud" --json > "$out" 2> "$stem-loadtest.log"
echo "== $(date -u +%FT%TZ) done" >&2
sleep 11
kill "$sampler_pid" 2>/dev/null || true
sampler_pid=""
for f in "$stem-serve.log" "$stem-loadtest.log"; do
  [[ -s "$f" ]] || { rm -f "$f"; continue; }
  sed -i -E 's/\x1b\[[0-9;]*m//g' "$f"
  echo "== $f: $(wc -l < "$f") lines; WARN $(grep -c ' WARN ' "$f" || true), ERROR $(grep -c ' ERROR ' "$f" || true)" >&2
done
