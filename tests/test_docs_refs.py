"""Every `docs/<file>.md §N[.M]` reference in the code resolves to a numbered heading of that file.

The code cites the method document by section ("docs/method.md §2", "(docs/method.md §2, §6.9)"); a clone
must be able to follow each citation. A reference resolves when the file exists and has a Markdown heading
numbered N (and N.M when given), e.g. "## 2. What the official losses compute" or "### 6.9 Weight ...".
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CODE_DIRS = ("unitraj_awta", "data_prep", "conf", "benchmarks", "tests")
CODE_FILES = ("train.py", "evaluate.py")
CODE_SUFFIXES = (".py", ".yaml")
#: Markdown files that cite sections too (relative links inside docs/ resolve against docs/)
DOC_FILES = ("README.md", "BENCHMARKS.md")

SECTION = r"§\d+(?:\.\d+)*"
# a file name (or a Markdown link "[x.md](x.md)"), then sections separated by commas / "and":
# "docs/method.md §2, §6.9"
REF = re.compile(rf"(?P<file>(?:docs/)?[\w\-]+\.md)(?:\]\([^)]*\))?(?P<secs>(?:(?:\s*,\s*|\s+and\s+|\s+){SECTION})+)")
HEADING = re.compile(r"^#{1,6}\s+(\d+(?:\.\d+)*)\.?(?:\s|$)")
#: references to the notes that are not in the repository (their content lives in docs/method.md)
STALE = re.compile(r"SPEC §|DESIGN\.md")


def code_files() -> list[Path]:
    """The code to scan; this file is left out (its examples are references on purpose)."""
    out = [ROOT / f for f in CODE_FILES if (ROOT / f).is_file()]
    for d in CODE_DIRS:
        out += sorted(p for p in (ROOT / d).rglob("*") if p.suffix in CODE_SUFFIXES and p.is_file())
    return [p for p in out if p.resolve() != Path(__file__).resolve()]


def doc_files() -> list[Path]:
    return [ROOT / f for f in DOC_FILES if (ROOT / f).is_file()] + sorted((ROOT / "docs").rglob("*.md"))


def headings(path: Path) -> set[str]:
    """Section numbers of the Markdown headings of `path` ("2", "6.9", ...), outside code fences."""
    out, fenced = set(), False
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        m = None if fenced else HEADING.match(line)
        if m:
            out.add(m.group(1))
    return out


def references(text: str) -> list[tuple[str, str]]:
    """(file as written, section number) for every reference in `text`."""
    refs = []
    for m in REF.finditer(text):
        for sec in re.findall(SECTION, m.group("secs")):
            refs.append((m.group("file"), sec[1:]))
    return refs


def resolve(name: str, source: Path, root: Path) -> Path:
    """`docs/x.md` from the repository root; a bare `x.md` beside `source`, else in docs/."""
    if name.startswith("docs/"):
        return root / name
    beside = source.parent / name
    return beside if beside.is_file() else root / "docs" / name


def unresolved(paths: list[Path], root: Path = ROOT) -> list[str]:
    """One line per reference of `paths` (files under `root`) that does not resolve."""
    bad, cache = [], {}
    for path in paths:
        for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            for name, sec in references(line):
                target = resolve(name, path, root)
                where = f"{path.relative_to(root)}:{lineno}: {name} §{sec}"
                if not target.is_file():
                    bad.append(f"{where}: no file {target.relative_to(root)}")
                    continue
                if target not in cache:
                    cache[target] = headings(target)
                if sec not in cache[target]:
                    bad.append(f"{where}: {target.relative_to(root)} has no heading numbered {sec}")
    return bad


def test_reference_parser_and_checker_catch_bad_references(tmp_path):
    assert references("see docs/method.md §2, §6.9 and §7.") == [("docs/method.md", "2"), ("docs/method.md", "6.9"),
                                                                  ("docs/method.md", "7")]
    assert references("(docs/usage.md §1)") == [("docs/usage.md", "1")]
    assert references("docs/method.md has no section here") == []
    assert references("[usage.md](usage.md) §1 and §6") == [("usage.md", "1"), ("usage.md", "6")]
    doc = tmp_path / "docs" / "method.md"
    doc.parent.mkdir()
    doc.write_text("# Title\n## 1. One\n### 1.2 Sub\n```\n## 3. fenced, not a heading\n```\n", encoding="utf-8")
    assert headings(doc) == {"1", "1.2"}
    src = tmp_path / "code.py"
    src.write_text("# docs/method.md §1, §1.2\n# docs/method.md §1.3\n# docs/method.md §3\n# docs/nope.md §1\n",
                   encoding="utf-8")
    bad = unresolved([src], tmp_path)
    assert len(bad) == 3, bad
    assert "no heading numbered 1.3" in bad[0] and "no heading numbered 3" in bad[1] and "no file" in bad[2]


def test_docs_references_in_code_and_docs_resolve():
    bad = unresolved(code_files() + doc_files())
    assert not bad, "references that do not resolve:\n" + "\n".join(bad)


def test_no_reference_to_notes_outside_the_repository():
    stale = [f"{p.relative_to(ROOT)}:{i}: {line.strip()}"
             for p in code_files() + doc_files()
             for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1) if STALE.search(line)]
    assert not stale, ("the code cites notes that are not in the repository (SPEC §N -> docs/method.md §N, "
                       "DESIGN.md -> docs/method.md §4.3):\n" + "\n".join(stale))
