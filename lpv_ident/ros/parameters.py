"""
Node parameters: declaration with a descriptor, validation at start-up, and the checks used.

A bad value raises :class:`ParameterError` naming the parameter;
:func:`lpv_ident.ros.node_main.run` turns it into one log line and exit status 2.
"""

from typing import Callable, Optional

from lpv_ident.ros.sequence_guard import GuardSettings
from lpv_ident.utils.validation import InputError
from rcl_interfaces.msg import ParameterDescriptor


class ParameterError(InputError):
    """A node parameter has an invalid value; the message names it."""


def declare(node, name: str, default, description: str,
            check: Optional[Callable] = None, dynamic: bool = False):
    """
    Declare parameter ``name`` with a descriptor, read it once and validate it.

    ``check(value)`` returns an error text (or None); a bad value raises
    :class:`ParameterError` naming the parameter. ``dynamic`` allows any type (converted by the
    caller's own validation, e.g. an int given for a float).
    """
    descriptor = ParameterDescriptor(description=description, dynamic_typing=dynamic)
    try:
        value = node.declare_parameter(name, default, descriptor).value
    except Exception as exc:  # noqa: B902 rclpy raises several types for a bad override
        raise ParameterError(f'parameter {name!r}: {exc}') from exc
    if check is not None:
        problem = check(value)
        if problem:
            raise ParameterError(f'parameter {name!r} = {value!r}: {problem}')
    return value


def positive(value) -> Optional[str]:
    """Check a number is > 0."""
    return None if isinstance(value, (int, float)) and value > 0 else 'must be > 0'


def non_negative(value) -> Optional[str]:
    """Check a number is >= 0."""
    return None if isinstance(value, (int, float)) and value >= 0 else 'must be >= 0'


def one_of(*allowed) -> Callable:
    """Return a check that the value is one of ``allowed``."""
    def check(value):
        return None if value in allowed else f'must be one of {list(allowed)}'
    return check


def declare_sample_durability(node) -> str:
    """Declare ``sample_durability``: volatile for sample publishers that offer only that."""
    return declare(node, 'sample_durability', 'transient_local',
                   'Durability requested on the sample topic: transient_local (gets the '
                   'samples published just before matching) or volatile (for publishers '
                   'offering volatile only)', one_of('transient_local', 'volatile'))


def use_sim_time(node) -> bool:
    """Return the node's ``use_sim_time`` (declared by rclpy itself)."""
    return bool(node.get_parameter('use_sim_time').value)


def declare_guard_settings(node) -> GuardSettings:
    """
    Declare the sample sequence guard's bounds; return a :class:`GuardSettings`.

    ``max_index_jump`` (samples) and ``max_stamp_jump_s`` bound the step one sample may take,
    ``resync_samples`` is how many consistent samples move the guard onto a new sequence
    (docs/ros_interface.md, "Sample order").
    """
    defaults = GuardSettings()
    index_jump = declare(node, 'max_index_jump', defaults.max_index_jump,
                         'Largest sample_index step one sample may take (samples)',
                         lambda v: None if isinstance(v, int) and v >= 1 else 'must be >= 1')
    stamp_jump = declare(node, 'max_stamp_jump_s', defaults.max_stamp_jump_ns * 1e-9,
                         'Largest stamp step one sample may take (s)', positive, dynamic=True)
    resync = declare(node, 'resync_samples', defaults.resync_samples,
                     'Consistent samples after a jump or of another stream that move the '
                     'identifier onto them', lambda v: None if isinstance(v, int) and v >= 1
                     else 'must be >= 1')
    return GuardSettings(max_index_jump=index_jump,
                         max_stamp_jump_ns=max(1, int(round(float(stamp_jump) * 1e9))),
                         resync_samples=resync)
