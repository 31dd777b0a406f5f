"""A generic, vectorized PLY reader and writer (ASCII, binary little and big endian).

:func:`read_ply` returns every element as a dict of columns: a scalar property is an (N,)
array of its stored dtype, a list property a :class:`PlyList` (counts and flat values).
Binary elements whose list lengths are all equal (triangle meshes) are parsed in one
``np.frombuffer``; other layouts (mixed polygons, several lists per row) are parsed without
a per-row Python loop: every byte offset's "next row" offset is computed at once and the row
starts are found by pointer jumping (``log2(K)`` gathers). ASCII bodies are one token stream
and go through the same code with "one token" as the unit. That search runs over windows of
:data:`ROW_SEARCH_WINDOW` offsets, so its memory does not grow with the file.

Truncated files, unknown types and malformed headers raise :class:`FormatError` naming the
file and the element or header line.
"""

from __future__ import annotations

import io
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..atomic import write_bytes_atomic
from ..errors import FormatError, InputError

#: PLY type name -> numpy type code (without byte order)
PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
_NAMES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort"}
_NAMES.update({"i4": "int", "u4": "uint", "f4": "float", "f8": "double"})
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-.]*$")


@dataclass
class PlyList:
    """A list property: row i holds ``values[offsets[i] : offsets[i] + counts[i]]``."""

    counts: np.ndarray  # (N,) int64
    values: np.ndarray  # (sum(counts),)

    @property
    def offsets(self) -> np.ndarray:
        return np.cumsum(self.counts) - self.counts

    def uniform(self) -> np.ndarray | None:
        """(N, k) when every row has the same length k, else None."""
        if len(self.counts) == 0:
            return self.values.reshape(0, 0)
        k = int(self.counts[0])
        if (self.counts == k).all():
            return self.values.reshape(-1, k)
        return None


@dataclass
class _Prop:
    name: str
    code: str  # numpy type code of a scalar, or of the list items
    count_code: str | None = None  # numpy type code of a list's length; None = scalar


@dataclass
class _Element:
    name: str
    count: int
    props: list[_Prop]


# -- header -------------------------------------------------------------------------------
def _parse_header(data: bytes, path: Path) -> tuple[str, list[_Element], int, list[str]]:
    if not data.startswith(b"ply"):
        raise FormatError(f"{path}: not a PLY file (does not start with 'ply')")
    m = re.search(rb"end_header[ \t]*\r?\n", data)
    if m is None:
        raise FormatError(f"{path}: PLY header has no 'end_header' line (truncated or corrupt)")
    try:
        lines = data[: m.start()].decode("ascii").splitlines()
    except UnicodeDecodeError as e:
        raise FormatError(f"{path}: PLY header is not ASCII text") from e
    fmt, elements, comments = None, [], []
    for n, raw in enumerate(lines[1:], start=2):
        tok = raw.split()
        if not tok or tok[0] in ("obj_info",):
            continue
        where = f"{path}: header line {n} ({raw.strip()!r})"
        if tok[0] == "comment":
            comments.append(raw.strip()[8:])
        elif tok[0] == "format":
            if len(tok) < 2 or tok[1] not in _FORMATS:
                raise FormatError(f"{where}: format must be one of {', '.join(_FORMATS)}")
            fmt = tok[1]
        elif tok[0] == "element":
            if len(tok) != 3 or not tok[2].isdigit():
                raise FormatError(f"{where}: expected 'element NAME COUNT'")
            elements.append(_Element(tok[1], int(tok[2]), []))
        elif tok[0] == "property":
            if not elements:
                raise FormatError(f"{where}: property before any element")
            if len(tok) == 3 and tok[1] in PLY_TYPES:
                elements[-1].props.append(_Prop(tok[2], PLY_TYPES[tok[1]]))
            elif len(tok) == 5 and tok[1] == "list" and {tok[2], tok[3]} <= set(PLY_TYPES):
                if PLY_TYPES[tok[2]][0] == "f":
                    raise FormatError(f"{where}: list length type must be an integer type")
                elements[-1].props.append(_Prop(tok[4], PLY_TYPES[tok[3]], PLY_TYPES[tok[2]]))
            else:
                raise FormatError(
                    f"{where}: expected 'property TYPE NAME' or 'property list TYPE TYPE NAME' "
                    f"with TYPE one of {', '.join(sorted(set(PLY_TYPES)))}"
                )
        else:
            raise FormatError(f"{where}: unknown header keyword {tok[0]!r}")
    if fmt is None:
        raise FormatError(f"{path}: PLY header has no 'format' line")
    return fmt, elements, m.end(), comments


