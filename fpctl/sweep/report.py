"""A Pareto sweep's report: the fronts found in its folder, their knees, the comparison, the files.

:func:`collect` reads every family's points under ``OUT`` (means and 95 % intervals
over training seeds), :func:`write_report` writes ``pareto.json``, ``pareto.md``
and ``fig9.png``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fpctl._io import write_atomic
from fpctl.compare import md_table
from fpctl.metrics import CATALOGUE, mean_interval
from fpctl.plots import fig9
from fpctl.resources import source_commit
from fpctl.sweep.jobs import FAMILIES, METRICS, SweepError

__all__ = ["LABELS", "PAPER_RANGE", "collect", "comparison_rows", "knee", "label", "markdown", "write_report"]

#: The paper's reported range of its front (section 4.9): position (m), force (N).
PAPER_RANGE = {"pos_error": (0.046, 0.052), "force_error": (0.453, 0.493)}


def _mean(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def collect(out: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Every family's front found under ``out``: per weight, the mean over training seeds.

    Returns ``{family: [{"w_p", "seeds", "train_steps", <metric>: mean, "ci": {<metric>: [low, high]},
    "by_seed": {<metric>: [value per seed]}, ...}, ...]}`` sorted by weight; ``ci`` (95 % bootstrap
    interval over seeds, :func:`fpctl.metrics.mean_interval`) is empty with one seed. A point made with
    ``--ctrl-set`` overrides has them as ``ctrl_set``.
    """
    out = Path(out)
    fronts: dict[str, list[dict[str, Any]]] = {}
    found = sorted(p.name for p in out.iterdir() if p.is_dir() and any(p.glob("wp*_seed*/result.json"))) \
        if out.is_dir() else []
    for family in [*FAMILIES, *(f for f in found if f not in FAMILIES)]:
        by_w: dict[float, list[dict[str, Any]]] = {}
        for p in sorted((out / family).glob("wp*_seed*/result.json")):
            try:
                r = json.loads(p.read_text())
            except (json.JSONDecodeError, OSError):
                continue
            by_w.setdefault(float(r["w_p"]), []).append(r)
        rows = []
        for w in sorted(by_w):
            rs = sorted(by_w[w], key=lambda r: int(r.get("policy_seed", r["seed"])))
            row: dict[str, Any] = {"w_p": w, "seeds": [int(r.get("policy_seed", r["seed"])) for r in rs],
                                   "train_steps": int(sum(r.get("train_steps", 0) for r in rs))}
            row["ci"], row["by_seed"] = {}, {}
            overrides = next((r["job"]["ctrl_set"] for r in rs if r.get("job", {}).get("ctrl_set")), None)
            if overrides:
                row["ctrl_set"] = overrides
            for m in METRICS:
                vals = [r["metrics"].get(m) for r in rs]
                row[m] = _mean(vals)
                row["by_seed"][m] = vals
                known = [v for v in vals if v is not None]
                if len(known) >= 2:  # an interval says something from two seeds on
                    row["ci"][m] = list(mean_interval(known)[1:])
            rows.append(row)
        if rows:
            fronts[family] = rows
    return fronts


def knee(rows: Sequence[dict[str, Any]]) -> int:
    """Index of a front's knee: the point nearest the utopia point after normalisation.

    Both errors are scaled to ``[0, 1]`` by their range over the front; the knee
    minimises the Euclidean distance to ``(0, 0)`` (the best position and force
    error of the front together).
    """
    p = np.array([[r["pos_error"], r["force_error"]] for r in rows], dtype=float)
    lo, span = p.min(axis=0), np.ptp(p, axis=0)
    span[span == 0] = 1.0
    return int(np.argmin(np.linalg.norm((p - lo) / span, axis=1)))


LABELS = {"sac": "SAC, one per weight", "conditioned": "SAC, weight-conditioned", "mpc": "MPC (rescaled weights)"}


def label(family: str) -> str:
    """How the report names a family (:data:`LABELS`; a plug-in controller by its name)."""
    return LABELS.get(family, f"{family} (settings for each weight)")


def _ratio(a: float, b: float) -> float:
    if b == 0.0:
        return 1.0 if a == 0.0 else math.inf
    return a / b


def _matches(cond: float, per: dict[str, Any], m: str) -> bool:
    """The conditioned error is no worse than the per-weight one: at most the top of its 95 % interval
    over seeds, or at most 10 % above its mean."""
    top = per["ci"].get(m, [per[m], per[m]])[1] if per.get("ci") else per[m]
    return bool(cond <= max(top, 1.1 * per[m]))


