"""PNG output of the study's figures: a 256-colour palette, a third of the size of a
true-colour file and no visible change for maps drawn from one colour map (the study
publishes some sixty of them)."""

from __future__ import annotations


def save_paletted(path: str) -> None:
    """Rewrite the PNG at ``path`` with a 256-colour palette."""
    from PIL import Image

    with Image.open(path) as im:
        q = im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT)
    q.save(path, optimize=True)
