"""The Warp modules of the lane kernels' block shapes, and the modules a device launches."""

import importlib
import sys

import warp as wp

PACKAGE = __name__.rsplit(".", 1)[0]
# shape module name -> (owner Python module, lanes, chunks, role)
_SHAPES: dict[str, tuple[str, int, int, str]] = {}


def shape_module(owner: str, family: str, lanes: int, chunks: int = 1, role: str = "") -> "wp.context.Module":
    """A Warp module of its own for ``family``'s kernels of one (lanes, chunks) shape, defined in
    the Python module ``owner`` and built with its options; a device takes it where the shape is
    the owner's {CPU,CUDA}{role}_LANES × …_CHUNKS (``role``: "" or, e.g., "_PRECISE").

    A device builds every kernel of a module it loads, so with the shapes in one module a CUDA
    build also compiled the CPU's 16-lane kernels (for the dynamic lanes, over 25 minutes of NVRTC
    against 74 s for the CUDA shape alone), a CPU build the CUDA shapes (52 s of the CPU's 150 s),
    and a shape made on demand (a test's lanes = 3) rebuilt all the others."""
    name = f"{owner}_{family}_{lanes}x{chunks}"
    _SHAPES[name] = (owner, lanes, chunks, role)
    module = wp.get_module(name)
    module.options.update(wp.get_module(owner).options)
    return module


def device_modules(device: "wp.Device") -> list["wp.context.Module"]:
    """The Warp modules with kernels that runs on ``device`` launch by default: every module of
    this package but the block shapes of the other kind of device (the shape modules of an
    owner's CPU_LANES × CPU_CHUNKS on the CPU, CUDA_LANES × CUDA_CHUNKS on CUDA; with a role, its
    CPU_PRECISE_LANES … for instance)."""
    from warp._src.context import user_modules  # the registry wp.get_module fills

    prefix = "CUDA" if device.is_cuda else "CPU"
    out = []
    for name, module in sorted(user_modules.items()):
        if not name.startswith(PACKAGE + ".") or not module.kernels:
            continue
        if name in _SHAPES:
            owner, lanes, chunks, role = _SHAPES[name]
            python = sys.modules.get(owner) or importlib.import_module(owner)
            shape = (getattr(python, f"{prefix}{role}_LANES"), getattr(python, f"{prefix}{role}_CHUNKS", 1))
            if (lanes, chunks) != shape:
                continue
        out.append(module)
    return out
