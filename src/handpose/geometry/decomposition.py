"""Approximate convex decomposition of an object's mesh (the physics check's collision shape).

MuJoCo collides convex geoms only (a mesh geom is its convex hull), so a non-convex object
is simulated as a set of convex pieces whose union approximates it: CoACD (Wei et al.
2022, collision-aware concavity), the decomposition the grasp benchmarks use. It costs
seconds to minutes per mesh, so each decomposition is computed once per mesh content and
cached: the key is a hash of the mesh normalized to its extent (so a rescaled mesh reuses
it), the method, its version and its settings; the file is written atomically, so a
concurrent batch worker sees the whole file or none.

The cache lives in ``$HANDPOSE_CACHE`` if set, else the user's cache directory
(``platformdirs.user_cache_dir("handpose")`` when platformdirs is installed, else
``$XDG_CACHE_HOME/handpose`` or ``~/.cache/handpose``), under ``decompositions/``.

While CoACD runs, its child process forwards CoACD's log through a pipe, read as
:class:`DecompositionProgress` (its step, its cutting pass, the parts that pass cuts and
how many it has begun) and reported every ``PROGRESS_TICK`` seconds (and at each new pass)
to a callback: the ``progress`` argument of :func:`decompose`, else the one set by
:func:`reporting` (how the CLI draws its live line without the planner or the check passing
it on). A decomposition read from the cache reports nothing.
"""

from __future__ import annotations

import hashlib
import io
import os
import re
import time
import warnings
import zipfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from handpose._io import write_atomic
from handpose.exceptions import HandposeWarning, InputError, OutputError
from handpose.tolerances import tol

CACHE_ENV = "HANDPOSE_CACHE"
COACD_TIMEOUT = 900.0  # [s] a decomposition still running then is abandoned (CoACD can hang)
# [s] a CoACD run whose log stays silent this long has hung (it did, twice in 25 meshes, at
# random: the same seeds then ran in 4-11 s); it is retried at the next seed. The longest
# silence measured in a run that finished was 17.5 s (the remeshed mug, 94 s, loaded machine).
COACD_STALL = 240.0
PROGRESS_TICK = 0.25  # [s] between progress reports while CoACD runs
SEED_TRIES = 3  # seeds a crashing CoACD is run with before remeshing (or giving up)


@dataclass(frozen=True)
class DecompositionSettings:
    """How a mesh is decomposed (CoACD's parameters; see ``coacd.run_coacd``).

    Attributes:
        threshold: concavity allowed in a piece, relative to the mesh's extent (CoACD's
            default 0.05; smaller gives more, tighter pieces and costs more).
        max_pieces: most pieces kept (-1: as many as the threshold needs).
        resolution: CoACD's sampling resolution for the concavity metric.
        mcts_iterations: its tree-search iterations per cut.
        mcts_nodes: its tree-search children per node.
        preprocess_resolution: the voxel resolution of its manifold pre-processing.
        preprocess: ``"auto"``: no pre-processing for a closed mesh (a watertight,
            consistently wound one: its pieces then lie on its surface exactly where it is
            locally convex, where fingertips rest), CoACD's voxel remeshing for any other
            (its pieces then stand ~1 % of the size proud of the surface); or ``"on"``,
            ``"off"``.
        seed: its random seed (the result is deterministic for a seed).
    """

    threshold: float = 0.05
    max_pieces: int = -1
    resolution: int = 2000
    mcts_iterations: int = 150
    mcts_nodes: int = 20
    preprocess_resolution: int = 50
    preprocess: str = "auto"
    seed: int = 0


DEFAULT_SETTINGS = DecompositionSettings()


