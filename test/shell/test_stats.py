"""Step statistics and the diagnostic status (shell.stats), without rclpy."""
import pytest

from terrain_deform.shell.stats import ERROR, OK, WARN, StepStats, diagnose


def test_medians_and_the_overhead_around_the_core():
    stats = StepStats(history=4)
    for core, total in ((1.0, 1.5), (2.0, 2.5), (3.0, 4.0), (4.0, 5.0), (5.0, 7.0)):
        stats.add_step(core, total)
    summary = stats.summary(real_time_factor=0.98, overruns=2)
    assert summary["step_time_median_ms"] == pytest.approx(3.5)  # the last four steps
    assert summary["ros_overhead_median_ms"] == pytest.approx(1.0)
    assert summary["overruns"] == 2 and summary["real_time_factor"] == 0.98
    stats.reset()
    assert stats.summary(1.0, 0)["step_time_median_ms"] == 0.0


@pytest.mark.parametrize("errors, overruns, rtf, level", [(0, 0, 0.5, OK), (0, 3, 0.9, WARN), (0, 3, 0.99, OK),
                                                          (1, 0, 1.0, ERROR)])
def test_failed_steps_are_an_error_and_overruns_behind_real_time_a_warning(errors, overruns, rtf, level):
    stats = StepStats(10)
    stats.add_step(4.0, 5.0)
    diagnosis = diagnose(stats.summary(rtf, overruns), {"step_errors": errors}, {"tf_input": "none"},
                         {"rejected": {"wrong_frame": 2}}, bodies=4)
    assert diagnosis.level == level
    assert diagnosis.values["step_time_per_body_ms"] == "1.000"
    assert diagnosis.values["rejected.wrong_frame"] == "2" and diagnosis.values["tf_input"] == "none"
    assert diagnosis.values["overruns"] == str(overruns) and diagnosis.values["step_errors"] == str(errors)
