"""
Write the evaluation report: tables, targets and figures.

Table 1 in Markdown and CSV with the paper's numbers beside ours, the Figure 4 one-step
table, the forecast errors against the noisy measurement, the identified dynamics against the
simulator's linearization, the seed sweeps and the long run, the targets of the product mode
(issue 14) and of paper mode (issue 5) with measured values, and PNG figures mirroring the
paper's Figures 4-8. Figures use matplotlib's object API on the Agg canvas (no pyplot, no global
backend state), so the module works headless and in worker processes.
"""

import csv
from pathlib import Path
from typing import Dict, List, Optional, Sequence

from lpv_ident.evaluation import paper_table1
from lpv_ident.evaluation.experiment import CaseResult, PAPER, PARAMETER_NAMES, PRODUCT, Y_NAMES
from lpv_ident.evaluation.metrics import ERROR_TYPES, relative_errors_pct
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np

LABELS = {'ng_pct': 'ng', 'np_pct': 'np', 'p3_kpa': 'P3', 't44_k': 'T44'}
TITLES = {'ng_pct': 'GT rotor speed ng (%)', 'np_pct': 'PT rotor speed np (%)',
          'p3_kpa': 'compressor exit pressure P3 (kPa)', 't44_k': 'PT inlet temperature T44 (K)'}
ERROR_LABELS = {'average': 'Average error', 'maximum': 'Maximum error',
                'std': 'Standard deviation'}
COLORS = {PAPER: 'tab:blue', PRODUCT: 'tab:purple', 'EME': 'tab:red', 'RLS': 'tab:green'}
# baselines drawn first, MLOS-ELM on top
_DRAW_ORDER = {'EME': 0, 'RLS': 1, PAPER: 2, PRODUCT: 3}
NOISE_LIMIT_PCT = 1.1
ONE_STEP_LIMIT_PCT = 0.18


def _cases_sorted(results: Sequence[CaseResult]) -> List[CaseResult]:
    return sorted(results, key=lambda r: (r.altitude_m, r.noisy))


def _methods(results: Sequence[CaseResult]) -> List[str]:
    names: List[str] = []
    for result in results:
        for name in result.stats:
            if name not in names:
                names.append(name)
    return names


def table_rows(results: Sequence[CaseResult]) -> List[dict]:
    """Return Table 1 in long form: one row per case, error type, source and method."""
    rows = []
    for result in _cases_sorted(results):
        for error_type in ERROR_TYPES:
            for method, stats in result.stats.items():
                values = stats.get(error_type)
                rows.append({'altitude_m': result.altitude_m, 'noise': result.noisy,
                             'error_type': error_type, 'source': 'ours', 'method': method,
                             'n_samples': stats.n_samples,
                             **{name: values[name] for name in Y_NAMES}})
            if paper_table1.has_entry(result.altitude_m, result.noisy):
                for method in paper_table1.METHODS:
                    values = paper_table1.paper_errors(result.altitude_m, result.noisy,
                                                       error_type, method)
                    rows.append({'altitude_m': result.altitude_m, 'noise': result.noisy,
                                 'error_type': error_type, 'source': 'paper',
                                 'method': method, 'n_samples': '',
                                 **{name: values[name] for name in Y_NAMES}})
    return rows


