#!/usr/bin/env bash
# Train the bundled two-handed ClickDiff (clickdiff_lite.models.bimanual; paper Sec. 5 / Table 2) on the synthetic
# two-handed grasps (data_samples/synthetic_bimanual, N = 600 object points) and write it, with its Table 2
# evaluation, to data_samples/checkpoints/synthetic_bimanual/:
#   semantic_scm.pt   the Semantic Conditional Module with hands=2 (10-column SCM -> right | left contact maps)
#   contact.pt        the Contact Conditional Module with hands=2 (both maps -> right | left MANO params, 122-d)
#   eval_test.json    `clickdiff-lite eval --data synthetic-bimanual` (Table 2 layout, beside independent hands)
#   training_curves.png
# One torch thread, the runs one after the other (about 7 + 28 minutes on the shared 2-core machine); each resumes
# from runs/bundled_bimanual/<name>/last.pt when interrupted. The bundled contact module was trained to 6,000 steps and
# then extended to 10,000 on the same RUNS folder (a resume with a larger CON_STEPS recomputes the cosine schedule
# from there); one fresh CON_STEPS=10000 run is the same recipe in one go, not bit-identical.
# The semantic module without L_C (as the one-hand
# bundled checkpoints, tools/train_bundled.sh); the contact module with the paper's weights (2, 0.5, 1).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
OUT=${OUT:-data_samples/checkpoints/synthetic_bimanual}
RUNS=${RUNS:-runs/bundled_bimanual}
SEM_STEPS=${SEM_STEPS:-2500}
CON_STEPS=${CON_STEPS:-10000}
mkdir -p "$OUT" "$RUNS"
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
train() {  # name, then clickdiff-lite train arguments
  local name=$1; shift
  local t0=$(date +%s)
  nice -n 10 "$PY" -m clickdiff_lite.cli train --data synthetic-bimanual --condition scm --preset quick \
    --ema-decay 0.999 --threads 1 --out "$RUNS/$name" --export "$OUT/$name.pt" "$@" > "$RUNS/$name.log" 2>&1
  echo "$name: $(( $(date +%s) - t0 )) s wall ($(grep '^done' "$RUNS/$name.log" | tail -n 1))"
}
train semantic_scm --module semantic --steps "$SEM_STEPS" --batch-size 32 --lambda-beta 0
train contact --module contact --steps "$CON_STEPS" --batch-size 64
"$PY" -m clickdiff_lite.evaluate curves "$OUT"
nice -n 10 "$PY" -m clickdiff_lite.cli eval --data synthetic-bimanual --split test --threads 1 --checkpoint "$OUT" \
  --json "$OUT/eval_test.json"
