"""Which URI flies which drone: bundle order, Crazyswarm2's crazyflies.yaml by name, and the one-line errors."""

from __future__ import annotations

import pytest

from core.errors import InputError
from uploader.mapping import check_uri, load_crazyflies, map_by_name, map_by_order

CRAZYFLIES = """\
robots:
  cf1:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E701
    initial_position: [0.0, 0.0, 0.0]
    type: cf21
  cf2:
    enabled: false
    uri: radio://0/80/2M/E7E7E7E702
    type: cf21
  lead:
    uri: udp://127.0.0.1:19850
robot_types:
  cf21:
    motion_capture: {enabled: false}
"""


def test_order_pairs_names_with_uris() -> None:
    assert map_by_order(["a", "b"], ["udp://h:1", "radio://0/80/2M/E7"]) == {"a": "udp://h:1", "b": "radio://0/80/2M/E7"}


def test_order_wrong_count_and_duplicates() -> None:
    with pytest.raises(InputError, match=r"expected 2 URIs .* got 1"):
        map_by_order(["a", "b"], ["udp://h:1"])
    with pytest.raises(InputError, match="distinct"):
        map_by_order(["a", "b"], ["udp://h:1", "udp://h:1"])


def test_bad_uri_scheme() -> None:
    with pytest.raises(InputError, match="bad URI 'http://x'"):
        check_uri("http://x")


def test_crazyflies_yaml_by_name_and_cf_prefix(tmp_path) -> None:
    path = tmp_path / "crazyflies.yaml"
    path.write_text(CRAZYFLIES)
    robots = load_crazyflies(path)
    assert robots["cf1"].enabled and not robots["cf2"].enabled and robots["lead"].enabled
    assert robots["cf2"].line == 7
    assert map_by_name(["1", "lead"], path) == {"1": "radio://0/80/2M/E7E7E7E701", "lead": "udp://127.0.0.1:19850"}


def test_crazyflies_yaml_errors_name_file_and_line(tmp_path) -> None:
    path = tmp_path / "crazyflies.yaml"
    path.write_text(CRAZYFLIES)
    with pytest.raises(InputError, match=r"crazyflies.yaml:7: robot cf2 \(drone 2 of the bundle\) is disabled"):
        map_by_name(["2"], path)
    with pytest.raises(InputError, match="no robot named '9' or 'cf9'"):
        map_by_name(["9"], path)
    path.write_text("robots:\n  cf1:\n    enabled: maybe\n    uri: radio://0/80/2M/1\n")
    with pytest.raises(InputError, match=r":3: robot cf1: expected 'enabled: true\|false'"):
        load_crazyflies(path)
    path.write_text("robots:\n  cf1:\n    uri: ftp://x\n")
    with pytest.raises(InputError, match=r":3: bad URI"):
        load_crazyflies(path)
    path.write_text("robots: [1, 2\n")
    with pytest.raises(InputError, match="not valid YAML"):
        load_crazyflies(path)
    path.write_text("fleet: {}\n")
    with pytest.raises(InputError, match="top-level 'robots:'"):
        load_crazyflies(path)
    with pytest.raises(InputError, match="cannot read"):
        load_crazyflies(tmp_path / "missing.yaml")
