"""A tracking run directory: its tables written (each file complete or absent) and read back.

The files are those of :mod:`cdpr_fk.analysis.tables`, with ``summary.txt`` the printed summary
(:func:`cdpr_fk.analysis.format_summary`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from ..core.files import write_atomic
from .paper import format_summary

__all__ = ["RunTables", "latest_run", "load_run", "write_tables"]


def write_tables(
    output_dir: str | Path,
    waypoints: pd.DataFrame,
    cables: pd.DataFrame,
    summary: pd.DataFrame,
    groups=None,
    note: str | None = None,
    footer: str = "",
    paper: dict | None = None,
) -> dict[str, Path]:
    """Write ``waypoints.csv``, ``cables.csv``, ``summary.csv`` and ``summary.txt`` (the table,
    headed by ``note`` when given, e.g. that the run was interrupted, and followed by
    ``footer``, e.g. what happened to the compiled kernels); ``paper``: the figures of the
    table's first columns (:func:`cdpr_fk.analysis.format_summary`; ``{}`` for none).

    Returns:
        file name → path.
    """
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {
        "waypoints.csv": out / "waypoints.csv",
        "cables.csv": out / "cables.csv",
        "summary.csv": out / "summary.csv",
        "summary.txt": out / "summary.txt",
    }
    head = "" if note is None else note + "\n\n"
    tail = f"\n{footer}\n" if footer else ""
    writers = {
        "waypoints.csv": lambda f: waypoints.to_csv(f, index=False),
        "cables.csv": lambda f: cables.to_csv(f, index=False),
        "summary.csv": lambda f: summary.to_csv(f),
        "summary.txt": lambda f: f.write_text(
            head + format_summary(summary, paper, groups) + "\n" + tail
        ),
    }
    for name, write in writers.items():  # each file complete or absent, never truncated
        write_atomic(files[name], write)
    return files


@dataclass
class RunTables:
    """The tables of a run directory, read back (:func:`load_run`)."""

    run_dir: Path
    waypoints: pd.DataFrame
    cables: pd.DataFrame
    summary: pd.DataFrame

    @property
    def table(self) -> str:
        """The §6-layout text table as the run printed it (``summary.txt``, with its column
        groups), else :func:`format_summary` of the summary."""
        text = self.run_dir / "summary.txt"
        return text.read_text().rstrip("\n") if text.is_file() else format_summary(self.summary)

    @property
    def figure_files(self) -> list[Path]:
        """The PNG files under ``figures/``, sorted."""
        return sorted((self.run_dir / "figures").glob("*.png"))


def load_run(run_dir: str | Path) -> RunTables:
    """Read ``waypoints.csv``, ``cables.csv`` and ``summary.csv`` of a tracking run directory.

    Raises:
        ValueError: the directory or one of the files is missing.
    """
    d = Path(run_dir)
    missing = [f for f in ("waypoints.csv", "cables.csv", "summary.csv") if not (d / f).is_file()]
    if missing:
        raise ValueError(f"{d} is not a tracking run directory: missing {', '.join(missing)}")
    return RunTables(
        d,
        pd.read_csv(d / "waypoints.csv"),
        pd.read_csv(d / "cables.csv"),
        pd.read_csv(d / "summary.csv", index_col="solver"),
    )


def latest_run(root: str | Path) -> Path:
    """The most recently written tracking run directory under ``root`` (searched recursively).

    Raises:
        ValueError: no ``summary.csv`` under ``root``.
    """
    runs = sorted(Path(root).glob("**/summary.csv"), key=lambda p: p.stat().st_mtime)
    if not runs:
        raise ValueError(f"no tracking run (summary.csv) under {Path(root).resolve()}")
    return runs[-1].parent
