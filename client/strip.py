"""PNG strips of visual action plans, drawn like the paper's figures.

Each row is one plan: the start image, the images of the plan's nodes and the goal image;
a plan can have two rows, the decoder's images of its latent plan and a real observation
of each node. Where the actions are pick-and-places (grid or image coordinates, see
:class:`~enslsr.tasks.actions.ActionSpec`), every image that precedes an action shows the
pick position as a ring and the place position as a dot, with a line between them; a
plain action vector is printed under the image instead.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from enslsr.tasks import Task
from enslsr.tasks.actions import ActionSpec

PICK = (40, 110, 255)
PLACE = (40, 200, 60)
PAD = 6
LINE = 11  # pixels per line of printed action text
CHAR = 6  # pixels per character of PIL's default font


def _tile(img: np.ndarray, scale: int) -> Image.Image:
    im = Image.fromarray(np.asarray(img, dtype=np.uint8))
    return im.resize((im.width * scale, im.height * scale), Image.NEAREST)


def _positions(kind: Task | ActionSpec, action: np.ndarray):
    if isinstance(kind, Task):
        px, py, rx, ry = kind.discretize(action)
        return kind.cell_center(px, py), kind.cell_center(rx, ry)
    return kind.positions(action)


def action_text(action: np.ndarray) -> str:
    """A plain action vector as text: ``u = (v0, v1, ...)`` with three significant digits."""
    return "u = (" + ", ".join(f"{float(v):.3g}" for v in np.ravel(action)) + ")"


def _wrap(text: str, pixels: int) -> list[str]:
    return textwrap.wrap(text, max(pixels // CHAR, 4), break_long_words=True) or [""]


def draw_action(im: Image.Image, kind: Task | ActionSpec, action: np.ndarray) -> None:
    """Mark pick (ring) and place (dot) of a pick-and-place ``action`` on ``im`` in place;
    ``kind`` is a simulated task (its cells) or the dataset's action spec."""
    draw = ImageDraw.Draw(im)
    w, h = im.size
    (pu, pv), (ru, rv) = _positions(kind, action)
    p, r = (pu * w, pv * h), (ru * w, rv * h)
    rad = max(w // 14, 3)
    draw.line([p, r], fill=(255, 255, 255), width=max(w // 80, 1))
    draw.ellipse(
        [p[0] - rad, p[1] - rad, p[0] + rad, p[1] + rad], outline=PICK, width=max(w // 50, 2)
    )
    d = rad * 0.6
    draw.ellipse([r[0] - d, r[1] - d, r[0] + d, r[1] + d], fill=PLACE)


def plan_rows(selected: Sequence) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """Strip rows of selected plans (``SelectedPlan``): a row of decoded images and a row of
    node observations for each plan, as far as the plan carries them."""
    rows = []
    for p in selected:
        head = f"{p.member} plan {p.index + 1}: {len(p.plan.actions)} actions"
        head += "" if p.score is None else f", score {p.score:.2f}"
        if p.plan.images is not None:
            rows.append((p.plan.images, p.plan.actions, f"{head} (decoded)"))
        if p.plan.observations is not None:
            rows.append((p.plan.observations, p.plan.actions, f"{head} (node observations)"))
    return rows


def render_plans(
    kind: Task | ActionSpec,
    start: np.ndarray,
    goal: np.ndarray,
    plans: Sequence[tuple[np.ndarray, np.ndarray, str]],
    out: str | Path,
    *,
    scale: int = 2,
    max_rows: int = 8,
) -> Path:
    """Write a PNG: one row per plan (images (k+1, S, S, 3), actions (k, A), caption).
    ``kind`` says what the actions are: a simulated task (pick-and-places on its cells) or
    an action spec (pick-and-places drawn, plain vectors printed under the images).

    With no plans the strip shows start and goal and says that no plan was found.
    """
    s = np.asarray(start).shape[0] * scale
    rows = list(plans)[:max_rows]
    drawn = isinstance(kind, Task) or kind.pick_place
    texts = [
        [[] if drawn else _wrap(action_text(a), s) for a in np.asarray(actions)]
        for _, actions, _ in rows
    ]
    heights = [s + 2 * PAD + 12 + LINE * max([len(t) for t in row] + [0]) for row in texts]
    n_cols = max([2] + [len(imgs) + 2 for imgs, _, _ in rows])
    width = n_cols * (s + PAD) + PAD
    height = PAD + (sum(heights) if rows else s + 2 * PAD + 12)
    sheet = Image.new("RGB", (width, height), (250, 250, 250))
    draw = ImageDraw.Draw(sheet)
    if not rows:
        sheet.paste(_tile(start, scale), (PAD, PAD + 12))
        sheet.paste(_tile(goal, scale), (2 * PAD + s, PAD + 12))
        draw.text((PAD, 2), "start -> goal: no plan found", fill=(160, 0, 0))
    y = PAD
    for r, (imgs, actions, caption) in enumerate(rows):
        draw.text((PAD, y), caption, fill=(0, 0, 0))
        tiles = [_tile(start, scale)] + [_tile(im, scale) for im in imgs] + [_tile(goal, scale)]
        for c, tile in enumerate(tiles):
            k = c - 1  # action index leaving decoded image k
            x = PAD + c * (s + PAD)
            if 0 <= k < len(actions):
                if drawn:
                    draw_action(tile, kind, actions[k])
                for n, line in enumerate(texts[r][k]):
                    draw.text((x, y + 12 + s + 2 + n * LINE), line, fill=(0, 0, 0))
            sheet.paste(tile, (x, y + 12))
        y += heights[r]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(out)
    return out
