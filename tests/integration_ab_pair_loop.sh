#!/usr/bin/env bash
# bench/ab_pair_loop keeps compiling against the tree and runs: HEAD's pair loop against the
# working tree's on a 500-grain lattice ball (no packing to prepare), two blocks. Its
# output holds one row for the ball with a ratio b/a near 1 (the same or nearly the same
# code; timing noise aside, within a factor 3).
#
# usage: integration_ab_pair_loop.sh SOURCE_DIR BUILD_DIR
set -euo pipefail
src=$1
build=$2
out=$("$src/bench/ab_pair_loop" HEAD --no-aggregate --blocks 2 --build "$build" 500)
echo "$out"
row=$(echo "$out" | grep '^lattice ball 500 ') || { echo "FAIL: no row for the 500-grain ball" >&2; exit 1; }
read -r _ _ _ pairs a_ms b_ms ratio _ _ <<<"$row"
awk -v p="$pairs" -v a="$a_ms" -v b="$b_ms" -v r="$ratio" 'BEGIN {
    ok = p > 1000 && a > 0 && b > 0 && r > 1.0 / 3 && r < 3
    if (!ok) { printf "FAIL: pairs %s, a_ms %s, b_ms %s, b/a %s\n", p, a, b, r > "/dev/stderr"; exit 1 }
}'
echo PASS
