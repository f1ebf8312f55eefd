"""Dependencies of the routes, as ``Annotated`` aliases: the settings, database sessions, the runner, the token."""

from __future__ import annotations

import secrets
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import Depends, HTTPException, Path, Query, Request, Security, status
from fastapi.security import APIKeyQuery, HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import Engine
from sqlalchemy.orm import Session

from app.config import Settings
from app.db.crud.runs import read_run
from app.db.engine import read_only
from app.db.models import Run
from app.worker.runner import Runner

# The trivial dependencies are ``async``: FastAPI runs a sync dependency in the thread pool, and a hop there
# and back for reading an attribute costs more than the attribute.


async def get_settings_from_app(request: Request) -> Settings:
    return request.app.state.settings


async def get_engine(request: Request) -> Engine:
    return request.app.state.engine


async def get_session(engine: Annotated[Engine, Depends(get_engine)]) -> AsyncIterator[Session]:
    """A session for a request that writes: its transactions begin with BEGIN IMMEDIATE on SQLite.

    Creating and closing a Session does no I/O worth a thread (it connects at its first statement, in the
    route's thread); routes that use it are sync and run in the thread pool.
    """
    with Session(engine) as session:
        yield session


async def get_read_session(
    engine: Annotated[Engine, Depends(get_engine)],
) -> AsyncIterator[Session]:
    """A session for a request that only reads: a deferred BEGIN, never waiting for the workers' writes."""
    with Session(read_only(engine)) as session:
        yield session


async def get_runner(request: Request) -> Runner:
    return request.app.state.runner


SettingsDep = Annotated[Settings, Depends(get_settings_from_app)]
EngineDep = Annotated[Engine, Depends(get_engine)]
SessionDep = Annotated[Session, Depends(get_session)]
ReadSessionDep = Annotated[Session, Depends(get_read_session)]
RunnerDep = Annotated[Runner, Depends(get_runner)]

_bearer = HTTPBearer(
    auto_error=False,
    description="Needed on every /api request except GET /api/health when the service has a token.",
)
_token_query = APIKeyQuery(
    name="token",
    auto_error=False,
    description="The same token as a query parameter, for EventSource, which cannot set headers.",
)


async def require_token(
    settings: SettingsDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Security(_bearer)],
    query_token: Annotated[str | None, Security(_token_query)],
) -> None:
    """With ``settings.token`` set: 401 unless ``Authorization: Bearer <token>`` (or ``?token=``) matches."""
    expected = settings.token
    if expected is None:
        return
    offered = credentials.credentials if credentials is not None else query_token
    if offered is None or not secrets.compare_digest(offered.encode(), expected.encode()):
        raise HTTPException(
            status_code=status.HTTP_401_UNAUTHORIZED,
            detail="Missing or invalid token" if offered is not None else "Not authenticated",
            headers={"WWW-Authenticate": "Bearer"},
        )


MAX_ROW_NUMBER = 2**31 - 1
"""The largest id, step or offset the run store holds: its integer columns are 32-bit on PostgreSQL."""

RunId = Annotated[int, Path(ge=0, le=MAX_ROW_NUMBER, description="The run's id.")]
SweepId = Annotated[int, Path(ge=0, le=MAX_ROW_NUMBER, description="The sweep's id.")]
RolloutId = Annotated[int, Path(ge=0, le=MAX_ROW_NUMBER, description="The rollout's id.")]
Offset = Annotated[int, Query(ge=0, le=MAX_ROW_NUMBER, description="Items to skip.")]

RUN_NOT_FOUND = "Run not found"


def run_or_404(session: Session, run_id: int) -> Run:
    """The run, or the 404 every route answers for a run that does not exist."""
    run = read_run(session=session, run_id=run_id)
    if run is None:
        raise HTTPException(status_code=status.HTTP_404_NOT_FOUND, detail=RUN_NOT_FOUND)
    return run
