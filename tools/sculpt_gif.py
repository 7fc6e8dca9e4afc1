"""The README's sculpting GIF: a scripted session on the Stanford bunny, sent through the interactor.

    python tools/sculpt_gif.py [gallery/sculpt_session.gif]

Pins one point, then makes six strokes (grab, twist, scale, pinch, classic grab, dynamic grab)
with mouse events in display pixels; a frame is taken after every mouse move and after each release.
"""

import os
import sys
import tempfile
from pathlib import Path

import numpy as np

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

SIZE = (480, 368)
# (key, press (x, y), release (x, y)) in VTK display pixels, origin bottom left
STROKES = [
    ("1", (238, 290), (292, 318)),   # grab the ear
    ("2", (158, 215), (206, 215)),   # twist the head
    ("3", (268, 196), (268, 236)),   # scale the back up
    ("4", (292, 130), (322, 150)),   # pinch the haunch
    ("5", (206, 100), (172, 84)),    # classic grab of the front paw
    ("8", (150, 170), (120, 190)),   # dynamic grab of the cheek
]
PIN = (205, 262)  # the base of the ear


def main():
    from PIL import Image

    from warp_kelvin.io.sculpt import Sculptor

    out = Path(sys.argv[1] if len(sys.argv) > 1 else "gallery/sculpt_session.gif").resolve()
    frames = []
    with tempfile.TemporaryDirectory() as folder:
        os.chdir(folder)
        s = Sculptor("warp:examples/assets/bunny.usd", output="bunny_sculpted.toml", window_size=SIZE,
                     off_screen=True)
        s.plotter.set_background("white")
        s.render()
        frames += [s.screenshot()] * 3
        s.key("p")
        s.press(*PIN)
        s.release(*PIN)
        s.key("p")
        frames += [s.screenshot()] * 2
        for key, start, end in STROKES:
            s.key(key)
            s.move(*start)  # hover: the radius ring
            frames.append(s.screenshot())
            s.press(*start)
            for t in np.linspace(0.0, 1.0, 7)[1:]:
                s.move(*((1 - t) * np.asarray(start) + t * np.asarray(end)))
                frames.append(s.screenshot())
            s.release(*end)
            frames += [s.screenshot()] * 2
            if key == "1":
                s.key("c")
        s.key("s")
        frames += [s.screenshot()] * 6
        s.close()
    images = [Image.fromarray(f).quantize(colors=96, method=Image.Quantize.MEDIANCUT) for f in frames]
    images[0].save(out, save_all=True, append_images=images[1:], duration=120, loop=0, optimize=True)
    print(f"wrote {out} ({len(images)} frames, {out.stat().st_size / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
