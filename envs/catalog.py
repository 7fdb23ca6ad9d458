"""What the environment registry knows without importing torch or any environment package.

The families and how a name selects one, the paper's per-family EMA coefficient, the list of
registered names (read from ``names.json`` beside this file, which
:func:`dreamsmooth.envs.registry.write_names_file` writes from the family modules' ``names()``),
and the suggestions an unknown name gets. Standard library only: ``benchmarks/run.py`` loads this
file by its path to check a config's names before anything imports torch.
"""

from __future__ import annotations

import ast
import difflib
import hashlib
import json
import pathlib

#: names that select a family by themselves
EXACT = {
    "hand": "hand",
    "hand-pixel": "hand",
    "robodesk": "robodesk",
    "robodesk-pixel": "robodesk",
    "crafter": "crafter",
    "earthmoving": "earthmoving",
    "spike": "spike",
    "spike-pixel": "spike",
}
#: name prefixes that select a family (any task of the suite / game / benchmark)
PREFIX = {
    "dmc-": "dmc",
    "atari-": "atari",
    "metaworld-": "metaworld",
}
#: the family modules (``envs/<family>.py``), in the order :func:`names` lists them
FAMILIES = ("hand", "robodesk", "crafter", "dmc", "atari", "metaworld", "earthmoving", "spike")
#: how each family's names look, for error messages
FAMILY_PATTERNS = {
    "hand": "hand, hand-pixel",
    "robodesk": "robodesk, robodesk-pixel",
    "crafter": "crafter",
    "dmc": "dmc-<domain>-<task>[-pixel]",
    "atari": "atari-<game>",
    "metaworld": "metaworld-<task>[-pixel]",
    "earthmoving": "earthmoving",
    "spike": "spike, spike-pixel",
}
#: the paper's Table 1 EMA coefficient where it is not the kernel's default 0.33 (Earthmoving, DMC)
PAPER_EMA_ALPHA = {"hand": 0.3, "robodesk": 0.3, "crafter": 0.3, "atari": 0.3}

NAMES_FILE = pathlib.Path(__file__).with_name("names.json")


def family_of(name: str) -> str | None:
    """The family that environment ``name`` belongs to, or ``None`` for a name no family takes."""
    if name in EXACT:
        return EXACT[name]
    for prefix, fam in PREFIX.items():
        if name.startswith(prefix) and len(name) > len(prefix):
            return fam
    return None


def families_text() -> str:
    """Every family's names, as one line: ``hand, hand-pixel, ..., dmc-<domain>-<task>[-pixel], ...``."""
    return ", ".join(FAMILY_PATTERNS[f] for f in FAMILIES)


def paper_smoothing(name: str, kernel: str, kernel_parameters: dict[str, dict]) -> dict[str, object]:
    """The paper's smoothing parameters (Table 1, the Crafter appendix) for ``kernel`` on env
    ``name``: ``kernel_parameters[kernel]`` (:data:`dreamsmooth.kernels.KERNEL_PARAMETERS`, passed
    in because this module imports nothing of the package), with EMA's ``alpha`` 0.3 on Hand,
    RoboDesk, Crafter and Atari. A ``ValueError`` names the allowed kernels; an EMA on a name no
    family takes raises ``KeyError(name)``."""
    if kernel not in kernel_parameters or kernel == "custom":
        allowed = ", ".join(k for k in kernel_parameters if k != "custom")
        raise ValueError(f"kernel: the paper has no settings for {kernel!r}; allowed values: {allowed}")
    params = dict(kernel_parameters[kernel])
    if kernel == "ema":
        fam = family_of(name)
        if fam is None:
            raise KeyError(name)
        params["alpha"] = PAPER_EMA_ALPHA.get(fam, params["alpha"])
    return params


# ---------------------------------------------------------------------------- the names file

def _names_source(path: pathlib.Path) -> str:
    """What ``names()`` of the family module at ``path`` depends on: the module-level statements
    (assignments, functions, imports) that define ``names`` and, transitively, the names it reads,
    as ``ast.dump`` text (comments, formatting and the rest of the module do not count)."""
    tree = ast.parse(path.read_text())
    defines: dict[str, list[ast.stmt]] = {}
    for stmt in tree.body:
        if isinstance(stmt, (ast.FunctionDef, ast.ClassDef)):
            bound = [stmt.name]
        elif isinstance(stmt, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            targets = stmt.targets if isinstance(stmt, ast.Assign) else [stmt.target]
            bound = [n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)]
        elif isinstance(stmt, (ast.Import, ast.ImportFrom)):
            bound = [(a.asname or a.name).split(".")[0] for a in stmt.names]
        else:
            continue
        for name in bound:
            defines.setdefault(name, []).append(stmt)
    seen, todo, used = set(), ["names"], []
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        for stmt in defines.get(name, []):
            if stmt not in used:
                used.append(stmt)
                todo += [n.id for n in ast.walk(stmt) if isinstance(n, ast.Name)]
    return "\n".join(ast.dump(stmt) for stmt in sorted(used, key=lambda st: st.lineno))


