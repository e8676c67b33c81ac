"""The files of a calibration run, and the calibrated robot as a config.

:func:`~cdpr_fk.model.robot_yaml` (re-exported here; it lives next to the robot) writes a
:class:`~cdpr_fk.CableRobot` as a robot config YAML (what ``conf/robot/*.yaml`` hold) that
instantiates to the same robot; :func:`write_calibration` writes
a :class:`~cdpr_fk.calibration.CalibrationResult`'s tables, its identifiability report
(:func:`identifiability_report`), the calibrated robot's config, a residual figure and
TensorBoard scalars; :func:`calibration_summary` is the short table a script prints.

Display units: lengths in mm, angles in degrees, gains in %; the mode deviations are in units
of the parameter scales (:data:`~cdpr_fk.calibration.WEAK_STD`: 1 mm, 0.25°, 2 %).
"""

from __future__ import annotations

import logging
import math
import os
import re
from pathlib import Path

import pandas as pd
import torch

from ..model.robot_yaml import robot_yaml
from ..model.sensors import SENSOR_UNITS
from .parameters import WEAK_STD

__all__ = ["calibration_summary", "identifiability_report", "robot_yaml", "write_calibration"]

log = logging.getLogger(__name__)

_DISPLAY = {"m": ("mm", 1e3), "rad": ("deg", 180.0 / math.pi), "-": ("%", 100.0), "N": ("N", 1.0)}
_POSE = ("x", "y", "z", "phi", "theta", "psi")


# ---------------------------------------------------------------------------- tables
def _display(value: float, unit: str) -> tuple[float, str]:
    shown, scale = _DISPLAY.get(unit, (unit, 1.0))
    return value * scale, shown


def _estimates(result) -> list[str]:
    """One line per estimated value: ``swivel_offsets[1]  +0.6275 ± 0.1840 deg``."""
    lines = []
    for row in result.table():
        value, unit = _display(row["value"], row["unit"])
        std, _ = _display(row["std"], row["unit"])
        std_text = f"{std:.4f}" if math.isfinite(std) else "nan (not determined)"
        label = f"{row['name']}[{row['index']}]"
        lines.append(f"  {label:<24} {value:+10.4f} ± {std_text} {unit}")
    return lines


def _rms(residual: torch.Tensor) -> torch.Tensor:
    return torch.sqrt((residual.detach() ** 2).mean(-1)).cpu()


def _sample_ids(result, sample_ids) -> list[int]:
    ids = result.samples if sample_ids is None else torch.as_tensor(sample_ids)
    ids = [int(i) for i in torch.as_tensor(ids).reshape(-1).tolist()]
    if len(ids) != len(result.samples):
        raise ValueError(
            f"write_calibration: sample_ids has {len(ids)} entries but the calibration used"
            f" {len(result.samples)} samples"
        )
    return ids


def _pose_table(result, ids) -> pd.DataFrame:
    frame = pd.DataFrame({"sample": ids})
    poses, tensions = result.poses.cpu(), result.tensions.cpu()
    for j, name in enumerate(_POSE):
        frame[name] = poses[:, j].tolist()
    for i in range(tensions.shape[1]):
        frame[f"t_{i + 1}"] = tensions[:, i].tolist()
    return frame


def _residual_table(result, ids) -> pd.DataFrame:
    """Long format: ``sample, sensor, unit, rms_before, rms_after`` (SI units)."""
    rows = []
    rms = {name: (_rms(result.before[name][0]), _rms(r)) for name, (r, _) in result.after.items()}
    for k, sample in enumerate(ids):
        for name, (before, after) in rms.items():
            rows.append(
                {
                    "sample": sample,
                    "sensor": name,
                    "unit": SENSOR_UNITS.get(name, ""),
                    "rms_before": float(before[k]),
                    "rms_after": float(after[k]),
                }
            )
    return pd.DataFrame(rows, columns=["sample", "sensor", "unit", "rms_before", "rms_after"])


def _medians(result) -> dict[str, tuple[float, float]]:
    """Sensor → (median RMS before, after) over the samples [SI]."""
    return {
        name: (float(_rms(result.before[name][0]).median()), float(_rms(r).median()))
        for name, (r, _) in result.after.items()
    }


# ---------------------------------------------------------------------------- reports
def _mode_lines(j: int, mode) -> list[str]:
    combination, _, trade = mode.words.partition(" ↔ ")
    std = "unbounded" if not math.isfinite(mode.std) else f"{mode.std:.3g}"
    lines = [f"  {j}. {mode.kind}, deviation {std}: {combination}"]
    if trade:
        lines.append(f"     trades with the poses: {trade}")
    if mode.kind == "weak":
        lines.append(
            f"     The data cannot decide this combination well: its deviation is {mode.std:.3g}"
            f" times its scale, because it trades with the poses ({trade or 'spread over all'})."
            " More varied poses, another sensor or a prior would pin it down."
        )
    elif mode.kind == "unobservable":
        lines.append(
            "     The data cannot decide this combination at all: it trades exactly with the"
            f" poses ({trade or 'spread over all'}); its value comes from the prior alone."
        )
    return lines


