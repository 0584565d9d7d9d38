"""The node's step grid on its clock (wall time, or /clock with use_sim_time), without rclpy.

Steps fall at origin + k dt; a step is due once the clock has passed it, so the simulation tracks
the clock instead of drifting with timer jitter. One call takes at most max_catch_up steps; the
older ones are overruns, counted and dropped, never queued. The grid starts at the first clock
reading (with use_sim_time rclpy reads 0 until the first /clock: no grid yet) and again after a
restart or a clock that jumps back.
"""
from __future__ import annotations

from collections import deque


class StepClock:
    def __init__(self, dt: float, max_catch_up: int, rtf_window_steps: int):
        self.dt = dt
        self.max_catch_up = max_catch_up
        self.overruns = 0  # steps dropped behind the clock, since construction
        self._window: deque[tuple[float, float]] = deque(maxlen=rtf_window_steps)
        self.restart()

    def restart(self) -> None:
        """A new grid from the next clock reading (a pause is not caught up afterwards)."""
        self._origin: float | None = None
        self._taken = 0
        self._window.clear()

    def due(self, now: float) -> list[float]:
        """The end times of the steps due at clock time now, oldest first; each one the caller
        takes is taken(). Empty before the first clock."""
        if now <= 0.0:
            return []
        dt = self.dt
        if self._origin is None or now < self._origin:  # start, restart or a clock jump back
            self._origin = now - dt
            self._taken = 0
        due = int((now - self._origin) / dt + 1e-6) - self._taken
        if due <= 0:
            return []
        if due > self.max_catch_up:
            self.overruns += due - self.max_catch_up
            self._taken += due - self.max_catch_up
            due = self.max_catch_up
        return [self._origin + (self._taken + 1 + k) * dt for k in range(due)]

    def taken(self) -> None:
        self._taken += 1

    def sample(self, now: float, sim_time: float) -> None:
        """After the due steps: the real-time factor's window (exact to a step over it)."""
        self._window.append((now, sim_time))

    @property
    def real_time_factor(self) -> float:
        """Simulated over clock time across the window; 0 until two samples."""
        if len(self._window) < 2:
            return 0.0
        (w0, s0), (w1, s1) = self._window[0], self._window[-1]
        return (s1 - s0) / (w1 - w0) if w1 > w0 else 0.0
