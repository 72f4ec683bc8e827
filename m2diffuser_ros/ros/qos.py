"""QoS profiles of the nodes, from the names used in their parameters."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

_RELIABILITY = {"best_effort": ReliabilityPolicy.BEST_EFFORT, "reliable": ReliabilityPolicy.RELIABLE}


def stream_qos(reliability: str, depth: int = 1) -> QoSProfile:
    """Sensor-style streams (scans, poses): keep the last ``depth``, volatile.

    A best_effort subscription matches reliable and best-effort publishers alike; a reliable
    publisher matches both kinds of subscriber.
    """
    if reliability not in _RELIABILITY:
        raise ValueError(f"reliability must be one of {sorted(_RELIABILITY)}, got {reliability!r}")
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth), reliability=_RELIABILITY[reliability],
                      durability=DurabilityPolicy.VOLATILE)


def latched_qos() -> QoSProfile:
    """Reliable, transient local, depth 1: a late subscriber still gets the last message."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def command_qos() -> QoSProfile:
    """Reliable, volatile: controller commands (never replayed to a controller that starts later)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
