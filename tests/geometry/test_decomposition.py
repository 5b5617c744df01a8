"""Convex decomposition of non-convex objects: pieces that fill the mesh, cached per mesh content."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

pytest.importorskip("coacd")

from handpose.exceptions import HandposeWarning  # noqa: E402
from handpose.geometry import decomposition  # noqa: E402
from handpose.geometry.decomposition import cache_dir, convex_piece, decompose  # noqa: E402


def ring(segments: int = 24) -> trimesh.Trimesh:
    """A small thick ring (its hull is 1.5 x its volume)."""
    return trimesh.creation.annulus(r_min=0.02, r_max=0.035, height=0.05, sections=segments)


def inside_any(pieces, points):
    from scipy.spatial import ConvexHull

    hit = np.zeros(len(points), dtype=bool)
    for v, _ in pieces:
        eq = ConvexHull(v).equations
        hit |= (points @ eq[:, :3].T + eq[:, 3] <= 1e-12).all(axis=1)
    return hit


def test_the_pieces_of_a_ring_leave_its_hole_open(tmp_path, monkeypatch):
    """The ring's pieces are convex, cover most of it and leave its axis empty (the hull fills it)."""
    monkeypatch.setenv(decomposition.CACHE_ENV, str(tmp_path))
    mesh = ring()
    result = decompose(mesh.vertices, mesh.faces)
    assert len(result.pieces) >= 3 and not result.cached
    rng = np.random.default_rng(0)
    points = rng.uniform(*mesh.bounds, size=(4000, 3))
    inside = mesh.contains(points)
    covered = inside_any(result.pieces, points)
    assert (covered & inside).sum() / inside.sum() > 0.9
    assert (covered & ~inside).sum() / covered.sum() < 0.25
    axis = np.column_stack([np.zeros(5), np.zeros(5), np.linspace(-0.02, 0.02, 5)])
    assert not inside_any(result.pieces, axis).any()
    for v, f in result.pieces:  # outward-wound closed pieces
        assert trimesh.Trimesh(v, f, process=False).volume > 0


def test_a_cached_rerun_pays_nothing(tmp_path, monkeypatch):
    """A second decomposition of the same mesh (even rescaled) reads the cache: CoACD is not run."""
    monkeypatch.setenv(decomposition.CACHE_ENV, str(tmp_path))
    mesh = ring(20)
    first = decompose(mesh.vertices, mesh.faces)
    assert first.path.parent == tmp_path / "decompositions" and first.path.is_file()
    assert [p.name for p in first.path.parent.iterdir()] == [first.path.name]  # no temporary left

    def fail(*args, **kwargs):
        raise AssertionError("CoACD ran again")

    import coacd

    monkeypatch.setattr(coacd, "run_coacd", fail)
    again = decompose(mesh.vertices, mesh.faces)
    assert again.cached and again.seconds < 0.5
    for (v1, f1), (v2, f2) in zip(first.pieces, again.pieces):
        np.testing.assert_allclose(v1, v2, rtol=0, atol=1e-15)
        assert np.array_equal(f1, f2)
    scaled = decompose(mesh.vertices * 2.0, mesh.faces)  # the key is scale-free
    assert scaled.cached
    np.testing.assert_allclose(scaled.pieces[0][0], 2.0 * first.pieces[0][0], atol=1e-15)


def test_a_damaged_cache_file_is_computed_again(tmp_path, monkeypatch):
    """A truncated cache file is not trusted: the pieces are computed again and the file replaced."""
    monkeypatch.setenv(decomposition.CACHE_ENV, str(tmp_path))
    mesh = ring(16)
    first = decompose(mesh.vertices, mesh.faces)
    first.path.write_bytes(first.path.read_bytes()[:40])
    again = decompose(mesh.vertices, mesh.faces)
    assert not again.cached and len(again.pieces) == len(first.pieces)
    assert decompose(mesh.vertices, mesh.faces).cached


def test_the_cache_folder_follows_the_environment(monkeypatch, tmp_path):
    """HANDPOSE_CACHE wins; without it the user's cache directory (XDG_CACHE_HOME if no platformdirs)."""
    monkeypatch.setenv(decomposition.CACHE_ENV, str(tmp_path / "c"))
    assert cache_dir() == tmp_path / "c"
    monkeypatch.delenv(decomposition.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    import importlib.util

    if importlib.util.find_spec("platformdirs") is None:
        assert cache_dir() == tmp_path / "xdg" / "handpose"
    else:
        assert cache_dir().name == "handpose"


def test_slivers_are_not_pieces():
    """Flat or tiny point sets give no piece; a tetrahedron gives itself, wound outward."""
    assert convex_piece(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]])) is None
    v, f = convex_piece(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]))
    assert trimesh.Trimesh(v, f, process=False).volume == pytest.approx(1 / 6)


