"""A reader for the ASCII PLY files `uop dataset export` writes (dataset/src/ply.rs)."""

from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

_TYPES = {"float": np.float32, "uchar": np.uint8, "int": np.int32, "uint": np.uint32}


def read_ply(path: Path) -> Tuple[Dict[str, np.ndarray], List[str]]:
    """Vertex properties by name (in their declared types) and the header comments."""
    lines = path.read_text().splitlines()
    assert lines[0] == "ply" and lines[1] == "format ascii 1.0", path
    comments, props, n, i = [], [], None, 2
    while lines[i] != "end_header":
        words = lines[i].split()
        if words[0] == "comment":
            comments.append(lines[i][len("comment "):])
        elif words[0] == "element":
            assert words[1] == "vertex", lines[i]
            n = int(words[2])
        elif words[0] == "property":
            props.append((words[2], _TYPES[words[1]]))
        i += 1
    rows = [line.split() for line in lines[i + 1:i + 1 + n]]
    assert len(rows) == n, f"{path}: {len(rows)} of {n} vertices"
    cols = list(zip(*rows)) if rows else [()] * len(props)
    # Each value is parsed from its text straight into its type: Rust prints the shortest text
    # that reads back as the same float32, so equality below is exact.
    return {name: np.array(c, dtype=t) for (name, t), c in zip(props, cols)}, comments
