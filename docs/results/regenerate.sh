#!/usr/bin/env bash
# Regenerate docs/results from the committed test sets and the shipped model (README.md here).
#   docs/results/regenerate.sh [CHECKPOINT]
# Resumable: rerun the same command after an interrupt; finished method runs are kept in raw/.
# Both test sets run side by side, one process per set at 1 torch thread (the 2-core CPU).
set -euo pipefail
cd "$(dirname "$0")/../.."
CKPT="${1:-models/m2diffuser_cpu}"
EVAL=".venv/bin/m2diffuser-eval"
OUT="docs/results"
[ -f "$OUT/raw.tar.gz" ] && [ ! -d "$OUT/raw" ] && tar xzf "$OUT/raw.tar.gz" -C "$OUT"

# Tables II-IV: the expert and the planner's default (M2Diffuser w/ opt. + polish) on every task of both
# sets; the paper's method alone (guided-raw: w/ opt.; unguided-raw: w/o opt.; the 50-step DDPM, no polish)
# on the first 100 tasks of each (set, task), with 8 candidates. Grasping and placement are judged in MuJoCo
# (--physics), the geometric verdicts kept beside them.
for s in one two; do
  ( nice -n 10 "$EVAL" --task all --set "$s" --methods guided-raw,unguided-raw --physics --checkpoint "$CKPT" \
        --limit 100 --num-candidates 8 --threads 1 --out "$OUT" --no-progress --no-plots
    nice -n 10 "$EVAL" --task all --set "$s" --methods expert,guided --physics --checkpoint "$CKPT" \
        --threads 1 --out "$OUT" --no-progress --no-plots ) &
done
wait
# The baselines without the prior (no model: these rows do not change with it): OMPL on every goal-reaching
# task (scan and ground-truth collision models), Langevin without the prior (Table V) on the first 10.
for s in one two; do
  ( nice -n 10 "$EVAL" --task goal --set "$s" --methods ompl,ompl-gt --threads 1 --out "$OUT" --no-progress
    nice -n 10 "$EVAL" --task goal --set "$s" --methods langevin --langevin-steps 500,1000,2000 --langevin-limit 10 \
        --threads 1 --out "$OUT" --no-progress ) &
done
wait
"$EVAL" --report-only --out "$OUT"
# The step-count curve (DDIM steps of the default planner, tuned on set one; it ran with 8 candidates).
.venv/bin/python -m m2diffuser_ros.tools.step_curve --steps 5,10,20,50 --set one --limit 20 --num-candidates 8 \
    --out "$OUT/step_count"
# PNG strips of the expert's simulated grasps and placements (no model: they do not change with it).
P=".venv/bin/python -m m2diffuser_ros.tools.physics_pictures"
$P --handmade --out "$OUT/strips"
$P --set one --task grasp --indices 0,1 --out "$OUT/strips"
$P --set one --task place --indices 0,1,14 --out "$OUT/strips"
$P --set two --task grasp --indices 4 --out "$OUT/strips"
$P --set two --task place --indices 17 --out "$OUT/strips"
# Latency: one process at 2 torch threads on an otherwise idle machine (pause other work), no physics.
"$EVAL" --task all --set two --methods guided --threads 2 --limit 20 --checkpoint "$CKPT" --out "$OUT/latency" \
    --no-progress --no-plots
tar czf "$OUT/latency/raw.tar.gz" -C "$OUT/latency" raw && rm -r "$OUT/latency/raw"
# raw/ is ~1.5 KB per method run; commit it packed.
tar czf "$OUT/raw.tar.gz" -C "$OUT" raw
echo "done: $OUT/results.md"
