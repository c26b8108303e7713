"""``primo serve`` (the job service) and ``primo jobs ...`` (its client: submit, list, show,
watch, cancel, delete, download)."""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from primo.commands.arguments import key_value, parse_samples

DATA_DIR_ENV = "PRIMO_DATA_DIR"
# Jobs' figures shown by `list` and `show`, in order.
SHOWN = ("status", "task", "primitive_set", "mode", "budget", "samples", "reward", "episode_length", "eta_s",
         "attempt", "seed", "preset", "overrides", "metadata", "error", "artifacts", "created_at", "started_at",
         "finished_at")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "serve", help="run the job service (HTTP API; OpenAPI docs at /docs, a dashboard at /)",
        description="Serve the job API: primitive sets (the bundled ones, and uploads) and transfer-task gating "
                    "training jobs run by a pool of worker processes. The SQLite job store and every job's files "
                    "live in --data-dir; a restarted server resumes the jobs it was running from their last "
                    "checkpoints. With PRIMO_API_KEY set, every /v1 request needs 'Authorization: Bearer KEY' "
                    "or 'X-API-Key: KEY'.")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1: this machine only; 0.0.0.0 for every interface)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (default 8000)")
    p.add_argument("--data-dir", type=Path, default=Path(os.environ.get(DATA_DIR_ENV, "primo-data")),
                   help=f"folder of the job store and job files (default ${DATA_DIR_ENV} or ./primo-data)")
    p.add_argument("--workers", type=int, default=1, help="training worker processes, jobs run at once (default 1)")
    p.add_argument("--max-queued", type=int, default=64,
                   help="queued jobs beyond which a submission is refused with 429 (default 64)")
    p.add_argument("--max-streams", type=int, default=1024,
                   help="event streams open at once, in total (default 1024; 429 beyond)")
    p.add_argument("--max-streams-per-client", type=int, default=256,
                   help="event streams open at once per client address (default 256; 429 beyond)")
    p.add_argument("--backend", default="native",
                   help="physics backend of every job: native (default; MuJoCo's batch on the CPU) or warp (MuJoCo "
                        "Warp, on --device)")
    p.add_argument("--device", default="cpu",
                   help="where the workers' learners (and the warp backend's physics) run: cpu (default) or cuda")
    p.add_argument("--executor", default=os.environ.get("PRIMO_EXECUTOR", "local"), choices=("local", "ray"),
                   help="where jobs run: local (default; --workers processes here) or ray (each job a Ray actor on "
                        "the cluster at --ray-address, with the CPUs and GPUs it asks for; pip install \"primo[ray]\"); "
                        "default $PRIMO_EXECUTOR")
    p.add_argument("--ray-address", default=os.environ.get("PRIMO_RAY_ADDRESS"), metavar="ADDR",
                   help="the Ray cluster, HOST:PORT of its head (default $PRIMO_RAY_ADDRESS, else Ray's auto: "
                        "$RAY_ADDRESS or the cluster `ray start --head` started on this machine)")
    p.add_argument("--log-level", default="info", choices=("critical", "error", "warning", "info", "debug"),
                   help="server log level (default info)")
    p.set_defaults(run=run_serve)

    client = argparse.ArgumentParser(add_help=False)
    client.add_argument("--url", help="the service (default $PRIMO_URL or http://127.0.0.1:8000)")
    client.add_argument("--api-key", help="the service's API key (default $PRIMO_API_KEY)")

    jobs = sub.add_parser("jobs", help="submit, list, show, watch, cancel, delete and download service jobs; upload and delete primitive sets",
                          description="Talk to a running `primo serve`.")
    jsub = jobs.add_subparsers(dest="jobs_command", metavar="ACTION", required=True)

    p = jsub.add_parser("submit", parents=[client], help="queue a transfer-task training job",
                        description="Queue a job that trains a gating network for TASK over a frozen primitive set. "
                                    "Prints the job (or, with --watch, follows it to its end).")
    p.add_argument("--task", required=True, help="transfer task, e.g. heading")
    p.add_argument("--primitive-set", default="humanoid",
                   help="id of a registered primitive set (default humanoid, the bundled one)")
    p.add_argument("--mode", default="gating", choices=("gating", "gating+primitives"),
                   help="train the gating network only (default) or fine-tune the primitives too")
    p.add_argument("--budget", type=parse_samples, required=True, help="environment steps, e.g. 200k or 5M")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--preset", help="hyperparameter preset (default: the service's, fast_transfer)")
    p.add_argument("--override", type=key_value, action="append", default=[], metavar="KEY=VALUE",
                   help="a preset setting, e.g. num_envs=8 (repeatable)")
    p.add_argument("--metadata", type=key_value, action="append", default=[], metavar="KEY=VALUE",
                   help="a label stored with the job, e.g. experiment=first (repeatable)")
    p.add_argument("--cpus", type=float, help="CPU cores the job asks of its node (default the service's, 1)")
    p.add_argument("--gpus", type=float, help="GPUs the job asks of its node (default the service's: 1 on cuda, "
                                              "else 0); on a Ray cluster the job lands on a node that has them")
    p.add_argument("--idempotency-key", help="a key of your choice: resubmitting with it returns the same job")
    p.add_argument("--watch", action="store_true", help="then follow the job with a progress bar until it ends")
    p.add_argument("--json", action="store_true", help="print the job as JSON")
    p.set_defaults(run=run_submit)

    p = jsub.add_parser("list", parents=[client], help="list jobs, oldest first (--newest: latest first)",
                        description="List jobs in submission order (or newest first), one line each.")
    p.add_argument("--status", choices=("queued", "running", "cancelling", "succeeded", "failed", "cancelled"),
                   help="only jobs in this state")
    p.add_argument("--limit", type=int, default=50, help="jobs per page (default 50, at most 200)")
    p.add_argument("--cursor", help="the next_cursor a previous page printed (with the same --newest)")
    p.add_argument("--newest", action="store_true", help="newest first")
    p.add_argument("--json", action="store_true", help="print the page as JSON")
    p.set_defaults(run=run_list)

    p = jsub.add_parser("show", parents=[client], help="show one job", description="Show where a job stands.")
    p.add_argument("job_id", metavar="JOB", help="job id (job_...)")
    p.add_argument("--json", action="store_true", help="print the job as JSON")
    p.set_defaults(run=run_show)

    p = jsub.add_parser("watch", parents=[client], help="follow a job live (progress bar) until it ends",
                        description="Follow a job's event stream with a progress bar over its budget. Exits 0 when "
                                    "the job succeeds, 1 when it fails or is cancelled. Survives a server restart.")
    p.add_argument("job_id", metavar="JOB", help="job id")
    p.add_argument("--json", action="store_true", help="print each event as a JSON line instead of a bar")
    p.set_defaults(run=run_watch)

    p = jsub.add_parser("cancel", parents=[client], help="cancel a queued or running job",
                        description="Cancel a job: a queued one at once, a running one at its next iteration.")
    p.add_argument("job_id", metavar="JOB", help="job id")
    p.set_defaults(run=run_cancel)

    p = jsub.add_parser("delete", parents=[client], help="delete a finished job and its files",
                        description="Delete a succeeded, failed or cancelled job: its record, events, checkpoint, "
                                    "curves and artifact. Download what you want to keep first. A queued or "
                                    "running job is refused: cancel it first.")
    p.add_argument("job_id", metavar="JOB", help="job id")
    p.set_defaults(run=run_delete)

    p = jsub.add_parser("download", parents=[client], help="download a job's artifact, checkpoint or curve",
                        description="Save a job's files into --out. By default the trained gating artifact "
                                    "(gating.safetensors and manifest.json, and primitives.safetensors in mode "
                                    "gating+primitives): a folder `primo eval --gating` and `evaluate_gating` evaluate.")
    p.add_argument("job_id", metavar="JOB", help="job id")
    p.add_argument("--file", dest="files", action="append",
                   choices=("gating.safetensors", "manifest.json", "primitives.safetensors", "checkpoint.safetensors",
                            "metrics.csv", "learning_curve.png"),
                   help="a file to download instead (repeatable)")
    p.add_argument("--out", type=Path, help="folder to write into (default ./JOB)")
    p.set_defaults(run=run_download)

    p = jsub.add_parser("upload", parents=[client], help="register a primitive set with the service",
                        description="Upload a primitive set (a folder with manifest.json and "
                                    "primitives.safetensors, e.g. a `primo pretrain` run's primitives/, or a "
                                    ".zip/.tar/.tar.gz of one). The service checks it against its manifest and "
                                    "prints its id (derived from its content), to pass as --primitive-set.")
    p.add_argument("path", type=Path, metavar="SET", help="the set's folder or archive")
    p.add_argument("--json", action="store_true", help="print the registered set as JSON")
    p.set_defaults(run=run_upload)

    p = jsub.add_parser("delete-set", parents=[client], help="delete an uploaded primitive set",
                        description="Delete a primitive set uploaded with `primo jobs upload`, with its files. "
                                    "Bundled sets cannot be deleted, nor a set while a queued or running job "
                                    "trains over it. Finished jobs keep their artifacts.")
    p.add_argument("set_id", metavar="SET", help="the set's id (CHARACTER-HASH, as upload printed it)")
    p.set_defaults(run=run_delete_set)


def run_serve(args) -> int:
    from service.config import Settings
    from service.lock import DataDirBusy, DataDirLock

    if not 0 < args.port < 65536:
        raise ValueError(f"--port must be 1 to 65535, got {args.port}")
    if min(args.workers, args.max_queued, args.max_streams, args.max_streams_per_client) < 1:
        raise ValueError("--workers, --max-queued, --max-streams and --max-streams-per-client must be at least 1")
    from imitation.envs.physics import BACKENDS, DEVICES  # names only: no physics, no torch
    if args.backend not in BACKENDS or args.device not in DEVICES:
        raise ValueError(f"--backend is one of {', '.join(BACKENDS)} and --device one of {', '.join(DEVICES)}; got "
                         f"{args.backend!r} and {args.device!r}")
    if args.backend == "native" and args.device != "cpu":
        print(f"primo serve: the native backend's physics stays on the CPU; the learners run on {args.device}",
              file=sys.stderr)
    settings = Settings.from_env(args.data_dir, workers=args.workers, max_queued=args.max_queued,
                                 max_streams=args.max_streams, max_streams_per_client=args.max_streams_per_client,
                                 backend=args.backend, device=args.device, executor=args.executor,
                                 ray_address=args.ray_address)
    if settings.executor not in ("local", "ray"):
        raise ValueError(f"--executor (or $PRIMO_EXECUTOR) is local or ray, got {settings.executor!r}")
    if settings.executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            from service.executors import RAY_MISSING
            print(f"primo serve: {RAY_MISSING}", file=sys.stderr)
            return 1
        from service.executors.ray_executor import connect
        connect(settings)  # here, so that a cluster not there is one line and exit 1
    try:
        lock = DataDirLock(settings.data_dir).acquire()
    except DataDirBusy as e:
        print(f"primo serve: {e}", file=sys.stderr)
        return 1
    if settings.executor == "local" and settings.db_path.is_file():
        from service.executors import on_ray
        from service.store import JobStore
        followed = on_ray(JobStore(settings.db_path))
        if followed:
            lock.release()
            print(f"primo serve: {len(followed)} job(s) of {settings.data_dir} run on a Ray cluster "
                  f"({', '.join(followed[:3])}{', ...' if len(followed) > 3 else ''}): serve it with --executor ray "
                  "to follow them (local workers would run them a second time)", file=sys.stderr)
            return 1
    if args.host not in ("127.0.0.1", "localhost", "::1") and not settings.api_key:
        print(f"primo serve: warning: listening on {args.host} without an API key (set PRIMO_API_KEY)",
              file=sys.stderr)
    print(f"primo service on http://{args.host}:{args.port} (dashboard at /, API docs at /docs), data in {settings.data_dir}, " +
          (f"jobs on the Ray cluster at {settings.ray_address or 'auto'}" if settings.executor == "ray" else
             f"{settings.workers} worker(s)") + f" on {settings.backend} physics, learners on {settings.device}",
          file=sys.stderr)
    # Imported once the data dir is ours: a refused second server answers at once.
    import uvicorn

    from service.app import create_app
    try:
        # An open event stream (a `primo jobs watch`) would hold a graceful shutdown forever; its
        # client reconnects to the next server with Last-Event-ID anyway.
        uvicorn.run(create_app(settings, lock), host=args.host, port=args.port, log_level=args.log_level,
                    timeout_graceful_shutdown=3)
    finally:
        lock.release()
    return 0


def _client(args):
    from service.client import Client
    return Client(args.url, args.api_key)


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}"
    if isinstance(value, list):
        return ", ".join(map(str, value)) or "-"
    if isinstance(value, dict):
        return json.dumps(value) if value else "-"
    return str(value)


