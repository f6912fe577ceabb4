"""Report helpers shared by the experiments: CSV, Markdown tables, figures, the report files.

Every file goes through ``slam.output.OutputFolder``: names stay inside the experiment's folder
and text files are replaced atomically.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from fleetslam.slam.output import OutputFolder, write_atomic


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display)."""
    # imported here, not at the top: matplotlib is heavy and only reports need it (every sweep
    # worker imports the experiments to run cases), and the backend must be chosen before
    # pyplot is first imported
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def write_csv(rows: list[dict], out_dir: Path, name: str) -> Path:
    """Rows of dicts as CSV ``out_dir/name`` (columns: the union of keys, in first-seen order)."""
    keys: list[str] = []
    for row in rows:
        keys += [k for k in row if k not in keys]
    text = io.StringIO()
    w = csv.DictWriter(text, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    return OutputFolder(out_dir).write_text(text.getvalue(), name)


def save_figure(fig, out_dir: Path, name: str, dpi: int = 90) -> Path:
    """Lay out ``fig``, save it as the PNG ``out_dir/name`` and close it; returns the path."""
    fig.tight_layout()
    image = io.BytesIO()
    fig.savefig(image, format="png", dpi=dpi)
    pyplot().close(fig)
    return write_atomic(OutputFolder(out_dir).path(name), image.getvalue())


def md_table(header: list[str], rows: list[list]) -> str:
    """A Markdown table; floats printed with 3 significant decimals, None as '-'."""

    def cell(v):
        if v is None or (isinstance(v, float) and not np.isfinite(v)):
            return "-"
        if isinstance(v, float):
            return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
        return str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def flat(params: dict, result: dict) -> dict:
    """One CSV row: parameters then results (results win on a name clash)."""
    return {**params, **result}


def mean(values) -> float:
    v = [x for x in values if x is not None and np.isfinite(x)]
    return float(np.mean(v)) if v else float("nan")


def median(values) -> float:
    v = [x for x in values if x is not None and np.isfinite(x)]
    return float(np.median(v)) if v else float("nan")


def finish_report(out_dir: Path, title: str, sections: list[str], pairs, figures) -> list[Path]:
    """Write ``results.csv`` (one row per (params, result) in ``pairs``), ``report.md`` (title,
    sections, figure links) and ``tables.md`` (the sections); return every file."""
    folder = OutputFolder(out_dir)
    files = [write_csv([flat(p, r) for p, r in pairs], out_dir, "results.csv")]
    text = [f"# {title}", ""] + sections
    for fig in figures:
        text += [f"![{fig.stem}]({fig.name})", ""]
        files.append(fig)
    report = folder.write_text("\n\n".join(text) + "\n", "report.md")
    tables = folder.write_text("\n\n".join(sections) + "\n", "tables.md")
    return files + [tables, report]


def success(rotation_deg, translation_m, max_rotation_deg=2.0, max_translation_m=0.2) -> bool:
    """A registration is correct when both errors are within the limits (2 deg, 0.2 m)."""
    return (
        rotation_deg is not None
        and rotation_deg <= max_rotation_deg
        and translation_m is not None
        and translation_m <= max_translation_m
    )
