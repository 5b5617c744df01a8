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
