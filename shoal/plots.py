"""Plots of a run, from its logs: trajectories over the GVF and the seed paper's panels.

* ``trajectories.png`` -- paths flown over the field's direction (arrows) and the path;
* ``panels.png`` -- (a) pairwise distances vs r, (b) Lg h^i while Psi < 0 for the
  overtaking pairs, (c) omega of every robot, (d) cases of p_hat . E v_hat_i <= 0
  among active constraints (the seed's Assumption 1).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from guidance.gvf import field
from shoal.analysis import Grid, load_grid
from shoal.log import read_table
from shoal.scenario import Backend, Scenario
from shoal.swarm import spec_from_scenario


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_run(out_dir: str | Path, sc: Scenario) -> list[Path]:
    """Write the run's plots into ``out_dir``; returns the files written."""
    out = Path(out_dir)
    grid = load_grid(out / "trajectory.parquet")
    cons = read_table(out / "constraints.parquet") if (out / "constraints.parquet").exists() else None
    plt = _plt()
    files = []
    for fig, name, dpi in ((trajectories_figure(sc, grid), "trajectories.png", 110),
                           (panels_figure(sc, grid, cons), "panels.png", 100)):
        f = out / name
        fig.savefig(f, dpi=dpi)
        plt.close(fig)
        files.append(f)
    return files


_GROUP_COLOURS = ["tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange"]


def path_outline(path, n: int = 721) -> np.ndarray:
    """(n, 2) points on the closed path phi = 0, first == last, in the path's frame and unit.

    Found along n - 1 rays from the path's centre (a convex closed path is crossed once by
    each): the radius doubled until phi > 0, then bisected to a relative 1e-12. The whole
    path, whatever part of it a run flew."""
    c = np.asarray(getattr(path, "center", (0.0, 0.0)), dtype=float)
    if not float(path.phi(c)) < 0.0:
        raise ValueError(f"path outline: the centre {tuple(c)} is not inside the path")
    ang = np.linspace(0.0, 2.0 * np.pi, n)
    u = np.stack((np.cos(ang), np.sin(ang)), -1)
    lo = np.zeros(n)
    hi = np.ones(n)
    for _ in range(200):
        out = path.phi(c + hi[:, None] * u) > 0.0
        if out.all():
            break
        lo = np.where(out, lo, hi)
        hi = np.where(out, hi, 2.0 * hi)
    for _ in range(200):
        if np.all(hi - lo <= 1e-12 * hi):
            break
        mid = 0.5 * (lo + hi)
        out = path.phi(c + mid[:, None] * u) > 0.0
        hi = np.where(out, mid, hi)
        lo = np.where(out, lo, mid)
    pts = c + (0.5 * (lo + hi))[:, None] * u
    pts[-1] = pts[0]
    return pts


def units(sc: Scenario) -> tuple[str, str]:
    """(length, time) units of a run's logs: metres for JSBSim aircraft, the seed's length
    unit L for the kinematic backend (docs/scenarios.md); seconds for both."""
    return ("m" if sc.backend is Backend.JSBSIM else "L"), "s"


