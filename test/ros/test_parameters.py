"""
Parameter declarations: types, ranges, read-only and live, unknown names, config dataclasses.

A real rclpy node in a private context (no mocks); the tables of config_parameters checked
against the configuration dataclasses' own validation.
"""

from dataclasses import dataclass, fields
import importlib
from pathlib import Path
import re
from typing import Optional, Tuple

from lpv_ident.engine.simulator import SimulatorConfig
from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.mpc.ltv_mpc import MPCConfig
from lpv_ident.ros.config_parameters import IDENTIFIER_FIELDS, MPC_FIELDS, SIMULATOR_FIELDS
from lpv_ident.ros.parameters import (config_specs, FieldDoc, NodeParameters, ParameterError,
                                      Spec)
from lpv_ident.utils import entry_points
from lpv_ident.utils.validation import InputError
import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import private_domain_id

REPO = Path(__file__).resolve().parents[2]
SPECS = (Spec('rate_hz', 50.0, 'Rate, Hz.', above=0.0, high=1000.0, live=True),
         Spec('depth', 10, 'Depth, messages.', low=1, high=100),
         Spec('mode', 'fast', 'Mode.', choices=('fast', 'slow'), live=True))


@pytest.fixture
def make_node():
    """Return a factory of nodes (with start-up overrides) in a private rclpy context."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=private_domain_id())
    made = []

    def make(*overrides):
        node = Node('params_test', context=context, parameter_overrides=list(overrides))
        made.append(node)
        return node
    yield make
    for node in made:
        node.destroy_node()
    rclpy.try_shutdown(context=context)


def test_start_values_are_typed_checked_and_ints_taken_for_floats(make_node):
    params = NodeParameters(make_node(Parameter('rate_hz', value=5)), SPECS)
    assert params.values['rate_hz'] == 5.0 and isinstance(params.values['rate_hz'], float)
    descriptor = params.node.describe_parameter('depth')
    assert descriptor.read_only and descriptor.integer_range[0].to_value == 100
    assert params.node.describe_parameter('mode').additional_constraints == 'one of: fast, slow'


@pytest.mark.parametrize('override, words', [
    (Parameter('rate_hz', value='fast'), "rate_hz = 'fast': expected a number"),
    (Parameter('rate_hz', value=0.0), 'rate_hz = 0.0: must be > 0'),
    (Parameter('depth', value=0), 'depth = 0: must be in [1, 100]'),
    (Parameter('rate_hz', value=float('nan')), 'rate_hz = nan: must be finite'),
    (Parameter('mode', value='bogus'), "must be one of ['fast', 'slow']"),
    (Parameter('rate_hzz', value=1.0), "['rate_hzz']"),
])
def test_bad_start_values_and_unknown_names_are_refused(make_node, override, words):
    with pytest.raises(ParameterError, match=re.escape(words)):
        NodeParameters(make_node(override), SPECS)


def test_live_values_are_applied_refused_ones_change_nothing(make_node):
    params = NodeParameters(make_node(), SPECS)
    applied = []

    def apply_mode(value):
        if value == 'slow' and applied:
            raise InputError('slow refused by the node')
        applied.append(value)
    params.watch({'rate_hz': applied.append, 'mode': apply_mode})
    node = params.node
    assert node.set_parameters([Parameter('rate_hz', value=20)])[0].successful
    assert applied == [20.0] and node.get_parameter('rate_hz').value == 20.0
    for bad in (Parameter('rate_hz', value=-1.0), Parameter('rate_hz', value='x'),
                Parameter('depth', value=5), Parameter('mode', value='slow')):
        result = node.set_parameters([bad])[0]
        assert not result.successful and result.reason, bad
    assert node.get_parameter('rate_hz').value == 20.0 and params.values['rate_hz'] == 20.0
    assert node.get_parameter('mode').value == 'fast' and node.get_parameter('depth').value == 10


def test_every_live_parameter_needs_an_applier(make_node):
    params = NodeParameters(make_node(), SPECS)
    with pytest.raises(ValueError, match='appliers'):
        params.watch({'rate_hz': print})


@dataclass(frozen=True)
class Extended:
    """A configuration with a field no table describes (as one added later would be)."""

    gain: float = 1.0
    names: Tuple[str, ...] = ()
    new_field: int = 3
    limit: Optional[float] = None


def test_config_fields_become_parameters_also_undocumented_ones(make_node):
    specs = {s.name: s for s in config_specs(Extended, {'gain': FieldDoc('Gain.', low=0.0)})}
    assert set(specs) == {f.name for f in fields(Extended)}
    assert specs['new_field'].ros_type == Parameter.Type.INTEGER
    assert 'Extended.new_field' in specs['new_field'].description
    assert specs['names'].ros_type == Parameter.Type.STRING_ARRAY
    assert specs['limit'].ros_type == Parameter.Type.DOUBLE
    assert not any(s.live for s in specs.values())
    params = NodeParameters(make_node(Parameter('new_field', value=4)), list(specs.values()))
    assert params.values == {'gain': 1.0, 'names': [], 'new_field': 4, 'limit': None}
    with pytest.raises(ParameterError, match='limit'):
        NodeParameters(make_node(Parameter('limit', value='high')), list(specs.values()))


@pytest.mark.parametrize('config_class, table', [
    (IdentifierConfig, IDENTIFIER_FIELDS), (SimulatorConfig, SIMULATOR_FIELDS),
    (MPCConfig, MPC_FIELDS)])
def test_documented_ranges_agree_with_the_dataclass_validation(config_class, table):
    names = {f.name for f in fields(config_class)}
    assert set(table) <= names, f'stale entries {set(table) - names}'
    for spec in config_specs(config_class, table):
        if spec.ros_type not in (Parameter.Type.DOUBLE, Parameter.Type.INTEGER):
            continue
        for bound, outside in ((spec.low, -1), (spec.high, 1)):
            if bound is None:
                continue
            try:                                  # the bound itself is allowed ...
                config_class.from_dict({spec.name: bound})
            except InputError as exc:             # ... unless it depends on another field
                assert spec.constraint or not str(exc).startswith(spec.name), exc
            step = 1 if spec.ros_type == Parameter.Type.INTEGER else abs(bound) * 1e-6 + 1e-9
            with pytest.raises(InputError, match=spec.name):
                config_class.from_dict({spec.name: bound + outside * step})
        if spec.above is not None:
            with pytest.raises(InputError, match=spec.name):
                config_class.from_dict({spec.name: spec.above})


def test_every_console_script_enters_through_entry_points():
    scripts = re.findall(r"'(\w+) = lpv_ident\.utils\.entry_points:(\w+)'",
                         (REPO / 'setup.py').read_text())
    tools = {**entry_points.NODE_TOOLS, **entry_points.OFFLINE_TOOLS}
    assert scripts and all(name == function for name, function in scripts)
    assert {name for name, _ in scripts} == set(tools)
    for name, target in tools.items():
        assert callable(getattr(entry_points, name))
        module, function = target.split(':')
        assert callable(getattr(importlib.import_module(module), function)), target
