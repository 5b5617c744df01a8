"""The physics engine, MuJoCo: an optional extra (``pip install 'handpose[sim]'``), imported on demand."""

from __future__ import annotations

from typing import Any

from handpose.exceptions import InputError

ENGINE = "mujoco"


def mujoco_module() -> Any:
    """Return the mujoco module.

    Raises:
        InputError: MuJoCo is not installed, saying how to install it.
    """
    try:
        import mujoco
    except ImportError as err:
        raise InputError(
            "the physics check needs MuJoCo, which is not installed: pip install 'handpose[sim]'"
        ) from err
    return mujoco
