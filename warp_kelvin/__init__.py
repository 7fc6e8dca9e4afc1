"""warp-kelvin: Kelvinlet sculpting and secondary-motion brushes evaluated in NVIDIA Warp kernels.

``import warp_kelvin as wk`` needs only warp and numpy.
"""

import os
from typing import Any

import warp as wp

# In a source checkout the kernel package is the repository's top-level kernels/ folder, which an
# install places at warp_kelvin/kernels. Python run from the checkout's root finds this folder,
# warp_kelvin/, before any installed copy, so the kernels are looked for beside it too.
_HERE = os.path.dirname(os.path.abspath(__file__))
if not os.path.isdir(os.path.join(_HERE, "kernels")) and os.path.isfile(
        os.path.join(_HERE, os.pardir, "kernels", "__init__.py")):
    __path__.append(os.path.dirname(_HERE))

# Keep stdout clean for machine-readable output (Warp prints its banner otherwise).
wp.config.log_level = wp.LOG_WARNING

from .brushes import (  # noqa: E402
    BRUSH_TYPES,
    Brush,
    ClassicGrab,
    ClassicScale,
    ClassicShear,
    ClassicTwist,
    DynamicAffine,
    DynamicGrab,
    DynamicPinch,
    DynamicScale,
    DynamicTwist,
    Falloff,
    FieldRotate,
    FieldTranslate,
    KelvinletAffine,
    KelvinletGrab,
    KelvinletPinch,
    KelvinletScale,
    KelvinletTwist,
    brush_from_dict,
)
from .errors import BrushError, ConvergenceError, SceneError  # noqa: E402
from .material import Material  # noqa: E402
from .sim.displacement import displacement  # noqa: E402
from .sim.fitting import FitResult, fit  # noqa: E402
from .sim.model import BrushModel  # noqa: E402
from .sim.simulator import Integrator, Simulator, integrate  # noqa: E402
from .version import __version__  # noqa: E402

# Imported on first use: they pull in pydantic, pxr or trimesh.
_LAZY = {
    "Scene": ("scene.scene", "Scene"),
    "load_scene": ("scene.scene", "load_scene"),
    "simulate": ("scene.timeline", "simulate"),
    "bake": ("io.bake", "bake"),
    "WriterUSD": ("io.writers", "WriterUSD"),
    "WriterNull": ("io.writers", "WriterNull"),
    "Writer": ("io.writers", "Writer"),
    "json_schema": ("scene.schema", "json_schema"),
    "bake_many": ("apps.farm", "bake_many"),
    "Sculptor": ("io.sculpt", "Sculptor"),
    "sculpt": ("io.sculpt", "sculpt"),
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(f".{module}", __name__), attr)
    raise AttributeError(f"module 'warp_kelvin' has no attribute {name!r}")

__all__ = [
    "BRUSH_TYPES",
    "Brush",
    "BrushModel",
    "BrushError",
    "ClassicGrab",
    "ClassicScale",
    "ClassicShear",
    "ClassicTwist",
    "ConvergenceError",
    "DynamicAffine",
    "DynamicGrab",
    "DynamicPinch",
    "DynamicScale",
    "DynamicTwist",
    "Falloff",
    "FieldRotate",
    "FieldTranslate",
    "FitResult",
    "Integrator",
    "KelvinletAffine",
    "KelvinletGrab",
    "KelvinletPinch",
    "KelvinletScale",
    "KelvinletTwist",
    "Material",
    "Scene",
    "SceneError",
    "Sculptor",
    "Simulator",
    "Writer",
    "WriterNull",
    "WriterUSD",
    "bake",
    "bake_many",
    "brush_from_dict",
    "displacement",
    "fit",
    "integrate",
    "json_schema",
    "load_scene",
    "sculpt",
    "simulate",
    "__version__",
]
