"""The files of a calibration run, and the calibrated robot as a config.

:func:`~cdpr_fk.model.robot_yaml` (re-exported here; it lives next to the robot) writes a
:class:`~cdpr_fk.CableRobot` as a robot config YAML (what ``conf/robot/*.yaml`` hold) that
instantiates to the same robot; :func:`write_calibration` writes
a :class:`~cdpr_fk.calibration.CalibrationResult`'s tables, its identifiability report
(:func:`identifiability_report`), the calibrated robot's config, a residual figure and
TensorBoard scalars; :func:`calibration_summary` is the short table a script prints.

Display units: lengths in mm, angles in degrees, gains in %, and every printed estimate says so,
next to the value written to ``robot.yaml``'s ``sensor_offsets:`` in its unit (SI: m, rad, -),
so that nobody types degrees where radians are read; the mode deviations are in units of the
parameter scales (:data:`~cdpr_fk.calibration.WEAK_STD`: 1 mm, 0.25°, 2 %).
"""

from __future__ import annotations

import logging
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from ..core.files import write_atomic
from ..model.robot_yaml import robot_yaml
from ..model.sensors import SENSOR_UNITS
from .parameters import WEAK_STD
from .verdict import CalibrationRefused, robot_verdict

__all__ = ["calibration_summary", "identifiability_report", "robot_yaml", "write_calibration"]

log = logging.getLogger(__name__)

_DISPLAY = {
    "m": ("mm", 1e3),
    "rad": ("deg", 180.0 / math.pi),
    "-": ("%", 100.0),
    "N": ("N", 1.0),
    "1/N": ("mm/(kN m)", 1e6),  # a compliance: mm of elongation per kN on a 1 m cable
}
_POSE = ("x", "y", "z", "phi", "theta", "psi")
_OFFSET_KEY = {
    "length_offsets": "lengths",
    "swivel_offsets": "swivels",
    "inclinometer_offsets": "inclinometer",
    "load_cell_gains": "load_cell_gains",
}
_UNITS_NOTE = (
    "shown in mm, deg, %; robot.yaml's sensor_offsets and parameters.csv are in SI: m, rad, -"
)
FIGURE_BARS = 40
"""Up to this many samples the residual figure has a labelled bar pair per sample."""
FIGURE_POINTS = 2000
"""Above :data:`FIGURE_BARS` samples each curve of the residual figure has at most this many
points: the largest RMS residual of each run of consecutive samples (a spike is never hidden)."""


# ---------------------------------------------------------------------------- tables
def _display(value: float, unit: str) -> tuple[float, str]:
    shown, scale = _DISPLAY.get(unit, (unit, 1.0))
    return value * scale, shown


def _estimates(result) -> list[str]:
    """One line per estimated value, in display units, and for a sensor offset the value
    ``robot.yaml`` holds in its own unit: ``swivel_offsets[1]  +0.6275 ± 0.1840 deg  ->
    robot.yaml sensor_offsets.swivels[1] = +0.01095 rad``."""
    lines = []
    offsets = result.robot.sensor_offsets
    for row in result.table():
        value, unit = _display(row["value"], row["unit"])
        std, _ = _display(row["std"], row["unit"])
        std_text = f"{std:.4f}" if math.isfinite(std) else "nan (not determined)"
        label = f"{row['name']}[{row['index']}]"
        line = f"  {label:<24} {value:+10.4f} ± {std_text} {unit}"
        key = _OFFSET_KEY.get(row["name"])
        if row["unit"] == "1/N":
            ea = result.robot.cable.stiffness()[row["index"] - 1]
            line += f"  -> robot.yaml cable: E0 A0 = {float(ea) / 1e3:.5g} kN"
        if key is not None:
            written = offsets[key][row["index"] - 1]
            line += f"  -> robot.yaml sensor_offsets.{key}[{row['index']}] = {written:+.6g}"
            line += f" {row['unit']}"
        lines.append(line)
    return lines


def _effective(result) -> str:
    """The effective number of samples of the modes (:mod:`cdpr_fk.calibration.modes`)."""
    k = len(result.samples)
    taus = [m.correlation_time for m in result.modes if m.kind != "unobservable"]
    if not taus:
        return f"effective samples: none of the {k} decides a mode"
    if max(taus) == 1.0:
        return f"effective samples: all {k} (no significant correlation between consecutive ones)"

    def span(a: float, b: float) -> str:
        return f"{a:.3g}" if f"{a:.3g}" == f"{b:.3g}" else f"{a:.3g}–{b:.3g}"

    return (
        f"effective samples per mode: {span(k / max(taus), k / min(taus))} of {k} (consecutive"
        f" samples are correlated: deviations × {span(min(taus) ** 0.5, max(taus) ** 0.5)})"
    )


