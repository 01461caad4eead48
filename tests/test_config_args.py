"""Recipe command lines built from the config dataclasses: every field has a flag, flags parse to the field's type."""
from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import sys
from pathlib import Path

import pytest

from f1tenth_h2h.config_args import add_config_arguments, config_from_arguments, field_help
from f1tenth_h2h.training.bc import BCConfig
from f1tenth_h2h.training.ppo import PPOConfig

ROOT = Path(__file__).resolve().parents[1]


def _recipe(name: str):
    spec = importlib.util.spec_from_file_location(f"recipe_{name}", ROOT / "recipes" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the recipe loads
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("cls", [BCConfig, PPOConfig])
def test_every_config_field_has_a_flag_and_help(cls):
    parser = argparse.ArgumentParser()
    add_config_arguments(parser, cls)
    flags = {s for action in parser._actions for s in action.option_strings}
    for f in dataclasses.fields(cls):
        assert f"--{f.name.replace('_', '-')}" in flags, f.name
    assert set(field_help(cls)) >= {f.name for f in dataclasses.fields(cls)}  # the docstring documents each field
    assert config_from_arguments(cls, parser.parse_args([])) == cls()  # no flags: the dataclass's defaults


def test_train_bc_recipe_reaches_fields_it_had_no_flag_for():
    args, config = _recipe("train_bc").parse_args(
        ["--data", "d", "--out", "o", "--lr-final", "1e-3", "--grad-clip", "none", "--no-drop-collisions",
         "--network", '{"hidden": 64}', "--threads", "2", "--init-from", "none"])
    assert (args.data, args.out) == ("d", "o")
    assert config == BCConfig(lr_final=1e-3, grad_clip=None, drop_collisions=False, network={"hidden": 64},
                              num_threads=2, init_from=None)


def test_finetune_ppo_recipe_reaches_every_kind_of_field():
    _, config = _recipe("finetune_ppo").parse_args(
        ["--bc", "b.ckpt", "--out", "o", "--action-std", "0.1", "0.7", "--no-align-episodes", "--n-envs", "4",
         "--warmup-until-ev", "0.5", "--target-kl", "0.02", "--shuffle-scenarios", "--threads", "1"])
    assert config == PPOConfig(action_std=(0.1, 0.7), align_episodes=False, n_envs=4, warmup_until_ev=0.5,
                               target_kl=0.02, shuffle_scenarios=True, torch_threads=1)


def test_collect_demos_recipe_keeps_its_flags():
    args = _recipe("collect_demos").parse_args(["--limit", "3", "--expert", "pure_pursuit", "--chunk-size", "5"])
    assert (args.limit, args.expert, args.chunk_size, args.workers) == (3, "pure_pursuit", 5, 2)


def test_a_bad_flag_value_names_the_flag(capsys):
    with pytest.raises(SystemExit):
        _recipe("train_bc").parse_args(["--data", "d", "--out", "o", "--epochs", "many"])
    assert "--epochs" in capsys.readouterr().err
