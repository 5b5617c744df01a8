"""Datasets: plan many objects on Dask, resumable, every result (and failure) a Parquet row.

``handpose batch INPUT --out RESULTS.parquet`` runs :func:`handpose.planning.planner.plan` on every
object of INPUT (a folder of meshes, or a CSV list) with dask.distributed: one worker process
per core by default, or an existing cluster (``--scheduler``).

- **An object** is a mesh file (its resolved absolute path and the SHA-256 of its bytes)
  with its scale, mass and density: the same mesh at two scales is two objects, two rows
  naming one object are one. Its plan's seed is derived from the run's seed and the mesh's
  content, scale and mass, so a result does not depend on which worker ran it, or when.
- **A part's key** is a hash of the object and of every :class:`Settings` field that decides
  a result (hand, mu, margins, torque limits, gravity, top, candidates, seed, check; a new
  field is included by construction), so a result is never reused under other settings.
  The settings are stored in every part's and the table's Parquet key-value metadata
  (``handpose.settings``) and in ``RESULTS.parquet.parts/settings.json``; resuming into an
  output planned with other settings stops with an :class:`InputError` naming them.
- **Nothing lost**: each finished object is written at once, atomically, as its own Parquet
  part, ``RESULTS.parquet.parts/<key>.parquet``, by this process as results arrive (the
  workers need no shared disk). A rerun skips objects whose part exists and is valid
  (``force`` replans all). At most ``2 x workers`` objects are in flight, so a folder of
  100k objects never becomes a 100k-task graph.
- **Deadlines hold**: each object is planned in a child process of its worker
  (:mod:`handpose._isolate`), killed when ``timeout + TIMEOUT_GRACE`` passes, so a long
  load, the hand's reach sampling or a MuJoCo check cannot overrun it.
- **Workers at full speed**: a worker's planning child lives across objects (imports, the
  hand's model and reach are loaded once per worker, and again only after a timeout), holds
  its numeric libraries to one thread (N workers on N cores) and runs without the malloc
  trimming a Dask nanny sets for its worker (:func:`handpose.planning.cluster.worker_env`).
- **Failures are rows**: a mesh that does not load, a bad value in one CSV row, an object
  with no grasp, a timeout: a row with ``status`` and ``error``; the batch goes on. A bad
  run-wide value is an :class:`InputError` before any work.
- The final table is assembled from the parts, in the input's order.
"""

from __future__ import annotations

import atexit
import csv
import dataclasses
import hashlib
import json
import math
import os
import sys
import threading
import time
import warnings
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from handpose import inputs
from handpose.exceptions import HandposeWarning, InputError, OutputError
from handpose.geometry.objects import MESH_SUFFIXES
from handpose.inputs import DEFAULT_GRAVITY, DEFAULT_TIMEOUT

TIMEOUT_GRACE = 0.25  # [s] a plan past its deadline has this long to stop itself before it is killed
IN_FLIGHT_PER_WORKER = 2  # tasks submitted per worker at a time
TEARDOWN_LIMIT = 20.0  # [s] after Ctrl-C, a batch whose Dask teardown has not ended by then exits 130
STATUSES = ("ok", "load_error", "input_error", "no_grasp", "timeout", "error")
INPUT_COLUMNS = ("path", "scale", "mass", "density")  # of a CSV list
META_SETTINGS = b"handpose.settings"  # Parquet key-value metadata: the run's settings (JSON)
META_OBJECT = b"handpose.object"  # ... of a part: the object's identity and its status (JSON)
MANIFEST = "settings.json"  # in the parts folder: the settings its parts were planned with


@dataclass(frozen=True)
class Job:
    """One object of a batch.

    Attributes:
        object: the mesh path as given (CSV: as written; folder: relative to it).
        path: the mesh file, resolved and absolute.
        sha256: hex digest of the file's bytes, or None when it cannot be read (the object
            becomes a ``load_error`` row).
        scale: mesh units -> metres.
        mass: [kg], or None when the mass follows from the density.
        density: [kg/m^3], or None when a mass is given.
        line: the CSV line it came from (None for a folder), for messages.
    """

    object: str
    path: str
    sha256: str | None
    scale: float | None
    mass: float | None
    density: float | None
    line: int | None = field(default=None, compare=False)

    def identity(self) -> dict[str, Any]:
        """What decides the object: the file (path and content), its scale and mass."""
        return {
            "path": self.path,
            "sha256": self.sha256,
            "scale": self.scale,
            "mass": self.mass,
            "density": self.density,
        }


def _not_result(default: Any) -> Any:
    """A Settings field that does not decide a result (left out of the key)."""
    return field(default=default, metadata={"result": False})