# -- body ---------------------------------------------------------------------------------
class _Stream:
    """Values at arbitrary positions of a binary buffer (unit: byte) or token array (unit:
    token)."""

    def __init__(self, data: np.ndarray, endian: str | None):
        self.data = data  # (L,) uint8 bytes or float64 tokens
        self.endian = endian
        self.length = len(data)

    def size(self, code: str) -> int:
        return 1 if self.endian is None else int(code[1])

    def read(self, pos: np.ndarray, code: str) -> np.ndarray:
        """(len(pos),) values of type ``code`` stored at offsets ``pos``."""
        if self.endian is None:
            return self.data[pos]
        n = int(code[1])
        out = np.empty(len(pos), dtype=self.endian + code)
        raw = out.view(np.uint8).reshape(len(pos), n)
        step = ROW_SEARCH_WINDOW  # gather byte by byte in blocks: bounded temporaries
        for a in range(0, len(pos), step):
            p = pos[a : a + step]
            raw[a : a + len(p)] = self.data[p[:, None] + np.arange(n)]
        return out


def _row_ends(st: _Stream, start: np.ndarray, props: list[_Prop]) -> np.ndarray:
    """End offset of a row starting at each ``start`` (> length where the row cannot fit)."""
    cur = start.astype(np.int64)
    bad = np.zeros(len(cur), dtype=bool)
    for p in props:
        if p.count_code is None:
            cur = cur + st.size(p.code)
            continue
        csize = st.size(p.count_code)
        ok = ~bad & (cur + csize <= st.length)
        c = np.zeros(len(cur), dtype=np.int64)
        c[ok] = st.read(cur[ok], p.count_code)
        bad |= ~ok | (c < 0)
        cur = cur + csize + np.maximum(c, 0) * st.size(p.code)
    return np.where(bad, st.length + 1, cur)


#: Offsets searched at once by the general-layout row search: its memory is a few times
#: this many int64 values, whatever the file size.
ROW_SEARCH_WINDOW = 1 << 20


def _row_starts(st: _Stream, offset: int, n: int, props: list[_Prop], where: str) -> np.ndarray:
    """Offsets of rows 0..n (n + 1 values, the last one the element's end).

    The body is searched one window of :data:`ROW_SEARCH_WINDOW` offsets at a time, each
    window starting at a row start: the end of a row starting at every offset of the window
    is computed at once, and :func:`_chain` follows the rows until one ends beyond the
    window, where the next window starts.
    """
    starts, got, a = [], 0, offset
    while got < n:
        w = min(ROW_SEARCH_WINDOW, st.length - a)
        if w <= 0:
            raise FormatError(f"{where}: truncated or corrupt (rows do not fit in the file)")
        ends = _row_ends(st, np.arange(a, a + w, dtype=np.int64), props)  # (w,) int64
        rows = _chain(ends - a, n - got)  # (R,) int64 row starts relative to a
        starts.append(rows + a)
        got += len(rows)
        a = int(ends[rows[-1]])
        if a > st.length:
            raise FormatError(f"{where}: truncated or corrupt (rows do not fit in the file)")
    starts.append(np.array([a], dtype=np.int64))
    return np.concatenate(starts)


