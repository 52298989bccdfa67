"""The report's "Changes since the baseline" section (``harness report --baseline DIR``)."""

from __future__ import annotations

from pathlib import Path


def changes_section(baseline, out_dir):
    """The :class:`~harness.report.Section` of :func:`harness.diff.diff` from the report in ``baseline``
    to the one being written in ``out_dir`` (its summary.json and CSVs already there)."""
    from harness import diff
    from harness.report import Section

    result = diff.diff(diff.load(baseline), diff.load(out_dir))
    return Section(f"Changes since the baseline ({Path(baseline)})", result.markdown())
