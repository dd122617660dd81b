"""Command lines generated from a service's config dataclass (see services/config.py), and the config built
back from the parsed arguments: each option is declared once, in the service, where its meaning is.

A field becomes ``--<name with dashes>`` (or a positional argument), with the field's default, help, choices
and metavar; a nested options dataclass becomes an argument group. How a value is written follows the field's
type: ``bool`` a flag, ``int``/``float``/``str`` one value, ``int | str`` a number or a word (the config says
which words), ``tuple[float, ...]`` comma-separated numbers, ``tuple[str, ...]`` a repeatable option (or one
taking several values, ``nargs="+"``). Building the config runs its ``__post_init__`` checks.
"""

from __future__ import annotations

import argparse
import types
import typing
from dataclasses import MISSING, Field, fields, is_dataclass
from typing import Any, Callable, TypeVar, get_args, get_origin, get_type_hints

T = TypeVar("T")


class _Repeat(argparse.Action):
    """A repeatable option whose given values replace its default (argparse's ``append`` adds to it)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        items = getattr(namespace, self.dest)
        setattr(namespace, self.dest, [*(() if items is self.default else items), values])


def comma_numbers(text: str) -> tuple[float, ...]:
    """``x,y,...`` as numbers (an argparse error naming the text otherwise)."""
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _number_or_word(text: str) -> int | str:
    try:
        return int(text)
    except ValueError:
        return text


def _members(hint: Any) -> tuple[Any, ...]:
    """The types a field's annotation allows, None left out."""
    if get_origin(hint) in (typing.Union, types.UnionType):
        return tuple(a for a in get_args(hint) if a is not type(None))
    return (hint,)


def _argument(f: Field, hint: Any, default: Any) -> tuple[list[str], dict[str, Any]]:
    """The ``add_argument`` names and keywords of config field ``f`` (type ``hint``, default ``default``)."""
    meta = f.metadata
    kwargs: dict[str, Any] = {"help": meta["help"].replace("%", "%%")}
    for key in ("metavar", "choices"):
        if meta[key] is not None:
            kwargs[key] = meta[key]
    members = _members(hint)
    if members == (bool,):
        kwargs["action"] = "store_true"
    elif get_origin(members[0]) is tuple and get_args(members[0])[0] is float:
        kwargs["type"] = comma_numbers
        default = None if default is None else ",".join(f"{v:g}" for v in default)  # shown, and parsed, as typed
    elif get_origin(members[0]) is tuple:
        kwargs["type"] = get_args(members[0])[0]
        kwargs.update({"nargs": meta["nargs"]} if meta["nargs"] else {"action": _Repeat})
        default = list(default)
    elif set(members) == {int, str}:
        kwargs["type"] = _number_or_word
    else:
        (kwargs["type"],) = members
    if meta["positional"]:
        return [f.name], kwargs
    kwargs["dest"] = f.name
    if default is MISSING:
        kwargs["required"] = True
    else:
        kwargs["default"] = default
    return ["--" + f.name.replace("_", "-")], kwargs


def _default(f: Field) -> Any:
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:
        return f.default_factory()
    return MISSING


def add_config_args(parser: argparse.ArgumentParser | argparse._ArgumentGroup, cls: type,
                    defaults: Any = None) -> None:
    """Add one argument per field of config dataclass ``cls`` to ``parser``, an argument group per nested one;
    ``defaults`` (an instance of ``cls``) overrides the class's defaults, as a service's group field does."""
    hints = get_type_hints(cls)
    for f in fields(cls):
        hint = hints[f.name]
        default = _default(f) if defaults is None else getattr(defaults, f.name)
        if is_dataclass(hint):
            doc = " ".join((hint.__doc__ or "").split())
            add_config_args(parser.add_argument_group(f.metadata["title"], doc), hint, default)
        else:
            names, kwargs = _argument(f, hint, default)
            parser.add_argument(*names, **kwargs)


def config_from_args(cls: type[T], args: argparse.Namespace) -> T:
    """The ``cls`` config of the parsed ``args`` (its ``__post_init__`` checks run: ConfigError when invalid)."""
    hints = get_type_hints(cls)
    values: dict[str, Any] = {}
    for f in fields(cls):
        if is_dataclass(hints[f.name]):
            values[f.name] = config_from_args(hints[f.name], args)
        else:
            value = getattr(args, f.name)
            values[f.name] = tuple(value) if isinstance(value, list) else value
    return cls(**values)


def config_command(parser: argparse.ArgumentParser, cls: type[T], run: Callable[[T], int]) -> None:
    """Make ``parser`` take the options of config ``cls`` and run ``run(config)``."""
    add_config_args(parser, cls)
    parser.set_defaults(func=lambda args: run(config_from_args(cls, args)))
