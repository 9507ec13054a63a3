"""IdentifierConfig: defaults, YAML loading, validation of every field."""

from pathlib import Path

from lpv_ident.identification.config import IdentifierConfig
import pytest

CONFIG_DIR = Path(__file__).resolve().parents[2] / 'config'


def test_shipped_yaml_loads_and_matches_paper_defaults():
    config = IdentifierConfig.from_yaml(CONFIG_DIR / 'identifier.yaml')
    assert config.hidden_per_group == (2, 2, 2)
    assert config.ridge_lambda == 1e-8
    assert config.delta_pct == 0.005
    assert config.state_names == ('ng_pct', 'np_pct')
    assert config.output_names == ('p3_kpa', 't44_k')


def test_yaml_with_unknown_key_is_rejected(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('identifier:\n  ros__parameters:\n    delta: 0.1\n')
    with pytest.raises(ValueError, match=r"unknown identifier parameter key\(s\) \['delta'\]"):
        IdentifierConfig.from_yaml(path)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match='not found'):
        IdentifierConfig.from_yaml(tmp_path / 'missing.yaml')


@pytest.mark.parametrize('changes, match', [
    ({'mode': 'fast'}, 'mode must be one of'),
    ({'hidden_per_group': [2, 2]}, 'hidden_per_group must have 3'),
    ({'hidden_per_group': [2, 0, 2]}, 'hidden_per_group'),
    ({'range_min': [0, 0, 0]}, 'range_min must have 5'),
    ({'range_min': [100, 99, 0.06, 950, 850]}, 'd_max > d_min'),
    ({'scheduling_name': 'p3_kpa'}, 'scheduling_name'),
    ({'forgetting': 1.5}, 'forgetting = 1.5 is outside'),
    ({'forgetting': 0.0}, 'forgetting = 0 is outside'),
    ({'ridge_lambda': -1.0}, 'ridge_lambda'),
    ({'delta_pct': float('nan')}, 'delta_pct must be finite'),
    ({'seed': -1}, 'seed'),
    ({'state_names': ['ng_pct', 'ng_pct']}, 'unique'),
])
def test_invalid_values_rejected(changes, match):
    with pytest.raises(ValueError, match=match):
        IdentifierConfig().replace(**changes)


def test_yaml_numbers_written_without_exponent_sign_are_coerced(tmp_path):
    # YAML 1.1 reads 1.0e10 as a string; the config must still hold floats.
    path = tmp_path / 'p.yaml'
    path.write_text('identifier:\n  ros__parameters:\n    p_trace_max: 1.0e10\n'
                    '    ridge_lambda: 1e-8\n')
    config = IdentifierConfig.from_yaml(path)
    assert config.p_trace_max == 1e10 and isinstance(config.p_trace_max, float)
    assert config.ridge_lambda == 1e-8
