"""hzd-evaluate: closed-loop robustness evaluation of gait files (no ROS needed).

    hzd-evaluate run GAIT.yaml [GAIT2.yaml ...] --terrain flat --terrain step:0.02@1 --engine mujoco \
        --steps 20 [--push push:0.3@5] [--controller hzd|ideal] [--no-safety] [--json results.json]
    hzd-evaluate poincare GAIT.yaml ...           # spectral radius of the step-to-step map
    hzd-evaluate first-passage GAIT.yaml ... [--amplitudes 0.01 0.02] [--seeds 0 1 2] [--max-steps 30]
    hzd-evaluate study --out docs/results [--workers 2] [--steps 20] [--replan]
    hzd-evaluate sweep --out docs/results [--ratios 0 0.1 1 inf] [--workers 2]
    hzd-evaluate atalante-gaits --subjects 6 --workers 2 --out docs/results/atalante/gaits   # plan them
    hzd-evaluate atalante-study GAIT.yaml ... --out docs/results/atalante   # 20 s cap, COM < 0.4 m
    hzd-evaluate gap GAIT.yaml ... --out docs/results/gap [--seeds 12] [--steps 30] [--axes delay lag ...]
    hzd-evaluate gap GAIT.yaml --mismatch inertial=0.2,delay=0.002 --seed 3   # one run, no study
    hzd-evaluate gap EXO_GAIT.yaml --mismatch delay=0.003 --kp 3000 --kd 60 --max-time 20   # Atalante too
    hzd-evaluate gap GAIT.yaml --mismatch loss=0.1,jitter=0.002 [--protocol]   # through the driver protocol
    hzd-evaluate gap GAIT.yaml ... --seeds 100 --ray-address auto|local   # the study's runs as Ray tasks
    hzd-evaluate gap EXO_GAIT.yaml ... --seeds 5 --out docs/results/gap/atalante   # Atalante: pooled per weighting
    hzd-evaluate sensitivity GAIT.yaml ... --tradeoff docs/results/tradeoff.json --gap docs/results/gap/gap.json \
        [--network docs/results/gap/network/gap.json] --out docs/results/gap   # GSN vs rho vs ||S_e||_2
    hzd-evaluate speed-study --libraries 1:0 1:1 1:10 --seeds 30 --workers 2 --out docs/results/speed
        [--profiles mild=0.45,0.7,0.4@8 harsh=0.35,0.9,0.4,0.85@8/0.25] [--conditions flat rough:0.015 ...]

Every command that runs a study (study, sweep, atalante-gaits, atalante-study, gap, sensitivity,
first-passage, speed-study) reports its progress on stderr while it runs: done/total, elapsed, time left; a line
at most every --progress-every seconds (default 1; 0: one per finished run).

Exit status: 0 on success, 2 for bad arguments or unreadable gait files (with a message saying which), 3 when
--ray-address is given but Ray is not installed.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from pathlib import Path

from hzd_core import robots
from hzd_core.models.robot_files import load_robot_files
from hzd_core.progress import Progress


def _load_gaits(paths):
    from hzd_core.gait import Gait

    gaits = []
    for path in paths:
        try:
            gaits.append((path, Gait.load(path)))
        except (OSError, ValueError, KeyError, TypeError) as error:
            print(f"hzd-evaluate: cannot read gait file {path}: {error}", file=sys.stderr)
            raise SystemExit(2) from None
    return gaits


def _command_line(argv) -> str:
    return "hzd-evaluate " + " ".join(a if a.endswith("/*.yaml") else shlex.quote(a) for a in _globbed(argv))


def _globbed(argv) -> list[str]:
    """``argv`` with a run of files that is every ``*.yaml`` of one folder written back as ``FOLDER/*.yaml``."""
    files = [a for a in argv if a.endswith(".yaml")]
    folders = {str(Path(f).parent) for f in files}
    if len(files) < 2 or len(folders) != 1:
        return list(argv)
    folder = folders.pop()
    if sorted(str(Path(folder) / p.name) for p in Path(folder).glob("*.yaml")) != sorted(files):
        return list(argv)
    first = argv.index(files[0])
    return argv[:first] + [f"{folder}/*.yaml"] + [a for a in argv[first:] if a not in files]


def cmd_run(args) -> int:
    from hzd_core.evaluation import evaluate_gait

    summaries = []
    for path, gait in _load_gaits(args.gaits):
        for terrain in args.terrain or ["flat"]:
            result = evaluate_gait(gait, terrain=terrain, steps=args.steps, engine=args.engine,
                                   perturbation=args.push, seed=args.seed, safety=not args.no_safety,
                                   controller=args.controller, name=str(path))
            summary = result.summary()
            summaries.append(summary)
            outcome = "walked" if result.walked else f"FELL ({result.failure})"
            print(f"{path} | {summary['terrain']} | {args.engine}/{args.controller} | {outcome} | steps {result.steps}"
                  f" | t_fail {summary['time_to_failure']} | torque^2/step {summary['torque_squared_per_step']}"
                  f" | convergence {summary['convergence_factor']} | wall {summary['wall_time']} s")
    _maybe_write_json(args.json, summaries)
    return 0


def cmd_poincare(args) -> int:
    from hzd_core.evaluation.poincare import StepFailed, poincare_analysis

    summaries = []
    for path, gait in _load_gaits(args.gaits):
        try:
            result = poincare_analysis(gait, epsilon=args.epsilon).summary()
        except StepFailed as error:
            result = {"error": str(error)}
        result["gait"] = str(path)
        result["saltation_norm"] = gait.metrics.get("saltation_norm")
        summaries.append(result)
        print(json.dumps(result))
    _maybe_write_json(args.json, summaries)
    return 0


def cmd_first_passage(args) -> int:
    from hzd_core.evaluation.first_passage import first_passage

    summaries = []
    for path, gait in _load_gaits(args.gaits):
        summary = first_passage(gait, engine=args.engine, workers=args.workers, safety=args.safety,
                                progress=_progress(args),
                                **_given(args, amplitudes="amplitudes", seeds="seeds", max_steps="max_steps")).summary()
        summary["gait"] = str(path)
        summaries.append(summary)
        print(json.dumps(summary))
    _maybe_write_json(args.json, summaries)
    return 0


def cmd_study(args, argv) -> int:
    from hzd_core.evaluation.study import StudyConfig, run_study

    config = StudyConfig(steps=args.steps, workers=args.workers, replan=args.replan, num_nodes=args.num_nodes,
                         safety=args.safety, command=_command_line(argv),
                         **_given(args, first_passage_steps="max_steps"))
    run_study(args.out, config, progress=_progress(args))
    return 0


def cmd_sweep(args, argv) -> int:
    from hzd_core.evaluation.sweep import SweepConfig, run_sweep

    config = SweepConfig(workers=args.workers, replan=args.replan, num_nodes=args.num_nodes,
                         command=_command_line(argv), **_given(args, ratios="ratios", max_steps="max_steps"))
    run_sweep(args.out, config, progress=_progress(args))
    return 0


def cmd_atalante_study(args, argv) -> int:
    from hzd_core.atalante.study import run_atalante_study

    _load_gaits(args.gaits)          # clear message for unreadable files before any simulation
    rows = run_atalante_study(args.gaits, args.out, max_time=args.max_time, workers=args.workers,
                              command=_command_line(argv), progress=_progress(args))
    for row in rows:
        print(json.dumps(row, default=str))
    return 0


def cmd_atalante_gaits(args) -> int:
    from hzd_core.atalante.study import STUDY_WEIGHTS, plan_study_gaits

    weights = [_weight_pair(text) for text in args.weights] if args.weights else STUDY_WEIGHTS
    records = plan_study_gaits(args.out, count=args.subjects, seed=args.seed, time_limit=args.time_limit,
                               workers=args.workers, weights=weights, progress=_progress(args))
    for record in records:
        print(json.dumps(record, default=str))
    failed = [r for r in records if r["status"] == "failed"]
    print(f"{len(records) - len(failed)} of {len(records)} gaits in {args.out}" + (
        f"; failed: {', '.join(Path(r['file']).name for r in failed)}" if failed else ""))
    return 1 if failed else 0


def cmd_gap(args, argv) -> int:
    from hzd_core.evaluation.gap import (
        AXES,
        GapConfig,
        Mismatch,
        evaluate_gap,
        network_summary,
        return_map_slope,
    )
    from hzd_core.evaluation.gap_study import run_gap_study

    gaits = _load_gaits(args.gaits)
    if args.mismatch is not None:
        mismatch = Mismatch.parse(args.mismatch)
        options = {key: value for key, value in (("kp", args.kp), ("kd", args.kd),
                                                 ("stale_timeout", args.stale_timeout)) if value is not None}
        summaries = []
        for path, gait in gaits:
            steps = args.steps if args.max_time is None else int(args.max_time / gait.step_duration) + 10
            result = evaluate_gap(gait, mismatch, seed=args.seed, steps=steps, terrain=args.terrain, name=str(path),
                                  controller_options=options or None, max_time=args.max_time,
                                  protocol=True if args.protocol else None)
            summary = {**result.summary(), "mismatch": mismatch.spec, "seed": args.seed, **options,
                       "slope": return_map_slope(result), "protocol": result.network is not None,
                       **({"network": network_summary(result.network)} if result.network else {})}
            summaries.append(summary)
            print(json.dumps(summary, default=str))
        _maybe_write_json(args.json, summaries)
        return 0
    # a robot's descriptor may give its gaits' study defaults (Atalante: axes, levels, 20 s cap, 50 ms stale limit);
    # the Poincare measure needs the exact hybrid model, which not every robot has
    descriptors = {robots.robot(gait.robot) for _, gait in gaits}
    defaults = next(iter(descriptors)).gap_study_defaults() if len(descriptors) == 1 else {}
    hybrid = all("hybrid" in descriptor.engines for descriptor in descriptors)
    axes = tuple(args.axes) if args.axes else tuple(defaults.get("axes", AXES))
    unknown = [a for a in axes if a not in AXES]
    if unknown:
        raise ValueError(f"unknown mismatch axes {unknown}; expected some of {list(AXES)}")
    levels = dict(defaults.get("levels", {}))
    for text in args.levels or ():
        axis, sep, values = text.partition("=")
        if not sep or axis not in AXES:
            raise ValueError(f"bad --levels {text!r}: expected AXIS=V1,V2,... with AXIS in {list(AXES)}")
        try:
            levels[axis] = tuple(float(v) for v in values.split(","))
        except ValueError:
            raise ValueError(f"bad --levels {text!r}: levels must be numbers") from None
    config = GapConfig(gaits=tuple(args.gaits), axes=axes, seeds=args.seeds, steps=args.steps, terrain=args.terrain,
                       workers=args.workers, poincare=not args.no_poincare and hybrid, command=_command_line(argv),
                       levels=levels or None,
                       max_time=args.max_time if args.max_time is not None else defaults.get("max_time"),
                       stale_timeout=args.stale_timeout if args.stale_timeout is not None
                       else defaults.get("stale_timeout"), ray_address=args.ray_address)
    run_gap_study(args.out, config, progress=_progress(args))
    return 0


def cmd_sensitivity(args, argv) -> int:
    from hzd_core.evaluation.sensitivity import run_sensitivity_comparison

    _load_gaits(args.gaits)
    for source in (args.tradeoff, args.gap, args.network):
        if source is not None and not Path(source).is_file():
            raise ValueError(f"{source}: no such file")
    run_sensitivity_comparison(args.gaits, args.out, tradeoff=args.tradeoff, gap=args.gap, network=args.network,
                               command=_command_line(argv), progress=_progress(args))
    return 0


def cmd_speed_study(args, argv) -> int:
    from hzd_core.evaluation import speed_study
    from hzd_core.trajopt import speed_library

    speed_library.robot_speeds(args.robot)      # a robot without speed libraries: a one-line error
    profiles = tuple(speed_study.SpeedProfile.parse(text) for text in args.profiles) if args.profiles \
        else speed_study.PROFILES
    conditions = tuple(speed_study.Condition.parse(text) for text in args.conditions) if args.conditions \
        else speed_study.CONDITIONS
    _unique("--profiles", [p.name for p in profiles])
    _unique("--conditions", [c.spec for c in conditions])
    folder = Path(args.library_dir) if args.library_dir else Path(args.out) / "libraries"
    libraries = []
    for text in args.libraries:
        if text.endswith(".npz"):
            if not Path(text).is_file():
                raise ValueError(f"--libraries {text}: no such file")
            libraries.append((speed_study.weights_label(speed_study.library_weights(text)), text))
        else:
            weights = _weight_pair(text, option="--libraries")
            libraries.append((speed_study.weights_label(weights),
                              str(speed_study.library_for(weights, args.robot, folder))))
    _unique("--libraries", [label for label, _ in libraries])
    config = speed_study.SpeedStudyConfig(
        libraries=tuple(libraries), profiles=profiles, conditions=conditions, seeds=args.seeds,
        workers=args.workers, window=args.window, command=_command_line(argv), ray_address=args.ray_address,
        rules=speed_study.SteeringRules(**_given(args, carry="carry", max_correction="max_correction")))
    report = speed_study.run_speed_study(args.out, config, progress=_progress(args))
    for library in report["libraries"]:
        print(f"{library['label']}: {library['overall']}")
    print(f"wrote {Path(args.out) / 'speed.md'} and speed.json")
    return 0


def _unique(option: str, names: list[str]) -> None:
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ValueError(f"{option}: given more than once: {', '.join(repeated)}")


def _progress(args) -> Progress:
    """The command's progress reporter on stderr (see hzd_core.progress)."""
    return Progress(f"hzd-evaluate {args.command}", interval=args.progress_every)


def _weight_pair(text: str, option: str = "--weights") -> tuple[float, float]:
    try:
        w1, w2 = (float(part) for part in text.split(":"))
    except ValueError:
        raise ValueError(f"{option} takes W1:W2 pairs such as 1e-6:1e6, got {text!r}") from None
    if not (math.isfinite(w1) and math.isfinite(w2)):
        raise ValueError(f"weights must be finite, got {text!r}")
    if w1 < 0 or w2 < 0 or w1 + w2 <= 0:
        raise ValueError(f"weights must be >= 0 and not both zero, got {text!r}")
    return w1, w2


def _given(args, **names) -> dict:
    """Keyword arguments for the options the user gave (the library's defaults apply to the others)."""
    values = {key: getattr(args, attribute) for key, attribute in names.items()}
    return {key: tuple(value) if isinstance(value, list) else value for key, value in values.items()
            if value is not None}


def _maybe_write_json(path, data) -> None:
    if path:
        Path(path).write_text(json.dumps(data, indent=1, default=str))
        print(f"wrote {path}")


def _ratio(text: str) -> float:
    value = float(text)
    if value < 0 or math.isnan(value):
        raise argparse.ArgumentTypeError(f"ratio must be >= 0 or inf, got {text}")
    return value


def _seconds(text: str) -> float:
    value = float(text)
    if not value >= 0 or math.isinf(value):
        raise argparse.ArgumentTypeError(f"must be a number of seconds >= 0, got {text}")
    return value


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hzd-evaluate", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    reported = argparse.ArgumentParser(add_help=False)      # the options of every command that runs a study
    reported.add_argument("--progress-every", type=_seconds, default=1.0, metavar="SECONDS",
                          help="at most one progress line on stderr per SECONDS (0: one per finished run)")

    described = argparse.ArgumentParser(add_help=False)     # the options of every command that reads gait files
    described.add_argument("--robot-file", action="append", default=[], metavar="FILE",
                           help="a robot description file (docs/robots.md) whose robot the gaits are for "
                                "(repeatable)")

    run = commands.add_parser("run", help="closed-loop runs of gait files", parents=[described])
    run.add_argument("gaits", nargs="+")
    run.add_argument("--terrain", action="append",
                     help="flat | slope:DEG | step:HEIGHT@X | rough:AMP:SEED (repeatable; default flat)")
    run.add_argument("--engine", choices=("mujoco", "hybrid"), default="mujoco")
    run.add_argument("--controller", choices=("hzd", "ideal"), default="hzd")
    run.add_argument("--steps", type=_positive_int, default=20)
    run.add_argument("--push", default=None, help="push:DX[:DZ[:DPITCH]]@STEP, e.g. push:0.3@5")
    run.add_argument("--seed", type=int, default=None, help="seed for rough:AMP terrain given without one")
    run.add_argument("--no-safety", action="store_true", help="do not apply the hardware safety clamps")
    run.add_argument("--json", default=None)

    poincare = commands.add_parser("poincare", help="spectral radius of the step-to-step map", parents=[described])
    poincare.add_argument("gaits", nargs="+")
    poincare.add_argument("--epsilon", type=float, default=1e-6)
    poincare.add_argument("--json", default=None)

    passage = commands.add_parser("first-passage", help="mean steps to failure on rough terrain",
                                  parents=[reported, described])
    passage.add_argument("gaits", nargs="+")
    passage.add_argument("--amplitudes", type=float, nargs="+", default=None, help="m (default 0.01 0.02 0.03 0.04)")
    passage.add_argument("--seeds", type=int, nargs="+", default=None, help="default 0 1 2 3 4")
    passage.add_argument("--max-steps", type=_positive_int, default=None, help="step cap (default 30)")
    passage.add_argument("--engine", choices=("mujoco", "hybrid"), default="mujoco")
    passage.add_argument("--workers", type=_positive_int, default=1)
    passage.add_argument("--safety", action="store_true", help="apply the hardware safety clamps")
    passage.add_argument("--json", default=None)

    study = commands.add_parser("study", help="the paper's AMBER-3M experiments: table + figures", parents=[reported])
    study.add_argument("--out", default="docs/results")
    study.add_argument("--steps", type=_positive_int, default=20)
    study.add_argument("--max-steps", type=_positive_int, default=None, help="first-passage step cap (default 30)")
    study.add_argument("--workers", type=_positive_int, default=1)
    study.add_argument("--num-nodes", type=int, default=None)
    study.add_argument("--replan", action="store_true", help="plan again even if gait files are cached")
    study.add_argument("--safety", action="store_true", help="apply the hardware safety clamps in simulation")

    sweep = commands.add_parser("sweep", help="w2/w1 trade-off sweep and Pareto front", parents=[reported])
    sweep.add_argument("--out", default="docs/results")
    sweep.add_argument("--ratios", type=_ratio, nargs="+", default=None,
                       help="w2/w1 values, inf for (0, 1) (default 0 0.003 0.01 0.03 0.1 0.3 1 3 inf)")
    sweep.add_argument("--max-steps", type=_positive_int, default=None, help="first-passage step cap (default 30)")
    sweep.add_argument("--workers", type=_positive_int, default=1)
    sweep.add_argument("--num-nodes", type=int, default=None)
    sweep.add_argument("--replan", action="store_true")

    plan = commands.add_parser("atalante-gaits", help="Atalante: plan the study's gaits (wearers x 3 weightings)",
                               parents=[reported])
    plan.add_argument("--out", default="docs/results/atalante/gaits")
    plan.add_argument("--subjects", type=_positive_int, default=6, help="number of random wearers")
    plan.add_argument("--seed", type=int, default=0, help="wearer generator seed")
    plan.add_argument("--time-limit", type=float, default=900.0, help="solver seconds per gait")
    plan.add_argument("--workers", type=_positive_int, default=1, help="processes (one wearer each)")
    plan.add_argument("--weights", nargs="+", help="W1:W2 pairs (default the paper's 1e-6:0 1e-6:1e6 0:1e6)")

    exo = commands.add_parser("atalante-study", help="Atalante: time to failure vs torque squared per weighting",
                              parents=[reported])
    exo.add_argument("gaits", nargs="+")
    exo.add_argument("--out", default="docs/results/atalante")
    exo.add_argument("--max-time", type=float, default=20.0)
    exo.add_argument("--workers", type=_positive_int, default=1)

    gap = commands.add_parser("gap", help="the reality gap: survival when the simulated robot differs from the model",
                              parents=[reported, described])
    gap.add_argument("gaits", nargs="+")
    gap.add_argument("--out", default="docs/results/gap")
    gap.add_argument("--seeds", type=_positive_int, default=12, help="seeds per random-axis level (default 12)")
    gap.add_argument("--steps", type=_positive_int, default=30, help="step cap (default 30)")
    gap.add_argument("--axes", nargs="+", default=None,
                     help="inertial torque_scale friction delay lag quantisation velocity_noise combined "
                          "protocol loss jitter (default all)")
    gap.add_argument("--terrain", default="flat")
    gap.add_argument("--workers", type=_positive_int, default=1)
    gap.add_argument("--ray-address", default=None,
                     help="run the study's runs on this Ray cluster ('auto', 'local', 'ray://host:10001')")
    gap.add_argument("--levels", nargs="+", default=None, metavar="AXIS=V1,V2",
                     help="replace an axis' levels (units of --mismatch), e.g. inertial=0.1,0.2 delay=0.001,0.002")
    gap.add_argument("--no-poincare", action="store_true", help="skip the ideal loop's Poincare analysis")
    gap.add_argument("--mismatch", default=None,
                     help="one run per gait instead of the study: NAME=VALUE,... (delay and lag in s)")
    gap.add_argument("--seed", type=int, default=0, help="seed of the --mismatch run")
    gap.add_argument("--kp", type=float, default=None, help="with --mismatch: joint P gain (default: the node's)")
    gap.add_argument("--kd", type=float, default=None, help="with --mismatch: joint D gain")
    gap.add_argument("--max-time", type=float, default=None,
                     help="time cap [s] instead of a step cap (an Atalante study's default: 20)")
    gap.add_argument("--json", default=None, help="with --mismatch: write the summaries here")
    gap.add_argument("--stale-timeout", type=float, default=None,
                     help="the controller's stale-state limit [s] (the Atalante demo and study default: 0.05)")
    gap.add_argument("--protocol", action="store_true",
                     help="with --mismatch: through the driver protocol even with no loss or jitter")

    sens = commands.add_parser("sensitivity", help="gait sensitivity norm vs rho vs ||S_e||_2 against survival",
                               parents=[reported, described])
    sens.add_argument("gaits", nargs="+")
    sens.add_argument("--out", default="docs/results/gap")
    sens.add_argument("--tradeoff", default=None, help="tradeoff.json of the sweep (rough-terrain survival)")
    sens.add_argument("--gap", default=None, help="gap.json of the reality-gap study")
    sens.add_argument("--network", default=None, help="gap.json of the network axes")

    speed = commands.add_parser("speed-study", parents=[reported],
                                help="speed profiles walked with speed libraries of different weightings")
    speed.add_argument("--libraries", nargs="+", default=["1:0", "1:1", "1:10"], metavar="W1:W2|FILE.npz",
                       help="weightings (built into --library-dir when missing; the packaged library when it has "
                            "those weights) or library files (default 1:0 1:1 1:10)")
    speed.add_argument("--robot", default=robots.DEFAULT_ROBOT, help="robot of the libraries built for W1:W2")
    speed.add_argument("--library-dir", default=None, help="where built libraries are cached (default OUT/libraries)")
    speed.add_argument("--profiles", nargs="+", default=None, metavar="NAME=V1,V2@HOLD[/RATE]",
                       help="speeds [m/s] commanded in turn, each held HOLD steps, at most RATE m/s per step "
                            "(default mild=0.45,0.7,0.4@8/0.1 harsh=0.35,0.9,0.4,0.85@8/0.25 steady=0.55@24)")
    speed.add_argument("--conditions", nargs="+", default=None, metavar="TERRAIN[+AXIS=LEVEL]",
                       help="ground and reality-gap axis (default flat rough:0.015 flat+inertial=0.3 "
                            "flat+combined=2 rough:0.01+combined=1)")
    speed.add_argument("--seeds", type=_positive_int, default=20, help="seeds per random condition (default 20)")
    speed.add_argument("--window", type=_positive_int, default=3,
                       help="steps after a change of the speed reference that count as near the switch (default 3)")
    speed.add_argument("--carry", type=float, default=None,
                       help="the speed regulator's carry-over (default: the robot's, as the node's speed_step_carry; "
                            "0: no regulation)")
    speed.add_argument("--max-correction", type=float, default=None,
                       help="the regulator's largest correction [m/s] (default: the node's max_speed_correction)")
    speed.add_argument("--out", default="docs/results/speed")
    speed.add_argument("--workers", type=_positive_int, default=1)
    speed.add_argument("--ray-address", default=None, help="run the runs on this Ray cluster ('auto', 'local')")
    return parser


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    try:
        # registered before the gaits that name them are read (study workers are forked: they inherit them)
        load_robot_files(getattr(args, "robot_file", []))
        if args.command == "run":
            return cmd_run(args)
        if args.command == "poincare":
            return cmd_poincare(args)
        if args.command == "first-passage":
            return cmd_first_passage(args)
        if args.command == "study":
            return cmd_study(args, argv)
        if args.command == "atalante-study":
            return cmd_atalante_study(args, argv)
        if args.command == "atalante-gaits":
            return cmd_atalante_gaits(args)
        if args.command == "gap":
            return cmd_gap(args, argv)
        if args.command == "sensitivity":
            return cmd_sensitivity(args, argv)
        if args.command == "speed-study":
            return cmd_speed_study(args, argv)
        return cmd_sweep(args, argv)
    except ValueError as error:
        print(f"hzd-evaluate: {error}", file=sys.stderr)
        return 2
    except RuntimeError as error:
        from hzd_core.evaluation.parallel import RAY_MISSING

        if str(error) != RAY_MISSING:
            raise
        print(f"hzd-evaluate: {error}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