def test_the_pieces_of_a_closed_mesh_lie_on_its_surface(tmp_path, monkeypatch):
    """Without CoACD's remeshing (a closed mesh), the ring's surface lies on the pieces' union.

    That is where fingertips rest, not under a proud layer (~1 % of the size with remeshing).
    """
    from scipy.spatial import ConvexHull

    monkeypatch.setenv(decomposition.CACHE_ENV, str(tmp_path))
    mesh = ring()
    pieces = decompose(mesh.vertices, mesh.faces).pieces
    eqs = [ConvexHull(v).equations for v, _ in pieces]
    points = trimesh.sample.sample_surface(mesh, 200, seed=2)[0]
    depth = np.array([-min((p @ e[:, :3].T + e[:, 3]).max() for e in eqs) for p in points])
    assert np.median(depth) < 1e-6 * 0.07


def test_a_crash_at_one_seed_is_retried_at_the_next_without_remeshing(tmp_path, monkeypatch):
    """CoACD crashing on a closed mesh at seed 0 (two of pybullet's random objects) runs at seed 1.

    Not remeshed, so the pieces stay on the surface (remeshed they stood ~1 % proud).
    """
    monkeypatch.setenv(decomposition.CACHE_ENV, str(tmp_path))
    real = decomposition._isolated
    runs = []

    def crash_at_seed_0(unit, faces, settings, mode, *progress):
        runs.append((mode, settings.seed))
        return None if settings.seed == 0 else real(unit, faces, settings, mode, *progress)

    monkeypatch.setattr(decomposition, "_isolated", crash_at_seed_0)
    mesh = ring(12)
    assert len(decompose(mesh.vertices, mesh.faces).pieces) >= 3
    assert runs == [("off", 0), ("off", 1)]


def test_a_crashing_decomposition_is_retried_with_remeshing_then_refused(tmp_path, monkeypatch):
    """A CoACD crash without remeshing at every seed tried is retried with it; then a clear InputError.

    CoACD runs in a child process: two crashes are an InputError that names --surface hull
    (never a dead process).
    """
    from handpose.exceptions import InputError

    monkeypatch.setenv(decomposition.CACHE_ENV, str(tmp_path))
    real = decomposition._isolated
    modes = []

    def crash_without_remeshing(unit, faces, settings, mode, *progress):
        modes.append(mode)
        return None if mode == "off" else real(unit, faces, settings, mode, *progress)

    monkeypatch.setattr(decomposition, "_isolated", crash_without_remeshing)
    mesh = ring(12)
    tries = decomposition.SEED_TRIES
    assert len(decompose(mesh.vertices, mesh.faces).pieces) >= 3 and modes == ["off"] * tries + ["on"]
    monkeypatch.setattr(decomposition, "_isolated", lambda *args: None)
    with pytest.raises(InputError, match="--surface hull"):
        decompose(mesh.vertices * 1.1 + 0.01, mesh.faces)  # another mesh: not cached
    monkeypatch.setattr(decomposition, "_CHILD", "import os; os.abort()")  # the child dies
    assert real(mesh.vertices, mesh.faces, decomposition.DEFAULT_SETTINGS, "off") is None


def test_a_hanging_decomposition_is_abandoned_at_its_timeout(monkeypatch):
    """A child that never finishes is killed at COACD_TIMEOUT and counts as a failed decomposition."""
    import time

    monkeypatch.setattr(decomposition, "_CHILD", "import time; time.sleep(60)")
    monkeypatch.setattr(decomposition, "COACD_TIMEOUT", 0.5)
    mesh = ring(12)
    start = time.monotonic()
    assert decomposition._isolated(mesh.vertices, mesh.faces, decomposition.DEFAULT_SETTINGS, "off") is None
    assert time.monotonic() - start < 10.0


def test_a_cache_that_cannot_be_written_is_a_warning(tmp_path, monkeypatch):
    """A cache folder that cannot be made warns and still returns the pieces (no error)."""
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv(decomposition.CACHE_ENV, str(blocker))
    mesh = ring(16)
    with pytest.warns(HandposeWarning, match="could not cache the convex decomposition"):
        result = decompose(mesh.vertices, mesh.faces)
    assert len(result.pieces) >= 3 and not result.cached


def test_stale_temporaries_are_swept_and_fresh_ones_kept(tmp_path, monkeypatch):
    """A temporary left by a killed write is removed once old; one being written now is not."""
    import os
    import time

    monkeypatch.setenv(decomposition.CACHE_ENV, str(tmp_path))
    folder = tmp_path / "decompositions"
    folder.mkdir()
    stale, fresh = folder / ".old.npz.abc.tmp", folder / ".new.npz.def.tmp"
    stale.write_bytes(b"x")
    fresh.write_bytes(b"x")
    past = time.time() - 2 * decomposition.STALE_AFTER
    os.utime(stale, (past, past))
    mesh = ring(16)
    decompose(mesh.vertices, mesh.faces)
    assert not stale.exists() and fresh.exists()


