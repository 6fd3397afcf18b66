"""Run the benchmarks: ``python -m benchmarks`` (all) or ``python -m benchmarks NAME ...``."""

from __future__ import annotations

import importlib
import pkgutil
import sys
from pathlib import Path


def available() -> list[str]:
    here = Path(__file__).parent
    return sorted(m.name[len("bench_"):] for m in pkgutil.iter_modules([str(here)])
                  if m.name.startswith("bench_"))


def main(argv: list[str]) -> int:
    names = [a for a in argv if not a.startswith("-")] or available()
    rest = [a for a in argv if a.startswith("-")]
    unknown = sorted(set(names) - set(available()))
    if unknown:
        print(f"benchmarks: unknown {', '.join(unknown)}; available: {', '.join(available())}",
              file=sys.stderr)
        return 64
    for name in names:
        importlib.import_module(f"benchmarks.bench_{name}").main(rest)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
