"""
docs/ros_interface.md lists every node parameter as the nodes declare it (live or read-only).

The tables are made here from the declarations; ``PYTHONPATH=. python
test/package/test_docs_parameters.py`` prints them for the document. Configuration fields
without an entry in ``lpv_ident.ros.config_parameters`` (new ones) are declared generically
and not listed.
"""

from pathlib import Path

from lpv_ident.engine.simulator import SimulatorConfig
from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.mpc.ltv_mpc import MPCConfig
from lpv_ident.ros.config_parameters import IDENTIFIER_FIELDS, MPC_FIELDS, SIMULATOR_FIELDS
from lpv_ident.ros.nodes import (engine_simulator_node, identifier_node, predictor_node,
                                 recorder_node)
from lpv_ident.ros.parameters import config_specs, diagnostics_period_spec

REPO = Path(__file__).resolve().parents[2]


def _number(value) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def _default(value) -> str:
    if isinstance(value, bool):
        return '`true`' if value else '`false`'
    if isinstance(value, list):
        return '`[' + ', '.join(_number(v) for v in value) + ']`'
    return f"`'{value}'`" if value == '' else f'`{_number(value)}`'


def _allowed(spec) -> str:
    parts = []
    if spec.low is not None and spec.high is not None:
        parts.append(f'[{_number(spec.low)}, {_number(spec.high)}]')
    if spec.constraints():
        parts.append(spec.constraints())
    return '; '.join(parts) or 'any'


def _table(title: str, specs, defaults: bool = True) -> str:
    head = '| parameter | type | ' + ('default | ' if defaults else '') + \
        'meaning, unit | allowed | after start |'
    rows = [f'**{title}**', '', head, '|' + ' --- |' * (6 if defaults else 5)]
    for spec in specs:
        kind = spec.ros_type.name.lower().replace('_array', '[]')
        default = f' {_default(spec.default)} |' if defaults else ''
        when = '**live**' if spec.live else 'read-only'
        rows.append(f'| `{spec.name}` | {kind} |{default} {spec.description} | '
                    f'{_allowed(spec)} | {when} |')
    return '\n'.join(rows) + '\n'


def _documented(config_class, docs, live=()):
    return [spec for spec in config_specs(config_class, docs, live) if spec.name in docs]


def parameter_tables() -> str:
    """Return the markdown tables of every node's parameters."""
    return '\n'.join([
        _table('identifier, node settings (config/identifier_node.yaml)',
               identifier_node.NODE_SPECS),
        _table('identifier, MLOS-ELM settings: the fields of IdentifierConfig (defaults in '
               'config/identifier.yaml)', _documented(IdentifierConfig, IDENTIFIER_FIELDS),
               defaults=False),
        _table('predictor (config/predictor.yaml)', predictor_node.SPECS),
        _table('engine_simulator, node settings (config/engine_simulator_node.yaml)',
               engine_simulator_node.NODE_SPECS),
        _table('engine_simulator, flight and engine: the fields of SimulatorConfig (defaults '
               'in config/engine_simulator.yaml)',
               _documented(SimulatorConfig, SIMULATOR_FIELDS, live=('mode',)), defaults=False),
        _table('recorder (config/recorder.yaml)', recorder_node.SPECS),
        _table('mpc_controller: diagnostics_period_s and the fields of MPCConfig (defaults in '
               'config/mpc_controller.yaml)',
               [diagnostics_period_spec()] + _documented(MPCConfig, MPC_FIELDS),
               defaults=False),
    ])


def test_the_interface_document_has_every_parameter_table():
    document = (REPO / 'docs' / 'ros_interface.md').read_text()
    for table in parameter_tables().split('\n**')[0:]:
        table = table if table.startswith('**') else '**' + table
        assert table.strip() in document, f'docs/ros_interface.md lacks or differs:\n{table}'


if __name__ == '__main__':
    print(parameter_tables())
