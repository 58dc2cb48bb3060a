"""The command line's argparse pieces: one-line errors, recorded options, list values."""

from __future__ import annotations

import argparse
import sys

#: The exit status of a usage error, as argparse's own.
EXIT_USAGE = 2


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors, exit status 2, and each valued option's default in its help.

    The options given on the command line are recorded in the namespace's ``given`` (their
    ``dest`` names), so that one that does not apply to the run can be refused.
    """

    def error(self, message: str):  # noqa: D102
        sys.stderr.write(f"sqpmpc: error: {message} (see {self.prog} --help)\n")
        raise SystemExit(EXIT_USAGE)

    def add_argument(self, *args, **kwargs):  # noqa: D102
        action = super().add_argument(*args, **kwargs)
        if (action.help and action.nargs != 0  # a flag: its default is the flag's absence
                and action.default not in (None, False, argparse.SUPPRESS)
                and "default" not in action.help):
            action.help += " (default: %(default)s)"
        if action.option_strings:
            action.__class__ = _recording(type(action))
        return action


_RECORDING: dict[type, type] = {}


def _recording(cls: type) -> type:
    """``cls``, an argparse action class, that also adds its dest to ``namespace.given``."""
    if cls not in _RECORDING:
        def __call__(self, parser, namespace, values, option_string=None):
            namespace.given = {*getattr(namespace, "given", ()), self.dest}
            cls.__call__(self, parser, namespace, values, option_string)

        _RECORDING[cls] = type(f"Recorded{cls.__name__}", (cls,), {"__call__": __call__})
    return _RECORDING[cls]


def vector(n: int, what: str):
    """``n`` finite comma-separated numbers, as a tuple."""
    import numpy as np

    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{what} must be {n} comma-separated numbers, got {text!r}") from None
        if len(values) != n or not all(np.isfinite(values)):
            raise argparse.ArgumentTypeError(
                f"{what} must be {n} finite comma-separated numbers, got {text!r}")
        return values
    return parse


def comma_list(kind, what: str):
    """A comma-separated list of ``kind`` values."""
    def parse(text: str) -> tuple:
        try:
            values = tuple(kind(v) for v in text.split(",") if v.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{what} must be comma-separated {kind.__name__} values, got {text!r}") from None
        if not values:
            raise argparse.ArgumentTypeError(f"{what} needs at least one value, got {text!r}")
        return values
    return parse
