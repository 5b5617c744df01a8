"""The command line, through a subprocess: JSON schema 1, errors, warnings, exit codes."""

from __future__ import annotations

import json
import math
import os
import re
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT, run_cli

BOX_CONTACTS = "-0.03,0,0.02;0.03,0.02,0.035;0.03,-0.02,0.03"


def solve_json(*args: str, cwd: Path | None = None) -> dict:
    r = run_cli("solve", *args, "--json", "-", cwd=cwd)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_json_has_the_schema_3_fields():
    """Every field the schema promises is there, with the right shapes and units."""
    doc = solve_json("--object", "box")
    assert doc["schema_version"] == 3
    assert doc["units"] == {"length": "m", "mass": "kg", "force": "N", "angle": "rad"}
    assert doc["gravity"] == 9.81
    o = doc["object"]
    for key in ("source", "scale", "mass", "mass_from", "com", "inertia", "convex", "watertight"):
        assert key in o
    assert len(o["com"]) == 3 and np.shape(o["inertia"]) == (3, 3)
    # the hull's arrays rebuild the object without its mesh file: same volume and COM
    import trimesh

    hull = trimesh.Trimesh(o["hull"]["vertices"], o["hull"]["faces"], process=False)
    assert hull.is_watertight and hull.volume == pytest.approx(o["volume"], rel=1e-12)
    np.testing.assert_allclose(hull.center_mass, o["com"], atol=1e-12)
    assert len(doc["contacts"]) == 3
    for c in doc["contacts"]:
        assert set(c) >= {"requested", "position", "normal", "projection_distance"}
    p = doc["posture"]
    assert p["mode"] == "optimal" and p["model"] == "frictionless"
    assert p["method"] == "closed_form" and p["feasible"] is True
    g = np.array(p["gravity_direction"])
    R = np.array(p["rotation"])
    np.testing.assert_allclose(R @ g, [0, 0, -1], atol=1e-14)
    u = np.array(
        [
            math.cos(p["theta"]) * math.sin(p["phi"]),
            math.sin(p["theta"]) * math.sin(p["phi"]),
            math.cos(p["phi"]),
        ]
    )
    np.testing.assert_allclose(u, -g, atol=1e-14)
    Mg = o["mass"] * doc["gravity"]
    assert p["cost"] == pytest.approx(Mg**2 / 3, rel=1e-12)
    assert p["cost_as_loaded"] >= p["cost"]
    assert len(doc["forces"]) == 3
    for f, c in zip(doc["forces"], doc["contacts"]):
        obj_f, con_f = np.array(f["object_frame"]), np.array(f["contact_frame"])
        # Z of the contact frame is the outward normal
        assert con_f[2] == pytest.approx(obj_f @ np.array(c["normal"]), abs=1e-12)
        np.testing.assert_allclose(obj_f, Mg * u / 3, atol=1e-12)
    assert doc["hand"] is None


def test_forces_balance_gravity_in_the_json():
    """The JSON's forces sum to -weight and have zero torque about the COM."""
    doc = solve_json("--object", "cylinder", "--mass", "0.5", "--gravity", "3.7")
    g = np.array(doc["posture"]["gravity_direction"]) * doc["gravity"]
    com = np.array(doc["object"]["com"])
    F = np.array([f["object_frame"] for f in doc["forces"]])
    P = np.array([c["position"] for c in doc["contacts"]])
    np.testing.assert_allclose(F.sum(axis=0) + 0.5 * g, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(P - com, F).sum(axis=0), 0.0, atol=1e-13)


def test_given_posture_in_degrees_and_the_equals_form_of_contacts():
    """--posture PHI,THETA [deg] evaluates there; --contacts=-0.03,... parses negative values."""
    doc = solve_json("--object", "box", f"--contacts={BOX_CONTACTS}", "--posture", "30,-45")
    p = doc["posture"]
    assert p["mode"] == "given"
    assert p["phi"] == pytest.approx(math.radians(30)) and p["theta"] == pytest.approx(math.radians(-45))
    assert doc["contacts"][0]["requested"] == [-0.03, 0.0, 0.02]
    doc2 = solve_json("--object", "box", "--contacts", BOX_CONTACTS, "--posture=30,-45")
    assert doc2["posture"]["cost"] == pytest.approx(p["cost"], rel=1e-14)


