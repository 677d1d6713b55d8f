"""A sweep's results as a person looks at them: tables, success matrices, distributions, trials up close.

:func:`summarize` groups a sweep's rows (:func:`fingers_marl.evaluation.sweep.sweep`) per hand,
finger count, object, disturbance profile and controller; :func:`write_report` writes the table as
Markdown and one success matrix (finger count x object) per hand and controller (``stabilize``'s
output). :func:`write_run_report` is ``fingers-marl report RUN_DIR``: one Markdown page, ``report.md``,
with the PNG figures beside it: the issue's headline figures
(:func:`fingers_marl.evaluation.reproduce.summarize_run`), a table per controller, the success matrix
per disturbance profile (hand and finger count x object, one panel per controller), the settled
safety margins and reaction latencies per controller, the slide against the force of ``slip``,
``release`` and each ``pressure`` arm (issue 17's "at equal or lower mean force"), and chosen trials
re-run from their specification (:func:`choose_trials`) with their pressure traces and a GIF.
Trials that could not be built are counted, never averaged in.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from fingers_marl.errors import FingersMarlError

#: the success matrix figure: inches per panel (width, height) and its resolution
PANEL_SIZE_IN = (4.5, 3.5)
FIGURE_DPI = 120

def summarize(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (hand, finger count, object, human, controller): success rate, median safety margin."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for row in rows:
        key = (row["hand"], row["n_fingers"], row["object_name"], row["human"], row["controller"])
        groups.setdefault(key, []).append(row)
    table = []
    for (hand, n, object_name, human, controller), members in sorted(groups.items()):
        ran = [m for m in members if m.get("success") is not None]
        margins = [min(m["safety_margin"]) for m in ran if m["success"] and m["safety_margin"]]
        table.append({
            "hand": hand, "fingers": n, "object": object_name, "human": human, "controller": controller,
            "trials": len(members), "not_built": len(members) - len(ran),
            "success_rate": float(np.mean([m["success"] for m in ran])) if ran else float("nan"),
            "median_min_safety_margin": float(np.median(margins)) if margins else float("nan"),
            "median_slip_fraction": float(np.median([np.mean(m["slip_fraction"]) for m in ran]))
            if ran else float("nan"),
        })
    return table


def write_report(rows: list[dict[str, Any]], out_dir: str | Path) -> Path:
    """A markdown table and a success matrix per hand (finger count x object) into ``out_dir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not rows:
        raise FingersMarlError("rows is empty: a report needs at least one trial's row")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    table = summarize(rows)
    lines = ["| hand | fingers | object | human | controller | trials | success | median min margin | "
             "median slip fraction |", "|---|---|---|---|---|---|---|---|---|"]
    for t in table:
        lines.append(f"| {t['hand']} | {t['fingers']} | {t['object']} | {t['human']} | {t['controller']} | "
                     f"{t['trials']} ({t['not_built']} not built) | {t['success_rate']:.2f} | "
                     f"{t['median_min_safety_margin']:.2f} | {t['median_slip_fraction']:.3f} |")
    (out_dir / "summary.md").write_text("\n".join(lines) + "\n")
    hands = sorted({t["hand"] for t in table})
    controllers = sorted({t["controller"] for t in table})
    size = (PANEL_SIZE_IN[0] * len(hands), PANEL_SIZE_IN[1] * len(controllers))
    figure, axes = plt.subplots(len(controllers), len(hands), figsize=size, squeeze=False)
    for row, controller in enumerate(controllers):
        for ax, hand in zip(axes[row], hands, strict=True):
            # success over every trial of the cell (all disturbance profiles and seeds pooled)
            mine = [r for r in rows if r["hand"] == hand and r["controller"] == controller
                    and r.get("success") is not None]
            counts = sorted({r["n_fingers"] for r in mine}) or [0]
            objects = sorted({r["object_name"] for r in mine}) or ["-"]
            grid = np.full((len(counts), len(objects)), np.nan)
            for i, n in enumerate(counts):
                for j, name in enumerate(objects):
                    cell = [r["success"] for r in mine if r["n_fingers"] == n and r["object_name"] == name]
                    if cell:
                        grid[i, j] = np.mean(cell)
            image = ax.imshow(grid, vmin=0, vmax=1, cmap="RdYlGn")
            ax.set_xticks(range(len(objects)), objects)
            ax.set_yticks(range(len(counts)), counts)
            ax.set_xlabel("object")
            ax.set_ylabel("fingers")
            ax.set_title(f"{hand}, {controller}: success")
            figure.colorbar(image, ax=ax, shrink=0.8)
    figure.tight_layout()
    figure.savefig(out_dir / "success_matrix.png", dpi=FIGURE_DPI)
    plt.close(figure)
    return out_dir / "summary.md"


