"""Generate documentation pages from the code and the shipped results: config tables, CLI reference, Fig. 9."""

from __future__ import annotations

import argparse
import textwrap
from pathlib import Path


def _esc(text: str) -> str:
    """Plain text for reStructuredText: ``|`` would start a substitution, ``*`` emphasis."""
    return text.replace("|", "\\|").replace("*", "\\*")


def _rst_table(headers: list[str], rows: list[list[str]]) -> str:
    out = [".. list-table::", "   :header-rows: 1", "   :widths: auto", ""]
    for row in [headers, *rows]:
        out.append("   * - " + (row[0] or " "))
        out += [f"     - {c or ' '}" for c in row[1:]]
    return "\n".join(out) + "\n"


def config_tables() -> str:
    from fpctl.config import describe_fields

    rows_by_section: dict[str, list[list[str]]] = {}
    for r in describe_fields():
        default = r["default"]
        text = f"``{list(default)}``" if isinstance(default, tuple) else f"``{default!r}``"
        rows_by_section.setdefault(r["section"], []).append(
            [f"``{r['section']}.{r['name']}``", text, _esc(r["unit"]), r["range"], _esc(r["doc"]), r["spec"]])
    parts = []
    for section, rows in rows_by_section.items():
        parts.append(f"``[{section}]``\n{'^' * (len(section) + 6)}\n\n")
        parts.append(_rst_table(["field", "default", "unit", "allowed", "meaning", "SPEC"], rows))
        parts.append("\n")
    return "".join(parts)


def settings_table(cls: type, title: str) -> str:
    from dataclasses import fields

    from fpctl.config import range_text

    rows = [[f"``{f.name}``", f"``{f.default!r}``", _esc(f.metadata["unit"]), range_text(f.metadata),
             _esc(f.metadata["doc"])] for f in fields(cls)]
    return f"{title}\n{'^' * len(title)}\n\n" + _rst_table(["setting", "default", "unit", "allowed", "meaning"],
                                                           rows) + "\n"


def cli_reference() -> str:
    from fpctl.cli import build_parser

    parser = build_parser()
    parser.prog = "fpctl"
    out = ["``fpctl``", "=========", "", ".. code-block:: text", ""]
    out += ["   " + line for line in parser.format_help().splitlines()]
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        title = f"``fpctl {name}``"
        out += ["", title, "-" * len(title), "", ".. code-block:: text", ""]
        out += ["   " + line for line in p.format_help().splitlines()]
    return "\n".join(out) + "\n"


def pareto_tables(pareto: Path) -> str:
    """The shipped sweep (``rl/pareto/pareto.json``) as tables, knee in bold."""
    import json

    from fpctl.sweep import LABELS

    if not pareto.is_file():
        return "*No sweep results are shipped (rl/pareto/pareto.json is missing).*\n"
    data = json.loads(pareto.read_text())
    parts = []
    for family, rows in data["fronts"].items():
        k = data["knees"][family]
        body = []
        for i, r in enumerate(rows):
            w = f"**{r['w_p']:g} (knee)**" if i == k else f"{r['w_p']:g}"
            body.append([w, f"{r['pos_error']:.4f}", f"{r['force_error']:.3f}", f"{r['contact_ratio']:.4f}",
                         f"{r['ret']:.1f}", "—" if family == "mpc" else str(r["train_steps"])])
        parts.append(f"**{LABELS[family]}**\n\n")
        parts.append(_rst_table(["w_p", "position error (m)", "force error (N)", "contact ratio", "return",
                                 "training steps"], body))
        parts.append("\n")
    if data.get("comparison"):
        body = [[f"{r['w_p']:g}", f"{r['pos_sac']:.4f}", f"{r['pos_cond']:.4f}", f"{r['pos_ratio']:.2f}",
                 f"{r['force_sac']:.3f}", f"{r['force_cond']:.3f}", f"{r['force_ratio']:.2f}",
                 "yes" if r["within_10pct"] else "no"] for r in data["comparison"]]
        parts.append("**Conditioned policy against one SAC per weight**\n\n")
        parts.append(_rst_table(["w_p", "pos, per weight", "pos, conditioned", "ratio", "force, per weight",
                                 "force, conditioned", "ratio", "within 10 %"], body))
    return "".join(parts)


def scenario_table() -> str:
    """The shipped scenarios, read from fpctl/scenarios/*.toml."""
    from fpctl.scenario import load_scenario, scenario_names

    rows = []
    for name in scenario_names():
        s = load_scenario(name).to_plain()
        shown = "; ".join(f"``{k} = {v!r}``" for k, v in s["fields"].items()) or "(none)"
        rows.append([f"``{name}``", _esc(s["description"]), shown])
    return _rst_table(["scenario", "what", "fields (drawn at every reset)"], rows)


SCENARIO_ORDER = ["nominal", "wall_shift", "stiffness", "hunt_crossley", "payload", "sensor_noise", "delay",
                  "randomized"]


