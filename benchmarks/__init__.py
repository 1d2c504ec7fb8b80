"""The benchmarks: speed and quality, each a script printing one JSON line last.

Every script runs as a plain path (``.venv/bin/python benchmarks/verified_eval.py --parts 100 ...``,
as README.md and docs/ call them) and imports as a module (``benchmarks.verified_eval``, as the
tests do). What they share is written once:

* :mod:`benchmarks.common`: the command line's common arguments (parts, trials, seed, workers,
  out, families, models, the verification's K and M, ...), an evaluation's ``EvalConfig`` made
  from them, the families and their task metrics, a variant's summary row, the one JSON line last;
* :mod:`benchmarks.lean`: the paired evaluation with only the variants a benchmark needs;
* :mod:`benchmarks.paired_rules`: ranking rules compared paired on the same trials;
* :mod:`benchmarks.hostile_campaign`: the hostile-user campaign's runner, its cases the data files
  of ``benchmarks/hostile_cases/`` (``benchmarks/hostile.py`` runs it).
"""