def _repeats_line(result) -> str | None:
    """The rows left out as repeats (1-based data rows), or ``None``."""
    if not len(result.repeats):
        return None
    pairs = [f"{a + 1} (= {b + 1})" for a, b in result.repeats[:10].tolist()]
    more = f", ... ({len(result.repeats)} in all)" if len(result.repeats) > 10 else ""
    return (
        f"repeated readings counted once: data rows {', '.join(pairs)}{more} (1-based; each"
        " repeats an earlier row exactly)"
    )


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
    """Long format, sample-major: ``sample, sensor, unit, rms_before, rms_after`` (SI units)."""
    names = list(result.after)
    before = torch.stack([_rms(result.before[n][0]) for n in names], -1)  # (K, S)
    after = torch.stack([_rms(result.after[n][0]) for n in names], -1)
    return pd.DataFrame(
        {
            "sample": np.repeat(np.asarray(ids, dtype=np.int64), len(names)),
            "sensor": np.tile(np.asarray(names, dtype=object), len(ids)),
            "unit": np.tile(np.asarray([SENSOR_UNITS.get(n, "") for n in names]), len(ids)),
            "rms_before": before.reshape(-1).numpy(),
            "rms_after": after.reshape(-1).numpy(),
        }
    )


def _medians(result) -> dict[str, tuple[float, float]]:
    """Sensor → (median RMS before, after) over the samples [SI]."""
    return {
        name: (float(_rms(result.before[name][0]).median()), float(_rms(r).median()))
        for name, (r, _) in result.after.items()
    }


# ---------------------------------------------------------------------------- reports
def _mode_lines(j: int, mode, k: int) -> list[str]:
    combination, _, trade = mode.words.partition(" ↔ ")
    std = "unbounded" if not math.isfinite(mode.std) else f"{mode.std:.3g}"
    lines = [f"  {j}. {mode.kind}, deviation {std}: {combination}"]
    if mode.kind != "unobservable" and mode.correlation_time > 1.0:
        lines.append(
            f"     correlation time {mode.correlation_time:.3g}: {k / mode.correlation_time:.3g}"
            f" effective samples of {k} (deviation × {math.sqrt(mode.correlation_time):.3g})"
        )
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


def _verdict_lines(result) -> list[str]:
    """The pose move, what the deviations allow and whether the robot may be written
    (:func:`~cdpr_fk.calibration.robot_verdict`)."""
    verdict = robot_verdict(result)
    line = verdict.line()
    lines = [f"  {line[0].upper()}{line[1:]}."]
    if verdict.refused:
        groups = verdict.message.partition(" + pose: ")[0]
        why = verdict.message.partition("the data cannot separate them: ")[2]
        lines.append(
            f"  Refused: the data cannot separate {groups} from the pose: {why}. robot.yaml is"
            " written only with force (calibrate.force=true)."
        )
    else:
        lines.append("  Every combination that moves the poses is decided by the data.")
    return lines


def identifiability_report(result) -> str:
    """A readable report of a calibration: what was estimated, the joint solve, the singular
    values, each mode with its kind, deviation (in units of the parameter scales, with its
    correlation time and effective number of samples) and words (a sentence for a weak or
    unobservable one: the data cannot decide it, and what it trades with), the estimates ± one
    standard deviation [mm, deg, %] with the value robot.yaml holds [m, rad, -], the loss
    before and after and each sensor's median RMS residual before and after [mm, deg, N].

    Args:
        result: a :class:`~cdpr_fk.calibration.CalibrationResult`.

    Returns:
        the text (several lines, ending with a newline).
    """
    robot, layout = result.robot, result.layout
    prior = ", ".join(f"{g} {s:g}" for g, s in result.prior.items()) or "none"
    extra = [_effective(result), _repeats_line(result)]
    lines = [
        f"Self-calibration of {robot.name or 'the robot'}: {len(result.samples)} samples,"
        f" sensors {', '.join(result.after)}",
        f"Estimated: {', '.join(layout.names)} ({layout.size} values); prior: {prior}",
        f"Joint Levenberg-Marquardt: {result.iterations} iterations,"
        f" {'converged' if result.converged else 'NOT converged'}",
        f"Loss (stacked objective): before {result.loss_before:.6g}, after {result.loss_after:.6g}",
        *(line[0].upper() + line[1:] for line in filter(None, extra)),
        "",
        "Singular values of the scaled reduced parameter Jacobian (largest first):",
        "  " + "  ".join(f"{float(s):.4g}" for s in result.singular_values),
        "",
        f"Modes, weakest first (deviation in units of the parameter scales: {_scales(result)};"
        " above 1: weak; no information at all: unobservable):",
    ]
    for j, mode in enumerate(result.modes, start=1):
        lines += _mode_lines(j, mode, len(result.samples))
    lines += ["", "Writing the robot:", *_verdict_lines(result)]
    lines += ["", f"Estimates (± one standard deviation; {_UNITS_NOTE}):"] + _estimates(result)
    lines += ["", "Median RMS residual per sensor, before → after:"]
    for name, (before, after) in _medians(result).items():
        b, unit = _display(before, SENSOR_UNITS.get(name, ""))
        a, _ = _display(after, SENSOR_UNITS.get(name, ""))
        lines.append(f"  {name:<14} {b:.4g} {unit} → {a:.4g} {unit}")
    return "\n".join(lines) + "\n"


