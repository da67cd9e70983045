#!/usr/bin/env bash
# The issue-27 soak (docs/reliability.md, "Soak with auth, TLS and ROS 2"):
# `unrealnet serve` with [auth], [tls] and a Zenoh listener that asks for a
# login (docs/soak/soak-auth-tls-ros2.toml), and `unrealnet loadtest
# --connect` against it: 4 robots x 10 Hz (the first 2 publishing ROS 2
# PointCloud2 + Odometry, the other 2 RobotCloud), the planner at 10 Hz per
# robot, --hostile, the machine load logged every 30 s beside the JSON.
#
#   docs/soak/run-auth-tls-ros2.sh [DURATION_S] [OUT_JSON]
#     DURATION_S  default 600
#     OUT_JSON    default docs/soak/soak-<UTC date>-auth-tls-ros2.json; the
#                 machine load goes to <OUT_JSON without .json>-machine-load.txt
#                 and a summary of the server's and the load generator's
#                 logs to ...-logs.txt
#   env: BIN (default target/release/unrealnet), CLOUD (default the 0.25-scaled
#   Ouster frame), PORT_BASE (default 17400: Zenoh +47, gRPC +51, HTTP +80),
#   HOSTILE (default 1; 0: the control run, the same load without --hostile)
#
# No secret is committed or kept: the CA, the server certificate, the tokens
# file, the planner token, the Zenoh login dictionary and the robots' Zenoh
# config are made here with openssl into a temporary folder (mode 0700),
# given to the server through UNREALNET_* variables and to the load
# generator through --tls-ca, --token-file and --zenoh-config, and deleted
# at the end. Run from the repository root; needs openssl and sha256sum.
set -euo pipefail
for tool in openssl sha256sum curl; do
  command -v "$tool" >/dev/null || { echo "needs $tool" >&2; exit 1; }
done
duration="${1:-600}"
out="${2:-docs/soak/soak-$(date -u +%F)-auth-tls-ros2.json}"
bin="${BIN:-target/release/unrealnet}"
cloud="${CLOUD:-../shared/data/real/ouster_os1_128_seq/frame0.bin@0.25}"
base="${PORT_BASE:-17400}"
zport=$((base + 47)) gport=$((base + 51)) hport=$((base + 80))
stem="${out%.json}"
hostile="--hostile"
[[ "${HOSTILE:-1}" == 0 ]] && hostile="--stream"
mkdir -p "$(dirname "$out")"
config="docs/soak/soak-auth-tls-ros2.toml"
[[ -x "$bin" ]] || { echo "no $bin: cargo build --release --bin unrealnet" >&2; exit 1; }

secrets="$(mktemp -d)"
server_pid="" logger_pid=""
cleanup() {
  [[ -n "$logger_pid" ]] && kill "$logger_pid" 2>/dev/null || true
  if [[ -n "$server_pid" ]]; then
    kill -INT "$server_pid" 2>/dev/null || true
    wait "$server_pid" 2>/dev/null || true
  fi
  rm -rf "$secrets"
}
trap cleanup EXIT
chmod 700 "$secrets"
(
  cd "$secrets"
  umask 077
  # a CA and a server certificate for localhost / 127.0.0.1, signed by it
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days 2 \
    -subj "/CN=unrealnet soak CA" -keyout ca.key -out ca.crt 2>/dev/null
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -subj "/CN=localhost" -keyout tls.key -out tls.csr 2>/dev/null
  printf 'subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\nkeyUsage=digitalSignature\nextendedKeyUsage=serverAuth\n' > tls.ext
  openssl x509 -req -in tls.csr -CA ca.crt -CAkey ca.key -CAcreateserial -days 2 \
    -extfile tls.ext -out tls.crt 2>/dev/null
  # tokens: the planner's is the load generator's (cost maps, ListRobots,
  # the stream); load-fleet is the robots' entry, its name the Zenoh login
  planner="unrealnet_$(openssl rand -hex 32)"
  fleet="unrealnet_$(openssl rand -hex 32)"
  printf '%s\n' "$planner" > planner.token
  hash() { printf '%s' "$1" | sha256sum | cut -d' ' -f1; }
  {
    printf '[[tokens]]\nname = "load-fleet"\nsha256 = "%s"\nrole = "robot"\nrobots = ["load-*"]\n\n' "$(hash "$fleet")"
    printf '[[tokens]]\nname = "soak-planner"\nsha256 = "%s"\nrole = "planner"\n' "$(hash "$planner")"
  } > tokens.toml
  # the Zenoh login: the listener's dictionary and the robots' config
  password="$(openssl rand -hex 24)"
  printf 'load-fleet:%s\n' "$password" > zenoh-dict.txt
  printf '{ transport: { auth: { usrpwd: { dictionary_file: "%s" } } } }\n' "$secrets/zenoh-dict.txt" > zenoh-listener.json5
  printf '{ transport: { auth: { usrpwd: { user: "load-fleet", password: "%s" } } } }\n' "$password" > robot-zenoh.json5
)

