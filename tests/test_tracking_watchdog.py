"""The server watchdog (pico_dist/tracking/watchdog.py) on real processes: a stand-in "server" with a child.

The whole path (a sweep's own MLflow server gone with its SIGKILLed driver) is tests/test_sweep_driver_kill.py.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
import time

import psutil

from pico_dist.tracking.watchdog import stop_server_tree

#: A process that starts a child and sleeps: a server and its worker.
SERVER = (
    "import subprocess, sys, time\n"
    "subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(300)'])\n"
    "time.sleep(300)"
)


#: A process that starts SERVER and a watchdog over it, prints the server's pid, and waits to be killed.
STARTER = (
    "import subprocess, sys, time\n"
    "from pico_dist.tracking.watchdog import server_watchdog\n"
    f"server = subprocess.Popen([sys.executable, '-c', {SERVER!r}])\n"
    "with server_watchdog(server.pid):\n"
    "    print(server.pid, flush=True)\n"
    "    time.sleep(300)"
)


def with_child(pid: int) -> tuple[psutil.Process, psutil.Process]:
    """The stand-in server ``pid`` and its child, once it has started it."""
    proc = psutil.Process(pid)
    deadline = time.time() + 30
    while not proc.children() and time.time() < deadline:
        time.sleep(0.05)
    (child,) = proc.children()
    return proc, child


def gone(*procs: psutil.Process) -> bool:
    return not any(p.is_running() and p.status() != psutil.STATUS_ZOMBIE for p in procs)


def kill_all(*procs: psutil.Process) -> None:
    for p in procs:
        with contextlib.suppress(psutil.NoSuchProcess):
            p.kill()


def test_the_server_and_its_children_are_stopped_and_a_reused_pid_is_left_alone() -> None:
    server, child = with_child(subprocess.Popen([sys.executable, "-c", SERVER]).pid)
    try:
        assert stop_server_tree(server.pid, server.create_time() + 10.0) == []  # another process's start time
        assert server.is_running() and child.is_running()
        assert sorted(stop_server_tree(server.pid, server.create_time())) == sorted([server.pid, child.pid])
        psutil.wait_procs([server, child], timeout=10)
        assert gone(server, child)
    finally:
        kill_all(server, child)


def test_the_watchdog_does_nothing_while_its_starter_lives_and_stops_the_server_once_it_is_killed() -> None:
    starter = subprocess.Popen([sys.executable, "-c", STARTER], stdout=subprocess.PIPE, text=True)
    assert starter.stdout is not None
    server, child = with_child(int(starter.stdout.readline()))
    try:
        time.sleep(1.0)
        assert server.is_running() and child.is_running()
        starter.kill()  # SIGKILL: the starter cannot stop the server itself
        starter.wait()
        psutil.wait_procs([server, child], timeout=20)
        assert gone(server, child)
    finally:
        kill_all(server, child)
