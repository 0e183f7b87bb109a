"""The driver's end of the robot's graph (services/ros2/link.py) with a stand-in session: types
from the robot's tokens, the key the command goes out on, the attachment per backend, and bad
samples counted and dropped (never a guessed reading)."""

from __future__ import annotations

import math
import threading
from types import SimpleNamespace

import numpy as np
import pytest

from services.ros2 import service
from services.ros2.link import RosLink
from services.ros2.robot import Sensors
from shared.config.site import Site
from shared.env.charging_bay import ChargingBayEnv
from shared.transport import ros2
from shared.transport.ros2_types import (
    LASER_SCAN,
    ODOMETRY,
    POSE_COVARIANCE,
    TWIST,
    TWIST_STAMPED,
    Ros2Types,
)


class Pub:
    def __init__(self, key: str):
        self.key, self.sent = key, []

    def put(self, raw: bytes, attachment: bytes | None = None) -> None:
        self.sent.append((raw, attachment))


class StubBus:
    zid = "aa" * 16

    def __init__(self, tokens: list[str] = ()):
        self._tokens, self.pubs, self.subs, self.alive = list(tokens), [], [], []

    def tokens(self, key: str, timeout: float) -> list[str]:
        return self._tokens

    def publisher(self, key: str, kind: str) -> Pub:
        self.pubs.append(Pub(key))
        return self.pubs[-1]

    def subscribe_samples(self, key: str, inbox, tag) -> None:
        self.subs.append((tag, key))

    def declare_alive(self, key: str) -> str:
        self.alive.append(key)
        return key

    def undeclare(self, entity) -> None:
        if isinstance(entity, Pub):
            self.pubs.remove(entity)
        else:
            self.alive.remove(entity)


def token(kind: str, topic: str, type_name: str, type_hash: str) -> str:
    return ros2.Entity(0, "bb" * 16, 0, 3, kind, "/", "/", "base", topic, type_name, type_hash,
                       ros2.QOS_RELIABLE).token()  # fmt: skip


def link_for(site: Site, bus: StubBus) -> RosLink:
    env = ChargingBayEnv()
    return RosLink(site, Ros2Types(site.ros2.distro), bus, env.lidar)


def test_types_come_from_the_robots_graph_and_the_command_uses_its_hash():
    types = Ros2Types("jazzy")
    bus = StubBus(
        [
            token("MS", "/cmd_vel", TWIST_STAMPED, "RIHS01_" + "ab" * 32),
            token("MP", "/odom", POSE_COVARIANCE, types.type_hash(POSE_COVARIANCE)),
        ]
    )
    link = link_for(Site(), bus)
    link.resolve_types(link.discover())
    assert link.cmd_type == TWIST_STAMPED and link.pose_type == POSE_COVARIANCE
    link.open(None)
    assert bus.pubs[0].key.endswith("/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/RIHS01_"
                                     + "ab" * 32)  # fmt: skip
    assert any("NN" in k for k in bus.alive) and any("/MP/" in k for k in bus.alive)
    link.send(0.3, 0.1, 0.0)
    raw, att = bus.pubs[0].sent[0]
    assert ros2.parse_attachment(att).seq == 1 and types.decode(raw, TWIST_STAMPED).twist.linear.x
    assert {tag for tag, _ in bus.subs} == {"scan", "pose"}


def test_defaults_without_a_graph_and_the_bridges_plain_keys():
    bus = StubBus()
    site = Site(ros2={"backend": "ros2dds", "namespace": "bot1"})
    link = link_for(site, bus)
    link.resolve_types(link.discover())
    assert (link.cmd_type, link.pose_type) == (TWIST, ODOMETRY)
    link.open(None)
    assert bus.pubs[0].key == "bot1/cmd_vel" and dict(bus.subs)["scan"] == "bot1/scan"
    assert bus.alive == []  # the bridge's graph has another form: none of rmw_zenoh's tokens
    link.send(0.0, 0.0, 0.0)
    assert bus.pubs[0].sent[0][1] is None  # no attachment through the bridge


