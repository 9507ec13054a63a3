"""Smooth, engine-like synthetic samples inside the identifier's configured ranges (no ROS)."""

from lpv_ident.identification.config import IdentifierConfig
import numpy as np

ROW_NAMES = ('ng_pct', 'np_pct', 'wf_kgps', 'p3_kpa', 't44_k')


def engine_like_rows(n: int, seed: int, config: IdentifierConfig = None) -> np.ndarray:
    """
    Return n rows (ng_pct, np_pct, wf_kgps, p3_kpa, t44_k) moving inside the config's ranges.

    Built in normalized units (Eq. 5): fuel flow oscillates, ng follows it with a first-order
    lag, np sways around an off-centre point, P3 and T44 are affine in ng and fuel flow.
    """
    config = config or IdentifierConfig()
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.02
    wf = 0.6 * np.sin(0.7 * t) + 0.02 * rng.standard_normal(n)
    ng = np.empty(n)
    ng[0] = 0.0
    for i in range(1, n):
        ng[i] = ng[i - 1] + 0.05 * (wf[i - 1] - ng[i - 1])
    np_n = 0.6 + 0.2 * np.sin(0.5 * t)
    p3 = 0.8 * ng + 0.1
    t44 = 0.5 * ng + 0.3 * wf
    normalized = {'ng_pct': ng, 'np_pct': np_n, 'wf_kgps': wf, 'p3_kpa': p3, 't44_k': t44}
    norm = config.normalizer()
    columns = [norm.denormalize(normalized[name], index=[norm.index(name)])
               for name in ROW_NAMES]
    return np.column_stack(columns)
