#!/usr/bin/env bash
# `make test` from an empty build directory for two revisions, in turns (bench/RESULTS.md
# "Build and test time"): on a shared machine only times taken side by side compare.
#
# usage: bench/make_test/turns.sh REV_A REV_B [ROUNDS [WORKDIR]]
#
# Clones this repository at each revision into WORKDIR (default /tmp/rubble-make-test) and,
# ROUNDS times (default 3), removes each clone's build/ and runs `make test` there, A then B.
# Prints a line per run: revision, exit status, the whole wall time and ctest's "Total Test
# time" (the rest is the dependency check, configure and build). Logs: WORKDIR/<rev>-<round>.log.
set -euo pipefail
[ $# -ge 2 ] || { sed -n '2,10p' "$0" >&2; exit 2; }
a=$1 b=$2 rounds=${3:-3} work=${4:-/tmp/rubble-make-test}
src=$(git -C "$(dirname "$0")" rev-parse --show-toplevel)
mkdir -p "$work"
for rev in "$a" "$b"; do
    [ -d "$work/$rev" ] || git clone -q "$src" "$work/$rev"
    git -C "$work/$rev" fetch -q origin # a clone left by an earlier run may predate REV
    git -C "$work/$rev" checkout -q "$rev"
done
printf '%-12s %5s %6s %10s %s\n' revision round status "wall [s]" "tests [s]"
for round in $(seq 1 "$rounds"); do
    for rev in "$a" "$b"; do
        rm -rf "$work/$rev/build"
        log=$work/$rev-$round.log
        start=$(date +%s)
        status=0
        make -C "$work/$rev" test > "$log" 2>&1 || status=$?
        wall=$(($(date +%s) - start))
        tests=$(sed -n 's/^Total Test time (real) = *\([0-9.]*\) sec.*/\1/p' "$log")
        printf '%-12s %5s %6s %10s %s\n' "$rev" "$round" "$status" "$wall" "${tests:-?}"
    done
done