@dataclass(frozen=True)
class DecompositionProgress:
    """Where a running decomposition is, read from CoACD's log.

    CoACD cuts in passes: each pass cuts every part still more concave than the threshold
    in two, until none is; how many passes a mesh needs is not known in advance.

    Attributes:
        faces: the mesh's triangles.
        seconds: [s] since the decomposition started.
        step: ``"starting"``, ``"remeshing"`` (CoACD's manifold pre-processing),
            ``"cutting"`` (its tree search), ``"merging"`` (of the pieces) or ``"done"``
            (the last report, also after a failure).
        triangles: the triangles CoACD cuts (the remeshed mesh's after remeshing), or None
            before it says.
        cut: the cutting pass (0, 1, ...), or None before the first.
        parts: the parts this pass cuts, or None.
        begun: of those, how many it has begun (its threads log every tenth part as they
            begin it, and the pass's end: counted from those lines, so in steps), or None.
    """

    faces: int
    seconds: float = 0.0
    step: str = "starting"
    triangles: int | None = None
    cut: int | None = None
    parts: int | None = None
    begun: int | None = None


ProgressCallback = Callable[[DecompositionProgress], None]

_REPORTER: ContextVar[ProgressCallback | None] = ContextVar("handpose_decomposition_progress", default=None)


@contextmanager
def reporting(progress: ProgressCallback | None) -> Iterator[None]:
    """Report each decomposition computed in this context to ``progress`` (None: to nobody).

    For callers that reach :func:`decompose` through code that does not pass a callback on
    (the planner's check stage, :func:`handpose.pipeline.check`).
    """
    token = _REPORTER.set(progress)
    try:
        yield
    finally:
        _REPORTER.reset(token)


_LOG_LINE = re.compile(
    r"(?P<pre>- Preprocess$)|(?P<tri># Triangles: (?P<n>\d+))|(?P<mcts>- Decomposition)"
    r"|(?P<iter>iter (?P<cut>\d+) -+ waiting pool: (?P<pool>\d+))"
    r"|(?P<pct>Processing \[(?P<percent>[\d.]+)%\])|(?P<merge>- Merge)"
)


