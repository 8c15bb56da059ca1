"""Generated blocks inside hand-written markdown pages: the text between a begin and an end marker
line is a command's output (a results table), the rest of the page is prose."""

from __future__ import annotations

from seqrl.config import ConfigError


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
