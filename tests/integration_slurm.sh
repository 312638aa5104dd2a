#!/usr/bin/env bash
# Sweeps on a real single-node Slurm (tools/local-slurm: slurmctld, slurmd, munged in a
# temporary directory), issue 9:
#   1. the demo sweep submitted as a job array, run and collected gives the critical spins
#      and state digests of the same sweep run locally (rubble sweep run --jobs 2);
#   2. one of its tasks cancelled part-way (scancel) and the sweep submitted again: only
#      that run is submitted, it resumes from its checkpoint and ends with the same digest;
#   3. a run longer than its time limit (--time 1, USR1 59 s before it) checkpoints on the
#      signal, requeues itself (at least once), resumes and completes;
# and a task whose run exits with an error is collected as a failed run with its text.
# The long run of 3 is submitted first and waits out its time limit beside 1 and 2 (the node
# has the machine's CPUs), so the test takes about as long as that wait plus its requeue.
#
# usage: integration_slurm.sh RUBBLE_BINARY SOURCE_DIR
set -euo pipefail

rubble=$1
src=$2
t_start=$SECONDS
work=$(mktemp -d "${TMPDIR:-/tmp}/rubble_slurm.XXXXXX")
chmod 0711 "$work" # munged wants the directories above its socket searchable by all
cluster=$work/cluster

