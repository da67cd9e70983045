# Sourced by distill_v2.sh and distill_v3.sh (from the repository root, RUN
# and TEACHER set): the model-2.0 training shards of phases 2 and 3,
# regenerated from their seeds if missing, the teacher copied into RUN, and
# the working directory training/.
[ -d data/v2b/env11 ] || OUT=data/v2b bash training/scripts/datagen_v2_phase2.sh
[ -d data/v2c/env100011 ] || OUT=data/v2c bash training/scripts/datagen_v2_phase3.sh
mkdir -p "$RUN"
cp "$TEACHER" "$RUN/teacher.onnx"
cd training
