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
    stamped = Site(ros2={"cmd_type": "TwistStamped", "pose_type": "nav_msgs/msg/Odometry"})
    assert stamped.ros2.cmd_type == "geometry_msgs/msg/TwistStamped"  # the full name


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("ros2:\n  conect: tcp/x:1\n", "ros2.conect: unknown key; did you mean 'connect'?"),
        ("env:\n  lidar_rayz: 100\n", "lidar_rayz: unknown key; did you mean 'lidar_rays'?"),
        ("ros2:\n  backend: dds\n", "ros2.backend"),
        ("bay:\n  frame_origin: [0, 0]\n", "bay.frame_origin"),
        ("safety:\n  stale_s: 0\n", "safety.stale_s"),
        ("lidar:\n  mount: [0, .nan, 0]\n", "finite"),
        ("env:\n  lidar_rays: 0\n", "lidar_rays"),
        ("ros2:\n  connect: robot.local\n", "tcp/HOST:7447"),
        ("- just\n- a list\n", "mapping"),
        # a relative topic matched nothing in the robot's graph (the driver then fell back to
        # Twist and Odometry, and a TwistStamped base never moved)
        ("ros2:\n  cmd_vel: cmd_vel\n", "ros2.cmd_vel: a topic's full name, starting with /"),
        ("ros2:\n  scan: /\n", "ros2.scan"),
        ("ros2:\n  speed: odom\n", "ros2.speed"),
        # a bad type was found only when the driver had connected (`srrl ros2 check`: a traceback)
        ("ros2:\n  cmd_type: Twst\n", "ros2.cmd_type: type 'Twst' is none of"),
        ("ros2:\n  pose_type: Twist\n", "ros2.pose_type"),
        # a robot id that is no key's part: `srrl up` failed later, with a traceback
        ("robot: r 0\n", "robot: must be 1–64 letters"),
        ("safety:\n  outage_s: 0.1\n", "safety.outage_s (0.1) must be ≥ stale_s"),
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


def test_a_key_given_twice_is_named_not_the_last_taken(tmp_path):
    """A second `ros2:` block appended to a site file replaced the first one whole: `connect`
    fell back to its default and the check failed far from the mistake."""
    path = tmp_path / "site.yaml"
    path.write_text("ros2:\n  connect: tcp/10.0.0.5:7447\nbay:\n  bay_x: -10.0\nros2:\n"
                    "  scan: /front/scan\n")  # fmt: skip
    with pytest.raises(ConfigError, match=r"'ros2' is given twice \(the first at line 1\)"):
        load_site(path)


def test_a_triple_of_two_says_it_needs_three():
    with pytest.raises(ValueError, match=r"needs 3 numbers \(x, y, yaw\), got 2"):
        Site(bay={"frame_origin": [1.0, 2.0]})


def test_an_unknown_key_is_matched_through_lists_mappings_and_optional_models():
    from pydantic import BaseModel, ConfigDict, ValidationError

    from shared.env.config import one_line

    class Leaf(BaseModel):
        model_config = ConfigDict(extra="forbid")
        connect: str = ""

    class Root(BaseModel):
        model_config = ConfigDict(extra="forbid")
        robots: dict[str, Leaf] = {}
        many: list[Leaf] = []
        maybe: Leaf | None = None
        steps: int = 0

    cases = [
        ({"robots": {"connect": {"conect": 1}}}, "robots.connect.conect: unknown key; did you"),
        ({"many": [{}, {"conect": 1}]}, "many.1.conect: unknown key; did you mean 'connect'?"),
        ({"maybe": {"conect": 1}}, "maybe.conect: unknown key; did you mean 'connect'?"),
        ({"stepz": 1}, "stepz: unknown key; did you mean 'steps'?"),
        ({"zzzz": 1}, "zzzz: unknown key (got 1)"),
    ]
    for data, message in cases:
        with pytest.raises(ValidationError) as err:
            Root(**data)
        assert message in one_line(err.value, Root), one_line(err.value, Root)
        assert "unknown key" not in one_line(err.value)  # without the model: pydantic's words
