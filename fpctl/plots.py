"""Figures of the paper (Figs. 1–9) and animations, drawn from plain data.

Every function takes what it draws (rollouts, per-episode metrics, logs, fronts)
and a path, and writes the file atomically; none runs an experiment. matplotlib
is imported only when a figure is drawn; animations reuse the environment's
frame (:func:`fpctl.env.render.render_arm`).
"""

from __future__ import annotations

import io
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np

from fpctl._io import write_atomic
from fpctl.errors import FpctlError
from fpctl.metrics import CATALOGUE

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Mapping, Sequence

    from matplotlib.axes import Axes

__all__ = ["CURVE_METRICS", "FIG8_METRICS", "NotAResultsFolder", "fig6", "fig7", "fig8", "fig9", "gif",
           "learning_curves", "read_compare_folder", "read_evals", "read_robustness_folder", "robustness_figure",
           "robustness_figures", "training_figures"]

#: The panels of :func:`learning_curves`: the metric (a column of ``evals.csv``, as the catalogue names it).
CURVE_METRICS = ("pos_error", "force_error", "contact_ratio", "ret")

#: Fig. 8's panels: the metric (an :class:`~fpctl.metrics.EpisodeMetrics` field, a column of ``episodes.csv``),
#: its axis label and its scale (``log``, or ``zoom`` on the controllers that reach the wall).
FIG8_METRICS = tuple((m, CATALOGUE[m].title, scale) for m, scale in (("pos_error", "log"), ("force_error", "log"),
                                                                       ("contact_ratio", "zoom"), ("ret", "zoom")))


class NotAResultsFolder(FpctlError, ValueError):
    """A folder that does not hold what a figure is drawn from; the message names the folder and what is missing."""


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format=Path(path).suffix.lstrip(".") or "png", dpi=120, bbox_inches="tight")
    write_atomic(Path(path), buf.getvalue())
    _plt().close(fig)


def fig8(results, path) -> None:
    """Fig. 8: box plots of position error, force error, contact ratio and return per controller.

    The errors are on logarithmic axes (the controllers differ by orders of
    magnitude); contact ratio and return are zoomed on the controllers that reach
    the wall, and a controller far below that range is marked at the bottom edge
    with its median.
    """
    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(15, 4.0), layout="constrained")
    names = list(results)
    for ax, (m, label, scale) in zip(axes, FIG8_METRICS):
        data = [np.array([getattr(e, m) for e in results[n].episodes], dtype=float) for n in names]
        data = [d[np.isfinite(d)] for d in data]
        if scale == "log":
            floor = min((d[d > 0].min() for d in data if (d > 0).any()), default=1e-6)
            data = [np.maximum(d, floor) for d in data]  # a zero error sits on the axis' floor
            ax.set_yscale("log")
            _plain_log_ticks(ax.yaxis)
        ax.boxplot(data, showmeans=True, widths=0.6)
        if scale == "zoom":
            _zoom_on_the_working(ax, data, names)
        ax.set_xticks(range(1, len(names) + 1), names, rotation=35, ha="right", rotation_mode="anchor")
        ax.set_title(label)
        ax.grid(alpha=0.3, which="both" if scale == "log" else "major")
    counts = {n: len(results[n].episodes) for n in names}
    base = min(counts.values())
    more = ", ".join(f"{n}: {c}" for n, c in counts.items() if c != base)
    fig.suptitle(f"Evaluation over {base} episodes per controller (task §7)"
                 + (f"; {more} (the policies of several training seeds)" if more else ""))
    _save(fig, path)


def read_compare_folder(folder: str | Path) -> dict[str, SimpleNamespace]:
    """What :func:`fig8` draws, from the results folder that ``fpctl compare --out FOLDER`` wrote.

    Returns
    -------
    dict
        ``{controller: namespace(episodes=[namespace(pos_error=..., ...), ...])}``: the
        :data:`FIG8_METRICS` of every row of ``episodes.csv``, the controllers in the file's order.
        The file holds each float's ``repr``, so the values are the episodes' own and
        ``fig8(read_compare_folder(folder), path)`` draws the compare's ``fig8.png`` again.

    Raises
    ------
    NotAResultsFolder
        ``folder`` is missing, lacks ``episodes.csv`` or ``summary.json``, or its ``episodes.csv``
        is not a CSV file, lacks a column Fig. 8 draws, has a row that is not numbers or has no row:
        one line naming which.
    """
    import csv

    folder = Path(folder)
    _require(folder, ("episodes.csv", "summary.json"), "fpctl compare --out")
    path = folder / "episodes.csv"
    try:
        rows = list(csv.DictReader(io.StringIO(path.read_text(encoding="utf-8"), newline="")))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise NotAResultsFolder(f"{path}: not a CSV file ({type(exc).__name__})") from None
    needed = ["controller", *(m for m, _, _ in FIG8_METRICS)]
    missing = [c for c in needed if rows and c not in rows[0]]
    if missing:
        raise NotAResultsFolder(f"{path}: no column {', '.join(missing)} (is it the episodes.csv of "
                                "fpctl compare --out?)")
    results: dict[str, SimpleNamespace] = {}
    for line, row in enumerate(rows, start=2):
        try:
            values = {m: float(row[m]) for m, _, _ in FIG8_METRICS}
        except (TypeError, ValueError):
            raise NotAResultsFolder(f"{path}: line {line} is not a row of numbers") from None
        results.setdefault(row["controller"], SimpleNamespace(episodes=[])).episodes.append(SimpleNamespace(**values))
    if not results:
        raise NotAResultsFolder(f"{path}: no episodes")
    return results


def _require(folder: Path, files: Sequence[str], writer: str) -> None:
    """Raise :class:`NotAResultsFolder` naming what of ``files`` ``folder`` lacks (``writer`` writes them)."""
    if not folder.is_dir():
        raise NotAResultsFolder(f"{folder}: no such folder (give a results folder of {writer})")
    missing = [f for f in files if not (folder / f).is_file()]
    if missing:
        raise NotAResultsFolder(f"{folder}: no {', '.join(missing)} (is it a results folder of {writer}?)")


def _plain_log_ticks(axis) -> None:
    """Tick labels of a logarithmic axis as plain numbers (0.02, 0.5, 10), at 1, 2 and 5 of each decade."""
    from matplotlib.ticker import FuncFormatter, LogLocator

    plain = FuncFormatter(lambda v, _: f"{v:g}")
    axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    axis.set_minor_locator(LogLocator(subs=(3.0, 4.0, 6.0, 7.0, 8.0, 9.0)))
    axis.set_major_formatter(plain)
    axis.set_minor_formatter(FuncFormatter(lambda v, _: ""))


def _zoom_on_the_working(ax, data, names) -> None:
    """Limit the y axis to the controllers whose median is within the upper half of the medians' range; mark
    the others at the bottom edge with their median."""
    med = np.array([np.median(d) if d.size else np.nan for d in data])
    hi, lo = np.nanmax(med), np.nanmin(med)
    working = [d for d, mm in zip(data, med) if mm >= lo + 0.5 * (hi - lo)]
    if len(working) == len(data):
        return
    low = min(np.percentile(d, 1) for d in working if d.size)
    top = max(d.max() for d in working if d.size)
    pad = 0.08 * (top - low) or 0.01 * abs(top) or 1.0
    bottom = low - pad
    ax.set_ylim(bottom, top + pad)
    for i, (mm, n) in enumerate(zip(med, names), start=1):
        if mm < bottom:
            ax.annotate(f"{n}\n{mm:.4g} ▼", (i, bottom), xytext=(0, 4), textcoords="offset points", ha="center",
                        va="bottom", fontsize=8, color="tab:red")


