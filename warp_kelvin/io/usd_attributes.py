"""Carrying what a USD source mesh holds besides its points to the baked mesh.

Primvars (UVs, display colour, …) with their interpolation and indices, GeomSubsets, and material
bindings (the bound materials are copied under ``/World/Looks``, or ``/<root>/Looks`` for a mesh
kept at its source path under ``/<root>``) go to the output as authored.
Normals are not copied: the writer recomputes them per frame; nor are the primvars the writer
authors itself (``rest``, ``displacement`` when it writes them).
"""

from functools import lru_cache
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pxr import Sdf, Usd, UsdGeom


@lru_cache(maxsize=8)
def _flattened(source_file: str) -> "Sdf.Layer":
    from pxr import Usd

    return Usd.Stage.Open(source_file).Flatten()


def _copy_material(source_file: str, material_path: "Sdf.Path", stage: "Usd.Stage",
                   copied: dict[Any, Any], looks: str) -> "Sdf.Path | None":
    """Copy a bound material once into ``looks``/<name>; returns its new path."""
    from pxr import Sdf

    if material_path in copied:
        return copied[material_path]
    layer = _flattened(source_file)
    target = Sdf.Path(f"{looks}/{material_path.name}")
    stage.DefinePrim(looks, "Scope")
    if layer.GetPrimAtPath(material_path) and Sdf.CopySpec(layer, material_path, stage.GetRootLayer(), target):
        copied[material_path] = target
        return target
    return None


def _carry_binding(source_prim: "Usd.Prim", dest_prim: "Usd.Prim", source_file: str, stage: "Usd.Stage",
                   copied: dict[Any, Any], looks: str) -> None:
    from pxr import UsdShade

    rel = UsdShade.MaterialBindingAPI(source_prim).GetDirectBindingRel()
    targets = rel.GetTargets() if rel else []
    if not targets:
        return
    new = _copy_material(source_file, targets[0], stage, copied, looks)
    if new is not None:
        UsdShade.MaterialBindingAPI.Apply(dest_prim).Bind(UsdShade.Material(stage.GetPrimAtPath(new)))


def carry_from_source(source: tuple[str, str], usd_mesh: "UsdGeom.Mesh", stage: "Usd.Stage", *,
                      exclude: tuple[str, ...] = ("normals",), looks: str = "/World/Looks") -> None:
    """Copy primvars (but those named in ``exclude``), GeomSubsets and material bindings of
    ``source`` = (file, prim path) onto ``usd_mesh``; the bound materials are copied under ``looks``."""
    from pxr import Usd, UsdGeom

    source_file, prim_path = source
    src_stage = Usd.Stage.Open(source_file)
    src_prim = src_stage.GetPrimAtPath(prim_path)
    dest_prim = usd_mesh.GetPrim()
    dest_primvars = UsdGeom.PrimvarsAPI(dest_prim)
    for pv in UsdGeom.PrimvarsAPI(src_prim).GetPrimvarsWithValues():
        if pv.GetPrimvarName() in exclude:
            continue
        new = dest_primvars.CreatePrimvar(pv.GetPrimvarName(), pv.GetTypeName(), pv.GetInterpolation(),
                                          pv.GetElementSize())
        new.Set(pv.Get(Usd.TimeCode.Default()))
        if pv.IsIndexed():
            new.SetIndices(pv.GetIndices())
    copied: dict[Any, Any] = {}

    _carry_binding(src_prim, dest_prim, source_file, stage, copied, looks)
    for subset in UsdGeom.Subset.GetAllGeomSubsets(UsdGeom.Imageable(src_prim)):
        new = UsdGeom.Subset.Define(stage, dest_prim.GetPath().AppendChild(subset.GetPrim().GetName()))
        new.CreateElementTypeAttr(subset.GetElementTypeAttr().Get())
        new.CreateIndicesAttr(subset.GetIndicesAttr().Get())
        new.CreateFamilyNameAttr(subset.GetFamilyNameAttr().Get())
        family = subset.GetFamilyNameAttr().Get()
        if family:
            UsdGeom.Subset.SetFamilyType(UsdGeom.Imageable(dest_prim), family,
                                         UsdGeom.Subset.GetFamilyType(UsdGeom.Imageable(src_prim), family))
        _carry_binding(subset.GetPrim(), new.GetPrim(), source_file, stage, copied, looks)
