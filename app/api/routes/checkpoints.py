"""A run's checkpoints: list them, download one (``latest``, ``best`` or by env steps)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, status
from fastapi import Path as PathParameter
from fastapi.responses import FileResponse

from app.api.deps import ReadSessionDep, RunId, SettingsDep, run_or_404
from app.api.routes.rollouts import resolve_checkpoint
from app.checkpoints import available_checkpoints, choose_checkpoint, returns_at_checkpoints
from app.schemas import CheckpointPublic, CheckpointsPublic

router = APIRouter(prefix="/runs/{run_id}/checkpoints", tags=["checkpoints"])

CheckpointRef = Annotated[
    str,
    PathParameter(
        pattern=r"^(latest|best|[0-9]{1,10})$",
        description="``latest``, ``best`` or the env steps of one of the run's checkpoints",
    ),
]
_NOT_FOUND: dict[int | str, dict[str, Any]] = {
    status.HTTP_404_NOT_FOUND: {"description": "Run not found"}
}


@router.get("", responses=_NOT_FOUND)
def read_run_checkpoints(
    run_id: RunId, session: ReadSessionDep, settings: SettingsDep
) -> CheckpointsPublic:
    """The run's checkpoints whose file exists, oldest first, each with the return logged when it was saved."""
    with session.begin():
        run = run_or_404(session, run_id)
        checkpoints = available_checkpoints(session, run, Path(settings.artifact_root))
        steps = sorted(checkpoints)
        returns = returns_at_checkpoints(session, run, steps)
    data = [
        CheckpointPublic(
            env_steps=step,
            size_bytes=Path(checkpoints[step]).stat().st_size,
            episode_return=episode_return,
            download_url=f"/api/runs/{run_id}/checkpoints/{step}",
        )
        for step, episode_return in zip(steps, returns, strict=True)
    ]
    return CheckpointsPublic(
        data=data,
        count=len(data),
        latest=steps[-1] if steps else None,
        best=choose_checkpoint(steps, returns, "best") if steps else None,
    )


@router.get(
    "/{checkpoint}",
    response_class=FileResponse,
    responses={
        **_NOT_FOUND,
        status.HTTP_409_CONFLICT: {"description": "The run has no checkpoint yet."},
        200: {"content": {"application/octet-stream": {}}},
    },
)
def download_run_checkpoint(
    run_id: RunId, checkpoint: CheckpointRef, session: ReadSessionDep, settings: SettingsDep
) -> FileResponse:
    """The checkpoint file (a ``.pt`` of tensors and plain values: ``torch.load(weights_only=True)``)."""
    wanted: str | int = checkpoint if checkpoint in ("latest", "best") else int(checkpoint)
    with session.begin():
        run = run_or_404(session, run_id)
        steps, path = resolve_checkpoint(session, run, Path(settings.artifact_root), wanted)
    if not Path(path).is_file():  # deleted between the listing and now
        raise HTTPException(
            status_code=status.HTTP_404_NOT_FOUND, detail="The checkpoint file is missing"
        )
    return FileResponse(
        path, media_type="application/octet-stream", filename=f"run-{run_id}-step-{steps}.pt"
    )
