"""The reality gap: closed-loop runs where the simulated robot is not the planning model.

``evaluate_gap(gait, mismatch, seed)`` is :func:`hzd_core.evaluation.evaluate_gait` (MuJoCo, the
node's ``HzdController`` at 1 kHz, torque held for the tick, flat ground) with the engine wrapped by
:class:`GapEngine`, which changes the simulated robot per seed:

* **inertial** ``s``: every body's mass, rotational inertia and COM distance from its joint scaled by
  independent factors ``1 + s u`` (``u ~ U(-1, 1)``), and its COM moved sideways (body x) by
  ``0.1 s u |COM distance|``;
* **torque_scale** ``s``: each motor's torque constant off by ``1 + s u`` (MuJoCo actuator gear: the
  controller still clamps its *command* to the limit);
* **friction** ``f`` [N m]: Coulomb friction ``f u`` (``u ~ U(0, 1)``) and viscous damping
  ``0.1 f u'`` [N m s/rad] on each actuated joint;
* **delay** [s]: a transport delay of the torque, a delay line at the physics step (0.5 ms);
* **lag** [s]: a first-order actuator (time constant ``lag``, exact discretisation per physics step),
  after the delay; the controller's command is still a 1 kHz sample-and-hold;
* **quantisation** ``k``: positions the controller sees are rounded to ``k`` times the hardware's
  encoder resolution (joints: 8192 counts/rev through the 91.43 gear, 8.4 urad; torso pitch: 8192
  counts through 3:1, 0.26 mrad -- amber3m.yaml ``transmission``);
* **velocity_noise** ``sigma`` [rad/s]: white Gaussian noise on the pitch and joint rates the
  controller sees, a fresh draw every tick;
* **loss** ``p`` and **jitter** [s]: state and commands go through the robot's driver protocol
  (:mod:`.network`: the real codecs, ``UdpEndpoint``, ``PacketHardware`` and simulated board, in
  lockstep), each datagram lost with probability ``p`` or delayed 0..jitter in whole ticks; the study's
  ``protocol`` axis runs that path with a perfect network.

The random draws come from ``numpy`` generators seeded by ``(seed, axis)``, so one seed is one robot
whatever the other axes, and the same seed at a larger level is the same robot, further off (common
random numbers: survival curves against the level are not dominated by draw-to-draw noise). With no
mismatch the wrapper is not used at all and the run is exactly the nominal evaluation's.

Falls are detected on the true state (the fall criteria of :mod:`.engines`); the zero-dynamics samples
of the result come from the state the controller saw.

Not built: mismatch in the exact hybrid engine.

:func:`hzd_core.evaluation.gap_study.run_gap_study` is the study of ``hzd-evaluate gap``: per gait, a
survival curve (runs that walked the step cap, Wilson 95 % intervals) against each axis and the
combination (every axis at once, the network included), a first-order measure under mismatch (the fitted
step-to-step slope of the post-impact hip velocity, see :func:`return_map_slope`), JSON, Markdown and
figures; resumable through ``gap_runs.jsonl``. The runs go through :func:`.parallel.run_cells`: local
processes (``workers``) or a Ray cluster (``ray_address``), each appended to the cache as it finishes. A
study of Atalante gaits (one file per wearer and weighting, time-capped) is reported per weighting,
pooled over the wearers (:mod:`.gap_groups`). """

from __future__ import annotations

import json
import math
import time
from collections import deque
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from hzd_core.evaluation.closed_loop import evaluate_gait
from hzd_core.evaluation.results import table_cell as _f  # the tables' number format, short
from hzd_core.progress import Progress

JOINT_QUANTUM = 2.0 * math.pi / (8192 * 91.4286)   # rad: motor-side encoder through the gear
PITCH_QUANTUM = 2.0 * math.pi / (8192 * 3.0)       # rad: torso encoder through the 3:1 reduction
VISCOUS_PER_COULOMB = 0.1                           # s/rad: viscous damping per N m of Coulomb friction
COM_SIDEWAYS = 0.1                                  # sideways COM offset per unit level, of the COM distance

AXIS_IDS = {"inertial": 1, "torque_scale": 2, "friction": 3, "delay": 4, "lag": 5, "quantisation": 6,
            "velocity_noise": 7}
NOISE_STREAM = 99
RANDOM_FIELDS = ("inertial", "torque_scale", "friction", "velocity_noise", "loss", "jitter")


@dataclass(frozen=True)
class Mismatch:
    """How far the simulated robot is from the planning model (all zero: the nominal robot)."""

    inertial: float = 0.0        # relative half-width of mass / inertia / COM scale factors
    torque_scale: float = 0.0    # relative half-width of the torque-constant error
    friction: float = 0.0        # N m, the largest Coulomb friction per joint
    delay: float = 0.0           # s, torque transport delay
    lag: float = 0.0             # s, first-order actuator time constant
    quantisation: float = 0.0    # multiple of the hardware encoder resolution (0: exact positions)
    velocity_noise: float = 0.0  # rad/s, standard deviation on the pitch and joint rates
    loss: float = 0.0            # probability that a STATE or COMMAND datagram is lost (driver protocol)
    jitter: float = 0.0          # s, largest network delay of a datagram (uniform in whole ticks, 0..jitter)

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"mismatch {f.name} must be finite and >= 0, got {value}")
        if self.inertial >= 1.0 or self.torque_scale >= 1.0:
            raise ValueError("inertial and torque_scale are relative half-widths and must be < 1")
        if self.loss >= 1.0:
            raise ValueError("loss is a probability and must be < 1")

    @property
    def is_zero(self) -> bool:
        return all(getattr(self, f.name) == 0.0 for f in fields(self))

    @property
    def random(self) -> bool:
        """Whether the realisation depends on the seed."""
        return any(getattr(self, name) > 0.0 for name in RANDOM_FIELDS)

    @property
    def network(self) -> bool:
        """Whether the run goes through the driver protocol (loss or jitter > 0)."""
        return self.loss > 0.0 or self.jitter > 0.0

    @property
    def spec(self) -> str:
        parts = [f"{f.name}={getattr(self, f.name):g}" for f in fields(self) if getattr(self, f.name)]
        return ",".join(parts) or "none"

    @classmethod
    def parse(cls, text: str) -> Mismatch:
        """``none`` or ``name=value,...`` (e.g. ``inertial=0.2,delay=0.002``); seconds for delay and lag."""
        text = text.strip().lower()
        if text in ("", "none", "0"):
            return cls()
        values = {}
        names = {f.name for f in fields(cls)}
        for part in text.split(","):
            name, sep, value = part.partition("=")
            name = name.strip()
            if not sep or name not in names:
                raise ValueError(f"bad mismatch {text!r}: expected NAME=VALUE,... with NAME in {sorted(names)}")
            try:
                values[name] = float(value)
            except ValueError:
                raise ValueError(f"bad mismatch {text!r}: {value!r} is not a number") from None
        return cls(**values)


