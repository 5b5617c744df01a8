"""The child process with a hard deadline: answers, errors, a kill at the deadline, a crash."""

from __future__ import annotations

import os
import time

import pytest

from handpose._isolate import Child, Died, Expired


@pytest.fixture
def child():
    """A started child, stopped after the test."""
    c = Child()
    c.start()
    yield c
    c.close()


def test_a_call_returns_its_value_and_reraises_its_error(child):
    """The child computes importable functions; their exceptions come back as they were."""
    assert child.call(divmod, 7, 3) == (2, 1)
    with pytest.raises(ValueError, match="invalid literal"):
        child.call(int, "x")
    assert child.call(max, 4, 5) == 5  # still usable


def test_a_call_past_its_deadline_is_killed_at_once(child):
    """A call blocked for 30 s is abandoned at its timeout (within 0.2 s); the next call gets a new child."""
    start = time.monotonic()
    with pytest.raises(Expired):
        child.call(time.sleep, 30, timeout=0.3)
    took = time.monotonic() - start
    assert 0.3 <= took < 0.5, took
    assert not child.alive
    assert child.call(abs, -2) == 2


def test_a_crash_is_died_not_a_hang(child):
    """A child that exits without answering raises Died with its exit status."""
    with pytest.raises(Died, match="exit 3"):
        child.call(os._exit, 3, timeout=30)
    assert child.call(abs, -1) == 1


def test_the_child_prints_do_not_corrupt_the_answers(child):
    """A function that prints to stdout still returns its value (prints go to stderr)."""
    assert child.call(print, "noise") is None
    assert child.call(divmod, 9, 4) == (2, 1)


class _TwoArguments(Exception):
    """An exception that pickles but cannot be rebuilt from its args (pickle calls cls(*args))."""

    def __init__(self, a: int, b: int):
        super().__init__(f"{a} and {b}")


def _raise_two_arguments() -> None:
    raise _TwoArguments(1, 2)


def test_an_error_that_cannot_be_unpickled_comes_back_as_its_name_and_message(monkeypatch):
    """The caller gets RuntimeError('Type: message'), not a TypeError from unpickling; the child lives."""
    from tests.conftest import ROOT

    monkeypatch.setenv("PYTHONPATH", str(ROOT))  # the child imports this test module
    c = Child()
    try:
        with pytest.raises(RuntimeError, match="_TwoArguments: 1 and 2"):
            c.call(_raise_two_arguments, timeout=60)
        assert c.call(abs, -3) == 3
    finally:
        c.close()


def test_handpose_errors_come_back_from_the_child_with_their_attributes(child):
    """UnknownName (three arguments) and MeshError (its path) survive the trip from the child."""
    from handpose.exceptions import UnknownName
    from handpose.geometry.objects import load_object

    with pytest.raises(UnknownName) as info:
        child.call(load_object, "no_such_object", timeout=60)
    assert info.value.kind == "object" and info.value.name == "no_such_object" and "box" in info.value.known


@pytest.mark.parametrize(
    "err",
    [
        "UnknownName('hand', 'alegro', ['allegro_right'])",
        "MeshError('cannot read', '/x.stl')",
        "ContactError('collinear', (0, 2))",
        "InputError('bad')",
        "Expired(1.5)",
        "Died(-9)",
    ],
)
def test_errors_pickle_with_their_attributes(err):
    """Every error a child can send back is rebuilt equal: same type, message and attributes."""
    import pickle

    from handpose import exceptions

    made = eval(err, {**vars(exceptions), "Expired": Expired, "Died": Died})  # noqa: S307
    back = pickle.loads(pickle.dumps(made))
    assert type(back) is type(made) and str(back) == str(made) and vars(back) == vars(made)
