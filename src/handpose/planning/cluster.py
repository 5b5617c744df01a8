"""A Dask cluster on this machine whose worker processes this process owns.

Dask's ``LocalCluster`` starts its workers through nannies that use multiprocessing: after a
SIGKILL of the client, the resource tracker reports their semaphores as leaked (and, when it
is killed too, leaves them in /dev/shm), and on Ctrl-C the nannies take seconds to stop
their workers, printing tracebacks. Here the scheduler runs in this process and each worker
is a plain ``dask worker --no-nanny`` subprocess in its own session.

Start-up overlaps: the workers are launched first and import Dask while the scheduler
starts (they read its address from their stdin), and each launches its planning child at
once (:func:`handpose.planning.batch.prestart`), so its imports and the hand's reach are
paid before the first object arrives rather than after.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

MAX_RESTARTS = 10  # worker restarts in one run before it gives up
WORKER_SATURATION = 1.0  # tasks the scheduler sends a worker per thread: none waits behind another

# What a Dask worker's planning child runs with: one thread per numeric library (a worker is
# one plan on one core: N workers on N cores must not start N x N threads), and glibc's default
# trimming (a nanny sets MALLOC_TRIM_THRESHOLD_=65536 for its worker, which returns memory to
# the system so often that a plan is 15-30 % slower, with 4 x the system time).
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")
DASK_ONLY_VARIABLES = ("MALLOC_TRIM_THRESHOLD_",)
PRESTART_ENV = "HANDPOSE_PRESTART"  # a worker of cluster.py: start a child warmed for [hand, check]


def worker_env(threads: int) -> dict[str, str | None]:
    """The environment of a worker's planning process: ``threads`` per library, no Dask trimming."""
    env: dict[str, str | None] = dict.fromkeys(THREAD_VARIABLES, str(threads))
    env.update(dict.fromkeys(DASK_ONLY_VARIABLES))
    return env


# a Dask worker without a nanny that the kernel kills when this process ends; it warms its
# planning child, imports Dask, then reads the scheduler's address from stdin
_WORKER = (
    "import sys; from handpose._isolate import die_with_parent; die_with_parent(); "
    "from handpose.planning.batch import prestart; prestart(); "
    "from distributed.cli.dask_worker import main; sys.argv[0] = 'dask worker'; "
    "sys.argv.insert(1, sys.stdin.readline().strip()); sys.stdin.close(); main()"
)


class LocalProcessCluster:
    """A scheduler in this process and ``n`` single-threaded worker subprocesses.

    The workers are in their own session (Ctrl-C reaches only this process, which kills
    them at once), die with this process (Linux), and are restarted by :meth:`revive` when
    one dies (Dask reruns its task elsewhere). Each worker and its planning child hold every
    numeric library to one thread (:func:`worker_env`).

    Args:
        n: worker processes.
        warm: ``(hand, check)`` the workers' planning children are warmed for.
    """

    def __init__(self, n: int, warm: tuple[str, bool] = ("none", False)):
        self.n = n
        self.warm = warm
        self.address: str | None = None
        self.procs: list[Any] = []
        self.restarts = 0
        self.scheduler: Any = None
        try:
            for _ in range(n):
                self.procs.append(self._start())
            self.scheduler = self._start_scheduler()
            self.address = self.scheduler.scheduler_address
            for proc in self.procs:
                self._tell(proc)
        except BaseException:  # a worker or the scheduler that cannot start: nothing is left running
            self.kill_workers()
            self.close()
            raise
        self.dashboard = self.scheduler.dashboard_link

    def _start_scheduler(self) -> Any:
        import logging

        import dask
        from dask.distributed import LocalCluster

        with dask.config.set({"distributed.scheduler.worker-saturation": WORKER_SATURATION}):
            return LocalCluster(
                n_workers=0,
                processes=True,
                host="127.0.0.1",
                dashboard_address="127.0.0.1:0",
                silence_logs=logging.ERROR,
            )

    def _start(self) -> Any:
        env = dict(os.environ, DASK_LOGGING__DISTRIBUTED="error")
        for name, value in worker_env(1).items():
            if value is None:
                env.pop(name, None)
            else:
                env[name] = value
        env[PRESTART_ENV] = json.dumps(list(self.warm))
        root = str(Path(__file__).resolve().parent.parent)
        env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [os.environ.get("PYTHONPATH")])])
        command = [sys.executable, "-c", _WORKER, "--no-nanny", "--nthreads", "1"]
        command += ["--no-dashboard", "--death-timeout", "60"]
        proc = subprocess.Popen(command, env=env, stdin=subprocess.PIPE, start_new_session=True)
        if self.address is not None:  # a restart: the scheduler is up
            self._tell(proc)
        return proc

    def _tell(self, proc: Any) -> None:
        """Give a worker the scheduler's address (it waits for it on its stdin)."""
        try:
            proc.stdin.write(f"{self.address}\n".encode())
            proc.stdin.close()
        except OSError:  # it died already: revive() restarts it
            pass

    def revive(self) -> None:
        """Restart the workers that died.

        Raises:
            HandposeError: workers died ``MAX_RESTARTS`` times (they cannot start, say).
        """
        from handpose.exceptions import HandposeError

        for i, proc in enumerate(self.procs):
            if proc.poll() is not None:
                self.restarts += 1
                if self.restarts > MAX_RESTARTS:
                    raise HandposeError(
                        f"the Dask workers keep ending (the last with exit status {proc.returncode}); "
                        "try --workers 0 to plan without Dask"
                    )
                self.procs[i] = self._start()

    def kill_workers(self) -> None:
        """Kill the workers at once (SIGKILL: their children die with them)."""
        for proc in self.procs:
            if proc.poll() is None:
                proc.kill()
        for proc in self.procs:
            proc.wait()
            if proc.stdin is not None and not proc.stdin.closed:
                proc.stdin.close()

    def close(self) -> None:
        """Stop the scheduler."""
        if self.scheduler is not None:
            self.scheduler.close(timeout=5)