def sources_digest(folder: str | pathlib.Path | None = None) -> str:
    """SHA-256 of what the family modules' ``names()`` in ``folder`` (default: this file's folder)
    depend on (:func:`_names_source`). ``names.json`` records it, so that a change to a name list
    makes the file stale, and a change elsewhere in a family module does not."""
    folder = pathlib.Path(folder) if folder is not None else NAMES_FILE.parent
    digest = hashlib.sha256()
    for fam in FAMILIES:
        path = folder / f"{fam}.py"
        digest.update(fam.encode() + b"\0")
        try:
            digest.update(_names_source(path).encode())
        except (OSError, SyntaxError, ValueError):
            digest.update(b"<unreadable>")
        digest.update(b"\0")
    return digest.hexdigest()


def listed_names(path: str | pathlib.Path = NAMES_FILE) -> list[str] | None:
    """The registered names from ``path`` (``{"digest": ..., "names": [...]}``), or ``None``
    when the file is missing, unreadable, or stale (its digest is not :func:`sources_digest` of the
    family modules beside it): then only :func:`dreamsmooth.envs.names` knows them."""
    path = pathlib.Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("digest") != sources_digest(path.parent):
        return None
    names = data.get("names")
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        return None
    return names


def names_file_text(names: list[str], folder: str | pathlib.Path | None = None) -> str:
    """The content of ``names.json`` for ``names`` and the family modules in ``folder``."""
    return json.dumps({"digest": sources_digest(folder), "names": list(names)}, indent=1) + "\n"


# ---------------------------------------------------------------------------- suggestions

def edit_distance(a: str, b: str) -> int:
    """Levenshtein distance: the fewest single-character insertions, deletions and substitutions
    that turn ``a`` into ``b``."""
    if len(a) < len(b):
        a, b = b, a
    previous = list(range(len(b) + 1))
    for i, ca in enumerate(a, 1):
        current = [i]
        for j, cb in enumerate(b, 1):
            current.append(min(previous[j] + 1, current[j - 1] + 1, previous[j - 1] + (ca != cb)))
        previous = current
    return previous[-1]


def _strip_prefix(name: str) -> str:
    for prefix in PREFIX:
        if name.startswith(prefix):
            return name[len(prefix):]
    return name


def closest(name: str, options, n: int = 4) -> list[str]:
    """The ``n`` options nearest to ``name``: those that contain ``name`` first, then by edit
    distance, ties by :class:`difflib.SequenceMatcher` similarity, then alphabetically. A name
    without a family prefix is also compared with each option's name without its prefix
    (``cartpole-swingup`` is 0 from ``dmc-cartpole-swingup``)."""
    bare = family_of(name) is None

    def key(option: str):
        targets = {option, _strip_prefix(option)} if bare else {option}
        distance = min(edit_distance(name, t) for t in targets)
        similarity = max(difflib.SequenceMatcher(None, name, t).ratio() for t in targets)
        return (not (name and any(name in t for t in targets)), distance, -similarity, option)

    return sorted(options, key=key)[:n]


def guess_family(name: str) -> str | None:
    """The family an unknown ``name`` was probably meant for: the one its prefix selects
    (``dmc-cartpol-swingup``: dmc), or the exact-name family it starts with (``hand-pixle``: hand)."""
    fam = family_of(name)
    if fam is not None:
        return fam
    for exact, fam in EXACT.items():
        if name.startswith(exact + "-") or name.startswith(exact + "_"):
            return fam
    return None


def family_label(fam: str) -> str:
    """How a message names family ``fam``'s members: ``dmc-* tasks``, ``atari-* games``, ``hand envs``."""
    prefix = next((p for p, f in PREFIX.items() if f == fam), None)
    if prefix is None:
        return f"{fam} envs"
    return f"{prefix}* {'games' if fam == 'atari' else 'tasks'}"


def closest_text(name: str, known, n: int = 4) -> str:
    """The closest registered names to an unknown environment ``name``: within its family
    (:func:`guess_family`) when it has one, e.g. ``closest dmc-* tasks: dmc-cartpole-swingup, ...``,
    otherwise among all of ``known`` (``closest: ...``)."""
    known = list(known)
    fam = guess_family(name)
    members = [k for k in known if family_of(k) == fam] if fam is not None else []
    if members:
        return f"closest {family_label(fam)}: {', '.join(closest(name, members, n))}"
    return f"closest: {', '.join(closest(name, known, n))}"


def suggestion(name: str, known, n: int = 4) -> str:
    """The hint for an unknown environment ``name`` among the registered names ``known``: its
    family's closest members (:func:`closest_text`), or, for a name no family takes, the closest
    names of all families and the list of families (``closest: ...; families: hand, hand-pixel,
    ..., dmc-<domain>-<task>[-pixel], ...``)."""
    text = closest_text(name, known, n)
    return text if text.startswith("closest ") else f"{text}; families: {families_text()}"


def unknown_message(name: str, known, n: int = 4) -> str:
    """The error for a name no family takes: ``unknown environment 'x'; allowed values: <the
    families>; closest: ...``."""
    return f"unknown environment {name!r}; allowed values: {families_text()}; {closest_text(name, known, n)}"
