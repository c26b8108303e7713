#!/usr/bin/env bash
# One GPU session in one command: install, benchmark the warp backend and the learner on CUDA,
# then pre-train the humanoid for whatever time is left, with a checkpoint that resumes anywhere.
#
# usage: bench/gpu_session.sh OUT_DIR SECONDS [CLIP ...]
#   OUT_DIR  where the figures and the run go (created): machine.txt, env_throughput.json,
#            train_warp_N.json for N = 4096 8192 16384, train_native_cuda.json, pretrain/ (the run:
#            metrics.csv, checkpoint.safetensors, primitives/) and session.log
#   SECONDS  the whole script's wall-clock allowance; each benchmark has a fixed cap (below) and
#            pre-training gets the rest, less EXPORT_S to write the set
#   CLIP     clip files or folders to pre-train on (default data_fixtures/humanoid); the run
#            starts from a bundled set (--init; PRIMO_INIT)
# Environment:
#   PRIMO_KIT=DIR    install offline from DIR, for a machine that has torch with CUDA but no
#                    network: DIR/wheels/*.whl (pip --no-deps --target), DIR/warp_py.zip (warp-lang's
#                    wheel without warp/bin) and warp-lang's CUDA library gzipped, whole or split
#                    (DIR/warp.so.gz.0, .1, ...; concatenated in order, checked against the wheel's
#                    RECORD); warp-clang.so (Warp's CPU kernels) is left out. Without PRIMO_KIT the
#                    project is expected installed (`pip install -c requirements.lock -e '.[warp]'`
#                    over a CUDA build of torch)
#   PRIMO_LICENCE    the terms for the set's manifest (--licence), e.g. for Bandai Namco clips
#   PYTHON           the interpreter (default python3)
#   PRIMO_DEVICE     the learner's and warp's device (default cuda; cpu for a smoke run of this script)
#   PRIMO_SIZES      the worlds of the benchmarks (default "4096 8192 16384")
#   PRIMO_NATIVE_ENVS  the native backend's worlds in its training benchmark (default 1024)
#   PRIMO_ENV_STEPS  env steps (worlds x steps) per env-throughput measurement (default 40000)
#   PRIMO_PRESET     the pre-training preset (default fast_init_gpu)
#   PRIMO_INIT       the set to start from (default humanoid; humanoid_locomotion to go on with the
#                    shipped real-mocap set on its corpus, runs/locomotion_humanoid)
# A smoke run on a CPU: PRIMO_DEVICE=cpu PRIMO_SIZES=4 PRIMO_NATIVE_ENVS=4 PRIMO_ENV_STEPS=20 \
#   PRIMO_PRESET=tiny.toml bench/gpu_session.sh /tmp/smoke 600   (tiny.toml: a preset of 4 worlds)
# Every step runs under `timeout`; a step that fails is logged and the next one runs.
set -u
out=${1:?usage: bench/gpu_session.sh OUT_DIR SECONDS [CLIP ...]}
allowance=${2:?usage: bench/gpu_session.sh OUT_DIR SECONDS [CLIP ...]}
shift 2
clips=("$@")
[ ${#clips[@]} -gt 0 ] || clips=(data_fixtures/humanoid)
PY=${PYTHON:-python3}
DEVICE=${PRIMO_DEVICE:-cuda}
SIZES=${PRIMO_SIZES:-4096 8192 16384}
PRESET=${PRIMO_PRESET:-fast_init_gpu}
NATIVE_ENVS=${PRIMO_NATIVE_ENVS:-1024}
ENV_STEPS=${PRIMO_ENV_STEPS:-40000}
EXPORT_S=60
start=$(date +%s)
mkdir -p "$out"
log="$out/session.log"
cd "$(dirname "$0")/.."
export PYTHONUNBUFFERED=1

say() { echo "[$(( $(date +%s) - start )) s] $*" | tee -a "$log"; }
left() { echo $(( allowance - ($(date +%s) - start) )); }
step() {  # step NAME CAP_S OUTFILE CMD...: run CMD under min(CAP_S, time left), stdout to OUTFILE
  local name=$1 cap=$2 file=$3; shift 3
  local t; t=$(left); [ "$t" -lt "$cap" ] && cap=$t
  if [ "$cap" -le 10 ]; then say "$name: skipped (no time left)"; return 1; fi
  say "$name: start (cap ${cap} s)"
  timeout -s INT -k 20 "$cap" "$@" > "$file" 2>> "$log"
  local rc=$?
  say "$name: rc $rc"
  return $rc
}

if [ -n "${PRIMO_KIT:-}" ]; then
  site=/tmp/primo-site
  say "install from $PRIMO_KIT into $site"
  "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target "$site" \
      "$PRIMO_KIT"/wheels/*.whl >> "$log" 2>&1 || { say "pip install failed"; exit 1; }
  "$PY" -m zipfile -e "$PRIMO_KIT/warp_py.zip" "$site" && mkdir -p "$site/warp/bin" &&
      ls "$PRIMO_KIT"/warp.so.gz* | sort -V | xargs cat | gzip -dc > "$site/warp/bin/warp.so" ||
      { say "warp unpack failed"; exit 1; }
  "$PY" - "$site" <<'EOF' >> "$log" 2>&1 || { say "warp.so does not match warp-lang's RECORD (a part missing?)"; exit 1; }
import base64, hashlib, pathlib, sys
site = pathlib.Path(sys.argv[1])
record = next(site.glob("warp_lang-*.dist-info/RECORD")).read_text().splitlines()
want = next(line.split(",")[1] for line in record if line.startswith("warp/bin/warp.so,"))
digest = hashlib.sha256((site / "warp/bin/warp.so").read_bytes()).digest()
got = "sha256=" + base64.urlsafe_b64encode(digest).rstrip(b"=").decode()
sys.exit(0 if got == want else f"warp.so: {got}, RECORD: {want}")
EOF
  export PYTHONPATH="$PWD:$site${PYTHONPATH:+:$PYTHONPATH}"
fi

{
  nvidia-smi -L 2>&1
  "$PY" - <<'EOF'
import importlib.metadata as m, platform, torch
print("python", platform.python_version(), "torch", torch.__version__, "cuda", torch.cuda.is_available(),
      torch.cuda.get_device_name(0) if torch.cuda.is_available() else "")
for p in ("mujoco", "mujoco-warp", "warp-lang", "numpy"):
    print(p, m.version(p))
import warp
warp.config.quiet = True
warp.init()
print("warp devices", [str(d) for d in warp.get_devices()])
EOF
} > "$out/machine.txt" 2>&1
say "machine: $(tr '\n' ' ' < "$out/machine.txt")"

# The env alone, both backends, the same worlds (the first warp build compiles the kernels).
step env_throughput 240 "$out/env_throughput.json" \
    "$PY" bench/gpu_throughput.py --device "$DEVICE" --sizes $SIZES --env-steps "$ENV_STEPS" --threads 16 --json
# End-to-end training against raw MuJoCo Warp physics of the same worlds, in the same run.
for n in $SIZES; do
  step "train_warp_$n" 120 "$out/train_warp_$n.json" \
      "$PY" bench/train_throughput.py --backend warp --device "$DEVICE" --num-envs "$n" --steps-per-env 32 \
      --warmup 2 --iterations 6 --threads 16 --json
done
# The native backend's physics on 16 threads with the learner on the GPU.
step train_native_cuda 120 "$out/train_native_cuda.json" \
    "$PY" bench/train_throughput.py --backend native --device "$DEVICE" --num-envs "$NATIVE_ENVS" --steps-per-env 32 \
    --warmup 2 --iterations 6 --threads 16 --json

# Pre-training for the rest: Ctrl-C (SIGINT from timeout) checkpoints at the last iteration's end.
run="$out/pretrain"
args=(pretrain --character humanoid --clips "${clips[@]}" --preset "$PRESET" --init "${PRIMO_INIT:-humanoid}"
      --backend warp --device "$DEVICE" --seed 0 --out "$run" --no-progress)
[ -n "${PRIMO_LICENCE:-}" ] && args+=(--licence "$PRIMO_LICENCE")
resume=(); [ -f "$run/checkpoint.safetensors" ] && resume=(--resume)
t=$(( $(left) - EXPORT_S ))
if [ "$t" -gt 60 ]; then
  step pretrain "$t" "$out/pretrain.txt" "$PY" -m primo "${args[@]}" "${resume[@]}" --budget 1G
  # Export the set at the samples reached (--resume with that budget trains nothing more).
  samples=$("$PY" -c "import csv, sys; rows = list(csv.DictReader(open(sys.argv[1]))); print(rows[-1]['samples'])" \
      "$run/metrics.csv" 2>/dev/null)
  if [ -n "$samples" ]; then
    step export "$EXPORT_S" "$out/export.txt" "$PY" -m primo "${args[@]}" --resume --budget "$samples"
  fi
else
  say "pretrain: skipped (${t} s left)"
fi
say "done"