def test_the_driver_waits_for_the_robots_cmd_vel_subscription_and_pose_publisher(monkeypatch):
    """Started before the robot's nodes, the driver would guess Twist on our hash, where a Jazzy
    base taking TwistStamped never listens: it waits for them instead (`RosLink.missing`)."""
    types = Ros2Types("jazzy")
    cmd = token("MS", "/cmd_vel", TWIST_STAMPED, types.type_hash(TWIST_STAMPED))
    odom = token("MP", "/odom", ODOMETRY, types.type_hash(ODOMETRY))
    bus = StubBus([token("MP", "/scan", LASER_SCAN, types.type_hash(LASER_SCAN))])
    link = link_for(Site(), bus)
    assert link.missing(link.discover()) == ["a subscription of /cmd_vel", "a publisher of /odom"]
    given = link_for(Site(ros2={"pose_type": "Odometry"}), bus)  # the pose's type is the site's
    assert given.missing(given.discover()) == ["a subscription of /cmd_vel"]
    bridge = link_for(Site(ros2={"backend": "ros2dds"}), bus)  # its graph is not read
    assert bridge.missing(bridge.discover()) == []

    beats: list[dict] = []
    calls = {"n": 0}

    def tokens(key: str, timeout: float) -> list[str]:  # the robot's nodes come up at the 3rd ask
        calls["n"] += 1
        return bus._tokens + ([cmd, odom] if calls["n"] >= 3 else [])

    bus.tokens = tokens
    stop = threading.Event()
    svc = SimpleNamespace(stop=stop, beat=SimpleNamespace(tick=beats.append))
    monkeypatch.setattr(service, "GRAPH_POLL_S", 0.0)
    link.resolve_types(service.wait_for_graph(svc, link))
    assert calls["n"] == 3 and link.cmd_type == TWIST_STAMPED and len(beats) == 2
    assert all(b["waiting_graph"] == 1 for b in beats) and bus.pubs == []  # nothing sent
    stop.set()  # stopped while waiting: None, nothing opened
    assert service.wait_for_graph(svc, link_for(Site(), StubBus())) is None


def test_a_robot_type_the_driver_cannot_use_is_one_line_naming_the_topic():
    bus = StubBus([token("MS", "/cmd_vel", "my_msgs/msg/Drive", "RIHS01_" + "cd" * 32)])
    link = link_for(Site(), bus)
    with pytest.raises(ValueError, match=r"cmd_vel: the robot's /cmd_vel is my_msgs/msg/Drive"):
        link.resolve_types(link.discover())


def test_humble_has_no_type_hashes():
    link = link_for(Site(ros2={"distro": "humble"}), StubBus())
    link.resolve_types({})
    assert link.cmd_hash == ros2.NO_TYPE_HASH


def scan_bytes(types: Ros2Types, ranges, angle_min=-math.pi, inc=None) -> bytes:
    t = types.store.types
    r = np.asarray(ranges, np.float32)
    inc = 2 * math.pi / max(r.size, 1) if inc is None else inc
    msg = t[LASER_SCAN](
        header=types.header(0, "laser"), angle_min=angle_min, angle_max=angle_min + inc * r.size,
        angle_increment=inc, time_increment=0.0, scan_time=0.1, range_min=0.1, range_max=30.0,
        ranges=r, intensities=np.zeros(0, np.float32),
    )  # fmt: skip
    return types.encode(msg, LASER_SCAN)


