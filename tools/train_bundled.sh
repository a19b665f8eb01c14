#!/usr/bin/env bash
# Train the bundled ClickDiff checkpoints of one dataset and write them to data_samples/checkpoints/<data>/:
#   semantic_scm.pt   Semantic Conditional Module conditioned on the SCM
#   contact.pt        Contact Conditional Module conditioned on the contact map and the SCM (the dual model's second
#                     stage; CON_FLAGS: beyond the paper, docs/headroom.md)
#   contact_map_only.pt  the same conditioned on the contact map only (paper Eq. 3; CON_FLAGS="" gives it as contact.pt)
#   contact_none.pt   the same contact architecture trained without any contact condition (unconditioned baseline)
#   semantic_none.pt  (only with WITH_SEMANTIC_NONE=1) the semantic module without a condition
#   training_curves.png, README.md (sizes, steps, times and the exact command of each checkpoint)
#
# Usage:  bash tools/train_bundled.sh synthetic|grab
# The step counts and batch sizes below are the ones the bundled checkpoints were trained with (override them
# with the environment variables; the synthetic ones: SEM_STEPS=20000 CON_STEPS=30000). Two trainings run at a time
# with one torch thread each (a 2-core machine); every run resumes from runs/bundled_<data>/<name>/last.pt when
# interrupted. The semantic module is trained without L_C (SEM_LAMBDA_BETA=0): every form of L_C made its sampled
# maps worse on GRAB (DDIM-40 IoU with the ground truth 0.22 literal / 0.29 "gt" / 0.38 "union" vs 0.60 without,
# 1500 steps; clickdiff_lite.losses), so the paper's weight 0.5 is an option (SEM_LAMBDA_BETA=0.5), not the recipe.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${1:-synthetic}
PY=${PY:-.venv/bin/python}
OUT=${OUT:-data_samples/checkpoints/$DATA}
RUNS=${RUNS:-runs/bundled_$DATA}
SEM_STEPS=${SEM_STEPS:-15000}
SEM_BATCH=${SEM_BATCH:-32}
SEM_LAMBDA_BETA=${SEM_LAMBDA_BETA:-0}
CON_STEPS=${CON_STEPS:-20000}
CON_BATCH=${CON_BATCH:-64}
CON_FLAGS=${CON_FLAGS:---contact-pool moments --scm-condition}
EMA=${EMA:-0.999}
THREADS=${THREADS:-1}
mkdir -p "$OUT" "$RUNS"

train() {  # name, then clickdiff-lite train arguments
  local name=$1; shift
  local t0=$(date +%s)
  nice -n 10 "$PY" -m clickdiff_lite.cli train --data "$DATA" --preset quick --ema-decay "$EMA" --threads "$THREADS" \
    --out "$RUNS/$name" --export "$OUT/$name.pt" "$@" > "$RUNS/$name.log" 2>&1
  echo "$name: $(( $(date +%s) - t0 )) s wall ($(tail -n 2 "$RUNS/$name.log" | head -n 1))"
}

echo "training the bundled $DATA checkpoints into $OUT (logs in $RUNS/)"
start=$(date +%s)
train semantic_scm --module semantic --condition scm --steps "$SEM_STEPS" --batch-size "$SEM_BATCH" \
  --lambda-beta "$SEM_LAMBDA_BETA" &
p1=$!
# shellcheck disable=SC2086 - CON_FLAGS is a list of flags
train contact --module contact --condition scm --steps "$CON_STEPS" --batch-size "$CON_BATCH" $CON_FLAGS &
p2=$!
wait $p2
if [ -n "$CON_FLAGS" ]; then  # the paper's map-only module beside it, while the semantic module trains
  train contact_map_only --module contact --condition scm --steps "$CON_STEPS" --batch-size "$CON_BATCH"
fi
train contact_none --module contact --condition none --steps "$CON_STEPS" --batch-size "$CON_BATCH" &
p3=$!
wait $p1
if [ "${WITH_SEMANTIC_NONE:-0}" = "1" ]; then
  train semantic_none --module semantic --condition none --steps "$SEM_STEPS" --batch-size "$SEM_BATCH" \
    --lambda-beta "$SEM_LAMBDA_BETA"
fi
wait $p3
echo "all trainings: $(( $(date +%s) - start )) s wall"
"$PY" -m clickdiff_lite.evaluate curves "$OUT" | tee "$RUNS/summary.md"
{
  echo "# Bundled ClickDiff checkpoints ($DATA)"
  echo
  echo "EMA weights only (\`clickdiff_lite.pipeline.export_checkpoint\`). Stand-in hand (not MANO)."
  echo "Trained with \`bash tools/train_bundled.sh $DATA\` (SEM_STEPS=$SEM_STEPS SEM_BATCH=$SEM_BATCH SEM_LAMBDA_BETA=$SEM_LAMBDA_BETA"
  echo "CON_STEPS=$CON_STEPS CON_BATCH=$CON_BATCH CON_FLAGS=\"$CON_FLAGS\" EMA=$EMA, two runs at a time, $THREADS torch thread each);"
  echo "the exact command of each file is below. Evaluate with \`clickdiff-lite eval --data $DATA --split test\`."
  echo
  tail -n +2 "$RUNS/summary.md"
  echo
  echo "![training curves](training_curves.png)"
} > "$OUT/README.md"
echo "wrote $OUT/README.md"
