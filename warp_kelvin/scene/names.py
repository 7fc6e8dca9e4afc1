"""Mesh names are USD prim names (``/World/<name>``): the rule, and valid names made from file stems."""

import re

PRIM_NAME_RULE = "USD prim names are letters, digits and _, not starting with a digit"


def valid_prim_name(name: str) -> bool:
    """Whether ``name`` is a valid USD prim name (ASCII identifier: ``[A-Za-z_][A-Za-z0-9_]*``)."""
    return re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name) is not None


def prim_name_from(text: str) -> str:
    """A valid prim name from a file stem or primitive name: ``my-cube`` -> ``my_cube``, ``3d`` -> ``_3d``."""
    name = re.sub(r"[^A-Za-z0-9_]", "_", text) or "_"
    return "_" + name if name[0].isdigit() else name
