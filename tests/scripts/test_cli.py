"""The scripts' layer (cdpr_fk.cli): solver variants declared as a base plus a diff, merged once; a
script's Hydra task in a single run and in a sweep."""

from __future__ import annotations

import pytest
import torch
import yaml
from conftest import CONF, compose_config
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import OmegaConf

from cdpr_fk.cli import merge_variants

VARIANTS = {"lm_paper_regime": "lm", "ufknn_closed_form": "ufknn", "ufknn_gn": "ufknn"}


def _leaves(tree, prefix=""):
    """``{dotted key: value}`` of a nested mapping's leaves."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict) and value:
            out.update(_leaves(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _own_keys(variant: str) -> dict:
    """The keys a variant's own file sets (its diff), dotted, with their values."""
    text = yaml.safe_load((CONF / "solvers" / f"{variant}.yaml").read_text())
    diff = dict(text["solvers"][variant])
    assert diff.pop("_base_") == VARIANTS[variant]
    assert diff.pop("_target_") == "cdpr_fk.cli.unmerged_variant"  # the guard, not a change
    return _leaves(diff)


def test_every_setting_of_the_base_reaches_every_variant():
    plain = compose_config("experiment=paper")
    overrides, want = [], {}
    for base in ("lm", "ufknn"):
        leaves = _leaves(OmegaConf.to_container(plain[base], resolve=False))
        for i, key in enumerate(sorted(leaves)):
            if key.rsplit(".", 1)[-1] in ("_target_", "_partial_"):
                continue  # the classes: what a variant is
            value = 1000 + 10 * len(want) + i  # one distinct number per setting
            overrides.append(f"{base}.{key}={value}")
            want[(base, key)] = value
    cfg = compose_config("experiment=paper", *overrides)
    assert list(cfg.solvers) == ["lm_paper_regime", "ufknn", "lm", "ufknn_closed_form", "ufknn_gn"]
    for variant, base in VARIANTS.items():
        got = _leaves(OmegaConf.to_container(cfg.solvers[variant], resolve=True))
        own = _own_keys(variant)
        for (b, key), value in want.items():
            if b != base or key in own:
                continue
            if variant == "ufknn_gn" and key.startswith("optimizer."):
                continue  # its own optimizer, another class: none of SGD's arguments
            assert got[key] == value, f"{base}.{key} does not reach {variant}"
        for key, value in own.items():
            assert got[key] == value, f"{variant} lost its own {key}"
        assert "_base_" not in cfg.solvers[variant]


def test_the_reported_case_reaches_the_ufknn_variants():
    cfg = compose_config("experiment=paper", "ufknn.compile=false", "ufknn.hidden=40")
    for name in ("ufknn", "ufknn_closed_form", "ufknn_gn"):
        assert cfg.solvers[name].compile is False and cfg.solvers[name].hidden == 40
    assert cfg.solvers.ufknn_closed_form.warmup == "closed_form"  # paper's ufknn: algorithm1
    assert cfg.solvers.ufknn.warmup == "algorithm1"


def test_a_component_of_another_class_replaces_the_base_one_whole():
    cfg = compose_config("experiment=paper", "ufknn.optimizer.lr=0.5")
    gn = OmegaConf.to_container(cfg.solvers.ufknn_gn.optimizer)
    assert gn == {"_target_": "cdpr_fk.solvers.GaussNewton", "_partial_": True}  # no SGD lr
    assert cfg.solvers.ufknn_closed_form.optimizer.lr == 0.5  # the same class: merged
    # the same class in the base: its settings reach the variant
    gn_base = ("ufknn/optimizer=gauss_newton", "ufknn.optimizer.damping=1e-3")
    cfg = compose_config("experiment=paper", *gn_base, "ufknn.optimizer.max_tries=5")
    for name in ("ufknn_gn", "ufknn_closed_form"):
        assert cfg.solvers[name].optimizer.damping == 1e-3
        assert cfg.solvers[name].optimizer.max_tries == 5
    optimizer = instantiate(cfg.solvers.ufknn_gn.optimizer)([torch.zeros(4, 3, requires_grad=True)])
    assert optimizer.param_groups[0]["damping"] == 1e-3