# ------------------------------------------------------------------------------------------------
# ``fingers-marl report RUN_DIR``

#: the sweep's results file in a run directory (``stabilize`` writes DATA_DIR/stabilize/results.jsonl)
RESULTS_FILE = "results.jsonl"
STABILIZE_DIR = "stabilize"
REPORT_FILE = "report.md"
#: trials re-run for their traces by default: a contrast (the law holds, holding still drops) and a
#: joint hold with the human finger
DEFAULT_TRACED_TRIALS = 3
#: a success matrix's cells below this rate are dark: their figure is written in white
DARK_CELL_BELOW = 0.3


def find_results(run_dir: str | Path) -> Path:
    """RUN_DIR/results.jsonl, or, for a data directory, RUN_DIR/stabilize/results.jsonl."""
    run_dir = Path(run_dir)
    for path in (run_dir / RESULTS_FILE, run_dir / STABILIZE_DIR / RESULTS_FILE):
        if path.is_file():
            return path
    raise FingersMarlError(f"run_dir={str(run_dir)!r} has no {RESULTS_FILE} (nor {STABILIZE_DIR}/"
                           f"{RESULTS_FILE}); it must be a directory a sweep wrote: run `fingers-marl "
                           "stabilize` or `fingers-marl reproduce` first")


def load_rows(results_path: str | Path) -> tuple[list[dict[str, Any]], str]:
    """The rows of the newest code version in a results file (the version of its last row: a file that
    several versions appended to would otherwise count a trial once per version) and a note saying
    what was left out. Raises FingersMarlError for a file without rows."""
    from fingers_marl.evaluation.sweep import read_results

    rows = list(read_results(results_path)[0].values())
    if not rows:
        raise FingersMarlError(f"results file {str(results_path)!r} has no trial's row; run the sweep first")
    version = rows[-1].get("code_version")
    mine = [row for row in rows if row.get("code_version") == version]
    left_out = len(rows) - len(mine)
    note = (f"{len(mine)} rows of code version {version}" +
            (f"; {left_out} rows of other code versions left out" if left_out else ""))
    return mine, note


