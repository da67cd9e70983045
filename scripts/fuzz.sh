#!/usr/bin/env bash
# Longer fuzzing of every decoder of untrusted bytes (docs/reliability.md,
# "Fuzzing").
#
# 1. The stable fuzz tests (crates/unrealnet-core/tests/fuzz/, and the
#    protobuf paths in tests/it/fuzz_proto.rs with PROTO=1) with many more
#    cases, under an address-space cap so a decoder that allocates from a
#    bad size fails its process instead of the machine.
# 2. If `cargo +nightly fuzz` is there, each libFuzzer target in fuzz/ for
#    SECONDS_PER_TARGET seconds.
#
#   UNREALNET_FUZZ_CASES=100000 bash scripts/fuzz.sh
#
# Environment: UNREALNET_FUZZ_CASES (cases per decoder, default 20000),
# UNREALNET_FUZZ_SEED (default: the date as YYYYMMDD, so each day's run
# differs and a failure names the seed that replays it), FUZZ_MEM (the cap,
# default 4G), SECONDS_PER_TARGET (default 60), PROTO=1 to include the
# protobuf test (builds the main integration-test binary), SKIP_STABLE=1 to
# run only the libFuzzer targets, TARGETS="pcd ply" to run only those.
set -euo pipefail
cd "$(dirname "$0")/.."

export UNREALNET_FUZZ_CASES="${UNREALNET_FUZZ_CASES:-20000}"
export UNREALNET_FUZZ_SEED="${UNREALNET_FUZZ_SEED:-$(date +%Y%m%d)}"
FUZZ_MEM="${FUZZ_MEM:-4G}"
SECONDS_PER_TARGET="${SECONDS_PER_TARGET:-60}"

cap() {
    if command -v prlimit >/dev/null; then
        prlimit --as="$(numfmt --from=iec "$FUZZ_MEM")" -- "$@"
    else
        (ulimit -v "$(( $(numfmt --from=iec "$FUZZ_MEM") / 1024 ))" && "$@")
    fi
}

if [ "${SKIP_STABLE:-0}" != 1 ]; then
    echo "== stable fuzz tests: $UNREALNET_FUZZ_CASES cases per decoder, seed $UNREALNET_FUZZ_SEED, cap $FUZZ_MEM"
    cargo test -p unrealnet-core --test fuzz --no-run
    bin="$(cargo test -p unrealnet-core --test fuzz --no-run --message-format=json 2>/dev/null \
        | sed -n 's/.*"executable":"\([^"]*\)".*/\1/p' | tail -1)"
    start=$(date +%s)
    cap "$bin" --test-threads=2 --nocapture fuzz_
    echo "== stable fuzz tests took $(( $(date +%s) - start )) s"
fi

if [ "${PROTO:-0}" = 1 ]; then
    cargo test --test tests --no-run
    tbin="$(cargo test --test tests --no-run --message-format=json 2>/dev/null \
        | sed -n 's/.*"executable":"\([^"]*\)".*/\1/p' | tail -1)"
    cap "$tbin" --nocapture fuzz_proto
fi

if cargo +nightly fuzz --help >/dev/null 2>&1; then
    for t in ${TARGETS:-$(cargo +nightly fuzz list --fuzz-dir fuzz)}; do
        echo "== libFuzzer: $t for $SECONDS_PER_TARGET s"
        mkdir -p "fuzz/corpus/$t"
        # seed an empty corpus with the fixtures of that decoder
        if [ -z "$(ls -A "fuzz/corpus/$t")" ]; then
            case "$t" in
                pcd) cp tests/fixtures/*.pcd "fuzz/corpus/$t/" ;;
                ply) cp tests/fixtures/*.ply "fuzz/corpus/$t/" ;;
                las) cp tests/fixtures/cloud.la? tests/fuzz_corpus/las/*.laz "fuzz/corpus/$t/" ;;
                e57) cp tests/fixtures/*.e57 "fuzz/corpus/$t/" ;;
                kitti) cp tests/fixtures/cloud.kitti.bin "fuzz/corpus/$t/" ;;
                sidecar) python3 -c 'import struct,sys; j=open("tests/fixtures/cloud_sidecar.json","rb").read(); b=open("tests/fixtures/cloud_sidecar.bin","rb").read(); sys.stdout.buffer.write(struct.pack("<H",len(j))+j+b)' > "fuzz/corpus/$t/cloud_sidecar" ;;
                pointcloud2) cp tests/fixtures/ros/cloud*.cdr tests/fixtures/ros/bad_*.cdr "fuzz/corpus/$t/" ;;
                odometry|pose_stamped) cp tests/fixtures/ros/odometry*.cdr tests/fixtures/ros/pose_stamped.cdr "fuzz/corpus/$t/" ;;
                pose_with_covariance_stamped) cp tests/fixtures/ros/pose_with_covariance_stamped*.cdr tests/fixtures/ros/odometry*.cdr "fuzz/corpus/$t/" ;;
                tf_message) cp tests/fixtures/ros_out/tf_message.cdr "fuzz/corpus/$t/" ;;
            esac
        fi
        cargo +nightly fuzz run --fuzz-dir fuzz "$t" "fuzz/corpus/$t" \
            -- -max_total_time="$SECONDS_PER_TARGET" -rss_limit_mb=2048 -malloc_limit_mb=2048
    done
else
    echo "== cargo +nightly fuzz not installed: libFuzzer targets skipped (fuzz/)"
fi
