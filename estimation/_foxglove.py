"""A Foxglove layout for ``taqs ekf-replay`` output, and the topics it needs beside the estimate.

The layout (``estimation/data/foxglove_layout.json``, package data; format: Foxglove's exported
layout JSON, ``configById`` of the panels, the ``layout`` mosaic tree of their ids,
``globalVariables``, ``userNodes``, ``playbackConfig``) opens:

- plots of the estimate (``/state_estimate``) against the recording (its onboard estimate as
  ``/onboard/state_estimate``, ``/ground_truth`` when simulated, ``/sonar``, ``/position``):
  height, horizontal position, velocity, roll and pitch;
- plots of the innovations and NIS of every sensor (``/ekf/innovation/<sensor>``);
- a 3D panel of the estimated pose (``/ekf/pose``, ``geometry_msgs/msg/PoseStamped`` in the
  frame ``world``, W z-up) and a plot of the path from above.

Message paths are Foxglove's: ``/topic.field.sub`` and ``field[i]`` for array elements, the
fields of the message definitions (not the DataFrame columns). :func:`recording_topics`
and :func:`pose_topic` make the extra topics ``ekf-replay --layout`` writes.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from importlib import resources
from typing import Any

import pandas as pd

from taqs.rotation import quaternion_from_euler_zyx

__all__ = ["LAYOUT_RESOURCE", "POSE_TYPE", "layout_json", "layout_paths", "pose_topic",
           "recording_topics", "register_pose_type"]

#: the layout file inside this package
LAYOUT_RESOURCE = "data/foxglove_layout.json"

POSE_TYPE = "geometry_msgs/msg/PoseStamped"

_POSE_DEF = ("std_msgs/Header header\n"
             "geometry_msgs/Pose pose\n"
             "================================================================================\n"
             "MSG: geometry_msgs/Pose\n"
             "geometry_msgs/Point position\n"
             "geometry_msgs/Quaternion orientation\n")
_POSE_COLUMNS = [("x_m", "pose.position.x"), ("y_m", "pose.position.y"),
                 ("z_m", "pose.position.z"), ("qx", "pose.orientation.x"),
                 ("qy", "pose.orientation.y"), ("qz", "pose.orientation.z"),
                 ("qw", "pose.orientation.w")]

#: recorded topics copied into the output, and the name each gets there
_RECORDED = {"/state_estimate": "/onboard/state_estimate", "/ground_truth": "/ground_truth",
             "/imu": "/imu", "/sonar": "/sonar", "/flow": "/flow", "/position": "/position",
             "/mag": "/mag", "/setpoint": "/setpoint", "/control": "/control",
             "/baro": "/baro", "/gnss": "/gnss"}


def register_pose_type() -> None:
    """Register ``geometry_msgs/msg/PoseStamped`` (frame ``world``) with flightlog
    (idempotent)."""
    from taqs.flightlog import register_message_type, registered_type

    if registered_type(POSE_TYPE) is None:
        register_message_type(POSE_TYPE, _POSE_DEF, _POSE_COLUMNS, frame_id="world")


def pose_topic(states: pd.DataFrame) -> pd.DataFrame:
    """The estimate as poses: position (m, W) and ``q_WB`` from the ZYX Euler angles.

    Parameters
    ----------
    states : DataFrame
        ``/state_estimate`` columns ``x_m y_m z_m phi_rad theta_rad psi_rad``, index ``t_s``.
    """
    q = quaternion_from_euler_zyx(states[["phi_rad", "theta_rad", "psi_rad"]].to_numpy(float))
    return pd.DataFrame({
        "x_m": states["x_m"].to_numpy(float), "y_m": states["y_m"].to_numpy(float),
        "z_m": states["z_m"].to_numpy(float),
        "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3], "qw": q[:, 0],
    }, index=states.index.copy())


def recording_topics(flight: Any) -> tuple[dict[str, pd.DataFrame], dict[str, str]]:
    """``(topics, types)``: the recording's topics as the layout names them (the onboard
    estimate as ``/onboard/state_estimate``, the sensors under their own names)."""
    from taqs.flightlog import PROFILE_TOPICS

    topics: dict[str, pd.DataFrame] = {}
    types: dict[str, str] = {}
    for src, dst in _RECORDED.items():
        df = flight.topics.get(src)
        if df is None or not len(df):
            continue
        name = flight.types.get(src) or (PROFILE_TOPICS[src].type if src in PROFILE_TOPICS
                                          else None)
        if name is None:
            continue
        topics[dst] = df
        types[dst] = name
    return topics, types


def layout_json() -> dict[str, Any]:
    """The shipped layout (a fresh copy)."""
    package = __package__ or __name__.rpartition(".")[0]   # no package name in a string
    text = resources.files(package).joinpath(LAYOUT_RESOURCE).read_text(encoding="utf-8")
    return json.loads(text)


def _mosaic_leaves(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _mosaic_leaves(node["first"]) + _mosaic_leaves(node["second"])


def layout_paths(layout: Mapping[str, Any]) -> list[tuple[str, str, str]]:
    """Every ``(panel id, topic, field path)`` the layout reads (Plot paths, the custom x
    axis, the 3D panel's topics with an empty field path)."""
    out: list[tuple[str, str, str]] = []
    topics = sorted(_known_topics(layout), key=len, reverse=True)
    for pid in _mosaic_leaves(layout["layout"]):
        cfg = layout["configById"][pid]
        values = [p["value"] for p in cfg.get("paths", [])]
        if isinstance(cfg.get("xAxisPath"), Mapping):
            values.append(cfg["xAxisPath"]["value"])
        for v in values:
            topic = next((t for t in topics if v.startswith(t + ".")), v.split(".", 1)[0])
            out.append((pid, topic, v[len(topic) + 1:]))
        for t in cfg.get("topics", {}):
            out.append((pid, t, ""))
    return out


def _known_topics(layout: Mapping[str, Any]) -> set[str]:
    """Topic names the layout mentions (for splitting a path at the right dot: topics hold
    no dots here, so the first dot ends the topic)."""
    names: set[str] = set()
    for cfg in layout["configById"].values():
        for p in cfg.get("paths", []):
            names.add(p["value"].split(".", 1)[0])
        names.update(cfg.get("topics", {}))
    return names
