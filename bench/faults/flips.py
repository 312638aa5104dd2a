#!/usr/bin/env python3
"""Single-bit flips in a run's HDF5 files: every one detected, none a wrong result.

    bench/faults/flips.py [--rubble build/rubble] [--flips 100] [--seed N] [--work DIR]

One small scene (scenes/small.json, 300 grains) is run once uninterrupted: its state
digest, critical spin and holds.csv are the reference. Then, for each trial, one bit at a
uniformly drawn byte of the file is flipped (the seal included) and the run is made again:

- packing: a copy of the reference's packing cache, one bit flipped, a whole run on it;
- checkpoint: a copy of a run stopped at half way (three checkpoints kept), one bit of the
  newest checkpoint flipped, the run resumed to its end.

A trial is `detected` when rubble said so (the packing "cannot be used", the checkpoint
"is unusable"), `same` when the finished run equals the reference (digest, critical spin,
holds.csv byte for byte), `wrong` when it exited 0 with anything else. The claim is
detected = same = flips and wrong = 0. Prints one line per trial with -v, then a tally.
"""
import argparse
import json
import os
import random
import shutil
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))


def run(rubble, scene, out, packings, extra=()):
    cmd = [rubble, "run", scene, "--out", out, "--packings", packings, "--threads", "1",
           "--checkpoint-minutes", "0", "--checkpoint-steps", "1780", *extra]
    p = subprocess.run(cmd, capture_output=True, text=True)
    return p.returncode, p.stdout, p.stderr


def outcome(out):
    with open(os.path.join(out, "result.json")) as f:
        r = json.load(f)
    with open(os.path.join(out, "holds.csv"), "rb") as f:
        holds = f.read()
    return r["state_digest"], r["critical_spin"], holds


def flip(path, rng):
    with open(path, "r+b") as f:
        data = bytearray(f.read())
        at = rng.randrange(len(data))
        bit = rng.randrange(8)
        data[at] ^= 1 << bit
        f.seek(0)
        f.write(data)
    return at, bit, len(data)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rubble", default=os.path.join(ROOT, "build", "rubble"))
    ap.add_argument("--scene", default=os.path.join(ROOT, "scenes", "small.json"))
    ap.add_argument("--flips", type=int, default=100, help="trials per kind of file")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--work", default="out/flips")
    ap.add_argument("-v", "--verbose", action="store_true")
    a = ap.parse_args()
    seed = a.seed if a.seed is not None else random.SystemRandom().randrange(2**32)
    rng = random.Random(seed)
    shutil.rmtree(a.work, ignore_errors=True)
    os.makedirs(a.work)
    t0 = time.time()

    ref, ref_packings = os.path.join(a.work, "ref"), os.path.join(a.work, "ref-packings")
    rc, _, err = run(a.rubble, a.scene, ref, ref_packings)
    if rc != 0:
        sys.exit(f"flips: the reference run failed ({rc}): {err}")
    want = outcome(ref)
    (packing_name,) = [n for n in os.listdir(ref_packings) if n.endswith(".h5")]
    half = json.load(open(os.path.join(ref, "result.json")))["steps"] // 2

    stopped, stopped_packings = os.path.join(a.work, "stopped"), os.path.join(a.work, "stopped-packings")
    shutil.copytree(ref_packings, stopped_packings)
    rc, _, err = run(a.rubble, a.scene, stopped, stopped_packings, ["--stop-at-step", str(half)])
    if rc != 75:
        sys.exit(f"flips: the run stopped at step {half} exited {rc}: {err}")

    tally = {}
    for kind in ("packing", "checkpoint"):
        t = tally[kind] = {"flips": 0, "detected": 0, "same": 0, "wrong": 0, "error": 0,
                           "fell_back": 0}
        for i in range(a.flips):
            d = os.path.join(a.work, f"{kind}-{i:03d}")
            packings = d + "-packings"
            shutil.copytree(ref_packings if kind == "packing" else stopped_packings, packings)
            if kind == "packing":
                target = os.path.join(packings, packing_name)
            else:
                shutil.copytree(stopped, d)
                cks = sorted(n for n in os.listdir(os.path.join(d, "checkpoints")) if n.endswith(".h5"))
                target = os.path.join(d, "checkpoints", cks[-1])
                previous = os.path.join(d, "checkpoints", cks[-2])
            at, bit, size = flip(target, rng)
            rc, out, err = run(a.rubble, a.scene, d, packings)
            t["flips"] += 1
            detected = ("cannot be used" in err) if kind == "packing" else ("is unusable" in err)
            t["detected"] += detected
            if kind == "checkpoint" and ("resuming from " + previous) in out:
                t["fell_back"] += 1
            verdict = "error"
            if rc == 0:
                verdict = "same" if outcome(d) == want else "wrong"
            t[verdict] += 1
            if a.verbose or verdict != "same" or not detected:
                print(f"{kind} {i}: byte {at} of {size} bit {bit}: exit {rc}, "
                      f"{'detected' if detected else 'NOT detected'}, {verdict}"
                      + ("" if verdict == "same" else f"\n  {err.strip()[-400:]}"))
            shutil.rmtree(d, ignore_errors=True)
            shutil.rmtree(packings, ignore_errors=True)

    print(f"flips: seed {seed}, {a.rubble}, {os.path.relpath(a.scene)}; reference digest {want[0]}, "
          f"critical spin {want[1]:.5f}; {time.time() - t0:.0f} s")
    for kind, t in tally.items():
        extra = f", fell back to the previous checkpoint {t['fell_back']}" if kind == "checkpoint" else ""
        print(f"  {kind}: {t['flips']} flips, detected {t['detected']}, same result {t['same']}, "
              f"wrong result {t['wrong']}, error {t['error']}{extra}")
    ok = all(t["wrong"] == 0 and t["error"] == 0 and t["detected"] == t["flips"] == t["same"]
             for t in tally.values())
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
