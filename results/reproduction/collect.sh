#!/usr/bin/env bash
# Copy what the repository keeps of the grids' finished runs in OUT (config.toml, metrics.csv and
# records.jsonl) into results/reproduction/, leaving checkpoints, buffers and traces, then refreshes
# the pages and reports that quote them (refresh.py). An unfinished run is left out: without its
# checkpoint, a committed copy could neither resume nor be reported.
# A copied config.toml's run.out names the committed folder rather than this machine's OUT (run.out
# is where the run was written, not a setting that changes its numbers).
set -euo pipefail
out=${1:?usage: collect.sh OUT}
here=$(cd "$(dirname "$0")" && pwd)
python=${PYTHON:-$here/../../.venv/bin/python}
cd "$out"
"$python" - <<'PY' | while read -r run; do
from pathlib import Path
from evofeat.rundir.runs import read_run
for config in sorted(Path(".").rglob("config.toml")):
    if config.parent.parent.name != "report" and read_run(config.parent).finished:
        print(config.parent)
PY
  mkdir -p "$here/$run"
  for f in config.toml metrics.csv records.jsonl; do
    [ -f "$run/$f" ] && cp "$run/$f" "$here/$run/$f"
  done
  sed -i "s|^out = .*|out = \"results/reproduction/$(dirname "$run")\"|" "$here/$run/config.toml"
done
# the pages' claims and treatment tables and the committed reports, from what is committed now
"$python" "$here/refresh.py"