def odom_bytes(types: Ros2Types, x: float, y: float, yaw: float, v: float) -> bytes:
    t, g = types.store.types, "geometry_msgs/msg/"
    pose = t[g + "Pose"](position=t[g + "Point"](x=x, y=y, z=0.0),
                         orientation=t[g + "Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2),
                                                         w=math.cos(yaw / 2)))  # fmt: skip
    vec = t[g + "Vector3"]
    twist = t[g + "Twist"](linear=vec(x=v, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=0.0))
    msg = t[ODOMETRY](
        header=types.header(0, "odom"),
        child_frame_id="base_link",
        pose=t[g + "PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=t[g + "TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
    )
    return types.encode(msg, ODOMETRY)


def test_bad_samples_are_counted_and_change_nothing():
    link = link_for(Site(), StubBus())
    link.resolve_types({})
    types, s = link.types, Sensors()
    link.take("scan", scan_bytes(types, np.full(360, 5.0)), s, 1.0)
    good = s.distances.copy()
    assert s.scan_at == 1.0 and s.received["scan"] == 1 and (good > 0).any()
    for bad in (b"\x00\x01\x00\x00garbage", scan_bytes(types, []),
                scan_bytes(types, np.full(10, 5.0), angle_min=float("nan"))):  # fmt: skip
        link.take("scan", bad, s, 2.0)
    assert s.refused["scan"] == 3 and s.scan_at == 1.0 and np.array_equal(s.distances, good)
    link.take("pose", odom_bytes(types, float("nan"), 0.0, 0.0, 0.0), s, 3.0)
    assert s.refused["pose"] == 1 and s.pose is None
    assert s.stale(3.0, 0.25) == "no pose yet"


@pytest.mark.parametrize("frame", [(0.0, 0.0, 0.0), (5.0, -2.0, 0.3)])
def test_the_pose_is_moved_into_the_corridor_frame(frame):
    link = link_for(Site(bay={"frame_origin": frame}), StubBus())
    link.resolve_types({})
    x0, y0, yaw0 = frame  # 2 m along the corridor's x, heading along it
    raw = odom_bytes(link.types, x0 + math.cos(yaw0) * 2.0, y0 + math.sin(yaw0) * 2.0, yaw0, 0.4)
    s = Sensors()
    link.take("pose", raw, s, 0.0)
    assert s.pose == pytest.approx((2.0, 0.0, 0.0), abs=1e-9) and s.speed == pytest.approx(0.4)


def test_a_pose_without_a_twist_gets_its_speed_from_differenced_poses():
    from shared.transport.ros2_types import POSE_STAMPED

    link = link_for(Site(ros2={"pose_type": "PoseStamped"}), StubBus())
    link.resolve_types({})
    assert link.pose_type == POSE_STAMPED
    t, g = link.types.store.types, "geometry_msgs/msg/"
    s = Sensors()
    for i, x in enumerate((1.0, 1.05, 1.10)):  # 0.05 m per 0.1 s along the heading
        sec, nsec = divmod(i * 100_000_000, 1_000_000_000)
        pose = t[g + "Pose"](
            position=t[g + "Point"](x=x, y=0.0, z=0.0),
            orientation=t[g + "Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        )
        hdr = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec + 10,
                                       nanosec=nsec), frame_id="map")  # fmt: skip
        link.take("pose", link.types.encode(t[POSE_STAMPED](header=hdr, pose=pose),
                                            POSE_STAMPED), s, float(i))  # fmt: skip
    assert s.pose[0] == pytest.approx(1.10) and s.speed == pytest.approx(0.5)
    # the robot stops; a relay republishes its last estimate with that estimate's stamp: a
    # repeat is not a new measurement (no new freshness, the speed not held), so the pose goes
    # stale as the estimate did, and the driver's zeros follow
    for now in (3.0, 4.0, 5.0):
        link.take("pose", link.types.encode(t[POSE_STAMPED](header=hdr, pose=pose), POSE_STAMPED),
                  s, now)  # fmt: skip
    assert s.pose_at == 2.0 and s.received["pose_repeat"] == 3 and s.stale(5.0, 0.25)


def test_a_speed_sample_says_when_it_came():
    link = link_for(Site(ros2={"speed": "/wheel_odom"}), StubBus())
    link.resolve_types({})
    s = Sensors.of(link.site)
    link.take("speed", odom_bytes(link.types, 0.0, 0.0, 0.0, 0.3), s, 5.0)
    assert s.speed == pytest.approx(0.3) and s.speed_at == 5.0


def test_the_check_lists_every_entity_and_warns_of_types_that_do_not_meet():
    """`srrl ros2 check` judged cmd_vel by whichever entity came first: a teleop's Twist hid a
    base that takes TwistStamped. The subscription's type is cmd_vel's; a mismatch warns."""
    from services.ros2.check import _list_entities

    types = Ros2Types("jazzy")
    sub = token("MS", "/cmd_vel", TWIST_STAMPED, types.type_hash(TWIST_STAMPED))
    pubs = [token("MP", "/cmd_vel", TWIST, types.type_hash(TWIST)),
            token("MP", "/odom", ODOMETRY, types.type_hash(ODOMETRY))]  # fmt: skip
    for order in ([*pubs, sub], [sub, *pubs]):
        link = link_for(Site(), StubBus(order))
        report = {"topics": {}, "warnings": []}
        _list_entities(report, link.entities(), "/cmd_vel")
        row = report["topics"]["/cmd_vel"]
        assert row["type"] == TWIST_STAMPED and (row["publishers"], row["subscriptions"]) == (1, 1)
        assert len(report["warnings"]) == 1 and "/cmd_vel" in report["warnings"][0]
        assert report["topics"]["/odom"]["type"] == ODOMETRY


def test_the_robots_cmd_vel_subscription_is_followed_while_driving():
    """Read once at start, the graph missed a base restarted with another controller: the driver
    published Twist where a TwistStamped base listened, and trained on a robot that never moved.
    Now a subscription gone makes the readings stale (nobody hears), and one back with another
    type or hash gets the commands on its key."""
    types = Ros2Types("jazzy")
    twist = token("MS", "/cmd_vel", TWIST, types.type_hash(TWIST))
    stamped = token("MS", "/cmd_vel", TWIST_STAMPED, "RIHS01_" + "ef" * 32)
    bus = StubBus([twist, token("MP", "/odom", ODOMETRY, types.type_hash(ODOMETRY))])
    link = link_for(Site(), bus)
    link.resolve_types(link.discover())
    link.open(None)
    s = Sensors()
    assert link.graph_changed(token("MP", "/scan", LASER_SCAN, "x"), False, s) is None
    assert link.graph_changed(twist, True, s) is None and s.unheard is None  # (the history)
    assert "is gone" in link.graph_changed(twist, False, s)
    assert s.stale(0.0, 0.25) == "the robot's subscription of /cmd_vel is gone"
    assert "now takes geometry_msgs/msg/TwistStamped" in link.graph_changed(stamped, True, s)
    assert s.unheard is None and link.cmd_type == TWIST_STAMPED
    assert bus.pubs[-1].key.endswith("TwistStamped_/RIHS01_" + "ef" * 32)
    assert not any(p.key.endswith("Twist_/" + types.type_hash(TWIST)) for p in bus.pubs)
    ours = [ros2.parse_token(k) for k in bus.alive]  # the graph shows what we send now
    ours = [e for e in ours if e.kind == "MP"]
    assert [(e.topic, e.type_name, e.type_hash) for e in ours] == [
        ("/cmd_vel", TWIST_STAMPED, "RIHS01_" + "ef" * 32)
    ]
    link.send(0.2, 0.0, 0.0)
    assert types.decode(bus.pubs[-1].sent[0][0], TWIST_STAMPED).twist.linear.x == 0.2
    odd = token("MS", "/cmd_vel", "my_msgs/msg/Drive", "RIHS01_" + "cd" * 32)
    link.graph_changed(stamped, False, s)
    assert "cannot send" in link.graph_changed(odd, True, s) and s.unheard is not None


def test_the_base_is_followed_not_a_recorder_on_the_same_topic_nor_a_type_the_site_refuses():
    """With a `ros2 bag record` also subscribed to /cmd_vel, the base going away was never
    noticed (a subscriber was left), and its return on TwistStamped lost to the recorder's
    Twist. The base is the node found at start; the site's own cmd_type is kept, not mixed
    with another type's hash."""
    types = Ros2Types("jazzy")
    base = token("MS", "/cmd_vel", TWIST, types.type_hash(TWIST))
    bag = ros2.Entity(0, "cc" * 16, 0, 1, "MS", "/", "/", "recorder", "/cmd_vel", TWIST,
                      types.type_hash(TWIST), ros2.QOS_RELIABLE).token()  # fmt: skip
    stamped = token("MS", "/cmd_vel", TWIST_STAMPED, "RIHS01_" + "ef" * 32)
    link = link_for(Site(), StubBus([base, token("MP", "/odom", ODOMETRY, "x")]))
    link.resolve_types(link.discover())
    link.open(None)
    s = Sensors()
    assert link.graph_changed(bag, True, s) is None  # another node: not followed
    assert "is gone" in link.graph_changed(base, False, s) and s.unheard is not None
    assert "now takes" in link.graph_changed(stamped, True, s) and link.cmd_type == TWIST_STAMPED
    fixed = link_for(Site(ros2={"cmd_type": "Twist"}), StubBus([base]))
    fixed.resolve_types(fixed.discover())
    fixed.open(None)
    fixed.graph_changed(base, False, s)
    assert "the site's cmd_type is geometry_msgs/msg/Twist" in fixed.graph_changed(stamped, True, s)
    assert s.unheard is not None and fixed.cmd_type == TWIST  # nothing sent to a mixed key
    wrong = link_for(Site(ros2={"cmd_type": "TwistStamped"}), StubBus([base]))
    with pytest.raises(ValueError, match=r"ros2\.cmd_type is geometry_msgs/msg/TwistStamped"):
        wrong.resolve_types(wrong.discover())


def test_the_check_knows_the_bay_is_inside_the_walls():
    """A robot parked in its bay (the recess behind the +y wall) is where it should be; the
    check's side-wall test had called it beyond the walls."""
    from services.ros2.check import _misplaced

    cfg = ChargingBayEnv().cfg
    o = {"collision": False, "terminated": False}
    w = cfg.corridor_half_width
    assert _misplaced({**o, "pose_corridor": [-6.0, w + 0.74, 0.0]}, cfg, -10.0) is None
    assert "beyond" in _misplaced({**o, "pose_corridor": [5.0, w + 0.74, 0.0]}, cfg, -10.0)
    assert "beyond" in _misplaced({**o, "pose_corridor": [-6.0, w + cfg.bay_depth + 0.1, 0]}, cfg,
                                  -10.0)  # fmt: skip
    assert "beyond" in _misplaced({**o, "pose_corridor": [-6.0, -w - 0.5, 0.0]}, cfg, -10.0)


def test_the_check_warns_of_rays_the_robots_scan_never_covers():
    """A lidar coarser than the env's rays, or one that sees 270°, leaves rays that read "no
    echo" whatever is there; the check had been silent about it."""
    link = link_for(Site(), StubBus())
    fine = scan_bytes(link.types, np.full(720, 5.0))
    assert link.blind_rays(fine) is None
    coarse = link.blind_rays(scan_bytes(link.types, np.full(180, 5.0)))
    assert "120 of the env's 300 rays" in coarse and "env.lidar_rays ≤ 180" in coarse
    partial = scan_bytes(link.types, np.full(1080, 5.0), -0.75 * math.pi, math.radians(0.25))
    warning = link.blind_rays(partial)
    assert warning.startswith(("scan: 74 of the env's 300", "scan: 75 of the env's 300"))
    assert "over 270°" in warning and "≤" not in warning  # (the bins are fine: no hint)


def test_a_topic_with_no_publisher_names_those_of_its_type_that_have_one():
    """`scan: /front/scan` on a robot whose lidar publishes /scan: the check's line names /scan
    (the table above it listed it; the line did not)."""
    from services.ros2.check import _judge_topics

    site = Site(ros2={"scan": "/front/scan"})
    link = link_for(site, StubBus())
    link.resolve_types({})
    row = {"hash": None, "subscriptions": 0, "hz": 10.0, "types": []}
    report = {"problems": [], "warnings": [], "topics": {
        "/scan": {**row, "type": LASER_SCAN, "publishers": 1},
        "/scan_raw_off": {**row, "type": LASER_SCAN, "publishers": 0},
        "/odom": {**row, "type": ODOMETRY, "publishers": 1},
    }}  # fmt: skip
    _judge_topics(site, link, report, {}, Sensors())
    assert report["problems"][0] == ("scan: no publisher of /front/scan (ros2 topic list on the "
                                     "robot); published there: /scan")  # fmt: skip
