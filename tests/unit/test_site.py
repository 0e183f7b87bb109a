"""A robot's site file (shared/config/site.py): the defaults are the paper's world; unknown keys
and bad values are named with the file."""

from __future__ import annotations

import pytest

from shared.config import ConfigError
from shared.config.site import Site, load_site

EXAMPLE = """\
ros2:
  connect: tcp/192.168.1.20:7447
  backend: rmw_zenoh
  domain_id: 0
  namespace: ""
  scan: /scan
  pose: /odom
  cmd_vel: /cmd_vel
bay:
  frame_origin: [0.0, 0.0, 0.0]
  bay_x: -10.0
"""


def test_the_issues_example_loads_with_the_papers_defaults(tmp_path):
    path = tmp_path / "site.yaml"
    path.write_text(EXAMPLE)
    site = load_site(path)
    assert site.ros2.connect == "tcp/192.168.1.20:7447" and site.ros2.backend == "rmw_zenoh"
    assert site.bay.bay_x == -10.0 and site.safety.stale_s == 0.25
    assert site.platform.kind == "differential" and site.env == {}
    assert Site().ros2.cmd_type == "auto" and Site().robot == "r0"


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("ros2:\n  conect: tcp/x:1\n", "ros2.conect"),
        ("ros2:\n  backend: dds\n", "ros2.backend"),
        ("bay:\n  frame_origin: [0, 0]\n", "bay.frame_origin"),
        ("safety:\n  stale_s: 0\n", "safety.stale_s"),
        ("lidar:\n  mount: [0, .nan, 0]\n", "finite"),
        ("env:\n  lidar_rays: 0\n", "lidar_rays"),
        ("ros2:\n  connect: robot.local\n", "tcp/HOST:7447"),
        ("- just\n- a list\n", "mapping"),
    ],
)
def test_bad_keys_and_values_are_named(tmp_path, text, named):
    path = tmp_path / "site.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match="--site") as err:
        load_site(path)
    assert named in str(err.value)
    with pytest.raises(ConfigError, match=r"missing\.yaml"):
        load_site(tmp_path / "missing.yaml")
