"""A child process that runs calls under a hard deadline: code that cannot be interrupted.

A long C call (a mesh load, a MuJoCo step, Pinocchio's kinematics) holds the interpreter, so
a deadline checked between steps cannot stop it. :class:`Child` runs each call in a
persistent child Python process instead; when the deadline passes, the child is killed
(SIGKILL: immediate) and the next call starts a new one. The child's start-up (imports) is
paid once per child, before any deadline counts.

Protocol: length-prefixed pickles on the child's stdin and on a duplicate of its stdout;
the child's fd 1 is pointed at its stderr, so a library printing cannot corrupt the
channel. The child ignores SIGINT (its parent decides when to stop) and, on Linux, dies
with the parent (``PR_SET_PDEATHSIG``), so a killed batch leaves no process behind. POSIX
only (``select`` on a pipe).
"""

from __future__ import annotations

import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

_HEADER = struct.Struct("<Q")
START_TIMEOUT = 300.0  # [s] for a child to import and say it is ready (a loaded machine)


class Expired(Exception):
    """The call did not return in time; the child was killed.

    Attributes:
        seconds: how long the call was waited for [s].
    """

    def __init__(self, seconds: float):
        super().__init__(f"no answer within {seconds:.3g} s")
        self.seconds = seconds

    def __reduce__(self) -> tuple:
        return type(self), (self.seconds,)


class Died(Exception):
    """The child ended without an answer (a crash, a signal, the OOM killer).

    Attributes:
        returncode: the child's exit status (negative: killed by that signal).
    """

    def __init__(self, returncode: int | None):
        how = f"signal {-returncode}" if returncode is not None and returncode < 0 else f"exit {returncode}"
        super().__init__(f"the child process ended ({how}) without an answer")
        self.returncode = returncode

    def __reduce__(self) -> tuple:
        return type(self), (self.returncode,)


def _send(fh: Any, obj: Any) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    fh.write(_HEADER.pack(len(data)) + data)
    fh.flush()


def _read_exactly(fd: int, n: int) -> bytes | None:
    chunks, left = [], n
    while left:
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            return None
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


class Child:
    """A persistent child process that calls importable functions, with a deadline per call.

    Args:
        prepare: an optional ``(function, args)`` the child runs once after starting, before
            it counts as ready (warm caches: a hand's reach, MuJoCo's import).
        env: environment variables to set in the child (a value of None removes one) on top
            of this process's environment (e.g. one thread per numeric library).
    """

    def __init__(
        self,
        prepare: tuple[Any, tuple[Any, ...]] | None = None,
        env: dict[str, str | None] | None = None,
    ):
        self.prepare = prepare
        self.env = dict(env or {})
        self.proc: subprocess.Popen[bytes] | None = None
        self._starting = False  # launched, its readiness not yet received

    @property
    def alive(self) -> bool:
        """Whether the child process is running."""
        return self.proc is not None and self.proc.poll() is None

    def launch(self) -> None:
        """Start the child process (if it is not running) without waiting for it to be ready.

        Its imports and ``prepare`` then run while this process goes on; :meth:`start` (or the
        first :meth:`call`) waits for them.
        """
        if self.alive:
            return
        env = dict(os.environ)
        for name, value in self.env.items():
            if value is None:
                env.pop(name, None)
            else:
                env[name] = value
        # the child imports this very handpose, whatever sys.path made it importable here
        root = str(Path(__file__).resolve().parent.parent)
        env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "handpose._isolate"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
        )
        self._starting = True
        self._post(("prepare", self.prepare))

    def start(self) -> None:
        """Start the child (if it is not running) and wait until it is ready."""
        if self.alive and not self._starting:
            return
        self.launch()
        self._starting = False
        self._receive(time.monotonic(), START_TIMEOUT)

    def call(self, fn: Any, *args: Any, timeout: float | None = None) -> Any:
        """Return ``fn(*args)`` computed in the child.

        Args:
            fn: a module-level function (pickled by reference).
            args: its arguments (picklable).
            timeout: seconds to wait for the answer; None waits for ever.

        Raises:
            Expired: no answer in time (the child was killed; the next call starts another).
            Died: the child ended without an answer.
            Exception: whatever ``fn`` raised, re-raised here.
        """
        self.start()
        return self._exchange(("call", (fn, args)), timeout)

    def _exchange(self, message: Any, timeout: float | None) -> Any:
        start = time.monotonic()
        self._post(message)
        return self._receive(start, timeout)

    def _post(self, message: Any) -> None:
        proc = self.proc
        if proc is None or proc.stdin is None:
            raise Died(None)
        try:
            _send(proc.stdin, message)
        except (BrokenPipeError, OSError):
            self.kill()
            raise Died(proc.returncode) from None

    def _receive(self, start: float, timeout: float | None) -> Any:
        proc = self.proc
        if proc is None or proc.stdout is None:
            raise Died(None)
        fd = proc.stdout.fileno()
        while True:
            left = None if timeout is None else timeout - (time.monotonic() - start)
            if left is not None and left <= 0:
                self.kill()
                raise Expired(time.monotonic() - start)
            ready, _, _ = select.select([fd], [], [], left)
            if ready:
                break
        header = _read_exactly(fd, _HEADER.size)
        data = None if header is None else _read_exactly(fd, _HEADER.unpack(header)[0])
        if data is None:
            self.kill()
            raise Died(proc.returncode)
        status, value = pickle.loads(data)
        if status == "error":
            raise value
        return value

    def kill(self) -> None:
        """Kill the child at once (SIGKILL) and reap it."""
        proc, self.proc, self._starting = self.proc, None, False
        if proc is None:
            return
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        for fh in (proc.stdin, proc.stdout):
            if fh is not None:
                try:
                    fh.close()
                except OSError:
                    pass

    def close(self) -> None:
        """Stop the child: close its input (it exits), kill it if it does not."""
        proc = self.proc
        if proc is None:
            return
        if self._starting:  # still importing: nothing of it to keep
            self.kill()
            return
        try:
            if proc.stdin is not None:
                proc.stdin.close()
            proc.wait(timeout=2)
        except (OSError, subprocess.TimeoutExpired):
            pass
        self.kill()


def die_with_parent() -> None:
    """Have the kernel kill this process when its parent ends (Linux; elsewhere a no-op)."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    parent = os.getppid()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent ended before the request took effect
        os._exit(1)


def _serve() -> None:
    """The child's loop: answer calls until stdin closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent()
    channel = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    source = sys.stdin.buffer
    while True:
        header = source.read(_HEADER.size)
        if len(header) < _HEADER.size:
            return
        kind, body = pickle.loads(source.read(_HEADER.unpack(header)[0]))
        try:
            if kind == "prepare":
                value = None if body is None else body[0](*body[1])
            else:
                fn, args = body
                value = fn(*args)
            reply: tuple[str, Any] = ("ok", value)
        except BaseException as err:  # noqa: BLE001 - every failure goes back to the caller
            reply = ("error", _portable(err))
        try:
            _send(channel, reply)
        except (pickle.PicklingError, TypeError, AttributeError) as err:
            _send(channel, ("error", RuntimeError(f"{type(reply[1]).__name__}: {reply[1]} ({err})")))


def _portable(err: BaseException) -> BaseException:
    """The error itself if it survives pickling both ways, else its type's name and message."""
    try:
        pickle.loads(pickle.dumps(err, protocol=pickle.HIGHEST_PROTOCOL))
    except Exception:  # noqa: BLE001 - e.g. an __init__ that pickle's reconstruction cannot call
        return RuntimeError(f"{type(err).__name__}: {err}")
    return err


if __name__ == "__main__":
    _serve()
