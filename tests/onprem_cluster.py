"""A lab machine on localhost for the on-prem cluster test (tests/test_ray_cluster.py): a throwaway system user
reached over SSH through a private sshd on 127.0.0.1:22, and ``sweeps/cluster-onprem.yaml`` pointed at it.

`LocalhostNode` creates the user (its home, Ray temp dir and Ray processes are its own, so its `ray stop` stops
only its own Ray: never another user's, root's included), an ed25519 host key and user key, and an sshd with its own
config (ListenAddress 127.0.0.1, Port 22, its host key, an authorized_keys file of its own, no passwords, its own
pid file). Leaving it stops every process the user and the sshd still run, closes the launcher's SSH control
connections, deletes the user and removes /run/sshd when it made it; it touches no authorized_keys of anyone.
`install_ssh_packages` installs openssh-server and rsync with apt when they are missing (as root).
"""

from __future__ import annotations

import contextlib
import getpass
import hashlib
import os
import secrets
import shutil
import socket
import subprocess
import time
from pathlib import Path

import psutil
import yaml

from pico_dist.tracking.server import free_port

SSH_PORT = 22  # the local provider's `auth` has no SSH port: its nodes' sshd listens on 22
PACKAGES = {"sshd": "openssh-server", "rsync": "rsync"}  # program -> the Debian package that has it
#: Ray's default head ports (`ray start --head`): GCS, object manager, dashboard, client server, dashboard agent.
HEAD_PORTS = {
    "port": 6379,
    "object-manager-port": 8076,
    "dashboard-port": 8265,
    "ray-client-server-port": 10001,
    "dashboard-agent-listen-port": 52365,
}


def which(program: str) -> str | None:
    return shutil.which(program) or shutil.which(program, path="/usr/sbin:/usr/bin:/sbin:/bin")


