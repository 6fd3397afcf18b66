"""Regenerate the sample flights in ``data/samples``: ``python -m taqs.sim.make_samples``.

Each sample is one :func:`sim.simulate` call with a fixed seed, written with
``flightlog.write_flight`` (zstd chunks) plus its truth (``<stem>.truth.json``). The list below
is the one place the samples are defined; ``data/samples/README.md`` describes them.

Options: ``--out DIR`` (default ``data/samples`` of the repository), ``--only NAME ...``,
``--world hard|kind`` (the world the samples fly, ``sim.simulate(world=...)``; default and
committed: ``hard``, the gyro in the rate loop, turbulence and prop-wash torques and rotor scatter
that a real vehicle has (issue 12, docs/deviations.md "The hard world"); ``kind``, the world
without them, stays for comparison and is never committed),
``--check`` (write nothing; exit 1 if a committed sample decodes to another flight than the
code makes now (values beyond ``SAME_FLIGHT_RTOL`` of each column's scale), e.g. after a change of the controller; the truth files byte for byte).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from taqs.sim import VehicleParams

__all__ = ["SAMPLES", "Sample", "main"]


@dataclass(frozen=True)
class Sample:
    """One sample flight: file name (without ``.mcap``), case, controller, seed, encoding."""

    name: str
    case: str
    controller: str
    seed: int
    encoding: str = "ros2"


SAMPLES: tuple[Sample, ...] = (
    Sample("hover_pd", "hover", "pd", 101),
    Sample("hover_robust", "hover", "robust", 102),
    Sample("square", "square", "robust", 103),
    Sample("takeoff_landing", "takeoff_landing", "robust", 104),
    Sample("excitation", "excitation", "robust", 105),
    Sample("hover_robust_json", "hover", "robust", 106, "json"),
)

_DEFAULT_OUT = Path(__file__).resolve().parent.parent / "data" / "samples"

#: the seed of the one airframe all samples fly in the hard world (its rotors' thrust and lag
#: scatter, ``sim.WorldParams.scatter_rotors``): the six samples are six flights of one vehicle,
#: as a real log folder is, so the identification flight's parameters are the other flights'
#: truth too. The weather (turbulence, prop-wash) is each flight's own seed. 105 is the
#: identification flight's seed, so that flight is what ``simulate`` draws by itself.
ROTOR_SEED = 105


def sample_vehicle(world: str) -> VehicleParams | None:
    """The samples' true vehicle in ``world``: ``sim.VehicleParams`` with the rotor scatter of
    :data:`ROTOR_SEED` in the hard world; None (``simulate``'s default) in the kind world."""
    from taqs.sim import VehicleParams, WorldParams

    if world == "kind":
        return None
    return WorldParams.hard(ROTOR_SEED).scatter_rotors(VehicleParams(), ROTOR_SEED)


#: the largest difference (relative to each column's scale) still counted as the same flight:
#: the simulation is deterministic, but refactors and other numba/LLVM builds reorder floating
#: point sums (the committed samples differ from a regeneration by up to 9e-13 relative after the
#: rotation helpers were unified); a change of the model or the controller moves values by 1e-6
#: and far more
SAME_FLIGHT_RTOL = 1e-9


def _flight_difference(a: Path, b: Path) -> float | None:
    """The largest difference between two logs' decoded values, relative to each column's scale
    (max |value|, at least 1e-300), or None when they differ in topics, columns, stamps or
    metadata (then they are different flights at any tolerance).

    Decoded, not byte for byte: the writer may change its chunking without changing the data.
    """
    import numpy as np

    from taqs.flightlog import read_flight

    if not a.exists():
        return None
    fa, fb = read_flight(a), read_flight(b)
    if set(fa.topics) != set(fb.topics) or fa.metadata != fb.metadata:
        return None
    worst = 0.0
    for topic, x in fa.topics.items():
        y = fb.topics[topic]
        if list(x.columns) != list(y.columns) or not np.array_equal(x.index.to_numpy(),
                                                                    y.index.to_numpy()):
            return None
        for col in x.columns:
            u, v = x[col].to_numpy(), y[col].to_numpy()
            if u.dtype.kind not in "fiu" or v.dtype.kind not in "fiu":
                if not np.array_equal(u, v):
                    return None
                continue
            u, v = u.astype(float), v.astype(float)
            if not np.array_equal(np.isnan(u), np.isnan(v)):
                return None
            ok = ~np.isnan(u)
            if ok.any():
                scale = max(float(np.max(np.abs(u[ok]))), 1e-300)
                worst = max(worst, float(np.max(np.abs(u[ok] - v[ok]))) / scale)
    return worst


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m taqs.sim.make_samples",
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=_DEFAULT_OUT, help="output folder")
    parser.add_argument("--only", nargs="*", default=None, metavar="NAME",
                        help=f"only these samples ({', '.join(s.name for s in SAMPLES)})")
    parser.add_argument("--world", choices=("hard", "kind"), default="hard",
                        help="the simulator's world (default hard, what the committed samples "
                        "fly: gyro in the loop, turbulence and prop-wash torques, rotor scatter; "
                        "kind: none of them)")
    parser.add_argument("--check", action="store_true",
                        help="compare with the files in --out instead of writing them")
    args = parser.parse_args(argv)
    import tempfile

    from taqs.sim._files import write_simulation
    from taqs.sim._flights import simulate

    names = {s.name for s in SAMPLES}
    if args.only:
        unknown = sorted(set(args.only) - names)
        if unknown:
            parser.error(f"unknown sample(s) {', '.join(unknown)}")
    if not args.check:
        args.out.mkdir(parents=True, exist_ok=True)
    stale = []
    vehicle = sample_vehicle(args.world)
    with tempfile.TemporaryDirectory() as tmp:
        for s in SAMPLES:
            if args.only and s.name not in args.only:
                continue
            result = simulate(s.case, s.seed, controller=s.controller, world=args.world,
                              vehicle=vehicle)
            target = args.out / f"{s.name}.mcap"
            path = Path(tmp) / target.name if args.check else target
            tp = write_simulation(result, path, s.encoding)
            if args.check:
                diff = _flight_difference(target, path)
                same = diff is not None and diff <= SAME_FLIGHT_RTOL \
                    and target.with_name(tp.name).exists() \
                    and target.with_name(tp.name).read_bytes() == tp.read_bytes()
                if not same:
                    stale.append(s.name)
                how = "another flight" if diff is None else f"largest relative difference {diff:.1e}"
                print(f"{target}: {'up to date' if same else 'STALE'} ({how})", file=sys.stderr)
                continue
            size = path.stat().st_size / 1e6
            print(f"{path}: {s.case} ({s.controller}, seed {s.seed}, {s.encoding}), "
                  f"{result.spec.duration_s:.0f} s, {size:.1f} MB", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
