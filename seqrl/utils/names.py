"""Guessing what a mistyped name meant, for the end of an error message."""

from __future__ import annotations

import difflib
from collections.abc import Iterable

# Short names users type for a key that has a longer one here; a guess only when the long one is a key.
COMMON_SHORT_NAMES = {"lr": "learning_rate", "bs": "batch_size", "wd": "weight_decay", "K": "context_length",
                      "seq_len": "context_length", "n_embd": "embed_dim", "n_heads": "n_head", "n_layers": "n_layer"}


def closest(name: str, known: Iterable[str]) -> str | None:
    """The ``known`` name close enough to ``name`` to be what was meant (difflib's ratio at least
    0.75, or ``name`` a common short name of it), never ``name`` itself; None if there is none."""
    known = [other for other in known if other != name]
    alias = COMMON_SHORT_NAMES.get(name)
    close = [alias] if alias in known else difflib.get_close_matches(name, known, n=1, cutoff=0.75)
    return close[0] if close else None


def did_you_mean(name: str, known: Iterable[str], prefix: str = "") -> str:
    """"; did you mean 'PREFIX+x'?" for the ``closest`` known name x, else ''."""
    close = closest(name, known)
    return f"; did you mean '{prefix}{close}'?" if close else ""
