"""First passage: how many steps a gait survives on random terrain of increasing roughness.

For each amplitude ``a`` and seed ``s`` the gait walks on ``rough:a:s`` (piecewise-linear ground,
knots every 10 cm, heights uniform in [-a, a], flat for the first 0.5 m) for at most ``max_steps``
steps. The first-passage time is the number of steps completed before the failure (``max_steps`` if
it never fails: the mean is a censored, lower-bound estimate of the mean first passage). The summary
measure ``mean_steps`` averages over every amplitude and seed; ``amplitude_50`` interpolates the
roughness at which half the runs fail.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hzd_core.evaluation.closed_loop import evaluate_gait
from hzd_core.evaluation.parallel import run_jobs
from hzd_core.progress import Progress

DEFAULT_AMPLITUDES = (0.01, 0.02, 0.03, 0.04)   # m
DEFAULT_SEEDS = (0, 1, 2, 3, 4)
DEFAULT_MAX_STEPS = 30


@dataclass
class FirstPassageResult:
    amplitudes: tuple[float, ...]
    seeds: tuple[int, ...]
    max_steps: int
    steps: np.ndarray            # (amplitudes, seeds) steps before failure (capped)
    walked: np.ndarray           # (amplitudes, seeds) bool
    failures: list = field(default_factory=list)   # (amplitude, seed, reason)

    @property
    def mean_steps_per_amplitude(self) -> np.ndarray:
        return self.steps.mean(axis=1)

    @property
    def mean_steps(self) -> float:
        return float(self.steps.mean())

    @property
    def standard_error(self) -> float:
        """Standard error of ``mean_steps`` over the runs (a censored mean: a rough yardstick of its noise)."""
        runs = self.steps.size
        return float(self.steps.std(ddof=1) / np.sqrt(runs)) if runs > 1 else float("nan")

    @property
    def amplitude_50(self) -> float | None:
        """Roughness where the survival fraction crosses 1/2 (linear interpolation); None if it never does."""
        survival = self.walked.mean(axis=1)
        if survival[0] < 0.5:
            return 0.0
        for i in range(1, len(survival)):
            if survival[i] < 0.5:
                a0, a1, s0, s1 = self.amplitudes[i - 1], self.amplitudes[i], survival[i - 1], survival[i]
                return float(a0 + (s0 - 0.5) / (s0 - s1) * (a1 - a0))
        return None

    def summary(self) -> dict:
        return {"amplitudes": list(self.amplitudes), "seeds": list(self.seeds), "max_steps": self.max_steps,
                "mean_steps": round(self.mean_steps, 3), "standard_error": round(self.standard_error, 3),
                "mean_steps_per_amplitude": [round(float(v), 3) for v in self.mean_steps_per_amplitude],
                "survival_per_amplitude": [round(float(v), 3) for v in self.walked.mean(axis=1)],
                "amplitude_50": self.amplitude_50}


def _one_run(gait, amplitude, seed, max_steps, engine, controller, safety):
    result = evaluate_gait(gait, terrain=f"rough:{amplitude}:{seed}", steps=max_steps, engine=engine,
                           controller=controller, safety=safety, record_every=50)
    return result.steps, result.walked, result.failure


def first_passage(gait, *, amplitudes=DEFAULT_AMPLITUDES, seeds=DEFAULT_SEEDS, max_steps: int = DEFAULT_MAX_STEPS,
                  engine: str = "mujoco", controller: str = "hzd", safety: bool = False,
                  workers: int = 1, progress: Progress | None = None) -> FirstPassageResult:
    """Steps to failure on rough terrain for every amplitude x seed; see the module docstring.

    ``progress``: reports the runs as they finish (a phase of its own); nothing by default.
    """
    amplitudes, seeds = tuple(float(a) for a in amplitudes), tuple(int(s) for s in seeds)
    if not amplitudes or not seeds:
        raise ValueError("give at least one amplitude and one seed")
    jobs = [(_one_run, dict(gait=gait, amplitude=a, seed=s, max_steps=max_steps, engine=engine,
                            controller=controller, safety=safety)) for a in amplitudes for s in seeds]
    progress = progress or Progress.quiet()
    progress.start("first-passage runs", len(jobs))
    outcomes = run_jobs(jobs, workers=workers, progress=progress)
    steps = np.array([o[0] for o in outcomes], dtype=float).reshape(len(amplitudes), len(seeds))
    walked = np.array([o[1] for o in outcomes], dtype=bool).reshape(len(amplitudes), len(seeds))
    cells = [(a, s) for a in amplitudes for s in seeds]
    failures = [(a, s, o[2]) for (a, s), o in zip(cells, outcomes, strict=True) if o[2]]
    return FirstPassageResult(amplitudes, seeds, max_steps, steps, walked, failures)
