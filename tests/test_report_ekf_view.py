"""The report's view of an EKF result copes with a sensor that has no events."""

from __future__ import annotations

import dataclasses

import numpy as np

from taqs import estimation
from taqs.estimation import InnovationTrace
from taqs.flightlog import Flight, read_flight
from taqs.report import ekf_view


def _short_flight(path, t_end_s: float = 12.0) -> Flight:
    f = read_flight(path)
    topics = {k: v[v.index < t_end_s] for k, v in f.topics.items()}
    return dataclasses.replace(f, topics=topics)


def test_ekf_view_with_an_empty_innovation_trace(data_dir) -> None:
    res = estimation.run_ekf(_short_flight(data_dir / "samples" / "hover_robust.mcap"),
                             smooth=False)
    empty = InnovationTrace(sensor="position", dof=2, t_s=np.zeros(0), innovation=np.zeros(0),
                            nis=np.zeros(0), status=np.zeros(0, dtype=np.int8), gate=9.2,
                            bounds=(0.05, 7.4))
    res = dataclasses.replace(res, innovations={**res.innovations, "position": empty})
    view = ekf_view(res)
    pos = [s for s in view.sensors if s.name == "position"]
    assert len(pos) == 1 and pos[0].innovation.shape == (0, 2) and pos[0].nis.size == 0
    # the other sensors are untouched: sonar has events in 12 s of a hover flight
    sonar = [s for s in view.sensors if s.name == "sonar"][0]
    assert sonar.innovation.shape[1] == 1 and sonar.nis.size > 10
