"""Project invariants: the README's Quick start is what CI runs, and shipped configs parse."""

import re

import pytest

import puj

from conftest import CONFIGS, ROOT


def quick_start_lines():
    text = (ROOT / "README.md").read_text()
    section = text.split("## Quick start", 1)[1]
    block = re.search(r"```(?:sh|bash)?\n(.*?)```", section, re.S).group(1)
    return [line for line in block.splitlines() if line.strip() and not line.startswith("#")]


def test_quick_start_has_two_lines_and_ci_runs_line_two():
    lines = quick_start_lines()
    assert len(lines) == 2
    assert lines[1] in (ROOT / ".ci" / "run").read_text()


@pytest.mark.parametrize(
    "path", sorted([*CONFIGS.glob("*.toml"), *CONFIGS.glob("arms/*.toml")]), ids=lambda p: p.name
)
def test_every_shipped_config_parses(path):
    c = puj.Config.load(path)
    assert c.segments >= 1
    puj.Arm(c)
    puj.PccArm(c)


def test_compiled_in_paper_arm_is_the_shipped_file():
    assert puj.Config.paper_arm() == puj.Config.load(CONFIGS / "paper_arm.toml")
