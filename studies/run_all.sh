#!/usr/bin/env bash
# Regenerate every committed result from scratch (15-17 minutes on a 2-core machine; the
# stiffness study is most of it). Run from the repository root after `pip install -e .`.
# The benchmark is separate and wants a quiet machine: ocp-toolbox bench --out results/bench
set -euo pipefail
cd "$(dirname "$0")/.."
for s in table1 pi_vs_T trajectories convergence pendulum stiffness_limit \
         experiments disturbance friction_model; do
    ocp-toolbox study "studies/$s.toml" --fresh -q
done
python studies/dof_scaling.py
ocp-toolbox regress --update
ocp-toolbox report