def _rng(seed: int, stream: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(stream)]))


class GapEngine:
    """A MuJoCo engine (AMBER-3M or Atalante) whose robot, actuators and sensors differ from the model.

    Everything not overridden is delegated to the wrapped engine (``time``, ``failure``, ``push``,
    ``zero_dynamics``, ...).
    """

    def __init__(self, inner, mismatch: Mismatch, seed: int, *, protocol: bool | None = None,
                 state_timeout: float | None = None):
        import mujoco

        if getattr(inner, "name", None) != "mujoco":
            raise ValueError("the reality-gap wrapper needs a MuJoCo engine")
        self.inner, self.mismatch, self.seed = inner, mismatch, int(seed)
        self._mujoco = mujoco
        self.mjmodel = inner.mjmodel
        self.mjdata = inner.sim.data
        self.applied: np.ndarray | None = None    # torque at the actuators after delay and lag
        self.realised = {}                        # what was drawn (JSON-able)
        self._apply_model_changes()
        n_delay = int(round(mismatch.delay / self.mjmodel.opt.timestep))
        self._delay_line = deque(maxlen=n_delay + 1) if n_delay else None
        self._lag_factor = math.exp(-self.mjmodel.opt.timestep / mismatch.lag) if mismatch.lag > 0 else None
        self._noise = _rng(seed, NOISE_STREAM) if mismatch.velocity_noise > 0 else None
        self._angles, self._quanta = self._angle_coordinates()
        self._rates = _rate_index(inner, self.mjmodel.nv)
        self.realised.update(delay_steps=n_delay)
        # The driver protocol between robot and controller (network.py): with loss or jitter, or when asked.
        self.link = None
        self.read_state = None              # the evaluation loop reads RobotStates from here when set
        if mismatch.network if protocol is None else protocol:
            from hzd_core.evaluation.network import ProtocolLink

            sensing = self._angles.size or self._noise is not None
            self.link = ProtocolLink(self, robot=inner.robot.protocol, loss=mismatch.loss, jitter=mismatch.jitter,
                                     seed=seed, sensor=self._sense if sensing else None, state_timeout=state_timeout)
            self.read_state = self.link.read

    def __getattr__(self, name):            # only called for attributes not found on the wrapper
        return getattr(self.__dict__["inner"], name)

    # ------------------------------------------------------------ the robot
    def _apply_model_changes(self) -> None:
        m, mismatch = self.mjmodel, self.mismatch
        changed = False
        if mismatch.inertial > 0:
            rng = _rng(self.seed, AXIS_IDS["inertial"])
            s = mismatch.inertial
            bodies = [b for b in range(1, m.nbody) if m.body_mass[b] > 0]
            draws = rng.uniform(-1.0, 1.0, size=(m.nbody, 4))     # fixed shape: same robot for every level
            for b in bodies:
                u = draws[b]
                m.body_mass[b] *= 1.0 + s * u[0]
                m.body_inertia[b] *= 1.0 + s * u[1]
                distance = float(np.linalg.norm(m.body_ipos[b]))
                m.body_ipos[b] *= 1.0 + s * u[2]
                m.body_ipos[b][0] += COM_SIDEWAYS * s * u[3] * distance
            self.realised["mass_factors"] = [round(1.0 + s * draws[b][0], 4) for b in bodies]
            changed = True
        actuated_dofs = [int(m.jnt_dofadr[m.actuator_trnid[a, 0]]) for a in range(m.nu)]
        if mismatch.torque_scale > 0:
            factors = 1.0 + mismatch.torque_scale * _rng(self.seed, AXIS_IDS["torque_scale"]).uniform(-1, 1, m.nu)
            m.actuator_gear[:, 0] *= factors
            self.realised["torque_factors"] = [round(float(f), 4) for f in factors]
        if mismatch.friction > 0:
            draws = _rng(self.seed, AXIS_IDS["friction"]).uniform(0.0, 1.0, size=(2, m.nu))
            coulomb, viscous = mismatch.friction * draws[0], VISCOUS_PER_COULOMB * mismatch.friction * draws[1]
            for a, dof in enumerate(actuated_dofs):
                m.dof_frictionloss[dof] += coulomb[a]
                m.dof_damping[dof] += viscous[a]
            self.realised["coulomb_friction"] = [round(float(f), 4) for f in coulomb]
            self.realised["viscous_damping"] = [round(float(f), 4) for f in viscous]
        if changed:
            self._mujoco.mj_setConst(m, self._mujoco.MjData(m))   # derived constants; scratch data
            self._mujoco.mj_forward(m, self.mjdata)

    def _angle_coordinates(self):
        """Indices of the measured angles and their quanta: AMBER-3M's pitch and four joints."""
        names = getattr(self.inner.sim, "coordinate_names", None)
        if not names or self.mismatch.quantisation <= 0:
            return np.array([], dtype=int), np.array([])
        index = [i for i, name in enumerate(names) if name == "pitch" or name.startswith("q_")]
        quanta = [PITCH_QUANTUM if names[i] == "pitch" else JOINT_QUANTUM for i in index]
        return np.array(index), self.mismatch.quantisation * np.array(quanta)

    # ------------------------------------------------------------ the engine interface
    def state(self):
        q, dq, contact = self.inner.state()
        q, dq = self._sense(q, dq)
        return q, dq, contact

    def _sense(self, q, dq):
        """The sensor model: quantised angles, noisy rates (copies when changed)."""
        if self._angles.size:
            q = q.copy()
            q[self._angles] = np.round(q[self._angles] / self._quanta) * self._quanta
        if self._noise is not None:
            dq = dq.copy()
            dq[self._rates] += self._noise.normal(0.0, self.mismatch.velocity_noise, size=len(self._rates))
        return q, dq

    def advance(self, torque: np.ndarray) -> None:
        if self.link is not None:
            self.link.write(torque)         # driver -> network -> board, which steps the robot (actuate)
        else:
            self.actuate(torque)

    def actuate(self, torque: np.ndarray) -> None:
        """One tick of the robot with ``torque`` held at the actuators' input (delay line, lag)."""
        if self._delay_line is None and self._lag_factor is None:
            self.inner.advance(torque)
            return
        command = np.asarray(torque, dtype=float)
        for _ in range(self.inner.substeps):
            if self._delay_line is not None:
                if not self._delay_line:                        # the controller was running before t = 0
                    self._delay_line.extend([command] * self._delay_line.maxlen)
                self._delay_line.append(command)
                delayed = self._delay_line[0]
            else:
                delayed = command
            if self._lag_factor is not None:
                self.applied = delayed if self.applied is None else (
                    delayed + (self.applied - delayed) * self._lag_factor)
            else:
                self.applied = delayed
            self.inner.physics_step(self.applied)


