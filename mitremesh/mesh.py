"""The numpy mesh state shared by every layer: positions, faces and a per-vertex attribute table.

Every per-vertex quantity (colours, texture density, optimizer moments, reference edge
length, materials) lives in :attr:`Mesh.attrs` as a ``(V, k)`` float array. Topology
operations never touch a column by name: they call :meth:`Mesh.derive`, which applies one
parent map to every column with that column's merge rule, so no column can be forgotten.

Merge rules (for a vertex made from two parents a and b):

- ``"mean"``: (a + b) / 2 (positions, colours, density, first moments, ref_len, materials)
- ``"rms"``: ((sqrt(a) + sqrt(b)) / 2)**2 (second moments, which are non-negative)
- ``"max"``/``"min"``: element-wise extreme (flags, counters)
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError

MERGE_RULES = ("mean", "rms", "max", "min")

#: Default merge rule per well-known attribute name; unknown names use "mean".
DEFAULT_RULES: dict[str, str] = {
    "color": "mean",
    "density": "mean",
    "ref_len": "mean",
    "m1": "mean",
    "m2": "rms",
    "nu": "mean",
    "c_m1": "mean",
    "c_m2": "rms",
}


class MeshError(InputError):
    """Raised for invalid mesh data; the message names the source and the problem."""


@dataclass
class Mesh:
    """A triangle mesh with a per-vertex attribute table.

    Attributes:
        positions: (V, 3) float64 vertex positions.
        faces: (F, 3) int64 vertex indices, counter-clockwise seen from outside.
        attrs: name -> (V, k) float64 per-vertex columns (``"color"`` is RGB in [0, 1]).
        rules: name -> merge rule for columns whose rule is not in :data:`DEFAULT_RULES`.
    """

    positions: np.ndarray
    faces: np.ndarray
    attrs: dict[str, np.ndarray] = field(default_factory=dict)
    rules: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float64)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        if self.positions.ndim != 2 or self.positions.shape[1] != 3:
            raise MeshError(f"positions must have shape (V, 3), got {self.positions.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3:
            if self.faces.size == 0:
                self.faces = self.faces.reshape(0, 3)
            else:
                raise MeshError(f"faces must have shape (F, 3), got {self.faces.shape}")
        attrs = {}
        for name, value in self.attrs.items():
            attrs[name] = self._column(name, value)
        self.attrs = attrs
        for name, rule in self.rules.items():
            if rule not in MERGE_RULES:
                raise MeshError(f"attribute {name!r}: unknown merge rule {rule!r}")

    # -- basic properties -------------------------------------------------------------
    @property
    def V(self) -> int:  # noqa: N802 - the shape names of the design document
        return int(self.positions.shape[0])

    @property
    def F(self) -> int:  # noqa: N802
        return int(self.faces.shape[0])

    @property
    def colors(self) -> np.ndarray | None:
        """(V, 3) colours in [0, 1], or None."""
        return self.attrs.get("color")

    def rule(self, name: str) -> str:
        return self.rules.get(name, DEFAULT_RULES.get(name, "mean"))

    def _column(self, name: str, value: np.ndarray) -> np.ndarray:
        value = np.asarray(value, dtype=np.float64)
        if value.ndim == 1:
            value = value[:, None]
        if value.ndim != 2 or value.shape[0] != self.positions.shape[0]:
            raise MeshError(
                f"attribute {name!r} must have shape (V={self.positions.shape[0]}, k), "
                f"got {value.shape}"
            )
        return np.ascontiguousarray(value)

    def set_attr(self, name: str, value: np.ndarray, rule: str | None = None) -> None:
        """Add or replace a per-vertex column (1-D input becomes (V, 1))."""
        self.attrs[name] = self._column(name, value)
        if rule is not None:
            if rule not in MERGE_RULES:
                raise MeshError(f"attribute {name!r}: unknown merge rule {rule!r}")
            self.rules[name] = rule

    def copy(self) -> Mesh:
        return Mesh(
            self.positions.copy(),
            self.faces.copy(),
            {k: v.copy() for k, v in self.attrs.items()},
            dict(self.rules),
        )

    # -- topology support -------------------------------------------------------------
    def derive(self, parents: np.ndarray, faces: np.ndarray) -> Mesh:
        """Build a mesh whose vertex i is the merge of ``parents[i]`` of this mesh.

        Args:
            parents: (V', 2) int64 parent indices into this mesh; a copied vertex has
                both parents equal.
            faces: (F', 3) int64 faces indexing the new vertices.

        Returns:
            A new mesh; every attribute column follows its merge rule.
        """
        parents = np.asarray(parents, dtype=np.int64)
        if parents.ndim == 1:
            parents = np.stack([parents, parents], axis=1)
        a, b = parents[:, 0], parents[:, 1]
        positions = merge_columns(self.positions, a, b, "mean")
        attrs = {k: merge_columns(v, a, b, self.rule(k)) for k, v in self.attrs.items()}
        return Mesh(positions, faces, attrs, dict(self.rules))

    def with_attrs(self, names: Iterable[str]) -> Mesh:
        """A shallow copy keeping only the named attribute columns."""
        keep = set(names)
        return Mesh(
            self.positions,
            self.faces,
            {k: v for k, v in self.attrs.items() if k in keep},
            dict(self.rules),
        )


def merge_columns(values: np.ndarray, a: np.ndarray, b: np.ndarray, rule: str) -> np.ndarray:
    """Merge rows ``a`` and ``b`` of ``values`` (shape (V, k)) with ``rule``."""
    va, vb = values[a], values[b]
    if rule == "mean":
        return 0.5 * (va + vb)
    if rule == "rms":
        return (0.5 * (np.sqrt(np.maximum(va, 0)) + np.sqrt(np.maximum(vb, 0)))) ** 2
    if rule == "max":
        return np.maximum(va, vb)
    if rule == "min":
        return np.minimum(va, vb)
    raise MeshError(f"unknown merge rule {rule!r}")


def validate(mesh: Mesh, source: str = "mesh", repair: bool = False) -> tuple[Mesh, list[str]]:
    """Check a mesh for problems and optionally repair the repairable ones.

    Errors that cannot be repaired (empty mesh, NaN/inf positions, out-of-range indices)
    always raise :class:`MeshError`. Degenerate faces (repeated index), duplicate faces
    and unreferenced vertices are removed when ``repair`` is true and reported; otherwise
    they raise. Non-manifold edges (more than two faces) always raise, since the remesher
    and the renderer's gradients assume a manifold.

    Returns:
        (mesh, report): the (possibly repaired) mesh and one line per clean-up done.
    """
    report: list[str] = []
    if mesh.V == 0 or mesh.F == 0:
        raise MeshError(f"{source}: empty mesh ({mesh.V} vertices, {mesh.F} faces)")
    bad = ~np.isfinite(mesh.positions).all(axis=1)
    if bad.any():
        raise MeshError(
            f"{source}: {int(bad.sum())} vertex positions are NaN or inf "
            f"(first at vertex {int(np.flatnonzero(bad)[0])})"
        )
    for name, col in mesh.attrs.items():
        if not np.isfinite(col).all():
            raise MeshError(f"{source}: attribute {name!r} contains NaN or inf")
    f = mesh.faces
    if f.min() < 0 or f.max() >= mesh.V:
        raise MeshError(
            f"{source}: face indices must lie in [0, {mesh.V - 1}], "
            f"found range [{int(f.min())}, {int(f.max())}]"
        )
    degenerate = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])
    key = np.sort(f, axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    duplicate = np.ones(len(f), dtype=bool)
    duplicate[first] = False
    drop = degenerate | duplicate
    if drop.any():
        msg = (
            f"{source}: {int(degenerate.sum())} degenerate and "
            f"{int((duplicate & ~degenerate).sum())} duplicate faces"
        )
        if not repair:
            raise MeshError(msg + " (load with repair=True to remove them)")
        report.append("removed " + msg.split(": ", 1)[1])
        mesh = Mesh(mesh.positions, f[~drop], mesh.attrs, mesh.rules)
        f = mesh.faces
    if len(f) == 0:
        raise MeshError(f"{source}: no valid faces left")
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e[:, 0] * mesh.V + e[:, 1], return_counts=True)
    if (counts > 2).any():
        raise MeshError(
            f"{source}: {int((counts > 2).sum())} non-manifold edges (shared by more than "
            "two faces); repair the mesh first (e.g. in MeshLab)"
        )
    used = np.zeros(mesh.V, dtype=bool)
    used[f.ravel()] = True
    if not used.all():
        if repair:
            report.append(f"removed {int((~used).sum())} unreferenced vertices")
            mesh = compact(mesh, used)
        # Unreferenced vertices are harmless otherwise; they are kept when not repairing.
    return mesh, report


def compact(mesh: Mesh, keep: np.ndarray) -> Mesh:
    """Drop vertices where ``keep`` is false; faces must not reference them."""
    new_index = np.cumsum(keep) - 1
    faces = new_index[mesh.faces]
    return Mesh(
        mesh.positions[keep],
        faces,
        {k: v[keep] for k, v in mesh.attrs.items()},
        dict(mesh.rules),
    )
