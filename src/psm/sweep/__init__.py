"""Tolerance sweeps of a design, the analytic side: the points of a sample plan
(:mod:`psm.sweep.sampling`), the metrics of one perturbed design from the exact model
(:mod:`psm.sweep.metrics`, no URDF, no engine) and the specs they are judged by
(:mod:`psm.sweep.specs`). This package is part of the analytic core (it imports no engine
and nothing of :mod:`psm.validation`); running a sweep on the Dask task graph, its table,
statistics, figures and report are :mod:`psm.validation.sweep_run` and its neighbours.
"""