def test_numeric_method_agrees_with_the_closed_form():
    """--method numeric reaches the closed form's cost."""
    a = solve_json("--object", "egg")
    b = solve_json("--object", "egg", "--method", "numeric")
    assert b["posture"]["method"] == "numeric"
    assert b["posture"]["cost"] == pytest.approx(a["posture"]["cost"], rel=1e-10)


def test_scene_file_with_flags_overriding(tmp_path):
    """A scene TOML holds the same keys; flags override it."""
    scene = tmp_path / "s.toml"
    scene.write_text(
        'object = "box"\nmass = 0.5\ngravity = 9.0\ntitle = "test"\n'
        "contacts = [[-0.03, 0, 0.02], [0.03, 0.02, 0.035], [0.03, -0.02, 0.03]]\n"
    )
    doc = solve_json(str(scene))
    assert doc["object"]["mass"] == 0.5 and doc["gravity"] == 9.0 and doc["title"] == "test"
    doc = solve_json(str(scene), "--mass", "0.2", "--gravity", "9.81")
    assert doc["object"]["mass"] == 0.2 and doc["gravity"] == 9.81
    doc = solve_json(str(scene), "--density", "100")
    assert doc["object"]["mass_source"] == "density"


def test_scene_relative_mesh_path(tmp_path):
    """A mesh path in a scene is relative to the scene's folder."""
    import shutil

    (tmp_path / "meshes").mkdir()
    shutil.copy(ROOT / "objects" / "box.stl", tmp_path / "meshes" / "b.stl")
    scene = tmp_path / "s.toml"
    scene.write_text(f'object = "meshes/b.stl"\nmass = 0.3\ncontacts = "{BOX_CONTACTS}"\n')
    doc = solve_json(str(scene), cwd=ROOT)
    assert doc["object"]["mass"] == 0.3


def test_summary_is_printed_without_json():
    """Without --json a readable summary shows the posture, the costs and the forces."""
    r = run_cli("solve", "--object", "box")
    assert r.returncode == 0, r.stderr
    assert "posture   optimal" in r.stdout and "as loaded" in r.stdout
    assert r.stdout.count("\n") < 20
    assert r.stderr == ""


def test_json_file_is_written_atomically(tmp_path):
    """--json PATH writes the file; no temporary file is left behind."""
    out = tmp_path / "r.json"
    out.write_text("old")
    r = run_cli("solve", "--object", "box", "--json", str(out), "--quiet")
    assert r.returncode == 0 and r.stdout == ""
    assert json.loads(out.read_text())["schema_version"] == 3
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


def test_messy_meshes_warn_and_succeed(tmp_meshes):
    """A noisy scan and a ring on the hull model, an open mesh: a warning, exit 0, a valid result."""
    cases = {
        "noisy": ("-0.04,0,0.01;0.035,0.02,0.012;0.035,-0.02,0.012", "not convex", "hull"),
        "open": (BOX_CONTACTS, "not watertight", "mesh"),
        "ring": ("-0.035,0,0.01;0.03,0.018,0.015;0.03,-0.018,0.015", "not convex", "hull"),
    }
    for key, (contacts, warning, surface) in cases.items():
        r = run_cli(
            "solve",
            "--object",
            str(tmp_meshes[key]),
            "--mass",
            "0.2",
            f"--contacts={contacts}",
            "--surface",
            surface,
            "--json",
            "-",
        )
        assert r.returncode == 0, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("warning: ") and warning in lines[0]
        doc = json.loads(r.stdout)
        assert doc["posture"]["cost"] == pytest.approx((0.2 * 9.81) ** 2 / 3, rel=1e-9)
        assert {c["surface"] for c in doc["contacts"]} == {surface}


def test_the_real_surface_is_the_default_and_the_json_says_so(tmp_meshes):
    """A ring solved without --surface: contacts on the mesh (distance 0), no warning; a bad name exits 2."""
    contacts = "-0.035,0,0.01;0.03,0.018,0.015;0.03,-0.018,0.015"
    ring = str(tmp_meshes["ring"])
    r = run_cli("solve", "--object", ring, "--mass", "0.2", f"--contacts={contacts}", "--json", "-")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    doc = json.loads(r.stdout)
    assert doc["object"]["surface"] == "mesh"
    assert [(c["surface"], c["surface_distance"]) for c in doc["contacts"]] == [("mesh", 0.0)] * 3
    bad = run_cli("solve", "--object", "box", "--surface", "convex")
    assert bad.returncode == 2 and "error:" in bad.stderr and "Traceback" not in bad.stderr


