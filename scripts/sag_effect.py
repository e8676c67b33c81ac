"""What sag changes, measured: the straight-cable model against the sag model, same lengths.

    python scripts/sag_effect.py                        # the table of docs/sagging_cables.md

Composes ``conf/sag_effect.yaml``; per case, the robot and path of ``track.py <overrides>``,
:func:`cdpr_fk.analysis.sag_effect.sag_effect` at the path's ground-truth lengths; prints a
Markdown table (pose, tension, sag, ``w L0 / T``)."""

import hydra
from hydra import compose
from hydra.utils import instantiate
from omegaconf import DictConfig

from cdpr_fk import cli
from cdpr_fk.analysis.sag_effect import sag_effect

HEADER = (
    "| robot | position error mean / max [mm] | orientation error mean / max [deg] "
    "| exit tension error mean / max [N] | max sag [m] | max w L0 / T "
    "| chord shortening max [mm] | weight stretch max [mm] |"
)


def row(label: str, overrides: list, num_waypoints: int) -> str:
    """One case: compose track.py's robot and path, solve both models, one table row."""
    cfg = compose(
        config_name="track", overrides=[*overrides, f"path.num_waypoints={num_waypoints}"]
    )
    robot = cli.checked_robot(instantiate(cfg.robot))
    data = instantiate(cfg.path, robot=robot)
    s = sag_effect(robot, data.lengths, data.poses, data.wrenches).summary()
    if s["converged"] < 1.0:
        label += f" ({s['converged']:.0%} converged)"
    return (
        f"| {label} | {s['position_mean_mm']:.3g} / {s['position_max_mm']:.3g} "
        f"| {s['orientation_mean_deg']:.3g} / {s['orientation_max_deg']:.3g} "
        f"| {s['exit_tension_mean_n']:.3g} / {s['exit_tension_max_n']:.3g} "
        f"| {s['max_sag_m']:.3g} | {s['weight_ratio_max']:.3g} "
        f"| {s['chord_shortening_max_mm']:.3g} | {s['weight_stretch_max_mm']:.3g} |"
    )


@hydra.main(version_base="1.3", config_path="../conf", config_name="sag_effect")
def main(cfg: DictConfig) -> None:
    """Print the table, one row per case of ``cfg.cases`` (those of ``cfg.only``)."""
    lines = [HEADER, "|" + " --- |" * 8]
    only = list(cfg.cases) if cfg.only is None else list(cfg.only)
    if set(only) - set(cfg.cases):
        raise SystemExit(f"only: no case {sorted(set(only) - set(cfg.cases))}; {list(cfg.cases)}")
    lines += [row(k, list(cfg.cases[k]), int(cfg.num_waypoints)) for k in only]
    print("\n".join(lines))


if __name__ == "__main__":
    main()