def _print_job(job: dict) -> None:
    print(job["id"])
    for key in SHOWN:
        value = job.get(key)
        if key == "error" and value:
            value = f"{value['code']}: {value['message']}"
        print(f"  {key:<15}{_fmt(value)}")


def run_submit(args) -> int:
    with _client(args) as client:
        job = client.submit(args.task, args.primitive_set, args.budget, mode=args.mode, seed=args.seed,
                            preset=args.preset, overrides=dict(args.override), metadata=dict(args.metadata),
                            idempotency_key=args.idempotency_key,
                            resources={k: v for k, v in (("cpus", args.cpus), ("gpus", args.gpus)) if v is not None}
                            or None)
        if args.json:
            print(json.dumps(job))
        else:
            print(f"submitted {job['id']} ({job['status']}): {job['task']} over {job['primitive_set']}, "
                  f"{job['budget']} environment steps")
        if args.watch:
            return _watch(client, job["id"], as_json=args.json)
    return 0


def run_list(args) -> int:
    with _client(args) as client:
        page = client.jobs(args.status, args.cursor, args.limit, order="newest" if args.newest else None)
    if args.json:
        print(json.dumps(page))
        return 0
    print(f"{'id':<22}{'status':<12}{'task':<10}{'primitive set':<24}{'env steps':>20}{'reward':>8}  created")
    for job in page["items"]:
        steps = f"{job['samples']}/{job['budget']}"
        print(f"{job['id']:<22}{job['status']:<12}{job['task']:<10}{job['primitive_set']:<24}{steps:>20}"
              f"{_fmt(job['reward']):>8}  {job['created_at'][:19]}")
    if page["next_cursor"]:
        print(f"more: {'--newest ' if args.newest else ''}--cursor {page['next_cursor']}")
    return 0


