"""Datasets: plan many objects on Dask, resumable, every result (and failure) a Parquet row.

``handpose batch INPUT --out RESULTS.parquet`` runs :func:`handpose.planner.plan` on every
object of INPUT (a folder of meshes, or a CSV list) with dask.distributed: a LocalCluster of
one worker process per core by default, or an existing cluster (``--scheduler``).

- **An object** is a row of the input: a mesh path with its scale, mass and density (the
  same mesh at two scales is two objects). Its key is a hash of that identity, and its
  plan's seed is derived from the run's seed and the key, so its result does not depend on
  which worker ran it, or when.
- **Nothing lost**: each finished object is written at once, atomically, as its own Parquet
  part, ``RESULTS.parquet.parts/<key>.parquet``, by this process as results arrive (the
  workers need no shared disk). A rerun skips objects whose part exists (``--force``
  recomputes them); a worker that dies has its task rerun elsewhere by Dask. Killing the run
  loses at most the objects in flight: at most ``2 x workers`` are submitted at a time, so
  a folder of 100k objects never becomes a 100k-task graph.
- **Failures are rows**: a mesh that does not load, an object with no grasp, a timeout: a
  row with ``status`` and ``error``; the batch goes on.
- The final table is assembled from the parts, in the input's order.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import os
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .exceptions import InputError
from .objects import MESH_SUFFIXES

DEFAULT_TIMEOUT = 600.0  # [s] per object: generous (a plan takes seconds)
IN_FLIGHT_PER_WORKER = 2  # tasks submitted per worker at a time
STATUSES = ("ok", "load_error", "input_error", "no_grasp", "timeout", "error")


@dataclass(frozen=True)
class Job:
    """One object of a batch.

    Attributes:
        object: the mesh path as given (CSV: as written; folder: relative to it).
        path: the mesh file to read.
        scale: mesh units -> metres, or None for 1.
        mass: [kg] or None.
        density: [kg/m^3] or None.
        key: hash of (object, scale, mass, density): the part's file name.
        seed: the plan's seed, from the run's seed and the key.
    """

    object: str
    path: str
    scale: float | None
    mass: float | None
    density: float | None
    key: str
    seed: int


@dataclass(frozen=True)
class Settings:
    """What every object of a batch is planned with (the plan options of the CLI)."""

    hand: str = "none"
    mu: Any = None
    margin: float | None = None
    min_normal: float | None = None
    push: float | None = None
    top: int = 5
    candidates: int = 400
    seed: int = 0
    check: bool = False
    gravity: float = 9.81
    timeout: float = DEFAULT_TIMEOUT


def _identity(obj: str, scale: Any, mass: Any, density: Any) -> str:
    return json.dumps([obj, scale, mass, density])


def make_job(obj: str, path: str, scale: Any, mass: Any, density: Any, run_seed: int) -> Job:
    """A job with its key and seed derived from the object's identity."""
    ident = _identity(obj, scale, mass, density)
    key = hashlib.sha256(ident.encode()).hexdigest()[:20]
    seed = int.from_bytes(hashlib.sha256(f"{run_seed}:{ident}".encode()).digest()[:4], "little")
    return Job(obj, path, scale, mass, density, key, seed)


def _optional_float(text: str, column: str, line: int) -> float | None:
    text = (text or "").strip()
    if not text:
        return None
    try:
        return float(text)
    except ValueError as err:
        raise InputError(f"line {line}: column '{column}' must be a number, got {text!r}") from err