def calibration_summary(result) -> str:
    """The short table a script prints: each estimate ± std [mm, deg, %] with the value
    robot.yaml holds [m, rad, -], the weak and unobservable modes, the effective number of
    samples, the repeated rows counted once, and the loss before and after.

    Args:
        result: a :class:`~cdpr_fk.calibration.CalibrationResult`.

    Returns:
        the text (no trailing newline).
    """
    lines = [f"  {'parameter':<24} {'value':>10} ± std ({_UNITS_NOTE})"] + _estimates(result)
    for mode in result.modes:
        if mode.kind != "observable":
            std = "unbounded" if not math.isfinite(mode.std) else f"{mode.std:.3g}"
            lines.append(f"{mode.kind} (deviation {std} of its scale): {mode.words}")
    lines += [_effective(result), *filter(None, [_repeats_line(result)])]
    verdict = robot_verdict(result)
    lines.append(verdict.line() + ("" if not verdict.refused else "; not separated from the pose"))
    lines.append(
        f"loss {result.loss_before:.4g} → {result.loss_after:.4g} ({result.iterations}"
        f" iterations, {'converged' if result.converged else 'NOT converged'})"
    )
    return "\n".join(lines)


# ---------------------------------------------------------------------------- files
def _decimated(values: np.ndarray, step: int) -> np.ndarray:
    """The largest of each run of ``step`` consecutive values (the last run may be shorter)."""
    pad = (-len(values)) % step
    padded = np.concatenate([values, np.full(pad, -np.inf)])
    return padded.reshape(-1, step).max(1)


def _residual_figure(result, ids):
    """Per sensor: each sample's RMS residual before and after [mm, deg, N] — labelled bars for
    up to :data:`FIGURE_BARS` samples, else two curves of at most :data:`FIGURE_POINTS` points
    (the largest of each run of consecutive samples). Vectorised: a few artists per axis,
    whatever the number of samples (one bar and one tick label per sample took about 50 s for
    1 280 samples)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    names = list(result.after)
    ncols = min(3, len(names))
    nrows = math.ceil(len(names) / ncols)
    fig = Figure(figsize=(5.0 * ncols, 3.6 * nrows))
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    k = len(ids)
    labels = np.asarray(ids, dtype=np.float64)
    ordered = k < 2 or bool((np.diff(labels) > 0).all())
    x = labels if ordered else np.arange(k, dtype=np.float64)
    step = max(1, math.ceil(k / FIGURE_POINTS))
    for j, name in enumerate(names):
        ax = axes[j // ncols, j % ncols]
        unit = SENSOR_UNITS.get(name, "")
        before, shown = _display(_rms(result.before[name][0]).numpy(), unit)
        after, _ = _display(_rms(result.after[name][0]).numpy(), unit)
        title = name
        if k <= FIGURE_BARS:
            pos = np.arange(k, dtype=np.float64)
            ax.bar(pos - 0.2, before, width=0.4, label="before")
            ax.bar(pos + 0.2, after, width=0.4, label="after")
            ax.set_xticks(pos, [str(i) for i in ids], fontsize="small", rotation=45)
            xlabel = "sample"
        else:
            xs = x[::step]
            ax.plot(xs, _decimated(before, step), lw=0.8, label="before")
            ax.plot(xs, _decimated(after, step), lw=0.8, label="after")
            xlabel = "sample" if ordered else "calibration sample (position)"
            if step > 1:
                title = f"{name} (largest of every {step} samples)"
        ax.set(title=title, xlabel=xlabel, ylabel=f"RMS residual [{shown}]")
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


def _robot_texts(result, num_samples: int, forced: str | None = None) -> dict[str, str]:
    """The calibrated robot's two configs (``conf/robot/<name>_calibrated.yaml``, then
    ``robot.yaml``, the last file written), their header naming any weak combination and, when
    ``forced``, why it would have been refused."""
    name = result.robot.name or "robot"
    calibrated = (re.sub(r"[^A-Za-z0-9_\-]+", "_", name).strip("_") or "robot") + "_calibrated"
    header = (
        f"{name}, calibrated ({', '.join(result.layout.names)}) from {num_samples} samples by"
        " cdpr_fk.calibration"
    )
    weak = sum(mode.kind == "weak" for mode in result.modes)
    if weak:
        header += (
            f"\nWARNING: {weak} weakly observable combination(s) of these values: see"
            " identifiability.txt"
        )
    if forced:
        header += f"\nWARNING: {forced}"
    return {
        f"conf/robot/{calibrated}.yaml": robot_yaml(result.robot.replace(name=calibrated), header),
        "robot.yaml": robot_yaml(result.robot, header),
    }


def _tables(result, ids) -> dict[str, str]:
    """The text files of a run but the robot's, by path."""
    columns = ["name", "index", "value", "std", "unit"]
    return {
        "parameters.csv": pd.DataFrame(result.table(), columns=columns).to_csv(index=False),
        "poses.csv": _pose_table(result, ids).to_csv(index=False),
        "residuals.csv": _residual_table(result, ids).to_csv(index=False),
        "identifiability.txt": identifiability_report(result),
    }