def _chain(rel_end: np.ndarray, limit: int) -> np.ndarray:
    """Row starts 0 -> rel_end[0] -> ... inside a window of ``len(rel_end)`` offsets.

    Stops after ``limit`` rows or at the first row that ends at or beyond the window (that
    row is included). The chain is followed K rows at a time (``nxt`` composed K times by
    log2(K) doublings); the K - 1 rows between anchors are filled in K vectorized steps.
    """
    w = len(rel_end)
    sink = w  # "outside the window"; maps to itself
    nxt = np.empty(w + 1, dtype=np.int32)
    nxt[:w] = np.minimum(rel_end, sink)
    nxt[w] = sink
    k_log = 6 if min(limit, w) >= 4096 else 0
    jump = nxt
    for _ in range(k_log):
        jump = jump[jump]
    k = 1 << k_log
    anchors, p = [], 0
    while p != sink and len(anchors) * k < limit:  # rows / 64 scalar steps
        anchors.append(p)
        p = int(jump[p])
    pos = np.empty((len(anchors), k), dtype=np.int64)
    cur = np.array(anchors, dtype=np.int64)
    for r in range(k):
        pos[:, r] = cur
        cur = nxt[cur]
    pos = pos.ravel()
    return pos[pos != sink][:limit]


def _fixed_layout(st: _Stream, offset: int, props: list[_Prop]) -> list[int] | None:
    """The list lengths of the first row, assuming every row is like it."""
    cur, lens = offset, []
    for p in props:
        if p.count_code is not None:
            if cur + st.size(p.count_code) > st.length:
                return None
            c = int(st.read(np.array([cur]), p.count_code)[0])
            if c < 0:
                return None
            lens.append(c)
            cur += st.size(p.count_code) + c * st.size(p.code)
        else:
            cur += st.size(p.code)
    return lens


def _read_element(st: _Stream, offset: int, el: _Element, where: str) -> tuple[dict, int]:
    n = el.count
    lens = _fixed_layout(st, offset, el.props) if n else [0] * len(el.props)
    out: dict = {}
    if lens is not None:
        # Fast path: every row like the first one (always true without list properties).
        k, cols = 0, []
        for p in el.props:
            if p.count_code is not None:
                cols += [(p, True, lens[k]), (p, False, lens[k])]
                k += 1
            else:
                cols.append((p, False, None))
        widths = [
            st.size(p.count_code if is_cnt else p.code) * (1 if m is None or is_cnt else m)
            for p, is_cnt, m in cols
        ]
        row = sum(widths)
        if offset + n * row <= st.length:
            ok, starts = True, np.cumsum([0] + widths[:-1])
            base = offset + row * np.arange(n, dtype=np.int64)
            for (p, is_cnt, m), s in zip(cols, starts):
                if st.endian is not None and not is_cnt:
                    dt = np.dtype(st.endian + p.code)
                    if m is not None:
                        dt = np.dtype((dt, (m,)))
                    rec = np.dtype(
                        {"names": ["v"], "formats": [dt], "offsets": [s], "itemsize": row}
                    )
                    vals = np.frombuffer(st.data, rec, n, offset)["v"].astype(p.code)
                else:
                    code = p.count_code if is_cnt else p.code
                    size = st.size(code)
                    pos = base[:, None] + s + size * np.arange(1 if m is None or is_cnt else m)
                    vals = st.read(pos.ravel(), code).reshape(n, pos.shape[1])
                    vals = vals[:, 0] if m is None or is_cnt else vals
                if is_cnt:
                    if not (vals.reshape(n) == m).all():
                        ok = False
                        break
                elif m is not None:
                    vals = vals.reshape(n, m)
                    out[p.name] = PlyList(np.full(n, m, dtype=np.int64), vals.ravel())
                else:
                    out[p.name] = vals.reshape(n)
            if ok:
                return _check_ints(out, el, where), offset + n * row
    # General layout: find every row start, then read each property for all rows at once.
    pos = _row_starts(st, offset, n, el.props, where)
    cur = pos[:-1].copy()
    for p in el.props:
        if p.count_code is None:
            out[p.name] = st.read(cur, p.code)
            cur += st.size(p.code)
            continue
        c = st.read(cur, p.count_code).astype(np.int64)
        cur += st.size(p.count_code)
        first = np.cumsum(c) - c
        size = st.size(p.code)
        item = np.arange(c.sum(), dtype=np.int64) * size  # item j of row i: cur_i + (j - first_i)
        item += np.repeat(cur - first * size, c)
        out[p.name] = PlyList(c, st.read(item, p.code))
        cur += c * st.size(p.code)
    return _check_ints(out, el, where), int(pos[-1])


