#!/usr/bin/env bash
# The patches of bench/floor_pair_loop (bench/floor/*.patch) still apply to the tree's pair
# loop, so that its figures can be measured again; a change to the loop that breaks one
# fails here, and the patches are to be made anew (bench/floor/make_patches.py,
# bench/README.md).
#
# usage: unit_floor_patches.sh SOURCE_DIR
set -euo pipefail
src=$1
tmp=$(mktemp -d /tmp/floor_patches.XXXXXX)
trap 'rm -rf "$tmp"' EXIT
mkdir -p "$tmp/engine"
cp "$src/engine/pair_loop.hpp" "$src/engine/pair_loop.cpp" "$src/engine/contact_kernel.hpp" "$tmp/engine/"
n=0
for p in "$src"/bench/floor/*.patch; do
    (cd "$tmp" && git apply --check "$p") || { echo "FAIL: $(basename "$p") does not apply: run bench/floor/make_patches.py" >&2; exit 1; }
    n=$((n + 1))
done
[ "$n" -ge 3 ] || { echo "FAIL: $n patches in bench/floor, expected at least 3" >&2; exit 1; }
# every variant the script names has its patch
for name in $(sed -n 's/^    "\([a-z_0-9]*\):.*/\1/p' "$src/bench/floor_pair_loop"); do
    for p in $(sed -n "s|^    \"$name:\(.*\)\"|\1|p" "$src/bench/floor_pair_loop"); do
        f=${p/\$f/bench\/floor}
        [ -f "$src/$f" ] || { echo "FAIL: variant $name names $f, which is missing" >&2; exit 1; }
    done
done
echo "PASS: $n patches apply"
