"""The C3BF terms of two aircraft, printed.

Aircraft i flies east and is catching up with a slower aircraft j ahead of it and a
little to the left. guidance.c3bf.pair_terms gives the collision-cone barrier h (h >= 0:
safe), its drift Lf h and how each aircraft's turn rate changes it (Lg h^i, Lg h^j).
The safety condition the swarm law enforces is

    Psi = Lf h + Lg h^i omega_i + Lg h^j omega_j + gamma h^3 >= 0

Run:  python examples/pair_terms.py
"""

import numpy as np

from guidance.c3bf import pair_terms

R = 12.0  # safety radius, m: the aircraft must stay at least this far apart
D = 0.6  # adaptive-radius exponent: the barrier's radius grows with the distance
GAMMA = 1e-4  # class-K gain of the gamma h^3 term

p_i = np.array([0.0, 0.0])  # position of i, m (east, north)
v_i = np.array([20.0, 0.0])  # its ground velocity, m/s: 20 m/s east
p_j = np.array([60.0, 8.0])  # j: 60 m ahead, 8 m to the left
v_j = np.array([14.0, 0.0])  # slower: i closes in at 6 m/s

t = pair_terms(p_i, v_i, p_j, v_j, R, D)
print(f"distance        |p| = {float(t.dist):8.3f} m")
print(f"adaptive radius rho = {float(t.rho):8.3f} m")
print(f"barrier           h = {float(t.h):8.3f}   ({'safe' if t.h >= 0 else 'inside the cone'})")
print(f"drift          Lf h = {float(t.lf):8.3f}")
print(f"i's turn      Lg_i  = {float(t.lg_i):8.3f}")
print(f"j's turn      Lg_j  = {float(t.lg_j):8.3f}")

# Psi for a few turn rates of i (j keeps straight): which way must i turn?
for omega_i in (-0.2, 0.0, 0.2):  # rad/s, positive = counter-clockwise (to the left)
    psi = float(t.psi(omega_i, 0.0, GAMMA))
    print(f"omega_i = {omega_i:+.1f} rad/s -> Psi = {psi:+9.3f}  {'ok' if psi >= 0 else 'violates the barrier'}")
# Here h < 0 (i's velocity points into the cone around j) and only a right turn
# (negative omega_i, away from j) brings Psi above zero: i overtakes j on the right.
