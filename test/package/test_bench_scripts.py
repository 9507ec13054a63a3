"""Every benchmark runs from a checkout as its docstring says (python bench/X.py)."""

import os
from pathlib import Path
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parents[2]
SCRIPTS = sorted((REPO / 'bench').glob('bench_*.py'))


def test_there_are_benchmarks():
    assert len(SCRIPTS) >= 5


@pytest.mark.parametrize('script', SCRIPTS, ids=lambda p: p.name)
def test_a_benchmark_imports_from_a_checkout_without_pythonpath(script, tmp_path):
    # Load the script as a module (its imports, not its main) from another directory, with
    # no PYTHONPATH: the script must find the package itself.
    env = {k: v for k, v in os.environ.items() if k != 'PYTHONPATH'}
    code = f'import runpy; runpy.run_path({str(script)!r}, run_name="bench_import_check")'
    result = subprocess.run([sys.executable, '-c', code], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
