"""Which first-order quantity predicts survival: ``||S_e||_2``, the Poincare spectral radius, or the GSN?

:func:`run_sensitivity_comparison` (``hzd-evaluate sensitivity``) computes per gait file

* the planned saltation norm ``||S_e||_2`` (the gait's metrics),
* the spectral radius ``rho`` of the ideal closed loop's step-to-step map and the gait sensitivity norm
  (Hobbelen and Wisse 2007) of the same map (:func:`hzd_core.evaluation.poincare.gait_sensitivity_norm`:
  floor height of one footstrike -> step duration and step length),

and sets them against the survival the studies measured:

* **terrain** (the w2/w1 sweep, ``tradeoff.json``: 9 weightings, rough terrain of 1-4 cm x 5 seeds, 30-step
  cap -- the disturbance the GSN is defined for);
* **gap** (``gap.json`` of ``hzd-evaluate gap``: the mechanical and sensing axes pooled, and the runs beyond
  plausible mismatch) and **network** (a second ``gap.json`` with the loss and jitter axes).

Per (measure, outcome): Spearman's rank correlation across the gaits, its exact permutation p-value (all
``n!`` orderings; two-sided), and a 95 % interval from a parametric bootstrap of the survival counts (each
gait's ``walked`` redrawn from Binomial(n, walked/n), 4000 draws), which says whether the survival ordering
itself is resolved by the runs. A measure that predicts robustness (smaller = sturdier) correlates
*negatively* with survival. With 4 gaits the smallest two-sided permutation p is 1/12: a sign, not a test.
"""

from __future__ import annotations

import itertools
import json
import time
from pathlib import Path

import numpy as np

from hzd_core.evaluation.gap import wilson_interval
from hzd_core.evaluation.results import table_cell as _f  # the tables' number format, short
from hzd_core.progress import Progress

MEASURES = ("saltation_norm", "spectral_radius", "gait_sensitivity_norm")
LABELS = {"saltation_norm": r"planned $\|S_e\|_2$", "spectral_radius": r"Poincare $\rho$ (ideal loop)",
          "gait_sensitivity_norm": "gait sensitivity norm (floor -> T, L)"}
BOOTSTRAP_DRAWS = 4000


def _ranks(values: np.ndarray) -> np.ndarray:
    """Average ranks (ties share their mean rank), along the last axis."""
    from scipy.stats import rankdata

    return rankdata(values, axis=-1)


def spearman(x, y) -> float | None:
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.size < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    return float(np.corrcoef(_ranks(x), _ranks(y))[0, 1])


def permutation_p(x, y) -> float | None:
    """Two-sided exact permutation p-value of Spearman's rho (every ordering of y; n <= 9)."""
    rho = spearman(x, y)
    if rho is None:
        return None
    rx, ry = _ranks(np.asarray(x, dtype=float)), _ranks(np.asarray(y, dtype=float))
    orders = np.array(list(itertools.permutations(range(len(ry)))))
    permuted = ry[orders]
    rx_c, permuted_c = rx - rx.mean(), permuted - permuted.mean(axis=1, keepdims=True)
    rhos = permuted_c @ rx_c / (np.linalg.norm(rx_c) * np.linalg.norm(permuted_c, axis=1))
    return float(np.mean(np.abs(rhos) >= abs(rho) - 1e-12))


def bootstrap_interval(x, walked, trials, *, draws: int = BOOTSTRAP_DRAWS, seed: int = 0):
    """95 % interval of Spearman(x, survival) over parametric bootstrap draws of the survival counts."""
    x = np.asarray(x, dtype=float)
    rng = np.random.default_rng(seed)
    p = np.asarray(walked, dtype=float) / np.asarray(trials, dtype=float)
    samples = rng.binomial(np.asarray(trials), p, size=(draws, len(p))) / np.asarray(trials, dtype=float)
    rx = _ranks(x)
    ry = _ranks(samples)
    rx_c = rx - rx.mean()
    ry_c = ry - ry.mean(axis=1, keepdims=True)
    norms = np.linalg.norm(ry_c, axis=1)
    valid = norms > 0
    if not np.any(valid):
        return None
    rhos = (ry_c[valid] @ rx_c) / (np.linalg.norm(rx_c) * norms[valid])
    low, high = np.percentile(rhos, [2.5, 97.5])
    return [round(float(low), 3), round(float(high), 3)], round(float(valid.mean()), 3)


