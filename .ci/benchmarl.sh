#!/usr/bin/env bash
# CI: BenchMARL in a venv of its own (it pins torchrl<0.12, older than the [clients] extra's), the
# way docs/clients.md installs it: torch 2.13.0 first and pinned again beside BenchMARL (whose
# torchvision would otherwise pull a CUDA build of torch), then the package with its test extra.
# Runs tests/test_benchmarl.py: one MAPPO iteration on the shielded env, its logs checked for the
# cost and the shield's report.
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$(pwd)
export MPLBACKEND=Agg PIP_DISABLE_PIP_VERSION_CHECK=1 SWARM_COV_REQUIRE_BENCHMARL=1
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
export XDG_CACHE_HOME="$work/cache"
start=$SECONDS
python3 -m venv "$work/venv"
py="$work/venv/bin/python"
"$py" -m pip install -q torch==2.13.0
"$py" -m pip install -q -e "$repo[test,benchmarl]" torch==2.13.0
"$py" -c "import torch; assert torch.__version__.startswith('2.13.0'), torch.__version__"
"$py" -m pytest -q -p no:cacheprovider tests/test_benchmarl.py tests/test_clients.py -k "benchmarl"
echo "benchmarl: ok in $((SECONDS - start)) s"
