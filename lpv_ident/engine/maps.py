"""
Component maps of the T700 real-time model (TM-100991 Appendix A, Figures A1-A11, pdf p.56-66).

The tables are shipped in ``lpv_ident/engine/data/maps/`` as digitized by evrenge/t700-engine-model
(MIT licence, see LICENSE-t700-engine-model.txt there) from NASA TM-100991 (Ballin 1988); each CSV
keeps its source header. The report's figures are polylines through plotted markers, so every map
is interpolated piecewise-linearly between its breakpoints.

Extrapolation policy (explicit per map, see ``MAP_POLICY``): ``clamp`` holds the end value
(bleed fractions, combustor efficiency, exhaust loss, heat-sink constant: quantities the report
shows saturating), ``linear`` continues the end segment (turbine energy and flow parameters,
compressor temperature ratio, the compressor flow past surge) so that the pressure iterations
keep a slope to converge on. A point read outside a map's printed range is named by
:meth:`ComponentMaps.check_range` (the engine's ``EngineOutputs.map_extrapolated``), never hidden.

Lookups are pure-Python scalar code (``bisect`` on lists): they run inside the real-time
pressure iteration, where numpy's per-call overhead would dominate.
"""

import bisect
from dataclasses import dataclass
import os
from typing import Dict, List, Optional, Sequence, Tuple

from lpv_ident.utils.validation import InputError

DATA_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'data', 'maps')

# name: (file, x column, y column, extrapolation policy, report equation)
MAP_POLICY = {
    'f2': ('f2_compressor_temperature.csv', 'x', 'y', 'linear', 'Eq. 10, T3/T2 = f2(Ps3/P2)'),
    'f3': ('f3_seal_bleed_fraction.csv', 'x', 'y', 'clamp', 'Eq. 12, B1 = f3(NGc)'),
    'f4': ('f4_pt_balance_bleed_fraction.csv', 'x', 'y', 'clamp', 'Eq. 13, B2 = f4(WA2c)'),
    'f5': ('f5_tip_leak_cooling_bleed_fraction.csv', 'x', 'y', 'clamp', 'Eq. 14, B3 = f5(WA2c)'),
    'f6': ('f6_combustor_efficiency.csv', 'x', 'y', 'clamp', 'Eq. 20, eta = f6(FAR)'),
    'f7': ('f7_gg_turbine_energy.csv', 'x', 'y', 'linear', 'Eq. 26, dHGT/theta41 = f7(P45/P41)'),
    'f8': ('f8_pt_energy.csv', 'x', 'y', 'linear', 'Eq. 32, dHPT/theta45 = f8(P49/P45)'),
    'f9': ('f9_pt_mass_flow.csv', 'x', 'y', 'linear', 'Eq. 33, W45c = f9(Ps9/P45)'),
    'f10': ('f10_exhaust_pressure_loss.csv', 'x', 'y', 'clamp', 'Eq. 38, P49/Ps9 = f10(NGc)'),
    'fhs': ('fhs_heat_sink_constant.csv', 'x', 'y', 'clamp', 'Eq. 52, T41sgn = fhs(NGc)'),
}
F1_FILE = 'f1_compressor_mass_flow_beta.csv'


def read_csv_table(path: str) -> Tuple[List[str], List[List[float]]]:
    """Return (column names, rows of floats) of a CSV whose '#' lines are comments."""
    names: Optional[List[str]] = None
    rows: List[List[float]] = []
    with open(path, encoding='utf-8') as handle:
        for line in handle:
            text = line.strip()
            if not text or text.startswith('#'):
                continue
            fields = [f.strip() for f in text.split(',')]
            if names is None:
                names = fields
                continue
            rows.append([float(f) for f in fields])
    if names is None or not rows:
        raise InputError(f'map file {path} holds no data rows')
    return names, rows


