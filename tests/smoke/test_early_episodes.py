"""``train(..., episode_report_interval_s=...)``: episodes reported as they end, before their iteration's
Metrics event, each in exactly one event, with training itself unchanged."""

from core import EpisodesEnded, Metrics, RunFinished, train


def _without_time(values):
    return {k: v for k, v in values.items() if not k.startswith("time/")}


def _iterations(events):
    """Per iteration: (its Metrics values, every episode of the iteration in event order, its early events)."""
    result, early = [], []
    for event in events:
        if isinstance(event, EpisodesEnded):
            early.append(event)
        elif isinstance(event, Metrics):
            episodes = [e for report in early for e in report.episodes] + list(event.episodes)
            result.append((event.env_steps, _without_time(event.values), episodes, early))
            early = []
    return result


def test_early_reports_split_the_same_episodes_and_change_no_number(make_tiny_config):
    config = make_tiny_config(total_steps=256, ppo={"num_envs": 2})
    plain = list(train(config))
    every_ending = list(train(config, episode_report_interval_s=0.0))

    assert not any(isinstance(e, EpisodesEnded) for e in plain)
    assert isinstance(every_ending[0], EpisodesEnded)  # the run's first event: its first episode(s)
    assert every_ending[0].iteration == 1
    baseline, reported = _iterations(plain), _iterations(every_ending)
    assert len(baseline) == len(reported) == 2
    for (steps, values, episodes, _), (steps2, values2, episodes2, early) in zip(
        baseline, reported, strict=True
    ):
        assert (steps2, values2, episodes2) == (steps, values, episodes)
        # Interval 0: one report per env step where episodes ended, each at that step, all before Metrics.
        ended_at = sorted({e.env_steps for e in episodes})
        assert [report.env_steps for report in early] == ended_at
        for report in early:
            assert report.episodes and all(e.env_steps == report.env_steps for e in report.episodes)
    assert sum(len(e.episodes) for e in every_ending if isinstance(e, Metrics)) == 0
    assert isinstance(plain[-1], RunFinished) and isinstance(every_ending[-1], RunFinished)
    assert _without_time(plain[-1].summary) == _without_time(every_ending[-1].summary)


def test_a_long_interval_reports_only_the_runs_first_episodes_early(make_tiny_config):
    config = make_tiny_config(total_steps=256)
    events = list(train(config, episode_report_interval_s=3600.0))
    early = [e for e in events if isinstance(e, EpisodesEnded)]
    metrics = [e for e in events if isinstance(e, Metrics)]
    assert len(early) == 1 and events[0] is early[0]
    first_episode_steps = min(e.env_steps for event in [*early, *metrics] for e in event.episodes)
    assert early[0].env_steps == first_episode_steps
    # The rest came with their iterations, and the first iteration's values still count every episode.
    assert metrics[0].values["rollout/episodes"] == len(early[0].episodes) + len(
        metrics[0].episodes
    )
