#!/usr/bin/env bash
# `rubble bench step --ball N` warns when the lattice ball came apart in its settle (a scene
# without cohesion: its times are of a dispersing cloud), and not when the scene's cohesion
# holds it (the study's scene).
#
# usage: integration_bench_ball.sh RUBBLE_BINARY SOURCE_DIR
set -euo pipefail
rubble=$1
src=$2
work=$(mktemp -d "${TMPDIR:-/tmp}/rubble_bench_ball.XXXXXX")
trap 'rm -rf "$work"' EXIT
echo '{"cohesion": {"shell": 0, "interface": 0, "core": 0}, "contact": {"mu_r": 0}}' > "$work/loose.json"
args=(bench step --ball 300 --threads 1 --settle 300 --repeat 5)
loose=$("$rubble" "${args[@]}" --scene "$work/loose.json")
held=$("$rubble" "${args[@]}" --scene "$src/scenes/homogeneous_0.1.json")
# Here-strings, not `echo | grep -q`: bash's echo writes line by line, and grep -q leaving at its
# first match can end the echo with SIGPIPE, which pipefail turns into a failure (it did, in CI).
grep -q '^warning: the ball came apart in its 300 settle steps' <<< "$loose" ||
    { echo "FAIL: no warning for the cohesionless ball:"; echo "$loose"; exit 1; } >&2
if grep -q 'came apart' <<< "$held"; then
    { echo "FAIL: a warning for the study's cohesive ball:"; echo "$held"; exit 1; } >&2
fi
echo PASS
