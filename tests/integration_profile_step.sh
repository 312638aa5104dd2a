#!/usr/bin/env bash
# bench/profile_step keeps compiling against the build and runs: a 300-grain lattice ball
# (no packing to prepare), two rounds of 0.2 s. Its summary holds one row for the build,
# with a step time above zero and the ratio of build 0 to itself, 1; a bad argument stops it
# with a message that names the option and the value.
#
# usage: integration_profile_step.sh SOURCE_DIR BUILD_DIR
set -euo pipefail
src=$1
build=$2
out=$("$src/bench/profile_step" --build "$build" --ball 300 --settle 20 --seconds 0.2 --rounds 2)
echo "$out"
[ "$(echo "$out" | grep -c '^round [01] build 0 grains 300 ')" = 2 ] || { echo "FAIL: not two rounds of the 300-grain ball" >&2; exit 1; }
row=$(echo "$out" | awk '$1 == "0" && NF == 4') || true
[ -n "$row" ] || { echo "FAIL: no summary row for build 0" >&2; exit 1; }
read -r _ least median ratio <<<"$row"
awk -v l="$least" -v m="$median" -v r="$ratio" 'BEGIN {
    ok = l > 0 && m >= l && r == 1
    if (!ok) { printf "FAIL: least %s, median %s, ratio %s\n", l, m, r > "/dev/stderr"; exit 1 }
}'
if err=$("$src/bench/profile_step" --build "$build" --rounds 0 2>&1); then
    echo "FAIL: --rounds 0 was accepted" >&2; exit 1
fi
echo "$err" | grep -q -- '--rounds must be a positive integer: 0' || { echo "FAIL: the message for --rounds 0: $err" >&2; exit 1; }
echo PASS
