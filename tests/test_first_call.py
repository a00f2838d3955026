"""What a first call pays: importing the package and a CHFE solve in a fresh process load only
what that solve needs. SciPy's interpolate, optimize and integrate modules take about 0.5 s to
import together (measured: ``python -X importtime -c "import ocp_toolbox"`` went from 1.2 to
0.8 s when they became lazy); only the collocation solution, the peers and some estimates use
them, and they import them where they do."""
from __future__ import annotations

import json
import subprocess
import sys

from conftest import ROOT

HEAVY = ("scipy.interpolate", "scipy.optimize", "scipy.integrate", "matplotlib", "rockit")

PROBE = f"""
import json, sys
import ocp_toolbox as ot
heavy = {HEAVY!r}
after_import = [m for m in heavy if m in sys.modules]
p = ot.load_problem({str(ROOT / "studies" / "problems" / "two_link.toml")!r})
s = ot.solve(p, backend="chfe", nodes=25)
values = (s.pi, s.minimality, s.pi_error_estimate)
print(json.dumps({{"import": after_import, "solve": [m for m in heavy if m in sys.modules],
                  "converged": s.converged}}))
"""


def test_a_chfe_solve_in_a_fresh_process_imports_no_other_backends_dependencies():
    proc = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["converged"]
    assert out["import"] == []
    assert out["solve"] == []
