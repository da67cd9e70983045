# syntax=docker/dockerfile:1
#
# unrealnet container image. Build from the repository root:
#
#   docker build -f deploy/Dockerfile -t unrealnet:local .
#
# BuildKit (the default builder since Docker 23) also reads
# deploy/Dockerfile.dockerignore, which keeps target/, .venv/, data and the
# like out of the build context.
#
# Stages:
#   ort      - the ONNX Runtime shared library, extracted from the PyPI wheel
#              onnxruntime==${ORT_VERSION} (the version the `ort` crate is
#              pinned to; see crates/unrealnet-service/src/model/runtime.rs and scripts/setup.sh).
#   builder  - `cargo build --release --locked` of the Cargo workspace (the
#              root package plus crates/* and clients/rust; the generated
#              gRPC code comes from crates/unrealnet-proto/build.rs).
#   runtime  - debian:bookworm-slim, non-root (uid 10001), binary, library,
#              model and a default config.

ARG RUST_IMAGE=rust:1.95-bookworm
ARG PYTHON_IMAGE=python:3.11-slim-bookworm
ARG RUNTIME_IMAGE=debian:bookworm-slim

# ---------------------------------------------------------------------------
FROM ${PYTHON_IMAGE} AS ort
# Must match ORT_VERSION in crates/unrealnet-service/src/model/runtime.rs and scripts/setup.sh
# (deploy/validate.py compares this with setup.sh).
ARG ORT_VERSION=1.31.1
WORKDIR /ort
# The wheel is a zip: Python's zipfile module unpacks it (no `unzip`
# package), then the one pinned member is copied out; a wheel without it
# fails the build here.
RUN python -m pip download --no-cache-dir --no-deps --only-binary=:all: \
        --dest /ort/wheel "onnxruntime==${ORT_VERSION}" \
 && python -m zipfile -e /ort/wheel/onnxruntime-*.whl /ort/unpacked \
 && cp "/ort/unpacked/onnxruntime/capi/libonnxruntime.so.${ORT_VERSION}" /ort/ \
 && rm -rf /ort/wheel /ort/unpacked

# ---------------------------------------------------------------------------
FROM ${RUST_IMAGE} AS builder
WORKDIR /build
# 1 (default): strip debug info from the binary (about 144 MB -> 28 MB).
# 0: keep the release profile's line tables (backtraces, perf).
ARG STRIP=1
# The whole (filtered) context: the workspace manifests, src/, crates/,
# clients/rust/, proto/ and what the build compiles in (web/, crates/unrealnet-core/profiles/).
COPY . .
# The registry and target caches survive between builds (BuildKit cache
# mounts); the binary is copied out of the cached target/ into the layer.
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/usr/local/cargo/git \
    --mount=type=cache,target=/build/target \
    cargo build --release --locked --bin unrealnet \
 && install -D -m 0755 target/release/unrealnet /out/unrealnet \
 && if [ "${STRIP}" = "1" ]; then strip --strip-debug /out/unrealnet; fi

# ---------------------------------------------------------------------------
FROM ${RUNTIME_IMAGE} AS runtime
ARG ORT_VERSION=1.31.1
# libstdc++6 and libgcc-s1: needed by libonnxruntime.so (the binary itself
# needs only libc, libm and libgcc_s). ca-certificates: for TLS Zenoh
# endpoints. openssl: the health check's TLS client (s_client). No
# curl/wget: the plaintext fallback uses bash's /dev/tcp.
# Not version-pinned (DL3008): Debian drops superseded versions from its
# mirrors at each point release, so exact pins break rebuilds; the base
# image tag pins the release.
# hadolint ignore=DL3008
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates libstdc++6 libgcc-s1 openssl \
 && rm -rf /var/lib/apt/lists/* \
 && groupadd --system --gid 10001 unrealnet \
 && useradd --system --uid 10001 --gid 10001 --home-dir /var/lib/unrealnet \
        --create-home --shell /usr/sbin/nologin unrealnet

COPY --from=builder /out/unrealnet /usr/local/bin/unrealnet
COPY --from=ort /ort/libonnxruntime.so.${ORT_VERSION} /usr/lib/unrealnet/libonnxruntime.so.${ORT_VERSION}
COPY models/unrealnet-v1.onnx /usr/share/unrealnet/models/unrealnet-v1.onnx
COPY crates/unrealnet-core/profiles/ /usr/share/unrealnet/profiles/
COPY deploy/unrealnet.toml /etc/unrealnet/unrealnet.toml
# the standalone listener's login (zenoh.config_file in unrealnet.toml)
COPY deploy/zenoh/listener-login.json5 /etc/unrealnet/zenoh-listener.json5

# The explicit path wins over the built-in lookup (which would also find
# /usr/lib/unrealnet/); see crates/unrealnet-service/src/model/runtime.rs.
ENV UNREALNET_ORT_LIB=/usr/lib/unrealnet/libonnxruntime.so.${ORT_VERSION}
# glibc's allocator held to two arenas: with its default (8 per core) the
# resident size of a walking fleet grows by about 40 % (docs/reliability.md,
# "A 1 km walk"); glibc reads it at process start.
ENV MALLOC_ARENA_MAX=2

USER 10001:10001
WORKDIR /var/lib/unrealnet

# HTTP (web view, /healthz, /readyz, /metrics), gRPC, Zenoh (peer mode listen).
EXPOSE 8080 8081 50051 7447

# `serve` shuts down gracefully on SIGINT (Ctrl-C). As PID 1 with no SIGTERM
# handler it would ignore `docker stop`'s default SIGTERM until the SIGKILL.
STOPSIGNAL SIGINT

# GET /healthz on the health listener (server.health_addr = 0.0.0.0:8081 in
# deploy/unrealnet.toml: plain HTTP, no token, its own connection limits, so
# a neighbour holding the API's per-IP slots cannot fail the check), over
# bash's /dev/tcp. No curl or wget in the image.
HEALTHCHECK --interval=15s --timeout=3s --start-period=20s --retries=3 \
    CMD ["bash", "-c", "exec 3<>/dev/tcp/127.0.0.1/8081 && printf 'GET /healthz HTTP/1.0\\r\\nHost: localhost\\r\\n\\r\\n' >&3 && head -n 1 <&3 | grep -q ' 200 '"]

ENTRYPOINT ["unrealnet"]
CMD ["serve", "--config", "/etc/unrealnet/unrealnet.toml"]
