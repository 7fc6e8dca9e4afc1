"""Does pxr release the GIL while it writes? A USD writer thread beside a GIL-bound Python loop,
and beside Warp CPU kernels (which release it), each timed alone and together.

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

    @wp.kernel
    def burn(a: wp.array(dtype=float), n: int):
        i = wp.tid()
        x = a[i]
        for _ in range(n):
            x = wp.sin(x) + 1.0
        a[i] = x

    work = wp.zeros(200_000, dtype=float, device="cpu")
    wp.launch(burn, dim=work.shape[0], inputs=[work, 1], device="cpu")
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
            wp.launch(burn, dim=work.shape[0], inputs=[work, 60], device="cpu")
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