def test_millimetre_file_with_scale(tmp_meshes):
    """A millimetre mesh with --scale 0.001 takes contacts in metres and gives the box's result."""
    doc = solve_json(
        "--object", str(tmp_meshes["mm"]), "--scale", "0.001", "--mass", "0.3", f"--contacts={BOX_CONTACTS}"
    )
    ref = solve_json("--object", "box", f"--contacts={BOX_CONTACTS}")
    assert doc["posture"]["cost"] == pytest.approx(ref["posture"]["cost"], rel=1e-12)
    np.testing.assert_allclose(
        doc["posture"]["gravity_direction"], ref["posture"]["gravity_direction"], atol=1e-12
    )


def _bad_inputs(tmp: Path) -> dict[str, list[str]]:
    (tmp / "empty.stl").write_text("")
    (tmp / "flat.obj").write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0.1 0.1 0\nf 1 2 3\nf 2 4 3\n")
    (tmp / "nan.obj").write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n")
    (tmp / "garbage.stl").write_bytes(b"\x00\x01garbage" * 10)
    (tmp / "bad.toml").write_text("object = [\n")
    (tmp / "typo.toml").write_text('object = "box"\ncontcts = "1,2,3"\n')
    (tmp / "binary.toml").write_bytes(b"\xff\xfe\x00\x01binary")
    (tmp / "bool.toml").write_text('object = "box"\nmu = true\n')
    (tmp / "random.stl").write_bytes(bytes(range(256)) * 2)
    (tmp / "bad.gltf").write_text(
        '{"asset":{"version":"2.0"},"meshes":[{"primitives":[{"attributes":{"POSITION":0}}]}]}'
    )
    (tmp / "short.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n")
    box = ["--object", "box"]
    return {
        "missing mesh": ["--object", str(tmp / "nope.stl")],
        "empty mesh": ["--object", str(tmp / "empty.stl"), f"--contacts={BOX_CONTACTS}"],
        "unreadable mesh": ["--object", str(tmp / "garbage.stl"), f"--contacts={BOX_CONTACTS}"],
        "flat mesh": ["--object", str(tmp / "flat.obj"), f"--contacts={BOX_CONTACTS}"],
        "non-finite vertices": ["--object", str(tmp / "nan.obj"), f"--contacts={BOX_CONTACTS}"],
        "zero mass": [*box, "--mass", "0"],
        "negative mass": [*box, "--mass", "-1"],
        "nan mass": [*box, "--mass", "nan"],
        "zero density": [*box, "--density", "0"],
        "inf density": [*box, "--density", "inf"],
        "zero scale": [*box, "--scale", "0"],
        "nan scale": [*box, "--scale", "nan"],
        "mass and density": [*box, "--mass", "1", "--density", "2"],
        "malformed contacts": [*box, "--contacts=0.03,0;0.03,0.01,0;0,0,0.05"],
        "non-numeric contacts": [*box, "--contacts=a,b,c;0.03,0.01,0;0,0,0.05"],
        "non-finite contacts": [*box, "--contacts=nan,0,0;0.03,0.01,0;0,0,0.05"],
        "fewer than 3": [*box, "--contacts=-0.03,0,0;0.03,0,0"],
        "collinear": [*box, "--contacts=0.03,-0.02,0;0.03,0,0;0.03,0.02,0"],
        "coincident": [*box, "--contacts=-0.03,0,0;0.03,0.01,0;0.03,0.01,0"],
        "far contact": [*box, "--contacts=-0.03,0,0;0.03,0.01,0;0.3,0,0"],
        "phi out of range": [*box, "--posture", "200,0"],
        "theta out of range": [*box, "--posture=10,-190"],
        "malformed posture": [*box, "--posture", "10"],
        "unknown hand": [*box, "--hand", "alegro"],
        "unknown object": ["--object", "boxx"],
        "no object": [],
        "bad gravity": [*box, "--gravity", "-9.81"],
        "unwritable output": [*box, "--json", str(tmp / "no" / "such" / "dir.json")],
        "output is a directory": [*box, "--json", str(tmp)],
        "invalid scene": [str(tmp / "bad.toml")],
        "scene typo": [str(tmp / "typo.toml")],
        "missing scene": [str(tmp / "nope.toml")],
        "unknown flag": [*box, "--colour", "red"],
        "binary scene": [str(tmp / "binary.toml")],
        "mesh as scene": [str(ROOT / "objects" / "box.stl")],
        "boolean in scene": [str(tmp / "bool.toml")],
        "corrupt stl": ["--object", str(tmp / "random.stl"), f"--contacts={BOX_CONTACTS}"],
        "corrupt gltf": ["--object", str(tmp / "bad.gltf"), f"--contacts={BOX_CONTACTS}"],
        "truncated off": ["--object", str(tmp / "short.off"), f"--contacts={BOX_CONTACTS}"],
        "huge mu": [*box, "--mu", "1e5"],
        "huge mass": [*box, "--mass", "1e300"],
        "tiny mass with mu": [*box, "--mass", "1e-300", "--mu", "0.5"],
        "huge gravity": [*box, "--gravity", "1e300"],
        "tiny scale": [*box, "--scale", "1e-6"],
        "two outputs on stdout": [*box, "--json", "-", "--html", "-"],
        "negative margin": [*box, "--mu", "0.5", "--margin", "0.5"],
        "negative min normal": [*box, "--mu", "0.5", "--min-normal", "-1"],
    }