def _rate_index(engine, size: int) -> list[int]:
    names = getattr(engine.sim, "coordinate_names", None)
    if names:
        return [i for i, name in enumerate(names) if name == "pitch" or name.startswith("q_")]
    return list(range(6, size))     # Atalante: everything but the floating base


def evaluate_gap(gait, mismatch: Mismatch | str | None = None, *, seed: int = 0, steps: int = 30,
                 terrain="flat", name: str | None = None, safety: bool = False,
                 controller_options: dict | None = None, max_time: float | None = None,
                 protocol: bool | None = None):
    """One closed-loop MuJoCo run of ``gait`` on a robot ``mismatch`` away from the model (see the module).

    ``protocol``: route state and commands through the driver protocol (:mod:`.network`); None: when the
    mismatch has loss or jitter. ``True`` with no mismatch is the demo's path with a perfect network. The
    driver's stale-state limit is the controller's ``stale_timeout`` when ``controller_options`` sets one
    (as the nodes pass theirs to the hardware), else the driver's default."""
    if isinstance(mismatch, str):
        mismatch = Mismatch.parse(mismatch)
    mismatch = mismatch or Mismatch()
    engines = []

    def wrapper(engine):
        engines.append(GapEngine(engine, mismatch, seed, protocol=protocol,
                                 state_timeout=(controller_options or {}).get("stale_timeout")))
        return engines[-1]

    result = evaluate_gait(gait, terrain=terrain, steps=steps, engine="mujoco", safety=safety, name=name,
                           controller_options=controller_options, max_time=max_time,
                           engine_wrapper=None if mismatch.is_zero and not protocol else wrapper)
    link = engines[0].link if engines else None
    result.network = None if link is None else link.diagnostics()     # what the driver stack counted
    return result


def network_summary(diagnostics: dict | None) -> dict | None:
    """The few counters of a protocol run worth keeping per run (study cache)."""
    if not diagnostics:
        return None
    driver, board = diagnostics["driver"], diagnostics["board"]
    states, commands = diagnostics["state_channel"], diagnostics["command_channel"]
    return {"states_sent": states["sent"], "states_lost": states["lost"], "states_delayed": states["delayed"],
            "commands_sent": commands["sent"], "commands_lost": commands["lost"],
            "driver_out_of_order": driver.get("dropped_out_of_order", 0),
            "board_out_of_order": board.get("dropped_out_of_order", 0),
            "driver_timeouts": driver.get("timeouts", 0), "watchdog_commands": driver.get("watchdog_commands", 0)}


# ---------------------------------------------------------------------- first-order measure
def return_map_slope(result, *, min_steps: int = 6) -> float | None:
    """The step-to-step slope ``a`` of the post-impact hip velocity, ``v_{k+1} = a v_k + b`` (least squares
    over the steps after the first, which starts from the planned state): an estimate, from the run itself,
    of the eigenvalue of the sampled-data closed loop's Poincare map along the zero dynamics, under the
    mismatch. None with fewer than ``min_steps`` steps or when the velocity does not vary (nothing excites it).
    """
    velocities = np.array([r.post_impact[1] for r in result.records[1:]], dtype=float)
    velocities = velocities[np.isfinite(velocities)]
    if velocities.size < min_steps or np.std(velocities) < 1e-5:
        return None
    x, y = velocities[:-1], velocities[1:]
    design = np.column_stack([x, np.ones_like(x)])
    slope = float(np.linalg.lstsq(design, y, rcond=None)[0][0])
    return slope if math.isfinite(slope) else None