def _scales(result) -> str:
    parts = []
    for group in result.layout.names:
        unit = result.layout.units[result.layout.slices[group].start]
        value, shown = _display(WEAK_STD[group], unit)
        parts.append(f"{group} {value:g} {shown}")
    return ", ".join(parts)


def identifiability_report(result) -> str:
    """A readable report of a calibration: what was estimated, the joint solve, the singular
    values, each mode with its kind, deviation (in units of the parameter scales) and words (a
    sentence for a weak or unobservable one: the data cannot decide it, and what it trades
    with), the estimates ± one standard deviation [mm, deg, %], the loss before and after and
    each sensor's median RMS residual before and after [mm, deg, N].

    Args:
        result: a :class:`~cdpr_fk.calibration.CalibrationResult`.

    Returns:
        the text (several lines, ending with a newline).
    """
    robot, layout = result.robot, result.layout
    prior = ", ".join(f"{g} {s:g}" for g, s in result.prior.items()) or "none"
    lines = [
        f"Self-calibration of {robot.name or 'the robot'}: {len(result.samples)} samples,"
        f" sensors {', '.join(result.after)}",
        f"Estimated: {', '.join(layout.names)} ({layout.size} values); prior: {prior}",
        f"Joint Levenberg-Marquardt: {result.iterations} iterations,"
        f" {'converged' if result.converged else 'NOT converged'}",
        f"Loss (stacked objective): before {result.loss_before:.6g}, after {result.loss_after:.6g}",
        "",
        "Singular values of the scaled reduced parameter Jacobian (largest first):",
        "  " + "  ".join(f"{float(s):.4g}" for s in result.singular_values),
        "",
        f"Modes, weakest first (deviation in units of the parameter scales: {_scales(result)};"
        " above 1: weak; no information at all: unobservable):",
    ]
    for j, mode in enumerate(result.modes, start=1):
        lines += _mode_lines(j, mode)
    lines += ["", "Estimates (± one standard deviation):"] + _estimates(result)
    lines += ["", "Median RMS residual per sensor, before → after:"]
    for name, (before, after) in _medians(result).items():
        b, unit = _display(before, SENSOR_UNITS.get(name, ""))
        a, _ = _display(after, SENSOR_UNITS.get(name, ""))
        lines.append(f"  {name:<14} {b:.4g} {unit} → {a:.4g} {unit}")
    return "\n".join(lines) + "\n"


def calibration_summary(result) -> str:
    """The short table a script prints: each estimate ± std [mm, deg, %], the weak and
    unobservable modes, and the loss before and after.

    Args:
        result: a :class:`~cdpr_fk.calibration.CalibrationResult`.

    Returns:
        the text (no trailing newline).
    """
    lines = [f"  {'parameter':<24} {'value':>10} ± std"] + _estimates(result)
    for mode in result.modes:
        if mode.kind != "observable":
            std = "unbounded" if not math.isfinite(mode.std) else f"{mode.std:.3g}"
            lines.append(f"{mode.kind} (deviation {std} of its scale): {mode.words}")
    lines.append(
        f"loss {result.loss_before:.4g} → {result.loss_after:.4g} ({result.iterations}"
        f" iterations, {'converged' if result.converged else 'NOT converged'})"
    )
    return "\n".join(lines)


