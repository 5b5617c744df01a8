"""Batches on Dask: equal to a serial run, resumable after a kill, failures as rows, bad input."""

from __future__ import annotations

import dataclasses
import inspect
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import trimesh

from handpose import inputs
from handpose.exceptions import HandposeError, HandposeWarning, InputError, OutputError
from handpose.planning.batch import (
    TIMEOUT_GRACE,
    Settings,
    make_task,
    part_key,
    parts_folder,
    read_input,
    run_batch,
    run_job,
)
from tests.conftest import ROOT, run_cli

pytest.importorskip("dask.distributed")

# the machinery, as planned before pushes (S 2, a squeeze of M g of the 0.2 kg objects, no pushes):
# every object then has its two grasps
SETTINGS = Settings(candidates=40, top=2, margin=2.0, min_normal=1.962, push=0.0)
SETTINGS_FLAGS = ["--margin", "2", "--min-normal", "1.962", "--push", "0"]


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


def _table(path: Path, where: bool = True) -> list[dict]:
    """The table's rows without the timing column (and without the file's place unless ``where``)."""
    rows = pq.read_table(path).to_pylist()
    for r in rows:
        r.pop("seconds")
        if not where:
            folder = str(Path(r.pop("path")).parent)
            r.pop("key")
            r["error"] = r["error"] and r["error"].replace(folder, "<folder>")
    return rows


def _stalling_mesh(folder: Path) -> tuple[Path, Path]:
    """An OBJ whose material file is a named pipe: loading it blocks until the pipe is written.

    A deterministic call that no deadline checked between steps can interrupt.
    """
    mesh = folder / "stall.obj"
    trimesh.creation.box(extents=(0.05, 0.06, 0.07)).export(mesh)
    mesh.write_text("mtllib stall.mtl\n" + mesh.read_text())
    fifo = folder / "stall.mtl"
    os.mkfifo(fifo)
    return mesh, fifo


