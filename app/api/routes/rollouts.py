"""Rollouts of a run's checkpoints for the 3D viewer: request, list, read, open in the viewer, download.

A rollout is computed by the rollout worker process (``app.worker.rollouts``), never here. Opening one
(``GET .../view``) loads its saved data into a viser server of its own and redirects there, so two rollouts
play side by side (``app.viewer.pool``). Each rollout is also a ``.viser`` recording that viser's own
client, served at ``/viser-client/``, replays without the live viewer (``replay_url``). And each is an mp4
(``video_url``), rendered offscreen by the rollout worker when first asked for and kept next to its data.
"""

from __future__ import annotations

import logging
import urllib.parse
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Request, Response, status
from fastapi.responses import FileResponse, RedirectResponse
from sqlalchemy.orm import Session

import core
from app.api.deps import ReadSessionDep, RolloutId, RunId, SessionDep, SettingsDep, run_or_404
from app.api.openapi import created_response
from app.checkpoints import (
    available_checkpoints,
    choose_checkpoint,
    returns_at_checkpoints,
    run_folder,
)
from app.db.crud import rollouts as rollout_store
from app.db.models import Rollout, Run
from app.schemas import RolloutCreate, RolloutPublic, RolloutsPublic, ValidationErrorBody
from app.viewer.data import RECORDING_FILE, load_rollout
from app.viewer.pool import ViewerPool
from app.viewer.video import VIDEO_FILE
from app.worker.rollouts import RolloutRunner

logger = logging.getLogger(__name__)

router = APIRouter(prefix="/runs/{run_id}/rollouts", tags=["rollouts"])

VISER_CLIENT_PATH = "/viser-client/"
ROLLOUT_NOT_FOUND = "Rollout not found"
_NOT_FOUND: dict[int | str, dict[str, Any]] = {
    status.HTTP_404_NOT_FOUND: {"description": "Run or rollout not found"}
}


async def get_viewer(request: Request) -> ViewerPool | None:
    return request.app.state.viewer


async def get_rollout_runner(request: Request) -> RolloutRunner:
    return request.app.state.rollout_runner


ViewerDep = Annotated[ViewerPool | None, Depends(get_viewer)]
RolloutRunnerDep = Annotated[RolloutRunner, Depends(get_rollout_runner)]


def rollout_public(rollout: Rollout) -> RolloutPublic:
    base = f"/api/runs/{rollout.run_id}/rollouts/{rollout.id}"
    recording = f"{base}/recording.viser"
    return RolloutPublic(
        id=rollout.id,
        run_id=rollout.run_id,
        status=rollout.status,  # type: ignore[arg-type]  # the store writes ROLLOUT_STATUSES only
        checkpoint=rollout.checkpoint,
        checkpoint_step=rollout.checkpoint_step,
        seed=rollout.seed,
        max_steps=rollout.max_steps,
        created_at=rollout.created_at,
        ready_at=rollout.ready_at,
        num_steps=rollout.num_steps,
        episode_return=rollout.episode_return,
        error=rollout.error,
        viewer_url=f"{base}/view",
        recording_url=recording,
        video_url=f"{base}/video.mp4",
        replay_url=f"{VISER_CLIENT_PATH}?playbackPath={urllib.parse.quote(recording, safe='/')}",
    )


def _rollout_or_404(session: Session, run_id: int, rollout_id: int) -> Rollout:
    run_or_404(session, run_id)
    rollout = rollout_store.read_rollout(session=session, run_id=run_id, rollout_id=rollout_id)
    if rollout is None:
        raise HTTPException(status_code=status.HTTP_404_NOT_FOUND, detail=ROLLOUT_NOT_FOUND)
    return rollout


