"""Synthetic LPV plants with known matrices, shared by the identifier tests."""

from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
import numpy as np

# Physical ranges of the synthetic signals (states, input, outputs), chosen like an engine's.
RANGES_MIN = (80.0, 99.0, 0.06, 900.0, 800.0)
RANGES_MAX = (100.0, 101.0, 0.14, 1400.0, 1200.0)


class TeacherPlant:
    """
    A normalized LPV plant inside the MLOS-ELM model class: its A, B, C, D come from Eq. 9.

    It uses the identifier's own W, b (same seed) and a fixed ``beta_true``, so the true
    matrices at any alpha are known exactly and a perfect identifier can reach them.
    """

    def __init__(self, config: IdentifierConfig):
        self.net = MLOSELM(config)
        # Desired smooth entries over alpha_bar (columns: targets x1+, x2+, y3, y4; one row of
        # functions per group x1, x2, u), fitted into each group's hidden nodes by least
        # squares; the fitted network is then the exact truth.
        desired = [
            [lambda a: 0.85 + 0.05 * a, lambda a: 0.05 + 0.0 * a,
             lambda a: 0.5 + 0.1 * a, lambda a: 0.3 + 0.0 * a],
            [lambda a: 0.02 + 0.0 * a, lambda a: 0.75 - 0.05 * a,
             lambda a: 0.2 + 0.0 * a, lambda a: -0.2 + 0.05 * a],
            [lambda a: 0.15 + 0.03 * a, lambda a: 0.1 + 0.0 * a,
             lambda a: 0.3 + 0.0 * a, lambda a: 0.4 - 0.1 * a],
        ]
        grid = np.linspace(-1.0, 1.0, 41)
        hidden = np.array([self.net.hidden(a) for a in grid])
        beta = np.zeros((config.n_hidden, 4))
        for group, functions in enumerate(desired):
            nodes = np.flatnonzero(self.net.group_of_node == group)
            for target, func in enumerate(functions):
                beta[nodes, target] = np.linalg.lstsq(hidden[:, nodes], func(grid),
                                                      rcond=None)[0]
        self.net.beta = beta
        self.beta_true = beta.copy()
        self.norm = config.normalizer()

    def matrices(self, alpha_norm: float):
        """Return the true normalized (A, B, C, D) at normalized alpha."""
        model = self.net.model_at(self.norm.denormalize(alpha_norm, index=0))
        return model.A, model.B, model.C, model.D

    def simulate(self, n_samples: int, seed: int = 7, u_amplitude: float = 0.6):
        """Return physical (x, u, y) arrays of an excited run (random-step input)."""
        rng = np.random.default_rng(seed)
        nx = self.net.nx
        x_bar = np.zeros((n_samples, nx))
        u_bar = np.zeros((n_samples, 1))
        level = 0.0
        for k in range(n_samples):
            if k % 7 == 0:
                level = rng.uniform(-u_amplitude, u_amplitude)
            u_bar[k, 0] = level + 0.05 * rng.standard_normal()
        y_bar = np.zeros((n_samples, self.net.ny))
        for k in range(n_samples):
            a, b, c, d = self.matrices(x_bar[k, 0])
            y_bar[k] = (c @ x_bar[k] + d @ u_bar[k])[nx:]
            if k + 1 < n_samples:
                x_bar[k + 1] = a @ x_bar[k] + b @ u_bar[k]
        x = self.norm.denormalize(x_bar, index=[0, 1])
        u = self.norm.denormalize(u_bar, index=[2])
        y = self.norm.denormalize(y_bar, index=[3, 4])
        return x, u, y


def synthetic_config(**changes) -> IdentifierConfig:
    """Return an identifier configuration over the synthetic plant's ranges."""
    return IdentifierConfig(range_min=RANGES_MIN, range_max=RANGES_MAX, mode='paper').replace(
        **changes)
