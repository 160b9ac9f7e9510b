"""Argument types shared by the ``aloha-gpa`` subcommands."""

from __future__ import annotations

import argparse


def image_size(text: str) -> tuple[int, int]:
    """``HEIGHTxWIDTH`` (such as ``480x640``) -> (height, width)."""
    try:
        height, width = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HEIGHTxWIDTH such as 480x640, got {text!r}") from None
    return height, width
