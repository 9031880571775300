#!/usr/bin/env bash
# The main job. Until the identification stages land, it simulates the published model on the
# paper's scenarios and writes the plots to out/.
set -euo pipefail
OUT=${OUT:-out}
mkdir -p "$OUT"
afrid model paper -o "$OUT/paper.parquet"
afrid inspect "$OUT/paper.parquet" --plot "$OUT/figs"
afrid scenario fig13 --model "$OUT/paper.parquet" --plot "$OUT/fig13.png" -o "$OUT/fig13.parquet"
afrid scenario fig14 --model "$OUT/paper.parquet" --plot "$OUT/fig14.png" -o "$OUT/fig14.parquet"
echo "campaign: results in $OUT/" >&2
