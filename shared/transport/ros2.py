"""ROS 2 on Zenoh, as a robot speaks it: the key of a topic's data, the attachment every
rmw_zenoh sample carries, and the liveliness tokens of ROS 2's graph. Pure: strings and bytes.

Two conventions (docs/ros2.md; the sources: ros2/rmw_zenoh docs/design.md, liveliness_utils.cpp,
attachment_helpers.cpp; eclipse-zenoh/zenoh-plugin-ros2dds ros2_utils.rs):

    rmw_zenoh  (Jazzy ≥ 0.2.4, Kilted, Rolling)
        data key   <domain>/<topic without leading slash>/<pkg>::msg::dds_::<Type>_/<type hash>
        attachment int64 sequence number, int64 source timestamp (ns), both little-endian, then
                   0x10 and a 16-byte GID: 33 bytes (a subscription drops a sample without one)
        graph      @ros2_lv/<domain>/<zid>/<nid>/<eid>/<NN|MP|MS>/<enclave>/<ns>/<node>
                   [/<topic>/<type>/<hash>/<qos>], '/' inside a name written '%'
    ros2dds    (zenoh-bridge-ros2dds 1.x)
        data key   [<bridge namespace>/]<topic without leading slash>; raw CDR, no attachment
"""

from __future__ import annotations

import dataclasses
import struct

BACKENDS = ("rmw_zenoh", "ros2dds")
GRAPH_PREFIX = "@ros2_lv"
NO_TYPE_HASH = "TypeHashNotSupported"  # Humble: no type hashes
QOS_RELIABLE = "::,10:,:,:,,"  # reliable, volatile, keep last 10 (rmw_zenoh's compact form)
QOS_SENSOR = "2::,1:,:,:,,"  # best effort, keep last 1
_ATTACHMENT = struct.Struct("<qqB16s")
GID_BYTES = 16


def topic_key(topic: str) -> str:
    """A fully qualified topic name as it stands in a data key: no leading or trailing '/'."""
    name = topic.strip("/")
    if not name or "//" in name or any(c in name for c in "*$?#"):
        raise ValueError(f"not a ROS 2 topic name: {topic!r}")
    return name


def dds_type(type_name: str) -> str:
    """`geometry_msgs/msg/Twist` → `geometry_msgs::msg::dds_::Twist_` (the DDS type name)."""
    parts = type_name.split("/")
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"a ROS 2 type is pkg/msg/Name, got {type_name!r}")
    pkg, kind, name = parts
    return f"{pkg}::{kind}::dds_::{name}_"


def ros_type(dds: str) -> str:
    """The inverse of `dds_type`."""
    parts = dds.split("::")
    if len(parts) != 4 or parts[2] != "dds_" or not parts[3].endswith("_"):
        raise ValueError(f"not a DDS type name: {dds!r}")
    return f"{parts[0]}/{parts[1]}/{parts[3][:-1]}"


def data_key(
    backend: str, topic: str, type_name: str = "", type_hash: str = "", domain: int = 0,
    namespace: str = "",
) -> str:  # fmt: skip
    """The key expression of a topic's samples (rmw_zenoh: with its type and hash; ros2dds:
    with the bridge's namespace, if it has one)."""
    if backend == "rmw_zenoh":
        return f"{int(domain)}/{topic_key(topic)}/{dds_type(type_name)}/{type_hash or NO_TYPE_HASH}"
    if backend == "ros2dds":
        prefix = namespace.strip("/")
        return f"{prefix}/{topic_key(topic)}" if prefix else topic_key(topic)
    raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")


# --- the attachment of an rmw_zenoh sample --------------------------------------------------------
def attachment(seq: int, timestamp_ns: int, gid: bytes) -> bytes:
    """33 bytes: the publisher's sequence number, the source time (ns) and its 16-byte GID."""
    if len(gid) != GID_BYTES:
        raise ValueError(f"a GID has {GID_BYTES} bytes, got {len(gid)}")
    return _ATTACHMENT.pack(int(seq), int(timestamp_ns), GID_BYTES, bytes(gid))


@dataclasses.dataclass(frozen=True)
class Attachment:
    seq: int
    timestamp_ns: int
    gid: bytes


def parse_attachment(raw: bytes | None) -> Attachment | None:
    """The attachment of a received sample, or None when it has none or not this layout."""
    if raw is None or len(raw) != _ATTACHMENT.size:
        return None
    seq, stamp, gid_len, gid = _ATTACHMENT.unpack(raw)
    return None if gid_len != GID_BYTES else Attachment(seq, stamp, gid)


# --- the graph's liveliness tokens ----------------------------------------------------------------
def mangle(name: str) -> str:
    """A name inside a token: '/' written '%', an empty (or root) name '%'."""
    return name.replace("/", "%") if name.strip("/") else "%"


def unmangle(text: str) -> str:
    return "" if text == "%" else text.replace("%", "/")


@dataclasses.dataclass(frozen=True)
class Entity:
    """One entity of a ROS 2 graph, as its liveliness token describes it."""

    domain: int
    zid: str
    node_id: int
    entity_id: int
    kind: str  # NN node, MP publisher, MS subscription, SS / SC service server / client
    enclave: str
    namespace: str
    node: str
    topic: str = ""
    type_name: str = ""  # pkg/msg/Name
    type_hash: str = ""
    qos: str = ""

    def token(self) -> str:
        parts = [
            GRAPH_PREFIX,
            str(self.domain),
            self.zid,
            str(self.node_id),
            str(self.entity_id),
            self.kind,
            mangle(self.enclave),
            mangle(self.namespace),
            mangle(self.node),
        ]
        if self.kind != "NN":
            parts += [mangle(self.topic), dds_type(self.type_name), self.type_hash, self.qos]
        return "/".join(parts)


def parse_token(key: str) -> Entity | None:
    """The entity a graph liveliness token describes; None for any other key (or a kind this
    driver does not read: services, actions)."""
    parts = str(key).split("/")
    if len(parts) < 9 or parts[0] != GRAPH_PREFIX:
        return None
    try:
        domain, node_id, entity_id = int(parts[1]), int(parts[3]), int(parts[4])
    except ValueError:
        return None
    kind = parts[5]
    base = dict(
        domain=domain,
        zid=parts[2],
        node_id=node_id,
        entity_id=entity_id,
        kind=kind,
        enclave=unmangle(parts[6]),
        namespace=unmangle(parts[7]),
        node=unmangle(parts[8]),
    )
    if kind == "NN" and len(parts) == 9:
        return Entity(**base)
    if kind not in ("MP", "MS") or len(parts) != 13:
        return None
    try:
        type_name = ros_type(parts[10])
    except ValueError:
        return None
    return Entity(**base, topic=unmangle(parts[9]), type_name=type_name, type_hash=parts[11],
                  qos=parts[12])  # fmt: skip


def graph_key(domain: int = 0) -> str:
    """Every graph token of a domain (what a node asks for at start and watches)."""
    return f"{GRAPH_PREFIX}/{int(domain)}/**"
