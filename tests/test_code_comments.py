"""Code says why, not when: no issue numbers, numbered work periods or "this release" in the sources.

The history of the project is CHANGELOG.md's (and the issue tracker's); a comment that names the work
period it was written in means nothing to the next reader. Scanned: every Python, C and header file
under src/, tests/ and benchmarks/.
"""

from __future__ import annotations

import re
from pathlib import Path

from support import REPO

# Built from pieces so that this file does not match itself.
WHEN = re.compile("|".join((
    r"\b[Ii]ssues? #?\d+\b", r"\b[Ii]ssue[- ]\d+", r"\b[Ss]ession \d+\b", r"\b[Tt]his " + "release\\b",
    r"\b[Ww]ork " + r"period \d+",
)))
SUFFIXES = {".py", ".c", ".h"}


def test_no_source_names_the_work_period_it_was_written_in():
    found = []
    for folder in ("src", "tests", "benchmarks"):
        for path in sorted((REPO / folder).rglob("*")):
            if path.suffix not in SUFFIXES or "build" in path.parts or path == Path(__file__):
                continue
            for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
                if WHEN.search(line):
                    found.append(f"{path.relative_to(REPO)}:{number}: {line.strip()}")
    assert not found, "history belongs in CHANGELOG.md:\n" + "\n".join(found)


def test_the_pattern_finds_what_it_is_for():
    for text in ("(issue 16)", "issue-17 target", "up to session 8", "before th" + "is release", "Issue 4's run"):
        assert WHEN.search(text), text
    for text in ("session 0x01020304", "the driver's session", "no issue here", "sessions of their own"):
        assert not WHEN.search(text), text