def test_each_bad_input_gives_exit_2_and_one_error_line(tmp_path):
    """Every bad input is refused with exit code 2 and a single 'error: ...' line."""
    failures = []
    for label, args in _bad_inputs(tmp_path).items():
        r = run_cli("solve", *args)
        lines = r.stderr.strip().splitlines()
        ok = r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: ")
        ok = ok and "Traceback" not in r.stderr and r.stdout == ""
        if not ok:
            failures.append(f"{label}: rc={r.returncode} stderr={r.stderr!r}")
    assert not failures, "\n".join(failures)


def test_error_messages_name_the_problem(tmp_path):
    """Errors say what was wrong (spot checks)."""
    cases = _bad_inputs(tmp_path)
    expect = {
        "unknown hand": "unknown hand 'alegro'; known:",
        "collinear": "collinear",
        "far contact": "from the surface",
        "flat mesh": "flat",
        "phi out of range": "phi must be in [0, 180] degrees",
        "scene typo": "unknown key 'contcts'",
        "unwritable output": "does not exist",
        "binary scene": "not UTF-8",
        "mesh as scene": "is a mesh, not a scene file",
        "boolean in scene": "mu must be a number, got True",
        "corrupt stl": "not a valid STL file",
        "corrupt gltf": "not a valid glTF file",
        "huge mu": "mu must be in [0, 10]",
        "huge mass": "mass must be in [1e-06, 1e+06] kg",
        "tiny mass with mu": "mass must be in [1e-06, 1e+06] kg",
        "huge gravity": "gravity must be in [0.001, 1000] m/s^2",
        "tiny scale": "from 0.1 mm to 1000 m across",
        "two outputs on stdout": "only one output can go to stdout",
        "negative margin": "margin must be in [1, 100]",
        "negative min normal": "min_normal must be in [0,",
    }
    for label, text in expect.items():
        r = run_cli("solve", *cases[label])
        assert text in r.stderr, (label, r.stderr)


def test_failed_run_leaves_an_existing_output_untouched(tmp_path):
    """When the input is bad, an existing JSON file is not overwritten."""
    out = tmp_path / "r.json"
    out.write_text("keep me")
    r = run_cli("solve", "--object", "box", "--mass", "-1", "--json", str(out))
    assert r.returncode == 2
    assert out.read_text() == "keep me"


def test_objects_command_lists_the_shipped_objects():
    """'handpose objects' lists every shipped object with its description."""
    r = run_cli("objects")
    assert r.returncode == 0
    names = [line.split()[0] for line in r.stdout.strip().splitlines()]
    assert names == ["bottle", "box", "cylinder", "egg", "sphere"]


def test_help_and_version():
    """--help and --version work and exit 0."""
    assert run_cli("--help").returncode == 0
    assert run_cli("solve", "--help").returncode == 0
    r = run_cli("--version")
    assert r.returncode == 0 and r.stdout.startswith("handpose ")


