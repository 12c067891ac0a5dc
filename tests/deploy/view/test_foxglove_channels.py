"""A geometric run's log.mcap shows in Foxglove's 3-D panel: foxglove.FrameTransforms and foxglove.SceneUpdate channels
whose every message validates against Foxglove's published schemas, and poses that are the run's truth."""

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from tests.deploy.view.foxglove_check import foxglove_messages
from tests.deploy.mcap_schemas import assert_log_validates

pytestmark = pytest.mark.processes


def test_a_geometric_run_records_transforms_and_a_scene_valid_against_foxglove_schemas(bearing7_8s_run):
    """The bearing7 8 s lockstep run of tests/deploy/conftest.py (shared with other tests: no run of its own)."""
    log = bearing7_8s_run / "log.mcap"
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    schema_of = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    swarm = next(iter(schema_of)).split("/")[1]
    prefix = f"zf/{swarm}/foxglove"
    assert schema_of[f"{prefix}/transforms"] == "foxglove.FrameTransforms"
    assert schema_of[f"{prefix}/scene"] == "foxglove.SceneUpdate"
    assert schema_of[f"{prefix}/trail/0"] == "foxglove.PosesInFrame"
    channels = foxglove_messages(log)  # every foxglove.* message valid against its published schema
    assert_log_validates(bearing7_8s_run)  # and the log as a whole against its recorded schemas, as before
    transforms, scenes = channels[f"{prefix}/transforms"], channels[f"{prefix}/scene"]
    assert 80 <= len(transforms) == len(scenes) <= 82  # 10 Hz of 8 s of sim time (20 Hz truth decimated)
    gaps_ns = np.diff([t for t, _ in transforms])
    assert gaps_ns.min() >= 100_000_000 - 1 and np.median(gaps_ns) == 100_000_000
    for _, message in transforms:
        assert [t["child_frame_id"] for t in message["transforms"]] == [f"robot_{i}" for i in range(7)]
    # the poses are the truth of the same instant
    truths = {}
    with open(log, "rb") as f:
        for _, channel, message in make_reader(f, ).iter_messages(topics=[f"zf/{swarm}/world/truth"]):
            truths[message.log_time] = json.loads(message.data)["positions_m"]
    last_ns, last = transforms[-1]
    np.testing.assert_allclose([[t["translation"][c] for c in "xyz"] for t in last["transforms"]], truths[last_ns],
                               atol=1e-4)
    # converged (max 0.0x deg at 8 s): every edge of the complete graph is drawn green
    entities = {e["id"]: e for e in scenes[-1][1]["entities"]}
    assert {f"robot_{i}" for i in range(7)} | {"edges", "formation"} <= set(entities)
    assert len(entities["edges"]["lines"][0]["points"]) == 2 * len(entities["edges"]["metadata"]) > 0
    assert all(c["g"] > 0.9 and c["r"] < 0.1 for c in entities["edges"]["lines"][0]["colors"])