def resolve_checkpoint(
    session: Session, run: Run, runs_dir: Path, wanted: str | int
) -> tuple[int, str]:
    """``(env_steps, path)`` of the checkpoint ``wanted`` names.

    ``latest``: the most env steps. ``best``: for each checkpoint, the last ``rollout/episode_return`` logged at
    or before its step (the return of the policy that was saved, as training measured it); the highest wins,
    the later checkpoint on a tie; with no such metric yet, the latest. A step: that checkpoint exactly.

    Raises:
        HTTPException: 409 when the run has no checkpoint yet; 422 for a step with no checkpoint.
    """
    checkpoints = available_checkpoints(session, run, runs_dir)
    if not checkpoints:
        raise HTTPException(
            status_code=status.HTTP_409_CONFLICT,
            detail=f"Run {run.id} has no checkpoint yet: one is written when training ends "
            "(or every checkpoint_every_steps).",
        )
    steps = sorted(checkpoints)
    returns: list[float | None] = (
        returns_at_checkpoints(session, run, steps) if wanted == "best" else [None] * len(steps)
    )
    chosen = choose_checkpoint(steps, returns, wanted)
    if chosen is None:
        raise HTTPException(
            status_code=status.HTTP_422_UNPROCESSABLE_CONTENT,
            detail=f"Run {run.id} has no checkpoint at step {wanted}; it has "
            + ", ".join(str(s) for s in steps),
        )
    return chosen, checkpoints[chosen]


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    responses={
        **created_response("rollout"),
        **_NOT_FOUND,
        status.HTTP_409_CONFLICT: {"description": "The run has no checkpoint yet."},
        status.HTTP_422_UNPROCESSABLE_CONTENT: {
            "model": ValidationErrorBody,
            "description": "No checkpoint at that step, or no 3D view for the run's env (``detail`` says "
            "why, e.g. no MuJoCo model and no rgb_array renderer).",
        },
    },
)
def create_rollout(
    run_id: RunId,
    rollout_in: RolloutCreate,
    session: SessionDep,
    settings: SettingsDep,
    rollout_runner: RolloutRunnerDep,
    response: Response,
) -> RolloutPublic:
    """Roll out a checkpoint (``latest``, ``best`` or an env step) for one episode with ``seed``.

    Returns at once with status ``pending``; poll the rollout until ``ready`` (a second or two for a short
    run), then open ``viewer_url``.
    """
    with session.begin():
        run = run_or_404(session, run_id)
        support = core.viewer_support(run.env)
        if support.scene is None:  # refused before anything is queued
            raise HTTPException(
                status_code=status.HTTP_422_UNPROCESSABLE_CONTENT, detail=support.reason
            )
        step, path = resolve_checkpoint(
            session, run, Path(settings.artifact_root), rollout_in.checkpoint
        )
        rollout = rollout_store.create_rollout(
            session=session,
            run_id=run_id,
            checkpoint=str(rollout_in.checkpoint),
            checkpoint_step=step,
            checkpoint_path=path,
            seed=rollout_in.seed,
            max_steps=rollout_in.max_steps,
        )
        data_dir = run_folder(run, Path(settings.artifact_root)) / "rollouts" / str(rollout.id)
        rollout.data_dir = str(data_dir)
        public = rollout_public(rollout)
    rollout_runner.submit(rollout_id=public.id, data_dir=data_dir)
    response.headers["Location"] = f"/api/runs/{run_id}/rollouts/{public.id}"
    return public


@router.get("", responses=_NOT_FOUND)
def read_rollouts(run_id: RunId, session: ReadSessionDep) -> RolloutsPublic:
    """The run's rollouts, newest first."""
    with session.begin():
        run_or_404(session, run_id)
        rollouts = rollout_store.read_rollouts(session=session, run_id=run_id)
        return RolloutsPublic(data=[rollout_public(r) for r in rollouts], count=len(rollouts))


@router.get("/{rollout_id}", responses=_NOT_FOUND)
def read_rollout(run_id: RunId, rollout_id: RolloutId, session: ReadSessionDep) -> RolloutPublic:
    with session.begin():
        return rollout_public(_rollout_or_404(session, run_id, rollout_id))


def _ready_folder(session: Session, run_id: int, rollout_id: int) -> tuple[Rollout, Path]:
    with session.begin():
        rollout = _rollout_or_404(session, run_id, rollout_id)
        if rollout.status != "ready" or rollout.data_dir is None:
            raise HTTPException(
                status_code=status.HTTP_409_CONFLICT,
                detail=f"Rollout {rollout_id} is {rollout.status}"
                + (f": {rollout.error}" if rollout.error else ", not ready yet"),
            )
        session.expunge(rollout)
    return rollout, Path(rollout.data_dir)


