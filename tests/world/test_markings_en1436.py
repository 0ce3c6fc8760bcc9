"""Marking retroreflection dry (R_L), wet (RW) and in rain (RR) from EN 1436 classes and a wear curve
(roadpred.world.markings)."""

from __future__ import annotations

import numpy as np
import pytest

from roadpred.scene.road import MarkingsConfig
from roadpred.world import markings as mk

LENGTH_M, LANE_M = 1500.0, 3.25


def _build(seed: int = 4, **cfg) -> mk.Markings:
    return mk.build_markings(MarkingsConfig(**cfg), LENGTH_M, LANE_M, np.random.default_rng(seed))


def _class_bounds(classes: dict[str, float], lo_name: str, hi_name: str | None) -> tuple[float, float]:
    """[minimum of class lo_name, minimum of the class above hi_name) [mcd]."""
    names = list(classes)
    upper = classes[names[names.index(hi_name) + 1]] if hi_name and names.index(hi_name) + 1 < len(names) else np.inf
    return classes[lo_name], upper


def test_system_ranges_lie_in_their_en1436_classes() -> None:
    # flat: R5 dry, RW0..RW1, RR0; structured: R4..R5, RW3..RW5, RR2..RR4
    for system, (r, rw, rr) in ((mk.FLAT, (("R5", None), ("RW0", "RW1"), ("RR0", "RR0"))),
                                (mk.STRUCTURED, (("R4", "R5"), ("RW3", "RW5"), ("RR2", "RR4")))):
        for (lo, hi), classes, (a, b) in zip((r, rw, rr), (mk.R_CLASSES, mk.RW_CLASSES, mk.RR_CLASSES),
                                             (system.dry_new_mcd, system.wet_new_mcd, system.rain_new_mcd), strict=True):
            low, high = _class_bounds(classes, lo, hi)
            assert low <= a < b <= high, (system.name, lo, hi, a, b)


@pytest.mark.parametrize("share", [0.0, 1.0])
def test_each_run_is_new_coefficients_times_the_wear_curve(share: float) -> None:
    m = _build(structured_share=share, age_years=0.0)
    assert len(m) > 100
    assert (m.system == int(share)).all()
    system = mk.SYSTEMS[int(share)]
    # new: inside the system's ranges up to the run's log-normal scatter (4 sigma)
    k = np.exp(4.0 * mk.RUN_SPREAD)
    for values, (lo, hi) in ((m.retro_mcd, system.dry_new_mcd), (m.wet_mcd, system.wet_new_mcd),
                             (m.rain_mcd, system.rain_new_mcd)):
        assert values.min() >= lo / k and values.max() <= hi * k
        assert lo <= np.median(values) <= hi
    assert (m.new_retro_mcd >= system.dry_new_mcd[0]).all() and (m.new_retro_mcd <= system.dry_new_mcd[1]).all()
    # the scatter is the same factor dry, wet and in rain: their ratios are those of the new draws
    old = _build(structured_share=share, age_years=3.0)
    factor = mk.wear_factor(3.0, system)
    assert np.allclose(old.retro_mcd, factor * m.retro_mcd) and np.allclose(old.rain_mcd, factor * m.rain_mcd)


def test_structured_share_is_the_share_of_stretches() -> None:
    shares = [float((_build(seed=s, structured_share=0.5).system == 1).mean()) for s in range(8)]
    assert 0.3 < np.mean(shares) < 0.7
    assert len(set(np.round(shares, 3))) > 1  # drawn, not fixed


def test_wear_curve_is_monotone_and_meets_its_service_lives() -> None:
    for system in mk.SYSTEMS:
        ages = np.linspace(0.0, 10.0, 41)
        curve = np.array([mk.wear_factor(a, system) for a in ages])
        assert curve[0] == 1.0 and np.all(np.diff(curve) < 0.0)
        # a marking of REFERENCE_NEW_MCD reaches the in-service minimum after its service life
        at_life = mk.REFERENCE_NEW_MCD * mk.wear_factor(system.service_life_years, system)
        assert at_life == pytest.approx(mk.IN_SERVICE_MIN_MCD)
    # more traffic wears faster: double the AADT, half the time to the same R_L
    assert mk.wear_factor(1.0, mk.FLAT, aadt=10000.0) == pytest.approx(mk.wear_factor(2.0, mk.FLAT))
    assert mk.wear_factor(3.0, mk.STRUCTURED) > mk.wear_factor(3.0, mk.FLAT)  # structured lasts longer
    with pytest.raises(ValueError, match="marking age must be >= 0"):
        mk.wear_factor(-1.0, mk.FLAT)


def test_worn_road_is_an_old_marking_on_the_curve() -> None:
    good, worn = _build(quality="good"), _build(quality="worn", wear=0.65)
    assert mk.marking_age_years(MarkingsConfig(quality="worn")) == mk.FLAT.service_life_years
    assert mk.marking_age_years(MarkingsConfig(quality="good")) == mk.GOOD_AGE_YEARS
    assert mk.marking_age_years(MarkingsConfig(quality="worn", age_years=0.5)) == 0.5
    # remaining paint retroreflects as the curve says (not scaled by how much paint is left)
    ratio = np.median(worn.retro_mcd / worn.new_retro_mcd) / np.median(good.retro_mcd / good.new_retro_mcd)
    expected = mk.wear_factor(mk.FLAT.service_life_years, mk.FLAT) / mk.wear_factor(mk.GOOD_AGE_YEARS, mk.FLAT)
    assert ratio == pytest.approx(expected, rel=0.05)
    # worn paint near the in-service minimum; area lost as gaps
    assert 0.6 * mk.IN_SERVICE_MIN_MCD < np.median(worn.retro_mcd) < 1.6 * mk.IN_SERVICE_MIN_MCD
    assert worn.painted_length_m() < 0.75 * good.painted_length_m()


def test_markings_are_deterministic_and_keep_the_geometry_stream() -> None:
    a, b = _build(seed=9, structured_share=0.5), _build(seed=9, structured_share=0.5)
    for f in ("line", "s_start", "s_end", "retro_mcd", "wet_mcd", "rain_mcd", "system"):
        assert getattr(a, f).tobytes() == getattr(b, f).tobytes(), f
    # the systems and new coefficients come from a child stream: the geometry does not depend on them
    c = _build(seed=9, structured_share=0.0, age_years=4.0, aadt=20000.0)
    assert a.s_start.tobytes() == c.s_start.tobytes() and a.s_end.tobytes() == c.s_end.tobytes()


def test_bad_marking_config_is_refused() -> None:
    from pydantic import ValidationError

    for bad in ({"structured_share": 1.5}, {"age_years": -1.0}, {"aadt": 0.0}):
        with pytest.raises(ValidationError):
            MarkingsConfig(**bad)