def port_taken(port: int, host: str = "127.0.0.1") -> bool:
    """True when ``port`` cannot be bound on ``host`` (something listens there, on it or on every address)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return True
    return False


def install_ssh_packages() -> str | None:
    """openssh-server and rsync installed (apt-get update once, then install, as root; services are not started:
    a policy-rc.d that forbids it is put in place for the install when the machine has none). None when both are
    there, else why not (a reason to skip)."""
    missing = [pkg for program, pkg in PACKAGES.items() if which(program) is None]
    if not missing:
        return None
    if os.geteuid() != 0 or which("apt-get") is None:
        return f"{', '.join(missing)} missing and cannot be installed here (needs root and apt-get)"
    policy = Path("/usr/sbin/policy-rc.d")
    made_policy = not policy.exists()
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    try:
        if made_policy:
            policy.write_text(
                "#!/bin/sh\n# written by tests/onprem_cluster.py while it installs: start no service\nexit 101\n"
            )
            policy.chmod(0o755)
        for cmd in (["apt-get", "update"], ["apt-get", "install", "-y", "--no-install-recommends", *missing]):
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
            if proc.returncode != 0:
                return f"{' '.join(cmd)} failed: {(proc.stdout + proc.stderr)[-1500:]}"
    finally:
        if made_policy:
            policy.unlink(missing_ok=True)
    still = [pkg for program, pkg in PACKAGES.items() if which(program) is None]
    return f"{', '.join(still)} still missing after apt-get install" if still else None


def requirements() -> str | None:
    """Why the localhost node cannot be made here (a skip reason), or None."""
    if os.geteuid() != 0:
        return "needs root: a throwaway user and an sshd on port 22"
    for tool in ("useradd", "userdel", "runuser", "ssh", "ssh-keygen"):
        if which(tool) is None:
            return f"{tool} is not on this machine"
    reason = install_ssh_packages()
    if reason:
        return reason
    if port_taken(SSH_PORT):
        return f"127.0.0.1:{SSH_PORT} is taken by another process: the test's own sshd must listen there"
    return None


def _run(cmd: list[str], timeout: float = 120, **kw) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kw)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: exit {proc.returncode}\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return proc


class LocalhostNode:
    """A lab machine on localhost: ``user`` (home ``home``, Ray temp dir ``ray_tmpdir``) reached with ``key`` over
    the sshd on 127.0.0.1:22. ``base`` (short: Ray's socket paths live under it) holds everything."""

    def __init__(self, base: Path):
        self.base = base
        self.user = f"pico{secrets.token_hex(3)}"
        self.home = base / "home"
        self.ray_tmpdir = base / "ut"  # the user's RAY_TMPDIR: its Ray sessions and ray_current_cluster
        self.ssh_dir = base / "sshd"
        self.key = base / "launcher-key" / "id_ed25519"
        self.sshd: subprocess.Popen | None = None
        self.interpreter: Path | None = None  # the Python the user's venv runs (`venv_view`)
        self.uid: int | None = None
        self._made_run_sshd = False
        self._sshd_log = None
        self.cluster_name: str | None = None
        self.leftovers: list[str] = []  # processes of the node that teardown had to stop (should stay empty)

    # ------------------------------------------------------------------------------------------ set up

    def __enter__(self) -> LocalhostNode:
        try:
            self._make_user()
            self._start_sshd()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _make_user(self) -> None:
        self.base.chmod(0o755)  # the user reaches its home, the data and the venv through it
        _run([which("useradd"), "--system", "--create-home", "--home-dir", str(self.home), "--shell", "/bin/bash",
              "--password", "*", self.user])  # fmt: skip  # "*": no password, yet not a locked account for sshd
        self.uid = int(_run(["id", "-u", self.user]).stdout)
        self.ray_tmpdir.mkdir()
        shutil.chown(self.ray_tmpdir, self.user, self.user)
        # This machine's Ray for this user lives under its own temp dir (root's /tmp/ray is another user's), so that
        # `ray start`, `ray stop` and `--address auto` in its login shells all look there.
        with open(self.home / ".bashrc", "a") as f:
            f.write(f"\nexport RAY_TMPDIR={self.ray_tmpdir}\n")

    def _start_sshd(self) -> None:
        self.ssh_dir.mkdir(mode=0o755)
        self.key.parent.mkdir(mode=0o700)
        host_key = self.ssh_dir / "host_ed25519"
        _run(["ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-f", str(host_key)])
        _run(["ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-C", f"{self.user}@pico-test", "-f", str(self.key)])
        authorized = self.ssh_dir / "authorized_keys"
        authorized.write_text(self.key.with_suffix(".pub").read_text())
        authorized.chmod(0o644)
        config = self.ssh_dir / "sshd_config"
        config.write_text(
            f"ListenAddress 127.0.0.1\nPort {SSH_PORT}\nHostKey {host_key}\nAuthorizedKeysFile {authorized}\n"
            f"PidFile {self.ssh_dir / 'sshd.pid'}\nAllowUsers {self.user}\nPermitRootLogin no\n"
            "PasswordAuthentication no\nKbdInteractiveAuthentication no\nPubkeyAuthentication yes\nUsePAM no\n"
            "StrictModes no\nX11Forwarding no\nPrintMotd no\nMaxSessions 64\nMaxStartups 64:30:128\n"
        )
        run_sshd = Path("/run/sshd")  # sshd's privilege separation folder
        if not run_sshd.exists():
            run_sshd.mkdir(mode=0o755)
            self._made_run_sshd = True
        sshd = which("sshd")
        _run([sshd, "-t", "-f", str(config)])
        self._sshd_log = open(self.ssh_dir / "sshd.log", "w")  # noqa: SIM115 - closed in close()
        cmd = [sshd, "-D", "-e", "-f", str(config)]
        self.sshd = subprocess.Popen(cmd, stdout=self._sshd_log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 30
        while not port_taken(SSH_PORT):
            if self.sshd.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"sshd did not start: {(self.ssh_dir / 'sshd.log').read_text()[-2000:]}")
            time.sleep(0.2)
        self.ssh("true")

    # ------------------------------------------------------------------------------------------ use

    def ssh(self, command: str, timeout: float = 60) -> subprocess.CompletedProcess:
        opts = ["-o", "StrictHostKeyChecking=no", "-o", "UserKnownHostsFile=/dev/null", "-o", "IdentitiesOnly=yes"]
        cmd = ["ssh", "-i", str(self.key), *opts, "-o", "BatchMode=yes", f"{self.user}@127.0.0.1", command]
        return _run(cmd, timeout=timeout)

    def as_user(self, command: str, timeout: float = 300) -> subprocess.CompletedProcess:
        """``command`` in the user's login shell, as the launcher runs its commands (``bash --login -i``, after
        ~/.bashrc), without SSH."""
        env = {"PATH": "/usr/local/bin:/usr/bin:/bin", "HOME": str(self.home), "USER": self.user,
               "LOGNAME": self.user, "SHELL": "/bin/bash", "LANG": "C.UTF-8"}  # fmt: skip
        cmd = [which("runuser"), "-u", self.user, "--", "bash", "--login", "-c", "-i", f"source ~/.bashrc; {command}"]
        return subprocess.run(
            cmd, cwd=self.home, env=env, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL
        )

    def can_run(self, path: str | Path) -> bool:
        """Whether the user can execute ``path`` (every folder above it included)."""
        return (
            subprocess.run([which("runuser"), "-u", self.user, "--", "test", "-x", str(path)], timeout=30).returncode
            == 0
        )

    def venv_view(self, venv: Path) -> Path:
        """The existing ``venv`` as this user can run it: a venv folder (``base/venv``, world-readable) whose
        site-packages is ``venv``'s (a link), whose ``python`` is ``venv``'s base interpreter where the user can
        run it, else this machine's own Python of the same minor version (a venv made from a Python under /root,
        pyenv's say, is not runnable by another user), and whose console scripts (ray, pip, mlflow, ...) are
        ``venv``'s with their ``#!`` line pointing at it. Nothing is installed."""
        import sys

        minor = f"python{sys.version_info.major}.{sys.version_info.minor}"
        candidates = [Path(sys._base_executable), Path("/usr/bin") / minor, Path("/usr/local/bin") / minor]
        interpreter = next((c for c in candidates if c.is_file() and self.can_run(c)), None)
        if interpreter is None:
            raise RuntimeError(f"no {minor} this user can run: tried {', '.join(map(str, candidates))}")
        view = self.base / "venv"
        (view / "bin").mkdir(parents=True)
        (view / "lib").mkdir()
        (view / "lib" / minor).mkdir()
        (view / "lib" / minor / "site-packages").symlink_to(venv / "lib" / minor / "site-packages")
        version = _run([str(interpreter), "-c", "import platform; print(platform.python_version())"]).stdout.strip()
        (view / "pyvenv.cfg").write_text(
            f"home = {interpreter.parent}\ninclude-system-site-packages = false\nversion = {version}\n"
        )
        for name in ("python", "python3", minor):
            (view / "bin" / name).symlink_to(interpreter)
        for script in (venv / "bin").iterdir():
            if script.name in ("python", "python3", minor) or not script.is_file():
                continue
            head = script.read_bytes()[:200]
            if head.startswith(b"#!" + str(venv).encode()):
                text = script.read_bytes().split(b"\n", 1)
                (view / "bin" / script.name).write_bytes(
                    b"#!" + str(view / "bin" / "python").encode() + b"\n" + text[1]
                )
                (view / "bin" / script.name).chmod(0o755)
        self.interpreter = interpreter
        return view

    def launcher_env(self, launcher_home: Path) -> dict[str, str]:
        """The environment `ray up` / `ray submit` / `ray down` run in here: a home of their own (its
        ~/.ray/auth_token is the cluster's token) and temp dirs of their own (the local provider's cluster state and
        the launcher's config cache go there, not into /tmp/ray)."""
        tmp = self.base / "lt"
        tmp.mkdir(exist_ok=True)
        drop = ("RAY_ADDRESS", "RAY_AUTH_MODE", "RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH", "MLFLOW_TRACKING_URI")
        env = {k: v for k, v in os.environ.items() if k not in drop}
        return {**env, "HOME": str(launcher_home), "RAY_TMPDIR": str(tmp), "TMPDIR": str(tmp),
                "RAY_USAGE_STATS_ENABLED": "0"}  # fmt: skip

    def cluster_file(self, committed: Path, out: Path, venv: Path, install: list[str]) -> tuple[Path, list[str]]:
        """A copy of the committed on-prem cluster file for this machine: head_ip 127.0.0.1 and no workers, this
        node's user and key, its own cluster name, the ``install`` setup commands (the venv and its pip installs)
        replaced by a link of the existing ``venv`` (its `venv_view`) as ~/pico-venv, and free ports for the head's
        Ray instead of Ray's defaults. Everything else is the committed file's.
        Returns the file and what was changed (one line each)."""
        cfg = yaml.safe_load(committed.read_text())
        changes = []
        cfg["cluster_name"] = self.cluster_name = f"pico-onprem-{self.user}"
        cfg["provider"].update(head_ip="127.0.0.1", worker_ips=[])
        cfg["auth"] = {"ssh_user": self.user, "ssh_private_key": str(self.key)}
        setup = cfg["setup_commands"]
        at = next(i for i in range(len(setup)) if setup[i : i + len(install)] == install)
        view = self.venv_view(venv)
        setup[at : at + len(install)] = [f"ln -sfn {view} ~/pico-venv"]
        changes.append(f"setup_commands: {install} -> ln -sfn {view} ~/pico-venv ({venv} on {self.interpreter})")
        # Other Rays on this machine (a benchmark's, other tests') hold or take Ray's default ports at any time: the
        # head's listening ports are free ones here.
        head, workers = cfg["head_start_ray_commands"], cfg["worker_start_ray_commands"]
        (i,) = [k for k, c in enumerate(head) if "ray start --head" in c]
        extra = []
        for flag, port in HEAD_PORTS.items():
            new = free_port()
            if f"--{flag}={port}" in head[i]:
                head[i] = head[i].replace(f"--{flag}={port}", f"--{flag}={new}")
                if flag == "port":
                    cfg["worker_start_ray_commands"] = [c.replace(f":{port}", f":{new}") for c in workers]
            else:
                extra.append(f"--{flag}={new}")
            changes.append(f"--{flag}={new} instead of {port}")
        head[i] = f"{head[i]} {' '.join(extra)}"
        out.write_text(yaml.safe_dump(cfg, sort_keys=False, width=10_000))
        return out, changes

    def user_processes(self) -> list[psutil.Process]:
        procs = []
        for p in psutil.process_iter(["uids"]):
            with contextlib.suppress(psutil.Error):
                if p.info["uids"] is not None and p.info["uids"].real == self.uid:
                    procs.append(p)
        return procs

    def wait_for_no_user_processes(self, timeout_s: float = 60) -> list[str]:
        """The user's processes still running after ``timeout_s`` (their command lines)."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = []
            for p in self.user_processes():
                with contextlib.suppress(psutil.Error):
                    left.append(f"{p.pid} {' '.join(p.cmdline())[:200]}")
            if not left or time.monotonic() > deadline:
                return left
            time.sleep(1)

    def sshd_processes(self) -> list[psutil.Process]:
        """The test's sshd and the session processes under it."""
        if self.sshd is None:
            return []
        try:
            root = psutil.Process(self.sshd.pid)
            return [root, *root.children(recursive=True)]
        except psutil.NoSuchProcess:
            return []

    def launcher_ssh_processes(self) -> list[psutil.Process]:
        """This machine's ssh clients (the launcher's control masters included) that use this node's key."""
        procs = []
        for p in psutil.process_iter(["cmdline"]):
            with contextlib.suppress(psutil.Error):
                cmdline = p.info["cmdline"] or []
                if cmdline and Path(cmdline[0]).name in ("ssh", "rsync") and str(self.key) in " ".join(cmdline):
                    procs.append(p)
        return procs

    # ------------------------------------------------------------------------------------------ tear down

    def control_dir(self, cluster_name: str) -> Path:
        """Where the launcher keeps its SSH control sockets for ``cluster_name`` (Ray's SSHCommandRunner)."""
        from ray.autoscaler._private.command_runner import HASH_MAX_LENGTH

        user = hashlib.sha256(getpass.getuser().encode()).hexdigest()[:HASH_MAX_LENGTH]
        cluster = hashlib.sha256(cluster_name.encode()).hexdigest()[:HASH_MAX_LENGTH]
        return Path(f"/tmp/ray_ssh_{user}") / cluster

    def close_control_connections(self, cluster_name: str) -> None:
        folder = self.control_dir(cluster_name)
        if folder.is_dir():
            for sock in folder.iterdir():
                subprocess.run(["ssh", "-o", f"ControlPath={sock}", "-O", "exit", "placeholder"],
                               capture_output=True, timeout=30)  # fmt: skip
            shutil.rmtree(folder, ignore_errors=True)
            with contextlib.suppress(OSError):
                folder.parent.rmdir()  # only when no other cluster's sockets are there

    def close(self) -> None:
        """Stop what is left (recorded in ``leftovers``), then remove the user, the sshd and /run/sshd."""
        if self.cluster_name is not None:
            self.close_control_connections(self.cluster_name)
        for proc in self.launcher_ssh_processes():
            self.leftovers.append(f"launcher ssh {proc.pid}")
            _stop([proc])
        if self.uid is not None:
            left = self.user_processes()
            self.leftovers += [f"user process {p.pid}" for p in left]
            _stop(left)
        if self.sshd is not None:
            procs = self.sshd_processes()
            _stop(procs)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.sshd.wait(timeout=10)
            self._sshd_log.close()
        if self._made_run_sshd:
            shutil.rmtree("/run/sshd", ignore_errors=True)
            self._made_run_sshd = False
        if self.uid is not None:
            subprocess.run([which("userdel"), "--remove", "--force", self.user], capture_output=True, timeout=60)
            subprocess.run(
                [which("groupdel") or "groupdel", self.user], capture_output=True, timeout=60
            )  # when userdel left it


def _stop(procs: list[psutil.Process], timeout_s: float = 15) -> None:
    for p in procs:
        with contextlib.suppress(psutil.Error):
            p.terminate()
    _, alive = psutil.wait_procs(procs, timeout=timeout_s)
    for p in alive:
        with contextlib.suppress(psutil.Error):
            p.kill()
    psutil.wait_procs(alive, timeout=5)
