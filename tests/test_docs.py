"""Docs that run: every ```python block of README.md and docs/*.md executes.

One namespace per file, blocks in file order (so a later block may use an earlier one's
names), in a temporary working directory. Output and fragments are written as ```text; a
```text block right after a ```python block (at most one line such as "prints:" between)
is the output it prints, compared as a doctest would (``...`` matches anything, runs of
whitespace are equal). The docs may name only files a user's clone has.
"""

from __future__ import annotations

import contextlib
import doctest
import io
import re
from pathlib import Path

import matplotlib
import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
WRITTEN = {"report.md", "report.json", "ratnn.log"}  # what `ratnn reproduce` writes
SOURCES = ("certify", "torch_ratnn", "examples", "docs", "bench", "tests")
FENCE = re.compile(r"^```(\w*)\n(.*?)^```[ \t]*\n?", re.S | re.M)
# file names the docs mention: Markdown links and bare names of repository files
LINK = re.compile(r"\]\(([^)#\s]+)")
NAMED = re.compile(r"\b((?:[\w.-]+/)*[\w-]+\.(?:md|py|ipynb|toml|json|csv))\b")


def python_blocks(path: Path) -> list[tuple[int, str, str | None]]:
    """(line number, code, expected output or None) of each ```python block of ``path``."""
    text = path.read_text()
    fences = list(FENCE.finditer(text))
    out = []
    for m, nxt in zip(fences, [*fences[1:], None], strict=True):
        if m.group(1) != "python":
            continue
        gap = text[m.end(): nxt.start()].strip() if nxt is not None else "-\n-"
        shows = nxt is not None and nxt.group(1) == "text" and "\n" not in gap
        out.append((text[: m.start()].count("\n") + 2, m.group(2),
                    nxt.group(2) if shows else None))
    return out


def test_the_docs_have_code() -> None:
    counts = {p.name: len(python_blocks(p)) for p in DOCS}
    assert counts["README.md"] >= 1 and sum(counts.values()) >= 5, counts


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_python_blocks_run(path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    matplotlib.use("Agg")
    monkeypatch.chdir(tmp_path)
    scope: dict = {"__name__": f"docs_{path.stem}"}
    checker = doctest.OutputChecker()
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    for line, code, expected in python_blocks(path):
        printed = io.StringIO()
        with contextlib.redirect_stdout(printed):
            # pad so that a traceback shows the block's line in the Markdown file
            exec(compile("\n" * (line - 1) + code, str(path), "exec"), scope)
        if expected is not None:
            assert checker.check_output(expected, printed.getvalue(), flags), (
                f"{path.name}, block at line {line} printed\n{printed.getvalue()}\n"
                f"but the docs show\n{expected}")


@pytest.mark.parametrize("path", [*DOCS, ROOT / "Makefile"], ids=lambda p: p.name)
def test_docs_name_only_files_a_user_has(path: Path) -> None:
    text = path.read_text()
    missing = []
    for name in set(LINK.findall(text)) | set(NAMED.findall(text)):
        if name.startswith(("http:", "https:", "mailto:", "out/")) or name in WRITTEN \
                or Path(name).stem.isupper():  # what runs write; placeholders (FILE.py)
            continue
        candidates = [path.parent / name, ROOT / name]
        if "/" not in name:  # a bare name: anywhere in the repository's sources
            candidates += [f for d in SOURCES for f in (ROOT / d).glob(f"**/{name}")]
        if not any(c.exists() for c in candidates):
            missing.append(name)
    assert not missing, f"{path.name} names files a user's clone lacks: {sorted(missing)}"


API_NAME = re.compile(r"`((?:certify|torch_ratnn)(?:\.\w+)+)")


def resolve(dotted: str) -> object:
    """The object a dotted name means: the longest importable module, then attributes."""
    import importlib

    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        for attr in parts[k:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(dotted)


@pytest.mark.parametrize("name", ["index.md", "api.md"])
def test_every_name_the_reference_gives_exists(name: str) -> None:
    missing = []
    for line in (ROOT / "docs" / name).read_text().splitlines():
        if "planned" in line:  # a row for what is not in this version yet
            continue
        for dotted in API_NAME.findall(line):
            try:
                resolve(dotted)
            except (ImportError, AttributeError):
                missing.append(dotted)
    assert not missing, f"docs/{name} names what does not exist: {missing}"


def test_api_reference_lists_every_public_name() -> None:
    import certify
    import certify.sos
    import torch_ratnn

    text = (ROOT / "docs" / "api.md").read_text()
    public = {f"torch_ratnn.{n}" for n in torch_ratnn.__all__}
    public |= {f"certify.{n}" for n in certify.__all__}
    public |= {f"certify.sos.{n}" for n in certify.sos.__all__}
    public |= {f"certify.errors.{n}" for n in dir(certify.errors)
               if isinstance(getattr(certify.errors, n), type)
               and issubclass(getattr(certify.errors, n), Exception | Warning)}
    assert not sorted(n for n in public if f"`{n}`" not in text and f"`{n}," not in text)


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_fences_stand_alone(path: Path) -> None:
    # "```python" opens a block, a bare "```" closes one; text after a fence is lost
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if line.startswith("```"):
            assert re.fullmatch(r"```\w*[ \t]*", line), f"{path.name}:{n}: {line!r}"


def test_index_lists_each_page_once() -> None:
    pages = re.findall(r"^- \[[\w.]+\]\(([\w.]+\.md)\)", (ROOT / "docs" / "index.md").read_text(),
                       re.M)
    assert pages and len(pages) == len(set(pages)), pages
