"""Batches on Dask: equal to a serial run, resumable after a kill, failures as rows, bad input."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import trimesh

from handpose.batch import Settings, parts_folder, read_input, run_batch

from .conftest import ROOT, run_cli

pytest.importorskip("dask.distributed")

SETTINGS = Settings(candidates=40, top=2, push=0.0)  # the machinery: no pushes, more feasible candidates


def _objects(folder: Path, count: int = 6) -> Path:
    """Boxes, ellipsoids and cylinders of 5-9 cm, written as meshes into a folder."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(1)
    for k in range(count):
        size = rng.uniform(0.05, 0.09)
        if k % 3 == 0:
            mesh = trimesh.creation.box(extents=size * rng.uniform(0.7, 1.0, 3))
        elif k % 3 == 1:
            mesh = trimesh.creation.icosphere(subdivisions=2, radius=size / 2)
            mesh.apply_scale(rng.uniform(0.8, 1.0, 3))
        else:
            mesh = trimesh.creation.cylinder(radius=size / 3, height=size, sections=24)
        mesh.export(folder / f"obj{k}.{'stl' if k % 2 else 'obj'}")
    return folder


def _table(path: Path) -> list[dict]:
    """The table's rows without the timing column."""
    rows = pq.read_table(path).to_pylist()
    for r in rows:
        r.pop("seconds")
    return rows


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """A serial run (no Dask) on generated objects, plus a corrupt mesh."""
    root = tmp_path_factory.mktemp("batch")
    folder = _objects(root / "in")
    (folder / "corrupt.stl").write_bytes(bytes(range(200)))
    out = root / "serial.parquet"
    summary = run_batch(read_input(folder, mass=0.2), SETTINGS, out, workers=0)
    return folder, out, summary


def test_a_local_cluster_gives_the_serial_table(serial, tmp_path):
    """Two Dask workers and the serial run write the same table (each object's seed is its own)."""
    folder, reference, _ = serial
    out = tmp_path / "dask.parquet"
    summary = run_batch(read_input(folder, mass=0.2), SETTINGS, out, workers=2)
    assert summary.computed == 7 and summary.dashboard and summary.dashboard.startswith("http")
    assert _table(out) == _table(reference)


def test_failures_are_rows(serial, tmp_path):
    """A corrupt mesh and an object the hand cannot hold are rows with a status and an error."""
    _, out, summary = serial
    rows = pq.read_table(out).to_pylist()
    corrupt = [r for r in rows if r["object"] == "corrupt.stl"]
    assert len(corrupt) == 1 and corrupt[0]["status"] == "load_error" and corrupt[0]["rank"] is None
    assert "corrupt.stl" in corrupt[0]["error"]
    assert summary.failed == {"load_error": 1}
    ok = [r for r in rows if r["status"] == "ok"]
    assert len(ok) == 6 * SETTINGS.top and all(r["error"] is None for r in ok)
    # types a reader expects: lists of floats
    r = ok[0]
    assert len(r["contacts"]) == 3 and all(isinstance(x, float) for x in r["contacts"][0])
    assert len(r["rotation"]) == 3 and isinstance(r["cost"], float) and r["rank"] == 1
    # unplannable: a 12 mm cube for the Allegro hand
    tiny = tmp_path / "tiny"
    tiny.mkdir()
    trimesh.creation.box(extents=(0.012, 0.012, 0.012)).export(tiny / "cube.stl")
    hand = Settings(candidates=40, top=2, hand="allegro_right")
    s = run_batch(read_input(tiny, mass=0.05), hand, tmp_path / "tiny.parquet", workers=0)
    row = pq.read_table(tmp_path / "tiny.parquet").to_pylist()[0]
    assert row["status"] == "no_grasp" and "too small" in row["error"] and s.failed == {"no_grasp": 1}


