"""Checkpoints that hold data only: arrays and JSON text in an ``.npz``, read without pickle.

A results folder may come from someone else; loading it must never run code. So a learner's
state is a dict of arrays (``state()`` / ``restore(state)``), random generators are stored as
their JSON state, and ``load`` opens files with ``allow_pickle=False``.
"""

from __future__ import annotations

import json
import math
import pathlib
import zipfile

import numpy as np

from snn_arm import files


class DamagedFile(ValueError):
    """A result or checkpoint file cannot be read, or does not fit the spec."""


def generator_state(rng: np.random.Generator) -> np.ndarray:
    """A numpy Generator's state as a 0-d string array (JSON)."""
    return np.array(json.dumps(rng.bit_generator.state))


def set_generator_state(rng: np.random.Generator, state: np.ndarray) -> None:
    rng.bit_generator.state = json.loads(str(state))


def random_state(random: np.random.RandomState) -> dict[str, np.ndarray]:
    """A legacy RandomState (dm_control tasks' ``random``) as arrays."""
    name, keys, pos, has_gauss, gauss = random.get_state()
    return {"keys": keys, "pos": np.array(pos), "has_gauss": np.array(has_gauss), "gauss": np.array(gauss)}


def set_random_state(random: np.random.RandomState, state: dict[str, np.ndarray]) -> None:
    random.set_state(("MT19937", state["keys"], int(state["pos"]), int(state["has_gauss"]), float(state["gauss"])))


def flatten(tree: dict, prefix: str = "") -> dict[str, np.ndarray]:
    """{"a": {"b": x}} -> {"a/b": x}: nested dicts of arrays as one flat npz namespace."""
    flat = {}
    for key, value in tree.items():
        if not isinstance(key, str) or not key or "/" in key:
            raise ValueError(f"{prefix}{key!r}: a checkpoint's keys are non-empty strings without '/'")
        if isinstance(value, dict):
            flat.update(flatten(value, f"{prefix}{key}/"))
            continue
        try:
            array = np.asarray(value)
        except ValueError as error:  # a ragged list
            raise ValueError(f"{prefix}{key}: not an array ({error})") from None
        if array.dtype.hasobject:  # np.savez would pickle it
            raise ValueError(f"{prefix}{key}: {type(value).__name__!r} is not data; a checkpoint holds arrays, "
                             "numbers, strings and nested dicts or lists of them")
        flat[f"{prefix}{key}"] = array
    return flat


def unflatten(flat: dict[str, np.ndarray]) -> dict:
    tree: dict = {}
    for key, value in flat.items():
        *parents, leaf = key.split("/")
        node = tree
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return tree


def save(path: pathlib.Path, tree: dict) -> None:
    files.atomic_write(path, lambda f: np.savez(f, **flatten(tree)))


# The most a file is read into memory when no spec says less (``results.max_file_bytes`` does).
MAX_BYTES = 2**30


def _declared_bytes(archive: zipfile.ZipFile) -> int:
    """What the arrays of an npz take once loaded, from their npy headers alone: a few compressed
    megabytes may declare gigabytes (of zeros), a bare header any shape."""
    total = 0
    for name in archive.namelist():
        if not name.endswith(".npy"):
            raise ValueError(f"{name} is not an array")  # np.load would read it whole, as bytes
        with archive.open(name) as member:
            version = np.lib.format.read_magic(member)
            if version not in ((1, 0), (2, 0)):
                raise ValueError(f"{name} is in npy format {version}, not 1.0 or 2.0")
            read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
                np.lib.format.read_array_header_2_0
            shape, _, dtype = read_header(member)
        total += math.prod(shape) * max(dtype.itemsize, 1)  # elements of zero bytes still cost time
    return total


def load(path: pathlib.Path, max_bytes: int = MAX_BYTES) -> dict:
    """The nested dict of arrays in an npz, once the file and the arrays its headers declare fit in
    ``max_bytes``; DamagedFile naming the file otherwise, and when it cannot be read as data (a FIFO or
    a device, a truncated file, one that holds pickled objects)."""
    try:
        with files.open_regular(path, max_bytes) as f:
            z = np.load(f, allow_pickle=False)
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise ValueError("a lone .npy array, not an .npz archive")
            with z:
                declared = _declared_bytes(z.zip)
                if declared > max_bytes:
                    raise ValueError(f"its arrays declare {declared / 2**20:.3g} MiB, more than the "
                                     f"{max_bytes / 2**20:.3g} MiB such a file holds")
                return unflatten({k: z[k] for k in z.files})
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as error:
        why = str(error) if type(error) is ValueError else f"{type(error).__name__}: {error}"
        raise DamagedFile(f"{path} is not a readable data file ({why})") from None
