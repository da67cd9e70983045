#!/usr/bin/env bash
# Regenerates the committed protobuf/gRPC stubs in unrealnet_client/_pb from
# the repository's proto/ (needs grpcio-tools: pip install './clients/python[dev]').
#
#   clients/python/generate.sh            # uses `python` on PATH
#   PYTHON=.venv/bin/python clients/python/generate.sh
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
python="${PYTHON:-python}"
out="$here/unrealnet_client/_pb"

rm -f "$out"/unrealnet/v1/unrealnet_pb2*.py "$out"/unrealnet/v1/unrealnet_pb2*.pyi
mkdir -p "$out/unrealnet/v1"
"$python" -m grpc_tools.protoc -I "$repo/proto" \
  --python_out="$out" --grpc_python_out="$out" --pyi_out="$out" \
  "$repo/proto/unrealnet/v1/unrealnet.proto"

# protoc writes absolute imports (`from unrealnet.v1 import unrealnet_pb2`),
# which only work with _pb on sys.path; make them relative to the package.
sed -i -E 's/^from unrealnet\.v1 import unrealnet_pb2 as /from . import unrealnet_pb2 as /' \
  "$out/unrealnet/v1/unrealnet_pb2_grpc.py"
# ... and name the message classes' module after where they really live.
sed -i -E "s/'unrealnet\.v1\.unrealnet_pb2'/'unrealnet_client._pb.unrealnet.v1.unrealnet_pb2'/" \
  "$out/unrealnet/v1/unrealnet_pb2.py"

for d in "$out" "$out/unrealnet" "$out/unrealnet/v1"; do
  [ -f "$d/__init__.py" ] || : > "$d/__init__.py"
done
echo "generated stubs in $out"