# ---------------------------------------------------------------------- inputs
def gait_measures(gait_file, cache: dict, log=print) -> dict:
    """Saltation norm, spectral radius and GSN of one gait (cached by file name)."""
    from hzd_core.evaluation.poincare import StepFailed, gait_sensitivity_norm
    from hzd_core.gait import Gait

    name = Path(gait_file).name
    if name in cache:
        return cache[name]
    gait = Gait.load(gait_file)
    started = time.perf_counter()
    entry = {"w1": gait.weights.get("w1"), "w2": gait.weights.get("w2"),
             "saltation_norm": gait.metrics.get("saltation_norm")}
    try:
        gsn = gait_sensitivity_norm(gait)
        entry.update(gsn.summary())
        entry["responses_first_steps"] = np.round(gsn.responses[:6], 5).tolist()
    except StepFailed as error:
        entry["error"] = str(error)
    entry["wall_time"] = round(time.perf_counter() - started, 1)
    log(f"  {name}: GSN {entry.get('gait_sensitivity_norm')}, rho {entry.get('spectral_radius')} "
        f"({entry['wall_time']} s)")
    cache[name] = entry
    return entry


def _label(w1, w2) -> str:
    return f"({w1:g}, {w2:g})"


def terrain_outcomes(tradeoff: dict, seeds: int = 5) -> dict:
    """(w1, w2) -> rough-terrain survival (walked the cap, all amplitudes x seeds) and first passage."""
    out = {}
    for point in tradeoff.get("points", []):
        survival = point.get("survival_per_amplitude") or []
        walked = int(round(sum(survival) * seeds))
        out[(point["w1"], point["w2"])] = {"walked": walked, "n": seeds * len(survival),
                                           "mean_steps": point.get("robustness")}
    return out


def gap_outcomes(report: dict | None, key: str) -> dict:
    """(w1, w2) -> the pooled cell ``key`` of a gap report (overall_random, beyond, network_all, ...)."""
    out = {}
    for g in (report or {}).get("gaits", []):
        cell = g.get(key)
        if cell:
            out[(g["w1"], g["w2"])] = {"walked": cell["walked"], "n": cell["n"], "mean_steps": cell["mean_steps"]}
    return out


OUTCOMES = (("terrain", "rough terrain 1-4 cm (sweep, 20 runs/gait)"),
            ("gap_mechanical", "reality gap: mechanical + sensing axes pooled"),
            ("gap_beyond", "reality gap: beyond plausible"),
            ("network", "network: loss and jitter pooled"))


def compare(measures: dict, outcomes: dict) -> dict:
    """Per outcome and measure: Spearman, permutation p, bootstrap interval, over the gaits with both."""
    table = {}
    for outcome, _ in OUTCOMES:
        data = outcomes.get(outcome) or {}
        table[outcome] = {}
        for measure in MEASURES:
            rows = [(m[measure], data[(m["w1"], m["w2"])]) for m in measures.values()
                    if m.get(measure) is not None and (m["w1"], m["w2"]) in data]
            if len(rows) < 3:
                table[outcome][measure] = {"gaits": len(rows)}
                continue
            x = [r[0] for r in rows]
            walked, trials = [r[1]["walked"] for r in rows], [r[1]["n"] for r in rows]
            survival = [w / n for w, n in zip(walked, trials, strict=True)]
            rho = spearman(x, survival)
            interval = bootstrap_interval(x, walked, trials)
            table[outcome][measure] = {
                "gaits": len(rows), "spearman": None if rho is None else round(rho, 3),
                "permutation_p": None if rho is None else round(permutation_p(x, survival), 4),
                "bootstrap_95": None if interval is None else interval[0],
                "spearman_mean_steps": _round(spearman(x, [r[1]["mean_steps"] for r in rows])),
                "permutation_p_mean_steps": _round(permutation_p(x, [r[1]["mean_steps"] for r in rows]), 4),
            }
    return table


