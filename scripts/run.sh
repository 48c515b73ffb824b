#!/usr/bin/env bash
# The two commands of the README:
#   bash scripts/run.sh demo   # set up, then the scripted expert assembles one_leg and writes outputs/one_leg_expert.mp4
#   bash scripts/run.sh test   # set up, then run the test suite
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl} HF_HUB_OFFLINE=${HF_HUB_OFFLINE:-1}
case "${1:-}" in
  demo) shift; exec .venv/bin/python -m lerobot_juicer.envs.expert --task one_leg --episodes 1 --seed 0 \
          --video outputs/one_leg_expert.mp4 "$@" ;;
  test) shift; exec .venv/bin/python -m pytest -q -p no:cacheprovider "$@" ;;
  *) echo "usage: bash scripts/run.sh demo|test [extra args]" >&2; exit 2 ;;
esac
