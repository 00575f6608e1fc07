"""Human subjects scaled with Winter's tables, checked against values computed by hand."""

import numpy as np
import pytest

from hzd_core import human
from hzd_core.human import HumanSubject, random_subjects, segments

# Subject 1.80 m, 80 kg, lengths from Winter's proportions (thigh 0.245 H, shank 0.246 H,
# foot 0.152 H, HAT = hip 0.530 H .. shoulder 0.818 H = 0.288 H). Worked by hand:
#   thigh  L = 0.245 * 1.80 = 0.441    m = 0.100 * 80 = 8.0    COM 0.433 L = 0.190953
#          I = 8.0 * (0.323 * 0.441)^2 = 8.0 * 0.142443^2 = 0.162320066
#   shank  L = 0.246 * 1.80 = 0.4428   m = 0.0465 * 80 = 3.72  COM 0.433 L = 0.1917324
#          I = 3.72 * (0.302 * 0.4428)^2 = 3.72 * 0.1337256^2 = 0.066523034
#   foot   L = 0.152 * 1.80 = 0.2736   m = 0.0145 * 80 = 1.16
#          I = 1.16 * (0.475 * 0.2736)^2 = 1.16 * 0.12996^2 = 0.019591938
#   HAT    L = 0.288 * 1.80 = 0.5184   m = 0.678 * 80 = 54.24  COM 0.626 L = 0.3245184 (above the hip)
#          I = 54.24 * (0.496 * 0.5184)^2 = 54.24 * 0.2571264^2 = 3.586022578
WINTER_180_80 = {
    # name: (length, mass, COM distance from the proximal joint, inertia across the segment)
    "thigh": (0.441, 8.0, 0.190953, 0.162320066),
    "shank": (0.4428, 3.72, 0.1917324, 0.066523034),
    "foot": (0.2736, 1.16, None, 0.019591938),
    "hat": (0.5184, 54.24, 0.3245184, 3.586022578),
}


@pytest.mark.parametrize("name", sorted(WINTER_180_80))
def test_segments_match_hand_computed_winter_values(name):
    length, mass, com_distance, inertia_across = WINTER_180_80[name]
    segment = segments(HumanSubject(height=1.80, mass=80.0))[name]
    assert segment.length == pytest.approx(length, rel=1e-9)
    assert segment.mass == pytest.approx(mass, rel=1e-9)
    across_axes = {"thigh": (0, 1), "shank": (0, 1), "hat": (0, 1), "foot": (1, 2)}[name]
    for axis in across_axes:
        assert segment.inertia[axis, axis] == pytest.approx(inertia_across, rel=1e-8)
    if name in ("thigh", "shank"):
        np.testing.assert_allclose(segment.com, [0.0, 0.0, -com_distance], atol=1e-12)
    if name == "hat":
        np.testing.assert_allclose(segment.com, [0.0, 0.0, com_distance], atol=1e-12)


def test_foot_com_lies_ahead_of_and_below_the_ankle():
    foot = segments(HumanSubject(height=1.80, mass=80.0))["foot"]
    # a quarter of the foot length ahead (0.2736 / 4), half the ankle height (0.039 * 1.80 / 2) below
    np.testing.assert_allclose(foot.com, [0.0684, 0.0, -0.0351], atol=1e-12)


def test_measured_lengths_are_used_instead_of_the_proportions():
    # 1.70 m, 65 kg, thigh 0.40 m, shank 0.43 m:
    #   thigh m = 6.5, COM 0.433 * 0.40 = 0.1732, I = 6.5 * (0.323 * 0.40)^2 = 6.5 * 0.1292^2 = 0.10850216
    #   shank m = 0.0465 * 65 = 3.0225, COM 0.433 * 0.43 = 0.18619, I = 3.0225 * (0.302 * 0.43)^2 = 0.050970290
    parts = segments(HumanSubject(height=1.70, mass=65.0, thigh_length=0.40, shank_length=0.43))
    assert parts["thigh"].mass == pytest.approx(6.5)
    assert parts["thigh"].com[2] == pytest.approx(-0.1732)
    assert parts["thigh"].inertia[0, 0] == pytest.approx(0.10850216, rel=1e-8)
    assert parts["shank"].mass == pytest.approx(3.0225)
    assert parts["shank"].com[2] == pytest.approx(-0.18619)
    assert parts["shank"].inertia[1, 1] == pytest.approx(0.050970290, rel=1e-7)


def test_segment_masses_add_up_to_the_body_mass():
    # Winter: 0.678 + 2 * (0.100 + 0.0465 + 0.0145) = 1.0
    assert human.total_mass(HumanSubject(height=1.62, mass=58.0)) == pytest.approx(58.0, rel=1e-12)


def test_empty_exoskeleton_has_no_human_segments():
    assert segments(None) == {}
    assert human.total_mass(None) == 0.0


@pytest.mark.parametrize("arguments, message", [
    ({"height": 1.45, "mass": 60.0}, "height"),
    ({"height": 1.95, "mass": 80.0}, "height"),
    ({"height": 1.75, "mass": 30.0}, "mass"),
    ({"height": 1.75, "mass": 150.0}, "mass"),
    ({"height": float("nan"), "mass": 70.0}, "height"),
    ({"height": "1.75", "mass": 70.0}, "height"),
    ({"height": 1.75, "mass": 70.0, "thigh_length": 0.60}, "thigh_length"),
    ({"height": 1.75, "mass": 70.0, "shank_length": 0.20}, "shank_length"),
])
def test_implausible_subjects_are_refused_with_the_offending_field(arguments, message):
    with pytest.raises(ValueError, match=message):
        HumanSubject(**arguments)


def test_random_subjects_are_reproducible_and_inside_the_fit_range():
    first = random_subjects(50, seed=7)
    assert first == random_subjects(50, seed=7)
    assert first != random_subjects(50, seed=8)
    heights = np.array([subject.height for subject in first])
    assert heights.min() >= 1.50 and heights.max() <= 1.90
    assert heights.max() - heights.min() > 0.25      # spread over the range, not one value
    for subject in first:
        assert 40.0 <= subject.mass <= 100.0
        assert abs(subject.thigh_length / (0.245 * subject.height) - 1) <= 0.08
        assert abs(subject.shank_length / (0.246 * subject.height) - 1) <= 0.08


def test_random_subjects_count_is_validated():
    assert random_subjects(0, seed=1) == []
    with pytest.raises(ValueError, match="count"):
        random_subjects(-1, seed=1)


def test_one_parser_reads_a_wearer_from_text_and_from_a_mapping():
    assert HumanSubject.from_text(None) is None and HumanSubject.from_text("") is None
    assert HumanSubject.from_text("1.8,80") == HumanSubject(1.8, 80.0)
    assert HumanSubject.from_text("1.7,65,0.42,0.43").shank_length == 0.43
    subject = HumanSubject(1.75, 70.0)
    assert HumanSubject.from_mapping(subject.as_mapping()) == subject
    assert HumanSubject.from_mapping(None) is None
    for bad in ("1.8", "1.8,80,0.4", "tall,80", "1.8,nan"):
        with pytest.raises(ValueError):
            HumanSubject.from_text(bad)
    for bad in ({"height": 1.8}, {"height": 1.8, "mass": 80, "age": 30}, {"height": True, "mass": 80},
                {"height": 1.8, "mass": float("inf")}, [1.8, 80]):
        with pytest.raises(ValueError):
            HumanSubject.from_mapping(bad)