def _round(value, digits=3):
    return None if value is None else round(value, digits)


# ---------------------------------------------------------------------- the comparison
def run_sensitivity_comparison(gait_files, out_dir, *, tradeoff=None, gap=None, network=None, command: str = "",
                               log=print, progress: Progress | None = None) -> dict:
    progress = progress or Progress.quiet()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "sensitivity.json"
    previous = json.loads(path.read_text()) if path.is_file() else {}
    cache = previous.get("measures", {})
    started = time.perf_counter()
    log(f"gait sensitivity norms of {len(gait_files)} gait(s) ({len(cache)} cached)")
    progress.start("gaits measured", len(gait_files))
    measures = {}
    for gait_file in gait_files:
        measures[Path(gait_file).name] = gait_measures(gait_file, cache, log)
        progress.advance()
    sources = {name: json.loads(Path(p).read_text()) if p else None
               for name, p in (("tradeoff", tradeoff), ("gap", gap), ("network", network))}
    outcomes = {"terrain": terrain_outcomes(sources["tradeoff"] or {}),
                "gap_mechanical": gap_outcomes(sources["gap"], "overall_random"),
                "gap_beyond": gap_outcomes(sources["gap"], "beyond"),
                "network": gap_outcomes(sources["network"], "network_all")}
    report = {"command": command, "sources": {"tradeoff": tradeoff, "gap": gap, "network": network},
              "measures": cache, "outcomes": {k: {_label(*w): v for w, v in o.items()} for k, o in outcomes.items()},
              "comparison": compare({n: cache[n] for n in measures}, outcomes),
              "wall_s": round(time.perf_counter() - started, 1)}
    path.write_text(json.dumps(report, indent=1))
    write_figure(out_dir / "gap_sensitivity.png", {n: cache[n] for n in measures}, outcomes, report["comparison"])
    (out_dir / "sensitivity.md").write_text(markdown(report, {n: cache[n] for n in measures}, outcomes))
    log(f"sensitivity comparison done in {report['wall_s']} s: {out_dir / 'sensitivity.md'}")
    return report


def write_figure(path: Path, measures: dict, outcomes: dict, comparison: dict) -> None:
    from hzd_core.evaluation.figures import _pyplot

    plt = _pyplot()
    rows = [(key, title) for key, title in OUTCOMES if outcomes.get(key)]
    figure, grid = plt.subplots(len(rows), len(MEASURES), figsize=(12, 2.9 * len(rows)), squeeze=False)
    for r, (outcome, title) in enumerate(rows):
        data = outcomes[outcome]
        for c, measure in enumerate(MEASURES):
            panel = grid[r][c]
            for m in measures.values():
                key = (m["w1"], m["w2"])
                if m.get(measure) is None or key not in data:
                    continue
                walked, n = data[key]["walked"], data[key]["n"]
                low, high = wilson_interval(walked, n)
                y = walked / n
                panel.errorbar(m[measure], y, yerr=[[y - low], [high - y]], fmt="o", ms=4, capsize=2, color="C0")
                panel.annotate(_label(*key), (m[measure], y), fontsize=6, xytext=(3, 2), textcoords="offset points")
            if measure == "saltation_norm":
                panel.set_xscale("log")
            stats = comparison[outcome][measure]
            if stats.get("spearman") is not None:
                interval = stats.get("bootstrap_95") or ["-", "-"]
                panel.set_title(f"Spearman {stats['spearman']:+.2f} (p = {stats['permutation_p']:.2g}, "
                                f"n = {stats['gaits']}; boot. [{interval[0]}, {interval[1]}])", fontsize=7.5)
            panel.set_xlabel(LABELS[measure], fontsize=8)
            panel.set_ylabel(f"survival\n{title}", fontsize=7)
            panel.set_ylim(-0.05, 1.05)
            panel.grid(alpha=0.3)
    figure.suptitle("Which first-order quantity predicts survival? (Wilson 95 % intervals; a predictor of "
                    "robustness should correlate negatively)", fontsize=9.5)
    figure.tight_layout()
    figure.savefig(path, dpi=60)
    plt.close(figure)


