"""Seeded generators of bad input files for the command-line fuzz test (tests/test_fuzz_cli.py).

Each generator takes a numpy ``Generator`` and a valid document (a scene, suite or sweep as plain
data) and returns the bytes of a file that is usually wrong: a value of the wrong type, out of its
range, NaN or infinite, a key deleted or unknown, a section replaced by a scalar, a name that would
become a path outside the output folder, or the file's bytes truncated, flipped or not UTF-8 at all.
The fuzz test only asserts how the command line answers (a clean run, or one line and exit 2).
"""

from __future__ import annotations

import copy
import math

import numpy as np
import tomli_w

#: values that are wrong for nearly every key (type, range, finiteness, path tricks)
BAD_VALUES = (-1, -1.0e9, 1.0e12, math.nan, math.inf, -math.inf, "", "..", "../../x", "/etc/passwd", "x" * 300,
              True, [], [[]], {}, {"k": 1}, 2**64, 0, -0.0, "nan", "1e3", [math.nan], [1, "a"], "\u00e9\u4e2d")


def leaves(doc: object, prefix: tuple = ()) -> list[tuple]:
    """Every path to a value in a nested dict/list document (tables, arrays and scalars)."""
    out = [prefix] if prefix else []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += leaves(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += leaves(v, (*prefix, i))
    return out


def _set(doc, path: tuple, value) -> None:
    for k in path[:-1]:
        doc = doc[k]
    doc[path[-1]] = value


def _delete(doc, path: tuple) -> None:
    for k in path[:-1]:
        doc = doc[k]
    del doc[path[-1]]


def _pick(rng: np.random.Generator, seq):
    return seq[int(rng.integers(len(seq)))]


def mutate_doc(rng: np.random.Generator, doc: dict, extra_values: tuple = ()) -> dict:
    """One to three structural mutations of ``doc`` (a deep copy)."""
    doc = copy.deepcopy(doc)
    for _ in range(int(rng.integers(1, 4))):
        paths = leaves(doc)
        op = int(rng.integers(5))
        if not paths or op == 0:
            doc[_pick(rng, ("bogus", "scene", "suite", "sweep", "vary", "mix"))] = _pick(rng, BAD_VALUES)
            continue
        path = _pick(rng, paths)
        if op == 1:
            _delete(doc, path)
        elif op == 2 and isinstance(path[-1], str):
            parent = doc
            for k in path[:-1]:
                parent = parent[k]
            parent[path[-1] + "_typo"] = parent.pop(path[-1])
        else:
            _set(doc, path, _pick(rng, BAD_VALUES + tuple(extra_values)))
    return doc


def to_toml(doc: dict) -> bytes | None:
    """The TOML bytes of ``doc``, or None where TOML cannot hold it (mixed arrays of tables and values)."""
    try:
        return tomli_w.dumps(doc).encode("utf-8")
    except (TypeError, ValueError):
        return None


def mutate_bytes(rng: np.random.Generator, data: bytes) -> bytes:
    """The file damaged at byte level: truncated, a byte flipped, binary garbage, not UTF-8, empty."""
    op = int(rng.integers(6))
    if op == 0:
        return data[: int(rng.integers(len(data)))]
    if op == 1:
        b = bytearray(data)
        i = int(rng.integers(len(b)))
        b[i] ^= 1 << int(rng.integers(8))
        return bytes(b)
    if op == 2:
        return rng.integers(0, 256, int(rng.integers(1, 400)), dtype=np.uint8).tobytes()
    if op == 3:
        i = int(rng.integers(len(data)))
        return data[:i] + b"\xff\xfe\x80" + data[i:]
    if op == 4:
        return data.decode("utf-8", errors="replace").encode("utf-16")
    return b""


def bad_file(rng: np.random.Generator, doc: dict, extra_values: tuple = ()) -> bytes:
    """A bad file for ``doc``: a structural mutation (3 in 4) or a byte-level one."""
    if rng.random() < 0.75:
        for _ in range(10):
            data = to_toml(mutate_doc(rng, doc, extra_values))
            if data is not None:
                return data
    return mutate_bytes(rng, to_toml(doc))