def test_an_unmerged_variant_refuses_to_instantiate():
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        raw = compose("track", overrides=["experiment=paper"])  # not merged
    with pytest.raises(InstantiationException, match="call cdpr_fk.cli.merge_variants"):
        instantiate(raw.solvers.lm_paper_regime)


def test_interpolations_still_resolve_against_the_run():
    cfg = compose_config("experiment=paper", "mu=7.0", "seed=5", "lm.max_iters=${seed}")
    assert cfg.objective.mu == 7.0 and cfg.solvers.ufknn_gn.seed == 5
    assert cfg.solvers.lm_paper_regime.max_iters == 5


@pytest.mark.parametrize(
    "base, message",
    [
        (
            "nope",
            "solvers.v._base_ must name a solver config of this run (e.g. 'lm', 'ufknn'), got 'nope'",
        ),
        (3, "solvers.v._base_ must name a solver config of this run (e.g. 'lm', 'ufknn'), got 3"),
        (
            "mu",
            "solvers.v._base_ must name a solver config of this run (e.g. 'lm', 'ufknn'), got 'mu'",
        ),
    ],
)
def test_a_bad_base_is_refused_naming_the_variant(base, message):
    cfg = OmegaConf.create({"mu": 1.0, "lm": {"tol": 1.0}, "solvers": {"v": {"_base_": base}}})
    with pytest.raises(ValueError) as err:
        merge_variants(cfg)
    assert str(err.value) == message


def test_a_base_that_is_a_variant_is_refused():
    cfg = OmegaConf.create({"a": {"_base_": "b"}, "solvers": {"v": {"_base_": "a"}}})
    with pytest.raises(ValueError, match=r"^solvers.v: its base 'a' is a variant itself$"):
        merge_variants(cfg)


def test_a_config_without_variants_is_unchanged():
    cfg = OmegaConf.create({"solvers": {"lm": {"tol": 1.0}}, "lm": {"tol": 2.0}})
    assert OmegaConf.to_container(merge_variants(cfg)) == {
        "solvers": {"lm": {"tol": 1.0}},
        "lm": {"tol": 2.0},
    }


# ---------------------------------------------------------------------------- a script's Hydra task
@pytest.fixture
def hydra_job(tmp_path):
    """Set Hydra's config of a job in ``tmp_path`` (``mode``: RUN or MULTIRUN), as Hydra does."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode
    from omegaconf import read_write

    def setup(mode: RunMode):
        cfg = compose_config("solvers=[lm]", hydra_cfg=True)
        with read_write(cfg.hydra):
            cfg.hydra.mode = mode
            cfg.hydra.runtime.output_dir = str(tmp_path)
        HydraConfig.instance().set_config(cfg)
        return cfg

    yield setup
    HydraConfig.instance().cfg = None


def _fails(exc):
    def run(cfg, output_dir):
        raise exc

    return run


def test_a_single_runs_bad_input_exits_with_one_line(hydra_job, tmp_path):
    from hydra.types import RunMode

    from cdpr_fk.cli import run_job

    cfg = hydra_job(RunMode.RUN)
    assert run_job(lambda c, out: (c.seed, out), cfg, "track.py") == (1234, str(tmp_path))
    with pytest.raises(SystemExit) as err:
        run_job(_fails(ValueError("mass must be > 0")), cfg, "track.py")
    assert err.value.code == "track.py: error: mass must be > 0"
    with pytest.raises(RuntimeError, match="^boom$"):  # not bad input: its traceback
        run_job(_fails(RuntimeError("boom")), cfg, "track.py")
    assert not (tmp_path / "job_failed.txt").exists()


@pytest.mark.parametrize(
    "exc, reason",
    [
        (ValueError("mass must be > 0"), "mass must be > 0"),
        (RuntimeError("boom"), "RuntimeError: boom"),
    ],
    ids=["bad-input", "other"],
)
def test_a_failed_sweep_job_returns_none_and_leaves_its_reason(hydra_job, tmp_path, exc, reason):
    from hydra.types import RunMode

    from cdpr_fk.cli import run_job

    cfg = hydra_job(RunMode.MULTIRUN)
    assert run_job(_fails(exc), cfg, "track.py") is None  # the sweep goes on
    assert (tmp_path / "job_failed.txt").read_text() == reason + "\n"