def comparison_rows(fronts: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """The conditioned policies against the per-weight sweep, at the weights both have.

    Each row has both errors of both (means over seeds), their ratios (conditioned /
    per-weight) and the per-weight 95 % intervals; ``within_10pct`` is true when
    neither conditioned error is more than 10 % worse, ``matches`` when neither is
    above the per-weight interval's top or 10 % above its mean.
    """
    if "sac" not in fronts or "conditioned" not in fronts:
        return []
    per = {r["w_p"]: r for r in fronts["sac"]}
    rows = []
    for c in fronts["conditioned"]:
        s = per.get(c["w_p"])
        if s is None:
            continue
        rp, rf = _ratio(c["pos_error"], s["pos_error"]), _ratio(c["force_error"], s["force_error"])
        rows.append({"w_p": c["w_p"], "pos_sac": s["pos_error"], "pos_cond": c["pos_error"], "pos_ratio": rp,
                     "force_sac": s["force_error"], "force_cond": c["force_error"], "force_ratio": rf,
                     "pos_sac_ci": s.get("ci", {}).get("pos_error"),
                     "force_sac_ci": s.get("ci", {}).get("force_error"),
                     "pos_cond_ci": c.get("ci", {}).get("pos_error"),
                     "force_cond_ci": c.get("ci", {}).get("force_error"),
                     "within_10pct": bool(rp <= 1.1 and rf <= 1.1),
                     "matches": _matches(c["pos_error"], s, "pos_error") and _matches(c["force_error"], s,
                                                                                     "force_error")})
    return rows


def _ci(mean: float, ci: list[float] | None, fmt: str) -> str:
    """A mean, with its 95 % interval over seeds when there is one."""
    return f"{mean:{fmt}}" + (f" [{ci[0]:{fmt}}, {ci[1]:{fmt}}]" if ci else "")


def _cell(row: dict[str, Any], m: str, fmt: str) -> str:
    return _ci(row[m], row.get("ci", {}).get(m), fmt)


def markdown(fronts: dict[str, list[dict[str, Any]]]) -> str:
    """The fronts as Markdown tables (one per family, the knee in bold), and the comparison."""
    lines = []
    for family, rows in fronts.items():
        k = knee(rows)
        lines += [f"### {label(family)}", ""]
        if any(r.get("ci") for r in rows):
            lines += ["Means over the training seeds, with 95 % bootstrap intervals over seeds in brackets.", ""]
        changed = sorted({f"{n}={v}" for r in rows for n, v in r.get("ctrl_set", {}).items()})
        if changed:
            lines += [f"Settings changed (--ctrl-set): {', '.join(changed)}.", ""]
        cells = []
        for i, r in enumerate(rows):
            w = f"**{r['w_p']:g} (knee)**" if i == k else f"{r['w_p']:g}"
            learned = family in ("sac", "conditioned")
            seeds = ",".join(map(str, r["seeds"])) if learned else "—"
            steps = str(r["train_steps"]) if learned else "—"
            cells.append([w, _cell(r, "pos_error", ".4f"), _cell(r, "force_error", ".3f"), f"{r['contact_ratio']:.4f}",
                          f"{r['ret']:.1f}", f"{r['safety_steps']:.2f}", seeds, steps])
        lines += md_table(["w_p", *(CATALOGUE[m].column for m in ("pos_error", "force_error", "contact_ratio", "ret",
                                                                   "safety_steps")),
                           "training seeds", "train steps"], cells)
        lines.append("")
    comp = comparison_rows(fronts)
    if comp:
        total = sum(r["train_steps"] for r in fronts["sac"])
        cond_steps = max(r["train_steps"] for r in fronts["conditioned"])
        ok = sum(r["within_10pct"] for r in comp)
        match = sum(r["matches"] for r in comp)
        lines += ["### Conditioned policy vs one SAC per weight", "",
                  (f"Training steps: {cond_steps} (the conditioned runs) vs {total} (the per-weight sweep). "
                   f"Within 10 % on both errors at {ok} of {len(comp)} weights; no worse than the per-weight "
                   f"95 % interval's top (or 10 % above its mean) on both errors at {match} of {len(comp)}."), ""]
        cells = [[f"{r['w_p']:g}", _ci(r["pos_sac"], r["pos_sac_ci"], ".4f"), _ci(r["pos_cond"], r["pos_cond_ci"], ".4f"),
                  f"{r['pos_ratio']:.2f}", _ci(r["force_sac"], r["force_sac_ci"], ".3f"),
                  _ci(r["force_cond"], r["force_cond_ci"], ".3f"), f"{r['force_ratio']:.2f}",
                  "yes" if r["within_10pct"] else "no", "yes" if r["matches"] else "no"] for r in comp]
        lines += md_table(["w_p", "pos per-weight", "pos conditioned", "ratio", "force per-weight",
                           "force conditioned", "ratio", "within 10 %", "within interval or 10 %"], cells)
        lines.append("")
    lines.append(f"Paper's reported range: position {PAPER_RANGE['pos_error'][0]}–{PAPER_RANGE['pos_error'][1]} m, "
                 f"force {PAPER_RANGE['force_error'][0]}–{PAPER_RANGE['force_error'][1]} N.")
    return "\n".join(lines) + "\n"


def write_report(out: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Gather every family under ``out``; write ``pareto.json``, ``pareto.md`` and ``fig9.png``."""
    out = Path(out)
    fronts = collect(out)
    if not fronts:
        raise SweepError(f"no sweep results under {out}")
    knees = {f: knee(r) for f, r in fronts.items()}
    from fpctl import __version__

    write_atomic(out / "pareto.json", json.dumps({"fpctl_version": __version__, "fpctl_commit": source_commit(),
                                                  "fronts": fronts, "knees": knees,
                                                  "comparison": comparison_rows(fronts),
                                                  "paper_range": PAPER_RANGE}, indent=2))
    write_atomic(out / "pareto.md", markdown(fronts))
    fig9(fronts, out / "fig9.png", knees=knees, paper_range=PAPER_RANGE, labels={f: label(f) for f in fronts})
    return fronts