echo "== $(date -u +%FT%TZ) serve ($config; Zenoh tcp/127.0.0.1:$zport, gRPC :$gport, HTTPS :$hport)" >&2
UNREALNET_AUTH_TOKENS_FILE="$secrets/tokens.toml" \
UNREALNET_TLS_CERT_FILE="$secrets/tls.crt" \
UNREALNET_TLS_KEY_FILE="$secrets/tls.key" \
UNREALNET_ZENOH_CONFIG_FILE="$secrets/zenoh-listener.json5" \
UNREALNET_ZENOH_LISTEN="tcp/127.0.0.1:$zport" \
UNREALNET_GRPC_ADDR="127.0.0.1:$gport" \
UNREALNET_HTTP_ADDR="127.0.0.1:$hport" \
NO_COLOR=1 \
  "$bin" serve --config "$config" 2> "$secrets/serve.log" &
server_pid=$!
for _ in $(seq 120); do
  if curl -sf --cacert "$secrets/ca.crt" "https://127.0.0.1:$hport/readyz" >/dev/null; then break; fi
  kill -0 "$server_pid" 2>/dev/null || { cat "$secrets/serve.log" >&2; exit 1; }
  sleep 0.5
done
curl -sf --cacert "$secrets/ca.crt" "https://127.0.0.1:$hport/readyz" >/dev/null \
  || { echo "the server did not get ready" >&2; tail -20 "$secrets/serve.log" >&2; exit 1; }
# plaintext and anonymous are refused (checked once, before the load)
if curl -sf "http://127.0.0.1:$hport/healthz" >/dev/null 2>&1; then
  echo "plain HTTP answered with [tls] on" >&2; exit 1
fi
code="$(curl -s -o /dev/null -w '%{http_code}' --cacert "$secrets/ca.crt" "https://127.0.0.1:$hport/v1/robots" || true)"
echo "== anonymous GET /v1/robots over TLS: HTTP $code (401 expected)" >&2

# the machine load every 30 s: load average, then the 5 busiest processes
(
  while :; do
    printf '== %s loadavg %s\n' "$(date -u +%T)" "$(cut -d' ' -f1-3 /proc/loadavg)"
    ps -eo pcpu=,comm= --sort=-pcpu | head -5 | tr -s ' ' | sed 's/^ //' | tr '\n' ';'
    echo
    sleep 30
  done
) > "$stem-machine-load.txt" &
logger_pid=$!

echo "== $(date -u +%FT%TZ) loadtest for $duration s -> $out" >&2
NO_COLOR=1 "$bin" loadtest --connect "tcp/127.0.0.1:$zport" --grpc "127.0.0.1:$gport" \
  --http "127.0.0.1:$hport" --server-pid "$server_pid" \
  --tls-ca "$secrets/ca.crt" --token-file "$secrets/planner.token" \
  --zenoh-config "$secrets/robot-zenoh.json5" \
  --robots 4 --ros2-robots 2 --hz 10 --planner-hz 10 --duration "$duration" \
  --cloud "$cloud" $hostile --json > "$out" 2> "$secrets/loadtest.log"
echo "== $(date -u +%FT%TZ) done" >&2

kill "$logger_pid" 2>/dev/null || true
logger_pid=""
# what the server and the load generator logged: counts, the first lines,
# the WARN/ERROR messages by count (numbers folded); the logs name token
# entries, never tokens (any token-shaped string is masked anyway)
summary() {
  local name="$1" log="$2"
  sed -i -E 's/\x1b\[[0-9;]*m//g' "$log"
  echo "== $name log: $(wc -l < "$log") lines, $(wc -c < "$log") bytes"
  for level in ERROR WARN INFO; do
    echo "$level: $(grep -c " $level " "$log" || true)"
  done
  echo "-- first 20 lines"
  head -20 "$log"
  echo "-- WARN/ERROR messages by count (numbers folded)"
  grep -E " (WARN|ERROR) " "$log" | sed -E 's/^[^ ]+ +//; s/[0-9]+/N/g' | sort | uniq -c | sort -rn | head -20 || true
}
{
  summary server "$secrets/serve.log"
  summary loadtest "$secrets/loadtest.log"
} | sed -E 's/unrealnet_[0-9a-f]{64}/<token>/g' > "$stem-logs.txt"