def wilson_interval(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default); (0, 1) with no trials."""
    if trials <= 0:
        return 0.0, 1.0
    p = successes / trials
    denominator = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


# ---------------------------------------------------------------------- the study
# Each axis: its levels (units of the Mismatch field) and whether a seed changes the robot.
AXES = {
    "inertial": ((0.1, 0.3, 0.5, 0.7), True),
    "torque_scale": ((0.1, 0.3, 0.5, 0.7), True),
    "friction": ((2.0, 5.0, 10.0, 15.0), True),
    "delay": ((0.001, 0.002, 0.005, 0.01, 0.015, 0.02, 0.025, 0.03, 0.04), False),
    "lag": ((0.002, 0.005, 0.01, 0.02, 0.03, 0.04, 0.06), False),
    "quantisation": ((1.0, 10.0, 30.0, 100.0, 200.0, 300.0), False),
    "velocity_noise": ((0.1, 0.3, 0.5, 0.7), True),
    "combined": ((1.0, 2.0, 3.0, 4.0), True),
    # the network (network.py): the driver protocol with nothing lost (1 = on), then loss and jitter on it
    "protocol": ((1.0,), False),
    "loss": ((0.05, 0.1, 0.15, 0.2), True),
    "jitter": ((0.002, 0.004), True),       # 4 ms: the most that never makes the newest state 5 ms old
}
NETWORK_AXES = ("loss", "jitter")
MECHANICAL_AXES = ("inertial", "torque_scale", "friction", "velocity_noise", "combined")   # pooled "random" runs
# severity -> every axis at once (1-2: a plausible lab robot; 3-4: past most single-axis limits), the
# network included: with loss and jitter > 0 every combined run goes through the driver protocol
# (network.py). Network levels: 1 ms jitter each way is the demo's measured round trip (2.4 ms p99 on two
# shared cores); 4 ms is the most that never makes the newest state 5 ms old on its own.
COMBINED = {
    1.0: Mismatch(inertial=0.1, torque_scale=0.1, friction=1.0, delay=0.002, lag=0.005, quantisation=10,
                  velocity_noise=0.1, loss=0.01, jitter=0.001),
    2.0: Mismatch(inertial=0.2, torque_scale=0.2, friction=2.0, delay=0.005, lag=0.01, quantisation=30,
                  velocity_noise=0.2, loss=0.02, jitter=0.002),
    3.0: Mismatch(inertial=0.3, torque_scale=0.3, friction=5.0, delay=0.01, lag=0.02, quantisation=100,
                  velocity_noise=0.3, loss=0.05, jitter=0.003),
    4.0: Mismatch(inertial=0.5, torque_scale=0.5, friction=10.0, delay=0.015, lag=0.03, quantisation=200,
                  velocity_noise=0.5, loss=0.1, jitter=0.004),
}
# Levels of the random axes a lab robot plausibly sees (identified model within 30 %, a few N m of
# gearbox friction, low-noise velocity estimates) and those beyond; pooled per gait in the report.
PLAUSIBLE = {"inertial": (0.1, 0.3), "torque_scale": (0.1, 0.3), "friction": (2.0,), "velocity_noise": (0.1, 0.3),
             "combined": (1.0, 2.0)}
UNITS = {"inertial": "+- fraction", "torque_scale": "+- fraction", "friction": "max Coulomb [N m]",
         "delay": "[ms]", "lag": "time constant [ms]", "quantisation": "x hardware resolution",
         "velocity_noise": "sigma [rad/s]", "combined": "severity (table below)",
         "protocol": "0 direct, 1 driver protocol", "loss": "datagrams lost [%]", "jitter": "max delay [ms]"}
DISPLAY_SCALE = {"delay": 1e3, "lag": 1e3, "loss": 100.0, "jitter": 1e3}


def axis_mismatch(axis: str, level: float) -> Mismatch:
    if axis == "nominal":
        return Mismatch()
    if axis == "combined":
        if level and float(level) not in COMBINED:
            raise ValueError(f"unknown combined severity {level:g}; expected one of {sorted(COMBINED)}")
        return COMBINED[float(level)] if level else Mismatch()
    if axis == "protocol":
        return Mismatch()                   # the change is the path, not the robot: see axis_protocol
    if axis not in AXES:
        raise ValueError(f"unknown mismatch axis {axis!r}; expected one of {sorted(AXES)}")
    return replace(Mismatch(), **{axis: float(level)})


@dataclass
class GapConfig:
    gaits: tuple = ()                 # gait files
    axes: tuple = tuple(AXES)
    seeds: int = 20                   # seeds per (random axis, level); deterministic axes run seed 0 only
    steps: int = 30                   # step cap: a run survived when it walked this many steps
    terrain: str = "flat"
    workers: int = 1
    poincare: bool = True             # also the ideal loop's Poincare spectral radius (nominal model)
    command: str = ""
    levels: dict | None = None        # axis -> levels, replacing AXES' for those axes
    max_time: float | None = None     # time cap [s] instead of the step cap (survived: did not fail by then)
    stale_timeout: float | None = None   # the controller's (and driver's) stale-state limit [s]; None: defaults
    ray_address: str | None = None    # run the cells on this Ray cluster ("local": a private one)

    def axis_levels(self, axis: str) -> tuple:
        if self.levels and axis in self.levels:
            return tuple(float(v) for v in self.levels[axis])
        return AXES[axis][0]

    @property
    def controller_options(self) -> dict | None:
        return None if self.stale_timeout is None else {"stale_timeout": self.stale_timeout}


def axis_protocol(axis: str, level: float) -> bool | None:
    """Whether a study run goes through the driver protocol: the ``protocol`` axis at level 1 does with a
    perfect network; None (loss or jitter decide) otherwise."""
    return True if axis == "protocol" and level else None


def run_key(gait_file: str, axis: str, level: float, seed: int, config: GapConfig) -> str:
    """The cache key of one run: what decides its outcome (a combined run's key has the severity's spec,
    so that runs cached before the severities changed are not taken for the new ones)."""
    key = f"{Path(gait_file).name}|{axis}|{level:g}|{seed}|{config.steps}|{config.terrain}"
    if config.max_time is not None:
        key += f"|time {config.max_time:g}"
    if config.stale_timeout is not None:
        key += f"|stale {config.stale_timeout:g}"
    if axis == "combined":
        key += f"|{axis_mismatch(axis, level).spec}"
    return key


def _gap_job(gait_file, axis, level, seed, steps, terrain, max_time=None, stale_timeout=None) -> dict:
    from hzd_core.gait import Gait

    gait = Gait.load(gait_file)
    if max_time is not None:                 # time-capped (Atalante: 20 s), not step-capped
        steps = int(max_time / gait.step_duration) + 10
    result = evaluate_gap(gait, axis_mismatch(axis, level), seed=seed, steps=steps, terrain=terrain,
                          protocol=axis_protocol(axis, level), max_time=max_time,
                          controller_options=None if stale_timeout is None else {"stale_timeout": stale_timeout})
    slope = return_map_slope(result)
    walked = result.walked or (max_time is not None and bool(result.reached_time_cap))
    return {"gait": Path(gait_file).name, "axis": axis, "level": level, "seed": seed, "walked": walked,
            "steps": result.steps, "failure": None if walked else result.failure,
            "time_to_failure": None if result.time_to_failure is None else round(result.time_to_failure, 4),
            "torque_squared_per_step": result.summary()["torque_squared_per_step"],
            "slope": None if slope is None else round(slope, 5), "wall_time": round(result.wall_time, 3),
            **({"network": network_summary(result.network)} if result.network else {})}


def _poincare_job(gait_file) -> dict:
    from hzd_core.evaluation.poincare import StepFailed, poincare_analysis
    from hzd_core.gait import Gait

    started = time.perf_counter()
    try:
        summary = poincare_analysis(Gait.load(gait_file)).summary()
    except StepFailed as error:
        summary = {"error": str(error)}
    summary["wall_time"] = round(time.perf_counter() - started, 1)
    return summary


def _push_job(gait_file) -> dict:
    """The nominal robot's push recovery (the study's push: +0.3 m/s at step 5, 20 steps, MuJoCo)."""
    from hzd_core.gait import Gait

    result = evaluate_gait(Gait.load(gait_file), steps=20, engine="mujoco", perturbation="push:0.3@5", safety=False)
    return {"walked": result.walked, "convergence_factor": result.convergence_factor}


def plan_jobs(config: GapConfig) -> list[tuple[str, tuple]]:
    """(key, job arguments) of every run, seeds outermost (a partial study has every cell at fewer seeds)."""
    jobs = []
    for seed in range(config.seeds):
        for gait_file in config.gaits:
            if seed == 0:
                jobs.append((run_key(gait_file, "nominal", 0.0, 0, config), (gait_file, "nominal", 0.0, 0)))
            for axis in config.axes:
                levels, random = config.axis_levels(axis), AXES[axis][1]
                if seed > 0 and not random:
                    continue
                for level in levels:
                    jobs.append((run_key(gait_file, axis, level, seed, config), (gait_file, axis, level, seed)))
    return jobs


def _load_cache(path: Path) -> dict:
    cache = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            if line.strip():
                try:
                    record = json.loads(line)
                except json.JSONDecodeError:
                    continue                  # a line cut short by an interrupted run
                cache[record["key"]] = record
    return cache


def _run_all(config: GapConfig, cache_path: Path, log, progress: Progress) -> dict:
    """Every run of the study not yet in ``gap_runs.jsonl``, on the shared runner (:func:`.parallel.run_cells`:
    local processes or Ray); each run is appended to the file as it finishes, so a stopped study resumes."""
    from hzd_core.evaluation.parallel import run_cells

    cache = _load_cache(cache_path)
    todo = [(key, args) for key, args in plan_jobs(config) if key not in cache]
    where = f"Ray ({config.ray_address})" if config.ray_address else f"{config.workers} worker(s)"
    log(f"{len(cache)} runs cached, {len(todo)} to run on {where}")
    cells = [(key, dict(gait_file=a[0], axis=a[1], level=a[2], seed=a[3], steps=config.steps, terrain=config.terrain,
                        max_time=config.max_time, stale_timeout=config.stale_timeout)) for key, a in todo]
    progress.start("runs", len(cells))
    with cache_path.open("a") as handle:
        def report(key, record):
            record["key"] = key
            cache[key] = record
            handle.write(json.dumps(record) + "\n")
            handle.flush()

        run_cells(_gap_job, cells, report, workers=config.workers, ray_address=config.ray_address, progress=progress)
    return cache


def _selected(cache: dict, config: GapConfig) -> list[dict]:
    keys = {key for key, _ in plan_jobs(config)}
    return [record for key, record in cache.items() if key in keys]


def _label(gait) -> str:
    w = gait.weights
    return f"({w.get('w1', float('nan')):g}, {w.get('w2', float('nan')):g})"


def summarise(cache: dict, config: GapConfig, gaits: dict, measures: dict) -> dict:
    records = _selected(cache, config)
    out = {"config": asdict(config), "axes": {}, "gaits": []}
    for axis in config.axes:
        levels, random = config.axis_levels(axis), AXES[axis][1]
        out["axes"][axis] = {"levels": list(levels), "random": random, "unit": UNITS[axis]}
    out["combined"] = {f"{k:g}": asdict(v) for k, v in COMBINED.items()}
    for path, gait in gaits.items():
        name = Path(path).name
        mine = [r for r in records if r["gait"] == name]
        nominal = next((r for r in mine if r["axis"] == "nominal"), None)
        cells = {}
        for axis in config.axes:
            for level in config.axis_levels(axis):
                cell = [r for r in mine if r["axis"] == axis and r["level"] == level]
                if cell:
                    cells[f"{axis}/{level:g}"] = _cell(cell, config.steps)
        random_runs = [r for r in mine if r["axis"] in MECHANICAL_AXES]
        network_runs = [r for r in mine if r["axis"] in NETWORK_AXES]
        protocol_run = next((r for r in mine if r["axis"] == "protocol"), None)
        combined = [r for r in mine if r["axis"] == "combined"]
        plausible = [r for r in random_runs if r["level"] in PLAUSIBLE.get(r["axis"], ())]
        beyond = [r for r in random_runs if r["level"] not in PLAUSIBLE.get(r["axis"], ())]
        slopes = [r["slope"] for r in mine if r["slope"] is not None
                  and r["axis"] not in ("nominal", "protocol", *NETWORK_AXES)]
        entry = measures.get(name, {})
        out["gaits"].append({
            "file": name, "label": _label(gait), "w1": gait.weights.get("w1"), "w2": gait.weights.get("w2"),
            "saltation_norm": gait.metrics.get("saltation_norm"), "max_torque": gait.metrics.get("max_torque"),
            "step_duration": gait.step_duration,
            "nominal": nominal, "cells": cells,
            "overall_random": _cell(random_runs, config.steps) if random_runs else None,
            "network_all": _cell(network_runs, config.steps) if network_runs else None,
            "protocol_lossless": protocol_run,
            "combined_all": _cell(combined, config.steps) if combined else None,
            "plausible": _cell(plausible, config.steps) if plausible else None,
            "beyond": _cell(beyond, config.steps) if beyond else None,
            "max_delay_walked_ms": _threshold(mine, "delay", 1e3),
            "max_lag_walked_ms": _threshold(mine, "lag", 1e3),
            "max_quantisation_walked": _threshold(mine, "quantisation", 1.0),
            "nominal_slope": nominal and nominal["slope"],
            "median_slope_under_mismatch": float(np.median(slopes)) if slopes else None,
            "poincare_rho_ideal": (entry.get("poincare") or {}).get("spectral_radius"),
            "push_convergence_factor": (entry.get("push") or {}).get("convergence_factor"),
        })
    out["prediction"] = prediction(out["gaits"])
    return out


def _cell(runs: list[dict], cap: int) -> dict:
    walked = sum(bool(r["walked"]) for r in runs)
    low, high = wilson_interval(walked, len(runs))
    steps = np.array([r["steps"] for r in runs], dtype=float)
    slopes = [r["slope"] for r in runs if r["slope"] is not None]
    return {"n": len(runs), "walked": walked, "survival": walked / len(runs), "wilson_low": round(low, 3),
            "wilson_high": round(high, 3), "mean_steps": round(float(steps.mean()), 2),
            "steps_standard_error": round(float(steps.std(ddof=1) / math.sqrt(len(steps))), 2) if len(steps) > 1
            else None, "median_slope": round(float(np.median(slopes)), 4) if slopes else None,
            "failures": sorted({_reason(r["failure"]) for r in runs if r["failure"]}),
            "failure_counts": _counts(_reason(r["failure"]) for r in runs if r["failure"])}


def _counts(kinds) -> dict:
    counts = {}
    for kind in kinds:
        counts[kind] = counts.get(kind, 0) + 1
    return dict(sorted(counts.items()))


def _reason(text: str) -> str:
    """A failure's kind without its numbers (for grouping)."""
    kinds = (("fell: hip", "fell (hip low)"), ("fell: torso", "fell (torso pitch)"),
             ("controller damping: stale state", "stale state (controller damps)"),
             ("no footstrike", "stopped walking"), ("time cap", "time cap"))
    for prefix, kind in kinds:
        if text.startswith(prefix):
            return kind
    return text.split(":")[0]


