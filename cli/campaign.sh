#!/usr/bin/env bash
# The whole identification campaign on the bundled sample data (the main job, `make demo`).
#
#   fit (18 local models: 9 operating points x 2 paths) -> assemble (global and local
#   offsets) -> validate on the separate validation experiments -> inspect -> report
#
# The commands that do not need each other's outputs run side by side on JOBS > 1: the air
# and the fuel path's fits, the two assemblies, then the two validations, inspect and the
# scenarios, two at a time; each is one process (a pool's workers would import everything
# again for about a second of work each). Their stderr goes to a log each, shown in the
# campaign's order once they are done.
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

logs=$(mktemp -d)
trap 'rm -rf "$logs"' EXIT
run() {  # run NAME CMD...: CMD's stderr into the log NAME, shown at once if CMD fails
    local name=$1; shift
    "$@" 2> "$logs/$name" || { cat "$logs/$name" >&2; return 1; }
}
side_by_side() {  # side_by_side SNIPPET...: shell snippets at the same time (JOBS=1: in turn)
    local snippet pids=() pid failed=0
    if [ "$JOBS" -le 1 ]; then
        for snippet in "$@"; do eval "$snippet"; done
        return
    fi
    for snippet in "$@"; do (eval "$snippet") & pids+=($!); done
    for pid in "${pids[@]}"; do wait "$pid" || failed=1; done
    [ "$failed" = 0 ] || exit 1
}
show() { local name; for name in "$@"; do cat "$logs/$name" >&2; done; }

fit_jobs=$(( JOBS > 2 ? JOBS / 2 : 1 ))  # processes per path's batch
fit_path() {  # fit_path PATH: the batch of one path, its log fit-PATH
    local path=$1 op files=()
    for op in $OPS; do files+=("$DATA/estimation/$op-$path.parquet"); done
    run "fit-$path" afrid fit "${files[@]}" --op "$(echo $OPS | tr ' ' ',')" --path "$path" \
        --jobs "$fit_jobs" --candidates "$OUT/candidates" -o "$OUT/models"
}
echo "== fit: $((2 * n_ops)) local models, a batch per path ($fit_jobs process(es) each)," \
    "structure by free-run simulation SSR" >&2
side_by_side 'fit_path air' 'fit_path fuel'
show fit-air fit-fuel 2> "$OUT/models/fit.log"
grep -E '^-> ' "$OUT/models/fit.log" | sed 's/^/   /' >&2

models=()
for op in $OPS; do for path in air fuel; do models+=("$OUT/models/$op-$path.parquet"); done; done

echo "== assemble: fuel path OP1, OP4, OP9 (as the paper), both offset modes" >&2
side_by_side \
    'run assemble-global afrid assemble "${models[@]}" --fuel-ops OP1,OP4,OP9 \
        --offsets global -o "$OUT/network.parquet"' \
    'run assemble-local afrid assemble "${models[@]}" --fuel-ops OP1,OP4,OP9 \
        --offsets local -o "$OUT/network-local.parquet"'
show assemble-global assemble-local

# the two validations, then inspect beside the scenarios and the report (the report needs
# both validations' metrics, nothing of inspect's or the scenarios')
side_by_side \
    'run validate-global afrid validate --model "$OUT/network.parquet" \
        "$DATA"/validation/*.parquet -o "$OUT/metrics-global.parquet" \
        --plot "$OUT/plots/global"' \
    'run validate-local afrid validate --model "$OUT/network-local.parquet" \
        "$DATA"/validation/*.parquet -o "$OUT/metrics-local.parquet" \
        --plot "$OUT/plots/local"'

# The report's note gives the time to the last plot; the report may be written before that
# (beside inspect), so the note holds a placeholder the time replaces once all is done.
placeholder=@ELAPSED@
report() {
    run report afrid report "${models[@]}" --metrics "$OUT/metrics-global.parquet" \
        --metrics-local "$OUT/metrics-local.parquet" \
        --note "Data: \`$DATA\` (estimation and validation experiments of the virtual bench, the published model with all nine fuel models as the engine). Fit, assembly, validation and plots took $placeholder s." \
        --figure plots/global/validation-air.png --figure plots/global/validation-fuel.png \
        --figure plots/local/validation-air.png --figure plots/local/validation-fuel.png \
        --figure plots/network/air-steps.png --figure plots/network/fuel-steps.png \
        --figure plots/network/air-steps-bands.png --figure plots/network/fuel-steps-bands.png \
        --figure plots/network/air-weights.png --figure plots/network/fuel-weights.png \
        --figure plots/identified/fig13.png --figure plots/identified/fig14.png \
        -o "$OUT/report.md"
}
scenarios() {
    local sc
    for sc in fig13 fig14; do
        run "scenario-$sc" afrid scenario "$sc" --model "$OUT/network.parquet" \
            --compare paper --plot "$OUT/plots/identified" -o "$OUT/$sc-identified.parquet"
    done
}
plotted() { date +%s.%N > "$logs/plotted-$1"; }  # plotted NAME: a chain's plots are done
side_by_side \
    'run inspect afrid inspect --model "$OUT/network.parquet" --plot "$OUT/plots/network" &&
     plotted inspect' \
    'scenarios && plotted scenarios && report'
elapsed=$(python3 -c "print(f'{max($(cat "$logs"/plotted-* | paste -sd,)) - $start:.1f}')")
sed "s/$placeholder/$elapsed/" "$OUT/report.md" > "$OUT/report.md.part"
mv "$OUT/report.md.part" "$OUT/report.md"

echo "== validate on the separate validation experiments" >&2
show validate-global
echo "   local offsets: metrics $OUT/metrics-local.parquet, plots $OUT/plots/local/" >&2

echo "== inspect the identified network; the paper's scenarios (Fig. 13 / 14) through it" >&2
cp "$logs/inspect" "$OUT/network.txt"
echo "   local models: $OUT/network.txt; $(grep -c '^wrote' "$OUT/network.txt") figures in" \
    "$OUT/plots/network/" >&2
show scenario-fig13 scenario-fig14 2>&1 | sed 's/^/   /' >&2

echo "== report" >&2
show report
echo "campaign: report $OUT/report.md, plots in $OUT/plots/ (${elapsed} s to the report)" >&2
