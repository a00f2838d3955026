"""The accuracy sweep of issue 13 as a table: per backend, over every case of
results/references.csv and pi_tol = 1e-6, 1e-8 and the default (neither nodes nor pi_tol),
all from a cold start, the counts of outcomes, the worst true error / pi_tol and the smallest
estimate / true error. It runs the loop of ``pytest -m slow tests/test_accuracy.py`` (whose
assertions hold these to the targets) and prints what it measured (about 3 minutes).

    python studies/accuracy_sweep.py
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import test_accuracy as ta  # noqa: E402


def main() -> None:
    print("| backend | met | other extremal | not converged | worst true error / pi_tol "
          "| smallest estimate / true error |")
    print("|---|---|---|---|---|---|")
    for backend in ta.BACKENDS:
        counts = {"met": 0, "other extremal": 0, "not converged": 0}
        worst, smallest = 0.0, float("inf")
        for case in ta.REFS:
            for pi_tol in (1e-6, 1e-8, None):
                what, sol, err = ta.outcome(case, backend, pi_tol)
                counts[what] += 1
                if what == "met":
                    tol = ta.accuracy.DEFAULT_PI_TOL if pi_tol is None else pi_tol
                    worst = max(worst, err / tol)
                    if err > 1e-12:
                        smallest = min(smallest, sol.pi_error_estimate / err)
        print(f"| {backend} | {counts['met']} | {counts['other extremal']} | "
              f"{counts['not converged']} | {worst:.2f} | {smallest:.2f} |", flush=True)


if __name__ == "__main__":
    main()