def read_input(
    source: str | os.PathLike[str], *, scale: Any = None, mass: Any = None, density: Any = None, seed: int = 0
) -> list[Job]:
    """The objects of a batch: every mesh below a folder (sorted), or the rows of a CSV.

    The CSV has a header row with ``path`` (relative to the CSV's folder, or absolute) and
    optional ``scale``, ``mass`` and ``density`` columns; an empty cell, or a missing
    column, takes the flag's value.

    Raises:
        InputError: INPUT is missing or unreadable, the CSV lacks ``path``, a value is not a
            number, or there are no objects.
    """
    src = Path(source)
    if not src.exists():
        raise InputError(f"batch input not found: '{src}' (give a folder of meshes or a CSV list)")
    jobs: list[Job] = []
    if src.is_dir():
        try:
            files = sorted(p for p in src.rglob("*") if p.is_file() and p.suffix.lower() in MESH_SUFFIXES)
        except OSError as err:
            raise InputError(f"cannot read the folder '{src}': {err.strerror}") from err
        for p in files:
            rel = str(p.relative_to(src))
            jobs.append(make_job(rel, str(p), scale, mass, density, seed))
    else:
        try:
            with open(src, newline="", encoding="utf-8") as fh:
                rows = list(csv.DictReader(fh))
                header = rows[0].keys() if rows else []
        except (OSError, UnicodeDecodeError, csv.Error) as err:
            raise InputError(
                f"cannot read the batch list '{src}': {getattr(err, 'strerror', None) or err}"
            ) from err
        if rows and "path" not in header:
            raise InputError(f"the batch list '{src}' needs a header row with a 'path' column")
        for line, row in enumerate(rows, 2):
            given = (row.get("path") or "").strip()
            if not given:
                raise InputError(f"'{src}' line {line}: empty path")
            full = Path(given) if os.path.isabs(given) else src.parent / given
            s = _optional_float(row.get("scale", ""), "scale", line)
            m = _optional_float(row.get("mass", ""), "mass", line)
            d = _optional_float(row.get("density", ""), "density", line)
            if m is None and d is None:
                m, d = mass, density
            jobs.append(make_job(given, str(full), scale if s is None else s, m, d, seed))
    if not jobs:
        raise InputError(f"no objects in '{src}': a folder of {', '.join(MESH_SUFFIXES)} files or a CSV list")
    return jobs


# ---- the work of one object (runs on a worker) ----


class _Timeout(Exception):
    pass


def run_job(job: Job, settings: Settings) -> list[dict[str, Any]]:
    """Plan one object; return its rows (one per grasp, or one describing the failure)."""
    import warnings

    from .exceptions import HandposeError, MeshError
    from .planner import plan
    from .scene import Scene

    start = time.perf_counter()
    deadline = start + settings.timeout

    def progress(stage: str, done: int, total: int) -> None:
        if time.perf_counter() > deadline:
            raise _Timeout

    scene = Scene(
        object=job.path,
        scale=job.scale,
        mass=job.mass,
        density=job.density,
        hand=settings.hand,
        mu=settings.mu,
        margin=settings.margin,
        min_normal=settings.min_normal,
        push=settings.push,
        gravity=settings.gravity,
        title=job.object,
    )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a dataset's meshes are messy: its rows say what happened
            result = plan(
                scene,
                top=settings.top,
                candidates=settings.candidates,
                seed=job.seed,
                check=settings.check,
                progress=progress,
            )
    except _Timeout:
        return [_failure(job, "timeout", f"no result within {settings.timeout:g} s", start)]
    except MeshError as err:
        return [_failure(job, "load_error", str(err), start)]
    except HandposeError as err:
        return [_failure(job, "input_error", str(err), start)]
    except Exception as err:  # a bug: the batch goes on and the row says what happened
        return [_failure(job, "error", f"{type(err).__name__}: {err}", start)]
    if not result.grasps:
        return [_failure(job, "no_grasp", str(result.reason), start, mass=result.object.mass)]
    seconds = time.perf_counter() - start
    return [_grasp_row(job, rank, sol, seconds) for rank, sol in enumerate(result.grasps, 1)]


def _base(job: Job) -> dict[str, Any]:
    return {"key": job.key, "object": job.object, "scale": job.scale, "seed": job.seed}


def _failure(job: Job, status: str, error: str, start: float, mass: float | None = None) -> dict[str, Any]:
    row = dict.fromkeys(COLUMNS)
    row.update(_base(job))
    row.update(
        mass=mass if mass is not None else job.mass,
        density=job.density,
        status=status,
        error=" ".join(error.split()),
        seconds=time.perf_counter() - start,
    )
    return row


def _rows(a: Any) -> list[list[float]]:
    return (np.asarray(a, dtype=float) + 0.0).tolist()


def _grasp_row(job: Job, rank: int, sol: Any, seconds: float) -> dict[str, Any]:
    post, hand = sol.posture, sol.hand
    fr = post.friction
    row = dict.fromkeys(COLUMNS)
    row.update(_base(job))
    row.update(
        mass=float(sol.object.mass),
        density=float(sol.object.density),
        status="ok",
        error=None,
        rank=rank,
        cost=float(post.cost),
        phi=float(post.phi),
        theta=float(post.theta),
        rotation=_rows(post.rotation),
        gravity_direction=np.asarray(post.gravity_direction, dtype=float).tolist(),
        contacts=_rows(sol.contacts.positions),
        normals=_rows(sol.contacts.normals),
        forces=_rows(post.forces),
        normal_forces=None if fr is None else np.asarray(fr.normal_forces, dtype=float).tolist(),
        friction_usage=None if fr is None else np.asarray(fr.friction_usage, dtype=float).tolist(),
        margin=None if fr is None else float(fr.margin),
        min_normal=None if fr is None else float(fr.min_normal),
        push=None if fr is None else float(fr.push),
        response=None if fr is None else fr.response,
        push_capacity=None if fr is None or fr.push_capacity is None else float(fr.push_capacity),
        worst_usage=None if fr is None else np.asarray(fr.worst_usage, dtype=float).tolist(),
        hand=None if hand is None else hand.name,
        joints=None if hand is None else [(k, float(v)) for k, v in hand.joints.items()],
        base_pose=None if hand is None else _rows(hand.base_pose),
        torque_ok=None if hand is None else bool(hand.torque_ok),
        check_ok=None if sol.check is None else bool(sol.check.ok),
        seconds=seconds,
    )
    return row


def schema() -> Any:
    """The results table's Arrow schema (types a reader expects: lists of floats, not strings)."""
    import pyarrow as pa

    f64, matrix = pa.float64(), pa.list_(pa.list_(pa.float64()))
    return pa.schema(
        [
            ("key", pa.string()),
            ("object", pa.string()),
            ("scale", f64),
            ("mass", f64),
            ("density", f64),
            ("seed", pa.int64()),
            ("status", pa.string()),
            ("error", pa.string()),
            ("rank", pa.int64()),
            ("cost", f64),
            ("phi", f64),
            ("theta", f64),
            ("rotation", matrix),
            ("gravity_direction", pa.list_(f64)),
            ("contacts", matrix),
            ("normals", matrix),
            ("forces", matrix),
            ("normal_forces", pa.list_(f64)),
            ("friction_usage", pa.list_(f64)),
            ("margin", f64),
            ("min_normal", f64),
            ("push", f64),
            ("response", pa.string()),
            ("push_capacity", f64),
            ("worst_usage", pa.list_(f64)),
            ("hand", pa.string()),
            ("joints", pa.map_(pa.string(), f64)),
            ("base_pose", matrix),
            ("torque_ok", pa.bool_()),
            ("check_ok", pa.bool_()),
            ("seconds", f64),
        ]
    )


COLUMNS = (
    "key object scale mass density seed status error rank cost phi theta rotation gravity_direction "
    "contacts normals forces normal_forces friction_usage margin min_normal push response push_capacity "
    "worst_usage hand joints base_pose "
    "torque_ok check_ok seconds"
).split()


# ---- the client: parts, scheduling, the final table ----


def parts_folder(out: Path) -> Path:
    """Where the parts of an output live: ``RESULTS.parquet.parts/`` beside it."""
    return out.with_name(out.name + ".parts")


