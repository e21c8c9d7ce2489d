#!/usr/bin/env bash
# Put the committed finished runs of results/reproduction/ into OUT, where OUT has no such run yet,
# before run.sh goes on there: the experiments see them finished and skip them (a run is finished
# when metrics.csv reaches its config's budget), so a new machine continues the grids.
set -euo pipefail
out=${1:?usage: restore.sh OUT}
here=$(cd "$(dirname "$0")" && pwd)
cd "$here"
find . -name config.toml -not -path "*/report/*" | while read -r config; do
  run=$(dirname "$config")
  if [ ! -e "$out/$run" ]; then
    mkdir -p "$out/$run"
    cp "$run"/config.toml "$run"/metrics.csv "$out/$run/"
    [ -f "$run/records.jsonl" ] && cp "$run/records.jsonl" "$out/$run/"
  fi
done
