#!/usr/bin/env bash
# The reproduction's grids (docs/reproduction.md), resumable: started again, every experiment
# skips its finished runs and resumes the others. Run it from a worktree at a fixed commit with
# its own venv, in the background, so that code changes never reach a running grid:
#   git worktree add --detach ../grid COMMIT && python3 -m venv ../grid/.venv
#   ../grid/.venv/bin/pip install -e ../grid && nohup nice -n 19 ../grid/results/reproduction/run.sh OUT &
# OUT holds whole run folders (checkpoints included); collect.sh copies what is committed, and
# restore.sh puts the committed finished runs back into a new OUT, so that a grid goes on across
# machines: only what is committed outlives one.
set -euo pipefail
# With the kernel's autogroups (sched_autogroup_enabled), a background session shares the CPU
# with others as a whole, whatever its nice: lower the session's own weight too.
echo 19 > /proc/self/autogroup 2>/dev/null || true
out=${1:?usage: run.sh OUT [FROM]}
# FROM, a section number below, skips the sections before it: finished runs are skipped anyway, but
# loading evofeat for each of a hundred finished experiments takes a quarter of an hour on a loaded
# machine
from=${2:-1}
section() { [ "$1" -ge "$from" ]; }
here=$(cd "$(dirname "$0")" && pwd)
evofeat=${EVOFEAT:-$here/../../.venv/bin/evofeat}
grid() {  # folder, then the experiment's arguments
  local folder=$1; shift
  nice -n 19 "$evofeat" experiment "$@" --out "$out/$folder" --parallel-runs "${PARALLEL:-2}" --workers-per-run 1
}
# 1. the input treatment, StS against StS* (issue 27: settle it before the main grid). Seeds 1-5
#    of the authors' raw5 and of running first: 5 against 5 is the smallest comparison whose p
#    can pass 0.01, and running is the treatment the earlier 3-seed checks favoured; then raw and
#    buffer, then seeds 6-10 of the first three (buffer's after the main grid). One seed per
#    call, so that the two twins of a seed run side by side and a grid cut short by the end of a
#    machine's session is still paired.
raw5() { grid treatments/raw5 presets/reproduction/walker2d-treatments.toml --seeds "$1"; }
running() {
  grid treatments/running presets/reproduction/walker2d-treatments.toml --seeds "$1" \
    --set policy.input=running --set policy.input_scale=1
}
raw() { grid treatments/raw presets/reproduction/walker2d-treatments.toml --seeds "$1" --set policy.input_scale=1; }
buffer() {
  grid treatments/buffer presets/reproduction/walker2d-treatments.toml --seeds "$1" \
    --set policy.input=buffer --set policy.input_scale=1
}
section 1 && for treatment in raw5 running raw buffer; do
  for seed in 1 2 3 4 5; do "$treatment" "$seed"; done
done
section 1 && for treatment in raw5 running raw; do
  for seed in 6 7 8 9 10; do "$treatment" "$seed"; done
done
# 2. the main grid on the treatment the first selected (docs/reproduction.md): the authors' raw × 5
#    for both twins. EtE has no extractor: the authors' EtE is evorobotpy2's, which normalises the
#    observation with running statistics and has no ×5, so its runs say so per run in the same folder.
authors() { grid "$1" "presets/authors/$2.toml" "${@:3}"; }
main() { from_treatment "$1" && authors walker2d-main walker2d --conditions "StS,StS*" --set run.steps=2000000 --seeds "$1"; }
#    A seed whose raw × 5 treatment runs (this config at 600,000 steps) still have their checkpoints
#    here starts from copies of them: the experiment raises their budget and they go on, with the
#    numbers of 2,000,000-step runs (docs/design.md#experiments), 600,000 steps each sooner.
from_treatment() { go_on_from treatments/raw5 walker2d-main "walker2d-StS-s$1" "walker2d-StS-star-s$1"; }
go_on_from() {  # folder, folder, runs: copy each run that still has its checkpoint, if the second has none
  local from=$1 to=$2 name; shift 2
  for name; do
    if [ -d "$out/$from/$name/checkpoint" ] && [ ! -e "$out/$to/$name" ]; then
      mkdir -p "$out/$to" && cp -r "$out/$from/$name" "$out/$to/$name"
    fi
  done
}
ete() {  # folder, env, steps, seeds: two EtE runs side by side
  authors "$1" "$2" --conditions EtE --set run.steps="$3" --seeds "$4" --set policy.input=running --set policy.input_scale=1
}
#    Seeds 1-5 of the three conditions first (EtE two at a time, so 5 with 6), then 6-10: a grid cut
#    short still compares EtE, StS and StS* on the same seeds.
section 2 && for seed in 1 2 3 4 5; do main "$seed"; done
section 2 && for seeds in 1,2 3,4 5,6; do ete walker2d-main walker2d 2000000 "$seeds"; done
section 2 && for seed in 6 7 8 9 10; do main "$seed"; done
section 2 && for seeds in 7,8 9,10; do ete walker2d-main walker2d 2000000 "$seeds"; done
# buffer's seeds 6-10 after the main grid: the treatment was chosen without them, and buffer is the
# slowest (docs/reproduction.md)
section 2 && for seed in 6 7 8 9 10; do buffer "$seed"; done
# 3. the extractor pairs, frozen against *, 5 seeds × 600,000 steps
section 3 && for pair in AE AE-FM FStS; do
  for seed in 1 2 3 4 5; do
    authors walker2d-pairs walker2d --conditions "$pair,$pair*" --set run.steps=600000 --seeds "$seed"
  done
