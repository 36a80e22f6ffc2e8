"""Inputs given twice: the same content under two names is found, reported and dropped.

Six copies of one image calibrate to fx 913 +- 36 px (the truth is ~533) without a word, because
each copy counts as an independent view and shrinks the error bars; the same camera given twice
to ``rig`` reports a 0.000 mm baseline. :func:`find_duplicates` compares files by content (a
BLAKE2b hash, computed only for files that share their size with another), so a copy, a hard or
symbolic link and the same path written twice are all found.

References
----------
.. [1] RFC 7693, "The BLAKE2 Cryptographic Hash and Message Authentication Code" (the hash of
   :func:`content_hash`, Python's ``hashlib.blake2b``).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Duplicate", "content_hash", "drop_duplicates", "find_duplicates"]


@dataclass(frozen=True)
class Duplicate:
    """One input whose content is that of an earlier input.

    Attributes
    ----------
    path : str
        The later input, as given.
    same_as : str
        The first input with the same content, as given.
    """

    path: str
    same_as: str

    def to_dict(self) -> dict[str, str]:
        """``{"input": path, "same_as": first}``."""
        return {"input": self.path, "same_as": self.same_as}

    def __str__(self) -> str:
        a, b = os.path.basename(self.path), os.path.basename(self.same_as)
        if a == b:  # the same name in two folders: the paths tell them apart
            a, b = self.path, self.same_as
        return f"{a} (same content as {b})"


def content_hash(path: str | os.PathLike[str], *, chunk: int = 1 << 22) -> str:
    """BLAKE2b-256 of a file's content, in hex."""
    h = hashlib.blake2b(digest_size=32)
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(chunk), b""):
            h.update(block)
    return h.hexdigest()


def _duplicate_indices(paths: Sequence[str | os.PathLike[str]]) -> dict[int, int]:
    """Index of each later copy -> index of the first input with its content."""
    sizes: dict[int, list[int]] = {}
    for i, p in enumerate(paths):
        try:
            st = os.stat(p)
        except OSError:
            continue
        if Path(p).is_file():
            sizes.setdefault(st.st_size, []).append(i)
    dups: dict[int, int] = {}
    for group in sizes.values():
        if len(group) < 2:
            continue
        first: dict[str, int] = {}
        for i in group:
            try:
                key = content_hash(paths[i])
            except OSError:
                continue
            if key in first:
                dups[i] = first[key]
            else:
                first[key] = i
    return dups


def find_duplicates(paths: Sequence[str | os.PathLike[str]]) -> list[Duplicate]:
    """The inputs whose content equals that of an earlier one, in input order.

    Files that cannot be read are left alone (their reader reports them); folders are ignored.
    """
    return [Duplicate(os.fspath(paths[i]), os.fspath(paths[j])) for i, j in sorted(_duplicate_indices(paths).items())]


def drop_duplicates(paths: Sequence[str | os.PathLike[str]]) -> tuple[list[str], list[Duplicate]]:
    """``(the inputs without their later copies, the copies dropped)``, order kept."""
    dups = _duplicate_indices(paths)
    kept = [os.fspath(p) for i, p in enumerate(paths) if i not in dups]
    return kept, [Duplicate(os.fspath(paths[i]), os.fspath(paths[j])) for i, j in sorted(dups.items())]
