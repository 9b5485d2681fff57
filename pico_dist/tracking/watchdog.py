"""A watchdog that stops a local MLflow server once the process that started it is gone, even when that process
dies without stopping it (SIGKILL, OOM): the server would otherwise outlive it and keep its port and store.

`server_watchdog` starts ``python -m pico_dist.tracking.watchdog <pid> <start time>``, which blocks on its stdin: a
pipe from the starter, which reaches its end when the starter closes it or dies. Then, if the server still runs
(the same process: its start time matches, so a reused pid is left alone), `stop_server_tree` stops it and every
process under it.
"""

from __future__ import annotations

import signal
import subprocess
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import psutil

#: Seconds a terminated server and its children get to exit before they are killed.
TERMINATE_GRACE_S = 15.0


@contextmanager
def server_watchdog(pid: int) -> Iterator[subprocess.Popen]:
    """A watchdog process that stops the server ``pid`` (and its children) once this process is gone: on leaving
    the block (the server stopped already: it does nothing) or when this process dies without leaving it."""
    started = psutil.Process(pid).create_time()
    cmd = [sys.executable, "-m", "pico_dist.tracking.watchdog", str(pid), repr(started)]
    watchdog = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL)
    assert watchdog.stdin is not None  # stdin=PIPE
    try:
        yield watchdog
    finally:
        watchdog.stdin.close()
        try:
            watchdog.wait(timeout=30)
        except subprocess.TimeoutExpired:
            watchdog.kill()


def stop_server_tree(pid: int, started: float) -> list[int]:
    """Terminate the process ``pid`` and its descendants if it is still the process created at ``started`` (epoch
    s, psutil's ``create_time``), killing those left after `TERMINATE_GRACE_S`. Returns the pids it stopped."""
    try:
        server = psutil.Process(pid)
        if abs(server.create_time() - started) > 1e-3:
            return []  # the pid was reused: not our server
        procs = [server, *server.children(recursive=True)]
    except psutil.NoSuchProcess:
        return []
    for p in procs:
        try:
            p.terminate()
        except psutil.NoSuchProcess:
            pass
    _, alive = psutil.wait_procs(procs, timeout=TERMINATE_GRACE_S)
    for p in alive:
        try:
            p.kill()
        except psutil.NoSuchProcess:
            pass
    return [p.pid for p in procs]


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m pico_dist.tracking.watchdog PID START_TIME``: wait for stdin's end, then `stop_server_tree`."""
    args = sys.argv[1:] if argv is None else list(argv)
    pid, started = int(args[0]), float(args[1])
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the starter stops the server
    sys.stdin.buffer.read()
    stop_server_tree(pid, started)


if __name__ == "__main__":
    main()