def trajectories_figure(sc: Scenario, grid: Grid):
    """The paths flown (one line per robot, a dot where it ended) over the field's direction
    (arrows) and the whole path (grey dashed line, ``gid="path"``); a matplotlib Figure."""
    plt = _plt()
    spec = spec_from_scenario(sc)
    path = sc.path.build()
    length, _ = units(sc)
    outline = path_outline(path)
    x, y, act = grid["x"], grid["y"], grid["active"].astype(bool)
    # the window holds the whole path and everything flown (a short run flies a part of it)
    xs, ys = np.concatenate((x[act], outline[:, 0])), np.concatenate((y[act], outline[:, 1]))
    pad = 0.1 * max(np.ptp(xs), np.ptp(ys), 1e-9)
    x0, x1, y0, y1 = xs.min() - pad, xs.max() + pad, ys.min() - pad, ys.max() + pad
    fig, ax = plt.subplots(figsize=(8, 7))
    gx, gy = np.meshgrid(np.linspace(x0, x1, 28), np.linspace(y0, y1, 28))
    pts = np.stack((gx, gy), -1)
    sigma0 = float(spec.sigma[0])
    m, _, _ = field(path, pts, sc.guidance.ke, sigma0)
    mn = m / np.maximum(np.linalg.norm(m, axis=-1, keepdims=True), 1e-12)
    ax.quiver(gx, gy, mn[..., 0], mn[..., 1], color="0.75", width=0.002, scale=40)
    ax.plot(outline[:, 0], outline[:, 1], color="0.55", lw=1.4, ls="--", zorder=1, label="path (phi = 0)",
            gid="path")
    for i in range(spec.n):
        a = act[:, i]
        col = _GROUP_COLOURS[spec.group[i] % len(_GROUP_COLOURS)]
        ax.plot(x[a, i], y[a, i], lw=0.5, color=col, alpha=0.55)
        if a.any():
            k = np.flatnonzero(a)[-1]
            ax.plot(x[k, i], y[k, i], "o", ms=3, color=col)
    handles = [plt.Line2D([], [], color=_GROUP_COLOURS[k % 5], label=f"{nm} ({'cw' if spec.sigma[spec.group == k][0] > 0 else 'ccw'})")
               for k, nm in enumerate(spec.group_names)]
    handles.append(plt.Line2D([], [], color="0.55", lw=1.4, ls="--", label="path (phi = 0)"))
    ax.legend(handles=handles, loc="upper right", fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_xlabel(f"x, east ({length})")
    ax.set_ylabel(f"y, north ({length})")
    ax.set_title(f"{sc.name}: trajectories over the GVF ({sc.guidance.gvf_law.value} law)")
    fig.tight_layout()
    return fig


def panels_figure(sc: Scenario, grid: Grid, cons):
    """The seed paper's four panels against time (module docstring); a matplotlib Figure."""
    plt = _plt()
    spec = spec_from_scenario(sc)
    length, time_unit = units(sc)
    t = grid.t
    x, y, act = grid["x"], grid["y"], grid["active"].astype(bool)
    n = spec.n
    fig, axs = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    # (a) pairwise distances (all pairs for small swarms, envelope for large ones)
    iu = np.triu_indices(n, 1)
    stride = max(1, len(t) // 1500)
    ts = t[::stride]
    dx = x[::stride, :, None] - x[::stride, None, :]
    dy = y[::stride, :, None] - y[::stride, None, :]
    d = np.sqrt(dx * dx + dy * dy)[:, iu[0], iu[1]]
    both = act[::stride][:, iu[0]] & act[::stride][:, iu[1]]
    d = np.where(both, d, np.nan)
    ax = axs[0]
    if d.shape[1] <= 60:
        ax.plot(ts, d, lw=0.6)
    else:
        with warnings.catch_warnings():  # ticks before two robots fly are all-NaN: left blank
            warnings.simplefilter("ignore", RuntimeWarning)
            ax.plot(ts, np.nanmin(d, axis=1), color="tab:blue", lw=0.8, label="closest pair")
            ax.fill_between(ts, np.nanmin(d, axis=1), np.nanpercentile(d, 5, axis=1), alpha=0.3,
                            label="closest 5% of pairs")
        ax.legend(fontsize=8, loc="upper right")
    r = float(spec.r_safety_m.max())
    ax.axhline(r, color="k", ls="--", lw=1, label="r")
    ax.set_ylim(0, max(4 * r, 1e-9) if n > 2 else None)
    ax.set_ylabel(f"distance ({length})")
    ax.set_title("(a) pairwise distances and the safety radius r (dashed)")
    # (b) Lg h^i while Psi < 0, overtaking pairs
    ax = axs[1]
    if cons is not None and len(cons["t"]):
        sig = spec.sigma[cons["i"]]
        sel = (cons["psi"] < 0) & cons["in_ni"]
        ax.scatter(cons["t"][sel], (sig * cons["lg_i"])[sel], s=1, color="tab:blue",
                   label="sigma Lg h^i, j in N_i")
        other = (cons["psi"] < 0) & ~cons["in_ni"]
        if other.any():
            ax.scatter(cons["t"][other], (sig * cons["lg_i"])[other], s=1, color="tab:gray",
                       label="sigma Lg h^i, j not in N_i (not overtaking)")
        ax.axhline(0, color="k", lw=0.8)
        ax.legend(fontsize=8, loc="upper right", markerscale=6)
    ax.set_ylabel(f"sigma Lg h^i ({length}^2/{time_unit})")  # c . E v_i: length x speed
    ax.set_title("(b) Lg h^i while Psi < 0")
    # (c) omega
    ax = axs[2]
    om = np.where(act, grid["omega"], np.nan)
    ax.plot(t, om, lw=0.4)
    ax.set_ylabel("omega (rad/s)")
    ax.set_title("(c) applied turn rates")
    # (d) assumption cases
    ax = axs[3]
    if cons is not None and len(cons["t"]):
        sel = cons["active"] & (cons["assumption"] <= 0)
        if sel.any():
            ax.scatter(cons["t"][sel], cons["assumption"][sel], s=3, color="tab:red")
        ax.text(0.01, 0.85, f"{int(sel.sum())} active-constraint rows with p_hat . E v_hat_i <= 0",
                transform=ax.transAxes, fontsize=8)
        if n == 2:
            stage = cons["stage"]
            ax.plot(cons["t"], stage, ".", ms=1, color="tab:green", label="v_hat_j . E v_hat_i (stage)")
            ax.legend(fontsize=8, loc="lower right", markerscale=6)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_ylabel("p_hat . E v_hat_i (dimensionless)")
    ax.set_xlabel(f"t ({time_unit})")
    ax.set_title("(d) cases of p_hat . E v_hat_i <= 0 (Assumption 1) among active constraints")
    fig.tight_layout()
    return fig
