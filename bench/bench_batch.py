"""Benchmark `handpose batch`: --workers 0, 1 and 2 in one process, Dask's overhead, 10 000 objects.

Run: ``make bench`` or ``.venv/bin/python bench/bench_batch.py [--objects N] [--repeat R]
[--hand NAME] [--candidates N]``. Generates N (default 12) objects of 5-9 cm (boxes,
ellipsoids, cylinders) and, in this one process:

1. plans each in this process (the floor: no child process, no Dask), after one warm-up plan;
2. runs :func:`handpose.planning.batch.run_batch` with ``workers`` 0, 1 and 2 (``--force``:
   everything is planned each time), R rounds in alternating order, and prints the median
   wall times and the issue's ratios (1 worker within 10 % of ``--workers 0``; 2 workers at
   least 1.8 x one), with the machine's load (``os.getloadavg``) next to each run;
3. measures the per-object overhead of the machinery around a plan: a Dask round trip
   (submit, run, result) of a result's rows, the planning child's call (the rows through its
   pipe) and the client's part write, as a share of the plan time;
4. prints, on paper, 10 000 objects on a 64-core Dask cluster.

The machine's other load changes every figure; the ratios are from the same run.
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import trimesh

from handpose.planning.batch import IN_FLIGHT_PER_WORKER, Settings, make_task, read_input, run_batch, run_job


def objects(folder: Path, count: int) -> Path:
    rng = np.random.default_rng(0)
    for k in range(count):
        size = rng.uniform(0.05, 0.09)
        if k % 3 == 0:
            mesh = trimesh.creation.box(extents=size * rng.uniform(0.7, 1.0, 3))
        elif k % 3 == 1:
            mesh = trimesh.creation.icosphere(subdivisions=3, radius=size / 2)
            mesh.apply_scale(rng.uniform(0.7, 1.0, 3))
        else:
            mesh = trimesh.creation.cylinder(radius=size / 3, height=size, sections=32)
        mesh.export(folder / f"obj{k:03d}.stl")
    return folder


def load() -> float:
    return os.getloadavg()[0]


def in_process(jobs, settings) -> list[float]:
    """Seconds of each object's plan in this process (after a warm-up plan)."""
    from handpose.planning.batch import _plan_rows

    _plan_rows(make_task(jobs[0], settings), settings)
    seconds = []
    for job in jobs:
        t = time.perf_counter()
        _plan_rows(make_task(job, settings), settings)
        seconds.append(time.perf_counter() - t)
    return seconds


def batch(jobs, settings, out: Path, workers: int) -> dict:
    """One run_batch: wall time, when each result came, the load at the start and at the end."""
    marks: list[float] = []
    before = load()
    t = time.perf_counter()
    run_batch(
        jobs,
        settings,
        out,
        workers=workers,
        force=True,
        progress=lambda done, total, s: done and marks.append(time.perf_counter() - t),
    )
    wall = time.perf_counter() - t
    k = min(max(workers, 1), len(marks)) - 1  # steady state: after each worker's first result
    steady = (len(marks) - 1 - k) / (marks[-1] - marks[k]) if len(marks) > k + 1 else float("nan")
    return {"wall": wall, "first": marks[0], "rate": steady, "load": (before, load())}


def overheads(rows: list[dict], job, settings, rounds: int = 100) -> dict:
    """Seconds per object of a Dask round trip, a child call and a part write (same rows).

    Also the resident memory [MB] of a worker and of its planning child after a plan.
    """
    import psutil
    from dask.distributed import Client, wait

    from handpose._isolate import Child
    from handpose.planning.batch import Task, _write_part
    from handpose.planning.cluster import LocalProcessCluster

    out = {}
    cluster = LocalProcessCluster(1)
    try:
        with Client(cluster.address) as client:
            client.submit(run_job, job, settings, pure=False).result()  # connected, warm, planned once
            worker = psutil.Process(cluster.procs[0].pid)
            out["rss"] = [p.memory_info().rss / 1e6 for p in [worker, *worker.children(recursive=True)]]
            limit, pending, t = IN_FLIGHT_PER_WORKER, [], time.perf_counter()
            for _ in range(rounds):  # as _run_dask does: a few in flight, one result at a time
                pending.append(client.submit(copy.copy, rows, pure=False))
                if len(pending) >= limit:
                    done, rest = wait(pending, return_when="FIRST_COMPLETED")
                    for f in done:
                        f.result()
                    pending = list(rest)
            wait(pending)
            out["dask"] = (time.perf_counter() - t) / rounds
    finally:
        cluster.kill_workers()
        cluster.close()
    from handpose.planning.batch import _warm

    t = time.perf_counter()
    child = Child(prepare=(_warm, ("none", False, 1)))
    try:
        child.start()
        out["child_start"] = time.perf_counter() - t
        t = time.perf_counter()
        for _ in range(rounds):
            child.call(copy.copy, rows)
        out["child"] = (time.perf_counter() - t) / rounds
    finally:
        child.close()
    settings = Settings().checked()
    with tempfile.TemporaryDirectory() as tmp:
        job = read_input(objects(Path(tmp), 1), mass=0.2)[0]
        task: Task = make_task(job, settings)
        t = time.perf_counter()
        for _ in range(rounds):
            _write_part(Path(tmp), task, settings, rows)
        out["write"] = (time.perf_counter() - t) / rounds
    return out


