"""The Foxglove layout shipped for ``ekf-replay --layout``: Foxglove's layout format, and every
panel reads a topic and field that the written output really has (decoded with the MCAP
library's own ROS 2 decoder, not ours)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from taqs.estimation._foxglove import LAYOUT_RESOURCE, layout_json, layout_paths
from taqs.flightlog import crop_flight, read_flight, write_flight
from taqs.cli.main import main

ROOT = Path(__file__).resolve().parent.parent
PANEL_TYPES = {"Plot", "3D"}


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    """ekf-replay --layout on the first 20 s of the square flight (take-off at 8 s)."""
    d = tmp_path_factory.mktemp("fox")
    src = d / "square20.mcap"
    write_flight(crop_flight(read_flight(ROOT / "data" / "samples" / "square.mcap"), 0, 20), src)
    out = d / "est.mcap"
    assert main(["ekf-replay", str(src), "--out", str(out), "--layout"]) == 0
    return out, out.with_suffix(".layout.json")


def _first_messages(path: Path) -> tuple[dict[str, str], dict[str, object]]:
    """topic -> schema name, and topic -> its first decoded message (mcap-ros2-support)."""
    schemas: dict[str, str] = {}
    first: dict[str, object] = {}
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, _, decoded in reader.iter_decoded_messages():
            schemas.setdefault(channel.topic, schema.name)
            first.setdefault(channel.topic, decoded)
    return schemas, first


def _resolve(msg: object, field: str) -> object:
    value = msg
    for part in field.split("."):
        m = re.fullmatch(r"(\w+)(?:\[(\d+)\])?", part)
        assert m, f"not a Foxglove message path element: {part!r}"
        value = getattr(value, m.group(1))
        if m.group(2) is not None:
            value = value[int(m.group(2))]
    return value


def test_the_layout_file_is_in_foxglove_layout_format(replay):
    _, lpath = replay
    written = json.loads(lpath.read_text())
    assert written == layout_json()                       # the shipped file, as it is
    assert set(written) == {"configById", "globalVariables", "userNodes", "playbackConfig",
                            "layout"}
    leaves: list[str] = []

    def walk(node):
        if isinstance(node, str):
            leaves.append(node)
            return
        assert node["direction"] in ("row", "column")
        assert 0 < node.get("splitPercentage", 50) < 100
        walk(node["first"])
        walk(node["second"])
    walk(written["layout"])
    assert sorted(leaves) == sorted(written["configById"])   # every panel placed, once
    assert len(leaves) == len(set(leaves))
    for pid, cfg in written["configById"].items():
        kind = pid.split("!", 1)[0]
        assert kind in PANEL_TYPES and "!" in pid, pid
        if kind == "Plot":
            assert cfg["paths"] and all(p["value"].startswith("/") for p in cfg["paths"])
        else:
            assert cfg["topics"] and cfg["followTf"] == "world"


def test_every_panel_names_a_topic_and_field_the_output_has(replay):
    out, lpath = replay
    schemas, first = _first_messages(out)
    paths = layout_paths(json.loads(lpath.read_text()))
    assert len(paths) >= 25
    panels_seen = set()
    for pid, topic, field in paths:
        assert topic in schemas, f"{pid}: topic {topic} not in the ekf-replay output"
        panels_seen.add(pid)
        if field:
            v = _resolve(first[topic], field)
            assert isinstance(v, (int, float)), f"{pid}: {topic}.{field} is not a number"
    assert panels_seen == set(layout_json()["configById"])    # no panel without a topic
    # what the 3D panel draws: a PoseStamped in frame "world", the estimate's position
    assert schemas["/ekf/pose"] == "geometry_msgs/msg/PoseStamped"
    pose = first["/ekf/pose"]
    assert pose.header.frame_id == "world"
    q = pose.pose.orientation
    assert np.hypot(np.hypot(q.x, q.y), np.hypot(q.z, q.w)) == pytest.approx(1.0, abs=1e-12)
    est = first["/state_estimate"]
    assert pose.pose.position.z == est.position.z and pose.pose.position.x == est.position.x


def test_the_layout_is_package_data():
    import taqs.estimation._foxglove as fox
    assert (Path(fox.__file__).parent / LAYOUT_RESOURCE).is_file()
    text = (ROOT / "pyproject.toml").read_text()
    # declared as the data-only package taqs.estimation.data (the wheel test checks the file)
    assert '"taqs.estimation.data" = ["*.json"]' in text and '"taqs.estimation.data",' in text


def test_pose_quaternion_is_the_zyx_rotation():
    import pandas as pd
    from scipy.spatial.transform import Rotation

    from taqs.estimation._foxglove import pose_topic
    rng = np.random.default_rng(2)
    e = rng.uniform(-1.2, 1.2, (20, 3))
    df = pd.DataFrame({"x_m": 0.0, "y_m": 0.0, "z_m": 0.0, "phi_rad": e[:, 0],
                       "theta_rad": e[:, 1], "psi_rad": e[:, 2]})
    q = pose_topic(df)[["qx", "qy", "qz", "qw"]].to_numpy()
    # R = Rz(psi) Ry(theta) Rx(phi): scipy's intrinsic "ZYX" with (psi, theta, phi)
    R = Rotation.from_euler("ZYX", e[:, ::-1]).as_matrix()
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), R, atol=1e-12)
