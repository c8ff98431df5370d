"""Collision-cone control barrier function (C3BF) with an adaptive radius.

For robot i and obstacle j (seed paper, eqs. c3bf, h_dot, lghi, lghj):

    p = p_j - p_i,  v = v_j - v_i
    rho = r (|p| / r)^d                  adaptive virtual radius, rho(r) = r
    q = sqrt(|p|^2 - rho^2)
    h = p . v + |v| q
    rho_dot = d (|p|/r)^(d-1) (p . v) / |p|
    Lf h = |v|^2 + |v| (p . v - rho rho_dot) / q
    c = p + v q / |v|
    Lg h^i = c . (E v_i),  Lg h^j = -c . (E v_j)
    Psi = Lf h + Lg h^i omega_i + Lg h^j omega_j + gamma h^3

so that along the unicycle dynamics dh/dt = Lf h + Lg h^i omega_i + Lg h^j omega_j.

Aircraft in a constant wind w (ENU, m/s): the ground velocity is v_i = V_a,i a_i + w with
a_i the unit air velocity, and the bank turns a_i: d v_i/dt = -psi_dot_i E (v_i - w), with
psi_dot_i the air-relative heading rate (g tan(bank) / V_a). The relative state p, v is
unchanged in form (the wind cancels in v = v_j - v_i), so h, rho and Lf h are the still-air
ones evaluated on ground velocities, and only the control directions change:

    Lg h^i = c . E (v_i - w),  Lg h^j = -c . E (v_j - w)

with the controls omega_i, omega_j the heading rates psi_dot (guidance.wind). w = 0 gives
the seed's terms, bit for bit.

Degenerate geometry is made finite rather than raising, because it happens in a
running swarm: for |v| -> 0 the direction v/|v| is taken as 0 (then c = p);
inside the real radius (|p| <= r, already a collision) q is clipped at 0 and the
``inside`` flag is set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from guidance import kernels


@dataclass(slots=True)
class PairTerms:
    """C3BF terms of pairs (i overtakes j), each of shape (...,).

    rho : adaptive radius; q : sqrt(|p|^2 - rho^2); h : barrier value;
    lf : Lf h; lg_i : Lg h^i; lg_j : Lg h^j; dist : |p|; inside : |p| <= r (the radius the terms were
    computed with).
    """

    rho: np.ndarray
    q: np.ndarray
    h: np.ndarray
    lf: np.ndarray
    lg_i: np.ndarray
    lg_j: np.ndarray
    dist: np.ndarray
    inside: np.ndarray

    def psi(self, omega_i: np.ndarray, omega_j_term: np.ndarray, gamma: float | np.ndarray
            ) -> np.ndarray:
        """Psi = Lf h + Lg h^i omega_i + [Lg h^j omega_j] + gamma h^3.

        ``omega_j_term`` is the already multiplied Lg h^j omega_j (so that a worst case
        such as -|Lg h^j| omega_max can be passed directly).
        """
        return self.lf + self.lg_i * omega_i + omega_j_term + gamma * (self.h * self.h * self.h)


def pair_terms(p_i: np.ndarray, v_i: np.ndarray, p_j: np.ndarray, v_j: np.ndarray,
               r_c3bf_m: float | np.ndarray, d: float | np.ndarray, wind=(0.0, 0.0)) -> PairTerms:
    """C3BF terms for robot i overtaking obstacle j.

    Parameters
    ----------
    p_i, p_j : (..., 2) positions; v_i, v_j : (..., 2) velocities (ground velocity for
        aircraft); all broadcast against each other.
    r_c3bf_m : the C3BF's working radius (m, > 0): the declared safety radius, or it widened
        by a margin (guidance.core); broadcasts over (...,).
    d : adaptive-radius exponent in [0, 1], broadcasts.
    wind : constant wind (east, north), m/s; the Lg terms are then per unit heading rate.
    """
    p_i, v_i, p_j, v_j = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (p_i, v_i, p_j, v_j)))
    return terms_xy(p_j[..., 0] - p_i[..., 0], p_j[..., 1] - p_i[..., 1],
                    v_i[..., 0], v_i[..., 1], v_j[..., 0], v_j[..., 1], r_c3bf_m, d, wind)


def terms_xy(px: np.ndarray, py: np.ndarray, vix: np.ndarray, viy: np.ndarray,
             vjx: np.ndarray, vjy: np.ndarray, r_c3bf_m, d, wind=(0.0, 0.0)) -> PairTerms:
    """:func:`pair_terms` on separate components: relative position p = p_j - p_i
    (px, py) and the two velocities. Same broadcasting; the hot path of the swarm law."""
    rho, q, h, lf, lg_i, lg_j, dist, inside = kernels.c3bf_terms(px, py, vix, viy, vjx, vjy, r_c3bf_m, d,
                                                                 float(wind[0]), float(wind[1]))
    return PairTerms(rho=rho, q=q, h=h, lf=lf, lg_i=lg_i, lg_j=lg_j, dist=dist, inside=inside)


def barrier(p_i, v_i, p_j, v_j, r_c3bf_m, d) -> np.ndarray:
    """h alone (for finite-difference checks and analysis), shape (...,)."""
    return pair_terms(p_i, v_i, p_j, v_j, r_c3bf_m, d).h