class Table1D:
    """
    Piecewise-linear y(x) with an explicit extrapolation policy ('clamp' or 'linear').

    Call it with a float; ``x`` must increase strictly.
    """

    def __init__(self, x: Sequence[float], y: Sequence[float], policy: str = 'clamp',
                 name: str = 'table'):
        if policy not in ('clamp', 'linear'):
            raise InputError(f"{name} policy = {policy!r}; allowed: 'clamp', 'linear'")
        xs = [float(v) for v in x]
        ys = [float(v) for v in y]
        if len(xs) < 2 or len(xs) != len(ys):
            raise InputError(f'{name} needs >= 2 (x, y) pairs of equal length, got '
                             f'{len(xs)} x and {len(ys)} y')
        if any(b <= a for a, b in zip(xs, xs[1:])):
            raise InputError(f'{name} breakpoints x must increase strictly, got {xs}')
        self.name = name
        self.policy = policy
        self.x = xs
        self.y = ys
        self.x_min = xs[0]
        self.x_max = xs[-1]
        # slope of each segment, so a lookup is one bisect, one multiply, one add
        self.slope = [(ys[i + 1] - ys[i]) / (xs[i + 1] - xs[i]) for i in range(len(xs) - 1)]
        self._last = len(xs) - 2
        self._clamp = policy == 'clamp'
        self.lookup = self._make_lookup()

    def _make_lookup(self):
        """Return the lookup as a closure (no attribute access per call: the hot path)."""
        xs, ys, sl = self.x, self.y, self.slope
        x_lo, x_hi, y_lo, y_hi = xs[0], xs[-1], ys[0], ys[-1]
        right = bisect.bisect_right
        if self._clamp:
            def lookup(xq: float) -> float:
                if xq <= x_lo:
                    return y_lo
                if xq >= x_hi:
                    return y_hi
                i = right(xs, xq) - 1
                return ys[i] + sl[i] * (xq - xs[i])
        else:
            s_lo, s_hi = sl[0], sl[-1]

            def lookup(xq: float) -> float:
                if xq <= x_lo:
                    return y_lo + s_lo * (xq - x_lo)
                if xq >= x_hi:
                    return y_hi + s_hi * (xq - x_hi)
                i = right(xs, xq) - 1
                return ys[i] + sl[i] * (xq - xs[i])
        return lookup

    def __call__(self, xq: float) -> float:
        """Return y at ``xq`` (scalar)."""
        x = self.x
        if xq <= x[0]:
            if self._clamp:
                return self.y[0]
            i = 0
        elif xq >= x[-1]:
            if self._clamp:
                return self.y[-1]
            i = self._last
        else:
            i = bisect.bisect_right(x, xq) - 1
        return self.y[i] + self.slope[i] * (xq - x[i])

    def in_range(self, xq: float) -> bool:
        """Return True when ``xq`` lies inside the printed breakpoints."""
        return self.x_min <= xq <= self.x_max


class CompressorFlowMap:
    """
    Compressor corrected flow WA2c = f1(Ps3/P2, NGc) (TM-100991 Eq. 7, Figure A1, pdf p.56).

    Eleven speed lines on a common beta grid (beta = 0 choked end, 1 surge). A query computes the
    surge pressure ratio interpolated linearly in NGc, its beta, then WA2c on the two bracketing
    lines at that beta, interpolated linearly in NGc. Beyond surge (beta > 1) and outside
    65-100 % NGc the end segments are extended linearly; below beta = 0 the (flat, choked) value
    is held. Past surge the extension is floored at half the surge flow (a guard for
    intermediate iterates; converged points there are flagged by ``check_range``).
    """

    def __init__(self, ngc_pct: Sequence[float], beta: Sequence[float],
                 pr_surge: Sequence[float], wa2c: Sequence[Sequence[float]], pr0: float):
        self.ngc = [float(v) for v in ngc_pct]
        self.beta = [float(v) for v in beta]
        self.pr_surge = [float(v) for v in pr_surge]
        self.wa2c = [[float(v) for v in line] for line in wa2c]
        self.pr0 = float(pr0)
        self.inv_dbeta = [1.0 / (b - a) for a, b in zip(self.beta, self.beta[1:])]
        self.ngc_min = self.ngc[0]
        self.ngc_max = self.ngc[-1]

    @classmethod
    def from_csv(cls, path: str) -> 'CompressorFlowMap':
        """Load the beta-grid form of Figure A1 (columns ngc_pct, beta, ps3_p2, wa2c_lbm_per_s)."""
        names, rows = read_csv_table(path)
        col = {n: i for i, n in enumerate(names)}
        lines: Dict[float, List[List[float]]] = {}
        for row in rows:
            lines.setdefault(row[col['ngc_pct']], []).append(row)
        speeds = sorted(lines)
        beta = [r[col['beta']] for r in lines[speeds[0]]]
        wa2c, pr_surge = [], []
        for s in speeds:
            line = lines[s]
            if [r[col['beta']] for r in line] != beta:
                raise InputError(f'{path}: speed line {s} does not share the common beta grid')
            wa2c.append([r[col['wa2c_lbm_per_s']] for r in line])
            pr_surge.append(line[-1][col['ps3_p2']])
        pr0 = lines[speeds[0]][0][col['ps3_p2']]
        return cls(speeds, beta, pr_surge, wa2c, pr0)

    def __call__(self, pr: float, ngc_pct: float) -> float:
        """Return WA2c (lbm/s) at Ps3/P2 = ``pr`` and corrected speed ``ngc_pct`` (%)."""
        return self.at_speed(ngc_pct)(pr)

    def line(self, ngc_pct: float) -> Tuple:
        """
        Return the speed line at ``ngc_pct`` as numbers.

        (pr0, 1/(pr_surge - pr0), lo, hi, u, w_choke, w_surge): lo/hi are the bracketing lines
        on the beta grid, u the speed fraction. The gas path inlines the beta lookup of
        :meth:`at_speed` on these numbers.
        """
        ngc = self.ngc
        if ngc_pct <= ngc[0]:
            j = 0
        elif ngc_pct >= ngc[-1]:
            j = len(ngc) - 2
        else:
            j = bisect.bisect_right(ngc, ngc_pct) - 1
        u = (ngc_pct - ngc[j]) / (ngc[j + 1] - ngc[j])
        prs = self.pr_surge[j] + u * (self.pr_surge[j + 1] - self.pr_surge[j])
        lo, hi = self.wa2c[j], self.wa2c[j + 1]
        return (self.pr0, 1.0 / (prs - self.pr0), lo, hi, u, lo[0] + u * (hi[0] - lo[0]),
                lo[-1] + u * (hi[-1] - lo[-1]))

    def at_speed(self, ngc_pct: float):
        """
        Return the speed line at ``ngc_pct`` as a function WA2c(Ps3/P2).

        The speed interpolation is done once here, so an iteration over Ps3 at fixed NGc only
        pays for the beta lookup.
        """
        pr0, inv_span, lo, hi, u, w_choke, w_surge = self.line(ngc_pct)
        grid, inv_dgrid = self.beta, self.inv_dbeta
        last = len(grid) - 2
        beta_last = grid[-1]
        right = bisect.bisect_right

        def wa2c_of(pr: float) -> float:
            b = (pr - pr0) * inv_span
            if b <= 0.0:
                return w_choke
            i = last if b >= beta_last else right(grid, b) - 1
            t = (b - grid[i]) * inv_dgrid[i]
            w_lo = lo[i] + t * (lo[i + 1] - lo[i])
            w = w_lo + u * (hi[i] + t * (hi[i + 1] - hi[i]) - w_lo)
            if b > 1.0 and w < 0.5 * w_surge:
                return 0.5 * w_surge  # past surge: the extension is floored at half the surge flow
            return w

        return wa2c_of

    def beta_of(self, pr: float, ngc_pct: float) -> float:
        """Return the map coordinate beta (0 choked end, 1 surge) of a point."""
        ngc = self.ngc
        j = min(max(bisect.bisect_right(ngc, ngc_pct) - 1, 0), len(ngc) - 2)
        u = (ngc_pct - ngc[j]) / (ngc[j + 1] - ngc[j])
        prs = self.pr_surge[j] + u * (self.pr_surge[j + 1] - self.pr_surge[j])
        return (pr - self.pr0) / (prs - self.pr0)