@dataclass(frozen=True)
class Settings:
    """What every object of a batch is planned with (the plan options of the CLI).

    Every field decides the results, and so is part of each object's key, unless it is
    declared with ``metadata={"result": False}`` (only ``timeout``). None means the
    planner's default; :meth:`checked` resolves it. Every default is :func:`handpose.plan`'s,
    read from :mod:`handpose.inputs`.

    Attributes:
        hand: hand name or ``"none"``.
        mu: friction coefficient, one or one per contact (default ``inputs.DEFAULT_MU``).
        margin: friction safety factor S (default ``inputs.DEFAULT_MARGIN``).
        min_normal: squeeze of every contact [N] (default None:
            ``inputs.DEFAULT_MIN_NORMAL_WEIGHTS`` object weights).
        push: pushes the forces hold [Mg] (default ``inputs.DEFAULT_PUSH``).
        push_floor: delta, every normal force under a push at least delta M g / n
            (default ``inputs.DEFAULT_PUSH_FLOOR``).
        response: how the forces answer a push (default
            :func:`handpose.inputs.default_response` of the hand).
        torque_limits: keep the joint torques within the hand's limits (with a hand).
        gravity: [m/s^2].
        top: grasps per object.
        candidates: contact sets per object (default ``inputs.default_candidates(hand)``).
        seed: the run's seed; each object's seed derives from it.
        check: simulate each object's grasps in MuJoCo.
        surface: what the fingers touch, ``"mesh"`` or ``"hull"`` (default
            ``inputs.DEFAULT_SURFACE``).
        timeout: per object [s]; a plan still running then becomes a ``timeout`` row.
    """

    hand: str = inputs.DEFAULT_HAND
    mu: float | tuple[float, ...] | None = None
    margin: float | None = None
    min_normal: float | None = None
    push: float | None = None
    push_floor: float | None = None
    response: str | None = None
    torque_limits: bool = inputs.DEFAULT_TORQUE_LIMITS
    gravity: float = DEFAULT_GRAVITY
    top: int = inputs.DEFAULT_TOP
    candidates: int | None = None
    seed: int = inputs.DEFAULT_SEED
    check: bool = False
    surface: str = inputs.DEFAULT_SURFACE
    timeout: float = _not_result(DEFAULT_TIMEOUT)

    def checked(self) -> Settings:
        """These settings with the defaults resolved, every value checked.

        Raises:
            InputError, UnknownName: a value out of its range, an unknown hand, or
                ``check`` without MuJoCo installed.
        """
        from handpose.inputs import (
            DEFAULT_MARGIN,
            DEFAULT_MU,
            DEFAULT_PUSH,
            check_gravity,
            check_margin,
            check_min_normal,
            check_mu,
            check_plan_counts,
            check_push,
            check_push_floor,
            check_response,
            check_surface,
            default_candidates,
            parse_mu,
            positive,
        )
        from handpose.io.scene import Scene
        from handpose.pipeline import check_scene

        hand = "none" if self.hand in (None, "none") else str(self.hand)
        mu = parse_mu(DEFAULT_MU if self.mu is None else self.mu)
        check_mu(mu, 3)  # as plan() does: its contact sets are triples
        if isinstance(mu, tuple) and len(set(mu)) == 1:
            mu = mu[0]
        margin = check_margin(DEFAULT_MARGIN if self.margin is None else self.margin)
        min_normal = None if self.min_normal is None else check_min_normal(self.min_normal)
        push = check_push(DEFAULT_PUSH if self.push is None else self.push)
        response = check_response(self.response, hand)
        for name in ("torque_limits", "check"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"{name} must be true or false, got {getattr(self, name)!r}")
        candidates = default_candidates(hand) if self.candidates is None else self.candidates
        top, candidates, seed = check_plan_counts(self.top, candidates, self.seed)
        resolved = dataclasses.replace(
            self,
            hand=hand,
            mu=mu,
            margin=margin,
            min_normal=min_normal,
            push=push,
            push_floor=check_push_floor(self.push_floor),
            response=response,
            gravity=check_gravity(self.gravity),
            top=top,
            candidates=candidates,
            seed=seed,
            surface=check_surface(self.surface),
            timeout=positive("timeout", self.timeout, "s"),
        )
        check_scene(Scene(**resolved.scene_fields()))
        if resolved.check:
            from handpose.sim.engine import mujoco_module

            mujoco_module()
        return resolved

    def result_fields(self) -> dict[str, Any]:
        """The fields that decide a result, JSON-ready (the key's part of the settings)."""
        return {
            f.name: _jsonable(getattr(self, f.name))
            for f in dataclasses.fields(self)
            if f.metadata.get("result", True)
        }

    def scene_fields(self) -> dict[str, Any]:
        """The fields a :class:`handpose.io.scene.Scene` holds too (the rest go to ``plan``)."""
        from handpose.io.scene import Scene

        names = {f.name for f in dataclasses.fields(Scene)}
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name in names}


