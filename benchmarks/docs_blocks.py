"""The generated blocks of the docs pages: a study writes its table between ``<!-- NAME -->`` and
``<!-- /NAME -->`` of a page, and everything outside the markers stays as written by hand.

    from docs_blocks import block_text, replace_block, replace_blocks

The benchmark scripts import this module by name: run as ``python benchmarks/SCRIPT.py``, Python
puts benchmarks/ on the path; a script loaded from elsewhere (the tests) adds it first.
"""
from __future__ import annotations

from pathlib import Path

__all__ = ["block_text", "replace_block", "replace_blocks"]


def markers(block: str) -> tuple[str, str]:
    return f"<!-- {block} -->", f"<!-- /{block} -->"


def block_text(page: Path, block: str) -> str | None:
    """What stands between the block's markers (without them), or None where the page or a
    marker is missing."""
    start, end = markers(block)
    if not page.is_file():
        return None
    content = page.read_text()
    if start not in content or end not in content:
        return None
    return content.split(start, 1)[1].split(end, 1)[0].lstrip("\n")


def replace_blocks(page: Path, blocks: dict[str, str]) -> list[str]:
    """Put each ``text`` between its block's markers in ``page``; returns the blocks written. A
    block whose markers are missing is left out, and a page with none of them is not rewritten."""
    if not page.is_file():
        return []
    content, written = page.read_text(), []
    for block, text in blocks.items():
        start, end = markers(block)
        if start not in content or end not in content:
            continue
        head, rest = content.split(start, 1)
        content = head + start + "\n" + text + end + rest.split(end, 1)[1]
        written.append(block)
    if written:
        page.write_text(content)
    return written


def replace_block(page: Path, block: str, text: str) -> bool:
    """``replace_blocks`` for one block: False where the page or the markers are missing."""
    return bool(replace_blocks(page, {block: text}))
