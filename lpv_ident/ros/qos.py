"""
QoS profiles of the suite's topic contract (docs/ros_interface.md lists them per topic).

Publishers keep history for late joiners where a consumer must not miss the start (samples,
models); subscribers keep every message (KEEP_ALL), so that a consumer that falls behind lags
instead of losing.
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Samples as published: reliable and transient local (the last 1000 are kept), so that a
#: subscriber matched a moment after the publisher started still gets the first samples.
SAMPLE_PUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Forecasts, errors: reliable, volatile, deep enough for bursts at 1 kHz.
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
#: Subscriptions of forecasts and errors: reliable, volatile, every message kept.
STREAM_SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.VOLATILE)
#: Per-signal plotting topics and diagnostics: reliable, shallow.
PLOT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def model_pub_qos(depth: int = 1000) -> QoSProfile:
    """
    Return the QoS of the model publisher: transient local, the last ``depth`` models kept.

    A late joiner gets the latest model at once (after the kept older ones) and a consumer
    matched a moment late at start-up loses none (identifier parameter model_history_depth).
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


MODEL_PUB_QOS = model_pub_qos()
#: Subscribers keep every message (KEEP_ALL): a consumer that falls behind lags, never loses.
#: Models as subscribed: transient local (gets the latest at once).
MODEL_SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)


def sample_sub_qos(durability: str) -> QoSProfile:
    """Return the sample subscription QoS: ``transient_local`` (default) or ``volatile``."""
    policy = (DurabilityPolicy.TRANSIENT_LOCAL if durability == 'transient_local'
              else DurabilityPolicy.VOLATILE)
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000,
                      reliability=ReliabilityPolicy.RELIABLE, durability=policy)