def _jsonable(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def _digest(value: Any) -> bytes:
    return hashlib.sha256(json.dumps(value, sort_keys=True).encode()).digest()


def part_key(job: Job, settings: Settings) -> str:
    """The part's name: a hash of the object and of the settings that decide its result.

    ``settings`` should be :meth:`Settings.checked` (defaults resolved), so that a default
    written out and one left implicit give the same key.
    """
    return _digest({"object": job.identity(), "settings": settings.result_fields()}).hex()[:24]


def object_seed(job: Job, settings: Settings) -> int:
    """The object's plan seed: from the run's seed and the mesh's content, scale and mass.

    Not from its path: the same mesh planned from another folder gives the same plan.
    """
    ident = [settings.seed, job.sha256 or job.path, job.scale, job.mass, job.density]
    return int.from_bytes(_digest(ident)[:4], "little")


def _file_sha256(path: Path) -> str | None:
    """The file's SHA-256, or None when it is not a readable regular file (never read a pipe)."""
    digest = hashlib.sha256()
    if not path.is_file():
        return None
    try:
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                digest.update(chunk)
    except OSError:
        return None
    return digest.hexdigest()


def make_job(
    obj: str, path: str | os.PathLike[str], scale: Any, mass: Any, density: Any, line: int | None = None
) -> Job:
    """A job for the mesh at ``path`` (resolved, its bytes hashed).

    The scale and mass are written as they will be used (scale None is 1; the mass or the
    density by :func:`handpose.inputs.mass_rule`), so that rows meaning the same object are
    one object; values that break the rule are kept as given (the object's ``input_error``).
    """
    full = Path(path).expanduser().resolve()
    if scale is None:
        scale = 1.0
    try:
        rule = inputs.mass_rule(mass, density)
    except InputError:
        pass
    else:
        mass, density = rule.mass, rule.density
    return Job(obj, str(full), _file_sha256(full), scale, mass, density, line)


def _cell(text: str, column: str, where: str) -> float | None:
    """A CSV cell's number, or None when empty.

    Raises:
        InputError: not a finite number, naming the line and column.
    """
    text = text.strip()
    if not text:
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
        finite = False
    else:
        finite = math.isfinite(value)
    if not finite:
        raise InputError(f"{where}, column '{column}': {text!r} is not a finite number")
    return value


def _run_wide(scale: Any, mass: Any, density: Any) -> tuple[Any, Any, Any]:
    """Check the flags that apply to every object (a bad one stops the run before any work)."""
    from handpose.inputs import check_density, check_mass, check_scale

    if mass is not None and density is not None:
        raise InputError("give either a mass or a density for every object, not both")
    return (
        None if scale is None else check_scale(scale),
        None if mass is None else check_mass(mass),
        None if density is None else check_density(density),
    )


def read_input(
    source: str | os.PathLike[str], *, scale: Any = None, mass: Any = None, density: Any = None
) -> list[Job]:
    """The objects of a batch: every mesh below a folder (sorted), or the rows of a CSV.

    The CSV (UTF-8, a byte-order mark allowed) has a header row with ``path`` (relative to
    the CSV's folder, or absolute) and optional ``scale``, ``mass`` and ``density`` columns;
    spaces around names and cells are ignored, and so are empty rows; an empty cell, or a
    missing column, takes the flag's value. Rows naming the same object (same file, scale
    and mass) are one object (a warning says which lines). A value out of range in one
    row is left to that object's row (``input_error``); the flags' values are checked here.

    Raises:
        InputError: INPUT is missing or unreadable; a flag's value is out of range; the CSV
            lacks ``path``, has an unknown or repeated column, a row with another number of
            cells than the header, an empty path or a cell that is not a finite number
            (naming the line and the column); or there are no objects.
    """
    scale, mass, density = _run_wide(scale, mass, density)
    src = Path(source)
    if not src.exists():
        raise InputError(f"batch input not found: '{src}' (give a folder of meshes or a CSV list)")
    jobs: list[Job] = []
    if src.is_dir():
        try:
            files = sorted(p for p in src.rglob("*") if p.is_file() and p.suffix.lower() in MESH_SUFFIXES)
        except OSError as err:
            raise InputError(f"cannot read the folder '{src}': {err.strerror}") from err
        jobs = [make_job(p.relative_to(src).as_posix(), p, scale, mass, density) for p in files]
    else:
        jobs = _read_csv(src, scale, mass, density)
    if not jobs:
        raise InputError(f"no objects in '{src}': a folder of {', '.join(MESH_SUFFIXES)} files or a CSV list")
    return _unique_jobs(jobs, src)


def _read_csv(src: Path, scale: Any, mass: Any, density: Any) -> list[Job]:
    try:
        with open(src, newline="", encoding="utf-8-sig") as fh:
            reader, records, end = csv.reader(fh), [], 0
            for row in reader:
                records.append((end + 1, row))  # the line the record starts on
                end = reader.line_num
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise InputError(
            f"cannot read the batch list '{src}': {getattr(err, 'strerror', None) or err}"
        ) from err
    records = [(n, [c.strip() for c in row]) for n, row in records if any(c.strip() for c in row)]
    if not records:
        return []
    head_line, header = records[0]
    header = [h.lower() for h in header]
    for i, name in enumerate(header):
        if name not in INPUT_COLUMNS:
            raise InputError(
                f"'{src}' line {head_line}, column {i + 1}: unknown column '{name}'; "
                f"known: {', '.join(INPUT_COLUMNS)}"
            )
        if name in header[:i]:
            raise InputError(f"'{src}' line {head_line}, column {i + 1}: column '{name}' appears twice")
    if "path" not in header:
        raise InputError(f"the batch list '{src}' needs a header row with a 'path' column")
    jobs = []
    for line, row in records[1:]:
        where = f"'{src}' line {line}"
        if len(row) > len(header):
            raise InputError(
                f"{where}, column {len(header) + 1}: {len(row)} cells where the header has {len(header)}"
            )
        if len(row) < len(header):
            raise InputError(
                f"{where}, column '{header[len(row)]}' ({len(row) + 1}): missing; {len(row)} cells "
                f"where the header has {len(header)}"
            )
        cells = dict(zip(header, row))
        given = cells["path"]
        if not given:
            raise InputError(f"{where}, column 'path': empty path")
        s, m, d = (_cell(cells.get(c, ""), c, where) for c in ("scale", "mass", "density"))
        if m is None and d is None:
            m, d = mass, density
        full = Path(given).expanduser()
        if not full.is_absolute():
            full = src.parent / full
        jobs.append(make_job(given, full, scale if s is None else s, m, d, line))
    return jobs


def _unique_jobs(jobs: list[Job], src: Path) -> list[Job]:
    """Jobs without repeats (the first of each kept); a warning names the repeated lines."""
    first: dict[str, Job] = {}
    repeats = []
    for job in jobs:
        ident = json.dumps(job.identity(), sort_keys=True)
        if ident in first:
            repeats.append((job, first[ident]))
        else:
            first[ident] = job
    if repeats:
        where = ", ".join(
            f"line {j.line} (= line {f.line})" if j.line is not None else j.object for j, f in repeats[:5]
        )
        more = f" and {len(repeats) - 5} more" if len(repeats) > 5 else ""
        warnings.warn(
            f"'{src}': {len(repeats)} rows repeat an earlier row's object (same file, scale and mass), "
            f"planned once: {where}{more}",
            HandposeWarning,
            stacklevel=3,
        )
    return list(first.values())


# ---- the work of one object: a worker's child process plans it under a deadline ----


@dataclass(frozen=True)
class Task:
    """An object with what the run derived from it.

    Attributes:
        job: the object.
        key: its part's name (:func:`part_key`).
        seed: its plan's seed (:func:`object_seed`).
    """

    job: Job
    key: str
    seed: int


def make_task(job: Job, settings: Settings) -> Task:
    """The job's task under (checked) settings."""
    return Task(job, part_key(job, settings), object_seed(job, settings))


class _Timeout(Exception):
    pass


_IDLE: dict[Any, list[Any]] = {}  # warm children by what they were prepared for
_IDLE_LOCK = threading.Lock()


def _in_dask_worker() -> bool:
    """Whether this process is a Dask worker (its plans then take one thread each)."""
    if "distributed" not in sys.modules:
        return False
    from distributed import get_worker

    try:
        get_worker()
    except ValueError:
        return False
    return True


def _warm(hand: str, check: bool, threads: int | None = None) -> None:
    """Run once in a new child: imports and the hand's reach, before any deadline counts.

    With ``threads``, the numeric libraries loaded by then are held to that many threads
    (threadpoolctl; the environment of :func:`worker_env` holds those loaded later).
    """
    from handpose.planning import planner  # noqa: F401

    if hand != "none":
        planner.hand_reach(hand)
    if check:
        from handpose.sim.engine import mujoco_module

        mujoco_module()
    if threads is not None:
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:  # the environment variables still hold OpenMP and BLAS
            return
        threadpool_limits(threads)


def _tag(settings: Settings, threads: int | None) -> tuple[str, bool, int | None]:
    return (settings.hand, settings.check, threads)


def _new_child(tag: tuple[str, bool, int | None]) -> Any:
    from handpose._isolate import Child
    from handpose.planning.cluster import worker_env

    return Child(prepare=(_warm, tag), env=None if tag[2] is None else worker_env(tag[2]))


def _borrow(settings: Settings) -> Any:
    tag = _tag(settings, 1 if _in_dask_worker() else None)
    with _IDLE_LOCK:
        for other in [t for t in _IDLE if t != tag]:  # a new run: the old run's children go
            for child in _IDLE.pop(other):
                child.close()
        idle = _IDLE.get(tag, [])
        while idle:
            child = idle.pop()
            if child.alive:
                return child
    return _new_child(tag)


def _give_back(child: Any, settings: Settings) -> None:
    with _IDLE_LOCK:
        _IDLE.setdefault(_tag(settings, 1 if _in_dask_worker() else None), []).append(child)


def prestart() -> None:
    """In a new worker of :mod:`handpose.planning.cluster`: launch its planning child at once.

    The child imports and warms (``cluster.PRESTART_ENV``: ``[hand, check]``) while the worker
    imports Dask and connects, instead of after its first task arrives.
    """
    from handpose.planning.cluster import PRESTART_ENV

    text = os.environ.pop(PRESTART_ENV, None)
    if not text:
        return
    hand, check = json.loads(text)
    tag = (str(hand), bool(check), 1)
    child = _new_child(tag)
    child.launch()
    with _IDLE_LOCK:
        _IDLE.setdefault(tag, []).append(child)


def close_idle() -> None:
    """Stop this process's warm planning children (at the end of a run, and at exit)."""
    with _IDLE_LOCK:
        children = [c for idle in _IDLE.values() for c in idle]
        _IDLE.clear()
    for child in children:
        child.close()


atexit.register(close_idle)  # a Dask worker's children too, when it exits


def run_job(job: Job, settings: Settings, task: Task | None = None) -> list[dict[str, Any]]:
    """Plan one object; return its rows (one per grasp, or one describing the failure).

    The plan runs in a child process (started once per worker thread and reused), so
    ``settings.timeout`` holds: a plan that has not stopped itself ``TIMEOUT_GRACE`` after
    its deadline is killed, whatever it is doing (a long load, a MuJoCo check).
    """
    from handpose._isolate import Died, Expired

    if task is None:  # a direct call (run_batch passes its checked settings and the task)
        settings = settings.checked()
        task = make_task(job, settings)
    child = _borrow(settings)
    try:
        child.start()  # its start-up is not the object's time
    except Exception as err:  # noqa: BLE001 - a child that cannot start is this object's error row
        child.kill()
        return [_failure(task, settings, "error", f"the planning process did not start: {err}", None)]
    except BaseException:
        child.kill()
        raise
    start = time.perf_counter()
    try:
        rows = child.call(_plan_rows, task, settings, timeout=settings.timeout + TIMEOUT_GRACE)
    except Expired:  # the child was killed: its successor starts importing now, not at the next object
        rows = [_failure(task, settings, "timeout", f"no result within {settings.timeout:g} s", None)]
        child.launch()
        _give_back(child, settings)
    except Died as err:
        rows = [_failure(task, settings, "error", f"{err} (a crash, or out of memory)", None)]
    except BaseException:  # Ctrl-C, or a fault of this side: the child is not left running
        child.kill()
        raise
    else:
        _give_back(child, settings)
    seconds = time.perf_counter() - start
    for row in rows:
        row["seconds"] = seconds
    return rows


def _plan_rows(task: Task, settings: Settings) -> list[dict[str, Any]]:
    """Plan one object in this process (the child's side of :func:`run_job`)."""
    from handpose.exceptions import HandposeError, MeshError
    from handpose.io.scene import Scene
    from handpose.planning.planner import plan

    job = task.job
    deadline = time.perf_counter() + settings.timeout

    def progress(stage: str, done: int, total: int) -> None:
        if time.perf_counter() > deadline:
            raise _Timeout

    scene = Scene(
        object=job.path,
        scale=job.scale,
        mass=job.mass,
        density=job.density,
        title=job.object,
        **settings.scene_fields(),
    )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a dataset's meshes are messy: its rows say what happened
            result = plan(
                scene,
                top=settings.top,
                candidates=settings.candidates,
                seed=task.seed,
                check=settings.check,
                progress=progress,
            )
    except _Timeout:
        return [_failure(task, settings, "timeout", f"no result within {settings.timeout:g} s", None)]
    except MeshError as err:
        return [_failure(task, settings, "load_error", str(err), None)]
    except HandposeError as err:
        return [_failure(task, settings, "input_error", str(err), None)]
    except Exception as err:  # a bug: the batch goes on and the row says what happened
        return [_failure(task, settings, "error", f"{type(err).__name__}: {err}", None)]
    if not result.grasps:
        return [_failure(task, settings, "no_grasp", str(result.reason), result.object)]
    return [_grasp_row(task, rank, sol) for rank, sol in enumerate(result.grasps, 1)]


def _base(task: Task, obj: Any) -> dict[str, Any]:
    """The object's columns: its identity, and the scale and mass used (as given before loading)."""
    job = task.job
    row = dict.fromkeys(COLUMNS)
    row.update(key=task.key, object=job.object, path=job.path, sha256=job.sha256, seed=task.seed)
    if obj is not None:
        row.update(scale=float(obj.scale), mass=float(obj.mass), density=float(obj.density))
    else:  # not loaded: what would have been used (make_job resolved the defaults)
        row.update(scale=job.scale, mass=job.mass, density=job.density)
    return row


def _failure(task: Task, settings: Settings, status: str, error: str, obj: Any) -> dict[str, Any]:
    row = _base(task, obj)
    row.update(status=status, error=" ".join(error.split()))
    return row


def _rows(a: Any) -> list[list[float]]:
    return (np.asarray(a, dtype=float) + 0.0).tolist()


def _grasp_row(task: Task, rank: int, sol: Any) -> dict[str, Any]:
    post, hand = sol.posture, sol.hand
    fr = post.friction
    row = _base(task, sol.object)
    row.update(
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
            ("path", pa.string()),
            ("sha256", pa.string()),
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
    "key object path sha256 scale mass density seed status error rank cost phi theta rotation "
    "gravity_direction "
    "contacts normals forces normal_forces friction_usage margin min_normal push response push_capacity "
    "worst_usage hand joints base_pose "
    "torque_ok check_ok seconds"
).split()


# ---- the client: parts, scheduling, the final table ----


def parts_folder(out: Path) -> Path:
    """Where the parts of an output live: ``RESULTS.parquet.parts/`` beside it."""
    return out.with_name(out.name + ".parts")


def check_out(
    out: str | os.PathLike[str], jobs: list[Job], source: str | os.PathLike[str] | None = None
) -> Path:
    """Refuse an output that would replace an input or a file that is not a results table.

    Args:
        out: the results table to write.
        jobs: the objects: ``out`` must be none of their meshes.
        source: the batch's INPUT (the CSV, or the folder: no mesh inside it is written).

    Raises:
        OutputError: ``out`` is the input list or an object's mesh, a mesh inside the input
            folder, not a ``.parquet`` file, or an existing file that is not Parquet.
    """
    out = Path(out)
    full = out.expanduser().resolve()
    what = f"cannot write the table '{out}'"
    for job in jobs:
        if full == Path(job.path):
            raise OutputError(f"{what}: it is the mesh of the object '{job.object}'; choose another --out")
    if source is not None:
        src = Path(source).expanduser().resolve()
        if full == src:
            raise OutputError(f"{what}: it is the batch's input; choose another --out")
        if src.is_dir() and full.is_relative_to(src) and full.suffix.lower() in MESH_SUFFIXES:
            raise OutputError(f"{what}: it would be a mesh inside the input folder '{source}'")
    if out.suffix.lower() != ".parquet":
        raise OutputError(f"{what}: the table is Parquet, so --out needs a .parquet file name")
    if out.exists() or out.is_symlink():
        parquet = False
        if out.is_file():  # never open a pipe or a device
            try:
                with open(out, "rb") as fh:
                    parquet = fh.read(4) == b"PAR1"
            except OSError:
                pass
        if not parquet:
            raise OutputError(
                f"{what}: it exists and is not a Parquet file, so it is not replaced; "
                "remove it or choose another --out"
            )
    return out


def _settings_json(settings: Settings) -> str:
    return json.dumps(
        {f.name: _jsonable(getattr(settings, f.name)) for f in dataclasses.fields(settings)}, sort_keys=True
    )


def _write_part(folder: Path, task: Task, settings: Settings, rows: list[dict[str, Any]]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from handpose._io import write_atomic

    about = {"object": task.job.object, **task.job.identity(), "status": rows[0]["status"]}
    meta = {META_SETTINGS: _settings_json(settings).encode(), META_OBJECT: json.dumps(about).encode()}
    table = pa.Table.from_pylist(rows, schema=schema().with_metadata(meta))
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    write_atomic(folder / f"{task.key}.parquet", sink.getvalue().to_pybytes())


def _part_info(path: Path, task: Task) -> dict[str, Any] | None:
    """A part's recorded status and settings, or None (with a warning) when it is not valid."""
    import pyarrow.parquet as pq

    try:
        found = pq.read_schema(path)
        meta = found.metadata or {}
        about = json.loads(meta[META_OBJECT])
        recorded = json.loads(meta[META_SETTINGS])
        valid = found.remove_metadata().equals(schema()) and isinstance(about, dict)
        reason = "" if valid else "its columns are not this version's"
    except Exception as err:  # noqa: BLE001 - whatever is wrong with the file, it is replanned
        valid, reason = False, " ".join(str(err).split()) or type(err).__name__
    if not valid:
        warnings.warn(
            f"part '{path}' of '{task.job.object}' is not a valid results part ({reason}): planning it again",
            HandposeWarning,
            stacklevel=3,
        )
        return None
    return {"status": about.get("status"), "timeout": recorded.get("timeout")}


def _settings_differ(folder: Path, settings: Settings) -> list[str]:
    """The result-deciding settings in which the parts folder's record differs from these."""
    manifest = folder / MANIFEST
    if not manifest.is_file() or not any(folder.glob("*.parquet")):
        return []
    try:
        old = json.loads(manifest.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []  # unreadable: the keys still keep other settings' results apart
    if not isinstance(old, dict):
        return []
    new = settings.result_fields()
    return [f"{k} {_text(old.get(k))} (now {_text(v)})" for k, v in new.items() if old.get(k, v) != v]


def _text(value: Any) -> str:
    return "default" if value is None else json.dumps(value)


@dataclass
class Summary:
    """What a batch did.

    Attributes:
        objects: distinct objects in the input (repeated rows are one).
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
        jobs: the objects (:func:`read_input`); repeats are planned once.
        settings: the plan options (checked here, before any work).
        out: the results table to write (Parquet).
        workers: local worker processes (default: one per core); 0 plans one object after
            the other from this process, without Dask.
        scheduler: address of an existing Dask scheduler (``tcp://host:8786``) instead of a
            local cluster.
        force: replan every object; the parts folder's earlier parts are removed first.
        progress: called as ``progress(done, total, seconds)`` once before the first object
            (``done`` 0) and as objects finish (``handpose.cli.progress_bar`` draws it).
        announce: called with the local cluster's dashboard address.

    Returns:
        What the run did.

    Raises:
        InputError: a setting out of its range, or an output whose parts were planned with
            other settings (naming them) and no ``force``.
        OutputError: the output cannot be written.
    """
    from handpose._util import require_module

    settings = settings.checked()
    require_module("pyarrow.parquet", "handpose batch", "batch")
    if not (workers == 0 and scheduler is None):
        require_module("dask.distributed", "handpose batch", "batch")
    out = check_out(out, jobs)
    folder = parts_folder(out)
    if not out.parent.is_dir():
        raise OutputError(f"cannot write '{out}': directory '{out.parent}' does not exist")
    if not force:
        differ = _settings_differ(folder, settings)
        if differ:
            raise InputError(
                f"'{out}' holds results planned with other settings: {', '.join(differ)}; rerun with "
                "--force to replan every object with these settings, or choose another --out"
            )
    try:
        folder.mkdir(exist_ok=True)
    except OSError as err:
        raise OutputError(f"cannot write the parts folder '{folder}': {err.strerror}") from err
    from handpose._io import write_atomic

    if force:
        for old in folder.glob("*.parquet"):
            old.unlink()
    write_atomic(folder / MANIFEST, json.dumps(settings.result_fields(), sort_keys=True, indent=1) + "\n")
    start = time.perf_counter()
    tasks = list(_unique_tasks(make_task(j, settings) for j in jobs))
    summary = Summary(objects=len(tasks))
    todo = []
    for task in tasks:
        path = folder / f"{task.key}.parquet"
        info = _part_info(path, task) if not force and path.is_file() else None
        # a timeout is planned again under a longer timeout
        longer = (
            info is not None and info["status"] == "timeout" and (info["timeout"] or 0) < settings.timeout
        )
        if info is None or longer:
            todo.append(task)
        else:
            summary.skipped += 1
    total = len(todo)
    if progress is not None:
        progress(0, total, 0.0)

    def finished(task: Task, rows: list[dict[str, Any]]) -> None:
        _write_part(folder, task, settings, rows)
        summary.computed += 1
        if progress is not None:
            progress(summary.computed, total, time.perf_counter() - start)

    if workers == 0 and scheduler is None:
        try:
            for task in todo:
                finished(task, run_job(task.job, settings, task))
        finally:
            close_idle()
    elif todo:
        _run_dask(todo, settings, finished, workers, scheduler, announce, summary)
    summary.rows, summary.failed = _assemble(tasks, folder, out, settings)
    summary.seconds = time.perf_counter() - start
    return summary


def _unique_tasks(tasks: Iterator[Task]) -> Iterator[Task]:
    seen = set()
    for t in tasks:
        if t.key not in seen:
            seen.add(t.key)
            yield t


def _run_dask(
    todo: list[Task],
    settings: Settings,
    finished: Callable[[Task, list[dict[str, Any]]], None],
    workers: int | None,
    scheduler: str | None,
    announce: Callable[[str], None] | None,
    summary: Summary,
) -> None:
    cluster: Any = None
    client: Any = None
    watchdog: threading.Timer | None = None
    try:
        if scheduler is None:
            n = workers or os.cpu_count() or 1
            from handpose.planning.cluster import LocalProcessCluster

            # first: its workers start (and warm their planning children) while Dask imports here
            cluster = LocalProcessCluster(n, warm=(settings.hand, settings.check))
            summary.dashboard = cluster.dashboard
            if announce is not None:
                announce(cluster.dashboard)
            from dask.distributed import Client

            client = Client(cluster.address)
        else:
            from dask.distributed import Client

            try:
                client = Client(scheduler, timeout=30)
            except OSError as err:
                raise InputError(f"cannot reach the Dask scheduler at '{scheduler}': {err}") from err
        n_workers = len(client.scheduler_info().get("workers", {})) if cluster is None else cluster.n
        limit = IN_FLIGHT_PER_WORKER * max(1, n_workers or workers or 1)
        import asyncio  # loaded with Dask: `import handpose` does not pay for it

        from dask.distributed import wait

        queue = iter(todo)
        pending: dict[Any, Task] = {}

        def submit(task: Task) -> None:
            future = client.submit(
                run_job, task.job, settings, task, key=f"handpose-{task.key}", pure=False, retries=2
            )
            pending[future] = task

        for task in queue:
            submit(task)
            if len(pending) >= limit:
                break
        while pending:
            try:
                done, _ = wait(list(pending), timeout=1.0, return_when="FIRST_COMPLETED")
            except (TimeoutError, asyncio.TimeoutError):  # distinct types on Python 3.10
                done = set()
            if cluster is not None:
                cluster.revive()
            for future in done:
                task = pending.pop(future)
                try:
                    rows = future.result()
                except Exception as err:  # the task's worker died more often than Dask retries
                    rows = [_failure(task, settings, "error", f"{type(err).__name__}: {err}", None)]
                finished(task, rows)
                future.release()
                nxt = next(queue, None)
                if nxt is not None:
                    submit(nxt)
    except KeyboardInterrupt:  # Ctrl-C: the teardown below must not hang (Dask's once did)
        watchdog = threading.Timer(TEARDOWN_LIMIT, _exit_interrupted)
        watchdog.daemon = True
        watchdog.start()
        raise
    finally:
        import logging

        dask_log = logging.getLogger("distributed")
        level = dask_log.level
        dask_log.setLevel(logging.CRITICAL)  # the killed workers' closed comms are logged with tracebacks
        try:
            if cluster is not None:
                cluster.kill_workers()  # first: nothing waits for a task to end
            if client is not None:
                client.close(timeout=5)
            if cluster is not None:
                cluster.close()
        finally:
            dask_log.setLevel(level)
            if watchdog is not None:
                watchdog.cancel()


def _exit_interrupted() -> None:
    """The batch's teardown has hung past ``TEARDOWN_LIMIT``: end the process (its workers are dead)."""
    sys.stderr.write("error: interrupted\n")
    sys.stderr.flush()
    os._exit(130)


def _assemble(tasks: list[Task], folder: Path, out: Path, settings: Settings) -> tuple[int, Counter]:
    """Write the final table from the parts, in the input's order; return (rows, failures)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from handpose._io import write_atomic

    tables: list[Any] = []
    failed: Counter[str] = Counter()
    for task in tasks:
        path = folder / f"{task.key}.parquet"
        try:
            table = pq.read_table(path, schema=schema())
        except Exception as err:  # noqa: BLE001 - checked or written by this run: a real fault
            raise OutputError(f"cannot read the part '{path}' of '{task.job.object}': {err}") from err
        names = pa.array([task.job.object] * table.num_rows, pa.string())
        tables.append(table.set_column(table.schema.get_field_index("object"), "object", names))
        status = table.column("status")[0].as_py()
        if status != "ok":
            failed[status] += 1
    table = pa.concat_tables(tables) if tables else schema().empty_table()
    table = table.replace_schema_metadata({META_SETTINGS: _settings_json(settings).encode()})
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    write_atomic(out, sink.getvalue().to_pybytes())
    return table.num_rows, failed
