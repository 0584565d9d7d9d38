"""terrain_node (or terrain_lifecycle_node) as a process, started as a user starts it, and the spin
loop of a client talking to it: what the process tests, the demos and the soak share. No rclpy
import here: spin_until takes any executor."""
from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from typing import IO


def spin_until(executor, condition: Callable[[], bool], timeout_s: float, step_s: float = 0.005) -> bool:
    """Spin an executor until condition() holds or timeout_s of wall time passes; whether it holds."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return bool(condition())
        executor.spin_once(timeout_sec=step_s)
    return True


def read_until(proc: subprocess.Popen, text: str, timeout_s: float = 240.0) -> list[str]:
    """Lines of a text-piped process's output up to the first that holds `text`, the end of its
    output or timeout_s (240 s: a fresh install compiles the kernels before its first line)."""
    deadline = time.monotonic() + timeout_s
    lines: list[str] = []
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            break
        lines.append(line)
        if text in line:
            break
    return lines


def console_script(name: str = "terrain_node") -> pathlib.Path:
    """The installed console script beside this interpreter (make setup installs them)."""
    return pathlib.Path(sys.executable).with_name(name)


class NodeProcess:
    """The console script `program` with `args` (after --ros-args), on a DDS domain of its own when
    given. output: "discard", "pipe" (text, read it from .proc.stdout or stop()'s return) or a
    path the log goes to. A context manager: leaving it stops the node with SIGINT."""

    def __init__(self, args: list[str], program: str = "terrain_node", domain_id: int | None = None,
                 output: str | os.PathLike = "discard", cwd=None):
        env = dict(os.environ)
        if domain_id is not None:
            env["ROS_DOMAIN_ID"] = str(domain_id)
        self._log: IO[str] | None = None
        stdout: int | IO[str]
        if output == "discard":
            stdout = subprocess.DEVNULL
        elif output == "pipe":
            stdout = subprocess.PIPE
        else:
            self._log = open(output, "w")
            stdout = self._log
        self.proc = subprocess.Popen([str(console_script(program)), "--ros-args", *map(str, args)], env=env,
                                     stdout=stdout, stderr=subprocess.STDOUT, text=True, cwd=cwd)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def read_until(self, text: str, timeout_s: float = 240.0) -> list[str]:
        """Its output ("pipe") up to the first line that holds `text` (module read_until)."""
        return read_until(self.proc, text, timeout_s)

    def stop(self, timeout_s: float = 20.0, sig: int = signal.SIGINT) -> tuple[int, str]:
        """Signal the node (SIGINT: a clean stop) and wait; its exit code and what it printed
        ("pipe" only). Killed when it outlives the timeout."""
        if self.alive():
            self.proc.send_signal(sig)
        try:
            out, _ = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        if self._log is not None:
            self._log.close()
        return self.proc.returncode, out or ""

    def __enter__(self) -> NodeProcess:
        return self

    def __exit__(self, *exc) -> None:
        if self.proc.returncode is None:
            self.stop()
