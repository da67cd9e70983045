#!/usr/bin/env bash
# Loads the web view in headless Chromium (Debian's `chromium`) against a
# running demo and checks that the map canvas shows data, not a blank; saves a
# screenshot. The demo's robot speaks ROS 2 (`demo --ros`: PointCloud2,
# Odometry and /tf_static over rmw_zenoh keys), so the check also covers a
# robot that came in as ROS. Usage: scripts/webview_check.sh [BIN] [OUT_PNG]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN="${1:-target/release/unrealnet}"
PNG="${2:-out/web_view.png}"
CHROMIUM="${CHROMIUM:-$(command -v chromium || command -v chromium-browser || true)}"
[ -n "$CHROMIUM" ] || { echo "error: chromium not found (apt-get install chromium)" >&2; exit 1; }
HTTP=127.0.0.1:18480 GRPC=127.0.0.1:18451 ZEN=tcp/127.0.0.1:18447
mkdir -p "$(dirname "$PNG")"
"$BIN" demo --ros --duration 300 --http-addr $HTTP --grpc-addr $GRPC --zenoh-listen $ZEN > out/webview_demo.log 2>&1 &
DEMO=$!
trap 'kill $DEMO 2>/dev/null || true' EXIT
# wait until the robot has fused a few scans
for _ in $(seq 1 120); do
  if curl -fs "http://$HTTP/v1/robots" 2>/dev/null | grep -q '"scans_fused":[1-9][0-9]*'; then break; fi
  sleep 0.5
done
sleep 3
# the demo configures its walker's lidar: the in_view policy answers for its robot
IN_VIEW=$(curl -fs "http://$HTTP/v1/robots/demo_robot/costmap?profile=spot&unknown=in_view" || true)
printf '%s' "$IN_VIEW" | grep -q '"unknown":"in_view"' \
  || { echo "error: the demo robot's in_view cost map failed: ${IN_VIEW:0:300}" >&2; exit 1; }
echo "web view: the demo robot's in_view cost map answers"
URL="http://$HTTP/?robot=demo_robot&layer=elevation"
FLAGS=(--headless --no-sandbox --disable-gpu --disable-quic --no-first-run --disable-background-networking
       --disable-component-update --disable-sync --virtual-time-budget=8000)
# a fresh Chromium profile can stall on its first start: bound each run and retry
cells=0; ready=0
for attempt in 1 2 3; do
  DOM=$(timeout 60 "$CHROMIUM" "${FLAGS[@]}" --user-data-dir="$(mktemp -d)" --dump-dom "$URL" 2>/dev/null || true)
  cells=$(printf '%s' "$DOM" | grep -o 'data-drawn-cells="[0-9]*"' | head -1 | grep -o '[0-9]*' || true)
  cells=${cells:-0}
  ready=$(printf '%s' "$DOM" | grep -c 'data-ready="1"' || true)
  [ "$ready" -ge 1 ] && [ "$cells" -gt 100 ] && break
  echo "web view: attempt $attempt saw ready=$ready cells=$cells, retrying" >&2
done
timeout 60 "$CHROMIUM" "${FLAGS[@]}" --user-data-dir="$(mktemp -d)" --window-size=1400,900 --screenshot="$PNG" "$URL" >/dev/null 2>&1 || true
echo "web view: ready=$ready drawn cells=$cells screenshot=$PNG"
[ "$ready" -ge 1 ] && [ "$cells" -gt 100 ] || { echo "error: the map canvas shows no data" >&2; exit 1; }