def write_csv(results: Sequence[CaseResult], path: Path) -> Path:
    """Write the long-form Table 1 CSV."""
    rows = table_rows(results)
    with open(path, 'w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        for row in rows:
            out = dict(row, altitude_m=f'{row["altitude_m"]:g}',
                       noise='yes' if row['noise'] else 'no')
            out.update({name: f'{row[name]:.4f}' for name in Y_NAMES})
            writer.writerow(out)
    return path


def _column_groups(results: Sequence[CaseResult]) -> List[tuple]:
    """(header, source, method) in display order: each of ours, paper's beside its kin."""
    groups = []
    for method in _methods(results):
        groups.append((f'{method} (ours)', 'ours', method))
        kin = {PAPER: 'DD-LPV', 'EME': 'EME'}.get(method)
        if kin is not None:
            groups.append((f'{kin} (paper)', 'paper', kin))
    return groups


def markdown_table(results: Sequence[CaseResult]) -> str:
    """Return Table 1's layout in Markdown: k+5 relative errors (%) per method and output."""
    rows = table_rows(results)
    lookup = {(r['altitude_m'], r['noise'], r['error_type'], r['source'], r['method']): r
              for r in rows}
    groups = _column_groups(results)
    header = ['Altitude', 'Noise', 'Error']
    for title, _, _ in groups:
        header += [f'{title} {LABELS[name]}' for name in Y_NAMES]
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    for result in _cases_sorted(results):
        for error_type in ERROR_TYPES:
            cells = [f'{result.altitude_m:g} m', 'yes' if result.noisy else 'no',
                     ERROR_LABELS[error_type]]
            for _, source, method in groups:
                row = lookup.get((result.altitude_m, result.noisy, error_type, source, method))
                cells += ['' if row is None else f'{row[name]:.4f}' for name in Y_NAMES]
            lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def one_step_table(results: Sequence[CaseResult]) -> str:
    """Markdown table of the Figure 4 one-step approximation errors (max |e| %, mean |e| %)."""
    methods = _methods(results)
    header = ['Altitude', 'Noise', 'Method'] + [f'{LABELS[n]} max' for n in Y_NAMES] + \
        [f'{LABELS[n]} avg' for n in Y_NAMES]
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    for result in _cases_sorted(results):
        for method in methods:
            stats = result.one_step_stats.get(method)
            if stats is None:
                continue
            cells = [f'{result.altitude_m:g} m', 'yes' if result.noisy else 'no', method]
            cells += [f'{v:.4f}' for v in stats.maximum] + [f'{v:.4f}' for v in stats.average]
            lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def max_time_table(results: Sequence[CaseResult]) -> str:
    """Markdown table of when each method's largest k+p error occurred (s)."""
    methods = _methods(results)
    header = ['Altitude', 'Noise', 'Method'] + [f'{LABELS[n]} t_max (s)' for n in Y_NAMES]
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    for result in _cases_sorted(results):
        for method in methods:
            stats = result.stats.get(method)
            if stats is None or stats.t_max is None:
                continue
            cells = [f'{result.altitude_m:g} m', 'yes' if result.noisy else 'no', method]
            cells += [f'{v:.2f}' for v in stats.t_max]
            lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def info_table(results: Sequence[CaseResult]) -> str:
    """Markdown table of the identifiers' counters (updates, rejected, gated, invalid models)."""
    lines = ['| Altitude | Noise | Method | updates | update fraction | rejected samples | '
             'gated samples | invalid models |', '|---|---|---|---|---|---|---|---|']
    for result in _cases_sorted(results):
        for method, run in result.runs.items():
            if 'n_updates' not in run.info:
                continue
            fraction = run.info.get('update_fraction')
            lines.append(f'| {result.altitude_m:g} m | {"yes" if result.noisy else "no"} | '
                         f'{method} | {run.info["n_updates"]:.0f} | '
                         f'{"" if fraction is None else f"{fraction:.3f}"} | '
                         f'{run.info.get("n_rejected", 0.0):.0f} | '
                         f'{run.info.get("n_gated", 0.0):.0f} | '
                         f'{run.info.get("invalid_fraction", 0.0):.3f} |')
    return '\n'.join(lines) + '\n'


def evaluate_targets(results: Sequence[CaseResult], method: str = PAPER) -> List[dict]:
    """Check issue 5's four targets for ``method``; each entry: target, measured, passed."""
    checks = []
    cases = [r for r in _cases_sorted(results) if method in r.stats]
    lost = {'EME': [], 'RLS': []}
    total = 0
    for result in cases:
        ours = result.stats[method].average
        for rival in lost:
            if rival not in result.stats:
                continue
            theirs = result.stats[rival].average
            for i, name in enumerate(Y_NAMES):
                total += 1
                if not ours[i] < theirs[i]:
                    lost[rival].append(f'{LABELS[name]}@{result.altitude_m:g}m'
                                       f'{"/noise" if result.noisy else ""}')
    n_lost = sum(len(v) for v in lost.values())
    detail = '; '.join(f'lost to {rival} ({len(cells)}): {", ".join(cells)}'
                       for rival, cells in lost.items() if cells)
    checks.append({'target': f'{method} average k+p error below EME and RLS for every output, '
                             'altitude and noise setting',
                   'measured': f'{total - n_lost}/{total} comparisons won'
                               + (f'; {detail}' if detail else ''),
                   'passed': total > 0 and n_lost == 0})
    worst = paper_table1.dd_lpv_clean_worst_average()
    clean = [r for r in cases if not r.noisy]
    if clean:
        measured = {name: max(r.stats[method].get('average')[name] for r in clean)
                    for name in Y_NAMES}
        ok = all(measured[n] <= worst[n] for n in Y_NAMES)
        checks.append({'target': 'without noise, average k+p error <= paper DD-LPV worst ('
                                 + ', '.join(f'{LABELS[n]} {worst[n]:.4f}' for n in Y_NAMES)
                                 + ') %',
                       'measured': 'worst over altitudes: ' + ', '.join(
                           f'{LABELS[n]} {measured[n]:.4f}' for n in Y_NAMES) + ' %',
                       'passed': ok})
    noisy = [r for r in cases if r.noisy]
    if noisy:
        measured = {name: max(r.stats[method].get('maximum')[name] for r in noisy)
                    for name in Y_NAMES}
        checks.append({'target': f'with noise, maximum k+p error <= {NOISE_LIMIT_PCT} % for '
                                 'every output and altitude',
                       'measured': 'worst over altitudes: ' + ', '.join(
                           f'{LABELS[n]} {measured[n]:.4f}' for n in Y_NAMES) + ' %',
                       'passed': all(v <= NOISE_LIMIT_PCT for v in measured.values())})
    sea = [r for r in cases if r.altitude_m == 0 and not r.noisy and method in r.one_step_stats]
    if sea:
        measured = sea[0].one_step_stats[method].get('maximum')
        checks.append({'target': f'one-step approximation (Figure 4) <= {ONE_STEP_LIMIT_PCT} % '
                                 'for every output at 0 m',
                       'measured': 'maximum: ' + ', '.join(
                           f'{LABELS[n]} {measured[n]:.4f}' for n in Y_NAMES) + ' %',
                       'passed': all(v <= ONE_STEP_LIMIT_PCT for v in measured.values())})
    return checks


#: Issue 14's limits for the product mode.
PRODUCT_NOISY_MAX_PCT = 0.5
PRODUCT_LONG_RUN_RATIO = 1.2
PRODUCT_RLS_AVERAGES_WON = 30
EIG_LIMIT_CLEAN_PCT, EIG_LIMIT_NOISY_PCT, GAIN_LIMIT_CLEAN_PCT = 10.0, 25.0, 10.0
ONE_STEP_PAPER_MAX_PCT = {'p3_kpa': 0.18, 't44_k': 0.12}


def _fmt(values: Dict[str, float], digits: int = 4) -> str:
    return ', '.join(f'{LABELS[n]} {values[n]:.{digits}f}' for n in Y_NAMES)


def _paper_average(noisy: bool, pick) -> Dict[str, float]:
    """Per output, ``pick`` (min or max) of the paper's DD-LPV averages over its altitudes."""
    rows = [paper_table1.paper_errors(a, noisy, 'average', 'DD-LPV')
            for a in paper_table1.ALTITUDES_M]
    return {n: pick(row[n] for row in rows) for n in Y_NAMES}


def _dynamics_check(rows: List[dict], noisy: bool, label: str) -> List[dict]:
    picked = [r for r in rows if r['method'] == PRODUCT and r['noisy'] == noisy]
    if not picked:
        return []
    eig = max(abs(r['ng_eig_error_pct']) for r in picked)
    limit = EIG_LIMIT_NOISY_PCT if noisy else EIG_LIMIT_CLEAN_PCT
    checks = [{'target': f'{label}, {"with" if noisy else "without"} noise: NG-mode eigenvalue '
                         f'within {limit:g} % of the linearization at every trim',
               'measured': f'worst {eig:.1f} % over {len(picked)} trims (median '
                           f'{np.median([abs(r["ng_eig_error_pct"]) for r in picked]):.1f} %)',
               'passed': eig <= limit}]
    if not noisy:
        gain = max(abs(r['ng_gain_error_pct']) for r in picked)
        checks.append({'target': f'{label}, without noise: gain d(NG)/d(Wf) within '
                                 f'{GAIN_LIMIT_CLEAN_PCT:g} %',
                       'measured': f'worst {gain:.1f} %', 'passed': gain <= GAIN_LIMIT_CLEAN_PCT})
    return checks


def _floor_worst(cases: Sequence[CaseResult], error_type: str) -> str:
    """Text of the worst noise floor over ``cases`` ('' when none was computed)."""
    floors = [r.floor for r in cases if r.floor is not None]
    if not floors:
        return ''
    worst = {n: max(f.get(error_type)[n] for f in floors) for n in Y_NAMES}
    return f' (noise floor of a perfect model: {_fmt(worst, 3)} %)'


def product_targets(results: Sequence[CaseResult], extras: dict) -> List[dict]:
    """Check issue 14's targets for the product mode; each entry: target, measured, passed."""
    cases = [r for r in _cases_sorted(results) if PRODUCT in r.stats]
    noisy = [r for r in cases if r.noisy]
    clean = [r for r in cases if not r.noisy]
    sweep = extras.get('noise_sweep') or []
    checks = []
    if noisy:
        worst_max = {n: max([r.stats[PRODUCT].get('maximum')[n] for r in noisy]
                            + [s.stats.get('maximum')[n] for s in sweep]) for n in Y_NAMES}
        scope = f'Table 1 noise and {len({s.seed for s in sweep})} more noise realizations' if (
            sweep) else 'the Table 1 noise realization'
        floor = _floor_worst(noisy, 'maximum')
        checks.append({'target': f'with noise, k+5 maximum <= {PRODUCT_NOISY_MAX_PCT} % for every '
                                 f'output and altitude ({scope})',
                       'measured': 'worst ' + _fmt(worst_max, 3) + ' %' + floor,
                       'passed': all(v <= PRODUCT_NOISY_MAX_PCT for v in worst_max.values())})
        limit = _paper_average(True, max)
        worst_avg = {n: max([r.stats[PRODUCT].get('average')[n] for r in noisy]
                            + [s.stats.get('average')[n] for s in sweep]) for n in Y_NAMES}
        checks.append({'target': "with noise, k+5 averages <= the paper's noisy averages ("
                                 + _fmt(limit) + ' %)',
                       'measured': 'worst ' + _fmt(worst_avg) + ' %'
                                   + _floor_worst(noisy, 'average'),
                       'passed': all(worst_avg[n] <= limit[n] for n in Y_NAMES)})
    if clean:
        limit = _paper_average(False, min)
        worst_avg = {n: max(r.stats[PRODUCT].get('average')[n] for r in clean) for n in Y_NAMES}
        checks.append({'target': "without noise, k+5 averages <= the paper's best altitude ("
                                 + _fmt(limit) + ' %)',
                       'measured': 'worst ' + _fmt(worst_avg) + ' %',
                       'passed': all(worst_avg[n] <= limit[n] for n in Y_NAMES)})
        sea = [r for r in clean if r.altitude_m == 0 and PRODUCT in r.one_step_stats]
        if sea:
            one = sea[0].one_step_stats[PRODUCT].get('maximum')
            checks.append({'target': 'without noise, one-step (Figure 4) maxima at 0 m <= the '
                                     "paper's (P3 0.18 %, T44 0.12 %)",
                           'measured': _fmt(one) + ' %',
                           'passed': all(one[n] <= v for n, v in ONE_STEP_PAPER_MAX_PCT.items())})
    long = extras.get('long_run')
    if long is not None and len(long.flights) > 1:
        first, last = long.flights[0], long.flights[-1]
        ratios = (last.average[2] / first.average[2], last.maximum[2] / first.maximum[2])
        checks.append({'target': f'long run ({len(long.flights)} flights, noisy, '
                                 f"{long.altitude_m:g} m): last flight's P3 average and maximum "
                                 f"within {PRODUCT_LONG_RUN_RATIO}x the first's",
                       'measured': f'average {first.average[2]:.4f} -> {last.average[2]:.4f} % '
                                   f'({ratios[0]:.2f}x), maximum {first.maximum[2]:.3f} -> '
                                   f'{last.maximum[2]:.3f} % ({ratios[1]:.2f}x)',
                       'passed': max(ratios) <= PRODUCT_LONG_RUN_RATIO})
    rls = [r for r in cases if 'RLS' in r.stats]
    if rls:
        won_max = [(r, n) for r in rls if r.noisy for i, n in enumerate(Y_NAMES)
                   if r.stats[PRODUCT].maximum[i] < r.stats['RLS'].maximum[i]]
        n_max = sum(1 for r in rls if r.noisy) * len(Y_NAMES)
        checks.append({'target': 'beats RLS on every noisy maximum',
                       'measured': f'{len(won_max)}/{n_max} won',
                       'passed': n_max > 0 and len(won_max) == n_max})
        won_avg = sum(1 for r in rls for i in range(len(Y_NAMES))
                      if r.stats[PRODUCT].average[i] < r.stats['RLS'].average[i])
        total = len(rls) * len(Y_NAMES)
        checks.append({'target': f'beats RLS on at least {PRODUCT_RLS_AVERAGES_WON} of 40 '
                                 'averages',
                       'measured': f'{won_avg}/{total} won',
                       'passed': won_avg >= min(PRODUCT_RLS_AVERAGES_WON, total)})
    eme = [r for r in cases if 'EME' in r.stats]
    if eme:
        cells = [(getattr(r.stats[PRODUCT], t)[i] < getattr(r.stats['EME'], t)[i])
                 for r in eme for t in ERROR_TYPES for i in range(len(Y_NAMES))]
        checks.append({'target': 'beats EME in every cell (average, maximum, standard deviation)',
                       'measured': f'{sum(cells)}/{len(cells)} won',
                       'passed': all(cells)})
    rows = [row for r in cases for row in r.dynamics]
    checks += _dynamics_check(rows, False, 'default plant')
    checks += _dynamics_check(rows, True, 'default plant')
    two = extras.get('two_state') or []
    checks += _dynamics_check(two, False, 'two-state plant (no heat-sink lag)')
    checks += _dynamics_check(two, True, 'two-state plant (no heat-sink lag)')
    return checks


def targets_markdown(results: Sequence[CaseResult], extras: Optional[dict] = None) -> str:
    """Markdown list of the product mode's targets (issue 14) and paper mode's (issue 5)."""
    lines = []
    if any(PRODUCT in r.stats for r in results):
        lines.append(f'Targets for {PRODUCT} (issue 14):\n')
        for check in product_targets(results, extras or {}):
            mark = 'PASS' if check['passed'] else 'MISS'
            lines.append(f'- **{mark}** {check["target"]}: {check["measured"]}')
        lines.append('')
    for method in [m for m in _methods(results) if m == PAPER]:
        lines.append(f'Targets for {method} (issue 5):\n')
        for check in evaluate_targets(results, method):
            mark = 'PASS' if check['passed'] else 'MISS'
            lines.append(f'- **{mark}** {check["target"]}: {check["measured"]}')
        lines.append('')
    return '\n'.join(lines) + '\n'


def floor_table(results: Sequence[CaseResult]) -> str:
    """Markdown table of the noise floor beside the product mode's noisy figures."""
    lines = ['| Altitude | floor average ng / np / P3 / T44 (%) | floor maximum | product average '
             '(filtered start) | product maximum |', '|---|---|---|---|---|']
    for result in _cases_sorted(results):
        if result.floor is None or PRODUCT not in result.stats:
            continue
        ours = result.stats[PRODUCT]
        cells = [' / '.join(f'{v:.4f}' for v in values) for values in (
            result.floor.average, result.floor.maximum, ours.average, ours.maximum)]
        lines.append(f'| {result.altitude_m:g} m | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def start_state_table(results: Sequence[CaseResult]) -> str:
    """Markdown table: the same models' k+p errors from the other start state."""
    header = ['Altitude', 'Noise', 'Models, start'] + [f'{LABELS[n]} avg' for n in Y_NAMES] + \
        [f'{LABELS[n]} max' for n in Y_NAMES]
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    for result in _cases_sorted(results):
        for label, stats in result.variant_stats.items():
            cells = [f'{result.altitude_m:g} m', 'yes' if result.noisy else 'no', label]
            cells += [f'{v:.4f}' for v in stats.average] + [f'{v:.3f}' for v in stats.maximum]
            lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def measured_table(results: Sequence[CaseResult]) -> str:
    """Markdown table of the k+p errors against the noisy measurement (secondary metric)."""
    header = ['Altitude', 'Noise', 'Method'] + [f'{LABELS[n]} avg' for n in Y_NAMES] + \
        [f'{LABELS[n]} max' for n in Y_NAMES]
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    for result in _cases_sorted(results):
        if not result.noisy:
            continue
        for method, stats in result.measured_stats.items():
            cells = [f'{result.altitude_m:g} m', 'yes', method]
            cells += [f'{v:.4f}' for v in stats.average] + [f'{v:.3f}' for v in stats.maximum]
            lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def dynamics_table(rows: List[dict]) -> str:
    """Markdown table of identified vs true NG/NP modes and NG gain at the trims."""
    lines = ['| Plant | Altitude | Noise | Method | t (s) | v (m/s) | valid | NG eig true / id '
             '(1/s) | error | NP eig true / id (1/s) | NG gain true / id (%/(kg/s)) | error |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        lines.append(
            f'| {"default" if r["heat_sink"] else "two-state"} | {r["altitude_m"]:g} m | '
            f'{"yes" if r["noisy"] else "no"} | {r["method"]} | {r["t_s"]:.0f} | '
            f'{r["speed_mps"]:.1f} | {"yes" if r["valid"] else "no"} | '
            f'{r["ng_eig_true"]:.2f} / {r["ng_eig"]:.2f} | {r["ng_eig_error_pct"]:+.0f} % | '
            f'{r["np_eig_true"]:.2f} / {r["np_eig"]:.2f} | '
            f'{r["ng_gain_true"]:.0f} / {r["ng_gain"]:.0f} | {r["ng_gain_error_pct"]:+.0f} % |')
    return '\n'.join(lines) + '\n'


def sweep_table(results) -> str:
    """Markdown table of a seed sweep: worst average and maximum over the seeds per altitude."""
    from lpv_ident.evaluation.robustness import worst_over_seeds
    lines = ['| Altitude | seeds | worst average ng / np / P3 / T44 (%) | worst maximum ng / np / '
             'P3 / T44 (%) | seed of worst P3 max | invalid samples (worst) |',
             '|---|---|---|---|---|---|']
    for altitude, (average, maximum, seed) in worst_over_seeds(results).items():
        runs = [r for r in results if r.altitude_m == altitude]
        lines.append(f'| {altitude:g} m | {len(runs)} | '
                     + ' / '.join(f'{v:.4f}' for v in average) + ' | '
                     + ' / '.join(f'{v:.3f}' for v in maximum)
                     + f' | {seed} | {max(r.invalid_fraction for r in runs):.3f} |')
    return '\n'.join(lines) + '\n'


def long_run_table(long) -> str:
    """Markdown table of the long run, one row per flight."""
    lines = ['| flight | average ng / np / P3 / T44 (%) | maximum ng / np / P3 / T44 (%) |',
             '|---|---|---|']
    for i, stats in enumerate(long.flights, 1):
        lines.append(f'| {i} | ' + ' / '.join(f'{v:.4f}' for v in stats.average) + ' | '
                     + ' / '.join(f'{v:.3f}' for v in stats.maximum) + ' |')
    lines.append(f'\nInvalid (health) samples {long.invalid_fraction:.3f}, gated samples '
                 f'{long.gated}.')
    return '\n'.join(lines) + '\n'


def noise_level_table(levels) -> str:
    """Markdown table of the noise-level sweep: one row per noise bound, methods side by side."""
    methods = list(levels[0].stats)
    head = ' | '.join(f'{m} average / maximum ng, np, P3, T44 (%)' for m in methods)
    invalid = list(levels[0].invalid_fraction)
    lines = [f'| noise bound | {head} | invalid models: {" / ".join(invalid)} |',
             '|---|' + '---|' * len(methods) + '---|']
    for level in levels:
        cells = [' / '.join(f'{v:.3g}' for v in level.stats[m].average) + '<br>'
                 + ' / '.join(f'{v:.3g}' for v in level.stats[m].maximum) for m in methods]
        lines.append(f'| {level.noise_pct:g} % | ' + ' | '.join(cells) + ' | '
                     + ' / '.join(f'{level.invalid_fraction[m]:.3f}' for m in invalid) + ' |')
    altitude = levels[0].altitude_m
    lines.append(f'\nOne Figure 3 flight at {altitude:g} m, the same noise draws scaled to each '
                 'bound; product mode from the filtered start, RLS and paper mode from the '
                 'measured state.')
    return '\n'.join(lines) + '\n'


def _pick(results: Sequence[CaseResult], altitude_m: float, noisy: bool) -> CaseResult:
    """Return the case closest to (altitude, noise), preferring the requested noise flag."""
    ranked = sorted(results, key=lambda r: (r.noisy != noisy, abs(r.altitude_m - altitude_m)))
    return ranked[0]


def _figure(rows: int, cols: int, size: tuple):
    """Return (figure, axes) on an Agg canvas."""
    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, sharex=True)


def _save(fig, path: Path) -> Path:
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    fig.savefig(path, dpi=80)
    return path


def _clip_errors(ax, errors: List[np.ndarray], unit: str = ' %') -> None:
    """
    Keep an error axis readable: clip at 5x the 99th percentile (at least 0.5 %).

    Only when the largest |error| lies beyond that; the clipped maximum is written on the axis.
    """
    values = np.abs(np.concatenate([e[np.isfinite(e)] for e in errors]))
    if values.size == 0:
        return
    limit = max(5.0 * np.percentile(values, 99.0), 0.5)
    if values.max() > limit:
        ax.set_ylim(-limit, limit)
        ax.text(0.01, 0.95, f'clipped; max |value| = {values.max():.3g}{unit}',
                transform=ax.transAxes, fontsize=7, va='top', color='dimgray',
                bbox={'facecolor': 'white', 'alpha': 0.8, 'linewidth': 0})


def _clip_response(ax, truth: np.ndarray, curves: List[np.ndarray]) -> None:
    """Limit a response axis to the true range widened by its span, if a curve leaves it."""
    span = max(np.ptp(truth), 1e-3 * abs(float(np.mean(truth))))
    low, high = truth.min() - span, truth.max() + span
    values = np.concatenate([c[np.isfinite(c)] for c in curves])
    if values.size and (values.min() < low or values.max() > high):
        ax.set_ylim(low, high)


def _case_label(result: CaseResult) -> str:
    return f'{result.altitude_m:g} m, {"with" if result.noisy else "without"} noise'


def figure_one_step(result: CaseResult, path: Path, method: str = PRODUCT) -> Path:
    """Figure 4: one-step network outputs vs the simulator, responses and relative errors."""
    fig, axes = _figure(4, 2, (11, 10))
    method = method if method in result.runs else PAPER
    run = result.runs[method]
    mask = result.one_step_mask
    t = result.t_s
    for i, name in enumerate(Y_NAMES):
        axes[i, 0].plot(t, result.y_true[:, i], 'k-', lw=1.5, label='simulator (CLM)')
        axes[i, 0].plot(t[mask], run.one_step[mask, i], '--', color=COLORS.get(method),
                        lw=1.0, label=method)
        axes[i, 0].set_ylabel(TITLES[name], fontsize=8)
        err = relative_errors_pct(run.one_step[mask, i], result.y_true[mask, i])
        axes[i, 1].plot(t[mask], err, color=COLORS.get(method), lw=0.8)
        axes[i, 1].set_ylabel(f'rel. error {LABELS[name]} (%)', fontsize=8)
        _clip_errors(axes[i, 1], [err])
        _clip_response(axes[i, 0], result.y_true[:, i], [run.one_step[mask, i]])
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel('time (s)')
    fig.suptitle(f'One-step output of {method} vs simulator ({_case_label(result)}), cf. '
                 'paper Figure 4')
    return _save(fig, path)


def figure_prediction(result: CaseResult, path: Path) -> Path:
    """Figures 5 and 7: k+p predictions of every method vs the simulator, and their errors."""
    fig, axes = _figure(4, 2, (11, 10))
    mask = result.eval_mask
    t = result.t_s
    for i, name in enumerate(Y_NAMES):
        axes[i, 0].plot(t, result.y_true[:, i], 'k-', lw=1.2, label='simulator (CLM)',
                        zorder=10)
        errors, curves = [], []
        for method, run in sorted(result.runs.items(), key=lambda item: _DRAW_ORDER.get(
                item[0], len(_DRAW_ORDER))):
            axes[i, 0].plot(t[mask], run.forecast[mask, i], '--', lw=1.0,
                            color=COLORS.get(method), label=method)
            err = relative_errors_pct(run.forecast[mask, i], result.y_true[mask, i])
            axes[i, 1].plot(t[mask], err, lw=0.8, color=COLORS.get(method), label=method)
            errors.append(err)
            curves.append(run.forecast[mask, i])
        _clip_errors(axes[i, 1], errors)
        _clip_response(axes[i, 0], result.y_true[:, i], curves)
        axes[i, 0].set_ylabel(TITLES[name], fontsize=8)
        axes[i, 1].set_ylabel(f'rel. error {LABELS[name]} (%)', fontsize=8)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel('time (s)')
    fig.suptitle(f'k+{result.horizon} prediction vs simulator ({_case_label(result)}), cf. '
                 'paper Figures 5 and 7')
    return _save(fig, path)


def figure_parameters(result: CaseResult, path: Path, method: str = PRODUCT) -> Path:
    """Figures 6 and 8: the normalised LPV entries a_ij, b_i, c_ij, d_i over time."""
    method = method if method in result.runs else PAPER
    run = result.runs[method]
    fig, axes = _figure(2, 2, (11, 7))
    groups = (('A', slice(0, 4)), ('B', slice(4, 6)), ('C', slice(6, 10)), ('D', slice(10, 12)))
    valid = np.all(np.isfinite(run.parameters), axis=1)
    for ax, (label, cols) in zip(axes.ravel(), groups):
        for j in range(cols.start, cols.stop):
            ax.plot(result.t_s[valid], run.parameters[valid, j], lw=1.0,
                    label=PARAMETER_NAMES[j])
        ax.set_title(f'entries of normalised {label}', fontsize=9)
        _clip_errors(ax, [run.parameters[valid, cols].ravel()], unit='')
        ax.legend(fontsize=7, ncol=2)
    for ax in axes[-1]:
        ax.set_xlabel('time (s)')
    fig.suptitle(f'{method} LPV parameters ({_case_label(result)}), cf. paper Figures 6 and 8')
    return _save(fig, path)


def write_figures(results: Sequence[CaseResult], out_dir: Path) -> Dict[str, Path]:
    """Write the five figures (closest available cases to the paper's) and return their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    fig4 = _pick(results, 0.0, False)
    paths['figure4'] = figure_one_step(fig4, out_dir / 'figure4_one_step.png')
    fig5 = _pick(results, 1000.0, False)
    paths['figure5'] = figure_prediction(fig5, out_dir / 'figure5_prediction_clean.png')
    paths['figure6'] = figure_parameters(fig5, out_dir / 'figure6_parameters_clean.png')
    fig7 = _pick(results, 3000.0, True)
    paths['figure7'] = figure_prediction(fig7, out_dir / 'figure7_prediction_noisy.png')
    paths['figure8'] = figure_parameters(fig7, out_dir / 'figure8_parameters_noisy.png')
    return paths


def write_report(results: Sequence[CaseResult], out_dir: Path,
                 extras: Optional[dict] = None) -> Dict[str, Path]:
    """
    Write table1.md, table1.csv, the figures and report.md (tables + targets).

    ``extras`` may hold the robustness studies: ``noise_sweep`` and ``placement_sweep``
    (lists of :class:`~lpv_ident.evaluation.robustness.SweepResult`), ``long_run``
    (:class:`~lpv_ident.evaluation.robustness.LongRunResult`), ``two_state`` (dynamics rows)
    and ``noise_levels`` (:class:`~lpv_ident.evaluation.robustness.NoiseLevelResult` list).
    """
    extras = extras or {}
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {'table_csv': write_csv(results, out_dir / 'table1.csv')}
    table = markdown_table(results)
    (out_dir / 'table1.md').write_text(table)
    paths['table_md'] = out_dir / 'table1.md'
    paths.update(write_figures(results, out_dir))
    horizon = results[0].horizon
    warmup = results[0].warmup_s
    scope = (f'samples after the first {warmup:g} s' if warmup > 0 else 'all samples')
    text = ['# Evaluation report', '', f'Statistics over {scope} that every method forecast.', '',
            '## Targets', '', targets_markdown(results, extras),
            f'## Table 1: k+{horizon} prediction, relative error (%) vs noise-free simulator',
            '', table, '## Figure 4: one-step approximation, relative error (%)', '',
            one_step_table(results),
            f'## k+{horizon} prediction against the noisy measurement (secondary metric)', '',
            measured_table(results),
            '## Noise floor: a perfect model forecasting from the noisy measured state', '',
            floor_table(results),
            '## Start state: the same models from the other start', '',
            "Product mode forecasts from the filtered state (the predictor's default "
            '`start_state`), RLS from the measured state; here the same models from the '
            'other start.', '', start_state_table(results),
            "## Identified dynamics vs the simulator's linearization", '',
            dynamics_table([row for r in _cases_sorted(results) for row in r.dynamics]
                           + list(extras.get('two_state') or [])),
            f'## When the largest k+{horizon} errors occur', '',
            max_time_table(results), '## Identifier counters', '', info_table(results)]
    for key, title in (('noise_sweep', 'Noise-realization sweep (product mode, noisy)'),
                       ('placement_sweep', 'Hidden-layer seed sweep (random placement option, '
                                           'noisy)')):
        if extras.get(key):
            text += [f'## {title}', '', sweep_table(extras[key])]
    if extras.get('long_run') is not None:
        text += ['## Long run (product mode, noisy)', '', long_run_table(extras['long_run'])]
    if extras.get('noise_levels'):
        text += ['## Noise levels (sensor-noise bound 0.05-1 %)', '',
                 noise_level_table(extras['noise_levels'])]
    text += ['## Figures', '']
    text += [f'- {key}: {p.name}' for key, p in paths.items() if key.startswith('figure')]
    timing = ', '.join(f'{r.altitude_m:g} m {"noisy" if r.noisy else "clean"} '
                       f'{r.elapsed_s:.1f} s' for r in _cases_sorted(results))
    text += ['', f'Case run times: {timing}', '', '## Simulator events', '']
    events = [f'- {r.altitude_m:g} m {"noisy" if r.noisy else "clean"}: {event}'
              for r in _cases_sorted(results) for event in r.events]
    text += (events or ['none']) + ['']
    (out_dir / 'report.md').write_text('\n'.join(text))
    paths['report_md'] = out_dir / 'report.md'
    return paths
