"""The README's layout section lists the package's modules as they are in the tree (a claim, checked)."""

from __future__ import annotations

import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]


def layout_block() -> list[str]:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Layout", 1)[1]
    block = re.search(r"```\n(.*?)```", section, flags=re.S)
    assert block, "README: the layout section has no code block"
    lines = block.group(1).splitlines()
    assert lines[0] == "granular_fem/", lines[0]
    return [line.split("#", 1)[0].rstrip() for line in lines[1:] if line.startswith("  ")]


def listed_modules() -> tuple[set[str], set[str]]:
    """The modules the block names (paths below granular_fem/), and the folders it names whole."""
    files: set[str] = set()
    whole: set[str] = set()
    folder = ""
    for line in layout_block():
        tokens = line.split()
        if not tokens:
            continue
        indent = len(line) - len(line.lstrip())
        if indent == 2:
            folder = tokens[0][:-1] if tokens[0].endswith("/") else ""
            names = tokens[1:] if folder else tokens
            if folder and not names:
                whole.add(folder)
        else:
            names = tokens
        prefix = f"{folder}/" if folder else ""
        files.update(prefix + name for name in names if name.endswith(".py"))
    return files, whole


def tree_modules() -> set[str]:
    package = ROOT / "granular_fem"
    return {
        path.relative_to(package).as_posix() for path in package.rglob("*.py") if path.name != "__init__.py"
    }


def test_layout_names_every_module_and_no_stale_one():
    files, whole = listed_modules()
    tree = tree_modules()
    covered = {m for m in tree if m in files or m.split("/", 1)[0] in whole}
    missing = sorted(tree - covered)
    stale = sorted(files - tree)
    assert not missing, f"README layout does not name: {missing}"
    assert not stale, f"README layout names modules that do not exist: {stale}"