def test_no_command_is_a_one_line_error():
    """`handpose` alone: exit 2 and one 'error:' line naming the commands."""
    r = run_cli()
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.startswith("error: no command given") and r.stderr.count("\n") == 1


def test_outputs_onto_a_device_and_to_stdout(tmp_path):
    """--json /dev/null writes into the device (it stays a device); --html - prints the page."""
    r = run_cli("solve", "--object", "box", "--json", "/dev/null", "--quiet")
    assert r.returncode == 0, r.stderr
    assert Path("/dev/null").is_char_device()
    r = run_cli("solve", "--object", "box", "--html", "-", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("<!DOCTYPE html>") and "MeshCat.Viewer" in r.stdout
    assert list(tmp_path.iterdir()) == []  # no file named '-'


def test_a_users_hand_file_reaches_the_page(tmp_path):
    """A hand given as the user's own TOML file works with --html (the view does not look it up by name)."""
    text = (ROOT / "robots" / "allegro_right.toml").read_text().replace('"allegro_right"', '"my_hand"')
    hand = tmp_path / "my_hand.toml"
    hand.write_text(text)
    page = tmp_path / "p.html"
    r = run_cli("solve", "--object", "box", "--hand", str(hand), "--html", str(page), "--json", "-")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["hand"]["name"] == "my_hand"
    assert page.stat().st_size > 100_000


def test_the_json_is_written_before_a_later_output_fails(tmp_path, monkeypatch, capsys):
    """When the page fails to write, the JSON written before it is kept."""
    from handpose import cli
    from handpose.exceptions import OutputError
    from handpose.io import viewer

    def broken(sol, path):
        raise OutputError(f"cannot write '{path}': No space left on device")

    monkeypatch.setattr(viewer, "export_html", broken)
    out = tmp_path / "r.json"
    code = cli.main(["solve", "--object", "box", "--json", str(out), "--html", str(tmp_path / "p.html")])
    assert code == 2 and "No space left" in capsys.readouterr().err
    assert json.loads(out.read_text())["schema_version"] == 3


def test_an_infeasible_optimum_has_null_angles(tmp_path):
    """No posture holds (mu = 0 on three side faces): angles, rotation, cost are null, exit 3."""
    pts = "-0.03,0,0.02;0.03,0.01,0.035;0,0.04,-0.01"
    out = tmp_path / "r.json"
    r = run_cli("solve", "--object", "box", "--mu", "0", f"--contacts={pts}", "--json", str(out))
    assert r.returncode == 3
    p = json.loads(out.read_text())["posture"]
    assert p["feasible"] is False and p["reason"]
    for key in ("gravity_direction", "phi", "theta", "rotation", "cost"):
        assert p[key] is None, key


# ---- progress bars: on a terminal only ----

STAGE_BAR = re.compile(r"(screen|exact|solve|hand|shape|check): +\d+%\|")


def open_terminal() -> tuple[int, int]:
    """A pseudo-terminal (master, slave) of 100 x 30 characters, as a real one has a size."""
    import fcntl
    import pty
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 100, 0, 0))
    return master, slave


def run_on_terminal(*args: str, timeout: float = 240) -> tuple[int, str, str]:
    """Run ``handpose`` with stderr on a pseudo-terminal; return (exit code, stdout, the terminal's text)."""
    env = dict(os.environ)
    env.pop("PYTHONWARNINGS", None)
    script = Path(sys.executable).parent / "handpose"
    command = [str(script)] if script.exists() else [sys.executable, "-m", "handpose.cli"]
    master, slave = open_terminal()
    seen = bytearray()
    try:
        with tempfile.TemporaryFile() as out:
            proc = subprocess.Popen(
                [*command, *args], stdin=subprocess.DEVNULL, stdout=out, stderr=slave, env=env
            )
            os.close(slave)
            slave = -1
            deadline = time.monotonic() + timeout
            while True:  # read until every writer has closed the terminal (EIO), or the deadline
                if time.monotonic() > deadline:
                    proc.kill()
                    proc.wait()
                    raise AssertionError(f"handpose {' '.join(args)} did not end in {timeout} s")
                ready, _, _ = select.select([master], [], [], 1.0)
                if not ready:
                    continue
                try:
                    chunk = os.read(master, 1 << 16)
                except OSError:  # EIO: the terminal has no writer left
                    break
                if not chunk:
                    break
                seen += chunk
            code = proc.wait(timeout=60)
            out.seek(0)
            stdout = out.read().decode()
    finally:
        os.close(master)
        if slave >= 0:
            os.close(slave)
    return code, stdout, seen.decode(errors="replace")


