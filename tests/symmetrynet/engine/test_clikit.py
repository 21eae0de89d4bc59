"""The train flags are generated from the typed configs: every CLI default is its config's."""

from __future__ import annotations

import argparse

import pytest

from densefusion_sym import cli as dfsym_cli
from densefusion_sym.config import TrainConfig as PoseTrainConfig
from densefusion_sym.config import train_config_from_dict as pose_from_dict
from symmetrynet import cli as symnet_cli
from symmetrynet.config import TrainConfig as SymTrainConfig
from symmetrynet.config import train_config_from_dict as sym_from_dict
from symmetrynet.engine.clikit import (
    RUN_FLAGS,
    Flag,
    add_training_arguments,
    config_from_arguments,
    field_value,
)

TRAINERS = {
    "symnet": (symnet_cli, SymTrainConfig, sym_from_dict),
    "dfsym": (dfsym_cli, PoseTrainConfig, pose_from_dict),
}
REQUIRED = ["--data", "D", "--train-list", "L", "--out", "O"]


def _train_parser(cli) -> argparse.ArgumentParser:
    sub = next(a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices["train"]


@pytest.mark.parametrize("name", TRAINERS)
def test_every_flag_default_is_the_config_default(name):
    cli, config, _ = TRAINERS[name]
    parser, defaults = _train_parser(cli), config()
    by_flag = {a.option_strings[-1]: a for a in parser._actions if a.option_strings}
    flags = (*RUN_FLAGS, *cli.train_flags())
    for flag in flags:
        action, value = by_flag[flag.name], field_value(defaults, flag.field)
        assert action.default is None, flag.name  # not given: the config's (or the run's)
        if flag.negate:
            assert value is True, flag.name
        elif isinstance(value, bool):
            assert value is False, flag.name
        else:
            assert action.type is type(value), flag.name
            assert f"default {value}" in action.help or "(default: none)" in action.help
    # every option of the train subcommand is a config flag or one of the run's own four
    own = {"--help", "--data", "--train-list", "--extra-data", "--out", "--resume"}
    assert set(by_flag) - own == {f.name for f in flags}


@pytest.mark.parametrize("name", TRAINERS)
def test_a_run_without_flags_gets_the_default_config(name):
    cli, config, from_dict = TRAINERS[name]
    args = _train_parser(cli).parse_args(REQUIRED)
    cfg = config_from_arguments(args, config(), from_dict, cli.train_flags())
    assert cfg.to_dict() == config(data="D", train_list="L", out="O").to_dict()


@pytest.mark.parametrize("name", TRAINERS)
def test_extra_data_flags_become_the_configs_extra_roots(name):
    """Each ``--extra-data ROOT TRAIN_LIST [VAL_LIST]`` is one more source of the run, after
    ``--data``'s, and survives the config's round trip through a checkpoint's dict."""
    from symmetrynet.engine.options import ExtraData, data_sources

    cli, config, from_dict = TRAINERS[name]
    argv = [*REQUIRED, "--extra-data", "S", "S/t.txt", "S/v.txt", "--extra-data", "R", "R/t"]
    args = _train_parser(cli).parse_args(argv)
    cfg = config_from_arguments(args, config(), from_dict, cli.train_flags())
    assert cfg.extra_data == [ExtraData("S", "S/t.txt", "S/v.txt"), ExtraData("R", "R/t", "")]
    assert data_sources(cfg) == [("D", "L", ""), ("S", "S/t.txt", "S/v.txt"), ("R", "R/t", "")]
    assert from_dict(cfg.to_dict()).extra_data == cfg.extra_data


@pytest.mark.parametrize(
    ("values", "message"),
    [(["S"], "takes ROOT TRAIN_LIST \\[VAL_LIST\\], got 1 values: S"),
     (["S", "a", "b", "c"], "got 4 values"),
     (["", "a"], "extra_data\\[0\\] needs a root and a train list")],
)  # fmt: skip
def test_bad_extra_data_is_named(values, message):
    args = _train_parser(symnet_cli).parse_args([*REQUIRED, "--extra-data", *values])
    with pytest.raises(ValueError, match=message):
        config_from_arguments(args, SymTrainConfig(), sym_from_dict, symnet_cli.train_flags())


def test_a_saved_extra_data_entry_with_unknown_keys_is_named():
    with pytest.raises(ValueError, match="extra_data\\[0\\]: expected root, train_list"):
        sym_from_dict({**SymTrainConfig().to_dict(), "extra_data": [{"path": "S"}]})


def test_each_flag_sets_its_own_field():
    cli, config, from_dict = TRAINERS["symnet"]
    parser, flags = _train_parser(cli), cli.train_flags()
    cases = {
        "--loss-shape": ("squared", "loss.shape", "squared"),
        "--aggregation": ("dbscan", "predict.aggregation.method", "dbscan"),
        "--points": ("800", "predict.num_points", 800),
        "--lr": ("0.003", "lr", 0.003),
        "--val-list": ("V", "val_list", "V"),
    }
    base = config_from_arguments(parser.parse_args(REQUIRED), config(), from_dict, flags)
    for flag, (text, field, expected) in cases.items():
        cfg = config_from_arguments(
            parser.parse_args([*REQUIRED, flag, text]), config(), from_dict, flags
        )
        assert field_value(cfg, field) == expected
        changed = {k for k, v in cfg.to_dict().items() if base.to_dict()[k] != v}
        assert changed == {field.split(".")[0]}
    switch = config_from_arguments(
        parser.parse_args([*REQUIRED, "--no-rgb", "--sync-bn"]), config(), from_dict, flags
    )
    assert switch.model.use_rgb is False and switch.sync_bn is True


def test_flags_are_checked_by_the_config():
    cli, config, from_dict = TRAINERS["dfsym"]
    args = _train_parser(cli).parse_args([*REQUIRED, "--batch-size", "0"])
    with pytest.raises(ValueError, match="batch_size must be >= 1"):
        config_from_arguments(args, config(), from_dict, cli.train_flags())
    with pytest.raises(ValueError, match="--data, --out required"):
        args = _train_parser(cli).parse_args(["--train-list", "L"])
        config_from_arguments(args, config(), from_dict, cli.train_flags())


def test_a_switch_must_turn_its_default_around():
    parser = argparse.ArgumentParser()
    with pytest.raises(ValueError, match="use_rgb defaults to True"):
        add_training_arguments(parser, SymTrainConfig(), [Flag("--rgb", "model.use_rgb")])


def test_the_progress_bar_of_a_run_resumed_mid_epoch_starts_where_it_stands(capsys):
    """Steps 201..203 of 689 (a run resumed after step 200), then a new epoch from step 1."""
    from symmetrynet.engine.clikit import train_with_progress

    def train(cfg, resume, progress):
        for step in (201, 202, 203):
            progress(step, 689, {"total": 0.5})
        progress(1, 689, {"total": 0.4})
        return {}

    train_with_progress(train, None, True, "run")
    err = capsys.readouterr().err
    assert "203/689" in err and "1/689" in err
    assert " 3/689" not in err  # not counted from zero


def test_extra_data_with_resume_is_refused(tmp_path, capsys):
    """A resumed run keeps its own roots: ``--extra-data`` with ``--resume`` exits 2, named."""
    argv = ["train", "--resume", str(tmp_path), "--extra-data", "S", "S/t.txt"]
    assert symnet_cli.main(argv) == 2
    assert "--extra-data: a resumed run keeps its own settings" in capsys.readouterr().err
