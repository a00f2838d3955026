"""Studies: sweeps of problems x backends x horizons x starts, run in parallel, with their
tables and figures (``ocp-toolbox study STUDY.toml``).

* :mod:`.spec` — the study file (its format is documented there) and its cases;
* :mod:`.runner` — :func:`run_study`: resumable, parallel, atomic results;
* :mod:`.worker` — what a worker does with a group of dependent cases;
* :mod:`.executors` — local processes, in-process, or dask.distributed;
* :mod:`.results` — the ``cases.csv`` columns and the extremal flag;
* :mod:`.kinds` — the analyses (``kind = ...``): tables and figures;
* :mod:`.regression` — the golden PI values (``ocp-toolbox regress``);
* :mod:`.report` — refresh the generated blocks of ``results/README.md``.
"""
from .runner import StudyResult, run_study
from .spec import Case, StudySpec, load_study

__all__ = ["run_study", "load_study", "StudySpec", "StudyResult", "Case"]
