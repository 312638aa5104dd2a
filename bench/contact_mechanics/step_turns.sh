#!/usr/bin/env bash
# The whole step's cost of two rubble binaries, in turns (issue 28, must-show 4).
#
# usage: step_turns.sh ROUNDS BEFORE_BIN AFTER_BIN -- BEFORE_ARGS... -- AFTER_ARGS...
#   e.g. step_turns.sh 6 /tmp/rubble-old build/rubble -- --ball 3000 -- --ball 3000
# Each round runs `bench step --threads 1 --settle 1000 --repeat 500 --step-blocks 5` with
# each binary, the order alternating, and prints both medians (step_ms) and their ratio;
# the last line is the median ratio over the rounds (after / before). Run from the
# repository's root (bench step reads scenes/).
set -euo pipefail
rounds=$1; a=$2; b=$3; shift 3
[ "$1" = "--" ] && shift
aargs=(); while [ $# -gt 0 ] && [ "$1" != "--" ]; do aargs+=("$1"); shift; done
[ $# -gt 0 ] && shift
bargs=("$@")
common=(--threads 1 --settle 1000 --repeat 500 --step-blocks 5)
step_ms() { # the step_ms column of the thread row
    "$@" | awk '/^threads /{for(i=1;i<=NF;i++) if($i=="step_ms") c=i; next} c && $1=="1" {print $c; exit}'
}
ratios=()
for r in $(seq 1 "$rounds"); do
    if [ $((r % 2)) -eq 1 ]; then
        ta=$(step_ms "$a" bench step "${aargs[@]}" "${common[@]}")
        tb=$(step_ms "$b" bench step "${bargs[@]}" "${common[@]}")
    else
        tb=$(step_ms "$b" bench step "${bargs[@]}" "${common[@]}")
        ta=$(step_ms "$a" bench step "${aargs[@]}" "${common[@]}")
    fi
    q=$(awk -v a="$ta" -v b="$tb" 'BEGIN{printf "%.4f", b/a}')
    ratios+=("$q")
    echo "round $r: before $ta ms, after $tb ms, after/before $q"
done
printf '%s\n' "${ratios[@]}" | sort -n | awk '{v[NR]=$1} END{m=(NR%2)?v[(NR+1)/2]:(v[NR/2]+v[NR/2+1])/2; printf "median after/before over %d rounds: %.4f (min %.4f, max %.4f)\n", NR, m, v[1], v[NR]}'