def fig6(arm, rollout, config, path, title: str = "") -> None:
    """Fig. 6: the EE path coloured by time with the arm drawn, and F_x(t)."""
    plt = _plt()
    fig, (ax, axf) = plt.subplots(1, 2, figsize=(11, 4.4), gridspec_kw={"width_ratios": [1.1, 1]},
                                  layout="constrained")
    t_move = _motion_time(rollout)  # the path's colours span the time it moves, not the whole episode
    sc = ax.scatter(rollout.x, rollout.y, c=np.minimum(rollout.t, t_move), s=6, cmap="viridis", vmin=0.0,
                    vmax=t_move)
    fig.colorbar(sc, ax=ax, label="t (s)")
    ax.set_title(f"EE path, coloured until it stops ({t_move:.2f} s)", fontsize=10)
    for k, alpha in ((0, 0.35), (len(rollout.x) // 10, 0.6), (len(rollout.x) - 1, 1.0)):
        pts = arm.points(rollout.q[k])
        ax.plot(pts[:, 0], pts[:, 1], "-o", color="tab:blue", alpha=alpha, lw=3)
    ax.axvline(config.wall.x, color="k", lw=2)
    ax.axvspan(config.wall.x, config.wall.x + 0.1, color="0.85")
    ax.plot([config.wall.x], [rollout.extra.get("target_y", config.task.target_y)], "r*", ms=14, label="target")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="lower left")
    axf.plot(rollout.t, rollout.F_x, label="F_x")
    axf.axhline(config.task.target_force, color="r", ls="--", label="F_x*")
    axf.set_xlabel("t (s)")
    axf.set_ylabel("F_x (N)")
    axf.legend()
    axf.grid(alpha=0.3)
    fig.suptitle(title)
    _save(fig, path)


def _motion_time(rollout) -> float:
    """When the end effector has covered 99 % of its path (s): the time worth a colour scale."""
    p = np.column_stack([rollout.x, rollout.y])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    if arc[-1] <= 0.0:
        return float(rollout.t[-1])
    k = int(np.searchsorted(arc, 0.99 * arc[-1]))
    return float(max(rollout.t[min(k, len(rollout.t) - 1)], 5 * rollout.dt))


def fig7(rollout, config, path, title: str = "") -> None:
    """Fig. 7: x(t), y(t), F_x(t) with the contact onset marked, and the onset zoomed in on F_x."""
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True, layout="constrained")
    contact = np.abs(rollout.F_x) > config.task.contact_threshold
    onset = rollout.t[np.argmax(contact)] if contact.any() else None
    ty = rollout.extra.get("target_y", config.task.target_y)
    panels = ((axes[0], rollout.x, config.wall.x, "x (m)", "wall x_wall"),
              (axes[1], rollout.y, ty, "y (m)", "target y*"),
              (axes[2], rollout.F_x, config.task.target_force, "F_x (N)", "target F_x*"))
    for ax, data, ref, label, ref_label in panels:
        ax.plot(rollout.t, data, label=label.split(" ")[0])
        ax.axhline(ref, color="r", ls="--", lw=1, label=ref_label)
        if onset is not None:
            ax.axvline(onset, color="k", ls=":", lw=1, label=f"contact onset {onset:.2f} s")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right" if ax is not axes[0] else "lower right", fontsize=8)
    if onset is not None:  # the impact and the settling, which the 5 s axis squeezes into a few pixels
        ins = axes[2].inset_axes([0.42, 0.12, 0.3, 0.62])
        window = (rollout.t >= onset - 0.05) & (rollout.t <= onset + 0.4)
        ins.plot(rollout.t[window], rollout.F_x[window])
        ins.axhline(config.task.target_force, color="r", ls="--", lw=1)
        ins.axvline(onset, color="k", ls=":", lw=1)
        ins.set_title("onset, zoomed", fontsize=8)
        ins.tick_params(labelsize=7)
        ins.grid(alpha=0.3)
        axes[2].indicate_inset_zoom(ins, edgecolor="0.4")
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(title)
    _save(fig, path)


def gif(arm, rollout, config, path, fps: int = 25) -> None:
    """An animation of the arm (every 4th control step at 25 fps = real time)."""
    from PIL import Image

    from fpctl.env.render import render_arm

    step = max(1, int(round(1.0 / (fps * rollout.dt))))
    target_y = rollout.extra.get("target_y", config.task.target_y)
    frames = [Image.fromarray(render_arm(arm.points(rollout.q[k]), float(rollout.F_x[k]), config.wall.x, target_y))
              for k in range(0, len(rollout.x), step)]
    buf = io.BytesIO()
    frames[0].save(buf, format="GIF", save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0)
    write_atomic(Path(path), buf.getvalue())


def training_figures(runs: list, out) -> list:
    """Figs. 1–5 from training logs: per-episode return, position error, force error, contact
    ratio (mean ± std over the runs), and the greedy evaluations against steps."""
    import csv

    plt = _plt()
    out = Path(out)
    logs, evals = [], []
    for r in runs:
        r = Path(r)
        logs.append(list(csv.DictReader(io.StringIO((r / "episodes.csv").read_text()))))
        evals.append(list(csv.DictReader(io.StringIO((r / "evals.csv").read_text()))))
    written = []
    n = min(len(rows) for rows in logs)
    for fig_no, (key, label) in enumerate([("return", "episode return"),
                                           *((m, CATALOGUE[m].title) for m in ("pos_error", "force_error",
                                                                               "contact_ratio"))], start=1):
        data = np.array([[float(row[key]) for row in rows[:n]] for rows in logs])
        mean, std = data.mean(axis=0), data.std(axis=0)
        ep = np.arange(1, n + 1)
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.plot(ep, mean, label=f"mean over {len(runs)} seed(s)")
        ax.fill_between(ep, mean - std, mean + std, alpha=0.3, label="± std")
        ax.set_xlabel("training episode")
        ax.set_ylabel(label)
        ax.set_title(f"Fig. {fig_no}: {label} per training episode")
        ax.grid(alpha=0.3)
        ax.legend()
        path = out / f"fig{fig_no}_{key}.png"
        _save(fig, path)
        written.append(path)
    m = min(len(rows) for rows in evals)
    if m:
        fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
        steps = np.array([float(row["step"]) for row in evals[0][:m]])
        for ax, (key, label) in zip(axes, [("return", "return"),
                                           *((m, CATALOGUE[m].title) for m in ("pos_error", "contact_ratio"))]):
            data = np.array([[float(row[key]) for row in rows[:m]] for rows in evals])
            for d in data:
                ax.plot(steps, d, alpha=0.35, lw=1)
            ax.plot(steps, data.mean(axis=0), color="k", lw=2, label="mean")
            ax.set_xlabel("environment steps")
            ax.set_title(f"greedy {label}")
            ax.grid(alpha=0.3)
        marked = _mark_height_offsets(axes[1], runs, evals, m)
        axes[0].legend()
        if marked:
            axes[1].legend(fontsize=7)
        fig.suptitle("Fig. 5: greedy evaluation during training"
                     + (f" ({marked} of {len(runs)} run(s) held a height offset)" if marked else ""))
        path = out / "fig5_greedy_eval.png"
        _save(fig, path)
        written.append(path)
    return written


def read_evals(run: Path | str) -> dict[int, dict[str, float]]:
    """A run's greedy evaluations (``evals.csv``) by step: ``{step: {metric: value}}``, the return as ``ret``.

    Raises
    ------
    NotAResultsFolder
        The folder has no ``evals.csv``, or one without a ``step`` column.
    """
    import csv

    path = Path(run) / "evals.csv"
    try:
        rows = list(csv.DictReader(io.StringIO(path.read_text())))
    except OSError:
        raise NotAResultsFolder(f"{run}: no evals.csv (a training run folder of fpctl train --out)") from None
    if rows and "step" not in rows[0]:
        raise NotAResultsFolder(f"{path}: no step column (not a training run's evals.csv)")
    return {int(float(r["step"])): {("ret" if k == "return" else k): float(v) for k, v in r.items()
                                     if k != "step" and v not in ("", None)} for r in rows}