def _check_ints(out: dict, el: _Element, where: str) -> dict:
    """ASCII tokens arrive as float64: check integer-typed ones, cast all to their type."""
    for p in el.props:
        col = out[p.name]
        vals = col.values if isinstance(col, PlyList) else col
        if p.code[0] in "iu" and vals.dtype.kind == "f":
            if len(vals) and not (np.isfinite(vals).all() and (vals == np.round(vals)).all()):
                raise FormatError(f"{where}: property {p.name!r} must hold integers")
        vals = vals.astype(p.code, copy=False)
        if isinstance(col, PlyList):
            col.values = vals
        else:
            out[p.name] = vals
    return out


def read_ply(path: str | os.PathLike) -> tuple[dict[str, dict], list[str]]:
    """Read every element of a PLY file.

    Returns:
        (elements, comments): ``elements[name][prop]`` is an (N,) array for a scalar
        property and a :class:`PlyList` for a list property; element order is kept.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "file not found", str(path))
    data = path.read_bytes()
    fmt, elements, start, comments = _parse_header(data, path)
    endian = _FORMATS[fmt]
    if endian is None:
        try:
            tokens = np.array(data[start:].split(), dtype=np.float64)
        except ValueError as e:
            raise FormatError(f"{path}: non-numeric value in the ASCII PLY body ({e})") from e
        st = _Stream(tokens, None)
        offset = 0
    else:
        st = _Stream(np.frombuffer(data, dtype=np.uint8), endian)
        offset = start
    out: dict[str, dict] = {}
    for el in elements:
        where = f"{path}: element {el.name!r} ({el.count} rows)"
        out[el.name], offset = _read_element(st, offset, el, where)
    return out, comments


# -- writing ------------------------------------------------------------------------------
def write_ply(
    path: str | os.PathLike,
    elements: dict[str, dict[str, np.ndarray]],
    binary: bool = True,
    comments: tuple[str, ...] = (),
) -> None:
    """Write a PLY file atomically.

    Args:
        path: output file.
        elements: element name -> {property name: column}; a 1-D column is a scalar property
            of its dtype (uint8, int32, float32, float64, ...), a 2-D (N, k) column a list
            property with uchar lengths (e.g. ``vertex_indices``).
        binary: binary little endian (default) or ASCII.
    """
    head = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0"]
    head += [f"comment {c}" for c in comments]
    bodies = []
    for ename, cols in elements.items():
        n = {len(v) for v in cols.values()}
        if len(n) > 1:
            raise InputError(f"{path}: element {ename!r}: columns have different lengths {n}")
        n = n.pop() if n else 0
        head.append(f"element {ename} {n}")
        fields, fmts, arrays = [], [], []
        for name, col in cols.items():
            col = np.asarray(col)
            if not _NAME_RE.match(name):
                raise InputError(f"{path}: invalid PLY property name {name!r}")
            code = col.dtype.str[1:]
            if code not in _NAMES:
                raise InputError(f"{path}: property {name!r} has unsupported dtype {col.dtype}")
            if col.ndim == 2:
                head.append(f"property list uchar {_NAMES[code]} {name}")
                fields += [(name + "__n", "u1"), (name, "<" + code, (col.shape[1],))]
                arrays += [np.full(n, col.shape[1], dtype=np.uint8), col]
                fmts += ["%d"] + [_fmt(code)] * col.shape[1]
            else:
                head.append(f"property {_NAMES[code]} {name}")
                fields.append((name, "<" + code))
                arrays.append(col)
                fmts.append(_fmt(code))
        rec = np.empty(n, dtype=fields)
        for (fname, *_), arr in zip(fields, arrays):
            rec[fname] = arr
        if binary:
            bodies.append(rec.tobytes())
        elif n:
            flat = np.column_stack([np.asarray(a).reshape(n, -1) for a in arrays])
            buf = io.StringIO()
            np.savetxt(buf, flat, fmt=fmts)
            bodies.append(buf.getvalue().encode())
    head.append("end_header")
    write_bytes_atomic(path, ("\n".join(head) + "\n").encode() + b"".join(bodies))


def _fmt(code: str) -> str:
    return {"f4": "%.9g", "f8": "%.17g"}.get(code, "%d")
