"""Guidance on stale neighbour information: predict, distrust old turn rates, widen the radius.

A companion holds, for each neighbour j, the last state it received: position p, course
chi, ground speed V, turn rate w (and whether w is the applied rate), sampled ``age``
seconds ago. Before the swarm law uses it (docs/dropout.md):

* prediction: ``constant_turn`` flies j forward along the arc of its last turn rate
  (when that rate is trusted, else straight); ``constant_course`` always straight;
  ``none`` uses the state as received;
* turn rate: a rate older than ``rate_trust_s`` (or never known) is replaced by the
  worst case -|Lg h^j| omega_max_j (seed, Remark on local information);
* margin: j's true position lies within ``prediction_error_bound`` of the prediction
  whatever j did with |omega_j| <= omega_max_j, so the C3BF radius towards j is
  r + min(bound, cap) (never beyond the predicted distance, where the cone is undefined).

Pure numpy; every array is per pair (P,).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PREDICTIONS = ("constant_turn", "constant_course", "none")
LOST_RULES = ("obstacle", "forget")


@dataclass(frozen=True)
class StaleSpec:
    """The stale-information measures (scenario section ``[stale]``); defaults are the safe ones.

    enabled : False flies on the last received states as if they were current (the
        naive baseline the dropout report compares against).
    predict : one of PREDICTIONS. rate_trust_s : older turn rates are not trusted.
    rate_change_max : when finite (rad/s^2; an airframe whose turn rate is limited by
        its roll response), a neighbour's rate is instead known to lie within
        rate_change_max x age of its last value: the C3BF takes the worst case over that
        band (growing continuously with the age) rather than switching to the full
        worst case at rate_trust_s.
    margin : widen the C3BF's working radius r_c3bf (guidance.core) by the prediction's error
        bound, by at most margin_cap_r x r_c3bf (the working radius, not the declared r).
        The bound is taken at the link's *persistent* age: a floor that follows the age
        down at once but rises at most margin_rise s per s. A fixed delay or a silent
        neighbour gets its full margin within a second or two; independent loss, whose
        ages drop back to 0 at every delivered message, gets almost none. Why: a radius
        that flickers with each lost message makes h jump near the cone's edge, where
        Lf h grows as 1/q; on the fixed wing (roll lag) that chattered and collided
        (docs/dropout.md). Transient drops are covered by the prediction alone.
    lost_after_s : a neighbour silent this long is *lost*; rule ``obstacle`` keeps it as
        a non-cooperating obstacle (worst-case turn rate, straight prediction, margin
        capped) until forget_after_s, ``forget`` drops it at once.
    """

    enabled: bool = True
    predict: str = "constant_turn"
    rate_trust_s: float = 0.5
    rate_change_max: float = float("inf")
    margin: bool = True
    margin_cap_r: float = 2.0  # multiplies the C3BF's working radius r_c3bf (the TOML key's name)
    margin_rise: float = 0.5
    lost_after_s: float = 1.0
    lost: str = "obstacle"
    forget_after_s: float = 10.0

    def __post_init__(self) -> None:
        if self.predict not in PREDICTIONS:
            raise ValueError(f"predict must be one of {PREDICTIONS}, got {self.predict!r}")
        if self.lost not in LOST_RULES:
            raise ValueError(f"lost must be one of {LOST_RULES}, got {self.lost!r}")


def predict(x: np.ndarray, y: np.ndarray, course: np.ndarray, speed: np.ndarray,
            omega: np.ndarray, age: np.ndarray, turning: np.ndarray):
    """Fly each state forward by ``age`` s: an exact arc of rate ``omega`` where
    ``turning``, a straight line elsewhere. Returns (x, y, course). fdm.unicycle.arc_step
    is the same arc with its own arithmetic (docs/architecture.md, design choice 17)."""
    w = np.where(turning, omega, 0.0)
    dchi = w * age
    small = np.abs(dchi) < 1e-9
    # exact arc; its straight limit V t (cos chi, sin chi) where the turn is negligible
    safe_w = np.where(small, 1.0, w)
    s0, c0 = np.sin(course), np.cos(course)
    s1, c1 = np.sin(course + dchi), np.cos(course + dchi)
    dx = np.where(small, speed * age * c0, speed * (s1 - s0) / safe_w)
    dy = np.where(small, speed * age * s0, -speed * (c1 - c0) / safe_w)
    return x + dx, y + dy, course + dchi


def prediction_error_bound(speed: np.ndarray, omega_assumed: np.ndarray, omega_max: np.ndarray,
                           age: np.ndarray) -> np.ndarray:
    """Largest distance between the prediction and where j can be after ``age`` s.

    j flies at speed V with a turn rate within +/- omega_max; the prediction assumes
    omega_assumed. The course error grows at most as (omega_max + |omega_assumed|) t, so
    the position error is at most V (omega_max + |omega_assumed|) age^2 / 2, and never
    more than 2 V age (both paths have length V age).
    """
    dw = omega_max + np.abs(omega_assumed)
    return np.minimum(0.5 * speed * dw * age * age, 2.0 * speed * age)


@dataclass(frozen=True)
class PairView:
    """What receiver i uses of neighbour j, per pair: predicted position/velocity, the
    turn rate and whether it may be used, i's C3BF working radius towards j (m, widened
    for the prediction's error), and whether j is lost."""

    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    omega: np.ndarray
    known: np.ndarray
    r_c3bf_m: np.ndarray
    lost: np.ndarray
    keep: np.ndarray  # pairs to use at all (False: forgotten)
    spread: np.ndarray | None = None  # (P,) where known: omega_j within omega +/- spread


