"""The JSON Schema of the scene format (``warp-kelvin schema``): every key described, the enums equal to
what the validators accept, and every shipped scene valid against it."""

import copy
import dataclasses
import tomllib
from pathlib import Path

import pytest

import warp_kelvin as wk
from warp_kelvin.brushes import BRUSH_TYPES
from warp_kelvin.brushes.docs import CHOICES, reference_tables
from warp_kelvin.scene.schema import json_schema

ROOT = Path(__file__).resolve().parents[1]
SCENES = sorted((ROOT / "scenes").glob("*.toml")) + sorted((ROOT / "warp_kelvin" / "scenes").glob("*.toml"))
SECTIONS = {"scene": "SceneSection", "mesh": "MeshSection", "material": "MaterialSection"}


@pytest.fixture(scope="module")
def schema():
    return json_schema()


def brush_def(schema, kind):
    ref = schema["properties"]["brush"]["items"]["discriminator"]["mapping"][kind]
    return schema["$defs"][ref.rsplit("/", 1)[1]]


def test_every_key_of_every_section_and_brush_has_a_description(schema):
    models = {"(top level)": schema, **schema["$defs"]}
    missing = [f"{name}.{key}" for name, model in models.items() for key, prop in model.get("properties", {}).items()
               if not str(prop.get("description", "")).strip()]
    assert not missing, missing
    for kind, cls in BRUSH_TYPES.items():  # every brush type, every key of its dataclass
        props = brush_def(schema, kind)["properties"]
        assert set(props) == {"type"} | {f.name for f in dataclasses.fields(cls)}, kind


def test_descriptions_carry_units_and_defaults(schema):
    grab = brush_def(schema, "kelvinlet.grab")["properties"]
    assert "Units: seconds" in grab["duration"]["description"] and "Default: 1.0" in grab["duration"]["description"]
    assert "Units: scene units" in grab["radius"]["description"] and "Allowed: > 0" in grab["radius"]["description"]
    dynamic = brush_def(schema, "dynamic.grab")["properties"]
    assert 'Default: "onset"' in dynamic["evaluation"]["description"]
    assert 'Default: "rk4"' in schema["$defs"]["SceneSection"]["properties"]["integrator"]["description"]
    assert "Default: 0.45" in schema["$defs"]["MaterialSection"]["properties"]["poisson_ratio"]["description"]


# -- enums: exactly the values the validators accept ------------------------------------------------

BRUSH_BASES = {
    "kelvinlet.grab": {"center": [0, 0, 0], "radius": 0.3, "displacement": [0, 0.1, 0]},
    "classic.grab": {"center": [0, 0, 0], "radius": 0.3, "displacement": [0, 0.1, 0]},
    "dynamic.grab": {"center": [0, 0, 0], "radius": 0.3, "displacement": [0, 0.1, 0]},
}
EXTRAS = {("profile", "hold"): {"hold": 0.5}, ("profile", "keys"): {"keys": [[0.0, 1.0]]}}
WRONG = ["", "nope", "Smooth", "RK4", "impulses", "cusp_bilaplacian", "Onset"]


def enum_of(prop):
    if "enum" in prop:
        return prop["enum"]
    (branch,) = [b for b in prop.get("anyOf", []) if "enum" in b]
    return branch["enum"]


@pytest.mark.parametrize("key", sorted(CHOICES))
def test_brush_enum_is_exactly_what_the_validator_accepts(schema, key):
    kinds = [k for k, cls in BRUSH_TYPES.items() if key in {f.name for f in dataclasses.fields(cls)}]
    assert kinds
    enums = {tuple(enum_of(brush_def(schema, kind)["properties"][key])) for kind in kinds}
    (enum,) = enums
    kind = next(k for k in BRUSH_BASES if k in kinds)
    for value in enum:
        wk.brush_from_dict({"type": kind, **BRUSH_BASES[kind], key: value, **EXTRAS.get((key, value), {})})
    for value in [w for w in WRONG if w not in enum] + [v for k, vs in CHOICES.items() if k != key for v in vs
                                                          if v not in enum]:
        with pytest.raises(wk.BrushError, match=key):
            wk.brush_from_dict({"type": kind, **BRUSH_BASES[kind], key: value})


SCENE_ENUMS = [("scene", "integrator"), ("scene", "precision"), ("scene", "up_axis"), ("mesh", "primitive")]


@pytest.mark.parametrize("section,key", SCENE_ENUMS)
def test_scene_enum_is_exactly_what_the_loader_accepts(schema, section, key):
    enum = enum_of(schema["$defs"][SECTIONS[section]]["properties"][key])
    assert len(enum) >= 2

    def scene(value):
        d = {"mesh": {"primitive": "box", "resolution": 2}, "scene": {"frame_end": 2}}
        d[section][key] = value
        if key == "primitive":
            d["mesh"] = {"primitive": value, **({"subdivisions": 0} if value == "icosphere" else {"resolution": 4})}
        return d

    for value in enum:
        wk.Scene.from_dict(scene(value))
    for value in [w for w in WRONG if w not in enum] + ["implicit_euler", "float16", "X", "sphere"]:
        with pytest.raises(wk.SceneError, match=key):
            wk.Scene.from_dict(scene(value))


