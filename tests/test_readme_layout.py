"""README's layout section matches the tree: every module of `unitraj_awta/` and `data_prep/` is named in
it, and every ``name.py`` it names exists (so a split, a rename or a removal has to update it)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("unitraj_awta", "data_prep")
#: where the layout's other ``name.py`` live (train.py and evaluate.py at the root)
OTHER_DIRS = ("studies", "benchmarks", "tests")


def layout_section() -> str:
    """The text of README's ``## Layout`` section, up to the next ``## `` heading."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    start = text.index("\n## Layout\n")
    end = text.find("\n## ", start + 1)
    return text[start:end if end >= 0 else None]


def modules() -> list[Path]:
    """Every module file of the two packages; a package's ``__init__.py`` stands for the package folder."""
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def test_every_module_is_named_in_the_layout():
    section = layout_section()
    missing = []
    for path in modules():
        name = path.parent.name + "/" if path.name == "__init__.py" else path.name
        if not re.search(rf"(?<![\w.]){re.escape(name)}", section):
            missing.append(str(path.relative_to(ROOT)))
    assert not missing, f"README's layout section does not name: {missing}"


def test_every_file_the_layout_names_exists():
    names = set(re.findall(r"(?<![\w.])(\w+\.py)\b", layout_section()))
    present = {p.name for p in ROOT.glob("*.py")}
    present |= {p.name for d in (*PACKAGES, *OTHER_DIRS) for p in (ROOT / d).rglob("*.py")}
    assert names, "the layout section names no module"
    assert names <= present, f"README's layout section names files that do not exist: {sorted(names - present)}"