say() { echo "[$((SECONDS - t_start)) s] $*"; }
fail() {
    echo "FAIL: $*" >&2
    exit 1
}
limit_raiser=
cleanup() {
    local rc=$?
    [ -z "$limit_raiser" ] || kill "$limit_raiser" 2> /dev/null || true
    if [ $rc -ne 0 ]; then
        echo "----- squeue / run logs (the test failed; kept $work)" >&2
        [ -f "$cluster/slurm.conf" ] && SLURM_CONF=$cluster/slurm.conf squeue -a >&2 || true
        for f in "$work"/slurm/runs/*/run.log; do
            [ -f "$f" ] && { echo "--- $f" >&2; tail -n 8 "$f" >&2; }
        done
        for f in "$cluster"/log/slurmctld.log "$cluster"/log/slurmd.log; do
            [ -f "$f" ] && { echo "--- $f" >&2; tail -n 20 "$f" >&2; }
        done
    fi
    "$src/tools/local-slurm" stop "$cluster" || true
    [ $rc -ne 0 ] || rm -rf "$work"
    exit $rc
}
trap cleanup EXIT

# Polls "$@" every $POLL seconds (default 1) for up to $1 seconds; $2 says what is awaited.
wait_until() {
    local timeout=$1 what=$2
    shift 2
    local t0=$SECONDS
    until "$@"; do
        [ $((SECONDS - t0)) -lt "$timeout" ] || fail "waited $timeout s for $what"
        sleep "${POLL:-1}"
    done
}

job_gone() { [ -z "$(squeue -h -j "$1" -o %i 2> /dev/null)" ]; }

# The job array id in the output of `rubble sweep submit`.
job_of() { sed -n 's/.* as Slurm job array \([0-9][0-9]*\).*/\1/p' <<< "$1"; }

results() { # run_id,critical_spin,state_digest of every result of a sweep, sorted
    "$rubble" query --db "$1" --format csv --sql \
        "SELECT run_id, critical_spin, state_digest FROM critical_spins WHERE sweep = '$2' ORDER BY run_id"
}

"$src/tools/local-slurm" start "$cluster"
eval "$("$src/tools/local-slurm" env "$cluster")"
say "cluster up: $(sinfo -h -o '%P %D %c %T')"

slurm_db=$work/slurm/results.db
mkdir -p "$work/slurm" "$work/local"

# 3 (submitted first): about 60 holds of 400 grains on one CPU, each of a quarter time unit,
# some 5 s on one idle core. A time limit counts wall time, and the USR1 comes at Slurm's
# first time-limit check (every 30 s) after the limit less 59 s, so the run is frozen
# (SIGSTOP) at its first checkpoint until the batch script has taken the USR1, then let go
# (SIGCONT) to take it as forwarded: the limit is met without half a minute of computing.
cat > "$work/long.json" << 'EOF'
{
  "name": "time_limit",
  "base": {
    "particles": 400,
    "cohesion": {"shell": 0.1, "interface": 0.05, "core": 0.01},
    "spinup": {"omega0": 0.6, "d_omega": 0.01, "hold_time": 0.25},
    "stop": {"holds_after_failure": 2},
    "preparation": {"collapse_time": 6.0, "compaction_time": 2.0, "relax_time": 1.0}
  },
  "grid": {"core_radius": [0.5]}
}
EOF
out=$("$rubble" sweep submit "$work/long.json" --db "$slurm_db" --slurm --time 1 \
    --signal-seconds 59 --cpus-per-task 1)
echo "$out"
long_job=$(job_of "$out")
[ -n "$long_job" ] || fail "no job id in: $out"
long_dir=$(head -n 1 "$work/slurm/sweeps/time_limit/job-$long_job.runs")
grep -q -- '--signal=B:USR1@59' "$work/slurm/sweeps/time_limit/job-$long_job.sbatch" ||
    fail "the script asks for no USR1 before the time limit"
# Freeze the run at its first checkpoint, let it go once the batch script has the USR1.
# One requeue shows it all: once the task has requeued itself, its time limit is raised to
# 10 minutes, so the next start runs to the end instead of being requeued again.
long_pid=
freeze_long() {
    ls "$long_dir"/checkpoints/ckpt-*.h5 > /dev/null 2>&1 || return 1
    long_pid=$(pgrep -f -- "run $long_dir/scene.json" | head -n 1) || true
    [ -n "$long_pid" ] && kill -STOP "$long_pid" 2> /dev/null
}
(
    # a run left frozen by a failure below would hang the test until its 420 s wait
    trap '[ -z "$long_pid" ] || kill -CONT "$long_pid" 2> /dev/null || true' EXIT
    POLL=0.05 wait_until 120 "the time-limited run's first checkpoint" freeze_long
    say "froze the time-limited run (pid $long_pid) until the USR1"
    POLL=0.25 wait_until 120 "the USR1 before the time limit" \
        grep -q "USR1: the time limit is near" "$long_dir/run.log"
    kill -CONT "$long_pid"
    POLL=0.25 wait_until 120 "the time-limited run to requeue" \
        grep -q "checkpointed before the time limit; requeueing" "$long_dir/run.log"
    scontrol update JobId="${long_job}_0" TimeLimit=10 > /dev/null 2>&1 ||
        scontrol update JobId="$long_job" TimeLimit=10 > /dev/null 2>&1 || true
) &
limit_raiser=$!

# A task whose run fails without a result: submitted held (--sbatch-option), its scene
# broken, released; collect records the run as failed with the task's text.
sed -e 's/"time_limit"/"broken"/' -e 's/"core_radius": \[0.5\]/"core_radius": [0.6]/' \
    "$work/long.json" > "$work/broken.json"
out=$("$rubble" sweep submit "$work/broken.json" --db "$slurm_db" --slurm --time 5 \
    --signal-seconds 60 --sbatch-option=--hold)
broken_job=$(job_of "$out")
[ -n "$broken_job" ] || fail "no job id in: $out"
broken_dir=$(head -n 1 "$work/slurm/sweeps/broken/job-$broken_job.runs")
echo '{"particles": ' > "$broken_dir/scene.json"
scontrol release "$broken_job"
wait_until 60 "the broken task" job_gone "$broken_job"
"$rubble" sweep collect --db "$slurm_db" --sweep broken --quiet
status=$("$rubble" sweep status --db "$slurm_db" --sweep broken)
echo "$status"
grep -q "done 0, running 0, failed 1, pending 0" <<< "$status" &&
    grep -q "error: slurm task ${broken_job}_0 .*rubble run exited with status 1" <<< "$status" ||
    fail "the failed task is not recorded as a failed run"
say "a task that failed: run recorded as failed with its exit status"

# 1. the local reference while the long run starts
say "demo sweep, locally (--jobs 2)"
"$rubble" sweep run "$src/sweeps/demo.json" --db "$work/local/results.db" --jobs 2 --quiet
say "demo sweep, locally: done"

# 1 and 2: the demo sweep on Slurm
out=$("$rubble" sweep submit "$src/sweeps/demo.json" --db "$slurm_db" --slurm --cpus-per-task 1 \
    --max-parallel 2 --time 30)
echo "$out"
demo_job=$(job_of "$out")
[ -n "$demo_job" ] || fail "no job id in: $out"
runs_file=$work/slurm/sweeps/demo/job-$demo_job.runs
[ "$(wc -l < "$runs_file")" -eq 5 ] || fail "$runs_file does not list 5 runs"
# submitted again at once: every run still has a queued or running task, nothing is submitted
out=$("$rubble" sweep submit "$src/sweeps/demo.json" --db "$slurm_db" --slurm --cpus-per-task 1)
grep -q "5 run(s) still queued or running in earlier jobs" <<< "$out" &&
    grep -q "nothing to submit" <<< "$out" || fail "a second submit while the tasks are queued: $out"
[ "$("$rubble" query --db "$slurm_db" --format csv --sql \
    "SELECT count(*) FROM jobs WHERE sweep = 'demo' AND scheduler = 'slurm' AND job_id = '$demo_job'" |
    tail -n 1)" = 1 ] || fail "job $demo_job is not recorded in the jobs table"

# 2: cancel the first task seen with a checkpoint and no result yet. On an idle machine a
# demo run lasts about a second and Slurm starts the tasks seconds apart, so the task is
# caught by a fast poll and its `rubble run` frozen (SIGSTOP) before the cancel: the run
# cannot end between being picked and the cancel landing. Once Slurm has signalled the
# task, SIGCONT lets the run take the pending TERM (forwarded by the batch script).
victim_task=
victim_dir=
victim_pid=
find_victim() {
    local k=0 d pid
    while read -r d; do
        if ls "$d"/checkpoints/ckpt-*.h5 > /dev/null 2>&1 && [ ! -f "$d/result.json" ]; then
            pid=$(pgrep -f -- "run $d/scene.json" | head -n 1) || true
            if [ -n "$pid" ] && kill -STOP "$pid" 2> /dev/null; then
                if [ -f "$d/result.json" ]; then # it finished as it was frozen
                    kill -CONT "$pid" 2> /dev/null || true
                else
                    victim_task=$k
                    victim_dir=$d
                    victim_pid=$pid
                    return 0
                fi
            fi
        fi
        k=$((k + 1))
    done < "$runs_file"
    return 1
}
task_signalled() { grep -q "TERM or INT: checkpointing" "$victim_dir/run.log"; }
# A run can still reach its end if it was frozen inside its last hold's writes: pick
# another then (at most 3).
for attempt in 1 2 3; do
    POLL=0.05 wait_until 120 "a demo task with a checkpoint" find_victim
    say "froze the run of task ${demo_job}_$victim_task (pid $victim_pid, $victim_dir); scancel"
    scancel "${demo_job}_$victim_task"
    POLL=0.1 wait_until 60 "the batch script to take the cancel" task_signalled
    kill -CONT "$victim_pid" 2> /dev/null || true
    wait_until 60 "the cancelled task to end" job_gone "${demo_job}_$victim_task"
    [ -f "$victim_dir/result.json" ] || break
    say "run $victim_dir finished before the cancel landed; another task"
done
[ ! -f "$victim_dir/result.json" ] || fail "the cancelled run finished before the cancel, 3 times"
grep -q "checkpointed and stopped by a signal" "$victim_dir/run.log" ||
    fail "the cancelled run did not checkpoint on the signal"
stop_ckpt=$(ls "$victim_dir"/checkpoints/ckpt-*.h5 | sort | tail -n 1)
say "cancelled run stopped with checkpoint $(basename "$stop_ckpt")"

wait_until 240 "the rest of the demo job" job_gone "$demo_job"
"$rubble" sweep collect --db "$slurm_db" --sweep demo --quiet
status=$("$rubble" sweep status --db "$slurm_db" --sweep demo)
echo "$status"
grep -q "done 4, running 0, failed 0, pending 1" <<< "$status" ||
    fail "after the cancel, status should count 4 done and 1 pending"

out=$("$rubble" sweep submit "$src/sweeps/demo.json" --db "$slurm_db" --slurm --cpus-per-task 1 \
    --max-parallel 2 --time 30)
echo "$out"
grep -q "submitted 1 run(s)" <<< "$out" || fail "submitting again should submit the one unfinished run"
again_job=$(job_of "$out")
[ "$(cat "$work/slurm/sweeps/demo/job-$again_job.runs")" = "$victim_dir" ] ||
    fail "the resubmitted job is not of the cancelled run"
wait_until 240 "the resubmitted demo task" job_gone "$again_job"
grep -q "resuming from $stop_ckpt" "$victim_dir/run.log" ||
    fail "the resubmitted run did not resume from $stop_ckpt"

out=$("$rubble" sweep submit "$src/sweeps/demo.json" --db "$slurm_db" --slurm)
grep -q "nothing to submit (5 of 5 runs done)" <<< "$out" || fail "a finished sweep submitted again: $out"

"$rubble" sweep collect --db "$slurm_db" --sweep demo --quiet
status=$("$rubble" sweep status --db "$slurm_db" --sweep demo)
grep -q "done 5, running 0, failed 0, pending 0" <<< "$status" || fail "demo not all done: $status"
local_results=$(results "$work/local/results.db" demo)
slurm_results=$(results "$slurm_db" demo)
echo "local:"
echo "$local_results"
[ "$(wc -l <<< "$local_results")" -eq 6 ] || fail "the local sweep has not 5 results"
[ "$local_results" = "$slurm_results" ] ||
    fail "critical spins and digests differ between the local and the Slurm sweep: $slurm_results"
say "demo on Slurm: critical spins and digests equal the local ones"

# 3: the long run, requeued before its time limit
wait_until 420 "the time-limited run" job_gone "$long_job"
wait "$limit_raiser" || fail "freezing the time-limited run or raising its limit failed (above)"
limit_raiser=
grep "slurm task" "$long_dir/run.log"
grep -q "checkpointed before the time limit; requeueing" "$long_dir/run.log" ||
    fail "the time-limited run was never requeued on the time-limit signal"
grep -q "restart 1" "$long_dir/run.log" || fail "the requeued task did not start again"
grep -q "resuming from" "$long_dir/run.log" || fail "the requeued run did not resume from a checkpoint"
grep -q '"status": "completed"' "$long_dir/result.json" || fail "the time-limited run did not complete"
"$rubble" sweep collect --db "$slurm_db" --sweep time_limit --quiet
status=$("$rubble" sweep status --db "$slurm_db" --sweep time_limit)
echo "$status"
grep -q "done 1, running 0, failed 0, pending 0" <<< "$status" || fail "time_limit not done: $status"
say "time-limited run: requeued $(grep -c 'requeueing' "$long_dir/run.log") time(s), completed"
say "PASS"
