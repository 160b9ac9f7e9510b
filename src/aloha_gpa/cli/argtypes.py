"""Argument types and the help formatter shared by the ``aloha-gpa`` subcommands."""

from __future__ import annotations

import argparse


def height_by_width(text: str) -> tuple[int, int]:
    """``HEIGHTxWIDTH`` (such as ``480x640``) -> (height, width)."""
    try:
        height, width = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HEIGHTxWIDTH such as 480x640, got {text!r}") from None
    return height, width


def size_text(size: tuple[int, int]) -> str:
    """(480, 640) -> ``480x640``."""
    return "x".join(map(str, size))


class HelpFormatter(argparse.HelpFormatter):
    """Appends each flag's default to its help: ``(default: X)``, ``(default: off)`` for a switch.

    A flag whose default is ``None`` states in its own help text what leaving it unset means.
    """

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text or not action.option_strings or action.default in (None, argparse.SUPPRESS):
            return text
        default = action.default
        if default is False:
            shown = "off"
        elif isinstance(default, list | tuple):
            shown = " ".join(map(str, default))
        else:
            shown = str(default)
        return f"{text} (default: {shown})".strip()
