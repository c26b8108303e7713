"""Store rows as the API's models, and the files of a job that can be downloaded.

A job's files are named by the fixed table ``DOWNLOADS``: a request names one of its keys and
the path is built from the data dir and the job's id as stored, never from the request.
"""
from __future__ import annotations

import json
from datetime import datetime, timezone
from pathlib import Path

from imitation.learning import run_folder as run
from imitation.learning.primitive_set import json_safe

from .models import Event, Job, JobErrorInfo, PrimitiveSet, PrimitiveSetSummary

# name -> (path in the job's folder, media type, only once the job succeeded)
DOWNLOADS: dict[str, tuple[str, str, bool]] = {
    run.GATING_WEIGHTS: (f"{run.GATING}/{run.GATING_WEIGHTS}", "application/octet-stream", True),
    run.GATING_MANIFEST: (f"{run.GATING}/{run.GATING_MANIFEST}", "application/json", True),
    # only in mode gating+primitives: the fine-tuned primitives
    run.GATING_PRIMITIVES: (f"{run.GATING}/{run.GATING_PRIMITIVES}", "application/octet-stream", True),
    run.CHECKPOINT: (run.CHECKPOINT, "application/octet-stream", False),
    run.METRICS: (run.METRICS, "text/csv", False),
    run.LEARNING_CURVE: (run.LEARNING_CURVE, "image/png", False),
}


def timestamp(t: float | None) -> datetime | None:
    return datetime.fromtimestamp(t, timezone.utc) if t is not None else None


def download_path(jobs_dir: Path, row, name: str) -> Path | None:
    """The file ``name`` of job ``row`` if it is downloadable now, else None."""
    if name not in DOWNLOADS:
        return None
    relative, _, needs_success = DOWNLOADS[name]
    if needs_success and row["status"] != "succeeded":
        return None
    path = jobs_dir / row["id"] / relative
    return path if path.is_file() else None


def job_view(row, jobs_dir: Path) -> Job:
    # json_safe: a job stored before non-finite numbers were refused (NaN metadata) still shows.
    request = json_safe(json.loads(row["request"]))
    error = JobErrorInfo(code=row["error_code"], message=row["error_message"] or "") if row["error_code"] else None
    return Job(id=row["id"], status=row["status"], **request, attempt=row["attempt"], samples=row["samples"],
               reward=row["reward"], episode_length=row["episode_length"], samples_per_s=row["samples_per_s"],
               eta_s=row["eta_s"], error=error, last_event=row["last_event"],
               artifacts=[n for n in DOWNLOADS if download_path(jobs_dir, row, n) is not None],
               created_at=timestamp(row["created_at"]), started_at=timestamp(row["started_at"]),
               finished_at=timestamp(row["finished_at"]), updated_at=timestamp(row["updated_at"]))


def event_view(row) -> Event:
    return Event(seq=row["seq"], job_id=row["job_id"], type=row["type"], data=json.loads(row["data"]),
                 created_at=timestamp(row["created_at"]))


def primitive_set_summary(row) -> PrimitiveSetSummary:
    m = json.loads(row["manifest"])
    return PrimitiveSetSummary(id=row["id"], character=m["character"], model=m.get("policy") or "mcp", k=m.get("k"),
                               state_size=m["state_size"],
                               goal_size=m.get("goal_size"), action_size=m["action_size"], bundled=bool(row["bundled"]),
                               licence=m.get("licence"), created_at=timestamp(row["created_at"]))


def primitive_set_view(row) -> PrimitiveSet:
    return PrimitiveSet(**primitive_set_summary(row).model_dump(), manifest=json.loads(row["manifest"]))
