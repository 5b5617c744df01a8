"""The rules module: every default and range lives once, and every entry point reads it."""

from __future__ import annotations

import json
import warnings

import pytest

import handpose
from handpose import inputs
from handpose.exceptions import InputError
from handpose.io.report import plan_json, to_json
from handpose.io.scene import Scene
from handpose.planning.batch import Settings
from tests.conftest import run_cli


def _numbers(text: str) -> dict:
    """A JSON document without what names the run rather than its answer."""
    doc = json.loads(text)
    doc.pop("handpose_version", None)
    return doc


@pytest.mark.parametrize("hand", ["none", "allegro_right"])
def test_batch_settings_plan_what_plan_plans(hand):
    """batch.Settings defaults to plan()'s counts and gravity: 1000 candidates with a hand, not 400."""
    settings = Settings(hand=hand).checked()  # None resolved: the plan's default for the hand
    assert settings.candidates == inputs.default_candidates(hand)
    assert settings.candidates == (inputs.HAND_CANDIDATES if hand != "none" else inputs.DEFAULT_CANDIDATES)
    assert (settings.top, settings.seed, settings.gravity) == (
        inputs.DEFAULT_TOP,
        inputs.DEFAULT_SEED,
        inputs.DEFAULT_GRAVITY,
    )
    assert Settings(hand=hand, candidates=7).checked().candidates == 7  # asked for, given
    assert Settings(hand=hand, mu=None).checked().mu == inputs.DEFAULT_MU
    assert Settings(hand=hand).checked().margin == inputs.DEFAULT_MARGIN
    assert Settings(hand=hand).checked().push == inputs.DEFAULT_PUSH
    assert Settings(hand=hand).checked().response == inputs.default_response(hand)


def test_one_name_for_the_default_friction_coefficient():
    """The plan's mu and the one a frictionless solution is simulated with are one default."""
    import handpose.pipeline as pipeline
    import handpose.planning.planner as planner

    assert not hasattr(pipeline, "CHECK_MU")
    assert planner.DEFAULT_MU is inputs.DEFAULT_MU


@pytest.mark.parametrize("value", [-1.0, 5000.0])
def test_min_normal_range_is_stated_the_same_way_before_and_after_loading(value):
    """Below 0 (checked before the object loads) and above 1000 M g (after): one range, one wording."""
    r = run_cli("solve", "--object", "box", "--mu", "0.5", "--min-normal", str(value), "--quiet")
    assert r.returncode == 2, r.stderr
    assert "min_normal must be in [0, 1000 M g] N" in r.stderr
    if value > 0:  # the object's weight is known: the range in newtons too
        assert "M g = 2.943 N here: [0, 2943] N" in r.stderr


def test_candidates_are_bounded_before_any_work():
    """10 million candidates would need some 300 GB: refused at once, naming the range."""
    with pytest.raises(InputError, match=r"candidates must be a whole number in \[1, 100000\]"):
        handpose.plan(Scene(object="box"), candidates=10_000_000)
    r = run_cli("plan", "--object", "box", "--candidates", "10000000", timeout=60)
    assert r.returncode == 2 and "[1, 100000]" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("hand", [None, "allegro_right"])
def test_solve_gives_the_clis_answer(hand):
    """handpose.solve and `handpose solve` give the same JSON for the same request (friction defaults)."""
    args = ["solve", "--object", "box", "--mu", "0.5", "--json", "-"]
    scene = Scene(object="box", mu=0.5)
    if hand is not None:
        args += ["--hand", hand]
        scene = Scene(object="box", mu=0.5, hand=hand)
    r = run_cli(*args)
    assert r.returncode in (0, 3), r.stderr
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the box in the hand: the min_norm fallback (the CLI prints it)
        sol = handpose.solve(scene)
    assert _numbers(r.stdout) == _numbers(to_json(sol))


@pytest.mark.parametrize(
    "scene, flags",
    [
        (Scene(object="box", mu=0.0), ["--object", "box", "--mu", "0"]),  # every count by default
        (Scene(object="egg"), ["--object", "egg", "--candidates", "60"]),
        (
            Scene(object="bottle", hand="allegro_right"),
            ["--object", "bottle", "--hand", "allegro_right", "--candidates", "40"],
        ),
    ],
    ids=["defaults", "point-fingers", "hand"],
)
def test_plan_gives_the_clis_answer(scene, flags):
    """handpose.plan and `handpose plan` give the same JSON (same defaults of top, seed, counts, mu)."""
    candidates = int(flags[flags.index("--candidates") + 1]) if "--candidates" in flags else None
    r = run_cli("plan", *flags, "--json", "-", timeout=300)
    assert r.returncode in (0, 3), r.stderr
    api = _numbers(plan_json(handpose.plan(scene, candidates=candidates)))
    assert _numbers(r.stdout) == api
    assert api["settings"]["top"] == inputs.DEFAULT_TOP and api["settings"]["seed"] == inputs.DEFAULT_SEED
    if candidates is None:
        assert api["settings"]["candidates"] == inputs.default_candidates(scene.hand)


