"""Step-time statistics and the node's /diagnostics values, without rclpy."""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

OK, WARN, ERROR = 0, 1, 2  # diagnostic_msgs/DiagnosticStatus levels


class StepStats:
    """The last `history` steps' times in the core and in the ROS shell around it (ms), and the
    first full HeightMaps' build-and-publish times."""

    def __init__(self, history: int):
        self.history = history
        self.core_ms: deque[float] = deque(maxlen=history)
        self.ros_ms: deque[float] = deque(maxlen=history)
        self.heightmap_publish_ms: list[float] = []

    def add_step(self, core_ms: float, total_ms: float) -> None:
        self.core_ms.append(core_ms)
        self.ros_ms.append(total_ms - core_ms)

    def add_heightmap(self, ms: float) -> None:
        if len(self.heightmap_publish_ms) < self.history:
            self.heightmap_publish_ms.append(ms)

    def reset(self) -> None:
        """Forget the step times so far."""
        self.core_ms.clear()
        self.ros_ms.clear()

    def summary(self, real_time_factor: float, overruns: int) -> dict:
        core = np.asarray(self.core_ms, dtype=np.float64)
        shell = np.asarray(self.ros_ms, dtype=np.float64)
        steps = core if len(core) else np.zeros(1)
        ros = shell if len(shell) else np.zeros(1)
        return {"step_time_median_ms": float(np.median(steps)), "step_time_p90_ms": float(np.percentile(steps, 90)),
                "ros_overhead_median_ms": float(np.median(ros)), "real_time_factor": real_time_factor,
                "overruns": overruns, "core_ms": core, "ros_ms": shell,
                "heightmap_publish_ms": np.asarray(self.heightmap_publish_ms, dtype=np.float64)}


@dataclass
class Diagnosis:
    level: int  # OK, WARN or ERROR
    message: str
    values: dict[str, str]


def diagnose(stats: dict, counts: dict[str, int], detail: dict[str, str], groups: dict[str, dict[str, int]],
             bodies: int) -> Diagnosis:
    """The simulation's diagnostic status: stats (StepStats.summary), counts (whole numbers, in
    the order they are reported), detail (text values), groups (prefix -> counts by key, such as
    rejected.<reason>). Failed steps are an error; overruns while behind real time a warning."""
    rtf = stats["real_time_factor"]
    values = {
        "step_time_median_ms": f"{stats['step_time_median_ms']:.3f}",
        "step_time_p90_ms": f"{stats['step_time_p90_ms']:.3f}",
        "ros_overhead_median_ms": f"{stats['ros_overhead_median_ms']:.3f}",
        "bodies": str(bodies),
        "step_time_per_body_ms": f"{stats['step_time_median_ms'] / max(bodies, 1):.3f}",
        "real_time_factor": f"{rtf:.3f}",
        "overruns": str(stats["overruns"]),
    }
    values.update({key: str(count) for key, count in counts.items()})
    values.update(detail)
    for prefix, group in groups.items():
        values.update({f"{prefix}.{key}": str(count) for key, count in sorted(group.items())})
    if counts.get("step_errors", 0):
        return Diagnosis(ERROR, "steps failed (see the log)", values)
    if stats["overruns"] and rtf < 0.95:
        return Diagnosis(WARN, "behind real time", values)
    return Diagnosis(OK, "running", values)
