"""Unit tests of the key expressions (shared/transport/keys.py): exact keys, and names that could
widen them.

A robot id, role, service or prefix with '/', '*', '$' or '**' would add levels or wildcards to a
key: a publisher on `srrl/*/cmd` reaches every robot. Every such name is refused with ValueError.
"""

from __future__ import annotations

import pytest

from shared.transport.keys import ROLES, Keys, check_name, service_name


def test_robot_keys():
    k = Keys("r0")
    assert k.cmd() == "srrl/r0/cmd"
    assert k.obs() == "srrl/r0/obs"
    assert k.act("forward") == "srrl/r0/actor/forward/act"
    assert k.act("reset") == "srrl/r0/actor/reset/act"
    assert k.score() == "srrl/r0/actor/reset/score"


def test_learner_and_process_keys():
    k = Keys("robot_7", prefix="test-123")
    for role in ROLES:
        assert k.transitions(role) == f"test-123/learner/{role}/transitions"
        assert k.examples(role) == f"test-123/learner/{role}/examples"
        assert k.weights(role) == f"test-123/learner/{role}/weights"
    assert k.heartbeat("actor-forward-robot_7") == "test-123/heartbeat/actor-forward-robot_7"
    assert k.heartbeats() == "test-123/heartbeat/*"
    assert k.alive("learner-reset") == "test-123/alive/learner-reset"
    assert k.alive_all() == "test-123/alive/*"
    assert k.robot == "robot_7" and k.prefix == "test-123"


def test_prefixes_keep_deployments_apart():
    a, b = Keys("r0", prefix="a"), Keys("r0", prefix="b")
    assert a.cmd() != b.cmd() and a.weights("forward") != b.weights("forward")
    assert Keys("r0").cmd() == Keys("r0", prefix="srrl").cmd()


def test_service_of():
    k = Keys("r0")
    assert Keys.service_of(k.alive("sim-r0")) == "sim-r0"
    assert Keys.service_of(k.heartbeat("supervisor-r0")) == "supervisor-r0"
    assert Keys.service_of("sim-r0") == "sim-r0"


def test_service_name():
    assert service_name("sim", robot="r0") == "sim-r0"
    assert service_name("supervisor", robot="r0") == "supervisor-r0"
    assert service_name("actor", "forward", "r0") == "actor-forward-r0"
    assert service_name("learner", "reset") == "learner-reset"
    with pytest.raises(ValueError):
        service_name("actor", "forward", "r/0")
    with pytest.raises(ValueError):
        service_name("x" * 60, "forward", "r0")  # over 64 characters in all


GOOD = ["r0", "R", "robot-1", "robot_1", "a" * 64, "0", "-", "_"]
BAD = [
    "", "a" * 65, "r/0", "/r0", "r0/", "*", "**", "r*", "r/**", "$", "$*", "r$0", "a b", " r0",
    "r0 ", "r.0", "r0?x", "r0#", "r\\0", "r:0", "ロボット", "r0\t", "\n", "r0\x00",
    None, 0, 1.5, b"r0", ["r0"],
]  # fmt: skip
TRAILING_NEWLINE = ["r0\n"]


@pytest.mark.parametrize("name", GOOD)
def test_good_names(name):
    assert check_name("robot id", name) == name
    assert Keys(name, prefix=name).cmd() == f"{name}/{name}/cmd"


@pytest.mark.parametrize("name", BAD + TRAILING_NEWLINE, ids=repr)
def test_bad_robot_ids_are_refused(name):
    with pytest.raises(ValueError, match="robot id"):
        Keys(name)


@pytest.mark.parametrize("name", BAD + TRAILING_NEWLINE, ids=repr)
def test_bad_prefixes_are_refused(name):
    with pytest.raises(ValueError, match="prefix"):
        Keys("r0", prefix=name)


@pytest.mark.parametrize("name", BAD + TRAILING_NEWLINE, ids=repr)
def test_bad_service_names_are_refused(name):
    k = Keys("r0")
    for build in (k.heartbeat, k.alive):
        with pytest.raises(ValueError, match="service"):
            build(name)


@pytest.mark.parametrize(
    "role", ["", "Forward", "FORWARD", "forward/", "*", "**", "$", "forward/act", "fwd", None, 1],
    ids=repr,
)  # fmt: skip
def test_bad_roles_are_refused(role):
    k = Keys("r0")
    for build in (k.act, k.transitions, k.examples, k.weights):
        with pytest.raises(ValueError, match="role"):
            build(role)


def test_no_key_has_wildcards_or_empty_levels():
    k = Keys("r0", prefix="p")
    keys = [k.cmd(), k.obs(), k.score(), k.heartbeat("sim-r0"), k.alive("sim-r0")]
    for role in ROLES:
        keys += [k.act(role), k.transitions(role), k.examples(role), k.weights(role)]
    for key in keys:
        assert "*" not in key and "$" not in key and "//" not in key
        assert not key.startswith("/") and not key.endswith("/")
        assert all(level for level in key.split("/"))
