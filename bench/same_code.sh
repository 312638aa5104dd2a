#!/usr/bin/env bash
# Do two builds run the step's hot loops on the same instructions? (bench/README.md, "Same
# code"): a change that keeps every bit can still move the step by percents through how the
# compiler schedules and allocates the pair loop; timing in turns cannot see under about
# 1.5 %, the disassembly can.
#
# usage: bench/same_code.sh BUILD_A BUILD_B
#
# Compares the object files of the pair loop (both instruction sets), the kick (both), the
# neighbour list and gravity (direct and tree) of two build directories: their disassembly
# with addresses and symbol offsets masked. Prints one line per object, "same" or the count
# of differing lines; exits 1 if any differs, 2 if an object is in one build only.
set -euo pipefail
[ $# -eq 2 ] || { sed -n '2,12p' "$0" >&2; exit 2; }
objects=(
    rubble_engine.dir/engine/pair_loop.cpp.o
    rubble_pair_loop_avx512.dir/engine/pair_loop.cpp.o
    rubble_engine.dir/engine/kick.cpp.o
    rubble_kick_avx512.dir/engine/kick.cpp.o
    rubble_engine.dir/engine/neighbor.cpp.o
    rubble_engine.dir/engine/gravity.cpp.o
    rubble_engine.dir/engine/tree_gravity.cpp.o
)
instructions() { # the instructions, without addresses, raw bytes or the file name line
    objdump -d --no-show-raw-insn "$1" | tail -n +3 | sed -E 's/^ *[0-9a-f]+:\t//; s/[0-9a-f]+ <[^>]*>/ADDR/g' |
        grep -v '^$'
}
status=0
for o in "${objects[@]}"; do
    a=$1/CMakeFiles/$o b=$2/CMakeFiles/$o
    if [ ! -f "$a" ] && [ ! -f "$b" ]; then # the AVX-512 copies where the compiler has no v4
        printf '%-52s built in neither\n' "$o"
        continue
    fi
    if [ ! -f "$a" ] || [ ! -f "$b" ]; then
        printf '%-52s missing in %s\n' "$o" "$([ -f "$a" ] && echo "$2" || echo "$1")"
        status=2
        continue
    fi
    n=$(diff <(instructions "$a") <(instructions "$b") | grep -c '^[<>]' || true)
    if [ "$n" -eq 0 ]; then
        printf '%-52s same\n' "$o"
    else
        printf '%-52s differs: %s lines\n' "$o" "$n"
        [ "$status" -eq 0 ] && status=1
    fi
done
exit "$status"
