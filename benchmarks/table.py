"""One table format for every benchmark: value against a baseline measured in the same run."""

from __future__ import annotations

import platform
import sys
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["Row", "print_table"]


@dataclass(frozen=True)
class Row:
    """One measured quantity. ``higher_is_better`` orients the ratio (value/baseline or inverse)."""

    name: str
    value: float
    unit: str
    baseline_name: str = ""
    baseline: float | None = None
    higher_is_better: bool = True
    target: str = ""

    @property
    def ratio(self) -> float | None:
        if self.baseline is None or self.baseline == 0 or self.value == 0:
            return None
        return self.value / self.baseline if self.higher_is_better else self.baseline / self.value


def _fmt(x: float | None) -> str:
    if x is None:
        return "-"
    if abs(x) >= 1e5 or (abs(x) < 1e-2 and x != 0):
        return f"{x:.3g}"
    return f"{x:,.2f}"


def print_table(title: str, rows: Sequence[Row], file=None) -> None:
    """Print ``rows`` as a Markdown table, with the machine it ran on."""
    out = file or sys.stdout
    print(f"\n## {title}  ({platform.python_implementation()} {platform.python_version()}, "
          f"{platform.machine()})", file=out)
    print("| measure | value | unit | baseline | baseline value | ratio (x better) | target |",
          file=out)
    print("| --- | ---: | --- | --- | ---: | ---: | --- |", file=out)
    for r in rows:
        print(f"| {r.name} | {_fmt(r.value)} | {r.unit} | {r.baseline_name or '-'} | "
              f"{_fmt(r.baseline)} | {_fmt(r.ratio)} | {r.target or '-'} |", file=out)
