"""Every shipped scene (scenes/ and the built-in showcase) bakes headless over a short frame range."""

from pathlib import Path

import numpy as np
import pytest
from pxr import UsdGeom

import warp_kelvin as wk
from warp_kelvin.apps.cli import showcase_path

from .helpers import open_stage

SCENES = sorted((Path(__file__).parent.parent / "scenes").glob("*.toml")) + [Path(str(showcase_path()))]


def test_scenes_are_shipped():
    assert len(SCENES) >= 6


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.stem)
def test_scene_bakes_without_nan(path, tmp_path):
    scene = wk.load_scene(path)
    last = min(scene.frames.stop - 1, scene.frames.start + 12)
    out = tmp_path / f"{scene.name}.usdc"
    wk.bake(scene, out, frames=range(scene.frames.start, last + 1))
    stage = open_stage(out)
    moved = False
    for mesh in scene.meshes:
        attr = UsdGeom.Mesh(stage.GetPrimAtPath(f"/World/{mesh.name}"))
        for frame in (scene.frames.start, last):
            pts = np.asarray(attr.GetPointsAttr().Get(frame))
            extent = np.asarray(attr.GetExtentAttr().Get(frame))
            assert pts.shape == (mesh.vertex_count, 3) and np.all(np.isfinite(pts))
            np.testing.assert_array_equal(extent, [pts.min(0), pts.max(0)])
        moved |= not np.array_equal(attr.GetPointsAttr().Get(last), attr.GetPointsAttr().Get(scene.frames.start))
    assert moved


DYNAMIC = [p for p in SCENES if any(b.dynamic for b in wk.load_scene(p).brushes)]


def test_dynamic_scenes_are_shipped():
    assert {p.stem for p in DYNAMIC} >= {"poke_wave", "bunny_jiggle", "dynamic_twist", "sculpt_follow_through"}


@pytest.mark.parametrize("path", DYNAMIC, ids=lambda p: p.stem)
def test_dynamic_scene_bakes_whole_without_nan(path, tmp_path):
    scene = wk.load_scene(path)
    out = tmp_path / "whole.usdc"
    wk.bake(scene, out, velocities=True)
    stage = open_stage(out)
    for mesh in scene.meshes:
        attr = UsdGeom.Mesh(stage.GetPrimAtPath(f"/World/{mesh.name}"))
        for frame in scene.frames:
            assert np.all(np.isfinite(np.asarray(attr.GetPointsAttr().Get(frame))))
            assert np.all(np.isfinite(np.asarray(attr.GetVelocitiesAttr().Get(frame))))


def usd_validation_errors(stage):
    """Errors of every validator registered with usd-core's validation framework (pxr.UsdValidation),
    and of the ComplianceChecker where this usd-core still has it, as readable strings."""
    from pxr import UsdUtils, UsdValidation

    registry = UsdValidation.ValidationRegistry()
    context = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
    errors = [f"{e.GetValidator().GetMetadata().name}: {e.GetMessage()}" for e in context.Validate(stage)
              if e.GetType() == UsdValidation.ValidationErrorType.Error]
    if hasattr(UsdUtils, "ComplianceChecker"):
        checker = UsdUtils.ComplianceChecker()
        checker.CheckCompliance(stage.GetRootLayer().identifier)
        errors += [f"ComplianceChecker: {e}" for e in checker.GetErrors() + checker.GetFailedChecks()]
    return errors


def test_the_usd_validators_are_live():
    """A bare stage (no metersPerUnit, upAxis or defaultPrim) is reported: the check can fail."""
    from pxr import Usd

    stage = Usd.Stage.CreateInMemory()
    stage.DefinePrim("/World", "Xform")
    errors = usd_validation_errors(stage)
    assert any("metersPerUnit" in e for e in errors) and any("upAxis" in e for e in errors)


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.stem)
def test_baked_scene_passes_usd_validation(path, tmp_path):
    scene = wk.load_scene(path)
    out = tmp_path / f"{scene.name}.usdc"
    wk.bake(scene, out, frames=range(scene.frames.start, min(scene.frames.stop, scene.frames.start + 3)))
    assert usd_validation_errors(open_stage(out)) == []
