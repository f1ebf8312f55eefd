#!/usr/bin/env bash
# A share of a MuJoCo reproduction grid on a lent machine with many cores (the device tool's 16-core box),
# within one call's time limit. Finished runs come back under $OUT; a run cut off by the limit is lost, as in
# any interrupted reproduction, and is trained again by the next call or by the grid at home.
#
# Here, once (PyPI): the packages the lent machine lacks, as wheels for its Python, into .whl/ (git ignores it):
#     bash benchmarks/device_grid.sh fetch
# There (the device tool's run; carry [".whl"], timeout_s 600): the experiment, env steps per run, and the
# seconds to train before stopping (leave a minute of the call's limit for the install and the copy):
#     bash benchmarks/device_grid.sh run mujoco-delayed 1000000 500 [GRID]
# GRID (default docs/reproduction-1m) is where the runs already finished are, which it skips.
# Here, after it: the returned runs join the committed ones, and the report is written over all of them:
#     bash benchmarks/device_grid.sh merge FILES_AT docs/reproduction-1m mujoco-delayed 1000000
#
# The lent machine's image has torch, numpy, matplotlib, tqdm and pyyaml but not gymnasium or MuJoCo, and no
# network. `rewardlab reproduce --no-record` needs nothing else (no database package). Runs train on its CPUs
# (CUDA hidden: these networks are small, and the grid trained here ran on CPUs too).
set -euo pipefail
cd "$(dirname "$0")/.."

WHEELS=.whl
# gymnasium and MuJoCo at the versions this project was measured with; MuJoCo's viewer extras are not needed.
PACKAGES=(gymnasium==1.4.0 farama-notifications==0.0.6 mujoco==4.2.0 mujoco-core==4.2.0 glfw==2.11.1
  pyopengl==4.0.0)
PYTHON_VERSION=${DEVICE_PYTHON_VERSION:-3.12}  # the lent machine's python3

case "${1:-}" in
fetch)
  python3 -m pip download --quiet --no-deps --only-binary=:all: --python-version "$PYTHON_VERSION" \
    --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 \
    --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 --platform manylinux1_x86_64 \
    -d "$WHEELS" "${PACKAGES[@]}"
  du -sh "$WHEELS"
  ;;
run)
  experiment=$2 steps=$3 seconds=$4 grid=${5:-docs/reproduction-1m}
  out=${OUT:?run this through the device tool, which sets OUT}
  python3 -m pip install --quiet --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target /tmp/site "$WHEELS"/*.whl
  export PYTHONPATH="/tmp/site:$PWD" CUDA_VISIBLE_DEVICES=""
  started=$(mktemp)
  echo "$(nproc) cores; training $experiment at $steps steps for up to $seconds s"
  # timeout stops the whole process group: every job, and the run each was in the middle of.
  status=0
  timeout "$seconds" python3 benchmarks/reproduce_grid.py --experiments "$experiment" --steps "$steps" \
    --jobs "$(nproc)" --out "$grid" || status=$?
  mkdir -p "$out/runs"
  if [ -d "$grid/$experiment/runs" ]; then
    find "$grid/$experiment/runs" -name '*.csv.gz' -newer "$started" -exec cp {} "$out/runs/" \;
  fi
  echo "grid exit $status; $(find "$out/runs" -name '*steps.csv.gz' | wc -l) runs finished this call"
  ;;
merge)
  returned=$2 into=$3 experiment=$4 steps=$5
  mkdir -p "$into/$experiment/runs"
  cp -n "$returned"/runs/*.csv.gz "$into/$experiment/runs/"
  python3 -c "import sys, core; print(core.write_report(core.EXPERIMENTS[sys.argv[1]], out_dir=sys.argv[2], \
steps=int(sys.argv[3])).table)" "$experiment" "$into" "$steps"
  ;;
*)
  sed -n 2,17p "$0"
  exit 2
  ;;
esac
