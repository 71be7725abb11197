"""QoS between a bag's recorded offers and rclpy profiles, adapted as ``ros2 bag`` does."""

from __future__ import annotations

from collections.abc import Sequence

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from hdb_collab.bags import INFINITE

_HUGE_NS = 2**31 * 10**9  # DDS reports "infinite" durations in several ways; anything this long is one


def adapted_profile(offers: Sequence[Qos], depth: int = 10) -> QoSProfile:
    """One profile matching every offer: reliable / transient local only if all offers are."""
    reliable = bool(offers) and all(q.reliability == QosReliability.RELIABLE for q in offers)
    transient = bool(offers) and all(q.durability == QosDurability.TRANSIENT_LOCAL for q in offers)
    depths = [q.depth for q in offers if q.history == QosHistory.KEEP_LAST and q.depth > 0]
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=max([depth, *depths]),
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )


def _time(duration: Duration) -> QosTime:
    ns = duration.nanoseconds
    if ns <= 0 or ns >= _HUGE_NS:
        return INFINITE
    return QosTime(sec=ns // 10**9, nsec=ns % 10**9)


def recorded_offer(profile: QoSProfile) -> Qos:
    """An rclpy profile (from ``get_publishers_info_by_topic``) as a bag records it."""
    history = {HistoryPolicy.KEEP_LAST: QosHistory.KEEP_LAST, HistoryPolicy.KEEP_ALL: QosHistory.KEEP_ALL}
    reliability = {
        ReliabilityPolicy.RELIABLE: QosReliability.RELIABLE,
        ReliabilityPolicy.BEST_EFFORT: QosReliability.BEST_EFFORT,
    }
    durability = {
        DurabilityPolicy.TRANSIENT_LOCAL: QosDurability.TRANSIENT_LOCAL,
        DurabilityPolicy.VOLATILE: QosDurability.VOLATILE,
    }
    liveliness = {
        LivelinessPolicy.AUTOMATIC: QosLiveliness.AUTOMATIC,
        LivelinessPolicy.MANUAL_BY_TOPIC: QosLiveliness.MANUAL_BY_TOPIC,
    }
    return Qos(
        history=history.get(profile.history, QosHistory.UNKNOWN),
        depth=int(profile.depth),
        reliability=reliability.get(profile.reliability, QosReliability.UNKNOWN),
        durability=durability.get(profile.durability, QosDurability.UNKNOWN),
        deadline=_time(profile.deadline),
        lifespan=_time(profile.lifespan),
        liveliness=liveliness.get(profile.liveliness, QosLiveliness.UNKNOWN),
        liveliness_lease_duration=_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )
