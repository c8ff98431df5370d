"""The report of a sweep: results.csv aggregated over seeds, as a Markdown table and plots.

``OUT/report.md`` holds one row per grid point and variant (runs, runs with a
separation violation, total violations, the smallest min separation, mean path error
and mean turn-rate effort); the plots (``violations.png``, ``min_separation.png``,
``effort.png``) put the report's x key on the x axis, one line per value of the other
grid keys (colour) and per variant (line style), with the safety radius r drawn.
Only rows of the current sweep's run ids count (the latest ok row of each).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from shoal.sweep import Sweep, format_value, read_results

_STYLES = ["-", "--", ":", "-."]
_COLOURS = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
            "tab:pink", "tab:gray", "tab:olive", "tab:cyan"]


@dataclass
class Cell:
    """One grid point x variant, over its seeds."""

    point: int
    variant: str
    values: dict
    runs: int = 0  # ok runs
    errors: int = 0
    missing: int = 0
    with_violations: int = 0
    violations: int = 0
    min_separation: float = math.inf
    min_seps: list = field(default_factory=list)  # each ok run's min separation
    infeasible: list = field(default_factory=list)
    r: list = field(default_factory=list)
    path_error: list = field(default_factory=list)
    effort: list = field(default_factory=list)
    omega_sq: list = field(default_factory=list)
    wall: list = field(default_factory=list)
    messages: list = field(default_factory=list)


def _f(x: str) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _mean(xs: list) -> float:
    xs = [x for x in xs if math.isfinite(x)]
    return sum(xs) / len(xs) if xs else math.nan


def aggregate(sweep: Sweep, rows: list[dict]) -> tuple[list[Cell], int]:
    """Cells in sweep order, and the number of rows of runs not in this sweep."""
    latest: dict[str, dict] = {}
    ids = {r.run_id for r in sweep.runs}
    foreign = 0
    for row in rows:
        rid = row.get("run_id")
        if rid not in ids:
            foreign += 1
            continue
        if row["status"] == "ok" or latest.get(rid, {}).get("status") != "ok":
            latest[rid] = row
    cells: dict[tuple, Cell] = {}
    for run in sweep.runs:
        c = cells.setdefault((run.point, run.variant), Cell(run.point, run.variant, run.values))
        row = latest.get(run.run_id)
        if row is None:
            c.missing += 1
        elif row["status"] != "ok":
            c.errors += 1
            c.messages.append(f"{run.run_id}: {row.get('error', '')}")
        else:
            c.runs += 1
            v = int(_f(row["separation_violations"]))
            c.violations += v
            c.with_violations += v > 0
            c.min_separation = min(c.min_separation, _f(row["min_separation"]))
            c.min_seps.append(_f(row["min_separation"]))
            c.infeasible.append(_f(row.get("infeasible_robot_ticks", "")))
            c.r.append(_f(row["r"]))
            c.path_error.append(_f(row["final_max_abs_path_error"]))
            c.effort.append(_f(row["mean_abs_u_safe"]))
            c.omega_sq.append(_f(row["mean_omega_sq"]))
            c.wall.append(_f(row["wall_time_s"]))
    return list(cells.values()), foreign


def _num(x: float, fmt: str = ".3f") -> str:
    return "-" if not math.isfinite(x) else format(x, fmt)


def write_report(sweep: Sweep, out_dir: str | Path) -> Path:
    """Write OUT/report.md and the plots from OUT/results.csv; returns the report's path."""
    out = Path(out_dir)
    _, rows = read_results(out / "results.csv")
    cells, foreign = aggregate(sweep, rows)
    plots = _plots(sweep, cells, out) if sweep.grid else []
    n_ok = sum(c.runs for c in cells)
    n_err = sum(c.errors for c in cells)
    n_miss = sum(c.missing for c in cells)
    rs = sorted({r for c in cells for r in c.r if math.isfinite(r)})
    lines = [f"# Sweep {sweep.name}", ""]
    if sweep.report_title:
        lines += [sweep.report_title, ""]
    lines += [
        f"* sweep file: `{sweep.file}`; base scenario: `{sweep.scenario_file}`"
        + (f"; duration cut to {sweep.duration_s:g} s" if sweep.duration_s is not None else ""),
        f"* grid: " + ("; ".join(f"`{k}` = {', '.join(format_value(v) for v in vals)}" for k, vals in sweep.grid)
                       or "none"),
        f"* variants: " + ("; ".join(f"**{n}** ({', '.join(f'`{k}` = {format_value(v)}' for k, v in ov.items())})"
                                     for n, ov in sweep.variants.items() if n) or "none"),
        f"* seeds: " + (f"{len(sweep.seeds)} (`{sweep.seed_key}` = "
                        f"{', '.join(str(s) for s in sweep.seeds)})" if sweep.seed_key else "none"),
        f"* runs: {len(sweep.runs)}: {n_ok} ok, {n_err} failed, {n_miss} not run yet"
        + (f" ({foreign} rows of other configurations in results.csv ignored)" if foreign else ""),
        f"* safety radius r = {', '.join(f'{r:g}' for r in rs) or '?'}; a violation is a pair-tick "
        f"(two active robots at one logged tick) closer than r, from trajectory.parquet",
        "",
    ]
    head = [f"`{k}`" for k in sweep.grid_keys] + (["variant"] if any(c.variant for c in cells) else []) + [
        "runs", "runs with violations", "total violations", "min separation", "mean final max path error",
        "mean abs u_safe", "mean omega^2"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in cells:
        vals = [format_value(c.values[k]) for k in sweep.grid_keys]
        if any(x.variant for x in cells):
            vals.append(c.variant)
        runs = f"{c.runs}" + (f" (+{c.errors} failed)" if c.errors else "") + \
               (f" (+{c.missing} to run)" if c.missing else "")
        vals += [runs, f"{c.with_violations}" if c.runs else "-", f"{c.violations}" if c.runs else "-",
                 _num(c.min_separation), _num(_mean(c.path_error)), _num(_mean(c.effort), ".4f"),
                 _num(_mean(c.omega_sq), ".4f")]
        lines.append("| " + " | ".join(vals) + " |")
    lines.append("")
    lines += _distribution(sweep, cells)
    if plots:
        lines += ["## Plots", ""] + [f"![{p.stem}]({p.name})" for p in plots] + [""]
    msgs = [m for c in cells for m in c.messages]
    if msgs:
        lines += ["## Failed runs", ""] + [f"* {m}" for m in msgs[:50]]
        if len(msgs) > 50:
            lines.append(f"* ... and {len(msgs) - 50} more (results.csv)")
        lines.append("")
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def quantile(xs: list, q: float) -> float:
    """The q-quantile (linear interpolation) of the finite values of xs; NaN for none."""
    xs = sorted(x for x in xs if math.isfinite(x))
    if not xs:
        return math.nan
    k = q * (len(xs) - 1)
    lo = int(math.floor(k))
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (k - lo)


def _distribution(sweep: Sweep, cells: list[Cell]) -> list[str]:
    """The runs' min separations per cell: not only how many fell below r, but how close the
    rest came (quantiles over the seeds) and the guarantee's void ticks."""
    head = [f"`{k}`" for k in sweep.grid_keys] + (["variant"] if any(c.variant for c in cells) else []) + [
        "runs", "min", "5 %", "25 %", "median", "max", "runs within r + 1 m", "mean infeasible robot-ticks"]
    out = ["## Distribution of the runs' min separation", "",
           "Each run's closest approach of two active robots, over its seeds (quantiles interpolate between "
           "runs); `min_separation.hist.png` shows the histograms.", "",
           "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in cells:
        vals = [format_value(c.values[k]) for k in sweep.grid_keys]
        if any(x.variant for x in cells):
            vals.append(c.variant)
        r = min(c.r) if c.r else math.nan
        near = sum(1 for m in c.min_seps if math.isfinite(m) and m < r + 1.0)
        vals += [f"{c.runs}"] + [_num(quantile(c.min_seps, q)) for q in (0.0, 0.05, 0.25, 0.5, 1.0)] + [
            f"{near}" if c.runs else "-", _num(_mean(c.infeasible), ".1f")]
        out.append("| " + " | ".join(vals) + " |")
    return out + [""]


def _plots(sweep: Sweep, cells: list[Cell], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    x_key = sweep.report_x or sweep.grid_keys[0]
    others = [k for k in sweep.grid_keys if k != x_key]
    x_vals = dict(sweep.grid)[x_key]
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x_vals)
    xpos = {format_value(v): (float(v) if numeric else i) for i, v in enumerate(x_vals)}
    variants = list(sweep.variants)
    combos: list[tuple] = []
    for c in cells:
        key = tuple(format_value(c.values[k]) for k in others)
        if key not in combos:
            combos.append(key)
    lines: dict[tuple, list[Cell]] = {}
    for c in cells:
        lines.setdefault((tuple(format_value(c.values[k]) for k in others), c.variant), []).append(c)
    rs = sorted({r for c in cells for r in c.r if math.isfinite(r)})
    one_r = len(rs) == 1

    def legend(ax):
        handles = [Line2D([], [], color=_COLOURS[i % len(_COLOURS)], marker="o",
                          label=", ".join(f"{k} = {v}" for k, v in zip(others, combo)))
                   for i, combo in enumerate(combos) if others]
        handles += [Line2D([], [], color="k", linestyle=_STYLES[i % len(_STYLES)], label=v)
                    for i, v in enumerate(variants) if v]
        if handles:
            ax.legend(handles=handles, fontsize=8, loc="best")

    def draw(ax, value, r_line: bool = False):
        for (combo, var), cs in lines.items():
            pts = sorted((xpos[format_value(c.values[x_key])], value(c)) for c in cs)
            pts = [(x, y) for x, y in pts if math.isfinite(y)]
            if not pts:
                continue
            ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", markersize=4,
                    color=_COLOURS[combos.index(combo) % len(_COLOURS)],
                    linestyle=_STYLES[variants.index(var) % len(_STYLES)])
        if not numeric:
            ax.set_xticks(list(xpos.values()), list(xpos))
        ax.set_xlabel(x_key)
        ax.grid(True, alpha=0.3)

    files = []
    n_seeds = len(sweep.seeds)
    # lengths: metres for JSBSim aircraft, the seed's unit L for the kinematic backend (docs/scenarios.md)
    length = "m" if str(sweep.base.get("scenario", {}).get("backend", "unicycle")) == "jsbsim" else "L"
    # violations
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 7), sharex=True)
    draw(a1, lambda c: c.with_violations / c.runs if c.runs else math.nan)
    a1.set_ylabel(f"runs with a violation\n(fraction of {n_seeds} seed{'s' * (n_seeds > 1)}, dimensionless)")
    a1.set_ylim(-0.05, 1.05)
    draw(a2, lambda c: c.violations / c.runs if c.runs else math.nan)
    a2.set_yscale("symlog", linthresh=1.0)
    top = max([c.violations / c.runs for c in cells if c.runs] + [0.0])
    a2.set_ylim(0.0, max(10.0, 3.0 * top))
    a2.set_ylabel("pair-ticks closer than r\n(mean count per run)")
    a1.set_title(f"{sweep.name}: separation violations")
    legend(a1)
    files.append(_save(plt, fig, out / "violations.png"))
    # min separation
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    if one_r:
        draw(ax, lambda c: c.min_separation)
        ax.axhline(rs[0], color="r", linewidth=1.2, linestyle=(0, (1, 1)))
        ax.annotate(f"r = {rs[0]:g}", xy=(0.01, rs[0]), xycoords=("axes fraction", "data"),
                    color="r", fontsize=8, va="bottom")
        ax.set_ylabel(f"min separation ({length}; smallest over {n_seeds} seed{'s' * (n_seeds > 1)})")
    else:  # r varies over the sweep: separation in units of each run's r
        draw(ax, lambda c: c.min_separation / min(c.r) if c.r else math.nan)
        ax.axhline(1.0, color="r", linewidth=1.2, linestyle=(0, (1, 1)))
        ax.set_ylabel(f"min separation / r (dimensionless; smallest over {n_seeds} seed{'s' * (n_seeds > 1)})")
    ax.set_title(f"{sweep.name}: closest approach")
    legend(ax)
    files.append(_save(plt, fig, out / "min_separation.png"))
    # distribution of min separation, one histogram per cell
    seps = [x for c in cells for x in c.min_seps if math.isfinite(x)]
    if seps:
        fig, ax = plt.subplots(figsize=(7.5, 4.5))
        lo, hi = min(seps + rs), max(seps + rs)
        bins = [lo + (hi - lo) * k / 40 for k in range(41)] if hi > lo else 10
        for k, c in enumerate(cells):
            xs = [x for x in c.min_seps if math.isfinite(x)]
            if xs:
                label = ", ".join([f"{kk} = {format_value(c.values[kk])}" for kk in others] + ([c.variant] if c.variant else []))
                ax.hist(xs, bins=bins, histtype="step", linewidth=1.4, color=_COLOURS[k % len(_COLOURS)],
                        label=f"{label or 'runs'} ({len(xs)})")
        for rr in rs:
            ax.axvline(rr, color="r", linewidth=1.2, linestyle=(0, (1, 1)))
        ax.set_xlabel(f"run's min separation ({length})")
        ax.set_ylabel("runs (count)")
        ax.set_title(f"{sweep.name}: distribution of min separation (r dotted)")
        ax.legend(fontsize=8, loc="upper left")
        files.append(_save(plt, fig, out / "min_separation.hist.png"))
    # path error and effort
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(7.5, 9), sharex=True)
    draw(a1, lambda c: _mean(c.path_error))
    a1.set_ylabel("final max |phi| (dimensionless)\nmean over seeds")
    draw(a2, lambda c: _mean(c.omega_sq))
    a2.set_ylabel("mean omega^2 (rad^2/s^2)\nmean over seeds")
    draw(a3, lambda c: _mean(c.effort))  # unclipped C3BF correction: spikes near Lg h = 0
    a3.set_yscale("symlog", linthresh=1e-3)
    a3.set_ylabel("mean |u_safe| (rad/s)\nmean over seeds")
    a1.set_title(f"{sweep.name}: path error and avoidance effort")
    legend(a1)
    files.append(_save(plt, fig, out / "effort.png"))
    return files


def _save(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
