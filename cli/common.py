"""What every command of the ``enslsr`` command line shares: output, flags, images."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

import numpy as np

from enslsr.defaults import DEFAULT_ENDPOINT, DEFAULT_ENSEMBLE
from enslsr.errors import ConfigError, InputError


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1 (thread counts and the like)."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def port_number(text: str) -> int:
    """An argparse type: a TCP port, 0 (a free one) to 65535."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be a port number in [0, 65535], got {text!r}")
    return value


def png_path(text: str) -> str:
    """An argparse type: the path of a PNG file to write (``.png``, not a folder)."""
    from pathlib import Path

    if Path(text).suffix.lower() != ".png":
        raise argparse.ArgumentTypeError(f"must name a .png file, got {text!r}")
    if Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a folder; name a .png file")
    return text


def add_output(p: argparse.ArgumentParser, *, progress: bool = True) -> None:
    """``--json`` (the result as one JSON line) and ``--quiet`` (no progress output)."""
    p.add_argument("--json", action="store_true", help="print the result as one JSON line")
    if progress:
        p.add_argument("--quiet", action="store_true", help="no progress bars or messages")


def add_transport(
    p: argparse.ArgumentParser, *, ensemble: bool = True, connect_help: str | None = None
) -> None:
    p.add_argument(
        "--connect",
        action="append",
        default=None,
        help=connect_help or f"router endpoint, repeatable (default {DEFAULT_ENDPOINT})",
    )
    p.add_argument("--config", default=None, help="a Zenoh JSON5 config file (TLS, ACL, ...)")
    if ensemble:
        p.add_argument("--ensemble", default=DEFAULT_ENSEMBLE, help="ensemble name on the wire")


def transport_given(args, names: Sequence[str]) -> list[str]:
    """Which of the Zenoh-only options ``names`` (left None by default) were given, and
    ``--ensemble`` when not the default: they mean nothing to a command planning in this
    process (``--slsr``)."""
    given = [n for n in names if getattr(args, n, None) is not None]
    return given + (["ensemble"] if args.ensemble != DEFAULT_ENSEMBLE else [])


def endpoints(args) -> list[str]:
    """The ``--connect`` endpoints; the default router unless a config file names its own."""
    return args.connect or ([] if args.config else [DEFAULT_ENDPOINT])


def emit(args, result: dict, human: str | None = None) -> None:
    """Print a command's result: JSON with ``--json``, else ``human`` (or key: value)."""
    if getattr(args, "json", False):
        print(json.dumps(result))
    elif human is not None:
        print(human)
    else:
        width = max((len(k) for k in result), default=0)
        print("\n".join(f"{k:>{width}}: {v}" for k, v in result.items()))


def progress(args) -> bool:
    return not getattr(args, "quiet", False)


def read_png(path: str) -> np.ndarray:
    """An image file as uint8 RGB (H, W, 3)."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8)
    except (OSError, UnidentifiedImageError) as e:
        raise InputError(f"cannot read image {path}: {e}") from e


RENDER_OPTIONS = (
    ("lighting", "scale of the random lighting range (task default 1.0; higher is harder)"),
    (
        "contrast",
        "how far apart the object colours are, (0, 1] (task default 1.0; lower is harder)",
    ),
    ("noise", "scale of the pixel noise (task default 1.0)"),
    ("jitter", "scale of the random object position offsets (task default 1.0)"),
    ("harsh", "fraction of images rendered under harsh lighting, [0, 1]"),
    ("harsh_lighting", "lighting scale of the harsh images, times --lighting"),
)


def add_render(p: argparse.ArgumentParser, own: str | None = None) -> None:
    """The preset and render settings of a new dataset (each setting left out: the
    preset's, else the task's own). ``own``: the words for a command's own settings, used
    when no preset is chosen (``--preset`` then defaults to None; see
    :func:`render_kwargs`); None: the project's default preset."""
    from enslsr.defaults import DEFAULT_PRESET, PRESETS

    p.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default=None if own else DEFAULT_PRESET,
        help=f"task settings: paper = the paper's regime, easy = the tasks' own rendering "
        f"(default {own or DEFAULT_PRESET})",
    )
    for name, text in RENDER_OPTIONS:
        p.add_argument("--" + name.replace("_", "-"), type=float, default=None, help=text)


def render_kwargs(args, task: str, own: dict | None = None) -> dict:
    """The render settings of a new ``task`` dataset: the ones given on the command line,
    the rest from ``--preset``, or from ``own`` (a command's own settings) when no preset
    was chosen (None: the task's own)."""
    from enslsr.defaults import preset

    chosen = own if args.preset is None and own is not None else preset(args.preset, task)
    out = {
        name: getattr(args, name) if getattr(args, name) is not None else chosen.get(name)
        for name, _ in RENDER_OPTIONS
    }
    if getattr(args, "harsh_lighting", None) is not None and not out.get("harsh"):
        raise ConfigError(  # it would be recorded, yet change no image
            "harsh_lighting sets the lighting of the --harsh share of images, and that share "
            "is 0 here: give --harsh F (0 < F <= 1) with it",
            "harsh_lighting",
        )
    return out


def preset_steps(args, task: str) -> int | None:
    """The members' optimizer steps: ``--steps`` if given, else the preset's."""
    from enslsr.defaults import preset

    if getattr(args, "steps", None) is not None:
        return args.steps
    return preset(args.preset, task).get("steps")
