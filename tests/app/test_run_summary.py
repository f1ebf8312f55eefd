"""The run summary's arithmetic (app.run_summary), on hand-computed values: no store, no service."""

from __future__ import annotations

import math

import pytest

import core
from app.run_summary import (
    broken_helpers,
    eta_seconds,
    finite_values,
    helper_nonfinite_fractions,
    planned_steps,
    summary_after_finish,
    summary_after_metrics,
    summary_after_resume,
)

NONFINITE = core.HELPER_NONFINITE_KEY


def metrics(env_steps: int, values: dict[str, float], episodes: int = 0) -> core.Metrics:
    return core.Metrics(
        iteration=env_steps // 64,
        env_steps=env_steps,
        values=values,
        episodes=tuple(
            core.Episode(env_steps=env_steps, episode_return=10.0, length=10)
            for _ in range(episodes)
        ),
    )


def test_an_empty_batch_changes_nothing_and_leaves_its_input_alone():
    summary = {"latest_return": 3.0, "episodes": 5, "helper_nonfinite": {"a": 2}}
    after = summary_after_metrics(summary, [])
    assert after == summary and after is not summary
    assert summary_after_metrics({}, []) == {}  # not even an episode count


def test_one_event_sets_the_latest_values_and_counts_its_episodes():
    event = metrics(
        128,
        {
            "rollout/episode_return": 21.5,
            "time/steps_per_second": 640.0,
            "time/elapsed_seconds": 0.2,
            "train/value_loss": 0.7,  # not summarised
        },
        episodes=3,
    )
    assert summary_after_metrics({}, [event]) == {
        "episodes": 3,
        "latest_return": 21.5,
        "steps_per_second": 640.0,
        "elapsed_seconds": 0.2,
    }


def test_a_batch_takes_each_latest_value_from_the_last_event_that_has_it():
    summary = {"latest_return": 1.0, "episodes": 4, "steps_per_second": 100.0}
    batch = [
        metrics(64, {"rollout/episode_return": 2.0, "time/steps_per_second": 200.0}, episodes=1),
        metrics(128, {"rollout/episode_return": 3.0}, episodes=2),
        metrics(192, {"train/value_loss": 0.1}),  # no return and no speed: both stay
    ]
    after = summary_after_metrics(summary, batch)
    assert after == {"latest_return": 3.0, "episodes": 7, "steps_per_second": 200.0}
    assert summary == {"latest_return": 1.0, "episodes": 4, "steps_per_second": 100.0}


def test_a_batch_without_a_return_or_an_episode_keeps_the_latest_return():
    summary = {"latest_return": 42.0, "episodes": 9, "elapsed_seconds": 3.0}
    after = summary_after_metrics(summary, [metrics(64, {"train/value_loss": 0.5})])
    assert after == {"latest_return": 42.0, "episodes": 9, "elapsed_seconds": 3.0}


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_values_are_ignored(bad):
    summary = {"latest_return": 5.0, "steps_per_second": 50.0, "helper_nonfinite": {"a": 1}}
    event = metrics(
        64,
        {
            "rollout/episode_return": bad,
            "time/steps_per_second": bad,
            f"{NONFINITE}/a": bad,
            "time/elapsed_seconds": 1.5,
        },
    )
    assert summary_after_metrics(summary, [event]) == {
        "latest_return": 5.0,
        "steps_per_second": 50.0,
        "helper_nonfinite": {"a": 1},
        "episodes": 0,
        "elapsed_seconds": 1.5,
    }
    assert finite_values({"x": bad, "y": 2}) == {"y": 2.0}
    assert isinstance(finite_values({"y": 2})["y"], float)


def test_helper_nonfinite_counts_add_up_across_events_and_are_truncated_as_they_are_added():
    summary = {"helper_nonfinite": {"a": 3}}
    batch = [
        metrics(64, {f"{NONFINITE}/a": 2.0, f"{NONFINITE}/b": 1.5}),
        metrics(128, {f"{NONFINITE}/a": 4.0, f"{NONFINITE}/b": 1.5}),
    ]
    # a: 3 + 2 + 4; b: int(0 + 1.5) = 1, then int(1 + 1.5) = 2.
    assert summary_after_metrics(summary, batch)["helper_nonfinite"] == {"a": 9, "b": 2}
    assert summary == {"helper_nonfinite": {"a": 3}}
    assert "helper_nonfinite" not in summary_after_metrics({}, [metrics(64, {"x": 1.0})])


def test_a_finish_sets_the_final_return_speed_and_time():
    summary = {"latest_return": 8.0, "episodes": 12, "steps_per_second": 99.0}
    final = {
        "rollout/episode_return": 9.5,
        "time/steps_per_second": 512.0,
        "time/elapsed_seconds": 4.0,
    }
    assert summary_after_finish(summary, final) == {
        "latest_return": 8.0,
        "episodes": 12,
        "steps_per_second": 512.0,
        "final_return": 9.5,
        "elapsed_seconds": 4.0,
    }
    assert summary["steps_per_second"] == 99.0


def test_a_finish_without_a_finite_return_or_a_speed_records_none_and_zeros():
    assert summary_after_finish({}, {"rollout/episode_return": math.nan}) == {
        "steps_per_second": 0.0,
        "elapsed_seconds": 0.0,
    }
    assert summary_after_finish({"final_return": 1.0}, {}) == {
        "final_return": 1.0,
        "steps_per_second": 0.0,
        "elapsed_seconds": 0.0,
    }


def test_a_resume_keeps_what_was_recorded_up_to_its_checkpoint():
    summary = {
        "final_return": 30.0,
        "latest_return": 29.0,
        "episodes": 40,
        "steps_per_second": 300.0,
        "helper_nonfinite": {"a": 7},
    }
    assert summary_after_resume(summary, episodes=25, latest_return=18.0) == {
        "steps_per_second": 300.0,
        "helper_nonfinite": {"a": 7},
        "episodes": 25,
        "latest_return": 18.0,
    }
    assert summary_after_resume(summary, episodes=0, latest_return=None) == {
        "steps_per_second": 300.0,
        "helper_nonfinite": {"a": 7},
        "episodes": 0,
    }
    assert summary["episodes"] == 40


def test_nonfinite_fractions_are_of_the_env_steps_and_at_most_one():
    assert helper_nonfinite_fractions({"a": 10, "b": 0, "c": 5000}, 1000) == {
        "a": 0.01,
        "b": 0.0,
        "c": 1.0,
    }
    assert helper_nonfinite_fractions({"a": 10}, 0) == {}


def test_a_helper_is_broken_only_past_the_warning_fraction():
    at = core.HELPER_WARNING_FRACTION
    fractions = {"at": at, "past": at + 1e-9, "none": 0.0, "always": 1.0}
    assert broken_helpers(fractions) == ["past", "always"]


def test_planned_steps_round_up_to_whole_rollouts():
    assert planned_steps(1000, num_envs=4, num_steps=64) == 1024
    assert planned_steps(1024, num_envs=4, num_steps=64) == 1024
    assert planned_steps(1, num_envs=1, num_steps=128) == 128


def test_eta_is_the_steps_left_at_the_current_speed_while_running():
    def eta(*, running=True, env_steps=256, speed=128.0):
        return eta_seconds(
            running=running, env_steps=env_steps, target_steps=1024, steps_per_second=speed
        )

    assert eta() == 6.0  # (1024 - 256) / 128
    assert eta(env_steps=2048, speed=1.0) == 0.0  # past the target: never negative
    assert eta(running=False) is None
    assert eta(env_steps=0) is None  # before the first iteration
    assert eta(speed=None) is None
    assert eta(speed=0.0) is None
