"""A Python client for the RewardLab service: every resource of the REST API, typed with its own schemas.

    from app.client import Client

    with Client() as lab:  # http://127.0.0.1:8000, or $REWARDLAB_URL; the token from $REWARDLAB_TOKEN
        run = lab.create_run("CartPole-v1", "implicit", helpers={"upright": "-0.1 * (abs(theta) < 0.05)"},
                             total_steps=50_000)
        run = lab.wait(run.id)                                  # follows the run's event stream
        returns = lab.metrics(run.id)["episode/return"]         # numpy steps and values
        for helper in lab.helper_weights(run.id).helpers:
            print(helper.name, helper.verdict.verdict, helper.verdict.weight)

Synchronous, on httpx. Responses are the service's Pydantic models (``app.schemas``); metrics come as numpy
arrays. Refusals raise :class:`ApiError` with the service's ``detail``: a 422's items keep their ``loc`` and,
for an expression, its character ``position``.
"""

from __future__ import annotations

import json
import os
import time
import typing
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, TypeVar

import httpx
import numpy as np
from pydantic import BaseModel

from app.db.models import ACTIVE_STATUSES, TERMINAL_STATUSES
from app.schemas import (
    CheckpointsPublic,
    EnvSamplesPublic,
    EnvsPublic,
    HelperRewardValidation,
    HelperRewardValues,
    HelperWeightsPublic,
    MethodsPublic,
    RunPublic,
    RunsPublic,
    SweepCreate,
    SweepPublic,
    SweepsPublic,
    TransitionSample,
)

ENDED_STATUSES = frozenset(TERMINAL_STATUSES)
"""Statuses a run does not leave by itself (``interrupted`` and ``failed`` runs can be resumed)."""

Model = TypeVar("Model", bound=BaseModel)


def default_url() -> str:
    """``$REWARDLAB_URL``, else the service ``rewardlab serve`` starts: ``http://127.0.0.1:$REWARDLAB_PORT``."""
    return os.environ.get(
        "REWARDLAB_URL", f"http://127.0.0.1:{os.environ.get('REWARDLAB_PORT', '8000')}"
    )


class ApiError(Exception):
    """The service refused a request: ``status_code`` and its ``detail`` (a message, or 422 items)."""

    def __init__(self, method: str, path: str, status_code: int, detail: Any) -> None:
        self.method = method
        self.path = path
        self.status_code = status_code
        self.detail = detail
        super().__init__(f"{method} {path}: HTTP {status_code}\n{format_detail(detail)}")

    @property
    def errors(self) -> list[dict[str, Any]]:
        """A 422's items (``loc``, ``msg``, ``type``, and ``position``/``end_position`` for expressions)."""
        return self.detail if isinstance(self.detail, list) else []


def format_detail(detail: Any) -> str:
    """A refusal's ``detail`` as one line per problem: where it is, what is wrong (and its position)."""
    if not isinstance(detail, list):
        return f"  {detail}"
    lines = []
    for item in detail:
        if not isinstance(item, Mapping):
            lines.append(f"  {item}")
            continue
        where = ".".join(str(part) for part in item.get("loc", [])[1:]) or "(body)"
        position = (
            f" (characters {item['position']}-{item['end_position']})"
            if item.get("position") is not None
            else ""
        )
        lines.append(f"  {where}: {item.get('msg')}{position}")
    return "\n".join(lines)


@dataclass(frozen=True)
class Series:
    """One metric over training: ``values[i]`` was logged at ``steps[i]`` env steps."""

    steps: np.ndarray
    values: np.ndarray

    def __len__(self) -> int:
        return len(self.steps)


@dataclass(frozen=True)
class Event:
    """One server-sent event: its id (resume after it with ``last_event_id``), kind and JSON data."""

    id: int
    kind: str
    data: dict[str, Any]


def _helpers_body(helpers: Mapping[str, str] | Iterable[Mapping[str, str]]) -> list[dict[str, str]]:
    if isinstance(helpers, Mapping):
        return [{"name": name, "expression": expression} for name, expression in helpers.items()]
    return [{"name": h["name"], "expression": h["expression"]} for h in helpers]


