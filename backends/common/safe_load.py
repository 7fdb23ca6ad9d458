"""Loading the files a run may be handed (checkpoint states, replay segments, demonstrations,
study caches) so that they cannot run code.

``torch.load`` unpickles, and a pickle may call any function on load (an object whose
``__reduce__`` returns ``os.system``). A checkpoint's manifest does not help: its sha256 says that
a file is the one the manifest lists, not who wrote both. :func:`load` therefore reads every such
file with ``torch.load(weights_only=True)``: tensors, containers, numbers, strings, the tensordict
classes that tensordict registers itself (replay segments hold TensorDicts), and
:data:`SAFE_GLOBALS`, the few plain non-tensor types the project's own files hold. A file that
holds any other type is refused with :class:`UnsafeFileError`, naming the file and the type.

:func:`refuse_pickled_files` does the same for a torchrl whole-buffer dump directory (torchrl
unpickles its ``*.pkl`` / ``*.pickle`` files with plain ``pickle``): such a file that imports or
calls anything (read from its opcodes, without running it) is refused before torchrl opens the
directory.
"""

from __future__ import annotations

import pathlib
import pickle
import re

import numpy as np
import tensordict  # noqa: F401 - registers its classes as safe globals of torch.load
import torch

_reconstruct = np._core.multiarray._reconstruct if hasattr(np, "_core") else np.core.multiarray._reconstruct


def _numpy_arrays() -> list:
    """What an ndarray of a plain numeric or bool dtype needs (NumPy's RNG state holds a uint32
    array; demonstration files may hold numpy arrays): never object arrays."""
    out = [_reconstruct, (_reconstruct, "numpy.core.multiarray._reconstruct"), np.ndarray, np.dtype]
    dtypes = getattr(np, "dtypes", None)  # NumPy >= 1.25 pickles the dtype's class too
    if dtypes is not None:
        for name in ("BoolDType", "Int8DType", "Int16DType", "Int32DType", "Int64DType", "UInt8DType",
                     "UInt16DType", "UInt32DType", "UInt64DType", "Float16DType", "Float32DType", "Float64DType"):
            if hasattr(dtypes, name):
                out.append(getattr(dtypes, name))
    return out


def _priority_trees() -> list:
    """torchrl's prioritized-sampler trees (in the sampler state of a PER run's checkpoint)."""
    from .torchrl_private import priority_tree_types

    return priority_tree_types()


#: the non-tensor types the project's files may hold besides torch's and tensordict's defaults
SAFE_GLOBALS = _numpy_arrays() + _priority_trees()


class UnsafeFileError(ValueError):
    """A file holds a type that no file of this project holds; it was not loaded.

    Attributes: ``path`` (the file) and ``types`` (the disallowed globals it references, by
    ``module.name``)."""

    def __init__(self, path, types: list[str], what: str = "file"):
        self.path, self.types = pathlib.Path(path), list(types)
        super().__init__(
            f"{what} {self.path} holds {', '.join(self.types)}, which no file of this project holds: refused "
            "to load it (unpickling it could run code). It was not written by this project (or was altered "
            "since); use a file from a source you trust")


def _allowed_names() -> set[str]:
    names = set()
    for g in SAFE_GLOBALS:
        if isinstance(g, tuple):
            names.add(g[1])
        else:
            names.add(f"{g.__module__}.{g.__qualname__}")
    return names


def _disallowed_globals(path, message: str) -> list[str]:
    """The globals the file references that are not allowed: read from the pickle without running
    it (torch's scanner), else from torch's error message; ``[]`` if neither names one."""
    try:
        found = torch.serialization.get_unsafe_globals_in_checkpoint(str(path))
    except Exception:  # noqa: BLE001 - not a zip checkpoint, or unreadable: fall back on the message
        found = []
    allowed = _allowed_names()
    types = [g for g in found if g not in allowed]
    if not types:
        types = re.findall(r"GLOBAL ([\w.]+)", message) + re.findall(r"but got <class '([\w.]+)'>", message)
    return list(dict.fromkeys(types))


def load(path, map_location="cpu", what: str = "file"):
    """``torch.load(path, weights_only=True)`` with :data:`SAFE_GLOBALS` allowed. Raises
    :class:`UnsafeFileError` (naming ``what``, the file and the type) when the file references
    any other type; other errors (a missing, truncated or corrupted file) are torch's own."""
    try:
        with torch.serialization.safe_globals(SAFE_GLOBALS):
            return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as e:
        types = _disallowed_globals(path, str(e))
        if types:
            raise UnsafeFileError(path, types, what) from None
        raise


#: pickle opcodes that import or call something (what a plain-data pickle never holds)
_OBJECT_OPCODES = frozenset({"GLOBAL", "STACK_GLOBAL", "INST", "OBJ", "REDUCE", "NEWOBJ", "NEWOBJ_EX", "BUILD",
                             "EXT1", "EXT2", "EXT4", "PERSID", "BINPERSID"})


def pickled_globals(path) -> list[str]:
    """What the pickle file ``path`` would import or call, read from its opcodes without running
    it: ``[]`` for a plain-data pickle (dicts, lists, tuples, strings, numbers, None, bools)."""
    import pickletools

    found, strings = [], []
    try:
        with open(path, "rb") as f:
            for op, arg, _ in pickletools.genops(f):
                if op.name in ("SHORT_BINUNICODE", "BINUNICODE", "BINUNICODE8", "UNICODE", "STRING",
                               "BINSTRING", "SHORT_BINSTRING"):
                    strings.append(str(arg))
                elif op.name == "GLOBAL":
                    found.append(str(arg).replace(" ", "."))
                elif op.name == "STACK_GLOBAL":
                    found.append(".".join(strings[-2:]) if len(strings) >= 2 else "a global")
                elif op.name in _OBJECT_OPCODES:
                    found.append(f"a {op.name} instruction")
    except Exception as e:  # noqa: BLE001 - a pickle that cannot even be scanned is not plain data
        return [f"unreadable pickle data ({type(e).__name__}: {e})"]
    return list(dict.fromkeys(found))


def refuse_pickled_files(directory, what: str = "buffer dump") -> None:
    """Raise :class:`UnsafeFileError` if ``directory`` holds a ``*.pkl`` or ``*.pickle`` file (what
    torchrl and tensordict load with plain ``pickle``) that is not plain data
    (:func:`pickled_globals`): torchrl's own ``prefetch.pkl`` of a buffer without prefetching
    is a plain dict and passes."""
    directory = pathlib.Path(directory)
    if not directory.is_dir():
        return
    for p in sorted(directory.rglob("*")):
        if p.is_file() and p.suffix in (".pkl", ".pickle"):
            found = pickled_globals(p)
            if found:
                raise UnsafeFileError(p, found, what)
