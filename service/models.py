"""The service's request and response bodies (pydantic): what /docs shows and what the client
gets back. Field descriptions are the API's reference documentation."""
from __future__ import annotations

import dataclasses
import math
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, PlainValidator, StrictBool, WithJsonSchema, \
    create_model

from imitation.learning.config import PPOConfig
from imitation.learning.transfer_request import FIXED_FIELDS

JobStatus = Literal["queued", "running", "cancelling", "succeeded", "failed", "cancelled"]
TERMINAL: tuple[str, ...] = ("succeeded", "failed", "cancelled")
Mode = Literal["gating", "gating+primitives"]
Start = Literal["default", "reference"]
# Integers a JSON client reads exactly (JavaScript's doubles hold integers up to 2**53 - 1).
JSON_SAFE_INT = 2 ** 53 - 1
METADATA_TEXT = 1000
DEFAULT_CPUS = 1.0


def _metadata_value(value):
    """A metadata value as given, or a ValueError: JSON scalars that every client reads back
    exactly (no NaN or Infinity, no integer beyond +-(2**53 - 1), text up to 1000 characters)."""
    if value is None or isinstance(value, bool):
        return value
    if isinstance(value, str):
        if len(value) > METADATA_TEXT:
            raise ValueError(f"text longer than {METADATA_TEXT} characters")
        return value
    if isinstance(value, int):
        if abs(value) > JSON_SAFE_INT:
            raise ValueError(f"integer beyond +-{JSON_SAFE_INT} (2**53 - 1), which JSON clients cannot hold "
                             "exactly; send it as a string")
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError("not a finite number (NaN and Infinity are not JSON)")
        return value
    raise ValueError("a metadata value is a string, a number, true, false or null")


# JSON scalars only: metadata is a label for the caller, never interpreted by the service.
MetadataValue = Annotated[Any, PlainValidator(_metadata_value), WithJsonSchema(
    {"anyOf": [{"type": "string", "maxLength": METADATA_TEXT}, {"type": "number"},
               {"type": "integer", "minimum": -JSON_SAFE_INT, "maximum": JSON_SAFE_INT},
               {"type": "boolean"}, {"type": "null"}]})]


_JSON_TYPES = {bool: "a boolean", str: "a string", type(None): "null", list: "an array", dict: "an object"}