class Client:
    """The RewardLab service at ``url``, with its API ``token`` if it has one.

    Args:
        url: the service (default :func:`default_url`).
        token: sent as ``Authorization: Bearer <token>`` (default ``$REWARDLAB_TOKEN``).
        timeout: seconds for each request (streams wait on events as long as they need).
        transport: an httpx transport to use instead of the network (``httpx.MockTransport``, a
            ``fastapi.testclient.TestClient``'s transport).
    """

    def __init__(
        self,
        url: str | None = None,
        *,
        token: str | None = None,
        timeout: float = 60.0,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        self.url = (url or default_url()).rstrip("/")
        token = token if token is not None else os.environ.get("REWARDLAB_TOKEN") or None
        headers = {"Accept": "application/json"}
        if token:
            headers["Authorization"] = f"Bearer {token}"
        self._http = httpx.Client(
            base_url=self.url, headers=headers, timeout=timeout, transport=transport
        )

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    # --- plumbing -----------------------------------------------------------------------------------------

    def _request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        response = self._http.request(method, path, **kwargs)
        if response.is_error:
            self._raise_for(response, method, path)
        return response

    def _get(self, model: type[Model], path: str, **params: Any) -> Model:
        query = {k: v for k, v in params.items() if v is not None}
        return model.model_validate_json(self._request("GET", path, params=query).content)

    def _post(self, model: type[Model], path: str, body: Any = None) -> Model:
        return model.model_validate_json(self._request("POST", path, json=body).content)

    def health(self) -> dict[str, str]:
        """``{"status": "ok"}`` when the service is up (needs no token)."""
        return self._request("GET", "/api/health").json()

    # --- catalog ------------------------------------------------------------------------------------------

    def envs(self) -> EnvsPublic:
        """The environments, each with the variables helper expressions can read."""
        return self._get(EnvsPublic, "/api/envs")

    def methods(self) -> MethodsPublic:
        """The training methods with every hyperparameter: default, type and documentation."""
        return self._get(MethodsPublic, "/api/methods")

    def env_samples(self, env: str, *, count: int = 256, seed: int = 0) -> EnvSamplesPublic:
        """Real transitions of ``env`` under random actions (what helper previews are computed on)."""
        return self._get(EnvSamplesPublic, f"/api/envs/{env}/samples", count=count, seed=seed)

    # --- helper rewards -----------------------------------------------------------------------------------

    def validate_helper(self, env: str, expression: str) -> HelperRewardValidation:
        """Check an expression against ``env``'s variables; a bad one raises ApiError (422, with position)."""
        return self._post(
            HelperRewardValidation,
            "/api/helper-rewards/validate",
            {"env": env, "expression": expression},
        )

    def evaluate_helper(
        self,
        env: str,
        expression: str,
        samples: Sequence[TransitionSample | Mapping[str, Any]] | None = None,
        *,
        seed: int = 0,
    ) -> HelperRewardValues:
        """The expression's values on ``samples`` (default: 256 of the env's own transitions)."""
        if samples is None:
            samples = self.env_samples(env, seed=seed).samples
        body = {
            "env": env,
            "expression": expression,
            "seed": seed,
            "samples": [
                s.model_dump(mode="json") if isinstance(s, BaseModel) else dict(s) for s in samples
            ],
        }
        return self._post(HelperRewardValues, "/api/helper-rewards/evaluate", body)

    # --- runs ---------------------------------------------------------------------------------------------

    def create_run(
        self,
        env: str,
        method: str,
        *,
        helpers: Mapping[str, str] | Iterable[Mapping[str, str]] = (),
        total_steps: int = 100_000,
        seed: int = 1,
        delay: int = 0,
        config: Mapping[str, Any] | None = None,
        device: str = "auto",
        tags: Sequence[str] = (),
        notes: str = "",
    ) -> RunPublic:
        """Queue a run. ``helpers``: ``{name: expression}`` or ``[{"name", "expression"}]``; ``config``: the
        hyperparameters to change (``methods()`` lists them). Validated completely: ApiError lists every
        problem."""
        body = {
            "env": env,
            "method": method,
            "helpers": _helpers_body(helpers),
            "total_steps": total_steps,
            "seed": seed,
            "delay": delay,
            "config": dict(config or {}),
            "device": device,
            "tags": list(tags),
            "notes": notes,
        }
        return self._post(RunPublic, "/api/runs", body)

    def list_runs(
        self,
        *,
        status: str | Sequence[str] | None = None,
        env: str | None = None,
        method: str | None = None,
        tag: str | None = None,
        sweep: int | None = None,
        limit: int = 100,
        offset: int = 0,
        sort: str = "-created_at",
    ) -> RunsPublic:
        """Runs matching the filters, ``limit`` at a time from ``offset``; ``count`` is how many match."""
        statuses = [status] if isinstance(status, str) else status
        return self._get(
            RunsPublic,
            "/api/runs",
            status=statuses,
            env=env,
            method=method,
            tag=tag,
            sweep=sweep,
            limit=limit,
            offset=offset,
            sort=sort,
        )

    def runs(self, **filters: Any) -> Iterator[RunPublic]:
        """Every run matching ``filters`` (as :meth:`list_runs` takes them), page after page."""
        offset = 0
        while True:
            page = self.list_runs(**filters, offset=offset, limit=1000)
            yield from page.data
            offset += len(page.data)
            if not page.data or offset >= page.count:
                return

    def get_run(self, run_id: int) -> RunPublic:
        return self._get(RunPublic, f"/api/runs/{run_id}")

    def update_run(
        self, run_id: int, *, tags: Sequence[str] | None = None, notes: str | None = None
    ) -> RunPublic:
        """Change a run's tags and/or notes (the others stay)."""
        body: dict[str, Any] = {}
        if tags is not None:
            body["tags"] = list(tags)
        if notes is not None:
            body["notes"] = notes
        response = self._request("PATCH", f"/api/runs/{run_id}", json=body)
        return RunPublic.model_validate_json(response.content)

    def cancel_run(self, run_id: int) -> RunPublic:
        """Cancel a queued run at once, or ask a running one's worker to stop."""
        return self._post(RunPublic, f"/api/runs/{run_id}/cancel")

    def resume_run(self, run_id: int) -> RunPublic:
        """Queue an interrupted or failed run again, to continue from its latest checkpoint."""
        return self._post(RunPublic, f"/api/runs/{run_id}/resume")

    def delete_run(self, run_id: int) -> None:
        """Delete a run, its metrics and its files (a running one is stopped first)."""
        self._request("DELETE", f"/api/runs/{run_id}")

    def wait(self, run_id: int, *, timeout: float | None = None, on_event: Any = None) -> RunPublic:
        """Follow the run's events until it ends; returns it as it ended.

        ``on_event(event)``, when given, sees every event on the way (``metrics`` events carry the
        iteration's values and episodes; those with no values carry episodes that ended while the
        iteration still collected). Raises TimeoutError when ``timeout`` seconds pass first.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        with _EventStream(self, f"/api/runs/{run_id}/events", None, deadline, False) as stream:
            # After connecting (the stream starts at the newest event), so that an end is never missed.
            run = self.get_run(run_id)
            if run.status in ENDED_STATUSES:
                return run
            for event in stream:
                if on_event is not None:
                    on_event(event)
                if event.kind == "status" and event.data.get("status") in ENDED_STATUSES:
                    return self.get_run(run_id)
                if event.kind == "deleted":
                    raise ApiError("GET", f"/api/runs/{run_id}", 404, "the run was deleted")
        raise AssertionError("unreachable: the stream ends only by timeout")

    def metrics(
        self, run_id: int, *, keys: Sequence[str] | None = None, after: int | None = None
    ) -> dict[str, Series]:
        """Every stored point by metric key, as numpy arrays: ``episode/return`` holds one point per episode
        (its true primary return); ``after`` keeps the points past that env step."""
        body = self._request(
            "GET",
            f"/api/runs/{run_id}/metrics",
            params={
                k: v
                for k, v in {"keys": ",".join(keys) if keys else None, "after": after}.items()
                if v is not None
            },
        ).json()
        return {
            key: Series(
                steps=np.asarray(series["steps"], dtype=np.int64),
                values=np.asarray(series["values"], dtype=np.float64),
            )
            for key, series in body["series"].items()
        }

    def helper_weights(self, run_id: int) -> HelperWeightsPublic:
        """Per helper, z over training and its verdict (keep, fade or flip) with its interval."""
        return self._get(HelperWeightsPublic, f"/api/runs/{run_id}/helper-weights")

    def checkpoints(self, run_id: int) -> CheckpointsPublic:
        """The run's checkpoints, with the latest and the best (by logged return)."""
        return self._get(CheckpointsPublic, f"/api/runs/{run_id}/checkpoints")

    def download_checkpoint(
        self, run_id: int, path: str | Path, *, checkpoint: str | int = "latest"
    ) -> Path:
        """Save checkpoint ``latest``, ``best`` or at env step N to ``path`` (a file, or a folder to put
        ``run-<id>-step-<N>.pt`` in); returns the file. Load it with ``core.load_policy``."""
        target = Path(path)
        route = f"/api/runs/{run_id}/checkpoints/{checkpoint}"
        with self._http.stream("GET", route) as response:
            if response.is_error:
                response.read()
                self._raise_for(response, "GET", route)
            if target.is_dir():
                disposition = response.headers.get("content-disposition", "")
                name = disposition.partition('filename="')[2].rstrip('"') or f"run-{run_id}.pt"
                target = target / Path(name).name
            partial = target.with_name(target.name + ".part")
            with partial.open("wb") as handle:
                for chunk in response.iter_bytes():
                    handle.write(chunk)
            partial.replace(target)
        return target

    # --- sweeps -------------------------------------------------------------------------------------------

    def create_sweep(self, sweep: SweepCreate | Mapping[str, Any]) -> SweepPublic:
        """Queue every run of a grid (the body of ``POST /api/sweeps``: a dict, or a SweepCreate)."""
        body = sweep.model_dump(mode="json") if isinstance(sweep, BaseModel) else dict(sweep)
        return self._post(SweepPublic, "/api/sweeps", body)

    def list_sweeps(self, *, limit: int = 100, offset: int = 0) -> SweepsPublic:
        return self._get(SweepsPublic, "/api/sweeps", limit=limit, offset=offset)

    def get_sweep(self, sweep_id: int) -> SweepPublic:
        return self._get(SweepPublic, f"/api/sweeps/{sweep_id}")

    def cancel_sweep(self, sweep_id: int) -> SweepPublic:
        """Cancel every run of the sweep that has not ended."""
        return self._post(SweepPublic, f"/api/sweeps/{sweep_id}/cancel")

    def wait_sweep(
        self,
        sweep_id: int,
        *,
        timeout: float | None = None,
        poll_interval: float = 2.0,
        on_change: Any = None,
    ) -> SweepPublic:
        """Poll the sweep until none of its runs is queued or running; ``on_change(sweep)`` sees each new
        set of status counts. Raises TimeoutError after ``timeout`` seconds."""
        deadline = None if timeout is None else time.monotonic() + timeout
        last = None
        while True:
            sweep = self.get_sweep(sweep_id)
            if sweep.status_counts != last:
                last = sweep.status_counts
                if on_change is not None:
                    on_change(sweep)
            if sweep.status not in ACTIVE_STATUSES:
                return sweep
            if deadline is not None and time.monotonic() + poll_interval > deadline:
                raise TimeoutError(f"sweep {sweep_id} still {sweep.status} after {timeout} s")
            time.sleep(poll_interval)

    # --- events -------------------------------------------------------------------------------------------

    def events(
        self,
        run_id: int | None = None,
        *,
        last_event_id: int | None = None,
        timeout: float | None = None,
    ) -> Iterator[Event]:
        """Live events (``status``, ``metrics``, ``checkpoint``, ``updated``, ``deleted``, ...) of one run or
        of every run, from the next new one (or after ``last_event_id``: 0 replays all that are stored).

        Reconnects by itself after a dropped connection, resuming after the last event it yielded. Stops
        after ``timeout`` seconds (or when the caller stops iterating).
        """
        path = "/api/events" if run_id is None else f"/api/runs/{run_id}/events"
        deadline = None if timeout is None else time.monotonic() + timeout
        with _EventStream(self, path, last_event_id, deadline, True) as stream:
            yield from stream

    def _raise_for(self, response: httpx.Response, method: str, path: str) -> typing.NoReturn:
        try:
            detail = response.json().get("detail", response.text)
        except (ValueError, AttributeError):
            detail = response.text
        raise ApiError(method, path, response.status_code, detail)


KEEPALIVE_S = 15.0
"""The service comments on a quiet stream every 15 s; a read that waits longer means the connection is gone."""


class _EventStream:
    """An SSE connection that reconnects with ``Last-Event-ID``; iterate it for :class:`Event` objects.

    It connects on ``__enter__``, so the caller can read state *after* the stream's starting point.
    """

    def __init__(
        self,
        client: Client,
        path: str,
        last_event_id: int | None,
        deadline: float | None,
        stop_at_deadline: bool,
    ) -> None:
        self._client = client
        self._path = path
        self._last_id = last_event_id
        self._deadline = deadline
        self._stop_at_deadline = stop_at_deadline
        self._response: httpx.Response | None = None
        self._lines: Iterator[str] | None = None

    def __enter__(self) -> _EventStream:
        self._connect()
        return self

    def __exit__(self, *_exc: object) -> None:
        self._disconnect()

    def _connect(self) -> None:
        headers = {"Accept": "text/event-stream"}
        params: dict[str, Any] = {}
        if self._last_id is not None:
            params["last_event_id"] = self._last_id
        read_timeout = KEEPALIVE_S * 2
        if self._deadline is not None:
            read_timeout = max(0.1, min(read_timeout, self._deadline - time.monotonic()))
        request = self._client._http.build_request(
            "GET",
            self._path,
            headers=headers,
            params=params,
            timeout=httpx.Timeout(self._client._http.timeout.connect, read=read_timeout),
        )
        response = self._client._http.send(request, stream=True)
        if response.is_error:
            response.read()
            response.close()
            self._client._raise_for(response, "GET", self._path)
        self._response = response
        self._lines = response.iter_lines()

    def _disconnect(self) -> None:
        if self._response is not None:
            self._response.close()
            self._response = None
            self._lines = None

    def _expired(self) -> bool:
        return self._deadline is not None and time.monotonic() >= self._deadline

    def __iter__(self) -> Iterator[Event]:
        fields: dict[str, str] = {}
        data: list[str] = []
        while True:
            if self._expired():
                if self._stop_at_deadline:
                    return
                raise TimeoutError(f"{self._path}: no end within the deadline")
            try:
                assert self._lines is not None
                line = next(self._lines)
            except StopIteration:
                line = None
            except (httpx.ReadTimeout, httpx.RemoteProtocolError, httpx.ReadError):
                line = None
            if line is None:  # the connection ended: come back after the last event seen
                self._disconnect()
                if self._expired():
                    continue
                time.sleep(0.5)
                self._connect()
                fields, data = {}, []
                continue
            if line == "":
                if data and "event" in fields:
                    event_id = int(fields.get("id", "0") or 0)
                    self._last_id = event_id
                    yield Event(id=event_id, kind=fields["event"], data=json.loads("\n".join(data)))
                fields, data = {}, []
                continue
            if line.startswith(":"):
                continue
            name, _, value = line.partition(":")
            value = value.removeprefix(" ")
            if name == "data":
                data.append(value)
            elif name in ("event", "id"):
                fields[name] = value
