"""The noise-level sweep of the evaluation: real simulator, real identifiers, 30 s of flight."""

from lpv_ident.evaluation.cli import main
from lpv_ident.evaluation.experiment import EvaluationSettings, PAPER, PRODUCT
from lpv_ident.evaluation.report import noise_level_table
from lpv_ident.evaluation.robustness import noise_level_sweep, PRODUCT_LS
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest

SETTINGS = EvaluationSettings(duration_s=30.0)


@pytest.fixture(scope='module')
def levels():
    return noise_level_sweep(SETTINGS, (0.1, 1.0), workers=1)


def test_errors_grow_with_the_noise_and_product_mode_stays_bounded(levels):
    low, high = levels
    assert (low.noise_pct, high.noise_pct) == (0.1, 1.0)
    assert set(low.stats) == {PRODUCT, PRODUCT_LS, 'RLS', PAPER}
    # ten times the noise: every product-mode average at least doubles ...
    assert np.all(high.stats[PRODUCT].average > 2.0 * low.stats[PRODUCT].average)
    # ... and stays within the noise bound at the maximum (1 %: 1.2 % allowed), where RLS and
    # paper mode are far off
    assert high.stats[PRODUCT].maximum.max() < 1.2
    assert np.all(high.stats[PRODUCT].maximum < high.stats['RLS'].maximum)
    assert high.stats[PAPER].maximum.max() > 10.0
    assert high.stats[PRODUCT_LS].maximum.max() < 1.2
    assert 0.0 <= high.invalid_fraction[PRODUCT] < 0.5 and PRODUCT_LS in high.invalid_fraction


def test_sweep_reproduces_bit_for_bit(levels):
    again = noise_level_sweep(SETTINGS, (1.0,), workers=1)[0]
    for method, stats in levels[1].stats.items():
        assert np.array_equal(stats.average, again.stats[method].average)
        assert np.array_equal(stats.maximum, again.stats[method].maximum)


def test_table_has_a_row_per_level(levels):
    text = noise_level_table(levels)
    rows = [line for line in text.splitlines() if line.startswith('| 0.1 %')
            or line.startswith('| 1 %')]
    assert len(rows) == 2 and 'RLS' in text.splitlines()[0]


@pytest.mark.parametrize('values', [(), (0.0,), (-0.2,), (11.0,), (float('nan'),)])
def test_bad_levels_are_refused(values):
    with pytest.raises(InputError):
        noise_level_sweep(SETTINGS, values, workers=1)


def test_cli_refuses_bad_levels_and_skips_the_sweep_without_noise(tmp_path, capsys):
    assert main(['--output-dir', str(tmp_path), '--noise-levels', '0', '--no-progress']) == 2
    assert '--noise-levels' in capsys.readouterr().err
    code = main(['--output-dir', str(tmp_path), '--altitudes', '1000', '--duration-s', '4',
                 '--noise', 'no', '--seeds', '0', '--long-run-flights', '0', '--no-two-state',
                 '--noise-levels', '0.5', '--workers', '1', '--no-progress'])
    assert code == 0
    assert 'Noise levels' not in (tmp_path / 'report.md').read_text()


def test_cli_writes_the_sweep_into_the_report(tmp_path):
    code = main(['--output-dir', str(tmp_path), '--altitudes', '1000', '--duration-s', '4',
                 '--noise', 'yes', '--seeds', '0', '--long-run-flights', '0', '--no-two-state',
                 '--noise-levels', '0.5', '2', '--workers', '1', '--no-progress'])
    assert code == 0
    report = (tmp_path / 'report.md').read_text()
    section = report.split('## Noise levels')[1]
    assert '| 0.5 % |' in section and '| 2 % |' in section