def markdown(report: dict, measures: dict, outcomes: dict) -> str:
    lines = ["# Which first-order quantity predicts survival?", "", "Generated by:", "", "```",
             report["command"] or "hzd-evaluate sensitivity", "```", "", f"Wall time: {report['wall_s']} s.", "",
             "## Measures per gait", "",
             "GSN: Hobbelen and Wisse's gait sensitivity norm of the ideal closed loop (exact hybrid model, "
             "continuous time): disturbance = floor height of one footstrike [m], indicators = step duration [s] "
             "and step length [m], summed over all steps until the response dies out.", "",
             "| gait | `||S_e||_2` | rho | GSN | GSN: step duration part | GSN: step length part | "
             "first step dT/de [s/m] | first step dL/de [m/m] | steps summed |",
             "|---|---|---|---|---|---|---|---|---|"]
    for m in sorted(measures.values(), key=lambda m: (m["w1"], m["w2"])):
        components, first = m.get("components") or {}, m.get("first_step") or {}
        lines.append(f"| {_label(m['w1'], m['w2'])} | {_f(m.get('saltation_norm'))} | {_f(m.get('spectral_radius'))} "
                     f"| {_f(m.get('gait_sensitivity_norm'))} | {_f(components.get('step_duration'))} | "
                     f"{_f(components.get('step_length'))} | {_f(first.get('step_duration'))} | "
                     f"{_f(first.get('step_length'))} | {m.get('steps_summed', '-')} |")
    lines += ["", "## Survival per gait (walked / runs, Wilson 95 %)", "",
              "| gait | " + " | ".join(title for _, title in OUTCOMES) + " |", "|---|" + "---|" * len(OUTCOMES)]
    for m in sorted(measures.values(), key=lambda m: (m["w1"], m["w2"])):
        cells = []
        for outcome, _ in OUTCOMES:
            cell = (outcomes.get(outcome) or {}).get((m["w1"], m["w2"]))
            if cell is None:
                cells.append("-")
                continue
            low, high = wilson_interval(cell["walked"], cell["n"])
            cells.append(f"{cell['walked']}/{cell['n']} [{low:.2f}, {high:.2f}]")
        lines.append(f"| {_label(m['w1'], m['w2'])} | " + " | ".join(cells) + " |")
    lines += ["", "## Rank correlation of each measure with survival", "",
              "Spearman across the gaits; p: exact two-sided permutation p-value; bootstrap: 95 % interval over "
              "binomial redraws of the survival counts; mean steps: Spearman with the mean steps before failure "
              "instead. Negative = the measure predicts robustness (smaller measure, higher survival).", "",
              "| outcome | measure | gaits | Spearman | p | bootstrap 95 % | Spearman, mean steps (p) |",
              "|---|---|---|---|---|---|---|"]
    for outcome, title in OUTCOMES:
        for measure in MEASURES:
            s = report["comparison"][outcome][measure]
            if s.get("spearman") is None and "spearman" not in s:
                continue
            lines.append(f"| {title} | {measure} | {s['gaits']} | {_f(s.get('spearman'))} | "
                         f"{_f(s.get('permutation_p'))} | {s.get('bootstrap_95') or '-'} | "
                         f"{_f(s.get('spearman_mean_steps'))} ({_f(s.get('permutation_p_mean_steps'))}) |")
    lines += ["", "![which measure predicts survival](gap_sensitivity.png)", ""]
    return "\n".join(lines) + "\n"