def _threshold(runs, axis, scale) -> float | None:
    """The largest level of a deterministic axis below which every level walked (None if even the smallest fell)."""
    levels = sorted({r["level"] for r in runs if r["axis"] == axis})
    best = None
    for level in levels:
        if all(r["walked"] for r in runs if r["axis"] == axis and r["level"] == level):
            best = level * scale
        else:
            break
    return None if best is None else round(best, 6)


def _spearman(x, y) -> float | None:
    pairs = [(a, b) for a, b in zip(x, y, strict=True) if a is not None and b is not None]
    if len(pairs) < 3:
        return None
    a, b = (np.argsort(np.argsort(np.array(v, dtype=float))).astype(float) for v in zip(*pairs, strict=True))
    if a.std() == 0 or b.std() == 0:
        return None
    return round(float(np.corrcoef(a, b)[0, 1]), 3)


PREDICTORS = ("saltation_norm", "poincare_rho_ideal", "push_convergence_factor", "median_slope_under_mismatch")
OUTCOMES = ("survival_combined", "survival_all_random", "max_delay_walked_ms", "max_lag_walked_ms",
            "survival_network")


def outcomes(g: dict) -> dict:
    """Per gait: survival over every combined-mismatch run, over every random-axis run, and the thresholds."""
    return {"survival_combined": (g.get("combined_all") or {}).get("survival"),
            "survival_all_random": (g.get("overall_random") or {}).get("survival"),
            "max_delay_walked_ms": g.get("max_delay_walked_ms"), "max_lag_walked_ms": g.get("max_lag_walked_ms"),
            "survival_network": (g.get("network_all") or {}).get("survival")}