def run_show(args) -> int:
    with _client(args) as client:
        job = client.job(args.job_id)
    if args.json:
        print(json.dumps(job))
    else:
        _print_job(job)
    return 0


def run_watch(args) -> int:
    with _client(args) as client:
        return _watch(client, args.job_id, as_json=args.json)


def _watch(client, job_id: str, as_json: bool) -> int:
    """Follow ``job_id`` to its end: 0 when it succeeded, else a ValueError saying how it ended."""
    from tqdm import tqdm
    job = client.job(job_id)
    bar = None if as_json else tqdm(total=job["budget"], unit="step", unit_scale=True, desc=job_id, dynamic_ncols=True)
    last = None
    try:
        for event in client.follow(job_id):
            last = event
            if as_json:
                print(json.dumps(event), flush=True)
                continue
            data = event["data"]
            if "samples" in data and data["samples"] is not None:
                bar.update(max(0, min(data["samples"], bar.total) - bar.n))
            if event["type"] == "progress" and data.get("reward") is not None:
                bar.set_postfix(reward=f"{data['reward']:.3f}", refresh=False)
            elif event["type"] == "retrying":
                bar.write(f"{job_id}: retry {data.get('retry')} in {data.get('delay_s')} s after {data.get('error')}")
            elif event["type"] in ("started", "requeued", "cancelling"):
                detail = f"attempt {data['attempt']}" if event["type"] == "started" else data.get("reason", "")
                bar.write(f"{job_id}: {event['type']} {detail}".rstrip())
    finally:
        if bar is not None:
            bar.close()
    if last is None:
        job = client.job(job_id)
        status = job["status"]
    else:
        status = last["type"]
    if status == "succeeded":
        if not as_json:
            final = client.job(job_id)
            print(f"{job_id} succeeded: {final['samples']} environment steps, reward/step {_fmt(final['reward'])}; "
                  f"artifacts: {', '.join(final['artifacts'])}")
        return 0
    job = client.job(job_id)
    reason = f": {job['error']['code']}: {job['error']['message']}" if job.get("error") else ""
    raise ValueError(f"job {job_id} {status}{reason}")


