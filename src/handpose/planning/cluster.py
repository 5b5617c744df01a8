"""A Dask cluster on this machine whose worker processes this process owns.

Dask's ``LocalCluster`` starts its workers through nannies that use multiprocessing: after a
SIGKILL of the client, the resource tracker reports their semaphores as leaked (and, when it
is killed too, leaves them in /dev/shm), and on Ctrl-C the nannies take seconds to stop
their workers, printing tracebacks. Here the scheduler runs in this process and each worker
is a plain ``dask worker --no-nanny`` subprocess in its own session.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

MAX_RESTARTS = 10  # worker restarts in one run before it gives up

# a Dask worker without a nanny that the kernel kills when this process ends
_WORKER = (
    "import sys; from handpose._isolate import die_with_parent; die_with_parent(); "
    "from distributed.cli.dask_worker import main; sys.argv[0] = 'dask worker'; main()"
)


class LocalProcessCluster:
    """A scheduler in this process and ``n`` single-threaded worker subprocesses.

    The workers are in their own session (Ctrl-C reaches only this process, which kills
    them at once), die with this process (Linux), and are restarted by :meth:`revive` when
    one dies (Dask reruns its task elsewhere).
    """

    def __init__(self, n: int):
        import logging

        from dask.distributed import LocalCluster

        self.n = n
        self.scheduler = LocalCluster(
            n_workers=0,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            silence_logs=logging.ERROR,
        )
        self.address = self.scheduler.scheduler_address
        self.dashboard = self.scheduler.dashboard_link
        self.procs: list[Any] = []
        self.restarts = 0
        try:
            for _ in range(n):
                self.procs.append(self._start())
        except BaseException:  # a worker that cannot start: nothing is left running
            self.kill_workers()
            self.close()
            raise

    def _start(self) -> Any:
        env = dict(os.environ, DASK_LOGGING__DISTRIBUTED="error")
        root = str(Path(__file__).resolve().parent.parent)
        env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [os.environ.get("PYTHONPATH")])])
        command = [sys.executable, "-c", _WORKER, self.address, "--no-nanny", "--nthreads", "1"]
        command += ["--no-dashboard", "--death-timeout", "60"]
        return subprocess.Popen(command, env=env, stdin=subprocess.DEVNULL, start_new_session=True)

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

    def close(self) -> None:
        """Stop the scheduler."""
        self.scheduler.close(timeout=5)