def test_a_running_decomposition_reports_coacds_passes_and_a_cached_one_nothing(tmp_path, monkeypatch):
    """The progress callback: from "starting" through CoACD's cutting passes to "done"; silent when cached."""
    monkeypatch.setenv(decomposition.CACHE_ENV, str(tmp_path))
    mesh = ring(16)
    seen = []
    first = decompose(mesh.vertices, mesh.faces, progress=seen.append)
    assert not first.cached and seen[0].step == "starting" and seen[-1].step == "done"
    assert {p.faces for p in seen} == {len(mesh.faces)}
    seconds = [p.seconds for p in seen]
    assert seconds == sorted(seconds) and seconds[-1] <= first.seconds
    cuts = [p.cut for p in seen if p.step == "cutting" and p.cut is not None]
    assert cuts == sorted(cuts) and set(cuts) == set(range(max(cuts) + 1)), seen  # each pass reported
    assert all(0 <= p.begun <= p.parts for p in seen if p.cut is not None and p.step == "cutting")
    again = []
    with decomposition.reporting(again.append):  # the context's callback, as the CLI sets it
        assert decompose(mesh.vertices, mesh.faces).cached
    assert again == []
    other = ring(12)
    with decomposition.reporting(again.append):
        decompose(other.vertices, other.faces)
    assert again and again[-1].step == "done"


def test_coacds_log_lines_are_read_into_its_progress():
    """CoACD 1.0.14's info lines: remeshing, its triangles, each pass, its parts begun, the merge."""
    from handpose.geometry.decomposition import DecompositionProgress, read_log_line

    log = """[2026-01-01 10:00:00.000] [CoACD] [info] threshold               0.05
[2026-01-01 10:00:00.000] [CoACD] [info]  - Preprocess
[2026-01-01 10:00:00.400] [CoACD] [info] # Triangles: 219320
[2026-01-01 10:00:00.400] [CoACD] [info]  - Decomposition (MCTS)
[2026-01-01 10:00:00.400] [CoACD] [info] iter 0 ---- waiting pool: 1
[2026-01-01 10:00:00.401] [CoACD] [info] Processing [0.0%]
[2026-01-01 10:00:30.000] [CoACD] [info] Processing [100.0%]
[2026-01-01 10:00:30.000] [CoACD] [info] iter 1 ---- waiting pool: 32
[2026-01-01 10:00:30.001] [CoACD] [info] Processing [50.0%]
[2026-01-01 10:00:30.002] [CoACD] [info] Processing [0.0%]"""
    status = DecompositionProgress(faces=864)
    steps = []
    for line in log.splitlines():
        status = read_log_line(status, line)
        steps.append((status.step, status.triangles, status.cut, status.parts, status.begun))
    assert steps[0] == ("starting", None, None, None, None)
    assert steps[1] == ("remeshing", None, None, None, None)
    assert steps[2] == ("remeshing", 219320, None, None, None)
    cutting = [step[2:] for step in steps[4:]]
    assert cutting == [(0, 1, 0), (0, 1, 1), (0, 1, 1), (1, 32, 0), (1, 32, 4), (1, 32, 8)]
    assert {step[:2] for step in steps[3:]} == {("cutting", 219320)}
    merged = read_log_line(status, "[x] [CoACD] [info]  - Merge Convex Hulls")
    assert merged.step == "merging" and read_log_line(merged, "garbage") == merged


def test_a_silent_child_is_a_hang_retried_at_the_next_seed(tmp_path, monkeypatch):
    """A CoACD child whose log stays silent for COACD_STALL is killed and the next seed runs.

    CoACD hung at random on two of 25 pybullet meshes; waiting for COACD_TIMEOUT (900 s)
    and then remeshing cost 15 minutes and moved the pieces off the surface.
    """
    import time

    monkeypatch.setenv(decomposition.CACHE_ENV, str(tmp_path))
    monkeypatch.setattr(decomposition, "COACD_STALL", 1.0)
    real_child = decomposition._CHILD
    hang = (
        "import json, sys, time\n"
        "if json.loads(sys.argv[3])['seed'] == 0:\n"
        "    print('[info] iter 0', flush=True); time.sleep(60)\n"
    )
    monkeypatch.setattr(decomposition, "_CHILD", hang + real_child)
    seeds = []
    real = decomposition._isolated

    def traced(unit, faces, settings, mode, *progress):
        seeds.append((mode, settings.seed))
        return real(unit, faces, settings, mode, *progress)

    monkeypatch.setattr(decomposition, "_isolated", traced)
    mesh = ring(12)
    start = time.monotonic()
    assert len(decompose(mesh.vertices, mesh.faces).pieces) >= 3
    assert seeds == [("off", 0), ("off", 1)]
    assert time.monotonic() - start < 30.0