def run_cancel(args) -> int:
    with _client(args) as client:
        job = client.cancel(args.job_id)
    print(f"{job['id']}: {job['status']}")
    return 0


def run_delete(args) -> int:
    with _client(args) as client:
        client.delete(args.job_id)
    print(f"{args.job_id}: deleted")
    return 0


def run_delete_set(args) -> int:
    with _client(args) as client:
        client.delete_primitive_set(args.set_id)
    print(f"{args.set_id}: deleted")
    return 0


def run_upload(args) -> int:
    if not args.path.exists():
        raise ValueError(f"{args.path}: no such primitive set folder or archive")
    with _client(args) as client:
        registered = client.upload_primitive_set(args.path)
    if args.json:
        print(json.dumps(registered))
    else:
        print(f"{registered['id']}: {registered.get('character', '')} primitive set registered")
    return 0


def run_download(args) -> int:
    out = args.out or Path(args.job_id)
    with _client(args) as client:
        job = client.job(args.job_id)
        names = args.files or [n for n in ("gating.safetensors", "manifest.json", "primitives.safetensors")
                               if n in job["artifacts"]]
        if not names:
            raise ValueError(f"job {args.job_id} has no artifact yet (status {job['status']}); "
                             "--file checkpoint.safetensors or metrics.csv may be there")
        out.mkdir(parents=True, exist_ok=True)
        for name in names:
            print(client.download(args.job_id, name, out / name))
    return 0
