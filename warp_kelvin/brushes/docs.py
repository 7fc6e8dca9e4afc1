"""What every ``[[brush]]`` key means, written once: the JSON Schema (``warp-kelvin schema``) takes its
descriptions from here, and ``reference_tables()`` renders the README's brush reference from the
same entries.

A key's entry is looked up for its brush type first (``"kelvinlet.grab"``), then its family
(``"kelvinlet"``), then for every brush (``""``); nested keys are written ``anchor.vertex``. The
allowed ranges repeat what the brush classes check (``_validate``); the choices of the keys that
take a name are the validators' own tuples (``CHOICES``).
"""

import dataclasses
import types
import typing
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from warp_kelvin.kernels.constants import Falloff

from .dynamic import EVALUATIONS, PROFILES
from .kelvinlet import SHARP

# The keys that take one of a closed set of names, as the validators accept them.
CHOICES = {
    "kernel": ("regularized",) + SHARP,
    "falloff": tuple(f.name.lower() for f in Falloff),
    "profile": PROFILES,
    "evaluation": EVALUATIONS,
}


@dataclass(frozen=True)
class KeyDoc:
    """One key's documentation.

    Attributes:
        text: what it means (one or two sentences).
        units: its units ("" for a name, a flag or a pure number).
        allowed: the values the validator accepts ("" when the type says it all).
    """

    text: str
    units: str = ""
    allowed: str = ""


SCENE_UNITS = "scene units"
RAW_FORCE = "force (μ·length²)"
RAW_MATRIX = "force × length (μ·length³)"
RAW_DYNAMIC_FORCE = "force (μ·length²; an impulse: force × seconds)"
RAW_DYNAMIC_MATRIX = "force × length (μ·length³; an impulse: × seconds)"

