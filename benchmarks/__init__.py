"""Benchmarks, run on demand: ``python -m benchmarks [NAME ...]``.

Each ``benchmarks/bench_<name>.py`` has ``main(argv) -> None`` that measures its subject and a
baseline *in the same run* and prints a table through :func:`benchmarks.table.print_table`
(value, unit, baseline, ratio). Never run from the test suite: this machine is shared and noisy.
"""
