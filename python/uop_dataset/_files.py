"""Reading the JSON files that sit beside the shards."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Tuple

from .errors import ManifestError


def read_json(path: "os.PathLike[str] | str", file_name: str) -> Tuple[Path, Any]:
    """The file (``path``, or ``path/file_name`` for a directory) and its parsed JSON; a missing
    or unparsable file raises :class:`ManifestError` naming it."""
    p = Path(path)
    if p.is_dir():
        p = p / file_name
    try:
        return p, json.loads(p.read_text(encoding="utf-8"))
    except OSError as e:
        raise ManifestError(p, e.strerror or str(e)) from e
    except ValueError as e:
        raise ManifestError(p, f"not JSON: {e}") from e