@router.get(
    "/{rollout_id}/view",
    status_code=status.HTTP_307_TEMPORARY_REDIRECT,
    response_class=RedirectResponse,
    responses={
        **_NOT_FOUND,
        status.HTTP_409_CONFLICT: {"description": "The rollout is not ready (or failed)."},
        status.HTTP_503_SERVICE_UNAVAILABLE: {"description": "The viewer is disabled."},
    },
)
def open_rollout_view(
    run_id: RunId, rollout_id: RolloutId, session: ReadSessionDep, viewer: ViewerDep
) -> RedirectResponse:
    """Load the rollout into a live viewer of its own and redirect (307) to it, ``http://127.0.0.1:<port>/``.

    Each opened rollout has its own port, so two can play side by side; opening it again returns the same
    viewer. At most ``viewer_max`` are open: one more reuses the viewer opened least recently.
    """
    if viewer is None:
        raise HTTPException(
            status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
            detail="The 3D viewer is disabled on this service (REWARDLAB_VIEWER=false)",
        )
    _, folder = _ready_folder(session, run_id, rollout_id)
    # A sync route: FastAPI runs it in the thread pool, so loading never blocks the event loop.
    data = load_rollout(folder)
    opened = viewer.open(
        (run_id, rollout_id),
        data,
        title=f"Run {run_id} · rollout {rollout_id} · {data.env_id} · {data.method}",
    )
    return RedirectResponse(opened.url, status_code=status.HTTP_307_TEMPORARY_REDIRECT)


@router.get(
    "/{rollout_id}/recording.viser",
    response_class=FileResponse,
    responses={
        **_NOT_FOUND,
        status.HTTP_409_CONFLICT: {"description": "The rollout is not ready (or failed)."},
        200: {"content": {"application/octet-stream": {}}},
    },
)
def download_rollout_recording(
    run_id: RunId, rollout_id: RolloutId, session: ReadSessionDep
) -> FileResponse:
    """The rollout as a ``.viser`` recording; viser's client replays it: ``replay_url``."""
    _, folder = _ready_folder(session, run_id, rollout_id)
    path = folder / RECORDING_FILE
    if not path.is_file():
        raise HTTPException(
            status_code=status.HTTP_404_NOT_FOUND, detail="The recording file is missing"
        )
    return FileResponse(
        path,
        media_type="application/octet-stream",
        filename=f"run-{run_id}-rollout-{rollout_id}.viser",
    )


VIDEO_RENDER_TIMEOUT_S = 600.0
"""Longest wait for a video's first rendering (a 1,000-step MuJoCo rollout takes about a minute here)."""


@router.get(
    "/{rollout_id}/video.mp4",
    response_class=FileResponse,
    responses={
        **_NOT_FOUND,
        status.HTTP_409_CONFLICT: {"description": "The rollout is not ready (or failed)."},
        status.HTTP_500_INTERNAL_SERVER_ERROR: {"description": "The video could not be rendered."},
        status.HTTP_503_SERVICE_UNAVAILABLE: {
            "description": "The rollout worker is unavailable (the service is shutting down)."
        },
        200: {
            "content": {"video/mp4": {}},
            "description": "The rollout as an H.264 mp4, one frame per env step (real time; "
            "frames dropped above about 60 a second).",
        },
    },
)
def download_rollout_video(
    run_id: RunId, rollout_id: RolloutId, session: ReadSessionDep, rollout_runner: RolloutRunnerDep
) -> FileResponse:
    """The rollout as an mp4 video, rendered offscreen: the env's own frames, MuJoCo's renderer at each saved
    pose, or CartPole's renderer at each state.

    The first request renders it in the rollout worker (seconds: a MuJoCo frame takes tens of ms in
    software) and keeps it next to the rollout's data; later ones download that file.
    """
    _, folder = _ready_folder(session, run_id, rollout_id)
    path = folder / VIDEO_FILE
    if not path.is_file():
        # A sync route, in the thread pool: waiting on the worker never blocks the event loop.
        try:
            future = rollout_runner.render_video(data_dir=folder)
        except (RuntimeError, OSError) as error:
            raise HTTPException(
                status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
                detail=f"The rollout worker is unavailable: {error}",
            ) from error
        try:
            path = Path(future.result(timeout=VIDEO_RENDER_TIMEOUT_S))
        except Exception as error:
            # Broad on purpose: rendering runs third-party code in the worker (OpenGL, pygame, ffmpeg) whose
            # failures share no class; the client gets a 500 saying why, and the log the traceback.
            logger.exception("the video of rollout %d could not be rendered", rollout_id)
            raise HTTPException(
                status_code=status.HTTP_500_INTERNAL_SERVER_ERROR,
                detail=f"The video could not be rendered: {type(error).__name__}: {error}",
            ) from error
    return FileResponse(
        path, media_type="video/mp4", filename=f"run-{run_id}-rollout-{rollout_id}.mp4"
    )