def choose_trials(rows: list[dict[str, Any]], count: int = DEFAULT_TRACED_TRIALS) -> list[dict[str, Any]]:
    """Trials worth looking at, at most ``count``: the same disturbed trial (hand, fingers, object,
    profile, seed) that the law (``slip``) held and holding still (``hold``) dropped, the law's trial
    first; then a joint hold (the human finger); then a dropped and a held trial of any controller."""
    ran = [row for row in rows if row.get("success") is not None]
    def same(row: dict[str, Any]) -> tuple:
        return row["hand"], row["n_fingers"], row["object_name"], row["human"], row["seed"]

    dropped_by_hold = {same(r) for r in ran if r["controller"] == "hold" and not r["success"]}
    chosen: list[dict[str, Any]] = []
    for row in ran:
        if row["controller"] == "slip" and row["success"] and same(row) in dropped_by_hold:
            chosen += [row, next(r for r in ran if r["controller"] == "hold" and same(r) == same(row))]
            break
    joint = [r for r in ran if r["task"] == "joint_hold" and r["controller"] == "slip"]
    fallback = [next((r for r in ran if not r["success"]), None),
                next((r for r in ran if r["success"]), None)]
    for row in joint[:1] + fallback:
        if row is not None and all(row is not c for c in chosen):
            chosen.append(row)
    return chosen[:count]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _ran(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [row for row in rows if row.get("success") is not None]


def _controllers_in(rows: list[dict[str, Any]]) -> list[str]:
    """The controllers of ``rows`` in the project's order (``CONTROLLERS``)."""
    from fingers_marl.agents.baselines import CONTROLLERS

    present = {row["controller"] for row in rows}
    return [c for c in CONTROLLERS if c in present]


def plot_success_by_profile(rows: list[dict[str, Any]], out_dir: Path) -> list[tuple[str, Path]]:
    """Per disturbance profile, ``success_PROFILE.png``: one panel per controller, a row per hand and
    finger count, a column per object, each cell its hold rate over the seeds."""
    plt = _pyplot()
    ran = _ran(rows)
    controllers = _controllers_in(ran)
    grips = sorted({(r["hand"], r["n_fingers"]) for r in ran})
    objects = sorted({r["object_name"] for r in ran})
    written = []
    for profile in sorted({r["human"] for r in ran}):
        size = (PANEL_SIZE_IN[0] * len(controllers), PANEL_SIZE_IN[1] * max(1.0, len(grips) / 4))
        figure, axes = plt.subplots(1, len(controllers), figsize=size, squeeze=False, sharey=True)
        for ax, controller in zip(axes[0], controllers, strict=True):
            grid = np.full((len(grips), len(objects)), np.nan)
            for i, (hand, n) in enumerate(grips):
                for j, name in enumerate(objects):
                    cell = [r["success"] for r in ran
                            if (r["controller"], r["human"]) == (controller, profile)
                            and (r["hand"], r["n_fingers"], r["object_name"]) == (hand, n, name)]
                    if cell:
                        grid[i, j] = np.mean(cell)
                        ax.text(j, i, f"{grid[i, j]:.2f}", ha="center", va="center", fontsize="small",
                                color="white" if grid[i, j] < DARK_CELL_BELOW else "black")
            image = ax.imshow(grid, vmin=0, vmax=1, cmap="RdYlGn", aspect="auto")
            ax.set_xticks(range(len(objects)), objects)
            ax.set_title(controller)
        axes[0][0].set_yticks(range(len(grips)), [f"{hand} {n}" for hand, n in grips])  # shared by the panels
        figure.colorbar(image, ax=axes[0].tolist(), shrink=0.8, label="held (fraction of seeds)")
        figure.suptitle(f"disturbance profile {profile!r}: hand and finger count x object", y=1.04)
        path = out_dir / f"success_{profile}.png"
        figure.savefig(path, dpi=FIGURE_DPI, bbox_inches="tight")
        plt.close(figure)
        written.append((profile, path))
    return written


def _box(path: Path, data: dict[str, list[float]], ylabel: str, band: tuple[float, float], band_label: str,
         title: str, line: tuple[float, str] | None = None) -> Path:
    """A box plot per controller (its sample size under its name) with a reference band and line."""
    plt = _pyplot()
    names = [name for name, values in data.items() if values]
    figure, ax = plt.subplots(figsize=(1.2 * max(len(names), 3) + 1.5, PANEL_SIZE_IN[1]))
    ax.axhspan(*band, color="tab:blue", alpha=0.12, label=band_label)
    if line is not None:
        ax.axhline(line[0], color="k", linestyle=":", label=line[1])
    if names:
        ax.boxplot([data[n] for n in names], showfliers=True)
        ax.set_xticks(range(1, len(names) + 1), [f"{n}\n({len(data[n])})" for n in names])
    else:
        ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize="small")
    figure.tight_layout()
    figure.savefig(path, dpi=FIGURE_DPI)
    plt.close(figure)
    return path


def plot_distributions(rows: list[dict[str, Any]], out_dir: Path) -> tuple[Path, Path]:
    """``safety_margin.png`` (every finger's settled margin in the held trials) and
    ``reaction_latency.png`` (every reaction to a true slip), per controller, beside the human bands
    (docs/sources.md section 4)."""
    from fingers_marl.agents.humans import HUMAN_REFLEX_DELAY_RANGE_S, HUMAN_SAFETY_MARGIN_RANGE

    ran = _ran(rows)
    controllers = _controllers_in(ran)
    margins = {c: [float(m) for r in ran if r["controller"] == c and r["success"]
                   for m in r.get("safety_margin") or []] for c in controllers}
    latencies = {c: [float(v) for r in ran if r["controller"] == c for f in r.get("reaction_latency_ms") or []
                     for v in f] for c in controllers}
    low, high = HUMAN_SAFETY_MARGIN_RANGE
    margin = _box(out_dir / "safety_margin.png", margins, "force / least holding force",
                  (1.0 + low, 1.0 + high), "human margin", "settled safety margin per finger, held trials",
                  (1.0, "holds just"))
    delay = tuple(1e3 * v for v in HUMAN_REFLEX_DELAY_RANGE_S)
    latency = _box(out_dir / "reaction_latency.png", latencies, "reaction latency (ms)", delay,
                   "human reflex delay", "from a true slip's onset to the finger's first force rise")
    return margin, latency


