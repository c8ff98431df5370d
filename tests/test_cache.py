"""shoal.cache: a remembered answer is the computed one, bit for bit, and any change to the
question, the code or the file asks afresh. Checked on the two answers shoal remembers: the
airframe's roll response (shoal check) and the lone-orbit band (every run's summary)."""

import math

import numpy as np
import pytest

from fdm.roll_response import measure_step
from guidance import GvfLaw
from shoal import analysis, cache, guarantee
from shoal.scenario import load
from shoal.swarm import spec_from_scenario


class Asked(AssertionError):
    pass


def _refuse(*a, **k):
    raise Asked("computed again")


def test_the_roll_response_is_measured_once_then_read_back(tmp_path, monkeypatch):
    monkeypatch.setenv("SHOAL_CACHE_DIR", str(tmp_path))
    bank = math.radians(20.0)
    fresh = measure_step(15.0, 0.0, bank, altitude_m=120.0).delay_s
    assert guarantee.roll_delay_s(15.0, 0.0, bank, altitude_m=120.0) == fresh
    files = list(tmp_path.glob("roll_step_*.json"))
    assert len(files) == 1
    import fdm.roll_response as rr

    monkeypatch.setattr(rr, "measure_step", _refuse)
    assert guarantee.roll_delay_s(15.0, 0.0, bank, altitude_m=120.0) == fresh  # JSBSim not started
    with pytest.raises(Asked):
        guarantee.roll_delay_s(15.0, 0.0, bank, altitude_m=121.0)  # another question
    with pytest.raises(Asked):
        guarantee.roll_delay_s(15.0, 0.0, bank + 1e-15, altitude_m=120.0)  # floats by exact repr
    files[0].write_text("{not json")
    with pytest.raises(Asked):
        guarantee.roll_delay_s(15.0, 0.0, bank, altitude_m=120.0)  # a corrupt file is measured over
    monkeypatch.setenv("SHOAL_CACHE_DIR", "")
    with pytest.raises(Asked):
        guarantee.roll_delay_s(15.0, 0.0, bank, altitude_m=120.0)  # caching off


def test_the_lone_orbit_band_is_remembered_bit_for_bit(tmp_path, monkeypatch):
    monkeypatch.setenv("SHOAL_CACHE_DIR", str(tmp_path))
    sc = load("scenarios/mother_ship.toml")
    spec = spec_from_scenario(sc)
    path = sc.path.build()
    lo, hi = analysis.lone_orbit_band(sc, spec, path)
    a = analysis.remembered_lone_orbit_band(sc, spec, path)
    monkeypatch.setattr(analysis, "lone_orbit_band", _refuse)
    b = analysis.remembered_lone_orbit_band(sc, spec, path)
    for got in (a, b):
        assert np.array_equal(got[0], lo) and np.array_equal(got[1], hi)
    with pytest.raises(Asked):
        analysis.remembered_lone_orbit_band(sc.with_gvf_law(GvfLaw.PUBLISHED), spec, path)


def test_a_changed_source_file_asks_afresh(tmp_path, monkeypatch):
    """The fingerprint covers the files' bytes: the same question on edited code is new."""
    (tmp_path / "pkg").mkdir()
    src = tmp_path / "pkg" / "m.py"
    src.write_text("x = 1\n")
    monkeypatch.setattr(cache, "ROOT", tmp_path)
    calls = []

    def compute():
        calls.append(1)
        return {"v": 0.1 + 0.2}

    where = tmp_path / "c"
    args = ("t", {"q": cache.exact(1.5)}, ("pkg/*.py",), ("numpy",), compute)
    assert cache.remember(*args, directory=where) == {"v": 0.30000000000000004}
    assert cache.remember(*args, directory=where) == {"v": 0.30000000000000004} and len(calls) == 1
    src.write_text("x = 2\n")
    cache.remember(*args, directory=where)
    assert len(calls) == 2
    blocked = tmp_path / "a_file"  # a cache directory that cannot be made: still answered
    blocked.write_text("")
    assert cache.remember(*args, directory=blocked) == {"v": 0.30000000000000004} and len(calls) == 3
