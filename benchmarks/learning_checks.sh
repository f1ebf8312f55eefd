#!/usr/bin/env bash
# The learning checks too long for the default suite (marked slow): the implicit method's verdicts on CartPole
# over three seeds, by majority (tests/smoke/test_implicit_learning.py), and PPO solving CartPole and the
# continuous CartPole within 100k steps (tests/smoke/test_learning.py). About 11 min on one core.
# Run from the repository root: bash benchmarks/learning_checks.sh [extra pytest arguments]
set -euo pipefail
cd "$(dirname "$0")/.."
exec pytest -m slow -p no:cacheprovider tests "$@"
