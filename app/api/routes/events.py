"""Server-Sent Events: status changes, metrics, checkpoints, label edits and deletions, as they are stored.

Every event is a row of ``run_events``; its id is the SSE ``id``, so a client that reconnects with
``Last-Event-ID`` (browsers do it by themselves) gets exactly the events it missed. Workers live in other
processes, so a stream polls the store (every ``sse_poll_interval_s``) rather than waiting on a notification;
FastAPI's SSE support sends a keep-alive comment when a stream has been quiet for 15 s.

Event names: ``status`` ``{"run_id", "status", "error", "env_steps"}``, ``metrics`` ``{"run_id",
"iteration", "env_steps", "values": {key: value}, "episodes": [{"env_steps", "return", "length"}]}`` (episodes
that ended while an iteration was still collecting come early, with no values and the last finished
iteration),
``checkpoint`` ``{"run_id", "env_steps", "path"}``, ``resumed`` ``{"run_id", "from_step", "resumes"}`` (the
run was queued again to continue from its checkpoint at ``from_step``: points after it were dropped), ``worker`` ``{"run_id", "worker_pid"}`` (a worker
process started), ``cancel_requested`` ``{"run_id"}``, ``updated`` ``{"run_id", "tags", "notes"}`` and
``deleted`` ``{"run_id"}``.

``metrics`` events are kept ``event_retention_s`` (:func:`app.db.crud.events.prune_events`): a reader away for
longer reads the points it missed from ``GET /api/runs/{id}/metrics?after=``.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Depends, Header, Query, Request, status
from fastapi.concurrency import run_in_threadpool
from fastapi.sse import EventSourceResponse, ServerSentEvent
from sqlalchemy import Engine
from sqlalchemy.orm import Session

from app.api.deps import RUN_NOT_FOUND, EngineDep, RunId, SettingsDep, run_or_404
from app.db.crud.events import latest_event_id, read_events_after
from app.db.engine import read_only

router = APIRouter(tags=["events"])

BATCH_SIZE = 500
RECONNECT_MS = 2000

LastEventIdHeader = Annotated[
    str | None,
    Header(
        alias="Last-Event-ID",
        description="Resume after this event id (browsers send it when they reconnect).",
    ),
]
LastEventIdQuery = Annotated[
    int | None,
    Query(
        alias="last_event_id",
        ge=0,
        description="Resume after this event id when the header cannot be set; 0 replays every stored event. "
        "Without either, the stream starts with the next new event.",
    ),
]


def _start_cursor(engine: Engine, header: str | None, query: int | None) -> int:
    if header is not None and header.strip().isdigit():
        return int(header.strip())
    if query is not None:
        return query
    with Session(read_only(engine)) as session, session.begin():
        return latest_event_id(session=session)


def _read_batch(engine: Engine, after_id: int, run_id: int | None) -> list[ServerSentEvent]:
    with Session(read_only(engine)) as session, session.begin():
        events = read_events_after(
            session=session, after_id=after_id, run_id=run_id, limit=BATCH_SIZE
        )
        return [ServerSentEvent(id=str(e.id), event=e.kind, data=e.payload) for e in events]


async def _stream(
    request: Request, engine: Engine, cursor: int, run_id: int | None, poll_s: float
) -> AsyncIterator[ServerSentEvent]:
    yield ServerSentEvent(comment="connected", retry=RECONNECT_MS)
    while not await request.is_disconnected():
        batch = await run_in_threadpool(_read_batch, engine, cursor, run_id)
        for item in batch:
            yield item
        if batch:
            cursor = int(batch[-1].id or cursor)
        if len(batch) < BATCH_SIZE:
            await asyncio.sleep(poll_s)


@router.get("/events", response_class=EventSourceResponse)
async def stream_all_events(
    request: Request,
    engine: EngineDep,
    settings: SettingsDep,
    last_event_id: LastEventIdHeader = None,
    last_event_id_query: LastEventIdQuery = None,
) -> AsyncIterator[ServerSentEvent]:
    """Every run's events on one stream (one connection serves a whole dashboard)."""
    cursor = await run_in_threadpool(_start_cursor, engine, last_event_id, last_event_id_query)
    async for item in _stream(request, engine, cursor, None, settings.sse_poll_interval_s):
        yield item


def _existing_run_id(run_id: RunId, engine: EngineDep) -> int:
    with Session(read_only(engine)) as session, session.begin():
        run_or_404(session, run_id)
    return run_id


@router.get(
    "/runs/{run_id}/events",
    response_class=EventSourceResponse,
    responses={status.HTTP_404_NOT_FOUND: {"description": RUN_NOT_FOUND}},
)
async def stream_run_events(
    request: Request,
    run_id: Annotated[int, Depends(_existing_run_id)],
    engine: EngineDep,
    settings: SettingsDep,
    last_event_id: LastEventIdHeader = None,
    last_event_id_query: LastEventIdQuery = None,
) -> AsyncIterator[ServerSentEvent]:
    """One run's events."""
    cursor = await run_in_threadpool(_start_cursor, engine, last_event_id, last_event_id_query)
    async for item in _stream(request, engine, cursor, run_id, settings.sse_poll_interval_s):
        yield item
