"""A section of BENCHMARKS.md that a tool other than `rt-target bench` writes (runs across
hosts, the rate headroom, studies on a cluster), between its own two markers; the bench
keeps such sections as they are when it rewrites the rest (rt_target/apps/bench/cli.py)."""

from __future__ import annotations

from pathlib import Path


def write_section(path: Path, begin: str, end: str, section: str) -> None:
    """Put `section` (which starts with `begin` and ends with `end`) in place of the old one,
    else before "## Notes", else at the end."""
    text = path.read_text() if path.exists() else ""
    if begin in text and end in text:
        head, rest = text.split(begin, 1)
        text = head + section + rest.split(end, 1)[1]
    elif "## Notes" in text:
        head, rest = text.split("## Notes", 1)
        text = head + section + "\n\n## Notes" + rest
    else:
        text = text + "\n" + section + "\n"
    path.write_text(text)
