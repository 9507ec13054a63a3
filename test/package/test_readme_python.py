"""The README's Python API example runs as written (no ROS)."""

from pathlib import Path
import re
import shutil

import numpy as np
from sample_rows import engine_like_rows

REPO = Path(__file__).resolve().parents[2]


def test_the_readme_python_example_runs(tmp_path, monkeypatch):
    text = (REPO / 'README.md').read_text()
    section = text[text.index('## Python API'):]
    code = re.search(r'```python\n(.*?)```', section, re.S).group(1)
    shutil.copytree(REPO / 'config', tmp_path / 'config')
    monkeypatch.chdir(tmp_path)
    rows = engine_like_rows(400, seed=3)
    rng = np.random.default_rng(0)
    rows = rows * (1 + 0.002 * rng.uniform(-1, 1, rows.shape))   # noisy sensors
    namespace = {'samples': [(r[:2], r[2:3], r[3:]) for r in rows]}
    exec(compile(code, 'README.md', 'exec'), namespace)
    assert namespace['forecast'].y.shape == (6, 4)
    assert np.all(np.isfinite(namespace['forecast'].y))
    assert namespace['observer'].n_updates == 400   # product mode: a model from sample 0 on
    assert (tmp_path / 'state.npz').is_file()
