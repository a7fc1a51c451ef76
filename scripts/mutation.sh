#!/usr/bin/env bash
# Mutation testing of the pure modules: mutmut 3.8.1 plants small bugs (mutants) in
# one module at a time and runs the fast non-ROS tests that exercise it; a mutant no test kills
# survives. Slow (minutes to an hour per module on 2 cores): NOT part of .ci/run.
#
# Usage: bash scripts/mutation.sh [MODULE ...]     default: every module of the table below
#   MODULE: a path of the table (e.g. comm_planner/io/weights.py) or 'core' for all of core/.
#   MUTATION_JOBS (default 1) parallel mutmut workers; MUTATION_DIR (default .mutation) scratch;
#   MUTATION_ONLY: mutant-name globs (e.g. 'comm_planner.core.priors.x_prior_probs*'), to scope a
#   run to some functions; MUTATION_TESTS: test files instead of the table's.
# Installs mutmut==3.8.1 into the repo's .venv itself (pip) when it is missing, so that the
# normal set-up (requirements.lock) does not carry it. Each module runs in its own scratch copy of
# the repository (mutmut rewrites the sources there); the repository itself is never touched.
# Prints per module: killed / survived / timeout / no-tests / total and the score
# killed / (total - skipped); the surviving mutants are listed by name in
# MUTATION_DIR/<module>/survivors.txt (see them with `mutmut show NAME` in that folder).
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
py="$here/.venv/bin/python"
[[ -x $py ]] || { echo "mutation.sh: no .venv; run bash scripts/setup.sh first" >&2; exit 2; }
if ! "$py" -c 'import mutmut, sys; sys.exit(mutmut.__version__ != "3.8.1")' 2>/dev/null; then
  echo "== mutation: installing mutmut==3.8.1 into $here/.venv"
  "$py" -m pip install --quiet --disable-pip-version-check mutmut==3.8.1
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-80}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1   # one torch thread per mutant run
jobs=${MUTATION_JOBS:-1}
scratch=${MUTATION_DIR:-$here/.mutation}

# module -> the fast, non-ROS tests that exercise it
declare -A TESTS=(
  [comm_planner/core/priors.py]="test/test_priors_densities.py test/test_game_properties.py"
  [comm_planner/core/info.py]="test/test_game_info.py test/test_game_golden.py"
  [comm_planner/core/planes.py]="test/test_game_plan.py"
  [comm_planner/core/scene.py]="test/test_features.py test/test_bags_scenes.py"
  [comm_planner/core/lattice.py]="test/test_lattice.py"
  [comm_planner/core/features.py]="test/test_features.py"
  [comm_planner/core/game.py]="test/test_game_golden.py test/test_game_oracle.py test/test_game_errors.py test/test_game_properties.py test/test_game_info.py"
  [comm_planner/core/plan.py]="test/test_game_plan.py"
  [comm_planner/core/channel.py]="test/test_channel_golden.py test/test_diagnose_channel.py"
  [comm_planner/io/weights.py]="test/test_weights.py test/test_weights_slots.py"
  [comm_planner/io/pair_building.py]="test/test_ngsim_extract.py test/test_ngsim_readers.py"
  [comm_planner/io/extract.py]="test/test_ngsim_extract.py test/test_ngsim_readers.py"
  [comm_planner/calib/evaluate.py]="test/test_metrics_by_hand.py test/test_calib_separation.py test/test_calib.py"
)
ORDER=(comm_planner/core/priors.py comm_planner/core/info.py comm_planner/core/planes.py
       comm_planner/core/scene.py comm_planner/core/lattice.py comm_planner/core/features.py
       comm_planner/core/game.py comm_planner/core/plan.py comm_planner/core/channel.py
       comm_planner/io/weights.py comm_planner/io/pair_building.py comm_planner/io/extract.py
       comm_planner/calib/evaluate.py)
mods=()
for m in "${@:-${ORDER[@]}}"; do
  if [[ $m == core ]]; then
    for k in "${ORDER[@]}"; do [[ $k == comm_planner/core/* ]] && mods+=("$k"); done
  elif [[ -n ${TESTS[$m]:-} ]]; then mods+=("$m")
  else echo "mutation.sh: unknown module $m; known: ${ORDER[*]} core" >&2; exit 2
  fi
done

summary=()
for m in "${mods[@]}"; do
  name=$(basename "$m" .py)
  work="$scratch/$(dirname "${m#comm_planner/}" | tr / _)_$name"
  rm -rf "$work"; mkdir -p "$work"
  # a scratch copy of the tracked files (mutmut mutates under mutants/ inside it)
  if git -C "$here" rev-parse --is-inside-work-tree > /dev/null 2>&1; then
    (cd "$here" && git ls-files -z --cached --others --exclude-standard | \
       grep -zv '^\.mutation/' | xargs -0 cp --parents -t "$work")
  else   # an exported tree (e.g. git archive of an older commit)
    (cd "$here" && find . -path ./.venv -prune -o -path ./.mutation -prune -o -type f -print0 | \
       xargs -0 cp --parents -t "$work")
  fi
  tests=''
  for t in ${MUTATION_TESTS:-${TESTS[$m]}}; do [[ -f $here/$t ]] && tests+="$t "; done   # (older trees: fewer)
  {
    echo '[mutmut]'
    echo 'source_paths = comm_planner'
    echo "only_mutate = $m"
    echo 'also_copy ='
    for d in bags config msg_defs docs scripts pytest.ini package.xml; do echo "    $d"; done
    echo 'pytest_add_cli_args_test_selection ='
    for t in $tests; do echo "    $t"; done
    echo 'process_isolation = forkserver'   # torch is not fork-safe once used
    echo 'timeout_constant = 30'
    echo 'pytest_add_cli_args ='
    for a in -m 'not ros and not slow' -p no:cacheprovider -x -q; do echo "    $a"; done
  } >> "$work/setup.cfg"
  echo "== mutation: $m against: $tests ($jobs job(s), in $work)"
  t0=$(date +%s)
  # shellcheck disable=SC2086
  (cd "$work" && PATH="$here/.venv/bin:$PATH" "$py" -m mutmut run --max-children "$jobs" \
     ${MUTATION_ONLY:-} \
     > mutmut-run.log 2>&1) || echo "   mutmut run failed: see $work/mutmut-run.log"
  (cd "$work" && PATH="$here/.venv/bin:$PATH" "$py" -m mutmut results --all true \
     > results.txt 2>&1) || true
  line=$("$py" - "$work/results.txt" "$m" "$(( $(date +%s) - t0 ))" <<'PY'
import collections, sys
path, mod, secs = sys.argv[1:]
c = collections.Counter()
surv = []
for ln in open(path):
    if ':' not in ln:
        continue
    name, status = (x.strip() for x in ln.rsplit(':', 1))
    c[status] += 1
    if status == 'survived':
        surv.append(name)
open(path.replace('results.txt', 'survivors.txt'), 'w').write(''.join(s + '\n' for s in surv))
tot = sum(c.values())
skipped = c['skipped'] + c['not checked']
score = c['killed'] / max(1, tot - skipped)
print(f'{mod}: killed {c["killed"]}, survived {c["survived"]}, timeout {c["timeout"]}, '
      f'no tests {c["no tests"]}, total {tot}: score {100 * score:.1f} % ({secs} s)')
PY
)
  echo "   $line"
  summary+=("$line")
done
echo "== mutation scores (killed / mutants)"
printf '   %s\n' "${summary[@]}"
