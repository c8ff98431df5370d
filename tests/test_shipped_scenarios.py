"""The seed's three simulations, run as shipped, judged from their logs on disk.

Safety is recomputed here from trajectory.parquet (all pairs of active robots at every
logged tick), never taken from the runner's summary. Bands are the ones documented in
each scenario file.
"""

import numpy as np
import pytest

from guidance.angles import wrap_pi_incl_pi
from guidance import GvfLaw
from guidance.c3bf import pair_terms
from guidance.gvf import unit
from shoal import batch, scenario
from shoal.analysis import FREE_RECOVERY, load_grid, lone_orbit_band
from shoal.swarm import spec_from_scenario

RUNS = [
    ("pair_overtaking", GvfLaw.CORRECT), ("pair_overtaking", GvfLaw.PUBLISHED),
    ("mother_ship", GvfLaw.CORRECT), ("mother_ship", GvfLaw.PUBLISHED),
    ("counter_rotating", GvfLaw.CORRECT), ("counter_rotating", GvfLaw.PUBLISHED),
]


_CACHE: dict = {}


def _run(name, law, tmp_path_factory):
    """Each (scenario, law) runs once per test session; every test reads its log."""
    if (name, law) not in _CACHE:
        sc = scenario.load(f"scenarios/{name}.toml").with_gvf_law(law)
        out = tmp_path_factory.mktemp(f"{name}-{law.value}")
        res = batch.run(sc, out)
        _CACHE[name, law] = (sc, out, res.summary, load_grid(out / "trajectory.parquet"))
    return _CACHE[name, law]


@pytest.fixture(scope="module", params=RUNS, ids=lambda p: f"{p[0]}-{p[1].value}")
def run(request, tmp_path_factory):
    return _run(*request.param, tmp_path_factory)


@pytest.fixture(scope="module", params=[GvfLaw.CORRECT, GvfLaw.PUBLISHED], ids=lambda p: p.value)
def pair_run(request, tmp_path_factory):
    return _run("pair_overtaking", request.param, tmp_path_factory)


@pytest.fixture(scope="module", params=[GvfLaw.CORRECT, GvfLaw.PUBLISHED], ids=lambda p: p.value)
def ship_run(request, tmp_path_factory):
    return _run("mother_ship", request.param, tmp_path_factory)


@pytest.fixture(scope="module", params=["mother_ship", "counter_rotating"])
def swarm_run_published(request, tmp_path_factory):
    return _run(request.param, GvfLaw.PUBLISHED, tmp_path_factory)


def test_no_two_active_robots_closer_than_r(run):
    sc, out, summary, g = run
    r = min(gr.r for gr in sc.groups)
    x, y, act = g["x"], g["y"], g["active"].astype(bool)
    n = x.shape[1]
    worst = np.inf
    for k in range(len(g.t)):
        a = np.flatnonzero(act[k])
        xa, ya = x[k][a], y[k][a]
        d = np.hypot(xa[:, None] - xa[None, :], ya[:, None] - ya[None, :])
        d[np.arange(len(a)), np.arange(len(a))] = np.inf
        if d.size:
            worst = min(worst, d.min())
    assert worst > r, f"closest approach {worst:.4f} <= r = {r}"
    assert act[-1].all(), "every robot is flying at the end"
    assert summary["separation_violations"] == 0
    assert summary["min_separation"] == pytest.approx(worst, rel=1e-9)
    assert n == sc.n


def test_turn_rate_within_documented_limit(run):
    sc, out, summary, g = run
    spec = spec_from_scenario(sc)
    om = np.abs(np.where(g["active"].astype(bool), g["omega"], 0.0))
    assert np.all(om <= spec.omega_max_rad_s[None, :] + 1e-12)
    # and the logged turn rate is the one flown: heading differences agree with omega
    dt = np.diff(g.t)[:, None]
    act = g["active"].astype(bool)
    both = act[1:] & act[:-1]
    rate = wrap_pi_incl_pi(np.diff(g["heading"], axis=0)) / dt
    assert np.allclose(rate[both], g["omega"][:-1][both], atol=1e-6)


