"""Exceptions of the reader. Every error about a file names it first, as the Rust reader does,
so a message on its own tells which shard to look at."""

from __future__ import annotations

import os
from typing import Sequence


class UopDatasetError(Exception):
    """Base class of every error this package raises on purpose."""


class ShardError(UopDatasetError):
    """A shard file could not be read (whole). ``path`` is the file."""

    def __init__(self, path: "os.PathLike[str] | str", message: str):
        self.path = os.fspath(path)
        super().__init__(f"{self.path}: {message}")


class NotAShardError(ShardError):
    """The file is not an MCAP file, or not a UOP-Sim shard."""


class TruncatedShardError(ShardError):
    """The shard ends early (an interrupted write or copy). The whole objects before the cut were
    returned before this was raised; ``complete_objects`` says how many."""

    def __init__(
        self,
        path: "os.PathLike[str] | str",
        complete_objects: int,
        valid_bytes: int,
        file_bytes: int,
        detail: str = "",
    ):
        self.complete_objects = complete_objects
        self.valid_bytes = valid_bytes
        self.file_bytes = file_bytes
        self.detail = detail
        also = f"; also {detail}" if detail else ""
        super().__init__(
            path,
            f"truncated: {valid_bytes} of {file_bytes} bytes readable, "
            f"{complete_objects} complete records recovered{also}",
        )


class CorruptShardError(ShardError):
    """The shard has its full length but some bytes are wrong (a CRC mismatch, an undecodable
    message, an incomplete object). Every undamaged object was returned before this was raised."""

    def __init__(
        self,
        path: "os.PathLike[str] | str",
        complete_objects: int,
        offset: int,
        reason: str,
    ):
        self.complete_objects = complete_objects
        self.offset = offset
        self.reason = reason
        super().__init__(
            path,
            f"corrupt at byte {offset}: {reason} ({complete_objects} complete records recovered)",
        )


class ObjectNotFoundError(UopDatasetError, LookupError):
    """No object with that id in the shard or dataset."""

    def __init__(self, where: "os.PathLike[str] | str", object_id: str):
        self.path = os.fspath(where)
        self.object_id = object_id
        super().__init__(f"{self.path}: object {object_id} not found")

    def __str__(self) -> str:  # LookupError would quote the message
        return self.args[0]


class ManifestError(UopDatasetError):
    """``manifest.json`` or ``split.json`` is missing, unreadable or of an unknown format."""

    def __init__(self, path: "os.PathLike[str] | str", message: str):
        self.path = os.fspath(path)
        super().__init__(f"{self.path}: {message}")


class ChecksumError(ManifestError):
    """Shards on disk disagree with the manifest (missing, extra, other size or SHA-256).
    ``problems`` lists one line per disagreement, each naming its file."""

    def __init__(self, path: "os.PathLike[str] | str", problems: Sequence[str]):
        self.problems = list(problems)
        super().__init__(path, f"{len(self.problems)} shard(s) disagree with the manifest: "
                         + "; ".join(self.problems))

