"""A sweep's results as a person looks at them: a table per configuration and a success matrix.

:func:`summarize` groups a sweep's rows (:func:`fingers_marl.evaluation.sweep.sweep`) per hand,
finger count, object, disturbance profile and controller; :func:`write_report` writes the table as
Markdown and one success matrix (finger count x object) per hand and controller. Trials that could
not be built are counted, never averaged in.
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
