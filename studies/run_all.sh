#!/usr/bin/env bash
# Regenerate every committed result from scratch (about 70 minutes on a 2-core machine; the
# stiffness study and studies/excursion_starts.py are most of it). Run from the repository
# root after `pip install -e '.[test]'`.
# The benchmark is separate and wants a quiet machine: ocp-toolbox bench --out results/bench,
# then ocp-toolbox report --readme README.md; so is python studies/ipopt_tuning.py (the direct
# backends' NLP settings timed, results/ipopt_tuning/).
set -euo pipefail
cd "$(dirname "$0")/.."
ocp-toolbox reference                                   # results/references.csv (tables use it)
for s in table1 pi_vs_T trajectories convergence pendulum stiffness_limit \
         experiments disturbance friction_model; do
    ocp-toolbox study "studies/$s.toml" --fresh -q
done
python studies/dof_scaling.py
python studies/minimality_check.py                      # results/minimality/
python studies/probe_check.py                           # results/probe_check/
python studies/kkt_scaling.py                           # results/kkt_scaling/
python studies/peer_accuracy.py                         # results/peer_accuracy/
python studies/rockit_build_cost.py                     # results/rockit_build/
python studies/descent_points.py                        # results/descent_points/
python studies/polish_pause.py                          # results/polish_pause/
python studies/long_horizons.py                         # results/long_horizons/ (wall times)
python studies/lowest_minimum.py                        # results/lowest_minimum/
python studies/descent_window.py                        # results/descent_window/
python studies/excursion_starts.py                      # results/lowest_minimum/excursions.md (35 min)
ocp-toolbox regress --update
ocp-toolbox report
ocp-toolbox report --readme README.md