def _figure(value: Any, style: str = ".3g") -> str:
    """A figure as the page shows it: rounded, or "-" for none."""
    if value is None:
        return "-"
    return format(value, style) if isinstance(value, float) else str(value)


def _headline_lines(summary: dict[str, Any]) -> list[str]:
    """The issue's figures (``reproduce --json``'s keys) as a table, each None with its reason."""
    lines = ["| figure | value | why none |", "|---|---|---|"]
    for key, value in summary.items():
        # the run's time is reproduce's, not the page's; tables and reasons have their own sections
        if key == "wall_s" or isinstance(value, dict | list):
            continue
        lines.append(f"| `{key}` | {_figure(value)} | {summary['why'].get(key, '')} |")
    return lines


def _controller_lines(rows: list[dict[str, Any]]) -> list[str]:
    """Per controller, every cell pooled: trials, hold rate, margins, force, slide, latency, failures."""
    from fingers_marl.evaluation.reproduce import figures_of

    lines = ["| controller | trials (not built) | held | median settled margin | mean settled force (N) | "
             "median slip distance (mm) | median reaction latency (ms) | how dropped |",
             "|---|---|---|---|---|---|---|---|"]
    for controller in _controllers_in(rows):
        f = figures_of([r for r in rows if r["controller"] == controller])
        modes = ", ".join(f"{mode} {count}" for mode, count in f["failure_modes"].items()) or "-"
        medians = ("safety_margin_median", "settled_force_mean_n", "slip_distance_median_mm",
                   "reaction_latency_median_ms")
        figures = [_figure(f["hold_rate"], ".2f")] + [_figure(f[key]) for key in medians]
        lines.append(f"| {controller} | {f['trials']} ({f['not_built']}) | {' | '.join(figures)} | {modes} |")
    return lines