def learning_curves(groups: Mapping[str, Sequence[Path | str]], path, *,
                    reference: Mapping[str, float] | None = None, reference_label: str = "",
                    metrics: Sequence[str] = CURVE_METRICS, title: str = "") -> dict[str, dict[str, list]]:
    """Learning curves over training seeds: each group's greedy evaluations against steps, the mean over its
    runs and the 95 % bootstrap interval of that mean (:func:`fpctl.metrics.mean_interval`), one panel a metric.

    A group's curve runs over the steps every one of its runs has evaluated. ``reference`` draws a value per
    metric as a dashed line (e.g. the paper's Table 1, labelled ``reference_label``). Returns what is drawn,
    ``{group: {"steps": [...], metric: [(mean, low, high), ...]}}``.
    """
    from fpctl.metrics import mean_interval

    plt = _plt()
    drawn: dict[str, dict[str, list]] = {}
    cols = 2 if len(metrics) > 1 else 1
    rows = -(-len(metrics) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6.2 * cols, 3.6 * rows), squeeze=False, layout="constrained")
    for k, (name, runs) in enumerate(groups.items()):
        evals = [read_evals(r) for r in runs]
        steps = sorted(set.intersection(*(set(e) for e in evals))) if evals else []
        drawn[name] = {"steps": steps}
        for ax, m in zip(axes.flat, metrics):
            stats = [mean_interval([e[t].get(m, np.nan) for e in evals]) for t in steps]
            drawn[name][m] = stats
            if not steps:
                continue
            mean, low, high = (np.array(c) for c in zip(*stats))
            ax.plot(steps, mean, color=f"C{k}", lw=1.8, label=f"{name} ({len(runs)} seed{'s' * (len(runs) != 1)})")
            if len(runs) > 1:
                ax.fill_between(steps, low, high, color=f"C{k}", alpha=0.2)
    last = max((t for d in drawn.values() for t in d["steps"]), default=0)
    for ax, m in zip(axes.flat, metrics):
        if reference and m in reference:
            ax.axhline(reference[m], color="k", ls="--", lw=1, label=reference_label or None)
        label = CATALOGUE[m].title
        if m in ("pos_error", "force_error"):
            ax.set_yscale("log")
        else:  # contact and return: zoomed past the first fifth, where every run has left its random start
            late = [v for d in drawn.values() for t, st in zip(d["steps"], d[m]) if t > 0.2 * last
                    for v in st[1:] if np.isfinite(v)] + ([reference[m]] if reference and m in reference else [])
            if late:
                lo, hi = min(late), max(late)
                pad = 0.1 * (hi - lo) or 0.01 * abs(hi) or 0.01
                ax.set_ylim(lo - pad, hi + pad)
                label += f" (axis fitted past {0.2 * last:,.0f} steps)"
        ax.set_xlabel("environment steps")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(metrics):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=8)
    fig.suptitle(title or "greedy evaluations during training: mean over seeds, 95 % bootstrap band")
    _save(fig, path)
    return drawn


def _mark_height_offsets(ax: Axes, runs: list, evals: list[list[dict]], m: int) -> int:
    """Shade on ``ax`` each stretch in which a run's greedy policy held a height offset
    (:func:`fpctl.metrics.height_offsets`); the number of runs that did."""
    from fpctl.metrics import OFFSET_HEIGHT, height_offsets

    marked = 0
    for k, (run, rows) in enumerate(zip(runs, evals)):
        stretches = height_offsets(rows[:m])
        for j, (first, last) in enumerate(stretches):
            ax.axvspan(float(rows[first]["step"]), float(rows[last]["step"]), color=f"C{k}", alpha=0.15,
                       label=f"{Path(run).name}: pressing {OFFSET_HEIGHT * 1000:.0f}+ mm off y*" if j == 0 else None)
        marked += bool(stretches)
    return marked


