"""Benchmarks: ``python -m bench NAME`` (or ``all``); each prints its figures beside its baseline's,
measured in the same run on the same data, and records them on ``docs/benchmarks.md`` (:mod:`bench.page`)."""