@dataclass
class RangeReport:
    """Which maps a gas-path point read outside their printed range."""

    names: Tuple[str, ...]

    @property
    def ok(self) -> bool:
        """Return True when every lookup was inside its map."""
        return not self.names


class ComponentMaps:
    """
    All Appendix A maps of TM-100991 as callables: ``maps.f1(pr, ngc)``, ``maps.f2(pr)``...

    ``data_dir`` defaults to the shipped tables; pass another directory holding files of the
    same names and columns to swap maps (e.g. a different engine build).
    """

    def __init__(self, data_dir: Optional[str] = None):
        self.data_dir = DATA_DIR if data_dir is None else data_dir
        if not os.path.isdir(self.data_dir):
            raise InputError(f'map directory {self.data_dir!r} does not exist')
        self.f1 = CompressorFlowMap.from_csv(os.path.join(self.data_dir, F1_FILE))
        self.tables: Dict[str, Table1D] = {}
        for name, (fname, xcol, ycol, policy, _eq) in MAP_POLICY.items():
            names, rows = read_csv_table(os.path.join(self.data_dir, fname))
            xi, yi = names.index(xcol), names.index(ycol)
            table = Table1D([r[xi] for r in rows], [r[yi] for r in rows], policy, name)
            self.tables[name] = table
            setattr(self, name, table)
        self._bounds = (('f1.ngc', self.f1.ngc_min, self.f1.ngc_max),) + tuple(
            (n, self.tables[n].x_min, self.tables[n].x_max)
            for n in ('f2', 'f3', 'f4', 'f5', 'f6', 'f7', 'f8', 'f9', 'f10'))

    def check_range(self, pr: float, ngc_pct: float, wa2c: float, far: float,
                    p45_p41: float, p49_p45: float, ps9_p45: float) -> RangeReport:
        """Return the maps read outside their printed range at one gas-path point."""
        values = (ngc_pct, pr, ngc_pct, wa2c, wa2c, far, p45_p41, p49_p45, ps9_p45, ngc_pct)
        out = [name for (name, lo, hi), v in zip(self._bounds, values) if not lo <= v <= hi]
        if self.f1.beta_of(pr, ngc_pct) > 1.0:
            out.append('f1.surge')
        return RangeReport(tuple(out))
