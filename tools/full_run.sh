#!/usr/bin/env bash
# The full GRAB run at the paper's sizes (paper Sec. 5.1: N = 2048 object points, batch 256, 600k steps, lr 1e-5,
# the paper's loss weights), then its evaluation - one GPU or several (torchrun), resumable, the same code as the
# quick CPU runs (TrainConfig preset "paper" instead of "quick").
#
#   bash tools/full_run.sh grab                  # one GPU (--device cuda), or the CPU if there is none (slow)
#   GPUS=4 bash tools/full_run.sh grab           # torchrun --standalone --nproc_per_node=4 (DDP, same global batch)
#   SMOKE=1 bash tools/full_run.sh grab          # the same script at a tiny size on the CPU (tests/test_full_run.py)
#   EVAL=0 bash tools/full_run.sh grab           # train and export only (resume a run; evaluate later)
#
# Data: $CLICKDIFF_GRAB_DIR (GrabNet-format GRAB: train/val/test frames + object meshes; licensed, not here), else
# ../shared/data/grab_subset. Hand: $CLICKDIFF_MANO_DIR (real MANO, licensed) or the built-in stand-in.
# ARCTIC (paper Sec. 5, Table 2: N = 600, both hands): $CLICKDIFF_ARCTIC_DIR (ARCTIC's unpacked release with
# raw_seqs/ and meta/; licensed, not here), read by `clickdiff_lite.data.arctic`; the two-handed modules
# (`clickdiff_lite.models.bimanual`: semantic_scm.pt, contact.pt), then the Table 2 evaluation beside independent
# hands (`clickdiff_lite.evaluate_bimanual`).
#
# Every `clickdiff-lite train` resumes from <RUNS>/<name>/last.pt (written atomically every ckpt_every steps), so
# re-running the script after an interruption continues where it stopped; a finished module is skipped.
# Wall time per 10k steps on a GPU: not measured here (this project's machine has no GPU); measure it with the
# printed step rate of the first minutes and multiply (60 x 10k steps = the 600k of the paper).
# Outputs: <OUT>/semantic_scm.pt, contact.pt (+ contact_none.pt for GRAB) (EMA weights), <OUT>/eval_test.json, the table.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${1:-grab}
PY=${PY:-.venv/bin/python}
GPUS=${GPUS:-1}
SMOKE=${SMOKE:-0}
EVAL=${EVAL:-1}
OUT=${OUT:-runs/full_$DATA/checkpoints}
RUNS=${RUNS:-runs/full_$DATA}
case "$DATA" in
  grab) ;;
  arctic)
    if [ -z "${CLICKDIFF_ARCTIC_DIR:-}" ] || [ ! -d "${CLICKDIFF_ARCTIC_DIR}/raw_seqs" ]; then
      echo "ARCTIC: set CLICKDIFF_ARCTIC_DIR to ARCTIC's unpacked release (a folder with raw_seqs/ and meta/;" >&2
      echo "licensed, download it from arctic.is.tue.mpg.de), read by clickdiff_lite.data.arctic; got" >&2
      echo "'${CLICKDIFF_ARCTIC_DIR:-}'. Without ARCTIC: bash tools/train_bimanual.sh (synthetic two-hand data)." >&2
      exit 2
    fi ;;
  *) echo "usage: bash tools/full_run.sh grab|arctic   (GPUS=P for torchrun, SMOKE=1 for a CPU smoke run)" >&2
     exit 2 ;;
esac
if [ "$SMOKE" = "1" ]; then
  # the same commands at a tiny size: the quick preset, a few steps, the CPU, one thread
  PRESET=quick; STEPS=${STEPS:-8}; BATCH=4; NPTS=128; DEVICE=cpu; THREADS="--threads 1"
  EVAL_ARGS="--max-per-object 1 --n-per-condition 2 --steps 3 --no-diagnostics --no-calibration --no-volume"
  [ "$DATA" = "arctic" ] && EVAL_ARGS="--max-per-object 1 --n-per-condition 2 --steps 3"
else
  PRESET=paper; STEPS=${STEPS:-600000}; BATCH=${BATCH:-256}; NPTS=${NPTS:-2048}; DEVICE=${DEVICE:-auto}; THREADS=""
  EVAL_ARGS="--full"
  [ "$DATA" = "arctic" ] && { NPTS=${NPTS_ARCTIC:-600}; EVAL_ARGS=""; }
fi
mkdir -p "$OUT" "$RUNS"
if [ "$GPUS" -gt 1 ]; then
  LAUNCH=("$PY" -m torch.distributed.run --standalone "--nproc_per_node=$GPUS" -m clickdiff_lite.cli)
else
  LAUNCH=("$PY" -m clickdiff_lite.cli)
fi

train() {  # name, then clickdiff-lite train arguments
  local name=$1; shift
  local cmd=("${LAUNCH[@]}" train --data "$DATA" --preset "$PRESET" --steps "$STEPS" --batch-size "$BATCH"
             --n-points "$NPTS" --device "$DEVICE" $THREADS --out "$RUNS/$name" --export "$OUT/$name.pt" "$@")
  echo "[$(date +%H:%M:%S)] $name: ${cmd[*]}"
  "${cmd[@]}" 2>&1 | tee "$RUNS/$name.log" | grep -v "it/s" || true
  [ -f "$OUT/$name.pt" ] || { echo "$name did not finish: see $RUNS/$name.log (re-run to resume)" >&2; exit 1; }
}

echo "full $DATA run: preset $PRESET, N = $NPTS, batch $BATCH, $STEPS steps, $GPUS process(es), device $DEVICE"
train semantic_scm --module semantic --condition scm
train contact --module contact --condition scm
[ "$DATA" = "grab" ] && train contact_none --module contact --condition none  # ARCTIC's baseline: independent hands
if [ "$EVAL" = "0" ]; then
  echo "done: $OUT (EVAL=0: not evaluated; run again without EVAL=0 to evaluate)"
  exit 0
fi
echo "[$(date +%H:%M:%S)] eval"
"$PY" -m clickdiff_lite.cli eval --data "$DATA" --split test --checkpoint "$OUT" $EVAL_ARGS $THREADS \
  --json "$OUT/eval_test.json" | tee "$RUNS/eval_test.txt" | grep -v "it/s"
echo "done: $OUT (eval: $OUT/eval_test.json)"