def scenario_results(folder: Path) -> str:
    """Tables of the shipped comparison on every scenario (docs/scenario_runs/NAME.json)."""
    import json

    runs = {p.stem: json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))}
    if not runs:
        return "No shipped results.\n"
    names = [n for n in SCENARIO_ORDER if n in runs] + sorted(set(runs) - set(SCENARIO_ORDER))
    controllers = list(runs[names[0]]["controllers"])
    first = runs[names[0]]["protocol"]
    parts = [f"Measured with ``fpctl compare --controllers {','.join(controllers)} --scenario NAME`` "
             f"({first['episodes']} episodes, seeds {first['seeds'][0]}–{first['seeds'][-1]}, the controllers "
             "on the nominal task); the files are ``docs/scenario_runs/NAME.json`` (each run's "
             "``summary.json``). Means over the episodes.\n\n"]
    for metric, label, fmt in (("force_error", "Force error (N)", "{:.3f}"), ("contact_ratio", "Contact ratio", "{:.3f}"),
                               ("pos_error", "Position error (m)", "{:.4f}"), ("safety_steps", "Safety steps per episode",
                                                                              "{:.2f}")):
        rows = [[f"``{c}``"] + [fmt.format(runs[n]["controllers"][c]["aggregates"][metric]["mean"]) for n in names]
                for c in controllers]
        parts.append(f"**{label}**\n\n" + _rst_table(["controller", *(f"``{n}``" for n in names)], rows) + "\n")
    return "".join(parts)


def robustness_results(path: Path, dest: Path) -> str:
    """The shipped robustness sweep (docs/robustness_run/robustness.json): its figures and tables."""
    import json

    from fpctl.plots import robustness_figure
    from fpctl.robustness import LABELS, METRICS, SCENARIO, fmt

    if not path.is_file():
        return "No shipped robustness sweep.\n"
    report = json.loads(path.read_text())
    p = report["protocol"]
    ctrls = report["controllers"]
    by = {(r["controller"], r["family"], str(r["magnitude"])): r["metrics"] for r in report["rows"]}
    parts = [(f"Measured with ``fpctl robustness --controllers {','.join(ctrls)}`` ({p['episodes']} episodes a "
              f"point, seeds {p['first_seed']}–{p['first_seed'] + p['episodes'] - 1}, every controller told the "
              "nominal task); the file is ``docs/robustness_run/robustness.json``. Each band is the 95 % "
              "bootstrap interval of the mean over the episodes; the dotted line is the nominal plant.\n\n")]
    for metric in ("force_error", "contact_ratio", "safety_steps"):
        robustness_figure(report, metric, LABELS[metric], dest / f"robustness_{metric}.png")
        parts.append(f".. figure:: /_generated/robustness_{metric}.png\n   :width: 100%\n\n   {LABELS[metric]}\n\n")
    for name, fam in report["families"].items():
        rows = []
        for mag in fam["magnitudes"]:
            label = f"**{mag}** (nominal)" if mag == fam["nominal"] else f"{mag}"
            rows.append([label] + [f"{fmt(by[(c, name, str(mag))]['force_error'], 'force_error')} / "
                                   f"{fmt(by[(c, name, str(mag))]['contact_ratio'], 'contact_ratio')}" for c in ctrls])
        parts.append(f"**{name}**: {_esc(fam['label'])}; force error (N) / contact ratio\n\n"
                     + _rst_table([_esc(fam["label"]), *(f"``{c}``" for c in ctrls)], rows) + "\n")
    for s in report["scenarios"]:
        rows = [[f"``{c}``"] + [fmt(by[(c, SCENARIO, s["name"])][m], m) for m in METRICS] for c in ctrls]
        parts.append(f"**scenario {s['name']}**: {_esc(s['description'])}\n\n"
                     + _rst_table(["controller", *(LABELS[m] for m in METRICS)], rows) + "\n")
    return "".join(parts)


def generate(dest: Path) -> None:
    from fpctl.controllers.hybrid import HybridSettings
    from fpctl.controllers.impedance import ImpedanceSettings
    from fpctl.controllers.mpc import MPCSettings
    from fpctl.controllers.pid import PIDSettings
    from fpctl.learn.settings import SACSettings

    dest.mkdir(parents=True, exist_ok=True)
    root = Path(__file__).resolve().parent.parent
    files = {
        "config_tables.rst": config_tables(),
        "controller_settings.rst": "".join(settings_table(c, t) for c, t in (
            (PIDSettings, "pid"), (ImpedanceSettings, "impedance"), (HybridSettings, "hybrid"),
            (MPCSettings, "mpc"), (SACSettings, "sac (rl/sac.toml)"))),
        "cli.rst": cli_reference(),
        "pareto.rst": pareto_tables(root / "rl" / "pareto" / "pareto.json"),
        "scenarios.rst": scenario_table(),
        "scenario_results.rst": scenario_results(root / "docs" / "scenario_runs"),
        "robustness_results.rst": robustness_results(root / "docs" / "robustness_run" / "robustness.json", dest),
    }
    fig = root / "rl" / "pareto" / "fig9.png"
    if fig.is_file():
        (dest / "fig9.png").write_bytes(fig.read_bytes())
    for name, text in files.items():
        path = dest / name
        if not path.is_file() or path.read_text() != text:
            path.write_text(text)


if __name__ == "__main__":  # pragma: no cover
    generate(Path(__file__).resolve().parent / "_generated")
    print(textwrap.dedent("generated docs/_generated/*.rst"))