def main() -> None:
    """Run and print the figures."""
    warnings.simplefilter("ignore")
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=12)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--hand", default="none")
    parser.add_argument("--candidates", type=int, default=None)
    args = parser.parse_args()
    settings = Settings(hand=args.hand, candidates=args.candidates).checked()
    n = args.objects
    print(f"uptime load at start: {load():.2f} on {os.cpu_count()} cores", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        jobs = read_input(objects(Path(tmp), n), mass=0.2)
        floor = in_process(jobs, settings)
        plan_s = statistics.mean(floor)
        print(
            f"batch of {n} objects (5-9 cm, hand {settings.hand}, {settings.candidates} candidates, "
            f"top {settings.top})\n  in this process: {plan_s:.2f} s per object "
            f"(min {min(floor):.2f}, max {max(floor):.2f}), {sum(floor):.1f} s in all; load {load():.2f}",
            flush=True,
        )
        runs: dict[int, list[dict]] = {0: [], 1: [], 2: []}
        for r in range(args.repeat):
            for w in (0, 1, 2) if r % 2 == 0 else (2, 1, 0):
                res = batch(jobs, settings, Path(tmp) / "out.parquet", w)
                runs[w].append(res)
                print(
                    f"  round {r + 1}, --workers {w}: {res['wall']:.1f} s, first {res['first']:.1f} s, "
                    f"{res['rate']:.3f} objects/s after; load {res['load'][0]:.2f} -> {res['load'][1]:.2f}",
                    flush=True,
                )
        rows = _rows(jobs[0], settings)
        over = overheads(rows, jobs[0], settings)
    wall = {w: statistics.median(r["wall"] for r in v) for w, v in runs.items()}
    rate = {w: statistics.median(r["rate"] for r in v) for w, v in runs.items()}
    print(f"  median wall: workers 0 {wall[0]:.1f} s, 1 {wall[1]:.1f} s, 2 {wall[2]:.1f} s")
    print(
        f"  1 worker / --workers 0: {wall[1] / wall[0]:.3f} (target <= 1.10); "
        f"steady rate {rate[0] / rate[1]:.3f}"
    )
    print(
        f"  2 workers vs 1: {wall[1] / wall[2]:.2f} x (target >= 1.8 on 2 cores); "
        f"steady rate {rate[2] / rate[1]:.2f} x"
    )
    per_object = over["dask"] + over["child"] + over["write"]
    print(
        f"  per-object overhead: Dask round trip {over['dask'] * 1e3:.1f} ms, planning child's call "
        f"{over['child'] * 1e3:.1f} ms, part write {over['write'] * 1e3:.1f} ms: "
        f"{per_object * 1e3:.1f} ms = {100 * per_object / plan_s:.2f} % of a plan (target < 5 %)"
    )
    print(
        f"  a planning child's start (imports, once per worker and after each timeout): "
        f"{over['child_start']:.2f} s; resident memory of a worker and its planning child after a plan: "
        f"{' + '.join(f'{r:.0f}' for r in over['rss'])} MB"
    )
    paper(plan_s, over)
    print(f"uptime load at the end: {load():.2f}")


def _rows(job, settings) -> list[dict]:
    from handpose.planning.batch import _plan_rows

    return _plan_rows(make_task(job, settings), settings)


def paper(plan_s: float, over: dict, objects: int = 10_000, cores: int = 64) -> None:
    """10 000 objects on 64 one-thread workers, from this machine's figures."""
    work = objects * plan_s / cores  # the plans, perfectly spread
    client = over["write"] + 2e-3  # the client writes each part and handles its future (~2 ms)
    demand = cores / plan_s  # results per second the cluster delivers
    tail = plan_s  # the last objects finish at most one plan apart
    start = 5.0  # workers import, start their planning child and warm it, once
    total = start + work + objects * over["dask"] / cores + tail
    print(
        f"  on paper, {objects} objects on {cores} cores at {plan_s:.2f} s each: "
        f"{objects * plan_s / 3600:.1f} core-hours; about {total / 60:.0f} min of wall time "
        f"({work:.0f} s of plans + {objects * over['dask'] / cores:.0f} s of Dask round trips per worker "
        f"+ {start:.0f} s start-up + {tail:.0f} s tail); the client writes {demand:.0f} parts/s at "
        f"{client * 1e3:.1f} ms each ({100 * demand * client:.0f} % of its core; it would limit past "
        f"{1 / client:.0f} objects/s, i.e. past {plan_s / client:.0f} cores); the scheduler sees "
        f"{demand:.0f} tasks/s and {IN_FLIGHT_PER_WORKER * cores} in flight, far below the "
        f"~1000s of tasks/s Dask schedules"
    )


if __name__ == "__main__":
    main()
