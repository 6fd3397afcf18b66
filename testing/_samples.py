"""Where the sample flights are, and their truth files.

The samples (``data/samples`` of the source tree, about 25 MB of MCAP) are not installed with
the package. :func:`find_samples_dir` looks, in this order, at:

1. ``option``: the pytest option ``--taqs-samples DIR`` or the ini key ``taqs_samples``;
2. the environment variable ``TAQS_SAMPLES``;
3. ``data/samples`` under the pytest root folder (a checkout of the toolkit itself);
4. ``data/samples`` of the source tree this package was installed from (an editable install).

The first that names a folder holding ``excitation.mcap`` wins; a named folder without it is an
error (not skipped: a test that silently finds nothing would pass).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from taqs.errors import ConfigError

__all__ = ["SAMPLES_ENV", "SAMPLE_NAMES", "find_samples_dir", "load_truth"]

#: the bundled sample flights (data/samples/README.md)
SAMPLE_NAMES = ("excitation", "hover_pd", "hover_robust", "hover_robust_json", "square",
                "takeoff_landing")

#: environment variable naming the samples folder
SAMPLES_ENV = "TAQS_SAMPLES"

_MARKER = "excitation.mcap"


def _ok(p: Path) -> bool:
    return (p / _MARKER).is_file()


def find_samples_dir(option: str | os.PathLike[str] | None = None,
                     rootdir: str | os.PathLike[str] | None = None) -> Path:
    """The folder of the sample flights (module docstring for the search order).

    Raises
    ------
    ConfigError
        A folder named by ``option`` or ``TAQS_SAMPLES`` that holds no samples, or none found.
    """
    for label, named in (("--taqs-samples / taqs_samples", option),
                         (SAMPLES_ENV, os.environ.get(SAMPLES_ENV) or None)):
        if named:
            p = Path(named).expanduser()
            if not _ok(p):
                raise ConfigError(f"{p}: named by {label} and holds no sample flights "
                                  f"({_MARKER} missing)")
            return p
    candidates = []
    if rootdir is not None:
        candidates.append(Path(rootdir) / "data" / "samples")
    candidates.append(Path(__file__).resolve().parent.parent / "data" / "samples")
    for p in candidates:
        if _ok(p):
            return p
    raise ConfigError("the TAQS sample flights were not found: pass --taqs-samples DIR (or "
                      f"set the ini key taqs_samples or ${SAMPLES_ENV}) to the data/samples "
                      "folder of a toolkit checkout")


def load_truth(path: str | os.PathLike[str] | Mapping[str, Any]) -> dict[str, float]:
    """The true parameters of a ``NAME.truth.json`` (or its loaded dict), by PARAMS.json name."""
    doc: Mapping[str, Any]
    if isinstance(path, Mapping):
        doc = path
    else:
        try:
            doc = json.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{path}: not a readable truth file ({exc})") from None
    params = doc.get("parameters")
    if not isinstance(params, Mapping):
        raise ConfigError(f"{path}: no 'parameters' object (format taqs.sim.truth)")
    return {str(k): float(v["value"]) for k, v in params.items()
            if isinstance(v, Mapping) and isinstance(v.get("value"), (int, float))}