def _robots_or_refusal(result, num_samples: int, force, force_key: str):
    """``(robot configs, refusal)``: the configs to write last (their header saying why they
    would have been refused, when forced) and, when refused and not forced, ``(message,
    verdict)`` to raise instead of writing them (else ``None``)."""
    if not isinstance(force, bool):
        raise ValueError(f"{force_key.split('=')[0]} must be true or false, got {force!r}")
    verdict = robot_verdict(result)
    forced, refusal = None, None
    if verdict.refused and force:
        forced = f"written with {force_key} although {verdict.message}"
        log.warning("calibrate: robot.yaml %s", forced)
    elif verdict.refused:
        text = f"calibrate: {verdict.message}; not writing robot.yaml; {force_key} writes it anyway"
        refusal = (text, verdict)
    return _robot_texts(result, num_samples, forced), refusal


def write_calibration(
    result,
    output_dir,
    sample_ids=None,
    tensorboard: bool = True,
    force: bool = False,
    force_key: str = "force=True",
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
    * ``figures/residuals.png``: per sensor, each sample's RMS residual before and after
      (bars up to :data:`FIGURE_BARS` samples, else curves of at most :data:`FIGURE_POINTS`
      points, the largest of each run of consecutive samples);
    * with ``tensorboard``, scalars under ``tensorboard/``: ``calibrate/loss_before``,
      ``calibrate/loss_after``, ``calibrate/iterations``, ``calibrate/<group>_<index>`` and
      ``..._std`` [SI], ``calibrate/<sensor>_median_rms_before`` / ``_after`` [SI].

    The calibrated robot's two files are removed first and written last, after every other
    file: a ``robot.yaml`` in ``output_dir`` is always that of a finished write (an interrupted
    one, Ctrl-C included, leaves none, nor an earlier run's next to this run's tables). Its
    header names the weakly observable combinations, if any. A robot the data cannot separate
    from the pose (:func:`~cdpr_fk.calibration.robot_verdict`) is written only with ``force``
    (its header then says why it would have been refused).

    Args:
        result: a :class:`~cdpr_fk.calibration.CalibrationResult`.
        output_dir: the folder (created if needed).
        sample_ids: ``(K,)`` labels of the samples (e.g. a recording's ``sample`` column at
            ``result.samples``); default ``result.samples``, the rows of the data.
        tensorboard: also write the TensorBoard scalars.
        force, force_key: write the robot even when the verdict refuses it; how the message
            names it (``"calibrate.force=true"`` for the script's config).

    Returns:
        path relative to ``output_dir`` (e.g. ``"parameters.csv"``, ``"figures/residuals.png"``,
        ``"conf/robot/irma4u_calibrated.yaml"``, ``"tensorboard"``) → its path.

    Raises:
        ValueError: ``sample_ids`` of another length than ``result.samples``.
        CalibrationRefused: (a ``ValueError``) refused and not ``force``, after every other
            file: ``"calibrate: <verdict.message>; not writing robot.yaml; <force_key> writes
            it anyway"``.
    """
    out = Path(output_dir)
    ids = _sample_ids(result, sample_ids)
    robots, refusal = _robots_or_refusal(result, len(ids), force, force_key)
    for rel in robots:
        (out / rel).unlink(missing_ok=True)
    files = {}

    def write_text(rel: str, text: str) -> None:
        files[rel] = write_atomic(out / rel, lambda tmp: tmp.write_text(text, encoding="utf-8"))

    for rel, text in _tables(result, ids).items():
        write_text(rel, text)
    fig, png = _residual_figure(result, ids), "figures/residuals.png"
    files[png] = write_atomic(out / png, lambda t: fig.savefig(t, dpi=110, format="png"))
    if tensorboard:
        files["tensorboard"] = out / "tensorboard"
        _tensorboard(result, files["tensorboard"])
    if refusal is not None:
        raise CalibrationRefused(refusal[0], files, refusal[1])
    for rel, text in robots.items():
        write_text(rel, text)
    log.info("calibration written to %s (%d files)", out, len(files))
    return files
