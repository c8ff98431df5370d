"""The C3BF radius margin a fixed wing needs, from its roll response, speeds, gusts and delay.

The seed's guarantee holds for turn rates applied the instant they are decided. An
aircraft applies them late, and in the meantime a pair keeps closing; the swarm law
therefore works with the radius r + m and safety is judged against r. The margin m is
what the pair can close while the command is still on its way (docs/fixed_wing.md):

    lag      = T_d + dt / 2 + tau_c - lead          (s, not below 0)
    m        = v_close lag + g_rel (T_d + dt / 2)   (m)

* T_d: the airframe's equivalent roll delay for the design correction, measured on
  JSBSim at the slowest airspeed, where it is longest (fdm.roll_response);
* dt / 2: the guidance step's zero-order hold, on average;
* tau_c: the part of the neighbour-state age nothing compensates (0 with the stale
  measures on, which predict the state forward and widen the radius by the prediction's
  error bound; the fixed delay itself without them);
* lead: guidance.lead_s, the C3BF's look-ahead, which imposes the constraint on the
  geometry of the moment the command will act;
* v_close: the largest closing speed of two aircraft on the same ground track: in a wind
  w the aircraft crab by different angles, and along a track with crosswind w_c their
  ground speeds are sqrt(V^2 - w_c^2) + w_t, so v_close = sqrt(V_max^2 - w^2) -
  sqrt(V_min^2 - w^2) at its largest (:func:`closing_speed`; V_max - V_min in still air);
* g_rel: the largest relative gust velocity of two aircraft in independent turbulence,
  3 sqrt(2) sigma_h (MIL-F-8785C low-altitude intensity, :func:`gust_sigma_h`), which the
  law cannot see coming and which moves the pair until the response to it has acted.

Every input comes from the scenario and the airframe (shoal.guarantee); nothing here is
a hand-tuned number.

The kinematic backend turns instantly but holds each decided turn rate for one step dt.
The cone condition h_ij >= 0 of a tick speaks of the pair's straight-line relative motion.
In the step, a robot at speed v and turn rate omega is at time tau displaced from where
straight-line motion would have put it by e(tau) = v int_0^tau (u(psi + omega s) - u(psi)) ds,
u the unit heading vector; |u(a) - u(b)| <= |a - b| gives |e| <= v |omega| tau^2 / 2, and
|e| <= 2 v tau always. The pair's relative position therefore leaves straight-line motion by
at most (v_i + v_j) dt min(omega_max dt / 2, 2) <= v_max dt min(omega_max dt, 4), which
:func:`step_margin` returns and the law adds to the radius (guidance.step_margin). This
covers the hold only: it assumes the cone condition held at the tick against the widened
radius (not so on ticks where the combined constraint is infeasible under omega_max), and
with guidance.lead_s > 0 the cone acts on the predicted states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from guidance.units import M_TO_FT


def gust_sigma_h(w20_m_s: float, altitude_m: float) -> float:
    """Horizontal gust intensity sigma_u = sigma_v (m/s) of the MIL-F-8785C low-altitude
    model (below 1000 ft): sigma_w = 0.1 W20 and sigma_u / sigma_w = 1 / (0.177 + 0.000823 h)^0.4
    with h in feet (MIL-F-8785C, 3.7.4.3; MIL-HDBK-1797, Dryden form). W20: wind at 20 ft."""
    h_ft = min(max(altitude_m * M_TO_FT, 10.0), 1000.0)
    return 0.1 * w20_m_s / (0.177 + 0.000823 * h_ft) ** 0.4


def relative_gust_bound(w20_m_s: float, altitude_m: float) -> float:
    """g_rel = 3 sqrt(2) sigma_h: three sigma of the difference of two independent gusts."""
    return 3.0 * math.sqrt(2.0) * gust_sigma_h(w20_m_s, altitude_m)


def closing_speed(v_min_m_s: float, v_max_m_s: float, wind_m_s: float = 0.0) -> float:
    """The largest closing speed (m/s) of two aircraft at airspeeds v_min and v_max on one
    ground track in a wind of ``wind_m_s``: sqrt(v_max^2 - w_c^2) - sqrt(v_min^2 - w_c^2) grows
    with the crosswind w_c, so it is largest with all of the wind across (w < v_min)."""
    w = float(wind_m_s)
    if not (0.0 <= w < v_min_m_s <= v_max_m_s):
        raise ValueError(f"need 0 <= wind < v_min <= v_max, got wind {w!r}, v_min {v_min_m_s!r}, "
                         f"v_max {v_max_m_s!r}")
    return math.sqrt(v_max_m_s ** 2 - w * w) - math.sqrt(v_min_m_s ** 2 - w * w)


def stale_age_bound(cap_m: float, bank_cmd_limit_rad: float, ground_over_air: float = 1.0) -> float:
    """The neighbour-state age up to which the stale measures' widened radius covers the
    prediction error (guidance.stale.prediction_error_bound for the constant-turn
    prediction, V (omega_max + |omega|) age^2 / 2 <= V omega_max age^2, with V omega_max =
    g tan(bank) in still air and up to ``ground_over_air`` = V_g / V_a times that in wind)
    before the cap ``cap_m`` stops it: age = sqrt(cap / (g tan bank V_g / V_a))."""
    from guidance.units import G0_M_S2

    return math.sqrt(cap_m / (G0_M_S2 * math.tan(bank_cmd_limit_rad) * ground_over_air))


@dataclass(frozen=True)
class Margin:
    """The margin and the figures it is made of (SI)."""

    v_close_m_s: float
    roll_delay_s: float
    hold_s: float
    comm_delay_s: float
    lead_s: float
    gust_rel_m_s: float

    @property
    def lag_s(self) -> float:
        return max(self.roll_delay_s + self.hold_s + self.comm_delay_s - self.lead_s, 0.0)

    @property
    def closing_m(self) -> float:
        return self.v_close_m_s * self.lag_s

    @property
    def gust_m(self) -> float:
        return self.gust_rel_m_s * (self.roll_delay_s + self.hold_s)

    @property
    def total_m(self) -> float:
        return self.closing_m + self.gust_m


def radius_margin(v_close_m_s: float, roll_delay_s: float, dt_s: float, lead_s: float,
                  comm_delay_s: float = 0.0, gust_rel_m_s: float = 0.0) -> Margin:
    """The :class:`Margin` for these figures (see the module's formula)."""
    for name, val in (("v_close_m_s", v_close_m_s), ("roll_delay_s", roll_delay_s), ("dt_s", dt_s),
                      ("lead_s", lead_s), ("comm_delay_s", comm_delay_s), ("gust_rel_m_s", gust_rel_m_s)):
        if not (math.isfinite(val) and val >= 0.0):
            raise ValueError(f"{name} must be a finite number >= 0, got {val!r}")
    return Margin(float(v_close_m_s), float(roll_delay_s), 0.5 * float(dt_s), float(comm_delay_s),
                  float(lead_s), float(gust_rel_m_s))


def step_margin(v_max: float, omega_max: float, dt: float) -> float:
    """The radius margin for one held step of a turn-rate-limited unicycle pair: the most the
    pair's relative position leaves straight-line motion in one step,
    v_max dt min(omega_max dt, 4) (the module's docstring). Units: v_max in L/T (or m/s),
    omega_max in rad per T (may be inf: no limit), dt in T; the margin in L (or m)."""
    for name, val in (("v_max", v_max), ("dt", dt)):
        if not (math.isfinite(val) and val >= 0.0):
            raise ValueError(f"{name} must be a finite number >= 0, got {val!r}")
    if math.isnan(omega_max) or omega_max < 0.0:
        raise ValueError(f"omega_max must be a number >= 0 (inf: no limit), got {omega_max!r}")
    return float(v_max) * float(dt) * min(float(omega_max) * float(dt), 4.0)