def test_every_robot_ends_within_its_documented_band(run):
    sc, out, summary, g = run
    spec = spec_from_scenario(sc)
    final = g.t >= g.t[-1] - sc.final_window_s
    phi = g["path_error"][final]
    assert np.allclose(phi, sc.path.build().phi(np.stack((g["x"][final], g["y"][final]), -1)))
    # free: no constraint over the final window nor the FREE_RECOVERY before it (a robot whose
    # overtake ended a moment ago is still on its way back to the path): as shoal.analysis
    recent = g.t >= g.t[-1] - sc.final_window_s - FREE_RECOVERY
    free = g["n_constraints"][recent].max(axis=0) == 0
    assert free.any()
    if sc.guidance.gvf_law is GvfLaw.CORRECT:
        err = np.abs(phi)
        all_band, free_band = sc.max_path_error, sc.max_path_error_free
    else:
        lo, hi = lone_orbit_band(sc, spec, sc.path.build())
        err = np.maximum(0.0, np.maximum(phi - hi, lo - phi))
        all_band, free_band = sc.max_orbit_error, sc.max_orbit_error_free
    assert err.max() <= all_band
    assert err[:, free].max() <= free_band


def test_lone_orbits_show_the_published_law_bias(swarm_run_published):
    """With the published feed-forward a lone robot's orbit lies outside the path, the
    further the faster it flies; with the correct law it is the path itself."""
    sc, out, summary, g = swarm_run_published
    spec = spec_from_scenario(sc)
    lo, hi = lone_orbit_band(sc, spec, sc.path.build())
    order = np.argsort(spec.airspeed_m_s, kind="stable")
    assert np.all(lo > 0)
    assert np.all(np.diff(lo[order]) >= -1e-3) and np.all(np.diff(hi[order]) >= -1e-3)
    assert hi[order[-1]] > 2 * hi[order[0]]
    lo_c, hi_c = lone_orbit_band(sc.with_gvf_law(GvfLaw.CORRECT), spec, sc.path.build())
    assert np.max(np.abs([lo_c, hi_c])) < 0.01


def _pair_psi(g, sc, i, j):
    """Psi_ij and Lg h^i recomputed from the logged states (not from constraints.parquet)."""
    gr = sc.groups[0]
    p = np.stack((g["x"], g["y"]), -1)
    v = g["speed"][..., None] * unit(g["heading"])
    t = pair_terms(p[:, i], v[:, i], p[:, j], v[:, j], gr.r, gr.d)
    w_j_prev = np.concatenate(([0.0], g["omega"][:-1, j]))  # omega_j known: last applied
    psi = t.lf + t.lg_i * g["omega_ref"][:, i] + t.lg_j * w_j_prev + gr.gamma * t.h**3
    return psi, t


def test_pair_overtaking_has_two_stages_and_lg_stays_positive(pair_run):
    sc, out, summary, g = pair_run
    fast, slow = 0, 1  # speeds 2.2 and 0.6
    psi, t = _pair_psi(g, sc, fast, slow)
    over = psi < 0
    assert over.sum() > 100, "an overtake happens"
    # Lemma: Lg h^i > 0 whenever Psi < 0 (clockwise orbit, sigma = +1)
    assert t.lg_i[over].min() > 0
    # the two stages: v_hat_j . E v_hat_i changes sign from + to - during the first overtake
    vi, vj = unit(g["heading"][:, fast]), unit(g["heading"][:, slow])
    stage = vj[:, 0] * vi[:, 1] - vj[:, 1] * vi[:, 0]  # v_hat_j . (E v_hat_i)
    start = np.flatnonzero(over)[0]
    end = start + np.argmax(~over[start:])
    seg = stage[start:end]
    assert seg[0] > 0 and seg.min() < 0, "Stage 1 then Stage 2"
    t_switch = g.t[start + np.argmax(seg < 0)]
    assert 10.0 < t_switch < 25.0  # the seed reports the switch at t = 17.7
    # the fast robot is outside the slow one's level while overtaking
    assert np.mean(g["path_error"][start:end, fast] > g["path_error"][start:end, slow]) > 0.9


def test_mother_ship_launches_everyone_from_the_ship(ship_run):
    sc, out, summary, g = ship_run
    act = g["active"].astype(bool)
    first = np.argmax(act, axis=0)
    assert np.all(np.diff(first) >= 1), "one launch per tick, in id order"
    init = sc.groups[0].init
    ship0 = np.array(init.ship_position)
    for i in range(sc.n):
        k = first[i]
        ship = ship0 + init.ship_speed * g.t[k] * unit(init.ship_heading_rad)
        assert np.allclose([g["x"][k, i], g["y"][k, i]], ship, atol=1e-9)
        others = act[k] & (np.arange(sc.n) != i)
        if others.any():
            d = np.hypot(g["x"][k, others] - ship[0], g["y"][k, others] - ship[1])
            assert d.min() > init.clearance_r * sc.groups[0].r
