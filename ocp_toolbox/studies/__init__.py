"""Studies: sweeps of problems x backends x horizons x starts, run in parallel, with their
tables and figures (``ocp-toolbox study STUDY.toml``).

* :mod:`.spec` — the study file (its format is documented there), one loader for every kind;
* :mod:`.fields` — the values of study files (backend names, starts, nodes rules, sweeps);
* :mod:`.problems` — the problems of a study, cached by content, and their digest in case ids;
* :mod:`.expand` — a solve study's cases (problems x backends x nodes x starts x T);
* :mod:`.kinds` — the study kinds, one class a module (registry ``KINDS``): columns, checks,
  measures, tables and figures;
* :mod:`.runner` — :func:`run_study`: resumable, parallel, atomic results, interruptible;
* :mod:`.worker` — what a worker does with a group of dependent cases;
* :mod:`.executors` — local processes, in-process, or dask.distributed;
* :mod:`.results` — the ``cases.csv`` columns;
* :mod:`.figures` — the figures of the solve kinds;
* :mod:`.regression` — the golden PI values (``ocp-toolbox regress``);
* :mod:`.report` — refresh the generated blocks of ``results/README.md``.
"""
from .runner import StudyInterrupted, StudyResult, run_study
from .loader import load_study
from .spec import Case, StudySpec

__all__ = ["run_study", "load_study", "StudySpec", "StudyResult", "StudyInterrupted", "Case"]
