"""A lean reader of gmsh 2.2 ASCII meshes (the format the mesh step writes), with numpy only.

meshio reads the same files, but importing it costs about 0.2 s (its command line pulls in
``rich``) and its ASCII parser goes line by line; every tree, homogenize and perfuse job reads
a mesh. Files in any other format or version (gmsh 4, binary) return None and are left to meshio.

    points, blocks = read_gmsh22(path)   # (n, 3) float, {"tetra": (m, 4) int64 node indices, ...}
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

#: gmsh element type -> (meshio cell type, nodes per element) for the linear simplices
ELEMENTS = {15: ("vertex", 1), 1: ("line", 2), 2: ("triangle", 3), 4: ("tetra", 4)}


def _section(data: bytes, name: bytes) -> bytes | None:
    start = data.find(b"$" + name)
    if start < 0:
        return None
    end = data.find(b"$End" + name, start)
    if end < 0:
        raise ValueError(f"section ${name.decode()} is not closed")
    return data[data.index(b"\n", start) + 1:end]


def read_gmsh22(path: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray]] | None:
    """Points and linear simplex blocks (element order kept within each type) of a gmsh 2.2 ASCII
    file, or None if the file is not one or holds other element types. ValueError if it is broken."""
    data = Path(path).read_bytes()
    fmt = _section(data, b"MeshFormat")
    if fmt is None or not data.lstrip().startswith(b"$MeshFormat"):
        return None
    version, file_type = fmt.split()[:2]
    if not version.startswith(b"2.") or file_type != b"0":
        return None
    nodes, elements = _section(data, b"Nodes"), _section(data, b"Elements")
    if nodes is None or elements is None:
        raise ValueError("no $Nodes or $Elements section")
    n_nodes, _, rest = nodes.partition(b"\n")
    n = int(n_nodes)
    table = np.fromstring(rest, dtype=float, sep=" ")          # noqa: NPY201 (text mode is not deprecated)
    if table.size != 4 * n:
        raise ValueError(f"$Nodes announces {n} nodes but holds {table.size / 4:g}")
    table = table.reshape(n, 4)
    ids = table[:, 0].astype(np.int64)
    n_elements, _, rest = elements.partition(b"\n")
    m = int(n_elements)
    tokens = np.fromstring(rest, dtype=np.int64, sep=" ")      # noqa: NPY201
    blocks: dict[str, list[np.ndarray]] = {}
    pos, seen = 0, 0
    while seen < m:
        if pos + 3 > tokens.size:
            raise ValueError(f"$Elements announces {m} elements but holds {seen}")
        etype, ntags = int(tokens[pos + 1]), int(tokens[pos + 2])
        if etype not in ELEMENTS:
            return None
        name, k = ELEMENTS[etype]
        length = 3 + ntags + k
        # a run of records of the same type and tag count: each one starts `length` after the last
        starts = np.arange(pos, tokens.size - length + 1, length)[: m - seen]
        same = (tokens[starts + 1] == etype) & (tokens[starts + 2] == ntags)
        run = int(np.argmin(same)) if not same.all() else len(starts)
        if run == 0:
            raise ValueError(f"element record {seen + 1} is truncated")
        records = tokens[pos:pos + run * length].reshape(run, length)
        blocks.setdefault(name, []).append(records[:, 3 + ntags:])
        pos += run * length
        seen += run
    if pos != tokens.size:
        raise ValueError(f"$Elements holds more than the {m} elements it announces")
    if np.array_equal(ids, np.arange(1, n + 1)):
        index = None
    else:
        if len(np.unique(ids)) != n:
            raise ValueError("duplicate node ids")
        index = np.full(ids.max() + 1, -1, np.int64)
        index[ids] = np.arange(n)
    out = {}
    for name, parts in blocks.items():
        conn = np.concatenate(parts)
        if index is None:
            conn = conn - 1
            bad = (conn < 0) | (conn >= n)
        else:
            inside = (conn >= 0) & (conn < len(index))
            conn = np.where(inside, index[np.clip(conn, 0, len(index) - 1)], -1)
            bad = conn < 0
        if bad.any():
            raise ValueError(f"{name} elements refer to node ids that are not in $Nodes")
        out[name] = conn
    return np.ascontiguousarray(table[:, 1:]), out
