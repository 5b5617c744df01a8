"""Errors and warnings raised by handpose.

Every error a user can cause derives from :class:`HandposeError`; the CLI prints it as
``error: <message>`` and exits with code 2 (3 for :class:`Unrealizable` requests, 4 for a
:class:`NumericalError`, which is a bug).
"""

from __future__ import annotations


class HandposeError(Exception):
    """Base class of the errors handpose raises for bad input or unrealizable requests."""

    exit_code = 2


class InputError(HandposeError, ValueError):
    """A value given by the user is malformed, out of range or not finite."""


class MeshError(HandposeError):
    """The mesh cannot be read or does not describe a solid (empty, flat, non-finite).

    Attributes:
        path: the file that was read, if any.
    """

    def __init__(self, message: str, path: str | None = None):
        super().__init__(message)
        self.path = path

    def __reduce__(self) -> tuple:  # pickled with its attributes (from a child process)
        return type(self), (self.args[0], self.path)


class ContactError(HandposeError):
    """The contact points do not define a grasp (too few, collinear, coincident, far away).

    Attributes:
        indices: indices of the offending contacts, when there are some.
    """

    def __init__(self, message: str, indices: tuple[int, ...] = ()):
        super().__init__(message)
        self.indices = tuple(indices)

    def __reduce__(self) -> tuple:
        return type(self), (self.args[0], self.indices)


class UnknownName(HandposeError, KeyError):
    """A shipped object or hand was asked for by a name that does not exist.

    Attributes:
        name: the name asked for.
        known: the names that exist.
    """

    def __init__(self, kind: str, name: str, known: list[str]):
        self.kind = kind
        self.name = name
        self.known = sorted(known)
        super().__init__(f"unknown {kind} '{name}'; known: {', '.join(self.known) or '(none)'}")

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])

    def __reduce__(self) -> tuple:
        return type(self), (self.kind, self.name, self.known)


class OutputError(HandposeError):
    """An output file cannot be written."""


class Unrealizable(HandposeError):
    """A valid request that cannot be realized (no feasible posture, hand cannot reach).

    The CLI exits with code 3 for these and still writes the result it has.
    """

    exit_code = 3


class InfeasiblePosture(Unrealizable):
    """No force distribution inside the friction cones holds the object."""


class UnreachableGrasp(Unrealizable):
    """The hand cannot put its fingertips on the contacts."""


class NumericalError(HandposeError):
    """A computation produced a non-finite number: a bug in handpose, never an answer.

    The CLI exits with code 4 for these.
    """

    exit_code = 4


class HandposeWarning(UserWarning):
    """Something usable but suspicious (non-convex or open mesh, odd size, ...)."""
