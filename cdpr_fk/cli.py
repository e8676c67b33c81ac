"""The scripts' own layer: what ``scripts/*.py`` do with a composed Hydra config before they
instantiate it.

**Solver variants are diffs.** A solver config of ``conf/solvers/`` may be declared as a variant
of a base config (a top-level key of the composed config, e.g. ``lm`` or ``ufknn``): the key
``_base_`` names the base and the other keys are what the variant changes. ``conf/solvers/
lm_paper_regime.yaml``::

    solvers:
      lm_paper_regime:
        _base_: lm               # conf/lm/, with the command line's lm.* overrides
        name: lm_paper_regime
        stopping:
          residual_tol: 1.0e-3

:func:`merge_variants` merges each variant once, after composition: the base's settings, then
the variant's on top. Every setting of the base — ``lm.tol=…`` or ``ufknn.compile=false`` on
the command line included — reaches the variant unless the variant changes it itself. A
component the variant changes to another class (a mapping whose ``_target_`` differs from the
base's, e.g. UFKNN's optimizer) replaces the base's component whole, so none of the base's
arguments leak into it.
"""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf, open_dict

__all__ = ["BASE_KEY", "merge_variants"]

BASE_KEY = "_base_"
"""The key of a solver config that names its base config (see the module docstring)."""


def _merged(base, diff):
    """``diff`` merged onto ``base`` (plain containers): mappings key by key, recursively, unless
    ``diff`` names another ``_target_`` (another component: it replaces ``base`` whole); any other
    value of ``diff`` replaces the base's."""
    if not isinstance(base, dict) or not isinstance(diff, dict):
        return diff
    if "_target_" in diff and diff["_target_"] != base.get("_target_"):
        return diff
    out = dict(base)
    for key, value in diff.items():
        out[key] = _merged(base[key], value) if key in base else value
    return out


def merge_variants(cfg: DictConfig) -> DictConfig:
    """Replace, in ``cfg.solvers``, every variant (a solver config with ``_base_``) by its base
    config with the variant's keys merged on top (module docstring); in place, and returned.

    The merged configs keep their interpolations (``${mu}``, ``${seed}``), resolved against
    ``cfg`` as before. A config without ``solvers`` or without variants is returned unchanged.

    Raises:
        ValueError: ``solvers.<name>._base_`` that is not a string naming a mapping of ``cfg``
            (e.g. ``'lm'``), or a base that is itself a variant.
    """
    solvers = cfg.get("solvers")
    if not isinstance(solvers, DictConfig):
        return cfg
    for name in list(solvers):
        node = solvers[name]
        if not isinstance(node, DictConfig) or BASE_KEY not in node:
            continue
        base_name = node[BASE_KEY]
        base = cfg.get(base_name) if isinstance(base_name, str) else None
        if not isinstance(base, DictConfig):
            raise ValueError(
                f"solvers.{name}.{BASE_KEY} must name a solver config of this run (e.g. 'lm',"
                f" 'ufknn'), got {base_name!r}"
            )
        if BASE_KEY in base:
            raise ValueError(f"solvers.{name}: its base {base_name!r} is a variant itself")
        diff = OmegaConf.to_container(node, resolve=False)
        diff.pop(BASE_KEY)
        merged = _merged(OmegaConf.to_container(base, resolve=False), diff)
        with open_dict(solvers):
            solvers[name] = merged
    return cfg
