"""dreamsmooth.envs.catalog: the names file, edit distance and the suggestions of unknown names."""

import functools
import shutil

import pytest

from dreamsmooth import envs
from dreamsmooth.envs import UnknownEnvironmentError, catalog, make

REGENERATE = 'python -c "from dreamsmooth.envs import registry; registry.write_names_file()"'


def reference_distance(a: str, b: str) -> int:
    """Levenshtein distance by its recursive definition (memoised), independent of the DP table."""

    @functools.lru_cache(maxsize=None)
    def d(i: int, j: int) -> int:
        if i == 0 or j == 0:
            return i + j
        return min(d(i - 1, j) + 1, d(i, j - 1) + 1, d(i - 1, j - 1) + (a[i - 1] != b[j - 1]))

    return d(len(a), len(b))


def test_names_file_is_current():
    assert catalog.listed_names() == envs.names(), f"envs/names.json is stale: regenerate it with {REGENERATE}"


def test_names_file_goes_stale_when_a_family_module_changes(tmp_path):
    folder = catalog.NAMES_FILE.parent
    for fam in catalog.FAMILIES:
        shutil.copy(folder / f"{fam}.py", tmp_path / f"{fam}.py")
    (tmp_path / "names.json").write_text(catalog.names_file_text(["hand", "dmc-walker-walk"], tmp_path))
    assert catalog.listed_names(tmp_path / "names.json") == ["hand", "dmc-walker-walk"]
    with open(tmp_path / "dmc.py", "a") as f:  # a change that names() does not read
        f.write("\n# a comment\n\ndef helper():\n    return 1\n")
    assert catalog.listed_names(tmp_path / "names.json") == ["hand", "dmc-walker-walk"]
    with open(tmp_path / "dmc.py", "a") as f:  # one more task in a list that names() reads
        f.write("\nSPARSE_TASKS += ('walker-run_sparse',)\n")
    assert catalog.listed_names(tmp_path / "names.json") is None
    (tmp_path / "names.json").write_text("{not json")
    assert catalog.listed_names(tmp_path / "names.json") is None
    assert catalog.listed_names(tmp_path / "missing.json") is None


@pytest.mark.parametrize("a,b,expected", [("kitten", "sitting", 3), ("flaw", "lawn", 2), ("", "abc", 3),
                                          ("abc", "abc", 0), ("dmc-cartpol-swingup", "dmc-cartpole-swingup", 1),
                                          ("pong", "atari-pong", 6)])
def test_edit_distance_hand_computed(a, b, expected):
    assert catalog.edit_distance(a, b) == expected == catalog.edit_distance(b, a)


def test_edit_distance_matches_the_recursive_definition():
    words = ["", "a", "hand", "hand-pixel", "crafter", "cartpole", "dmc-walker-walk", "spike-pixel", "ab", "ba"]
    for a in words:
        for b in words:
            assert catalog.edit_distance(a, b) == reference_distance(a, b), (a, b)


# (unknown name, the first suggestion, the family label the message names)
IN_FAMILY = [
    ("dmc-cartpol-swingup", "dmc-cartpole-swingup", "dmc-* tasks"),
    ("dmc-walker-wlak", "dmc-walker-walk", "dmc-* tasks"),
    ("atari-pongg", "atari-pong", "atari-* games"),
    ("metaworld-reech", "metaworld-reach", "metaworld-* tasks"),
    ("hand-pixle", "hand-pixel", "hand envs"),
    ("robodesk-pixels", "robodesk-pixel", "robodesk envs"),
]


@pytest.mark.parametrize("name,first,label", IN_FAMILY, ids=[c[0] for c in IN_FAMILY])
def test_suggestions_rank_within_the_family_and_name_it(name, first, label):
    text = catalog.suggestion(name, envs.names())
    assert text.startswith(f"closest {label}: {first}, "), text
    family = catalog.guess_family(name)
    listed = text.split(": ", 1)[1].split(", ")
    assert all(catalog.family_of(n) == family for n in listed), listed
    assert "families:" not in text


# a name without a family: the closest of all names first, then the list of families
BARE = [("pong", "atari-pong"), ("cartpole-swingup", "dmc-cartpole-swingup"), ("crafer", "crafter"),
        ("dcm-walker-walk", "dmc-walker-walk"), ("spkie", "spike")]


@pytest.mark.parametrize("name,first", BARE, ids=[c[0] for c in BARE])
def test_suggestions_without_a_family_list_the_families(name, first):
    text = catalog.suggestion(name, envs.names())
    assert text.startswith(f"closest: {first}, "), text
    assert text.endswith("families: hand, hand-pixel, robodesk, robodesk-pixel, crafter, dmc-<domain>-<task>[-pixel], "
                         "atari-<game>, metaworld-<task>[-pixel], earthmoving, spike, spike-pixel"), text


def test_closest_is_nearest_by_edit_distance():
    """No name contains ``nonexistent``: the ranking is the edit distance to a name or to the
    name without its family prefix (the user may have left the prefix out)."""

    def distance(name):
        bare = name.split("-", 1)[1] if name.split("-", 1)[0] in ("dmc", "atari", "metaworld") else name
        return min(reference_distance("nonexistent", name), reference_distance("nonexistent", bare))

    names = envs.names()
    got = catalog.closest("nonexistent", names, n=4)
    assert [distance(n) for n in got] == sorted(distance(n) for n in names)[:4]


def test_make_errors_suggest_the_closest_names():
    with pytest.raises(UnknownEnvironmentError) as err:
        make("nonexistent")
    text = str(err.value)
    assert text.startswith("unknown environment 'nonexistent'; allowed values: hand, hand-pixel, ")
    assert "; closest: " in text and "dreamsmooth[envs]" in text
    with pytest.raises(UnknownEnvironmentError) as err:  # a family prefix, a task the suite lacks
        make("dmc-cartpol-swingup")
    assert "closest dmc-* tasks: dmc-cartpole-swingup, " in str(err.value)


def test_paper_smoothing_of_an_unknown_name_suggests():
    with pytest.raises(UnknownEnvironmentError, match="closest hand envs: hand-pixel"):
        envs.paper_smoothing("hand-pixle", "ema")
    assert envs.paper_smoothing("hand", "ema") == {"alpha": 0.3}
    assert envs.paper_smoothing("dmc-walker-walk", "ema") == {"alpha": 0.33}