def test_a_plan_shows_its_stages_on_a_terminal_only():
    """Longer than a second: a tqdm bar named by the stage on a terminal; in a pipe nothing.

    The bar is cleared at the end, and the summary on stdout is the same either way.
    """
    args = ("plan", "--object", "egg", "--top", "1")
    code, stdout, terminal = run_on_terminal(*args)
    assert code == 0 and "handpose plan - egg" in stdout, terminal
    assert STAGE_BAR.search(terminal), terminal
    assert "Traceback" not in terminal and "error" not in terminal, terminal
    r = run_cli(*args)  # stderr captured through a pipe: not a terminal
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert r.stdout == stdout


def test_the_progress_bar_is_for_terminals_and_waits_a_second(monkeypatch):
    """progress_bar: None for a pipe or a closed stream; on a terminal nothing before its second."""
    import io

    from handpose import cli

    assert cli.progress_bar(io.StringIO()) is None
    master, slave = open_terminal()
    with os.fdopen(slave, "w") as terminal:
        bar = cli.progress_bar(terminal)
        assert isinstance(bar, cli.ProgressBar)
        bar("screen", 10, 400)  # within its first second: not drawn
        assert bar.bar is None
        bar.shown_at = 0.0  # as if a second had passed
        bar("screen", 20, 400)
        bar("exact", 3, 50)
        bar("done", 1, 1)
        assert bar.bar is None
        closed = os.fdopen(os.dup(terminal.fileno()), "w")
        closed.close()
        assert cli.progress_bar(closed) is None
    text = b""
    while select.select([master], [], [], 0.2)[0]:
        try:
            text += os.read(master, 1 << 16)
        except OSError:
            break
    os.close(master)
    decoded = text.decode(errors="replace")
    assert "screen:" in decoded and "20/400" in decoded and "exact:" in decoded and "3/50" in decoded, decoded
    assert "10/400" not in decoded


DECOMPOSING = re.compile(r"decomposing ring \(128 faces\) with CoACD: \d+ s, cutting: pass 1, \d of 1 parts")


def test_a_decomposition_shows_a_live_line_on_a_terminal_and_none_when_cached(tmp_path, monkeypatch):
    """Plan and check a fresh non-convex mesh: a live line on a terminal while CoACD runs.

    It names the mesh, its faces, the seconds so far and CoACD's cutting pass; it is cleared
    at the end. A cached rerun shows no line, a pipe never one, and the JSON has nothing extra.
    """
    import trimesh

    ring = tmp_path / "ring.obj"
    trimesh.creation.annulus(r_min=0.02, r_max=0.035, height=0.05, sections=16).export(ring)
    monkeypatch.setenv("HANDPOSE_CACHE", str(tmp_path / "cache"))
    args = ("plan", "--object", str(ring), "--check", "--top", "1")
    code, stdout, terminal = run_on_terminal(*args)
    assert code == 0 and "checked 1, held 1" in stdout, terminal
    assert DECOMPOSING.search(terminal), terminal
    assert "merging the pieces" in terminal and STAGE_BAR.search(terminal), terminal
    code, again, terminal = run_on_terminal(*args)  # cached: no line
    assert code == 0 and again == stdout and "decomposing" not in terminal, terminal
    check = ("check", "--object", str(ring), "--mass", "0.2", "--mu", "0.5", "--json", "-")
    check += ("--contacts=-0.035,0,0.01;0.03,0.018,0.015;0.03,-0.018,0.015",)
    piped = run_cli(*check)  # a fresh cache through a pipe: no line
    assert piped.returncode == 0 and piped.stderr == "", piped.stderr
    monkeypatch.setenv("HANDPOSE_CACHE", str(tmp_path / "fresh"))
    code, stdout, terminal = run_on_terminal(*check)
    assert code == 0 and DECOMPOSING.search(terminal), terminal
    doc, ref = json.loads(stdout), json.loads(piped.stdout)
    assert doc.keys() == ref.keys() and doc["check"]["ok"], stdout
    code, _, terminal = run_on_terminal(*check)
    assert code == 0 and "decomposing" not in terminal, terminal
