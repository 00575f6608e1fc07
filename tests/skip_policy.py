"""No silent skips: a test that skips for a reason the allow-list does not name fails instead.

The allow-list (``skip_allowlist.txt`` beside this file) holds one pattern of a skip reason a line
(``fnmatch``: ``*`` matches anything), each under a comment that says why that skip is genuinely optional.
Any other skip (a missing package, committed data gone, a build that cannot be used) is a failure of that
test, with the reason it gave; a whole module's skip (at collection) stays a skip, so that the rest of the
run goes on, and fails the run at its end, listed in the summary. Always on, not only under CI=1:
``make test`` is what CI runs, so a developer meets the same verdict as CI does.

The root ``conftest.py`` loads this plugin; ``python -m pytest -p skip_policy`` loads it anywhere else.
"""

from __future__ import annotations

import fnmatch
from pathlib import Path

import pytest

ALLOWLIST = Path(__file__).resolve().with_name("skip_allowlist.txt")


def allowed_reasons(path: Path = ALLOWLIST) -> list[str]:
    """The allow-list's patterns: its lines without comments and blank lines."""
    lines = (line.strip() for line in path.read_text().splitlines())
    return [line for line in lines if line and not line.startswith("#")]


def skip_reason(report) -> str:
    """The reason a skipped report gives (pytest keeps it as ``(path, line, "Skipped: reason")``)."""
    reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
    return reason.removeprefix("Skipped: ")


def refusal(reason: str) -> str:
    return (f"skipped for a reason {ALLOWLIST.name} does not name: {reason!r} (make it run, or add the reason "
            f"to {ALLOWLIST} with why the test is optional)")


class SkipPolicy:
    """Fails each test that skips for a reason no pattern matches, and the run where a module did."""

    def __init__(self, patterns: list[str]):
        self.patterns = patterns
        self.modules: list[tuple[str, str]] = []        # (node id, reason) of the refused module skips

    def unlisted(self, report) -> str | None:
        """The reason of a skip that no pattern matches (None for any other report)."""
        if report.skipped and not any(fnmatch.fnmatchcase(reason := skip_reason(report), pattern)
                                      for pattern in self.patterns):
            return reason
        return None

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_makereport(self, item, call):
        report = (yield).get_result()
        if (reason := self.unlisted(report)) is not None:
            report.outcome, report.longrepr = "failed", refusal(reason)

    def pytest_collectreport(self, report):
        if (reason := self.unlisted(report)) is not None:
            self.modules.append((report.nodeid, reason))

    @pytest.hookimpl(trylast=True)
    def pytest_sessionfinish(self, session):
        if self.modules and session.exitstatus == pytest.ExitCode.OK:
            session.exitstatus = pytest.ExitCode.TESTS_FAILED

    def pytest_terminal_summary(self, terminalreporter):
        if self.modules:
            terminalreporter.section("modules skipped for an unlisted reason (the run fails)", red=True)
            for nodeid, reason in self.modules:
                terminalreporter.line(f"{nodeid}: {refusal(reason)}")


def pytest_configure(config):
    config.pluginmanager.register(SkipPolicy(allowed_reasons()), "skip_policy_checker")
