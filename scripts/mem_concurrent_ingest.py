"""Peak RSS of `unrealnet serve` under 6 concurrent 60 MB IngestCloud calls,
without a token and with one (issue 27, item 2; docs/reliability.md).

    .venv/bin/python scripts/mem_concurrent_ingest.py target/debug/unrealnet [BUDGET_BYTES]

Starts the server with [auth] on (a temporary admin token), Zenoh off and
`server.max_request_bytes_in_flight = BUDGET_BYTES` (default 268435456),
then prints each round's answers and the server's VmHWM before and after.
"""
import os, subprocess, sys, time, threading, hashlib, tempfile, socket
import grpc
import unrealnet_client  # noqa: F401 (puts the generated modules on the path)
from unrealnet_client._pb.unrealnet.v1 import unrealnet_pb2 as pb, unrealnet_pb2_grpc as rpc

def port():
    s = socket.socket(); s.bind(("127.0.0.1", 0)); p = s.getsockname()[1]; s.close(); return p

def hwm(pid):
    for l in open(f"/proc/{pid}/status"):
        if l.startswith(("VmHWM", "VmRSS")): yield l.split()[0], int(l.split()[1]) / 1024

tok = "mem-admin-token"
d = tempfile.mkdtemp()
open(f"{d}/tokens.toml", "w").write(f'[[tokens]]\nname = "a"\nsha256 = "{hashlib.sha256(tok.encode()).hexdigest()}"\nrole = "admin"\n')
g, h = port(), port()
env = dict(os.environ, UNREALNET_AUTH_ENABLED="true", UNREALNET_AUTH_TOKENS_FILE=f"{d}/tokens.toml")
cfg = f"{d}/c.toml"
open(cfg, "w").write(f"[server]\nmax_request_bytes_in_flight = {int(sys.argv[2]) if len(sys.argv) > 2 else 268435456}\n")
srv = subprocess.Popen([sys.argv[1], "serve", "--config", cfg, "--no-zenoh", "--grpc-addr", f"127.0.0.1:{g}", "--http-addr", f"127.0.0.1:{h}"],
                       env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
time.sleep(6)
big = pb.RobotCloud(robot_id="r1", cloud=pb.PointCloud(xyz_m=[0.5] * (15_000_000)))
msg = big.SerializeToString()
print(f"message {len(msg)/1e6:.1f} MB")
opts = [("grpc.max_send_message_length", 100 << 20), ("grpc.max_receive_message_length", 100 << 20)]

def call(md, out):
    ch = grpc.insecure_channel(f"127.0.0.1:{g}", options=opts)
    stub = rpc.UnrealnetStub(ch)
    try:
        stub.IngestCloud(big, metadata=md, timeout=60)
        out.append("OK")
    except grpc.RpcError as e:
        out.append(e.code().name + (" (budget)" if "in flight" in (e.details() or "") else " (max_points)" if "max_points" in (e.details() or "") else ""))

for label, md in [("no token", None), ("admin token", [("authorization", f"Bearer {tok}")])]:
    before = dict(hwm(srv.pid))
    out = []
    ts = [threading.Thread(target=call, args=(md, out)) for _ in range(6)]
    t0 = time.time()
    [t.start() for t in ts]; [t.join() for t in ts]
    after = dict(hwm(srv.pid))
    print(f"{label}: {sorted(out)} in {time.time()-t0:.1f} s; peak RSS {before['VmHWM:']:.0f} -> {after['VmHWM:']:.0f} MiB (+{after['VmHWM:']-before['VmHWM:']:.0f})")
srv.terminate(); srv.wait()
