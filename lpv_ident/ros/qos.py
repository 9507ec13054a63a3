"""
QoS profiles of the suite's topic contract (docs/ros_interface.md lists them per topic).

Publishers are reliable with a deep resend buffer; the model publisher keeps its history for
late joiners (transient local: a late consumer gets the latest model at once), the sample
stream is volatile by default (a late joiner starts at the current sample). Subscribers keep
every message (KEEP_ALL), so that a consumer that falls behind lags instead of losing.
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def sample_pub_qos(durability: str = 'volatile') -> QoSProfile:
    """
    Return the QoS of the sample publisher: reliable, depth 1000, ``volatile`` by default.

    The depth is the writer's resend buffer: a reader that misses a delivery under load gets
    it again as long as it is among the last 1000. Volatile (the default) offers the stream
    from the current sample on, so that ``ros2 topic echo /sample`` shows the present;
    ``transient_local`` also hands the kept 1000 samples to every late joiner (docs/
    ros_interface.md weighs the two). The suite's consumers subscribe before the simulator
    starts (its ``wait_for_subscribers``), so they get every sample either way.
    """
    policy = (DurabilityPolicy.TRANSIENT_LOCAL if durability == 'transient_local'
              else DurabilityPolicy.VOLATILE)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                      reliability=ReliabilityPolicy.RELIABLE, durability=policy)


#: Samples as published by default (see :func:`sample_pub_qos`).
SAMPLE_PUB_QOS = sample_pub_qos()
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


def sample_sub_qos(durability: str = 'volatile') -> QoSProfile:
    """Return the sample subscription QoS: ``volatile`` (default) or ``transient_local``."""
    policy = (DurabilityPolicy.TRANSIENT_LOCAL if durability == 'transient_local'
              else DurabilityPolicy.VOLATILE)
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000,
                      reliability=ReliabilityPolicy.RELIABLE, durability=policy)