done
# 4. the other environments, EtE against StS*, 5 seeds × 10^6 steps, bipedal-hardcore last (the
#    issue's "if time allows": at 10^6 steps, about 50 generations of its 5-episode evaluations)
#    (EtE and StS* of a seed side by side: two experiments share a folder through the run locks)
section 4 && for env in halfcheetah racecar bipedal-hardcore; do
  for seed in 1 2 3 4 5; do
    PARALLEL=1 authors "$env" "$env" --conditions "StS*" --set run.steps=1000000 --seeds "$seed" & sts=$!
    PARALLEL=1 ete "$env" "$env" 1000000 "$seed" & ete=$!
    wait "$sts" && wait "$ete"
  done
done
# 5. the racecar's input check (docs/reproduction.md#racecar): StS* on EtE's input treatment,
#    running statistics, so that StS* against EtE changes the extractor alone. Seeds 1-3 ran here
#    (session 14); seeds 4-5 run in section 7, beside the racecar's EtE on raw × 5
section 5 && authors racecar-running racecar --conditions "StS*" --set run.steps=1000000 --seeds 1,2,3 \
  --set policy.input=running --set policy.input_scale=1
# 6. issue 44's first part: the FStS pair of section 3 again, with config schema 3's bound on the
#    extractors' standardised inputs (features.standardize_clip = 10, the one setting that differs
#    from walker2d-pairs; the authors' preset is schema 2, unbounded)
section 6 && for seed in 1 2 3 4 5; do
  authors walker2d-pairs-schema3 walker2d --conditions "FStS,FStS*" --set run.steps=600000 --seeds "$seed" \
    --set features.standardize_clip=10
done
# 7. issue 44's input ablation: each environment's four cells {EtE, StS*} × {running statistics,
#    raw × 5} at its grid's seeds and budget. EtE on running statistics and StS* on raw × 5 are the
#    grids above; the new cells are StS* on running statistics (ENV-running, as the racecar's
#    check) and EtE on raw × 5, the authors' StS* treatment (ENV-raw5). Both are schema 2 configs
#    (the extractor's inputs standardised without a bound), as the grids they complete. A seed's
#    two new cells run side by side; HalfCheetah first (the claims table's one contradiction, and
#    the cheapest; its seed 1 started first, and section 6 interrupted it), then the racecar, then
#    Walker2D.
ablation() {  # env, steps, seed
  PARALLEL=1 authors "$1-running" "$1" --conditions "StS*" --set run.steps="$2" --seeds "$3" \
    --set policy.input=running --set policy.input_scale=1 & sts=$!
  PARALLEL=1 authors "$1-raw5" "$1" --conditions EtE --set run.steps="$2" --seeds "$3" & ete=$!
  wait "$sts" && wait "$ete"
}
section 7 && for seed in 1 2 3 4 5; do ablation halfcheetah 1000000 "$seed"; done
#    The racecar's cells (the check's StS* seeds 4-5 beside EtE on raw × 5, then
#    EtE's seeds 1-3), then Walker2D's, seeds 1-10 × 2·10^6 (the main grid's budget)
section 7 && for seed in 4 5; do ablation racecar 1000000 "$seed"; done
section 7 && authors racecar-raw5 racecar --conditions EtE --set run.steps=1000000 --seeds 1,2,3
section 7 && for seed in 1 2 3 4 5 6 7 8 9 10; do ablation walker2d 2000000 "$seed"; done
# 8. issue 44's third part, five times the budget: the main grid to 10^7 steps (walker2d-main-1e7),
#    StS* and StS first (claim a), then EtE (claims b, c); then HalfCheetah's EtE and StS* to 5·10^6
#    (halfcheetah-5e6). A run whose 2·10^6-step (10^6) checkpoint is still here goes on from a copy
#    of it; any other trains again from the start, with the committed run's numbers up to there.
section 8 && for seed in 1 2 3 4 5 6 7 8 9 10; do
  go_on_from walker2d-main walker2d-main-1e7 "walker2d-StS-s$seed" "walker2d-StS-star-s$seed"
  authors walker2d-main-1e7 walker2d --conditions "StS,StS*" --set run.steps=10000000 --seeds "$seed"
done
section 8 && for seeds in 1,2 3,4 5,6 7,8 9,10; do
  for seed in ${seeds/,/ }; do go_on_from walker2d-main walker2d-main-1e7 "walker2d-EtE-s$seed"; done
  ete walker2d-main-1e7 walker2d 10000000 "$seeds"
done
section 8 && for seed in 1 2 3 4 5; do
  go_on_from halfcheetah halfcheetah-5e6 "halfcheetah-StS-star-s$seed" "halfcheetah-EtE-s$seed"
  PARALLEL=1 authors halfcheetah-5e6 halfcheetah --conditions "StS*" --set run.steps=5000000 --seeds "$seed" & sts=$!
  PARALLEL=1 ete halfcheetah-5e6 halfcheetah 5000000 "$seed" & ete=$!
  wait "$sts" && wait "$ete"
done
