#!/usr/bin/env bash
# bench/same_code.sh finds this build's hot objects and calls them the same as themselves, and
# finds a differing object (one object put in place of another) and says which.
#
# usage: integration_same_code.sh SOURCE_DIR BUILD_DIR
set -euo pipefail
src=$1
build=$2
work=$(mktemp -d "${TMPDIR:-/tmp}/rubble_same_code.XXXXXX")
trap 'rm -rf "$work"' EXIT
fail() { echo "FAIL: $1"; cat "$work/out"; exit 1; } >&2

status=0
"$src/bench/same_code.sh" "$build" "$build" > "$work/out" || status=$?
[ "$status" -eq 0 ] || fail "the build against itself: exit $status"
[ "$(grep -c ' same$' "$work/out")" -ge 5 ] || fail "fewer than 5 objects compared"
grep -q '^rubble_engine.dir/engine/pair_loop.cpp.o  *same$' "$work/out" ||
    fail "the pair loop was not compared"

# a copy of the build's objects with the kick's object in the neighbour list's place
(cd "$build" && find CMakeFiles -path '*engine/*.cpp.o' -print0 | xargs -0 cp --parents -t "$work")
mkdir -p "$work/b" && mv "$work/CMakeFiles" "$work/b/"
cp "$work/b/CMakeFiles/rubble_engine.dir/engine/kick.cpp.o" \
    "$work/b/CMakeFiles/rubble_engine.dir/engine/neighbor.cpp.o"
status=0
"$src/bench/same_code.sh" "$build" "$work/b" > "$work/out" || status=$?
[ "$status" -eq 1 ] || fail "a changed object: exit $status, not 1"
grep -q '^rubble_engine.dir/engine/neighbor.cpp.o  *differs: [0-9]* lines$' "$work/out" ||
    fail "the changed object not named"
grep -q '^rubble_engine.dir/engine/pair_loop.cpp.o  *same$' "$work/out" ||
    fail "an unchanged object not called the same"
echo "same_code: the build against itself and against a changed copy, as expected"
