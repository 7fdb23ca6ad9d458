"""The README: its example of wrapping a torchrl replay buffer runs as written, its set-up commands
come first, and every file it links to exists."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

#: the two set-up commands: the main job and the tests
MAIN_JOB = 'bash .ci/install_render_libs.sh && pip install -e ".[envs,bench]" && python benchmarks/main_job.py'
TESTS = 'bash .ci/install_render_libs.sh && pip install -e ".[envs,bench,dev]" && python -m pytest -n 2'


def test_readme_replay_buffer_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    example = next(b for b in blocks if "RewardSmoothing(" in b)
    assert len(example.strip().splitlines()) <= 12
    scope: dict = {}
    exec(compile(example, str(README), "exec"), scope)
    rb, smoothing = scope["rb"], scope["smoothing"]
    stored = rb[:]
    # every collected step is in the buffer once its smoothed reward is final
    assert len(rb) + smoothing.pending_steps == 10_000
    assert ("next", "reward_raw") in stored.keys(include_nested=True)
    assert not (stored["next", "reward"] == stored["next", "reward_raw"]).all()


def test_readme_is_short_and_starts_with_the_set_up_commands():
    lines = README.read_text().splitlines()
    assert len(lines) <= 150
    first = lines[:40]
    assert MAIN_JOB in first and TESTS in first


def test_readme_and_docs_links_exist():
    pages = [README, *sorted((ROOT / "docs").glob("*.md"))]
    assert len(pages) >= 6
    for page in pages:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" in target:
                continue
            assert (page.parent / target).exists(), f"{page.relative_to(ROOT)} links to a missing {target}"