# ---------------------------------------------------------------------------- files
def _residual_figure(result, ids):
    """Per sensor: each sample's RMS residual before and after (bars) [mm, deg, N]."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    names = list(result.after)
    ncols = min(3, len(names))
    nrows = math.ceil(len(names) / ncols)
    fig = Figure(figsize=(5.0 * ncols, 3.6 * nrows))
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    x = torch.arange(len(ids), dtype=torch.float64).numpy()
    for j, name in enumerate(names):
        ax = axes[j // ncols, j % ncols]
        unit = SENSOR_UNITS.get(name, "")
        before, shown = _display(_rms(result.before[name][0]).numpy(), unit)
        after, _ = _display(_rms(result.after[name][0]).numpy(), unit)
        ax.bar(x - 0.2, before, width=0.4, label="before")
        ax.bar(x + 0.2, after, width=0.4, label="after")
        ax.set_xticks(x, [str(i) for i in ids], fontsize="small", rotation=45)
        ax.set(title=name, xlabel="sample", ylabel=f"RMS residual [{shown}]")
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize="small")
    for j in range(len(names), nrows * ncols):
        axes[j // ncols, j % ncols].set_visible(False)
    fig.tight_layout()
    return fig


def _tensorboard(result, directory: Path) -> None:
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(log_dir=str(directory))
    try:
        writer.add_scalar("calibrate/loss_before", result.loss_before, 0)
        writer.add_scalar("calibrate/loss_after", result.loss_after, 0)
        writer.add_scalar("calibrate/iterations", float(result.iterations), 0)
        for row in result.table():
            tag = f"calibrate/{row['name']}_{row['index']}"
            writer.add_scalar(tag, row["value"], 0)
            writer.add_scalar(f"{tag}_std", row["std"], 0)
        for name, (before, after) in _medians(result).items():
            writer.add_scalar(f"calibrate/{name}_median_rms_before", before, 0)
            writer.add_scalar(f"calibrate/{name}_median_rms_after", after, 0)
    finally:
        writer.close()


def _write(path: Path, write) -> None:
    """``write(tmp)`` then rename: the file is complete or absent, never truncated."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def write_calibration(
    result, output_dir, sample_ids=None, tensorboard: bool = True
) -> dict[str, Path]:
    """Write a calibration run's files to ``output_dir``.

    * ``parameters.csv``: ``name, index, value, std, unit`` (SI: m, rad, -), one row per value;
    * ``poses.csv``: ``sample, x, y, z, phi, theta, psi, t_1..t_m`` [m, rad, N], the jointly
      estimated pose and tensions of each calibration sample;
    * ``residuals.csv``: ``sample, sensor, unit, rms_before, rms_after`` [SI], each sample's
      RMS residual per sensor before (the robot as given) and after calibration;
    * ``identifiability.txt``: :func:`identifiability_report`;
    * ``robot.yaml``: :func:`robot_yaml` of the calibrated robot, and the same robot named
      ``<name>_calibrated`` (characters other than letters, digits, ``_`` and ``-`` of the
      name replaced by ``_``) as ``conf/robot/<name>_calibrated.yaml``, so that
      ``scripts/track.py --config-dir <output_dir>/conf robot=<name>_calibrated`` uses it (a
      folder of its own: Hydra would take the run dir's ``figures/`` and ``tensorboard/``
      for config groups);
    * ``figures/residuals.png``: per sensor, each sample's RMS residual before and after;
    * with ``tensorboard``, scalars under ``tensorboard/``: ``calibrate/loss_before``,
      ``calibrate/loss_after``, ``calibrate/iterations``, ``calibrate/<group>_<index>`` and
      ``..._std`` [SI], ``calibrate/<sensor>_median_rms_before`` / ``_after`` [SI].

    Args:
        result: a :class:`~cdpr_fk.calibration.CalibrationResult`.
        output_dir: the folder (created if needed).
        sample_ids: ``(K,)`` labels of the samples (e.g. a recording's ``sample`` column at
            ``result.samples``); default ``result.samples``, the rows of the data.
        tensorboard: also write the TensorBoard scalars.

    Returns:
        path relative to ``output_dir`` (e.g. ``"parameters.csv"``, ``"figures/residuals.png"``,
        ``"conf/robot/irma4u_calibrated.yaml"``, ``"tensorboard"``) → its path.

    Raises:
        ValueError: ``sample_ids`` of another length than ``result.samples``.
    """
    out = Path(output_dir)
    ids = _sample_ids(result, sample_ids)
    name = result.robot.name or "robot"
    calibrated = (re.sub(r"[^A-Za-z0-9_\-]+", "_", name).strip("_") or "robot") + "_calibrated"
    header = (
        f"{name}, calibrated ({', '.join(result.layout.names)}) from {len(ids)} samples by"
        " cdpr_fk.calibration"
    )
    texts = {
        "parameters.csv": pd.DataFrame(
            result.table(), columns=["name", "index", "value", "std", "unit"]
        ).to_csv(index=False),
        "poses.csv": _pose_table(result, ids).to_csv(index=False),
        "residuals.csv": _residual_table(result, ids).to_csv(index=False),
        "identifiability.txt": identifiability_report(result),
        "robot.yaml": robot_yaml(result.robot, header),
        f"conf/robot/{calibrated}.yaml": robot_yaml(result.robot.replace(name=calibrated), header),
    }
    files = {}
    for rel, text in texts.items():
        files[rel] = out / rel
        _write(files[rel], lambda tmp, text=text: tmp.write_text(text, encoding="utf-8"))
    fig = _residual_figure(result, ids)
    files["figures/residuals.png"] = out / "figures" / "residuals.png"
    _write(files["figures/residuals.png"], lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    if tensorboard:
        files["tensorboard"] = out / "tensorboard"
        _tensorboard(result, files["tensorboard"])
    log.info("calibration written to %s (%d files)", out, len(files))
    return files
