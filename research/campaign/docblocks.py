"""Generated blocks inside hand-written markdown pages: the text between a begin and an end marker
line is a command's output (a results table), the rest of the page is prose."""

from __future__ import annotations

import sys
from pathlib import Path

from seqrl.config import ConfigError
from seqrl.utils.io import atomic_write_text


def _markers(text: str, begin: str, end: str, where: str) -> None:
    if begin not in text or end not in text:
        raise ConfigError(f"{where}: no generated block (the lines '{begin}' and '{end}')")


def replace_block(text: str, block: str, begin: str, end: str, where: str) -> str:
    """``text`` with what lies between ``begin`` and ``end`` replaced by ``block`` (which ends in a newline)."""
    _markers(text, begin, end, where)
    head, rest = text.split(begin, 1)
    return head + begin + "\n" + block + end + rest.split(end, 1)[1]


def current_block(text: str, begin: str, end: str, where: str) -> str:
    """What lies between ``begin`` and ``end`` in ``text`` (``replace_block``'s ``block``)."""
    _markers(text, begin, end, where)
    return text.split(begin, 1)[1].split(end, 1)[0].removeprefix("\n")


def write_or_check(doc: Path, block: str, begin: str, end: str, check: bool, command: str) -> int:
    """Put ``block`` into ``doc``'s generated block (exit status 0), or with ``check`` only say
    whether it is there already: 0, or 1 with a line naming the ``command`` that refreshes it."""
    text = doc.read_text()
    new = replace_block(text, block, begin, end, str(doc))
    if check:
        if new != text:
            print(f"{doc}: the block '{begin}' is out of step with its files: run {command}", file=sys.stderr)
            return 1
        return 0
    if new != text:
        atomic_write_text(doc, new)
    return 0
