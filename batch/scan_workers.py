"""Where the scans of a `--scans` batch run: worker processes on this machine (`--jobs`), or
one task per scan on a Dask distributed cluster (`--cluster tcp://scheduler:8786`). Either
way each scan is `batch/run.py --scan ...` in its own process, and its exit code and stderr
come back as it ends; an interrupted batch stops the scans still running."""

from __future__ import annotations

import secrets
import signal
import socket
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from typing import Callable, Iterator

#: The exit code of a run or scan that Ctrl-C or SIGTERM stopped (128 + SIGINT, as shells
#: report it).
INTERRUPTED = 130
#: A scan whose worker was lost more often than the scheduler allows: not bad input.
LOST = 1
#: How often a cluster task checks whether the batch asked it to stop, in seconds.
STOP_POLL_S = 0.5


def run_command(command: list[str], should_stop: Callable[[], bool] = lambda: False,
                ends_with_parent: bool = False) -> tuple[int, str]:
    """Run one scan's process to its end: its exit code (128 + N when signal N ended it) and
    its stderr. It is terminated when `should_stop()` turns true, and with
    `ends_with_parent` also when the calling process dies (Linux), so that a lost cluster
    worker leaves no scan behind to race its retry."""
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True,
                               preexec_fn=_end_with_parent if ends_with_parent else None)
    with ThreadPoolExecutor(max_workers=1) as reader:
        stderr = reader.submit(process.stderr.read)
        while process.poll() is None:
            if should_stop():
                process.terminate()
            time.sleep(STOP_POLL_S if process.poll() is None else 0)
        text = stderr.result()
    if process.returncode < 0:
        name = signal.Signals(-process.returncode).name
        return 128 - process.returncode, f"{text}\nthe scan's process was ended by {name}"
    return process.returncode, text


def _end_with_parent() -> None:
    """In the child, before exec: ask Linux for SIGTERM when the parent dies."""
    if sys.platform.startswith("linux"):
        import ctypes

        set_parent_death_signal = 1  # PR_SET_PDEATHSIG
        ctypes.CDLL(None, use_errno=True).prctl(set_parent_death_signal, signal.SIGTERM)


class LocalWorkers:
    """`jobs` scans at a time, each in a process of this machine."""

    def __init__(self, jobs: int) -> None:
        self.jobs = max(1, jobs)
        self.stopping = False

    def completed(self, commands: list[list[str]]) -> Iterator[tuple[int, int, str]]:
        """(index, exit code, stderr) of each command, in the order they finish."""
        with ThreadPoolExecutor(max_workers=self.jobs) as pool:
            futures = {pool.submit(self._run, command): index
                       for index, command in enumerate(commands)}
            try:
                for future in as_completed(futures):
                    yield (futures[future], *future.result())
            finally:
                self.stop()
                pool.shutdown(wait=True, cancel_futures=True)

    def _run(self, command: list[str]) -> tuple[int, str]:
        if self.stopping:
            return INTERRUPTED, "interrupted"
        return run_command(command, should_stop=lambda: self.stopping)

    def stop(self) -> None:
        """End the scans still running (each exits 130 and leaves its OUT unchanged)."""
        self.stopping = True


class ClusterWorkers:
    """One task per scan on a Dask distributed cluster. A worker lost mid-scan (its machine
    died, its process was killed) has its scan re-run on another worker by the scheduler, up
    to its `allowed-failures` (3 by default); after that the scan fails with exit code 1.
    The workers need this checkout and Python at the same paths, and the scans and OUT on a
    file system they all share."""

    def __init__(self, address: str) -> None:
        import distributed

        _check_reachable(address)
        self.client = distributed.Client(address, timeout="20s")
        self.stop_event = distributed.Event(f"roomrecon-stop-{secrets.token_hex(8)}",
                                             client=self.client)

    def completed(self, commands: list[list[str]]) -> Iterator[tuple[int, int, str]]:
        """(index, exit code, stderr) of each command, in the order they finish."""
        import distributed

        def task(command: list[str], stop_event: str) -> tuple[int, str]:
            # A local function: Dask's pickle cannot name it, so cloudpickle sends it, and
            # this module (registered by value), to the scheduler and the workers by value.
            return _cluster_task(command, stop_event)

        futures = {self.client.submit(task, command, self.stop_event.name,
                                      key=f"roomrecon-scan-{index}", pure=False): index
                   for index, command in enumerate(commands)}
        try:
            for future in distributed.as_completed(futures):
                index = futures[future]
                try:
                    yield (index, *future.result())
                except distributed.client.FutureCancelledError:
                    yield index, INTERRUPTED, "interrupted"
                except distributed.KilledWorker as lost:
                    yield index, LOST, f"error: the scan lost its cluster worker too often ({lost})"
        finally:
            self.stop()
            self.client.close()

    def stop(self) -> None:
        """Tell the running tasks to end their scans."""
        if self.client.status == "running":
            self.stop_event.set()


def _check_reachable(address: str) -> None:
    """OSError at once when nothing listens at a tcp:// scheduler address (Dask's client
    would retry for its whole timeout first)."""
    from urllib.parse import urlsplit

    parts = urlsplit(address)
    if parts.scheme == "tcp" and parts.hostname and parts.port:
        with socket.create_connection((parts.hostname, parts.port), timeout=5):
            pass


def _cluster_task(command: list[str], stop_event: str) -> tuple[int, str]:
    """On a cluster worker: one scan, ended when the batch sets the stop event."""
    import distributed

    event = distributed.Event(stop_event)
    return run_command(command, should_stop=event.is_set, ends_with_parent=True)


def scan_workers(cluster: str | None, jobs: int):
    """The workers a batch runs on: the cluster at `cluster`, or `jobs` local processes."""
    if cluster:
        import cloudpickle

        # batch/ is not a package the workers can import: send this module's code along.
        cloudpickle.register_pickle_by_value(sys.modules[__name__])
        return ClusterWorkers(cluster)
    return LocalWorkers(jobs)
