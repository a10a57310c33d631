#!/usr/bin/env bash
# Mutation testing of vrtorch's physics (docs/testing.md): mutmut changes one
# operator, number or argument at a time and runs the fast tests that reach the
# changed function; a mutant no test notices ("survived") is a fault the suite
# would let through.
#
#   scripts/mutation.sh                                # vrtorch/optics, vrtorch/psf, vrtorch/rendering
#   scripts/mutation.sh vrtorch/optics                 # one package (under an hour)
#   scripts/mutation.sh vrtorch/optics/chromatic.py    # one module: minutes
#   scripts/mutation.sh --summary [PATHS]              # the counts of the last runs, no run
#   scripts/mutation.sh --survivors [PATHS]            # retest the survivors (after adding tests)
#   scripts/mutation.sh --all [PATHS]                  # rerun every mutant of PATHS (test map rebuilt)
#
# Resumable: results are kept in mutants/ (gitignored); a rerun (after an
# interruption) only runs the mutants that have no verdict yet. After adding
# tests, retest the survivors with --survivors; after editing a module, rerun
# it with --all (mutmut regenerates the mutants of changed functions). Delete
# mutants/ to start afresh.
# Mutants listed in scripts/mutation_equivalent.txt (name, then why) change no
# behaviour; the summary counts them apart.
#
# Environment: MUTATION_JOBS (parallel mutants, default 1), MUTATION_NICE
# (default 15); OMP_NUM_THREADS and MKL_NUM_THREADS default to 1.
set -euo pipefail
cd "$(dirname "$0")/.."
summary_only=0 select=--pending
case "${1:-}" in
    --summary) summary_only=1; shift ;;
    --all) select=""; shift
        # mutmut extends its map of which test reaches which function only for new
        # tests; after a module changes, old tests that now reach it would be missed
        # (docs/testing.md). The verdicts stay in the .meta files.
        rm -f mutants/mutmut-stats.json ;;
    --survivors) select=--survivors; shift ;;
esac
paths=("$@")
[ ${#paths[@]} -gt 0 ] || paths=(vrtorch/optics vrtorch/psf vrtorch/rendering)

globs=()
for p in "${paths[@]}"; do
    p=${p%/}
    case "$p" in
        vrtorch/optics|vrtorch/optics/*|vrtorch/psf|vrtorch/psf/*|vrtorch/rendering|vrtorch/rendering/*) ;;
        *) echo "mutation.sh: $p: expected a path under vrtorch/optics, vrtorch/psf or vrtorch/rendering" \
                "(pyproject.toml [tool.mutmut] only_mutate)" >&2; exit 2 ;;
    esac
    if [ ! -e "$p" ]; then
        echo "mutation.sh: $p: no such file or folder" >&2
        exit 2
    fi
    module=${p%.py}
    globs+=("${module//\//.}.*")
done

if [ ! -x .venv/bin/mutmut ]; then
    .venv/bin/python -m pip install -q -e ".[mutation]"
fi
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} MKL_NUM_THREADS=${MKL_NUM_THREADS:-1}
results() { .venv/bin/mutmut results --all true 2>/dev/null || true; }
if [ $summary_only = 0 ]; then
    start=$(date +%s)
    # mutmut reruns every mutant named on its command line, so a rerun names only
    # those without a verdict; before the first run (no mutants yet) the globs.
    # mutmut regenerates the mutants of changed functions when it starts: a run
    # filtered to a name that matches nothing does only that (then stops with
    # "nothing matches"), so the list below comes from this generation, not the
    # one before an edit (which left 1,476 rendering mutants unchecked once).
    targets=("${globs[@]}")
    if [ -n "$select" ] && [ -d mutants ] && results | grep -q .; then
        .venv/bin/mutmut run "vrtorch.x__mutation_sh_generates__mutmut_0" > /dev/null 2>&1 || true
        mapfile -t targets < <(results | .venv/bin/python scripts/mutation_summary.py $select "${globs[@]}")
    fi
    if [ ${#targets[@]} -gt 0 ] && [ -n "${targets[0]}" ]; then
        echo "mutation.sh: ${#targets[@]} mutant names or globs to run"
        nice -n "${MUTATION_NICE:-15}" .venv/bin/mutmut run --max-children "${MUTATION_JOBS:-1}" "${targets[@]}"
    else
        echo "mutation.sh: every mutant of ${paths[*]} has a verdict (delete mutants/ to start afresh)"
    fi
    echo "mutation.sh: ran in $(( $(date +%s) - start )) s"
fi
results | .venv/bin/python scripts/mutation_summary.py "${globs[@]}"