DOCS = {
    # -- every brush ------------------------------------------------------------------------------------
    ("", "type"): KeyDoc("The brush type."),
    ("", "name"): KeyDoc("A name used in messages and in `warp-kelvin check`."),
    ("", "center"): KeyDoc("World-space centre (for a drag stroke: where it starts). Exactly one of `center`, "
                           "`path` (static brushes) and `anchor`.", SCENE_UNITS),
    ("", "start"): KeyDoc("When the event starts, in seconds from `frame_start` (frame f is at "
                          "t = (f − frame_start)/fps).", "seconds", "≥ 0"),
    ("", "targets"): KeyDoc("Names of the meshes it deforms; unset: every mesh.", "", "names of `[[mesh]]` objects"),
    ("", "anchor"): KeyDoc("`{mesh = \"…\", vertex = i}`: the centre is that vertex's simulated position when "
                           "the event starts (replaces `center`)."),
    ("", "anchor.mesh"): KeyDoc("The mesh holding the anchor vertex.", "", "a mesh name"),
    ("", "anchor.vertex"): KeyDoc("The anchor vertex's index in that mesh (file order).", "",
                                  "0 … vertex count − 1"),
    # -- static brushes (kelvinlet.*, classic.*, field.*) ----------------------------------------------
    ("", "path"): KeyDoc("Stroke knots `[[t, x, y, z], …]`: t in seconds from `start`, the centre at (x, y, z), "
                         "piecewise linear between knots; replaces `center`.", "seconds, scene units",
                         "≥ 2 knots; first t = 0, last t = `duration`, times strictly increasing"),
    ("", "duration"): KeyDoc("How long the event acts: its field is applied over [start, start + duration).",
                             "seconds", "> 0"),
    # -- kelvinlet.* -----------------------------------------------------------------------------------
    ("kelvinlet", "radius"): KeyDoc("ε, the regularization radius: the size of the brush's core.", SCENE_UNITS, "> 0"),
    ("kelvinlet", "scales"): KeyDoc("1, 2 or 3: single-, bi- or tri-scale compound, falling off like 1/r, 1/r³, 1/r⁵.",
                                    "", "1, 2, 3"),
    ("kelvinlet", "scale_ratio"): KeyDoc("Ratio of the compound's radii: ε_i = radius·scale_ratio^(i−1).", "", "> 1"),
    ("kelvinlet", "pins"): KeyDoc("World positions `[[x, y, z], …]` where the brush's displacement is held at zero.",
                                  SCENE_UNITS, "not at the centre, no two coincident"),
    ("kelvinlet", "pin_gradients"): KeyDoc("Also hold the displacement gradient ∇u at zero at every pin.", "",
                                           "needs `pins` or `pins_from`"),
    ("kelvinlet", "pins_from"): KeyDoc("Pin a region of a mesh: `{mesh = \"…\", box = [[x0, y0, z0], [x1, y1, z1]]}` "
                                       "or `{mesh = \"…\", group = \"…\"}`, taken when the event starts and thinned "
                                       "to half the radius apart."),
    ("kelvinlet", "pins_from.mesh"): KeyDoc("The mesh whose vertices are pinned.", "", "a mesh name"),
    ("kelvinlet", "pins_from.box"): KeyDoc("Pin the vertices whose rest positions lie in this box.", SCENE_UNITS,
                                           "x0 ≤ x1, y0 ≤ y1, z0 ≤ z1; exactly one of `box` and `group`"),
    ("kelvinlet", "pins_from.group"): KeyDoc("Pin the vertices of this USD GeomSubset of the mesh (a face subset "
                                             "pins its faces' vertices).", "", "exactly one of `box` and `group`"),
    ("kelvinlet", "displacement"): KeyDoc("The stroke Δ: the centre travels from `center` to `center + Δ` at constant "
                                          "speed and the grabbed point follows it (the tip moves by Δ).", SCENE_UNITS),
    ("kelvinlet", "force"): KeyDoc("The paper's raw load f at a fixed centre (not calibrated).", RAW_FORCE),
    ("kelvinlet", "axis"): KeyDoc("The twist's rotation axis.", "", "a unit vector (|axis| = 1 within 1e-6); with "
                                  "`angle` only"),
    ("kelvinlet", "angle"): KeyDoc("Rotation about `axis`: the centre turns by exactly this angle.", "radians"),
    ("kelvinlet", "torque"): KeyDoc("The paper's raw twist load q (no `axis`).", RAW_MATRIX),
    ("kelvinlet", "factor"): KeyDoc("Final linear stretch at the centre: 1 + factor (0.1: +10 %); refused at "
                                    "poisson_ratio = 0.5, where no Kelvinlet changes volume.", "", "> −1"),
    ("kelvinlet", "strength"): KeyDoc("The paper's raw scale load s (no motion at poisson_ratio = 0.5).", RAW_MATRIX),
    ("kelvinlet", "matrix"): KeyDoc("Centre gradient Π of the pinch `[[…], […], […]]`.", "",
                                    "symmetric and trace-free (within 1e-9 of max(1, largest entry))"),
    ("kelvinlet", "gradient"): KeyDoc("Centre gradient G of the generator, any 3×3 `[[…], […], […]]` (the flow "
                                      "realizes exp(G) at the centre).", "",
                                      "any 3×3; a trace needs poisson_ratio < 0.5"),
    ("kelvinlet.pinch", "force_matrix"): KeyDoc("The paper's raw load matrix F.", RAW_MATRIX,
                                                "symmetric and trace-free"),
    ("kelvinlet.affine", "force_matrix"): KeyDoc("The paper's raw load matrix F.", RAW_MATRIX, "any 3×3"),
    ("kelvinlet", "kernel"): KeyDoc("`regularized`, or a sharp Kelvinlet: `laplacian` (falloff 1/r³), `bilaplacian` "
                                    "(1/r⁹), `cusp` (1/r, a cusp at the centre), `cusp-bilaplacian` (1/r⁹). Sharp "
                                    "kernels are single-scale and take no pins."),
    # -- classic.* ---------------------------------------------------------------------------------------
    ("classic", "radius"): KeyDoc("Support radius R: the field is zero for |x − c| ≥ R.", SCENE_UNITS, "> 0"),
    ("classic", "falloff"): KeyDoc("The weight w(d), d = |x − c|/radius (all 0 for d ≥ 1): `smooth` (1 − d²)³, "
                                   "`linear` 1 − d, `constant` 1, `gaussian` (e^(−4.5d²) − e^(−4.5))/(1 − e^(−4.5))."),
    ("classic", "displacement"): KeyDoc("The stroke Δ: the centre travels from `center` to `center + Δ`; the field "
                                        "is w·Δ.", SCENE_UNITS),
    ("classic", "axis"): KeyDoc("Rotation axis.", "", "a unit vector (|axis| = 1 within 1e-6)"),
    ("classic", "angle"): KeyDoc("Rotation at the centre about `axis` (field w·angle·axis × (x − c)).", "radians"),
    ("classic", "factor"): KeyDoc("Final linear stretch at the centre, 1 + factor (field w·ln(1 + factor)(x − c)).",
                                  "", "> −1"),
    ("classic", "matrix"): KeyDoc("The 3×3 generator L `[[…], […], […]]` (field w·L(x − c); the centre realizes "
                                  "exp(L))."),
    # -- field.* -----------------------------------------------------------------------------------------
    ("field", "inner_radius"): KeyDoc("r_i: the full transformation inside it.", SCENE_UNITS, "≥ 0"),
    ("field", "outer_radius"): KeyDoc("r_o: exactly zero outside it; a quintic blend between r_i and r_o keeps the "
                                      "velocity C¹.", SCENE_UNITS, "> inner_radius"),
    ("field", "displacement"): KeyDoc("The stroke Δ: the centre travels from `center` to `center + Δ` and the "
                                      "inside translates with it (volume-preserving).", SCENE_UNITS),
    ("field", "axis"): KeyDoc("Rotation axis through the centre.", "", "a unit vector (|axis| = 1 within 1e-6)"),
    ("field", "angle"): KeyDoc("Rotation of the inside about `axis` (volume-preserving).", "radians"),
    # -- dynamic.* ---------------------------------------------------------------------------------------
    ("dynamic", "center"): KeyDoc("World-space centre, fixed. Exactly one of `center` and `anchor`.", SCENE_UNITS),
    ("dynamic", "radius"): KeyDoc("ε, the regularization radius (single-scale).", SCENE_UNITS, "> 0"),
    ("dynamic", "profile"): KeyDoc("The load over time: `impulse` (a blow: the centre peaks at the load and comes "
                                   "back), `step` (applied at `start` and kept: settles at the static value), "
                                   "`hold` (a step released after `hold` seconds), `keys` (piecewise-constant "
                                   "levels)."),
    ("dynamic", "hold"): KeyDoc("How long the load is held before it is released.", "seconds",
                                "> 0; required with profile = \"hold\", refused otherwise"),
    ("dynamic", "keys"): KeyDoc("`[[t, level], …]`: from t seconds after `start` on, the load is `level` times the "
                                "calibrated load (piecewise constant, 0 before the first key).", "seconds, —",
                                "≥ 1 key; t ≥ 0, strictly increasing; required with profile = \"keys\", refused "
                                "otherwise"),
    ("dynamic", "evaluation"): KeyDoc("`onset`: each load term in closed form at the positions the mesh has at the "
                                      "term's onset, added to the simulated positions (exact); `rest`: at the rest "
                                      "positions; `advected`: the velocity integrated along the moving vertices "
                                      "(exact to first order in the load)."),
    ("dynamic", "displacement"): KeyDoc("Calibrated load Δ: a step settles with the centre moved by Δ; an impulse's "
                                        "centre displacement peaks at exactly Δ.", SCENE_UNITS),
    ("dynamic", "force"): KeyDoc("The paper's raw load f (not calibrated).", RAW_DYNAMIC_FORCE),
    ("dynamic", "axis"): KeyDoc("Twist axis.", "", "a unit vector (|axis| = 1 within 1e-6); with `angle` only"),
    ("dynamic", "angle"): KeyDoc("Calibrated twist: a step settles at the static twist's centre gradient "
                                 "[angle·axis]×; an impulse's centre gradient peaks at its norm (Frobenius, "
                                 "√2·|angle|).", "radians"),
    ("dynamic", "torque"): KeyDoc("The paper's raw twist load q (no `axis`).", RAW_DYNAMIC_MATRIX),
    ("dynamic", "factor"): KeyDoc("Calibrated stretch, the centre gradient ln(1 + factor)·I (step: settled value; "
                                  "impulse: peak norm); a pure pressure wave, refused at poisson_ratio = 0.5.", "",
                                  "> −1"),
    ("dynamic", "strength"): KeyDoc("The paper's raw scale load s (no motion at poisson_ratio = 0.5).",
                                    RAW_DYNAMIC_MATRIX),
    ("dynamic", "matrix"): KeyDoc("Calibrated pinch, the centre gradient Π (step: settled value; impulse: peak "
                                  "norm).", "", "symmetric and trace-free (within 1e-9 of max(1, largest entry))"),
    ("dynamic", "gradient"): KeyDoc("Calibrated centre gradient G, any 3×3 (step: settled value; impulse: peak "
                                    "norm).", "", "any 3×3; a trace needs poisson_ratio < 0.5"),
    ("dynamic.follow", "radius"): KeyDoc("ε, the regularization radius: the size of the wave's core.", SCENE_UNITS,
                                         "> 0"),
    ("dynamic.follow", "region"): KeyDoc("`{mesh = \"…\", box = [[x0, y0, z0], [x1, y1, z1]]}` (rest pose), "
                                         "`{mesh, group = \"…\"}` (a USD GeomSubset) or `{mesh, vertex = i}`: the part "
                                         "of the body whose motion is the load; its rest centre is where the load "
                                         "acts. Required (no `center` or `anchor`)."),
    ("dynamic.follow", "region.mesh"): KeyDoc("The mesh the region belongs to (also the default `targets`).", "",
                                              "a mesh name"),
    ("dynamic.follow", "region.box"): KeyDoc("The region's vertices: those inside this box at rest.", SCENE_UNITS,
                                             "x0 ≤ x1, y0 ≤ y1, z0 ≤ z1; holds at least one vertex"),
    ("dynamic.follow", "region.group"): KeyDoc("The region's vertices: the USD GeomSubset of this name.", "",
                                               "a GeomSubset of the mesh's USD source"),
    ("dynamic.follow", "region.vertex"): KeyDoc("The region: this one vertex (its one-ring gives its rotation).", "",
                                                "0 … vertex count − 1"),
    ("dynamic.follow", "mass"): KeyDoc("m: the load is −m·a(t), a being the region's acceleration. Unset: the mass "
                                       "of a ball of the radius, ρ·(4/3)πε³; the displacement at the region's "
                                       "centre then peaks at 0.40–0.53 ε·Δv/β for a velocity change Δv "
                                       "(ν = ½ … 0).", "mass (density × scene units³)", "> 0"),
    ("dynamic.follow", "limit"): KeyDoc("A soft bound on the displacement, L·tanh(|u|/L) (unchanged while |u| ≪ L). "
                                        "Unset: no bound.", SCENE_UNITS, "> 0"),
    ("dynamic.follow", "shear_modulus"): KeyDoc("μ of this brush (stiffness; with density, the wave speed "
                                                "β = √(μ/ρ)). Unset: `[material]`'s.", "Pa in consistent units",
                                                "1e-15 … 1e15"),
    ("dynamic.follow", "poisson_ratio"): KeyDoc("ν of this brush. Unset: `[material]`'s.", "", "0 … 0.5"),
    ("dynamic.follow", "density"): KeyDoc("ρ of this brush. Unset: `[material]`'s.", "mass per scene unit³",
                                          "1e-15 … 1e15"),
    ("dynamic.pinch", "force_matrix"): KeyDoc("The paper's raw load matrix F.", RAW_DYNAMIC_MATRIX,
                                              "symmetric and trace-free"),
    ("dynamic.affine", "force_matrix"): KeyDoc("The paper's raw load matrix F.", RAW_DYNAMIC_MATRIX, "any 3×3"),
}