# -- every shipped scene is valid against the schema -------------------------------------------------
# ``jsonschema`` is not a dependency: a small validator of the keywords the schema uses (type, const,
# enum, properties, required, additionalProperties, items, prefixItems, min/maxItems, anyOf, oneOf
# with a discriminator, $ref, pattern), strict enough to catch a key the schema does not know.


def validate(value, node, schema, where="$"):
    """Errors (strings) of ``value`` against the schema ``node``."""
    import re

    if "$ref" in node:
        return validate(value, schema["$defs"][node["$ref"].rsplit("/", 1)[1]], schema, where)
    if "anyOf" in node or "oneOf" in node:
        branches = node.get("anyOf") or node["oneOf"]
        if "discriminator" in node and isinstance(value, dict):
            ref = node["discriminator"]["mapping"].get(value.get(node["discriminator"]["propertyName"]))
            return validate(value, {"$ref": ref}, schema, where) if ref else [f"{where}: unknown type {value}"]
        results = [validate(value, b, schema, where) for b in branches]
        return [] if any(not r for r in results) else min(results, key=len)
    errors = []
    kind = node.get("type")
    checks = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}
    if kind == "number":
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    elif kind == "integer":
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = kind is None or isinstance(value, checks[kind])
    if not ok:
        return [f"{where}: {value!r} is not {kind}"]
    if "const" in node and value != node["const"]:
        errors.append(f"{where}: {value!r} is not {node['const']!r}")
    if "enum" in node and value not in node["enum"]:
        errors.append(f"{where}: {value!r} not in {node['enum']}")
    if "pattern" in node and not re.search(node["pattern"], value):
        errors.append(f"{where}: {value!r} does not match {node['pattern']}")
    if isinstance(value, dict):
        props = node.get("properties", {})
        for key in node.get("required", []):
            if key not in value:
                errors.append(f"{where}: missing {key}")
        for key, item in value.items():
            if key in props:
                errors += validate(item, props[key], schema, f"{where}.{key}")
            elif node.get("additionalProperties") is False:
                errors.append(f"{where}: unknown key {key!r}")
    if isinstance(value, list):
        if len(value) < node.get("minItems", 0) or len(value) > node.get("maxItems", len(value)):
            errors.append(f"{where}: {len(value)} items")
        prefix = node.get("prefixItems", [])
        for i, item in enumerate(value):
            sub = prefix[i] if i < len(prefix) else node.get("items")
            if sub is not None:
                errors += validate(item, sub, schema, f"{where}[{i}]")
    return errors


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.stem)
def test_every_shipped_scene_is_valid_against_the_schema(schema, path):
    scene = tomllib.loads(path.read_text())
    assert validate(scene, schema, schema) == []


def test_the_schema_check_catches_unknown_keys_and_bad_values(schema):
    """The validator above can fail: a misspelt brush key, a nested key, a wrong enum, a short vector."""
    scene = tomllib.loads((ROOT / "scenes" / "bunny_strokes.toml").read_text())
    bad = copy.deepcopy(scene)
    bad["brush"][0]["radious"] = 0.3
    assert any("radious" in e for e in validate(bad, schema, schema))
    anchored = next(i for i, b in enumerate(scene["brush"]) if "anchor" in b)
    bad = copy.deepcopy(scene)
    bad["brush"][anchored]["anchor"]["vertx"] = 3
    assert any("vertx" in e for e in validate(bad, schema, schema))
    bad = copy.deepcopy(scene)
    bad["scene"]["integrator"] = "rk5"
    assert validate(bad, schema, schema)
    bad = copy.deepcopy(scene)
    bad["brush"][0]["center"] = [0.0, 1.0]
    assert validate(bad, schema, schema)


# -- the README's brush reference is the same text ----------------------------------------------------


def test_readme_brush_tables_are_the_documented_keys():
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## Brush reference"):]
    for title, table in reference_tables():
        assert f"#### {title}\n\n{table}\n" in section, f"README's table '{title}' differs from brushes/docs.py"
    for kind in BRUSH_TYPES:
        assert f"#### `{kind}`" in section


def test_readme_lists_every_section_key(schema):
    readme = (ROOT / "README.md").read_text()
    scenes = readme[readme.index("## Scenes"):readme.index("## Brush reference")]
    for section, name in SECTIONS.items():
        for key in schema["$defs"][name]["properties"]:
            assert f"| `{key}` |" in scenes, f"{section}.{key} missing from the README"


def test_scene_settings_are_a_typed_object_with_the_schema_keys():
    """``scene.settings`` is a frozen SceneSettings whose fields are exactly the [scene] keys, with the
    same defaults."""
    import dataclasses

    from warp_kelvin.scene.scene import SceneSettings
    from warp_kelvin.scene.schema import SceneSection

    fields = {f.name: f.default for f in dataclasses.fields(SceneSettings)}
    assert set(fields) == set(SceneSection.model_fields)
    for key, info in SceneSection.model_fields.items():
        if key != "name":  # None in the schema: the default name is the file's stem
            assert fields[key] == info.default, key
    scene = wk.Scene.from_dict({"mesh": [{"primitive": "box"}], "scene": {"fps": 30.0}})
    assert isinstance(scene.settings, SceneSettings) and scene.settings.fps == 30.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        scene.settings.fps = 1.0  # type: ignore[misc]
