"""Does pxr release the GIL while it writes? A USD writer thread beside a GIL-bound Python loop,
and beside Warp CPU kernels (the project's RK4 steps, which release it), each timed alone and together.

    python tools/pxr_gil_probe.py [--json OUT]

The writer authors 40 frames of 1M points (points and extent) and saves a .usdc.
"""

import argparse
import json
import os
import tempfile
import threading
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json")
    args = parser.parse_args()
    import warp as wp

    wp.config.quiet = True
    from pxr import Usd, UsdGeom, Vt

    points = np.random.default_rng(0).random((1_000_000, 3)).astype(np.float32)

    import warp_kelvin as wk

    # the project's own kernels: one RK4 step of 200k vertices x 64 plain grabs (1 thread)
    rng = np.random.default_rng(1)
    grabs = [wk.brush_from_dict({"type": "kelvinlet.grab", "center": list(rng.normal(size=3) * 0.3), "radius": 0.2,
                                 "displacement": [0.05, 0.0, 0.0], "duration": 1.0}) for _ in range(64)]
    x = rng.normal(size=(200_000, 3)) * 0.5
    sim = wk.Simulator(wk.BrushModel(grabs, material=wk.Material(poisson_ratio=0.3), vertex_count=len(x)),
                       device="cpu", threads=1)
    state, scratch = sim.state(x), sim.state(x)
    sim.step(state, scratch, 0.1, 0.01)  # compiles and packs
    folder = tempfile.mkdtemp()

    def write() -> None:
        path = os.path.join(folder, f"{threading.get_ident()}_{time.perf_counter_ns()}.usdc")
        stage = Usd.Stage.CreateNew(path)
        mesh = UsdGeom.Mesh.Define(stage, "/m")
        for frame in range(40):
            value = Vt.Vec3fArray.FromNumpy(points)
            mesh.GetPointsAttr().Set(value, frame)
            mesh.GetExtentAttr().Set(UsdGeom.PointBased.ComputeExtent(value), frame)
        stage.Save()
        os.remove(path)

    def python_loop() -> None:
        total = 0
        for i in range(30_000_000):
            total += i

    def kernels() -> None:
        for _ in range(20):
            sim.step(state, scratch, 0.1, 0.01)
        wp.synchronize()

    def timed(fn) -> float:
        t = time.perf_counter()
        fn()
        return time.perf_counter() - t

    out = {"write_s": timed(write)}
    for name, fn in (("python_loop", python_loop), ("warp_kernels", kernels)):
        alone = timed(fn)
        t = time.perf_counter()
        writer = threading.Thread(target=write)
        writer.start()
        fn()
        writer.join()
        together = time.perf_counter() - t
        out[name] = {"alone_s": alone, "with_writer_thread_s": together, "serial_s": alone + out["write_s"],
                     "ideal_s": max(alone, out["write_s"])}
    print(json.dumps(out, indent=1))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
