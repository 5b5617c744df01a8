"""Benchmark `handpose batch`: objects per second with 1 and 2 Dask workers, memory per worker.

Run: ``make bench`` or ``.venv/bin/python bench/bench_batch.py [N_OBJECTS]``. Generates N
(default 12) objects of 5-9 cm (boxes, ellipsoids, cylinders), plans them with the default
plan options (no hand) on a LocalCluster of 1 worker and of 2 workers (the same objects, in
one process run), and prints the throughput of each, their ratio, and each worker's
resident memory at the end.
"""

from __future__ import annotations

import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import trimesh

from handpose.planning.batch import Settings, read_input, run_job

SETTINGS = Settings()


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


def run(jobs, workers: int) -> tuple[float, list[float]]:
    """Seconds to plan all jobs on a fresh LocalCluster, and each worker's RSS [MB] at the end."""
    import logging

    import psutil
    from dask.distributed import Client, LocalCluster, wait

    with LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=True, silence_logs=logging.ERROR
    ) as cluster:
        with Client(cluster) as client:
            client.run(lambda: __import__("handpose.planning.planner"))  # imports are not the batch's work
            t = time.perf_counter()
            futures = [client.submit(run_job, j, SETTINGS, pure=False) for j in jobs]
            wait(futures)
            seconds = time.perf_counter() - t
            rss = client.run(lambda: psutil.Process().memory_info().rss / 1e6)
    return seconds, sorted(rss.values())


def main() -> None:
    """Run and print the figures."""
    warnings.simplefilter("ignore")
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 12
    with tempfile.TemporaryDirectory() as tmp:
        jobs = read_input(objects(Path(tmp), n), mass=0.2)
        t1, rss1 = run(jobs, 1)
        t2, rss2 = run(jobs, 2)
    print(f"batch of {n} objects (5-9 cm, no hand, {SETTINGS.candidates} candidates, top {SETTINGS.top})")
    print(f"  1 worker : {n / t1:.3f} objects/s ({t1 / n:.2f} s each); worker RSS {rss1[0]:.0f} MB")
    print(f"  2 workers: {n / t2:.3f} objects/s; worker RSS {', '.join(f'{r:.0f}' for r in rss2)} MB")
    print(f"  speed-up 2 / 1 workers: {t1 / t2:.2f}x (2 cores)")
    per_object = t1  # one worker's seconds per object, times n
    print(
        f"  10 000 objects on 64 cores at this rate: about {10_000 * per_object / n / 64 / 60:.0f} min "
        f"({10_000 * per_object / n / 3600:.1f} core-hours), {max(rss2):.0f} MB per worker"
    )


if __name__ == "__main__":
    main()
