"""The Warp module of one block shape of a lane kernel family."""

import warp as wp


def shape_module(owner: str, family: str, lanes: int, chunks: int = 1) -> "wp.context.Module":
    """A Warp module of its own for ``family``'s kernels of one (lanes, chunks) shape, defined in
    the Python module ``owner`` and built with its options.

    A device builds every kernel of a module it loads, so with the shapes in one module a CUDA
    build also compiled the CPU's 16-lane kernels (for the dynamic lanes, over 25 minutes of NVRTC
    against 74 s for the CUDA shape alone), and a shape made on demand (a test's lanes = 3) rebuilt
    all the others."""
    module = wp.get_module(f"{owner}_{family}_{lanes}x{chunks}")
    module.options.update(wp.get_module(owner).options)
    return module
