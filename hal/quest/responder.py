"""A console-side stand-in for the session engine: answers every sample it reads with a feedback
(samples superseded before it read them are answered by the server itself).

Used by ``armimic headset serve --answer`` (check a headset without a session) and the link
benchmark. The robot stays at ``q`` [rad]; Y starts and X ends a "recording" (only the flag
shown in the headset; nothing is recorded), as the paper's controller mapping says.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import numpy as np

from hal.quest.server import HeadsetServer
from hal.types import Feedback, RecordingState

Q_HOME = (0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0)


class Responder:
    """Thread reading each new sample from ``server`` and sending one feedback for it."""

    def __init__(self, server: HeadsetServer, q: Sequence[float] = Q_HOME) -> None:
        self.server = server
        self.q = np.asarray(q, dtype=np.float64)
        self.recording = False
        self.answered = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="headset-responder", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)

    def _run(self) -> None:
        while not self._stop.is_set() and self.server.running:
            sample = self.server.read_next(0.1)
            if sample is None:
                continue
            if sample.controller.y:
                self.recording = True
            elif sample.controller.x:
                self.recording = False
            recording = RecordingState.RECORDING if self.recording else RecordingState.IDLE
            self.server.send_feedback(Feedback(q=self.q, solution_index=0, n_solutions=1,
                                               recording=recording))  # fmt: skip
            self.answered += 1