def _json_number(value):
    """Numbers only: JSON true/false and strings are not numbers (pydantic would take true as 1)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"must be a number, not {_JSON_TYPES.get(type(value), type(value).__name__)}")
    return value


def _json_integer(value):
    """A whole number (a whole float such as 1e6 included) as an int, so that its range check
    says what the range is; NaN, Infinity and fractions are refused."""
    value = _json_number(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError("must be a finite number")
        if not value.is_integer():
            raise ValueError("must be a whole number")
        return int(value)
    return value


JsonInt = Annotated[int, BeforeValidator(_json_integer)]
JsonFloat = Annotated[float, BeforeValidator(_json_number)]


def _bounds(name: str) -> dict:
    """The pydantic Field bounds of PPOConfig field ``name``, from its metadata (its one home)."""
    spec = next(f for f in dataclasses.fields(PPOConfig) if f.name == name).metadata
    return {k: spec[k] for k in ("ge", "gt", "le", "lt") if k in spec}


def _override(f: dataclasses.Field):
    """(annotation, Field) of an Overrides entry for PPOConfig field ``f``."""
    description = f"PPOConfig.{f.name}; the preset's value when absent"
    if f.type == "bool":
        return StrictBool, Field(None, description=description)
    if "choices" in f.metadata:
        return Literal[tuple(f.metadata["choices"])], Field(None, description=description)
    return {"int": JsonInt, "float": JsonFloat}[f.type], Field(None, allow_inf_nan=False, description=description,
                                                                 **_bounds(f.name))


#: The preset fields a job may override, each with its type and range (PPOConfig's metadata).
Overrides = create_model(
    "Overrides", __config__=ConfigDict(extra="forbid"),
    __doc__="Preset fields to override; each has PPOConfig's range, non-finite numbers and booleans as "
            "numbers are refused, and num_envs x steps_per_env is at most 2**20.",
    **{f.name: _override(f) for f in dataclasses.fields(PPOConfig) if f.name not in FIXED_FIELDS})
OVERRIDABLE = tuple(Overrides.model_fields)


class ErrorDetail(BaseModel):
    code: str = Field(description="machine-readable error code, e.g. validation_error, not_found, conflict")
    message: str = Field(description="what went wrong, for a person")
    field: str | None = Field(None, description="the request field at fault (dotted, e.g. overrides.policy_lr)")


class ErrorResponse(BaseModel):
    """Every 4xx/5xx answer of /v1 has this body."""

    error: ErrorDetail


class Resources(BaseModel):
    """What one job asks of the machine that runs it. The Ray executor reserves exactly this
    (Ray's num_cpus, num_gpus; fractions share a node's CPU or GPU), and a job with gpus above 0
    lands on a GPU node with its learner on cuda. The local worker pool runs one job per worker
    process and refuses gpus above 0 unless its learners are on cuda."""

    model_config = ConfigDict(extra="forbid")

    cpus: JsonFloat | None = Field(None, gt=0, le=1024, allow_inf_nan=False,
                                   description=f"CPU cores (default {DEFAULT_CPUS:g}: every transfer task trains "
                                               "in one process)")
    gpus: JsonFloat | None = Field(None, ge=0, le=64, allow_inf_nan=False,
                                   description="GPUs (default 1 on a server whose learners run on cuda, else 0)")


def default_resources(task: str, device: str) -> dict:
    """The resources of a job of ``task`` that asks for none, on a server whose learners run on
    ``device``: the same for every transfer task today (each trains in one process, its learner
    on the server's device)."""
    del task  # one default for every task; the task is the key should one need more
    return {"cpus": DEFAULT_CPUS, "gpus": 1.0 if device == "cuda" else 0.0}


class JobCreate(BaseModel):
    """A transfer-task training job: learn a gating network (and optionally fine-tune the
    primitives) over a frozen primitive set."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{
        "task": "heading", "primitive_set": "humanoid", "mode": "gating", "budget": 200000, "seed": 0,
        "preset": "fast_transfer", "overrides": {"num_envs": 8}, "resources": {"cpus": 1},
        "metadata": {"experiment": "first"}}]})

    task: str = Field(description="transfer task name (GET /v1/tasks lists them)", min_length=1, max_length=100)
    primitive_set: str = Field(description="id of a registered primitive set (GET /v1/primitive-sets)",
                               min_length=1, max_length=200)
    mode: Mode = Field("gating", description="train the gating network only, or fine-tune the primitives too")
    budget: JsonInt = Field(
        description="environment steps to train for (up to 10 billion)", **_bounds("budget"))
    seed: JsonInt = Field(0, description="random seed", **_bounds("seed"))
    preset: str | None = Field(None, min_length=1, max_length=200,
                               description="hyperparameter preset name (default: the trainer's, fast_transfer)")
    overrides: Overrides = Field(default_factory=Overrides, description="preset fields to override, e.g. num_envs")
    start: Start = Field("default", description="where training episodes start: as the task defines, or in "
                                                "reference states of the set's pre-training corpus (heading, "
                                                "carry, dribble; the corpus must be on the server)")
    resources: Resources = Field(default_factory=Resources,
                                 description="what the job asks of the node that runs it (defaults per task)")
    metadata: dict[Annotated[str, Field(max_length=100)], MetadataValue] = Field(
        default_factory=dict, max_length=64, description="caller's labels (at most 64), stored and returned exactly "
                                                         "as given")


class JobErrorInfo(BaseModel):
    code: str = Field(description="training_failed, invalid_request, worker_lost, storage_unavailable (a write "
                                  "error that outlasted the retries) or internal_error")
    message: str


class Job(BaseModel):
    """A job as stored: its request, where it stands, and what it produced."""

    id: str
    status: JobStatus
    task: str
    primitive_set: str
    mode: Mode
    budget: int
    seed: int
    preset: str
    overrides: dict[str, Any]
    start: Start = "default"
    resources: dict[str, float] = Field(default_factory=lambda: default_resources("", "cpu"),
                                        description="cpus and gpus, as asked or the defaults (jobs queued before "
                                                    "resources existed: the CPU defaults)")
    metadata: dict[str, Any] = Field(description="as submitted (checked then: JSON scalars that come back exactly)")
    attempt: int = Field(description="1 for the first run; each resume after a lost worker or a restart adds 1")
    samples: int = Field(description="environment steps done")
    reward: float | None = Field(description="mean reward per step of the last iteration, in [0, 1]")
    episode_length: float | None = Field(description="mean episode length (control steps) of the last iteration")
    samples_per_s: float | None
    eta_s: float | None = Field(description="estimated seconds to the budget")
    error: JobErrorInfo | None
    artifacts: list[str] = Field(description="names downloadable from /v1/jobs/{id}/artifacts/{name}")
    last_event: int = Field(0, description="seq of the job's newest event: follow only what comes after with "
                                           "/v1/jobs/{id}/events/stream?after=last_event")
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    updated_at: datetime


class JobList(BaseModel):
    items: list[Job]
    next_cursor: str | None = Field(description="pass as ?cursor= for the next page; null on the last page")


#: The kinds of a job's events (``Event.type``; ``GET /v1/jobs/{id}/events?type=``).
EventType = Literal["queued", "started", "progress", "retrying", "cancelling", "requeued", "succeeded", "failed",
                    "cancelled"]


class Event(BaseModel):
    """One entry of a job's history; ``seq`` increases by one per event of the job (the SSE id)."""

    seq: int
    job_id: str
    type: EventType = Field(description="retrying: a write failed for a moment (data: error, retry, delay_s); the "
                                        "job goes on from its last checkpoint")
    data: dict[str, Any]
    created_at: datetime


class EventList(BaseModel):
    items: list[Event]
    next_cursor: str | None = Field(description="the last seq returned; pass as ?after= (null when none were)")


class CurveRow(BaseModel):
    """One PPO iteration of the job's metrics.csv (other columns of the trainer come along)."""

    model_config = ConfigDict(extra="allow")

    iteration: int
    samples: int
    reward: float | None


class LearningCurve(BaseModel):
    job_id: str
    rows: list[CurveRow]


class PrimitiveSetSummary(BaseModel):
    id: str
    character: str
    model: str = Field("mcp", description="the pre-trained model: mcp, moe, latent, finetune, hierarchical or "
                                          "option_critic")
    k: int | None = Field(description="primitives (MCP, MOE, hierarchical) or options (option_critic); null for the "
                                      "latent and finetune models")
    state_size: int
    goal_size: int | None
    action_size: int
    bundled: bool = Field(description="shipped with primo (true) or uploaded (false)")
    licence: str | None = Field(None, description="the terms the set's weights are under, as its manifest "
                                                  "states them (they inherit those of the motion they were "
                                                  "trained on); null: none stated")
    created_at: datetime


class PrimitiveSet(PrimitiveSetSummary):
    manifest: dict[str, Any] = Field(description="the set's manifest.json")


class PrimitiveSetList(BaseModel):
    items: list[PrimitiveSetSummary]


class TaskInfo(BaseModel):
    name: str
    characters: list[str]
    description: str


class TaskList(BaseModel):
    items: list[TaskInfo]


class Health(BaseModel):
    status: Literal["ok"]
    version: str
    workers: int = Field(description="worker processes alive")