def read_log_line(status: DecompositionProgress, line: str) -> DecompositionProgress:
    """The progress after one line of CoACD's log (its ``info`` level); unknown lines change nothing."""
    m = _LOG_LINE.search(line.strip())
    if m is None:
        return status
    if m["pre"]:
        return replace(status, step="remeshing")
    if m["tri"]:
        return replace(status, triangles=int(m["n"]))
    if m["mcts"]:
        return replace(status, step="cutting")
    if m["iter"]:
        return replace(status, step="cutting", cut=int(m["cut"]), parts=int(m["pool"]), begun=0)
    if m["pct"] and status.parts is not None:  # CoACD logs part p when p % (parts // 10 + 1) == 0
        parts, begun = status.parts, status.begun or 0
        begun = parts if float(m["percent"]) >= 100.0 else min(parts, begun + parts // 10 + 1)
        return replace(status, begun=begun)
    if m["merge"]:
        return replace(status, step="merging", begun=None)
    return status


@dataclass(frozen=True)
class Decomposition:
    """Convex pieces of a mesh.

    Attributes:
        pieces: each piece's (vertices (v, 3) [m, the mesh's frame], faces (f, 3)), convex.
        seconds: time to compute it (0 when read from the cache... plus the read).
        cached: whether it was read from the cache.
        path: the cache file.
    """

    pieces: tuple[tuple[np.ndarray, np.ndarray], ...]
    seconds: float
    cached: bool
    path: Path | None


def cache_dir() -> Path:
    """The folder decompositions are cached in (see the module docstring); not created here."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    try:
        import platformdirs

        return Path(platformdirs.user_cache_dir("handpose"))
    except ImportError:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        return Path(base) / "handpose"


def _coacd() -> Any:
    try:
        import coacd
    except ImportError as err:
        raise InputError(
            "simulating a non-convex object needs CoACD: pip install 'handpose[sim]' "
            "(or simulate its convex hull with --surface hull)"
        ) from err
    return coacd


def _key(unit_vertices: np.ndarray, faces: np.ndarray, settings: DecompositionSettings, version: str) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(unit_vertices, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(faces, dtype="<i8").tobytes())
    h.update(f"coacd {version} {settings!r}".encode())
    return h.hexdigest()[:32]


def decompose(
    vertices: np.ndarray,
    faces: np.ndarray,
    settings: DecompositionSettings | None = None,
    progress: ProgressCallback | None = None,
) -> Decomposition:
    """The convex pieces of a mesh, from the cache or computed (then cached).

    Args:
        vertices: (v, 3) the mesh's vertices [m].
        faces: (f, 3) its triangles.
        settings: CoACD's parameters (default: the module's ``DEFAULT_SETTINGS``, read at
            call time).
        progress: called with a :class:`DecompositionProgress` every ``PROGRESS_TICK``
            seconds while CoACD runs, and once with step ``"done"`` after it (default: the
            callback of the enclosing :func:`reporting`, if any); never for a cached mesh.

    Returns:
        The pieces, in the mesh's frame and units.

    Raises:
        InputError: CoACD is not installed, or it returned no piece.
    """
    import trimesh

    t0 = time.perf_counter()
    settings = DEFAULT_SETTINGS if settings is None else settings
    vertices = np.asarray(vertices, dtype=float)
    faces = np.asarray(faces, dtype=np.int64)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    centre, extent = 0.5 * (lo + hi), float((hi - lo).max())
    unit = (vertices - centre) / extent
    coacd = _coacd()
    version = getattr(coacd, "__version__", "?")
    mode = settings.preprocess
    if mode == "auto":
        mesh = trimesh.Trimesh(unit, faces, process=False)
        mode = "off" if mesh.is_watertight and mesh.is_winding_consistent else "on"
    # a closed mesh's entry of before the seed retries may hold remeshed pieces: not reused
    tag = version + mode + ("" if mode == "on" else " seeds")
    path = cache_dir() / "decompositions" / f"{_key(unit, faces, settings, tag)}.npz"
    pieces = _read(path)
    cached = pieces is not None
    if pieces is None:
        report = _REPORTER.get() if progress is None else progress
        status = DecompositionProgress(faces=len(faces))
        try:
            parts = _retried(unit, faces, settings, mode, report, status, t0)
            if parts is None and mode == "off":  # CoACD crashed on the mesh as given: remesh it first
                parts = _retried(unit, faces, settings, "on", report, status, t0)
        finally:  # also on Ctrl-C: the caller's line is cleared
            if report is not None:
                report(replace(status, seconds=time.perf_counter() - t0, step="done"))
        if parts is None:
            raise InputError(
                "the convex decomposition (CoACD) of the mesh failed; simulate its convex hull with "
                "--surface hull"
            )
        pieces = [p for p in (convex_piece(v) for v in parts) if p is not None]
        if not pieces:
            raise InputError("the convex decomposition of the mesh returned no piece")
        _store(path, pieces)
    placed = tuple((readonly_copy(v * extent + centre), readonly_copy(f)) for v, f in pieces)
    return Decomposition(placed, time.perf_counter() - t0, cached, path)


def _retried(
    unit: np.ndarray,
    faces: np.ndarray,
    settings: DecompositionSettings,
    mode: str,
    report: ProgressCallback | None = None,
    status: DecompositionProgress | None = None,
    started: float | None = None,
) -> list[np.ndarray] | None:
    """CoACD's pieces, its seed moved on after a crash (up to ``SEED_TRIES`` seeds), or None.

    CoACD crashes on some meshes at some seeds only (two of pybullet's random objects at
    seed 0, not at seed 1): retrying keeps a closed mesh's pieces on its surface, where
    remeshing, the last resort, makes them stand ~1 % of the size proud of it. A run whose
    log was silent for ``COACD_STALL`` seconds counts as a crash; one abandoned at
    ``COACD_TIMEOUT`` is not retried.
    """
    import dataclasses

    for seed in range(settings.seed, settings.seed + SEED_TRIES):
        start = time.perf_counter()
        parts = _isolated(
            unit, faces, dataclasses.replace(settings, seed=seed), mode, report, status, started
        )
        if parts is not None or time.perf_counter() - start >= COACD_TIMEOUT:
            return parts
    return None


def _run_coacd(
    unit: np.ndarray, faces: np.ndarray, settings: DecompositionSettings, mode: str, log: str = "error"
) -> list[np.ndarray]:
    """CoACD's pieces' vertices (unit coordinates); its log (at level ``log``) goes to stdout."""
    coacd = _coacd()
    if hasattr(coacd, "set_log_level"):
        coacd.set_log_level(log)
    parts = coacd.run_coacd(
        coacd.Mesh(unit, faces),
        threshold=settings.threshold,
        max_convex_hull=settings.max_pieces,
        resolution=settings.resolution,
        mcts_iterations=settings.mcts_iterations,
        mcts_nodes=settings.mcts_nodes,
        preprocess_resolution=settings.preprocess_resolution,
        preprocess_mode=mode,
        seed=settings.seed,
    )
    return [np.asarray(v, dtype=float) for v, _ in parts]


_CHILD = """
import sys, json, numpy as np
from handpose.geometry.decomposition import DecompositionSettings, _run_coacd
with np.load(sys.argv[1]) as data:
    unit, faces = data["unit"], data["faces"]