def prediction(gaits: list[dict]) -> dict:
    """Spearman rank correlation, across the gaits, of each first-order measure with each outcome; and across
    (gait, random-axis cell) of the cell's median fitted slope with the cell's survival."""
    result = {}
    for measure in PREDICTORS:
        values = [g.get(measure) for g in gaits]
        result[measure] = {outcome: _spearman(values, [outcomes(g)[outcome] for g in gaits]) for outcome in OUTCOMES}
    cell_slopes, cell_survival = [], []
    for g in gaits:
        for key, cell in g["cells"].items():
            if key.split("/")[0] in MECHANICAL_AXES and cell["median_slope"] is not None:
                cell_slopes.append(cell["median_slope"])
                cell_survival.append(cell["survival"])
    result["cell_median_slope_vs_cell_survival"] = {"spearman": _spearman(cell_slopes, cell_survival),
                                                    "cells": len(cell_slopes)}
    return result


# ---------------------------------------------------------------------- figures and report
def write_figures(out_dir: Path, report: dict) -> None:
    from hzd_core.evaluation.figures import COLORS, _pyplot

    plt = _pyplot()
    axes = list(report["axes"])
    for quantity, filename, ylabel in (("survival", "gap_survival.png", "survival (walked the cap)"),
                                       ("mean_steps", "gap_steps.png", "mean steps before failure")):
        columns = 4
        rows = math.ceil(len(axes) / columns)
        figure, grid = plt.subplots(rows, columns, figsize=(13, 3.1 * rows), squeeze=False)
        for panel, axis_name in zip(grid.flat, axes, strict=False):
            scale = DISPLAY_SCALE.get(axis_name, 1.0)
            count = len(report["gaits"])
            span = max(report["axes"][axis_name]["levels"]) * scale
            for i, (color, g) in enumerate(zip(COLORS, report["gaits"], strict=False)):
                xs, ys, lows, highs = [0.0], [], [], []
                nominal = g["nominal"]
                if nominal is None:
                    continue
                ys.append(float(nominal["walked"]) if quantity == "survival" else nominal["steps"])
                lows.append(ys[0])
                highs.append(ys[0])
                for level in report["axes"][axis_name]["levels"]:
                    cell = g["cells"].get(f"{axis_name}/{level:g}")
                    if cell is None:
                        continue
                    xs.append(level * scale)
                    if quantity == "survival":
                        ys.append(cell["survival"])
                        lows.append(cell["wilson_low"])
                        highs.append(cell["wilson_high"])
                    else:
                        error = cell["steps_standard_error"] or 0.0
                        ys.append(cell["mean_steps"])
                        lows.append(cell["mean_steps"] - error)
                        highs.append(cell["mean_steps"] + error)
                # small per-gait offsets so that coinciding lines stay visible
                shift = i - (count - 1) / 2
                ys = np.array(ys)
                errors = np.clip([ys - np.array(lows), np.array(highs) - ys], 0.0, None)
                ys = ys + (0.012 if quantity == "survival" else 0.25) * shift
                if axis_name == "quantisation":
                    xs = np.array(xs) * (1.0 + 0.02 * shift)
                else:
                    xs = np.array(xs) + 0.012 * shift * span
                if report["axes"][axis_name]["random"]:
                    panel.errorbar(xs, ys, yerr=errors, fmt="o-", color=color, lw=1.4, ms=3.5, capsize=2,
                                   elinewidth=0.8, alpha=0.9, label=g["label"])
                else:
                    panel.plot(xs, ys, "o-", color=color, lw=1.4, ms=3.5, label=g["label"])
            if axis_name == "loss" and quantity == "survival":      # what the stale-state latch alone allows
                from hzd_core.evaluation.network import TICK, latch_survival

                losses = np.linspace(0.0, max(report["axes"]["loss"]["levels"]), 41)
                for i, (color, g) in enumerate(zip(COLORS, report["gaits"], strict=False)):
                    ticks = int(round(report["config"]["steps"] * g["step_duration"] / TICK))
                    panel.plot(losses * scale, [latch_survival(p, ticks) for p in losses], ":", color=color, lw=1.0,
                               label="latch alone" if i == 0 else None)
            seeds = report["config"]["seeds"] if report["axes"][axis_name]["random"] else 1
            panel.set_title(f"{axis_name} ({seeds} seed{'s' if seeds > 1 else ''}/level)", fontsize=9)
            panel.set_xlabel(UNITS[axis_name] if axis_name not in DISPLAY_SCALE else UNITS[axis_name], fontsize=8)
            panel.set_ylabel(ylabel, fontsize=8)
            if axis_name == "quantisation":
                panel.set_xscale("symlog", linthresh=1.0)
            if quantity == "survival":
                panel.set_ylim(-0.05, 1.05)
            panel.grid(alpha=0.3)
        for panel in list(grid.flat)[len(axes):]:
            panel.axis("off")
        grid.flat[0].legend(fontsize=7, title="(w1, w2)", title_fontsize=7)
        band = "Wilson 95 % intervals" if quantity == "survival" else "+-1 standard error"
        figure.suptitle(f"AMBER-3M in MuJoCo across the reality gap: {ylabel}, cap {report['config']['steps']} "
                        f"steps ({band}; level 0 = the nominal robot)", fontsize=10)
        figure.tight_layout()
        figure.savefig(out_dir / filename, dpi=72)
        plt.close(figure)

    figure, panels = plt.subplots(1, 4, figsize=(13, 3.2))
    labels = {"saltation_norm": r"planned $\|S_e\|_2$", "poincare_rho_ideal": r"Poincare $\rho$ (ideal loop, nominal)",
              "push_convergence_factor": "push convergence factor (MuJoCo)",
              "median_slope_under_mismatch": "fitted step-to-step slope under mismatch"}
    # the mechanical axes' pooled survival; a study of the network axes alone: theirs
    mechanical = any(g.get("overall_random") for g in report["gaits"])
    outcome = "survival_all_random" if mechanical else "survival_network"
    for panel, measure in zip(panels, PREDICTORS, strict=True):
        for color, g in zip(COLORS, report["gaits"], strict=False):
            y = outcomes(g)[outcome]
            if g.get(measure) is None or y is None:
                continue
            panel.scatter(g[measure], y, color=color, s=30)
            panel.annotate(g["label"], (g[measure], y), fontsize=7)
        if measure == "saltation_norm":
            panel.set_xscale("log")
        rho = report["prediction"][measure][outcome]
        panel.set_title(f"Spearman {rho if rho is not None else '-'}", fontsize=9)
        panel.set_xlabel(labels[measure], fontsize=8)
        panel.set_ylabel("survival, all random-axis runs" if mechanical else "survival, loss + jitter runs", fontsize=8)
        panel.grid(alpha=0.3)
    figure.suptitle("Which first-order measure predicts survival across the gap?", fontsize=10)
    figure.tight_layout()
    figure.savefig(out_dir / "gap_predictors.png", dpi=72)
    plt.close(figure)


