#!/usr/bin/env bash
# The whole identification campaign on the bundled sample data (the main job, `make demo`).
#
#   fit (18 local models: 9 operating points x 2 paths) -> assemble (global and local
#   offsets) -> validate on the separate validation experiments -> inspect -> report
#
# With FROM_RAW=1 the data stage runs first: design-prbs -> synth -> preprocess for every
# experiment (cli/make_sample_data.sh), into $OUT/data instead of the bundled sample_data/.
#
# Usage: cli/campaign.sh            (OUT=out, JOBS=2 by default; OPS="OP1 OP4 OP9" for a part)
# Needs `afrid` on PATH (make demo puts .venv/bin first).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out}
JOBS=${JOBS:-2}
DATA=sample_data
start=$(date +%s.%N)
mkdir -p "$OUT/models" "$OUT/candidates" "$OUT/plots"

if [ "${FROM_RAW:-0}" = 1 ]; then
    echo "== data: design-prbs, synth, preprocess (raw logs in $OUT/raw)" >&2
    bash cli/make_sample_data.sh "$OUT/data" "$OUT/raw"
    DATA=$OUT/data
fi

OPS=${OPS:-"OP1 OP2 OP3 OP4 OP5 OP6 OP7 OP8 OP9"}
n_ops=$(echo $OPS | wc -w)

echo "== fit: $((2 * n_ops)) local models in one batch ($JOBS processes), structure by free-run" \
    "simulation SSR" >&2
files=()
for op in $OPS; do for path in air fuel; do files+=("$DATA/estimation/$op-$path.parquet"); done; done
if ! afrid fit "${files[@]}" --op "$(echo $OPS | tr ' ' ',')" --path all --jobs "$JOBS" \
    --candidates "$OUT/candidates" -o "$OUT/models" 2> "$OUT/models/fit.log"; then
    cat "$OUT/models/fit.log" >&2
    exit 1
fi
grep -E '^-> ' "$OUT/models/fit.log" | sed 's/^/   /' >&2

models=()
for op in $OPS; do for path in air fuel; do models+=("$OUT/models/$op-$path.parquet"); done; done

echo "== assemble: fuel path OP1, OP4, OP9 (as the paper), both offset modes" >&2
afrid assemble "${models[@]}" --fuel-ops OP1,OP4,OP9 --offsets global -o "$OUT/network.parquet"
afrid assemble "${models[@]}" --fuel-ops OP1,OP4,OP9 --offsets local \
    -o "$OUT/network-local.parquet"

echo "== validate on the separate validation experiments" >&2
afrid validate --model "$OUT/network.parquet" "$DATA"/validation/*.parquet --jobs "$JOBS" \
    -o "$OUT/metrics-global.parquet" --plot "$OUT/plots/global"
afrid validate --model "$OUT/network-local.parquet" "$DATA"/validation/*.parquet \
    --jobs "$JOBS" -o "$OUT/metrics-local.parquet" --plot "$OUT/plots/local" 2>/dev/null
echo "   local offsets: metrics $OUT/metrics-local.parquet, plots $OUT/plots/local/" >&2

echo "== inspect the identified network; the paper's scenarios (Fig. 13 / 14) through it" >&2
afrid inspect --model "$OUT/network.parquet" --plot "$OUT/plots/network" 2> "$OUT/network.txt"
echo "   local models: $OUT/network.txt; $(grep -c '^wrote' "$OUT/network.txt") figures in" \
    "$OUT/plots/network/" >&2
for sc in fig13 fig14; do
    afrid scenario "$sc" --model "$OUT/network.parquet" --compare paper \
        --plot "$OUT/plots/identified" -o "$OUT/$sc-identified.parquet" 2>&1 |
        sed 's/^/   /' >&2
done

elapsed=$(python3 -c "import time; print(f'{time.time() - $start:.1f}')")
echo "== report" >&2
afrid report "${models[@]}" --metrics "$OUT/metrics-global.parquet" \
    --metrics-local "$OUT/metrics-local.parquet" \
    --note "Data: \`$DATA\` (estimation and validation experiments of the virtual bench, the published model with all nine fuel models as the engine). Fit, assembly, validation and plots took ${elapsed} s." \
    --figure plots/global/validation-air.png --figure plots/global/validation-fuel.png \
    --figure plots/local/validation-air.png --figure plots/local/validation-fuel.png \
    --figure plots/network/air-steps.png --figure plots/network/fuel-steps.png \
    --figure plots/network/air-steps-bands.png --figure plots/network/fuel-steps-bands.png \
    --figure plots/network/air-weights.png --figure plots/network/fuel-weights.png \
    --figure plots/identified/fig13.png --figure plots/identified/fig14.png \
    -o "$OUT/report.md"
echo "campaign: report $OUT/report.md, plots in $OUT/plots/ (${elapsed} s to the report)" >&2
