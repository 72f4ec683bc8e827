#!/usr/bin/env bash
# Regenerate docs/results from the committed test sets and the shipped model (see README.md here).
#   docs/results/regenerate.sh [CHECKPOINT] [LANGEVIN_TASKS]
# Resumable: rerun the same command after an interrupt; finished method runs are kept in raw/.
set -euo pipefail
cd "$(dirname "$0")/../.."
CKPT="${1:-models/m2diffuser_cpu}"
LANGEVIN_TASKS="${2:-30}"
EVAL=".venv/bin/m2diffuser-eval"
OUT="docs/results"

# Tables II-IV (+ Langevin 50 steps and both OMPL variants): every task of both test sets.
nice -n 10 "$EVAL" --task all --set all --methods expert,guided,unguided,langevin,ompl,ompl-gt \
    --langevin-steps 50 --checkpoint "$CKPT" --threads 1 --out "$OUT"
# Table V: Langevin without the prior at 50 to 2000 steps on the first goal-reaching tasks of set one
# (the paper used 100 random tasks; ~280 s per task for all four step counts on the 2-core CPU).
nice -n 10 "$EVAL" --task goal --set one --methods guided,langevin --langevin-steps 50,500,1000,2000 \
    --langevin-limit "$LANGEVIN_TASKS" --checkpoint "$CKPT" --threads 1 --out "$OUT"
# raw/ is ~1.5 KB per method run; commit it packed.
tar czf "$OUT/raw.tar.gz" -C "$OUT" raw
echo "done: $OUT/results.md"
