"""The ``pdnav`` command line as a whole: every parser has a description, argparse shows every default (none typed
by hand), each concept has one option name; and ``pdnav train acf``'s defaults are the shipped model's recipe."""

from __future__ import annotations

import argparse
import ast
from dataclasses import asdict
from pathlib import Path
from typing import Iterator

from pdnav.cli.main import build_parser

#: Option names that meant different things in different commands (issue 12's naming scheme replaced them).
BANNED_OPTIONS = ("--model", "--mode", "--calib", "--input")


def _parsers(parser: argparse.ArgumentParser, path: str = "pdnav") -> Iterator[tuple[str, argparse.ArgumentParser]]:
    """Every parser of the tree under ``parser``, with its command path."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, f"{path} {name}")


PARSERS = list(_parsers(build_parser()))


def _options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in parser._actions if not isinstance(a, argparse._SubParsersAction)]


def test_the_tree_holds_every_command() -> None:
    names = {path for path, _ in PARSERS}
    assert {"pdnav detect", "pdnav track", "pdnav calib fit", "pdnav calib import-tsai", "pdnav sim",
            "pdnav train acf", "pdnav train acf-modify",
            "pdnav train verifier", "pdnav eval detect", "pdnav eval track", "pdnav eval verifier",
            "pdnav export verifier", "pdnav bench acf", "pdnav bench acf-small-people", "pdnav bench verifier",
            "pdnav bench tracker", "pdnav bench planner", "pdnav serve ingest", "pdnav run"} <= names


def test_every_parser_has_a_description() -> None:
    assert [path for path, p in PARSERS if not (p.description or "").strip()] == []


def test_defaults_are_shown_by_argparse_not_typed() -> None:
    assert [path for path, p in PARSERS
            if not issubclass(p.formatter_class, argparse.ArgumentDefaultsHelpFormatter)] == []
    typed = [f"{path} {'/'.join(a.option_strings) or a.dest}" for path, p in PARSERS for a in _options(p)
             if a.help and "(default:" in a.help]
    assert typed == []
    for path, p in PARSERS:  # every help formats (a stray % would raise here, not in a user's --help)
        assert p.format_help(), path


def test_one_option_name_per_concept() -> None:
    found = [f"{path} {o}" for path, p in PARSERS for a in _options(p) for o in a.option_strings
             if o in BANNED_OPTIONS]
    assert found == []


def test_train_acf_defaults_are_the_shipped_recipe() -> None:
    """``pdnav train acf`` with no option trains with the config line recorded in the shipped model's log."""
    from pdnav.cli.acf_train import NEG_DIR, POS_DIR, train_config
    from pdnav_core.acf.train import TrainConfig
    from pdnav_core.paths import MODELS_DIR, shared_root

    line = next(t for t in (MODELS_DIR / "acf_default_train.log").read_text().splitlines() if "] config: " in t)
    recorded = ast.literal_eval(line.split("] config: ", 1)[1])
    parsed = asdict(train_config(build_parser().parse_args(["train", "acf"])))
    # the log's "" is the shared folders, which the parser names itself (so --help shows them)
    assert (recorded.pop("pos_dir"), recorded.pop("neg_dir")) == ("", "")
    assert (parsed.pop("pos_dir"), parsed.pop("neg_dir")) == (str(shared_root().joinpath(*POS_DIR)),
                                                              str(shared_root().joinpath(*NEG_DIR)))
    assert {k: parsed[k] for k in recorded} == recorded
    # options added after the shipped model was trained keep the values the code had then (TrainConfig's)
    later = {k: v for k, v in asdict(TrainConfig()).items() if k not in recorded and k not in ("pos_dir", "neg_dir", "scene_dir")}
    assert {k: parsed[k] for k in later} == later


def test_train_acf_small_recipe_is_the_shipped_small_model() -> None:
    """The README's recipe of the default detector's 50-px model parses to the config in its shipped log."""
    from pdnav.cli.acf_train import NEG_DIR, POS_DIR, SCENE_DIR, train_config
    from pdnav_core.paths import MODELS_DIR, shared_root

    line = next(t for t in (MODELS_DIR / "acf_small_train.log").read_text().splitlines() if "] config: " in t)
    recorded = ast.literal_eval(line.split("] config: ", 1)[1])
    parsed = asdict(train_config(build_parser().parse_args(
        ["train", "acf", "--model-ds", "50,20.5", "--model-ds-pad", "64,32", "--max-depth", "3", "--ldcf", "3,4",
         "--no-ldcf-halve"])))
    # the shared folders of the machine that trained it: the same folders below each machine's shared root
    for folder, parts in (("pos_dir", POS_DIR), ("neg_dir", NEG_DIR), ("scene_dir", SCENE_DIR)):
        assert Path(recorded.pop(folder)).parts[-len(parts):] == parts
        assert parsed.pop(folder) == str(shared_root().joinpath(*parts))
    assert {k: parsed[k] for k in recorded} == recorded