def _latch_lines(report: dict) -> list[str]:
    """Loss: measured survival against what the controller's stale-state latch alone allows (network.py)."""
    if "loss" not in report["axes"]:
        return []
    from hzd_core.evaluation.network import TICK, latch_survival

    levels = report["axes"]["loss"]["levels"]
    steps = report["config"]["steps"]
    lines = ["**loss against the stale-state latch alone**: survival if the only failure were 5 STATE datagrams "
             f"lost in a row (5 ms stale limit) over {steps} nominal step durations, exact; failures by kind "
             "(stale: the controller latched damping; fell: the robot fell first).", "",
             "| gait | " + " | ".join(f"{100 * v:g} %: measured / latch alone (stale, fell)" for v in levels) + " |",
             "|---|" + "---|" * len(levels)]
    for g in report["gaits"]:
        ticks = int(round(steps * g["step_duration"] / TICK))
        cells = []
        for level in levels:
            cell = g["cells"].get(f"loss/{level:g}")
            if cell is None:
                cells.append("-")
                continue
            kinds = cell.get("failure_counts", {})
            cells.append(f"{cell['survival']:.2f} / {latch_survival(level, ticks):.2f} "
                         f"({kinds.get('stale state (controller damps)', 0)}, "
                         f"{sum(v for k, v in kinds.items() if k.startswith('fell'))})")
        lines.append(f"| {g['label']} | " + " | ".join(cells) + " |")
    return lines + [""]