def apply(spec: StaleSpec, x, y, course, speed, omega, omega_known, age, omega_max_j,
          r_c3bf_m, own_x, own_y, margin_age=None) -> PairView:
    """Turn received neighbour states (per pair) into what the swarm law should use.

    omega_known : j flagged its rate as the applied one (and j cooperates).
    r_c3bf_m : the receiver's C3BF working radius per pair (m, guidance.core); own_x/own_y : receiver positions (to keep
    the widened radius below the predicted distance). margin_age : the age the margin is
    computed at instead of the age (default the age itself), e.g. the link's persistent age.
    """
    age = np.maximum(np.asarray(age, dtype=float), 0.0)
    if not spec.enabled:
        keep = age <= spec.forget_after_s
        return PairView(x=x, y=y, vx=speed * np.cos(course), vy=speed * np.sin(course), omega=omega,
                        known=omega_known, r_c3bf_m=np.broadcast_to(r_c3bf_m, age.shape).astype(float),
                        lost=np.zeros(age.shape, bool), keep=keep)
    lost = age > spec.lost_after_s
    keep = ~lost if spec.lost == "forget" else age <= spec.forget_after_s
    spread = None
    if np.isfinite(spec.rate_change_max):
        trusted = omega_known & ~lost
        spread = spec.rate_change_max * age
    else:
        trusted = omega_known & (age <= spec.rate_trust_s) & ~lost
    if spec.predict == "none":
        px, py, pc = x, y, course
    else:
        turning = trusted if spec.predict == "constant_turn" else np.zeros(age.shape, bool)
        px, py, pc = predict(x, y, course, speed, omega, age, turning)
    err_age = age if margin_age is None else np.asarray(margin_age, dtype=float)
    r = np.broadcast_to(r_c3bf_m, age.shape).astype(float)
    if spec.margin:
        if spec.predict == "none":
            # no prediction: the state can be off by the whole path flown since
            m = speed * err_age
        else:
            m = prediction_error_bound(speed, np.where(turning, omega, 0.0), omega_max_j, err_age)
        m = np.minimum(m, spec.margin_cap_r * r)
        dist = np.hypot(px - own_x, py - own_y)
        r = np.maximum(r, np.minimum(r + m, 0.98 * dist))
    return PairView(x=px, y=py, vx=speed * np.cos(pc), vy=speed * np.sin(pc), omega=omega,
                    known=trusted, r_c3bf_m=r, lost=lost, keep=keep, spread=spread)
