"""The README's bunny-hop GIF: ``scenes/bunny_hop.toml`` through the preview, then made small.

    python tools/bunny_hop_gif.py [gallery/bunny_hop.gif]

Renders every frame off-screen at 360×270 (``warp-kelvin preview --movie``), then keeps every
other frame (each shown twice as long, so it still plays in real time) in 192 colours.
"""

import sys
import tempfile
from pathlib import Path

from PIL import Image, ImageSequence

from warp_kelvin.apps.cli import main as cli

SCENE = Path(__file__).resolve().parent.parent / "scenes" / "bunny_hop.toml"


def main(out: str = "gallery/bunny_hop.gif") -> None:
    with tempfile.TemporaryDirectory() as tmp:
        movie = Path(tmp) / "hop.gif"
        if cli(["preview", str(SCENE), "--movie", str(movie), "--window-size", "360", "270"]) != 0:
            raise SystemExit("the preview failed")
        im = Image.open(movie)
        duration = int(im.info.get("duration", 40))
        frames = [f.convert("RGB") for f in ImageSequence.Iterator(im)][::2]
    small = [f.quantize(colors=192, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE) for f in frames]
    small[0].save(out, save_all=True, append_images=small[1:], duration=2 * duration, loop=0, optimize=True)
    print(f"wrote {out} ({len(small)} frames)")


if __name__ == "__main__":
    main(*sys.argv[1:])