def markdown(report: dict) -> str:
    config = report["config"]
    gaits = report["gaits"]
    lines = ["# AMBER-3M across the reality gap (MuJoCo)", "", "Generated by (from the repository root):", "",
             "```", config["command"] or "hzd-evaluate gap", "```", "",
             f"Machine: {report['machine']}. Wall time of this invocation: {report['timing']['study_wall_s']} s "
             f"({config['workers']} worker(s); runs cached in `gap_runs.jsonl` are not rerun); the simulated runs, "
             f"summed over the invocations that made them: {report['timing']['simulated_run_wall_s']} s.", "",
             f"Each run: the gait in MuJoCo on {config['terrain']} ground through `HzdController` (node defaults, "
             f"1 kHz sample-and-hold, safety clamps off), at most {config['steps']} steps; it *survived* when it "
             f"walked all {config['steps']}. Random axes: {config['seeds']} seeds per level (seed = one robot; "
             "the same seed at a larger level is the same robot further off); deterministic axes (delay, lag, "
             "quantisation): one run per level. Survival with Wilson 95 % intervals.", "",
             "## Survival per axis and level", ""]
    for axis, info in report["axes"].items():
        header = "| gait | nominal | " + " | ".join(
            f"{level * DISPLAY_SCALE.get(axis, 1.0):g}" for level in info["levels"]) + " |"
        lines += [f"**{axis}** ({info['unit']}{'' if info['random'] else ', deterministic'})", "", header,
                  "|---|---|" + "---|" * len(info["levels"])]
        for g in gaits:
            nominal = g["nominal"]
            cells = []
            for level in info["levels"]:
                cell = g["cells"].get(f"{axis}/{level:g}")
                if cell is None:
                    cells.append("-")
                elif info["random"]:
                    cells.append(f"{cell['walked']}/{cell['n']} [{cell['wilson_low']:.2f}, {cell['wilson_high']:.2f}]"
                                 f" ({cell['mean_steps']:g} st)")
                else:
                    cells.append("walked" if cell["walked"] else f"**fell** {cell['mean_steps']:g} st")
            nominal_text = "-" if nominal is None else ("walked" if nominal["walked"] else f"fell {nominal['steps']}")
            lines.append(f"| {g['label']} | {nominal_text} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += _latch_lines(report)
    lines += ["Combined severities (every axis at once):", "", "| severity | " + " | ".join(
        f.name for f in fields(Mismatch)) + " |", "|---|" + "---|" * len(fields(Mismatch))]
    for severity, values in report["combined"].items():
        lines.append(f"| {severity} | " + " | ".join(f"{v:g}" for v in values.values()) + " |")
    if any(g.get("network_all") for g in gaits):
        lines += ["", "## Network (loss and jitter) pooled per gait", "",
                  "| gait | through the protocol, nothing lost | loss + jitter: walked / runs | survival [Wilson 95 %] "
                  "| mean steps | failures |", "|---|---|---|---|---|---|"]
        for g in gaits:
            cell, lossless = g.get("network_all") or {}, g.get("protocol_lossless")
            lossless_text = "-" if lossless is None else (
                "walked" if lossless["walked"] else f"fell {lossless['steps']}")
            lines.append(f"| {g['label']} | {lossless_text} | {cell.get('walked', '-')}/{cell.get('n', '-')} | "
                         f"{_f(cell.get('survival'), 3)} [{_f(cell.get('wilson_low'), 3)}, "
                         f"{_f(cell.get('wilson_high'), 3)}] | {_f(cell.get('mean_steps'), 4)} | "
                         f"{cell.get('failure_counts') or 'none'} |")
    pooled = [g for g in gaits if g.get("overall_random")]      # none in a study of the network axes alone
    if pooled:
        lines += ["", "## Pooled per gait: plausible mismatch and beyond", "",
                  "Random-axis runs pooled per gait; plausible levels: " + ", ".join(
                      f"{axis} {'/'.join(f'{v:g}' for v in levels)}" for axis, levels in PLAUSIBLE.items())
                  + "; beyond: the other levels.", "",
                  "| gait | plausible: walked / runs | survival [Wilson 95 %] | mean steps | beyond: walked / runs "
                  "| survival [Wilson 95 %] | mean steps |", "|---|---|---|---|---|---|---|"]
    for g in pooled:
        row = [g["label"]]
        for part in ("plausible", "beyond"):
            cell = g.get(part) or {}
            interval = f"[{_f(cell.get('wilson_low'), 3)}, {_f(cell.get('wilson_high'), 3)}]"
            row += [f"{cell.get('walked', '-')}/{cell.get('n', '-')}", f"{_f(cell.get('survival'), 3)} {interval}",
                    _f(cell.get("mean_steps"), 4)]
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "## First-order measures against survival", "",
              "| gait | `||S_e||_2` | peak planned torque [N m] | Poincare rho, ideal loop (nominal) | push "
              "convergence factor (MuJoCo, nominal) | fitted slope, nominal run | median fitted slope under mismatch "
              "| survival, all combined runs | survival, all random-axis runs | largest delay / lag walked [ms] "
              "| largest quantisation walked |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for g in gaits:
        combined = g.get("combined_all") or {}
        overall = g["overall_random"] or {}
        lines.append(
            f"| {g['label']} | {_f(g['saltation_norm'])} | {_f(g['max_torque'])} | {_f(g['poincare_rho_ideal'])} | "
            f"{_f(g['push_convergence_factor'])} | {_f(g['nominal_slope'])} | "
            f"{_f(g['median_slope_under_mismatch'])} | {_f(combined.get('survival'), 2)} "
            f"({combined.get('walked', '-')}/{combined.get('n', '-')}) | "
            f"{_f(overall.get('survival'), 3)} ({overall.get('walked', '-')}/{overall.get('n', '-')}) | "
            f"{_f(g['max_delay_walked_ms'])} / {_f(g['max_lag_walked_ms'])} | {_f(g['max_quantisation_walked'])} |")
    lines += ["", "Spearman rank correlations across the gaits (few gaits: a sign, not a test):", ""]
    for measure, values in report["prediction"].items():
        lines.append(f"- {measure}: {values}")
    lines += ["", "fitted slope: least-squares `a` of `v_{k+1} = a v_k + b` over a run's post-impact hip velocities "
              "(steps 1..end): the sampled-data closed loop's step-to-step eigenvalue along the zero dynamics, "
              "estimated from the run itself (|a| < 1 contracts).", "",
              "## Failures", ""]
    for g in gaits:
        kinds = sorted({kind for cell in g["cells"].values() for kind in cell["failures"]})
        lines.append(f"- {g['label']}: {', '.join(kinds) or 'none'}")
    lines += ["", "## Figures", "", "![survival](gap_survival.png)", "", "![steps](gap_steps.png)", "",
              "![predictors](gap_predictors.png)", "", "Every number is in `gap.json`; every run in `gap_runs.jsonl`."]
    return "\n".join(lines) + "\n"
