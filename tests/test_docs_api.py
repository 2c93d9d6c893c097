"""docs/api.md (and any ``>>>`` examples of docs/getting-started.md) run as written, as doctests.

The examples under a heading marked "(slow test)" compile larger programs (a sweep, a tuning
run, the linear analysis); the default test leaves them out, ``pytest -m slow`` runs the whole
page.
"""

import doctest
import re
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parent.parent / "docs"
SLOW_HEADING = "(slow test)"
FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def slow_lines(text: str) -> set[int]:
    """0-based line numbers that lie in a section whose heading says "(slow test)"."""
    out, slow = set(), False
    for i, line in enumerate(text.splitlines()):
        if re.match(r"#+ ", line):
            slow = SLOW_HEADING in line
        if slow:
            out.add(i)
    return out


def run_page(name: str, include_slow: bool, tmp_path, monkeypatch) -> doctest.TestResults:
    path = DOCS / name
    text = path.read_text()
    test = doctest.DocTestParser().get_doctest(text, {}, name, str(path), 0)
    if not include_slow:
        skip = slow_lines(text)
        test.examples = [ex for ex in test.examples if ex.lineno not in skip]
    monkeypatch.chdir(tmp_path)  # anything an example writes stays out of the checkout
    runner = doctest.DocTestRunner(optionflags=FLAGS)
    runner.run(test)
    return runner.summarize(verbose=False)


def examples(name: str) -> int:
    path = DOCS / name
    return len(doctest.DocTestParser().get_examples(path.read_text())) if path.is_file() else 0


def test_api_page_default(tmp_path, monkeypatch):
    assert examples("api.md") > 40  # the page is there and is made of examples
    res = run_page("api.md", False, tmp_path, monkeypatch)
    assert res.failed == 0, f"{res.failed} of {res.attempted} examples of docs/api.md failed (output above)"


@pytest.mark.slow
def test_api_page_whole(tmp_path, monkeypatch):
    res = run_page("api.md", True, tmp_path, monkeypatch)
    assert res.failed == 0, f"{res.failed} of {res.attempted} examples of docs/api.md failed (output above)"


@pytest.mark.skipif(examples("getting-started.md") == 0, reason="docs/getting-started.md has no >>> examples")
def test_getting_started_examples(tmp_path, monkeypatch):
    res = run_page("getting-started.md", True, tmp_path, monkeypatch)
    assert res.failed == 0, f"{res.failed} of {res.attempted} examples of docs/getting-started.md failed"