def _write_part(folder: Path, key: str, rows: list[dict[str, Any]]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ._io import write_atomic

    table = pa.Table.from_pylist(rows, schema=schema())
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    write_atomic(folder / f"{key}.parquet", sink.getvalue().to_pybytes())


def _finished(folder: Path) -> set[str]:
    """Keys whose part exists (parts are written atomically, so one that exists is whole)."""
    if not folder.is_dir():
        return set()
    return {p.stem for p in folder.glob("*.parquet")}


@dataclass
class Summary:
    """What a batch did.

    Attributes:
        objects: objects in the input.
        computed: objects planned by this run.
        skipped: objects whose part existed already (resumed).
        failed: failed objects by status (this run's and the resumed ones').
        rows: rows of the final table.
        seconds: wall time of this run [s].
        dashboard: the local cluster's dashboard address, if one was started.
    """

    objects: int
    computed: int = 0
    skipped: int = 0
    failed: Counter = dataclasses.field(default_factory=Counter)
    rows: int = 0
    seconds: float = 0.0
    dashboard: str | None = None

    def text(self) -> str:
        """One paragraph for people."""
        rate = self.computed / self.seconds if self.seconds > 0 else math.nan
        failed = ", ".join(f"{k} {v}" for k, v in sorted(self.failed.items())) or "none"
        return (
            f"batch: {self.objects} objects: {self.computed} planned now, {self.skipped} done before; "
            f"failed: {failed}; {self.rows} rows; {rate:.3g} objects/s over {self.seconds:.1f} s"
        )


def run_batch(
    jobs: list[Job],
    settings: Settings,
    out: str | os.PathLike[str],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    force: bool = False,
    progress: Callable[[int, int, float], None] | None = None,
    announce: Callable[[str], None] | None = None,
) -> Summary:
    """Plan every job, writing a part per object and then the whole table.

    Args:
        jobs: the objects (:func:`read_input`).
        settings: the plan options.
        out: the results table to write (Parquet).
        workers: local worker processes (default: one per core); 0 runs in this process,
            without Dask (serial, for debugging).
        scheduler: address of an existing Dask scheduler (``tcp://host:8786``) instead of a
            local cluster.
        force: recompute objects whose part exists.
        progress: called as ``progress(done, total, seconds)`` as objects finish.
        announce: called with the local cluster's dashboard address.

    Returns:
        What the run did.

    Raises:
        InputError / OutputError: the output folder cannot be written.
    """
    out = Path(out)
    folder = parts_folder(out)
    if not out.parent.is_dir():
        from .exceptions import OutputError

        raise OutputError(f"cannot write '{out}': directory '{out.parent}' does not exist")
    folder.mkdir(exist_ok=True)
    start = time.perf_counter()
    summary = Summary(objects=len(jobs))
    done = set() if force else _finished(folder)
    todo = [j for j in _unique(jobs) if j.key not in done]
    summary.skipped = len({j.key for j in jobs}) - len(todo)
    total = len(todo)

    def finished(job: Job, rows: list[dict[str, Any]]) -> None:
        _write_part(folder, job.key, rows)
        summary.computed += 1
        if progress is not None:
            progress(summary.computed, total, time.perf_counter() - start)

    if workers == 0 and scheduler is None:
        for job in todo:
            finished(job, run_job(job, settings))
    else:
        _run_dask(todo, settings, finished, workers, scheduler, announce, summary)
    summary.rows, summary.failed = _assemble(jobs, folder, out)
    summary.seconds = time.perf_counter() - start
    return summary


def _unique(jobs: list[Job]) -> Iterator[Job]:
    seen = set()
    for j in jobs:
        if j.key not in seen:
            seen.add(j.key)
            yield j


def _run_dask(
    todo: list[Job],
    settings: Settings,
    finished: Callable[[Job, list[dict[str, Any]]], None],
    workers: int | None,
    scheduler: str | None,
    announce: Callable[[str], None] | None,
    summary: Summary,
) -> None:
    import logging

    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        n = workers or os.cpu_count() or 1
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address="127.0.0.1:0",
            silence_logs=logging.ERROR,
        )
        summary.dashboard = cluster.dashboard_link
        if announce is not None:
            announce(cluster.dashboard_link)
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout=30)
        except OSError as err:
            raise InputError(f"cannot reach the Dask scheduler at '{scheduler}': {err}") from err
    try:
        limit = IN_FLIGHT_PER_WORKER * max(1, len(client.scheduler_info().get("workers", {})) or workers or 1)
        queue = iter(todo)
        by_key: dict[str, Job] = {}

        def submit(job: Job) -> Any:
            by_key[job.key] = job
            return client.submit(run_job, job, settings, key=f"handpose-{job.key}", pure=False, retries=2)

        running = as_completed([submit(j) for _, j in zip(range(limit), queue)])
        for future in running:
            job = by_key.pop(future.key.removeprefix("handpose-"))
            try:
                rows = future.result()
            except Exception as err:  # the task's worker died more often than Dask retries
                rows = [_failure(job, "error", f"{type(err).__name__}: {err}", time.perf_counter())]
                rows[0]["seconds"] = None
            finished(job, rows)
            future.release()
            nxt = next(queue, None)
            if nxt is not None:
                running.add(submit(nxt))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _assemble(jobs: list[Job], folder: Path, out: Path) -> tuple[int, Counter]:
    """Write the final table from the parts, in the input's order; return (rows, failures)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ._io import write_atomic

    tables, failed, seen = [], Counter(), set()
    for job in jobs:
        if job.key in seen:
            continue
        seen.add(job.key)
        path = folder / f"{job.key}.parquet"
        if not path.is_file():
            continue
        table = pq.read_table(path, schema=schema())
        tables.append(table)
        status = table.column("status")[0].as_py()
        if status != "ok":
            failed[status] += 1
    table = pa.concat_tables(tables) if tables else schema().empty_table()
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    write_atomic(out, sink.getvalue().to_pybytes())
    return table.num_rows, failed


def progress_bar(stream: Any = sys.stderr) -> Callable[[int, int, float], None]:
    """A one-line progress bar: objects done / total, rate, ETA."""

    def report(done: int, total: int, seconds: float) -> None:
        rate = done / seconds if seconds > 0 else 0.0
        eta = (total - done) / rate if rate > 0 else math.inf
        width = 30
        filled = int(width * done / max(total, 1))
        eta_text = f"{eta:.0f} s" if math.isfinite(eta) else "?"
        stream.write(
            f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} objects, "
            f"{rate:.2f}/s, ETA {eta_text}   "
        )
        if done == total:
            stream.write("\n")
        stream.flush()

    return report
