"""A bag's metadata.yaml and a QoS override file are outside text: anchors/aliases (an alias bomb) are
refused in one line, at once, instead of expanding for seconds and hundreds of MB."""

from __future__ import annotations

import time

import pytest

from grasp_fce_robot_sim.bags.bag_io import BagError, open_bag
from grasp_fce_robot_sim.bags.bag_qos import QosError, load_qos_overrides

BOMB = "\n".join(["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
                 + [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 8)]) + "\n"


def test_metadata_with_an_alias_bomb_is_refused_in_one_line(tmp_path):
    bag = tmp_path / "bomb"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 9\n" + BOMB)
    start = time.monotonic()
    with pytest.raises(BagError) as info:
        open_bag(bag)
    assert time.monotonic() - start < 2.0
    message = str(info.value)
    assert "anchor &a0 refused" in message and "metadata.yaml" in message and "\n" not in message


def test_qos_override_file_with_aliases_is_refused(tmp_path):
    f = tmp_path / "qos.yaml"
    f.write_text(BOMB)
    with pytest.raises(QosError, match="anchor &a0 refused"):
        load_qos_overrides(str(f))