def fig9(fronts: Mapping[str, Sequence[dict]], path, *, knees: Mapping[str, int],
         paper_range: Mapping[str, tuple[float, float]], labels: Mapping[str, str] | None = None) -> None:
    """Fig. 9: the position–force Pareto fronts, coloured by ``w_p``, knees marked.

    Parameters
    ----------
    fronts : dict
        ``{family: [{"w_p", "pos_error", "force_error", ...}, ...]}``, as
        :func:`fpctl.sweep.collect` gives them.
    path : path
        Where to write the figure.
        Rows with a ``ci`` entry (95 % intervals over training seeds) get error bars.
    knees : dict
        ``{family: index of its knee in fronts[family]}`` (:func:`fpctl.sweep.knee`).
    paper_range : dict
        ``{"pos_error": (low, high), "force_error": (low, high)}``: the paper's
        reported range, drawn as a shaded box.
    labels : dict, optional
        The legend's name of each family (default: the family's key).

    Notes
    -----
    Both axes are logarithmic: the families differ by orders of magnitude.
    """
    from matplotlib.colors import Normalize
    from matplotlib.patches import Rectangle

    labels = labels or {}
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    norm = Normalize(0.0, 1.0)
    markers = {"sac": "o", "conditioned": "s", "mpc": "^"}
    lines = {"sac": "tab:blue", "conditioned": "tab:orange", "mpc": "0.4"}
    styles = {"sac": "-", "conditioned": "--", "mpc": ":"}
    (p0, p1), (f0, f1) = paper_range["pos_error"], paper_range["force_error"]
    ax.add_patch(Rectangle((p0, f0), p1 - p0, f1 - f0, color="tab:red", alpha=0.25, label="paper's range"))
    sc = None
    for family, rows in fronts.items():
        pos = np.array([r["pos_error"] for r in rows])
        force = np.array([r["force_error"] for r in rows])
        w = np.array([r["w_p"] for r in rows])
        ax.plot(pos, force, ls=styles.get(family, "-"), color=lines.get(family, "0.5"), lw=1.2, zorder=1)
        if any(r.get("ci") for r in rows):  # 95 % intervals over training seeds
            err = [[[v - r["ci"][m][0] if m in r.get("ci", {}) else 0.0 for r, v in zip(rows, vals)],
                    [r["ci"][m][1] - v if m in r.get("ci", {}) else 0.0 for r, v in zip(rows, vals)]]
                   for m, vals in (("pos_error", pos), ("force_error", force))]
            ax.errorbar(pos, force, xerr=err[0], yerr=err[1], fmt="none", ecolor=lines.get(family, "0.5"),
                        alpha=0.5, lw=0.9, capsize=2, zorder=1)
        sc = ax.scatter(pos, force, c=w, cmap="viridis", norm=norm, marker=markers.get(family, "o"), s=60,
                        edgecolors="k", linewidths=0.5, zorder=2, label=labels.get(family, family))
        k = knees[family]
        ax.scatter([pos[k]], [force[k]], s=260, facecolors="none", edgecolors="tab:red", linewidths=1.8, zorder=3)
        offset = {"sac": (28, 26), "conditioned": (-40, -34), "mpc": (34, 16)}.get(family, (28, 26))
        ax.annotate(f"knee ({family}) w_p={w[k]:g}", (pos[k], force[k]), xytext=offset, textcoords="offset points",
                    fontsize=8, color="tab:red", ha="left" if offset[0] > 0 else "right",
                    arrowprops={"arrowstyle": "-", "color": "tab:red", "lw": 0.8, "shrinkB": 9},
                    bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none", "alpha": 0.8})
    if sc is not None:
        fig.colorbar(sc, ax=ax, label="position weight w_p")
    from matplotlib.ticker import FuncFormatter, LogLocator

    ax.set_xscale("log")
    ax.set_yscale("log")
    plain = FuncFormatter(lambda v, _: f"{v:g}")
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
        axis.set_major_formatter(plain)
        axis.set_minor_formatter(plain)
    ax.set_xlabel(CATALOGUE["pos_error"].title)
    ax.set_ylabel(CATALOGUE["force_error"].title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize=8)
    ax.set_title("Position–force trade-off (Fig. 9), greedy, task §7 protocol")
    _save(fig, path)


def robustness_figure(report: Mapping, metric: str, label: str, path) -> None:
    """One metric against each perturbation's magnitude: a panel per family, a line per controller.

    Parameters
    ----------
    report : dict
        What :func:`fpctl.robustness.collect` gives: ``controllers``, ``families``
        (each with ``label``, ``magnitudes``, ``nominal``, ``log``), ``scenarios``
        and ``rows`` (each with ``controller``, ``family``, ``magnitude`` and
        ``metrics[metric]`` = ``{"mean", "low", "high"}``).
    metric, label : str
        The metric's key and its axis label.
    path : path
        Where to write the figure.

    Notes
    -----
    The band is the 95 % bootstrap interval of the mean; the nominal plant is the
    dotted line. Whole scenarios share the last panel, one marker per controller.
    Errors spanning decades are drawn on a logarithmic axis.
    """
    plt = _plt()
    ctrls = list(report["controllers"])
    colours = {c: plt.get_cmap("tab10")(i % 10) for i, c in enumerate(ctrls)}
    fams = list(report["families"].items())
    scenarios = [s["name"] for s in report.get("scenarios", [])]
    n = len(fams) + (1 if scenarios else 0)
    cols = min(3, n)
    rows_ = -(-n // cols)
    fig, axes = plt.subplots(rows_, cols, figsize=(4.6 * cols, 3.4 * rows_), squeeze=False, sharey=True)
    flat = list(axes.ravel())
    by = {(r["controller"], r["family"], str(r["magnitude"])): r["metrics"][metric] for r in report["rows"]}
    values = [m["mean"] for m in by.values() if m.get("mean") is not None]
    log_y = metric in ("force_error", "pos_error") and values and min(values) > 0 and max(values) / min(values) > 30

    def draw(ax, name, mags, x):
        for c in ctrls:
            ms = [by.get((c, name, str(m))) or {} for m in mags]
            y = np.array([np.nan if m.get("mean") is None else m["mean"] for m in ms], dtype=float)
            lo = np.array([np.nan if m.get("low") is None else m["low"] for m in ms], dtype=float)
            hi = np.array([np.nan if m.get("high") is None else m["high"] for m in ms], dtype=float)
            ax.plot(x, y, "o-", color=colours[c], lw=1.4, ms=4, label=c)
            ax.fill_between(x, lo, hi, color=colours[c], alpha=0.15, lw=0)

    for ax, (name, fam) in zip(flat, fams):
        mags = list(fam["magnitudes"])
        numeric = all(isinstance(m, (int, float)) for m in mags)
        x = np.array(mags, dtype=float) if numeric else np.arange(len(mags), dtype=float)
        draw(ax, name, mags, x)
        if not numeric:
            ax.set_xticks(x, [str(m) for m in mags])
        if numeric and fam.get("log"):
            ax.set_xscale("log")
        nominal = fam["nominal"]
        if nominal in mags:
            xn = float(nominal) if numeric else float(mags.index(nominal))
            ax.axvline(xn, color="0.3", ls=":", lw=1.2)
            ax.annotate("nominal", (xn, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -12),
                        textcoords="offset points", fontsize=8, color="0.3")
        ax.set_xlabel(fam["label"])
        ax.set_title(name)
    if scenarios:
        ax = flat[len(fams)]
        width = 0.8 / max(1, len(ctrls))
        for i, c in enumerate(ctrls):
            ms = [by.get((c, "scenario", s)) or {} for s in scenarios]
            x = np.arange(len(scenarios)) - 0.4 + width * (i + 0.5)
            y = np.array([np.nan if m.get("mean") is None else m["mean"] for m in ms], dtype=float)
            err = np.array([[0.0 if m.get("low") is None else m["mean"] - m["low"] for m in ms],
                            [0.0 if m.get("high") is None else m["high"] - m["mean"] for m in ms]])
            ax.errorbar(x, y, yerr=np.nan_to_num(err), fmt="o", color=colours[c], ms=5, capsize=2)
        ax.set_xticks(np.arange(len(scenarios)), scenarios)
        ax.set_xlim(-0.6, len(scenarios) - 0.4)
        ax.set_title("whole scenarios")
    for i, ax in enumerate(flat[:n]):
        if log_y:
            ax.set_yscale("log")
        if i % cols == 0:
            ax.set_ylabel(label)
        ax.yaxis.set_tick_params(labelleft=True)
        ax.grid(alpha=0.3, which="both" if log_y else "major")
    for ax in flat[n:]:
        ax.set_visible(False)
    handles, names_ = flat[0].get_legend_handles_labels()
    fig.legend(handles, names_, loc="upper center", ncol=len(ctrls), frameon=False, bbox_to_anchor=(0.5, 1.02))
    p = report.get("protocol", {})
    fig.suptitle(f"{label} as the plant departs from the told task ({p.get('episodes', '?')} episodes a point, "
                 "95 % bootstrap band)", y=1.06)
    fig.tight_layout()
    _save(fig, path)


def robustness_figures(report: Mapping, labels: Mapping[str, str], out: str | Path) -> list[Path]:
    """One :func:`robustness_figure` per metric of ``labels`` (``{metric: axis label}``), as
    ``out/robustness_<metric>.png``; their paths."""
    paths = []
    for metric, label in labels.items():
        path = Path(out) / f"robustness_{metric}.png"
        robustness_figure(report, metric, label, path)
        paths.append(path)
    return paths


def read_robustness_folder(folder: str | Path, metrics: Sequence[str]) -> dict[str, Any]:
    """What :func:`robustness_figures` draws, from the results folder that ``fpctl robustness --out FOLDER``
    wrote: its ``robustness.json`` (the report of :func:`fpctl.robustness.collect`), checked for every entry
    the figures of ``metrics`` read.

    Raises
    ------
    NotAResultsFolder
        ``folder`` is missing or lacks ``robustness.json``, or the file is not JSON or lacks an entry
        the figures read (naming the first such): one line.
    """
    import json

    folder = Path(folder)
    _require(folder, ("robustness.json",), "fpctl robustness --out")
    path = folder / "robustness.json"
    try:
        report = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise NotAResultsFolder(f"{path}: not JSON ({type(exc).__name__})") from None
    what = _robustness_gap(report, metrics)
    if what:
        raise NotAResultsFolder(f"{path}: {what} (is it the robustness.json of fpctl robustness --out?)")
    return report


def _robustness_gap(report: Any, metrics: Sequence[str]) -> str:
    """What of a robustness report :func:`robustness_figure` would miss (``""``: nothing)."""
    if not isinstance(report, dict):
        return "not a JSON object"
    for key, kind in (("controllers", list), ("families", dict), ("rows", list)):
        if not isinstance(report.get(key), kind):
            return f"no {key} ({kind.__name__})"
    if not report["rows"]:
        return "no rows"
    for name, fam in report["families"].items():
        if not isinstance(fam, dict) or not isinstance(fam.get("magnitudes"), list):
            return f"family {name!r} has no magnitudes"
        gaps = [k for k in ("label", "nominal") if k not in fam]
        if gaps:
            return f"family {name!r} has no {', '.join(gaps)}"
    for i, row in enumerate(report["rows"]):
        if not isinstance(row, dict) or not isinstance(row.get("metrics"), dict):
            return f"row {i} has no metrics"
        gaps = [k for k in ("controller", "family", "magnitude") if k not in row]
        gaps += [m for m in metrics if not isinstance(row["metrics"].get(m), dict)]
        if gaps:
            return f"row {i} has no {', '.join(gaps)}"
    return ""
