"""Human subjects inside the exoskeleton, scaled with Winter's anthropometric tables.

A subject is described by height, body mass and (optionally measured) thigh and shank
lengths, as in the paper. The other segment sizes come from Winter (Biomechanics and Motor
Control of Human Movement, 2009, table 4.1; numbers copied in shared/reference/robots.md):

    segment  mass/M  COM from proximal end/L  radius of gyration about COM/L
    thigh    0.100   0.433                    0.323
    shank    0.0465  0.433                    0.302
    foot     0.0145  0.50                     0.475
    HAT      0.678   0.626                    0.496   (head + arms + trunk, incl. pelvis)

Segment endpoints as fractions of the height H: hip 0.530, knee 0.285, ankle 0.039,
shoulder 0.818 (so thigh 0.245 H and shank 0.246 H when not measured); foot length 0.152 H.

``segments(subject)`` returns one mass, COM and inertia per human segment; the exoskeleton
model attaches them rigidly to its own segments (thigh -> thigh, shank -> shank,
foot -> foot, HAT -> pelvis): the human is passive and moves with the exoskeleton.
``subject=None`` everywhere means the empty exoskeleton.

Choices the table does not settle (each used in one place below):
  * HAT's "proximal end" is the hip (greater trochanter), its distal end the shoulder
    (glenohumeral joint): its COM lies 0.626 of the hip-to-shoulder length above the hip.
  * Winter gives one radius of gyration per segment; it is used for both axes across the
    segment. About the segment's long axis the inertia is LONG_AXIS_INERTIA_FRACTION of that
    (ASSUMPTION, roughly a cylinder of the segment's girth).
  * the human joints are aligned with the exoskeleton's: segment axes coincide; the foot
    COM lies half way from the ankle to the metatarsal heads, i.e. a quarter of the foot
    length ahead of the ankle and half the ankle height below it.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

# Winter table 4.1: (mass fraction, COM fraction from the proximal end, radius of gyration fraction)
WINTER_SEGMENTS = {
    "thigh": (0.100, 0.433, 0.323),
    "shank": (0.0465, 0.433, 0.302),
    "foot": (0.0145, 0.50, 0.475),
    "hat": (0.678, 0.626, 0.496),
}
# Segment endpoints as fractions of the body height.
HIP_HEIGHT = 0.530
KNEE_HEIGHT = 0.285
ANKLE_HEIGHT = 0.039
SHOULDER_HEIGHT = 0.818
FOOT_LENGTH = 0.152
THIGH_FRACTION = HIP_HEIGHT - KNEE_HEIGHT      # 0.245
SHANK_FRACTION = KNEE_HEIGHT - ANKLE_HEIGHT    # 0.246
HAT_FRACTION = SHOULDER_HEIGHT - HIP_HEIGHT    # 0.288

# ASSUMPTION: inertia about a segment's long axis, as a fraction of the inertia across it.
LONG_AXIS_INERTIA_FRACTION = {"thigh": 0.20, "shank": 0.15, "foot": 0.25, "hat": 0.35}

# The exoskeleton's fit range (robots.md: users 1.50-1.90 m). ASSUMPTION: body mass 40-100 kg,
# measured segment lengths within 15 % of Winter's proportion of the height.
HEIGHT_RANGE = (1.50, 1.90)
MASS_RANGE = (40.0, 100.0)
LENGTH_TOLERANCE = 0.15
# Random subjects: body-mass index uniform in this range (ASSUMPTION: normal to overweight adults).
BMI_RANGE = (19.0, 28.0)
LENGTH_SPREAD = 0.03     # relative standard deviation of the thigh/shank length around Winter's


@dataclass(frozen=True)
class HumanSubject:
    """A user of the exoskeleton. Lengths in m, mass in kg; lengths default to Winter's proportions."""

    height: float
    mass: float
    thigh_length: float | None = None
    shank_length: float | None = None

    def __post_init__(self):
        _check_range("height", self.height, HEIGHT_RANGE, "m (the exoskeleton's fit range)")
        _check_range("mass", self.mass, MASS_RANGE, "kg")
        for name, fraction in (("thigh_length", THIGH_FRACTION), ("shank_length", SHANK_FRACTION)):
            value = getattr(self, name)
            if value is None:
                object.__setattr__(self, name, fraction * self.height)
                continue
            expected = fraction * self.height
            low, high = expected * (1 - LENGTH_TOLERANCE), expected * (1 + LENGTH_TOLERANCE)
            _check_range(name, value, (low, high), f"m (within {LENGTH_TOLERANCE:.0%} of {fraction} x height)")

    # ---------------------------------------------------------------- the one way to read a wearer
    FIELDS = ("height", "mass", "thigh_length", "shank_length")

    @classmethod
    def from_mapping(cls, values: dict | None) -> HumanSubject | None:
        """A wearer from ``{"height", "mass"[, "thigh_length", "shank_length"]}`` (a request, a gait file);
        None for None. ValueError names what is wrong."""
        if values is None:
            return None
        if not isinstance(values, dict):
            raise ValueError(f"subject must be a mapping with {', '.join(cls.FIELDS)}, got {values!r}")
        unknown = sorted(set(values) - set(cls.FIELDS))
        missing = [key for key in ("height", "mass") if values.get(key) is None]
        if unknown or missing:
            raise ValueError(f"subject: unknown keys {unknown}, missing {missing} (keys: {', '.join(cls.FIELDS)})")
        given = {key: values[key] for key in cls.FIELDS if values.get(key) is not None}
        for key, value in given.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"subject {key} must be a finite number, got {value!r}")
        return cls(**{key: float(value) for key, value in given.items()})

    @classmethod
    def from_text(cls, text: str | None) -> HumanSubject | None:
        """A wearer from "HEIGHT,MASS[,THIGH,SHANK]" (m, kg: command lines, parameters); None for None or ""."""
        if not text:
            return None
        try:
            values = [float(part) for part in text.split(",")]
        except ValueError:
            raise ValueError(f"a subject is HEIGHT,MASS[,THIGH,SHANK] in m and kg, got {text!r}") from None
        if len(values) not in (2, 4):
            raise ValueError(f"a subject is HEIGHT,MASS[,THIGH,SHANK], got {len(values)} numbers in {text!r}")
        return cls.from_mapping(dict(zip(cls.FIELDS, values, strict=False)))      # two or four numbers

    def as_mapping(self) -> dict:
        return {key: float(getattr(self, key)) for key in self.FIELDS}

    @property
    def ankle_height(self) -> float:
        return ANKLE_HEIGHT * self.height

    @property
    def foot_length(self) -> float:
        return FOOT_LENGTH * self.height

    @property
    def trunk_length(self) -> float:
        """Hip to shoulder: the HAT segment's length."""
        return HAT_FRACTION * self.height


