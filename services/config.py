"""How a service declares its options: one dataclass per service, whose fields carry their help text, so that
the app (pdnav/cli/config_args.py) builds each command line from them and no service parses arguments.

A field made with :func:`option` is one command-line option named after the field (``max_future`` ->
``--max-future``), or a positional argument with ``positional=True``; a field without a default is required.
A field made with :func:`group` nests another options dataclass (shared ones: Zenoh, the worker share): its
fields form one argument group, described by that class's docstring. Field types say how a value is written
(``bool``: a flag; ``tuple[float, ...]``: comma-separated numbers; ``tuple[str, ...]``: a repeatable option;
``int | str``: a number or a word). What a value means is checked where it is given meaning, in the
dataclass's ``__post_init__``, which raises ConfigError.
"""

from __future__ import annotations

from dataclasses import MISSING, field
from typing import Any, Callable


def option(default: Any = MISSING, help: str = "", *, factory: Callable[[], Any] | None = None,
           metavar: str | None = None, choices: tuple[str, ...] | None = None, positional: bool = False,
           nargs: str | None = None) -> Any:
    """A config field that is one command-line option: its ``default`` (or a ``factory`` computing it, e.g.
    from the environment), ``help`` and how the command line shows it (``metavar``, ``choices``; ``nargs="+"``
    for one option taking several values)."""
    meta = {"help": help, "metavar": metavar, "choices": choices, "positional": positional, "nargs": nargs}
    if factory is not None:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


def group(cls: type, title: str, **defaults: Any) -> Any:
    """A config field holding options dataclass ``cls`` (an argument group titled ``title``), with
    ``defaults`` overriding the class's own for this service."""
    return field(default_factory=lambda: cls(**defaults), metadata={"title": title})
