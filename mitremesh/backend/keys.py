"""Every Mitsuba parameter-key string the project uses, in one place.

Mitsuba's next release renames mesh parameters (``vertex_positions`` -> ``positions``);
when we move to it, this module is the only one to change.
"""

from __future__ import annotations

VERTEX_POSITIONS = "vertex_positions"
VERTEX_NORMALS = "vertex_normals"
VERTEX_TEXCOORDS = "vertex_texcoords"
FACES = "faces"
VERTEX_COLOR = "vertex_color"  # mesh attribute name Mitsuba gives PLY red/green/blue
BASE_COLOR = "base_color"
ROUGHNESS = "roughness"
METALLIC = "metallic"

SENSOR_TO_WORLD = "to_world"


def shape_key(shape_id: str, name: str) -> str:
    """``"<shape id>.<parameter>"``, e.g. ``shape_key("mesh", VERTEX_POSITIONS)``."""
    return f"{shape_id}.{name}"


def attribute_key(shape_id: str, attribute: str) -> str:
    """Key of a mesh attribute added with ``Mesh.add_attribute`` (e.g. ``vertex_color``)."""
    return f"{shape_id}.{attribute}"