def key_doc(kind: str, key: str) -> KeyDoc:
    """The KeyDoc of ``key`` (``"anchor.vertex"`` for a nested key) for brush type ``kind``.

    Raises:
        KeyError: no entry for that key (every key of every brush type has one: see tests/test_schema.py).
    """
    for scope in (kind, kind.split(".")[0], ""):
        if (scope, key) in DOCS:
            return DOCS[(scope, key)]
    raise KeyError(f"{kind}: {key}")


def description(kind: str, key: str) -> str:
    """The schema's description of ``key``: meaning, allowed values and units."""
    doc = key_doc(kind, key)
    parts = [doc.text]
    if key in CHOICES:
        parts.append("One of: " + ", ".join(CHOICES[key]) + ".")
    if doc.allowed:
        parts.append(f"Allowed: {doc.allowed}.")
    if doc.units:
        parts.append(f"Units: {doc.units}.")
    return " ".join(parts)


# -- the README's brush reference --------------------------------------------------------------------


def _shape(annotation: Any) -> str:
    """How a value of ``annotation`` is written in TOML."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        (inner,) = [a for a in args if a is not type(None)]
        return _shape(inner)
    if dataclasses.is_dataclass(annotation):
        return "table"
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            inner = _shape(args[0])
            return f"array of {inner}s" if inner in ("string", "number") else f"array of {inner}"
        if all(a is float for a in args):
            return {2: "[t, level]", 3: "[x, y, z]", 4: "[t, x, y, z]"}[len(args)]
        if len(args) == 3 and all(typing.get_args(a) == (float,) * 3 for a in args):
            return "3×3 array"
        if len(args) == 2:
            return "[[x0, y0, z0], [x1, y1, z1]]"
    return {float: "number", int: "integer", str: "string", bool: "boolean"}[annotation]


def _toml(value: Any) -> str:
    if value is dataclasses.MISSING:
        return "required"
    if value is None:
        return "—"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, str):
        return f'`"{value}"`'
    return f"`{value}`"


def own_keys(cls: type) -> list[str]:
    """The keys ``cls`` itself adds (not its bases), in declaration order."""
    names = {f.name for f in dataclasses.fields(cls)}
    return [k for k in cls.__dict__.get("__annotations__", {}) if k in names]


def _rows(kind: str, cls: type, keys: Sequence[str]) -> list[tuple[str, str, str, str, str, str]]:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    rows = []
    for key in keys:
        if key == "type":
            from . import BRUSH_TYPES

            rows.append((key, "string", "—", "required", f"the {len(BRUSH_TYPES)} types below",
                         key_doc(kind, key).text))
            continue
        f = fields[key]
        rows.append(_row(kind, key, hints[key], f.default))
        if dataclasses.is_dataclass(_shape_inner(hints[key])):
            sub = _shape_inner(hints[key])
            sub_hints = typing.get_type_hints(sub)
            for g in dataclasses.fields(sub):
                rows.append(_row(kind, f"{key}.{g.name}", sub_hints[g.name], g.default))
    return rows


def _shape_inner(annotation: Any) -> Any:
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    return args[0] if len(args) == 1 else annotation


def _row(kind: str, key: str, annotation: Any, default: Any) -> tuple[str, str, str, str, str, str]:
    doc = key_doc(kind, key)
    allowed = ", ".join(f"`{c}`" for c in CHOICES[key]) if key in CHOICES else doc.allowed
    return (key, _shape(annotation), doc.units or "—", _toml(default), allowed or "—", doc.text)


def table(kind: str, cls: type, keys: Sequence[str]) -> str:
    """A Markdown table of ``keys`` of brush class ``cls`` (documented as type or family ``kind``)."""
    lines = ["| key | type | units | default | allowed | meaning |", "| --- | --- | --- | --- | --- | --- |"]
    for row in _rows(kind, cls, keys):
        cells = [f"`{row[0]}`", *row[1:]]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines)


def reference_tables() -> list[tuple[str, str]]:

    """(title, Markdown table) for every group of keys, in the README's order: the keys every brush
    has, the static brushes' stroke keys, then each family's shared keys and each type's own."""
    from . import BRUSH_TYPES
    from .base import Brush, BrushBase
    from .classic import ClassicBrush
    from .dynamic import DynamicBrush
    from .kelvinlet import KelvinletBrush
    from .vector_field import FieldBrush

    out = [("Every brush", table("", BRUSH_TYPES["kelvinlet.grab"], ["type", *own_keys(BrushBase)])),
           ("Static brushes (`kelvinlet.*`, `classic.*`, `field.*`)",
            table("", BRUSH_TYPES["kelvinlet.grab"], own_keys(Brush)))]
    for family, base in (("kelvinlet", KelvinletBrush), ("classic", ClassicBrush), ("field", FieldBrush),
                         ("dynamic", DynamicBrush)):
        first = next(cls for kind, cls in BRUSH_TYPES.items() if kind.startswith(family + "."))
        overrides = [k for k in own_keys(BrushBase) if (family, k) in DOCS]
        out.append((f"Every `{family}.*` brush", table(family, first, overrides + own_keys(base))))
        for kind, cls in BRUSH_TYPES.items():
            if kind.startswith(family + "."):
                bases = cls.__mro__[:cls.__mro__.index(base)] if base in cls.__mro__ else (cls,)
                keys = [k for c in bases if dataclasses.is_dataclass(c) for k in own_keys(c)]
                out.append((f"`{kind}`", table(kind, cls, keys)))
    return out
