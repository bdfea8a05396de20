"""Run the loader fuzzers and write bench/results/fuzz.json (executions, coverage, crashes, CPU).

    .venv/bin/python tools/fuzz/run.py [--seconds 1800] [--parallel 2] [--targets obj gltf ply job]

Each target runs under ``nice -n 19`` for ``--seconds`` with libFuzzer's memory (2 GiB RSS) and
per-input time (10 s) limits, its growing corpus under --work (seeded from tools/fuzz/seeds).
The CPU the fuzzer actually got is measured (user+sys seconds of the child over wall seconds),
since on a shared machine the wall time says little. Exit status 1 if any target crashed.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
MAX_LEN = {"obj": 8192, "gltf": 16384, "ply": 8192, "job": 4096}


def start(target: str, seconds: int, work: str) -> dict:
    corpus = os.path.join(work, target, "corpus")
    os.makedirs(corpus, exist_ok=True)
    for s in glob.glob(os.path.join(HERE, "seeds", target, "*")):
        shutil.copy(s, corpus)
    log = open(os.path.join(work, target, "fuzz.log"), "w")
    cmd = ["nice", "-n", "19", sys.executable, os.path.join(HERE, "fuzz_loaders.py"), target,
           f"-max_total_time={seconds}", "-rss_limit_mb=2048", "-timeout=10", f"-max_len={MAX_LEN[target]}",
           "-print_final_stats=1", f"-artifact_prefix={os.path.join(work, target)}/", corpus]
    env = dict(os.environ, PYTHONPATH=ROOT)
    p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=os.path.join(work, target))
    return {"target": target, "proc": p, "t0": time.time(), "log": log.name, "dir": os.path.join(work, target)}


def wait_batch(batch: list) -> list:
    """Wait for every run of the batch, each timed when it ends (a crash ends a run early)."""
    pending = {r["proc"].pid: r for r in batch}
    while pending:
        pid, status, ru = os.wait4(-1, 0)
        if pid in pending:
            r = pending.pop(pid)
            r.update(status=status, rusage=ru, wall=time.time() - r["t0"])
    return [finish(r) for r in batch]


def finish(run: dict) -> dict:
    status, ru, wall = run["status"], run["rusage"], run["wall"]
    text = open(run["log"], errors="replace").read()
    done = re.findall(r"#(\d+)\s+(?:DONE|pulse|NEW|REDUCE|INITED)\s+cov: (\d+) ft: (\d+) corp: (\d+)", text)
    stats = dict(re.findall(r"stat::(\w+):\s+(\d+)", text))
    crashes = sorted(os.path.basename(p) for p in glob.glob(os.path.join(run["dir"], "crash-*"))
                     + glob.glob(os.path.join(run["dir"], "timeout-*")) + glob.glob(os.path.join(run["dir"], "oom-*")))
    cpu = ru.ru_utime + ru.ru_stime
    last = done[-1] if done else ("0", "0", "0", "0")
    return {"target": run["target"], "exit_status": os.waitstatus_to_exitcode(status), "wall_s": round(wall, 1),
            "cpu_s": round(cpu, 1), "cpu_share_of_one_core": round(cpu / max(wall, 1e-9), 3),
            "executions": int(stats.get("number_of_executed_units", last[0])),
            "coverage_edges": int(last[1]), "features": int(last[2]), "corpus_files": int(last[3]),
            "peak_rss_mb": int(stats.get("peak_rss_mb", 0)), "crashes": crashes}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=int, default=1800)
    ap.add_argument("--parallel", type=int, default=2)
    ap.add_argument("--targets", nargs="+", default=["obj", "gltf", "ply", "job"])
    ap.add_argument("--work", default="/tmp/luiviton-fuzz")
    ap.add_argument("--out", default=os.path.join(ROOT, "bench", "results", "fuzz.json"))
    ap.add_argument("--update", action="store_true",
                    help="keep the other targets' entries of an existing report (re-running one target)")
    a = ap.parse_args()
    results, queue = [], list(a.targets)
    while queue:
        batch = [start(t, a.seconds, a.work) for t in queue[:a.parallel]]
        queue = queue[a.parallel:]
        results += wait_batch(batch)
    if a.update and os.path.exists(a.out):
        with open(a.out) as f:
            old = [r for r in json.load(f)["targets"] if r["target"] not in a.targets]
        results = old + results
    report = {"tool": "atheris (libFuzzer)", "seconds_per_target": a.seconds, "parallel": a.parallel,
              "machine_cores": os.cpu_count(), "nice": 19, "limits": {"rss_mb": 2048, "per_input_s": 10},
              "targets": results, "total_crashes": sum(len(r["crashes"]) for r in results)}
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump(report, f, indent=1)
    print(json.dumps(report, indent=1))
    return 1 if report["total_crashes"] else 0


if __name__ == "__main__":
    sys.exit(main())