def plot_slide_force(arms: list[dict[str, Any]], out_dir: Path, force_label: str) -> Path:
    """``slide_force.png``: each arm's median slide against its mean force (``force_label`` names
    which), the ``pressure`` arms (one per start grip) joined by a line: the fixed grip's slide as it
    grips harder."""
    plt = _pyplot()
    figure, ax = plt.subplots(figsize=PANEL_SIZE_IN)
    drawn = [a for a in arms if a["force_mean_n"] is not None and a["slide_median_mm"] is not None]
    for controller in dict.fromkeys(a["controller"] for a in drawn):
        mine = [a for a in drawn if a["controller"] == controller]
        ax.plot([a["force_mean_n"] for a in mine], [a["slide_median_mm"] for a in mine], marker="o",
                label=controller)
        for a in mine:
            ax.annotate(a["arm"], (a["force_mean_n"], a["slide_median_mm"]), fontsize="x-small",
                        xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel(f"{force_label} per finger (N)")
    ax.set_ylabel("median slide per finger (mm)")
    ax.set_title("slide against force, every trial that ran")
    if drawn:
        ax.legend(fontsize="small")
    figure.tight_layout()
    path = out_dir / "slide_force.png"
    figure.savefig(path, dpi=FIGURE_DPI)
    plt.close(figure)
    return path


def _slide_lines(arms: list[dict[str, Any]], force_label: str, summary: dict[str, Any],
                 plot: Path) -> list[str]:
    """Each arm's force and slide, and each law's comparison at equal or lower force (or why none)."""
    lines = [f"| arm | trials | {force_label} (N) | median slide (mm) |", "|---|---|---|---|"]
    lines += [f"| {a['arm']} | {a['trials']} | {_figure(a['force_mean_n'])} | "
              f"{_figure(a['slide_median_mm'])} |" for a in arms]
    lines.append("")
    if not any(summary["slide_at_equal_force"].values()):
        lines.append("No law met a `pressure` arm at equal or lower force (the headline table says why).")
    for law, c in summary["slide_at_equal_force"].items():
        if c is not None:
            lines.append(f"- `{law}` slid {_figure(c['slide_median_mm'])} mm at "
                         f"{_figure(c['force_mean_n'])} N, "
                         f"`{c['pressure_arm']}` {_figure(c['pressure_slide_median_mm'])} mm at "
                         f"{_figure(c['pressure_force_mean_n'])} N on the same {c['trials']} trials; "
                         f"`{law}` slid less in {c['trials_slid_less']} of them")
    return [*lines, "", f"![slide against force]({plot.name})"]


def _infeasible_lines(summary: dict[str, Any]) -> list[str]:
    if not summary["infeasible"]:
        return ["Every cell is one `centralised` holds."]
    return [f"- {c['hand']} {c['n_fingers']} finger(s), {c['object']}: held by `centralised` "
            f"{_figure(c['centralised_hold_rate'], '.2f')}; {c['reason']}" for c in summary["infeasible"]]


def _traced_lines(rows: list[dict[str, Any]], out_dir: Path, models_dir: str | Path | None, count: int,
                  video: bool, progress: bool) -> list[str]:
    """Re-run the chosen trials (:func:`choose_trials`) with traces, the first with a GIF; the page's
    lines for them (a trial that cannot be re-run says why)."""
    from fingers_marl.evaluation.trial_media import rerun_trial

    lines = []
    for number, row in enumerate(choose_trials(rows, count)):
        folder = out_dir / "trials" / row["name"].replace("/", "_")
        stored = "held" if row["success"] else f"dropped at {row['dropped_at_s']:.2f} s"
        lines += [f"### {row['name']} ({stored})", ""]
        try:
            again = rerun_trial(row, folder, models_dir, video=video and number == 0, progress=progress)
        except FingersMarlError as error:
            lines += [f"Not re-run: {error}", ""]
            continue
        if again["success"] != row["success"]:
            lines += [f"Re-run here, it was {'held' if again['success'] else 'dropped'}, not {stored} as in "
                      "the sweep (another machine or library version).", ""]
        lines += [f"![traces]({Path(again['traces']).relative_to(out_dir)})", ""]
        if "video" in again:
            lines += [f"![the trial]({Path(again['video']).relative_to(out_dir)})", ""]
    return lines or ["No trial to trace."]


def write_run_report(rows: list[dict[str, Any]], out_dir: str | Path, *, models_dir: str | Path | None = None,
                     traced: int = DEFAULT_TRACED_TRIALS, video: bool = True, note: str = "",
                     summary: dict[str, Any] | None = None, progress: bool = True) -> Path:
    """``report.md`` and its figures in ``out_dir`` (module docstring); ``summary`` is
    :func:`~fingers_marl.evaluation.reproduce.summarize_run`'s (computed here, untimed, if None);
    ``traced`` trials are re-run with ``models_dir``'s models."""
    from fingers_marl.evaluation.reproduce import summarize_run
    from fingers_marl.progress import ProgressBar

    if not rows:
        raise FingersMarlError("rows is empty: a report needs at least one trial's row")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = summary or summarize_run(rows, wall_s=None)
    from fingers_marl.evaluation.reproduce import FORCE_MEASURE_LABELS, force_measure, slide_arms

    with ProgressBar(total=3, desc="report: success matrices", disable=not progress) as bar:
        matrices = plot_success_by_profile(rows, out_dir)
        bar.update()
        bar.set_description("report: distributions")
        margin, latency = plot_distributions(rows, out_dir)
        measure = force_measure(rows)
        arms, force_label = slide_arms(rows, measure), FORCE_MEASURE_LABELS[measure]
        slide = plot_slide_force(arms, out_dir, force_label)
        bar.update()
        bar.set_description(f"report: re-running {min(traced, len(rows))} trial(s)")
        traces = _traced_lines(rows, out_dir, models_dir, traced, video, progress)
        bar.update()
    ran = _ran(rows)
    lines = [f"# Stabilisation report: {out_dir}", "",
             f"{len(rows)} trials ({len(rows) - len(ran)} not built); {note}. Controllers: "
             f"{', '.join(_controllers_in(rows))}; disturbance profiles: "
             f"{', '.join(sorted({r['human'] for r in rows}))}.", "",
             "## Headline figures", "", *_headline_lines(summary), "",
             "## Per controller (every cell pooled)", "", *_controller_lines(rows), "",
             "## Success per disturbance profile", ""]
    for profile, path in matrices:
        lines += [f"### {profile}", "", f"![success under {profile}]({path.name})", ""]
    lines += ["## Safety margins and reaction latencies", "", f"![settled safety margins]({margin.name})", "",
              f"![reaction latencies]({latency.name})", "",
              "## Slide against force", "", *_slide_lines(arms, force_label, summary, slide), "",
              "## Cells `centralised` does not hold", "", *_infeasible_lines(summary), "",
              "## Trials up close", "", *traces, ""]
    path = out_dir / REPORT_FILE
    path.write_text("\n".join(lines))
    return path
