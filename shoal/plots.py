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
from shoal.scenario import Scenario
from shoal.swarm import SwarmSpec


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
    files = [_trajectories(out, sc, grid), _panels(out, sc, grid, cons)]
    return files


_GROUP_COLOURS = ["tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange"]


def _trajectories(out: Path, sc: Scenario, grid: Grid) -> Path:
    plt = _plt()
    spec = SwarmSpec.from_scenario(sc)
    path = sc.path.build()
    x, y, act = grid["x"], grid["y"], grid["active"].astype(bool)
    xs, ys = x[act], y[act]
    pad = 0.1 * max(np.ptp(xs), np.ptp(ys), 1e-9)
    x0, x1, y0, y1 = xs.min() - pad, xs.max() + pad, ys.min() - pad, ys.max() + pad
    fig, ax = plt.subplots(figsize=(8, 7))
    gx, gy = np.meshgrid(np.linspace(x0, x1, 28), np.linspace(y0, y1, 28))
    pts = np.stack((gx, gy), -1)
    sigma0 = float(spec.sigma[0])
    m, _, _ = field(path, pts, sc.guidance.ke, sigma0)
    mn = m / np.maximum(np.linalg.norm(m, axis=-1, keepdims=True), 1e-12)
    ax.quiver(gx, gy, mn[..., 0], mn[..., 1], color="0.75", width=0.002, scale=40)
    fx, fy = np.meshgrid(np.linspace(x0, x1, 300), np.linspace(y0, y1, 300))
    ax.contour(fx, fy, path.phi(np.stack((fx, fy), -1)), levels=[0.0], colors="k",
               linewidths=1.2, linestyles="--")
    for i in range(spec.n):
        a = act[:, i]
        col = _GROUP_COLOURS[spec.group[i] % len(_GROUP_COLOURS)]
        ax.plot(x[a, i], y[a, i], lw=0.5, color=col, alpha=0.55)
        if a.any():
            k = np.flatnonzero(a)[-1]
            ax.plot(x[k, i], y[k, i], "o", ms=3, color=col)
    handles = [plt.Line2D([], [], color=_GROUP_COLOURS[k % 5], label=f"{nm} ({'cw' if spec.sigma[spec.group == k][0] > 0 else 'ccw'})")
               for k, nm in enumerate(spec.group_names)]
    ax.legend(handles=handles, loc="upper right", fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_xlabel("x (east)")
    ax.set_ylabel("y (north)")
    ax.set_title(f"{sc.name}: trajectories over the GVF ({sc.guidance.gvf_law.value} law)")
    f = out / "trajectories.png"
    fig.tight_layout()
    fig.savefig(f, dpi=110)
    plt.close(fig)
    return f


def _panels(out: Path, sc: Scenario, grid: Grid, cons) -> Path:
    plt = _plt()
    spec = SwarmSpec.from_scenario(sc)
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
    r = float(spec.r.max())
    ax.axhline(r, color="k", ls="--", lw=1, label="r")
    ax.set_ylim(0, max(4 * r, 1e-9) if n > 2 else None)
    ax.set_ylabel("distance")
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
    ax.set_ylabel("sigma Lg h^i")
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
    ax.set_ylabel("p_hat . E v_hat_i")
    ax.set_xlabel("t")
    ax.set_title("(d) cases of p_hat . E v_hat_i <= 0 (Assumption 1) among active constraints")
    f = out / "panels.png"
    fig.tight_layout()
    fig.savefig(f, dpi=100)
    plt.close(fig)
    return f