def test_whole_numbers_refuse_booleans_floats_and_out_of_range():
    """Counts are whole numbers within their range; True is not 1."""
    assert inputs.whole("top", 3, inputs.TOP) == 3
    for bad in (True, 2.0, "3", 0, inputs.TOP[1] + 1):
        with pytest.raises(InputError, match=r"top must be a whole number in \[1, 1000\]"):
            inputs.whole("top", bad, inputs.TOP)


def test_margins_default_and_check_in_one_rule():
    """None takes the default (S, FN = k M g, P); given values are checked against the same ranges."""
    weight = 2.0
    assert inputs.margins(None, None, weight) == (
        inputs.DEFAULT_MARGIN,
        inputs.DEFAULT_MIN_NORMAL_WEIGHTS * weight,
        inputs.DEFAULT_PUSH,
    )
    assert inputs.margins(1.0, 0.0, weight, 0.0) == (1.0, 0.0, 0.0)
    with pytest.raises(InputError, match=r"push must be in \[0, 10\] Mg"):
        inputs.margins(None, None, weight, -0.1)
    with pytest.raises(InputError, match=r"margin must be in \[1, 100\]"):
        inputs.margins(0.5, None, weight)
    with pytest.raises(InputError, match=r"\[0, 1000 M g\] N \(M g = 2 N here: \[0, 2000\] N\)"):
        inputs.margins(None, 2000.1, weight)


def test_every_friction_entry_point_reads_the_margins_from_the_rules_module(monkeypatch):
    """Change the default margins in inputs.py: FrictionModel, friction_result and solve all follow."""
    from handpose.core.contacts import project_contacts
    from handpose.core.grasp import build_grasp
    from handpose.friction.model import FrictionModel
    from handpose.friction.result import friction_result
    from handpose.geometry.objects import load_object

    monkeypatch.setattr(inputs, "DEFAULT_MARGIN", 3.0)
    monkeypatch.setattr(inputs, "DEFAULT_MIN_NORMAL_WEIGHTS", 0.5)
    monkeypatch.setattr(inputs, "DEFAULT_PUSH", 0.2)
    obj = load_object("box")
    grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
    weight = obj.mass * inputs.DEFAULT_GRAVITY
    model = FrictionModel(grasp, 0.5)
    assert (model.margin, model.min_normal, model.push) == (3.0, 0.5 * weight, 0.2)
    fr = friction_result(grasp, 0.5).friction
    assert (fr.margin, fr.min_normal, fr.push) == (3.0, 0.5 * weight, 0.2)
    fr = handpose.solve(Scene(object="box", mu=0.5)).posture.friction
    assert (fr.margin, fr.min_normal, fr.push) == (3.0, 0.5 * weight, 0.2)
    assert Settings().checked().push == 0.2


def test_the_cli_help_states_the_rules_modules_defaults(monkeypatch, capsys):
    """The help's defaults are read from inputs.py, not written again."""
    from handpose import cli

    monkeypatch.setattr(inputs, "DEFAULT_TOP", 7)
    monkeypatch.setattr(inputs, "HAND_CANDIDATES", 1234)
    monkeypatch.setattr(inputs, "DEFAULT_MARGIN", 2.5)
    monkeypatch.setattr(inputs, "DEFAULT_PUSH", 0.45)
    with pytest.raises(SystemExit):
        cli.main(["plan", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default 7)" in text and "1234 with a hand" in text and "default 2.5" in text
    assert "default 0.45" in text


def test_the_push_floor_defaults_and_checks_in_one_rule(monkeypatch):
    """delta: None is inputs.DEFAULT_PUSH_FLOOR in every entry point; out of range, refused (CLI: exit 2)."""
    from handpose.core.contacts import project_contacts
    from handpose.core.grasp import build_grasp
    from handpose.friction.model import FrictionModel
    from handpose.friction.result import friction_result
    from handpose.geometry.objects import load_object
    from tests.conftest import run_cli

    with pytest.raises(InputError, match=r"push_floor must be in \[0, 5\]"):
        inputs.check_push_floor(-0.1)
    r = run_cli("solve", "--object", "egg", "--mu", "0.5", "--push-floor", "6")
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        "error: push_floor must be in [0, 5], got 6.0"
    ]
    monkeypatch.setattr(inputs, "DEFAULT_PUSH_FLOOR", 0.4)
    obj = load_object("egg")
    grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
    assert FrictionModel(grasp, 0.5).push_floor == 0.4
    assert friction_result(grasp, 0.5).friction.push_floor == 0.4
    sol = handpose.solve(Scene(object="egg", mu=0.5))
    assert sol.posture.friction.push_floor == 0.4 and sol.to_dict()["posture"]["push_floor"] == 0.4