def test_a_killed_run_resumes_without_computing_an_object_twice(serial, tmp_path):
    """SIGKILL the whole run midway, run again: the finished parts are kept, the rest computed once.

    The table then equals the serial run's.
    """
    folder, reference, _ = serial
    out = tmp_path / "r.parquet"
    parts = parts_folder(out)
    script = Path(sys.executable).parent / "handpose"
    cmd = [
        str(script),
        "batch",
        str(folder),
        "--out",
        str(out),
        "--mass",
        "0.2",
        "--candidates",
        "40",
        "--top",
        "2",
        "--push",
        "0",
    ]
    proc = subprocess.Popen(
        [*cmd, "--workers", "2"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(list(parts.glob("*.parquet"))) < 2:
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    first = {p.name: p.stat().st_mtime_ns for p in parts.glob("*.parquet")}
    assert 2 <= len(first) < 7, first
    assert not out.exists()  # the table comes at the end
    r = run_cli(
        "batch",
        str(folder),
        "--out",
        str(out),
        "--mass",
        "0.2",
        "--candidates",
        "40",
        "--top",
        "2",
        "--push",
        "0",
        "--workers",
        "2",
    )
    assert r.returncode == 0, r.stderr
    assert f"{7 - len(first)} planned now, {len(first)} done before" in r.stdout
    for name, mtime in first.items():  # not computed again
        assert (parts / name).stat().st_mtime_ns == mtime
    assert len(list(parts.glob("*.parquet"))) == 7
    assert _table(out) == _table(reference)


def test_a_csv_list_with_scales_and_masses(tmp_path):
    """A CSV: paths relative to it, per-object scale and mass; the same mesh at two scales is two objects."""
    shutil_box = tmp_path / "meshes"
    shutil_box.mkdir()
    (shutil_box / "box.stl").write_bytes((ROOT / "objects" / "box.stl").read_bytes())
    listing = tmp_path / "list.csv"
    listing.write_text("path,scale,mass\nmeshes/box.stl,1.0,0.3\nmeshes/box.stl,0.8,\n")
    jobs = read_input(listing, mass=0.25)
    assert [(j.object, j.scale, j.mass) for j in jobs] == [
        ("meshes/box.stl", 1.0, 0.3),
        ("meshes/box.stl", 0.8, 0.25),
    ]
    assert jobs[0].key != jobs[1].key and jobs[0].seed != jobs[1].seed
    out = tmp_path / "t.parquet"
    run_batch(jobs, SETTINGS, out, workers=0)
    rows = pq.read_table(out).to_pylist()
    assert {(r["scale"], r["mass"]) for r in rows} == {(1.0, 0.3), (0.8, 0.25)}


@pytest.mark.parametrize(
    "make, text",
    [
        (lambda d: d / "missing", "batch input not found"),
        (lambda d: _write(d / "x.csv", "file,scale\na.stl,1\n"), "needs a header row with a 'path' column"),
        (lambda d: _write(d / "y.csv", "path,mass\na.stl,heavy\n"), "must be a number"),
        (lambda d: (d / "empty").mkdir() or d / "empty", "no objects in"),
        (lambda d: _write(d / "z.csv", b"\xff\xfe\x00binary"), "cannot read the batch list"),
    ],
)
def test_bad_input_is_one_line_exit_2(tmp_path, make, text):
    """A missing or unreadable INPUT, a CSV without paths or with a bad value: one line, exit 2."""
    source = make(tmp_path)
    r = run_cli("batch", str(source), "--out", str(tmp_path / "o.parquet"), "--workers", "0")
    assert r.returncode == 2 and r.stderr.startswith("error: ") and text in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1 and not (tmp_path / "o.parquet").exists()


def _write(path: Path, data) -> Path:
    if isinstance(data, bytes):
        path.write_bytes(data)
    else:
        path.write_text(data)
    return path


def test_an_object_over_its_timeout_is_a_row(tmp_path):
    """A per-object timeout too short for a plan: a 'timeout' row, and the batch goes on."""
    from handpose.batch import run_job

    (tmp_path / "box.stl").write_bytes((ROOT / "objects" / "box.stl").read_bytes())
    job = read_input(tmp_path, mass=0.3)[0]
    rows = run_job(job, Settings(candidates=40, top=2, timeout=1e-6))
    assert len(rows) == 1 and rows[0]["status"] == "timeout" and "1e-06 s" in rows[0]["error"]


def test_an_existing_scheduler_is_used(serial, tmp_path):
    """--scheduler ADDRESS submits to a cluster that is already running; same table."""
    import logging

    from dask.distributed import LocalCluster

    folder, reference, _ = serial
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, silence_logs=logging.ERROR
    ) as cluster:
        out = tmp_path / "remote.parquet"
        summary = run_batch(read_input(folder, mass=0.2), SETTINGS, out, scheduler=cluster.scheduler_address)
        assert summary.dashboard is None and summary.computed == 7
    assert _table(out) == _table(reference)