settings = DecompositionSettings(**json.loads(sys.argv[3]))
parts = _run_coacd(unit, faces, settings, sys.argv[4], sys.argv[5])
np.savez(sys.argv[2], *parts)
"""


def _isolated(
    unit: np.ndarray,
    faces: np.ndarray,
    settings: DecompositionSettings,
    mode: str,
    report: ProgressCallback | None = None,
    status: DecompositionProgress | None = None,
    started: float | None = None,
) -> list[np.ndarray] | None:
    """CoACD run in a child Python process (it can crash on some meshes), or None when it failed.

    A plain subprocess, not multiprocessing: it neither re-imports the caller's main module
    nor needs a non-daemonic parent (Dask's workers are daemonic). CoACD logs at its
    ``info`` level to the child's stdout, a pipe read here line by line into ``status``
    (reported every ``PROGRESS_TICK`` seconds, elapsed from ``started``, with ``report``);
    a log silent for ``COACD_STALL`` seconds is a hung child, killed.
    """
    import dataclasses
    import json
    import subprocess
    import sys
    import tempfile

    from handpose._isolate import die_with_parent

    started = time.perf_counter() if started is None else started
    status = DecompositionProgress(faces=len(faces)) if status is None else status
    with tempfile.TemporaryDirectory(prefix="handpose-coacd-") as folder:
        given, taken = Path(folder) / "mesh.npz", Path(folder) / "pieces.npz"
        np.savez(given, unit=unit, faces=faces)
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
        options = json.dumps(dataclasses.asdict(settings))
        log = "info"  # also without a report: a silent log is how a hang is told
        args = [sys.executable, "-c", _CHILD, str(given), str(taken), options, mode, log]
        child = subprocess.Popen(  # it dies with this process, and is killed past the timeout
            args,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            preexec_fn=die_with_parent,
        )
        try:
            ended = _follow(child, time.perf_counter() + COACD_TIMEOUT, report, status, started)
        finally:
            if child.poll() is None:  # the timeout, or an interrupt: no orphan left computing
                child.kill()
            child.wait()
            if child.stdout is not None:
                child.stdout.close()
        if not ended or child.returncode != 0 or not taken.is_file():
            return None
        with np.load(taken) as data:
            return [np.asarray(data[f"arr_{i}"], dtype=float) for i in range(len(data.files))]


def _follow(
    child: Any,
    deadline: float,
    report: ProgressCallback | None,
    status: DecompositionProgress,
    started: float,
) -> bool:
    """Read the child's log until it closes its stdout (True) or the deadline passes (False).

    Reports every ``PROGRESS_TICK`` seconds, and at once at each new step or cutting pass.
    A log silent for ``COACD_STALL`` seconds ends it too (False): the child has hung.
    """
    import select
    import subprocess

    fd = child.stdout.fileno()
    pending, last, shown = b"", -float("inf"), ("", -1)
    heard = time.perf_counter()  # the child's last word
    while True:
        now = time.perf_counter()
        if now > deadline or now - heard > COACD_STALL:
            return False
        if report is not None and now - last >= PROGRESS_TICK:
            report(replace(status, seconds=now - started))
            last = now
        ready, _, _ = select.select([fd], [], [], min(PROGRESS_TICK, max(deadline - now, 0.0)))
        if not ready:
            continue
        chunk = os.read(fd, 1 << 16)
        heard = time.perf_counter()
        if not chunk:  # the child has ended (or closed its stdout): wait for it, within the deadline
            try:
                child.wait(timeout=max(deadline - time.perf_counter(), 0.0))
            except subprocess.TimeoutExpired:
                return False
            return True
        *lines, pending = (pending + chunk).split(b"\n")
        for line in lines:
            status = read_log_line(status, line.decode(errors="replace"))
            step = (status.step, -1 if status.cut is None else status.cut)
            if report is not None and step != shown:  # each new step or pass, at once
                report(replace(status, seconds=time.perf_counter() - started))
                last, shown = time.perf_counter(), step


def convex_piece(points: np.ndarray, min_volume: float | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """(vertices, outward-wound faces) of the convex hull of points, or None for a sliver.

    Slivers (volume at most ``min_volume``, default ``tol.piece_volume`` of the unit extent,
    or flat) are dropped.
    """
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(points)
    except (QhullError, ValueError):
        return None
    if hull.volume <= (tol.piece_volume if min_volume is None else min_volume):
        return None
    used = np.unique(hull.simplices)
    vertices = points[used]
    faces = np.searchsorted(used, hull.simplices)
    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    inward = np.einsum("ij,ij->i", normal, tri[:, 0] - vertices.mean(axis=0)) < 0
    faces[inward] = faces[inward][:, ::-1]
    return vertices, faces.astype(np.int64)


STALE_AFTER = 3600.0  # [s] age after which a cache temporary is a leftover of a killed write


def _store(path: Path, pieces: list[tuple[np.ndarray, np.ndarray]]) -> None:
    """Cache the pieces; a cache that cannot be written is a warning, never an error.

    Temporaries older than ``STALE_AFTER`` (left by a process killed while writing) are
    removed first, so the cache folder does not collect them.
    """
    buffer = io.BytesIO()
    np.savez(buffer, *[a for piece in pieces for a in piece])
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        now = time.time()
        for leftover in path.parent.glob(".*.tmp"):
            try:
                if now - leftover.stat().st_mtime > STALE_AFTER:
                    leftover.unlink()
            except OSError:  # another process removed or renamed it
                pass
        write_atomic(path, buffer.getvalue())
    except (OSError, OutputError) as err:
        warnings.warn(
            f"could not cache the convex decomposition in '{path.parent}' ({err}); "
            "it will be computed again next time (set HANDPOSE_CACHE to a writable folder)",
            HandposeWarning,
            stacklevel=3,
        )


def _read(path: Path) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """The cached pieces (unit coordinates), or None when absent or unreadable."""
    if not path.is_file():
        return None
    try:
        with np.load(path) as data:
            arrays = [data[f"arr_{i}"] for i in range(len(data.files))]
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):  # damaged: computed again
        return None
    if not arrays or len(arrays) % 2:
        return None
    return [(arrays[i], arrays[i + 1]) for i in range(0, len(arrays), 2)]


def readonly_copy(a: np.ndarray) -> np.ndarray:
    """A read-only copy of an array."""
    out = np.array(a)
    out.setflags(write=False)
    return out