@dataclass(frozen=True)
class HumanSegment:
    """One rigid human segment, expressed in the exoskeleton segment it is strapped to.

    ``com`` is in that segment's frame (at its proximal joint, axes as the exoskeleton's with
    all joints zero: x forward, y left, z up); ``inertia`` is the 3x3 inertia about the COM.
    """

    name: str
    attached_to: str   # exoskeleton segment: pelvis, thigh, shank or foot
    mass: float
    length: float
    com: np.ndarray
    inertia: np.ndarray


def segments(subject: HumanSubject | None) -> dict[str, HumanSegment]:
    """Per human segment (hat, thigh, shank, foot; one leg, legs are identical): mass, COM, inertia.

    Returns an empty dict for the empty exoskeleton (``subject=None``).
    """
    if subject is None:
        return {}
    lengths = {
        "thigh": subject.thigh_length,
        "shank": subject.shank_length,
        "foot": subject.foot_length,
        "hat": subject.trunk_length,
    }
    result = {}
    for name, (mass_fraction, com_fraction, gyration_fraction) in WINTER_SEGMENTS.items():
        length = lengths[name]
        mass = mass_fraction * subject.mass
        across = mass * (gyration_fraction * length) ** 2
        along = LONG_AXIS_INERTIA_FRACTION[name] * across
        com_distance = com_fraction * length
        if name == "hat":          # above the hip, long axis vertical
            attached_to, com, inertia = "pelvis", (0.0, 0.0, com_distance), (across, across, along)
        elif name == "foot":       # long axis forward; COM_fraction 0.5: half way ankle -> metatarsals
            attached_to = "foot"
            com = (0.25 * length, 0.0, -0.5 * subject.ankle_height)
            inertia = (along, across, across)
        else:                      # thigh / shank: below the proximal joint, long axis vertical
            attached_to, com, inertia = name, (0.0, 0.0, -com_distance), (across, across, along)
        result[name] = HumanSegment(
            name=name, attached_to=attached_to, mass=mass, length=length,
            com=np.array(com, dtype=float), inertia=np.diag(inertia).astype(float),
        )
    return result


def total_mass(subject: HumanSubject | None) -> float:
    """Mass of the modelled human: HAT + 2 legs (= the body mass: Winter's fractions add up to 1)."""
    parts = segments(subject)
    if not parts:
        return 0.0
    return parts["hat"].mass + 2 * sum(parts[name].mass for name in ("thigh", "shank", "foot"))


def random_subjects(count: int, seed: int) -> list[HumanSubject]:
    """``count`` reproducible random subjects within the fit range (same seed, same subjects)."""
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    rng = np.random.default_rng(seed)
    subjects = []
    for _ in range(count):
        height = float(rng.uniform(*HEIGHT_RANGE))
        bmi = float(rng.uniform(*BMI_RANGE))
        mass = float(np.clip(bmi * height**2, *MASS_RANGE))
        thigh, shank = (
            fraction * height * float(np.clip(1 + LENGTH_SPREAD * rng.standard_normal(), 0.92, 1.08))
            for fraction in (THIGH_FRACTION, SHANK_FRACTION)
        )
        subjects.append(HumanSubject(height=height, mass=mass, thigh_length=thigh, shank_length=shank))
    return subjects


def _check_range(name: str, value, bounds: tuple[float, float], unit: str) -> None:
    low, high = bounds
    if not isinstance(value, numbers.Real) or isinstance(value, bool) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if not low <= value <= high:
        raise ValueError(f"{name} = {value:.4g} is outside {low:.4g}..{high:.4g} {unit}")
