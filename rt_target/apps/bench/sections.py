"""A section of BENCHMARKS.md that a tool other than `rt-target bench` writes (runs across
hosts, the rate headroom, studies on a cluster), between its own two markers; the bench
keeps such sections as they are when it rewrites the rest (rt_target/apps/bench/cli.py)."""

from __future__ import annotations

from pathlib import Path


def place(text: str, begin: str, end: str, section: str) -> str:
    """`text` with `section` (which starts with `begin` and ends with `end`) in place of the
    old one, else before "## Notes", else at the end."""
    if begin in text and end in text:
        head, rest = text.split(begin, 1)
        return head + section + rest.split(end, 1)[1]
    if "## Notes" in text:
        head, rest = text.split("## Notes", 1)
        return head + section + "\n\n## Notes" + rest
    return text + "\n" + section + "\n"


def write_section(path: Path, begin: str, end: str, section: str) -> None:
    path.write_text(place(path.read_text() if path.exists() else "", begin, end, section))