def _release(fifo: Path, after: float) -> threading.Thread:
    """Unblock a reader of the pipe after ``after`` seconds (if one is still waiting)."""

    def run() -> None:
        time.sleep(after)
        try:
            os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))  # EOF for a waiting reader
        except OSError:
            pass  # nobody reads it any more

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def _descendants(pid: int) -> set[int]:
    """The processes below ``pid`` (Linux /proc)."""
    found, todo = set(), [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                children = [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                continue
            new = set(children) - found
            found |= new
            todo.extend(new)
    return found


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.add(pid)
    return alive


BATCH = Path(sys.executable).parent / "handpose"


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
    # unplannable: an 8 mm cube for the Allegro hand
    tiny = tmp_path / "tiny"
    tiny.mkdir()
    trimesh.creation.box(extents=(0.008, 0.008, 0.008)).export(tiny / "cube.stl")
    hand = Settings(candidates=40, top=2, hand="allegro_right")
    s = run_batch(read_input(tiny, mass=0.05), hand, tmp_path / "tiny.parquet", workers=0)
    row = pq.read_table(tmp_path / "tiny.parquet").to_pylist()[0]
    assert row["status"] == "no_grasp" and "too small" in row["error"] and s.failed == {"no_grasp": 1}


def test_a_killed_run_resumes_without_computing_an_object_twice(serial, tmp_path):
    """SIGKILL the run once every object but one is done; rerun: the parts are kept, one is planned.

    Deterministic: the last object's load blocks on a named pipe, so the run cannot end
    before the kill. The run's processes die with it, and no 'leaked semaphore' warning is
    printed; the resumed table equals the serial run's.
    """
    folder, reference, _ = serial
    copy = shutil.copytree(folder, tmp_path / "in")
    _, fifo = _stalling_mesh(copy)
    out = tmp_path / "r.parquet"
    parts = parts_folder(out)
    cmd = [
        str(BATCH),
        "batch",
        str(copy),
        "--out",
        str(out),
        "--mass",
        "0.2",
        "--candidates",
        "40",
        "--top",
        "2",
        *SETTINGS_FLAGS,
    ]
    proc = subprocess.Popen(
        [*cmd, "--workers", "2", "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(list(parts.glob("*.parquet"))) < 7 and proc.poll() is None:
            time.sleep(0.05)
        below = _descendants(proc.pid)
        os.kill(proc.pid, signal.SIGKILL)  # the client only: its workers must not outlive it
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    first = {p.name: p.stat().st_mtime_ns for p in parts.glob("*.parquet")}
    assert len(first) == 7, first
    assert not out.exists()  # the table comes at the end
    assert "leaked" not in err.decode() and "Traceback" not in err.decode(), err.decode()
    deadline = time.monotonic() + 10
    while _alive(below) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert below and not _alive(below)  # the workers and their planning processes are gone
    fifo.unlink()
    fifo.write_text("")  # the material file is now an ordinary (empty) file
    r = run_cli(*cmd[1:], "--workers", "2")
    assert r.returncode == 0, r.stderr
    assert "1 planned now, 7 done before" in r.stdout
    for name, mtime in first.items():  # not computed again
        assert (parts / name).stat().st_mtime_ns == mtime
    assert len(list(parts.glob("*.parquet"))) == 8
    rows = _table(out, where=False)
    assert {r["status"] for r in rows if r["object"] == "stall.obj"} == {"ok"}
    assert [r for r in rows if r["object"] != "stall.obj"] == _table(reference, where=False)


def test_ctrl_c_stops_a_two_worker_batch_at_once(tmp_path):
    """SIGINT while both workers plan: the workers die at once, exit 130 with one line, nothing left.

    Event-based: one object's load blocks on a named pipe (its worker cannot end on its own,
    for the 600 s timeout), SIGINT follows the first part; the workers and their planning
    processes must then be gone within seconds (measured 0.25 s to exit on an idle machine;
    main's nannies took 4.8 s), and the client must exit long before the stalled object could.
    """
    folder = _objects(tmp_path / "in", 4)
    _stalling_mesh(folder)
    out = tmp_path / "c.parquet"
    proc = subprocess.Popen(
        [
            str(BATCH),
            "batch",
            str(folder),
            "--out",
            str(out),
            "--candidates",
            "40",
            "--workers",
            "2",
            "--quiet",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
        # Ctrl-C as a terminal delivers it: a suite started in the background of a script
        # inherits an ignored SIGINT, and the batch then rightly ignores it too
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not list(parts_folder(out).glob("*.parquet")):
            time.sleep(0.05)
        below = _descendants(proc.pid)
        start = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal sends
        while _alive(below) and time.monotonic() - start < 60:
            time.sleep(0.02)
        workers_gone = time.monotonic() - start
        _, err = proc.communicate(timeout=60)
        took = time.monotonic() - start
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == 130 and err.decode().endswith("error: interrupted\n"), err.decode()
    assert "Traceback" not in err.decode()
    assert len(below) >= 4 and not _alive(below)  # two workers, each with its planning child
    assert workers_gone < 5.0, workers_gone  # killed first, before any graceful shutdown
    assert took < 30.0, took  # the stalled object would hold a waiting client for 600 s


def test_the_progress_bar_is_on_a_terminal_only(tmp_path):
    """On a terminal a tqdm bar counts the objects (the plan's bar, the same class); in a pipe nothing."""
    from tests.test_cli import run_on_terminal

    folder = _objects(tmp_path / "in", 2)
    common = ["batch", str(folder), "--candidates", "40", "--top", "1", "--workers", "0"]
    code, stdout, terminal = run_on_terminal(*common, "--out", str(tmp_path / "t.parquet"))
    assert code == 0 and "2 planned now" in stdout, terminal
    assert "objects:   0%|" in terminal and "objects: 100%|" in terminal and "2/2" in terminal, terminal
    assert "Traceback" not in terminal and "warning" not in terminal, terminal
    r = run_cli(*common, "--out", str(tmp_path / "p.parquet"))
    assert r.returncode == 0 and "2 planned now" in r.stdout and r.stderr == "", r.stderr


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
    tasks = [make_task(j, SETTINGS.checked()) for j in jobs]
    assert tasks[0].key != tasks[1].key and tasks[0].seed != tasks[1].seed
    out = tmp_path / "t.parquet"
    run_batch(jobs, SETTINGS, out, workers=0)
    rows = pq.read_table(out).to_pylist()
    assert {(r["scale"], r["mass"]) for r in rows} == {(1.0, 0.3), (0.8, 0.25)}


@pytest.mark.parametrize(
    "make, text",
    [
        (lambda d: d / "missing", "batch input not found"),
        (lambda d: _write(d / "x.csv", "scale\n1\n"), "needs a header row with a 'path' column"),
        (
            lambda d: _write(d / "w.csv", "path, weight\na.stl,1\n"),
            "line 1, column 2: unknown column 'weight'",
        ),
        (
            lambda d: _write(d / "v.csv", "path,scale,scale\na.stl,1,1\n"),
            "column 3: column 'scale' appears twice",
        ),
        (
            lambda d: _write(d / "y.csv", "path,mass\na.stl,heavy\n"),
            "line 2, column 'mass': 'heavy' is not a",
        ),
        (
            lambda d: _write(d / "n.csv", "path,mass\na.stl,nan\n"),
            "line 2, column 'mass': 'nan' is not a finite",
        ),
        (lambda d: _write(d / "r.csv", "path,mass\n\na.stl,1\nb.stl,1,2\n"), "line 4, column 3: 3 cells"),
        (lambda d: _write(d / "s.csv", "path,mass\na.stl,1\nb.stl\n"), "line 3, column 'mass' (2): missing"),
        (lambda d: _write(d / "e.csv", "path,mass\n ,1\n"), "line 2, column 'path': empty path"),
        (lambda d: (d / "empty").mkdir() or d / "empty", "no objects in"),
        (lambda d: _write(d / "z.csv", b"\xff\xfe\x00binary"), "cannot read the batch list"),
    ],
)
def test_bad_input_is_one_line_exit_2(tmp_path, make, text):
    """A bad INPUT or CSV: one line naming the line and the column, exit 2, nothing written.

    A missing or unreadable INPUT; a CSV without paths, with an unknown or repeated column, a
    ragged row, an empty path or a cell that is not a finite number.
    """
    source = make(tmp_path)
    r = run_cli("batch", str(source), "--out", str(tmp_path / "o.parquet"), "--workers", "0")
    assert r.returncode == 2 and r.stderr.startswith("error: ") and text in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1 and not (tmp_path / "o.parquet").exists()
    assert not parts_folder(tmp_path / "o.parquet").exists()


def _write(path: Path, data) -> Path:
    if isinstance(data, bytes):
        path.write_bytes(data)
    else:
        path.write_text(data)
    return path


def test_an_object_over_its_timeout_is_a_row(tmp_path):
    """A per-object timeout too short for a plan: a 'timeout' row, and the batch goes on."""
    from handpose.planning.batch import run_job

    (tmp_path / "box.stl").write_bytes((ROOT / "objects" / "box.stl").read_bytes())
    job = read_input(tmp_path, mass=0.3)[0]
    rows = run_job(job, Settings(candidates=40, top=2, timeout=1e-6))
    assert len(rows) == 1 and rows[0]["status"] == "timeout" and "1e-06 s" in rows[0]["error"]


def test_a_timeout_holds_through_a_call_that_cannot_be_interrupted(tmp_path):
    """A load blocked in the kernel (a pipe) is abandoned within the timeout plus TIMEOUT_GRACE.

    The test allows 0.5 s more for a loaded machine; the next object is planned normally.
    """
    _, fifo = _stalling_mesh(tmp_path)
    job = read_input(tmp_path, mass=0.3)[0]
    _release(fifo, 8.0)  # without a hard deadline the load would end here
    timeout = 0.5
    start = time.monotonic()
    rows = run_job(job, Settings(candidates=40, top=2, timeout=timeout))
    took = time.monotonic() - start
    assert len(rows) == 1 and rows[0]["status"] == "timeout", rows[0]["error"]
    assert rows[0]["seconds"] <= timeout + TIMEOUT_GRACE + 0.5, rows[0]["seconds"]  # measured 0.76 s
    assert took < 5.0  # the child's start-up is outside the object's time, not unbounded
    fifo.unlink()
    fifo.write_text("")
    rows = run_job(job, Settings(candidates=40, top=2, timeout=60))
    assert [r["status"] for r in rows] == ["ok", "ok"]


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
        from dask.distributed import Client

        from handpose.planning import batch

        with Client(cluster.scheduler_address) as client:  # its tasks know they run in a worker
            assert client.submit(batch._in_dask_worker, pure=False).result() is True
        assert batch._in_dask_worker() is False
    assert _table(out) == _table(reference)


# ---- keys and settings: a result is never reused under other settings ----

OTHER = {  # for every field that decides a result, another valid value
    "hand": "allegro_right",
    "mu": 0.9,
    "margin": 3.0,
    "min_normal": 1.0,
    "push": 0.45,
    "push_floor": 1.0,
    "response": "stiffness",  # with a hand (it is the hand's)
    "torque_limits": False,
    "gravity": 5.0,
    "top": 3,
    "candidates": 50,
    "seed": 1,
    "check": True,
    "surface": "hull",
}


def test_every_setting_decides_the_key(tmp_path):
    """Changing any Settings field that decides a result changes every object's key; the timeout does not.

    A field added to Settings is in the key by construction, and this test asks for a value of it.
    """
    (tmp_path / "box.stl").write_bytes((ROOT / "objects" / "box.stl").read_bytes())
    job = read_input(tmp_path)[0]
    base = Settings().checked()
    deciding = {f.name for f in dataclasses.fields(Settings) if f.metadata.get("result", True)}
    assert deciding == set(OTHER) and {f.name for f in dataclasses.fields(Settings)} - deciding == {"timeout"}
    for name, value in OTHER.items():
        ref = dataclasses.replace(base, hand="allegro_right").checked() if name == "response" else base
        other = dataclasses.replace(ref, **{name: value}).checked()
        assert part_key(job, other) != part_key(job, ref), name
    assert part_key(job, dataclasses.replace(base, timeout=5.0)) == part_key(job, base)
    # a default written out is the default
    spelled = Settings(
        mu=inputs.DEFAULT_MU,
        margin=inputs.DEFAULT_MARGIN,
        push=inputs.DEFAULT_PUSH,
        response=inputs.DEFAULT_RESPONSE_POINTS,
        candidates=inputs.DEFAULT_CANDIDATES,
        top=inputs.DEFAULT_TOP,
        surface=inputs.DEFAULT_SURFACE,
    ).checked()
    assert part_key(job, spelled) == part_key(job, base)
    with pytest.raises(InputError, match="unknown surface 'convex'"):
        Settings(surface="convex").checked()
    # the object: its content, scale and mass decide too
    changed = dataclasses.replace(job, sha256="0" * 64)
    assert part_key(changed, base) != part_key(job, base)
    assert part_key(dataclasses.replace(job, scale=0.5), base) != part_key(job, base)
    assert part_key(dataclasses.replace(job, mass=0.1), base) != part_key(job, base)


def test_settings_hold_every_option_of_a_plan():
    """Every Scene option a plan reads and every plan() argument is a Settings field (none forgotten)."""
    from handpose.io.scene import Scene
    from handpose.planning.planner import plan

    per_object = {"object", "scale", "mass", "density", "title"}  # the Job's, or the row's name
    not_planned = {"contacts", "posture", "method"}  # plan() chooses the contacts and the posture
    names = {f.name for f in dataclasses.fields(Settings)}
    assert {f.name for f in dataclasses.fields(Scene)} - per_object - not_planned <= names
    assert set(inspect.signature(plan).parameters) - {"scene", "progress"} <= names


def _box_folder(folder: Path, mesh=None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (mesh or trimesh.creation.box(extents=(0.05, 0.06, 0.07))).export(folder / "a.stl")
    return folder


def test_resuming_under_other_settings_stops_and_names_them(tmp_path):
    """Rerun with other settings into the same output: exit 2 naming the differences and --force.

    The table and its parts keep the first run's settings (Parquet metadata); --force replans.
    """
    folder = _box_folder(tmp_path / "in")
    out = tmp_path / "s.parquet"
    # without pushes 40 candidates give the box at least 4 distinct grasps (what --top 4 shows)
    common = ["batch", str(folder), "--out", str(out), "--candidates", "40", "--workers", "0", "--push", "0"]
    r = run_cli(*common, "--top", "2", "--mu", "0.5")
    assert r.returncode == 0, r.stderr
    meta = json.loads(pq.read_schema(out).metadata[b"handpose.settings"])
    assert meta["mu"] == 0.5 and meta["top"] == 2 and meta["seed"] == 0 and meta["candidates"] == 40
    (part,) = parts_folder(out).glob("*.parquet")
    assert json.loads(pq.read_schema(part).metadata[b"handpose.settings"]) == meta
    before = out.read_bytes()
    r = run_cli(*common, "--top", "4", "--mu", "0.9", "--seed", "5")
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    for text in ("mu 0.5 (now 0.9)", "top 2 (now 4)", "seed 0 (now 5)", "--force"):
        assert text in r.stderr, r.stderr
    assert out.read_bytes() == before
    r = run_cli(*common, "--top", "4", "--mu", "0.9", "--seed", "5", "--force")
    assert r.returncode == 0 and "1 planned now, 0 done before" in r.stdout, r.stderr
    assert json.loads(pq.read_schema(out).metadata[b"handpose.settings"])["mu"] == 0.9
    rows = pq.read_table(out).to_pylist()
    assert 2 < len(rows) <= 4 and len(list(parts_folder(out).glob("*.parquet"))) == 1
    r = run_cli(*common, "--top", "4", "--mu", "0.9", "--seed", "5", "--timeout", "100")
    assert r.returncode == 0 and "0 planned now, 1 done before" in r.stdout, r.stderr  # timeout: no result


def test_two_folders_with_the_same_file_name_do_not_collide(tmp_path):
    """a.stl of two folders into one output: two objects, each its own result."""
    box = _box_folder(tmp_path / "A")
    ball = _box_folder(tmp_path / "B", trimesh.creation.icosphere(subdivisions=2, radius=0.03))
    out = tmp_path / "t.parquet"
    first = run_batch(read_input(box), SETTINGS, out, workers=0)
    mass_box = pq.read_table(out).to_pylist()[0]["mass"]
    second = run_batch(read_input(ball), SETTINGS, out, workers=0)
    rows = pq.read_table(out).to_pylist()
    assert first.computed == 1 and second.computed == 1 and second.skipped == 0
    assert {r["object"] for r in rows} == {"a.stl"} and {r["path"] for r in rows} == {
        str((ball / "a.stl").resolve())
    }
    assert rows[0]["mass"] != mass_box and rows[0]["mass"] < 0.15  # the ball's 113 g, not the box's 210 g


def test_an_invalid_part_is_planned_again_with_a_warning(tmp_path):
    """A truncated or foreign part file: a warning, the object planned again, no traceback."""
    folder = _objects(tmp_path / "in", 3)
    out = tmp_path / "p.parquet"
    common = ["batch", str(folder), "--out", str(out), "--candidates", "40", "--top", "2", "--workers", "0"]
    assert run_cli(*common).returncode == 0
    a, b, c = sorted(parts_folder(out).glob("*.parquet"))
    a.write_bytes(a.read_bytes()[:100])  # truncated
    b.write_text("key,object\n1,2\n")  # not Parquet at all
    import pyarrow as pa

    pq.write_table(pa.table({"x": [1]}), c)  # Parquet, but not a results part
    r = run_cli(*common)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.count("warning: part ") == 3 and "planning it again" in r.stderr, r.stderr
    assert "3 planned now, 0 done before" in r.stdout
    assert {row["status"] for row in pq.read_table(out).to_pylist()} == {"ok"}


def test_a_csv_as_spreadsheets_write_it(tmp_path):
    """A byte-order mark, spaces around names and cells, empty rows and a repeated row are accepted.

    A repeated row is one object (with a warning), and the summary's counts match the table.
    """
    (tmp_path / "box.stl").write_bytes((ROOT / "objects" / "box.stl").read_bytes())
    listing = tmp_path / "list.csv"
    listing.write_bytes(
        "\ufeff path , Scale , mass \r\n box.stl , 0.5 , 0.3 \r\n\r\n,,\r\n"
        "box.stl,1,\r\n./box.stl , 0.5, 0.3\r\n".encode()
    )
    with pytest.warns(HandposeWarning, match=r"1 rows repeat .* line 6 \(= line 2\)"):
        jobs = read_input(listing, mass=0.25)
    assert [(j.object, j.scale, j.mass, j.line) for j in jobs] == [
        ("box.stl", 0.5, 0.3, 2),
        ("box.stl", 1.0, 0.25, 5),
    ]
    out = tmp_path / "t.parquet"
    summary = run_batch(jobs + jobs[:1], SETTINGS, out, workers=0)
    rows = pq.read_table(out).to_pylist()
    assert summary.objects == summary.computed == len({r["key"] for r in rows}) == 2
    assert summary.rows == len(rows) and {(r["scale"], r["mass"]) for r in rows} == {(0.5, 0.3), (1.0, 0.25)}


def test_a_bad_value_in_one_row_is_that_objects_row(tmp_path):
    """A CSV row with a value out of range (scale 0, a negative mass) is an input_error row; the rest runs."""
    (tmp_path / "box.stl").write_bytes((ROOT / "objects" / "box.stl").read_bytes())
    listing = _write(tmp_path / "l.csv", "path,scale,mass\nbox.stl,0,\nbox.stl,1,-2\nbox.stl,1,0.3\n")
    out = tmp_path / "t.parquet"
    r = run_cli(
        "batch", str(listing), "--out", str(out), "--candidates", "40", "--top", "1", "--workers", "0"
    )
    assert r.returncode == 0 and "failed: input_error 2" in r.stdout, r.stderr
    rows = pq.read_table(out).to_pylist()
    assert [r["status"] for r in rows] == ["input_error", "input_error", "ok"]
    assert "scale" in rows[0]["error"] and "mass" in rows[1]["error"]


@pytest.mark.parametrize(
    "flags, text",
    [
        (["--scale", "0"], "scale must be positive"),
        (["--mass", "-1"], "mass must be in"),
        (["--density", "1e9"], "density must be in"),
        (["--mu", "11"], "mu must be in [0, 10]"),
        (["--margin", "0.5"], "margin must be in"),
        (["--min-normal", "-1"], "min_normal must be in"),
        (["--gravity", "0"], "gravity must be in"),
        (["--top", "0"], "top must be a whole number in [1, 1000]"),
        (["--candidates", "0"], "candidates must be a whole number in [1, 100000]"),
        (["--timeout", "0"], "timeout must be positive"),
        (["--hand", "alegro"], "unknown hand 'alegro'"),
        (["--mu", "0.5,0.6"], "mu: give one value or one per contact (3), got 2"),
    ],
)
def test_a_bad_run_wide_value_stops_before_any_work(tmp_path, flags, text):
    """A flag out of its range is one line, exit 2, before anything is planned or written."""
    folder = _box_folder(tmp_path / "in")
    out = tmp_path / "o.parquet"
    r = run_cli("batch", str(folder), "--out", str(out), "--workers", "0", *flags)
    assert r.returncode == 2 and r.stderr.startswith("error: ") and text in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1 and not parts_folder(out).exists() and not out.exists()
    with pytest.raises(HandposeError):  # the Python API: the same rule
        if flags[0] in ("--scale", "--mass", "--density"):
            read_input(folder, **{flags[0][2:]: float(flags[1])})
        else:
            name = flags[0][2:].replace("-", "_")
            value = flags[1] if name in ("mu", "hand") else float(flags[1])
            value = int(value) if name in ("top", "candidates") else value
            run_batch(read_input(folder), Settings(**{name: value}), out, workers=0)
    assert not parts_folder(out).exists()


def test_the_folder_table_carries_the_scale_and_mass_used(tmp_path):
    """Without --scale or --mass, the rows say scale 1 and the mass from the default density."""
    folder = _box_folder(tmp_path / "in")
    out = tmp_path / "f.parquet"
    run_batch(read_input(folder), SETTINGS, out, workers=0)
    rows = pq.read_table(out).to_pylist()
    assert rows and all(r["status"] == "ok" for r in rows)
    assert {(r["scale"], r["density"]) for r in rows} == {(1.0, 1000.0)}
    assert all(r["mass"] == pytest.approx(1000.0 * 0.05 * 0.06 * 0.07) for r in rows)


@pytest.mark.parametrize(
    "source, out, text",
    [
        ("in", "in/a.stl", "it is the mesh of the object 'a.stl'"),
        ("l.csv", "in/a.stl", "it is the mesh of the object 'in/a.stl'"),
        ("l.csv", "l.csv", "it is the batch's input"),
        ("in", "in/new.obj", "it would be a mesh inside the input folder"),
        ("in", "r.txt", "needs a .parquet file name"),
        ("in", os.devnull, "needs a .parquet file name"),
        ("in", "old.parquet", "it exists and is not a Parquet file"),
    ],
)
def test_the_output_never_replaces_an_input_or_a_foreign_file(tmp_path, source, out, text):
    """--out naming the input list, an object's mesh, a file that is not Parquet: exit 2, nothing touched."""
    _box_folder(tmp_path / "in")
    _write(tmp_path / "l.csv", "path\nin/a.stl\n")
    _write(tmp_path / "old.parquet", "not a table\n")
    before = _files(tmp_path)
    out = tmp_path / out
    r = run_cli("batch", str(tmp_path / source), "--out", str(out), "--workers", "0", "--candidates", "10")
    assert r.returncode == 2 and r.stderr.startswith("error: ") and text in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1 and _files(tmp_path) == before
    if "input" not in text:  # the Python API: the same rule (it is not told the input itself)
        with pytest.raises(OutputError, match=text):
            run_batch(read_input(tmp_path / source), SETTINGS, out, workers=0)
        assert _files(tmp_path) == before


def test_rows_meaning_the_same_object_are_one(tmp_path):
    """Scale 1 or empty, density 1000 or none: one object, with the folder run's key."""
    folder = _box_folder(tmp_path / "in")
    listing = _write(tmp_path / "l.csv", "path,scale,density\nin/a.stl,1,\nin/a.stl,,\nin/a.stl,,1000\n")
    with pytest.warns(HandposeWarning, match="2 rows repeat"):
        (job,) = read_input(listing)
    settings = SETTINGS.checked()
    assert make_task(job, settings).key == make_task(read_input(folder)[0], settings).key
    listing = _write(tmp_path / "m.csv", "path,mass\nin/a.stl,0.2\n")
    by_mass = read_input(folder, mass=0.2)[0]
    assert make_task(read_input(listing)[0], settings).key == make_task(by_mass, settings).key


def test_a_serial_batch_leaves_no_process_or_open_file(tmp_path):
    """--workers 0: the warm planning child is stopped at the end (no ResourceWarning at exit)."""
    folder = _box_folder(tmp_path / "in")
    code = "import sys; from handpose.cli import main; sys.exit(main(sys.argv[1:]))"
    out = tmp_path / "o.parquet"
    argv = ["batch", str(folder), "--out", str(out), "--workers", "0", "--candidates", "10"]
    r = subprocess.run(
        [sys.executable, "-W", "always::ResourceWarning", "-c", code, *argv, "--top", "1", "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "ResourceWarning" not in r.stderr and "still running" not in r.stderr, r.stderr


def test_an_interrupted_object_leaves_no_child(tmp_path, monkeypatch):
    """Ctrl-C (or any fault of the parent's side) during a plan kills the child it was borrowed."""
    from handpose._isolate import Child
    from handpose.planning import batch

    folder = _box_folder(tmp_path / "in")
    (job,) = read_input(folder)
    used = []
    real_call = Child.call

    def interrupted(self, fn, *args, timeout=None):
        used.append(self)
        real_call(self, abs, -1)  # the child is running
        raise KeyboardInterrupt

    monkeypatch.setattr(Child, "call", interrupted)
    try:
        with pytest.raises(KeyboardInterrupt):
            run_job(job, Settings(candidates=10, top=1))
        assert used and not used[0].alive
        assert not any(used[0] is c for idle in batch._IDLE.values() for c in idle)
    finally:
        for c in used:
            c.kill()
        batch.close_idle()


def test_a_workers_planning_child_takes_one_thread_and_no_dask_trimming(monkeypatch):
    """In a Dask worker: the child's numeric libraries hold one thread, without Dask's malloc trimming.

    A nanny sets MALLOC_TRIM_THRESHOLD_=65536 for its worker (a plan 15-30 % slower, 4 x the
    system time); outside a worker the child keeps this process's environment and threads.
    """
    import threadpoolctl

    from handpose.planning import batch
    from handpose.planning.cluster import THREAD_VARIABLES

    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "65536")
    for name in THREAD_VARIABLES:  # an in-process nanny (another test's LocalCluster) leaves them set
        monkeypatch.delenv(name, raising=False)
    settings = Settings(candidates=10, top=1).checked()
    children = []
    try:
        for in_worker in (True, False):
            monkeypatch.setattr(batch, "_in_dask_worker", lambda in_worker=in_worker: in_worker)
            child = batch._borrow(settings)
            children.append(child)
            child.start()
            trim, omp = (
                child.call(os.getenv, "MALLOC_TRIM_THRESHOLD_"),
                child.call(os.getenv, "OMP_NUM_THREADS"),
            )
            threads = {p["internal_api"]: p["num_threads"] for p in child.call(threadpoolctl.threadpool_info)}
            assert threads, "no numeric library found"
            if in_worker:
                assert trim is None and omp == "1" and set(threads.values()) == {1}, (trim, omp, threads)
            else:
                assert trim == "65536" and omp is None, (trim, omp)
                assert max(threads.values()) == max(
                    p["num_threads"] for p in threadpoolctl.threadpool_info()
                ), threads
    finally:
        for child in children:
            child.kill()
        batch.close_idle()


def test_a_cluster_whose_setup_fails_is_stopped(tmp_path, monkeypatch):
    """A worker that cannot start, or a client that cannot connect: scheduler and workers stopped."""
    import dask.distributed as dd

    from handpose.planning import cluster as _cluster

    folder = _box_folder(tmp_path / "in")
    schedulers, procs = [], []

    class Recorded(dd.LocalCluster):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            schedulers.append(self)

    real_start = _cluster.LocalProcessCluster._start

    def start(self):
        if len(procs) == 1:
            raise OSError("cannot start a worker")
        procs.append(real_start(self))
        return procs[-1]

    monkeypatch.setattr(dd, "LocalCluster", Recorded)
    monkeypatch.setattr(_cluster.LocalProcessCluster, "_start", start)
    with pytest.raises(OSError, match="cannot start a worker"):
        run_batch(read_input(folder), SETTINGS, tmp_path / "a.parquet", workers=2)
    # the workers start first (they import while the scheduler starts): none is left, nor a scheduler
    assert not schedulers or [s.status.name for s in schedulers] == ["closed"]
    assert len(procs) == 1 and procs[0].poll() is not None
    schedulers.clear()

    def no_client(*args, **kwargs):
        raise OSError("no client")

    procs.clear()
    monkeypatch.setattr(dd, "Client", no_client)
    with pytest.raises(OSError, match="no client"):
        run_batch(read_input(folder), SETTINGS, tmp_path / "b.parquet", workers=1)
    assert len(schedulers) == 1 and schedulers[0].status.name == "closed"
    assert len(procs) == 1 and procs[0].poll() is not None


def _files(folder: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
