"""Child processes the console launches (training, processing) and the lines they print.

A thread cannot be cancelled, a process can: training runs as ``armimic train ... --json`` in a
child process; each JSON progress line it prints becomes a :class:`TrainingProgress`.

Collecting while a training run works on the same machine is the normal case in a lab, so these
children run niced (``JOB_NICENESS``) and training uses one core fewer than the machine has
(``training_threads``): the live loop and the headset link keep a core and win every contest
for the CPU.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from console.models import TrainingProgress

#: Niceness added to the console's child processes (0 normal, 19 lowest priority).
JOB_NICENESS = 10


def training_threads(cores: int | None = None) -> int:
    """Torch CPU threads for a training child: all cores but one (at least one)."""
    return max(1, (cores if cores is not None else os.cpu_count() or 1) - 1)


def parse_progress(line: str) -> TrainingProgress | None:
    """A progress record from one JSON line (``{"step", "total_steps"|"steps", "loss", ...}``).

    Lines that are not JSON objects with a ``step`` are not progress (logs, the final summary).
    """
    try:
        rec = json.loads(line)
    except ValueError:
        return None
    if not isinstance(rec, dict) or "step" not in rec:
        return None
    total = rec.get("total_steps", rec.get("steps", rec.get("total", 0)))
    loss = rec.get("loss")
    return TrainingProgress(
        step=int(rec["step"]),
        total_steps=int(total or 0),
        loss=None if loss is None else float(loss),
        eta_s=None if rec.get("eta_s") is None else float(rec["eta_s"]),
        lr=None if rec.get("lr") is None else float(rec["lr"]),
    )


@dataclass
class ChildJob:
    """A running ``armimic`` subcommand: iterate its stdout lines, cancel it, read its stderr.
    niceness: added to the child's scheduling priority (see the module docstring)."""

    argv: Sequence[str]
    cwd: Path | None = None
    env: dict[str, str] | None = None
    niceness: int = JOB_NICENESS
    process: subprocess.Popen[str] | None = field(default=None, init=False)
    _stderr: tempfile._TemporaryFileWrapper[str] | None = field(default=None, init=False)
    stderr_tail: list[str] = field(default_factory=list, init=False)

    def start(self) -> None:
        env = {**os.environ, **(self.env or {}), "PYTHONUNBUFFERED": "1"}
        # stderr goes to a file: a pipe nobody reads fills up and stalls a chatty child
        self._stderr = tempfile.NamedTemporaryFile(  # noqa: SIM115 (lives as long as the child)
            "w+", prefix="armimic-job-", suffix=".log"
        )
        self.process = subprocess.Popen(
            list(self.argv),
            cwd=self.cwd,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
            bufsize=1,
            start_new_session=True,
        )
        # right after exec, before the child starts its threads (they inherit the priority)
        os.setpriority(os.PRIO_PROCESS, self.process.pid, self.niceness)

    def lines(self) -> Iterator[str]:
        """Stdout lines until the process closes it (blocking: call from a worker thread)."""
        assert self.process is not None and self.process.stdout is not None
        for line in self.process.stdout:
            yield line.rstrip("\n")

    def wait(self) -> int:
        """Exit status; keeps the last stderr lines for the error message."""
        assert self.process is not None
        rc = self.process.wait()
        if self._stderr is not None:
            self._stderr.seek(0)
            self.stderr_tail = self._stderr.read().strip().splitlines()[-5:]
            self._stderr.close()
        return rc

    def cancel(self) -> None:
        """SIGTERM the whole process group (training may have its own children)."""
        if self.process is not None and self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGTERM)

    @property
    def running(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def failure(self, rc: int) -> str:
        cause = self.stderr_tail[-1] if self.stderr_tail else "no error output"
        return f"exit status {rc}: {cause}"
